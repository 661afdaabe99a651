"""docs/language.md must not drift from the language: every example in it is checked.

Fenced blocks are marked by their info string:

* ```` ```kh file=NAME.kh ```` -- a complete file. All of them are written to one temporary
  folder (so they can import each other) and each must lint with no diagnostic at all.
* ```` ```kh file=NAME.kh expect=KH501 ```` -- a complete file showing a mistake: lint must
  report every code listed (comma-separated) and no other error.
* ```` ```kh from=PATH ```` -- an excerpt: its lines must appear, in order, in PATH (a file of the
  doc, or a path in the repository such as ``examples/paper12.kh``).
* ```` ```text run="khc ARGS" ```` -- tool output: its lines must appear, in order, in what the
  command prints (stdout, then stderr), run in the temporary folder, where ``examples/`` is the
  repository's.

Any other ```` ```kh ```` block is an error here: every ``.kh`` text in the doc is checked.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "language.md"
_FENCE = re.compile(r"^```(\w*)([^\n]*)\n(.*?)^```[ \t]*$", re.M | re.S)


def _blocks() -> list[tuple[int, str, dict[str, str], str]]:
    text = DOC.read_text(encoding="utf-8")
    out = []
    for m in _FENCE.finditer(text):
        line = text.count("\n", 0, m.start()) + 1
        info = dict(part.split("=", 1) for part in shlex.split(m.group(2)) if "=" in part)
        out.append((line, m.group(1), info, m.group(3)))
    return out


BLOCKS = _blocks()
FILES = [b for b in BLOCKS if b[1] == "kh" and "file" in b[2]]
EXCERPTS = [b for b in BLOCKS if b[1] == "kh" and "from" in b[2]]
RUNS = [b for b in BLOCKS if "run" in b[2]]


def _id(block) -> str:
    line, _, info, _ = block
    return f"line{line}-" + (info.get("file") or info.get("from") or info.get("run", ""))


@pytest.fixture(scope="module")
def doc_dir(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("language_doc")
    for _, _, info, body in FILES:
        path = folder / info["file"]
        assert not path.exists(), f"two blocks are file={info['file']}"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(body, encoding="utf-8")
    (folder / "examples").symlink_to(ROOT / "examples")
    return folder


def test_every_kh_block_is_checked() -> None:
    unmarked = [line for line, lang, info, _ in BLOCKS
                if lang == "kh" and "file" not in info and "from" not in info]
    assert not unmarked, f"```kh blocks at lines {unmarked} have no file= or from="
    assert len(FILES) >= 5 and EXCERPTS and RUNS


@pytest.mark.parametrize("block", FILES, ids=_id)
def test_file_block_lints_as_stated(block, doc_dir: Path) -> None:
    from khc.pipeline import lint_file

    _, _, info, _ = block
    diags = lint_file(doc_dir / info["file"])
    found = {d.code for d in diags}
    if "expect" not in info:
        assert not diags, "\n".join(f"{d.code} {d.span.line}: {d.message}" for d in diags)
        return
    expected = set(info["expect"].split(","))
    assert expected <= found, f"expected {sorted(expected)}, got {sorted(found)}"
    errors = {d.code for d in diags if d.is_error}
    assert errors <= expected, f"unexpected errors {sorted(errors - expected)}"


def _in_order(needles: list[str], haystack: list[str]) -> str | None:
    """The first needle line that does not appear (after the previous one), or None."""
    i = 0
    for n in needles:
        while i < len(haystack) and haystack[i] != n:
            i += 1
        if i == len(haystack):
            return n
        i += 1
    return None


def _lines(text: str) -> list[str]:
    return [ln.rstrip() for ln in text.splitlines()]


@pytest.mark.parametrize("block", EXCERPTS, ids=_id)
def test_excerpt_is_in_its_file(block, doc_dir: Path) -> None:
    _, _, info, body = block
    source = doc_dir / info["from"]
    if not source.is_file() or source.is_symlink():
        source = ROOT / info["from"]
    assert source.is_file(), f"no file {info['from']}"
    missing = _in_order([ln for ln in _lines(body) if ln.strip()],
                        _lines(source.read_text(encoding="utf-8")))
    assert missing is None, f"not in {info['from']} (in this order): {missing!r}"


@pytest.mark.parametrize("block", RUNS, ids=_id)
def test_shown_output_is_what_the_tool_prints(block, doc_dir: Path) -> None:
    _, _, info, body = block
    args = shlex.split(info["run"])
    assert args[0] == "khc"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, "-m", "khc", *args[1:]], cwd=doc_dir, env=env,
                          capture_output=True, text=True, timeout=600)
    assert "Traceback" not in proc.stderr, proc.stderr
    missing = _in_order([ln for ln in _lines(body) if ln.strip()],
                        _lines(proc.stdout + proc.stderr))
    assert missing is None, f"{info['run']} does not print (in this order): {missing!r}"
