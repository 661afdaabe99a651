"""Every broken KB in tests/kb/bad gives exactly the diagnostics its comments expect, and every
registered code is exercised by at least one of them."""

from __future__ import annotations

from pathlib import Path

import pytest

from khc.check import check_file
from khc.diagnostics import CODES
from tests.kbcorpus import corpus_files, expectations

ROOT = Path(__file__).resolve().parent.parent
FILES = corpus_files(ROOT)


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_corpus_file(path: Path, monkeypatch) -> None:
    monkeypatch.chdir(path.parent)
    expected = expectations(path)
    assert expected, f"{path.name} states no expectation"
    result = check_file(path.name)
    actual = {(d.span.line, d.span.column, d.code) for d in result.diagnostics
              if d.span.path == path.name}
    elsewhere = [d for d in result.diagnostics if d.span.path != path.name]
    assert not elsewhere, f"diagnostics outside the file: {elsewhere}"
    assert actual == expected, (
        f"missing: {sorted(expected - actual)}; unexpected: {sorted(actual - expected)}")


def test_every_code_is_exercised() -> None:
    seen = {code for p in FILES for (_, _, code) in expectations(p)}
    missing = sorted(set(CODES) - seen)
    assert not missing, f"codes with no failing example in tests/kb/bad: {missing}"


def test_corpus_is_large_enough() -> None:
    assert len(FILES) >= 40
