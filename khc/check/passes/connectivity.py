"""Post-grounding pass, connectivity: are all the states of a world mutually reachable under
its actions?

It runs on the weighed bottom POMDP (:mod:`khc.weigh`), so executability conditions and state
constraints count exactly as they do for planning: a move an ``impossible`` condition forbids
is a self-loop there, a state a ``never`` constraint rules out is no state. The graph of
possible transitions (:func:`khc.pomdp.reach.transition_graph`) is split into strongly
connected components, its *parts*; one part is a connected world. Otherwise KH804 names the
parts (their sizes, a few states each), and the pairs that would join them: tuples of the
relations of the world's transition entries that lead from one part to another but that no
transition uses (an executability condition or the laws forbid them), or, when there are
none, which of the world's pairs could join them.

A warning, not an error (docs/semantics.md, "Connectivity"): a world cut in two is a
well-defined POMDP whose requests inside one part plan and run as in any other; a request
whose start cannot reach its goal is refused by ``khc run`` (:mod:`khc.run.reachable`).

In a connected world, KH805 names each node of the state space tree whose states cannot all
reach each other without leaving it (an abstract value, with the other variables' values in a
world of several: ``A4-box``), and the parts the compile plans as separate nodes instead
(:mod:`khc.hierarchy.split`, the one computation of both).

Reads: ``kb``, ``diagram``, ``bottom``, ``files``. Writes: diagnostics (KH804, KH805). Skipped
where weighing found errors (``bottom`` is ``None``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from khc import diagnostics as D
from khc import kb as K
from khc.check.context import Grounded
from khc.diagnostics import Diagnostic, Note, Span
from khc.syntax import ast as A

if TYPE_CHECKING:  # numpy, scipy and clingo are imported when a grounded world is checked:
    # the checker's module loads this one, and `khc lint --check-only` never needs them
    import scipy.sparse as sp

    from khc.ground import Diagram
    from khc.pomdp.reach import Parts
    from khc.weigh import Bottom

#: Parts named in the message, members named per part, joining pairs named in notes.
PARTS_SHOWN = 4
MEMBERS_SHOWN = 3
PAIRS_SHOWN = 3
#: Nodes reported split (KH805) at most, one diagnostic each.
NODES_SHOWN = 10
#: Breadth-first searches spent at most on telling whether a pair inside one group of parts
#: joins anything new (the pairs between groups always do).
SEARCHES = 8


def connectivity(g: Grounded) -> None:
    """Add KH804 to ``g.diags`` when the world's states are not all mutually reachable, else
    KH805 for each node of the state space tree whose states are not (without leaving it).

    Example: paper12 without its two corridor pairs ``(C5, C2)`` and ``(C7, C4)`` gets one
    KH804 naming parts of 8 and 4 cells; paper12 with sections ``{C1, C4}`` and ``{C2, C3}``
    (diagonal cells) gets KH805 at S1 and at S2."""
    if g.bottom is None:
        return
    whole = disconnected(g.kb, g.diagram, g.bottom, g.files)
    g.diags.extend(whole)
    if not whole and g.kb.hierarchy is not None and g.parent:
        g.diags.extend(split_nodes(g.kb, g.bottom, g.parent, g.files))


def disconnected(kb: K.KB, diagram: Diagram, bottom: Bottom,
                 files: Sequence[A.File] = ()) -> tuple[Diagnostic, ...]:
    """KH804 when the world's states are not all mutually reachable (else nothing).

    ``files`` are the parsed sources, the world's first (:class:`khc.check.loader.Loaded`):
    the diagnostic points at the world's values declaration and its pairs where they are."""
    from khc.pomdp.reach import parts, transition_graph

    model = bottom.model
    graph = transition_graph(model.T)
    found = parts(graph)
    if found.count <= 1:
        return ()
    root = files[0] if files else None
    joins = _joining_pairs(kb, diagram, bottom, graph, found)
    notes = [Note(text, span) for text, span in joins]
    notes.extend(_one_way_notes(graph, found))
    if joins:
        hint = ("lift what forbids these moves where the parts should be joined; otherwise a "
                "request cannot lead from one part to another (khc run refuses it)")
    else:
        relations = _neighbourhood_pairs(kb, root)
        notes.extend(Note(f"the world's '{name}' pairs", span) for name, span in relations)
        names = " or ".join(f"'{name}'" for name, _ in relations)
        what = _value_word(kb, bottom)
        hint = (f"no pair of the world joins the parts: add one to {names} that links "
                f"{what} of one part to {what} of the other" if relations else
                "no pair of the world joins the parts: give a relation of a transition entry "
                "a pair that leads from one part to another, or add an explicit entry "
                "'v -> w = p'")
    return (Diagnostic.make(D.DISCONNECTED_STATES, _message(found, model.states),
                            _anchor(kb, bottom, root), notes=tuple(notes), hint=hint),)


def split_nodes(kb: K.KB, bottom: Bottom, parent: dict[str, str],
                files: Sequence[A.File] = ()) -> list[Diagnostic]:
    """KH805 for each node of the SST (of a connected world) whose states cannot all reach each
    other through moves that stay under it; at most :data:`NODES_SHOWN`, the last one saying
    how many more there are.

    The splits are those the compile plans as separate nodes (:mod:`khc.hierarchy.split`, one
    computation for both): the message names the node and its parts by the names khc gives
    them (``S2#1``; ``A4-box#1`` in a world of several variables, where the node is the
    abstract value with the other variables' values), each diagnostic at the abstract value's
    first hierarchy pair."""
    from khc.hierarchy.split import split_hierarchy
    from khc.weigh import value_name

    h = kb.hierarchy
    split = split_hierarchy(bottom, h.variable, parent).splits
    # a world of one variable: a state is a value, and its name the value's
    noun = "value" if len(bottom.variables) == 1 else "state"
    states = bottom.model.states
    column = bottom.state_values[:, bottom.variables.index(h.variable)]
    out = []
    root = files[0] if files else None
    anchors = _node_anchors(kb, root)
    shown = split[:NODES_SHOWN]
    for i, s in enumerate(shown):
        value = bottom.values[h.variable][column[s.parts[0][0]]]
        for _ in range(s.height):
            value = parent[value]
        value = value_name(value)
        listed = "; ".join(f"{s.name(p)}, {_listed([states[v] for v in s.parts[p]], noun)}"
                           for p in range(min(len(s.parts), PARTS_SHOWN)))
        more = len(s.parts) - min(len(s.parts), PARTS_SHOWN)
        notes = (Note(f"and {len(split) - len(shown)} more nodes are split the same "
                      "way"),) if i == len(shown) - 1 and len(split) > len(shown) else ()
        out.append(Diagnostic.make(
            D.SPLIT_NODE,
            f"the {noun}s under {s.node} cannot all reach each other without leaving it; khc "
            f"plans its {len(s.parts)} parts as separate nodes: {listed}" +
            (f"; and {more} more" if more else ""),
            anchors.get(value, _anchor(kb, bottom, root)), notes=notes,
            hint=f"if the parts belong together, regroup the values under {value} or add the "
                 "pair (or lift the condition) that joins them inside it; if they are meant "
                 "apart, nothing needs changing (docs/hierarchy.md, \"Split nodes\")"))
    return out


def _node_anchors(kb: K.KB, root: A.File | None) -> dict[str, Span]:
    """Each abstract value's first hierarchy pair in the world's text, ``(child, node)``."""
    out: dict[str, Span] = {}
    if root is None:
        return out
    for stmt in root.statements:
        if isinstance(stmt, A.PairsStmt) and stmt.relation.text == kb.hierarchy.relation:
            values, spans = stmt.rows()
            for row, span in zip(values, spans):
                if len(row) == 2:
                    out.setdefault(str(row[1]), span)
    return out


def _message(found: Parts, names: Sequence[str]) -> str:
    if found.n_groups == found.count:
        how = "with no transition between them"
    elif found.n_groups == 1:
        how = "that actions join one way only"
    else:
        how = (f"in {found.n_groups} groups with no transition between them, and parts of a "
               "group joined one way only")
    shown = [f"part {p + 1}, {_part(found, p, names)}"
             for p in range(min(found.count, PARTS_SHOWN))]
    more = found.count - len(shown)
    return (f"not every state can reach every other: the states fall into {found.count} parts "
            f"{how}: " + "; ".join(shown) + (f"; and {more} more" if more else ""))


def _part(found: Parts, p: int, names: Sequence[str]) -> str:
    return _listed([names[s] for s in found.members(p)], "state")


def _listed(members: Sequence[str], noun: str) -> str:
    """``2 values (C4, C5)``: how many, and the first :data:`MEMBERS_SHOWN` of them."""
    listed = ", ".join(members[:MEMBERS_SHOWN])
    n = len(members)
    return f"{n} {noun}{'s' if n != 1 else ''} ({listed}{', ...' if n > MEMBERS_SHOWN else ''})"


def _one_way_notes(graph: sp.csr_matrix, found: Parts) -> list[Note]:
    """Where actions lead from one part to another but never back (a few, in part order)."""
    import numpy as np

    if found.n_groups == found.count:
        return []
    coo = graph.tocoo()
    src, dst = found.label[coo.row], found.label[coo.col]
    cross = src != dst
    edges = np.unique(np.stack([src[cross], dst[cross]], axis=1), axis=0)
    return [Note(f"actions lead from part {a + 1} to part {b + 1}, never back")
            for a, b in edges[:PARTS_SHOWN]]


def _joining_pairs(kb: K.KB, diagram: Diagram, bottom: Bottom, graph: sp.csr_matrix,
                   found: Parts) -> list[tuple[str, Span]]:
    """Tuples of the relations (and explicit entries) of the transition tables that would lead
    from a state of one part to a state of another that it cannot reach yet, but that no
    transition uses: each as a note's text and the span of what forbids it."""
    import numpy as np
    import scipy.sparse as sp

    from khc.pomdp.reach import reaches

    model = bottom.model
    sv = bottom.state_values
    sizes = [len(bottom.values[v]) for v in bottom.variables]
    code = np.ravel_multi_index(tuple(sv.T), sizes) if len(sv) else np.zeros(0, np.int64)
    order = np.argsort(code, kind="stable")  # the weighing enumerates them sorted already
    sorted_code = code[order]
    strides = np.cumprod([1, *sizes[:0:-1]])[::-1]
    var_pos = {v: i for i, v in enumerate(bottom.variables)}
    rel_index = diagram.program.relation_index
    n = model.n_states
    out: list[tuple[str, Span]] = []
    seen: set[tuple[str, int, int]] = set()
    searched: dict[int, np.ndarray] = {}
    for ai, action in enumerate(model.actions):
        variable = kb.actions[action].variable
        k = var_pos[variable]
        values = bottom.values[variable]
        vi = {v: i for i, v in enumerate(values)}
        done = sp.csr_array(model.T[ai]).tocoo()
        nz = done.data != 0
        used = done.row[nz].astype(np.int64) * n + done.col[nz]
        for entry in kb.transitions.get(action, ()):
            if isinstance(entry, K.RelationEntry):
                i, j = diagram.relations[rel_index[(entry.relation, variable, "transition")]]
                label = entry.relation
            else:
                i, j = np.asarray([vi[entry.source]]), np.asarray([vi[entry.target]])
                label = None
            moves = i != j
            if not moves.any():
                continue
            rel = sp.csr_array((np.ones(int(moves.sum())), (i[moves], j[moves])),
                               shape=(len(values), len(values)))
            cand = rel[sv[:, k]].tocoo()  # (state, new value of the variable)
            s = cand.row.astype(np.int64)
            target = code[s] + (cand.col - sv[s, k]) * strides[k]
            pos = np.minimum(np.searchsorted(sorted_code, target), len(sorted_code) - 1)
            exists = sorted_code[pos] == target
            s, t = s[exists], order[pos[exists]]
            cross = found.label[s] != found.label[t]
            s, t = s[cross], t[cross]
            unused = ~np.isin(s * n + t, used)
            for a, b in zip(s[unused], t[unused]):
                v, w = int(sv[a, k]), int(sv[b, k])
                key = (label or "", v, w)
                if key in seen:
                    continue
                if found.group[a] == found.group[b]:  # one group: does it join anything new?
                    if a not in searched:
                        if len(searched) >= SEARCHES:
                            continue
                        searched[a] = reaches(graph, int(a))
                    if searched[a][b]:
                        continue
                seen.add(key)
                out.append(_join_note(kb, bottom, action, label, values[v], values[w], int(a),
                                      int(found.label[a]), int(found.label[b]), entry.span))
                if len(out) >= PAIRS_SHOWN:
                    return out
    return out


def _join_note(kb: K.KB, bottom: Bottom, action: str, relation: str | None, v, w, state: int,
               src: int, dst: int, entry_span: Span) -> tuple[str, Span]:
    from khc.weigh import value_name

    pair = f"{relation}({value_name(v)}, {value_name(w)})" if relation else \
        f"the entry '{value_name(v)} -> {value_name(w)}'"
    where = bottom.model.states[state]
    head = f"{pair} would lead from part {src + 1} to part {dst + 1}, but no transition uses it: "
    if bottom.nonexec[bottom.model.actions.index(action), state]:
        conditions = [e for e in kb.executability if e.action == action]
        own = [e for e in conditions if e.span.path == kb.path] or conditions
        named = [e for e in own if _names_state(e.body, bottom, state)]
        return head + f"'{action}' is not executable in {where}", \
            (named or own)[0].span if own else entry_span
    laws = [law for law in kb.laws if law.action == action]
    own = [law for law in laws if law.span.path == kb.path] or laws
    return head + f"the laws of '{action}' allow no such outcome in {where}", \
        own[0].span if own else entry_span


def _names_state(body: Sequence[K.Literal_], bottom: Bottom, state: int) -> bool:
    """Whether ``body`` compares a variable with a constant, and every such comparison holds
    in ``state``: the condition that is likely the one forbidding an action there (the one a
    user wrote for that place, rather than a module's general one)."""
    tests = [lit for lit in body if isinstance(lit, K.FluentEq) and isinstance(lit.value, K.Const)]
    if not tests:
        return False
    for lit in tests:
        k = bottom.variables.index(lit.variable)
        holds = bottom.values[lit.variable][bottom.state_values[state, k]] == lit.value.value
        if holds == lit.negated:
            return False
    return True


def _neighbourhood_pairs(kb: K.KB, root: A.File | None) -> list[tuple[str, Span]]:
    """The world's own ``pairs`` statements of relations over one variable's values (the
    hierarchy's excepted): the pairs a user adds to join two parts."""
    if root is None:
        return []
    sorts = {v.sort for v in kb.variables.values()}
    hier = kb.hierarchy.relation if kb.hierarchy is not None else None
    out: dict[str, Span] = {}
    for stmt in root.statements:
        if isinstance(stmt, A.PairsStmt):
            rel = kb.relations.get(stmt.relation.text)
            if rel is None or rel.name == hier or len(rel.sorts) != 2:
                continue
            if rel.sorts[0] == rel.sorts[1] and rel.sorts[0] in sorts:
                out.setdefault(rel.name, stmt.span)
    return list(out.items())


def _value_word(kb: K.KB, bottom: Bottom) -> str:
    if len(bottom.variables) == 1:
        return f"a {kb.variables[bottom.variables[0]].sort}"
    return "a state"


def _anchor(kb: K.KB, bottom: Bottom, root: A.File | None) -> Span:
    """The world's declaration of the values of its (hierarchy's, else first) variable."""
    variable = kb.hierarchy.variable if kb.hierarchy is not None else bottom.variables[0]
    sort = kb.variables[variable].sort
    if root is not None:
        for stmt in root.statements:
            if isinstance(stmt, A.ValuesStmt) and stmt.sort.text == sort:
                return stmt.span
            if isinstance(stmt, A.SortDecl) and stmt.name.text == sort and stmt.values:
                return stmt.span
    for span in (kb.sorts[sort].span, kb.variables[variable].span):
        if span.path == kb.path:
            return span
    return root.span if root is not None else kb.variables[variable].span
