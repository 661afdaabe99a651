"""Benchmark: .kh → bottom POMDP (check + lower + ground + weigh) on generated worlds.

    python bench/bench_bottom.py [--configs 2x2x2,3x3x3,10k,50k] [--repeat 1]

Each configuration runs in a fresh process (so its peak memory is its own) on a world that
`khc gen --config NAME` writes; the table gives wall time per stage and the peak resident set.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

_CHILD = r"""
import json, resource, sys, time
from khc.pipeline import bottom_pomdp
t0 = time.perf_counter()
r = bottom_pomdp(sys.argv[1])
total = time.perf_counter() - t0
m = r.bottom.model if r.bottom is not None else None
print(json.dumps({
    "ok": r.bottom is not None, "errors": sum(d.is_error for d in r.diagnostics),
    "states": m.n_states if m else 0,
    "transitions": int(sum(t.nnz for t in m.T)) if m else 0,
    "stages": r.timings.stages, "total": total,
    "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
}))
"""


def run_one(config: str, tmp: Path) -> dict:
    world = tmp / f"{config}.kh"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    subprocess.run([sys.executable, "-m", "khc", "gen", "--config", config, "-o", str(world)],
                   check=True, env=env)
    out = subprocess.run([sys.executable, "-c", _CHILD, str(world)], check=True, env=env,
                         capture_output=True, text=True)
    return json.loads(out.stdout)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", default="2x2x2,3x3x3,10k,50k")
    ap.add_argument("--repeat", type=int, default=1, help="runs per config (best is shown)")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for config in args.configs.split(","):
            best = min((run_one(config, Path(tmp)) for _ in range(args.repeat)),
                       key=lambda r: r["total"])
            rows.append((config, best))
    print("| world | states | transitions | check | lower | ground | weigh | total | peak |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for config, r in rows:
        st = r["stages"]
        print(f"| {config} | {r['states']:,} | {r['transitions']:,} | {st.get('check', 0):.2f} s"
              f" | {st.get('lower', 0):.2f} s | {st.get('ground', 0):.2f} s | "
              f"{st.get('weigh', 0):.2f} s | {r['total']:.2f} s | {r['peak_mib']:.0f} MiB |")
    return 0 if all(r["ok"] for _, r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
