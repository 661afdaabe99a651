#!/usr/bin/env python3
"""khc.gym on a compiled world: what making the environment, a reset and a step cost, and HP
through it against ``khc run``'s own loop on the same seed (docs/gym.md, "Cost").

    khc gen --config 10k -o w10k.kh && khc compile w10k.kh -o w10k.hpomdp
    python bench/bench_gym.py w10k.hpomdp --goal C5000 --steps 20000

Prints figures; asserts nothing (timings on a shared machine vary: compare the ratios).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("world")
    p.add_argument("--goal", required=True)
    p.add_argument("--steps", type=int, default=20000, help="random moves timed")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    import numpy as np

    import khc
    import khc.gym
    from khc.run.policy import RunLimits
    from khc.run.runner import run_episode
    from khc.run.planners import planner

    t0 = time.perf_counter()
    h = khc.load(args.world)
    t_load = time.perf_counter() - t0
    n = h.bottom.model.n_states
    t0 = time.perf_counter()
    env = khc.gym.KhcEnv(h, args.goal)
    t_make = time.perf_counter() - t0
    t0 = time.perf_counter()
    env.reset(seed=args.seed)
    t_first_reset = time.perf_counter() - t0
    resets = []
    for _ in range(20):
        t0 = time.perf_counter()
        env.reset()
        resets.append(time.perf_counter() - t0)
    rng = np.random.default_rng(args.seed)
    moves = rng.integers(0, h.bottom.model.n_actions, args.steps)
    times = []
    env.reset(seed=args.seed)
    for a in moves:
        t0 = time.perf_counter()
        _, _, term, trunc, _ = env.step(int(a))
        times.append(time.perf_counter() - t0)
        if term or trunc:
            env.reset()
    print(f"{args.world}: {n:,} states, {h.bottom.model.n_actions} actions, "
          f"step bound {env.max_steps:,}")
    print(f"khc.load {t_load:.2f} s; KhcEnv(...) {t_make * 1e3:.1f} ms (reward table "
          f"{env.rewards.nbytes / 1e3:.0f} kB); first reset (shortest paths for the start "
          f"draw) {t_first_reset * 1e3:.1f} ms; later resets median "
          f"{statistics.median(resets) * 1e6:.0f} us")
    print(f"step (a random move), over {len(times):,}: median {statistics.median(times) * 1e6:.1f}"
          f" us, 99th percentile {np.percentile(times, 99) * 1e6:.1f} us, max "
          f"{max(times) * 1e3:.2f} ms")

    # HP through the environment, and khc run's loop (run_episode) on the same seed
    t0 = time.perf_counter()
    agent = khc.gym.PolicyAgent(env)     # loads the solver's compiled loops (once a process)
    t_agent = time.perf_counter() - t0
    t0 = time.perf_counter()
    obs, info = env.reset(seed=args.seed)
    agent.reset(info)
    total = 0.0
    while True:
        obs, r, term, trunc, info = env.step(agent.act())
        total += r
        if term or trunc:
            break
        agent.observe(obs)
    t_gym = time.perf_counter() - t0
    from khc.run.episodes import ShortestPaths, sample_start
    from khc.run.reachable import request_reach

    h2 = khc.load(args.world)            # its own skeletons, as the agent's were built
    model = h2.bottom.model
    goal = env.goal
    rng = np.random.default_rng(args.seed)
    s0 = sample_start(rng, request_reach(model, goal).able, goal, ShortestPaths(model))
    t0 = time.perf_counter()
    hp = planner("hp", h2, {}, on_demand=True)     # the loops are loaded by now
    ep, _ = run_episode(h2, goal, s0, rng=rng, limits=RunLimits(), cache={}, planner=hp)
    t_run = time.perf_counter() - t0
    print(f"PolicyAgent(env) {t_agent:.2f} s (the solver's compiled loops loaded, once a "
          "process)")
    print(f"HP through the env (reset, plan, run): {info['steps']} steps, "
          f"return {total:g}, success {info['is_success']}, {t_gym:.2f} s")
    print(f"khc run's loop (run_episode) on the same seed: {ep.steps} steps, success "
          f"{ep.success}, {t_run:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
