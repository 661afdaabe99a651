"""The checked knowledge base: resolved names, typed rules, evaluated probabilities.

This is the check stage's output and the lowering stage's input. Everything refers to things by
name (strings); spans point back at the ``.kh`` text for later diagnostics (grounding and
weighing report at the user's lines through them).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Union

from khc.diagnostics import Span

INT_SORT = "int"


@dataclass(frozen=True, slots=True)
class Sort:
    name: str
    #: Values in declaration order; ``None`` for ``int`` and for a sort no file gave values.
    values: tuple[str | int, ...] | None
    span: Span


@dataclass(frozen=True, slots=True)
class Variable:
    name: str
    sort: str
    obs_sort: str | None
    span: Span


@dataclass(frozen=True, slots=True)
class Action:
    name: str
    variable: str
    span: Span


@dataclass(frozen=True, slots=True)
class Relation:
    name: str
    sorts: tuple[str, ...]
    #: Tuples given by ``pairs`` statements (rules may derive more; see ``KB.rules``).
    facts: tuple[tuple[str | int, ...], ...]
    span: Span
    derived: bool = False


@dataclass(frozen=True, slots=True)
class DefinedFluent:
    name: str
    sorts: tuple[str, ...]
    span: Span


# ---- resolved rule language ------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Var:
    name: str
    span: Span


@dataclass(frozen=True, slots=True)
class Const:
    value: str | int
    span: Span


@dataclass(frozen=True, slots=True)
class BinTerm:
    op: Literal["+", "-", "*"]
    left: Term
    right: Term
    span: Span


Term = Union[Var, Const, BinTerm]


@dataclass(frozen=True, slots=True)
class RelAtom:
    """``pred(args)``: a relation, a sort used as a unary relation, or a defined fluent."""

    pred: str
    args: tuple[Term, ...]
    negated: bool
    kind: Literal["relation", "sort", "defined"]
    span: Span


@dataclass(frozen=True, slots=True)
class FluentEq:
    """``variable = term`` (or ``!=`` when ``negated``): the state's value of a variable."""

    variable: str
    value: Term
    negated: bool
    span: Span


@dataclass(frozen=True, slots=True)
class Compare:
    op: Literal["=", "!=", "<", "<=", ">", ">="]
    left: Term
    right: Term
    span: Span


Literal_ = Union[RelAtom, FluentEq, Compare]


@dataclass(frozen=True, slots=True)
class StaticRule:
    head: RelAtom
    body: tuple[Literal_, ...]
    span: Span


@dataclass(frozen=True, slots=True)
class DefinedRule:
    head: RelAtom
    body: tuple[Literal_, ...]
    span: Span


@dataclass(frozen=True, slots=True)
class CausalLaw:
    action: str
    variable: str
    value: Term
    body: tuple[Literal_, ...]
    deterministic: bool
    span: Span


@dataclass(frozen=True, slots=True)
class Executability:
    """``impossible action if body``."""

    action: str
    body: tuple[Literal_, ...]
    span: Span


@dataclass(frozen=True, slots=True)
class StateConstraint:
    """``never body``: no state satisfies ``body``."""

    body: tuple[Literal_, ...]
    span: Span


# ---- tables ------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class RelationEntry:
    relation: str
    probability: float
    span: Span


@dataclass(frozen=True, slots=True)
class ValueEntry:
    source: str | int
    target: str | int
    probability: float
    span: Span


Entry = Union[RelationEntry, ValueEntry]


@dataclass(frozen=True, slots=True)
class Hierarchy:
    variable: str
    relation: str
    abstract: tuple[str, ...]
    #: child → parent, when the pairs are given explicitly (``None`` when rules derive them).
    parent: dict[str, str] | None
    span: Span


@dataclass(frozen=True, slots=True)
class KB:
    name: str
    kind: Literal["module", "world"]
    path: str
    sorts: dict[str, Sort]
    variables: dict[str, Variable]
    actions: dict[str, Action]
    relations: dict[str, Relation]
    defined: dict[str, DefinedFluent]
    rules: tuple[StaticRule, ...]
    definitions: tuple[DefinedRule, ...]
    laws: tuple[CausalLaw, ...]
    executability: tuple[Executability, ...]
    constraints: tuple[StateConstraint, ...]
    transitions: dict[str, tuple[Entry, ...]]
    observations: dict[str, tuple[Entry, ...]]
    hierarchy: Hierarchy | None
    renormalize: frozenset[str]
    #: Every source file that went into the KB (the root first), for artefact hashes.
    sources: tuple[str, ...] = field(default=())
