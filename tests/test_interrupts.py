"""``khc compile`` interrupted at random moments, with real processes and real signals.

Each trial starts ``python -m khc compile`` on the 2x2x2 world with an empty ``--cache`` and
``--jobs 2``, sends it SIGINT (to its process group, as a Ctrl-C at a terminal does, or to the
parent alone, as ``kill -INT`` does) or SIGKILL (to the parent alone: its workers must not
outlive it) after a delay drawn from a seeded generator across the compile's duration (measured
here, first), and checks what the issue asks (docs/reliability.md):

* the output path holds the previous file (or none), or, when the compile finished before the
  signal, the whole new artefact; the ``.compile.json`` report never describes the other one;
* SIGINT: exit code 130 and one line on stderr ("khc: interrupted"), no traceback;
* no process of the compile is left running;
* every cache file parses as JSON and carries its key (no temporary file is left after SIGINT);
* the next compile with that cache solves exactly the abstract actions the cache lacks and
  writes the bytes of an uninterrupted ``--no-cache`` compile.

The delays start after the time ``python -m khc --version`` takes (measured too): before that
the Python interpreter itself is starting, and a signal then is its business, not khc's.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="process groups and signals as on Linux")

#: what the test puts at the output path (and beside it) before a trial that has a previous
#: artefact: khc never reads either, so any bytes tell whether they were left intact
PREVIOUS = b"an artefact from an earlier compile\n"
PREVIOUS_REPORT = b'{"previous": true}\n'
#: a time limit no solve reaches: one a loaded machine reached would change the bytes for a
#: reason that is not the interruption's (tests/test_hierarchy.py does the same)
COMPILE_OPTIONS = ("--jobs", "2", "--time-limit", "600", "--format", "json")


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _khc(*args: str) -> list[str]:
    return [sys.executable, "-m", "khc", *args]


@dataclass(frozen=True)
class World:
    path: Path
    #: the artefact of an uninterrupted compile with no cache
    reference: bytes
    #: abstract actions that compile solved (the distinct problems: one cache entry each)
    solved: int
    #: wall seconds of that compile (a process, as in the trials), and of `khc --version`
    duration: float
    startup: float


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> World:
    folder = tmp_path_factory.mktemp("interrupts")
    path = folder / "w.kh"
    subprocess.run(_khc("gen", "--config", "2x2x2", "-o", str(path)), env=_env(), check=True,
                   capture_output=True)
    t0 = time.perf_counter()
    subprocess.run(_khc("--version"), env=_env(), check=True, capture_output=True)
    startup = time.perf_counter() - t0
    out = folder / "reference.hpomdp"
    t0 = time.perf_counter()
    done = subprocess.run(_khc("compile", str(path), "-o", str(out), "--no-cache",
                               *COMPILE_OPTIONS), env=_env(), capture_output=True, text=True)
    duration = time.perf_counter() - t0
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["solved_in_workers"] > 0      # the trials interrupt a pool at work
    return World(path, out.read_bytes(), summary["solved"], duration, startup)


def _group_alive(pgid: int) -> list[int]:
    """The processes of process group ``pgid`` still running (not zombies)."""
    try:
        import psutil
    except ImportError:
        psutil = None
    alive = []
    if psutil is not None:
        for proc in psutil.process_iter(["status"]):
            try:
                if os.getpgid(proc.pid) == pgid and proc.info["status"] != psutil.STATUS_ZOMBIE:
                    alive.append(proc.pid)
            except (ProcessLookupError, psutil.Error):
                continue
        return alive
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z" and int(fields[2]) == pgid:
            alive.append(int(entry.name))
    return alive


def _wait_group_gone(pgid: int, timeout: float = 10.0) -> list[int]:
    """Wait until nothing of process group ``pgid`` runs; what still runs after ``timeout``
    (then killed, so that a failing test leaves nothing behind)."""
    deadline = time.monotonic() + timeout
    while (left := _group_alive(pgid)) and time.monotonic() < deadline:
        time.sleep(0.05)
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            continue
    return left


def _cache_entries(cache: Path) -> tuple[int, list[Path]]:
    """How many entries ``cache`` holds (each checked: JSON, under its own key), and the
    temporary files an atomic write left there (``.*.tmp``: only a SIGKILL leaves one)."""
    entries, temporary = 0, []
    if not cache.exists():
        return 0, []
    for f in cache.rglob("*"):
        if f.is_dir():
            continue
        if f.name.startswith(".") and f.name.endswith(".tmp"):
            temporary.append(f)
            continue
        assert f.suffix == ".json" and f.parent.name == f.stem[:2], f
        entry = json.loads(f.read_text(encoding="utf-8"))     # a damaged entry fails here
        assert entry["key"] == f.stem, f
        entries += 1
    return entries, temporary


def _trial(world: World, folder: Path, sig: signal.Signals, to_group: bool, delay: float,
           previous: bool) -> str:
    """One interrupted compile and everything checked after it; what happened, for the
    failure messages of the caller."""
    folder.mkdir()
    out, cache = folder / "w.hpomdp", folder / "cache"
    report = Path(str(out) + ".compile.json")
    if previous:
        out.write_bytes(PREVIOUS)
        report.write_bytes(PREVIOUS_REPORT)
    # stderr to a file, not a pipe: a worker that outlived the parent held a pipe open
    with open(folder / "stderr", "wb") as stderr:
        proc = subprocess.Popen(_khc("compile", str(world.path), "-o", str(out), "--cache",
                                     str(cache), *COMPILE_OPTIONS),
                                env=_env(), stdout=subprocess.DEVNULL, stderr=stderr,
                                start_new_session=True)          # its own process group
    time.sleep(delay)
    if proc.poll() is None:
        (os.killpg if to_group else os.kill)(proc.pid, sig)
    proc.wait(timeout=60)
    err = (folder / "stderr").read_text()
    what = f"{sig.name} to the {'group' if to_group else 'parent'} after {delay:.3f} s: " \
        f"exit {proc.returncode}"
    assert not _wait_group_gone(proc.pid), f"{what}: processes left running"
    assert "Traceback" not in err, f"{what}: {err}"

    completed = proc.returncode == 0
    if not completed:
        if sig == signal.SIGINT:
            assert proc.returncode == 130 and err == "khc: interrupted\n", f"{what}: {err!r}"
        else:
            assert proc.returncode == -signal.SIGKILL, what
    # whole files only: the previous one (or none), or the new one when the signal came after
    # its rename (the compile may still have been interrupted writing its report)
    got = out.read_bytes() if out.exists() else None
    assert got in (world.reference, PREVIOUS if previous else None), \
        f"{what}: {None if got is None else len(got)} bytes at the output path"
    if completed:
        assert got == world.reference, what
    if report.exists():
        if got == world.reference:        # never the previous artefact's report beside it
            assert json.loads(report.read_text())["solved"] == world.solved, what
        else:
            assert got == PREVIOUS and report.read_bytes() == PREVIOUS_REPORT, what

    entries, temporary = _cache_entries(cache)
    leftovers = [f for f in folder.iterdir() if f.name.endswith(".tmp")] + temporary
    if sig == signal.SIGINT or completed:
        assert not leftovers, f"{what}: {leftovers}"

    # the next compile with this cache: what was finished is reused, the rest solved, and the
    # bytes are an uninterrupted compile's
    again = subprocess.run(_khc("compile", str(world.path), "-o", str(out), "--cache",
                                str(cache), *COMPILE_OPTIONS),
                           env=_env(), capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, f"{what}; then: {again.stderr}"
    summary = json.loads(again.stdout)
    assert summary["solved"] == world.solved - entries, \
        f"{what}; {entries} entries in the cache, then {summary['solved']} solved"
    assert out.read_bytes() == world.reference, what
    assert json.loads(report.read_text())["cached"] == summary["cached"], what
    # and it removed the temporary files the killed compile left (their process is gone)
    left = [f for f in folder.iterdir() if f.name.endswith(".tmp")] + _cache_entries(cache)[1]
    assert not left, f"{what}; then left: {left}"
    return f"{what}, {entries} of {world.solved} in the cache"


def _delays(world: World, n: int, seed: int) -> list[float]:
    """``n`` delays from a seeded generator, one in each of ``n`` equal slices of the time
    from khc's start to the end of an uninterrupted compile (so the imports, the build, the
    workers' solving and the writing all get some)."""
    rng = random.Random(seed)
    lo, span = world.startup, max(world.duration - world.startup, 0.05)
    return [lo + span * (k + rng.random()) / n for k in range(n)]


def _run_trials(world: World, tmp_path: Path, plan: list[tuple[signal.Signals, bool]],
                seed: int) -> None:
    delays = _delays(world, len(plan), seed)
    order = random.Random(seed + 1).sample(range(len(plan)), len(plan))
    for n, (k, (sig, to_group)) in enumerate(zip(order, plan)):
        _trial(world, tmp_path / f"t{n}", sig, to_group, delays[k], previous=n % 2 == 0)


def test_sigint_at_random_moments(world, tmp_path) -> None:
    """Ctrl-C at a terminal (SIGINT to the process group: the forked workers get it too) and
    ``kill -INT`` (the parent alone), at three moments of the compile."""
    _run_trials(world, tmp_path, [(signal.SIGINT, True), (signal.SIGINT, False),
                                  (signal.SIGINT, True)], seed=20)


def test_sigkill_at_random_moments(world, tmp_path) -> None:
    """SIGKILL of the parent at three moments: its workers die with it, and the artefact and
    the cache are as after SIGINT (the atomic writes' temporary files may stay behind)."""
    _run_trials(world, tmp_path, [(signal.SIGKILL, False)] * 3, seed=21)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(3))
def test_many_interrupts(world, tmp_path, seed) -> None:
    """The same with more moments (12 a seed, SIGINT and SIGKILL mixed): ~25 s a seed."""
    plan = [(signal.SIGINT, True), (signal.SIGINT, False), (signal.SIGKILL, False)] * 4
    _run_trials(world, tmp_path, plan, seed=100 + seed)


def _touch_then_sleep(path: str, seconds: float) -> None:
    Path(path).touch()
    time.sleep(seconds)


@pytest.mark.parametrize("method", ["fork", "spawn"])
def test_an_interrupted_pool_terminates_its_workers_rather_than_waiting(tmp_path,
                                                                        method) -> None:
    """A KeyboardInterrupt in a ``worker_pool`` block stops a worker in the middle of a long
    task rather than waiting for it (here 20 s: a solve may take the whole time limit), and
    the task never completes. (The pool of Python 3.11 already ended so: this pins it, with
    forked and spawned workers, whatever the Python.)"""
    from concurrent.futures import BrokenExecutor, CancelledError

    from khc.hierarchy.build import worker_pool

    started = tmp_path / "started"
    with pytest.raises(KeyboardInterrupt):
        with worker_pool(1, method) as pool:
            future = pool.submit(_touch_then_sleep, str(started), 20)
            processes = list(pool._processes.values())
            while not started.exists():           # the worker is in the task
                time.sleep(0.01)
            raise KeyboardInterrupt
    with pytest.raises((BrokenExecutor, CancelledError)):
        future.result(timeout=30)
    # gone well before the task's 20 s (polled: under a loaded full run the pool's own
    # bookkeeping may still hold the process object a moment after it was killed)
    deadline = time.monotonic() + 8
    while any(p.is_alive() for p in processes) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert processes and not any(p.is_alive() for p in processes)
