#!/usr/bin/env python3
"""khc's hierarchical policy (HP) and a random policy through the same Gymnasium environment.

    khc compile examples/paper12.kh -o paper12.hpomdp
    python examples/gym_hp_vs_random.py paper12.hpomdp --goal C12 --episodes 20 --seed 0

Both play the same episodes: episode k of either is reset with seed SEED + k, so it starts in
the same state and its simulator draws from the same generator (the actions differ, so the
draws soon do). HP sees what any agent sees: at reset the start (the environment's belief is
``known``, khc run's default; ``--belief uniform`` withholds it), then each step's
observation, which it feeds to its belief filter (khc.gym.PolicyAgent). The random policy
draws each action from the environment's action space (seeded with SEED), ``terminate``
(declaring arrival) included. Prints each policy's mean return (the paper's rewards: the step
cost per move, R- for a move that cannot be made, R+ or R- for terminate at or off the goal)
and its success ratio. Needs gymnasium (pip install 'khc[gym]'); docs/gym.md.
"""

from __future__ import annotations

import argparse
import statistics
import sys


def episode(env, seed: int, agent=None) -> tuple[float, bool, int]:
    """One episode from ``reset(seed=seed)``: its return, whether it succeeded, its moves.
    ``agent`` None: uniformly random actions from the action space."""
    obs, info = env.reset(seed=seed)
    if agent is not None:
        agent.reset(info)
    total = 0.0
    while True:
        action = agent.act() if agent is not None else env.action_space.sample()
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        if terminated or truncated:
            return total, info["is_success"], info["steps"]
        if agent is not None:
            agent.observe(obs)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("world", help="a compiled world (.hpomdp)")
    p.add_argument("--goal", required=True)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--belief", choices=("known", "uniform"), default="known")
    p.add_argument("--max-steps", type=int, default=None)
    args = p.parse_args(argv)

    import khc.gym

    env = khc.gym.make(args.world, goal=args.goal, belief=args.belief,
                       max_steps=args.max_steps)
    env.action_space.seed(args.seed)
    hp = khc.gym.PolicyAgent(env)
    seeds = range(args.seed, args.seed + args.episodes)
    print(f"{args.world}: goal {args.goal}, belief {args.belief}, {args.episodes} episodes "
          f"(seeds {seeds.start}..{seeds.stop - 1}), step bound {env.unwrapped.max_steps}")
    for name, agent in (("HP", hp), ("random", None)):
        runs = [episode(env, s, agent) for s in seeds]
        returns = [r for r, _, _ in runs]
        spread = statistics.pstdev(returns) if len(returns) > 1 else 0.0
        print(f"{name:<7} mean return {statistics.fmean(returns):8.2f} (sd {spread:.2f})  "
              f"success {sum(ok for _, ok, _ in runs) / len(runs):.2f}  "
              f"mean steps {statistics.fmean(n for _, _, n in runs):.1f}")
    env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
