"""The parse stage: spans, error recovery, and the pairs fast path agreeing with lark."""

from __future__ import annotations

from pathlib import Path

import pytest

import khc.syntax.parser as P
from khc import diagnostics as D
from khc.gen import PRESETS, WorldSpec, generate, render
from khc.syntax import ast as A
from khc.syntax import parse_text

ROOT = Path(__file__).resolve().parent.parent


def _parse_without_fast_path(text: str, path: str, monkeypatch) -> P.ParseResult:
    monkeypatch.setattr(P, "extract_pairs", lambda t, p, k: (t, []))
    return parse_text(text, path)


@pytest.mark.parametrize("text", [
    (ROOT / "examples" / "paper12.kh").read_text(),
    "world w; pairs r = {}; pairs s = {(A, 1), (B, -2)};\n% pairs x = {(C, D)};\n",
    "world w;\npairs r = {\n  (A, B), % comment\n  (C,\tD)\n};\nsort s;",
    'world w; import "pairs.kh"; pairs r = {(A, B)}; rule(X) :- pairs_of(X).',
    # tuples of different lengths, a tuple over two lines, integers, primes, a keyword
    "world w;\npairs r = {\n  (A, B),\n  (C,\tD, E), (F)\n};\nsort s;",
    "world w;\npairs r = {\n  (A,\n B),\n  (C,\tD) , (-3 ,4)\n};\npairs s = { ( x' , y_1 ) };",
    "world w;\npairs r = {(A, if)};\npairs s = {(A, B)};",
])
def test_fast_path_builds_the_same_ast(text: str, monkeypatch) -> None:
    fast = parse_text(text, "f.kh")
    with monkeypatch.context() as m:
        slow = _parse_without_fast_path(text, "f.kh", m)
    assert fast == slow


def test_fast_path_builds_the_same_ast_for_a_generated_world(monkeypatch) -> None:
    p = PRESETS["3x3x3"]
    text = render(generate(WorldSpec(p.building, p.room, p.section, buildings=p.buildings)))
    fast = parse_text(text, "w.kh")
    blocks = [s for s in fast.file.statements if isinstance(s, A.PairsStmt)]
    assert blocks and all(isinstance(s.tuples, A.PairTuples) for s in blocks)
    # the values and spans it keeps are those of the nodes it builds when asked
    for s in blocks:
        values, spans = s.rows()
        assert spans == [t.span for t in s.tuples]
        assert values == [tuple(c.name.text for c in t.items) for t in s.tuples]
    with monkeypatch.context() as m:
        slow = _parse_without_fast_path(text, "w.kh", m)
    assert fast == slow and hash(fast) == hash(slow)


def test_fast_path_leaves_broken_pairs_to_lark() -> None:
    r = parse_text("world w;\npairs r = {(A, B) (C, D)};\nsort s;\n", "f.kh")
    assert [(d.code, d.span.line, d.span.column) for d in r.diagnostics] == \
        [(D.SYNTAX, 2, 19)]
    assert [type(s) for s in r.file.statements] == [A.SortDecl]


def test_spans_are_one_based_and_end_exclusive() -> None:
    r = parse_text("module m;\nsort cell;\n", "m.kh")
    (decl,) = r.file.statements
    assert (decl.span.line, decl.span.column, decl.span.end_column) == (2, 1, 11)
    assert (decl.name.span.column, decl.name.span.end_column) == (6, 10)


def test_several_syntax_errors_in_one_run() -> None:
    text = "module m;\nsort cell\nvar x : cell;\nrelation r(cell);\np(X) :- q(X)\nsort t;\n"
    r = parse_text(text, "m.kh")
    # each missing terminator is reported just after the statement's last token ...
    assert [(d.code, d.span.line, d.span.column) for d in r.diagnostics] == [
        (D.MISSING_TERMINATOR, 2, 10), (D.MISSING_TERMINATOR, 5, 13)]
    # ... and only the unterminated statements are lost
    assert [type(s).__name__ for s in r.file.statements] == ["VarDecl", "RelationDecl",
                                                             "SortDecl"]


def test_bad_character_is_located() -> None:
    r = parse_text("module m;\nsort $x;\n", "m.kh")
    assert [(d.code, d.span.line, d.span.column) for d in r.diagnostics] == \
        [(D.BAD_CHARACTER, 2, 6)]


def test_empty_text_parses() -> None:
    r = parse_text("", "e.kh")
    assert r.file.statements == () and r.diagnostics == ()


@pytest.mark.parametrize("bare,braced", [
    ("values cell = A1..A6, B1..B6;", "values cell = {A1..A6, B1..B6};"),
    ("sort s = a, b, 1..3;", "sort s = {a, b, 1..3};"),
    ("sort level = 0..9;", "sort level = {0..9};"),
    ("values cell = C1;", "values cell = {C1};"),
])
def test_value_list_without_braces_is_the_braced_one(bare: str, braced: str) -> None:
    """Wherever a value list is accepted, its items (names, integers, ranges) may be written
    without braces: the same items, each with its own span; the list's span runs from the
    first item to the last."""
    a, b = parse_text(bare, "f.kh"), parse_text(braced, "f.kh")
    assert a.diagnostics == () and b.diagnostics == ()
    (sa,), (sb,) = a.file.statements, b.file.statements
    va, vb = sa.values, sb.values
    shift = 1  # the '{' before the first item
    assert [(type(i), i.span.start + shift) for i in va.items] == \
        [(type(i), i.span.start) for i in vb.items]
    first, last = va.items[0].span, va.items[-1].span
    assert (va.span.start, va.span.end) == (first.start, last.end)
    assert bare[va.span.start:va.span.end] == bare.split("= ", 1)[1].rstrip(";")


def test_value_list_without_braces_still_needs_its_terminator() -> None:
    r = parse_text("world w;\nvalues cell = A1..A2, B1..B2\nabstract S;\n", "f.kh")
    assert [(d.code, d.span.line) for d in r.diagnostics] == [(D.MISSING_TERMINATOR, 2)]


#: the words that begin a statement (after the header), and some that only continue one
STARTS = {"import", "param", "let", "sort", "var", "obs", "action", "relation", "defined",
          "values", "abstract", "pairs", "hierarchy", "transition", "observation",
          "renormalize", "impossible", "never"}
NOT_AT_START = {"modifies", "by", "if", "causes", "may", "cause", "not", "transitions",
                "observations"}


def test_next_words_follow_the_grammar():
    next_words = P.next_words
    start = next_words("")
    assert start.keywords == STARTS and start.name  # a name: a rule's head, a law's action
    assert next_words("", first=True).keywords == STARTS | {"module", "world"}
    assert next_words("action up, down ").keywords == {"modifies"}
    assert not next_words("action up, down ").name
    assert next_words("hierarchy robot_loc ").keywords == {"by"}
    assert next_words("up ").keywords == {"causes", "may", "if"}
    assert next_words("up may ").keywords == {"cause"}
    assert next_words("go_up(X, Y) :- ").keywords == {"not"}
    assert next_words("renormalize ").keywords == {"transitions", "observations"}
    assert next_words("var x : ").keywords == frozenset() and next_words("var x : ").name
    assert next_words("sort ;") is None  # not the beginning of any statement
