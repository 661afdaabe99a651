"""A compile's abstract actions solved on a Dask cluster (``khc compile --executor dask``).

The only module of khc that imports dask (its ``distributed`` package, the optional extra
``khc[dask]``), and only when a compile asks for a cluster: khc imports and runs without it.

:class:`Cluster` connects to a running scheduler (a short timeout; an address that cannot be
reached is a usage error, exit 2); :meth:`Cluster.solvers` is the build's
:data:`khc.hierarchy.build.SolversFactory`, so the build consults the cache and drops
duplicate problems before anything is submitted, exactly as for the local process pool. Each
level's tasks go to the cluster as the level is built, batched (:func:`batch_size`) so that
the scheduler's cost per batch stays a small share of the batch's work, and the answers are
handed back as they arrive (the progress lines go on while the cluster works).

A batch is a pure function of its tasks (each solve's random stream comes from its content
key), submitted under a key made of its tasks' keys, with :data:`RETRIES`: a worker that dies
mid-batch has the batch run again elsewhere (the scheduler does that by itself up to its
``allowed-failures``), and the artefact is the same bytes as a local compile's.
docs/hierarchy.md, "Dask", says how to use it and why it is so.
"""

from __future__ import annotations

import hashlib
import math
import pickle
import queue
import socket
import time
import zlib
from contextlib import ExitStack

from khc import __version__
from khc.errors import KhcError, UsageError
from khc.hierarchy.build import DoneFn, solve_and_simulate

#: What to install for ``--executor dask``.
INSTALL = "pip install 'khc[dask]'"
#: Seconds to reach the scheduler (and for it to have a worker) before a compile gives up.
CONNECT_TIMEOUT_S = 5.0
#: The work a batch is sized to, in seconds of its workers' time (from the answers so far): a
#: batch costs the scheduler and the network a few milliseconds whatever it holds (measured in
#: docs/hierarchy.md, "Dask"), so 0.5 s keeps that share around 1 %.
BATCH_S = 0.5
#: Tasks in a batch before any answer says how long a task takes.
FIRST_BATCH = 4
#: Batches per worker thread, at least, while the tasks still to come allow: a worker that
#: finishes its batch has the next one waiting, and one slow batch does not leave the others idle.
SPREAD = 2
#: Seconds without an answer after which a compile checks that the cluster still has a worker.
PATIENCE_S = 30.0
#: Seconds the cluster's thread count is taken as known (:meth:`Cluster.threads`).
THREADS_TTL_S = 2.0
#: Re-runs of a batch that raised (a worker that died is handled by the scheduler on its own).
RETRIES = 2


class ClusterError(KhcError):
    """The cluster could not finish the compile's solves (workers kept dying, the scheduler
    went away): the job failed on its own terms, exit 1."""

    exit_code = 1


class WorkerMismatch(Exception):
    """Raised on a worker whose khc or solver is not the compile's: its answers would not be
    the ones the cache keys (and a local compile) stand for."""


def _distributed():
    try:
        import distributed
    except ImportError:
        raise UsageError("--executor dask needs the 'distributed' package, which is not "
                         f"installed: {INSTALL}") from None
    return distributed


def identity(solver: str) -> tuple[str, str]:
    """What a worker must share with the compile for its answers to be the compile's: the khc
    version and the solver backend's revision (what the cache key records)."""
    from khc.solvers import get

    return __version__, str(get(solver).revision)


def pack(tasks: list[tuple]) -> bytes:
    """A batch as it travels: its tasks pickled and deflated. Their dense matrices are mostly
    zeros: 3x3x3's 237 tasks are 80 MB pickled, 2.4 MB deflated (zlib level 1, ~1 ms a task),
    which the scheduler and the network carry without complaint (dask warns from 10 MB)."""
    return zlib.compress(pickle.dumps(tasks, protocol=pickle.HIGHEST_PROTOCOL), 1)


def solve_batch(packed: bytes, expected: tuple[str, str]) -> list[tuple[dict, float]]:
    """Run on a worker: :func:`solve_and_simulate` of each task of a :func:`pack`-ed batch,
    with the seconds it took. Pure: the same tasks give the same answers wherever and however
    often they run."""
    tasks = pickle.loads(zlib.decompress(packed))
    if tasks:
        here = identity(tasks[0][4]["solver"])
        if here != tuple(expected):
            raise WorkerMismatch(f"this worker runs khc {here[0]} (solver revision {here[1]}), "
                                 f"the compile khc {expected[0]} (revision {expected[1]})")
    out = []
    for task in tasks:
        t0 = time.perf_counter()
        entry = solve_and_simulate(task)
        out.append((entry, time.perf_counter() - t0))
    return out


def batch_size(per_task: float | None, left: int, threads: int, batch_s: float = BATCH_S) -> int:
    """How many tasks the next batch takes: enough for ``batch_s`` of work at ``per_task``
    seconds a task (:data:`FIRST_BATCH` before any is known), but no more than spreads the
    ``left`` tasks known to come over :data:`SPREAD` batches per worker thread.

    >>> batch_size(None, 100, 2), batch_size(0.005, 1000, 2), batch_size(0.005, 40, 2)
    (4, 100, 10)
    """
    want = FIRST_BATCH if per_task is None else max(1, int(batch_s / max(per_task, 1e-6)))
    spread = math.ceil(left / (SPREAD * max(threads, 1)))
    return max(1, min(want, spread))


def _probe(host: str, port: int, timeout: float) -> str | None:
    """Why ``host:port`` takes no TCP connection (None when it does): a closed port answers at
    once, where the Dask client would retry until its timeout."""
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except (OSError, OverflowError) as exc:
        return str(exc) or type(exc).__name__
    return None


class Cluster:
    """A connection to a running Dask scheduler, for one or more compiles; a context manager
    that closes it. Raises :class:`khc.errors.UsageError` (one line) when ``distributed`` is
    not installed, the address is malformed or cannot be reached within ``timeout`` seconds, or
    the scheduler has no worker by then.

    >>> with Cluster("tcp://127.0.0.1:8786") as cluster:                    # doctest: +SKIP
    ...     compile_world("w.kh", options, solvers=cluster.solvers)
    """

    def __init__(self, address: str, *, timeout: float = CONNECT_TIMEOUT_S,
                 batch_s: float = BATCH_S) -> None:
        distributed = _distributed()
        from distributed.comm import parse_address, parse_host_port

        self.address, self.batch_s = address.strip(), batch_s
        self._threads: tuple[float, int] | None = None
        try:
            scheme, location = parse_address(self.address)
            host_port = parse_host_port(location) if scheme in ("tcp", "tls") else None
        except ValueError as exc:
            raise UsageError(f"--scheduler {address!r}: {exc} (expected tcp://HOST:PORT)") \
                from None
        where = f"the Dask scheduler at {self.address}"
        if host_port is not None:
            why = _probe(*host_port, timeout)
            if why is not None:
                raise UsageError(f"cannot reach {where}: {why} (is it running? start one "
                                 f"with: dask scheduler --port {host_port[1]})")
        try:
            self.client = distributed.Client(self.address, timeout=timeout,
                                             set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise UsageError(f"cannot reach {where} within {timeout:g} s: {exc}") from None
        try:
            self.client.wait_for_workers(1, timeout=timeout)
        except (OSError, TimeoutError):
            self.close()
            raise UsageError(f"{where} has no worker after {timeout:g} s (start some with: "
                             f"dask worker {self.address})") from None

    def threads(self) -> int:
        """The worker threads the scheduler knew of at most :data:`THREADS_TTL_S` ago (asking
        is a round trip to the scheduler, and a level offers hundreds of tasks a second)."""
        now = time.monotonic()
        if self._threads is None or now - self._threads[0] > THREADS_TTL_S:
            workers = self.client.scheduler_info().get("workers", {})
            self._threads = now, sum(int(w.get("nthreads", 1)) for w in workers.values()) or 1
        return self._threads[1]

    def solvers(self, stack: ExitStack, jobs: int) -> DaskSolving:
        """A build's solvers on this cluster (``jobs`` is the local pool's: unused)."""
        return DaskSolving(self, stack)

    def close(self) -> None:
        self.client.close()

    def __enter__(self) -> Cluster:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class DaskSolving:
    """One build's tasks on a :class:`Cluster` (a :class:`khc.hierarchy.build.Solvers`): they
    are queued as offered and submitted in batches (:func:`batch_size`); answers are taken as
    they arrive, during :meth:`offer` (without waiting) and in :meth:`finish`. Batches still
    running when the build stops (an error, Ctrl-C) are cancelled."""

    def __init__(self, cluster: Cluster, stack: ExitStack) -> None:
        self.cluster, self.client = cluster, cluster.client
        self.name = f"the Dask cluster at {cluster.address}"
        self.where = f"workers of {self.name}"
        self.in_workers = 0
        #: batches submitted so far (:func:`batch_size` decides their sizes)
        self.batches = 0
        self.pending: list[tuple] = []
        self.inflight: list = []
        #: the futures of the batches done, in the order they finished
        self.arrived: queue.Queue = queue.Queue()
        #: the workers' seconds over the tasks answered; the seconds this process waited
        self.spent, self.answered, self.waited = 0.0, 0, 0.0
        self.expected: tuple[str, str] | None = None
        stack.callback(self._cancel)

    def _cancel(self) -> None:
        if self.inflight:
            self.client.cancel(self.inflight)
            self.inflight = []

    def _per_task(self) -> float | None:
        return self.spent / self.answered if self.answered else None

    def _submit(self, tasks: list[tuple]) -> None:
        if self.expected is None:
            self.expected = identity(tasks[0][4]["solver"])
        digest = hashlib.sha256("\n".join(t[-1] for t in tasks).encode())
        digest.update("/".join(self.expected).encode())
        # the key names the batch's content: the same batch from another compile on this
        # cluster, while it is held, is the same answer (and is computed once)
        future = self.client.submit(solve_batch, pack(tasks), self.expected,
                                    key=f"khc-aa-{digest.hexdigest()[:40]}", pure=True,
                                    retries=RETRIES)
        self.inflight.append(future)
        # called on the client's own thread once the batch is done (or has failed)
        future.add_done_callback(self.arrived.put)
        self.batches += 1

    def _send(self, left: int) -> None:
        """Submit full batches from the queue, ``left`` tasks being known to come in all."""
        threads = self.cluster.threads()
        while self.pending:
            n = batch_size(self._per_task(), left, threads, self.cluster.batch_s)
            if len(self.pending) < n:
                return
            batch, self.pending = self.pending[:n], self.pending[n:]
            left -= n
            self._submit(batch)

    def _take(self, future, done: DoneFn) -> None:
        distributed = _distributed()
        self.inflight.remove(future)
        try:
            answers = future.result()
        except WorkerMismatch as exc:
            raise UsageError(f"{self.name}: {exc}; install this khc on every worker "
                             f"({INSTALL})") from None
        except distributed.KilledWorker as exc:
            raise ClusterError(f"{self.name}: workers kept dying while solving a batch of "
                               f"abstract actions ({exc}); see the workers' logs (memory?)") \
                from None
        except (distributed.client.FutureCancelledError, OSError) as exc:
            raise ClusterError(f"{self.name}: lost the batch of abstract actions "
                               f"({type(exc).__name__}: {exc}); is the scheduler still up?") \
                from None
        for entry, seconds in answers:
            self.spent += seconds
            self.answered += 1
            self.in_workers += 1
            done(entry)

    def offer(self, task: tuple, done: DoneFn, coming: int) -> None:
        self.pending.append(task)
        self._send(len(self.pending) + coming)
        while True:
            try:
                future = self.arrived.get_nowait()
            except queue.Empty:
                return
            self._take(future, done)

    def finish(self, done: DoneFn) -> None:
        self._send(len(self.pending))                # the whole queue: it is all known now
        while self.inflight:
            t0 = time.perf_counter()
            try:
                future = self.arrived.get(timeout=PATIENCE_S)
            except queue.Empty:
                # batches wait for a worker forever: say so rather than hang in silence
                if not self.client.scheduler_info().get("workers"):
                    raise ClusterError(f"{self.name} has had no worker for {PATIENCE_S:g} s "
                                       f"with {len(self.inflight)} batch(es) of abstract "
                                       "actions to solve") from None
                continue
            finally:
                self.waited += time.perf_counter() - t0
            self._take(future, done)
