"""Inline expectations for the broken-KB corpus.

``tests/kb/bad/*.kh`` hold mistakes the checker finds (``khc lint --check-only``);
``tests/kb/bad_ground/*.kh`` hold mistakes only grounding and weighing find (``khc lint``),
so those files must check clean.

A comment ``%! CODE@COL`` on a line says: a diagnostic with that code starts on this line at
that column. Several may share a line (``%! KH105@12 KH201@3``). A file's expectations are the
complete set: every diagnostic the checker gives for it (errors and warnings) must be listed,
and every listed one must be given.

A few mistakes can only be reported in a file the corpus file imports (an import cycle closes
in the module that imports back). ``%! PATH:LINE CODE@COL ...`` expects such a diagnostic on
line LINE of PATH, a path relative to the corpus file (``%! ../lib/cycle_b.kh:3 KH122@8``).
Files under tests/kb/lib/ are helpers for such imports; they lint clean on their own (see
tests/test_kb_corpus.py), except the ones named in :data:`LIB_NOT_CLEAN`.
"""

from __future__ import annotations

import re
from pathlib import Path

EXPECT = re.compile(r"%!\s*(.*)$")
ELSEWHERE = re.compile(r"^(\S+\.kh):(\d+)\s+(.*)$")
ITEM = re.compile(r"(KH\d{3})@(\d+)")

#: An expectation: (resolved path, line, column, code).
Expected = tuple[Path, int, int, str]


def expectations_at(path: Path) -> set[Expected]:
    """Every diagnostic ``path`` expects, in itself or (with ``%! PATH:LINE``) elsewhere."""
    here = path.resolve()
    out: set[Expected] = set()
    for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        m = EXPECT.search(line)
        if not m:
            continue
        target, where, items = here, lineno, m.group(1)
        other = ELSEWHERE.match(items)
        if other:
            target = (path.parent / other.group(1)).resolve()
            where, items = int(other.group(2)), other.group(3)
        for code, col in ITEM.findall(items):
            out.add((target, where, int(col), code))
    return out


def expectations(path: Path) -> set[tuple[int, int, str]]:
    """The expectations in ``path`` itself: (line, column, code)."""
    here = path.resolve()
    return {(line, col, code) for p, line, col, code in expectations_at(path) if p == here}


def expected_codes(path: Path) -> set[str]:
    return {code for *_, code in expectations_at(path)}


#: Codes no .kh file can provoke, because the checker rejects every such KB first; the
#: grounding driver's tests (tests/test_ground.py) give each its failing example.
NOT_FROM_KB = frozenset({"KH802", "KH803"})

#: Codes ``khc show`` reports and ``khc lint`` does not (a world need not be a grid): their
#: examples are the files of tests/kb/show, which lint clean and which tests/test_show.py
#: checks give exactly the expected diagnostics through :mod:`khc.show.layout`.
FROM_SHOW = frozenset({"KH806"})

#: corpus folder → whether its files go through grounding and weighing as well
STAGES = {"bad": False, "bad_ground": True}


def corpus_files(root: Path, folder: str = "bad") -> list[Path]:
    return sorted((root / "tests" / "kb" / folder).glob("*.kh"))


def all_corpus_files(root: Path) -> list[tuple[Path, bool]]:
    """Every corpus file with whether it is checked through grounding."""
    return [(p, ground) for folder, ground in STAGES.items() for p in corpus_files(root, folder)]


def show_files(root: Path) -> list[Path]:
    """The examples of :data:`FROM_SHOW` (not linted as the corpus is: they lint clean)."""
    return sorted((root / "tests" / "kb" / "show").glob("*.kh"))


def lib_files(root: Path) -> list[Path]:
    return sorted((root / "tests" / "kb" / "lib").glob("*.kh"))


#: Helper modules that exist to be imported in a broken way and do not lint clean alone.
LIB_NOT_CLEAN = frozenset({"cycle_a.kh", "cycle_b.kh"})
