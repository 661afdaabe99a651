"""``khc pomdp world.kh -o bottom.pomdp``: the bottom POMDP, in Cassandra format."""

from __future__ import annotations

import argparse
import sys


def register(sub) -> None:
    p = sub.add_parser("pomdp", help="build the bottom POMDP of a world (Cassandra format)",
                       description="Parse, check, lower, ground and weigh a world, and write its "
                       "bottom POMDP as a Cassandra .pomdp file (rewards are zero: the bottom "
                       "POMDP has none, paper section 5.1).")
    p.add_argument("file", metavar="FILE", help="the world's .kh file")
    p.add_argument("-o", "--output", metavar="OUT", default="-",
                   help="where to write the .pomdp file ('-' for stdout, the default)")
    p.add_argument("--discount", type=float, default=0.95, help="discount to write (0.95)")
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
    if args.output != "-":
        from khc.fsutil import check_writable

        check_writable(args.output)
    result = bottom_pomdp(args.file, discount=args.discount)
    print_diagnostics(list(result.diagnostics), args.format)
    if args.timings:
        print_timings(result.timings.stages)
    if result.bottom is None:
        return 1
    from khc.pomdp import cassandra

    if args.output == "-":
        sys.stdout.write(cassandra.dumps(result.bottom.model))
    else:
        cassandra.write(result.bottom.model, args.output)
    return 0
