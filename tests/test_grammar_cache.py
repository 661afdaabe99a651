"""The grammar's parse tables, kept as JSON in the user cache (khc.syntax.tables)."""

from __future__ import annotations

import glob
import os

import lark
import pytest

import khc.syntax.parser as P
from khc.syntax import tables

ROOT = os.path.dirname(os.path.dirname(__file__))
OPTIONS = {"parser": "lalr", "propagate_positions": True, "maybe_placeholders": True}
TEXTS = sorted(glob.glob(os.path.join(ROOT, "examples", "*.kh")) +
               glob.glob(os.path.join(ROOT, "stdlib", "**", "*.kh"), recursive=True))


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    return tmp_path / "khc" / "grammar"


def _no_build(monkeypatch) -> None:
    def refuse(*args, **kwargs):
        raise AssertionError("the grammar was analysed again")
    monkeypatch.setattr(tables, "Lark", type("NoLark", (), {
        "__new__": refuse, "_load_from_dict": staticmethod(lark.Lark._load_from_dict)}))


def _trees(parser) -> list:
    out = []
    for path in TEXTS:
        with open(path, encoding="utf-8") as f:
            out.append(parser.parse(f.read()))
    return out


def test_the_first_run_writes_the_tables_and_the_next_reads_them(cache, monkeypatch) -> None:
    built = tables.parser(P._grammar(), **OPTIONS)
    files = list(cache.iterdir())
    assert len(files) == 1 and files[0].suffix == ".json"
    _no_build(monkeypatch)
    loaded = tables.parser(P._grammar(), **OPTIONS)
    assert TEXTS and _trees(loaded) == _trees(built)
    assert {t.name for t in loaded.terminals} == {t.name for t in built.terminals}
    assert loaded.options.propagate_positions and loaded.options.maybe_placeholders


def test_other_grammars_and_options_get_other_files(cache) -> None:
    g = P._grammar()
    paths = {tables.cache_path(g, OPTIONS), tables.cache_path(g, {"parser": "lalr"}),
             tables.cache_path(g + "\n// edited\n", OPTIONS)}
    assert len(paths) == 3


@pytest.mark.parametrize("damage", [b"", b"{not json", b'{"data": {}, "memo": {}}',
                                    b"\xff\xfe\x00"])
def test_a_damaged_file_is_rebuilt_and_rewritten(cache, damage) -> None:
    path = tables.cache_path(P._grammar(), OPTIONS)
    path.parent.mkdir(parents=True)
    path.write_bytes(damage)
    parser = tables.parser(P._grammar(), **OPTIONS)
    assert _trees(parser)
    assert path.read_bytes() != damage
    assert tables._read(path) is not None


def test_an_unwritable_cache_only_costs_the_build(tmp_path, monkeypatch) -> None:
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocked))
    assert _trees(tables.parser(P._grammar(), **OPTIONS))
