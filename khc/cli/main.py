"""Entry point of the ``khc`` command.

Each subcommand lives in its own module under ``khc.cli`` and exposes
``register(subparsers) -> None``; the parser it adds sets ``run=callable(args) -> int``.
The order of :data:`SUBCOMMANDS` is the order ``khc --help`` lists them in. Subcommand modules
are imported only when the command line names them, so ``khc lint`` never pays for scipy, and
``khc --help`` and ``khc --version`` import none of them (they list each by its name and help).

Exit codes (DESIGN.md): 0 done; 1 the input has errors or the job failed on its own terms;
2 usage errors, unreadable or foreign files, unknown names; 130 interrupted (Ctrl-C, SIGINT:
one line, no traceback). An unexpected exception is an internal error: it is reported as such,
with where to report it, and exits 70.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
import traceback
from collections.abc import Sequence

from khc import __version__
from khc.errors import KhcError

#: BLAS / OpenMP threads of the ``khc`` process unless the environment already says (read when
#: numpy is first imported, which is after this module). khc's matrices are small and it
#: parallelises with processes (``--jobs``): a multi-threaded BLAS gains nothing on an idle
#: machine and, with another process on the cores, its spinning threads made the 2x2x2 sigma 1.0
#: compile 7x slower (1.9 s -> 13 s on 2 cores).
BLAS_THREADS = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
for _name, _value in BLAS_THREADS.items():
    os.environ.setdefault(_name, _value)

#: (name, module, one-line help). Add a subcommand here and in its own module.
SUBCOMMANDS: tuple[tuple[str, str, str], ...] = (
    ("lint", "khc.cli.lint", "check .kh knowledge bases and print diagnostics"),
    ("asp", "khc.cli.asp", "print the ASP (clingo) program a KB lowers to"),
    ("pomdp", "khc.cli.pomdp", "write a world's bottom POMDP, or a goal's task POMDP (.pomdp)"),
    ("gen", "khc.cli.gen", "generate a navigation world of the paper as a .kh file"),
    ("solve", "khc.cli.solve", "solve a .pomdp model and write its policy"),
    ("evaluate", "khc.cli.evaluate", "simulate a policy on a .pomdp model"),
    ("compile", "khc.cli.compile", "build the hierarchy of POMDPs of a world (.hpomdp)"),
    ("inspect", "khc.cli.inspect", "summarise a compiled .hpomdp artefact"),
    ("show", "khc.cli.show", "draw a world's map, or a run on it (SVG, PNG, an HTML viewer)"),
    ("run", "khc.cli.run", "plan and act on a task request with a compiled hierarchy"),
    ("bench", "khc.cli.bench", "run the paper's experiments: HP against FP and TLP"),
    ("lsp", "khc.cli.lsp", "run the language server (LSP over stdio) for editors"),
)

EXIT_OK = 0
EXIT_ERRORS = 1
EXIT_USAGE = 2
EXIT_INTERNAL = 70
#: a Ctrl-C (SIGINT): 128 + the signal's number, as shells report a command it ended
EXIT_INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse would exit 2 too; keep its message shape
        self.print_usage(sys.stderr)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = _Parser(prog="khc", description="Knowledge-based hierarchical POMDP compiler.")
    parser.add_argument("--version", action="version", version=f"khc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    # only the named subcommand's module is imported; the others (and all of them for
    # ``khc --help`` or ``khc --version``) are listed by name and help alone
    wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, module, help_text in SUBCOMMANDS:
        if wanted == name:
            importlib.import_module(module).register(sub)
        else:
            sub.add_parser(name, help=help_text)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command line; its exit code. A Ctrl-C (KeyboardInterrupt) anywhere in it, the
    imports of the subcommand's modules included, is one line and exit code 130."""
    try:
        argv = list(sys.argv[1:] if argv is None else argv)
        parser = build_parser(argv)
        args = parser.parse_args(argv)
        run = getattr(args, "run", None)
        if run is None:
            parser.print_help(sys.stderr)
            return EXIT_USAGE
        return int(run(args))
    except KhcError as exc:
        print(f"khc: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        _interrupted()
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return EXIT_OK
    except Exception:  # an internal error: never blame the user for it
        print("khc: internal error (this is a bug in khc, please report it with the input "
              "that caused it):", file=sys.stderr)
        traceback.print_exc()
        return EXIT_INTERNAL


def entry() -> None:
    """The ``khc`` program (the console script, and ``python -m khc``): :func:`main`, then
    exit with its code.

    Once :func:`main` has returned, the outcome is decided (an artefact written, or the work
    abandoned and said so), so SIGINT is ignored from there on: a Ctrl-C during the
    interpreter's shutdown (joining the process pool's threads, flushing) was a
    ``KeyboardInterrupt`` there, and the process then died by the signal (exit -2) after
    printing that it had written its output.

    An interrupted command ends with ``os._exit(130)`` once its streams are flushed: CPython
    remembers a ``KeyboardInterrupt`` that passed through some of its C layers even when khc
    caught it, and ``python -m`` then re-raised SIGINT on itself at exit (exit -2 after
    "khc: interrupted", for a Ctrl-C during the imports). Nothing is left to do by then: the
    worker processes are stopped (:func:`khc.hierarchy.build.worker_pool`) and half-written
    files removed (:func:`khc.fsutil.atomic_write_bytes`) on the way out of :func:`main`."""
    # ``python -m khc`` installs a plain handler before it imports anything (khc/__main__.py);
    # from here on a Ctrl-C is a KeyboardInterrupt, which main() reports
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        code = main()
    except KeyboardInterrupt:            # between main's own handling and this line
        _interrupted()
        code = EXIT_INTERRUPTED
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    if code == EXIT_INTERRUPTED:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError, AttributeError):
                stream.flush()
        os._exit(EXIT_INTERRUPTED)
    raise SystemExit(code)


def _interrupted() -> None:
    with contextlib.suppress(OSError, ValueError):   # stderr closed: the exit code says it
        print("khc: interrupted", file=sys.stderr, flush=True)


if __name__ == "__main__":
    entry()
