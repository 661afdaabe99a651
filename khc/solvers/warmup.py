"""The compiled loops' first build, so that no command waits on it in silence.

numba compiles :mod:`._sweeps` the first time a process calls the loops after installing
(~45 s on a 2-core machine) and caches the machine code beside the module (or under
``NUMBA_CACHE_DIR``, or in numba's user-wide cache where the module's folder is not writable);
later processes load it in ~0.3 s (docs/solvers.md, "Compiled loops"). So:

* :func:`cached`: whether numba's cache holds every loop the solver calls from Python
  (:data:`khc.solvers.dense.ENTRY_LOOPS`), as numba itself would accept it: its index file,
  written by this numba version for the source file's current stamp, with an entry for this
  machine and this bytecode. The index files are read, no code is loaded: ~2 ms.
* :func:`start_background`: the build in a detached process at low priority, unless one is
  running (a lock file in numba's cache folder says). ``khc run`` starts it on a cold cache
  and plans with numpy meanwhile.
* :func:`build`: the build in this process, waiting first for one running in the background
  (``khc bench``, whose timings must be the compiled loops', and the tests).

``python -m khc.solvers.warmup`` is the detached process: it builds the loops (or finds
them built) and exits; what it prints goes to ``khc-build.log`` beside the lock.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import time
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

try:
    import fcntl
except ImportError:                         # not POSIX: no lock, builds may overlap
    fcntl = None

#: The lock a build holds, and the background build's log, in numba's cache folder.
LOCK_NAME = "khc-build.lock"
LOG_NAME = "khc-build.log"
#: The background build's niceness: the run that started it keeps the cores it needs.
NICENESS = 10
#: The background build's tries at the lock before it leaves the build to the one holding it.
TRIES = 20
TRY_S = 0.05


def _entries():
    """The entry loops as numba dispatchers (or plain functions under ``NUMBA_DISABLE_JIT``);
    empty without numba (nothing to build)."""
    from khc.solvers import dense

    loops = dense._kernels()
    return [getattr(loops, name) for name in dense.ENTRY_LOOPS] if loops.COMPILED else []


def cached() -> bool:
    """Whether loading the loops needs no compiling: numba's cache holds each entry loop for
    this numba, source file, machine and bytecode (true without numba: nothing to build). A
    cache file numba's reader fails on counts as not built (a build rewrites it)."""
    for f in _entries():
        cache = getattr(f, "_cache", None)
        if cache is None:                   # NUMBA_DISABLE_JIT: plain Python, never compiled
            continue
        try:
            index = cache._cache_file._load_index()
            # the key numba looks an overload up by: (signature, machine, bytecode hashes);
            # the solver passes one signature per loop, so any entry of this machine and
            # bytecode is it
            wanted = cache._index_key((), f.targetctx.codegen())[1:]
        except (AttributeError, TypeError, ValueError, EOFError, pickle.UnpicklingError):
            return False
        if not any(key[1:] == wanted for key in index):
            return False
    return True


def cache_dir() -> Path | None:
    """numba's cache folder for the loops (created), or ``None`` without numba's cache."""
    for f in _entries():
        cache = getattr(f, "_cache", None)
        if cache is not None:
            path = Path(cache.cache_path)
            try:
                path.mkdir(parents=True, exist_ok=True)
            except OSError:
                return None
            return path
    return None


@contextmanager
def _lock(wait: bool, on_wait: Callable[[], None] | None = None):
    """Hold the build lock; yields whether it was had (``wait=False``: not when another
    process holds it; ``on_wait`` is called before waiting for one)."""
    folder = cache_dir()
    if folder is None or fcntl is None:
        yield True
        return
    with open(folder / LOCK_NAME, "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if not wait:
                yield False
                return
            if on_wait is not None:
                on_wait()
            fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield True
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def building() -> bool:
    """Whether a build holds the lock now (in the background, or another process's)."""
    with _lock(wait=False) as had:
        return not had


def start_background() -> bool:
    """Start building the loops in a detached process at low priority, for the processes
    after this one; ``False`` when a build is already running (none is started then)."""
    if building():
        return False
    import khc

    folder = cache_dir()
    log = open(folder / LOG_NAME, "w") if folder is not None else subprocess.DEVNULL  # noqa: SIM115
    try:
        # from the folder that holds this khc, so that ``-m`` imports this khc and builds its
        # cache (not a khc/ in the caller's working directory)
        subprocess.Popen([sys.executable, "-m", "khc.solvers.warmup"],
                         cwd=Path(khc.__file__).resolve().parent.parent,
                         stdin=subprocess.DEVNULL, stdout=log, stderr=log,
                         start_new_session=True, close_fds=True)
    finally:
        if log is not subprocess.DEVNULL:
            log.close()
    return True


def build(progress: Callable[[str, float | None], None] | None = None) -> float:
    """Load the loops in this process, building them first where numba's cache lacks them;
    waits first for a build running in another process (then it only loads). ``progress`` as
    :func:`khc.solvers.dense.load_compiled`'s, and ``progress("waiting", None)`` before a
    wait. Returns the seconds it took."""
    from khc.solvers import dense

    report = progress or (lambda name, seconds: None)
    t0 = time.perf_counter()
    if not dense.loops_loaded():
        waits: list[float] = []

        def on_wait() -> None:
            waits.append(time.perf_counter())
            report("waiting", None)

        with _lock(wait=True, on_wait=on_wait):
            if waits:
                report("waiting", time.perf_counter() - waits[0])
            dense.load_compiled(progress=progress)
    return time.perf_counter() - t0


def main() -> int:
    """The background build: at low priority, and nothing to do where another build runs."""
    os.nice(NICENESS)
    # another process may hold the lock for a moment only, to see whether a build runs
    # (:func:`building`): a build holds it for longer than these tries
    for _ in range(TRIES):
        with _lock(wait=False) as had:
            if had:
                from khc.solvers import dense

                print(f"built in {dense.load_compiled(progress=_log):.1f} s", flush=True)
                return 0
        time.sleep(TRY_S)
    print("another build is running", flush=True)
    return 0


def _log(name: str, seconds: float | None) -> None:
    if seconds is not None:
        print(f"{name} {seconds:.1f} s", flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
