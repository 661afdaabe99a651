"""The only code that formats diagnostics: text (rustc/ruff shape) and JSON.

Text::

    path:line:col: error[KH101]: relation 'fo' is not declared
      |
    3 | fo(X) :- cell(X).
      | ^^
      = help: did you mean 'foo'?
      = note: first declared here (path:1:10)

Editors' problem matchers read the first line; the snippet is for people.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable

from khc.diagnostics import CODES, Diagnostic, Severity


def _snippet(d: Diagnostic, source: str | None) -> list[str]:
    if source is None:
        return []
    lines = source.splitlines()
    if not 1 <= d.span.line <= len(lines):
        return []
    text = lines[d.span.line - 1].expandtabs(1)
    start = max(d.span.column, 1)
    end = d.span.end_column if d.span.end_line == d.span.line else len(text) + 1
    end = max(min(end, len(text) + 1), start + 1)
    gutter = str(d.span.line)
    pad = " " * len(gutter)
    return [f"{pad} |", f"{gutter} | {text}", f"{pad} | " + " " * (start - 1) + "^" * (end - start)]


def format_text(diags: Iterable[Diagnostic], source_of: Callable[[str], str | None]) -> str:
    out: list[str] = []
    for d in diags:
        out.append(f"{d.span.path}:{d.span.line}:{d.span.column}: {d.severity}[{d.code}]: "
                   f"{d.message}")
        snippet = _snippet(d, source_of(d.span.path))
        out.extend(snippet)
        pad = " " * (len(str(d.span.line)) if snippet else 0)
        if d.hint:
            out.append(f"{pad} = help: {d.hint}")
        for n in d.notes:
            where = f" ({n.span.path}:{n.span.line}:{n.span.column})" if n.span else ""
            out.append(f"{pad} = note: {n.message}{where}")
    return "\n".join(out) + ("\n" if out else "")


def to_json_obj(d: Diagnostic) -> dict:
    return {
        "path": d.span.path,
        "line": d.span.line,
        "column": d.span.column,
        "end_line": d.span.end_line,
        "end_column": d.span.end_column,
        "severity": d.severity.value,
        "code": d.code,
        "name": CODES[d.code].name,
        "message": d.message,
        "hint": d.hint,
        "notes": [{"message": n.message,
                   "path": n.span.path if n.span else None,
                   "line": n.span.line if n.span else None,
                   "column": n.span.column if n.span else None} for n in d.notes],
    }


def format_json(diags: Iterable[Diagnostic]) -> str:
    return json.dumps([to_json_obj(d) for d in diags], indent=2) + "\n"


def summary(diags: list[Diagnostic]) -> str:
    errors = sum(d.severity is Severity.ERROR for d in diags)
    warnings = sum(d.severity is Severity.WARNING for d in diags)
    parts = []
    if errors:
        parts.append(f"{errors} error{'s' if errors != 1 else ''}")
    if warnings:
        parts.append(f"{warnings} warning{'s' if warnings != 1 else ''}")
    return ", ".join(parts)


def codes_table(fmt: str = "text") -> str:
    if fmt == "json":
        return json.dumps([{"code": c.code, "name": c.name, "severity": c.severity.value,
                            "summary": c.summary} for c in CODES.values()], indent=2) + "\n"
    width = max(len(c.name) for c in CODES.values())
    return "".join(f"{c.code}  {c.severity.value:<7}  {c.name:<{width}}  {c.summary}\n"
                   for c in CODES.values())
