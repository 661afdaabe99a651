"""Heuristic belief-tree search with two bounds (HSVI2, Smith & Simmons 2005, with the
SARSOP refinements of Kurniawati, Hsu & Lee 2008 that pay off in numpy).

* **Lower bound**: alpha vectors, started from the blind-policy vectors (exact fixed-action
  values, a linear solve each) and improved by point-based backups at the beliefs a trial visits.
  Vectors that are maximal at no backed-up belief are pruned when the set has doubled.
* **Upper bound**: ``min(FIB, sawtooth)``: the fast informed bound vectors, and the sawtooth
  interpolation over belief–value points with the FIB corner values. Each backed-up belief adds a
  point valued ``max_a Q_U(b, a)``.
* **Search**: trials from the start belief follow the action with the best upper Q value and the
  observation with the largest weighted excess gap ``Pr(o) (U - L - eps gamma^-(t+1))``; a trial
  ends where the gap is within ``eps gamma^-t`` (or at the depth cap), then every visited belief
  is backed up on the way back. ``eps`` is a fraction of the current gap at the start belief
  (so early trials are shallow and later ones deeper), never below the target precision.
* **Lazy upper bounds**: a node keeps upper Q values per action; only the chosen action's
  children are re-evaluated, repeated until the best action has fresh values. Stale values are
  still upper bounds (the bound only decreases), so this is exact but much cheaper (SARSOP
  likewise caches bounds in its belief tree).

Stops when the gap at the start belief is within ``precision`` (``precision_reached``), at the
time limit, or after ``max_iterations`` trials.
"""

from __future__ import annotations

import math

import numpy as np

from khc.solvers._core import Prepared
from khc.solvers.base import Solver
from khc.solvers.result import Progress

#: eps of a trial as a share of the current gap at the start belief.
#: Trials alternate between these shares: shallow trials (0.9) spread backups over the near
#: beliefs, deep ones (0.5) reach rewards far ahead, which high discounts (mit, iff) need.
EPS_SHARES = (0.9, 0.5)
#: Hard cap on trial depth (a discount of 0.999 would otherwise allow thousands of steps).
MAX_DEPTH = 400
#: Share of the time budget the FIB upper bound may use before the search starts.
FIB_SHARE = 0.15
#: Sawtooth points evaluated exactly per query belief (the most promising ones).
TOP_POINTS = 64
#: Minimum time between two progress reports (seconds).
REPORT_EVERY = 0.2


class SarsopSolver(Solver):
    name = "sarsop"

    def _solve(self, model, prep, settings, clock, progress):
        search = _Search(prep, clock, settings.precision)
        history: list[Progress] = []
        last = [-math.inf, math.inf, -1.0]

        def report(force: bool = False) -> None:
            lo, up = search.lower_root(), search.U[0]
            t = clock.elapsed()
            improved = lo > last[0] + 1e-12 or up < last[1] - 1e-12
            if improved and (force or t - last[2] >= REPORT_EVERY):
                rec = Progress(t, lo, up, search.K, search.n_backed)
                history.append(rec)
                progress(rec)
                last[:] = [lo, up, t]

        report(force=True)
        max_trials = settings.max_iterations or 10**12
        status, trials = "iteration_limit", 0
        while trials < max_trials:
            if search.gap_root() <= settings.precision:
                status = "precision_reached"
                break
            if clock.out():
                status = "time_limit"
                break
            trials += 1
            search.trial()
            report()
        else:
            if search.gap_root() <= settings.precision:
                status = "precision_reached"
        if search.gap_root() <= 1e-9:
            status = "converged"
        report(force=True)
        G, acts = search.alphas()
        return self._result(model, prep, settings, clock, G, acts, upper=search.U[0],
                            iterations=trials, status=status, beliefs=search.n_backed,
                            history=history)


class _Search:
    """The belief tree, the two bounds, and one trial at a time (see the module docstring)."""

    def __init__(self, prep: Prepared, clock, precision: float) -> None:
        self.p = prep
        self.clock = clock
        self.precision = precision
        nS, nA = prep.nS, prep.nA
        g = prep.gamma
        # lower bound
        blind = prep.blind_lower_bound()
        self.cap = 256
        self.G = np.empty((self.cap, nS))
        self.Gact = np.empty(self.cap, dtype=np.int64)
        self.K = 0
        for a in range(nA):
            self._add_alpha(blind[a], a)
        self._prune(np.array([prep.start]))
        self.pruned_at = self.K
        # upper bound
        deadline = clock.t0 + FIB_SHARE * clock.limit
        Qm = prep.mdp_q()
        tol = precision * (1.0 - g) / max(g, 1e-12) * 0.1
        self.Qf, _, _ = prep.fib(Qm, tol=tol, max_iter=100_000, deadline=deadline)
        self.corner = self.Qf.max(axis=0)
        # sawtooth points: 1/b_m(s) (inf off the support), support bitmasks, and deltas
        self.n_trials = 0
        self.n_pts = 0
        self.n_dead = 0
        self.words = (nS + 63) // 64
        self.pt_inv = np.empty((64, nS))
        self.pt_mask = np.empty((64, self.words), dtype=np.uint64)
        self.pt_delta = np.empty(64)
        self.pt_star = np.empty(64, dtype=np.int64)   # each point's largest entry s*
        self.pt_star_inv = np.empty(64)               # 1 / b_m(s*)
        # trial depth cap: beyond the effective horizon a gap cannot matter at the root
        spread = float(self.corner.max() - blind.min()) + 1e-12
        if 0.0 < g < 1.0:
            h = math.log(max(precision * 0.1, 1e-12) / spread) / math.log(g)
            self.max_depth = int(min(MAX_DEPTH, max(1, math.ceil(h))))
        else:
            self.max_depth = 1
        # the tree: node 0 is the start belief
        self.bel: list = []          # (J, values) of each node's belief
        self.kids: list = []         # None, or per action (obs, probs, child ids, J, M)
        self.U: list[float] = []
        self.L: list[float] = []
        self.Q: list = []            # upper Q value per action (array) once expanded
        self.backed: list[int] = []  # nodes backed up at least once (for pruning)
        self._backed_set: set[int] = set()
        J0 = np.flatnonzero(prep.start > 0)
        self._new_node((J0, prep.start[J0]), float(self.upper(prep.start[None])[0]),
                       float(self.lower(prep.start[None])[0]))

    # -- bookkeeping ---------------------------------------------------------------------
    @property
    def n_backed(self) -> int:
        return len(self.backed)

    def alphas(self) -> tuple[np.ndarray, np.ndarray]:
        return self.G[:self.K].copy(), self.Gact[:self.K].copy()

    def lower_root(self) -> float:
        return float((self.G[:self.K] @ self.p.start).max())

    def gap_root(self) -> float:
        return self.U[0] - self.lower_root()

    def _new_node(self, bel, u: float, l: float) -> int:
        self.bel.append(bel)
        self.kids.append(None)
        self.U.append(u)
        self.L.append(l)
        self.Q.append(None)
        return len(self.bel) - 1

    def dense(self, i: int) -> np.ndarray:
        J, v = self.bel[i]
        b = np.zeros(self.p.nS)
        b[J] = v
        return b

    # -- bounds ----------------------------------------------------------------------------
    def _add_alpha(self, alpha: np.ndarray, a: int) -> None:
        if self.K == self.cap:
            self.cap *= 2
            G = np.empty((self.cap, self.p.nS))
            G[:self.K] = self.G[:self.K]
            acts = np.empty(self.cap, dtype=np.int64)
            acts[:self.K] = self.Gact[:self.K]
            self.G, self.Gact = G, acts
        self.G[self.K] = alpha
        self.Gact[self.K] = a
        self.K += 1

    def _prune(self, B: np.ndarray) -> None:
        """Keep the vectors maximal at some belief of ``B`` (each is still a valid bound)."""
        keep = np.unique((B @ self.G[:self.K].T).argmax(axis=1))
        n = keep.size
        self.G[:n] = self.G[keep]
        self.Gact[:n] = self.Gact[keep]
        self.K = n

    def lower(self, B: np.ndarray) -> np.ndarray:
        return (B @ self.G[:self.K].T).max(axis=1)

    def lower_block(self, J: np.ndarray, M: np.ndarray) -> np.ndarray:
        """Lower bound at the beliefs ``M`` (rows, over the states ``J``)."""
        return (M @ self.G[:self.K, J].T).max(axis=1)

    def upper(self, B: np.ndarray) -> np.ndarray:
        """``min(FIB, sawtooth)`` at each row of the dense ``(n, S)`` array ``B``."""
        fibv = (B @ self.Qf.T).max(axis=1)
        if not self.n_pts:
            return fibv
        m = self.n_pts
        n = B.shape[0]
        cq = B @ self.corner
        # Exact sawtooth by branch and bound. For a point whose support lies inside the query's,
        # b(s*)/b_m(s*) at the point's largest entry s* is at least the true ratio, so
        # score = delta_m * b(s*)/b_m(s*) <= the point's true (negative) improvement. The
        # TOP_POINTS best-scoring points per query are evaluated first; then only the points
        # whose score still beats the best improvement found can matter. Points whose support
        # is not inside the query's have ratio 0 and never matter.
        qm = self._mask(B)
        inside = ((self.pt_mask[None, :m, :] & ~qm[:, None, :]) == 0).all(axis=2)   # (n, m)
        score = np.where(inside, B[:, self.pt_star[:m]] * self.pt_star_inv[:m] * self.pt_delta[:m],
                         0.0)
        improve = np.zeros(n)
        k = min(TOP_POINTS, m)
        if k < m:
            top = np.argpartition(score, k - 1, axis=1)[:, :k]
            q = np.repeat(np.arange(n), k)
            c = top.ravel()
            self._improve(B, q, c, score, improve)
            score[q, c] = 0.0                      # done: keep them out of the second pass
        q, c = np.nonzero(score < improve[:, None] - 1e-15)
        self._improve(B, q, c, score, improve)
        return np.minimum(fibv, cq + improve)

    def _improve(self, B, q, c, score, improve) -> None:
        """``improve[q] = min(improve[q], delta_c * ratio(b_q, point c))`` for the pairs given."""
        live = score[q, c] < 0.0
        q, c = q[live], c[live]
        if not q.size:
            return
        with np.errstate(invalid="ignore", over="ignore"):
            # min_s b(s) / b_m(s) over supp(b_m); off it 0 * inf = nan, which fmin skips
            ratio = np.fmin.reduce(B[q] * self.pt_inv[c], axis=1)
        np.minimum.at(improve, q, ratio * self.pt_delta[c])

    def _mask(self, B: np.ndarray) -> np.ndarray:
        bits = np.packbits(B > 0, axis=1, bitorder="little")
        out = np.zeros((B.shape[0], self.words * 8), dtype=np.uint8)
        out[:, :bits.shape[1]] = bits
        return out.view(np.uint64)

    def _add_point(self, i: int, value: float) -> None:
        b = self.dense(i)
        # delta <= 0: a point above the corner interpolation cannot lower the bound
        delta = min(0.0, value - float(self.corner @ b))
        self._drop_dominated(b, delta)  # first: it may compact the arrays
        if self.n_pts == len(self.pt_delta):
            n = 2 * self.n_pts
            self.pt_inv = np.resize(self.pt_inv, (n, self.p.nS))
            self.pt_mask = np.resize(self.pt_mask, (n, self.words))
            self.pt_delta = np.resize(self.pt_delta, n)
            self.pt_star = np.resize(self.pt_star, n)
            self.pt_star_inv = np.resize(self.pt_star_inv, n)
        with np.errstate(divide="ignore", over="ignore"):
            inv = np.where(b > 0, 1.0 / np.where(b > 0, b, 1.0), np.inf)
        self.pt_inv[self.n_pts] = inv
        self.pt_mask[self.n_pts] = self._mask(b[None, :])[0]
        star = int(np.argmax(b))
        self.pt_star[self.n_pts] = star
        self.pt_star_inv[self.n_pts] = 1.0 / b[star]
        self.pt_delta[self.n_pts] = delta
        self.n_pts += 1

    def _drop_dominated(self, b: np.ndarray, delta: float) -> None:
        """Retire the points that the new point ``(b, delta)`` alone bounds at least as tightly.

        Point ``m`` is redundant when the new point's sawtooth at ``b_m``, ``corner.b_m +
        delta * min_s b_m(s)/b(s)``, is not above its own value ``corner.b_m + delta_m``.
        Retired points get ``delta = 0`` (no effect) and are compacted away in bulk.
        """
        m = self.n_pts
        if m == 0 or delta >= 0.0:
            return
        J = np.flatnonzero(b > 0)
        with np.errstate(divide="ignore", over="ignore"):
            Pm = 1.0 / self.pt_inv[:m, J]            # b_m(s) on supp(b) (0 where inv = inf)
            r = (Pm / b[J]).min(axis=1)
        dead = delta * r <= self.pt_delta[:m] + 1e-12
        dead &= self.pt_delta[:m] < 0.0
        if dead.any():
            self.pt_delta[:m][dead] = 0.0
            self.n_dead += int(dead.sum())
            if self.n_dead > 32 and 2 * self.n_dead > m:
                self._compact()

    def _compact(self) -> None:
        m = self.n_pts
        keep = np.flatnonzero(self.pt_delta[:m] < 0.0)
        n = keep.size
        for name in ("pt_inv", "pt_mask", "pt_delta", "pt_star", "pt_star_inv"):
            arr = getattr(self, name)
            arr[:n] = arr[keep]
        self.n_pts = n
        self.n_dead = 0

    # -- tree ------------------------------------------------------------------------------
    def expand(self, i: int) -> None:
        p = self.p
        b = self.dense(i)
        kids = []
        blocks = []
        for a in range(p.nA):
            obs, po, Bk = p.successors(b, a)
            J = np.flatnonzero(Bk.any(axis=0))
            M = np.ascontiguousarray(Bk[:, J])
            kids.append([obs, po, None, J, M])
            blocks.append(Bk)
        allB = np.vstack(blocks) if blocks else np.zeros((0, p.nS))
        # children start from the (cheap) FIB bound; the sawtooth is applied lazily, when an
        # action becomes the best candidate (refresh_q)
        U = (allB @ self.Qf.T).max(axis=1) if len(allB) else np.zeros(0)
        # lower bounds of children are computed when a trial considers them
        L = np.full(len(allB), -np.inf)
        Q = np.empty(p.nA)
        rb = p.R @ b
        pos = 0
        for a, kid in enumerate(kids):
            obs, po, _, J, M = kid
            k = len(obs)
            ids = np.array([self._new_node((J, M[r]), float(U[pos + r]), float(L[pos + r]))
                            for r in range(k)], dtype=np.int64)
            kid[2] = ids
            Q[a] = rb[a] + p.gamma * float(po @ U[pos:pos + k])
            pos += k
        self.kids[i] = kids
        self.Q[i] = Q

    def refresh_q(self, i: int, a: int) -> float:
        """Re-evaluate the upper bound at the children of ``(i, a)`` and return ``Q_U(b, a)``."""
        obs, po, ids, J, M = self.kids[i][a]
        rb = float(self.p.R[a, self.bel[i][0]] @ self.bel[i][1])
        if len(ids) == 0:
            q = rb
        else:
            Bd = np.zeros((len(ids), self.p.nS))
            Bd[:, J] = M
            u = self.upper(Bd)
            for r, c in enumerate(ids):
                if u[r] < self.U[c]:
                    self.U[c] = float(max(u[r], self.L[c]))
            q = rb + self.p.gamma * float(po @ np.array([self.U[c] for c in ids]))
        self.Q[i][a] = min(self.Q[i][a], q)
        return self.Q[i][a]

    def best_action(self, i: int) -> int:
        """The action with the best upper Q value, with fresh values for that action."""
        fresh = np.zeros(self.p.nA, dtype=bool)
        while True:
            a = int(np.argmax(self.Q[i]))
            if fresh[a]:
                return a
            self.refresh_q(i, a)
            fresh[a] = True

    # -- one trial ---------------------------------------------------------------------------
    def trial(self) -> None:
        g = self.p.gamma
        self.n_trials += 1
        share = EPS_SHARES[self.n_trials % len(EPS_SHARES)]
        eps = max(self.precision * 0.5, share * self.gap_root())
        path = []
        i, t = 0, 0
        while True:
            if self.kids[i] is None:
                self.expand(i)
            a = self.best_action(i)
            self.U[i] = min(self.U[i], float(self.Q[i].max()))
            path.append((i, a))
            if g == 0.0 or t >= self.max_depth or self.clock.out():
                break
            thresh = eps * g ** (-t)
            if self.U[i] - self.L[i] <= thresh:
                break
            obs, po, ids, J, M = self.kids[i][a]
            if len(ids) == 0:
                break
            Lk = self.lower_block(J, M)
            for r, c in enumerate(ids):
                if Lk[r] > self.L[c]:
                    self.L[c] = float(Lk[r])
            Uk = np.array([self.U[c] for c in ids])
            score = po * (Uk - np.maximum(Lk, [self.L[c] for c in ids]) - thresh / g)
            r = int(np.argmax(score))
            if score[r] <= 0:
                break
            i, t = int(ids[r]), t + 1
        for n, (i, _) in enumerate(reversed(path)):
            if n and self.clock.out():  # skipping the rest keeps both bounds valid
                break
            self.update(i)
        if self.K >= 2 * self.pruned_at + 64:
            self._prune_backed()

    def update(self, i: int) -> None:
        """Back up the lower bound at node ``i`` and lower its upper bound (adding a point)."""
        p = self.p
        if self.kids[i] is None:
            self.expand(i)
        b = self.dense(i)
        best_v, best_alpha, best_a = -np.inf, None, 0
        GK = self.G[:self.K]
        for a in range(p.nA):
            obs, po, ids, J, M = self.kids[i][a]
            bt = p.predict(b[None, :], a)[0]
            fallback = int(np.argmax(GK @ bt))
            idx = np.full(p.nO, fallback, dtype=np.int64)
            if len(obs):
                idx[obs] = (M @ GK[:, J].T).argmax(axis=1)
            W = np.einsum("so,os->s", p.Z[a], GK[idx])
            alpha = p.R[a] + p.gamma * p.back(W[None, :], a)[0]
            v = float(alpha @ b)
            if v > best_v:
                best_v, best_alpha, best_a = v, alpha, a
        if best_v > self.L[i] + 1e-12 * max(1.0, abs(best_v)):
            self._add_alpha(best_alpha, best_a)
            self.L[i] = best_v
        first = i not in self._backed_set
        if first:
            self._backed_set.add(i)
            self.backed.append(i)
        a = self.best_action(i)
        u = float(self.Q[i][a])
        if u < self.U[i] - 1e-12 or first:  # a point only where it tightens the bound
            self.U[i] = max(min(self.U[i], u), self.L[i])
            self._add_point(i, self.U[i])

    def _prune_backed(self) -> None:
        B = np.zeros((len(self.backed) + 1, self.p.nS))
        B[0] = self.p.start
        for r, i in enumerate(self.backed, 1):
            J, v = self.bel[i]
            B[r, J] = v
        self._prune(B)
        self.pruned_at = self.K
