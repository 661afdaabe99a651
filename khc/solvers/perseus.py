"""Perseus (Spaan & Vlassis 2005): randomised point-based backups over a fixed sampled belief set.

The belief set is sampled once by random-action walks from the start belief. Each stage backs up
randomly chosen beliefs that the new value function does not yet improve, until every belief is
improved (or kept) — so one stage usually needs far fewer backups than beliefs. Backups are done
in small random batches (one vectorised call each) rather than one at a time; a vector is added
only if it improves some still-unimproved belief. Stages stop when the largest change at a belief
is under the Bellman tolerance, at the time limit, or after ``max_iterations`` stages.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from khc.solvers._core import bellman_tol
from khc.solvers._points import initial_lower, prune_at, random_walk_beliefs
from khc.solvers.base import Solver
from khc.solvers.result import Progress

#: Initial belief-set size. When the value function converges on the set with more than
#: GROW_BEFORE of the budget left, the set is doubled (new random walks) and the stages go on
#: from the current vectors, up to ``belief_points`` (default MAX_BELIEFS) beliefs.
BELIEFS = 3000
MAX_BELIEFS = 24_000
GROW_BEFORE = 0.75


class PerseusSolver(Solver):
    name = "perseus"

    def _solve(self, model, prep, settings, clock, progress):
        rng = np.random.default_rng(settings.seed)
        cap = settings.belief_points or MAX_BELIEFS
        episode = int(min(200, max(10, round(1.0 / max(1e-9, 1.0 - prep.gamma)))))
        seen: set[bytes] = set()
        now = lambda: clock.t0 + clock.elapsed()  # noqa: E731
        B = random_walk_beliefs(prep, rng, min(cap, BELIEFS), episode=episode,
                                deadline=clock.t0 + 0.25 * clock.limit, clock_now=now, seen=seen)
        G, acts = initial_lower(prep, None)
        # sparse beliefs (e.g. Tag) make the belief-set products much cheaper in CSR form
        Bm = sp.csr_array(B) if np.count_nonzero(B) < 0.25 * B.size else B
        V = _values(Bm, G)
        tol = bellman_tol(settings.precision, prep.gamma)
        max_stages = settings.max_iterations or 10**9
        history: list[Progress] = []
        best = -np.inf
        status, stage = "iteration_limit", 0
        while stage < max_stages:
            stage += 1
            newG: list[np.ndarray] = []
            newA: list[np.ndarray] = []
            Vnew = np.full(len(B), -np.inf)
            todo = np.arange(len(B))
            # "improved" allows round-off: the same vector's value differs in the last bits
            # between BLAS paths, and an exact comparison can leave a belief pending forever
            target = V - 1e-9 * np.maximum(1.0, np.abs(V))
            cut = False
            cols = prep.columns(G)
            while todo.size:
                k = int(np.clip(todo.size // 16, 1, 32))
                pick = rng.choice(todo, size=k, replace=False)
                alpha, act, val = prep.backup(B[pick], G, cols=cols)
                # a backup that is worse at its own belief is replaced by the old best vector
                worse = val < V[pick]
                if worse.any():
                    old = (B[pick[worse]] @ G.T).argmax(axis=1)
                    alpha[worse] = G[old]
                    act[worse] = acts[old]
                vals = np.asarray(Bm @ alpha.T)               # (N, k)
                vt = vals[todo]
                gain = vt.max(axis=1) > Vnew[todo]
                useful = np.unique(vt.argmax(axis=1)[gain])
                if useful.size:
                    newG.append(alpha[useful])
                    newA.append(act[useful])
                    Vnew = np.maximum(Vnew, vals[:, useful].max(axis=1))
                todo = todo[Vnew[todo] < target[todo]]
                if clock.out():
                    cut = True
                    break
            if newG:
                cand = np.vstack(newG)
                cand_a = np.concatenate(newA)
                if cut:  # a partial stage: keep the old vectors where still better
                    cand = np.vstack([cand, G])
                    cand_a = np.concatenate([cand_a, acts])
                G, acts = cand, cand_a
            Vold, V = V, _values(Bm, G)
            lower = float((G @ prep.start).max())
            if lower > best:
                best = lower
                rec = Progress(clock.elapsed(), lower, None, len(G), len(B))
                history.append(rec)
                progress(rec)
            if cut:
                status = "time_limit"
                break
            if prep.gamma == 0.0:
                status = "converged"
                break
            if np.abs(V - Vold).max() <= tol:
                # a stage that changed nothing proves little (it backs up a subset): check with
                # a full backup of every belief before calling the value function converged
                alpha, act, val = prep.backup(B, G, deadline=clock.deadline)
                if len(val) == len(B) and (val - V).max() <= tol:
                    more = None
                    if len(B) < cap and clock.elapsed() < GROW_BEFORE * clock.limit:
                        more = random_walk_beliefs(
                            prep, rng, min(cap - len(B), len(B)), episode=episode,
                            deadline=clock.t0 + GROW_BEFORE * clock.limit, clock_now=now,
                            seen=seen)
                    if more is None or not len(more):
                        status = "converged"
                        break
                    B = np.vstack([B, more])
                    Bm = sp.csr_array(B) if np.count_nonzero(B) < 0.25 * B.size else B
                    V = _values(Bm, G)
                    continue
                n = len(val)
                G, acts = prune_at(np.vstack([G, alpha]), np.concatenate([acts, act]), Bm)
                if n < len(B):
                    status = "time_limit"
                    break
                V = _values(Bm, G)
        return self._result(model, prep, settings, clock, G, acts, upper=None,
                            iterations=stage, status=status, beliefs=len(B), history=history)


def _values(Bm, G: np.ndarray) -> np.ndarray:
    """``max_k G_k . b`` for every belief (rows of a dense or CSR matrix)."""
    return np.asarray(Bm @ G.T).max(axis=1)
