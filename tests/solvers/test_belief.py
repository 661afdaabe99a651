"""The Bayes filter and the seeded simulator."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from khc.errors import UsageError
from khc.pomdp.model import POMDP
from khc.solvers.belief import BeliefUpdater, Simulator, evaluate
from khc.solvers.policy import AlphaPolicy

from .conftest import load, tiger


def test_tiger_update_by_hand():
    m = tiger()
    f = BeliefUpdater(m)
    b, p = f.update(m.start, 0, 0)
    assert p == pytest.approx(0.5)
    assert b == pytest.approx([0.85, 0.15])
    b2, p2 = f.update(b, 0, 0)
    assert p2 == pytest.approx(0.85 * 0.85 + 0.15 * 0.15)
    assert b2[0] == pytest.approx(0.85**2 / (0.85**2 + 0.15**2))
    assert f.observation_probs(b, 1).sum() == pytest.approx(1.0)


def test_impossible_observation_is_a_usage_error():
    m = tiger()
    z = [np.array([[1.0, 0.0], [1.0, 0.0]])] * 3
    m2 = POMDP(m.states, m.actions, m.observations, m.T, tuple(z), m.R, m.discount, m.start)
    with pytest.raises(UsageError):
        BeliefUpdater(m2).update(m2.start, 0, 1)


def test_sparse_and_dense_agree():
    m = load("4x3.95.POMDP")
    ms = POMDP(m.states, m.actions, m.observations, tuple(sp.csr_array(t) for t in m.T),
               tuple(sp.csr_array(z) for z in m.Z), m.R, m.discount, m.start)
    b = m.start
    for a, o in [(0, 0), (1, 1), (2, 0)]:
        try:
            d, pd = BeliefUpdater(m).update(b, a, o)
        except UsageError:
            continue
        s, ps = BeliefUpdater(ms).update(b, a, o)
        assert d == pytest.approx(s) and pd == pytest.approx(ps)
        b = d


def test_simulator_is_seeded():
    m = tiger()
    pol = AlphaPolicy(np.array([[-1.0, -1.0]]), np.array([0]))
    a = [Simulator(m, 7).episode(pol, 20) for _ in range(1)]
    b = [Simulator(m, 7).episode(pol, 20) for _ in range(1)]
    assert a == b
    ev1 = evaluate(m, pol, episodes=50, horizon=30, seed=1)
    ev2 = evaluate(m, pol, episodes=50, horizon=30, seed=1)
    assert ev1 == ev2
    # always listening: exactly -sum_t 0.95^t
    assert ev1.mean == pytest.approx(-(1 - 0.95**30) / 0.05)
