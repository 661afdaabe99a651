"""The corpus of broken files: each is rejected with an InputError at the line and column its
first line announces (``# expect: LINE:COL message fragment``), and nothing else escapes."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from khc.errors import InputError
from khc.pomdp.cassandra import read

BAD = Path(__file__).resolve().parents[1] / "data" / "pomdp_bad"
EXPECT = re.compile(r"# expect: (\d+):(\d+) (.+)")
FILES = sorted(p.name for p in BAD.glob("*.pomdp"))


def test_corpus_is_large_enough():
    assert len(FILES) >= 30


@pytest.mark.parametrize("name", FILES)
def test_bad_file(name):
    path = BAD / name
    first = path.read_text().splitlines()[0]
    m = EXPECT.fullmatch(first)
    assert m, f"{name}: first line must be '# expect: LINE:COL fragment'"
    line, column, fragment = int(m[1]), int(m[2]), m[3]
    with pytest.raises(InputError) as info:
        read(path)
    e = info.value
    assert (e.line, e.column) == (line, column), str(e)
    assert fragment in e.message, str(e)
    assert str(e).startswith(f"{path}:{line}:{column}: ")
