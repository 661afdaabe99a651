"""``.kh`` text → :class:`khc.syntax.ast.File`, or syntax diagnostics.

The lark LALR parser builds a parse tree that one transformer turns into the AST (lark's inline
transformers cannot see positions, and every node needs its span). On a syntax error the statement that
holds it is blanked out (newlines kept, so every later position stays true) and parsing starts
again, so one run reports every broken statement, not just the first.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

from lark import Lark, Token, Transformer, v_args
from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, \
    UnexpectedToken, VisitError

from khc import diagnostics as D
from khc.diagnostics import Diagnostic, Span
from khc.resources import grammar_dir
from khc.syntax import ast as A
from khc.syntax import tables
from khc.syntax.fastpairs import extract_pairs, lexical_ranges

#: Stop after this many syntax errors in one file (the rest are usually consequences).
MAX_SYNTAX_ERRORS = 20


@dataclass(frozen=True, slots=True)
class ParseResult:
    file: A.File
    diagnostics: tuple[Diagnostic, ...]


def _span(path: str, m) -> Span:
    return Span(path, m.line, m.column, m.end_line, m.end_column, m.start_pos, m.end_pos)


class _Builder(Transformer):
    """Builds AST nodes; every callback receives lark's ``meta`` for the span."""

    def __init__(self, path: str) -> None:
        super().__init__()
        self.path = path

    # helpers
    def sp(self, m) -> Span:
        return _span(self.path, m)

    def name(self, tok: Token) -> A.Name:
        return A.Name(str(tok), _span(self.path, tok))

    def _names(self, items) -> tuple[A.Name, ...]:
        return tuple(self.name(t) for t in items if isinstance(t, Token) and t.type == "NAME")

    # -- file
    @v_args(meta=True)
    def start(self, meta, children):
        header = None
        stmts = []
        for c in children:
            if isinstance(c, A.Header):
                header = c
            else:
                stmts.append(c)
        return header, tuple(stmts)

    @v_args(meta=True)
    def module_header(self, meta, ch):
        return A.Header("module", self.name(ch[1]), self.sp(meta))

    @v_args(meta=True)
    def world_header(self, meta, ch):
        return A.Header("world", self.name(ch[1]), self.sp(meta))

    # -- imports, params
    @v_args(meta=True)
    def import_stmt(self, meta, ch):
        target, is_path, tspan = ch[0]
        args = ch[1] if len(ch) > 1 else ()
        return A.Import(target, is_path, tspan, tuple(args), self.sp(meta))

    def import_name(self, ch):
        return str(ch[0]), False, _span(self.path, ch[0])

    def import_path(self, ch):
        return str(ch[0])[1:-1], True, _span(self.path, ch[0])

    def import_args(self, ch):
        return tuple(c for c in ch if c is not None)

    @v_args(meta=True)
    def assign(self, meta, ch):
        return A.Assign(self.name(ch[0]), ch[1], self.sp(meta))

    @v_args(meta=True)
    def param_stmt(self, meta, ch):
        return A.Param(self.name(ch[0]), ch[1], self.sp(meta))

    @v_args(meta=True)
    def let_stmt(self, meta, ch):
        return A.Let(self.name(ch[0]), ch[1], self.sp(meta))

    # -- declarations
    @v_args(meta=True)
    def sort_stmt(self, meta, ch):
        return A.SortDecl(self.name(ch[0]), ch[1] if len(ch) > 1 else None, self.sp(meta))

    @v_args(meta=True)
    def value_set(self, meta, ch):
        return A.ValueSet(tuple(c for c in ch if c is not None), self.sp(meta))

    @v_args(meta=True)
    def value_list(self, meta, ch):  # without braces: A1..A6, B1..B6
        return A.ValueSet(tuple(ch), self.sp(meta))

    def value_name(self, ch):
        return A.ValueName(self.name(ch[0]))

    def value_int(self, ch):
        return A.ValueInt(int(ch[0]), _span(self.path, ch[0]))

    @v_args(meta=True)
    def name_range(self, meta, ch):
        return A.NameRange(self.name(ch[0]), self.name(ch[1]), self.sp(meta))

    @v_args(meta=True)
    def int_range(self, meta, ch):
        return A.IntRange(int(ch[0]), int(ch[1]), self.sp(meta))

    @v_args(meta=True)
    def var_stmt(self, meta, ch):
        return A.VarDecl(self.name(ch[0]), self.name(ch[1]), self.sp(meta))

    @v_args(meta=True)
    def obs_stmt(self, meta, ch):
        return A.ObsDecl(self.name(ch[0]), self.name(ch[1]), self.sp(meta))

    @v_args(meta=True)
    def action_stmt(self, meta, ch):
        names = ch[0]
        modifies = ch[2] if len(ch) > 2 else ()
        return A.ActionDecl(names, modifies, self.sp(meta))

    @v_args(meta=True)
    def relation_stmt(self, meta, ch):
        return A.RelationDecl(self.name(ch[0]), ch[1], self.sp(meta))

    @v_args(meta=True)
    def defined_stmt(self, meta, ch):
        return A.DefinedDecl(self.name(ch[0]), ch[1] if len(ch) > 1 else (), self.sp(meta))

    def name_list(self, ch):
        return self._names(ch)

    # -- specific knowledge
    @v_args(meta=True)
    def values_stmt(self, meta, ch):
        return A.ValuesStmt(self.name(ch[0]), ch[1], self.sp(meta))

    @v_args(meta=True)
    def abstract_stmt(self, meta, ch):
        return A.AbstractStmt(tuple(ch), self.sp(meta))

    @v_args(meta=True)
    def pairs_stmt(self, meta, ch):
        return A.PairsStmt(self.name(ch[0]), tuple(c for c in ch[1:] if c is not None),
                           self.sp(meta))

    @v_args(meta=True)
    def tuple(self, meta, ch):
        return A.Tuple_(tuple(ch), self.sp(meta))

    def const_name(self, ch):
        return A.ConstName(self.name(ch[0]))

    def const_int(self, ch):
        return A.ConstInt(int(ch[0]), _span(self.path, ch[0]))

    @v_args(meta=True)
    def const_neg(self, meta, ch):
        return A.ConstInt(-int(ch[0]), self.sp(meta))

    @v_args(meta=True)
    def hierarchy_stmt(self, meta, ch):
        return A.HierarchyStmt(self.name(ch[0]), self.name(ch[1]), self.sp(meta))

    # -- tables
    @v_args(meta=True)
    def table_stmt(self, meta, ch):
        return A.TableStmt(str(ch[0]), ch[1], tuple(ch[2:]), self.sp(meta))  # type: ignore[arg-type]

    @v_args(meta=True)
    def relation_entry(self, meta, ch):
        return A.RelationEntry(self.name(ch[0]), ch[1], self.sp(meta))

    @v_args(meta=True)
    def value_entry(self, meta, ch):
        return A.ValueEntry(ch[0], ch[1], ch[2], self.sp(meta))

    @v_args(meta=True)
    def renormalize_stmt(self, meta, ch):
        return A.Renormalize(str(ch[0]), self.sp(meta))  # type: ignore[arg-type]

    # -- expressions
    def number(self, ch):
        tok = ch[0]
        return A.Num(float(tok), _span(self.path, tok))

    def ref(self, ch):
        return A.Ref(self.name(ch[0]))

    @v_args(meta=True)
    def call(self, meta, ch):
        return A.Call(self.name(ch[0]), ch[1], self.sp(meta))

    def _bin(op):  # noqa: N805 - a factory used in the class body
        @v_args(meta=True)
        def build(self, meta, ch):
            return A.BinOp(op, ch[0], ch[1], self.sp(meta))
        return build

    add, sub, mul, div, pow = _bin("+"), _bin("-"), _bin("*"), _bin("/"), _bin("^")

    @v_args(meta=True)
    def neg(self, meta, ch):
        return A.Neg(ch[0], self.sp(meta))

    # -- rules
    @v_args(meta=True)
    def rule(self, meta, ch):
        return A.Rule(ch[0], ch[1], "static", self.sp(meta))

    @v_args(meta=True)
    def fact(self, meta, ch):
        return A.Rule(ch[0], (), "static", self.sp(meta))

    @v_args(meta=True)
    def definition(self, meta, ch):
        return A.Rule(ch[0], ch[2], "defined", self.sp(meta))

    @staticmethod
    def _law_parts(ch):
        toks = [c for c in ch if isinstance(c, Token) and c.type == "NAME"]
        value = next(c for c in ch if not isinstance(c, (Token, tuple)))
        body = next((c for c in ch if isinstance(c, tuple)), ())
        return toks, value, body

    @v_args(meta=True)
    def det_law(self, meta, ch):
        toks, value, body = self._law_parts(ch)
        return A.Law(self.name(toks[0]), self.name(toks[1]), value, body, True, self.sp(meta))

    @v_args(meta=True)
    def nondet_law(self, meta, ch):
        toks, value, body = self._law_parts(ch)
        return A.Law(self.name(toks[0]), self.name(toks[1]), value, body, False, self.sp(meta))

    @v_args(meta=True)
    def impossible(self, meta, ch):
        body = ch[3] if len(ch) > 3 else ()
        return A.Impossible(self.name(ch[1]), body, self.sp(meta))

    @v_args(meta=True)
    def never(self, meta, ch):
        return A.Never(ch[1], self.sp(meta))

    def body(self, ch):
        return tuple(ch)

    @v_args(meta=True)
    def neg_literal(self, meta, ch):
        return A.NegLiteral(ch[1], self.sp(meta))

    @v_args(meta=True)
    def comparison(self, meta, ch):
        return A.Comparison(str(ch[1]), ch[0], ch[2], self.sp(meta))  # type: ignore[arg-type]

    @v_args(meta=True)
    def equality(self, meta, ch):
        return A.Comparison("=", ch[0], ch[1], self.sp(meta))

    @v_args(meta=True)
    def atom(self, meta, ch):
        return A.Atom(self.name(ch[0]), tuple(ch[1:]), self.sp(meta))

    def tname(self, ch):
        return A.TName(self.name(ch[0]))

    def tint(self, ch):
        return A.TInt(int(ch[0]), _span(self.path, ch[0]))

    @v_args(meta=True)
    def tneg(self, meta, ch):
        return A.TInt(-int(ch[0]), self.sp(meta))

    def _tbin(op):  # noqa: N805
        @v_args(meta=True)
        def build(self, meta, ch):
            return A.TBin(op, ch[0], ch[1], self.sp(meta))
        return build

    tadd, tsub, tmul = _tbin("+"), _tbin("-"), _tbin("*")


@cache
def _grammar() -> str:
    return (grammar_dir() / "kh.lark").read_text(encoding="utf-8")


@cache
def _parser() -> Lark:
    return tables.parser(_grammar(), parser="lalr", propagate_positions=True,
                         maybe_placeholders=True)


@cache
def _keywords() -> frozenset[str]:
    """Every word the grammar reserves (a value may not be called 'if')."""
    return frozenset(t.pattern.value for t in _parser().terminals
                     if t.pattern.type == "str" and t.pattern.value.isidentifier())


@cache
def _keyword_terminals() -> dict[str, str]:
    """Terminal name → the reserved word it matches (``IMPORT`` → ``import``)."""
    return {t.name: t.pattern.value for t in _parser().terminals
            if t.pattern.type == "str" and t.pattern.value.isidentifier()}


@dataclass(frozen=True, slots=True)
class NextWords:
    """What the grammar accepts after a statement's beginning: its reserved words, and
    whether a name (an action, a relation, a value, ...) fits there too."""

    keywords: frozenset[str]
    name: bool


#: a header and a statement to stand for "the file so far" once a statement has come: the
#: parser is then in the same state as after any complete statement (a header is only first)
_AFTER_FIRST = "module m;\n"


def next_words(prefix: str, *, first: bool = False) -> NextWords | None:
    """The words that may come after ``prefix``, the text of the statement under the cursor up
    to it (comments blanked); ``first``: no statement comes before it in the file, so a header
    (``module m;``/``world w;``) may still come. ``None`` when ``prefix`` does not begin a
    statement the grammar accepts.

    Asks lark's LALR tables (the interactive parser), so completion offers exactly what the
    grammar allows: at a statement's start no ``modifies``, ``by``, ``if`` or ``causes``, and
    a header only first.

    >>> sorted(next_words("action up ").keywords), sorted(next_words("hierarchy x ").keywords)
    (['modifies'], ['by'])
    >>> "world" in next_words("", first=True).keywords, "world" in next_words("").keywords
    (True, False)
    """
    ip = _parser().parse_interactive(("" if first else _AFTER_FIRST) + prefix)
    try:
        ip.exhaust_lexer()
    except UnexpectedInput:
        return None
    accepted = ip.accepts()
    words = _keyword_terminals()
    return NextWords(frozenset(words[t] for t in accepted if t in words), "NAME" in accepted)


# Friendly messages for common mistakes (lark's match_examples idiom). Each label maps to a
# (code, message); the examples are short malformed snippets that fail the same way.
_EXAMPLES: dict[tuple[str, str], list[str]] = {
    (D.MISSING_TERMINATOR, "missing ';' at the end of this statement"): [
        "sort cell sort", "var x : cell var", "action up modifies x action",
        "values cell = C1..C2 values", "relation r(cell) relation", "import navigation import",
        "param p = 0.5 param", "let p = 0.5 let", "hierarchy x by r hierarchy",
        "obs x : cell obs", "sort cell", "action up modifies loc",
        "transition up: r = 0.5 transition",
    ],
    (D.MISSING_TERMINATOR, "missing '.' at the end of this rule"): [
        "p(X) :- q(X) p(X)", "p(a) p(b).", "up causes x = Y if x = Y up",
        "impossible up if x = Y impossible", "never x = Y never",
    ],
    (D.SYNTAX, "a probability must be a number or an expression, e.g. 0.9 or 1 - p"): [
        "transition up: r = ;", "transition up: r = , s = 0.1;",
        "observation up: r = ;",
    ],
    (D.SYNTAX, "a table entry is 'relation = p' or 'value -> value = p'"): [
        "transition up: r 0.5;", "transition up: C1 C2 = 0.5;",
        "transition up: C1 -> C2 0.5;",
    ],
    (D.SYNTAX, "a value range is written 'C1..C12' or '1..12'"): [
        "values cell = C1...C3;", "values cell = C1..;", "sort n = 1..;",
    ],
}


def _prev_end(text: str, pos: int, comments: list[tuple[int, int]]) -> int:
    """The offset just after the last character of a token before ``pos`` (comments and
    whitespace skipped); 0 when there is none."""
    i = min(pos, len(text)) - 1
    starts = [a for a, _ in comments]
    import bisect
    while i >= 0:
        if text[i].isspace():
            i -= 1
            continue
        j = bisect.bisect_right(starts, i) - 1
        if j >= 0 and comments[j][0] <= i < comments[j][1] and text[comments[j][0]] != '"':
            i = comments[j][0] - 1
            continue
        return i + 1
    return 0


def _missing_terminator(err: UnexpectedInput, text: str) -> tuple[str, int] | None:
    """When the statement before the error is complete but for its ';' or '.', which one is
    missing and where it belongs (the offset just after the statement's last token)."""
    if not isinstance(err, UnexpectedToken):
        return None
    expected = _pretty_expected(err.expected)
    want = "';'" if "';'" in expected else "'.'" if "'.'" in expected else None
    if want is None:
        return None
    tok = err.token
    pos = len(text) if tok.type == "$END" else (tok.start_pos or 0)
    prev = _prev_end(text, pos, lexical_ranges(text))
    if tok.type != "$END" and text.count("\n", prev, pos) == 0:
        return None  # something unexpected inside one line: not a forgotten terminator
    return want, prev


def _friendly(err: UnexpectedInput, text: str) -> tuple[str, str]:
    missing = _missing_terminator(err, text)
    if missing is not None:
        what = "statement" if missing[0] == "';'" else "rule"
        return D.MISSING_TERMINATOR, f"missing {missing[0]} at the end of this {what}"
    try:
        label = err.match_examples(_example_parser().parse, _EXAMPLES, use_accepts=True)
    except Exception:  # match_examples re-parses snippets; a failure there must not hide the error
        label = None
    if label is not None:
        return label
    if isinstance(err, UnexpectedCharacters):
        ch = text[err.pos_in_stream] if err.pos_in_stream < len(text) else "end of file"
        return D.BAD_CHARACTER, f"unexpected character {ch!r}"
    if isinstance(err, UnexpectedEOF):
        return D.SYNTAX, "the file ends in the middle of a statement"
    if isinstance(err, UnexpectedToken):
        tok = err.token
        what = "end of file" if tok.type == "$END" else repr(str(tok))
        expected = sorted(_pretty_expected(err.expected))[:8]
        if "';'" in expected and len(expected) <= 3:
            return D.MISSING_TERMINATOR, f"expected ';' before {what}"
        if "'.'" in expected and len(expected) <= 3:
            return D.MISSING_TERMINATOR, f"expected '.' before {what}"
        return D.SYNTAX, f"unexpected {what}; expected {', '.join(expected)}"
    return D.SYNTAX, str(err).splitlines()[0]


_TERMINAL_TEXT = {
    "SEMICOLON": "';'", "DOT": "'.'", "COMMA": "','", "LPAR": "'('", "RPAR": "')'",
    "LBRACE": "'{'", "RBRACE": "'}'", "COLON": "':'", "EQUAL": "'='", "NAME": "a name",
    "INT": "an integer", "NUMBER": "a number", "STRING": "a quoted path", "IF": "'if'",
    "__ANON_0": "'..'", "MINUS": "'-'", "PLUS": "'+'", "STAR": "'*'", "SLASH": "'/'",
}


def _pretty_expected(expected) -> set[str]:
    out = set()
    for e in expected:
        if e in _TERMINAL_TEXT:
            out.add(_TERMINAL_TEXT[e])
            continue
        try:
            pattern = _parser().get_terminal(e).pattern
        except KeyError:
            out.add(e.lower())
            continue
        out.add(f"'{pattern.value}'" if pattern.type == "str" else e.lower())
    return out


@cache
def _example_parser() -> Lark:
    return tables.parser(_grammar(), parser="lalr")


def statement_bounds(text: str, pos: int) -> tuple[int, int]:
    """The extent of the statement holding ``pos``: from just after the previous terminator
    (';' or a rule's '.') to just after the next one. Comments and ranges ('..') are skipped."""
    terminators = _terminator_positions(text)
    start = 0
    end = len(text)
    for t in terminators:
        if t < pos:
            start = t + 1
        else:
            end = t + 1
            break
    return start, end


def _terminator_positions(text: str) -> list[int]:
    out = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c == "%" or (c == "/" and text.startswith("//", i)):
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        if c == '"':
            j = text.find('"', i + 1)
            i = n if j < 0 else j + 1
            continue
        if c == ";":
            out.append(i)
        elif c == ".":
            if text.startswith("..", i):
                i += 2
                continue
            prev_digit = i > 0 and text[i - 1].isdigit()
            next_digit = i + 1 < n and text[i + 1].isdigit()
            if not (prev_digit and next_digit):
                out.append(i)
        i += 1
    return out


def _blank(text: str, start: int, end: int) -> str:
    middle = "".join(c if c == "\n" else " " for c in text[start:end])
    return text[:start] + middle + text[end:]


def _point_at(path: str, text: str, offset: int) -> Span:
    line = text.count("\n", 0, offset) + 1
    col = offset - (text.rfind("\n", 0, offset) + 1) + 1
    return Span.point(path, line, col, offset)


def _error_span(path: str, err: UnexpectedInput, text: str) -> Span:
    line = getattr(err, "line", None)
    col = getattr(err, "column", None)
    if isinstance(err, UnexpectedToken) and err.token.type == "$END" or line in (None, -1):
        # point just after the last token of the file (trailing comments skipped)
        return _point_at(path, text, _prev_end(text, len(text), lexical_ranges(text)))
    pos = getattr(err, "pos_in_stream", 0) or 0
    if isinstance(err, UnexpectedToken):
        tok = err.token
        return Span(path, tok.line, tok.column, tok.end_line or tok.line,
                    tok.end_column or tok.column + 1, tok.start_pos or pos,
                    tok.end_pos or pos + 1)
    return Span.point(path, line, col, pos)


def parse_text(text: str, path: str) -> ParseResult:
    """Parse one file. Never raises for anything a user can write.

    >>> r = parse_text("module m; sort cell;", "m.kh")
    >>> r.file.header.name.text, len(r.file.statements), r.diagnostics
    ('m', 1, ())
    """
    parser = _parser()
    diags: list[Diagnostic] = []
    current, fast = extract_pairs(text, path, _keywords())
    for _ in range(MAX_SYNTAX_ERRORS + 1):
        try:
            tree = parser.parse(current)
        except UnexpectedInput as err:
            span = _error_span(path, err, current)
            code, message = _friendly(err, current)
            missing = _missing_terminator(err, current)
            if missing is not None:
                span = _point_at(path, current, missing[1])
            diags.append(Diagnostic.make(code, message, span))
            pos = span.start
            start, end = statement_bounds(current, pos)
            if missing is not None:
                # blank the unterminated statement only: the next one starts at the token
                # the parser stopped at, and is checked as usual
                tok = err.token
                end = len(current) if tok.type == "$END" else tok.start_pos
                start = statement_bounds(current, max(missing[1] - 1, 0))[0]
            if start >= end or current[start:end].strip() == "":
                header, stmts = None, ()
                break
            current = _blank(current, start, end)
            continue
        try:
            header, stmts = _Builder(path).transform(tree)
        except VisitError as exc:  # the one place lark's wrapper is undone: a khc bug
            raise exc.orig_exc from exc
        break
    else:
        header, stmts = None, ()
    if fast:
        stmts = tuple(sorted((*stmts, *fast), key=lambda st: st.span.start))
    lines = text.count("\n") + 1
    file_span = Span(path, 1, 1, lines, 1, 0, len(text))
    return ParseResult(A.File(path, header, stmts, file_span), tuple(diags))
