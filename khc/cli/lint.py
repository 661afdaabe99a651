"""``khc lint FILE...``: check knowledge bases and print diagnostics.

Exit 0 when no file has an error (warnings allowed), 1 when any has, 2 when a file cannot be
read or the command line is wrong.
"""

from __future__ import annotations

import argparse
import sys

from khc.errors import InputError


def register(sub) -> None:
    p = sub.add_parser("lint", help="check .kh knowledge bases and print diagnostics",
                       description="Check .kh knowledge bases (and what they import) and print "
                       "every problem found, with its location.")
    p.add_argument("files", nargs="*", metavar="FILE", help=".kh files to check")
    p.add_argument("--format", choices=("text", "json"), default="text",
                   help="text for people (default), json for programs")
    p.add_argument("--list-codes", action="store_true",
                   help="list every diagnostic code and exit")
    p.add_argument("--errors-only", action="store_true", help="do not report warnings")
    p.add_argument("--check-only", action="store_true",
                   help="only parse and check; skip grounding and weighing a world")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from khc import render
    from khc.cli._report import print_diagnostics
    from khc.diagnostics import Severity
    from khc.pipeline import lint_file

    if args.list_codes:
        sys.stdout.write(render.codes_table(args.format))
        return 0
    if not args.files:
        print("khc lint: error: no FILE given (try 'khc lint examples/paper12.kh')",
              file=sys.stderr)
        return 2
    all_diags = []
    unreadable = False
    for path in args.files:
        try:
            found = lint_file(path, ground=not args.check_only)
        except InputError as exc:
            print(f"khc lint: error: {exc}", file=sys.stderr)
            unreadable = True
            continue
        all_diags.extend(d for d in found
                         if not (args.errors_only and d.severity is not Severity.ERROR))
    print_diagnostics(all_diags, args.format, stream=sys.stdout)
    if unreadable:
        return 2
    return 1 if any(d.is_error for d in all_diags) else 0
