"""Benchmark: how khc's costs grow with the world, 128 to 200,000 cells (issue 19,
docs/scaling.md).

    python bench/bench_scaling.py [--sizes 128,1458,10k,50k,100k,200k] [--max-cells N]
                                  [--skip-dask] [--dask-sizes 1458,10k] [--out DIR]
                                  [--steps 200] [--repeat 3] [--compile-repeat 3]
                                  [--repeat-below 10000] [--jobs N] [--fresh]

For every size, a world from ``khc gen`` (the ladder is :data:`SIZES`; a size can also be given
as SECTIONxROOMxBUILDINGxBUILDINGS, e.g. ``4x5x10x5``), then, each in a fresh process:

1. ``khc compile --no-cache --format json`` (default ``--jobs``: every core): wall time from
   process start to exit, the compile's own stage times, and peak memory two ways (below);
   up to ``--repeat-below`` cells the compile runs ``--compile-repeat`` times and the one of
   median wall time is kept (all walls are in the row);
2. ``khc run W --goal C<last> --start C1 --max-steps 1``: start-up to exit, median of
   ``--repeat``, and its peak;
3. a multi-step run in one process (``khc.load``, ``khc.plan``, ``act``/``observe`` against the
   simulator, requests between the first and the last building as ``khc bench`` draws them,
   until ``--steps`` decisions): the time of each decision (``observe`` + ``act``: the belief
   update and the next concrete action, abstract actions read from the artefact on first
   use), median and p95, and each request's planning (``khc.plan``) apart.

and for the ``--dask-sizes`` worlds (unless ``--skip-dask``): cold compiles with ``--jobs 1``,
``--jobs 2`` and through a 2-worker local Dask cluster, the per-task scheduling cost and the
model for N workers (bench/bench_dask.py's measurements, which this imports).

Peak memory: ``peak_mb`` is ``os.wait4``'s ``ru_maxrss`` of the command, which Linux gives as
the largest peak RSS of the process *or any one* of its waited-for descendants (the compile's
worker processes), not their sum; ``tree_mb`` is the largest sum of PSS (proportional set size:
pages shared between the forked workers counted once, split between them) over the process and
all its descendants, sampled every :data:`SAMPLE_S` (a lower bound on the true peak of the sum).

Every size's row is written to ``--out`` (``scaling.json``, ``scaling.csv``, ``dask.json``,
``dask.csv`` and the plot ``scaling.png``) as soon as it is measured, so an interrupted run
keeps what it measured; rows of sizes not run this time are kept unless ``--fresh``. The plot
needs matplotlib (``pip install 'khc[plot]'``); without it the figures are still written.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT / "bench"), str(ROOT)]

from bench_dask import (MODEL_N, local_cluster, model_bounds, print_model,  # noqa: E402
                        scheduling_costs, warm_workers)

#: name -> (section, room, building, buildings), khc gen's --section/--room/--building/
#: --buildings; 128, 1458, 10k and 50k are the presets 2x2x2, 3x3x3, 10k and 50k. 100k and 200k
#: are 50k's buildings (100 x 100 cells, 4 x 4-cell sections) 10 and 20 times in a row.
SIZES = {"128": (2, 2, 2, 2), "1458": (3, 3, 3, 2), "10k": (2, 5, 5, 4), "50k": (4, 5, 5, 5),
         "100k": (4, 5, 5, 10), "200k": (4, 5, 5, 20)}
DEFAULT_SIZES = "128,1458,10k,50k,100k,200k"
#: the size the others are compared with (the paper's largest world, the issue's baseline)
BASE = "1458"
#: how often the process tree's memory is sampled (seconds)
SAMPLE_S = 0.25
#: the workers of the Dask cluster
DASK_WORKERS = 2
#: whether the missing-matplotlib line was printed
_PLOT_WARNED = False
#: this invocation's rows carry it: the "x 1458" ratio compares rows of one run only
RUN_ID = datetime.now(timezone.utc).isoformat(timespec="seconds")


def cells_of(spec: tuple[int, int, int, int]) -> int:
    section, room, building, buildings = spec
    return buildings * (section * room * building) ** 2


def parse_size(text: str) -> tuple[str, tuple[int, int, int, int]]:
    """A ladder name (:data:`SIZES`) or SECTIONxROOMxBUILDINGxBUILDINGS."""
    if text in SIZES:
        return text, SIZES[text]
    parts = text.split("x")
    if len(parts) == 4 and all(p.isdigit() and int(p) > 0 for p in parts):
        return text, tuple(int(p) for p in parts)
    raise ValueError(f"unknown size {text!r}: one of {', '.join(SIZES)}, or "
                     "SECTIONxROOMxBUILDINGxBUILDINGS (e.g. 4x5x10x5)")


# -- measuring a command --------------------------------------------------------------------

@dataclass(frozen=True)
class Measured:
    """One command in a fresh process: wall seconds from start to exit, ``os.wait4``'s peak
    (MB, the largest single process of its tree), the sampled peak of its tree's summed PSS
    (MB; ``None`` where /proc has no smaps_rollup), exit code and output."""

    wall_s: float
    peak_mb: float
    tree_mb: float | None
    code: int
    stdout: str
    stderr: str


def _descendants(pid: int) -> list[int]:
    """``pid`` and every process below it (Linux's /proc/PID/task/TID/children)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        try:
            for tid in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{tid}/children") as f:
                    todo.extend(int(c) for c in f.read().split())
        except (FileNotFoundError, ProcessLookupError, PermissionError):
            continue                        # it ended between the listing and the read
    return out


def _pss_kb(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1])
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    return None


def _sample_tree(pid: int, done: threading.Event, peak: list) -> None:
    while not done.is_set():
        sizes = [_pss_kb(p) for p in _descendants(pid)]
        known = [s for s in sizes if s is not None]
        if known:
            peak[0] = max(peak[0] or 0, sum(known))
        done.wait(SAMPLE_S)


def measure(args: list[str], *, timeout: float, module: bool = True) -> Measured:
    """Run ``python -m khc ARGS`` (or ``python ARGS`` with ``module=False``) and measure it."""
    from khc.cli.main import BLAS_THREADS

    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    # one BLAS thread unless the environment says otherwise, as the khc command sets it: the
    # in-process parts (``--latency``, ``--model``) are not started through it, and with
    # OpenBLAS's spinning threads on a loaded machine their solves took 2-3x as long
    for k, v in BLAS_THREADS.items():
        env.setdefault(k, v)
    cmd = [sys.executable, *(["-m", "khc"] if module else []), *args]
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, env=env, stdout=out, stderr=err, stdin=subprocess.DEVNULL)
        done, peak = threading.Event(), [None]
        sampler = threading.Thread(target=_sample_tree, args=(p.pid, done, peak), daemon=True)
        sampler.start()
        timer = threading.Timer(timeout, p.kill)
        timer.start()
        try:
            _, status, usage = os.wait4(p.pid, 0)
        finally:
            timer.cancel()
            done.set()
            sampler.join()
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        return Measured(wall, usage.ru_maxrss / 1024, None if peak[0] is None else peak[0] / 1024,
                        p.returncode, out.read(), err.read())


def _checked(m: Measured, what: str, ok: tuple = (0,)) -> Measured:
    if m.code not in ok:
        tail = m.stderr.strip().splitlines()[-3:]
        raise RuntimeError(f"{what} exited {m.code}: " + " | ".join(tail))
    return m


# -- in-process parts (run in a fresh process each: ``--latency``, ``--model``) ---------------

def latency(artefact: str, steps: int, seed: int) -> dict:
    """Decision times of a multi-step run in this process (see the module's docstring)."""
    import khc
    from khc.run.env import Simulator
    from khc.run.policy import load_compiled

    t0 = time.perf_counter()
    h = khc.load(artefact)
    load_s = time.perf_counter() - t0
    load_compiled(h.options)                # code, as an import is: before the clocks start
    node = h.sst.ancestor_map(1)
    first, last = np.flatnonzero(node == node.min()), np.flatnonzero(node == node.max())
    rng = np.random.default_rng(seed)
    decisions, plans, arrived, requests = [], [], 0, 0
    while len(decisions) < steps and requests < 100:
        a, b = int(rng.choice(first)), int(rng.choice(last))
        start, goal = (a, b) if rng.random() < 0.5 else (b, a)
        t = time.perf_counter()
        policy = khc.plan(h, goal, start=start, max_steps=steps - len(decisions))
        plans.append(time.perf_counter() - t)
        requests += 1
        env = Simulator(h.bottom.model, start, rng)
        while not policy.done:
            obs = env.step(policy.act())
            t = time.perf_counter()
            policy.observe(obs)
            policy.act()
            decisions.append(time.perf_counter() - t)
        arrived += policy.failure is None and env.s == goal
    d = np.array(decisions) * 1e3
    return {"load_s": load_s, "requests": requests, "arrived": arrived,
            "plan_first_ms": plans[0] * 1e3, "plan_median_ms": statistics.median(plans) * 1e3,
            "steps": len(decisions),
            "step_median_ms": float(np.median(d)) if len(d) else None,
            "step_p95_ms": float(np.percentile(d, 95)) if len(d) else None,
            "step_max_ms": float(d.max()) if len(d) else None,
            "actions_read": h.actions.loaded, "actions": len(h.actions),
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


# -- the rows -------------------------------------------------------------------------------

def _commit() -> str | None:
    """The checkout's commit, ``-dirty`` when khc or bench/ has uncommitted changes (the rows
    this script writes are not counted)."""
    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, timeout=10)
        clean = subprocess.run(["git", "-C", str(ROOT), "diff", "--quiet", "HEAD", "--", "khc",
                                "bench"], capture_output=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    name = head.stdout.strip()
    return None if not name else name + ("" if clean.returncode == 0 else "-dirty")


def _flat(row: dict) -> dict:
    """A row for the CSV: nested dicts become ``outer_inner`` columns."""
    out = {}
    for k, v in row.items():
        if isinstance(v, dict):
            out.update({f"{k}_{ik}": iv for ik, iv in v.items()})
        else:
            out[k] = v
    return out


def write_rows(rows: list[dict], out: Path, stem: str) -> None:
    """``stem.json`` and ``stem.csv`` in ``out``, written whole each time (a file replaced,
    never half written)."""
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / f".{stem}.json.tmp"
    tmp.write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    tmp.replace(out / f"{stem}.json")
    flat = [_flat(r) for r in rows]
    columns = list(dict.fromkeys(k for r in flat for k in r))
    tmp = out / f".{stem}.csv.tmp"
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, columns)
        w.writeheader()
        w.writerows(flat)
    tmp.replace(out / f"{stem}.csv")


def read_rows(out: Path, stem: str) -> list[dict]:
    path = out / f"{stem}.json"
    return json.loads(path.read_text(encoding="utf-8")) if path.exists() else []


def keep(rows: list[dict], row: dict, key=("size",)) -> list[dict]:
    """``rows`` with ``row`` in place of the one with the same key (sorted by cells)."""
    rows = [r for r in rows if any(r.get(k) != row.get(k) for k in key)] + [row]
    return sorted(rows, key=lambda r: (r["cells"], *(str(r.get(k)) for k in key)))


def plot(rows: list[dict], path: Path) -> Path | None:
    """Compile time and peak memory against cells, log-log, with a slope-1 line through the
    :data:`BASE` world (the smallest where it is absent): a point above the line costs more
    per cell than that world. ``None`` (and a line printed once) without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        global _PLOT_WARNED
        if not _PLOT_WARNED:
            print("no plot: it needs matplotlib (pip install 'khc[plot]'); the rows are written",
                  file=sys.stderr)
            _PLOT_WARNED = True
        return None
    rows = [r for r in rows if r.get("compile_wall_s") is not None]
    if not rows:
        return None
    base = next((r for r in rows if r["size"] == BASE), rows[0])
    cells = np.array([r["cells"] for r in rows], dtype=float)
    span = np.array([cells.min() / 1.5, cells.max() * 1.5])
    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(11, 4.5))
    panels = (
        (ax_t, "compile_wall_s", "seconds",
         (("compile_wall_s", "khc compile --no-cache (wall)", "o-"),
          ("compile_build_s", "of which the build stage", "s--"),
          ("run_wall_s", "khc run, one step (wall)", "^-"))),
        (ax_m, "compile_peak_mb", "peak memory (MB)",
         (("compile_peak_mb", "compile: largest process (ru_maxrss)", "o-"),
          ("compile_tree_mb", "compile: all its processes (PSS, sampled)", "s--"),
          ("run_peak_mb", "khc run, one step", "^-"))))
    for ax, through, ylabel, series in panels:
        for key, label, style in series:
            pts = [(r["cells"], r[key]) for r in rows if r.get(key) is not None]
            if pts:
                ax.plot(*zip(*pts), style, label=label)
        ax.plot(span, base[through] * span / base["cells"], ":", color="grey",
                label=f"slope 1 (through {base['cells']:,} cells)")
        ax.set_ylabel(ylabel)
    for ax in (ax_t, ax_m):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("cells")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("khc: compile and run against the world's size")
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path


# -- one size ---------------------------------------------------------------------------------

HEADER = ("| size | cells | abstract actions (solved + shared) | compile wall | its stages | "
          "build | write | ms/cell | x 1458 | peak (largest process) | peak (all, PSS) | "
          "artefact | run start-up | run peak | khc.load | khc.plan | step median | step p95 |")


def _fmt(v, spec: str, unit: str = "") -> str:
    return "-" if v is None else f"{v:{spec}}{unit}"


def table_row(r: dict, base: dict | None) -> str:
    ratio = r["compile_wall_s"] / base["compile_wall_s"] if base else None
    return (f"| {r['size']} | {r['cells']:,} | {r['abstract_actions']:,} ({r['solved']:,} + "
            f"{r['shared']:,}) | {r['compile_wall_s']:.2f} s | {r['compile_time_s']:.2f} s | "
            f"{r['stages'].get('build', 0):.2f} s | {r['stages'].get('write', 0):.2f} s | "
            f"{r['compile_wall_s'] / r['cells'] * 1e3:.2f} | {_fmt(ratio, '.1f', 'x')} | "
            f"{r['compile_peak_mb']:.0f} MB | {_fmt(r['compile_tree_mb'], '.0f', ' MB')} | "
            f"{r['artefact_mb']:.1f} MB | {_fmt(r.get('run_wall_s'), '.2f', ' s')} | "
            f"{_fmt(r.get('run_peak_mb'), '.0f', ' MB')} | {_fmt(r.get('load_s'), '.2f', ' s')} | "
            f"{_fmt(r.get('plan_median_ms'), '.0f', ' ms')} | "
            f"{_fmt(r.get('step_median_ms'), '.2f', ' ms')} | "
            f"{_fmt(r.get('step_p95_ms'), '.2f', ' ms')} |")


def gen(name: str, spec: tuple, folder: Path, seed: int) -> Path:
    section, room, building, buildings = spec
    world = folder / f"w{name}.kh"
    subprocess.run([sys.executable, "-m", "khc", "gen", "--section", str(section), "--room",
                    str(room), "--building", str(building), "--buildings", str(buildings),
                    "--seed", str(seed), "-o", str(world)], check=True,
                   env=dict(os.environ, PYTHONPATH=str(ROOT)))
    return world


def measure_size(name: str, spec: tuple, folder: Path, args, save) -> dict:
    """The row of one size: compile, one-step run, multi-step latency; ``save(row)`` is called
    with the compile's figures before the rest is measured."""
    cells = cells_of(spec)
    world = gen(name, spec, folder, args.seed)
    art = folder / f"w{name}.hpomdp"
    jobs = ["--jobs", str(args.jobs)] if args.jobs else []
    load = os.getloadavg()[0]
    # cold compiles, the one of median wall time kept (a 2-core machine shared with others
    # moves one compile by up to 2x; the ratio between sizes is what the issue asks for)
    tries = [_checked(measure(["compile", str(world), "-o", str(art), "--no-cache", "--format",
                               "json", "--seed", str(args.seed), *jobs], timeout=args.timeout),
                      f"khc compile ({name})")
             for _ in range(args.compile_repeat if cells <= args.repeat_below else 1)]
    c = sorted(tries, key=lambda m: m.wall_s)[len(tries) // 2]
    summary = json.loads(c.stdout)
    row = {"size": name, "cells": cells, "section": spec[0], "room": spec[1],
           "building": spec[2], "buildings": spec[3],
           "measured_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
           "run": RUN_ID, "commit": _commit(), "cores": os.cpu_count(),
           "load_at_start": round(load, 2), "load_after_compile": round(os.getloadavg()[0], 2),
           "jobs": summary.get("jobs"), "abstract_actions": summary["abstract_actions"],
           "solved": summary["solved"], "shared": summary.get("shared", 0),
           "batches": summary.get("batches"), "compile_wall_s": c.wall_s,
           "compile_walls_s": [round(m.wall_s, 3) for m in tries],
           "compile_time_s": summary["time_s"], "compile_build_s": summary["stages"].get("build"),
           "compile_peak_mb": c.peak_mb, "compile_tree_mb": c.tree_mb,
           "artefact_mb": art.stat().st_size / 1e6, "stages": summary["stages"]}
    goal, start = f"C{cells}", "C1"
    save(row)                               # the compile's figures, kept if what follows fails
    # one step cannot reach the goal: the run ends at its step bound, exit 1 (a failed job)
    runs = [_checked(measure(["run", str(art), "--goal", goal, "--start", start, "--max-steps",
                              "1", "--seed", str(args.seed)], timeout=args.timeout),
                     f"khc run ({name})", ok=(0, 1)) for _ in range(args.repeat)]
    row.update({"run_goal": goal, "run_start": start,
                "run_wall_s": statistics.median(r.wall_s for r in runs),
                "run_wall_min_s": min(r.wall_s for r in runs),
                "run_peak_mb": max(r.peak_mb for r in runs)})
    if args.steps:
        lat = _checked(measure([__file__, "--latency", str(art), "--steps", str(args.steps),
                                "--seed", str(args.seed)], timeout=args.timeout, module=False),
                       f"the multi-step run ({name})")
        got = json.loads(lat.stdout)
        row.update({k: got[k] for k in ("load_s", "requests", "arrived", "plan_first_ms",
                                         "plan_median_ms", "steps", "step_median_ms",
                                         "step_p95_ms", "step_max_ms", "actions_read")})
        row["latency_peak_mb"] = got["peak_mb"]
    row["load_at_end"] = round(os.getloadavg()[0], 2)
    return row


def measure_dask(name: str, spec: tuple, folder: Path, args) -> dict:
    """1 vs 2 local processes vs a 2-worker Dask cluster on one world, the scheduling cost
    and the model's costs (bench_dask's measurements)."""
    world = folder / f"w{name}.kh"
    if not world.exists():
        gen(name, spec, folder, args.seed)
    load = os.getloadavg()[0]
    saved = dict(os.environ)
    with local_cluster(DASK_WORKERS) as (cluster, client):
        # the workers started with one BLAS thread (local_cluster sets it); the compiles below
        # run in the environment of the other rows' compiles
        os.environ.clear()
        os.environ.update(saved)
        first_import = warm_workers(client)
        per_task, trip = scheduling_costs(client, args.tasks)
        print(f"  {name}: scheduling {per_task * 1e3:.2f} ms per task kept in flight, "
              f"{trip * 1e3:.2f} ms round trip; workers' first import {first_import:.2f} s")
        runs, arts = [], {}
        modes = {"--jobs 1": ["--jobs", "1"], "--jobs 2": ["--jobs", "2"],
                 f"dask, {DASK_WORKERS} workers": ["--executor", "dask", "--scheduler",
                                                   cluster.scheduler_address]}
        for mode, extra in modes.items():
            art = folder / f"w{name}-{len(arts)}.hpomdp"
            m = _checked(measure(["compile", str(world), "-o", str(art), "--no-cache",
                                  "--format", "json", "--seed", str(args.seed), *extra],
                                 timeout=args.timeout), f"khc compile {mode} ({name})")
            s = json.loads(m.stdout)
            arts[mode] = art.read_bytes()
            art.unlink()
            runs.append({"mode": mode, "time_s": s["time_s"], "wall_s": m.wall_s,
                         "build_s": s["stages"]["build"], "solved": s["solved"],
                         "batches": s.get("batches"), "peak_mb": m.peak_mb,
                         "tree_mb": m.tree_mb})
            print(f"  {name} {mode}: time_s {s['time_s']:.2f} (wall {m.wall_s:.2f}), build "
                  f"{s['stages']['build']:.2f} s, {s['solved']} solved in {s.get('batches')} "
                  f"submissions, peak {m.peak_mb:.0f} MB")
        mm = _checked(measure([__file__, "--model", str(world), "--scheduler",
                               cluster.scheduler_address, "--per-task", repr(per_task)],
                              timeout=args.timeout, module=False), f"the model's compiles ({name})")
    model = json.loads(mm.stdout)
    print_model(model)
    end = os.getloadavg()[0]
    return {"size": name, "cells": cells_of(spec),
            "measured_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "run": RUN_ID, "commit": _commit(), "load_at_start": round(load, 2),
            "load_at_end": round(end, 2), "workers": DASK_WORKERS,
            "first_import_s": first_import, "per_task_ms": per_task * 1e3,
            "round_trip_ms": trip * 1e3, "same_bytes": len(set(arts.values())) == 1,
            "runs": runs, "model": model,
            "model_n": {str(n): list(model_bounds(model, n)) for n in MODEL_N}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default=DEFAULT_SIZES,
                    help=f"comma-separated: {', '.join(SIZES)} (cells: "
                         f"{', '.join(f'{cells_of(s):,}' for s in SIZES.values())}), or "
                         "SECTIONxROOMxBUILDINGxBUILDINGS")
    ap.add_argument("--max-cells", type=int, default=0, help="skip sizes above this many cells")
    ap.add_argument("--skip-dask", action="store_true", help="no Dask / --jobs comparison")
    ap.add_argument("--dask-sizes", default="1458,10k",
                    help="the worlds of the 1 vs 2 processes vs Dask comparison (among --sizes)")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "scaling",
                    help="folder of the rows and the plot (default: docs/results/scaling)")
    ap.add_argument("--jobs", type=int, default=0, help="khc compile --jobs (default: khc's, "
                                                        "every core)")
    ap.add_argument("--steps", type=int, default=200,
                    help="decisions of the multi-step run (0: none)")
    ap.add_argument("--repeat", type=int, default=3, help="one-step khc run starts per size")
    ap.add_argument("--compile-repeat", type=int, default=3,
                    help="cold compiles per size (the median kept), for sizes up to "
                         "--repeat-below cells")
    ap.add_argument("--repeat-below", type=int, default=10_000,
                    help="the largest size compiled --compile-repeat times (default 10,000)")
    ap.add_argument("--tasks", type=int, default=400,
                    help="trivial tasks of the Dask scheduling measurement")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=4 * 3600, help="seconds per command")
    ap.add_argument("--fresh", action="store_true",
                    help="drop the rows already in --out (default: keep those of other sizes)")
    ap.add_argument("--work", type=Path, help="keep the worlds and artefacts here (default: a "
                                              "temporary folder)")
    ap.add_argument("--latency", metavar="ARTEFACT", help=argparse.SUPPRESS)
    ap.add_argument("--model", metavar="WORLD", help=argparse.SUPPRESS)
    ap.add_argument("--scheduler", help=argparse.SUPPRESS)
    ap.add_argument("--per-task", type=float, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.latency:
        print(json.dumps(latency(args.latency, args.steps, args.seed)))
        return 0
    if args.model:
        from bench_dask import measure_model

        print(json.dumps(measure_model(args.scheduler, Path(args.model), args.per_task)))
        return 0
    try:
        sizes = [parse_size(s.strip()) for s in args.sizes.split(",") if s.strip()]
        dask_sizes = {parse_size(s.strip())[0] for s in args.dask_sizes.split(",") if s.strip()}
    except ValueError as exc:
        ap.error(str(exc))
    if args.max_cells:
        skipped = [n for n, s in sizes if cells_of(s) > args.max_cells]
        sizes = [(n, s) for n, s in sizes if cells_of(s) <= args.max_cells]
        if skipped:
            print(f"skipped (over --max-cells {args.max_cells:,}): {', '.join(skipped)}")
    if not sizes:
        ap.error("no size left to measure")
    from khc.cli._loops import build

    build()                                 # the compiled loops: built once, before any clock
    rows = [] if args.fresh else read_rows(args.out, "scaling")
    dask_rows = [] if args.fresh else read_rows(args.out, "dask")
    print(f"{len(sizes)} sizes: " + ", ".join(f"{n} ({cells_of(s):,} cells)" for n, s in sizes)
          + f"; {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}; rows to {args.out}")
    print(HEADER)
    print("|" + "---|" * HEADER.count(" | ") + "---|")
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.work or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        for name, spec in sizes:
            def save(row: dict) -> None:
                nonlocal rows
                rows = keep(rows, row)
                write_rows(rows, args.out, "scaling")
                plot(rows, args.out / "scaling.png")

            row = measure_size(name, spec, folder, args, save)
            save(row)
            print(table_row(row, next((r for r in rows if r["size"] == BASE
                                       and r.get("run") == RUN_ID), None)), flush=True)
            if not args.skip_dask and name in dask_sizes:
                d = measure_dask(name, spec, folder, args)
                dask_rows = keep(dask_rows, d)
                write_rows(dask_rows, args.out, "dask")
                print(f"  {name}: artefacts the same bytes: {d['same_bytes']}", flush=True)
            if args.work is None:
                for f in folder.glob(f"w{name}*"):
                    f.unlink()
    print(f"rows in {args.out}/scaling.json (.csv), dask.json (.csv); plot scaling.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
