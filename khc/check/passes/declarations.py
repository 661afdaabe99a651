"""Pass 1, declarations: sorts, values, variables, observation sets, actions, relations, defined
fluents, the hierarchy and abstract values; duplicates, name clashes and reserved names.

Reads: the loaded files. Writes: ``names``, ``sort_decl``, ``sort_values``,
``sort_values_span``, ``value_sorts``, ``value_span``, ``variables``, ``obs``, ``actions``,
``relations``, ``defined``, ``hierarchy``, ``abstract``; ``used`` (the sorts declarations are
over); diagnostics.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

from khc import diagnostics as D
from khc import kb as K
from khc.check.context import RESERVED, Context
from khc.diagnostics import Note, Span
from khc.syntax import ast as A

_SUFFIX = re.compile(r"^(.*?)(\d+)$")
#: at most this many values in one sort (ranges are written out value by value; a world's
#: state space is refused later when the product of its variables' sorts is too large)
MAX_SORT_VALUES = 1_000_000


def declarations(ctx: Context) -> None:
    """Declare every name of every file, imported files first.

    Example: ``sort cell; values cell = C1..C3;`` gives ``ctx.sort_values["cell"] ==
    ["C1", "C2", "C3"]``.
    """
    for _, s in ctx.statements(A.SortDecl):
        if not _declare(ctx, s.name, "sort"):
            continue
        ctx.sort_decl[s.name.text] = s
        if s.values is not None:
            _set_values(ctx, s.name.text, s.values, s.values.span)
    for _, s in ctx.statements(A.ValuesStmt):
        decl = ctx.sort_decl.get(s.sort.text)
        if decl is None:
            _undefined_sort(ctx, s.sort)
            continue
        if s.sort.text in ctx.sort_values:
            ctx.err(D.VALUES_FOR_CLOSED_SORT, f"sort '{s.sort.text}' already has values",
                    s.sort.span, notes=[Note("its values are given here",
                                             ctx.sort_values_span[s.sort.text])])
            continue
        _set_values(ctx, s.sort.text, s.values, s.values.span)
    for _, s in ctx.statements(A.VarDecl):
        if _declare(ctx, s.name, "state variable"):
            ctx.variables[s.name.text] = s
            _resolve_sort(ctx, s.sort)
            _finite_sort(ctx, s.sort, "a state variable")
    for _, s in ctx.statements(A.ObsDecl):
        if s.variable.text not in ctx.variables:
            ctx.undefined(s.variable, D.UNDEFINED_VARIABLE, "state variable", ctx.variables)
            continue
        if s.variable.text in ctx.obs:
            ctx.err(D.OBSERVATIONS_TWICE, f"state variable '{s.variable.text}' already has "
                    "an observation set", s.span,
                    notes=[Note("first given here", ctx.obs[s.variable.text].span)])
            continue
        ctx.obs[s.variable.text] = s
        _resolve_sort(ctx, s.sort)
        _finite_sort(ctx, s.sort, "an observation set")
    for _, s in ctx.statements(A.ActionDecl):
        for n in s.names:
            if _declare(ctx, n, "action"):
                ctx.actions[n.text] = (n, s.modifies)
    for _, s in ctx.statements(A.RelationDecl):
        if _declare(ctx, s.name, "relation"):
            ctx.relations[s.name.text] = s
            for sort in s.sorts:
                _resolve_sort(ctx, sort)
    for _, s in ctx.statements(A.DefinedDecl):
        if _declare(ctx, s.name, "defined fluent"):
            ctx.defined[s.name.text] = s
            for sort in s.sorts:
                _resolve_sort(ctx, sort)
    for _, s in ctx.statements(A.HierarchyStmt):
        if ctx.hierarchy is not None:
            ctx.err(D.HIERARCHY_TWICE, "a second hierarchical function", s.span,
                    notes=[Note("the first is here", ctx.hierarchy.span)])
            ctx.used.add(s.relation.text)  # not also "never used"
            continue
        ctx.hierarchy = s
        if s.relation.text in ctx.names:
            kind, span = ctx.names[s.relation.text]
            ctx.err(D.DUPLICATE, f"'{s.relation.text}' is already a {kind}; the hierarchy "
                    "declares its own relation", s.relation.span,
                    notes=[Note("declared here", span)])
        else:
            ctx.names[s.relation.text] = ("relation", s.relation.span)
    for _, s in ctx.statements(A.AbstractStmt):
        for value, span in _expand(ctx, s.items):
            if not isinstance(value, str):
                ctx.err(D.SORT_MISMATCH, "abstract values are names, not numbers", span)
            elif value in ctx.abstract:
                ctx.err(D.DUPLICATE_VALUE, f"abstract value '{value}' is listed twice", span,
                        notes=[Note("first listed here", ctx.abstract[value])])
            else:
                ctx.abstract[value] = span
    for value, span in list(ctx.abstract.items()):
        if value in ctx.value_sorts:
            ctx.err(D.ABSTRACT_IS_CONCRETE, f"'{value}' is both an abstract and a concrete "
                    "value", span, notes=[Note("the concrete value", ctx.value_span[value])])
            del ctx.abstract[value]  # it stays concrete: no "abstract value with no children"
    for value, span in ctx.value_span.items():
        if isinstance(value, str) and value in ctx.names and \
                ctx.names[value][0] in ("state variable", "relation", "defined fluent"):
            kind, decl = ctx.names[value]
            ctx.err(D.NAME_CLASH, f"value '{value}' has the name of a {kind}", span,
                    notes=[Note(f"the {kind}", decl)])


def _undefined_sort(ctx: Context, name: A.Name) -> None:
    ctx.undefined(name, D.UNDEFINED_SORT, "sort", [*ctx.sort_decl, K.INT_SORT])


def _declare(ctx: Context, name: A.Name, kind: str) -> bool:
    if name.text in RESERVED:
        ctx.err(D.RESERVED_NAME, f"'{name.text}' is a built-in name and cannot be declared",
                name.span)
        return False
    prev = ctx.names.get(name.text)
    if prev is not None:
        prev_kind, prev_span = prev
        if prev_kind == kind:
            ctx.err(D.DUPLICATE, f"{kind} '{name.text}' is declared twice", name.span,
                    notes=[Note("first declared here", prev_span)])
        else:
            ctx.err(D.NAME_CLASH, f"'{name.text}' is already a {prev_kind}; "
                    f"it cannot also be a {kind}", name.span,
                    notes=[Note(f"the {prev_kind} is declared here", prev_span)])
        return False
    ctx.names[name.text] = (kind, name.span)
    return True


def _expand(ctx: Context, items: Iterable[A.ValueItem]) -> list[tuple[str | int, Span]]:
    """The values ``items`` list, ranges written out, each with the span of its item."""
    out: list[tuple[str | int, Span]] = []
    for item in items:
        if isinstance(item, A.ValueName):
            out.append((item.name.text, item.span))
        elif isinstance(item, A.ValueInt):
            out.append((item.value, item.span))
        elif isinstance(item, A.IntRange):
            if item.low > item.high:
                ctx.err(D.BAD_RANGE, f"the range {item.low}..{item.high} runs backwards",
                        item.span)
                continue
            if not _fits(ctx, item, item.high - item.low + 1, len(out)):
                continue
            out.extend((v, item.span) for v in range(item.low, item.high + 1))
        else:
            lo, hi = _SUFFIX.match(item.low.text), _SUFFIX.match(item.high.text)
            if lo is None or hi is None or lo.group(1) != hi.group(1):
                ctx.err(D.BAD_RANGE, f"'{item.low.text}..{item.high.text}' is not a range: "
                        "both ends need the same prefix and a number at the end",
                        item.span, hint="write e.g. C1..C12")
                continue
            a, b = int(lo.group(2)), int(hi.group(2))
            if a > b:
                ctx.err(D.BAD_RANGE, f"the range {item.low.text}..{item.high.text} runs "
                        "backwards", item.span)
                continue
            if not _fits(ctx, item, b - a + 1, len(out)):
                continue
            prefix = lo.group(1)
            out.extend((f"{prefix}{i}", item.span) for i in range(a, b + 1))
    return out


def _fits(ctx: Context, item, n: int, so_far: int) -> bool:
    """Whether a range of ``n`` values can be written out after ``so_far`` others of its sort:
    a sort of more than :data:`MAX_SORT_VALUES` values is refused here, before its values are
    made (``C1..C99999999999999999999`` would exhaust memory, not just time)."""
    if so_far + n <= MAX_SORT_VALUES:
        return True
    ctx.err(D.BAD_RANGE, f"this range has {n:,} values"
            + (f" (after {so_far:,} others)" if so_far else "")
            + f", more than khc allows in one sort ({MAX_SORT_VALUES:,})", item.span)
    return False


def _set_values(ctx: Context, sort: str, vs: A.ValueSet, span: Span) -> None:
    values = _expand(ctx, vs.items)
    if not values and not vs.items:
        ctx.err(D.EMPTY_SORT, f"sort '{sort}' is given no values", span)
    seen: dict[str | int, Span] = {}
    ordered: list[str | int] = []
    for v, vspan in values:
        if v in seen:
            ctx.err(D.DUPLICATE_VALUE, f"value '{v}' is listed twice in sort '{sort}'", vspan,
                    notes=[Note("first listed here", seen[v])] if seen[v] != vspan else [])
            continue
        seen[v] = vspan
        ordered.append(v)
        ctx.value_sorts[v].add(sort)
        ctx.value_span.setdefault(v, vspan)
    ctx.sort_values[sort] = ordered
    ctx.sort_values_span[sort] = span


def _resolve_sort(ctx: Context, name: A.Name) -> bool:
    if name.text == K.INT_SORT:
        return True
    if name.text in ctx.sort_decl:
        ctx.used.add(name.text)
        return True
    _undefined_sort(ctx, name)
    return False


def _finite_sort(ctx: Context, name: A.Name, what: str) -> None:
    if name.text == K.INT_SORT:
        ctx.err(D.SORT_WITHOUT_VALUES, f"'int' has no finite set of values and cannot be "
                f"the sort of {what}", name.span,
                hint="declare a finite sort, e.g. 'sort level = 0..9;'")
