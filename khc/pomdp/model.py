"""The one in-memory POMDP model of khc.

Conventions, written once (every other module refers here):

* ``S``, ``A``, ``O``: the state, action and observation name tuples; index ``i`` of a tuple is
  the index used in every matrix.
* ``T[a]`` is an ``|S| x |S|`` matrix with ``T[a][s, s2] = Pr(s2 | s, a)``: rows are the state the
  action is taken in, columns the successor. Rows sum to 1.
* ``Z[a]`` is an ``|S| x |O|`` matrix with ``Z[a][s2, o] = Pr(o | s2, a)``: rows are the state
  *reached* by ``a``, columns the observation. Rows sum to 1.
* ``R[a]`` is an ``|S| x |S|`` matrix with ``R[a][s, s2] = R(s, a, s2)``, the immediate reward of
  the transition, in the file's own sense (``values``: ``"reward"`` is maximised, ``"cost"`` is
  minimised). Where a reward also depends on the observation (Cassandra allows ``R: a : s : s2 : o``),
  ``R_obs`` holds the full ``(A, S, S, O)`` array and ``R`` is ignored.
* Each matrix is a dense ``numpy.ndarray`` (small models) or a ``scipy.sparse.csr_array``
  (large ones); :func:`as_dense` / :func:`as_csr` convert. All three tuples have the same length as
  ``actions``.
* ``start`` is the initial belief, a dense vector over ``S``.

Solvers maximise :meth:`POMDP.expected_reward`, which is already in reward sense (costs negated).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, Union

import numpy as np
import scipy.sparse as sp

Matrix = Union[np.ndarray, sp.csr_array]

#: Row sums must be 1 within this tolerance (pomdp-solve and SARSOP use 1e-5 when reading;
#: khc's own writer is exact, so models it builds are held to 1e-9 by the weighing stage).
ROW_SUM_TOLERANCE = 1e-5


def as_dense(m: Matrix) -> np.ndarray:
    return m.toarray() if sp.issparse(m) else np.asarray(m)


def stacked(mats) -> np.ndarray:
    """A model's per-action matrices (dense or sparse) as one C-contiguous ``(A, n, m)`` float
    array."""
    if not all(type(m) is np.ndarray for m in mats):
        mats = [as_dense(m) for m in mats]
    return np.ascontiguousarray(np.stack(mats), dtype=float)


def as_csr(m: Matrix) -> sp.csr_array:
    return sp.csr_array(m)


@dataclass(frozen=True, slots=True)
class ModelProblem:
    """One invariant a model breaks, as data (the CLI renders these)."""

    message: str
    action: str | None = None
    state: str | None = None


@dataclass(frozen=True, eq=False, slots=True)
class POMDP:
    """A discrete POMDP; see the module docstring for the axis conventions."""

    states: tuple[str, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    T: tuple[Matrix, ...]
    Z: tuple[Matrix, ...]
    R: tuple[Matrix, ...]
    discount: float
    start: np.ndarray
    values: Literal["reward", "cost"] = "reward"
    R_obs: np.ndarray | None = None
    #: Free-form provenance (e.g. the source file); never affects the mathematics.
    meta: dict[str, str] = field(default_factory=dict)
    #: ``T``, ``Z``, ``R`` as the stacked arrays their matrices are views of (:func:`from_dense`)
    _stacks: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __reduce__(self):
        """Pickled (to a worker process) as the stacked arrays its matrices are views of, where
        it has them: each view pickled alone is a copy, which sent every dense local POMDP
        twice."""
        fields = (self.states, self.actions, self.observations, self.T, self.Z, self.R,
                  self.discount, self.start, self.values, self.R_obs, self.meta)
        stacks = {k: v for k, v in self._stacks.items()
                  if all(type(m) is np.ndarray for m in getattr(self, k))}
        if not stacks:
            return _unpickle, (fields, {})
        fields = tuple(None if i in (3, 4, 5) and "TZR"[i - 3] in stacks else f
                       for i, f in enumerate(fields))
        return _unpickle, (fields, stacks)

    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_actions(self) -> int:
        return len(self.actions)

    @property
    def n_observations(self) -> int:
        return len(self.observations)

    def stack(self, which: str) -> np.ndarray:
        """``T``, ``Z`` or ``R`` (``which``) as one C-contiguous ``(A, n, m)`` float array: the
        array the model was built from by :func:`from_dense` (its matrices are views of it, so
        it costs nothing), else a new one (:func:`stacked`, not kept)."""
        got = self._stacks.get(which)
        return stacked(getattr(self, which)) if got is None else got

    def has_stack(self, which: str) -> bool:
        """Whether :meth:`stack` returns the array the model was built from (no copy)."""
        return which in self._stacks

    def is_sparse(self) -> bool:
        return any(sp.issparse(m) for m in self.T)

    def expected_reward(self) -> np.ndarray:
        """``(A, S)`` array: ``sum_{s2,o} T[a][s,s2] Z[a][s2,o] R(s,a,s2,o)``, in reward sense.
        A model built from stacked dense arrays (a local POMDP: every request solves four) is
        one product over the stacks; action by action it cost ~130 µs of a request's ~1 ms."""
        if self.R_obs is None and self.has_stack("T") and self.has_stack("R"):
            return stacked_expected_reward(self._stacks["T"], self._stacks["R"], self.values)
        out = np.empty((self.n_actions, self.n_states))
        for a in range(self.n_actions):
            if self.R_obs is not None:
                # sum over o first: W[s, s2] = sum_o Z[a][s2, o] R_obs[a, s, s2, o]
                w = np.einsum("xyo,yo->xy", self.R_obs[a], as_dense(self.Z[a]))
                out[a] = _row_dot(self.T[a], w)
            else:
                out[a] = _row_dot(self.T[a], self.R[a])
        return -out if self.values == "cost" else out

    def validate(self) -> list[ModelProblem]:
        """Every broken invariant: shapes, unique names, row sums, discount range, start."""
        problems: list[ModelProblem] = []
        for kind, names in (("state", self.states), ("action", self.actions),
                            ("observation", self.observations)):
            if not names:
                problems.append(ModelProblem(f"the model has no {kind}s"))
            seen: set[str] = set()
            for n in names:
                if n in seen:
                    problems.append(ModelProblem(f"{kind} name {n!r} appears twice"))
                seen.add(n)
        nS, nA, nO = self.n_states, self.n_actions, self.n_observations
        for label, mats in (("T", self.T), ("Z", self.Z), ("R", self.R)):
            if len(mats) != nA:
                problems.append(ModelProblem(f"{label} has {len(mats)} matrices for {nA} actions"))
        if problems:
            return problems
        if not 0.0 <= self.discount <= 1.0:
            problems.append(ModelProblem(f"discount {self.discount} is outside [0, 1]"))
        for a, name in enumerate(self.actions):
            for label, m, shape in (("T", self.T[a], (nS, nS)), ("Z", self.Z[a], (nS, nO)),
                                    ("R", self.R[a], (nS, nS))):
                if m.shape != shape:
                    problems.append(ModelProblem(f"{label} has shape {m.shape}, expected {shape}",
                                                 action=name))
                    continue
                if label == "R":
                    continue
                dense_min = m.min() if m.size else 0.0
                if dense_min < 0:
                    problems.append(ModelProblem(f"{label} has a negative probability", action=name))
                sums = np.asarray(m.sum(axis=1)).ravel()
                bad = np.flatnonzero(np.abs(sums - 1.0) > ROW_SUM_TOLERANCE)
                for s in bad[:5]:
                    problems.append(ModelProblem(f"{label} row sums to {float(sums[s])!r}, not 1",
                                                 action=name, state=self.states[s]))
        if self.R_obs is not None and self.R_obs.shape != (nA, nS, nS, nO):
            problems.append(ModelProblem(f"R_obs has shape {self.R_obs.shape}, "
                                         f"expected {(nA, nS, nS, nO)}"))
        if self.start.shape != (nS,):
            problems.append(ModelProblem(f"start has shape {self.start.shape}, expected ({nS},)"))
        elif (self.start < 0).any() or abs(float(self.start.sum()) - 1.0) > ROW_SUM_TOLERANCE:
            problems.append(ModelProblem(f"start sums to {float(self.start.sum())!r}, not 1"))
        return problems


def stacked_expected_reward(T: np.ndarray, R: np.ndarray, values: str = "reward") -> np.ndarray:
    """:meth:`POMDP.expected_reward` from stacked dense ``T`` and ``R`` ``(A, S, S)``, all
    actions in one product (no observation-dependent rewards)."""
    out = np.einsum("ast,ast->as", T, R)
    return -out if values == "cost" else out


def _row_dot(t: Matrix, r: Matrix) -> np.ndarray:
    """``sum_j t[i, j] * r[i, j]`` for every row ``i`` (elementwise product, summed per row)."""
    if sp.issparse(t) or sp.issparse(r):
        prod = sp.csr_array(t).multiply(r)
        return np.asarray(prod.sum(axis=1)).ravel()
    return np.einsum("ij,ij->i", t, r)


def _unpickle(fields: tuple, stacks: dict) -> POMDP:
    fields = list(fields)
    for i, which in ((3, "T"), (4, "Z"), (5, "R")):
        if which in stacks:
            fields[i] = tuple(stacks[which])
    return with_stacks(POMDP(*fields), **stacks)


def with_stacks(model: POMDP, **stacks: np.ndarray) -> POMDP:
    """Record that ``model``'s ``T``, ``Z`` or ``R`` matrices are the views, action by action,
    of these stacked arrays (what :meth:`POMDP.stack` then gives back); for a builder that
    makes the views itself (:func:`from_dense` does this for its own)."""
    model._stacks.update(stacks)
    return model


def from_dense(states: Sequence[str], actions: Sequence[str], observations: Sequence[str],
               T: np.ndarray, Z: np.ndarray, R: np.ndarray, discount: float,
               start: np.ndarray | None = None, values: Literal["reward", "cost"] = "reward",
               meta: dict[str, str] | None = None) -> POMDP:
    """Build a model from stacked dense arrays ``T (A,S,S)``, ``Z (A,S,O)``, ``R (A,S,S)``.

    ``R`` may also be ``(A, S)`` (reward of taking ``a`` in ``s``, whatever follows).

    >>> m = from_dense(["s"], ["a"], ["o"], np.ones((1,1,1)), np.ones((1,1,1)), np.zeros((1,1)), 0.9)
    >>> m.validate()
    []
    """
    T = np.ascontiguousarray(T, dtype=float)
    Z = np.ascontiguousarray(Z, dtype=float)
    R = np.ascontiguousarray(R, dtype=float)
    nS = len(states)
    if R.ndim == 2:
        R = np.repeat(R[:, :, None], nS, axis=2)
    if start is None:
        start = np.full(nS, 1.0 / nS)
    return with_stacks(POMDP(tuple(states), tuple(actions), tuple(observations), tuple(T),
                             tuple(Z), tuple(R), float(discount), np.asarray(start, dtype=float),
                             values, None, dict(meta or {})), T=T, Z=Z, R=R)
