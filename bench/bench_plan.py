"""Benchmark: per-request planning time of HP and TLP, each planner alone on the machine
(issue 7's "HP at least 10x below TLP"), without the episodes around it.

    python bench/bench_plan.py [--world 2,2,2,0.2] [--every 3] [--tries 5] [--seed 0]

Generates and compiles the world as ``khc bench`` does, initialises each planner (HP's request
skeletons; TLP's legs and skeletons), then plans every ``--every``-th cell as the goal
``--tries`` times with no policy cache, and prints the median over goals of each goal's
fastest plan (the least disturbed measure on a shared machine) and the ratio.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, "1")
    sys.path.insert(0, str(ROOT))
    from khc.experiments import world_file
    from khc.hierarchy.compile import compile_world, options_from
    from khc.run.planners import planner

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", default="2,2,2,0.2", help="section,room,building,sigma")
    ap.add_argument("--every", type=int, default=3, help="every how many cells is a goal")
    ap.add_argument("--tries", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    section, room, building, sigma = args.world.split(",")
    world = (int(section), int(room), int(building), float(sigma))
    with tempfile.TemporaryDirectory() as tmp:
        h = compile_world(world_file(world, args.seed, Path(tmp)), options_from(seed=args.seed),
                          cache_dir=False).hierarchy
    goals = range(0, h.bottom.model.n_states, args.every)
    medians = {}
    for kind in ("hp", "tlp"):
        p = planner(kind, h)
        best = []
        for g in goals:
            # planning_time: building and solving the request's policies (what khc bench reports)
            best.append(min(p(h, g).planning_time for _ in range(args.tries)))
        medians[kind] = statistics.median(best)
        print(f"{kind}: init {p.init_time_s * 1e3:.1f} ms, planning {medians[kind] * 1e3:.2f} ms "
              f"per request (median over {len(best)} goals of the best of {args.tries})")
    print(f"TLP / HP: {medians['tlp'] / medians['hp']:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
