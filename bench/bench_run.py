"""Benchmark: task requests on a generated world (issue 6): success ratio, path relative cost,
relative error and planning time per request, for known and uniform initial beliefs.

    python bench/bench_run.py [--config 2x2x2] [--sigmas 0.2,0.5,1.0] [--episodes 233] [--seed 0]

Start and goal are drawn as the paper does, and as ``khc bench`` draws them
(``khc.experiments.draw_pairs``): cells in different buildings (the first and the last building).
Every request plans from scratch (no policy cache), so the planning time is that of computing
the hierarchical policy.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    sys.path.insert(0, str(ROOT))
    import khc
    from khc.experiments import draw_pairs, seed_of
    from khc.run.episodes import ShortestPaths, summarise
    from khc.run.runner import run_episode

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="2x2x2")
    ap.add_argument("--sigmas", default="0.2,0.5,1.0")
    ap.add_argument("--episodes", type=int, default=233)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    rows = []
    from khc.gen import PRESETS

    if args.config not in PRESETS:
        ap.error(f"unknown --config {args.config!r}; known: {', '.join(PRESETS)}")
    preset = PRESETS[args.config]
    size = (preset.section, preset.room, preset.building)
    with tempfile.TemporaryDirectory() as tmp:
        for sigma in args.sigmas.split(","):
            world = Path(tmp) / f"w{sigma}.kh"
            subprocess.run([sys.executable, "-m", "khc", "gen", "--config", args.config,
                            "--sigma", sigma, "--seed", str(args.seed), "-o", str(world)],
                           check=True, env=env)
            t0 = time.perf_counter()
            h = khc.compile_file(world, cache_dir=False, seed=args.seed)
            init = time.perf_counter() - t0
            paths = ShortestPaths(h.bottom.model)
            world = (*size, float(sigma))
            pairs = draw_pairs(h, args.episodes, args.seed, world)
            for belief in ("known", "uniform"):
                rng = np.random.default_rng(seed_of(args.seed, *world, belief, "hp"))
                episodes = []
                for start, goal in pairs:
                    ep, _ = run_episode(h, goal, start, belief=belief, rng=rng, paths=paths)
                    episodes.append(ep)
                s = summarise(episodes)
                rows.append((sigma, belief, init, s, [e.planning_time_s for e in episodes]))
    print(f"| {args.config} σ | belief | episodes | success | path rel. cost | rel. error | "
          "planning median | planning mean | steps | compile |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for sigma, belief, init, s, plan in rows:
        prc, prc_sd = s["path_relative_cost_mean"], s["path_relative_cost_std"]
        cost = "-" if prc is None else f"{prc:.2f} ± {prc_sd:.2f}"
        print(f"| {sigma} | {belief} | {s['episodes']} | {s['success_ratio']:.3f} | {cost} | "
              f"{s['relative_error_mean']:.3f} | {statistics.median(plan) * 1e3:.1f} ms | "
              f"{statistics.fmean(plan) * 1e3:.1f} ms | {s['steps_mean']:.1f} | {init:.2f} s |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
