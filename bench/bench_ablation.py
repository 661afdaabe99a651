"""HP's plan quality, one change at a time (issue 21): the bench's worlds, pairs and seeds
(``khc.experiments``), HP under each way of ending abstract actions, against FP's rows of a
committed bench.

    python bench/bench_ablation.py [--sets 1,2] [--sigmas 0.2,0.5,1.0] [--runs 233]
        [--variants paper,interrupt,arrival,both] [--confidence 0.95] [--fp run|DIR|'']

Variants (``khc run`` / ``khc bench`` options, docs/run.md "Executing a policy"):

* ``paper``: ``--abstract-arrival off``, Algorithm 4 as written (each abstract action runs
  until its own policy terminates);
* ``interrupt``: every level decides again at each step (``--interrupt --abstract-arrival
  off``);
* ``arrival``: an abstract action ends once its target holds more than half of its level's
  belief (the default);
* ``both``: ``--interrupt``.

Each row: HP's success, path relative cost (mean over successful runs, ± the half-width of
its 95 % interval, 1.96 s/√n), median planning time per request, and where ``--fp`` names a
bench folder with FP's row for that set and σ (or, by default, FP run now on the same pairs),
FP's success and cost and HP's cost over FP's (FP does not depend on how HP ends abstract
actions; a folder's rows need only the same seed, runs and confidence).
HP's initialisation (the compile) is the same in every variant and not re-measured here.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from khc.experiments import SLIP_DELAY  # noqa: E402  (the compile's default)

#: how HP's abstract actions end (``interrupt``, ``abstract_arrival``: khc.run.policy.RunLimits),
#: whether its request policies pass control down on the belief (``request_arrival``), what a
#: slip out of their area is worth (``slip_delay``) and whether a request's policies wait
#: where a move cannot be made (``nonexec_wait``; both the compile's options). ``paper`` is the
#: paper's letter; ``down`` the default since the sixteenth session (``wait`` in the
#: fourteenth and fifteenth, ``slip`` in the thirteenth, ``arrival`` before). ``nonexec_wait``
#: changes FP's and TLP's final policies too.
_BEFORE = {"request_arrival": False}
VARIANTS = {
    "paper": {"interrupt": False, "abstract_arrival": None, "slip_delay": None,
              "nonexec_wait": False, **_BEFORE},
    "interrupt": {"interrupt": True, "abstract_arrival": None, "slip_delay": None,
                  "nonexec_wait": False, **_BEFORE},
    "arrival": {"interrupt": False, "abstract_arrival": 0.5, "slip_delay": None,
                "nonexec_wait": False, **_BEFORE},
    "both": {"interrupt": True, "abstract_arrival": 0.5, "slip_delay": None,
             "nonexec_wait": False, **_BEFORE},
    "slip": {"interrupt": False, "abstract_arrival": 0.5, "slip_delay": SLIP_DELAY,
             "nonexec_wait": False, **_BEFORE},
    "wait": {"interrupt": False, "abstract_arrival": 0.5, "slip_delay": SLIP_DELAY,
             "nonexec_wait": True, **_BEFORE},
    # the fifteenth session's lead: abstract actions solved from a start belief with 0.3 of
    # it on their area's other cells (docs/hierarchy.md, "The start an abstract action is
    # solved from")
    "spread": {"interrupt": False, "abstract_arrival": 0.5, "slip_delay": SLIP_DELAY,
               "nonexec_wait": True, "start_spread": 0.3, **_BEFORE},
    # four times the paper's M = 100 simulations per abstract action (sixteenth session)
    "m400": {"interrupt": False, "abstract_arrival": 0.5, "slip_delay": SLIP_DELAY,
             "nonexec_wait": True, "simulations": 400, **_BEFORE},
    # request policies pass control down once the goal's node holds more than the abstract
    # arrival's share (docs/run.md, "Executing a policy"): the default
    "down": {"interrupt": False, "abstract_arrival": 0.5, "slip_delay": SLIP_DELAY,
             "nonexec_wait": True, "request_arrival": True},
}


def interval(row: dict) -> float:
    """Half-width of the 95 % interval of the mean path cost (normal approximation over the
    successful runs)."""
    n = round(row["success_ratio"] * row["runs"])
    sd = row["path_relative_cost_std"]
    return 1.96 * sd / math.sqrt(n) if n > 1 and sd is not None else float("nan")


def expected(row: dict) -> str:
    """The row's expected success (docs/run.md, "Expected success") ± the half-width of its
    95 % interval: the true success ratio estimated about ten times more tightly than the
    count, which is what tells a change in success from a draw."""
    mean, sd = row.get("expected_success_mean"), row.get("expected_success_std")
    if mean is None or sd is None:
        return "–"
    return f"{mean:.4f} ± {1.96 * sd / math.sqrt(row['runs']):.4f}"


def success_interval(row: dict) -> tuple[float, float]:
    """Wilson's 95 % interval of the success ratio."""
    n, p, z = row["runs"], row["success_ratio"], 1.96
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return centre - half, centre + half


def fp_rows(folder: Path | None, seed: int, runs: int, confidence: float) -> dict:
    """FP's rows of a committed bench, by (set, sigma), when made with these runs and seed
    (and the arrival confidence: rows from before the option count as 0.95)."""
    if folder is None or not (folder / "results.json").exists():
        return {}
    from khc.experiments import read_rows

    rows, meta = read_rows(folder)
    opts = meta.get("options", {})
    if opts.get("runs") != runs or opts.get("seed") != seed or \
            abs(opts.get("confidence", 0.95) - confidence) > 1e-12:
        return {}
    return {(int(r["set"]), float(r["sigma"])): r for r in rows if r["planner"] == "fp"}


def main(argv: list[str] | None = None) -> int:
    from khc.experiments import BenchOptions, configurations, run_unit, units

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default="1,2")
    ap.add_argument("--sigmas", default="0.2,0.5,1.0")
    ap.add_argument("--runs", type=int, default=233)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--confidence", type=float, default=0.95)
    ap.add_argument("--fp", default="run",
                    help="'run' (FP on the same pairs, now; the default), a bench folder whose "
                    "FP rows to compare with, or '' for none")
    args = ap.parse_args(argv)
    sets = tuple(int(x) for x in args.sets.split(","))
    sigmas = [float(x) for x in args.sigmas.split(",")]
    variants = args.variants.split(",")
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        ap.error(f"unknown variant {unknown[0]!r}; known: {', '.join(VARIANTS)}")
    configs = [c for c in configurations(sets, sigmas) if c.set in (1, 2)]

    def only(planner: str) -> list:
        return [dataclasses.replace(c, planners=(planner,)) for c in configs]

    from khc.cli import _loops

    _loops.build()           # every planner's solves run the compiled loops, as in khc bench
    if args.fp == "run":
        opts = BenchOptions(runs=args.runs, seed=args.seed, confidence=args.confidence)
        fp = {(r["set"], r["sigma"]): r for u in units(only("fp")) for r in run_unit(u, opts)}
    else:
        fp = fp_rows(Path(args.fp) if args.fp else None, args.seed, args.runs,
                     args.confidence)
    hp_configs = only("hp")
    print(f"HP by variant, {args.runs} runs a row, confidence {args.confidence:g} "
          "(bench/bench_ablation.py)")
    print("| set | σ | variant | HP success (95 %) | HP expected success ± 95 % | "
          "HP path cost ± 95 % | planning median ms | FP success | FP path cost | HP / FP |")
    print("|---|---:|---|---|---|---|---:|---:|---:|---:|")
    for variant in variants:
        opts = BenchOptions(runs=args.runs, seed=args.seed, confidence=args.confidence,
                            **VARIANTS[variant])
        for unit in units(hp_configs):
            for row in sorted(run_unit(unit, opts), key=lambda r: r["set"]):
                lo, hi = success_interval(row)
                cost = row["path_relative_cost_mean"]
                ref = fp.get((row["set"], row["sigma"]))
                ratio = "" if ref is None or cost is None else \
                    f"{cost / ref['path_relative_cost_mean']:.3f}"
                print(f"| {row['set']} | {row['sigma']:g} | {variant} | "
                      f"{row['success_ratio']:.3f} ({lo:.3f}–{hi:.3f}) | "
                      f"{expected(row)} | "
                      f"{cost:.3f} ± {interval(row):.3f} | "
                      f"{row['planning_time_s_median'] * 1e3:.2f} | "
                      f"{'' if ref is None else format(ref['success_ratio'], '.3f')} | "
                      f"{'' if ref is None else format(ref['path_relative_cost_mean'], '.3f')} "
                      f"| {ratio} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
