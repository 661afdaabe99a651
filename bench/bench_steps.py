"""Benchmark: how fast a compiled artefact's requests start and decide (issue 19, ``khc run``).

    python bench/bench_steps.py WORLD.hpomdp [--requests 5] [--seed 0] [--max-steps 400]

In this process: ``khc.load``, then for each request (start and goal drawn as the paper
draws them, ``khc.experiments.draw_pairs``' rule: one cell in each of the two end buildings)
HP's on-demand preparation of the request's skeletons (what ``khc run`` does,
:func:`khc.run.policy.prepare_request`; ``--full-init``: every group's first, as ``khc bench``
does), its planning time, and every decision: the wall time
of ``policy.observe(o)`` (the belief update and the choice of the next concrete action,
through any number of policies) and of the first ``act()``. The environment's own step (the
simulator's sampling) is outside every figure. Make a 10,000-cell world with::

    khc gen --config 10k -o /tmp/w10k.kh && khc compile /tmp/w10k.kh -o /tmp/w10k.hpomdp
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("artefact")
    ap.add_argument("--requests", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-steps", type=int, default=400)
    ap.add_argument("--full-init", action="store_true",
                    help="initialise HP as khc bench does (every sibling group first) rather "
                    "than on demand as khc run does")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    import khc
    from khc.run.env import Simulator
    from khc.run.planners import planner
    from khc.run.policy import RunLimits

    t0 = time.perf_counter()
    h = khc.load(args.artefact)
    print(f"khc.load {time.perf_counter() - t0:.2f} s; {h.bottom.model.n_states} bottom states")
    t0 = time.perf_counter()
    hp = planner("hp", h, {}) if args.full_init else planner("hp", h, {}, on_demand=True)
    print(f"HP initialisation {hp.init_time_s:.2f} s ({time.perf_counter() - t0:.2f} s with "
          "the compiled loops' loading)")
    node = h.sst.ancestor_map(1)
    first, last = np.flatnonzero(node == node.min()), np.flatnonzero(node == node.max())
    rng = np.random.default_rng(args.seed)
    limits = RunLimits(max_steps=args.max_steps)
    decisions: list[float] = []
    print("| request | prepare | planning | first act | steps | decision median | p90 | max "
          "| outcome |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---|")
    for _ in range(args.requests):
        a, b = int(rng.choice(first)), int(rng.choice(last))
        start, goal = (a, b) if rng.random() < 0.5 else (b, a)
        before = hp.init_time_s
        t0 = time.perf_counter()
        b0 = np.zeros(h.bottom.model.n_states)
        b0[start] = 1.0
        policy = hp(h, goal, start=b0, limits=limits)
        action = policy.act()
        first_act = time.perf_counter() - t0
        env = Simulator(h.bottom.model, start, rng)
        mine = []
        while not policy.done:
            obs = env.step(action)
            t1 = time.perf_counter()
            policy.observe(obs)
            action = policy.act()
            mine.append(time.perf_counter() - t1)
        decisions += mine
        names = h.bottom.model.states
        ok = policy.failure or ("arrived" if env.s == goal else "elsewhere")
        q = np.quantile(mine, [0.5, 0.9]) * 1e3 if mine else (np.nan, np.nan)
        print(f"| {names[start]} -> {names[goal]} | {(hp.init_time_s - before) * 1e3:.0f} ms | "
              f"{policy.planning_time * 1e3:.0f} ms | {first_act * 1e3:.0f} ms | {policy.steps} | "
              f"{q[0]:.2f} ms | {q[1]:.2f} ms | {max(mine, default=0) * 1e3:.1f} ms | {ok} |")
    if decisions:
        print(f"all {len(decisions)} decisions: median {statistics.median(decisions) * 1e3:.2f} ms,"
              f" mean {statistics.fmean(decisions) * 1e3:.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
