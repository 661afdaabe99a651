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
    from khc.check.loader import read_source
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
    sources: dict[str, str] = {}
    unreadable = False
    for path in args.files:
        try:
            found = lint_file(path, ground=not args.check_only)
        except InputError as exc:
            print(f"khc lint: error: {exc}", file=sys.stderr)
            unreadable = True
            continue
        diags = [d for d in found
                 if not (args.errors_only and d.severity is not Severity.ERROR)]
        all_diags.extend(diags)

    def source_of(p: str) -> str | None:
        if p not in sources:
            try:
                sources[p] = read_source(_path(p))
            except InputError:
                return None
        return sources[p]

    if args.format == "json":
        sys.stdout.write(render.format_json(all_diags))
    elif all_diags:
        sys.stdout.write(render.format_text(all_diags, source_of))
        print(render.summary(all_diags), file=sys.stderr)
    if unreadable:
        return 2
    return 1 if any(d.is_error for d in all_diags) else 0


def _path(p: str):
    from pathlib import Path
    return Path(p)
