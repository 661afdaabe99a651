"""Pass 9, cascades: after a syntax error or a lost import, drop the diagnostics it may have
caused (what a dropped statement or an unread module declared is unknown).

Reads: ``diags``, the loaded texts. Writes: ``diags`` (fewer).
"""

from __future__ import annotations

import re

from khc import diagnostics as D
from khc.check.context import Context


def cascades(ctx: Context) -> None:
    """Drop the diagnostics a syntax error or a lost import may have caused.

    The parser drops a statement with a syntax error, so what it declared is unknown:
    "X is missing" diagnostics (no values, no parent, never used, ...) are dropped when any
    file has a syntax error, and "X is not declared" ones when X is written in a dropped
    statement. An import that cannot be found or read may declare anything: both kinds are
    dropped. Everything else still stands.
    """
    syntax = [d for d in ctx.diags if d.code in _SYNTAX_CODES]
    lost_import = any(d.code in (D.UNKNOWN_IMPORT, D.UNREADABLE) for d in ctx.diags)
    if not syntax and not lost_import:
        return
    maybe_declared: set[str] = set()
    for d in syntax:
        text = ctx.loaded.texts.get(d.span.path)
        if text is not None:
            maybe_declared |= _names_in_statement(text, d.span.start)
    out = []
    for d in ctx.diags:
        if d.code in _ABSENCE_CODES:
            continue
        if d.code in _UNDEFINED_CODES:
            if lost_import:  # the module that was not found may declare it
                continue
            m = re.search(r"'([^']+)'", d.message)
            if m and m.group(1) in maybe_declared:
                continue
        out.append(d)
    ctx.diags[:] = out


_SYNTAX_CODES = frozenset({D.SYNTAX, D.BAD_CHARACTER, D.MISSING_TERMINATOR})
#: Diagnostics that say something is absent: after a syntax error it may be in the lost text.
_ABSENCE_CODES = frozenset({
    D.EMPTY_FILE, D.SORT_WITHOUT_VALUES, D.VARIABLE_UNMODIFIED, D.ACTION_WITHOUT_TRANSITIONS,
    D.VARIABLE_WITHOUT_OBSERVATIONS, D.ACTION_WITHOUT_OBSERVATIONS, D.NO_ACTIONS,
    D.UNDEFINED_DEFINED_FLUENT, D.HIERARCHY_ORPHAN, D.HIERARCHY_UNUSED_ABSTRACT,
    D.HIERARCHY_UNBALANCED, D.NO_HIERARCHY, D.UNUSED_RELATION, D.UNUSED_PARAMETER,
    D.UNUSED_SORT, D.UNUSED_DEFINED_FLUENT,
})
_UNDEFINED_CODES = frozenset({
    D.UNDEFINED_RELATION, D.UNDEFINED_SORT, D.UNDEFINED_VARIABLE, D.UNDEFINED_ACTION,
    D.UNDEFINED_VALUE, D.UNDEFINED_PARAMETER, D.HIERARCHY_UNKNOWN_VARIABLE,
    D.HIERARCHY_UNKNOWN_VALUE,
})
_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_']*")
_NAME_RANGE = re.compile(r"([A-Za-z_][A-Za-z0-9_']*?)(\d+)\s*\.\.\s*\1(\d+)")


def _names_in_statement(text: str, pos: int) -> set[str]:
    """The names written in the statement around offset ``pos`` (from the terminator before it
    to the one after it, as the parser drops it), with ``C1..C3`` expanded."""
    from khc.syntax.parser import statement_bounds

    start, end = statement_bounds(text, pos)
    stmt = "\n".join(line.split("%")[0] for line in text[start:end].split("\n"))
    names = set(_WORD.findall(stmt))
    for prefix, lo, hi in _NAME_RANGE.findall(stmt):
        if int(hi) - int(lo) < 100_000:
            names.update(f"{prefix}{k}" for k in range(int(lo), int(hi) + 1))
    return names
