"""Benchmark: cold `khc compile` on the paper's worlds (issue 5), beside the reference
implementation's initialisation times (../shared/benchmarks/README.md, idle re-measurement).

    python bench/bench_compile.py [--configs 2x2x2@0.2,2x2x2@1.0,3x2x2@0.2,3x3x2@0.2,3x3x3@0.2]
                                  [--jobs 2] [--seed 0]

Each configuration runs `khc gen` and then `khc compile --no-cache` in a fresh process (its peak
memory is its own), then compiles once more with a warm cache to show what the cache saves.

"init" is the compile's own stages (check, ground, weigh, SST, build, write), which is what the
reference's timer covers (its constructor: loading the environment through building the
hierarchy); "wall" adds starting Python and importing khc, clingo and scipy (~0.7 s).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: HP initialisation of the paper's C++ implementation, idle machine (seconds)
REFERENCE_INIT = {"2x2x2@0.2": 3.0, "3x2x2@0.2": 5.0, "3x3x2@0.2": 31.0, "3x3x3@0.2": 194.8}


def _run(args: list[str], env: dict) -> tuple[dict, float, float]:
    t0 = time.perf_counter()
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    out = subprocess.run([sys.executable, "-m", "khc", *args], check=True, env=env,
                         capture_output=True, text=True)
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return json.loads(out.stdout), wall, max(peak, before) / 1024


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", default="2x2x2@0.2,2x2x2@1.0,3x2x2@0.2,3x3x2@0.2,3x3x3@0.2")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for spec in args.configs.split(","):
            config, sigma = spec.split("@")
            world = Path(tmp) / f"{config}-{sigma}.kh"
            subprocess.run([sys.executable, "-m", "khc", "gen", "--config", config, "--sigma",
                            sigma, "--seed", str(args.seed), "-o", str(world)], check=True,
                           env=env)
            out = Path(tmp) / f"{config}-{sigma}.hpomdp"
            common = ["compile", str(world), "-o", str(out), "--jobs", str(args.jobs),
                      "--seed", str(args.seed), "--format", "json"]
            cold, wall, peak = _run([*common, "--no-cache"], env)
            cache = Path(tmp) / "cache"
            _run([*common, "--cache", str(cache)], env)
            warm, warm_wall, _ = _run([*common, "--cache", str(cache)], env)
            rows.append((spec, cold, wall, peak, warm, warm_wall))
    print("| world | cells | abstract actions | solved (cold) | init (cold) | of which build | "
          "wall (cold) | peak | warm init (solved) | reference init | speed-up (init) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for spec, cold, wall, peak, warm, warm_wall in rows:
        ref = REFERENCE_INIT.get(spec)
        cells = {"2x2x2": 128, "3x2x2": 288, "3x3x2": 648, "3x3x3": 1458}[spec.split("@")[0]]
        init = sum(cold["stages"].values())
        warm_init = sum(warm["stages"].values())
        print(f"| {spec} | {cells} | {cold['abstract_actions']} | {cold['solved']} | "
              f"{init:.2f} s | {cold['stages'].get('build', 0):.2f} s | {wall:.2f} s | "
              f"{peak:.0f} MiB | {warm_init:.2f} s ({warm['solved']}) | "
              f"{f'{ref:.1f} s' if ref else '-'} | {f'{ref / init:.1f}x' if ref else '-'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
