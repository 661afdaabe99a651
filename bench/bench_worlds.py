"""Benchmark: drawn worlds (issue 18, item 3): lint, compile and run requests on worlds nobody
wrote by hand, counting internal errors and success.

    python bench/bench_worlds.py --seconds 600 [--seed 0] [--requests 4] [--episodes 3]
                                 [--planners hp,fp,tlp]
    python bench/bench_worlds.py --worlds 50 [--keep bench/out/worlds]

World k of seed s is drawn by ``tests/worlds_strategy.py`` from ``random.Random("s-k")``, so
``--seed s --first k --worlds 1`` redraws it. Each world is compiled with the default options
(as ``khc compile`` does, without the cache); each of its requests (goal, start, belief) runs
``--episodes`` times with each planner of ``--planners`` (HP, FP and TLP by default; the bar
is HP's, the others are checked for internal errors and their success printed). Printed: one line per world, then worlds and requests tried, internal
errors and problems (lint errors, failed compiles, a model unlike the drawing, KH804 missing on
a cut world or present on a connected one, a request across a cut not refused; both must be
0) and the success ratio over the episodes of connected worlds with sigma <= 0.5 (must be at
least 0.95; for a world with its own basic module, a weight of 0.87 or more for the cell
reached, ``DrawnWorld.sharp``), also split by one and two variables. Box worlds whose box is observed with less
than 0.95 accuracy are left out of that figure and counted on their own: there no affordable
action can make the belief in the box reach the arrival confidence
(``DrawnWorld.well_observed``). Worlds with a group the open pairs inside it do not join
(KH805: khc plans it as its parts, docs/hierarchy.md) are in that figure, and their success
is also printed on its own. ``--keep DIR`` writes every failing world's
``.kh`` file (and its traceback) there, to be minimised into ``tests/data/drawn/``. Exit status
1 when a figure misses its bar.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: the success ratio the connected, well-observed worlds must reach
SUCCESS_BAR = 0.95


def main(argv: list[str] | None = None) -> int:
    sys.path.insert(0, str(ROOT))
    from tests.worlds_strategy import RandomDraw, draw_world, render, split_nodes, try_world

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    stop = ap.add_mutually_exclusive_group()
    stop.add_argument("--worlds", type=int, help="how many worlds (default 20)")
    stop.add_argument("--seconds", type=float, help="draw worlds until this much time is spent")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--first", type=int, default=0, help="index of the first world (default 0)")
    ap.add_argument("--requests", type=int, default=4, help="requests per world (default 4)")
    ap.add_argument("--episodes", type=int, default=3, help="episodes per request (default 3)")
    ap.add_argument("--planners", default="hp,fp,tlp",
                    help="planners to run every request with (default hp,fp,tlp; the bar is "
                    "HP's)")
    ap.add_argument("--keep", metavar="DIR", help="write failing worlds here")
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    args = ap.parse_args(argv)
    planners = tuple(args.planners.split(","))
    if "hp" not in planners or not set(planners) <= {"hp", "fp", "tlp"}:
        ap.error("--planners is a comma-separated subset of hp,fp,tlp that includes hp")
    if args.worlds is None and args.seconds is None:
        args.worlds = 20
    keep = Path(args.keep) if args.keep else None
    if keep:
        keep.mkdir(parents=True, exist_ok=True)

    totals = {"worlds": 0, "requests": 0, "episodes": 0, "internal_errors": 0, "problems": 0,
              "cut_worlds": 0, "refused": 0}
    # (successes, episodes) over connected, well-observed worlds, by variables; and over the
    # box worlds whose cell is observed well, left out of the bar for their box accuracy
    tally = {"one variable": [0, 0], "two variables": [0, 0]}
    noisy_box = [0, 0]
    split = [0, 0]  # connected worlds with a group split (KH805), also in the bar
    everywhere = [0, 0]
    failures: dict[str, int] = {}
    by_planner = {kind: [0, 0] for kind in planners}  # connected, well-observed worlds
    t0 = time.perf_counter()
    k = args.first
    with tempfile.TemporaryDirectory() as tmp:
        while (args.worlds is not None and k < args.first + args.worlds) or \
                (args.seconds is not None and time.perf_counter() - t0 < args.seconds):
            world = draw_world(RandomDraw(f"{args.seed}-{k}"), f"drawn_s{args.seed}_w{k}",
                               requests=args.requests)
            t1 = time.perf_counter()
            out = try_world(world, episodes=args.episodes, seed=k, folder=Path(tmp),
                            planners=planners)
            totals["worlds"] += 1
            totals["requests"] += out.requests
            totals["episodes"] += out.episodes
            totals["internal_errors"] += len(out.errors)
            totals["problems"] += len(out.problems)
            totals["cut_worlds"] += world.cut
            totals["refused"] += out.refused
            everywhere[0] += out.successes
            everywhere[1] += out.episodes
            if out.connected and split_nodes(world):
                split[0] += out.successes
                split[1] += out.episodes
            if out.connected and world.well_observed:
                cell = tally["two variables" if world.load else "one variable"]
                cell[0] += out.successes
                cell[1] += out.episodes
                for kind, (won, ran) in out.planners.items():
                    by_planner[kind][0] += won
                    by_planner[kind][1] += ran
            elif out.connected and world.sharp:
                noisy_box[0] += out.successes
                noisy_box[1] += out.episodes
            for why, n in out.failures.items():
                failures[why] = failures.get(why, 0) + n
            verdict = ("INTERNAL ERROR" if out.errors else "PROBLEM" if out.problems
                       else ", ".join(f"{kind} {won}/{ran}"
                                      for kind, (won, ran) in out.planners.items())
                       or "every request refused")
            if out.refused:
                verdict += f" ({out.refused} refused)"
            print(f"{k:>5} {world.describe()}: {verdict} ({time.perf_counter() - t1:.1f} s)"
                  + (f" {out.failures}" if out.failures else ""), flush=True)
            for line in out.problems + out.errors:
                print("      " + line.strip().replace("\n", "\n      "), flush=True)
            if keep and (not out.ok or out.successes < out.episodes):
                (keep / f"{world.name}.kh").write_text(
                    render(world) + "".join(f"% request: {g} {s} {b}\n"
                                            for g, s, b in world.requests), encoding="utf-8")
                if not out.ok:
                    (keep / f"{world.name}.txt").write_text("\n".join(out.problems + out.errors),
                                                            encoding="utf-8")
            k += 1
    wall = time.perf_counter() - t0
    succ = sum(c[0] for c in tally.values())
    eps = sum(c[1] for c in tally.values())
    ratio = succ / eps if eps else None
    figures = {**totals, "seconds": round(wall, 1), "seed": args.seed,
               "success_connected_sigma_le_0.5": ratio,
               "episodes_connected_sigma_le_0.5": eps,
               **{f"success_{name.replace(' ', '_')}": (c[0] / c[1] if c[1] else None)
                  for name, c in tally.items()},
               "success_by_planner": {kind: (won / ran if ran else None)
                                      for kind, (won, ran) in by_planner.items()},
               "success_box_accuracy_below_0.95": (noisy_box[0] / noisy_box[1]
                                                   if noisy_box[1] else None),
               "success_split_groups": split[0] / split[1] if split[1] else None,
               "success_all": everywhere[0] / everywhere[1] if everywhere[1] else None,
               "failures": failures}
    print()
    print(f"worlds tried        {totals['worlds']} ({wall:.0f} s, seed {args.seed})")
    print(f"requests tried      {totals['requests']} ({totals['episodes']} episodes)")
    print(f"internal errors     {totals['internal_errors']}")
    print(f"problems            {totals['problems']}")
    print(f"cut worlds          {totals['cut_worlds']} (KH804; {totals['refused']} requests "
          "across the cut refused before acting)")
    print("success (connected, sigma <= 0.5 or seen >= 0.87, box accuracy >= 0.95)  "
          + (f"{ratio:.3f} of {eps} episodes" if ratio is not None else "-"))
    for name, (s, n) in tally.items():
        print(f"  {name:<17} " + (f"{s / n:.3f} of {n}" if n else "-"))
    print("  by planner        " + ", ".join(
        f"{kind} {won / ran:.3f}" if ran else f"{kind} -" for kind, (won, ran) in by_planner.items()))
    print("  box accuracy < 0.95 (not in the bar) "
          + (f"{noisy_box[0] / noisy_box[1]:.3f} of {noisy_box[1]}" if noisy_box[1] else "-"))
    print("  split groups (KH805), connected "
          + (f"{split[0] / split[1]:.3f} of {split[1]}" if split[1] else "-"))
    print("success (all)       " + (f"{figures['success_all']:.3f}" if everywhere[1] else "-"))
    if failures:
        print(f"failures            {failures}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1) + "\n", encoding="utf-8")
    bad = totals["internal_errors"] or totals["problems"] or (
        ratio is not None and ratio < SUCCESS_BAR)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
