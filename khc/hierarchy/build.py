"""Build the hierarchy of abstract actions (paper Algorithm 1), bottom-up.

For every internal level (from the one above the bottom up to the level below the root) and
every ordered pair of neighbour nodes ``(s_i, s_j)``, the abstract action ``a_ij`` is a local
POMDP (:mod:`khc.hierarchy.local`) over the level below. It is solved, then simulated ``M``
times from a state drawn uniformly among the children of ``s_i`` (point-mass belief): each run
ends when the policy chooses ``terminate`` or after ``max_steps`` steps, and counts for the parent
of the last local state it was in (``eq:sim-prob``). Those counts over ``M`` are the abstract
action's row ``T(s_i, a_ij, ·)`` at its level; from any other node it changes nothing
(``eq:T-not-s0``); its observation is the node reached (``eq:O-aa``).

The abstract actions of one level are independent: they run in a process pool (or on a Dask
cluster, :mod:`khc.hierarchy.cluster`, through the same :class:`Solvers` seam), and one whose
local POMDP (matrices, rewards, settings) is the same as one already solved, up to a
renumbering of its states, actions and observations (:mod:`khc.hierarchy.canon`), is not
solved again (content-addressed, in memory and on disk); the shared result is mapped back
through each one's numbering. Results never depend on the order they finish in: each solve's
random stream is seeded from the compile seed and its content hash.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import ExitStack, contextmanager
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import Protocol

import numpy as np
import scipy.sparse as sp

from khc import __version__
from khc.fsutil import atomic_write_bytes, user_cache_dir
from khc.hierarchy.canon import Relabelling, canonical
from khc.hierarchy.options import Options
from khc.hierarchy.local import LevelModel, LocalPOMDP, LocalSkeleton, Rewards, \
    local_nodes, local_skeleton
from khc.hierarchy.sst import SST
from khc.weigh import Bottom

#: Bump when what a cache entry means changes (its key or its content).
CACHE_FORMAT = 3


@dataclass(frozen=True, eq=False, slots=True)
class AbstractAction:
    name: str
    level: int
    source: int
    target: int
    #: builds its local POMDP from the level below (:func:`rebuild_local`). Not kept: the
    #: dense local POMDPs of a 10,000-cell world's rooms take 1.6 GB, and what uses one (a
    #: run executing the abstract action) needs a handful; a loaded one returns its verified copy
    make_local: Callable[[], LocalPOMDP]
    alphas: np.ndarray
    alpha_actions: np.ndarray
    #: simulation counts per node of ``level`` (only s_i and its neighbours are non-zero)
    counts: dict[int, int]
    mean_steps: float
    lower: float
    upper: float | None
    solve_time: float
    status: str
    key: str
    cached: bool
    #: :func:`local_digest` of its local POMDP as the compile built it (an artefact's reader
    #: rebuilds the local POMDP and checks it against this)
    digest: str

    @property
    def local(self) -> LocalPOMDP:
        """Its local POMDP (built on each use: keep it while you use it)."""
        return self.make_local()

    def row(self, n_nodes: int, simulations: int) -> np.ndarray:
        return counts_row(self.counts, n_nodes, simulations)


def rebuild_local(level: LevelModel, children_i: np.ndarray, neighbours: tuple[np.ndarray, ...],
                  discount: float, children_j: frozenset[int], rewards: Rewards,
                  names: tuple[str, str]) -> LocalPOMDP:
    """The local POMDP of the abstract action from the node with ``children_i`` to the node
    with ``children_j`` over ``level`` (what the compile built and solved)."""
    return local_skeleton(level, children_i, neighbours, discount).with_goal(
        set(children_j), rewards, names)


def counts_row(counts: dict[int, int], n_nodes: int, simulations: int) -> np.ndarray:
    """An abstract action's row ``T(s_i, a_ij, .)`` from its simulation counts per node."""
    out = np.zeros(n_nodes)
    for k, c in counts.items():
        out[k] = c / simulations
    return out


def problem_digest(m, steps: np.ndarray, n_children: int, n_inside: int) -> str:
    """The sha256 of a local POMDP's problem exactly as numbered: its model's arrays, its
    actions' step counts (``steps``, :func:`_problem`'s) and its blocks' sizes."""
    h = hashlib.sha256(b"khc-local/1\n")
    h.update(np.asarray([n_children, n_inside, m.n_states, m.n_actions, m.n_observations],
                        dtype=np.int64).tobytes())
    h.update(np.asarray([m.discount], dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(steps, dtype=np.float64).tobytes())
    for a in (m.stack("T"), m.stack("Z"), m.stack("R"), m.start):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()


def local_digest(local: LocalPOMDP, level_steps: np.ndarray) -> str:
    """:func:`problem_digest` of ``local`` as numbered (its actions' step counts from
    ``level_steps``, the level's), not of which level nodes its states are.
    Equal digests, equal problems in the same numbering: the build relabels and keys one of
    them only; a reader checks that the local POMDP it rebuilds is the one the compile
    solved."""
    return problem_digest(local.model, _problem(local, level_steps, None)[1], local.n_children,
                          len(local.states))


def _signatures(level, below, below_model: LevelModel, children: list[np.ndarray]
                ) -> list[bytes]:
    """A cheap invariant of every abstract action's local POMDP of ``level``, in the build's
    order (by source, then by neighbour): the sizes of its blocks (children, other states,
    goal states), the sorted step counts of the level's actions that start at its states and,
    over a level of abstract actions, what starts at each goal state (each action's step count
    and the sorted probabilities of its outcomes among the local states, the rest summed).
    Two local POMDPs that are the same problem under a relabelling have the same signature, so
    one whose signature no other action of the level has is the same problem as none of them:
    it is keyed as numbered, without its canonical relabelling (which, with the relabelled
    copy of its dense arrays, was most of building a 10,000-cell world's room level).
    (A signature that separates less only costs a canonical relabelling.)"""
    out = []
    if (below_model.source < 0).all():          # concrete actions: all of them are candidates
        steps = np.sort(below_model.steps).tobytes()
        for i in range(level.size):
            inside, states = local_nodes(children[i], below.neighbours)
            for j in level.neighbours[i]:
                goal = sum(1 for c in children[int(j)].tolist() if c in states)
                out.append(np.asarray([len(inside), len(states), goal], dtype=np.int64)
                           .tobytes() + steps)
        return out
    source, outcomes = below_model.source, below_model.outcomes
    order = np.argsort(source, kind="stable")
    bounds = np.searchsorted(source[order], np.arange(len(below.names) + 1))
    for i in range(level.size):
        inside, states = local_nodes(children[i], below.neighbours)
        acts = np.concatenate([order[bounds[s]:bounds[s + 1]] for s in sorted(states)])
        steps = np.sort(below_model.steps[acts]).tobytes()
        starting: dict[int, tuple] = {}             # a local state's actions, as the goal's

        def at(node: int) -> tuple:
            got = starting.get(node)
            if got is None:
                rows = []
                for a in order[bounds[node]:bounds[node + 1]].tolist():
                    lo, hi = outcomes.indptr[a], outcomes.indptr[a + 1]
                    cols, vals = outcomes.indices[lo:hi], outcomes.data[lo:hi]
                    local = np.asarray([c in states for c in cols.tolist()], dtype=bool)
                    rows.append((float(below_model.steps[a]),
                                 tuple(sorted(vals[local].tolist())),
                                 round(float(vals[~local].sum()), 9)))
                got = starting[node] = tuple(sorted(rows))
            return got

        for j in level.neighbours[i]:
            goal = [c for c in children[int(j)].tolist() if c in states]
            out.append(np.asarray([len(inside), len(states), len(goal)], dtype=np.int64)
                       .tobytes() + steps + repr(sorted(at(c) for c in goal)).encode())
    return out


@dataclass(frozen=True, eq=False, slots=True)
class Hierarchy:
    sst: SST
    bottom: Bottom
    #: ``levels[d]`` is the model of SST level d (``None`` for the root); the bottom level is
    #: the bottom POMDP
    models: tuple[LevelModel | None, ...]
    #: a tuple once built; loaded from an artefact, a sequence that reads each one when first
    #: used (:class:`khc.hierarchy.load.LazyActions`)
    actions: Sequence[AbstractAction]
    options: Options
    stats: dict = field(default_factory=dict)
    #: request skeletons built so far (:meth:`local_skeleton`)
    _skeletons: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def local_skeleton(self, depth: int, states: np.ndarray, with_help: bool) -> LocalSkeleton:
        """What every request's local POMDP over ``states`` of SST level ``depth`` shares,
        whatever its goal (:class:`khc.hierarchy.local.LocalSkeleton`), built once per
        hierarchy: HP's local policies of one sibling group, TLP's final policies over one
        top-level node."""
        states = np.asarray(states, dtype=np.int64)
        key = (depth, states.tobytes(), with_help)
        got = self._skeletons.get(key)
        if got is None:
            got = local_skeleton(self.models[depth], states, self.sst.levels[depth].neighbours,
                                 self.options.discount, with_help=with_help)
            self._skeletons[key] = got
        return got

    def level_actions(self, depth: int) -> list[int]:
        """The indices in :attr:`actions` of SST level ``depth``'s abstract actions, in the
        level model's order, without reading any (a loaded hierarchy's actions are read from
        the artefact when first used: :class:`khc.hierarchy.load.LazyActions`)."""
        levels = getattr(self.actions, "levels", None)
        if levels is None:
            levels = [a.level for a in self.actions]
        return [n for n, level in enumerate(levels) if level == depth]


def bottom_level(bottom: Bottom) -> LevelModel:
    m = bottom.model
    return LevelModel(m.states, m.actions, m.observations,
                      tuple(sp.csr_array(t) for t in m.T), tuple(sp.csr_array(z) for z in m.Z),
                      bottom.nonexec, np.full(m.n_actions, -1, dtype=np.int64),
                      np.ones(m.n_actions))


def abstract_level(names: tuple[str, ...], actions: Sequence, simulations: int) -> LevelModel:
    """The model of the level whose abstract actions are ``actions`` (anything with their
    ``name``, ``source``, ``counts`` and ``mean_steps``: a loaded artefact's summaries, which
    spare reading their policies): each one's row from its source, the simulated outcomes
    (:meth:`LevelModel.abstract`; the identity elsewhere)."""
    n = len(names)
    indptr, indices, data = [0], [], []
    for aa in actions:
        # counts_row's entries, without its dense row (|A| |S| again)
        cols = np.asarray(sorted(k for k, c in aa.counts.items() if c), dtype=np.int64)
        indices.append(cols)
        data.append(np.asarray([aa.counts[k] / simulations for k in cols.tolist()]))
        indptr.append(indptr[-1] + len(cols))
    outcomes = sp.csr_array(
        (np.concatenate(data) if data else np.zeros(0),
         np.concatenate(indices).astype(np.int32) if indices else np.zeros(0, np.int32),
         np.asarray(indptr, dtype=np.int32)), shape=(len(actions), n))
    return LevelModel.abstract(names, tuple(a.name for a in actions),
                               np.asarray([a.source for a in actions], dtype=np.int64),
                               outcomes, np.asarray([a.mean_steps for a in actions]))


def _solve_key_json(options: Options) -> bytes:
    return json.dumps(options.solve_key(), sort_keys=True).encode()


def content_key(local: LocalPOMDP, options: Options, level_steps: np.ndarray,
                relabel: Relabelling | None = None, problem: tuple | None = None,
                solve_key: bytes | None = None, digest: str | None = None) -> str:
    """The cache key: the local POMDP's exact arrays (in the order ``relabel`` gives, when
    given: :mod:`khc.hierarchy.canon`) and its actions' step counts (their
    :func:`problem_digest`), the options and the solver's revision. ``problem`` is
    :func:`_problem`'s answer when the caller has it already, ``digest`` its digest,
    ``solve_key`` the options' part (:func:`_solve_key_json`)."""
    from khc.solvers import get

    if digest is None:
        m, steps = problem or _problem(local, level_steps, relabel)
        digest = problem_digest(m, steps, local.n_children, len(local.states))
    h = hashlib.sha256()
    # the backend's revision: a cache written by a build whose solver gave other vectors for
    # the same model is not this build's answer (same input, same artefact, cache or not)
    h.update(f"khc-aa/{CACHE_FORMAT}/{__version__}/{get(options.solver).revision}\n".encode())
    h.update(solve_key or _solve_key_json(options))
    h.update(b"\n" + digest.encode())
    return h.hexdigest()


def _problem(local: LocalPOMDP, level_steps: np.ndarray, relabel: Relabelling | None):
    """The model to solve and its actions' step counts (``terminate`` and ``help``: 0), in
    ``relabel``'s order when given."""
    steps = np.zeros(local.model.n_actions)
    steps[:len(local.actions)] = level_steps[local.actions]
    if relabel is None:
        return local.model, steps
    return relabel.model(local.model), steps[relabel.actions]


# ------------------------------------------------------------------------------ solve + sim
def solve_task(local: LocalPOMDP, options: Options, level_steps: np.ndarray, key: str,
               problem: tuple | None = None) -> tuple:
    """The task :func:`solve_and_simulate` takes for ``local`` (plain data for the pool):
    ``problem`` (:func:`_problem`) when given, else ``local`` as numbered (what it returns is in
    the same order)."""
    model, steps = problem or _problem(local, level_steps, None)
    return (model, local.n_children, len(local.states), steps.tolist(), asdict(options), key)


def solve_and_simulate(task: tuple) -> dict:
    """Solve one local POMDP and simulate its policy; a plain function for the process pool.

    Returns counts per *local* state index where the runs ended (the caller maps them to
    nodes), the mean concrete steps, the policy and solver statistics.
    """
    model, n_children, n_inside, steps, options_d, key = task
    from khc.solvers import solve

    options = Options(**options_d)
    t0 = time.perf_counter()
    result = solve(model, options.solver, options.settings(), trusted=True)
    solve_time = time.perf_counter() - t0
    policy = result.policy
    rng = np.random.default_rng([options.seed, int(key[:15], 16)])
    T, Z = model.stack("T"), model.stack("Z")
    ends, mean_steps = simulate(T, Z, policy.alphas, policy.actions, n_children, n_inside,
                                np.asarray(steps, dtype=np.float64), options.simulations,
                                options.max_steps, rng)
    return {"key": key, "ends": ends.tolist(), "mean_steps": mean_steps,
            "alphas": np.asarray(policy.alphas).tolist(),
            "alpha_actions": np.asarray(policy.actions).tolist(),
            "lower": float(result.lower), "upper": None if result.upper is None
            else float(result.upper), "solve_time": solve_time, "status": result.status}


def simulate(T: np.ndarray, Z: np.ndarray, alphas: np.ndarray, alpha_actions: np.ndarray,
             n_children: int, n_inside: int, steps: np.ndarray, runs: int, max_steps: int,
             rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """Run ``runs`` simulations of a local policy in lockstep (numpy over the runs).

    Each starts in a child of ``s_i`` drawn uniformly, with a point-mass belief; it follows
    the policy (the alpha vector maximal at its belief), sampling the next state and the
    observation from the local model, and ends on ``terminate`` (the last action), when it
    leaves the local states (``extra``) or after ``max_steps`` steps. Returns how many runs
    ended in each non-special local state (the last one they were in) and the mean number of
    concrete steps (each action weighted by ``steps``).
    """
    n_actions, n_states = T.shape[0], T.shape[1]
    term = n_actions - 1
    state = rng.integers(n_children, size=runs)
    last = state.copy()
    belief = np.zeros((runs, n_states))
    belief[np.arange(runs), state] = 1.0
    active = np.ones(runs, dtype=bool)
    total = np.zeros(runs)
    for _ in range(max_steps):
        idx = np.flatnonzero(active)
        if not len(idx):
            break
        act = alpha_actions[np.argmax(belief[idx] @ alphas.T, axis=1)]
        stop = act == term
        active[idx[stop]] = False
        idx, act = idx[~stop], act[~stop]
        if not len(idx):
            break
        total[idx] += steps[act]
        nxt = _draw_rows(rng, T[act, state[idx]])
        obs = _draw_rows(rng, Z[act, nxt])
        state[idx] = nxt
        inside = nxt < n_inside
        last[idx[inside]] = nxt[inside]
        active[idx[~inside]] = False
        idx, act, obs = idx[inside], act[inside], obs[inside]
        b = np.einsum("ms,mst->mt", belief[idx], T[act]) * Z[act, :, obs]
        norm = b.sum(axis=1)
        ok = norm > 0
        active[idx[~ok]] = False
        belief[idx[ok]] = b[ok] / norm[ok, None]
    ends = np.bincount(last, minlength=n_inside)[:n_inside]
    return ends, float(total.mean())


def _draw_rows(rng: np.random.Generator, p: np.ndarray) -> np.ndarray:
    """One index per row of ``p`` (rows are distributions)."""
    c = np.cumsum(p, axis=1)
    u = rng.random(len(p))[:, None] * c[:, -1:]
    return np.minimum((c <= u).sum(axis=1), p.shape[1] - 1)


# ------------------------------------------------------------------------------------ cache
class Cache:
    """Solved abstract actions by content key: in memory, and as one JSON file per key on disk
    (written atomically, so concurrent compiles can share a folder)."""

    def __init__(self, folder: Path | None) -> None:
        self.folder = folder
        self.memory: dict[str, dict] = {}

    def get(self, key: str) -> dict | None:
        if key in self.memory:
            return self.memory[key]
        if self.folder is None:
            return None
        path = self.folder / key[:2] / f"{key}.json"
        try:
            entry = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None  # absent or damaged: solve again (and overwrite)
        if entry.get("key") != key:
            return None
        self.memory[key] = entry
        return entry

    def put(self, entry: dict) -> None:
        self.memory[entry["key"]] = entry
        if self.folder is None:
            return
        path = self.folder / entry["key"][:2] / f"{entry['key']}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, json.dumps(entry, sort_keys=True).encode())


def default_cache_dir() -> Path:
    return user_cache_dir() / "aa"


# ------------------------------------------------------------------------------------ build
ProgressFn = Callable[[int, int, int], None]  # (level, done, total)
#: Called once per task with :func:`solve_and_simulate`'s answer, in whatever order they finish.
DoneFn = Callable[[dict], None]


class Solvers(Protocol):
    """Where a build's tasks (:func:`solve_task`) are solved: :class:`_Solving` (this process
    and a process pool, the default) or :class:`khc.hierarchy.cluster.DaskSolving` (a Dask
    cluster). The build consults the cache and drops duplicates before it offers a task, so a
    task is always a problem nobody has solved yet. The order answers come in never changes the
    hierarchy (each task's random stream comes from its key)."""

    #: how many tasks were solved elsewhere than in the building process
    in_workers: int
    #: how many submissions those took (tasks travel one by one to a local worker, in batches
    #: to a cluster)
    batches: int
    #: where that was, for the compile summary ("1 worker process", "workers of the Dask
    #: cluster at ...")
    where: str

    def offer(self, task: tuple, done: DoneFn, coming: int) -> None:
        """Take ``task`` while up to ``coming`` more of the level are still being built."""

    def finish(self, done: DoneFn) -> None:
        """Return once every task offered has been answered through ``done``."""


#: Makes a build's :class:`Solvers` from the build's ExitStack (what they start is closed with
#: it) and ``jobs``.
SolversFactory = Callable[[ExitStack, int], Solvers]

#: BLAS / OpenMP thread counts of the worker processes: the workers already use every core,
#: and a multi-threaded BLAS in each of them oversubscribes the machine (2x2x2 at sigma 1.0 on
#: 2 cores: 6.0 s with the library default, 1.1 s with one thread per worker)
_WORKER_THREADS = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: Start worker processes once the abstract actions still to solve at a level are expected
#: (from the mean solve so far) to take this long inline, by how the workers start
#: (:func:`start_method`): a forked worker is ready in ~10-20 ms; a spawned one takes ~0.3-0.5 s
#: to import numpy, scipy and khc, more than a whole small world's abstract actions take. The
#: parent keeps solving while the workers start, and is one of the ``jobs`` processes.
POOL_WORTH_S = {"fork": 0.05, "spawn": 0.4}
#: Tasks handed to each worker ahead of time (so it never waits for the parent).
AHEAD = 2
#: The most bytes of local POMDPs waiting to be solved while a level is built: past it the
#: parent solves from the front before it builds more (a 10,000-cell world's rooms are 327
#: distinct problems of ~5 MB each; queued whole, the queue alone held 1.6 GB)
QUEUE_BYTES = 256 << 20


def start_method() -> str:
    """How workers start: "fork" where it is safe and the parent's BLAS already runs one thread
    (khc's command line sets that before numpy loads), so a worker is ready in milliseconds with
    everything imported; "spawn" otherwise (a fresh interpreter, ~0.3-0.5 s to import numpy,
    scipy and khc), with the thread limits in its environment.

    Forking is safe here only on Linux, from a process with no other thread (a thread holding a
    lock at the fork would leave it held in the child forever)."""
    import multiprocessing
    import threading

    single = all(os.environ.get(k) == v for k, v in _WORKER_THREADS.items())
    if sys.platform.startswith("linux") and single and threading.active_count() == 1 and \
            "fork" in multiprocessing.get_all_start_methods():
        return "fork"
    return "spawn"


@contextmanager
def worker_pool(jobs: int, method: str | None = None):
    """A process pool whose workers use one BLAS/OpenMP thread each, started by ``method``
    (default :func:`start_method`), and that never outlive the work they were started for.

    For spawned workers the limits must be in the environment when a worker imports numpy,
    which is when the pool starts it; the parent's own environment is restored afterwards.

    Every worker runs :func:`_worker_init` first: it ignores SIGINT (a Ctrl-C at the terminal
    reaches the whole process group, and each worker printed its own ``KeyboardInterrupt``
    traceback; the parent is the one that stops) and dies with the parent (killed with SIGKILL
    it left its workers running for ever, holding the terminal's pipes open). When the block
    ends with an exception (Ctrl-C included) the workers are terminated at once rather than
    waited for: their tasks are of no use any more, and a solve may take the whole time limit.
    """
    import multiprocessing

    method = method or start_method()
    saved = {k: os.environ.get(k) for k in _WORKER_THREADS}
    os.environ.update(_WORKER_THREADS)
    # a forked or spawned worker's parent is this process (a forkserver's is the server)
    parent = os.getpid() if method in ("fork", "spawn") else None
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context(method),
                               initializer=_worker_init, initargs=(parent,))
    try:
        yield pool
    except BaseException:
        _stop_workers(pool)
        raise
    finally:
        pool.shutdown()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


#: Linux's ``prctl`` option that sends the calling process a signal when its parent dies
_PR_SET_PDEATHSIG = 1


def _worker_init(parent: int | None) -> None:
    """Run first in every worker process: Ctrl-C is the parent's to handle (it stops the
    workers), and the worker dies with the parent (process ``parent``, when known)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # started with SIGINT blocked (:func:`sigint_deferred`), so that one arriving before this
    # point was held rather than raised; ignored now, it is dropped
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    if parent is not None:
        _die_with_parent(parent)


def _die_with_parent(parent: int) -> None:
    """Make this process end when ``parent`` does: the kernel's parent-death signal on Linux,
    else a thread that polls the parent's id. (A worker waits on its task queue, whose write
    end its siblings hold too, so it never sees the parent go.) The kernel sends the signal when
    the *thread* that started the worker ends: the pool starts its workers from the thread that
    submits to it, the main one in khc, which ends with the process."""
    import signal

    armed = False
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent:          # the parent died before the signal was armed
        os._exit(1)
    if armed:
        return
    import threading

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="khc-parent-watch", daemon=True).start()


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Terminate ``pool``'s workers now (the pool keeps them in ``_processes``, a private
    attribute of :class:`ProcessPoolExecutor` stable since Python 3.8; without it there is
    nothing to stop here and shutdown waits for them)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        proc.terminate()
    for proc in processes:
        proc.join(timeout=2)
        if proc.is_alive():
            proc.kill()
            proc.join()


@contextmanager
def sigint_deferred():
    """Hold SIGINT back from this thread while the block starts worker processes: a process
    starts with its parent's signal mask, so a worker is born with SIGINT blocked and
    :func:`_worker_init` drops one that came in the meantime (a spawned worker takes ~0.3 s
    to import numpy, scipy and khc before its initialiser runs; a Ctrl-C then printed its
    traceback). The parent gets its ``KeyboardInterrupt`` when the block ends."""
    import signal

    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def warm_up() -> bool:
    """A spawned worker's first task: import what solving needs, so that the parent knows
    when the worker is ready to take real ones (a forked one has everything imported)."""
    import importlib

    importlib.import_module("khc.solvers")
    return True


class _Solving:
    """The abstract actions of one level, solved by the parent and, once they are worth it and
    ready, by ``jobs - 1`` worker processes: the parent takes tasks from the front of the
    queue and keeps :data:`AHEAD` tasks per ready worker in flight.

    Tasks may be :meth:`offer`-ed while the level's local POMDPs are still being built: the
    workers then solve the first ones while the parent builds the rest (on 2x2x2 at sigma 1.0
    building them takes ~50 ms, a tenth of the level); :meth:`finish` solves what is left."""

    def __init__(self, stack: ExitStack, jobs: int) -> None:
        self.stack, self.jobs = stack, jobs
        self.pool: ProcessPoolExecutor | None = None
        self.ready: list = []
        #: how many tasks the workers solved (the rest were solved by the parent)
        self.in_workers = 0
        self.method = start_method()
        self.tasks: deque = deque()
        self.queued = 0                  # bytes of the tasks' models in self.tasks
        self.inflight: set = set()
        self.spent, self.solved = 0.0, 0

    @property
    def batches(self) -> int:
        return self.in_workers          # one task per submission, and each is answered

    @property
    def where(self) -> str:
        n = self.jobs - 1
        return f"{n} worker process{'es' if n > 1 else ''}"

    def _start(self) -> None:
        # the workers are started by the first submissions (all of them at the first when
        # forked, one per submission when spawned)
        with sigint_deferred():
            self.pool = self.stack.enter_context(worker_pool(self.jobs - 1, self.method))
            self.ready = [self.pool.submit(warm_up) for _ in range(self.jobs - 1)]

    def _workers(self) -> int:
        """How many workers may be handed tasks: every forked one at once (it is ready in
        milliseconds, and waiting for its warm-up left it idle for up to a whole solve of the
        parent's: ~20 ms of a 2x2x2 sigma 1.0 compile), a spawned one once warm."""
        if self.method == "fork":
            return len(self.ready)
        return sum(f.done() for f in self.ready)

    def _collect(self, finished, done: Callable[[dict], None]) -> None:
        for f in finished:
            self.inflight.discard(f)
            self.in_workers += 1
            done(f.result())

    def _take(self, front: bool):
        task = self.tasks.popleft() if front else self.tasks.pop()
        self.queued -= _task_bytes(task)
        return task

    def _solve_here(self, done: Callable[[dict], None]) -> None:
        t0 = time.perf_counter()
        done(solve_and_simulate(self._take(front=True)))
        self.spent += time.perf_counter() - t0
        self.solved += 1

    def _pump(self, done: Callable[[dict], None], coming: int = 0) -> None:
        """Take the workers' results, start the workers once the tasks queued and ``coming``
        are expected (from the parent's mean solve) to be worth them, and keep them fed."""
        self._collect([f for f in self.inflight if f.done()], done)
        if self.pool is None and self.jobs > 1 and self.solved and \
                self.spent / self.solved * (len(self.tasks) + coming) > \
                POOL_WORTH_S[self.method]:
            self._start()
        if self.pool is not None:
            while self.tasks and len(self.inflight) < AHEAD * self._workers():
                self.inflight.add(self.pool.submit(solve_and_simulate,
                                                   self._take(front=False)))

    def offer(self, task: tuple, done: Callable[[dict], None], coming: int) -> None:
        """Queue ``task`` while the level's other tasks are still being built (up to ``coming``
        more): the workers, if started, get it at once; the parent solves the level's first
        task at once (its time decides whether the workers are worth starting)."""
        self.tasks.append(task)
        self.queued += _task_bytes(task)
        if self.jobs > 1 and self.pool is None and not self.solved:
            self._solve_here(done)
        self._pump(done, coming)
        while self.queued > QUEUE_BYTES and self.tasks:
            self._solve_here(done)
            self._pump(done, coming)

    def finish(self, done: Callable[[dict], None]) -> None:
        """Solve every queued task, the parent from the front, the workers from the back."""
        while self.tasks or self.inflight:
            self._pump(done)
            if self.tasks:
                self._solve_here(done)
            elif self.inflight:
                self._collect(wait(self.inflight, return_when=FIRST_COMPLETED).done, done)


def _task_bytes(task: tuple) -> int:
    """What a task's model takes in memory (its dense ``T``, ``Z`` and ``R``)."""
    m = task[0]
    return sum(m.stack(w).nbytes for w in ("T", "Z", "R"))


def build_hierarchy(bottom: Bottom, sst: SST, options: Options, *, jobs: int = 1,
                    cache: Cache | None = None, progress: ProgressFn | None = None,
                    solvers: SolversFactory | None = None) -> Hierarchy:
    """The hierarchy of ``bottom`` over ``sst``: each level's abstract actions built, and those
    not in ``cache`` solved by ``solvers`` (default :class:`_Solving`: this process and up to
    ``jobs - 1`` worker processes)."""
    cache = cache or Cache(None)
    rewards, solve_key = options.rewards(), _solve_key_json(options)
    models: list[LevelModel | None] = [None] * (sst.depth + 1)
    models[sst.depth] = bottom_level(bottom)
    all_actions: list[AbstractAction] = []
    stats = {"solved": 0, "shared": 0, "cached": 0, "levels": {}}
    with ExitStack() as stack:
        solving = (solvers or _Solving)(stack, jobs)
        for d in range(sst.depth - 1, 0, -1):
            t0 = time.perf_counter()
            level, below = sst.levels[d], sst.levels[d + 1]
            below_model = models[d + 1]
            children = level.children_of(below)
            # the keys offered to the solvers (not their tasks: a level's dense problems, kept
            # until its end, were 1.6 GB of a 10,000-cell compile)
            todo: set[str] = set()
            shared = done = 0
            built = False

            def finished(entry: dict, d: int = d) -> None:
                nonlocal done
                cache.put(entry)
                done += 1
                # while the level is being built the total so far is reported, short of the end
                if progress and (built or done < len(todo)):
                    progress(d, done, len(todo))

            # the tasks go to the solvers as they are built (the workers start on the first
            # ones while the parent builds the rest)
            coming = sum(len(level.neighbours[i]) for i in range(level.size))
            specs = []
            # local POMDPs met at this level, by digest: an equal one (the same problem in the
            # same numbering: most of a large world's) is relabelled and keyed once
            seen: dict[str, tuple[Relabelling, str]] = {}
            # ... and by what they are built from (LocalSkeleton.inputs_digest and the goal)
            built_from: dict[bytes, tuple[str, Relabelling, str]] = {}
            signatures = _signatures(level, below, below_model, children)
            tally = Counter(signatures)
            alone = [tally[x] == 1 for x in signatures]
            for i in range(level.size):
                # every abstract action from s_i shares all but its goal's part
                skeleton = local_skeleton(below_model, children[i], below.neighbours,
                                          options.discount)
                for j in level.neighbours[i]:
                    j = int(j)
                    coming -= 1
                    names = (level.names[i], level.names[j])
                    goal = frozenset(children[j].tolist())
                    make = partial(rebuild_local, below_model, children[i], below.neighbours,
                                   options.discount, goal, rewards, names)
                    # the same skeleton and goal as an abstract action built before: the same
                    # local POMDP, not built again
                    inputs = skeleton.inputs_digest() + skeleton.goal_at(goal).tobytes()
                    got = built_from.get(inputs)
                    if got is not None:
                        digest, relabel, key = got
                        specs.append((i, j, skeleton.states, key, relabel, digest, make))
                        if key in todo:
                            shared += 1
                        elif cache.get(key) is None:       # (solved when first met)
                            raise AssertionError(f"{names}: no answer for {key}")
                        continue
                    local = skeleton.with_goal(set(goal), rewards, names)
                    steps = _problem(local, below_model.steps, None)[1]
                    digest = local_digest(local, below_model.steps)
                    got = seen.get(digest)
                    if got is None and alone[len(specs)]:
                        # the same problem as no other abstract action of the level: keyed as
                        # numbered
                        relabel = Relabelling.identity(local.model)
                        problem = (local.model, steps)
                        key = content_key(local, options, below_model.steps, solve_key=solve_key,
                                          digest=digest)
                        seen[digest] = (relabel, key)
                    elif got is None:
                        relabel = canonical(local, steps)
                        problem = _problem(local, below_model.steps, relabel)
                        key = content_key(local, options, below_model.steps, problem=problem,
                                          solve_key=solve_key)
                        seen[digest] = (relabel, key)
                    else:
                        (relabel, key), problem = got, None
                    built_from[inputs] = (digest, relabel, key)
                    specs.append((i, j, local.states, key, relabel, digest, make))
                    if key in todo:
                        shared += 1      # the same problem as an abstract action solved now
                    elif cache.get(key) is None:
                        problem = problem or _problem(local, below_model.steps, relabel)
                        todo.add(key)
                        solving.offer(solve_task(local, options, below_model.steps, key,
                                                 problem=problem), finished, coming)
                    del local
            built = True
            total = len(todo)
            if progress:
                progress(d, done, total)
            solving.finish(finished)
            level_actions = []
            for i, j, states, key, relabel, digest, make in specs:
                entry = cache.get(key)
                counts: dict[int, int] = {}
                ends = relabel.states_back(np.asarray(entry["ends"], dtype=np.int64))
                for local_state in np.flatnonzero(ends):
                    node = int(below.parent[states[local_state]])
                    counts[node] = counts.get(node, 0) + int(ends[local_state])
                alphas, alpha_actions = relabel.alphas_back(
                    np.asarray(entry["alphas"], dtype=np.float64),
                    np.asarray(entry["alpha_actions"], dtype=np.int64))
                level_actions.append(AbstractAction(
                    f"{level.names[i]}_to_{level.names[j]}", d, i, j, make,
                    alphas, alpha_actions, counts,
                    float(entry["mean_steps"]), float(entry["lower"]), entry["upper"],
                    float(entry["solve_time"]), entry["status"], key, key not in todo, digest))
            stats["solved"] += total
            stats["shared"] += shared
            stats["cached"] += len(specs) - total - shared
            stats["levels"][d] = {"abstract_actions": len(specs), "solved": total,
                                  "time_s": time.perf_counter() - t0}
            models[d] = abstract_level(level.names, level_actions, options.simulations)
            all_actions.extend(level_actions)
        stats["in_workers"] = solving.in_workers
        stats["batches"] = solving.batches
        stats["where"] = solving.where
    return Hierarchy(sst, bottom, tuple(models), tuple(all_actions), options, stats)
