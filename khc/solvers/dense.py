"""Point-based value iteration for small dense models, vectorised over beliefs, actions and
observations (khc's local POMDPs: ~8–40 states, a few tens of actions and observations).

* **Lower bound**: alpha vectors, started from the blind-policy vectors (exact fixed-action
  values ``(I - gamma T_a)^-1 R_a``, :meth:`Prepared.blind_lower_bound`), which already hold the
  long tails of absorbing states, then improved by point-based backups. One backup of the whole
  belief set is a handful of numpy array operations: the successor joint ``Pr(s2, o | b, a)`` for
  every belief and action at once, the best vector at every reachable ``(b, a, o)`` from one
  matrix product, the best action per belief, and its vector. No Python loop runs over beliefs,
  actions or observations.
* **Belief set**: every state's corner belief and the start belief, their successors under every
  action (one round), then successors under the current greedy action (the beliefs the greedy
  policy visits from the corners and the start), added round after round until the set is closed
  (rounded to 1e-9), or it holds ``belief_points`` (default :data:`MAX_BELIEFS`) beliefs, or
  :data:`MAX_ROUNDS` rounds were made.
* **Sweeps**: a belief keeps its old vector where the backup does not improve it, so the values at
  the belief points never decrease; sweeps stop when the largest change at a point is below
  ``precision * (1 - gamma)`` (:data:`ROUND_TOL` times that on a belief set that will still
  grow). The vector-independent part of a backup (``b T_a``, the reachable ``(b, a, o)``, the
  distinct successor beliefs) is prepared once per belief set, and on sets of more than
  :data:`PRUNE_MIN` beliefs x actions, actions whose upper bound at a belief is below its lower
  bound are left out for the round (they cannot be chosen). On belief
  sets of :data:`REEVALUATE_MIN` points or more, every sweep is followed by a cheaper one along
  the same choices (:meth:`_Dense.reevaluate`: each belief's new vector rebuilt from the vectors
  just backed up, without searching for the best ones again), which carries value changes one
  step further per sweep at about a third of its cost.
* **Upper bound**: the fast informed bound iterated from the MDP values (as :mod:`fib`, here on
  the dense arrays in one batched product per iteration). Every iterate is an upper bound, so it
  is cut off after :data:`FIB_ITERATIONS` iterations or a share of the time limit.

Fully deterministic (no sampling): the same model gives the same vectors, whatever the seed.

**Compiled loops** (:mod:`._sweeps`, numba, where a solver is made with ``compiled=True``: the
planners' solves, never a compile's): the same algorithm with its array operations as loops.
A model of at most :data:`COMPILED_SMALL` states is solved in one call while its belief set
stays that small (then the loop below goes on from where it got); larger sets are prepared,
backed up and re-evaluated by loops, the rest as here. Their sums run in another order than
BLAS's, so their vectors may differ from this module's in the last bits and where vectors tie.
"""

from __future__ import annotations

import time
from functools import cached_property, lru_cache

import numpy as np
from scipy.linalg.lapack import dgesv as _dgesv

from khc.pomdp.model import stacked_expected_reward
from khc.solvers._core import PROB_EPS
from khc.solvers.base import Solver
from khc.solvers.result import Progress

#: The largest model this backend takes (states); beyond it use sarsop or perseus.
MAX_STATES = 400
#: Largest ``A * S * S`` (the stacked transition array, float64 entries).
MAX_T_ENTRIES = 8_000_000
#: Default cap on the belief set.
MAX_BELIEFS = 1000
#: Greedy expansion rounds after the first (all-action) one.
MAX_ROUNDS = 60
#: A belief is expanded while its weight (discounted reach probability) times its gap
#: (MDP upper bound minus lower bound) exceeds this share of the precision.
EXPAND_SHARE = 1.0
#: Entries of the per-chunk ``(beliefs, A, S, O)`` joint array.
CHUNK_ENTRIES = 1_000_000
#: FIB iterations at most, and the share of the time limit they may use.
FIB_ITERATIONS = 200
FIB_SHARE = 0.1
#: FIB stops once no value changes by more than this share of the sweeps' Bellman tolerance
#: (each iterate is a bound; a tenth of it changed no vector of a 2x2x2 sigma 1.0 world).
FIB_TOL = 1.0
#: Decimals beliefs are rounded to when deciding whether two are the same.
DECIMALS = 9
#: Seed of the belief hash's weights (:func:`_key_weights`).
_KEY_SEED = 0x6B68632D6B657973
#: Belief sets of at most this many points keep repeated vectors between sweeps (removing them
#: costs more than the backups they would cost).
DEDUP_AFTER = 48
#: Successor rows of a prepared chunk are deduplicated only above this many (below it hashing
#: and sorting them costs more than the products they would save).
DEDUP_SUCCESSORS = 1024
#: Chunks whose ``beliefs x O x S`` is at most this take the chosen action's successor vectors
#: as one ``(beliefs, O)`` index array (:meth:`_Dense._backup`).
DIRECT_ENTRIES = 16384
#: Successor rows x vectors above which the best vector of each row is searched in blocks of
#: rows of about this many entries (:func:`_best_vectors`).
BLOCK_ENTRIES = 1 << 15
#: Belief sets of at most this many beliefs x actions back up every action (no pruning).
PRUNE_MIN = 256
#: Vector sets of at most this many are deduplicated with a dict of their rows' bytes.
FEW_VECTORS = 32
#: Sweeps on a belief set that will still grow stop at this multiple of the final tolerance.
ROUND_TOL = 20.0
#: Belief sets of at least this many points get a re-evaluation after every sweep (smaller ones
#: settle in a few sweeps, and the extra products cost more than they save).
REEVALUATE_MIN = 50
#: Sweeps one call of the compiled loop makes at most before the time limit is looked at.
SWEEPS_PER_CALL = 16
#: Entries (beliefs x A x O x S) of a chunk of the compiled loops at most.
COMPILED_CHUNK_ENTRIES = 4_000_000
#: Belief sets of at most this many points are solved by one compiled call
#: (:func:`._sweeps.solve_small`: the sets whose vectors are not deduplicated between sweeps
#: and that get no re-evaluation, :data:`DEDUP_AFTER`, :data:`REEVALUATE_MIN`).
COMPILED_SMALL = DEDUP_AFTER


#: :func:`._sweeps.solve_small`'s statuses, by their codes (``_sweeps.CONVERGED`` ...).
_STATUSES = ("converged", "time_limit", "iteration_limit", "precision_reached")


def _kernels():
    """The compiled loops' module, imported on first use (it imports numba, which a compile
    never needs)."""
    from khc.solvers import _sweeps
    return _sweeps


class DenseSolver(Solver):
    name = "dense"
    #: 2: the sixth session's backups (vectors as an index array on small chunks, successors
    #: deduplicated from 1024 rows, no extra sweep once the loose ones reach the precision);
    #: 3: the best vectors of large successor sets searched in blocks of rows, successors
    #: grouped by a weighted hash in another order (the same vectors on every model tried, but
    #: a product's round-off may depend on its rows)
    revision = 3

    def load_compiled(self, *, build: bool = True) -> float | None:
        return load_compiled(build=build) if self.compiled else 0.0

    def supports(self, model, settings=None, *, validate=True):
        ok = super().supports(model, settings, validate=validate)
        return ok if ok is not True else self.fits(model)

    def fits(self, model):
        nS, nA = model.n_states, model.n_actions
        if nS > MAX_STATES:
            return (f"solver 'dense' is for models of at most {MAX_STATES} states "
                    f"(this one has {nS}); use sarsop or perseus")
        if nA * nS * nS > MAX_T_ENTRIES:
            return (f"solver 'dense' holds the transitions as one dense array: {nA} actions x "
                    f"{nS}^2 states is too large; use sarsop or perseus")
        return True

    def prepare(self, model):
        # the light preparation: stacked dense arrays only (no per-observation blocks; the
        # backups here work on the stacked arrays, and building the blocks costs more than a
        # whole solve of a small model)
        return _Dense(model)

    def _solve(self, model, d, settings, clock, progress):
        g = d.gamma
        prec = settings.precision
        tol = prec * (1.0 - g)
        max_beliefs = settings.belief_points or MAX_BELIEFS
        max_iter = settings.max_iterations or 10**9
        history: list[Progress] = []
        start = d.start

        compiled = self.compiled and loops_loaded()
        loops = _kernels() if compiled else None
        thresh = EXPAND_SHARE * prec
        P = None
        cur = None
        if compiled and 0.0 < g < 1.0 and d.nS <= COMPILED_SMALL:
            # the whole solve in one compiled call while the belief set stays small (the
            # scalars as the types it was compiled for: an int would compile it again)
            (code, G, acts, it, upper, B, w, expanded, Qu, tightened, rounds, loose,
             hist) = loops.solve_small(
                *d.kernel_arrays(), g, float(prec), int(max_beliefs), int(max_iter),
                COMPILED_SMALL, clock.deadline,
                min(clock.deadline, clock.t0 + FIB_SHARE * clock.limit), clock.t0,
                _key_weights(d.nS), EXPAND_SHARE, ROUND_TOL, MAX_ROUNDS, PRUNE_MIN,
                FIB_ITERATIONS, FIB_TOL, PROB_EPS, 10.0**DECIMALS, SWEEPS_PER_CALL)
            for t, lo, up, k, n in hist.tolist():
                history.append(Progress(t, lo, up, int(k), int(n)))
                progress(history[-1])
            if code != loops.CONTINUE:
                return self._result(model, d, settings, clock, G, acts, upper=upper,
                                    iterations=it, status=_STATUSES[code], beliefs=len(B),
                                    history=history)
            # it outgrew the small sets: on from the next round (after a sweep, one vector
            # per belief of the set before it grew)
            src = np.arange(len(G)) if it else None
            status = "iteration_limit"
        else:
            # lower bound vectors: the blind policies'; upper bound vectors: the MDP values,
            # tightened by FIB after the first round where the gap at the start is still above
            # the precision (the gaps that decide the belief set's growth and the actions a
            # backup may skip are taken against them)
            if compiled and 0.0 < g < 1.0:
                T, _, _, R, _ = d.kernel_arrays()
                G, Qu = loops.bounds(T, R, g)
            else:
                G = d.blind_lower_bound()
                Qu = d.mdp_q(G)
            acts = np.arange(d.nA)
            # src[k]: the belief whose backup gave vector k (None while the vectors are not
            # one per belief of B; B only grows at its end, so the indices stay valid from
            # round to round)
            src = None
            tightened = False
            # the belief set: corners and start; start and the start's support (where the
            # hierarchy starts its runs) have weight 1, the other corners 0 (expanded only
            # when reached)
            B, w = _first_beliefs(start)
            expanded = np.zeros(len(B), dtype=bool)
            status, it, rounds = "iteration_limit", 0, 0
            loose = True
        while True:
            # -- sweeps until the values at the points settle
            converged = False
            rows = np.arange(len(B))
            if cur is None:
                cur = B @ G.T                  # the values at the points, kept sweep to sweep
            if P is None:
                # an action whose upper bound at a belief is below the lower bound there cannot
                # be the backup's choice (its backed-up value is at most its upper bound) for
                # the whole round (the lower bound only grows): its successors are not needed
                # (on a few beliefs, finding them costs more than their successors do)
                keep = None
                if len(B) * d.nA > PRUNE_MIN:
                    low = cur.max(axis=1)
                    ub = B @ Qu.T
                    keep = ub >= low[:, None] - 1e-9
                    keep[rows, ub.argmax(axis=1)] = True
                P = d.prepare_compiled(B, keep) if compiled else d.prepare(B, keep)
            stop = tol * (ROUND_TOL if loose else 1.0)
            while it < max_iter:
                kold = cur.argmax(axis=1)      # (numpy's max over rows is slower)
                old = cur[rows, kold]
                it += 1
                newG, newA, v = d.backup(P, G)
                worse = v < old
                if worse.any():
                    newG[worse] = G[kold[worse]]
                    newA[worse] = acts[kold[worse]]
                gain = float((v - old).max())
                if gain > stop and src is not None and len(B) >= REEVALUATE_MIN:
                    # a belief takes its re-evaluated vector where it is higher there (not
                    # where the backup kept an old vector: that one is not of these choices)
                    alpha = d.reevaluate(P, newG, src)
                    better = ~worse & (np.einsum("ns,ns->n", B, alpha) >
                                       np.einsum("ns,ns->n", B, newG))
                    newG[better] = alpha[better]
                # copies of one vector change no maximum and no choice (the first copy wins
                # every tie, and so would the one vector): small sets keep them until the end
                G, acts, src = _distinct(newG, newA)
                if gain <= stop or g == 0.0:
                    converged = True
                    break
                if clock.out():
                    break
                cur = B @ G.T
            lower = float((G @ start).max())
            if not history or lower > history[-1].lower + 1e-12:
                rec = Progress(clock.elapsed(), lower, float((Qu @ start).max()),
                               len(G), len(B))
                history.append(rec)
                progress(rec)
            if not converged:
                status = "time_limit" if it < max_iter else "iteration_limit"
                break
            if clock.out():
                status = "time_limit"
                break
            # -- expand, under the greedy action, the beliefs whose weighted gap may still
            # matter at the start belief
            if not tightened:
                tightened = True
                _, Qu = d.fib(Qu, clock, prec, lower, ret_q=True)
            V = B @ G.T
            gap = (B @ Qu.T).max(axis=1) - V.max(axis=1)
            todo = (~expanded & (w * gap > thresh)).nonzero()[0]
            if not len(todo) or rounds >= MAX_ROUNDS or len(B) >= max_beliefs:
                if loose and gain > tol:
                    loose = False          # the last belief set: sweep on to the precision
                    cur = V
                    continue
                status = "converged"       # (or the loose sweeps already reached it)
                break
            P = cur = None
            rounds += 1
            greedy = acts[V[todo].argmax(axis=1)]
            nb, nw = d.successors(B[todo], w[todo], greedy)
            expanded[todo] = True
            size = len(B)
            B, w = _merge(B, w, nb, nw * g, max_beliefs)
            expanded = np.concatenate([expanded, np.zeros(len(B) - size, dtype=bool)])
        upper = d.fib(Qu, clock, prec, lower)
        if upper - lower <= prec and status == "converged":
            status = "precision_reached"
        G, acts = _unique_vectors(G, acts)
        return self._result(model, d, settings, clock, G, acts, upper=upper, iterations=it,
                            status=status, beliefs=len(B), history=history)


def compiled_loops() -> str | None:
    """What runs the compiled loops (``"numba 0.68.1"``), or ``None`` without numba."""
    loops = _kernels()
    return f"numba {loops.numba.__version__}" if loops.COMPILED else None


#: The loops the solver calls from Python (the others are called inside them); numba's cache
#: holding these is what :func:`load_compiled` needs not to compile (khc.solvers.warmup).
ENTRY_LOOPS = ("solve_small", "bounds", "prepare", "backup", "reevaluate")

#: This process's choice, made once by :func:`load_compiled`: ``None`` not yet made,
#: ``"compiled"`` the loops are loaded (solvers made with ``compiled=True`` run them),
#: ``"numpy"`` every solve takes the numpy path (numba is not installed, or the loops were
#: not built yet and the caller would not wait for them).
_loops: str | None = None


def loops_loaded() -> bool:
    """Whether this process runs the compiled loops (:func:`load_compiled` loaded them)."""
    return _loops == "compiled"


def load_compiled(*, build: bool = True, progress=None) -> float | None:
    """Compile the loops of :mod:`._sweeps` (or load them from numba's cache) for the argument
    types the solver passes, so that the first solve does not pay for it; once per process
    (later calls return 0). Returns the seconds it took (0 without numba).

    ``build=False``: only where numba's cache already holds them (checked in ~2 ms,
    :func:`khc.solvers.warmup.cached`); otherwise nothing is compiled, this process keeps to
    the numpy path, and the result is ``None`` (``khc run``'s first run after installing:
    numba takes ~45 s to build them). ``progress(name, seconds)`` is called before each entry
    loop is loaded (``seconds`` None) and after (the seconds it took)."""
    global _loops
    if _loops is not None:
        return 0.0
    _sweeps = _kernels()
    if not _sweeps.COMPILED:
        _loops = "numpy"
        return 0.0
    if not build:
        from khc.solvers.warmup import cached

        if not cached():
            _loops = "numpy"
            return None
    report = progress or (lambda name, seconds: None)
    t0 = time.perf_counter()
    # a two-state model: its solve by solve_small, then each loop of the large sets once
    nS, nA = 2, 2
    T = np.array([[[0.9, 0.1], [0.1, 0.9]], [[0.5, 0.5], [0.5, 0.5]]])
    Z = np.array([[[0.8, 0.2], [0.2, 0.8]], [[0.5, 0.5], [0.5, 0.5]]])
    Zt = np.ascontiguousarray(Z.transpose(0, 2, 1))
    R = np.array([[1.0, 0.0], [0.0, 0.5]])
    start = np.full(nS, 1.0 / nS)
    weights = _key_weights(nS)
    B = np.ascontiguousarray(np.vstack([start, np.eye(nS)]))
    now = time.perf_counter()
    out: dict = {}

    def each(name, call):
        report(name, None)
        t = time.perf_counter()
        out[name] = call()
        report(name, time.perf_counter() - t)

    each("solve_small", lambda: _sweeps.solve_small(
        T, Z, Zt, R, start, 0.9, 1e-3, MAX_BELIEFS, 10**9, COMPILED_SMALL, now + 60.0,
        now + 60.0, now, weights, EXPAND_SHARE, ROUND_TOL, MAX_ROUNDS, PRUNE_MIN,
        FIB_ITERATIONS, FIB_TOL, PROB_EPS, 10.0**DECIMALS, SWEEPS_PER_CALL))
    each("bounds", lambda: _sweeps.bounds(T, R, 0.9))
    each("prepare", lambda: _sweeps.prepare(B, np.ones((len(B), nA), dtype=bool), T, Z, R,
                                            PROB_EPS, 10.0**DECIMALS, weights))
    each("backup", lambda: _sweeps.backup(out["bounds"][0], *out["prepare"], Zt, T, R, 0.9))
    V, act, _, k = out["backup"]
    each("reevaluate", lambda: _sweeps.reevaluate(V, np.zeros(len(out["bounds"][0]),
                                                              dtype=np.int64),
                                                  act, k, Zt, T, R, 0.9))
    assert tuple(out) == ENTRY_LOOPS                 # what warmup.cached() checks
    _loops = "compiled"
    return time.perf_counter() - t0


def _solve_system(M: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``M x = b`` for one small system: LAPACK's gesv directly (a third of the cost of
    ``numpy.linalg.solve`` at these sizes, which adds its checks around the same routine)."""
    _, _, x, info = _dgesv(M, b)
    return x if info == 0 else np.linalg.solve(M, b)    # singular: numpy's error


def _first_beliefs(start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The first belief set: the start belief, then every corner it is not (rounded as beliefs
    are compared); the start and the corners of its support weigh 1, the other corners 0."""
    nS = len(start)
    B = np.empty((nS + 1, nS))
    B[0] = start
    B[1:] = np.eye(nS)
    w = np.empty(nS + 1)
    w[0] = 1.0
    np.greater(start, 0.0, out=w[1:])
    r = np.rint(start * 10.0**DECIMALS)
    top = int(r.argmax())
    if r[top] == 10.0**DECIMALS and np.count_nonzero(r) == 1:   # the start is a corner
        keep = np.ones(nS + 1, dtype=bool)
        keep[top + 1] = False
        B, w = B[keep], w[keep]
    return B, w


class _Dense:
    """The model as stacked dense arrays (what the backups and bounds use), and the batched
    operations on belief sets. It stands in for :class:`Prepared` (``start``, ``gamma`` and
    the sizes are what :meth:`Solver._result` reads)."""

    def __init__(self, model) -> None:
        self.model = model
        self.nS, self.nA, self.nO = nS, nA, nO = (model.n_states, model.n_actions,
                                                   model.n_observations)
        self.gamma = float(model.discount)
        self.start = np.asarray(model.start, dtype=float)
        self.T = model.stack("T")                                               # (A, S, S)
        self.Z = model.stack("Z")                                               # (A, S, O)
        if model.R_obs is None and (model.has_stack("R") or
                                    all(type(r) is np.ndarray for r in model.R)):
            # POMDP.expected_reward, all actions in one product (also without stacks: T is
            # stacked here already)
            self.R = stacked_expected_reward(self.T, model.stack("R"), model.values)
        else:
            self.R = np.ascontiguousarray(model.expected_reward(), dtype=float)
        self.Zt = np.ascontiguousarray(self.Z.transpose(0, 2, 1))               # (A, O, S)
        self._zsum = None
        self.chunk = max(1, CHUNK_ENTRIES // max(1, nA * nS * nO))
        #: beliefs per chunk of the compiled loops (no 4-d joint array: their largest array,
        #: the successors, has at most beliefs x A x O rows of S)
        self.compiled_chunk = max(1, COMPILED_CHUNK_ENTRIES // max(1, nA * nS * nO))
        self._fib = None
        self._kernel = None

    @cached_property
    def Tcat(self) -> np.ndarray:
        """``(S, A S)``: ``T`` with the actions side by side (``b T_a`` for every action in
        one product; the compiled loops do not need it)."""
        return np.ascontiguousarray(self.T.transpose(1, 0, 2).reshape(self.nS, -1))

    @cached_property
    def _ones_o(self) -> np.ndarray:
        return np.ones((1, self.nO))

    def kernel_arrays(self) -> tuple:
        """``(T, Z, Zt, R, start)`` as the compiled loops take them: C-contiguous, writable
        float64 arrays (numba compiles a loop again for each other layout or a read-only array:
        a request's ``Z`` and start belief are its skeleton's, read-only), built once."""
        if self._kernel is None:
            self._kernel = tuple(
                x if x.flags.c_contiguous and x.flags.writeable and x.dtype == np.float64
                else np.array(x, dtype=np.float64, order="C")
                for x in (self.T, self.Z, self.Zt, self.R, self.start))
        return self._kernel

    def blind_lower_bound(self) -> np.ndarray:
        """``(A, S)``: the exact value of always taking each action (a valid lower bound), all
        actions in one batched linear solve."""
        if self.gamma == 0.0:
            return self.R.copy()
        M = np.eye(self.nS)[None] - self.gamma * self.T
        return np.linalg.solve(M, self.R[:, :, None])[:, :, 0]

    def mdp_q(self, lower: np.ndarray | None = None) -> np.ndarray:
        """``(A, S)``: the fully observable MDP's optimal Q function (an upper bound), by policy
        iteration on the stacked arrays (as :meth:`Prepared.mdp_q`). Given ``(A, S)`` lower
        bound vectors, it starts from the policy greedy with respect to their maximum (on
        khc's local POMDPs that saves about a third of the iterations)."""
        g = self.gamma
        if g == 0.0:
            return self.R.copy()
        nS = self.nS
        rows = np.arange(nS)
        eye = np.eye(nS)
        Tf, Rf = self.T.reshape(-1, nS), self.R.ravel()     # row a * S + s
        V = np.zeros(nS) if lower is None else lower.max(axis=0)
        policy = (self.R + g * (self.T @ V)).argmax(axis=0)
        for _ in range(10_000):
            at = policy * nS + rows
            V = _solve_system(eye - g * Tf.take(at, axis=0), Rf.take(at))
            Q = self.R + g * (self.T @ V)
            new = Q.argmax(axis=0)
            # keep the old action on ties so policy iteration terminates
            Qf = Q.ravel()
            new = np.where(Qf.take(at) >= Qf.take(new * nS + rows) - 1e-12, policy, new)
            if not (new != policy).any():
                break
            policy = new
        return Q

    def prepare(self, B: np.ndarray, keep: np.ndarray | None) -> list:
        """What the backups of the belief set ``B`` need that does not depend on the vectors,
        computed once per belief set (the sweeps of a round all back up the same beliefs): per
        chunk of beliefs, ``b T_a``, the reachable ``(b, a, o)`` (ordered by belief) and the
        distinct successor beliefs they lead to. ``keep[n, a]``: whether belief ``n`` may take
        action ``a`` (``None``: every action)."""
        nA, nS = self.nA, self.nS
        out = []
        for lo in range(0, len(B), self.chunk):
            Bc = B[lo:lo + self.chunk]
            kc = None if keep is None else keep[lo:lo + self.chunk]
            N = len(Bc)
            BT = (Bc @ self.Tcat).reshape(N, nA, nS)                  # (N, A, S)
            po = np.matmul(BT.transpose(1, 0, 2), self.Z)             # (A, N, O)
            reach = po > PROB_EPS
            if kc is not None:
                reach &= kc.T[:, :, None]
            n_i, a_i, o_i = np.nonzero(reach.transpose(1, 0, 2))
            p_o = po[a_i, n_i, o_i]
            # the successor belief of each reachable (b, a, o), one row each: (M, S); many
            # (b, a, o) lead to the same belief, the best vector is found once per belief
            Zo = self.Zt.reshape(-1, nS).take(a_i * self.nO + o_i, axis=0)   # (M, S)
            X = BT.reshape(-1, nS).take(n_i * nA + a_i, axis=0) * Zo
            X /= p_o[:, None]
            if len(X) > DEDUP_SUCCESSORS:
                first, inv = _group_rows(_rounded(X))
                X = np.ascontiguousarray(X[first])
            else:           # a repeated row gets the same values and the same best vector
                inv = None
            q0 = Bc @ self.R.T
            if kc is not None:
                q0[~kc] = -np.inf
            J = None
            if N * self.nO * nS <= DIRECT_ENTRIES:
                J = np.full((N * nA, self.nO), -1, dtype=np.int64)
                J[n_i * nA + a_i, o_i] = np.arange(len(n_i))
            out.append(_Chunk(Bc, BT, a_i, n_i, n_i * nA + a_i, p_o, Zo, X, inv, q0, J))
        return out

    def prepare_compiled(self, B: np.ndarray, keep: np.ndarray | None) -> list:
        """:meth:`prepare` for the compiled loops (:func:`._sweeps.prepare`), in chunks of
        :attr:`compiled_chunk` beliefs."""
        weights = _key_weights(self.nS)
        T, Z, _, R, _ = self.kernel_arrays()
        out = []
        for lo in range(0, len(B), self.compiled_chunk):
            Bc = B[lo:lo + self.compiled_chunk]
            kc = np.ones((len(Bc), self.nA), dtype=bool) if keep is None else \
                np.ascontiguousarray(keep[lo:lo + self.compiled_chunk])
            out.append(_CompiledChunk(_kernels().prepare(
                np.ascontiguousarray(Bc), kc, T, Z, R, PROB_EPS, 10.0**DECIMALS, weights)))
        return out

    def backup(self, P: list, G: np.ndarray):
        """Point-based backup of every belief of ``P`` (:meth:`prepare` or
        :meth:`prepare_compiled`) against ``G``: ``(alphas, actions, values)``."""
        if len(P) == 1:
            return self._backup(P[0], G)
        res = [self._backup(c, G) for c in P]
        return tuple(np.concatenate(x) for x in zip(*res))

    def _backup(self, c, G):
        if type(c) is _CompiledChunk:
            T, _, Zt, R, _ = self.kernel_arrays()
            newG, act, v, k = _kernels().backup(np.ascontiguousarray(G), *c.arrays, Zt, T,
                                                R, self.gamma)
            c.choice = (act, k)
            return newG, act, v
        N, nA = len(c.B), self.nA
        g = self.gamma
        GT = np.ascontiguousarray(G.T)            # (two products with it below)
        ku, best = _best_vectors(c.X, GT, c.urows)
        if c.inv is not None:
            ku, best = ku[c.inv], best[c.inv]                         # (M,)
        # value of each (belief, action): expected reward + gamma * sum_o max_k Pr(o) b_o . g_k
        q = c.q0 + g * np.bincount(c.na, weights=best * c.p_o, minlength=N * nA).reshape(N, nA)
        act = q.argmax(axis=1)
        na = c.na_rows + act                      # (b, act[b]) as a row of the (N A) axis
        v = q.ravel().take(na)
        # the chosen action's vector g_a(s) = R(s,a) + gamma sum_t T(s,a,t) W(t), where
        # W(t) = sum_o Z(t,a,o) g_k(o)(t): each reachable o takes its best vector, the others
        # the vector best at b T_a (any vector is valid there), so W is that vector weighted
        # by all of Z's row plus, per reachable o, Z(t,a,o) times the difference
        # (take() rather than fancy indexing: the same gather at a third of the cost here)
        kf = (c.BT.reshape(N * nA, -1).take(na, axis=0) @ GT).argmax(axis=1)    # (N,)
        if c.J is not None:
            # small chunks: every (belief, observation) at once, the vector of each as an
            # (N, O) index array (fewer array operations than the runs below)
            Js = c.J.take(na, axis=0)
            k = np.where(Js >= 0, ku[Js], kf[:, None])
            c.choice = (act, k)
            W = self._direct(act, G.take(k, axis=0))
        else:
            sel = (c.a_i == act.take(c.n_i)).nonzero()[0]            # ordered by belief
            n_sel, kb = c.n_i.take(sel), ku.take(sel)
            starts = np.flatnonzero(np.concatenate(([True], n_sel[1:] != n_sel[:-1])))
            if len(starts) != N:  # some belief has no reachable observation: no run of its own
                starts = None
            c.choice = (act, kb, kf, sel, n_sel, starts)
            W = self._runs(c, G, kb, kf)
        return self._vectors(act, W), act, v

    def _vectors(self, act, W):
        """``R(s, a) + gamma sum_t T(s, a, t) W(t)`` per belief, ``a = act[b]``."""
        return self.R.take(act, axis=0) + self.gamma * np.matmul(
            self.T.take(act, axis=0), W[:, :, None])[:, :, 0]

    def _direct(self, act, Gk):
        """``W(t) = sum_o Z(t, a, o) Gk[o](t)`` per belief, from its ``(O, S)`` vectors ``Gk``
        (the sum over o as a product with ones: far cheaper than a sum over a middle axis)."""
        return np.matmul(self._ones_o, self.Zt.take(act, axis=0) * Gk)[:, 0]

    def _runs(self, c, G, kb, kf):
        """``W`` of the belief's chosen action from the reachable triples of :attr:`choice`,
        vector ``kb`` at each (``kf`` per belief at the others): ``G[kf]`` weighted by all of
        Z's row plus, per reachable o, Z(t,a,o) times the difference."""
        act, _, _, sel, n_sel, starts = c.choice
        Gf = G.take(kf, axis=0)
        if self._zsum is None:             # (A, S); only large chunks need it
            self._zsum = self.Z.sum(axis=2)
        W = Gf * self._zsum.take(act, axis=0)
        D = c.Zo.take(sel, axis=0) * (G.take(kb, axis=0) - Gf.take(n_sel, axis=0))  # (M_a, S)
        if starts is not None:
            W += np.add.reduceat(D, starts, axis=0)
        else:
            np.add.at(W, n_sel, D)
        return W

    def reevaluate(self, P: list, V: np.ndarray, src: np.ndarray) -> np.ndarray:
        """The last backup's choices evaluated with newer vectors: vector ``k`` of that backup's
        input was backed up at belief ``src[k]``, and ``V`` holds one vector per belief (what
        the backup gave). Each belief keeps its action and, for each observation, takes the
        current vector of the belief its chosen vector came from: the value of a conditional
        plan (that action, then a plan of ``V`` per observation), so a valid lower bound."""
        out = []
        for c in P:
            act = c.choice[0]
            if type(c) is _CompiledChunk:
                T, _, Zt, R, _ = self.kernel_arrays()
                out.append(_kernels().reevaluate(np.ascontiguousarray(V), src, act,
                                                 c.choice[1], Zt, T, R, self.gamma))
                continue
            if c.J is not None:
                W = self._direct(act, V.take(src.take(c.choice[1]), axis=0))
            else:
                W = self._runs(c, V, src[c.choice[1]], src[c.choice[2]])
            out.append(self._vectors(act, W))
        return out[0] if len(out) == 1 else np.concatenate(out)

    def successors(self, B: np.ndarray, w: np.ndarray, actions: np.ndarray | None):
        """The beliefs reachable in one step from ``B``, under every action (``None``) or under
        ``actions[n]`` from row ``n``; one row per observation of positive probability, with its
        weight ``w[n] * Pr(o | b, a)``."""
        outB, outW = [], []
        for lo in range(0, len(B), self.chunk):
            Bc, wc = B[lo:lo + self.chunk], w[lo:lo + self.chunk]
            if actions is None:
                BT = np.einsum("ns,ast->nat", Bc, self.T)             # (N, A, S)
                P = BT[:, :, :, None] * self.Z[None]                  # (N, A, S, O)
                P = P.transpose(0, 1, 3, 2).reshape(len(Bc), -1, self.nS)
            else:
                act = actions[lo:lo + self.chunk]
                BT = np.einsum("ns,nst->nt", Bc, self.T[act])         # (N, S)
                P = (BT[:, :, None] * self.Z[act]).transpose(0, 2, 1)  # (N, O, S)
            po = P.sum(axis=2)
            n_i, j_i = np.nonzero(po > PROB_EPS)
            outB.append(P[n_i, j_i] / po[n_i, j_i, None])
            outW.append(wc[n_i] * po[n_i, j_i])
        if not outB:
            return np.zeros((0, self.nS)), np.zeros(0)
        return np.vstack(outB), np.concatenate(outW)

    def fib(self, Q: np.ndarray, clock, precision: float, lower: float, ret_q=False):
        """An upper bound at the start belief: FIB iterates from the MDP values ``Q`` (each one
        a bound), until they settle, the gap to ``lower`` is within ``precision``, or the time
        share runs out. One iteration is a few array operations (:meth:`fib_operands`, built once
        per model)."""
        start = self.start
        g = self.gamma
        up = float((Q @ start).max())
        if g == 0.0 or up - lower <= precision:
            return (up, Q) if ret_q else up
        if self._fib is None:
            self._fib = self.fib_operands()[1]
        step = self._fib
        tol = precision * (1.0 - g) / g * FIB_TOL
        deadline = min(clock.deadline, clock.t0 + FIB_SHARE * clock.limit)
        for _ in range(FIB_ITERATIONS):
            new = np.minimum(self.R + g * step(Q), Q)
            delta = float(np.abs(new - Q).max())
            Q = new
            up = float((Q @ start).max())
            if delta <= tol or up - lower <= precision or time.perf_counter() > deadline:
                break
        return (up, Q) if ret_q else up


    def fib_operands(self, dense: bool | None = None):
        """The FIB step ``Q -> (A, S)``: ``sum_o max_a' sum_s' T(s, a, s') Z(s', a, o)
        Q(s', a')``. Either one batched product of an ``(S, S')`` matrix per reachable ``(a, o)``
        (fast on the small models), or products over the nonzeros of ``Z`` only (each state
        gives a few observations: far less memory on large ones); ``dense=None`` takes the one
        with the smaller arrays. Returns whether it is the first, and the step."""
        Zt = self.Z.transpose(0, 2, 1)                                    # (A, O, S)
        a_i, o_i, s_i = np.nonzero(Zt > 0)                                 # sorted by (a, o)
        groups = np.flatnonzero(np.r_[True, (a_i[1:] != a_i[:-1]) | (o_i[1:] != o_i[:-1])])
        act_first = np.searchsorted(a_i[groups], np.arange(self.nA))      # every action has one
        if dense is None:
            dense = len(groups) * self.nS <= len(a_i) * self.nA
        if dense:
            ga, go = a_i[groups], o_i[groups]
            # (groups, S', S): the product with Q gives (groups, A', S), whose maximum over
            # the middle axis is one vectorised pass (over the last, short axis it is not)
            TZt = np.ascontiguousarray((self.T[ga] * self.Z[ga, :, go][:, None, :]
                                        ).transpose(0, 2, 1))
            return True, lambda Q: np.add.reduceat(np.matmul(Q, TZt).max(axis=1), act_first,
                                                   axis=0)
        M = self.T[a_i, :, s_i] * Zt[a_i, o_i, s_i][:, None]              # (NZ, S)

        def step(Q):
            C = M[:, :, None] * Q.T[s_i][:, None, :]                      # (NZ, S, A')
            return np.add.reduceat(np.add.reduceat(C, groups, axis=0).max(axis=2), act_first,
                                   axis=0)
        return False, step


class _Chunk:
    """One chunk of a prepared belief set (:meth:`_Dense.prepare`): the beliefs ``B``,
    ``BT = b T_a``, the reachable ``(b, a, o)`` as index arrays (``na = n * A + a``) with their
    probabilities and ``Z(., a, o)`` rows, the distinct successor beliefs ``X`` and which one
    each triple leads to (``inv``), and the expected rewards ``q0`` (``-inf`` where an action
    is left out); ``choice`` is what the last backup chose."""

    __slots__ = ("B", "BT", "a_i", "n_i", "na", "p_o", "Zo", "X", "inv", "q0", "J", "rows",
                 "na_rows", "urows", "choice")

    def __init__(self, B, BT, a_i, n_i, na, p_o, Zo, X, inv, q0, J) -> None:
        self.B, self.BT, self.a_i, self.n_i, self.na = B, BT, a_i, n_i, na
        self.p_o, self.Zo, self.X, self.inv, self.q0 = p_o, Zo, X, inv, q0
        #: on small chunks, ``J[n * A + a, o]``: the reachable triple's row (-1: not reachable)
        self.J = J
        self.rows = np.arange(len(B))
        self.na_rows = self.rows * BT.shape[1]
        self.urows = np.arange(len(X))
        #: the last backup's choices (:meth:`_Dense._backup`), for :meth:`_Dense.reevaluate`
        self.choice = None


class _CompiledChunk:
    """One chunk of a belief set prepared for the compiled loops
    (:meth:`_Dense.prepare_compiled`): ``arrays`` as :mod:`._sweeps` takes them, and the last
    backup's choices."""

    __slots__ = ("arrays", "choice")

    def __init__(self, arrays: tuple) -> None:
        self.arrays = arrays
        self.choice = None


def _best_vectors(X: np.ndarray, GT: np.ndarray, urows: np.ndarray):
    """Per row of ``X``, the column of ``GT`` with the largest product and that product: in
    blocks of rows when the whole ``(rows, vectors)`` product would leave the cache (the
    search over it then reads from memory: 1600 x 150 takes 270 us whole, 195 in blocks)."""
    n, k = len(X), GT.shape[1]
    if n * k <= BLOCK_ENTRIES:
        vals = X @ GT
        ku = vals.argmax(axis=1)
        return ku, vals[urows, ku]
    # blocks of even sizes, at least 2 rows each: a 1-row product goes to another BLAS routine
    # (a matrix-vector one), whose round-off differs from the matrix product's
    blocks = max(1, min(n // 2, -(-n * k // max(BLOCK_ENTRIES, 1))))
    ku = np.empty(n, dtype=np.int64)
    best = np.empty(n)
    for i in range(blocks):
        lo, hi = i * n // blocks, (i + 1) * n // blocks
        vals = X[lo:hi] @ GT
        kb = vals.argmax(axis=1)
        ku[lo:hi] = kb
        best[lo:hi] = vals[urows[:hi - lo], kb]
    return ku, best


@lru_cache(maxsize=None)
def _key_weights(n: int) -> np.ndarray:
    """The belief hash's ``n`` weights: odd pseudo-random 64-bit integers from a fixed seed
    (the first ``n`` of one stream, so every width gets the same leading weights)."""
    w = (np.random.default_rng(_KEY_SEED).integers(0, 2**64, size=n, dtype=np.uint64)
         | np.uint64(1)).view(np.int64)
    w.setflags(write=False)
    return w


def _keys(X: np.ndarray) -> np.ndarray:
    """One 64-bit hash per row of an int64 array: the row's sum weighted by
    :func:`_key_weights`, modulo 2^64 (numpy's integer products wrap). Structured weights
    are not enough (the first version summed the total, the first moment and the mass on even
    states: ``[1/2, 0, 0, 1/2]`` and ``[0, 1/2, 1/2, 0]`` collided, and the backups then shared
    one successor vector between different beliefs). With pseudo-random odd weights two
    distinct rows collide only when their difference is orthogonal to the weights modulo
    2^64: about 2^-64 for a given difference with an odd entry, at most 2^-34 for any
    difference of beliefs rounded to 1e-9 (whose entries are below 2^30). Grouping rows
    checks them anyway (:func:`_group_rows`); :func:`_merge` does not, where a collision
    could only leave a new belief out of the set."""
    return X @ _key_weights(X.shape[1])


def _groups(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(keys, return_index=True, return_inverse=True)[1:]``: the first row of each
    distinct key (keys in increasing order) and each row's group. numpy sorts stably for the
    first rows; here a faster unstable sort is enough, the first row of a group being its
    smallest index."""
    order = np.argsort(keys)
    ks = keys.take(order)
    new = np.empty(len(keys), dtype=bool)
    new[:1] = True
    np.not_equal(ks[1:], ks[:-1], out=new[1:])
    first = np.minimum.reduceat(order, np.flatnonzero(new)) if len(keys) else order
    inv = np.empty(len(keys), dtype=np.int64)
    inv[order] = np.cumsum(new) - 1
    return first, inv


def _group_rows(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact groups of equal rows of an int64 array: the first row of each group and each
    row's group (:func:`_groups` of the rows' keys, checked entry by entry: should two
    distinct rows ever share a key, the rows are grouped by their bytes instead)."""
    first, inv = _groups(_keys(X))
    if (X.take(first.take(inv), axis=0) == X).all():
        return first, inv
    _, first, inv = np.unique(X.view(np.dtype((np.void, X.itemsize * X.shape[1]))).ravel(),
                              return_index=True, return_inverse=True)
    return first, inv.reshape(-1)


def _rounded(B: np.ndarray) -> np.ndarray:
    """Beliefs as the integers they are compared by (rounded to :data:`DECIMALS`)."""
    return np.rint(B * 10.0**DECIMALS).astype(np.int64)


def _belief_keys(B: np.ndarray) -> np.ndarray:
    return _keys(_rounded(B))


def _merge(B: np.ndarray, w: np.ndarray, new: np.ndarray, nw: np.ndarray, cap: int):
    """``B`` with the rows of ``new`` it does not hold yet (heaviest first, up to ``cap`` rows in
    all); a repeated row keeps its largest weight."""
    if not len(new) or len(B) >= cap:
        return B, w
    kb, kn = _belief_keys(B), _belief_keys(new)
    order = np.lexsort((-nw, kn))                     # by key, heaviest first within a key
    kn_s = kn[order]
    firsts = order[np.r_[True, kn_s[1:] != kn_s[:-1]]]
    fresh = firsts[~np.isin(kn[firsts], kb, kind="sort")]
    fresh = fresh[np.argsort(-nw[fresh], kind="stable")][:cap - len(B)]
    fresh = np.sort(fresh)
    if not len(fresh):
        return B, w
    return np.vstack([B, new[fresh]]), np.concatenate([w, nw[fresh]])


def _distinct(G: np.ndarray, acts: np.ndarray):
    """A sweep's vectors (one per belief) as the next sweep takes them: all of them in small
    sets (:data:`DEDUP_AFTER`), else the distinct ones; and the belief each one is from."""
    if len(G) <= DEDUP_AFTER:
        return G, acts, np.arange(len(G))
    idx = _first_of_each(G, acts)
    if len(idx) == len(G):                  # all distinct (idx is then 0, 1, ...)
        return G, acts, idx
    return np.ascontiguousarray(G.take(idx, axis=0)), acts.take(idx), idx


def _first_of_each(G: np.ndarray, acts: np.ndarray) -> np.ndarray:
    """The row of the first appearance of each distinct (vector, action) pair, in order (rows
    compared byte for byte: exact; a dict of the rows' bytes on a few rows, where grouping
    them costs more)."""
    if len(G) <= FEW_VECTORS:
        first: dict[tuple[bytes, int], int] = {}
        for i, (row, a) in enumerate(zip(G, acts.tolist())):
            first.setdefault((row.tobytes(), a), i)
        return np.fromiter(first.values(), dtype=np.int64, count=len(first))
    X = np.empty((len(G), G.shape[1] + 1))
    X[:, :-1] = G
    X[:, -1] = acts
    first, _ = _group_rows(X.view(np.int64))          # the float64 bits: byte for byte
    first.sort()
    return first


def _unique_vectors(G: np.ndarray, acts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct (vector, action) pairs, in order of first appearance."""
    idx = _first_of_each(G, acts)
    if len(idx) == len(G):                  # all distinct (idx is then 0, 1, ...)
        return G, acts
    return np.ascontiguousarray(G.take(idx, axis=0)), acts.take(idx)
