"""The ``.kh`` abstract syntax tree: frozen, slotted dataclasses, a :class:`Span` on every node.

Names are kept as :class:`Name` (text + span) wherever a diagnostic may need to point at them.
Rule terms do not yet know whether a capitalised name is a variable or a constant: the checker
decides (a declared value wins; see docs/language.md).
"""

from __future__ import annotations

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


@dataclass(frozen=True, slots=True)
class PairsStmt:
    relation: Name
    tuples: tuple[Tuple_, ...]
    span: Span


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
