"""What the commands that plan say about the solver's compiled loops (khc.solvers.warmup):
``khc run`` never waits for their first build, ``khc bench`` waits for it visibly."""

from __future__ import annotations

import sys
import threading
import time

#: The longest a build's report stays silent (seconds): a dot at least this often.
BEAT_S = 1.0

RUN_NOTE = ("khc: planning with numpy: the solver's compiled loops (numba) are not built yet; "
            "{what} in the background for later runs (once after installing, about a minute; "
            "the answers are the same to the solver's precision)")


def for_run(options, out=sys.stderr) -> None:
    """``khc run``: the compiled loops where numba's cache holds them; otherwise this run
    plans with numpy and they are built in the background for the next runs (one line says
    so; docs/run.md)."""
    from khc.run.policy import load_compiled

    if load_compiled(options, build=False) is not None:
        return
    from khc.solvers.warmup import start_background

    what = "building them" if start_background() else "they are being built"
    print(RUN_NOTE.format(what=what), file=out, flush=True)


def build(out=sys.stderr) -> None:
    """Load the compiled loops in this process, building them first where they are not built,
    with a line per loop and a dot every :data:`BEAT_S` while numba works (``khc bench``
    and the tests: their timings and checks are the compiled loops')."""
    from khc.solvers import dense, warmup

    if dense.loops_loaded() or warmup.cached() and not warmup.building():
        warmup.build()                      # loaded already, or loads in ~0.3 s
        return
    print("khc: building the solver's compiled loops with numba (once after installing, "
          "about a minute on 2 cores)", file=out, flush=True)
    beat = _Beat(out)
    t0 = time.perf_counter()
    try:
        warmup.build(beat.progress)
    finally:
        beat.stop()
    print(f"khc: built in {time.perf_counter() - t0:.0f} s; later processes load them in "
          "~0.3 s", file=out, flush=True)


class _Beat:
    """``  solve_small ...... 31.2 s``: a line per step, a dot every :data:`BEAT_S` in it."""

    def __init__(self, out) -> None:
        self.out = out
        self.open = False
        self.dots = 0
        self.lock = threading.Lock()
        self.done = threading.Event()
        # the builds run numba's compiler in this thread; LLVM's passes release the GIL and
        # the rest gives it up every few ms, so the dots keep coming
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def progress(self, name: str, seconds: float | None) -> None:
        with self.lock:
            if seconds is None:
                label = ("waiting for the build running in the background"
                         if name == "waiting" else name)
                print(f"  {label} ", end="", file=self.out, flush=True)
                self.open, self.dots = True, 0
            else:
                print(f"{' ' if self.dots else ''}{seconds:.1f} s", file=self.out, flush=True)
                self.open = False

    def _run(self) -> None:
        while not self.done.wait(BEAT_S):
            with self.lock:
                if self.open:
                    print(".", end="", file=self.out, flush=True)
                    self.dots += 1

    def stop(self) -> None:
        self.done.set()
        self.thread.join()
        if self.open:
            print(file=self.out, flush=True)
