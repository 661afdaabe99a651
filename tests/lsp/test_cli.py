"""``khc lsp`` without pygls, and pygls kept inside khc/lsp/."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_missing_pygls_is_one_line_and_exit_2():
    code = ("import sys; sys.modules['pygls'] = None\n"
            "from khc.cli.main import main; raise SystemExit(main(['lsp']))")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       timeout=600)
    assert r.returncode == 2
    assert r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1 and "pygls" in r.stderr


def test_only_khc_lsp_imports_pygls():
    pattern = re.compile(r"^\s*(from|import)\s+(pygls|lsprotocol)\b", re.M)
    offenders = [str(p.relative_to(ROOT)) for p in (ROOT / "khc").rglob("*.py")
                 if pattern.search(p.read_text(encoding="utf-8"))
                 and p.parent != ROOT / "khc" / "lsp"]
    assert offenders == []
    # and within khc/lsp only the server does: the index and positions are plain Python
    inside = [p.name for p in (ROOT / "khc" / "lsp").glob("*.py")
              if pattern.search(p.read_text(encoding="utf-8"))]
    assert inside == ["server.py"]


def test_lsp_is_a_subcommand():
    from khc.cli.main import SUBCOMMANDS

    assert ("lsp", "khc.cli.lsp") in [(n, m) for n, m, _ in SUBCOMMANDS]
