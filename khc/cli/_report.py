"""Printing diagnostics from any subcommand (the renderers live in :mod:`khc.render`)."""

from __future__ import annotations

import sys
from pathlib import Path

from khc import render
from khc.diagnostics import Diagnostic


def print_diagnostics(diags: list[Diagnostic], fmt: str = "text", *, stream=None) -> None:
    """Text goes to stderr for commands whose stdout is data, stdout for ``lint``."""
    stream = stream or sys.stderr
    if fmt == "json":
        stream.write(render.format_json(diags))
        return
    if not diags:
        return
    sources: dict[str, str | None] = {}

    def source_of(p: str) -> str | None:
        if p not in sources:
            try:
                sources[p] = Path(p).read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError):
                sources[p] = None
        return sources[p]

    stream.write(render.format_text(diags, source_of))
    print(render.summary(diags), file=sys.stderr)


def print_timings(stages: dict[str, float]) -> None:
    total = sum(stages.values())
    for name, t in stages.items():
        print(f"  {name:<8} {t:8.3f} s", file=sys.stderr)
    print(f"  {'total':<8} {total:8.3f} s", file=sys.stderr)
