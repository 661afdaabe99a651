"""Exact Bayes filter and a seeded simulator for a :class:`~khc.pomdp.model.POMDP`.

``update(b, a, o)`` computes ``b'(s2) ∝ Z[a][s2, o] * sum_s b(s) T[a][s, s2]`` and also returns
``Pr(o | b, a)``, the normaliser. The simulator samples true states and observations from the
model with its own ``numpy.random.Generator``, so the same seed gives the same episodes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from khc.errors import UsageError
from khc.pomdp.model import POMDP
from khc.solvers._core import Prepared
from khc.solvers.policy import AlphaPolicy


class BeliefUpdater:
    """Bayes filter over the model's (dense or sparse) matrices.

    >>> from khc.pomdp.model import from_dense
    >>> m = from_dense(["l", "r"], ["listen"], ["hl", "hr"], np.array([np.eye(2)]),
    ...                np.array([[[0.85, 0.15], [0.15, 0.85]]]), np.zeros((1, 2)), 0.95)
    >>> b, p = BeliefUpdater(m).update(m.start, 0, 0)
    >>> [round(x, 2) for x in b], round(p, 3)
    ([0.85, 0.15], 0.5)
    """

    def __init__(self, model: POMDP, prepared: Prepared | None = None) -> None:
        self.p = prepared or Prepared(model)

    def predict(self, b: np.ndarray, a: int) -> np.ndarray:
        """``Pr(s2 | b, a)`` before the observation."""
        return self.p.predict(np.asarray(b, dtype=float)[None, :], a)[0]

    def observation_probs(self, b: np.ndarray, a: int) -> np.ndarray:
        """``Pr(o | b, a)`` for every observation."""
        return self.predict(b, a) @ self.p.Z[a]

    def update(self, b: np.ndarray, a: int, o: int) -> tuple[np.ndarray, float]:
        """``(b', Pr(o | b, a))``. Raises :class:`UsageError` if ``o`` is impossible at ``b``."""
        joint = self.predict(b, a) * self.p.Z[a][:, o]
        po = float(joint.sum())
        if po <= 0.0:
            raise UsageError(f"observation {o} has probability 0 after action {a} at this belief")
        return joint / po, po


@dataclass(frozen=True, slots=True)
class Evaluation:
    """Mean discounted return over ``episodes`` with a normal-approximation 95% interval."""

    mean: float
    ci_low: float
    ci_high: float
    std: float
    episodes: int
    horizon: int
    seed: int

    def as_dict(self) -> dict:
        return {"mean": self.mean, "ci95": [self.ci_low, self.ci_high], "std": self.std,
                "episodes": self.episodes, "horizon": self.horizon, "seed": self.seed}


class Simulator:
    """Samples episodes of a model: true states from ``T``, observations from ``Z``.

    Rewards are the model's expected immediate rewards ``R(s, a)`` (reward sense) of the true
    state, which has the same expectation as sampling ``R(s, a, s2, o)`` and less variance.
    """

    def __init__(self, model: POMDP, seed: int = 0, prepared: Prepared | None = None) -> None:
        self.p = prepared or Prepared(model)
        self.rng = np.random.default_rng(seed)
        self.filter = BeliefUpdater(model, self.p)
        # dense row access to T: one row per step, whatever the storage
        self._T = self.p.T

    def _row(self, a: int, s: int) -> np.ndarray:
        t = self._T[a]
        if self.p.sparse:
            row = t[[s]]
            out = np.zeros(self.p.nS)
            out[row.indices] = row.data
            return out
        return t[s]

    def step(self, s: int, a: int) -> tuple[int, int, float]:
        """``(s2, o, r)`` for taking ``a`` in true state ``s``."""
        r = float(self.p.R[a, s])
        s2 = sample_index(self.rng, self._row(a, s))
        o = sample_index(self.rng, self.p.Z[a][s2])
        return s2, o, r

    def episode(self, policy: AlphaPolicy, horizon: int) -> float:
        """Discounted return of one episode of ``horizon`` steps following ``policy``."""
        b = self.p.start.copy()
        s = sample_index(self.rng, b)
        g, total = 1.0, 0.0
        for _ in range(horizon):
            a = policy.action(b)
            s2, o, r = self.step(s, a)
            total += g * r
            g *= self.p.gamma
            b, _ = self.filter.update(b, a, o)
            s = s2
            if g == 0.0:
                break
        return total


def evaluate(model: POMDP, policy: AlphaPolicy, *, episodes: int = 1000, horizon: int | None = None,
             seed: int = 0) -> Evaluation:
    """Simulate ``policy`` for ``episodes`` episodes; mean discounted return and 95% CI.

    ``horizon`` defaults to the number of steps after which ``gamma^t`` times the largest reward
    magnitude over ``(1 - gamma)`` is below 1e-3 (capped at 2000), or is required for ``gamma = 1``.
    """
    if episodes < 2:
        raise UsageError("evaluation needs at least 2 episodes for a confidence interval")
    prep = Prepared(model)
    policy.check_model(prep.nS, prep.nA, model.actions)
    if horizon is None:
        horizon = default_horizon(prep)
    if horizon < 1:
        raise UsageError(f"horizon must be at least 1, not {horizon}")
    sim = Simulator(model, seed, prep)
    returns = np.array([sim.episode(policy, horizon) for _ in range(episodes)])
    mean = float(returns.mean())
    std = float(returns.std(ddof=1))
    half = 1.959963984540054 * std / math.sqrt(episodes)
    return Evaluation(mean, mean - half, mean + half, std, episodes, horizon, seed)


def default_horizon(prep: Prepared) -> int:
    g = prep.gamma
    if g >= 1.0:
        raise UsageError("the model has discount 1: give --horizon")
    if g == 0.0:
        return 1
    rmax = float(np.abs(prep.R).max()) or 1.0
    h = math.log(1e-3 * (1.0 - g) / rmax) / math.log(g)
    return int(min(2000, max(1, math.ceil(h))))


def sample_index(rng: np.random.Generator, p: np.ndarray) -> int:
    """An index drawn with probabilities proportional to ``p`` (one uniform draw)."""
    c = np.cumsum(p)
    i = int(np.searchsorted(c, rng.random() * c[-1], side="right"))
    return min(i, len(p) - 1)
