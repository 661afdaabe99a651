"""khc.pomdp.model: what a model keeps when it travels to a worker process."""

from __future__ import annotations

import pickle

import numpy as np
import scipy.sparse as sp

from khc.pomdp.model import POMDP, from_dense


def _dense(rng, A=3, S=4, O=2) -> POMDP:
    T = rng.random((A, S, S))
    T /= T.sum(axis=2, keepdims=True)
    Z = rng.random((A, S, O))
    Z /= Z.sum(axis=2, keepdims=True)
    return from_dense([f"s{i}" for i in range(S)], [f"a{i}" for i in range(A)],
                      [f"o{i}" for i in range(O)], T, Z, rng.random((A, S, S)), 0.9,
                      meta={"source": "test"})


def test_a_dense_model_pickles_its_stacks_once() -> None:
    """A model built from stacked arrays pickles them once (each matrix, a view of its stack,
    pickled alone would be a copy: twice the bytes to every worker), and comes back with its
    matrices views of its stacks again."""
    m = _dense(np.random.default_rng(0), A=20, S=30, O=10)
    data = pickle.dumps(m, protocol=5)
    raw = sum(m.stack(w).nbytes for w in "TZR")
    assert raw < len(data) < 1.1 * raw
    back = pickle.loads(data)
    for w in "TZR":
        assert back.has_stack(w) and np.array_equal(back.stack(w), m.stack(w))
        assert all(np.shares_memory(x, back.stack(w)) for x in getattr(back, w))
    assert (back.states, back.actions, back.observations, back.discount, back.meta) == \
        (m.states, m.actions, m.observations, m.discount, m.meta)
    assert np.array_equal(back.start, m.start) and back.validate() == []


def test_a_sparse_model_pickles_as_it_is() -> None:
    m0 = _dense(np.random.default_rng(1))
    m = POMDP(m0.states, m0.actions, m0.observations, tuple(sp.csr_array(t) for t in m0.T),
              m0.Z, m0.R, m0.discount, m0.start)
    back = pickle.loads(pickle.dumps(m))
    assert not back.has_stack("T") and back.is_sparse()
    assert all((x != y).nnz == 0 for x, y in zip(back.T, m.T))
    assert np.array_equal(back.stack("Z"), m.stack("Z"))


def test_expected_reward_from_the_stacks_is_the_per_action_sum() -> None:
    """A model built from stacked arrays takes its expected rewards in one product over the
    stacks; a model of the same matrices without stacks, one action at a time: the same numbers,
    in the cost sense too."""
    rng = np.random.default_rng(3)
    m = _dense(rng)
    assert m.has_stack("T") and m.has_stack("R")
    loose = POMDP(m.states, m.actions, m.observations, tuple(np.array(t) for t in m.T),
                  tuple(np.array(z) for z in m.Z), tuple(np.array(r) for r in m.R),
                  m.discount, m.start)
    assert not loose.has_stack("T")
    want = np.array([(np.asarray(m.T[a]) * np.asarray(m.R[a])).sum(axis=1)
                     for a in range(m.n_actions)])
    np.testing.assert_allclose(m.expected_reward(), want, rtol=1e-12)
    np.testing.assert_allclose(loose.expected_reward(), want, rtol=1e-12)
    cost = from_dense(m.states, m.actions, m.observations, m.stack("T"), m.stack("Z"),
                      m.stack("R"), m.discount, m.start, values="cost")
    np.testing.assert_allclose(cost.expected_reward(), -want, rtol=1e-12)
