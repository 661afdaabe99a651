"""The dense backend: reference values, khc's local POMDPs against sarsop, determinism, limits."""

from __future__ import annotations

import glob
import json
import os

import numpy as np
import pytest

from khc.pomdp import cassandra
from khc.solvers import get, solve
from khc.solvers.result import Settings

from .conftest import AFTER_LIMIT, NO_LIMIT, PRECISION, REFERENCE, load, tiger

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(__file__)))
LOCAL = sorted(glob.glob(os.path.join(ROOT, "bench", "data", "local", "*.pomdp")))
#: sarsop with a generous budget on the corpus (see the file's "_about").
SARSOP = json.load(open(os.path.join(ROOT, "tests", "data", "local_sarsop.json"),
                        encoding="utf-8"))["models"]
#: The README prints the bounds rounded to 3 decimals (4 for Tiger and mcc): half a unit.
ROUNDING = 5e-4


@pytest.mark.parametrize("name", sorted(REFERENCE))
def test_bounds_bracket_the_reference(name):
    lo, up = REFERENCE[name]
    r = solve(load(name), "dense", Settings(time_limit=NO_LIMIT, precision=1e-4))
    assert r.lower <= up + ROUNDING, "a lower bound above the optimal value"
    assert r.lower >= lo - PRECISION - ROUNDING, f"{r.lower} is more than {PRECISION} below {lo}"
    assert r.upper is not None and r.upper >= lo - ROUNDING
    assert r.lower_is_bound


def test_tiger_by_hand():
    r = solve(tiger(), "dense", Settings(precision=1e-3))
    assert r.lower == pytest.approx(19.3711, abs=2e-3)
    assert r.lower <= r.upper


def test_corpus_is_there():
    assert len(LOCAL) == 30 and {os.path.basename(p) for p in LOCAL} == set(SARSOP)


@pytest.mark.parametrize("path", LOCAL, ids=os.path.basename)
def test_local_pomdps_match_sarsop(path):
    """Within 1% of sarsop's 20 s lower bound, never above its upper bound."""
    ref = SARSOP[os.path.basename(path)]
    r = solve(cassandra.read(path), "dense", Settings(precision=5.0, time_limit=NO_LIMIT))
    assert r.lower >= ref["lower"] - 0.01 * abs(ref["lower"])
    assert r.lower <= ref["upper"] + 1e-3
    assert r.lower <= r.upper + 1e-9
    assert r.status in ("converged", "precision_reached")


@pytest.mark.bench
@pytest.mark.parametrize("path", LOCAL, ids=os.path.basename)
def test_local_pomdps_match_live_sarsop(path):
    """The same against a fresh sarsop run (slow: about 20 s per hard model)."""
    m = cassandra.read(path)
    s = solve(m, "sarsop", Settings(precision=0.5, time_limit=20.0))
    r = solve(m, "dense", Settings(precision=5.0, time_limit=2.0))
    assert r.lower >= s.lower - 0.01 * abs(s.lower)
    assert r.lower <= s.upper + 1e-3


def test_deterministic_whatever_the_seed():
    m = cassandra.read(LOCAL[16])
    a = solve(m, "dense", Settings(precision=5.0, seed=1))
    b = solve(m, "dense", Settings(precision=5.0, seed=2))
    assert a.policy.alphas.tobytes() == b.policy.alphas.tobytes()
    assert a.policy.actions.tolist() == b.policy.actions.tolist()
    assert a.lower == b.lower and a.upper == b.upper


def test_honours_a_tiny_time_limit(ticking):
    """A limit of two looks at the clock: the solve stops at once, with valid bounds."""
    m = cassandra.read(LOCAL[18])  # one of the hard (sigma 1.0, level 3) models
    r = solve(m, "dense", Settings(time_limit=2.0, precision=1e-6))
    assert r.status == "time_limit"
    assert ticking.reads <= 2 + AFTER_LIMIT
    assert r.lower <= r.upper


def test_iteration_limit():
    r = solve(load("4x3.95.POMDP"), "dense", Settings(max_iterations=2, precision=1e-6))
    assert r.iterations == 2 and r.status == "iteration_limit"


def test_supports_says_why_not():
    from khc.pomdp.model import from_dense
    n = 500
    m = from_dense([f"s{i}" for i in range(n)], ["a"], ["o"], np.eye(n)[None], np.ones((1, n, 1)),
                   np.zeros((1, n)), 0.9)
    reason = get("dense").supports(m)
    assert isinstance(reason, str) and "states" in reason


def test_belief_keys_tell_apart_beliefs_a_linear_hash_confuses():
    """The first hash, a sum with structured weights, gave these the same key (same total, same
    first moment, same mass on even states); the backups then shared one successor vector
    between them and the sweeps never settled (the solve ran to its time limit)."""
    from khc.solvers.dense import _belief_keys
    B = np.array([[0.5, 0, 0, 0.5], [0, 0.5, 0.5, 0], [0.25, 0.25, 0.25, 0.25]])
    assert len(set(_belief_keys(B).tolist())) == 3
    assert _belief_keys(B).tolist() == _belief_keys(B.copy()).tolist()


def test_belief_keys_of_distinct_beliefs_differ():
    """Every permutation of a few structured beliefs (halves, quarters, thirds: differences that
    cancel in many sums) and 200,000 random ones get distinct keys, at any width; beliefs that
    round to the same 1e-9 get the same key."""
    import itertools
    from khc.solvers.dense import _belief_keys

    rows = set()
    for base in ([0.5, 0.5, 0, 0, 0, 0], [0.25] * 4 + [0, 0], [1 / 3] * 3 + [0] * 3,
                 [0.5, 0.25, 0.25, 0, 0, 0], [0.4, 0.3, 0.2, 0.1, 0, 0]):
        rows.update(itertools.permutations(base))
    B = np.array(sorted(rows))
    assert len(set(_belief_keys(B).tolist())) == len(B)
    R = np.random.default_rng(5).random((200_000, 9))
    R /= R.sum(axis=1, keepdims=True)
    assert len(set(_belief_keys(R).tolist())) == len(R)
    same = np.rint(R * 1e9) / 1e9                     # other floats, the same to 1e-9
    assert not (same == R).all() and (_belief_keys(same) == _belief_keys(R)).all()
    wide = np.eye(300)[:5]
    assert len(set(_belief_keys(wide).tolist())) == 5


def test_rows_sharing_a_key_are_still_told_apart(monkeypatch):
    """Grouping rows checks them entry by entry: with every key the same (as if they all
    collided) the groups are still exactly the distinct rows."""
    from khc.solvers import dense

    X = np.array([[1, 2], [3, 4], [1, 2], [5, 6], [3, 4]], dtype=np.int64)
    honest = dense._group_rows(X)
    monkeypatch.setattr(dense, "_keys", lambda rows: np.zeros(len(rows), dtype=np.int64))
    for first, inv in (honest, dense._group_rows(X)):
        assert sorted(first.tolist()) == [0, 1, 3]
        assert (X[first[inv]] == X).all() and len(set(inv.tolist())) == 3


def test_groups_of_keys_are_numpys_unique():
    from khc.solvers.dense import _groups

    rng = np.random.default_rng(2)
    for n in (0, 1, 2, 7, 1000):
        keys = rng.integers(-5, 5, size=n) * 7919 if n != 1000 else \
            rng.integers(-2**62, 2**62, size=n)[rng.integers(0, 40, size=n)]
        first, inv = _groups(keys)
        _, f, i = np.unique(keys, return_index=True, return_inverse=True)
        assert first.tolist() == f.tolist() and inv.tolist() == i.reshape(-1).tolist()


HARD = sorted(glob.glob(os.path.join(ROOT, "bench", "data", "hard", "*.pomdp")))


def _solves_with(monkeypatch, path, name, values):
    """One solve of the model at ``path`` (precision 5, 10 s) per value of the dense module's
    constant ``name``."""
    from khc.solvers import dense

    model = cassandra.read(path)
    out = []
    for value in values:
        monkeypatch.setattr(dense, name, value)
        out.append(solve(model, "dense", Settings(precision=5.0, time_limit=10.0)))
    return out


#: Sweeps within which the hard models of the next test settle (they take 21-25).
SETTLED = 60


@pytest.mark.parametrize("path", HARD[4:7], ids=os.path.basename)
def test_hard_models_settle_in_a_few_sweeps_deterministically(path):
    """σ = 1.0 models that used to run to the 2 s limit (sweeps that never settled)."""
    m = cassandra.read(path)
    # settled: in a few tens of sweeps (25 or fewer now), whatever the machine's speed
    s = Settings(precision=5.0, time_limit=NO_LIMIT, max_iterations=SETTLED)
    a = solve(m, "dense", s)
    assert a.status in ("converged", "precision_reached")
    assert a.lower <= a.upper + 1e-9
    b = solve(m, "dense", s)
    assert a.policy.alphas.tobytes() == b.policy.alphas.tobytes()
    assert a.policy.actions.tolist() == b.policy.actions.tolist()


#: the two ways a backup builds the chosen action's vector: every (belief, observation) as one
#: index array (small chunks), or runs of the reachable triples (DIRECT_ENTRIES)
WAYS = {"direct": 10**9, "runs": 0}


@pytest.mark.parametrize("way", WAYS)
@pytest.mark.parametrize("path", LOCAL[:4] + LOCAL[-2:], ids=os.path.basename)
def test_the_batched_backup_is_the_point_backup(path, way, monkeypatch):
    """The dense backup (successors from the reachable observations only, the others weighted
    by Z's row sums) gives every belief the value of the generic point-based backup of
    ``_core.Prepared``, and a vector that achieves that value there, either way."""
    from khc.solvers import dense
    from khc.solvers._core import Prepared
    from khc.solvers.dense import _Dense

    monkeypatch.setattr(dense, "DIRECT_ENTRIES", WAYS[way])
    model = cassandra.read(path)
    d = _Dense(model)
    rng = np.random.default_rng(0)
    B = np.vstack([np.eye(d.nS), rng.dirichlet(np.ones(d.nS), size=20),
                   rng.dirichlet(np.full(d.nS, 0.2), size=20)])
    G = d.blind_lower_bound()
    for _ in range(3):       # against the blind vectors, then against backed-up ones
        alpha, act, v = d.backup(d.prepare(B, np.ones((len(B), d.nA), dtype=bool)), G)
        _, _, ref = Prepared(model).backup(B, G)
        np.testing.assert_allclose(v, ref, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(np.einsum("ns,ns->n", alpha, B), v, rtol=1e-9, atol=1e-9)
        G = np.vstack([G, alpha])



@pytest.mark.parametrize("way", WAYS)
@pytest.mark.parametrize("chunk", [None, 4000], ids=["one chunk", "chunks"])
@pytest.mark.parametrize("path", LOCAL[-2:] + HARD[:1], ids=os.path.basename)
def test_reevaluating_a_backups_choices(path, chunk, way, monkeypatch):
    """``reevaluate`` keeps each belief's action and, per observation, the belief its best
    vector came from: with the backup's own input vectors it gives the backup's vectors bit for
    bit; with newer ones, each belief's vector is R_a + gamma T_a sum_o Z_o * (the newer
    vector of that belief), computed here observation by observation; either way."""
    from khc.solvers import dense

    monkeypatch.setattr(dense, "DIRECT_ENTRIES", WAYS[way])
    if chunk:
        monkeypatch.setattr(dense, "CHUNK_ENTRIES", chunk)
    model = cassandra.read(path)
    d = dense._Dense(model)
    rng = np.random.default_rng(1)
    B = np.vstack([np.eye(d.nS), rng.dirichlet(np.ones(d.nS), size=30)])
    P = d.prepare(B, np.ones((len(B), d.nA), dtype=bool))
    assert chunk is None or len(P) > 1
    V = rng.normal(size=(len(B), d.nS)) * 10.0              # one vector per belief (generic:
    src = rng.permutation(len(B))                           # no near-ties between them)
    G = V[src]                                              # vector k is belief src[k]'s
    alpha, act, _ = d.backup(P, G)                          # choices made against G
    np.testing.assert_array_equal(d.reevaluate(P, V, src), alpha)
    newer = alpha + rng.random(alpha.shape)                 # any vectors, one per belief
    got = d.reevaluate(P, newer, src)
    for n in range(len(B)):
        a = act[n]
        bt = B[n] @ d.T[a]
        W = np.zeros(d.nS)
        for o in range(d.nO):
            p = bt @ d.Z[a, :, o]
            k = (G @ (bt * d.Z[a, :, o] / p)).argmax() if p > 1e-12 else (G @ bt).argmax()
            W += d.Z[a, :, o] * newer[src[k]]
        np.testing.assert_allclose(got[n], d.R[a] + d.gamma * d.T[a] @ W, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("path", LOCAL[-3:] + HARD[:3], ids=os.path.basename)
def test_reevaluation_keeps_the_bounds(path, monkeypatch):
    """Solving with a re-evaluation after every sweep, or with none: both lower bounds are
    below the upper bound, within the precision of each other."""
    results = _solves_with(monkeypatch, path, "REEVALUATE_MIN", (0, 10**9))
    for r in results:
        assert r.lower <= r.upper + 1e-9
    assert abs(results[0].lower - results[1].lower) <= 5.0



@pytest.mark.parametrize("path", LOCAL[:2] + LOCAL[-2:] + HARD[:1], ids=os.path.basename)
def test_both_fib_steps_agree(path):
    """The FIB step as one product per reachable (a, o) and over the nonzeros of Z give the
    same values; the automatic choice takes the one with the smaller arrays (the dense
    matrices would be quadratic in the states per observation)."""
    from khc.solvers import dense

    d = dense._Dense(cassandra.read(path))
    Q = d.mdp_q()
    for _ in range(3):
        a, b = d.fib_operands(dense=True)[1](Q), d.fib_operands(dense=False)[1](Q)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-9)
        Q = np.minimum(d.R + d.gamma * a, Q)
    assert dense._Dense(_grid_like(300)).fib_operands()[0] is False  # 300 states: over Z's nonzeros


def _grid_like(n: int):
    """A 300-state chain whose every state gives one of three observations near it."""
    from khc.pomdp.model import from_dense
    T = np.zeros((2, n, n))
    T[0, np.arange(n), np.minimum(np.arange(n) + 1, n - 1)] = 1.0
    T[1, np.arange(n), np.maximum(np.arange(n) - 1, 0)] = 1.0
    Z = np.zeros((2, n, n))
    for s in range(n):
        near = [o for o in (s - 1, s, s + 1) if 0 <= o < n]
        Z[:, s, near] = 1.0 / len(near)
    R = np.zeros((2, n))
    R[:, n - 1] = 1.0
    return from_dense([f"s{i}" for i in range(n)], ["r", "l"], [f"o{i}" for i in range(n)],
                      T, Z, R, 0.9)

def test_the_first_beliefs_are_the_start_and_the_other_corners():
    from khc.solvers.dense import _first_beliefs

    B, w = _first_beliefs(np.array([0.0, 1.0, 0.0]))
    np.testing.assert_array_equal(B, [[0, 1, 0], [1, 0, 0], [0, 0, 1]])
    np.testing.assert_array_equal(w, [1, 0, 0])
    B, w = _first_beliefs(np.array([0.5, 0.5, 0.0]))
    np.testing.assert_array_equal(B, [[0.5, 0.5, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    np.testing.assert_array_equal(w, [1, 1, 1, 0])


def _same_policy(a, b) -> None:
    np.testing.assert_array_equal(a.policy.alphas, b.policy.alphas)
    np.testing.assert_array_equal(a.policy.actions, b.policy.actions)
    assert a.iterations == b.iterations


@pytest.mark.parametrize("path", LOCAL[-3:], ids=os.path.basename)
def test_keeping_repeated_vectors_between_sweeps_changes_no_policy(path, monkeypatch):
    from khc.solvers import dense

    # the default, then deduplicating after every sweep
    kept, deduped = _solves_with(monkeypatch, path, "DEDUP_AFTER", (dense.DEDUP_AFTER, 0))
    _same_policy(kept, deduped)


@pytest.mark.parametrize("path", LOCAL[-3:], ids=os.path.basename)
def test_deduplicating_successors_or_not_changes_no_policy(path, monkeypatch):
    """Small chunks keep repeated successor beliefs (a repeated row gets the same values and
    the same best vector): the same vectors as deduplicating every chunk, and as never doing it."""
    from khc.solvers import dense

    results = _solves_with(monkeypatch, path, "DEDUP_SUCCESSORS",
                           (dense.DEDUP_SUCCESSORS, 0, 10**9))
    for r in results[1:]:
        _same_policy(results[0], r)


def test_the_best_vectors_in_blocks_of_rows_are_those_of_the_whole_product(monkeypatch):
    """Searched in blocks of rows (a product too large for the cache), every row's best vector
    is that of the whole product, ties (repeated vectors) included, and its value the same to
    the last bits: BLAS may sum a block's product in another order than the whole one's (a
    7-row block differed from the 1000-row product in the last bit on this machine's CPU)."""
    from khc.solvers import dense

    rng = np.random.default_rng(3)
    X = rng.random((1000, 12))
    G = rng.random((90, 12))
    G[45:] = G[:45]                        # every best vector has a twin: the first one wins
    GT = np.ascontiguousarray(G.T)
    rows = np.arange(len(X))
    vals = X @ GT
    for entries in (7 * 90 + 5, 1, 10**9):     # 7-row blocks, 2-row blocks, the whole product
        monkeypatch.setattr(dense, "BLOCK_ENTRIES", entries)
        ku, best = dense._best_vectors(X, GT, rows)
        assert (ku == vals.argmax(axis=1)).all() and (ku < 45).all()
        # a block's product is the same sums, but BLAS may tile blocks of other heights
        # differently (OpenBLAS does on some processors): the values agree to the last bits
        np.testing.assert_array_max_ulp(best, vals[rows, ku], maxulp=4)


@pytest.mark.parametrize("path", [p for p in LOCAL if "s1.0-L3" in p], ids=os.path.basename)
def test_searching_the_best_vectors_in_blocks_or_not_changes_no_policy(path, monkeypatch):
    """The default blocks, blocks of 2 rows, and the whole product: the same vectors (the sigma
    1.0 sections' models, whose late belief sets are searched in blocks by default)."""
    from khc.solvers import dense

    results = _solves_with(monkeypatch, path, "BLOCK_ENTRIES", (dense.BLOCK_ENTRIES, 1, 10**9))
    for r in results[1:]:
        _same_policy(results[0], r)


@pytest.mark.parametrize("path", LOCAL[-3:], ids=os.path.basename)
def test_both_ways_of_a_backup_solve_alike(path, monkeypatch):
    """Solving with every chunk's vectors built the direct way or by runs: the same bounds
    (up to round-off in the last digits), the same number of sweeps."""
    a, b = _solves_with(monkeypatch, path, "DIRECT_ENTRIES", WAYS.values())
    assert a.lower == pytest.approx(b.lower, rel=1e-9)
    assert a.upper == pytest.approx(b.upper, rel=1e-9)
    assert a.iterations == b.iterations


def test_distinct_vectors_by_dict_or_by_sorting(monkeypatch):
    """A few vectors are deduplicated with a dict of their bytes, more by sorting them: the
    same first appearances (an equal vector with another action is another pair; -0.0 and 0.0
    are told apart, as bytes are)."""
    from khc.solvers import dense

    rng = np.random.default_rng(3)
    base = rng.normal(size=(6, 4))
    base[2, 1] = -0.0
    G = base[rng.integers(0, 6, size=20)]
    G[7, 1] = 0.0
    acts = rng.integers(0, 2, size=20)
    got = []
    for few in (10**6, 0):
        monkeypatch.setattr(dense, "FEW_VECTORS", few)
        got.append(dense._first_of_each(G, acts).tolist())
    assert got[0] == got[1]
    seen, expected = set(), []
    for i in range(20):
        key = (G[i].tobytes(), int(acts[i]))
        if key not in seen:
            seen.add(key)
            expected.append(i)
    assert got[0] == expected


def test_one_linear_system_by_lapack():
    from khc.solvers.dense import _solve_system

    rng = np.random.default_rng(4)
    M = np.eye(7) - 0.9 * rng.dirichlet(np.ones(7), size=7)
    b = rng.normal(size=7)
    np.testing.assert_allclose(_solve_system(M, b), np.linalg.solve(M, b), rtol=1e-12)
    with pytest.raises(np.linalg.LinAlgError):
        _solve_system(np.zeros((3, 3)), np.ones(3))


def test_loose_sweeps_that_reach_the_precision_end_the_solve():
    """Where the sweeps of the first belief set already change no value by more than the
    precision's tolerance and the set does not grow, the solve ends there: a one-state model's
    first sweep is exact, and it is the only one. (Two actions with different rewards: a
    model whose rewards are all equal is answered without a search, docs/solvers.md.)"""
    from khc.pomdp.model import from_dense

    m = from_dense(["s"], ["a", "b"], ["o"], np.ones((2, 1, 1)), np.ones((2, 1, 1)),
                   np.array([[1.0], [0.5]]), 0.9)
    r = solve(m, "dense", Settings(precision=1e-3))
    assert r.iterations == 1
    assert r.lower == pytest.approx(10.0) and r.upper == pytest.approx(10.0)


@pytest.mark.parametrize("path", LOCAL[:3] + LOCAL[-3:], ids=os.path.basename)
def test_policy_iteration_from_the_blind_vectors_finds_the_same_q(path):
    """Started from the policy greedy with respect to the blind lower bound, policy iteration
    ends at the same optimal Q function as from the reward-greedy policy."""
    from khc.solvers.dense import _Dense

    d = _Dense(cassandra.read(path))
    np.testing.assert_allclose(d.mdp_q(d.blind_lower_bound()), d.mdp_q(), rtol=1e-10,
                               atol=1e-8)


@pytest.mark.parametrize("path", LOCAL[:3] + LOCAL[-3:], ids=os.path.basename)
def test_pruning_actions_or_not_changes_no_policy(path, monkeypatch):
    """Leaving out the actions whose upper bound is below a belief's lower bound (every belief
    set, or none): the same vectors, the same sweeps."""
    _same_policy(*_solves_with(monkeypatch, path, "PRUNE_MIN", (0, 10**9)))


@pytest.mark.parametrize("repeat", [False, True], ids=["all distinct", "some repeated"])
def test_a_sweeps_distinct_vectors_and_their_beliefs(repeat):
    """Past DEDUP_AFTER vectors a sweep's set keeps the first of each distinct (vector, action)
    and says which belief each one is from, whether or not any repeats."""
    from khc.solvers import dense

    n = dense.DEDUP_AFTER + 10
    G = np.random.default_rng(5).normal(size=(n, 4))
    acts = np.arange(n) % 3
    if repeat:
        G[7], acts[7] = G[2], acts[2]
    kept, kept_acts, src = dense._distinct(G, acts)
    expected = [i for i in range(n) if not (repeat and i == 7)]
    assert src.tolist() == expected
    np.testing.assert_array_equal(kept, G[expected])
    np.testing.assert_array_equal(kept_acts, acts[expected])
