"""``khc evaluate MODEL POLICY``: simulate a policy and report its mean discounted return."""

from __future__ import annotations

import json


def register(subparsers) -> None:
    p = subparsers.add_parser("evaluate", help="simulate a policy on a .pomdp model",
                              description="Simulate POLICY (khc .npz, APPL .policy or "
                              "pomdp-solve .alpha) on MODEL; prints the mean discounted return "
                              "with a 95% confidence interval.")
    p.add_argument("model", help="the .pomdp file")
    p.add_argument("policy", help="the policy file")
    p.add_argument("--episodes", type=int, default=1000, help="episodes (default 1000)")
    p.add_argument("--horizon", type=int, default=None,
                   help="steps per episode (default: where discounting makes the rest < 1e-3)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--format", choices=("text", "json"), default="text")
    p.set_defaults(run=run)


def run(args) -> int:
    from khc.cli._model import read_model
    from khc.solvers.belief import evaluate
    from khc.solvers.policy import AlphaPolicy

    model = read_model(args.model)
    policy = AlphaPolicy.load(args.policy)
    ev = evaluate(model, policy, episodes=args.episodes, horizon=args.horizon, seed=args.seed)
    if args.format == "json":
        print(json.dumps(ev.as_dict(), sort_keys=True))
    else:
        print(f"mean discounted return {ev.mean:.6g}, 95% CI [{ev.ci_low:.6g}, {ev.ci_high:.6g}] "
              f"({ev.episodes} episodes of {ev.horizon} steps, seed {ev.seed})")
    return 0
