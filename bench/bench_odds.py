"""The chance that a bench passes issue 21's bar by luck of the draw: what one bench of 233 runs
a row can tell about HP against FP.

    python bench/bench_odds.py [DIR] [--draws 20000] [--seed 0] [--ratios 0.95,1,1.05]

DIR is a ``khc bench`` folder (default ``docs/results``). The bar, on every row of sets 1 and
2: HP's path relative cost at most 1.10 x FP's, HP's success at least 0.97 and at least FP's
less 0.02. Each row is drawn again ``--draws`` times from its own figures, as another bench of
the same size would give it: each planner's successes from a binomial over the row's runs at
its *expected* success (the mean belief at the goal where its runs declared arrival, which
estimates the true success ratio about ten times more tightly than the row's count:
docs/run.md, "Expected success"; the success ratio where a bench has no such column), and its
mean path cost from a normal around the row's mean with the row's spread over that many
successful runs. The script prints how often the cost clause, the success clause and both hold
on every row at once:

* for HP as measured (each planner drawn from its own row);
* for a planner exactly as good as FP (HP drawn from FP's rows);
* for a planner whose path cost is ``r`` x FP's, for each ``r`` of ``--ratios``, with FP's
  success and HP's spread.

The rows' own means stand in for the true ones, so the figures are estimates of the odds, not
the odds; they say how large a difference one bench can separate from chance.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

#: issue 21's bar (must-show 1)
COST_RATIO, MIN_SUCCESS, SUCCESS_MARGIN = 1.10, 0.97, 0.02


@dataclass(frozen=True)
class Row:
    """One planner's figures in one configuration of a bench."""

    runs: int
    success: float          # the true success ratio, as estimated
    cost: float             # mean path relative cost over the successful runs
    spread: float           # its standard deviation over those runs


def read_rows(folder: Path) -> dict[tuple[str, str], dict[str, Row]]:
    """``(set, sigma) -> {planner: Row}`` for the rows of sets 1 and 2 where both HP and FP
    ran."""
    path = folder / "results.csv"
    if not path.exists():
        raise SystemExit(f"{path}: no such file (a khc bench folder holds one)")
    out: dict[tuple[str, str], dict[str, Row]] = {}
    with open(path, encoding="utf-8", newline="") as f:
        for r in csv.DictReader(f):
            if r["set"] not in ("1", "2") or r["planner"] not in ("hp", "fp"):
                continue
            expected = r.get("expected_success_mean") or r["success_ratio"]
            out.setdefault((r["set"], r["sigma"]), {})[r["planner"]] = Row(
                int(r["runs"]), float(expected), float(r["path_relative_cost_mean"]),
                float(r["path_relative_cost_std"] or 0.0))
    both = {k: v for k, v in out.items() if {"hp", "fp"} <= v.keys()}
    if not both:
        raise SystemExit(f"{path}: no row of sets 1 and 2 has both HP and FP")
    return both


def draw(row: Row, draws: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``draws`` redraws of a row of ``row.runs`` runs: (success ratios, mean path costs)."""
    wins = rng.binomial(row.runs, min(max(row.success, 0.0), 1.0), draws)
    n = np.maximum(wins, 1)
    cost = rng.normal(row.cost, row.spread / np.sqrt(n))
    return wins / row.runs, cost


def odds(rows: dict, draws: int, seed: int, hp_of=None) -> tuple[float, float, float]:
    """How often (cost clause, success clause, both) hold on every row at once, HP's rows
    given by ``hp_of(key, figures)`` (default: HP's own)."""
    rng = np.random.default_rng(seed)
    cost_ok = np.ones(draws, dtype=bool)
    success_ok = np.ones(draws, dtype=bool)
    for key in sorted(rows):
        figures = rows[key]
        hp = hp_of(key, figures) if hp_of else figures["hp"]
        s_hp, c_hp = draw(hp, draws, rng)
        s_fp, c_fp = draw(figures["fp"], draws, rng)
        cost_ok &= c_hp <= COST_RATIO * c_fp
        success_ok &= (s_hp >= MIN_SUCCESS - 1e-12) & (s_hp >= s_fp - SUCCESS_MARGIN - 1e-12)
    return float(cost_ok.mean()), float(success_ok.mean()), float((cost_ok & success_ok).mean())


def scaled(ratio: float):
    """HP with FP's success and ``ratio`` x FP's path cost, HP's own spread scaled alike."""
    def hp_of(key, figures) -> Row:
        hp, fp = figures["hp"], figures["fp"]
        return Row(hp.runs, fp.success, ratio * fp.cost, hp.spread * ratio * fp.cost / hp.cost
                   if hp.cost > 0 else hp.spread)
    return hp_of


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", nargs="?", default=str(ROOT / "docs" / "results"))
    ap.add_argument("--draws", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ratios", default="0.95,1.0,1.03,1.05")
    args = ap.parse_args(argv)
    if args.draws < 1:
        ap.error("--draws must be at least 1")
    try:
        ratios = [float(x) for x in args.ratios.split(",")]
    except ValueError:
        ap.error(f"--ratios takes numbers separated by commas, not {args.ratios!r}")
    rows = read_rows(Path(args.folder))
    print(f"Issue 21's bar on {len(rows)} rows of sets 1 and 2 ({args.folder}), "
          f"{args.draws} redraws of each (bench/bench_odds.py)")
    print("| HP | cost clause | success clause | both |")
    print("|---|---:|---:|---:|")
    cases = [("as measured", None), ("as good as FP", lambda k, f: f["fp"])]
    cases += [(f"cost {r:g} x FP's, FP's success", scaled(r)) for r in ratios]
    for label, hp_of in cases:
        c, s, both = odds(rows, args.draws, args.seed, hp_of)
        print(f"| {label} | {c:.3f} | {s:.3f} | {both:.3f} |")
    worst = min(rows, key=lambda k: rows[k]["fp"].success)
    fp = rows[worst]["fp"]
    p = fp.success
    # the chance that one row of FP's own, at its expected success, reaches 0.97
    need = math.ceil(MIN_SUCCESS * fp.runs - 1e-9)
    reach = float((np.random.default_rng(args.seed).binomial(fp.runs, p, args.draws)
                   >= need).mean())
    print(f"\nFP's lowest expected success is {p:.4f} (set {worst[0]}, σ = {worst[1]}): "
          f"a row of {fp.runs} runs at that rate reaches {MIN_SUCCESS} in {reach:.2f} of "
          "draws.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
