"""Helpers shared by the point-based backends: belief sampling, pruning, the initial bound."""

from __future__ import annotations

import numpy as np

from khc.solvers._core import Prepared
from khc.solvers.base import finite_blind


def initial_lower(prep: Prepared, horizon: int | None) -> tuple[np.ndarray, np.ndarray]:
    """The blind-policy vectors (one per action; exact for ``gamma < 1``) and their actions."""
    G = finite_blind(prep, horizon) if prep.gamma >= 1.0 else prep.blind_lower_bound()
    return G, np.arange(prep.nA)


def prune_at(G: np.ndarray, acts: np.ndarray, B) -> tuple[np.ndarray, np.ndarray]:
    """Keep only the vectors that are maximal at some belief of ``B`` (dense or CSR rows;
    order preserved)."""
    if G.shape[0] <= 1:
        return G, acts
    keep = np.unique(np.asarray(B @ G.T).argmax(axis=1))
    return G[keep], acts[keep]


def step_belief(prep: Prepared, rng: np.random.Generator, b: np.ndarray, a: int
                ) -> np.ndarray | None:
    """Sample ``s ~ b``, ``s2 ~ T(s, a)``, ``o ~ Z(s2, a)`` and return ``b`` updated by ``(a, o)``."""
    bt = prep.predict(b[None, :], a)[0]
    P = bt[:, None] * prep.Z[a]
    po = P.sum(axis=0)
    tot = po.sum()
    if tot <= 0:
        return None
    o = int(rng.choice(prep.nO, p=po / tot))
    return P[:, o] / po[o]


def random_walk_beliefs(prep: Prepared, rng: np.random.Generator, n: int, *,
                        episode: int, deadline: float, clock_now,
                        seen: set[bytes] | None = None) -> np.ndarray:
    """Up to ``n`` distinct beliefs reached from the start by random actions (Perseus's set).

    Walks restart from the start belief every ``episode`` steps; duplicates (to 1e-9) are dropped,
    also against the keys in ``seen`` (updated in place), so a set can be grown by later calls.
    """
    if seen is None:
        seen = set()
    out = []
    if _key(prep.start) not in seen:
        out.append(prep.start)
        seen.add(_key(prep.start))
    b = prep.start
    steps = 0
    tries = stale = 0
    while len(out) < n and stale < 2000:  # 2000 steps without a new belief: the set is closed
        tries += 1
        stale += 1
        if steps >= episode:
            b, steps = prep.start, 0
        nb = step_belief(prep, rng, b, int(rng.integers(prep.nA)))
        steps += 1
        if nb is None:
            b, steps = prep.start, 0
            continue
        b = nb
        k = _key(b)
        if k not in seen:
            seen.add(k)
            out.append(b)
            stale = 0
        if (tries & 63) == 0 and clock_now() >= deadline:
            break
    return np.array(out).reshape(len(out), prep.nS)


def _key(b: np.ndarray) -> bytes:
    return np.round(b, 9).tobytes()
