"""docs/diagnostics.md is generated (tools/gen_diagnostics_doc.py) and must not drift."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _generator():
    spec = importlib.util.spec_from_file_location("gen_diagnostics_doc",
                                                  ROOT / "tools" / "gen_diagnostics_doc.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_committed_doc_is_the_generated_one() -> None:
    gen = _generator()
    committed = (ROOT / "docs" / "diagnostics.md").read_text(encoding="utf-8")
    assert committed == gen.generate(), "run: python tools/gen_diagnostics_doc.py"


def test_doc_has_every_code_with_an_example() -> None:
    from khc.diagnostics import CODES

    text = _generator().generate()
    for code in CODES:
        assert f"## {code}" in text
    assert "No example in the corpus yet." not in text
