"""Benchmark: cold `khc compile` on the paper's worlds (issue 5), beside the reference
implementation's initialisation times (../shared/benchmarks/README.md, idle re-measurement).

    python bench/bench_compile.py [--configs 2x2x2@0.2,2x2x2@1.0,3x2x2@0.2,3x3x2@0.2,3x3x3@0.2]
                                  [--jobs 2] [--seed 0] [--busy 4]

Each configuration runs `khc gen` and then `khc compile --no-cache` in a fresh process (its peak
memory is its own), then compiles once more with a warm cache to show what the cache saves.

The reference figures are its idle re-measurement; it has none at sigma 0.5 or 1.0. ``--busy N``
runs N busy-looping processes beside every compile, the reference's own conditions for its
first table (load 4-6 on the 2 cores), and compares with that table's figures instead: like for
like where only loaded figures exist.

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
#: ... and on the loaded machine (load 4-6 on 2 cores), the only figures at sigma 0.5 and 1.0
REFERENCE_INIT_LOADED = {"2x2x2@0.2": 9.4, "2x2x2@0.5": 12.8, "2x2x2@1.0": 9.4, "3x2x2@0.2": 15.9,
                         "3x3x2@0.2": 85.6, "3x3x3@0.2": 226.0}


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
    ap.add_argument("--busy", type=int, default=0,
                    help="busy-looping processes beside each compile (compare with the "
                         "reference's loaded figures)")
    args = ap.parse_args(argv)
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(args.busy)]
    try:
        return _bench(args, busy)
    finally:
        for p in busy:
            p.kill()
            p.wait()


def _bench(args, busy: list) -> int:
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
    kind = "loaded" if busy else "idle"
    print("| world | cells | abstract actions | solved (+ shared), cold | init (cold) | "
          "of which build | wall (cold) | peak | warm init (solved) | "
          f"reference init ({kind}) | speed-up (init) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for spec, cold, wall, peak, warm, warm_wall in rows:
        ref = (REFERENCE_INIT_LOADED if busy else REFERENCE_INIT).get(spec)
        cells = {"2x2x2": 128, "3x2x2": 288, "3x3x2": 648, "3x3x3": 1458}[spec.split("@")[0]]
        init = sum(cold["stages"].values())
        warm_init = sum(warm["stages"].values())
        print(f"| {spec} | {cells} | {cold['abstract_actions']} | "
              f"{cold['solved']} (+ {cold.get('shared', 0)}) | "
              f"{init:.2f} s | {cold['stages'].get('build', 0):.2f} s | {wall:.2f} s | "
              f"{peak:.0f} MiB | {warm_init:.2f} s ({warm['solved']}) | "
              f"{f'{ref:.1f} s' if ref else '-'} | {f'{ref / init:.1f}x' if ref else '-'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
