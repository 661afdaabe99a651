"""The dense backend's compiled loops (:mod:`khc.solvers._sweeps`): their solves against the
numpy path's, sarsop's and the reference values; each loop against its numpy counterpart;
the hand-over from the small-set solve; who runs them (planners) and who never does (a
compile); and what happens without numba."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from khc.pomdp import cassandra
from khc.solvers import dense, get
from khc.solvers.result import Settings

from .conftest import NO_LIMIT, PRECISION, REFERENCE, load, tiger
from .test_dense import HARD, LOCAL, ROUNDING, SARSOP, _grid_like

loops = dense._kernels()
ROOT = Path(__file__).resolve().parents[2]

#: the solves need numba (as plain Python the loops take seconds a model); the loop-by-loop
#: tests below run either way
needs_numba = pytest.mark.skipif(not loops.COMPILED, reason="numba is not installed")


def _both(model, settings):
    return (get("dense").solve(model, settings),
            get("dense", compiled=True).solve(model, settings))


@needs_numba
@pytest.mark.parametrize("path", LOCAL, ids=os.path.basename)
def test_compiled_solves_of_the_local_pomdps_match_sarsop_and_numpy(path):
    """As ``test_local_pomdps_match_sarsop``, and within the precision of the numpy path."""
    ref = SARSOP[os.path.basename(path)]
    a, b = _both(cassandra.read(path), Settings(precision=5.0, time_limit=NO_LIMIT))
    assert b.lower >= ref["lower"] - 0.01 * abs(ref["lower"])
    assert b.lower <= ref["upper"] + 1e-3
    assert b.lower <= b.upper + 1e-9
    assert b.status in ("converged", "precision_reached")
    assert abs(a.lower - b.lower) <= 5.0
    assert b.upper == pytest.approx(a.upper, rel=1e-9, abs=1e-9)


@needs_numba
@pytest.mark.parametrize("name", sorted(REFERENCE))
def test_compiled_solves_bracket_the_reference(name):
    """The public models (most of them grow their belief sets far past the small ones, so
    the small-set solve hands over to the loops of the large sets)."""
    lo, up = REFERENCE[name]
    r = get("dense", compiled=True).solve(load(name), Settings(time_limit=NO_LIMIT,
                                                              precision=1e-4))
    assert r.lower <= up + ROUNDING
    assert r.lower >= lo - PRECISION - ROUNDING
    assert r.upper is not None and r.upper >= lo - ROUNDING


@needs_numba
@pytest.mark.parametrize("path", HARD[:3], ids=os.path.basename)
def test_compiled_solves_are_deterministic(path):
    m = cassandra.read(path)
    s = Settings(precision=5.0, time_limit=10.0)
    a, b = (get("dense", compiled=True).solve(m, s) for _ in range(2))
    assert a.policy.alphas.tobytes() == b.policy.alphas.tobytes()
    assert a.policy.actions.tolist() == b.policy.actions.tolist()


@needs_numba
def test_the_small_solve_hands_a_growing_set_over(monkeypatch):
    """With small sets of at most 4 points, Tiger's solve starts in one compiled call and goes
    on in the loop of the large sets once its set grows: the same bounds, within the
    precision, as one call all along and as the numpy path."""
    codes = []
    small = loops.solve_small

    def spy(*args):
        out = small(*args)
        codes.append(out[0])
        return out

    monkeypatch.setattr(loops, "solve_small", spy)
    s = Settings(precision=1e-3, time_limit=5.0)
    whole = get("dense", compiled=True).solve(tiger(), s)
    monkeypatch.setattr(dense, "COMPILED_SMALL", 4)
    handed = get("dense", compiled=True).solve(tiger(), s)
    assert codes[0] != loops.CONTINUE and codes[1] == loops.CONTINUE
    numpy_ = get("dense").solve(tiger(), s)
    for r in (whole, handed):
        assert r.lower == pytest.approx(numpy_.lower, abs=1e-3)
        assert r.lower <= r.upper + 1e-9 and r.status == numpy_.status
    assert handed.beliefs > 4


@needs_numba
def test_the_iteration_and_time_limits_of_the_small_solve():
    m = cassandra.read(LOCAL[0])
    a, b = _both(m, Settings(max_iterations=1))
    assert a.status == b.status == "iteration_limit" and a.iterations == b.iterations == 1
    assert b.lower == pytest.approx(a.lower, rel=1e-9, abs=1e-9)
    r = get("dense", compiled=True).solve(m, Settings(time_limit=1e-6))
    assert r.status == "time_limit" and r.iterations >= 1 and r.lower <= r.upper + 1e-9


@needs_numba
def test_the_progress_of_a_small_solve_is_reported():
    seen = []
    r = get("dense", compiled=True).solve(cassandra.read(LOCAL[0]), Settings(precision=5.0),
                                          seen.append)
    assert seen and list(r.history) == seen
    assert [p.lower for p in seen] == sorted(p.lower for p in seen)
    assert seen[-1].lower == pytest.approx(r.lower) and seen[-1].beliefs == r.beliefs


# -- each loop against its numpy counterpart (plain Python without numba) --------------------
def _dense(path=LOCAL[-1]):
    return dense._Dense(cassandra.read(path))


def _beliefs(d, n=12, seed=0):
    rng = np.random.default_rng(seed)
    return np.ascontiguousarray(np.vstack([np.eye(d.nS)[:4], rng.dirichlet(np.ones(d.nS), n),
                                           rng.dirichlet(np.full(d.nS, 0.2), n)]))


def _prepare(d, B, weights=None):
    T, Z, _, R, _ = d.kernel_arrays()
    keep = np.ones((len(B), d.nA), dtype=bool)
    keep[1::3, 0] = False
    w = dense._key_weights(d.nS) if weights is None else weights
    return keep, loops.prepare(B, keep, T, Z, R, dense.PROB_EPS, 10.0**dense.DECIMALS, w)


@pytest.mark.parametrize("collide", [False, True], ids=["hashed", "every key equal"])
def test_prepare_is_the_numpy_preparation_with_exact_groups(collide):
    """The same reachable triples, probabilities, rewards and successor beliefs as
    ``_Dense.prepare``; each distinct successor once, even when every hash collides."""
    d = _dense()
    B = _beliefs(d)
    weights = np.zeros(d.nS, dtype=np.int64) if collide else None
    keep, (X, inv, na, p_o, q0, BT, J) = _prepare(d, B, weights)
    (c,) = d.prepare(B, keep) if len(B) <= d.chunk else pytest.fail("one chunk expected")
    np.testing.assert_array_equal(na, c.na)
    np.testing.assert_allclose(p_o, c.p_o, rtol=1e-12)
    np.testing.assert_allclose(q0, c.q0, rtol=1e-12)
    np.testing.assert_allclose(BT.reshape(c.BT.shape), c.BT, rtol=1e-12, atol=1e-15)
    rows = c.X if c.inv is None else c.X[c.inv]
    np.testing.assert_allclose(X[inv], rows, rtol=1e-9, atol=1e-12)
    ints = dense._rounded(X)
    assert len(np.unique(ints, axis=0)) == len(X)           # no group twice
    np.testing.assert_array_equal(dense._rounded(X[inv]), dense._rounded(rows))
    reach = J >= 0
    assert reach.sum() == len(na) and (np.sort(J[reach]) == np.arange(len(na))).all()


def test_backup_and_reevaluate_are_the_numpy_ones():
    """The same values, vectors achieving them, and choices (generic vectors: no near-ties)
    as ``_Dense.backup``; re-evaluated with newer vectors, the same vectors as
    ``_Dense.reevaluate``."""
    d = _dense()
    B = _beliefs(d)
    keep, arrays = _prepare(d, B)
    P = d.prepare(B, keep)
    T, _, Zt, R, _ = d.kernel_arrays()
    rng = np.random.default_rng(1)
    for G in (d.blind_lower_bound(), None):
        if G is None:                             # one vector per belief, vector k belief src[k]'s
            V = rng.normal(size=(len(B), d.nS)) * 10.0
            src = rng.permutation(len(B))
            G = np.ascontiguousarray(V[src])
        alpha, act, v = d.backup(P, G)
        alpha2, act2, v2, k = loops.backup(G, *arrays, Zt, T, R, d.gamma)
        np.testing.assert_allclose(v2, v, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(np.einsum("ns,ns->n", alpha2, B), v2, rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(act2, act)
        np.testing.assert_allclose(alpha2, alpha, rtol=1e-9, atol=1e-9)
    newer = alpha + rng.random(alpha.shape)
    np.testing.assert_allclose(loops.reevaluate(newer, src, act2, k, Zt, T, R, d.gamma),
                               d.reevaluate(P, newer, src), rtol=1e-9, atol=1e-9)


def test_bounds_are_the_blind_values_and_the_mdp_q():
    for path in (LOCAL[0], LOCAL[-1], HARD[0]):
        d = _dense(path)
        T, _, _, R, _ = d.kernel_arrays()
        G, Q = loops.bounds(T, R, d.gamma)
        np.testing.assert_allclose(G, d.blind_lower_bound(), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(Q, d.mdp_q(G), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("n", [1, 5, loops.SMALL_SYSTEM + 6])
def test_linear_systems_by_elimination_or_lapack(n):
    rng = np.random.default_rng(n)
    M = rng.normal(size=(n, n))
    M[0, 0] = 0.0                          # a zero pivot: the rows must be exchanged
    b = rng.normal(size=n)
    if n == 1:
        M[0, 0] = 2.0
    np.testing.assert_allclose(loops._solve(M.copy(), b.copy()), np.linalg.solve(M, b),
                               rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("start", [[0.0, 1.0, 0.0], [0.5, 0.5, 0.0], [1 / 3] * 3])
def test_the_first_beliefs_are_numpys(start):
    start = np.array(start)
    B, w = loops._first_beliefs(start, 10.0**dense.DECIMALS)
    B2, w2 = dense._first_beliefs(start)
    np.testing.assert_array_equal(B, B2)
    np.testing.assert_array_equal(w, w2)


def test_merge_is_numpys():
    rng = np.random.default_rng(3)
    B = rng.dirichlet(np.ones(5), 6)
    new = np.vstack([B[2], rng.dirichlet(np.ones(5), 4), B[0]])
    new = np.vstack([new, new[1], new[3]])                  # repeated new rows
    nw = rng.random(len(new))
    w = rng.random(len(B))
    weights = dense._key_weights(5)
    for cap in (100, 9):
        got = loops._merge(B, w, new, nw, cap, 10.0**dense.DECIMALS, weights)
        ref = dense._merge(B, w, new, nw, cap)
        np.testing.assert_array_equal(got[0], ref[0])
        np.testing.assert_array_equal(got[1], ref[1])
    assert loops._merge(B, w, new[:0], nw[:0], 100, 1e9, weights)[0] is B


def test_successors_are_numpys():
    d = _dense()
    B = _beliefs(d)
    rows = np.array([0, 3, 7, 20])
    acts = np.array([0, 1, d.nA - 1, 2])
    T, Z, _, _, _ = d.kernel_arrays()
    w = np.linspace(0.1, 1.0, len(B))
    got = loops._successors(B, w, rows, acts, T, Z, dense.PROB_EPS)
    ref = d.successors(B[rows], w[rows], acts)
    np.testing.assert_allclose(got[0], ref[0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(got[1], ref[1], rtol=1e-12)


def test_fib_is_numpys():
    from khc.solvers.base import Clock

    for path in (LOCAL[-1], HARD[0]):
        d = _dense(path)
        T, Z, _, R, start = d.kernel_arrays()
        Q = d.mdp_q()
        lower = float((Q @ start).max()) - 50.0           # far below: FIB iterates
        up, Qf = d.fib(Q, Clock(60.0), 1e-3, lower, ret_q=True)
        up2, Qf2 = loops._fib(Q, R, T, Z, start, d.gamma, 1e-3, lower, dense.FIB_ITERATIONS,
                              dense.FIB_TOL, float("inf"))
        np.testing.assert_allclose(Qf2, Qf, rtol=1e-9, atol=1e-9)
        assert up2 == pytest.approx(up, rel=1e-12)


def test_distinct_vector_action_pairs_are_numpys():
    rng = np.random.default_rng(5)
    G = rng.normal(size=(6, 4))
    G = np.vstack([G, G[1], G[4], G[1]])
    acts = np.array([0, 1, 2, 0, 1, 2, 1, 0, 2])
    np.testing.assert_array_equal(loops._first_of_each(G, acts), dense._first_of_each(G, acts))


# -- who runs them ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def h12():
    import khc

    return khc.compile_file(ROOT / "examples" / "paper12.kh", cache_dir=False, precision=5.0,
                            simulations=50)


def _forbid(monkeypatch, calls=None):
    """Every compiled loop the solver calls counts its calls in ``calls``, or raises."""
    for name in ("solve_small", "bounds", "prepare", "backup", "reevaluate"):
        real = getattr(loops, name)

        def wrapped(*args, _name=name, _real=real):
            if calls is None:
                raise AssertionError(f"{_name} ran")
            calls.append(_name)
            return _real(*args)
        monkeypatch.setattr(loops, name, wrapped)


def test_a_compile_never_runs_the_compiled_loops(monkeypatch):
    import khc

    _forbid(monkeypatch)
    h = khc.compile_file(ROOT / "examples" / "paper12.kh", cache_dir=False, precision=5.0,
                         simulations=20)
    assert len(h.actions)


def test_every_planner_solves_with_them_where_numba_is(monkeypatch, h12):
    from khc.run.planners import planner

    calls: list[str] = []
    _forbid(monkeypatch, calls)
    for kind in ("hp", "fp", "tlp"):
        calls.clear()
        run = planner(kind, h12)(h12, "C12")
        assert run.policies
        assert bool(calls) == loops.COMPILED, kind


@needs_numba
def test_each_loop_is_compiled_once(h12):
    """Whatever a solve passes (read-only skeleton arrays, an integer precision, the large
    sets' loops), it runs the versions ``load_compiled`` compiled: none is compiled inside a
    solve (~20 s)."""
    from khc.run.planners import planner

    names = ("solve_small", "bounds", "prepare", "backup", "reevaluate")
    get("dense", compiled=True).load_compiled()
    made = {name: list(getattr(loops, name).signatures) for name in names}
    assert all(made.values())
    for kind in ("hp", "tlp"):
        planner(kind, h12)(h12, "C12")
    for model in (cassandra.read(LOCAL[0]), cassandra.read(HARD[0]), _grid_like(60)):
        get("dense", compiled=True).solve(model, Settings(precision=5, time_limit=10))
    assert {name: list(getattr(loops, name).signatures) for name in names} == made


def test_loading_them_once_per_process():
    solver = get("dense", compiled=True)
    solver.load_compiled()
    assert solver.load_compiled() == 0.0
    assert get("dense").load_compiled() == 0.0


def _python(code: str, **env) -> str:
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                         text=True, env={**os.environ, **env}, cwd=ROOT, timeout=600)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_the_loops_as_plain_python_solve_alike():
    """``NUMBA_DISABLE_JIT``: the same functions run as Python (what an install without
    numba runs in these tests)."""
    out = _python("""
        from khc.solvers import get, dense
        from khc.solvers.result import Settings
        from tests.solvers.conftest import tiger
        s = Settings(precision=1e-3)
        a = get("dense").solve(tiger(), s)
        b = get("dense", compiled=True).solve(tiger(), s)
        assert dense._kernels().COMPILED
        print(abs(a.lower - b.lower), b.status == a.status)
        """, NUMBA_DISABLE_JIT="1")
    diff, same = out.split()
    assert float(diff) <= 1e-3 and same == "True"


def test_without_numba_the_solver_runs_numpy():
    out = _python("""
        import sys
        sys.modules["numba"] = None            # as if it were not installed
        from khc.solvers import get, dense
        from tests.solvers.conftest import tiger
        a, b = get("dense").solve(tiger()), get("dense", compiled=True).solve(tiger())
        print(dense._kernels().COMPILED, get("dense", compiled=True).load_compiled(),
              a.policy.alphas.tobytes() == b.policy.alphas.tobytes())
        """)
    assert out.split() == ["False", "0.0", "True"]
