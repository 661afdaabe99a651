"""A fast path for ``pairs NAME = {(a, b), ...};`` statements, the bulk of generated worlds.

A 10,000-cell world holds ~30,000 tuples; lark's LALR parser spends ~2 s on them and its tree
another second. Here one regular-expression scan recognises each ``pairs`` statement that is
well formed, builds the AST lark would (equal to it, spans included; a block's tuple nodes are
built when first used) and blanks it out of the text (newlines kept, so every other position
is unchanged) before lark parses the rest. Anything unusual (a syntax error, a keyword as a
value, a sign apart from its number) is left to lark, which then reports it as usual.
"""

from __future__ import annotations

import bisect
import re
from functools import partial
from itertools import repeat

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
#: one token of a validated block, with the whitespace and commas before it
_PIECE = re.compile(rf"([\s,]*)([()]|{_ITEM_RE})")
_INT_START = re.compile(r"-?[0-9]")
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

    def span(self, path: str, start: int, end: int) -> Span:
        (l1, c1), (l2, c2) = self.at(start), self.at(end - 1)
        return Span(path, l1, c1, l2, c2 + 1, start, end)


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
    """The common case, a block without comments: one regex validates it, one split reads its
    tokens, numpy places all of them at once. When every tuple has the same length (as in
    generated worlds), the statement holds its values and tuple spans, read column by column
    (one column per position in the tuples), and builds the tuples' nodes on first use
    (:class:`~khc.syntax.ast.PairTuples`). ``None`` sends the block to the token scanner."""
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
    # [before, separator, token, '', separator, token, ..., after]: the tokens are '(', ')'
    # and the items, each separator the whitespace and commas before its token
    pieces = _PIECE.split(body)
    seps, toks = pieces[1::3], pieces[2::3]
    if not keywords.isdisjoint(toks):
        return None
    n = len(toks)
    sep_len = np.fromiter(map(len, seps), dtype=np.int64, count=n)
    tok_len = np.fromiter(map(len, toks), dtype=np.int64, count=n)
    tok_end = body_start + np.cumsum(sep_len + tok_len)  # exclusive
    tok_start = tok_end - tok_len
    line_starts = np.asarray(lines.starts)
    line_idx = np.searchsorted(line_starts, tok_start, side="right") - 1
    tok_line = line_idx + 1
    tok_col = tok_start - line_starts[line_idx] + 1  # an item, '(' or ')' never spans lines
    tokens = _Tokens(path, toks, tok_line, tok_col, tok_len, tok_start)

    rel = A.Name(rel_text, lines.span(path, head.start(2), head.end(2)))
    stmt_span = lines.span(path, head.start(), end.end())
    width = toks.index(")") + 1 if n else 1  # tokens per tuple, if all have the same length
    n_tuples = toks.count("(")
    if n == n_tuples * width and toks[::width].count("(") == n_tuples and \
            toks[width - 1::width].count(")") == n_tuples:
        opening, closing = slice(0, None, width), slice(width - 1, None, width)
        spans = _spans(path, tok_line[opening], tok_col[opening], tok_line[closing],
                       tok_col[closing] + 1, tok_start[opening], tok_start[closing] + 1)
        columns = [slice(j, None, width) for j in range(1, width - 1)]
        values = list(zip(*(_values(toks[c]) for c in columns)))

        def build() -> tuple[A.Tuple_, ...]:
            return tuple(map(A.Tuple_, zip(*(tokens.consts(c) for c in columns)), spans))

        tuples: tuple[A.Tuple_, ...] | A.PairTuples = A.PairTuples(values, spans, build)
    else:  # tuples of different lengths: token by token
        at_items = [i for i, tok in enumerate(toks) if tok != "(" and tok != ")"]
        items = iter(tokens.consts(at_items))
        built, consts, open_at = [], [], 0
        for i, tok in enumerate(toks):
            if tok == "(":
                consts, open_at = [], i
            elif tok == ")":
                built.append(A.Tuple_(tuple(consts), lines.span(
                    path, int(tok_start[open_at]), int(tok_start[i]) + 1)))
            else:
                consts.append(next(items))
        tuples = tuple(built)
    out.append(A.PairsStmt(rel, tuples, stmt_span))
    return end.end()


class _Tokens:
    """The tokens of one block and their places, to build constants from."""

    def __init__(self, path: str, toks: list[str], line, col, length, start) -> None:
        self.path, self.toks = path, toks
        self.line, self.col, self.length, self.start = line, col, length, start

    def consts(self, which) -> list[A.Const]:
        """The constants of the item tokens ``which`` (a slice or a list of indices), in
        order, each with its span."""
        toks = self.toks[which] if isinstance(which, slice) else [self.toks[i] for i in which]
        line, col, start = self.line[which], self.col[which], self.start[which]
        length = self.length[which]
        spans = _spans(self.path, line, col, line, col + length, start, start + length)
        if not any(map(_INT_START.match, toks)):
            return list(map(A.ConstName, map(A.Name, toks, spans)))
        return [A.ConstInt(int(t), s) if _INT_START.match(t) else A.ConstName(A.Name(t, s))
                for t, s in zip(toks, spans)]


def _values(toks: list[str]) -> list[str | int]:
    """Item tokens as values: a name's text, an integer."""
    if not any(map(_INT_START.match, toks)):
        return toks
    return [int(t) if _INT_START.match(t) else t for t in toks]


def _spans(path: str, line, col, end_line, end_col, start, end) -> list[Span]:
    """``Span``s from arrays of their fields, without a Python call per span (a named tuple's
    own ``__new__`` is a Python function)."""
    fields = zip(repeat(path), line.tolist(), col.tolist(), end_line.tolist(),
                 end_col.tolist(), start.tolist(), end.tolist())
    return list(map(_new_span, fields))


_new_span = partial(tuple.__new__, Span)


def _scan(text: str, head: re.Match, path: str, lines: _Lines, keywords: frozenset[str],
          out: list[A.PairsStmt]) -> int | None:
    def span(s: int, e: int) -> Span:
        return lines.span(path, s, e)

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
