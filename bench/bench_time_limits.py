"""How far past its time limit a solve ends, in wall time: the timing half of what
``tests/solvers/test_degenerate.py::test_time_limit_is_honoured`` checked until the ninth
session (``wall <= 1.1 x limit``, which failed at 1.78 s for 1.5 s on a slower machine). The
tests now check what a limit guarantees on a clock that moves only when read (the status,
the looks at the clock after the limit); the seconds, which depend on the machine and on
what else runs on it, are measured here.

    python bench/bench_time_limits.py                  # each bounded solver on Hallway2 at 1.5 s, fib on TagAvoid at 0.5 s
    python bench/bench_time_limits.py --repeat 5 --limits 0.5,1.5

Prints, per solver and limit, the wall time of the whole ``solve`` call (the model's checks
and preparation included), the time the result reports, and wall / limit (median and worst
of the repeats). Exits 1 when a worst wall / limit exceeds ``--max-ratio`` (default 1.1, the
old test's bound).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

CASES = [(solver, "Hallway2.pomdp", 1e-9) for solver in ("sarsop", "perseus", "pbvi", "dense")]
CASES.append(("fib", "TagAvoid.pomdp", 1e-12))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--limits", default=None, help="comma-separated seconds (default: 1.5, "
                    "and 0.5 for fib)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--max-ratio", type=float, default=1.1)
    args = ap.parse_args()

    from khc.pomdp import cassandra
    from khc.solvers import solve
    from khc.solvers.result import Settings

    worst_all = 0.0
    print("| solver | model | limit (s) | wall (s), median | worst | reported (s) | wall / limit, worst | status |")
    print("|---|---|---:|---:|---:|---:|---:|---|")
    for solver, name, precision in CASES:
        model = cassandra.read(os.path.join(ROOT, "tests", "data", "pomdp", name))
        limits = ([float(x) for x in args.limits.split(",")] if args.limits
                  else [0.5 if solver == "fib" else 1.5])
        for limit in limits:
            walls, reported, statuses = [], [], set()
            for _ in range(args.repeat):
                t = time.perf_counter()
                r = solve(model, solver, Settings(time_limit=limit, precision=precision))
                walls.append(time.perf_counter() - t)
                reported.append(r.time_s)
                statuses.add(r.status)
            worst = max(walls) / limit
            worst_all = max(worst_all, worst)
            print(f"| {solver} | {name} | {limit:g} | {statistics.median(walls):.3f} | "
                  f"{max(walls):.3f} | {max(reported):.3f} | {worst:.2f} | "
                  f"{', '.join(sorted(statuses))} |", flush=True)
    print(f"\nworst wall / limit: {worst_all:.2f} (bound {args.max_ratio:g})")
    return 0 if worst_all <= args.max_ratio else 1


if __name__ == "__main__":
    raise SystemExit(main())
