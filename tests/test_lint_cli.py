"""``khc lint``: exit codes, text and JSON output, --list-codes, several files."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from khc.diagnostics import CODES
from tests.kbcorpus import all_corpus_files, corpus_files, expectations

ROOT = Path(__file__).resolve().parent.parent
BAD = ROOT / "tests" / "kb" / "bad"
FILES = corpus_files(ROOT)
CASES = all_corpus_files(ROOT)

#: The JSON shape: a list of these objects (key → allowed types).
DIAGNOSTIC_SCHEMA = {
    "path": (str,), "line": (int,), "column": (int,), "end_line": (int,),
    "end_column": (int,), "severity": (str,), "code": (str,), "name": (str,),
    "message": (str,), "hint": (str, type(None)), "notes": (list,),
}
NOTE_SCHEMA = {"message": (str,), "path": (str, type(None)), "line": (int, type(None)),
               "column": (int, type(None))}
TEXT_HEAD = re.compile(r"^(?P<path>[^:\n]+):(?P<line>\d+):(?P<col>\d+): "
                       r"(?P<sev>error|warning)\[(?P<code>KH\d{3})\]: (?P<msg>.+)$")


def assert_schema(doc) -> None:
    assert isinstance(doc, list)
    for d in doc:
        assert isinstance(d, dict) and set(d) == set(DIAGNOSTIC_SCHEMA), d
        for key, types in DIAGNOSTIC_SCHEMA.items():
            assert isinstance(d[key], types) and not isinstance(d[key], bool), (key, d)
        assert d["severity"] in ("error", "warning", "info")
        assert d["code"] in CODES and d["name"] == CODES[d["code"]].name
        assert d["severity"] == CODES[d["code"]].severity.value
        assert d["line"] >= 1 and d["column"] >= 1
        assert (d["end_line"], d["end_column"]) >= (d["line"], d["column"])
        for n in d["notes"]:
            assert isinstance(n, dict) and set(n) == set(NOTE_SCHEMA), n
            for key, types in NOTE_SCHEMA.items():
                assert isinstance(n[key], types), (key, n)


WORLD = """world w;
import navigation;
values cell = C1..C2;
abstract S1;
pairs is_at_right = {(C2, C1)};
pairs is_in = {(C1, S1), (C2, S1)};
"""


@pytest.fixture
def kb_dir(tmp_path: Path) -> Path:
    (tmp_path / "clean.kh").write_text(WORLD, encoding="utf-8")
    (tmp_path / "warn.kh").write_text(WORLD + "let unused = 0.5;\n", encoding="utf-8")
    (tmp_path / "bad.kh").write_text(WORLD + "foo(X) :- bar(X).\n", encoding="utf-8")
    (tmp_path / "latin1.kh").write_bytes(b"% caf\xe9\nworld w;\n")
    return tmp_path


# ---- exit codes ---------------------------------------------------------------------------
def test_clean_file_exits_0_silently(run_khc, kb_dir) -> None:
    assert run_khc("lint", "clean.kh", cwd=kb_dir) == (0, "", "")


def test_warnings_only_exit_0(run_khc, kb_dir) -> None:
    code, out, err = run_khc("lint", "warn.kh", cwd=kb_dir)
    assert code == 0
    assert "warning[KH702]" in out and "1 warning" in err


def test_errors_exit_1(run_khc, kb_dir) -> None:
    code, out, err = run_khc("lint", "bad.kh", cwd=kb_dir)
    assert code == 1
    assert out.count("error[KH101]") == 2 and "2 errors" in err


def test_missing_file_exits_2(run_khc, kb_dir) -> None:
    code, out, err = run_khc("lint", "nope.kh", cwd=kb_dir)
    assert code == 2 and out == "" and "nope.kh" in err


def test_undecodable_file_exits_2(run_khc, kb_dir) -> None:
    code, _, err = run_khc("lint", "latin1.kh", cwd=kb_dir)
    assert code == 2 and "UTF-8" in err


def test_no_file_exits_2(run_khc) -> None:
    code, out, err = run_khc("lint")
    assert code == 2 and out == "" and "no FILE" in err


@pytest.mark.parametrize("argv", [("lint", "--bogus", "x.kh"), ("lint", "--format", "xml", "x.kh")])
def test_bad_option_exits_2(run_khc, argv) -> None:
    with pytest.raises(SystemExit) as exc:
        run_khc(*argv)
    assert exc.value.code == 2


def test_unreadable_and_bad_files_together_exit_2(run_khc, kb_dir) -> None:
    code, out, _ = run_khc("lint", "bad.kh", "nope.kh", cwd=kb_dir)
    assert code == 2 and "error[KH101]" in out  # the readable file is still reported


# ---- output formats ---------------------------------------------------------------------
def test_text_format_shape(run_khc, kb_dir) -> None:
    code, out, _ = run_khc("lint", "bad.kh", cwd=kb_dir)
    lines = out.splitlines()
    head = TEXT_HEAD.match(lines[0])
    assert head, lines[0]
    assert (head["path"], head["line"], head["col"], head["sev"], head["code"]) == \
        ("bad.kh", "7", "1", "error", "KH101")
    assert lines[1] == "  |"
    assert lines[2] == "7 | foo(X) :- bar(X)."
    assert lines[3] == "  | ^^^"
    assert TEXT_HEAD.match(lines[4])
    assert lines[7] == "  | " + " " * 10 + "^^^"
    heads = [ln for ln in lines if TEXT_HEAD.match(ln)]
    assert len(heads) == 2
    for ln in lines:
        assert TEXT_HEAD.match(ln) or re.match(r"^\d* +\| ?|^ *= (help|note): ", ln), ln


def test_text_format_has_hint(run_khc, kb_dir) -> None:
    (kb_dir / "typo.kh").write_text(WORLD + "impossible up if robot_loc = X, has_upp(X).\n",
                                    encoding="utf-8")
    _, out, _ = run_khc("lint", "typo.kh", cwd=kb_dir)
    assert "  = help: did you mean 'has_up'?" in out


def test_json_format(run_khc, kb_dir) -> None:
    code, out, err = run_khc("lint", "--format", "json", "bad.kh", cwd=kb_dir)
    assert code == 1 and err == ""
    doc = json.loads(out)
    assert_schema(doc)
    assert [(d["path"], d["line"], d["column"], d["code"]) for d in doc] == \
        [("bad.kh", 7, 1, "KH101"), ("bad.kh", 7, 11, "KH101")]
    assert doc[0]["end_column"] == 4 and doc[0]["severity"] == "error"
    assert doc[0]["name"] == "undefined-relation"


def test_json_clean_is_empty_list(run_khc, kb_dir) -> None:
    assert run_khc("lint", "--format", "json", "clean.kh", cwd=kb_dir) == (0, "[]\n", "")


def test_json_notes(run_khc) -> None:
    code, out, _ = run_khc("lint", "--format", "json", "duplicate_import.kh", cwd=BAD)
    doc = json.loads(out)
    assert_schema(doc)
    assert code == 0 and doc[0]["notes"][0]["message"] == "first imported here"
    assert doc[0]["notes"][0]["line"] == 3


def test_errors_only_drops_warnings(run_khc, kb_dir) -> None:
    assert run_khc("lint", "--errors-only", "warn.kh", cwd=kb_dir) == (0, "", "")


def test_several_files(run_khc, kb_dir) -> None:
    code, out, _ = run_khc("lint", "--format", "json", "clean.kh", "warn.kh", "bad.kh",
                           cwd=kb_dir)
    doc = json.loads(out)
    assert_schema(doc)
    assert code == 1
    assert {d["path"] for d in doc} == {"warn.kh", "bad.kh"}
    assert [d["code"] for d in doc] == ["KH702", "KH101", "KH101"]


# ---- --list-codes --------------------------------------------------------------------------
def test_list_codes_text(run_khc) -> None:
    code, out, err = run_khc("lint", "--list-codes")
    assert code == 0 and err == ""
    lines = out.splitlines()
    assert len(lines) == len(CODES)
    for line, c in zip(lines, CODES.values()):
        assert line.split()[:3] == [c.code, c.severity.value, c.name]
        assert line.endswith(c.summary)


def test_list_codes_json(run_khc) -> None:
    code, out, _ = run_khc("lint", "--list-codes", "--format", "json")
    doc = json.loads(out)
    assert code == 0
    assert [d["code"] for d in doc] == list(CODES)
    assert all(set(d) == {"code", "name", "severity", "summary"} for d in doc)


# ---- the real KBs are clean ------------------------------------------------------------------
@pytest.mark.parametrize("rel", ["examples/paper12.kh", "examples/carry.kh",
                                 "stdlib/navigation.kh"])
def test_real_kbs_lint_silently(run_khc, rel) -> None:
    assert run_khc("lint", rel, cwd=ROOT) == (0, "", "")


# ---- no corpus file makes the CLI crash --------------------------------------------------------
@pytest.mark.parametrize("path,ground", CASES,
                         ids=[f"{p.parent.name}/{p.stem}" for p, _ in CASES])
def test_corpus_file_through_cli(run_khc, path: Path, ground: bool) -> None:
    stage = [] if ground else ["--check-only"]
    code, out, err = run_khc("lint", *stage, "--format", "json", path.name, cwd=path.parent)
    assert "Traceback" not in err and "internal error" not in err
    doc = json.loads(out)
    assert_schema(doc)
    has_error = any(d["severity"] == "error" for d in doc)
    assert code == (1 if has_error else 0)
    expects_error = any(CODES[c].severity.value == "error" for *_, c in expectations(path))
    assert has_error == expects_error or not expectations(path)
    # and the text renderer copes with every diagnostic too
    tcode, _, terr = run_khc("lint", *stage, path.name, cwd=path.parent)
    assert tcode == code and "Traceback" not in terr
