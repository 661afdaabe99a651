"""The grounding driver: clingo's messages come back located at the user's lines."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from khc import diagnostics as D
from khc.check import check_file
from khc.diagnostics import Span
from khc.ground import GroundingError, ground
from khc.lower import lower

ROOT = Path(__file__).resolve().parent.parent


def _program():
    kb = check_file(ROOT / "examples" / "carry.kh").kb
    return kb, lower(kb)


def _sizes(kb, program):
    return {g.index: (g.local_size(kb), len(g.actions)) for g in program.groups}


def _with_rule(program, rule: str, span: Span | None):
    """The program with one more line, mapped to ``span`` (as if a .kh construct made it)."""
    lines = program.text.splitlines()
    at = len(lines) - 3  # before the fixed tail
    text = "\n".join(lines[:at] + [rule] + lines[at:]) + "\n"
    source_map = program.source_map[:at] + (span,) + program.source_map[at:]
    return replace(program, text=text, source_map=source_map)


USER = Span("world.kh", 7, 3, 7, 20)


def test_clingo_error_is_reported_at_the_user_line() -> None:
    kb, program = _program()
    diagram = ground(_with_rule(program, "bad(X) :- not r_step_right(X,X).", USER),
                     _sizes(kb, program))
    (d,) = [d for d in diagram.diagnostics if d.is_error]
    assert (d.code, d.span) == (D.ASP_ERROR, USER)
    assert "unsafe" in d.message


def test_clingo_warning_is_reported_at_the_user_line() -> None:
    kb, program = _program()
    diagram = ground(_with_rule(program, "w(X) :- X = 1/0, s_cell(Y).", USER), _sizes(kb, program))
    codes = {(d.code, d.span) for d in diagram.diagnostics}
    assert (D.ASP_WARNING, USER) in codes


def test_undefined_atom_becomes_empty_relation_warning() -> None:
    kb, program = _program()
    diagram = ground(_with_rule(program, "w(X) :- r_nowhere(X).", USER), _sizes(kb, program))
    (d,) = diagram.diagnostics
    assert (d.code, d.span) == (D.EMPTY_RELATION, USER)
    assert "nowhere(X)" in d.message


def test_problem_in_generated_line_is_an_internal_error() -> None:
    kb, program = _program()
    with pytest.raises(GroundingError):
        ground(_with_rule(program, "bad(X) :- not r_step_right(X,X).", None), _sizes(kb, program))


def test_diagram_is_canonical() -> None:
    kb, program = _program()
    a, b = ground(program, _sizes(kb, program)), ground(program, _sizes(kb, program))
    for ga, gb in zip(a.groups, b.groups):
        assert (ga.out_rows == gb.out_rows).all() and (ga.out_cols == gb.out_cols).all()
        rows = ga.out_rows
        assert (rows[:-1] <= rows[1:]).all()


def test_underscore_variables_stay_distinct(tmp_path) -> None:
    import clingo

    kb_file = tmp_path / "m.kh"
    kb_file.write_text(
        "module m;\nsort node = {a, b, c};\nvar at : node;\nobs at : node;\n"
        "action go modifies at;\nrelation next(node, node);\nrelation reach(node, node);\n"
        "pairs next = {(a, b), (b, c)};\n"
        "reach(A, B) :- next(_A, B), next(A, _A).\n"
        "go may cause at = Y if at = X, reach(X, Y).\n"
        "transition go: reach = 1;\nobservation go: reach = 1;\n")
    kb = check_file(kb_file).kb
    text = lower(kb).text
    assert "r_reach(U_A,U_B) :- r_next(U__A,U_B), r_next(U_A,U__A)." in text
    ctl = clingo.Control(["--warn=none"])
    ctl.add("base", [], text + "\n#show r_reach/2.\n")
    ctl.ground([("base", [])])
    with ctl.solve(yield_=True) as h:
        shown = {str(s) for s in next(iter(h)).symbols(shown=True) if s.name == "r_reach"}
    assert shown == {'r_reach("a","c")'}


def test_model_text_is_str_of_the_model() -> None:
    """ground.model_text (clingo's C API, one reused buffer) gives exactly str(model):
    numbers, negative numbers, quoted strings with escapes and non-ASCII, nested terms, a
    symbol longer than the buffer; and an
    object that is not a clingo model falls back to str()."""
    import clingo

    from khc.ground import model_text

    ctl = clingo.Control()
    ctl.add("base", [], 'p(1..3000). q(X,"a b\\"c",f(X,-X)) :- p(X), X < 4. r(-5). s("ü"). '
                        't("' + "x" * 600 + '"). u("' + "y" * 5000 + '").')
    ctl.ground([("base", [])])
    with ctl.solve(yield_=True) as handle:
        model = next(iter(handle))
        assert model_text(model) == str(model)

    class NotAModel:
        def __str__(self) -> str:
            return "p(1)"

    assert model_text(NotAModel()) == "p(1)"


def test_integer_atoms_are_read_in_runs() -> None:
    from khc.ground import _as_array, _int_atoms

    shown = 'out(0,1,2) out(0,-3,4) trel(1,2,3) out(1,5,6) nexec(0,7) hier("a","b")'
    found = _int_atoms(shown)
    assert found == {"out": ["0,1,2,0,-3,4", "1,5,6"], "trel": ["1,2,3"], "nexec": ["0,7"]}
    assert _as_array(found, "out", 3).tolist() == [[0, 1, 2], [0, -3, 4], [1, 5, 6]]
    assert _as_array(found, "viol", 2).shape == (0, 2)
