"""Degenerate models, time limits, determinism and the registry."""

from __future__ import annotations


import numpy as np
import pytest

from khc.errors import UsageError
from khc.pomdp.model import from_dense
from khc.solvers import available, base, get, solve
from khc.solvers.result import Settings

from .conftest import AFTER_LIMIT, NO_LIMIT, load, tiger

ALL = ("sarsop", "perseus", "pbvi", "fib", "qmdp", "dense")
BOUNDED = ("sarsop", "perseus", "pbvi", "dense")


@pytest.mark.parametrize("solver", ALL)
def test_discount_zero_is_the_immediate_reward(solver):
    m = tiger(discount=0.0)
    best = float((m.expected_reward() @ m.start).max())  # listen: -1
    r = solve(m, solver, Settings(time_limit=NO_LIMIT))
    assert r.lower == pytest.approx(best)
    if r.upper is not None:
        assert r.upper == pytest.approx(best)


@pytest.mark.parametrize("solver", ALL)
def test_discount_one_without_horizon_is_a_clear_error(solver, monkeypatch):
    m = tiger(discount=1.0)
    reason = get(solver).supports(m)
    assert isinstance(reason, str) and "horizon" in reason
    with pytest.raises(UsageError, match="horizon"):
        solve(m, solver, Settings(time_limit=2))
    # refused at once: before the solve's clock starts, so nothing of the budget is spent
    monkeypatch.setattr(base, "Clock", _no_clock)
    with pytest.raises(UsageError, match="horizon"):
        solve(m, solver, Settings(time_limit=2))


def _no_clock(*args, **kwargs):
    raise AssertionError("the solve started its clock")


@pytest.mark.parametrize("solver", ["pbvi", "qmdp", "fib"])
def test_discount_one_with_a_horizon(solver):
    m = tiger(discount=1.0)
    r = solve(m, solver, Settings(time_limit=NO_LIMIT, horizon=1))
    assert r.lower == pytest.approx(-1.0)  # one step: listen
    r2 = solve(m, solver, Settings(time_limit=NO_LIMIT, horizon=2))
    if solver == "pbvi":  # two steps: listen, then open on the heard side: -1 + 0.85*10 - 0.15*100
        assert r2.lower == pytest.approx(-2.0)
    else:
        assert r2.upper >= -2.0


@pytest.mark.parametrize("solver", ["sarsop", "perseus"])
def test_discount_one_with_horizon_is_refused_by_discounted_solvers(solver):
    with pytest.raises(UsageError):
        solve(tiger(discount=1.0), solver, Settings(horizon=3))


def _single(reward: float, discount: float):
    return from_dense(["s"], ["a", "b"], ["o"], np.ones((2, 1, 1)), np.ones((2, 1, 1)),
                      np.array([[reward], [reward - 1.0]]), discount)


@pytest.mark.parametrize("solver", ALL)
def test_single_state(solver):
    r = solve(_single(1.0, 0.9), solver, Settings(time_limit=NO_LIMIT))
    assert r.lower == pytest.approx(10.0, abs=1e-3)
    assert r.upper is None or r.upper == pytest.approx(10.0, abs=1e-3)


@pytest.mark.parametrize("solver", ALL)
def test_absorbing_loop(solver):
    # s0 --a--> goal (+5 on the way), goal loops forever with reward 0; b stays in s0 with -1
    T = np.array([[[0, 1], [0, 1]], [[1, 0], [0, 1]]], dtype=float)
    Z = np.ones((2, 2, 1))
    R = np.array([[5.0, 0.0], [-1.0, 0.0]])
    m = from_dense(["s0", "goal"], ["a", "b"], ["o"], T, Z, R, 0.95, start=np.array([1.0, 0.0]))
    r = solve(m, solver, Settings(time_limit=NO_LIMIT))
    assert r.lower == pytest.approx(5.0, abs=1e-3)


@pytest.mark.parametrize("looks", [10, 40])
@pytest.mark.parametrize("solver", BOUNDED)
def test_time_limit_is_honoured(solver, looks, ticking):
    m = load("Hallway2.pomdp")
    r = solve(m, solver, Settings(time_limit=float(looks), precision=1e-9))
    assert r.status == "time_limit"
    assert r.iterations >= 1
    assert looks <= ticking.reads <= looks + AFTER_LIMIT
    assert r.time_s <= looks + AFTER_LIMIT


@pytest.mark.parametrize("looks", [10, 40])
def test_fib_time_limit_on_a_large_model(looks, ticking):
    r = solve(load("TagAvoid.pomdp"), "fib", Settings(time_limit=float(looks), precision=1e-12))
    assert r.status == "time_limit"
    assert looks <= ticking.reads <= looks + AFTER_LIMIT
    assert r.upper is not None


@pytest.mark.parametrize("solver", BOUNDED)
def test_same_seed_same_policy(solver):
    m = load("4x3.95.POMDP")
    s = Settings(time_limit=NO_LIMIT, max_iterations=4, seed=5, belief_points=200)
    a, b = solve(m, solver, s), solve(m, solver, s)
    assert a.status == "iteration_limit" or a.status == b.status
    assert a.policy.alphas.tobytes() == b.policy.alphas.tobytes()
    assert a.policy.actions.tolist() == b.policy.actions.tolist()


def test_registry():
    assert set(available()) == set(ALL)
    with pytest.raises(UsageError, match="unknown solver"):
        get("nope")
    with pytest.raises(UsageError):
        Settings(time_limit=0)


def test_result_records_its_settings():
    s = Settings(time_limit=NO_LIMIT, precision=0.01, seed=9)
    r = solve(tiger(), "sarsop", s)
    assert r.settings == s and r.discount == 0.95
    assert r.status == "precision_reached" and r.gap <= 0.01
    d = r.summary()
    assert d["settings"]["seed"] == 9 and d["alphas"] == len(r.policy)


def _constant_reward_model(r: float, discount: float = 0.95):
    """Tiger's dynamics with every reward ``r``."""
    m = tiger(discount)
    return from_dense(m.states, m.actions, m.observations, np.stack([np.asarray(t) for t in m.T]),
                      np.stack([np.asarray(z) for z in m.Z]), np.full((3, 2), r), discount)


def _no_search(*args, **kwargs):
    raise AssertionError("the solver prepared the model for a search")


@pytest.mark.parametrize("solver", ALL)
@pytest.mark.parametrize("r", [0.0, -1.0, 2.5])
def test_a_constant_reward_model_is_answered_in_closed_form(solver, r, monkeypatch):
    """Every policy earns r a step, so the value is r / (1 - gamma) everywhere: each solver
    answers with one constant vector, lower = upper, without preparing a search."""
    monkeypatch.setattr(base.Solver, "prepare", _no_search)
    res = solve(_constant_reward_model(r), solver, Settings(time_limit=NO_LIMIT))
    assert res.lower == res.upper == pytest.approx(r / (1 - 0.95), rel=1e-12)
    assert res.status == "converged" and res.iterations == 0 and res.lower_is_bound
    assert len(res.policy) == 1
    np.testing.assert_allclose(res.policy.alphas, r / (1 - 0.95), rtol=1e-12)


def test_constant_reward_at_discount_one_is_r_times_the_horizon(monkeypatch):
    monkeypatch.setattr(base.Solver, "prepare", _no_search)
    res = solve(_constant_reward_model(-1.0, 1.0), "pbvi", Settings(time_limit=NO_LIMIT,
                                                                      horizon=7))
    assert res.lower == res.upper == -7.0
    with pytest.raises(UsageError, match="horizon"):   # still refused without a horizon
        solve(_constant_reward_model(-1.0, 1.0), "pbvi", Settings(time_limit=NO_LIMIT))


def test_the_closed_form_agrees_with_a_search():
    """What the shortcut answers is what a search converges to (the search run with the
    shortcut bypassed) on a constant-reward model."""
    m = _constant_reward_model(-1.0)
    fast = solve(m, "sarsop", Settings(time_limit=NO_LIMIT))
    searched = get("sarsop")
    prep = searched.prepare(m)
    slow = searched._solve(m, prep, Settings(time_limit=NO_LIMIT, precision=1e-6),
                           base.Clock(NO_LIMIT), lambda p: None)
    assert slow.lower == pytest.approx(fast.lower, abs=1e-5)
    assert slow.upper == pytest.approx(fast.upper, abs=1e-5)


def test_rewards_that_differ_or_rows_off_one_are_searched():
    assert base.constant_reward(tiger()) is None
    assert base.constant_reward(_constant_reward_model(0.0)) == 0.0
    assert base.constant_reward(_constant_reward_model(3.0)) == 3.0
    m = _constant_reward_model(3.0)
    T = np.stack([np.asarray(t) for t in m.T])
    T[0, 0] = [1.0 - 4e-6, 0.0]                     # within the readers' 1e-5, not exact
    off = from_dense(m.states, m.actions, m.observations, T,
                     np.stack([np.asarray(z) for z in m.Z]), np.full((3, 2), 3.0), 0.95)
    assert base.constant_reward(off) is None
    zero = from_dense(m.states, m.actions, m.observations, T,
                      np.stack([np.asarray(z) for z in m.Z]), np.zeros((3, 2)), 0.95)
    assert base.constant_reward(zero) == 0.0        # 0 is the value whatever the rows sum to
