"""The dense backend (:mod:`khc.solvers.dense`) as compiled loops.

A request's local POMDPs have 5-15 states and belief sets of a few tens of points: each of
their sweeps is some twenty numpy calls on arrays of a few hundred entries, and costs the
calls, not the arithmetic (~1 us a call against ~0.1 us of arithmetic). Larger models spend
their backups on gathers and batched matrix-vector products that numpy runs one small product
at a time. Here the same work is loops:

* :func:`solve_small`: a whole solve (``DenseSolver._solve``: the same steps in the same order)
  while the belief set stays small, in one call;
* :func:`prepare`, :func:`backup`, :func:`reevaluate`: the preparation, backups and
  re-evaluations of larger sets (``_Dense``'s), and :func:`bounds`, the first bounds.

They make the same choices as the numpy path: the first best vector of each successor belief,
the first best action, the vector best at ``b T_a`` for the observations ``b`` cannot make, the
old vector where a backup is not better. Their sums run in a fixed order, not BLAS's, so their
vectors may differ from the numpy path's in the last bits, and where two vectors tie at a
belief: the solver runs them only where asked (:attr:`khc.solvers.base.Solver.compiled`, the
planners), and a compile never asks (its artefacts are the same with and without numba).

They are compiled with numba (``pip install 'khc[fast]'``). Without it, :data:`COMPILED` is
false and the solver keeps to numpy; the functions are then plain Python, which only the tests
run.

Array conventions (a prepared chunk of beliefs ``B``, ``N x S``): ``X`` the distinct successor
beliefs; for reachable triple ``i``, ``inv[i]`` its row of ``X``, ``na[i] = n * A + a`` its
belief and action, ``p_o[i]`` its probability; ``q0`` the expected rewards (``N x A``,
``-inf``: the action is left out); ``BT`` the rows ``b T_a`` (``N A x S``); ``J[n * A + a, o]``
the triple of ``(n, a, o)`` (``-1``: not reachable); the model as ``Zt`` (``A x O x S``),
``T`` (``A x S x S``) and ``R`` (``A x S``).
"""

from __future__ import annotations

import time

import numpy as np

try:
    import numba
except ImportError:                         # the optional extra is not installed
    numba = None

#: Whether the loops are compiled (numba is installed).
COMPILED = numba is not None


def _jit(f):
    return numba.njit(cache=True, nogil=True)(f) if COMPILED else f


if COMPILED:
    @numba.njit(cache=True)
    def _now():
        with numba.objmode(t="float64"):
            t = time.perf_counter()
        return t
else:
    _now = time.perf_counter


@_jit
def prepare(B, keep, T, Z, R, eps, scale, weights):
    """The prepared chunk of beliefs ``B``: ``(X, inv, na, p_o, q0, BT, J)``, the reachable
    triples being those of probability above ``eps`` whose action ``keep[n, a]`` allows. The
    successor beliefs are deduplicated exactly: two are the same when their entries rounded at
    ``scale`` are (the hash of :func:`khc.solvers.dense._keys` with ``weights`` finds the
    candidates, their entries decide); the first row of each group stands for it."""
    N, S = B.shape
    nA = T.shape[0]
    nO = Z.shape[2]
    BT = np.zeros((N * nA, S))
    q0 = np.empty((N, nA))
    J = np.full((N * nA, nO), -1, dtype=np.int64)
    po = np.zeros((N * nA, nO))
    m = 0
    for n in range(N):
        for a in range(nA):
            row = n * nA + a
            _predict(B[n], a, T, BT[row])
            if not keep[n, a]:
                q0[n, a] = -np.inf
                continue
            q = 0.0
            for s in range(S):
                if B[n, s] != 0.0:
                    q += B[n, s] * R[a, s]
            q0[n, a] = q
            _observe(BT[row], a, Z, po[row])
            for o in range(nO):
                if po[row, o] > eps:
                    J[row, o] = m
                    m += 1
    na = np.empty(m, dtype=np.int64)
    p_o = np.empty(m)
    Xall = np.empty((m, S))
    for row in range(N * nA):
        for o in range(nO):
            i = J[row, o]
            if i >= 0:
                _posterior(BT[row], row % nA, o, Z, po[row, o], Xall[i])
                na[i] = row
                p_o[i] = po[row, o]
    first, inv, n_groups = _group(Xall, scale, weights)
    X = np.empty((n_groups, S))
    for gi in range(n_groups):
        X[gi, :] = Xall[first[gi], :]
    return X, inv, na, p_o, q0, BT, J


@_jit
def _group(X, scale, weights):
    """Exact groups of the rows of ``X`` by their entries rounded at ``scale``: the first row of
    each group (in order of first appearance), each row's group, and how many groups. An
    open-addressing table of the rows' hashes (:func:`khc.solvers.dense._keys`'s, with
    ``weights``) finds the candidates; their entries decide."""
    m, S = X.shape
    ints = np.empty((m, S), dtype=np.int64)
    size = 2
    while size < 2 * m:
        size *= 2
    slot_key = np.zeros(size, dtype=np.int64)
    slot_group = np.full(size, -1, dtype=np.int64)
    inv = np.empty(m, dtype=np.int64)
    first = np.empty(m, dtype=np.int64)
    n_groups = 0
    for i in range(m):
        key = np.int64(0)
        for t in range(S):
            r = np.int64(np.rint(X[i, t] * scale))
            ints[i, t] = r
            key += r * weights[t]                # modulo 2^64, as numpy's product
        h = (key ^ (key >> 29)) & (size - 1)
        while True:
            gi = slot_group[h]
            if gi < 0:
                slot_key[h] = key
                slot_group[h] = n_groups
                first[n_groups] = i
                inv[i] = n_groups
                n_groups += 1
                break
            if slot_key[h] == key and _same(ints, first[gi], i):
                inv[i] = gi
                break
            h = (h + 1) & (size - 1)
    return first, inv, n_groups


@_jit
def _same(X, i, j):
    """Whether rows ``i`` and ``j`` of ``X`` are equal entry by entry."""
    for t in range(X.shape[1]):
        if X[i, t] != X[j, t]:
            return False
    return True


@_jit
def _values(P, GT, out_k, out_v, cur):
    """Per row of ``P``, the first column ``k`` of ``GT`` (``S x K``) with the largest product
    ``P[row] . GT[:, k]``, and that product (``cur``: room for ``K`` values)."""
    S, K = GT.shape
    for r in range(len(P)):
        cur[:K] = 0.0
        for s in range(S):
            x = P[r, s]
            if x != 0.0:
                for k in range(K):
                    cur[k] += x * GT[s, k]
        kb = 0
        for k in range(1, K):
            if cur[k] > cur[kb]:
                kb = k
        out_k[r] = kb
        out_v[r] = cur[kb]


@_jit
def _vector(a, ks, G, Zt, T, R, g, out, W):
    """``R(s, a) + g sum_t T(s, a, t) sum_o Z(t, a, o) G[ks[o]](t)`` into ``out`` (``W``: room
    for ``S`` values)."""
    S = len(out)
    W[:] = 0.0
    for o in range(len(ks)):
        k = ks[o]
        for t in range(S):
            W[t] += Zt[a, o, t] * G[k, t]
    for s in range(S):
        v = 0.0
        for t in range(S):
            v += T[a, s, t] * W[t]
        out[s] = R[a, s] + g * v


@_jit
def backup(G, X, inv, na, p_o, q0, BT, J, Zt, T, R, g):
    """The point-based backup of a prepared chunk against vectors ``G`` (``K x S``):
    ``(vectors, actions, values, k)``, one row per belief, ``k[n, o]`` being the vector of ``G``
    the chosen action's observation ``o`` takes (for :func:`reevaluate`)."""
    N, nA = q0.shape
    newG = np.empty((N, G.shape[1]))
    act = np.empty(N, dtype=np.int64)
    v = np.empty(N)
    kch = np.empty((N, J.shape[1]), dtype=np.int64)
    _backup(np.ascontiguousarray(G.T), G, X, inv, na, p_o, q0, BT, J, Zt, T, R, g,
            newG, act, v, kch, np.empty(max(len(G), G.shape[1])))
    return newG, act, v, kch


@_jit
def _backup(GT, G, X, inv, na, p_o, q0, BT, J, Zt, T, R, g, newG, act, v, kch, work):
    """:func:`backup` into ``newG, act, v, kch``, ``GT`` being ``G``'s transpose (``work``:
    room for ``max(K, S)`` values)."""
    N, nA = q0.shape
    nO = J.shape[1]
    ku = np.empty(len(X), dtype=np.int64)
    best = np.empty(len(X))
    _values(X, GT, ku, best, work)
    # q(b, a) = expected reward + g sum_o Pr(o | b, a) max_k b_ao . g_k
    acc = np.zeros(N * nA)
    for i in range(len(na)):
        acc[na[i]] += best[inv[i]] * p_o[i]
    one_k = np.empty(1, dtype=np.int64)
    one_v = np.empty(1)
    W = np.empty(G.shape[1])
    for n in range(N):
        a = 0
        qa = q0[n, 0] + g * acc[n * nA]
        for b in range(1, nA):
            qb = q0[n, b] + g * acc[n * nA + b]
            if qb > qa:
                a, qa = b, qb
        row = n * nA + a
        act[n] = a
        v[n] = qa
        # the vector best at b T_a stands in for the observations b cannot make
        _values(BT[row:row + 1], GT, one_k, one_v, work)
        for o in range(nO):
            j = J[row, o]
            kch[n, o] = ku[inv[j]] if j >= 0 else one_k[0]
        _vector(a, kch[n], G, Zt, T, R, g, newG[n], W)


@_jit
def reevaluate(V, src, act, kch, Zt, T, R, g):
    """The choices ``(act, kch)`` of a backup evaluated with newer vectors ``V`` (one per belief;
    vector ``k`` of the backup's input was backed up at belief ``src[k]``): per belief, its
    action and, per observation, the current vector of that belief."""
    N, nO = kch.shape
    out = np.empty((N, V.shape[1]))
    ks = np.empty(nO, dtype=np.int64)
    W = np.empty(V.shape[1])
    for n in range(N):
        for o in range(nO):
            ks[o] = src[kch[n, o]]
        _vector(act[n], ks, V, Zt, T, R, g, out[n], W)
    return out


@_jit
def sweeps(B, G, acts, X, inv, na, p_o, q0, BT, J, Zt, T, R, g, stop, nmax):
    """Up to ``nmax`` sweeps of the backup of the beliefs ``B`` (``N x S``, one prepared chunk)
    from vectors ``G`` of actions ``acts``, as the solver's loop makes them on a small set: a
    belief keeps its old vector where the backup is not better there; the sweeps stop after the
    first whose largest gain at a point is at most ``stop``.

    Returns ``(vectors (N x S), their actions, sweeps made, last gain, converged)``."""
    N, S = B.shape
    gain = -np.inf
    done = 0
    converged = False
    kold = np.empty(N, dtype=np.int64)
    old = np.empty(N)
    work = np.empty(max(N, len(G), S))
    act = np.empty(N, dtype=np.int64)
    v = np.empty(N)
    kch = np.empty((N, J.shape[1]), dtype=np.int64)
    while done < nmax:
        GT = np.ascontiguousarray(G.T)
        _values(B, GT, kold, old, work)
        newG = np.empty((N, S))
        _backup(GT, G, X, inv, na, p_o, q0, BT, J, Zt, T, R, g, newG, act, v, kch, work)
        newA = act.copy()
        gain = -np.inf
        for n in range(N):
            if v[n] < old[n]:
                newG[n, :] = G[kold[n], :]
                newA[n] = acts[kold[n]]
            if v[n] - old[n] > gain:
                gain = v[n] - old[n]
        G = newG
        acts = newA
        done += 1
        if gain <= stop or g == 0.0:
            converged = True
            break
    return G, acts, done, gain, converged


@_jit
def bounds(T, R, g):
    """The solver's first bounds (``0 < g < 1``): the blind policies' exact values
    (``(I - g T_a)^-1 R_a`` per action, a lower bound) and the MDP's optimal Q function (an
    upper bound), by policy iteration from the policy greedy with respect to the first's
    maximum, keeping the old action on ties (:meth:`khc.solvers.dense._Dense.mdp_q`)."""
    nA, S = R.shape
    G = np.empty((nA, S))
    M = np.empty((S, S))
    policy = np.empty(S, dtype=np.int64)
    r = np.empty(S)
    for a in range(nA):
        policy[:] = a
        _system(T, R, g, policy, M, r)
        G[a] = _solve(M, r.copy())
    V = np.empty(S)
    for s in range(S):
        V[s] = G[0, s]
        for a in range(1, nA):
            V[s] = max(V[s], G[a, s])
    Q = _q(T, R, g, V)
    for s in range(S):
        policy[s] = np.argmax(Q[:, s])
    for _ in range(10_000):
        _system(T, R, g, policy, M, r)
        V = _solve(M, r.copy())
        Q = _q(T, R, g, V)
        changed = False
        for s in range(S):
            b = np.argmax(Q[:, s])
            if Q[policy[s], s] < Q[b, s] - 1e-12:
                policy[s] = b
                changed = True
        if not changed:
            break
    return G, Q


@_jit
def _system(T, R, g, policy, M, r):
    """The policy's value equations ``(I - g T_pi) V = R_pi`` into ``M`` and ``r``, state ``s``
    taking action ``policy[s]``."""
    S = len(policy)
    for s in range(S):
        a = policy[s]
        for t in range(S):
            M[s, t] = -g * T[a, s, t]
        M[s, s] += 1.0
        r[s] = R[a, s]


@_jit
def _q(T, R, g, V):
    """``R + g T V``, ``(A, S)``."""
    nA, S = R.shape
    Q = np.empty((nA, S))
    for a in range(nA):
        for s in range(S):
            v = 0.0
            for t in range(S):
                v += T[a, s, t] * V[t]
            Q[a, s] = R[a, s] + g * v
    return Q


#: Systems of at most this many unknowns are solved by the loop of :func:`_solve` (LAPACK's
#: call costs more than their arithmetic), larger ones by LAPACK.
SMALL_SYSTEM = 64


@_jit
def _solve(M, b):
    """``M x = b`` (``M`` is overwritten): Gaussian elimination with partial pivoting for small
    systems, LAPACK (``numpy.linalg.solve``) for the others."""
    n = len(b)
    if n > SMALL_SYSTEM:
        return np.linalg.solve(M, b)
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(M[r, c]) > abs(M[p, c]):
                p = r
        if M[p, c] == 0.0:
            return np.linalg.solve(M, b)        # singular: LAPACK's error
        if p != c:
            for k in range(c, n):
                M[c, k], M[p, k] = M[p, k], M[c, k]
            b[c], b[p] = b[p], b[c]
        for r in range(c + 1, n):
            f = M[r, c] / M[c, c]
            if f != 0.0:
                for k in range(c + 1, n):
                    M[r, k] -= f * M[c, k]
                b[r] -= f * b[c]
    for c in range(n - 1, -1, -1):
        x = b[c]
        for k in range(c + 1, n):
            x -= M[c, k] * b[k]
        b[c] = x / M[c, c]
    return b


#: :func:`solve_small`'s statuses (``CONTINUE``: the belief set outgrew the small ones, the
#: caller goes on from the state returned).
CONVERGED, TIME_LIMIT, ITERATION_LIMIT, PRECISION_REACHED, CONTINUE = range(5)


@_jit
def solve_small(T, Z, Zt, R, start, g, prec, max_beliefs, max_iter, small, deadline,
                fib_deadline, t0, weights, expand_share, round_tol, max_rounds, prune_min,
                fib_iterations, fib_tol, eps, scale, sweeps_per_call):
    """:meth:`khc.solvers.dense.DenseSolver._solve` for ``0 < g < 1`` in one call, while the
    belief set has at most ``small`` points: the same bounds, belief set, sweeps, upper-bound
    tightening and expansion, in the same order (the constants are dense's, passed in).

    Returns ``(status, G, acts, iterations, upper, B, w, expanded, Qu, tightened, rounds,
    loose, history)``; ``history`` rows are ``(time, lower, upper, vectors, beliefs)``. With
    status :data:`CONTINUE` the set has just grown past ``small`` points: ``G`` holds one
    vector per belief of the set before it grew, and the caller's loop goes on from there
    (the next round's sweeps); ``upper`` is then not computed."""
    nA, S = R.shape
    tol = prec * (1.0 - g)
    G, Qu = bounds(T, R, g)
    acts = np.arange(nA)
    B, w = _first_beliefs(start, scale)
    N = len(B)
    expanded = np.zeros(N, dtype=np.bool_)
    thresh = expand_share * prec
    status, it, rounds = ITERATION_LIMIT, 0, 0
    loose = True
    tightened = False
    hist = np.empty((2 * max_rounds + 4, 5))
    nh = 0
    if N > small:
        return (CONTINUE, G, acts, it, np.nan, B, w, expanded, Qu, tightened, rounds, loose,
                hist[:0].copy())
    gain = -np.inf
    X, inv, na, p_o, q0, BT, J = _prepared(B, G, Qu, T, Z, R, eps, scale, weights, prune_min)
    prepared = True
    while True:
        converged = False
        if not prepared:
            X, inv, na, p_o, q0, BT, J = _prepared(B, G, Qu, T, Z, R, eps, scale, weights,
                                                   prune_min)
            prepared = True
        stop = tol * (round_tol if loose else 1.0)
        while it < max_iter:
            G, acts, done, gain, converged = sweeps(B, G, acts, X, inv, na, p_o, q0, BT, J,
                                                    Zt, T, R, g, stop,
                                                    min(max_iter - it, sweeps_per_call))
            it += done
            if converged or _now() >= deadline:
                break
        lower = _best_value(G, start)
        if nh == 0 or lower > hist[nh - 1, 1] + 1e-12:
            if nh == len(hist):
                hist = np.concatenate((hist, np.empty_like(hist)))
            hist[nh, 0] = _now() - t0
            hist[nh, 1] = lower
            hist[nh, 2] = _best_value(Qu, start)
            hist[nh, 3] = len(G)
            hist[nh, 4] = N
            nh += 1
        if not converged:
            status = TIME_LIMIT if it < max_iter else ITERATION_LIMIT
            break
        if _now() >= deadline:
            status = TIME_LIMIT
            break
        if not tightened:
            tightened = True
            _, Qu = _fib(Qu, R, T, Z, start, g, prec, lower, fib_iterations, fib_tol,
                         fib_deadline)
        # the beliefs whose weighted gap may still matter at the start belief
        kbest = np.empty(N, dtype=np.int64)
        vbest = np.empty(N)
        _values(B, np.ascontiguousarray(G.T), kbest, vbest, np.empty(max(len(G), S)))
        todo = np.empty(N, dtype=np.int64)
        n_todo = 0
        for n in range(N):
            if not expanded[n] and w[n] * (_best_value(Qu, B[n]) - vbest[n]) > thresh:
                todo[n_todo] = n
                n_todo += 1
        if n_todo == 0 or rounds >= max_rounds or N >= max_beliefs:
            if loose and gain > tol:
                loose = False          # the last belief set: sweep on to the precision
                continue
            status = CONVERGED
            break
        prepared = False
        rounds += 1
        nb, nw = _successors(B, w, todo[:n_todo], acts[kbest[todo[:n_todo]]], T, Z, eps)
        for i in range(n_todo):
            expanded[todo[i]] = True
        B, w = _merge(B, w, nb, nw * g, max_beliefs, scale, weights)
        if len(B) > N:
            expanded = np.concatenate((expanded, np.zeros(len(B) - N, dtype=np.bool_)))
        N = len(B)
        if N > small:
            return (CONTINUE, G, acts, it, np.nan, B, w, expanded, Qu, tightened, rounds,
                    loose, hist[:nh].copy())
    upper, _ = _fib(Qu, R, T, Z, start, g, prec, lower, fib_iterations, fib_tol, fib_deadline)
    if upper - lower <= prec and status == CONVERGED:
        status = PRECISION_REACHED
    keep_k = _first_of_each(G, acts)
    return (status, G[keep_k].copy(), acts[keep_k].copy(), it, upper, B, w, expanded, Qu,
            tightened, rounds, loose, hist[:nh].copy())


@_jit
def _prepared(B, G, Qu, T, Z, R, eps, scale, weights, prune_min):
    """:func:`prepare` of ``B``, leaving out (on sets of more than ``prune_min`` beliefs x
    actions) the actions that cannot be a backup's choice (:func:`_prune`)."""
    keep = np.ones((len(B), len(R)), dtype=np.bool_)
    if len(B) * len(R) > prune_min:
        _prune(B, G, Qu, keep)
    return prepare(B, keep, T, Z, R, eps, scale, weights)


@_jit
def _best_value(G, b):
    """``max_k G[k] . b``."""
    best = -np.inf
    for k in range(len(G)):
        v = 0.0
        for s in range(len(b)):
            v += G[k, s] * b[s]
        if v > best:
            best = v
    return best


@_jit
def _prune(B, G, Qu, keep):
    """``keep[n, a]``: whether action ``a``'s upper bound at belief ``n`` reaches the lower
    bound there (the others cannot be a backup's choice), the best upper bound always."""
    N, S = B.shape
    nA = len(Qu)
    ub = np.empty(nA)
    for n in range(N):
        low = _best_value(G, B[n])
        top = 0
        for a in range(nA):
            v = 0.0
            for s in range(S):
                v += B[n, s] * Qu[a, s]
            ub[a] = v
            if v > ub[top]:
                top = a
        for a in range(nA):
            keep[n, a] = ub[a] >= low - 1e-9
        keep[n, top] = True


@_jit
def _first_beliefs(start, scale):
    """The first belief set (:func:`khc.solvers.dense._first_beliefs`): the start, then every
    corner it is not; weights 1 for the start and the corners of its support, else 0."""
    S = len(start)
    top = 0
    nonzero = 0
    for s in range(S):
        r = np.rint(start[s] * scale)
        if r != 0.0:
            nonzero += 1
        if r > np.rint(start[top] * scale):
            top = s
    corner = nonzero == 1 and np.rint(start[top] * scale) == scale
    N = S if corner else S + 1
    B = np.zeros((N, S))
    w = np.zeros(N)
    B[0, :] = start
    w[0] = 1.0
    i = 1
    for s in range(S):
        if corner and s == top:
            continue
        B[i, s] = 1.0
        w[i] = 1.0 if start[s] > 0.0 else 0.0
        i += 1
    return B, w


@_jit
def _fib(Q, R, T, Z, start, g, prec, lower, iterations, fib_tol, deadline):
    """FIB iterates from ``Q`` (:meth:`khc.solvers.dense._Dense.fib`): the upper bound at the
    start and the last iterate."""
    up = _best_value(Q, start)
    if up - lower <= prec:
        return up, Q
    nA, S = R.shape
    nO = Z.shape[2]
    tol = prec * (1.0 - g) / g * fib_tol
    col = np.empty((nA, S))
    for _ in range(iterations):
        new = np.zeros((nA, S))
        for a in range(nA):
            for o in range(nO):
                # sum_t T(s, a, t) Z(t, a, o) Q(a', t), then its maximum over a'
                col[:, :] = 0.0
                seen = False
                for t in range(S):
                    z = Z[a, t, o]
                    if z != 0.0:
                        seen = True
                        for s in range(S):
                            x = T[a, s, t] * z
                            if x != 0.0:
                                for b in range(nA):
                                    col[b, s] += x * Q[b, t]
                if seen:
                    for s in range(S):
                        m = col[0, s]
                        for b in range(1, nA):
                            m = max(m, col[b, s])
                        new[a, s] += m
        delta = 0.0
        for a in range(nA):
            for s in range(S):
                v = min(R[a, s] + g * new[a, s], Q[a, s])
                delta = max(delta, abs(v - Q[a, s]))
                new[a, s] = v
        Q = new
        up = _best_value(Q, start)
        if delta <= tol or up - lower <= prec or _now() > deadline:
            break
    return up, Q


@_jit
def _successors(B, w, rows, actions, T, Z, eps):
    """The beliefs reachable in one step from ``B[rows[i]]`` under ``actions[i]``, one per
    observation of probability above ``eps``, with weights ``w * Pr(o | b, a)``."""
    S = B.shape[1]
    nO = Z.shape[2]
    bt = np.empty(S)
    po = np.empty(nO)
    out = np.empty((len(rows) * nO, S))
    ow = np.empty(len(rows) * nO)
    m = 0
    for i in range(len(rows)):
        n, a = rows[i], actions[i]
        _predict(B[n], a, T, bt)
        _observe(bt, a, Z, po)
        for o in range(nO):
            if po[o] > eps:
                _posterior(bt, a, o, Z, po[o], out[m])
                ow[m] = w[n] * po[o]
                m += 1
    return out[:m], ow[:m]


@_jit
def _predict(b, a, T, out):
    """``b T_a`` (the state distribution after action ``a``) into ``out``."""
    S = len(b)
    out[:] = 0.0
    for s in range(S):
        x = b[s]
        if x != 0.0:
            for t in range(S):
                out[t] += x * T[a, s, t]


@_jit
def _observe(bt, a, Z, out):
    """``Pr(o | b, a)`` for every ``o`` into ``out``, from ``bt = b T_a``."""
    out[:] = 0.0
    for t in range(len(bt)):
        x = bt[t]
        if x != 0.0:
            for o in range(len(out)):
                out[o] += x * Z[a, t, o]


@_jit
def _posterior(bt, a, o, Z, p, out):
    """The belief after ``a`` and ``o`` into ``out``, from ``bt = b T_a`` and ``p = Pr(o | b,
    a)``."""
    for t in range(len(bt)):
        out[t] = bt[t] * Z[a, t, o] / p


@_jit
def _merge(B, w, new, nw, cap, scale, weights):
    """``B`` with the rows of ``new`` it does not hold yet (rounded at ``scale``), heaviest
    first, up to ``cap`` rows in all; a repeated new row keeps its largest weight (the
    earliest on ties) (:func:`khc.solvers.dense._merge`)."""
    N, S = B.shape
    m = len(new)
    if m == 0 or N >= cap:
        return B, w
    # the rows of B come first: a group whose first row is one of them is held already
    first, inv, n_groups = _group(np.concatenate((B, new)), scale, weights)
    slot = np.full(n_groups, -1, dtype=np.int64)    # a new group's place in best
    best = np.empty(m, dtype=np.int64)              # per new group, its heaviest row
    n_new = 0
    for j in range(m):
        gi = inv[N + j]
        if first[gi] < N:
            continue
        if slot[gi] < 0:
            slot[gi] = n_new
            best[n_new] = j
            n_new += 1
        elif nw[j] > nw[best[slot[gi]]]:
            best[slot[gi]] = j
    if n_new == 0:
        return B, w
    fresh = best[:n_new]
    order = np.argsort(-nw[fresh], kind="mergesort")[:cap - N]
    chosen = np.sort(fresh[order])
    outB = np.empty((N + len(chosen), S))
    outw = np.empty(N + len(chosen))
    outB[:N] = B
    outw[:N] = w
    for j in range(len(chosen)):
        outB[N + j] = new[chosen[j]]
        outw[N + j] = nw[chosen[j]]
    return outB, outw


@_jit
def _first_of_each(G, acts):
    """The rows of the first appearance of each distinct (vector, action) pair, in order
    (vectors compared by their bits: exact, as :func:`khc.solvers.dense._first_of_each`)."""
    K = len(G)
    bits = G.view(np.int64)
    out = np.empty(K, dtype=np.int64)
    n = 0
    for i in range(K):
        dup = False
        for j in range(n):
            if acts[out[j]] == acts[i] and _same(bits, out[j], i):
                dup = True
                break
        if not dup:
            out[n] = i
            n += 1
    return out[:n]
