"""Benchmark sarsop, perseus and pbvi on the larger Cassandra models against APPL SARSOP.

Each (model, solver, budget) runs in its own child process, so peak memory (ru_maxrss of the
child) is that run's own. Writes a markdown table; the APPL figures are those of
``/work/shared/benchmarks/README.md`` §2 (lower / upper at 10 s and 60 s).

    python bench/bench_solvers.py                       # everything, 10 s and 60 s
    python bench/bench_solvers.py --models Hallway.pomdp,iff.POMDP --budgets 10 --solvers sarsop
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
DATA = os.path.join(ROOT, "tests", "data", "pomdp")

MODELS = ["Hallway.pomdp", "Hallway2.pomdp", "TagAvoid.pomdp", "tiger-grid.POMDP", "mit.POMDP",
          "4x5x2.95.POMDP", "iff.POMDP", "milos-aaai97.POMDP"]
SOLVERS = ["sarsop", "perseus", "pbvi"]
#: APPL SARSOP (pomdpsol --precision 0.001), [lower, upper] at 10 s and 60 s CPU.
APPL = {
    "Hallway.pomdp": ((0.971, 1.219), (0.994, 1.206)),
    "Hallway2.pomdp": ((0.2695, 0.929), (0.353, 0.906)),
    "TagAvoid.pomdp": ((-6.328, -1.299), (-6.201, -1.795)),
    "tiger-grid.POMDP": ((2.119, 2.545), (2.25, 2.533)),
    "mit.POMDP": ((0.769, 0.885), (0.795, 0.885)),
    "4x5x2.95.POMDP": ((2.083, 2.104), (2.083, 2.083)),
    "iff.POMDP": ((8.967, 9.936), (9.013, 9.919)),
    "milos-aaai97.POMDP": ((49.17, 71.79), (49.61, 70.67)),
}

CHILD = r"""
import json, resource, sys, time
from khc.pomdp import cassandra
from khc.solvers import solve
from khc.solvers.result import Settings
path, solver, budget, precision = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
m = cassandra.read(path)
t = time.perf_counter()
r = solve(m, solver, Settings(time_limit=budget, precision=precision, seed=0))
out = r.summary()
out["wall_s"] = time.perf_counter() - t
out["peak_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(out))
"""


def run_one(model: str, solver: str, budget: float, precision: float) -> dict:
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, "-c", CHILD, os.path.join(DATA, model), solver,
                           str(budget), str(precision)], capture_output=True, text=True, env=env,
                          timeout=budget * 3 + 120)
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1:] or ["failed"]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def fmt(x, nd=4):
    return "–" if x is None else f"{x:.{nd}f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default=",".join(MODELS))
    ap.add_argument("--solvers", default=",".join(SOLVERS))
    ap.add_argument("--budgets", default="10,60", help="seconds, comma-separated")
    ap.add_argument("--precision", type=float, default=1e-4,
                    help="solver precision (default 1e-4: for pbvi/perseus it is a Bellman "
                    "tolerance, and 1e-3 would stop them early while budget remains)")
    ap.add_argument("--out", default=os.path.join(HERE, "results", "solvers.md"))
    ap.add_argument("--json", default=None, help="also write the raw results here")
    args = ap.parse_args(argv)
    models = args.models.split(",")
    solvers = args.solvers.split(",")
    budgets = [float(b) for b in args.budgets.split(",")]
    raw = []
    for model in models:
        for budget in budgets:
            for solver in solvers:
                t = time.time()
                r = run_one(model, solver, budget, args.precision)
                r.update(model=model, solver=solver, budget=budget)
                raw.append(r)
                print(f"{model} {solver} {budget:g}s -> {r.get('lower')} / {r.get('upper')} "
                      f"({time.time() - t:.1f} s)", flush=True)
    lines = ["| model | budget | solver | lower | upper | #alpha | peak MiB | time s | "
             "APPL lower / upper (same budget) |", "|---|---|---|---|---|---|---|---|---|"]
    for r in raw:
        ref = APPL.get(r["model"])
        appl = "–"
        if ref and r["budget"] in (10.0, 60.0):
            lo, up = ref[0 if r["budget"] == 10.0 else 1]
            appl = f"{lo} / {up}"
        if "error" in r:
            lines.append(f"| {r['model']} | {r['budget']:g} s | {r['solver']} | error: "
                         f"{' '.join(r['error'])} | | | | | {appl} |")
            continue
        lines.append(f"| {r['model']} | {r['budget']:g} s | {r['solver']} | {fmt(r['lower'])} | "
                     f"{fmt(r['upper'])} | {r['alphas']} | {r['peak_mib']:.0f} | "
                     f"{r['time_s']:.1f} | {appl} |")
    # the target: best lower at the largest budget vs APPL at 10 s and 60 s
    top = max(budgets)
    lines += ["", f"Best lower bound at {top:g} s against APPL SARSOP:", "",
              "| model | best khc lower (solver) | APPL 10 s | APPL 60 s | ≥ 10 s | ≥ 60 s |",
              "|---|---|---|---|---|---|"]

    def cmp(x: float, ref: float) -> str:
        if x >= ref:
            return "yes"
        # APPL's figures are rounded (3-4 significant decimals): say so rather than hide it
        digits = len(str(ref).split(".")[1]) if "." in str(ref) else 0
        return "equal at APPL's rounding" if round(x, digits) >= ref else "no"

    for model in models:
        cands = [r for r in raw if r["model"] == model and r["budget"] == top and "error" not in r]
        if not cands or model not in APPL:
            continue
        best = max(cands, key=lambda r: r["lower"])
        (l10, _), (l60, _) = APPL[model]
        lines.append(f"| {model} | {best['lower']:.4f} ({best['solver']}) | {l10} | {l60} | "
                     f"{cmp(best['lower'], l10)} | {cmp(best['lower'], l60)} |")
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(raw, fh, indent=1)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
