"""``khc compile world.kh -o world.hpomdp``: build and solve the hierarchy of POMDPs."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from contextlib import ExitStack
from pathlib import Path


def register(sub) -> None:
    from khc.hierarchy.build import Options

    d = Options()
    p = sub.add_parser("compile", help="build the hierarchy of POMDPs of a world (.hpomdp)",
                       description="Check and ground a world, build its state space tree and "
                       "every abstract action as a local POMDP, solve and simulate each, and "
                       "write the whole hierarchy as one .hpomdp artefact (docs/hierarchy.md).")
    p.add_argument("file", metavar="FILE", help="the world's .kh file")
    p.add_argument("-o", "--output", metavar="OUT", help="artefact path (default: FILE with "
                   "suffix .hpomdp)")
    p.add_argument("--solver", default=d.solver, help=f"solver backend ({d.solver})")
    p.add_argument("--time-limit", type=float, default=d.time_limit,
                   help=f"seconds per abstract action ({d.time_limit})")
    p.add_argument("--precision", type=float, default=d.precision,
                   help=f"target bound gap per abstract action ({d.precision})")
    p.add_argument("--belief-points", type=int, default=d.belief_points,
                   help="belief-set size for pbvi/perseus")
    p.add_argument("--max-iterations", type=int, default=d.max_iterations)
    p.add_argument("--r-plus", type=float, default=d.r_plus, help=f"R+ ({d.r_plus:g})")
    p.add_argument("--r-minus", type=float, default=d.r_minus, help=f"R- ({d.r_minus:g})")
    p.add_argument("--step-cost", type=float, default=d.step_cost,
                   help=f"reward of each ordinary step ({d.step_cost:g})")
    p.add_argument("--discount", type=float, default=d.discount, help=f"({d.discount})")
    p.add_argument("--simulations", "-M", type=int, default=d.simulations,
                   help=f"simulations per abstract action ({d.simulations})")
    p.add_argument("--max-steps", type=int, default=d.max_steps,
                   help=f"step bound of each simulation ({d.max_steps})")
    p.add_argument("--no-nonexec-penalty", action="store_true",
                   help="do not give R- to actions that are not executable in a state")
    p.add_argument("--no-nonexec-wait", action="store_true",
                   help="give R- to a non-executable action in a request's policies too (by "
                   "default there it is a wait at the step cost: docs/hierarchy.md)")
    p.add_argument("--absb-ng-reward", type=float, default=d.absb_ng_reward,
                   help="reward of each step in absb_ng (default 0; R- makes a wrong "
                   "terminate as costly as a right one is worth, docs/hierarchy.md)")
    p.add_argument("--slip-delay", type=slip_delay_arg, default=d.slip_delay, metavar="D|paper",
                   help="an abstract action's slip out of its area is worth an arrival D "
                   f"steps late (default {d.slip_delay:g}); paper: the paper's eq:aa-t-6, "
                   "worth a wrong terminate (docs/hierarchy.md)")
    p.add_argument("--start-spread", type=start_spread_arg, default=d.start_spread,
                   metavar="P", help="solve each abstract action from a start belief with P "
                   "of it on its area's cells outside the source and the target (default 0, "
                   "the paper's: uniform over the source; docs/hierarchy.md)")
    p.add_argument("--seed", type=int, default=d.seed, help=f"({d.seed})")
    p.add_argument("--jobs", "-j", type=int, default=None,
                   help="processes solving abstract actions (default: all cores)")
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="where abstract actions are solved: this machine's processes (local, "
                   "the default) or a running Dask cluster (dask, needs --scheduler and "
                   "pip install 'khc[dask]'); same artefact either way")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="the Dask scheduler of --executor dask, e.g. tcp://HOST:8786")
    p.add_argument("--connect-timeout", type=float, default=None, metavar="S",
                   help="seconds to reach the Dask scheduler and find a worker (5)")
    cache = p.add_mutually_exclusive_group()
    cache.add_argument("--cache", metavar="DIR", help="solved-action cache folder "
                       "(default: ~/.cache/khc/aa, or $XDG_CACHE_HOME/khc/aa)")
    cache.add_argument("--no-cache", action="store_true", help="use no on-disk cache")
    p.add_argument("--format", choices=("text", "json"), default="text",
                   help="summary for people (text) or programs (json)")
    p.set_defaults(run=run)


def slip_delay_arg(text: str) -> float | None:
    """``--slip-delay`` (compile and bench): ``paper`` (``None``) or a number of steps, at
    least 0 (:func:`khc.hierarchy.options.slip_delay_problem`)."""
    from khc.hierarchy.options import slip_delay_problem

    if text == "paper":
        return None
    return _checked_number(text, slip_delay_problem, "a number of steps or 'paper'")


def start_spread_arg(text: str) -> float:
    """``--start-spread`` (compile and bench): a share, at least 0 and below 1
    (:func:`khc.hierarchy.options.start_spread_problem`)."""
    from khc.hierarchy.options import start_spread_problem

    return _checked_number(text, start_spread_problem, "a share")


def _checked_number(text: str, problem, what: str) -> float:
    """``text`` as a number that ``problem`` (an option's check: its complaint or ``None``)
    accepts; otherwise argparse's usage error, saying ``what`` was expected."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what}, not {text!r}") from None
    complaint = problem(value)
    if complaint:
        raise argparse.ArgumentTypeError(complaint)
    return value


def run(args: argparse.Namespace) -> int:
    from khc.cli._report import print_diagnostics
    from khc.errors import UsageError
    from khc.hierarchy.compile import CompileError, compile_world, options_from, write_artefact

    options = options_from(
        solver=args.solver, time_limit=args.time_limit, precision=args.precision,
        belief_points=args.belief_points, max_iterations=args.max_iterations,
        r_plus=args.r_plus, r_minus=args.r_minus, step_cost=args.step_cost,
        discount=args.discount, simulations=args.simulations, max_steps=args.max_steps,
        seed=args.seed, nonexec_penalty=not args.no_nonexec_penalty,
        absb_ng_reward=args.absb_ng_reward, slip_delay=args.slip_delay,
        nonexec_wait=not args.no_nonexec_wait, start_spread=args.start_spread)
    from khc.solvers import get
    get(options.solver)  # an unknown solver is a usage error before any work
    jobs = args.jobs or os.cpu_count() or 1
    if jobs < 1:
        raise UsageError("--jobs must be at least 1")
    out = args.output or str(Path(args.file).with_suffix(".hpomdp"))
    from khc.fsutil import check_writable

    check_writable(out)
    cache = False if args.no_cache else (Path(args.cache) if args.cache else True)
    t0 = time.perf_counter()
    with ExitStack() as stack:
        solvers = _executor(args, stack)
        try:
            compiled = compile_world(args.file, options, jobs=jobs, cache_dir=cache,
                                     progress=_Progress() if args.format == "text" else None,
                                     solvers=solvers)
        except CompileError as exc:
            print_diagnostics(list(exc.diagnostics), args.format)
            return 1
    print_diagnostics(list(compiled.diagnostics), "text")
    _drop_report(out)
    write_artefact(compiled, out)
    h = compiled.hierarchy
    summary = {"output": out, "levels": len(h.sst.levels) - 1,
               "abstract_actions": len(h.actions), "solved": h.stats["solved"],
               "shared": h.stats["shared"], "cached": h.stats["cached"], "jobs": jobs,
               "executor": args.executor, "solved_in_workers": h.stats["in_workers"],
               "workers": h.stats["where"], "batches": h.stats["batches"],
               "time_s": round(time.perf_counter() - t0, 3),
               "stages": {k: round(v, 3) for k, v in compiled.timings.stages.items()}}
    if args.format == "json":
        print(json.dumps(summary, sort_keys=True))
    else:
        print(f"wrote {out}: {summary['levels']} levels below the root, "
              f"{summary['abstract_actions']} abstract actions ({summary['solved']} solved"
              f"{_workers(summary)}{_shared(summary)}, {summary['cached']} from the cache) in "
              f"{summary['time_s']:.2f} s",
              file=sys.stderr)
    return 0


def _drop_report(out: str) -> None:
    """Remove the ``.compile.json`` report of the artefact ``out`` replaces before writing it:
    the artefact and then its report are each written atomically, so a compile interrupted
    between the two left the new artefact beside the old one's report. Now it leaves it with
    none (or the old artefact with none, interrupted before the artefact's rename)."""
    from khc.errors import InputError
    from khc.hierarchy.artefact import report_path

    report = report_path(out)
    try:
        os.unlink(report)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise InputError(f"cannot replace the compile report: {exc.strerror or exc}",
                         path=report) from exc


def _executor(args: argparse.Namespace, stack: ExitStack):
    """The build's solvers of ``--executor`` (None: the local default); a cluster is connected
    to here, before any work, so that an unreachable one is an error at once."""
    from khc.errors import UsageError

    if args.executor == "local":
        if args.scheduler or args.connect_timeout is not None:
            raise UsageError("--scheduler and --connect-timeout are for --executor dask")
        return None
    if not args.scheduler:
        raise UsageError("--executor dask needs --scheduler ADDRESS (e.g. tcp://HOST:8786)")
    from khc.hierarchy.cluster import CONNECT_TIMEOUT_S, Cluster

    timeout = CONNECT_TIMEOUT_S if args.connect_timeout is None else args.connect_timeout
    if not timeout > 0:
        raise UsageError("--connect-timeout must be positive")
    return stack.enter_context(Cluster(args.scheduler, timeout=timeout)).solvers


def _workers(summary: dict) -> str:
    n = summary["solved_in_workers"]
    return f", {n} of them in {summary['workers']}" if n else ""


def _shared(summary: dict) -> str:
    n = summary["shared"]
    return f", {n} the same problem as one of those" if n else ""


class _Progress:
    """One line per level (plain when piped; redrawn in place on a terminal)."""

    def __init__(self) -> None:
        self.tty = sys.stderr.isatty()
        self.t0: dict[int, float] = {}

    def __call__(self, level: int, done: int, total: int) -> None:
        now = time.perf_counter()
        self.t0.setdefault(level, now)
        elapsed = now - self.t0[level]
        eta = (elapsed / done * (total - done)) if done else 0.0
        line = f"level {level}: {done}/{total} abstract actions solved" + \
            (f", ETA {eta:.0f} s" if done and done < total else "")
        if self.tty:
            end = "\n" if done == total else ""
            print("\r" + line.ljust(60), end=end, file=sys.stderr, flush=True)
        elif done == total:
            print(line + f" ({elapsed:.1f} s)", file=sys.stderr)
