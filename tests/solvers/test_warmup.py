"""The compiled loops' first build (khc.solvers.warmup, khc.cli._loops): a cold numba cache is
told from a warm one without compiling; ``khc run`` on a cold cache plans with numpy at once
and says so in one line; the background build starts once and leaves the cache warm; a
build's report is never silent for long.

A cold cache is an empty ``NUMBA_CACHE_DIR`` in a subprocess (numba looks there first); a warm
one in such a folder is a copy of this process's cache (the conftest built it): no test here
compiles the loops (~45 s)."""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import khc
from khc.hierarchy import artefact
from khc.solvers import dense, warmup

ROOT = Path(__file__).resolve().parents[2]
needs_numba = pytest.mark.skipif(not dense._kernels().COMPILED, reason="numba is not installed")
#: generous: these subprocesses take about a second on an idle machine
TIMEOUT = 600


def _python(code: str, cache: Path, *args: str) -> dict:
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code), *args],
                         capture_output=True, text=True, cwd=ROOT, timeout=TIMEOUT,
                         env={**os.environ, "NUMBA_CACHE_DIR": str(cache)})
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def _warm_copy(target: Path) -> None:
    """Copy this process's cache of the loops into ``NUMBA_CACHE_DIR=target``'s folder."""
    folder = Path(_python("""
        import json
        from khc.solvers import warmup
        print(json.dumps(str(warmup.cache_dir())))
        """, target))
    for f in warmup.cache_dir().glob("_sweeps.*.nb[ic]"):
        shutil.copy2(f, folder / f.name)


@needs_numba
def test_the_conftest_built_them_and_this_process_runs_them():
    assert warmup.cached()
    assert dense.loops_loaded()


@needs_numba
def test_a_cold_cache_is_told_and_a_run_that_will_not_wait_keeps_to_numpy(tmp_path):
    got = _python("""
        import json
        from khc.solvers import dense, get, warmup
        from tests.solvers.conftest import tiger
        cold = warmup.cached()
        first = dense.load_compiled(build=False)
        again = dense.load_compiled()           # the choice holds for the process
        a = get("dense").solve(tiger())
        b = get("dense", compiled=True).solve(tiger())
        loops = dense._kernels()
        print(json.dumps({
            "cached": cold, "first": first, "again": again, "loaded": dense.loops_loaded(),
            "same": a.policy.alphas.tobytes() == b.policy.alphas.tobytes(),
            "compiled": sum(len(getattr(loops, n).signatures) for n in dense.ENTRY_LOOPS)}))
        """, tmp_path)
    assert got == {"cached": False, "first": None, "again": 0.0, "loaded": False,
                   "same": True, "compiled": 0}


@needs_numba
def test_a_warm_copy_is_cached_and_a_missing_loop_makes_it_cold(tmp_path):
    _warm_copy(tmp_path)
    check = """
        import json
        from khc.solvers import warmup
        print(json.dumps(warmup.cached()))
        """
    assert _python(check, tmp_path) is True
    index = next(tmp_path.rglob("_sweeps.backup-*.nbi"))
    index.unlink()
    assert _python(check, tmp_path) is False
    # a damaged index is not built either (numba would rewrite it)
    index.write_bytes(b"\x80\x04not a pickle")
    assert _python(check, tmp_path) is False


@pytest.fixture(scope="module")
def p12(tmp_path_factory):
    h = khc.compile_file(ROOT / "examples" / "paper12.kh", cache_dir=False, precision=5.0,
                         simulations=50)
    out = tmp_path_factory.mktemp("warm") / "p12.hpomdp"
    artefact.write(h, out, [str(ROOT / "examples" / "paper12.kh")])
    return out


@needs_numba
def test_khc_run_on_a_cold_cache_plans_with_numpy_and_says_so(tmp_path, p12):
    """While a build holds the lock (this script holds it, as a background build would),
    nothing more is started; the run goes on at once with numpy and one line on stderr."""
    got = _python("""
        import contextlib, fcntl, io, json, sys
        from khc.solvers import dense, warmup
        lock = open(warmup.cache_dir() / warmup.LOCK_NAME, "a")
        fcntl.flock(lock, fcntl.LOCK_EX)
        from khc.cli.main import main
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(["run", sys.argv[1], "--goal", "C12", "--start", "C1",
                         "--format", "json"])
        loops = dense._kernels()
        print(json.dumps({"code": code, "out": out.getvalue(), "err": err.getvalue(),
                          "loaded": dense.loops_loaded(),
                          "compiled": sum(len(getattr(loops, n).signatures)
                                          for n in dense.ENTRY_LOOPS)}))
        """, tmp_path, str(p12))
    assert got["code"] == 0
    assert json.loads(got["out"])["success_ratio"] == 1.0
    assert got["err"].count("\n") == 1
    assert got["err"].startswith("khc: planning with numpy") and "being built" in got["err"]
    assert not got["loaded"] and got["compiled"] == 0
    assert not list(tmp_path.rglob(warmup.LOG_NAME))          # no background build started


@needs_numba
def test_khc_run_on_a_warm_cache_runs_the_loops_silently(tmp_path, p12):
    _warm_copy(tmp_path)
    got = _python("""
        import contextlib, io, json, sys
        from khc.solvers import dense
        from khc.cli.main import main
        err = io.StringIO()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            code = main(["run", sys.argv[1], "--goal", "C12", "--start", "C1"])
        print(json.dumps({"code": code, "err": err.getvalue(),
                          "loaded": dense.loops_loaded()}))
        """, tmp_path, str(p12))
    assert got == {"code": 0, "err": "", "loaded": True}


@needs_numba
def test_the_background_build_starts_once_and_leaves_the_cache_built(tmp_path):
    """From a cache that lacks one loop, the detached build (at low priority, its output in
    the log beside the lock) builds what is missing. (Only ``reevaluate`` is missing, so it
    takes seconds, not a minute; that a start while a build runs starts nothing is
    test_khc_run_on_a_cold_cache_plans_with_numpy_and_says_so.)"""
    _warm_copy(tmp_path)
    for f in tmp_path.rglob("_sweeps.reevaluate-*"):
        f.unlink()
    got = _python("""
        import json, time
        from khc.solvers import warmup
        cold = warmup.cached()
        first = warmup.start_background()
        # the build takes the lock once its process has imported khc
        while not warmup.building() and not warmup.cached():
            time.sleep(0.05)
        while warmup.building():
            time.sleep(0.1)
        print(json.dumps({"cold": cold, "first": first, "after": warmup.cached()}))
        """, tmp_path)
    assert got == {"cold": False, "first": True, "after": True}
    log = next(tmp_path.rglob(warmup.LOG_NAME)).read_text()
    assert "reevaluate" in log and "built in" in log


def test_a_builds_report_prints_a_dot_while_numba_works(monkeypatch):
    from khc.cli import _loops

    monkeypatch.setattr(_loops, "BEAT_S", 0.01)
    out = io.StringIO()
    beat = _loops._Beat(out)
    beat.progress("solve_small", None)
    deadline = time.monotonic() + TIMEOUT   # the beat's thread gets its turn, however slow
    while "." not in out.getvalue() and time.monotonic() < deadline:
        time.sleep(0.01)
    beat.progress("solve_small", 31.25)
    beat.progress("bounds", None)
    beat.progress("bounds", 0.0)
    beat.stop()
    first, second = out.getvalue().splitlines()
    assert first.startswith("  solve_small .") and first.endswith(". 31.2 s")
    assert set(first[len("  solve_small "):-len(" 31.2 s")]) == {"."}
    assert second in ("  bounds 0.0 s", "  bounds . 0.0 s", "  bounds .. 0.0 s") or \
        set(second[len("  bounds "):-len(" 0.0 s")]) == {"."}


def test_khc_run_says_what_it_does_before_loading_the_loops(monkeypatch, capsys, p12):
    """The run's first line comes before the loops are loaded and the planner initialised
    (together ~1 s after the imports): what the user sees first does not wait for them."""
    from khc.cli import _loops
    from khc.cli.main import main

    seen: list[str] = []
    real = _loops.for_run

    def spy(options, out=sys.stderr):
        seen.append(capsys.readouterr().out)
        return real(options, out)

    monkeypatch.setattr(_loops, "for_run", spy)
    assert main(["run", str(p12), "--goal", "C12", "--start", "C1"]) == 0
    assert seen == ["goal C12, start C1, belief known\n"]
    assert "reached the goal" in capsys.readouterr().out
