"""``khc asp world.kh``: print the clingo program a world lowers to."""

from __future__ import annotations

import argparse
import sys


def register(sub) -> None:
    p = sub.add_parser("asp", help="print the ASP (clingo) program a KB lowers to",
                       description="Check a KB and print the clingo program khc grounds to "
                       "compute its transition diagram (see docs/semantics.md).")
    p.add_argument("file", metavar="FILE", help="the .kh file")
    p.add_argument("-o", "--output", metavar="OUT", default="-", help="write here, not stdout")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from khc.check import check_file
    from khc.cli._report import print_diagnostics
    from khc.fsutil import atomic_write_text
    from khc.lower import lower

    checked = check_file(args.file)
    print_diagnostics(list(checked.diagnostics))
    if checked.kb is None:
        return 1
    text = lower(checked.kb).text
    if args.output == "-":
        sys.stdout.write(text)
    else:
        atomic_write_text(args.output, text)
    return 0
