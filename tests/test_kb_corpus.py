"""Every broken KB in tests/kb/bad gives exactly the diagnostics its comments expect, and every
registered code is exercised by at least one of them."""

from __future__ import annotations

from pathlib import Path

import pytest

from khc.check import check_file
from khc.diagnostics import CODES
from khc.pipeline import lint_file
from tests.kbcorpus import FROM_SHOW, LIB_NOT_CLEAN, NOT_FROM_KB, all_corpus_files, \
    corpus_files, expectations_at, expected_codes, lib_files, show_files

ROOT = Path(__file__).resolve().parent.parent
FILES = corpus_files(ROOT)
CASES = all_corpus_files(ROOT)
LIBS = lib_files(ROOT)


@pytest.mark.parametrize("path,ground", CASES,
                         ids=[f"{p.parent.name}/{p.stem}" for p, _ in CASES])
def test_corpus_file(path: Path, ground: bool, monkeypatch) -> None:
    monkeypatch.chdir(path.parent)
    expected = expectations_at(path)
    assert expected, f"{path.name} states no expectation"
    if ground:
        assert check_file(path.name).ok, "a grounding-stage example must check clean"
    found = lint_file(path.name, ground=ground)
    actual = {(Path(d.span.path).resolve(), d.span.line, d.span.column, d.code)
              for d in found}

    def show(items):
        return sorted((str(p.relative_to(path.parent)) if p.is_relative_to(path.parent)
                       else str(p), line, col, code) for p, line, col, code in items)

    assert actual == expected, (
        f"missing: {show(expected - actual)}; unexpected: {show(actual - expected)}")


@pytest.mark.parametrize("path", LIBS, ids=[p.stem for p in LIBS])
def test_lib_module_is_clean(path: Path, monkeypatch) -> None:
    if path.name in LIB_NOT_CLEAN:
        pytest.skip("a helper that is broken on purpose")
    monkeypatch.chdir(path.parent)
    result = check_file(path.name)
    assert not result.diagnostics, [str(d.span) + " " + d.code for d in result.diagnostics]


def test_every_code_is_exercised() -> None:
    seen = {code for p, _ in CASES for code in expected_codes(p)}
    shown = {code for p in show_files(ROOT) for code in expected_codes(p)}
    missing = sorted(set(CODES) - seen - NOT_FROM_KB - FROM_SHOW)
    assert not missing, f"codes with no failing example in tests/kb/bad: {missing}"
    # khc show's codes have their examples in tests/kb/show, and only there
    assert shown == FROM_SHOW and not seen & FROM_SHOW


def test_corpus_is_large_enough() -> None:
    assert len(FILES) >= 70


def test_clean_pairs_shortcut_changes_nothing(monkeypatch, tmp_path) -> None:
    """The checker's whole-block test for clean pairs gives what checking tuple by tuple
    gives: the same diagnostics (the broken corpus), the same KB (the examples and a
    generated world)."""
    from khc.check.passes import pairs as pairs_pass
    from khc.gen import PRESETS, WorldSpec, generate, render

    p = PRESETS["3x3x3"]
    world = tmp_path / "world.kh"
    world.write_text(render(generate(WorldSpec(p.building, p.room, p.section,
                                               buildings=p.buildings))), encoding="utf-8")
    paths = [path for path, _ in CASES] + sorted((ROOT / "examples").glob("*.kh")) + [world]
    for path in paths:
        monkeypatch.chdir(path.parent)
        fast = check_file(path.name)
        with monkeypatch.context() as m:
            m.setattr(pairs_pass, "clean_pairs", lambda *args: False)
            slow = check_file(path.name)
        assert fast == slow, path
