"""Pathological but valid inputs (issue 20, item 4): very long rules and files, 10^6-value
ranges, a hierarchy 50 levels deep, unicode, CRLF line ends, huge numbers, and a state space
that would not fit. Each is handled or refused with a diagnostic naming the limit; never a hang
or an out-of-memory kill. Where a blow-up is the risk the lint runs in a subprocess under an
address-space limit (``RLIMIT_AS``) and a timeout, so a regression fails the test instead of
taking the machine down.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from khc import diagnostics as D
from khc.check.passes.declarations import MAX_SORT_VALUES
from khc.pipeline import bottom_pomdp, lint_file
from khc.weigh import MAX_PRODUCT

ROOT = Path(__file__).resolve().parent.parent
PAPER12 = (ROOT / "examples/paper12.kh").read_text(encoding="utf-8")

#: what a subprocess lint may use: far above what these worlds need (~0.1-0.6 GB), far below
#: what the machine has
MEMORY_LIMIT = 2 * 1024 ** 3


def _limited() -> None:  # runs in the child, before exec
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def lint_bounded(path: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    """``khc lint PATH`` in a subprocess with at most :data:`MEMORY_LIMIT` of address space."""
    return subprocess.run([sys.executable, "-m", "khc", "lint", str(path)], capture_output=True,
                          text=True, timeout=timeout, preexec_fn=_limited, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


def codes(diags) -> list[str]:
    return sorted(d.code for d in diags)


def world(cells: str, right: str, is_in: str, *, abstract: str = "S1", head: str = "") -> str:
    return (f"world w;\nimport navigation{head};\nvalues cell = {cells};\nabstract {abstract};\n"
            f"pairs is_at_right = {{{right}}};\npairs is_in = {{{is_in}}};\n")


def corridor(n: int, sep: str = ", ") -> str:
    return world(f"C1..C{n}", sep.join(f"(C{i + 1}, C{i})" for i in range(1, n)),
                 ", ".join(f"(C{i}, S1)" for i in range(1, n + 1)))


def _spans_inside(diags, texts) -> None:
    for d in diags:
        text = texts[d.span.path]
        assert 0 <= d.span.start <= d.span.end <= len(text)
        assert 1 <= d.span.line <= text.count("\n") + 1


# ------------------------------------------------------------------------ long rules, files
def test_a_rule_of_a_thousand_literals(tmp_path):
    body = ", ".join(["is_above(X, Y)"] * 1000)
    f = tmp_path / "w.kh"
    f.write_text(PAPER12 + f"relation far(cell, cell);\nfar(X, Y) :- {body}.\n")
    assert codes(lint_file(f)) == [D.UNUSED_RELATION]  # checked and grounded: 'far' is unused


def test_a_file_of_5000_cells_one_pair_a_line(tmp_path):
    f = tmp_path / "w.kh"
    f.write_text(corridor(5000, sep=",\n    "))
    assert f.stat().st_size > 64 * 1024
    proc = lint_bounded(f)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]


def test_a_100000_line_comment_block(tmp_path):
    f = tmp_path / "w.kh"
    f.write_text(("% a comment line of some length, repeated\n" * 100_000) + PAPER12)
    diags = lint_file(f)
    assert not any(d.is_error for d in diags)


def test_a_64_kib_line_of_garbage_is_one_syntax_error(tmp_path):
    f = tmp_path / "w.kh"
    f.write_text("world w;\n" + "(" * 65_536 + "\n")
    diags = lint_file(f)
    assert D.SYNTAX in codes(diags) and len(diags) <= 25
    _spans_inside(diags, {str(f): f.read_text()} | {d.span.path: f.read_text() for d in diags})


# ------------------------------------------------------------------------------- big ranges
def test_a_million_value_range_is_one_diagnostic_per_problem(tmp_path):
    """10^6 cells, none but two in the hierarchy: one KH604 for the range (it gave 999,998
    diagnostics in ~28 s), naming a few of the values and the count."""
    f = tmp_path / "w.kh"
    f.write_text(world("C1..C1000000", "(C2, C1)", "(C1, S1), (C2, S1)"))
    proc = lint_bounded(f)
    assert proc.returncode == 1
    assert proc.stdout.count("error[KH604]") == 1
    assert "999,998 values of 'robot_loc' given here have no parent" in proc.stdout


@pytest.mark.parametrize("cells", ["C1..C1000001", "C1..C99999999999999999999999",
                                   "0..99999999999999999999999", "C1..C600000, D1..D600000"])
def test_a_range_over_the_limit_is_refused_naming_it(tmp_path, cells):
    """``C1..C99999999999999999999999`` ran out of memory writing its values out."""
    f = tmp_path / "w.kh"
    f.write_text(world(cells, "", "(C1, S1)"))
    proc = lint_bounded(f, timeout=60)
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "error[KH005]" in proc.stdout
    assert f"more than khc allows in one sort ({MAX_SORT_VALUES:,})" in proc.stdout
    assert "Traceback" not in proc.stderr


# ---------------------------------------------------------------------------- deep hierarchies
def _deep(levels: int) -> str:
    """Two chains of ``levels - 1`` abstract values under one top, two cells under each."""
    chains = [f"A{i}" for i in range(1, levels)] + [f"B{i}" for i in range(1, levels)]
    pairs = ["(C1, A1)", "(C2, A1)", "(C3, B1)", "(C4, B1)"]
    pairs += [f"({x}{i}, {x}{i + 1})" for x in "AB" for i in range(1, levels - 1)]
    pairs += [f"(A{levels - 1}, Top)", f"(B{levels - 1}, Top)"]
    return world("C1..C4", "(C2, C1), (C3, C2), (C4, C3)", ", ".join(pairs),
                 abstract=", ".join(chains + ["Top"]))


def test_a_hierarchy_50_levels_deep_compiles(tmp_path):
    f = tmp_path / "deep.kh"
    f.write_text(_deep(50))
    assert not any(d.is_error for d in lint_file(f))
    out = tmp_path / "deep.hpomdp"
    proc = subprocess.run([sys.executable, "-m", "khc", "compile", str(f), "-o", str(out)],
                          capture_output=True, text=True, timeout=300, preexec_fn=_limited,
                          cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "51 levels below the root" in proc.stdout + proc.stderr


# ------------------------------------------------------------------------- unicode and CRLF
def test_a_unicode_name_is_a_located_bad_character(tmp_path):
    """Names are ASCII (docs/language.md): a non-ASCII letter is KH002 at that character,
    with columns counted in characters."""
    f = tmp_path / "w.kh"
    text = world("C1..C2", "(C2, C1)", "(C1, Sé), (C2, Sé)", abstract="Sé")
    f.write_text(text, encoding="utf-8")
    diags = lint_file(f)
    assert D.BAD_CHARACTER in codes(diags) or D.SYNTAX in codes(diags)
    first = min(diags, key=lambda d: d.span.start)
    assert text[first.span.start] == "é"
    _spans_inside(diags, {first.span.path: text})


def test_unicode_in_comments_is_fine(tmp_path):
    f = tmp_path / "w.kh"
    f.write_text("% Ünïcødé, 中文, 𝔘𝔫𝔦𝔠𝔬𝔡𝔢 and 🤖 in a comment\n" + PAPER12, encoding="utf-8")
    assert not any(d.is_error for d in lint_file(f))


def test_a_crlf_file_gives_the_same_bottom_pomdp(tmp_path):
    lf, crlf = tmp_path / "lf.kh", tmp_path / "crlf.kh"
    lf.write_bytes(PAPER12.encode())
    crlf.write_bytes(PAPER12.replace("\n", "\r\n").encode())
    a, b = bottom_pomdp(lf), bottom_pomdp(crlf)
    assert a.bottom is not None and b.bottom is not None
    assert codes(a.diagnostics) == codes(b.diagnostics)
    assert a.bottom.model.states == b.bottom.model.states
    for x, y in zip(a.bottom.model.T, b.bottom.model.T):
        assert abs(x - y).max() == 0


def test_a_crlf_file_locates_its_errors_as_lf_does(tmp_path):
    text = PAPER12.replace("(C1, C3)", "(C1, C99)")
    lf, crlf = tmp_path / "lf.kh", tmp_path / "crlf.kh"
    lf.write_bytes(text.encode())
    crlf.write_bytes(text.replace("\n", "\r\n").encode())
    where = [sorted((d.code, d.span.line, d.span.column) for d in lint_file(p))
             for p in (lf, crlf)]
    assert where[0] == where[1] and where[0]


# ------------------------------------------------------------------------------ huge numbers
@pytest.mark.parametrize("arg", ["1e400", "exp(100000)", "10 ^ 400", "1 / 0"])
def test_a_number_that_is_not_finite_is_kh123(tmp_path, arg):
    f = tmp_path / "w.kh"
    f.write_text(world("C1..C2", "(C2, C1)", "(C1, S1), (C2, S1)", head=f"(sigma = {arg})"))
    assert D.BAD_EXPRESSION in codes(lint_file(f))


@pytest.mark.parametrize("arg", ["99999999999999999999999999999999999999999999", "1e-300",
                                 "0.000000000000000000000000000001"])
def test_a_huge_or_tiny_finite_number_is_handled(tmp_path, arg):
    """A huge or tiny sigma is a valid (if odd) kernel: it lints to its end (diagnostics
    about the kernel at most, never an exception)."""
    f = tmp_path / "w.kh"
    text = world("C1..C2", "(C2, C1)", "(C1, S1), (C2, S1)", head=f"(sigma = {arg})")
    f.write_text(text)
    diags = lint_file(f)
    assert not any(d.is_error for d in diags) or D.BAD_EXPRESSION in codes(diags)


def test_a_huge_integer_value(tmp_path):
    f = tmp_path / "w.kh"
    big = "9" * 40
    f.write_text(f"world w;\nsort level = {{0, {big}}};\nvar l : level;\nobs l : level;\n"
                 "action a modifies l;\nrelation same(level, level);\nsame(X, X) :- level(X).\n"
                 "a may cause l = X if l = X.\ntransition a: same = 1;\n"
                 "observation a: same = 1;\n")
    diags = lint_file(f)
    assert codes(diags) == sorted([D.DISCONNECTED_STATES, D.NO_HIERARCHY])  # warnings only
    [cut] = [d for d in diags if d.code == D.DISCONNECTED_STATES]
    assert f"n{big}" in cut.message  # the value kept whole, not wrapped or rounded


# ----------------------------------------------------------------- a state space too large
def test_a_state_space_too_large_is_refused_before_grounding(tmp_path, monkeypatch):
    """Two variables of 8,000 values: 64,000,000 states, refused with KH909 and the computed
    size before anything is lowered or grounded."""
    import khc.ground
    import khc.lower

    def no(*a, **k):
        raise AssertionError("grounding reached")

    monkeypatch.setattr(khc.lower, "lower", no)
    monkeypatch.setattr(khc.ground, "ground", no)
    f = ROOT / "tests/kb/bad_ground/state_space_too_large.kh"
    diags = lint_file(f)
    [d] = [d for d in diags if d.is_error]
    assert d.code == D.STATE_SPACE_TOO_LARGE
    assert "64,000,000 states" in d.message and f"({MAX_PRODUCT:,})" in d.message


def test_a_state_space_just_under_the_limit_is_not_refused_by_size():
    from khc.pipeline import state_space_refusal

    class V:
        def __init__(self, sort):
            self.sort, self.span = sort, None

    class S:
        def __init__(self, n):
            self.values = range(n)

    class KB:
        variables = {"a": V("x"), "b": V("y")}
        sorts = {"x": S(5000), "y": S(MAX_PRODUCT // 5000)}

    assert state_space_refusal(KB) is None
    KB.sorts = {"x": S(5000), "y": S(MAX_PRODUCT // 5000 + 1)}
    assert state_space_refusal(KB).code == D.STATE_SPACE_TOO_LARGE
