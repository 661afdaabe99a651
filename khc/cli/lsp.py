"""``khc lsp``: run the language server on stdin/stdout (for editors; see docs/editors.md).

Needs pygls (``pip install 'khc[lsp]'``); without it, one line on stderr and exit 2.
"""

from __future__ import annotations

import argparse
import sys


def register(sub) -> None:
    p = sub.add_parser("lsp", help="run the language server (LSP over stdio) for editors",
                       description="Run the .kh language server, speaking the Language Server "
                       "Protocol on stdin/stdout: diagnostics (those of khc lint), go to "
                       "definition, references, hover, completion, outline and quick fixes. "
                       "See docs/editors.md.")
    p.add_argument("--stdio", action="store_true",
                   help="use stdin/stdout (the default and only transport; accepted because "
                   "editors pass it)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import importlib.util

    if importlib.util.find_spec("pygls") is None:  # only khc.lsp imports it
        print("khc lsp: error: the language server needs pygls 2 "
              "(pip install 'khc[lsp]' or pip install 'pygls>=2')", file=sys.stderr)
        return 2
    from khc.lsp.server import main

    return main()
