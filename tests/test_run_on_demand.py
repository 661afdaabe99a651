"""``khc run`` on large worlds (issue 19): HP prepares only the sibling groups a request
plans over, the start-up's whole-world work is vectorised, and the filter reads one column of
``Z`` per step; the actions, outcomes and policies are those of the full initialisation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from khc.run.episodes import most_likely_graph
from khc.run.planners import planner
from khc.run.policy import hierarchical_state, prepare_request, request_groups
from khc.run.runner import run_episode

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def world(compiled_artefact, tmp_path_factory):
    """A generated 128-cell world (``--config 2x2x2``): 43 sibling groups over 4 levels."""
    from khc.gen import PRESETS, WorldSpec, generate, render

    p = PRESETS["2x2x2"]
    path = tmp_path_factory.mktemp("gen") / "w2x2x2.kh"
    path.write_text(render(generate(WorldSpec(p.building, p.room, p.section,
                                              buildings=p.buildings, seed=0))),
                    encoding="utf-8")
    return compiled_artefact(path)


def _groups(h) -> int:
    return sum(len(h.sst.levels[i - 1].children_of(h.sst.levels[i]))
               for i in range(1, h.sst.depth + 1))


def _fresh(path):
    import khc

    return khc.load(path)


def test_a_request_builds_only_its_groups_skeletons(world, monkeypatch) -> None:
    """An on-demand HP planner builds nothing before a request, then the request's one group
    per level (4 of the world's 43): a one-step request on a large world no longer builds
    thousands. A second request over the same groups builds nothing more."""
    import khc.hierarchy.build as build
    import khc.hierarchy.local as local

    _, path = world
    h = _fresh(path)
    hp = planner("hp", h, on_demand=True)
    assert hp.init_time_s == 0.0 and not h._skeletons
    assert _groups(h) == 43
    goal = h.bottom.model.states.index("C2")
    hp(h, goal, start=None)
    assert len(h._skeletons) == h.sst.depth == 4
    used = {(i, s.tobytes()) for i, s in request_groups(h, hierarchical_state(h, goal))}
    assert {(k[0], k[1]) for k in h._skeletons} == used
    first = hp.init_time_s
    assert first > 0

    def refuse(*args, **kwargs):
        raise AssertionError("a request over prepared groups built a skeleton")
    monkeypatch.setattr(build, "local_skeleton", refuse)
    monkeypatch.setattr(local, "_rewards", refuse)
    sibling = h.bottom.model.states.index("C1")      # C1 and C2 share every ancestor
    assert request_groups(h, hierarchical_state(h, sibling))[-1][1].tolist() == \
        request_groups(h, hierarchical_state(h, goal))[-1][1].tolist()
    hp(h, sibling, start=None)
    assert len(h._skeletons) == 4 and hp.init_time_s >= first
    prepare_request(h, "C2")                         # built already: nothing but look-ups
    assert len(h._skeletons) == 4


def test_on_demand_plans_and_runs_as_the_full_initialisation(world) -> None:
    """Every request's episode (steps, final state, trace) and policies are the same whether
    HP prepared every group first (``khc bench``) or each request's own (``khc run``)."""
    from khc.experiments import draw_pairs

    _, path = world
    eager_h, lazy_h = _fresh(path), _fresh(path)
    eager, lazy = planner("hp", eager_h), planner("hp", lazy_h, on_demand=True)
    assert len(eager_h._skeletons) == 43
    pairs = draw_pairs(eager_h, 6, 0, (2, 2, 2, 0.2))
    for belief in ("known", "uniform"):
        for start, goal in pairs:
            a, pa = run_episode(eager_h, goal, start, belief=belief, planner=eager,
                                rng=np.random.default_rng(start))
            b, pb = run_episode(lazy_h, goal, start, belief=belief, planner=lazy,
                                rng=np.random.default_rng(start))
            assert (a.steps, a.final, a.success, a.failure) == \
                (b.steps, b.final, b.success, b.failure)
            assert [(e.kind, e.policy, e.action, e.observation) for e in pa.trace] == \
                [(e.kind, e.policy, e.action, e.observation) for e in pb.trace]
            for p, q in zip(pa.policies, pb.policies, strict=True):
                np.testing.assert_array_equal(p.alphas, q.alphas)
                np.testing.assert_array_equal(p.alpha_actions, q.alpha_actions)
    # the lazy planner built the groups these requests needed, not more than the eager one
    assert 0 < len(lazy_h._skeletons) <= len(eager_h._skeletons)


def test_khc_run_initialises_hp_on_demand(world, run_khc, monkeypatch) -> None:
    """``khc run`` never builds every group's skeleton; its summary's ``init_time_s`` is what
    the request's preparation took."""
    import khc.run.planners as planners

    def refuse(h):
        raise AssertionError("khc run prepared every sibling group")
    monkeypatch.setattr(planners, "prepare_requests", refuse)
    _, path = world
    code, out, _ = run_khc("run", str(path), "--goal", "C2", "--start", "C1", "--max-steps",
                           "1", "--format", "json")
    assert code == 0
    summary = json.loads(out)
    assert summary["success_ratio"] == 1.0 and summary["init_time_s"] > 0


def _loop_graph(model) -> sp.csr_array:
    """The per-state loop most_likely_graph replaced, as the reference."""
    rows, cols = [], []
    for t in model.T:
        m = sp.csr_array(t)
        for s in range(model.n_states):
            lo, hi = m.indptr[s], m.indptr[s + 1]
            if hi > lo:
                j = int(m.indices[lo + int(np.argmax(m.data[lo:hi]))])
                if j != s:
                    rows.append(s)
                    cols.append(j)
    n = model.n_states
    return sp.csr_array((np.ones(len(rows)), (rows, cols)), shape=(n, n))


class _Model:
    def __init__(self, T) -> None:
        self.T = T
        self.n_states = T[0].shape[0]


@pytest.mark.parametrize("seed", range(8))
def test_most_likely_graph_is_the_loops(seed: int) -> None:
    """Ties (the first stored maximum wins, as np.argmax), empty rows, self-loops as the
    most likely successor (no edge), dense input."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 30))
    T = []
    for _ in range(int(rng.integers(1, 4))):
        dense = np.where(rng.random((n, n)) < 0.2, rng.integers(1, 4, (n, n)) / 4.0, 0.0)
        dense[rng.random(n) < 0.2] = 0.0                   # some states without successors
        T.append(sp.csr_array(dense) if rng.random() < 0.7 else dense)
    model = _Model(T)
    got, want = most_likely_graph(model), _loop_graph(model)
    got.sort_indices()
    want.sort_indices()
    assert got.shape == want.shape
    np.testing.assert_array_equal(got.indptr, want.indptr)
    np.testing.assert_array_equal(got.indices, want.indices)


def test_the_filters_observation_column_is_zs(world) -> None:
    """The column the filter reads from its csc copy is ``Z[a][:, o]``, for every action and
    observation."""
    h, _ = world
    run = planner("hp", h, on_demand=True)(h, 0)
    m = h.bottom.model
    for a in range(m.n_actions):
        for o in range(len(m.observations)):
            want = m.Z[a][:, [o]]
            want = want.toarray().ravel() if hasattr(want, "toarray") else \
                np.asarray(want).ravel()
            assert run._filter.column(a, o).tobytes() == want.astype(np.float64).tobytes()


class _Draw:
    """A generator whose draws are given (to reach the rounding edge of the total)."""

    def __init__(self, *values: float) -> None:
        self.values = list(values)

    def random(self) -> float:
        return self.values.pop(0)


@pytest.mark.parametrize("seed", range(6))
def test_sample_row_is_sample_index_of_the_dense_row(seed: int) -> None:
    """The simulator's draw from a csr row's stored entries is sample_index's from the dense
    row, for the same generator state: over many draws, rows with zeros between entries,
    empty rows, explicit zeros, a non-canonical matrix (duplicates: the dense path) and a draw
    at the total's rounding edge (sample_index's last index, even where it has no mass)."""
    from khc.run.env import _row, sample_row
    from khc.solvers.belief import sample_index

    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 40))
    dense = np.where(rng.random((n, n)) < 0.3, rng.random((n, n)), 0.0)
    dense[rng.random(n) < 0.2] = 0.0
    m = sp.csr_array(dense)
    m.data[rng.random(len(m.data)) < 0.1] = 0.0          # explicit zeros, still stored
    assert m.has_canonical_format
    dup = sp.csr_array((np.r_[m.data, 0.25], np.r_[m.indices, 0],
                        np.r_[m.indptr[:-1], m.indptr[-1] + 1]), shape=m.shape)
    for mat in (m, dup, dense):
        for i in range(n):
            a, b = np.random.default_rng(seed * 100 + i), np.random.default_rng(seed * 100 + i)
            for _ in range(20):
                assert sample_row(a, mat, i) == sample_index(b, _row(mat, i))
    edge = np.nextafter(1.0, 0.0)
    for i in range(n):
        assert sample_row(_Draw(edge), m, i) == sample_index(_Draw(edge), _row(m, i))


def test_external_replies_are_checked_against_the_names(p12) -> None:
    """An external environment's reply names an observation (and a state) of the model; the
    check reads sets built once, and refuses what is not one, a non-string included."""
    import io

    from khc.errors import InputError
    from khc.run.env import JsonLinesEnvironment

    h, _ = p12
    model = h.bottom.model
    for reply, ok in (('{"observation": "C3", "state": "C3"}', True),
                      ('{"observation": "C99"}', False), ('{"observation": 3}', False),
                      ('{"observation": ["C3"]}', False),
                      ('{"observation": "C3", "state": "C99"}', False),
                      ('{"observation": "C3", "state": {"C3": 1}}', False)):
        env = JsonLinesEnvironment(io.StringIO(reply + "\n"), io.StringIO(), model)
        if ok:
            assert env.step(model.actions[0]) == "C3" and env.state == "C3"
        else:
            with pytest.raises(InputError, match="unknown"):
                env.step(model.actions[0])


@pytest.fixture(scope="module")
def p12(compiled_artefact):
    return compiled_artefact(ROOT / "examples" / "paper12.kh")


def test_string_observations_and_belief_files_read_by_name(p12, tmp_path, run_khc) -> None:
    """observe() takes an observation's name (an index of the names, built at the first);
    a belief file's states are looked up by name; unknown names are refused as before."""
    from khc.errors import UsageError

    h, path = p12
    by_name, by_index = _plan_c12(h), _plan_c12(h)
    model = h.bottom.model
    while not by_name.done:
        a, b = by_name.act(), by_index.act()
        assert a == b
        o = model.observations[(model.actions.index(a) * 5 + by_name.steps) % 12]
        by_name.observe(o)
        by_index.observe(model.observations.index(o))
        assert by_name.bottom_belief.tobytes() == by_index.bottom_belief.tobytes()
    again = _plan_c12(h)
    again.act()
    with pytest.raises(UsageError, match="unknown observation 'C13'"):
        again.observe("C13")
    belief = tmp_path / "b.json"
    belief.write_text(json.dumps({"C1": 1, "C3": 3}), encoding="utf-8")
    code, out, _ = run_khc("run", str(path), "--goal", "C12", "--start", "C1", "--belief",
                           str(belief), "--format", "json")
    assert code in (0, 1) and json.loads(out)["episodes"] == 1
    belief.write_text(json.dumps({"C1": 1, "C13": 3}), encoding="utf-8")
    code, _, err = run_khc("run", str(path), "--goal", "C12", "--start", "C1", "--belief",
                           str(belief))
    assert code != 0 and "unknown state 'C13' in the belief" in err


def _plan_c12(h):
    import khc

    return khc.plan(h, "C12", start="C1", max_steps=15)
