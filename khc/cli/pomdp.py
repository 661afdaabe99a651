"""``khc pomdp world.kh -o bottom.pomdp``: the bottom POMDP, in Cassandra format; with
``--goal G`` the task POMDP of that goal (FP's, with the paper's rewards)."""

from __future__ import annotations

import argparse
import sys


def register(sub) -> None:
    from khc.hierarchy.options import Options

    d = Options()
    p = sub.add_parser("pomdp",
                       help="write a world's bottom POMDP, or a goal's task POMDP (.pomdp)",
                       description="Parse, check, lower, ground and weigh a world, and write its "
                       "bottom POMDP as a Cassandra .pomdp file (rewards are zero: the bottom "
                       "POMDP has none, paper section 5.1). With --goal G, write instead the "
                       "task POMDP of reaching G, the one FP plans with: the paper's rewards, "
                       "a terminate action, and an absorbing goal (docs/cassandra.md).")
    p.add_argument("file", metavar="FILE", help="the world's .kh file")
    p.add_argument("-o", "--output", metavar="OUT", default="-",
                   help="where to write the .pomdp file ('-' for stdout, the default)")
    p.add_argument("--goal", metavar="G", default=None,
                   help="write the task POMDP of this goal: a state name (C12) or "
                   "var=value,...")
    p.add_argument("--discount", type=float, default=d.discount,
                   help=f"discount to write ({d.discount})")
    p.add_argument("--r-plus", type=float, default=None,
                   help=f"with --goal: R+, terminate at the goal ({d.r_plus:g})")
    p.add_argument("--r-minus", type=float, default=None,
                   help=f"with --goal: R-, terminate elsewhere, a move that cannot be "
                   f"executed ({d.r_minus:g})")
    p.add_argument("--step-cost", type=float, default=None,
                   help=f"with --goal: the reward of every move ({d.step_cost:g})")
    p.add_argument("--format", choices=("text", "json"), default="text",
                   help="how to print diagnostics")
    p.add_argument("--timings", action="store_true", help="print the time each stage took")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from khc.cli._report import print_diagnostics, print_timings
    from khc.errors import UsageError
    from khc.pipeline import bottom_pomdp

    if not 0.0 <= args.discount <= 1.0:
        raise UsageError(f"--discount {args.discount} is outside [0, 1]")
    if args.goal is None and any(x is not None for x in (args.r_plus, args.r_minus,
                                                          args.step_cost)):
        raise UsageError("--r-plus, --r-minus and --step-cost are the task's rewards: "
                         "give --goal too")
    if args.output != "-":
        from khc.fsutil import check_writable

        check_writable(args.output)
    result = bottom_pomdp(args.file, discount=args.discount)
    print_diagnostics(list(result.diagnostics), args.format)
    if args.timings:
        print_timings(result.timings.stages)
    if result.bottom is None:
        return 1
    model = result.bottom.model
    if args.goal is not None:
        model = _task(args, result.bottom)
    from khc.pomdp import cassandra

    if args.output == "-":
        sys.stdout.write(cassandra.dumps(model))
    else:
        cassandra.write(model, args.output)
    return 0


def _task(args: argparse.Namespace, bottom):
    """The task POMDP of ``--goal`` (:func:`khc.run.planners.flat_task`); an unknown goal is
    one line naming the world, exit 2."""
    from khc.errors import UsageError
    from khc.hierarchy.build import bottom_level
    from khc.hierarchy.options import Options
    from khc.run.planners import flat_task
    from khc.run.policy import bottom_state

    try:
        goal = bottom_state(bottom, args.goal)
    except UsageError as exc:
        raise UsageError(f"{args.file}: --goal: {exc}") from None
    d = Options()
    opts = Options(r_plus=d.r_plus if args.r_plus is None else args.r_plus,
                   r_minus=d.r_minus if args.r_minus is None else args.r_minus,
                   step_cost=d.step_cost if args.step_cost is None else args.step_cost,
                   discount=args.discount)
    return flat_task(bottom_level(bottom), goal, opts.rewards(), opts.discount,
                     bottom.model.states[goal]).model
