"""Inline expectations for the broken-KB corpus (tests/kb/bad/*.kh).

A comment ``%! CODE@COL`` on a line says: a diagnostic with that code starts on this line at
that column. Several may share a line (``%! KH105@12 KH201@3``). A file's expectations are the
complete set: every diagnostic the checker gives for it (errors and warnings, in the file
itself) must be listed, and every listed one must be given.
"""

from __future__ import annotations

import re
from pathlib import Path

EXPECT = re.compile(r"%!\s*(.*)$")
ITEM = re.compile(r"(KH\d{3})@(\d+)")


def expectations(path: Path) -> set[tuple[int, int, str]]:
    out = set()
    for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        m = EXPECT.search(line)
        if m:
            for code, col in ITEM.findall(m.group(1)):
                out.add((lineno, int(col), code))
    return out


def corpus_files(root: Path) -> list[Path]:
    return sorted((root / "tests" / "kb" / "bad").glob("*.kh"))
