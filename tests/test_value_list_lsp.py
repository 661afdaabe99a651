"""A value list written without braces (``values cell = A1..A3, B1..B3;``) is indexed for the
language server as the braced one: definition and hover of a value in the second range."""

from __future__ import annotations

from khc.check import check_file
from khc.check.loader import load
from khc.lsp.features import hover
from khc.lsp.index import index

WORLD = """world vl;
import navigation;
values cell = A1..A3, B1..B3;
abstract SA, SB, Top;
pairs is_at_right = {(A2, A1), (A3, A2), (B1, A3), (B2, B1), (B3, B2)};
pairs is_in = {(A1, SA), (A2, SA), (A3, SA), (B1, SB), (B2, SB), (B3, SB), (SA, Top), (SB, Top)};
"""


def test_a_value_of_the_second_range_resolves_and_hovers(tmp_path, monkeypatch) -> None:
    (tmp_path / "vl.kh").write_text(WORLD, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    checked = check_file("vl.kh")
    assert checked.ok and not checked.diagnostics, checked.diagnostics
    ix = index(load("vl.kh"))
    use = WORLD.index("(B3, SB)") + 1
    occ = ix.at("vl.kh", use)
    assert occ is not None and occ.name == "B3"
    (decl,) = ix.resolve(occ)
    assert WORLD[decl.span.start:decl.span.end] == "B1..B3"
    assert decl.kind == "value" and decl.sort == "cell"
    text = hover(ix, checked.kb, occ)
    assert text is not None and "cell" in text
    # the range's ends are declarations too, each at its own position
    end = ix.at("vl.kh", WORLD.index("B1..B3") + len("B1..B"))
    assert end is not None and end.name == "B3" and end.is_decl
