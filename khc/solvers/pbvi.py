"""PBVI (Pineau, Gordon & Thrun 2003): value iteration over a growing set of reachable beliefs.

Each round backs up every belief of ``B`` (``horizon`` sweeps, or until the largest change at a
belief falls under the Bellman tolerance), then expands ``B``: for every belief and action one
successor is sampled and the one farthest (L1) from ``B`` is added, so ``B`` at most doubles.
The vectors start from the blind-policy bound, so every vector is a valid lower bound.
"""

from __future__ import annotations

import numpy as np

from khc.solvers._core import bellman_tol
from khc.solvers._points import initial_lower, prune_at, step_belief
from khc.solvers.base import Solver
from khc.solvers.result import Progress

#: Backup sweeps between two expansions (the paper's horizon per expansion).
SWEEPS = 30
MAX_BELIEFS = 10_000


class PBVISolver(Solver):
    name = "pbvi"
    finite_horizon = True

    def _solve(self, model, prep, settings, clock, progress):
        rng = np.random.default_rng(settings.seed)
        finite = prep.gamma >= 1.0
        max_beliefs = settings.belief_points or MAX_BELIEFS
        if finite:
            return self._finite(model, prep, settings, clock, progress, rng, max_beliefs)
        G, acts = initial_lower(prep, settings.horizon)
        B = prep.start[None, :].copy()
        tol = bellman_tol(settings.precision, prep.gamma)
        max_iter = settings.max_iterations or 10**9
        history: list[Progress] = []
        status, it, best = "iteration_limit", 0, -np.inf
        full = False
        while it < max_iter:
            it += 1
            cut = converged = False
            for _ in range(10**9 if full else SWEEPS):
                newG, newA, v = prep.backup(B, G, chunk=64, deadline=clock.deadline)
                old = (B[:len(v)] @ G.T).max(axis=1)
                # keep the old vectors too, so the bound at every belief never decreases
                G, acts = prune_at(np.vstack([G, newG]), np.concatenate([acts, newA]), B)
                if clock.out():
                    cut = True
                    break
                if (v - old).max() <= tol or prep.gamma == 0.0:
                    converged = True
                    break
            lower = float((G @ prep.start).max())
            if lower > best:
                best = lower
                rec = Progress(clock.elapsed(), lower, None, len(G), len(B))
                history.append(rec)
                progress(rec)
            if cut:
                status = "time_limit"
                break
            if full and converged:
                status = "converged"
                break
            size = len(B)
            B = self._expand(prep, rng, B, max_beliefs, clock)
            full = len(B) >= max_beliefs or len(B) == size or prep.gamma == 0.0
            if clock.out():
                status = "time_limit"
                break
        return self._result(model, prep, settings, clock, G, acts, upper=None, iterations=it,
                            status=status, beliefs=len(B), history=history)

    def _finite(self, model, prep, settings, clock, progress, rng, max_beliefs):
        """``discount == 1``: grow ``B`` first, then exactly ``horizon`` backups from zero."""
        B = prep.start[None, :].copy()
        while len(B) < min(max_beliefs, 256) and not clock.out():
            size = len(B)
            B = self._expand(prep, rng, B, max_beliefs, clock)
            if len(B) == size:
                break
        G, acts = np.zeros((1, prep.nS)), np.zeros(1, dtype=np.int64)
        status, it = "converged", 0
        for it in range(1, settings.horizon + 1):
            G, acts, _ = prep.backup(B, G)
            G, acts = prune_at(G, acts, B)
            if clock.out() and it < settings.horizon:
                status = "time_limit"
                break
        # a cut-off finite-horizon value is the value of a shorter plan: not the horizon's value
        return self._result(model, prep, settings, clock, G, acts, upper=None, iterations=it,
                            status=status, beliefs=len(B))

    @staticmethod
    def _expand(prep, rng, B, max_beliefs, clock):
        """Add, for each belief, the sampled successor farthest from ``B`` (Euclidean distance,
        computed with BLAS; the paper's L1 has no matrix form). At most doubles ``B``."""
        room = max_beliefs - len(B)
        cands, owner = [], []
        for n, b in enumerate(B):
            for a in range(prep.nA):
                nb = step_belief(prep, rng, b, a)
                if nb is not None:
                    cands.append(nb)
                    owner.append(n)
            if clock.out():
                break
        if not cands or room <= 0:
            return B
        C = np.array(cands)
        owner = np.array(owner)
        bb = (B * B).sum(axis=1)
        d2 = np.empty(len(C))
        for lo in range(0, len(C), 1024):
            c = C[lo:lo + 1024]
            d2[lo:lo + 1024] = ((c * c).sum(axis=1)[:, None] + bb[None, :] - 2.0 * c @ B.T).min(axis=1)
            if clock.out():
                return B
        # per owner, its farthest candidate
        order = np.lexsort((-d2, owner))
        first = order[np.r_[True, owner[order][1:] != owner[order][:-1]]]
        first = first[d2[first] > 1e-14]
        first = first[np.argsort(-d2[first], kind="stable")][:room]
        new, seen = [], set()
        for i in first:
            key = np.round(C[i], 9).tobytes()
            if key not in seen:
                seen.add(key)
                new.append(C[i])
        return np.vstack([B] + ([np.array(new)] if new else []))
