"""Model arrays in the shape point-based backups want, and the vectorised operations on them.

Everything here follows the axis conventions of :mod:`khc.pomdp.model`:
``T[a][s, s2] = Pr(s2 | s, a)``, ``Z[a][s2, o] = Pr(o | s2, a)``, rewards from
:meth:`POMDP.expected_reward` (reward sense). A belief is a dense vector over states; a set of
beliefs is an ``(N, S)`` array; an alpha-vector set is a ``(K, S)`` array.

Only per-action and per-observation Python loops appear here; every loop body is a whole-array
operation over beliefs and alpha vectors.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from khc.errors import UsageError
from khc.pomdp.model import POMDP

#: Models with more states than this keep (sparse) transition matrices in CSR form when they
#: are sparse enough; smaller ones are dense, where BLAS beats sparse kernels.
DENSE_STATES = 128
#: Probability below which an observation is treated as impossible at a belief.
PROB_EPS = 1e-12


@dataclass(frozen=True, eq=False)
class ObsBlock:
    """Observation ``o`` after action ``a``: the states that can emit it and with what probability."""

    o: int
    states: np.ndarray  # indices s2 with Z[a][s2, o] > 0
    z: np.ndarray       # Z[a][states, o]


class Prepared:
    """A POMDP's arrays, converted once for fast backups (see the module docstring)."""

    def __init__(self, model: POMDP, *, discount: float | None = None) -> None:
        self.model = model
        self.nS, self.nA, self.nO = model.n_states, model.n_actions, model.n_observations
        self.gamma = float(model.discount if discount is None else discount)
        self.R = np.ascontiguousarray(model.expected_reward(), dtype=float)  # (A, S)
        self.sparse = self.nS > DENSE_STATES and _density(model.T) < 0.2
        if self.sparse:
            self.T = tuple(sp.csr_array(t, dtype=float) for t in model.T)
            self.Tt = tuple(sp.csr_array(t.T) for t in self.T)
        else:
            self.T = tuple(np.ascontiguousarray(_dense(t), dtype=float) for t in model.T)
            self.Tt = tuple(np.ascontiguousarray(t.T) for t in self.T)
        self.Z = tuple(np.ascontiguousarray(_dense(z), dtype=float) for z in model.Z)
        self.obs: tuple[tuple[ObsBlock, ...], ...] = tuple(
            tuple(ObsBlock(o, np.flatnonzero(self.Z[a][:, o] > 0),
                           self.Z[a][self.Z[a][:, o] > 0, o]) for o in range(self.nO)
                  if (self.Z[a][:, o] > 0).any())
            for a in range(self.nA))
        self.start = np.asarray(model.start, dtype=float)

    # -- transitions -------------------------------------------------------------------------
    def predict(self, B: np.ndarray, a: int) -> np.ndarray:
        """``B @ T[a]``: the successor-state distributions (before observing) of beliefs ``B``."""
        if self.sparse:
            return np.asarray((self.Tt[a] @ B.T).T)
        return B @ self.T[a]

    def back(self, W: np.ndarray, a: int) -> np.ndarray:
        """``(T[a] @ W.T).T``: back-project vectors over successor states to the current state."""
        if self.sparse:
            return np.asarray((self.T[a] @ W.T).T)
        return W @ self.Tt[a]

    # -- beliefs -----------------------------------------------------------------------------
    def successors(self, b: np.ndarray, a: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For belief ``b`` and action ``a``: ``(obs, Pr(o|b,a), next beliefs)`` of possible ``o``.

        ``obs`` are the observation indices with positive probability, the beliefs one row each.
        """
        bt = self.predict(b[None, :], a)[0]
        P = bt[:, None] * self.Z[a]              # (S, O) joint Pr(s2, o | b, a)
        po = P.sum(axis=0)
        obs = np.flatnonzero(po > PROB_EPS)
        return obs, po[obs], (P[:, obs] / po[obs]).T

    # -- value functions ---------------------------------------------------------------------
    def columns(self, G: np.ndarray) -> list:
        """Per action and observation, ``(G[:, J].T, G[:, J])`` for the states ``J`` that can
        emit it: the gathers every backup against ``G`` needs (reusable while ``G`` is fixed)."""
        out = []
        for blocks in self.obs:
            row = []
            for blk in blocks:
                sub = np.ascontiguousarray(G[:, blk.states])
                row.append((np.ascontiguousarray(sub.T), sub))
            out.append(row)
        return out

    def backup(self, B: np.ndarray, G: np.ndarray, *, chunk: int = 256,
               deadline: float | None = None, cols: list | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Point-based Bellman backup of every belief in ``B`` against alpha vectors ``G``.

        Returns ``(alphas (N, S), actions (N,), values (N,))``: for each belief the backed-up
        vector ``R[a] + gamma * sum_o T[a] diag(Z[a][:, o]) G[k*(b, a, o)]`` of its best action.
        Every returned vector is the value of a conditional plan, so a valid lower bound when the
        vectors of ``G`` are. ``cols`` is :meth:`columns` of ``G`` when the caller has it. Past ``deadline`` (``time.perf_counter()``) the remaining chunks are
        skipped and only the first rows (those backed up) are returned.
        """
        N = B.shape[0]
        out_alpha = np.empty((N, self.nS))
        out_act = np.zeros(N, dtype=np.int64)
        out_val = np.full(N, -np.inf)
        if self.gamma == 0.0 or G.shape[0] == 0:
            vals = B @ self.R.T
            out_act[:] = vals.argmax(axis=1)
            return self.R[out_act].copy(), out_act, vals[np.arange(N), out_act]
        if cols is None:
            cols = self.columns(G)
        for lo in range(0, N, chunk):
            if deadline is not None and lo and time.perf_counter() >= deadline:
                return out_alpha[:lo], out_act[:lo], out_val[:lo]
            Bc = B[lo:lo + chunk]
            n = Bc.shape[0]
            best_v = np.full(n, -np.inf)
            best_alpha = np.empty((n, self.nS))
            best_a = np.zeros(n, dtype=np.int64)
            for a in range(self.nA):
                BT = self.predict(Bc, a)
                W = np.zeros((n, self.nS))
                for blk, (Gj, GjT) in zip(self.obs[a], cols[a]):
                    vals = (BT[:, blk.states] * blk.z) @ Gj       # (n, K)
                    idx = vals.argmax(axis=1)
                    W[:, blk.states] += GjT[idx] * blk.z
                alpha = self.R[a] + self.gamma * self.back(W, a)
                v = np.einsum("ij,ij->i", alpha, Bc)
                better = v > best_v
                best_v[better] = v[better]
                best_alpha[better] = alpha[better]
                best_a[better] = a
            out_alpha[lo:lo + n] = best_alpha
            out_act[lo:lo + n] = best_a
            out_val[lo:lo + n] = best_v
        return out_alpha, out_act, out_val

    def blind_lower_bound(self, *, deadline: float | None = None) -> np.ndarray:
        """``(A, S)``: the exact value of always taking action ``a`` (the blind policy bound).

        Solved as a linear system ``(I - gamma T[a]) alpha = R[a]``; each row is a valid lower
        bound on the optimal value (it is the value of a policy).
        """
        g = self.gamma
        if g >= 1.0:
            raise UsageError("a discount of 1 needs a finite horizon")
        out = np.empty((self.nA, self.nS))
        for a in range(self.nA):
            if g == 0.0:
                out[a] = self.R[a]
            elif self.sparse:
                M = sp.identity(self.nS, format="csc") - g * sp.csc_array(self.T[a])
                out[a] = spla.spsolve(M, self.R[a])
            else:
                out[a] = np.linalg.solve(np.eye(self.nS) - g * self.T[a], self.R[a])
        return out

    def mdp_q(self) -> np.ndarray:
        """``(A, S)``: the optimal Q function of the fully observable MDP (QMDP's vectors).

        Computed by policy iteration (exact up to the linear solver), so it is an upper bound on
        the POMDP value with no truncation error, whatever the discount.
        """
        g = self.gamma
        if g == 0.0:
            return self.R.copy()
        policy = self.R.argmax(axis=0)
        for _ in range(10_000):
            V = self._policy_value(policy)
            Q = self.R + g * np.stack([self.T[a] @ V for a in range(self.nA)])
            new = Q.argmax(axis=0)
            # keep the old action on ties so policy iteration terminates
            keep = Q[policy, np.arange(self.nS)] >= Q[new, np.arange(self.nS)] - 1e-12
            new[keep] = policy[keep]
            if np.array_equal(new, policy):
                break
            policy = new
        return Q

    def _policy_value(self, policy: np.ndarray) -> np.ndarray:
        rows = np.arange(self.nS)
        r = self.R[policy, rows]
        if self.sparse:
            # assemble T_pi through row masks (one product per action, not per state)
            Tp = sp.csr_array((self.nS, self.nS))
            for a in range(self.nA):
                mask = sp.diags_array((policy == a).astype(float))
                Tp = Tp + mask @ self.T[a]
            M = sp.identity(self.nS, format="csc") - self.gamma * sp.csc_array(Tp)
            return spla.spsolve(M, r)
        Tp = np.empty((self.nS, self.nS))
        for a in range(self.nA):
            m = policy == a
            Tp[m] = self.T[a][m]
        return np.linalg.solve(np.eye(self.nS) - self.gamma * Tp, r)

    def fib(self, Q0: np.ndarray, *, tol: float, max_iter: int, deadline: float | None,
            monotone: bool = True) -> tuple[np.ndarray, int, bool]:
        """Fast informed bound iteration from ``Q0`` (an upper bound such as QMDP's vectors).

        ``Q(s, a) = R(s, a) + gamma sum_o max_a' sum_s2 T(s, a, s2) Z(s2, a, o) Q(s2, a')``.
        Started from the MDP values the iterates decrease monotonically and each one is a
        valid upper bound, so stopping early (time limit) is safe. Returns ``(Q, iters, converged)``.
        ``monotone=False`` with ``Q0 = 0`` gives the finite-horizon bound after ``max_iter`` steps.
        """
        g = self.gamma
        Q = Q0.copy()
        if g == 0.0:
            return self.R.copy(), 1, True
        TZ = [[(blk.states, self._tz(a, blk)) for blk in self.obs[a]] for a in range(self.nA)]
        it = 0
        while it < max_iter:
            it += 1
            new = np.empty_like(Q)
            QT = Q.T  # (S, A)
            for a in range(self.nA):
                acc = np.zeros(self.nS)
                for J, M in TZ[a]:
                    acc += np.asarray(M @ QT[J]).max(axis=1)
                new[a] = self.R[a] + g * acc
            if monotone:  # decreasing from an upper bound; the minimum only guards round-off
                new = np.minimum(new, Q)
            delta = float(np.abs(new - Q).max())
            Q = new
            if delta <= tol:
                return Q, it, True
            if deadline is not None and time.perf_counter() > deadline:
                break
        return Q, it, False

    def _tz(self, a: int, blk: ObsBlock):
        """``T[a] @ diag(Z[a][:, o])`` restricted to the columns that can emit ``o``."""
        if self.sparse:
            return sp.csr_array(self.T[a][:, blk.states] * blk.z[None, :])
        return self.T[a][:, blk.states] * blk.z[None, :]


def _dense(m) -> np.ndarray:
    return m.toarray() if sp.issparse(m) else np.asarray(m)


def _density(mats) -> float:
    nnz = sum((m.nnz if sp.issparse(m) else np.count_nonzero(m)) for m in mats)
    total = sum(m.shape[0] * m.shape[1] for m in mats)
    return nnz / max(total, 1)


def bellman_tol(precision: float, gamma: float) -> float:
    """Sup-norm change between iterates that guarantees ``precision`` of the fixed point."""
    if gamma <= 0.0:
        return np.inf
    return precision * (1.0 - gamma) / gamma
