"""A value an import sets that breaks a module's expression is reported at the import, in the
file the user wrote, with a note at the module's expression (docs/language.md)."""

from __future__ import annotations

from pathlib import Path

from khc import diagnostics as D
from khc.check import check_file

MODULE = """module scaled;
param scale = 1;
param p = 0.5;
let half = p / scale;
sort spot;
var at : spot;
obs at : spot;
action go modifies at;
relation same(spot, spot);
same(X, X) :- spot(X).
transition go: same = 1 / scale;
observation go: same = half + half;
"""

WORLD = """world w;
import "scaled.kh"({args});
values spot = {{A, B}};
abstract R;
hierarchy at by is_in;
pairs is_in = {{(A, R), (B, R)}};
"""


def _check(tmp_path: Path, monkeypatch, args: str):
    (tmp_path / "scaled.kh").write_text(MODULE, encoding="utf-8")
    (tmp_path / "w.kh").write_text(WORLD.format(args=args), encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    return check_file("w.kh").diagnostics


def test_division_in_table_and_let_is_one_error_at_the_argument(tmp_path, monkeypatch) -> None:
    """scale = 0 divides by zero in a table entry and in a let: one error, at '0'."""
    diags = _check(tmp_path, monkeypatch, "scale = 0")
    assert [(d.code, d.span.path, d.span.line, d.span.column) for d in diags] == \
        [(D.BAD_EXPRESSION, "w.kh", 2, 28)]
    d = diags[0]
    assert "'scaled'" in d.message and "division by zero" in d.message
    (note,) = d.notes
    assert note.span.path == "scaled.kh" and note.span.line in (4, 11)


def test_the_argument_written_first_is_blamed(tmp_path, monkeypatch) -> None:
    """p = 3 makes the observation 6 / 1 out of range through the let 'half'; scale = 0.5
    makes 1 / 0.5 = 2 and 'half' 6: each argument gets one error, at itself."""
    diags = _check(tmp_path, monkeypatch, "p = 3, scale = 0.5")
    got = sorted((d.code, d.span.line, d.span.column) for d in diags)
    # the transition reads scale (column 35); the observation reads half, so p and scale:
    # the first written, p (column 24)
    assert got == [(D.PROBABILITY_RANGE, 2, 24), (D.PROBABILITY_RANGE, 2, 35)]
    assert all(d.span.path == "w.kh" and d.notes[0].span.path == "scaled.kh" for d in diags)


def test_module_own_failure_stays_in_the_module(tmp_path, monkeypatch) -> None:
    """An expression that fails on the module's own values is the module's mistake."""
    (tmp_path / "broken.kh").write_text(MODULE.replace("param scale = 1;", "let scale = 0;"),
                                        encoding="utf-8")
    (tmp_path / "w.kh").write_text(WORLD.format(args="p = 0.5").replace("scaled", "broken"),
                                   encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    diags = check_file("w.kh").diagnostics
    assert {(d.code, d.span.path) for d in diags} == {(D.BAD_EXPRESSION, "broken.kh")}
