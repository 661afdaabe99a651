"""One shallow hierarchy for internal and abort paths, kept apart from user diagnostics.

User mistakes in a ``.kh`` file are :class:`khc.diagnostics.Diagnostic` values, never exceptions.
These exceptions are for inputs that cannot be processed at all (unreadable or foreign files,
usage errors) and carry a one-line, user-facing message.
"""

from __future__ import annotations


class KhcError(Exception):
    """Base class: a failure the CLI reports as one line and exit code :attr:`exit_code`."""

    #: the CLI's exit code for it: 2, a usage error or an unreadable input (DESIGN.md)
    exit_code = 2


class UsageError(KhcError):
    """A command line or API call that cannot be honoured (unknown name, bad option)."""


class InputError(KhcError):
    """An unreadable, damaged or foreign input file.

    ``location`` is ``path:line:col`` where known, so the CLI can print a located message.
    """

    def __init__(self, message: str, *, path: str | None = None, line: int | None = None,
                 column: int | None = None) -> None:
        self.path = path
        self.line = line
        self.column = column
        where = ""
        if path is not None:
            where = path
            if line is not None:
                where += f":{line}"
                if column is not None:
                    where += f":{column}"
            where += ": "
        super().__init__(where + message)
        self.message = message


class UnreachableGoal(KhcError):
    """A request whose goal the start cannot reach under the world's actions (the world falls
    into parts, KH804): the job cannot be done on its own terms, so the CLI exits 1."""

    exit_code = 1
