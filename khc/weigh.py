"""Weigh stage: the transition diagram + the basic modules' tables → the bottom POMDP.

The rules (docs/semantics.md has an example of each):

* a state is a tuple of variable values (first variable slowest), the product of the value sets
  minus the states a ``never`` constraint rules out;
* for a possible successor ``s2`` of ``(s, a)``, where ``a`` modifies variable ``k``, the
  probability is the sum of the entries of ``a`` whose relation holds for ``(s[k], s2[k])``;
  an explicit ``v -> w = p`` entry replaces what the relations give that pair (KH904);
* an action that is not executable in ``s`` leaves ``s`` unchanged with probability 1, and is
  marked in :attr:`Bottom.nonexec` (abstract actions penalise it, a request's policies count
  it as a wait: :func:`khc.hierarchy.local.punished_rows`);
* an executable action whose laws give no outcome leaves the state unchanged (inertia) with
  probability 1; one whose every outcome breaks a state constraint is an error (KH905);
* an outcome the dynamics allow but no entry weighs is dropped with a warning (KH903);
* a row that does not sum to 1 within 1e-9 after all that is an error naming the state, the
  action and the table (KH901), unless the KB says ``renormalize transitions;``;
* observations are weighed the same way over ``(s2[k], o)`` (KH902, ``renormalize
  observations;``). An action observes only the observation set of the variable it modifies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from khc import diagnostics as D
from khc import kb as K
from khc.diagnostics import Diagnostic, Note, Span
from khc.ground import Diagram
from khc.pomdp.model import POMDP

#: Rows must sum to 1 within this tolerance (DESIGN.md).
TOLERANCE = 1e-9
#: Refuse to enumerate a state space larger than this (it would not fit in memory anyway).
MAX_PRODUCT = 50_000_000
#: Report at most this many example states per problem.
EXAMPLES = 3


@dataclass(frozen=True, eq=False, slots=True)
class Bottom:
    """The bottom POMDP, with what the hierarchy needs to know about its states."""

    model: POMDP
    variables: tuple[str, ...]
    #: values of each variable, in index order
    values: dict[str, tuple[str | int, ...]]
    #: ``(S, n_vars)``: the value index of each variable in each state
    state_values: np.ndarray
    #: ``(A, S)``: the action is not executable in the state (a forced self-loop)
    nonexec: np.ndarray


@dataclass(frozen=True, slots=True)
class WeighResult:
    bottom: Bottom | None
    diagnostics: tuple[Diagnostic, ...]


def value_name(v: str | int) -> str:
    return v if isinstance(v, str) else (f"n{v}" if v >= 0 else f"m{-v}")


def weigh(kb: K.KB, diagram: Diagram, discount: float = 0.95) -> WeighResult:
    diags: list[Diagnostic] = []
    variables = tuple(kb.variables)
    values = diagram.program.values
    sizes = [len(values[v]) for v in variables]
    product = int(np.prod(sizes, dtype=np.int64)) if sizes else 0
    anchor = kb.variables[variables[0]].span if variables else Span(kb.path, 1, 1, 1, 2)
    if product > MAX_PRODUCT:
        diags.append(Diagnostic.make(D.STATE_SPACE_TOO_LARGE, f"the state space has "
                                     f"{product:,} states, more than khc enumerates "
                                     f"({MAX_PRODUCT:,})", anchor))
        return WeighResult(None, tuple(diags))
    digits = np.stack(np.unravel_index(np.arange(product, dtype=np.int64), sizes), axis=1) \
        if product else np.zeros((0, len(sizes)), dtype=np.int64)
    var_pos = {v: i for i, v in enumerate(variables)}

    def local_index(group_vars: tuple[str, ...], rows: np.ndarray) -> np.ndarray:
        cols = [var_pos[v] for v in group_vars]
        if not cols:
            return np.zeros(len(rows), dtype=np.int64)
        return np.ravel_multi_index(tuple(rows[:, c] for c in cols), [sizes[c] for c in cols])

    valid = np.ones(product, dtype=bool)
    for g in diagram.groups:
        if len(g.violations):
            valid &= ~np.isin(local_index(g.group.variables, digits), g.violations)
    states = np.flatnonzero(valid)
    n_states = len(states)
    if n_states == 0:
        spans = [c.span for c in kb.constraints] or [anchor]
        diags.append(Diagnostic.make(D.NO_STATES, "the state constraints rule out every state",
                                     spans[0], notes=tuple(Note("a constraint", s)
                                                           for s in spans[1:4])))
        return WeighResult(None, tuple(diags))
    state_of_product = np.full(product, -1, dtype=np.int64)
    state_of_product[states] = np.arange(n_states)
    sv = digits[states]
    strides = [int(np.prod(sizes[i + 1:], dtype=np.int64)) for i in range(len(sizes))]

    names = [("-".join(value_name(values[v][sv[s, i]]) for i, v in enumerate(variables)))
             for s in range(n_states)] if len(variables) > 1 else \
        [value_name(x) for x in np.asarray(values[variables[0]], dtype=object)[sv[:, 0]]]
    obs_names, obs_col = _observation_columns(kb, diagram)

    group_of = {a: g for g in diagram.groups for a in g.group.actions}
    actions = tuple(kb.actions)
    T, Z, nonexec = [], [], np.zeros((len(actions), n_states), dtype=bool)
    for ai, a in enumerate(actions):
        gres = group_of[a]
        g_actions = gres.group.actions
        k = var_pos[kb.actions[a].variable]
        n_k = sizes[k]
        lidx = local_index(gres.group.variables, sv)
        a_local = g_actions.index(a)
        ne = gres.nexec[lidx, a_local]
        nonexec[ai] = ne
        conflicted = np.isin(lidx * len(g_actions) + a_local, gres.conflicts)
        for s in np.flatnonzero(conflicted & ~ne)[:EXAMPLES]:
            diags.append(Diagnostic.make(
                D.CONFLICTING_LAWS, f"in state {names[s]}, deterministic laws of '{a}' give "
                f"'{kb.actions[a].variable}' more than one value", _law_span(kb, a, True)))
        sel = gres.out_rows % len(g_actions) == a_local
        n_local = gres.nexec.shape[0]
        out_local = sp.csr_array((np.ones(int(sel.sum())), (gres.out_rows[sel] // len(g_actions),
                                                             gres.out_cols[sel])),
                                 shape=(n_local, n_k))
        out_global = out_local[lidx]  # (S, n_k): the laws' outcomes in every state
        w = _weights(kb, diagram, a, "transition", n_k, n_k, diags)
        vk = sv[:, k]
        weighted = out_global.multiply(w[vk]).tocsr() if sp.issparse(w) else \
            sp.csr_array(out_global.multiply(w[vk]))
        weighted.eliminate_zeros()
        _report_unweighed(kb, a, out_global, weighted, ne, names, values[variables[k]], diags)
        _report_unused(kb, diagram, a, out_global[~ne], vk[~ne], diags)
        coo = weighted.tocoo()
        rows, cols, probs = coo.row.astype(np.int64), coo.col.astype(np.int64), coo.data
        keep = ~ne[rows]
        rows, cols, probs = rows[keep], cols[keep], probs[keep]
        succ_product = states[rows] + (cols - vk[rows]) * strides[k]
        succ = state_of_product[succ_product]
        excluded = succ < 0
        had_outcome = np.zeros(n_states, dtype=bool)
        had_outcome[rows] = True
        rows, succ, probs = rows[~excluded], succ[~excluded], probs[~excluded]
        has_succ = np.zeros(n_states, dtype=bool)
        has_succ[rows] = True
        blocked = had_outcome & ~has_succ & ~ne
        for s in np.flatnonzero(blocked)[:EXAMPLES]:
            diags.append(Diagnostic.make(
                D.ALL_OUTCOMES_EXCLUDED, f"in state {names[s]}, every outcome of '{a}' breaks a "
                "state constraint", _law_span(kb, a),
                notes=tuple(Note("the constraint", c.span) for c in kb.constraints[:2])))
        inert = ~ne & ~had_outcome
        self_rows = np.flatnonzero(ne | inert)
        all_rows = np.concatenate([rows, self_rows])
        all_cols = np.concatenate([succ, self_rows])
        all_p = np.concatenate([probs, np.ones(len(self_rows))])
        t = sp.csr_array((all_p, (all_rows, all_cols)), shape=(n_states, n_states))
        t.sum_duplicates()
        sums = row_sums(t)
        bad = np.flatnonzero((np.abs(sums - 1.0) > TOLERANCE) & ~blocked)
        if len(bad):
            if "transitions" in kb.renormalize and (sums[bad] > 0).all():
                t = sp.csr_array(sp.diags_array(1.0 / sums) @ t)
            else:
                diags.append(_row_sum_diag(kb, a, "transition", bad, sums, names, t, names))
        T.append(t)
        zk = _weights(kb, diagram, a, "observation", n_k, len(diagram.program.observations[
            kb.actions[a].variable]), diags)
        zk = sp.csr_array(zk)
        zsums = row_sums(zk)
        present = np.unique(vk)
        zbad = present[np.abs(zsums[present] - 1.0) > TOLERANCE]
        if len(zbad):
            if "observations" in kb.renormalize and (zsums[zbad] > 0).all():
                scale = np.ones_like(zsums)
                scale[zsums > 0] = 1.0 / zsums[zsums > 0]
                zk = sp.csr_array(sp.diags_array(scale) @ zk)
            else:
                vnames = [value_name(x) for x in values[variables[k]]]
                obs_vals = [value_name(x) for x in diagram.program.observations[
                    kb.actions[a].variable]]
                diags.append(_row_sum_diag(kb, a, "observation", zbad, zsums, vnames, zk,
                                           obs_vals))
        zcoo = zk.tocoo()
        z_local = sp.csr_array((zcoo.data, (zcoo.row, obs_col[kb.actions[a].variable][zcoo.col])),
                               shape=(n_k, len(obs_names)))
        Z.append(sp.csr_array(z_local[vk]))
    if any(d.is_error for d in diags):
        return WeighResult(None, tuple(diags))
    zero = sp.csr_array((n_states, n_states))
    model = POMDP(tuple(names), actions, tuple(obs_names), tuple(T), tuple(Z),
                  tuple(zero for _ in actions), float(discount),
                  np.full(n_states, 1.0 / n_states), "reward", None,
                  {"source": kb.path, "kb": kb.name})
    return WeighResult(Bottom(model, variables, dict(values), sv, nonexec), tuple(diags))


def row_sums(m: sp.csr_array) -> np.ndarray:
    """Each row's sum, with its entries added in ascending order: rows holding the same values
    in different columns get the same bits. (Scipy adds in column order, so two cells whose
    kernels are turned copies of each other would be renormalised differently in the last bit,
    and their local POMDPs would no longer be equal up to relabelling, docs/hierarchy.md.)"""
    m = sp.csr_array(m)
    n = m.shape[0]
    counts = np.diff(m.indptr)
    rows = np.repeat(np.arange(n), counts)
    order = np.lexsort((m.data, rows))
    out = np.zeros(n)
    nonempty = np.flatnonzero(counts)
    if len(nonempty):
        out[nonempty] = np.add.reduceat(m.data[order], m.indptr[nonempty])
    return out


def _observation_columns(kb: K.KB, diagram: Diagram) -> tuple[list[str], dict[str, np.ndarray]]:
    """One observation set for the POMDP: the union of the variables' sets, by name."""
    names: list[str] = []
    index: dict[str, int] = {}
    cols: dict[str, np.ndarray] = {}
    for v in kb.variables:
        vals = diagram.program.observations[v]
        c = []
        for x in vals:
            n = value_name(x)
            if n not in index:
                index[n] = len(names)
                names.append(n)
            c.append(index[n])
        cols[v] = np.asarray(c, dtype=np.int64)
    return names, cols


def _weights(kb: K.KB, diagram: Diagram, action: str, kind: str, n_rows: int, n_cols: int,
             diags: list[Diagnostic]):
    """``W[v, w]``: the summed entries of ``action`` for the pair ``(v, w)``."""
    table = (kb.transitions if kind == "transition" else kb.observations).get(action, ())
    variable = kb.actions[action].variable
    rel_index = diagram.program.relation_index
    rows, cols, data = [], [], []
    for e in table:
        if isinstance(e, K.RelationEntry):
            i, j = diagram.relations[rel_index[(e.relation, variable, kind)]]
            rows.append(i)
            cols.append(j)
            data.append(np.full(len(i), e.probability))
    w = sp.csr_array((np.concatenate(data) if data else np.zeros(0),
                      (np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64),
                       np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64))),
                     shape=(n_rows, n_cols))
    w.sum_duplicates()
    explicit = [e for e in table if isinstance(e, K.ValueEntry)]
    if explicit:
        values = diagram.program.values[variable]
        targets = values if kind == "transition" else diagram.program.observations[variable]
        vi = {v: i for i, v in enumerate(values)}
        ti = {v: i for i, v in enumerate(targets)}
        w = w.tolil()
        overridden: set[tuple[int, int]] = set()
        for e in explicit:
            i, j = vi[e.source], ti[e.target]
            if w[i, j] != 0 and (i, j) not in overridden:
                diags.append(Diagnostic.make(
                    D.ENTRY_OVERRIDES_RELATION, f"'{e.source} -> {e.target}' replaces the "
                    f"{w[i, j]:g} that relation entries give this pair", e.span))
            w[i, j] = e.probability if (i, j) not in overridden else w[i, j] + e.probability
            overridden.add((i, j))
        w = sp.csr_array(w)
    return w


def _report_unweighed(kb, action, out_global, weighted, nonexec, names, values, diags) -> None:
    diff = (out_global - (weighted != 0).astype(float)).tocoo()
    mask = (diff.data > 0) & ~nonexec[diff.row]
    if not mask.any():
        return
    rows, cols = diff.row[mask], diff.col[mask]
    examples = ", ".join(f"{names[r]} -> {value_name(values[c])}"
                         for r, c in list(zip(rows, cols))[:EXAMPLES])
    diags.append(Diagnostic.make(
        D.UNWEIGHED_OUTCOME, f"{len(rows)} outcome{'s' if len(rows) != 1 else ''} of '{action}' "
        f"that the dynamics allow have no table entry and are dropped (e.g. {examples})",
        _law_span(kb, action),
        hint=f"add a transition entry for '{action}' whose relation holds for them"))


def _report_unused(kb, diagram, action, outcomes, vk, diags) -> None:
    """KH908: a transition entry that weighs no outcome in any state of the world."""
    variable = kb.actions[action].variable
    rel_index = diagram.program.relation_index
    n_k = outcomes.shape[1]
    coo = outcomes.tocoo()
    # every (value, next value) pair an outcome has, as one integer
    seen = np.unique(vk[coo.row].astype(np.int64) * n_k + coo.col)
    vi = {v: i for i, v in enumerate(diagram.program.values[variable])}
    for e in kb.transitions.get(action, ()):
        if isinstance(e, K.RelationEntry):
            i, j = diagram.relations[rel_index[(e.relation, variable, "transition")]]
            codes = i * n_k + j
        else:
            codes = np.asarray([vi[e.source] * n_k + vi[e.target]], dtype=np.int64)
        if not np.isin(codes, seen).any():
            diags.append(Diagnostic.make(
                D.UNUSED_ENTRY, f"this transition entry of '{action}' weighs no outcome in any "
                "state of this world", e.span))


def _law_span(kb: K.KB, action: str, deterministic: bool | None = None) -> Span:
    for law in kb.laws:
        if law.action == action and deterministic in (None, law.deterministic):
            return law.span
    return kb.actions[action].span


def _row_sum_diag(kb, action, kind, bad, sums, row_names, matrix, col_names) -> Diagnostic:
    table = (kb.transitions if kind == "transition" else kb.observations).get(action, ())
    span = table[0].span if table else kb.actions[action].span
    code = D.TRANSITION_ROW_SUM if kind == "transition" else D.OBSERVATION_ROW_SUM
    shown = []
    m = sp.csr_array(matrix)
    for r in bad[:EXAMPLES]:
        start, end = m.indptr[r], m.indptr[r + 1]
        parts = ", ".join(f"{col_names[c]}: {p:g}" for c, p in zip(m.indices[start:end],
                                                                    m.data[start:end]))
        shown.append(Note(f"{'in' if kind == 'transition' else 'reaching'} {row_names[r]}: "
                          f"sum {sums[r]:.6g} over {{{parts}}}"))
    what = "outcome" if kind == "transition" else "observation"
    return Diagnostic.make(
        code, f"the {what} probabilities of '{action}' do not sum to 1 in {len(bad)} "
        f"state{'s' if len(bad) != 1 else ''}", span, notes=tuple(shown),
        hint=f"fix the table, add 'impossible {action} if ...' where it cannot be done, or add "
        f"'renormalize {kind}s;'")
