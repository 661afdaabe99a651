"""The ``.kh`` abstract syntax tree: frozen, slotted dataclasses, a :class:`Span` on every node.

Names are kept as :class:`Name` (text + span) wherever a diagnostic may need to point at them.
Rule terms do not yet know whether a capitalised name is a variable or a constant: the checker
decides (a declared value wins; see docs/language.md).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Literal, Union

from khc.diagnostics import Span


@dataclass(frozen=True, slots=True)
class Name:
    text: str
    span: Span


# ---- expressions (probabilities, params) ---------------------------------------------------
@dataclass(frozen=True, slots=True)
class Num:
    value: float
    span: Span


@dataclass(frozen=True, slots=True)
class Ref:
    name: Name

    @property
    def span(self) -> Span:
        return self.name.span


@dataclass(frozen=True, slots=True)
class Call:
    func: Name
    arg: Expr
    span: Span


@dataclass(frozen=True, slots=True)
class BinOp:
    op: Literal["+", "-", "*", "/", "^"]
    left: Expr
    right: Expr
    span: Span


@dataclass(frozen=True, slots=True)
class Neg:
    operand: Expr
    span: Span


Expr = Union[Num, Ref, Call, BinOp, Neg]


# ---- rule terms and literals -----------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class TName:
    """A name in a rule: a variable, a constant or a state variable, as the checker resolves."""

    name: Name

    @property
    def span(self) -> Span:
        return self.name.span


@dataclass(frozen=True, slots=True)
class TInt:
    value: int
    span: Span


@dataclass(frozen=True, slots=True)
class TBin:
    op: Literal["+", "-", "*"]
    left: Term
    right: Term
    span: Span


Term = Union[TName, TInt, TBin]


@dataclass(frozen=True, slots=True)
class Atom:
    pred: Name
    args: tuple[Term, ...]
    span: Span


@dataclass(frozen=True, slots=True)
class NegLiteral:
    atom: Atom
    span: Span


@dataclass(frozen=True, slots=True)
class Comparison:
    """``left op right``; with ``op == '='`` and a state variable on the left this is a fluent
    literal (``robot_loc = X``)."""

    op: Literal["=", "!=", "<", "<=", ">", ">="]
    left: Term
    right: Term
    span: Span


Literal_ = Union[Atom, NegLiteral, Comparison]


# ---- values -----------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class ValueName:
    name: Name

    @property
    def span(self) -> Span:
        return self.name.span


@dataclass(frozen=True, slots=True)
class ValueInt:
    value: int
    span: Span


@dataclass(frozen=True, slots=True)
class NameRange:
    """``C1..C12``: the same prefix, numeric suffixes from low to high inclusive."""

    low: Name
    high: Name
    span: Span


@dataclass(frozen=True, slots=True)
class IntRange:
    low: int
    high: int
    span: Span


ValueItem = Union[ValueName, ValueInt, NameRange, IntRange]


@dataclass(frozen=True, slots=True)
class ValueSet:
    items: tuple[ValueItem, ...]
    span: Span


@dataclass(frozen=True, slots=True)
class ConstName:
    name: Name

    @property
    def span(self) -> Span:
        return self.name.span


@dataclass(frozen=True, slots=True)
class ConstInt:
    value: int
    span: Span


Const = Union[ConstName, ConstInt]


@dataclass(frozen=True, slots=True)
class Tuple_:
    items: tuple[Const, ...]
    span: Span


# ---- statements ---------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Header:
    kind: Literal["module", "world"]
    name: Name
    span: Span


@dataclass(frozen=True, slots=True)
class Assign:
    name: Name
    expr: Expr
    span: Span


@dataclass(frozen=True, slots=True)
class Import:
    target: str
    is_path: bool
    target_span: Span
    args: tuple[Assign, ...]
    span: Span


@dataclass(frozen=True, slots=True)
class Param:
    name: Name
    expr: Expr
    span: Span


@dataclass(frozen=True, slots=True)
class Let:
    name: Name
    expr: Expr
    span: Span


@dataclass(frozen=True, slots=True)
class SortDecl:
    name: Name
    values: ValueSet | None
    span: Span


@dataclass(frozen=True, slots=True)
class VarDecl:
    name: Name
    sort: Name
    span: Span


@dataclass(frozen=True, slots=True)
class ObsDecl:
    variable: Name
    sort: Name
    span: Span


@dataclass(frozen=True, slots=True)
class ActionDecl:
    names: tuple[Name, ...]
    modifies: tuple[Name, ...]
    span: Span


@dataclass(frozen=True, slots=True)
class RelationDecl:
    name: Name
    sorts: tuple[Name, ...]
    span: Span


@dataclass(frozen=True, slots=True)
class DefinedDecl:
    name: Name
    sorts: tuple[Name, ...]
    span: Span


@dataclass(frozen=True, slots=True)
class ValuesStmt:
    sort: Name
    values: ValueSet
    span: Span


@dataclass(frozen=True, slots=True)
class AbstractStmt:
    items: tuple[ValueItem, ...]
    span: Span


class PairTuples(Sequence):
    """The tuples of a ``pairs`` block the fast path read (:mod:`khc.syntax.fastpairs`): each
    tuple's values and span up front, its :class:`Tuple_` node (constants, names, their spans)
    built on first use, for all tuples at once.

    A world's blocks hold ~10^4 tuples whose nodes the checker needs only to point at a
    problem, and navigation only when asked; most edits never build them. As a sequence it is
    the tuple of nodes: equal to it, with the same hash.
    """

    __slots__ = ("values", "spans", "_build", "_nodes")

    def __init__(self, values: list[tuple[str | int, ...]], spans: list[Span],
                 build: Callable[[], tuple[Tuple_, ...]]) -> None:
        self.values = values  # per tuple, its values (a name's text, an integer)
        self.spans = spans    # per tuple, its span from '(' to ')'
        self._build: Callable[[], tuple[Tuple_, ...]] | None = build
        self._nodes: tuple[Tuple_, ...] | None = None

    def nodes(self) -> tuple[Tuple_, ...]:
        if self._nodes is None:
            self._nodes = self._build()
            self._build = None  # what it read the nodes from is not needed again
        return self._nodes

    def __len__(self) -> int:
        return len(self.values)

    def __getitem__(self, i):
        return self.nodes()[i]

    def __iter__(self) -> Iterator[Tuple_]:
        return iter(self.nodes())

    def __eq__(self, other: object) -> bool:
        if isinstance(other, PairTuples):
            other = other.nodes()
        return isinstance(other, tuple) and self.nodes() == other

    def __hash__(self) -> int:
        return hash(self.nodes())

    def __repr__(self) -> str:
        return repr(self.nodes())


@dataclass(frozen=True, slots=True)
class PairsStmt:
    relation: Name
    #: a tuple of nodes from lark, a :class:`PairTuples` from the fast path
    tuples: Sequence[Tuple_]
    span: Span

    def rows(self) -> tuple[Sequence[tuple[str | int, ...]], Sequence[Span]]:
        """Each tuple's values (a name's text, an integer) and its span, without building
        nodes the fast path has not built."""
        if isinstance(self.tuples, PairTuples):
            return self.tuples.values, self.tuples.spans
        return ([tuple(c.name.text if isinstance(c, ConstName) else c.value for c in t.items)
                 for t in self.tuples], [t.span for t in self.tuples])


@dataclass(frozen=True, slots=True)
class HierarchyStmt:
    variable: Name
    relation: Name
    span: Span


@dataclass(frozen=True, slots=True)
class RelationEntry:
    relation: Name
    expr: Expr
    span: Span


@dataclass(frozen=True, slots=True)
class ValueEntry:
    source: Const
    target: Const
    expr: Expr
    span: Span


Entry = Union[RelationEntry, ValueEntry]


@dataclass(frozen=True, slots=True)
class TableStmt:
    kind: Literal["transition", "observation"]
    actions: tuple[Name, ...]
    entries: tuple[Entry, ...]
    span: Span


@dataclass(frozen=True, slots=True)
class Renormalize:
    what: Literal["transitions", "observations"]
    span: Span


@dataclass(frozen=True, slots=True)
class Rule:
    """``head :- body.`` (static, ``kind='static'``; a fact when the body is empty) or
    ``head if body.`` (a defined fluent, ``kind='defined'``)."""

    head: Atom
    body: tuple[Literal_, ...]
    kind: Literal["static", "defined"]
    span: Span


@dataclass(frozen=True, slots=True)
class Law:
    """``a causes v = t if body.`` (deterministic) or ``a may cause v = t if body.``"""

    action: Name
    variable: Name
    value: Term
    body: tuple[Literal_, ...]
    deterministic: bool
    span: Span


@dataclass(frozen=True, slots=True)
class Impossible:
    action: Name
    body: tuple[Literal_, ...]
    span: Span


@dataclass(frozen=True, slots=True)
class Never:
    body: tuple[Literal_, ...]
    span: Span


Statement = Union[Import, Param, Let, SortDecl, VarDecl, ObsDecl, ActionDecl, RelationDecl,
                  DefinedDecl, ValuesStmt, AbstractStmt, PairsStmt, HierarchyStmt, TableStmt,
                  Renormalize, Rule, Law, Impossible, Never]


@dataclass(frozen=True, slots=True)
class File:
    path: str
    header: Header | None
    statements: tuple[Statement, ...]
    span: Span
