"""``khc compile --executor dask``: a real ``dask.distributed`` scheduler with two worker
processes on 127.0.0.1 solves the abstract actions, and the artefact is the local compile's,
byte for byte; also when a worker is killed mid-compile. A closed port, a malformed address, a
worker running other code and a khc without ``distributed`` are one-line errors (exit 2).

The cluster tests are skipped where ``distributed`` is not installed (``pip install
'khc[dask]'``, part of the ``test`` extra); the others run everywhere."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
from contextlib import ExitStack
from pathlib import Path

import pytest

from khc.hierarchy.cluster import INSTALL, WorkerMismatch, batch_size, pack, solve_batch

ROOT = Path(__file__).resolve().parent.parent
PAPER12 = ROOT / "examples" / "paper12.kh"

try:
    import distributed
except ImportError:
    distributed = None

needs_distributed = pytest.mark.skipif(
    distributed is None, reason=f"the Dask tests need the 'distributed' package ({INSTALL})")

#: Seconds any one compile or cluster operation of these tests may take before it fails.
BOUND_S = 120
#: A time limit no solve reaches: one that stopped where a busy worker got to would make the
#: artefacts differ for a reason that is not the executor's.
NO_LIMIT = {"time_limit": 600.0}


def _bounded(fn, *args, seconds: float = BOUND_S, **kw):
    """``fn(*args, **kw)`` in a thread that must end within ``seconds`` (no test hangs)."""
    out: dict = {}

    def target() -> None:
        try:
            out["value"] = fn(*args, **kw)
        except BaseException as exc:  # handed to the test below, raised there
            out["error"] = exc

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), f"{fn.__name__} did not end within {seconds} s"
    if "error" in out:
        raise out["error"]
    return out["value"]


def _khc(*argv: str, timeout: float = BOUND_S, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "khc", *argv], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout, **kw)


@pytest.fixture(scope="module", autouse=True)
def _no_thread_left():
    """Leave the test process with the threads it had: distributed keeps two one-thread
    executors alive once used ("Dask-Offload", and "Dask-Callback-Thread" for futures' done
    callbacks, which khc.hierarchy.cluster uses), and a process with another thread
    starts its local workers by spawning rather than forking (khc.hierarchy.build.start_method),
    which the tests after this module must not see. Its replacement starts no thread until
    used."""
    yield
    if distributed is None:
        return
    from concurrent.futures import ThreadPoolExecutor

    from distributed import Future, utils

    utils._offload_executor.shutdown(wait=True)
    utils._offload_executor = ThreadPoolExecutor(max_workers=1,
                                                 thread_name_prefix="Dask-Offload")
    if Future._cb_executor is not None:
        Future._cb_executor.shutdown(wait=True)
        Future._cb_executor = None                 # made again on the next callback
    left = [t.name for t in threading.enumerate() if t is not threading.main_thread()]
    assert not left, f"threads left running: {left}"


@pytest.fixture(scope="module")
def cluster():
    """A scheduler and two single-threaded worker processes (nannies restart a killed one),
    on 127.0.0.1 only; the workers import this checkout's khc (they inherit sys.path)."""
    c = _bounded(distributed.LocalCluster, n_workers=2, processes=True, threads_per_worker=1,
                 host="127.0.0.1", dashboard_address=None)
    try:
        yield c
    finally:
        _bounded(c.close)


@pytest.fixture(scope="module")
def world222(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("w") / "w222.kh"
    r = _khc("gen", "--config", "2x2x2", "-o", str(path))
    assert r.returncode == 0, r.stderr
    return path


def _compile(world: Path, out: Path, **kw):
    from khc.hierarchy.compile import compile_world, options_from, write_artefact

    compiled = compile_world(world, options_from(**NO_LIMIT), **kw)
    write_artefact(compiled, out)
    return compiled.hierarchy


@pytest.fixture(scope="module")
def local_bytes(world222, tmp_path_factory):
    """The local compile's artefacts (one process), the reference every cluster compile must
    equal."""
    d = tmp_path_factory.mktemp("local")
    out = {}
    for name, world in (("paper12", PAPER12), ("w222", world222)):
        _compile(world, d / f"{name}.hpomdp", jobs=1, cache_dir=False)
        out[name] = (d / f"{name}.hpomdp").read_bytes()
    return out


# ----------------------------------------------------------------------- without a cluster
def test_batch_sizes() -> None:
    """Tiny tasks are batched up to the target work; the batches spread over the workers."""
    assert batch_size(None, 1000, 2) == 4                     # nothing known yet
    assert batch_size(0.001, 10_000, 2, batch_s=0.5) == 500   # 0.5 s of 1-ms tasks
    assert batch_size(0.001, 40, 2, batch_s=0.5) == 10        # 2 batches per worker thread
    assert batch_size(2.0, 1000, 2, batch_s=0.5) == 1         # a long task goes alone
    assert batch_size(0.001, 1, 8) == 1


def test_a_worker_running_other_code_refuses_the_batch() -> None:
    from khc.hierarchy.build import Options

    task = (None, 1, 1, [], {"solver": Options().solver}, "0" * 64)
    with pytest.raises(WorkerMismatch, match="this worker runs khc"):
        solve_batch(pack([task]), ("0.0.0-other", "x"))


def test_without_distributed_the_option_says_what_to_install(tmp_path) -> None:
    """khc runs without ``distributed``; asking for it is one line naming the extra, exit 2."""
    code = ("import sys\n"
            "sys.modules['distributed'] = None   # as if not installed: importing it fails\n"
            "from khc.cli.main import main\n"
            f"sys.exit(main(['compile', {str(PAPER12)!r}, '-o', {str(tmp_path / 'x')!r}, "
            "'--executor', 'dask', '--scheduler', 'tcp://127.0.0.1:8786']))\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=BOUND_S)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and INSTALL in lines[0], r.stderr
    assert not (tmp_path / "x").exists()


def test_a_local_compile_imports_no_dask(tmp_path) -> None:
    code = ("import sys\n"
            "from khc.cli.main import main\n"
            f"code = main(['compile', {str(PAPER12)!r}, '-o', {str(tmp_path / 'p.hpomdp')!r}, "
            "'--no-cache'])\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))\n"
            "sys.exit(code)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=BOUND_S)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[]"


@pytest.mark.parametrize("argv, message", [
    (["--executor", "dask"], "needs --scheduler"),
    (["--scheduler", "tcp://127.0.0.1:8786"], "are for --executor dask"),
])
def test_executor_options_go_together(argv, message, tmp_path) -> None:
    r = _khc("compile", str(PAPER12), "-o", str(tmp_path / "x.hpomdp"), *argv)
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr


# ------------------------------------------------------------------- errors at the start
def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]          # nothing listens there once it is closed


@needs_distributed
@pytest.mark.parametrize("address, message", [
    (None, "cannot reach the Dask scheduler at tcp://127.0.0.1:"),
    ("127.0.0.1", "expected tcp://HOST:PORT"),
])
def test_an_unreachable_scheduler_is_one_line_at_the_start(address, message, tmp_path) -> None:
    address = address or f"tcp://127.0.0.1:{_closed_port()}"
    out = tmp_path / "x.hpomdp"
    r = _khc("compile", str(PAPER12), "-o", str(out), "--executor", "dask",
             "--scheduler", address, "--connect-timeout", "2", timeout=30)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], r.stderr
    assert "level" not in r.stderr and not out.exists()     # nothing was compiled


@needs_distributed
def test_a_scheduler_without_workers_is_one_line_at_the_start() -> None:
    from khc.errors import UsageError
    from khc.hierarchy.cluster import Cluster

    bare = _bounded(distributed.LocalCluster, n_workers=0, processes=False, protocol="tcp://",
                    host="127.0.0.1", dashboard_address=None)
    try:
        with pytest.raises(UsageError, match="has no worker after 1 s"):
            _bounded(Cluster, bare.scheduler_address, timeout=1)
    finally:
        _bounded(bare.close)


# --------------------------------------------------------------------- through a cluster
@needs_distributed
def test_paper12_through_the_cli_is_the_local_artefact(cluster, local_bytes, tmp_path) -> None:
    out = tmp_path / "p12.hpomdp"
    r = _khc("compile", str(PAPER12), "-o", str(out), "--no-cache", "--time-limit", "600",
             "--executor", "dask", "--scheduler", cluster.scheduler_address)
    assert r.returncode == 0, r.stderr
    assert out.read_bytes() == local_bytes["paper12"]
    # the progress lines, as a local compile prints them, then the summary
    assert [ln.split(":")[0] for ln in r.stderr.splitlines()[:3]] == \
        ["level 3", "level 2", "level 1"], r.stderr
    assert f"8 solved, 8 of them in workers of the Dask cluster at {cluster.scheduler_address}" \
        in r.stderr


@needs_distributed
def test_a_generated_world_is_solved_once_and_batched(cluster, local_bytes, world222,
                                                      tmp_path) -> None:
    from khc.hierarchy.cluster import Cluster

    made = []
    progress = []
    with Cluster(cluster.scheduler_address, timeout=10) as c:
        def solvers(stack: ExitStack, jobs: int):
            made.append(c.solvers(stack, jobs))
            return made[-1]

        cache = tmp_path / "cache"
        h = _bounded(_compile, world222, tmp_path / "a.hpomdp", cache_dir=cache,
                     solvers=solvers, progress=lambda *a: progress.append(a))
        assert (tmp_path / "a.hpomdp").read_bytes() == local_bytes["w222"]
        # every distinct problem went to the cluster once (duplicates were dropped before)
        assert h.stats["solved"] == made[0].in_workers == 67
        assert h.stats["shared"] == 45
        # tiny tasks travel in batches, not one by one
        assert made[0].batches <= made[0].in_workers / 2
        # progress came as answers arrived: each level's count rose to its total
        assert {d for d, done, total in progress if 0 < done < total} >= {3}
        # the content cache is consulted before anything is submitted
        h2 = _bounded(_compile, world222, tmp_path / "b.hpomdp", cache_dir=cache,
                      solvers=solvers)
        assert made[1].in_workers == 0 and made[1].batches == 0
        assert h2.stats["solved"] == 0 and h2.stats["cached"] == 112
    assert (tmp_path / "b.hpomdp").read_bytes() == local_bytes["w222"]


@needs_distributed
def test_a_worker_running_other_code_is_a_usage_error(cluster, tmp_path) -> None:
    from khc.errors import UsageError
    from khc.hierarchy.cluster import Cluster

    with Cluster(cluster.scheduler_address, timeout=10) as c:
        def solvers(stack: ExitStack, jobs: int):
            s = c.solvers(stack, jobs)
            s.expected = ("0.0.0-other", "x")      # what a worker with another khc would see
            return s

        with pytest.raises(UsageError, match="install this khc on every worker"):
            _bounded(_compile, PAPER12, tmp_path / "x.hpomdp", cache_dir=False,
                     solvers=solvers)


@needs_distributed
def test_a_worker_killed_mid_compile_changes_nothing(cluster, local_bytes, world222,
                                                     tmp_path) -> None:
    """SIGKILL the worker process that holds batches once the first answers are in: the
    scheduler runs its batches again elsewhere, and the artefact is the same bytes."""
    from khc.hierarchy.cluster import Cluster

    killed: dict = {}
    with Cluster(cluster.scheduler_address, timeout=10, batch_s=0.02) as c:
        pids = c.client.run(os.getpid)              # worker address -> its process id

        def progress(level: int, done: int, total: int) -> None:
            if killed or not done:
                return
            busy = {w: keys for w, keys in c.client.processing().items() if keys}
            if not busy:
                return                              # nothing in flight now: try at the next
            victim = max(busy, key=lambda w: len(busy[w]))
            killed.update(address=victim, pid=pids[victim], holding=len(busy[victim]))
            os.kill(pids[victim], signal.SIGKILL)

        _bounded(_compile, world222, tmp_path / "k.hpomdp", cache_dir=False,
                 solvers=c.solvers, progress=progress)
        assert killed and killed["holding"] > 0, "no worker was busy at any answer"
        _bounded(c.client.wait_for_workers, 2, timeout=BOUND_S)   # the nanny restarted it
        with pytest.raises(ProcessLookupError):
            os.kill(killed["pid"], 0)               # it really died (and was reaped)
        assert killed["pid"] not in c.client.run(os.getpid).values()
    assert (tmp_path / "k.hpomdp").read_bytes() == local_bytes["w222"]


def test_the_summary_names_the_executor(tmp_path) -> None:
    r = _khc("compile", str(PAPER12), "-o", str(tmp_path / "p.hpomdp"), "--no-cache",
             "--format", "json", "--jobs", "1")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["executor"] == "local" and summary["solved_in_workers"] == 0
