"""Pass 7, the hierarchy: the hierarchical function's pairs form a balanced tree over all
values of its variable, with abstract values as inner nodes (:func:`check_tree`; the
pipeline runs the same check after grounding on pairs that rules derive).

Reads: ``hierarchy``, ``variables``, ``derived``, ``sort_values``, ``abstract``, ``facts``,
``value_span``, ``hier_rejected``. Writes: ``resolved_hierarchy``, ``hier_rejected``;
diagnostics.
"""

from __future__ import annotations

from collections import defaultdict

from khc import diagnostics as D
from khc import kb as K
from khc.check.context import Context
from khc.diagnostics import Diagnostic, Note, Span, did_you_mean

#: a KH604 for several values given in one place names this many of them
ORPHANS_NAMED = 5


def hierarchy(ctx: Context) -> None:
    """Check the world's hierarchy; explicit pairs now, derived ones after grounding.

    Example: ``hierarchy robot_loc by is_in; abstract S1; pairs is_in = {(C1, S1),
    (C2, S1)};`` gives ``ctx.resolved_hierarchy.parent == {"C1": "S1", "C2": "S1"}``.
    """
    h = ctx.hierarchy
    if h is None:
        if ctx.kind == "world" and ctx.variables:
            ctx.err(D.NO_HIERARCHY, "this world has no hierarchical function; only a flat "
                    "POMDP can be built", ctx.root.header.span if ctx.root.header
                    else ctx.root.span, hint="add 'hierarchy VARIABLE by RELATION;'")
        return
    var = ctx.variables.get(h.variable.text)
    if var is None:
        ctx.undefined(h.variable, D.HIERARCHY_UNKNOWN_VARIABLE, "state variable",
                      ctx.variables)
        return
    rel = h.relation.text
    parent = None
    concrete = ctx.sort_values.get(var.sort.text)
    # pairs derived by rules are checked after grounding (docs/language.md)
    if rel not in ctx.derived and concrete is not None:
        parent, diags, rejected = check_tree(var.name.text, rel, concrete, ctx.abstract,
                                             ctx.facts.get(rel, []), ctx.value_span, h.span,
                                             ctx.hier_rejected)
        ctx.diags.extend(diags)
        ctx.hier_rejected |= rejected
    ctx.resolved_hierarchy = K.Hierarchy(var.name.text, rel, tuple(ctx.abstract), parent,
                                         h.span)


def check_tree(variable: str, rel: str, concrete, abstract: dict[str, Span],
               facts: list[tuple[tuple, Span]], value_span: dict, default_span: Span,
               rejected: set | None = None) -> tuple[dict[str, str], list[Diagnostic], set]:
    """The hierarchy pairs ``facts`` (child, parent) over the variable's ``concrete`` values and
    the ``abstract`` ones must form a balanced tree: returns the parent map, the diagnostics,
    and the values a rejected pair named (the checker skips follow-on errors about them).
    Used by the checker for explicit pairs and after grounding for pairs rules derive."""
    out: list[Diagnostic] = []
    rejected = set(rejected or ())

    def err(code, message, span, *, notes=(), hint=None):
        out.append(Diagnostic.make(code, message, span, notes=tuple(notes), hint=hint))

    concrete_set = set(concrete)
    parent: dict[str, str] = {}
    parent_span: dict[str, Span] = {}
    children: dict[str, int] = defaultdict(int)
    for (child, par), span in facts:
        bad = False
        for v in (child, par):
            if v not in concrete_set and v not in abstract:
                err(D.HIERARCHY_UNKNOWN_VALUE, f"'{v}' is neither a value of "
                         f"'{variable}' nor an abstract value", span,
                         hint=did_you_mean(str(v), [*concrete_set, *abstract]))
                bad = True
        if bad:
            rejected.update((child, par))
            continue
        if par in concrete_set:
            err(D.HIERARCHY_CONCRETE_PARENT, f"'{par}' is a concrete value; only abstract "
                     "values can be parents", span)
            rejected.add(child)
            continue
        if child in parent:
            if parent[child] != par:
                err(D.HIERARCHY_TWO_PARENTS, f"'{child}' has two parents, "
                         f"'{parent[child]}' and '{par}'", span,
                         notes=[Note("the first parent is given here", parent_span[child])])
            continue
        parent[child] = par
        parent_span[child] = span
        children[par] += 1
    # one diagnostic per place the orphans are given (a range of 10^6 values none of which
    # has a parent is one problem, not 10^6 lines to read and sort)
    orphans: dict[Span, list] = defaultdict(list)
    for v in concrete:
        if v not in parent and v not in rejected:
            orphans[value_span.get(v, default_span)].append(v)
    for span, vs in orphans.items():
        if len(vs) == 1:
            err(D.HIERARCHY_ORPHAN, f"value '{vs[0]}' of '{variable}' has no parent in "
                     f"'{rel}'", span)
        else:
            shown = ", ".join(f"'{v}'" for v in vs[:ORPHANS_NAMED])
            more = f" and {len(vs) - ORPHANS_NAMED:,} more" if len(vs) > ORPHANS_NAMED else ""
            err(D.HIERARCHY_ORPHAN, f"{len(vs):,} values of '{variable}' given here have no "
                     f"parent in '{rel}': {shown}{more}", span)
    for a, span in abstract.items():
        if children[a] == 0 and a not in rejected:
            err(D.HIERARCHY_UNUSED_ABSTRACT, f"abstract value '{a}' has no children",
                     span)
    # cycles
    state: dict[str, int] = {}
    for start in parent:
        path: list[str] = []
        node = start
        while node in parent and state.get(node, 0) == 0:
            state[node] = 1
            path.append(node)
            node = parent[node]
        if state.get(node) == 1 and node in path:
            cycle = path[path.index(node):]
            err(D.HIERARCHY_CYCLE, "hierarchy pairs form a cycle: "
                     + " -> ".join(map(str, cycle + [node])), parent_span[node])
        for n in path:
            state[n] = 2
    if not any(d.is_error for d in out) and not rejected:
        depths = {}
        for v in concrete:
            d, node = 0, v
            while node in parent:
                node = parent[node]
                d += 1
            depths[v] = d
        if len(set(depths.values())) > 1:
            common = max(set(depths.values()), key=list(depths.values()).count)
            for v, d in depths.items():
                if d != common:
                    err(D.HIERARCHY_UNBALANCED, f"'{v}' is {d} level{'s' if d != 1 else ''} below the top, "
                             f"but most values are {common}", parent_span[v])
                    break
    return parent, out, rejected
