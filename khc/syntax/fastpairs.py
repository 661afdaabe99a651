"""A fast path for ``pairs NAME = {(a, b), ...};`` statements, the bulk of generated worlds.

A 10,000-cell world holds ~30,000 tuples; lark's LALR parser spends ~2 s on them and its tree
another second. Here one regular-expression scan recognises each ``pairs`` statement that is
well formed, builds exactly the AST nodes (and spans) lark would, and blanks it out of the text
(newlines kept, so every other position is unchanged) before lark parses the rest. Anything
unusual (a syntax error, a keyword as a value, a sign apart from its number) is left to lark,
which then reports it as usual.
"""

from __future__ import annotations

import bisect
import re

import numpy as np

from khc.diagnostics import Span
from khc.syntax import ast as A

_HEAD = re.compile(r"\bpairs(\s+)([A-Za-z_][A-Za-z0-9_']*)(\s*)=(\s*)\{")
_TOKEN = re.compile(r"(\s+|%[^\n]*|//[^\n]*)|([(),};])|(-?[0-9]+)|([A-Za-z_][A-Za-z0-9_']*)|(.)",
                    re.S)
_LEXICAL = re.compile(r'"[^"\n]*"|%[^\n]*|//[^\n]*')
_ITEM_RE = r"(?:[A-Za-z_][A-Za-z0-9_']*|-?[0-9]+)"
_TUPLE_RE = rf"\(\s*{_ITEM_RE}(?:\s*,\s*{_ITEM_RE})*\s*\)"
#: a whole pairs block body: tuples separated by commas, no trailing comma
_BODY = re.compile(rf"\s*(?:{_TUPLE_RE}(?:\s*,\s*{_TUPLE_RE})*)?\s*")
_TOKENS = re.compile(rf"[()]|{_ITEM_RE}")
_NOT_NEWLINE = re.compile(r"[^\n]+")
_CLOSE = re.compile(r"\}\s*;")


def lexical_ranges(text: str) -> list[tuple[int, int]]:
    """(start, end) of every comment and quoted string, in order."""
    return [(m.start(), m.end()) for m in _LEXICAL.finditer(text)]


class _Lines:
    def __init__(self, text: str) -> None:
        self.starts = [0] + [m.end() for m in re.finditer("\n", text)]

    def at(self, offset: int) -> tuple[int, int]:
        i = bisect.bisect_right(self.starts, offset) - 1
        return i + 1, offset - self.starts[i] + 1


def extract_pairs(text: str, path: str, keywords: frozenset[str]
                  ) -> tuple[str, list[A.PairsStmt]]:
    """Return ``text`` with every fast-parsed ``pairs`` statement blanked, and those statements."""
    if "pairs" not in text:
        return text, []
    lexical = lexical_ranges(text)
    lexical_starts = [s for s, _ in lexical]
    lines: _Lines | None = None
    found: list[A.PairsStmt] = []
    blanks: list[tuple[int, int]] = []
    for head in _HEAD.finditer(text):
        start = head.start()
        if _inside(lexical, lexical_starts, start) or not _at_statement_start(
                text, start, lexical, lexical_starts):
            continue
        if lines is None:
            lines = _Lines(text)
        stmt_end = _scan_plain(text, head, path, lines, keywords, found)
        if stmt_end is None:
            stmt_end = _scan(text, head, path, lines, keywords, found)
        if stmt_end is not None:
            blanks.append((start, stmt_end))
    if not blanks:
        return text, []
    pieces, last = [], 0
    for s, e in blanks:
        pieces.append(text[last:s])
        pieces.append(_NOT_NEWLINE.sub(lambda m: " " * len(m.group(0)), text[s:e]))
        last = e
    pieces.append(text[last:])
    return "".join(pieces), found


def _inside(ranges, starts, pos: int) -> bool:
    i = bisect.bisect_right(starts, pos) - 1
    return i >= 0 and ranges[i][0] <= pos < ranges[i][1]


def _at_statement_start(text: str, pos: int, ranges, starts) -> bool:
    i = pos - 1
    while i >= 0:
        c = text[i]
        if c.isspace():
            i -= 1
            continue
        j = bisect.bisect_right(starts, i) - 1
        if j >= 0 and ranges[j][0] <= i < ranges[j][1]:
            i = ranges[j][0] - 1  # skip a comment
            continue
        if c == ";":
            return True
        if c == ".":
            return not (i > 0 and text[i - 1] == ".")
        return False
    return True


def _scan_plain(text: str, head: re.Match, path: str, lines: _Lines, keywords: frozenset[str],
                out: list[A.PairsStmt]) -> int | None:
    """The common case, a block without comments: one regex validates it, one pass reads its
    tokens, positions for all of them at once. ``None`` sends the block to the token
    scanner."""
    body_start = head.end()
    close = text.find("}", body_start)
    if close < 0:
        return None
    body = text[body_start:close]
    if "%" in body or "//" in body:
        return None
    end = _CLOSE.match(text, close)
    if end is None:
        return None
    if _BODY.fullmatch(body) is None:  # the whole block, validated by one regex
        return None
    rel_text = head.group(2)
    if rel_text in keywords:
        return None
    # one pass over the tokens: '(' and ')' delimit tuples, the rest are their items
    toks = [(m.start(), m.group(0)) for m in _TOKENS.finditer(body)]
    if any(tok in keywords for _, tok in toks):
        return None
    n = len(toks)
    offs = np.empty(2 * n + 4, dtype=np.int64)
    offs[:4] = (head.start(2), head.end(2) - 1, head.start(), end.end() - 1)
    tok_start = np.fromiter((body_start + o for o, _ in toks), dtype=np.int64, count=n)
    tok_len = np.fromiter((len(t) for _, t in toks), dtype=np.int64, count=n)
    offs[4::2] = tok_start
    offs[5::2] = tok_start + tok_len - 1
    starts = np.asarray(lines.starts)
    line_idx = np.searchsorted(starts, offs, side="right") - 1
    cols = (offs - starts[line_idx] + 1).tolist()
    line_no = (line_idx + 1).tolist()
    offsets = offs.tolist()

    def span(k: int, k2: int) -> Span:
        """From the start recorded at ``k`` to the end recorded at ``k2 + 1``."""
        return Span(path, line_no[k], cols[k], line_no[k2 + 1], cols[k2 + 1] + 1, offsets[k],
                    offsets[k2 + 1] + 1)

    rel = A.Name(rel_text, span(0, 0))
    stmt_span = span(2, 2)
    built = []
    consts: list = []
    open_at = 0
    for i, (_, tok) in enumerate(toks):
        k = 4 + 2 * i
        if tok == "(":
            consts, open_at = [], k
        elif tok == ")":
            built.append(A.Tuple_(tuple(consts), span(open_at, k)))
        elif tok[0].isdigit() or tok[0] == "-":
            consts.append(A.ConstInt(int(tok), span(k, k)))
        else:
            consts.append(A.ConstName(A.Name(tok, span(k, k))))
    out.append(A.PairsStmt(rel, tuple(built), stmt_span))
    return end.end()


def _scan(text: str, head: re.Match, path: str, lines: _Lines, keywords: frozenset[str],
          out: list[A.PairsStmt]) -> int | None:
    def span(s: int, e: int) -> Span:
        l1, c1 = lines.at(s)
        l2, c2 = lines.at(e - 1)
        return Span(path, l1, c1, l2, c2 + 1, s, e)

    name_start = head.start(2)
    rel = A.Name(head.group(2), span(name_start, head.end(2)))
    if rel.text in keywords:
        return None
    tuples: list[A.Tuple_] = []
    state = "open"  # expecting '(' or '}'
    items: list[A.Const] = []
    tuple_start = 0
    pos = head.end()
    while True:
        m = _TOKEN.match(text, pos)
        if m is None:
            return None
        pos = m.end()
        if m.group(1) is not None:
            continue
        tok = m.group(0)
        if m.group(5) is not None:
            return None
        if state in ("open", "next"):
            if tok == "(":
                state, items, tuple_start = "item", [], m.start()
            elif tok == "}" and state == "open" and not tuples:
                state = "end"
            else:
                return None
        elif state == "item":
            if m.group(3) is not None:
                items.append(A.ConstInt(int(tok), span(m.start(), m.end())))
            elif m.group(4) is not None and tok not in keywords:
                items.append(A.ConstName(A.Name(tok, span(m.start(), m.end()))))
            else:
                return None
            state = "sep"
        elif state == "sep":
            if tok == ",":
                state = "item"
            elif tok == ")":
                tuples.append(A.Tuple_(tuple(items), span(tuple_start, m.end())))
                state = "after"
            else:
                return None
        elif state == "after":
            if tok == ",":
                state = "next"
            elif tok == "}":
                state = "end"
            else:
                return None
        elif state == "end":
            if tok != ";":
                return None
            out.append(A.PairsStmt(rel, tuple(tuples), span(head.start(), m.end())))
            return m.end()
