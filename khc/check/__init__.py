"""Check stage: ``.kh`` files → a resolved, typed KB (:mod:`khc.kb`), or diagnostics."""

from __future__ import annotations

from pathlib import Path

from khc.check.checker import CheckResult, check_loaded
from khc.check.loader import load


def check_file(path: str | Path, text: str | None = None) -> CheckResult:
    """Parse and check ``path`` with everything it imports.

    ``text`` replaces the file's contents (an editor's unsaved buffer). Raises
    :class:`khc.errors.InputError` only when the root file cannot be read.
    """
    return check_loaded(load(path, text))


__all__ = ["CheckResult", "check_file"]
