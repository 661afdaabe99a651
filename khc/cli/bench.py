"""``khc bench --set all -o results/``: the paper's experiments, HP against FP and TLP."""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
import time
from pathlib import Path


def register(sub) -> None:
    from khc.cli.compile import slip_delay_arg, start_spread_arg
    from khc.cli.run import add_abstract_action_args
    from khc.hierarchy.options import Options
    from khc.run import CONFIDENCE

    SLIP_DELAY = Options().slip_delay

    p = sub.add_parser("bench", help="run the paper's experiments: HP against FP and TLP",
                       description="Generate each configuration of the paper's table, compile "
                       "it, run the planners its set compares on random start/goal pairs, and "
                       "write results.csv, results.json, set*.png and report.md "
                       "(docs/experiments.md).")
    p.add_argument("--set", default="all", help="1, 2, 3 or all (default), or a list: 1,3")
    p.add_argument("--runs", type=int, default=233, help="start/goal pairs per configuration "
                   "(default 233, as the paper; 20 gives a quick version)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="results folder")
    p.add_argument("--resume", action="store_true",
                   help="keep the rows DIR already holds and run only the missing ones")
    p.add_argument("--force", action="store_true", help="start over even if DIR holds results")
    p.add_argument("--sigmas", help="only these sigmas of sets 1 and 2 (e.g. 0.2,1.0)")
    p.add_argument("--sizes", help="only these sizes of set 3 (e.g. 2x2x2,3x2x2)")
    p.add_argument("--solver", default="dense", help="backend of every planner (default dense)")
    p.add_argument("--time-limit", type=float, default=2.0,
                   help="seconds per local POMDP solve, for every planner (default 2)")
    p.add_argument("--confidence", type=float, default=CONFIDENCE, metavar="P",
                   help="belief at the goal every planner's run must reach before it may end "
                   f"(default {CONFIDENCE}; 0: the paper's letter)")
    add_abstract_action_args(p)
    p.add_argument("--slip-delay", type=slip_delay_arg, default=SLIP_DELAY, metavar="D|paper",
                   help="the compile's slip delay (khc compile --slip-delay; default "
                   f"{SLIP_DELAY:g}; paper: the paper's construction)")
    p.add_argument("--no-nonexec-wait", action="store_true",
                   help="the compile's --no-nonexec-wait: a non-executable move costs R- in "
                   "the requests' policies too, as before the fourteenth session")
    p.add_argument("--start-spread", type=start_spread_arg, default=0.0, metavar="P",
                   help="the compile's start spread (khc compile --start-spread; default 0, "
                   "the paper's)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.set_defaults(run=run)


def _sets(text: str) -> tuple[int, ...]:
    from khc.errors import UsageError

    if text == "all":
        return (1, 2, 3)
    try:
        sets = tuple(sorted({int(x) for x in text.split(",")}))
    except ValueError:
        raise UsageError(f"--set takes 1, 2, 3, all or a list like 1,3, not {text!r}") from None
    if not sets or not set(sets) <= {1, 2, 3}:
        raise UsageError(f"--set takes 1, 2, 3, all or a list like 1,3, not {text!r}")
    return sets


def _floats(text: str | None, what: str):
    from khc.errors import UsageError

    if text is None:
        return None
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise UsageError(f"{what} takes numbers separated by commas, not {text!r}") from None


def _sizes(text: str | None):
    from khc.errors import UsageError

    if text is None:
        return None
    out = []
    for part in text.split(","):
        try:
            size = tuple(int(x) for x in part.split("x"))
        except ValueError:
            size = ()
        if len(size) != 3:
            raise UsageError(f"--sizes takes SECTIONxROOMxBUILDING sizes like 3x2x2, not "
                             f"{part!r}")
        out.append(size)
    return tuple(out)


class Progress:
    """One line on stderr: configurations and runs done, elapsed and estimated time left."""

    def __init__(self, total_runs: int, total_rows: int, stream=None) -> None:
        self.total, self.rows_total = max(total_runs, 1), total_rows
        self.done = self.rows = 0
        self.t0 = time.perf_counter()
        # stderr as it is now, not as it was when this module was imported (a default of
        # sys.stderr kept the stream of the first import: closed by then in an in-process run)
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self._last = 0.0

    def tick(self, n: int = 1) -> None:
        self.done += n
        self.show()

    def row(self, n: int = 1) -> None:
        self.rows += n
        self.show(force=True)

    def show(self, force: bool = False) -> None:
        now = time.perf_counter()
        if not force and now - self._last < (0.2 if self.tty else 30.0):
            return
        self._last = now
        frac = min(self.done / self.total, 1.0)
        width = 30
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        elapsed = now - self.t0
        left = f", ~{elapsed / frac - elapsed:.0f} s left" if frac > 0.01 else ""
        line = (f"[{bar}] {self.done}/{self.total} runs, {self.rows}/{self.rows_total} rows, "
                f"{elapsed:.0f} s{left}")
        if self.tty:
            print("\r" + line, end="", file=self.stream, flush=True)
        else:
            print(line, file=self.stream, flush=True)

    def close(self) -> None:
        if self.tty:
            print(file=self.stream)


def _compiled() -> str:
    """What runs the planners' compiled loops (the dense backend's, with numba)."""
    from khc.solvers.dense import compiled_loops

    return compiled_loops() or "none (numba is not installed: numpy only)"


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    mem = ""
    try:
        pages, size = os.sysconf("SC_PHYS_PAGES"), os.sysconf("SC_PAGE_SIZE")
        mem = f", {pages * size / 2**30:.0f} GiB"
    except (ValueError, OSError, AttributeError):
        pass
    return (f"{os.cpu_count()} × {cpu}{mem}; {platform.system()} {platform.release()}; "
            f"Python {platform.python_version()}")


def _unit_worker(unit, opts, queue, index):
    from khc.experiments import run_unit

    return index, run_unit(unit, opts, tick=(lambda n: queue.put(n)) if queue else None)


def run(args: argparse.Namespace) -> int:
    from khc import __version__
    from khc.errors import UsageError
    from khc.experiments import (
        TYPICAL_RUN,
        BenchOptions,
        configurations,
        order_key,
        read_rows,
        row_key,
        run_name,
        run_unit,
        summary,
        table,
        to_csv,
        to_json,
        units,
    )
    from khc.fsutil import atomic_write_text

    if args.runs < 1:
        raise UsageError("--runs must be at least 1")
    if args.jobs < 1:
        raise UsageError("--jobs must be at least 1")
    from khc.solvers import available

    if args.solver not in available():
        raise UsageError(f"unknown solver {args.solver!r}; known: {', '.join(available())}")
    if not args.time_limit > 0:
        raise UsageError("--time-limit must be positive")
    configs = configurations(_sets(args.set), _floats(args.sigmas, "--sigmas"),
                             _sizes(args.sizes))
    if not configs:
        raise UsageError("no configuration matches --set, --sigmas and --sizes")
    from khc.cli.run import abstract_arrival_arg

    if not 0.0 <= args.confidence <= 1.0:
        raise UsageError(f"--confidence is a probability, not {args.confidence}")
    opts = BenchOptions(runs=args.runs, seed=args.seed, solver=args.solver,
                        time_limit=args.time_limit, confidence=args.confidence,
                        interrupt=args.interrupt,
                        abstract_arrival=abstract_arrival_arg(args.abstract_arrival),
                        request_arrival=not args.no_request_arrival,
                        slip_delay=args.slip_delay, nonexec_wait=not args.no_nonexec_wait,
                        start_spread=args.start_spread)
    out = Path(args.output)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot create {out}: {exc.strerror or exc}") from exc
    rows, meta = read_rows(out)
    wanted = {c.key(p) for c in configs for p in c.planners}
    if rows and not args.resume and not args.force:
        raise UsageError(f"{out} already holds the results of a bench; --resume continues "
                         "them, --force starts over")
    if args.force or not args.resume:
        rows, meta = [], {}
    if rows:
        old = meta.get("options", {})
        mine = {"runs": opts.runs, "seed": opts.seed, **opts.compile_options(),
                **opts.run_options()}
        if {k: old.get(k) for k in mine} != mine:
            raise UsageError(f"{out} holds results made with other options "
                             f"({', '.join(f'{k}={old.get(k)}' for k in mine)}); resume with "
                             "those, or start over with --force")
    done = {row_key(r) for r in rows}
    todo = units(configs, done)
    if todo and args.solver == "dense":
        from khc.cli import _loops

        # the timings are the compiled loops' (their first build, announced, before any clock)
        _loops.build()
    command = "khc " + " ".join(shlex.quote(a) for a in sys.argv[1:]) \
        if Path(sys.argv[0]).name in ("khc", "__main__.py") else "khc bench …"
    meta = {"khc_version": __version__, "machine": _machine(), "compiled": _compiled(),
            "options": {"runs": opts.runs, "seed": opts.seed, **opts.compile_options(),
                        **opts.run_options()},
            "commands": meta.get("commands", []) + [command],
            "elapsed_s": float(meta.get("elapsed_s", 0.0))}
    t_start = time.perf_counter()
    progress = Progress(sum(len(u.configs) for u in todo) * opts.runs,
                        sum(len(u.configs) for u in todo))

    def save(new_rows: list[dict]) -> None:
        for r in new_rows:        # each row's typical run: a trace file of its own
            lines = r.pop(TYPICAL_RUN, None)
            if lines is not None:
                (out / "runs").mkdir(exist_ok=True)
                atomic_write_text(out / "runs" / f"{run_name(r)}.jsonl",
                                  "".join(json.dumps(x) + "\n" for x in lines))
        rows.extend(new_rows)
        meta["elapsed_s_this_run"] = time.perf_counter() - t_start
        atomic_write_text(out / "results.json", to_json(rows, meta))
        atomic_write_text(out / "results.csv", to_csv(rows))
        progress.row(len(new_rows))

    elapsed_before = meta["elapsed_s"]
    if args.jobs == 1 or len(todo) <= 1:
        for u in todo:
            save(run_unit(u, opts, tick=progress.tick))
    else:
        _parallel(todo, opts, args.jobs, progress, save)
    progress.close()
    meta["elapsed_s"] = elapsed_before + (time.perf_counter() - t_start)
    mine = [r for r in rows if row_key(r) in wanted]
    atomic_write_text(out / "results.json", to_json(rows, meta))
    atomic_write_text(out / "results.csv", to_csv(rows))
    figures, pictures = [], []
    if not args.no_plots:
        from khc import plots

        if plots.available():
            for s in sorted({int(r["set"]) for r in rows}):
                figures.append(plots.set_figure(rows, s, out).name)
        else:
            print("khc bench: matplotlib is not installed, so no figures (pip install "
                  "'khc[plot]')", file=sys.stderr)
        pictures = run_pictures(out, sorted(mine, key=order_key), opts.seed)
    atomic_write_text(out / "report.md", report(rows, meta, figures, pictures))
    print(table(mine), end="")
    s = summary(mine)
    print(f"\nHP's lowest success ratio: {_fmt(s['hp_min_success'], '.3f')}; planning per "
          f"request, FP/HP at least {_fmt(s['min_speedup_fp'], '.1f')}×, TLP/HP at least "
          f"{_fmt(s['min_speedup_tlp'], '.1f')}×; {meta['elapsed_s']:.0f} s in all. "
          f"Written to {out}/")
    return 0


def _fmt(v, spec: str) -> str:
    return "–" if v is None else format(v, spec)


def _parallel(todo, opts, jobs: int, progress: Progress, save) -> None:
    import multiprocessing
    import queue as queue_mod
    from concurrent.futures import FIRST_COMPLETED, wait

    from khc.hierarchy.build import worker_pool

    ctx = multiprocessing.get_context("spawn")
    with ctx.Manager() as manager, worker_pool(jobs) as pool:
        q = manager.Queue()
        pending = {pool.submit(_unit_worker, u, opts, q, i) for i, u in enumerate(todo)}
        while pending:
            finished, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            while True:
                try:
                    progress.tick(q.get_nowait())
                except queue_mod.Empty:
                    break
            for f in finished:
                _, new_rows = f.result()
                save(new_rows)


def run_pictures(out: Path, rows: list[dict], seed: int) -> list[tuple[str, str | None, str]]:
    """Draw each row's typical run (``runs/NAME.jsonl``, written as the row was) on its world,
    regenerated as the bench made it, into ``runs/NAME.png`` (``khc show``'s picture); the
    (row's label, picture's path under ``out``, "") of each. A typical run that ended before
    its first concrete step (a configuration none of whose runs succeeded, e.g. TLP at 1,458
    cells, whose runs bounce between its policies at once) has nothing to draw: its entry is
    (label, ``None``, how it ended), which the report says in words. Nothing, and one line
    saying so, without matplotlib and networkx (the ``show`` extra)."""
    import tempfile

    from khc.experiments import run_name
    from khc.show import draw

    todo = [r for r in rows if (out / "runs" / f"{run_name(r)}.jsonl").is_file()]
    if not todo:
        return []
    if not draw.available():
        print("khc bench: matplotlib or networkx is not installed, so no pictures of the runs "
              "(pip install 'khc[show]')", file=sys.stderr)
        return []
    from khc.cli.show import run_picture
    from khc.experiments import world_file
    from khc.fsutil import atomic_write_bytes
    from khc.show.layout import build_layout, load_world
    from khc.show.trace import read_trace

    made = []
    worlds: dict[tuple, tuple] = {}
    with tempfile.TemporaryDirectory(prefix="khc-bench-show-") as tmp:
        for r in todo:
            name = run_name(r)
            label = (f"set {r['set']}, {r['section']},{r['room']},{r['building']} "
                     f"({r['cells']} cells), σ {float(r['sigma']):g}, {r['belief']} belief, "
                     f"{str(r['planner']).upper()}")
            trace = out / "runs" / f"{name}.jsonl"
            run = read_trace(trace).episode(0)
            if not run.steps:
                end = run.outcome
                how = f"{end.failure}: {end.detail}" if end is not None and end.failure \
                    else "no outcome line"
                made.append((label, None, f"its typical run ({trace.name}) ended before its "
                             f"first concrete step ({how}), so there is nothing to draw"))
                continue
            key = (int(r["section"]), int(r["room"]), int(r["building"]), float(r["sigma"]))
            if key not in worlds:
                world = load_world(world_file(key, seed, Path(tmp)))
                worlds[key] = (world, build_layout(world))
            world, lay = worlds[key]
            picture = run_picture(world, str(trace), belief=r["belief"])
            atomic_write_bytes(out / "runs" / f"{name}.png",
                               draw.render(lay, "png", run=picture,
                                           title=f"a typical run: {label}"))
            made.append((label, f"runs/{name}.png", ""))
    return made


def report(rows: list[dict], meta: dict, figures: list[str],
           pictures: list[tuple[str, str | None, str]] = ()) -> str:
    from khc.experiments import summary, table

    s = summary(rows)
    o = meta["options"]
    lines = [
        "# khc bench: HP against FP and TLP",
        "",
        f"khc {meta['khc_version']}, on {meta['machine']}.",
        "",
        "Made with " + " then ".join(f"`{c}`" for c in meta["commands"]) +
        f"; {meta['elapsed_s']:.0f} s of wall time in all.",
        "",
        "## Rules every planner follows",
        "",
        f"* {o['runs']} start/goal pairs per configuration, drawn with seed {o['seed']} as the "
        "paper does (one cell in each of the two buildings, either one the start); the same "
        "pairs for every planner of a world.",
        f"* Every local POMDP, whoever plans it, is solved by `{o['solver']}` (or `sarsop` where "
        f"it does not take the model: over 400 states) with a {o['time_limit']:g} s limit and "
        f"precision {o['precision']:g}; rewards R+ = 100, R− = −100, step −1, γ = 0.95.",
        "* Every planner solves its requests' policies (and TLP its legs) with `dense`'s "
        f"compiled loops where they apply: {meta.get('compiled', 'not recorded')}. A compile "
        "never does (its artefacts do not depend on numba). Loading them, once per process "
        "before any planner starts, is in no initialisation time, as imports are not.",
        "* Planning time per request is the time building and solving the request's policies "
        "(HP: one per level; FP: the flat POMDP; TLP: the goal building's POMDP). A policy "
        "reused from an earlier run with the same goal reports the time computing it took.",
        "* Initialisation: HP's is the whole compile of the world (parse, ground, hierarchy) "
        "and its request skeletons; TLP's is solving its building-to-building legs and its "
        "final policies' skeletons. FP has none.",
        "* The same executor and run rules for all: exact Bayes filter, the arrival confidence "
        f"{o.get('confidence', 0.95):g}, at most 2 × cells + 20 concrete steps. HP's abstract "
        "actions end when their own policy terminates"
        + ("" if o.get("abstract_arrival", 0.5) is None else
           f" or once their target holds more than {o.get('abstract_arrival', 0.5):g} of "
           "their level's belief")
        + ("; every level decides again at each step (--interrupt)" if o.get("interrupt")
           else "")
        + ("; the request's policies above the bottom level pass control down once the "
           "goal's node holds as much of theirs"
           if o.get("request_arrival") and o.get("abstract_arrival", 0.5) is not None else "")
        + " (docs/run.md, \"Executing a policy\").",
        "* HP's (and TLP's legs') abstract actions value a slip out of their area as "
        + ("a wrong terminate, as the paper does (eq:aa-t-6)" if o.get("slip_delay") is None
           else f"an arrival {o['slip_delay']:g} steps late")
        + " (docs/hierarchy.md, \"A slip out is a late arrival\").",
        "* In the requests' policies (HP's, FP's, TLP's final) a move that cannot be made "
        + ("is a wait at the step cost; abstract actions give it R−"
           if o.get("nonexec_wait", False) else "costs R−, as in the abstract actions")
        + " (docs/hierarchy.md, \"Waiting where a move cannot be made\").",
        *([f"* HP's (and TLP's legs') abstract actions are solved from a start belief with "
           f"{o['start_spread']:g} of it on their area's cells outside the source and the "
           "target (docs/hierarchy.md, \"The start an abstract action is solved from\")."]
          if o.get("start_spread") else []),
        "",
        "## Targets",
        "",
        f"* HP's lowest success ratio: {_fmt(s['hp_min_success'], '.3f')} (target ≥ 0.95).",
        f"* Per-request planning time, FP over HP: at least {_fmt(s['min_speedup_fp'], '.1f')}×;"
        f" TLP over HP: at least {_fmt(s['min_speedup_tlp'], '.1f')}× (target 10×).",
        "",
        "## Results",
        "",
        "*Expected success* is the mean over a row's runs of the belief at the goal where the run "
        "declared arrival (0 where a guard stopped it): under the model, the chance that the run "
        "succeeded. It estimates the success ratio with about a tenth of its spread "
        "(docs/run.md).",
        "",
        table(rows),
    ]
    for f in figures:
        lines += [f"![{f}]({f})", ""]
    if pictures:
        lines += ["## One typical run per configuration", "",
                  "Of each configuration's runs, the successful one with the median number of "
                  "steps (`khc show WORLD --trace runs/NAME.jsonl` draws it again; "
                  "docs/show.md): the true path, the most likely cell per step, where control "
                  "passed between policies, and the belief at the start, the middle and the "
                  "end.", ""]
        for label, path, why in pictures:
            lines += [f"### {label}", "", f"![{label}]({path})" if path else f"No picture: {why}.",
                      ""]
    lines += ["See docs/experiments.md for how these compare with the paper's claims and with "
              "the reference implementation.", ""]
    return "\n".join(lines)
