"""The TextMate grammar (editors/vscode/syntaxes/kh.tmLanguage.json), checked with ``re``.

Its patterns are simple enough for Python's ``re`` to read them as Oniguruma does. A line is
tokenised the way TextMate does for single-line ``match`` rules: at each position the first
pattern (in include order) that matches there wins; whitespace is skipped. Every line of the
examples and the stdlib must be covered with no character left unmatched, and every keyword and
every punctuation string of grammar/kh.lark must be matched by a pattern of the right scope.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXT = ROOT / "editors" / "vscode"
GRAMMAR = EXT / "syntaxes" / "kh.tmLanguage.json"


def _flatten(grammar: dict) -> list[tuple[str, re.Pattern]]:
    repo = grammar.get("repository", {})
    out: list[tuple[str, re.Pattern]] = []

    def walk(patterns):
        for p in patterns:
            if "include" in p:
                walk(repo[p["include"].lstrip("#")]["patterns"])
            elif "match" in p:
                assert "begin" not in p
                scope = p.get("name") or p["captures"]["1"]["name"]
                out.append((scope, re.compile(p["match"])))
            else:
                walk(p.get("patterns", []))

    walk(grammar["patterns"])
    return out


PATTERNS = _flatten(json.loads(GRAMMAR.read_text(encoding="utf-8")))


def tokenise(line: str) -> list[tuple[str, str]]:
    tokens, i = [], 0
    while i < len(line):
        if line[i].isspace():
            i += 1
            continue
        for scope, rx in PATTERNS:
            m = rx.match(line, i)
            if m and m.end() > i:
                tokens.append((scope, m.group(0)))
                i = m.end()
                break
        else:
            raise AssertionError(f"no pattern matches at column {i + 1}: {line!r}")
    return tokens


def lark_literals() -> set[str]:
    text = (ROOT / "grammar" / "kh.lark").read_text(encoding="utf-8")
    regex_lines = re.compile(r"^(NAME|INT|NUMBER|STRING|COMMENT):|^%ignore")
    code = "\n".join("" if regex_lines.match(line) else re.sub(r"^\s*//.*", "", line)
                     for line in text.splitlines())
    return set(re.findall(r'"((?:[^"\\]|\\.)+)"', code))


SOURCES = sorted([*(ROOT / "examples").glob("*.kh"), *(ROOT / "stdlib").glob("*.kh")])


@pytest.mark.parametrize("path", SOURCES, ids=[p.name for p in SOURCES])
def test_every_line_is_covered(path: Path):
    for line in path.read_text(encoding="utf-8").splitlines():
        tokenise(line)


def test_every_keyword_is_a_keyword():
    words = {w for w in lark_literals() if w.isidentifier()}
    assert {"import", "modifies", "transition", "renormalize", "impossible", "by"} <= words
    for w in sorted(words):
        (scope, text), = tokenise(w)
        assert scope.startswith("keyword.") and text == w, (w, scope)
        # and not inside a longer name
        assert tokenise(w + "x")[0][0].startswith("variable."), w


def test_every_punctuation_and_operator_is_matched():
    for lit in sorted(w for w in lark_literals() if not w.isidentifier()):
        toks = tokenise(lit)
        assert "".join(t for _, t in toks) == lit and len(toks) == 1, (lit, toks)
        assert toks[0][0].startswith(("keyword.operator", "punctuation.")), (lit, toks)


def test_scopes_of_a_sample():
    toks = tokenise("transition up: go_up = p_move, C1 -> C2 = 1 - exp(-0.5e1); % note")
    assert toks[0] == ("keyword.other.table.kh", "transition")
    assert ("support.function.kh", "exp") in toks
    assert ("constant.numeric.float.kh", "0.5e1") in toks
    assert ("keyword.operator.arrow.kh", "->") in toks
    assert toks[-1] == ("comment.line.percentage.kh", "% note")
    sort = tokenise("sort cell = C1..C12; // x")
    assert sort[0] == ("keyword.other.declaration.kh", "sort cell")
    assert sort[-1] == ("comment.line.double-slash.kh", "// x")
    assert ("keyword.operator.range.kh", "..") in tokenise("values cell = C1..C12;")
    assert tokenise('import "lib/x.kh";')[1] == ("string.quoted.double.kh", '"lib/x.kh"')
    assert ("keyword.operator.rule.kh", ":-") in tokenise("p(X) :- q(X).")
    assert tokenise("p(X) :- q(X).")[-1] == ("punctuation.terminator.rule.kh", ".")


def test_extension_manifest():
    pkg = json.loads((EXT / "package.json").read_text(encoding="utf-8"))
    (lang,) = pkg["contributes"]["languages"]
    assert lang["id"] == "kh" and ".kh" in lang["extensions"]
    (gram,) = pkg["contributes"]["grammars"]
    assert (EXT / gram["path"]).resolve() == GRAMMAR.resolve() and gram["scopeName"] == "source.kh"
    assert (EXT / lang["configuration"]).is_file() and (EXT / pkg["main"]).is_file()
    assert "khc" in (EXT / pkg["main"]).read_text() and "lsp" in json.dumps(pkg)
    conf = json.loads((EXT / "language-configuration.json").read_text(encoding="utf-8"))
    assert conf["comments"]["lineComment"] == "%"
    assert ["(", ")"] in conf["brackets"] and ["{", "}"] in conf["brackets"]
    # '//' comments are highlighted by the grammar (VS Code allows one toggle string)
    assert tokenise("// c") == [("comment.line.double-slash.kh", "// c")]
