"""What the language server answers, as plain data: hover text, completions, outlines, fixes.

Pure functions of a :class:`khc.lsp.index.Index` (and the checked KB where there is one);
offsets are character offsets into the index's texts. :mod:`khc.lsp.server` converts to LSP.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from khc import kb as K
from khc.check.exprs import FUNCTIONS
from khc.diagnostics import Span
from khc.lsp.index import Decl, Index, Occ
from khc.lsp.readonly import in_installed_stdlib
from khc.syntax import ast as A
from khc.syntax.parser import next_words

HINT = re.compile(r"did you mean '([^']+)'\?")

#: a statement prefix longer than this (a pairs block of a large world) is not re-parsed to
#: find the keywords that may follow: no keyword comes that late in a statement
_GRAMMAR_PREFIX_LIMIT = 2000
#: a header after the cursor (the cursor is above the file's first statement)
_HEADER_AHEAD = re.compile(r"[A-Za-z0-9_']*\s*(module|world)\s+[A-Za-z_][A-Za-z0-9_']*\s*;")


def suggestion(hint: str | None) -> str | None:
    """The name a did-you-mean hint proposes (``"did you mean 'foo'?"`` → ``foo``)."""
    m = HINT.search(hint or "")
    return m.group(1) if m else None


# ------------------------------------------------------------------------------------ hover
def _source(ix: Index, span: Span, max_lines: int = 4) -> str:
    text = ix.texts.get(span.path, "")[span.start:span.end]
    lines = text.splitlines()
    if len(lines) > max_lines:
        lines = lines[:max_lines] + ["..."]
    return "\n".join(lines)


def _where(span: Span) -> str:
    return f"{span.path}:{span.line}"


def _num(x: float) -> str:
    return f"{x:.6g}"


def _entries_text(ix: Index, kb: K.KB | None, action: str, kind: str) -> list[str]:
    """Lines for an action's transition or observation entries, with their sum."""
    table = None
    if kb is not None:
        table = (kb.transitions if kind == "transition" else kb.observations).get(action)
    out = []
    if table is not None:
        parts = []
        for e in table:
            if isinstance(e, K.RelationEntry):
                parts.append(f"{e.relation} = {_num(e.probability)}")
            else:
                parts.append(f"{e.source} -> {e.target} = {_num(e.probability)}")
        total = sum(e.probability for e in table)
        out.append(f"**{kind}** ({len(table)} entries, sum {_num(total)}):")
        out.extend(f"- `{p}`" for p in parts)
        return out
    written = [(e, p) for k, e, p in ix.tables.get(action, []) if k == kind]
    if not written:
        return [f"**{kind}**: no entries"]
    out.append(f"**{kind}** ({len(written)} entries; probabilities once the KB checks):")
    out.extend(f"- `{_source(ix, e.span, 1)}`" for e, _ in written)
    return out


#: at most this many items in one hover list (a building's cells, a cell's pairs)
_LIST_MAX = 12


def _listed(items: list[str]) -> str:
    shown = ", ".join(f"`{x}`" for x in items[:_LIST_MAX])
    return shown + (f" and {len(items) - _LIST_MAX} more" if len(items) > _LIST_MAX else "")


def _place(ix: Index, d: Decl, parent: dict | None) -> list[str]:
    """Where a value sits in the world: its hierarchy path up to the top (``C12`` in ``S6``
    in ``R3`` in ``B2``), what an abstract value holds, and its neighbours, the pairs of every
    relation between two values of its sort (``is_above``, ``is_at_right``: both directions).

    ``parent`` is the grounded hierarchy (child → parent) where the server has one, which
    also covers pairs that rules derive; otherwise the hierarchy's ``pairs`` as written."""
    out: list[str] = []
    if ix.hierarchy is not None:
        var, rel = ix.hierarchy
        up = parent or ix.parents()
        path, seen = [d.name], {d.name}
        while path[-1] in up and up[path[-1]] not in seen:  # (a cycle is the checker's)
            seen.add(up[path[-1]])
            path.append(up[path[-1]])
        children = [c for c, p in up.items() if p == d.name]
        if len(path) > 1 or children:
            out.append(f"hierarchy of `{var}` (by `{rel}`): "
                       + " in ".join(f"`{x}`" for x in path)
                       + (f"; holds {_listed(children)}" if children else ""))
    if d.sort is not None:
        hier_rel = ix.hierarchy[1] if ix.hierarchy else None
        lines = []
        for rel, sig in ix.signatures.items():
            if rel == hier_rel or sig != (d.sort, d.sort):
                continue
            here = [t for t in ix.pairs.get(rel, ()) if len(t) == 2 and d.name in t]
            if here:
                lines.append(f"- `{rel}`: " + _listed([f"({a}, {b})" for a, b in here]))
        if lines:
            out += [""] * bool(out) + ["neighbours (the pairs it is in):"]
            out.extend(lines)
    return out


def hover(ix: Index, kb: K.KB | None, occ: Occ, parent: dict | None = None) -> str | None:
    """Markdown saying what the name at ``occ`` is; for a value, also where it sits in the
    world (``parent``: the grounded hierarchy, see :func:`_place`)."""
    decls = ix.resolve(occ)
    if not decls:
        return None
    d = decls[0]
    head = _describe(ix, kb, d)
    src = _source(ix, d.stmt)
    body = [head]
    if d.kind in ("value", "abstract value"):
        place = _place(ix, d, parent)
        if place:
            body += [""] + place
    body += ["", f"```kh\n{src}\n```", f"declared at {_where(d.span)}"]
    if in_installed_stdlib(d.span.path):
        body.append("(in the installed stdlib: go to definition opens a read-only copy)")
    if d.kind == "action":
        body.append("")
        body.extend(_entries_text(ix, kb, d.name, "transition"))
        body.append("")
        body.extend(_entries_text(ix, kb, d.name, "observation"))
    if len(decls) > 1:
        body.append(f"(declared {len(decls)} times)")
    return "\n".join(body)


def _describe(ix: Index, kb: K.KB | None, d: Decl) -> str:
    n = f"`{d.name}`"
    if d.kind == "value":
        return f"value {n} of sort `{d.sort}`"
    if d.kind == "abstract value":
        return f"abstract value {n}"
    if d.kind == "state variable":
        obs = ix.obs.get(d.name)
        mods = [a.name for ds in ix.decls.values() for a in ds
                if a.kind == "action" and d.name in a.detail.split(", ")]
        s = f"state variable {n} : `{d.sort}`"
        if obs:
            s += f", observed as `{obs}`"
        if mods:
            s += "; modified by " + ", ".join(f"`{m}`" for m in mods)
        return s
    if d.kind == "action":
        var = d.detail or (kb.actions[d.name].variable if kb and d.name in kb.actions else "")
        sort = next((v.sort for v in ix.decls.get(var, []) if v.kind == "state variable"), None)
        return f"action {n}, modifies `{var}`" + (f" : `{sort}`" if sort else "") \
            if var else f"action {n} (modifies nothing)"
    if d.kind in ("relation", "defined fluent"):
        return f"{d.kind} {n}({d.detail})"
    if d.kind == "sort":
        vals = ix.values_of(d.name)
        if kb is not None and d.name in kb.sorts and kb.sorts[d.name].values is not None:
            return f"sort {n} ({len(kb.sorts[d.name].values)} values)"
        return f"sort {n}" + (f" ({len(vals)} values)" if vals else "")
    if d.kind in ("param", "let"):
        return f"{d.kind} {n} (in {d.span.path})"
    if d.kind in ("module", "world"):
        return f"{d.kind} {n} ({d.span.path})"
    if d.kind == "rule variable":
        return f"rule variable {n}"
    return f"{d.kind} {n}"


# ------------------------------------------------------------------------------- completion
@dataclass(frozen=True, slots=True)
class Completion:
    label: str
    kind: str  # a declaration kind, "keyword" or "function"
    detail: str = ""


_TERMINATOR = re.compile(r";|(?<!\.)\.(?![.\d])")
_COMMENT = re.compile(r"%[^\n]*|//[^\n]*")
_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_']*")


def _blank_comments(text: str) -> str:
    return _COMMENT.sub(lambda m: " " * len(m.group(0)), text)


def _statement_before(text: str, offset: int) -> tuple[str, bool]:
    """The current statement's text up to ``offset``, comments blanked, and whether it is the
    file's first (nothing but comments and blanks before it)."""
    prefix = _blank_comments(text[:offset])
    last = 0
    for m in _TERMINATOR.finditer(prefix):
        last = m.end()
    return prefix[last:], not prefix[:last].strip()


def _decl_items(decls, detail=None) -> list[Completion]:
    return [Completion(d.name, d.kind, detail if detail is not None else (d.sort or d.detail))
            for d in decls]


def completions(ix: Index, path: str, text: str, offset: int) -> list[Completion]:
    """Names that fit at ``offset`` of ``path`` (``text`` is the editor's current text)."""
    stmt, is_first = _statement_before(text, offset)
    words = _WORD.findall(stmt)
    # the word being typed is not context
    if words and re.search(r"[A-Za-z0-9_']$", stmt):
        typed = words.pop()
        stmt = stmt[: len(stmt) - len(typed)]
    # a header may come only first, and only once: not above a header already written
    header_ok = is_first and not (
        not words and _HEADER_AHEAD.match(_blank_comments(text[offset:offset + 4096]).lstrip()))
    grammar = next_words(stmt, first=header_ok) if len(stmt) <= _GRAMMAR_PREFIX_LIMIT else None
    found = _by_context(ix, path, stmt, words)
    if grammar is None:
        return found
    keywords = [Completion(k, "keyword") for k in sorted(grammar.keywords)]
    if not grammar.name:  # the grammar wants a reserved word (or punctuation) here
        return keywords
    return found + keywords


def _by_context(ix: Index, path: str, stmt: str, words: list[str]) -> list[Completion]:
    """The declared names that fit after ``stmt`` (the statement so far, without the word
    being typed; ``words`` its words): what the statement's kind and position ask for."""
    first = words[0] if words else ""

    def names(*kinds, scope=None):
        return _decl_items(ix.names_of(*kinds, scope=scope))

    def values(sort: str | None):
        if sort is None:
            return names("value", "abstract value")
        return _decl_items(ix.values_of(sort))

    def var_sort(var: str) -> str | None:
        return next((d.sort for d in ix.decls.get(var, []) if d.kind == "state variable"), None)

    def expr():
        return names("param", "let", scope=path) + [Completion(f, "function") for f in FUNCTIONS]

    if first in ("transition", "observation"):
        if ":" not in stmt:
            return names("action")
        acts = _WORD.findall(stmt.split(":", 1)[0])[1:]
        mod = next((d.detail for a in acts for d in ix.decls.get(a, []) if d.kind == "action"),
                   None)
        sort = var_sort(mod) if mod else None
        part = stmt.rsplit(",", 1)[-1].split(":", 1)[-1]
        if "=" in part:
            return expr()
        if "->" in part:
            return values(sort)
        want = (sort, sort if first == "transition" else ix.obs.get(mod or "", sort))
        rels = [c for c in names("relation")
                if sort is None or ix.signatures.get(c.label) == want]
        return rels + values(sort)
    if first == "pairs":
        if "=" not in stmt:
            return names("relation")
        rel = words[1] if len(words) > 1 else ""
        sig = ix.signatures.get(rel)
        i = stmt.rfind("(")
        if i > stmt.rfind(")") and sig is not None:
            pos = stmt[i:].count(",")
            return values(sig[pos] if pos < len(sig) else None)
        return values(None)
    if first == "values":
        return names("sort") if "=" not in stmt else []
    if first in ("var", "obs"):
        if ":" in stmt:
            return names("sort")
        return names("state variable") if first == "obs" else []
    if first == "action":
        return names("state variable") if "modifies" in words else []
    if first in ("relation", "defined"):
        return names("sort") if "(" in stmt else []
    if first == "hierarchy":
        return names("relation") if "by" in words else names("state variable")
    if first == "import":
        if "(" in stmt:
            target = words[1] if len(words) > 1 else ""
            mod = next((d.span.path for d in ix.decls.get(target, [])
                        if d.kind == "module"), None)
            if "=" in stmt.rsplit(",", 1)[-1].rsplit("(", 1)[-1]:
                return expr()
            return _decl_items([d for ds in ix.decls.values() for d in ds
                                if d.kind == "param" and d.scope == mod])
        from khc.check.loader import stdlib_modules
        return [Completion(m, "module") for m in stdlib_modules()]
    if first in ("param", "let"):
        return expr() if "=" in stmt else []
    if first == "renormalize":
        return []  # transitions or observations: keywords, from the grammar
    if first in ("abstract", "sort", "module", "world"):
        return []
    if not words:  # a statement's start: the keywords come from the grammar
        return names("action") + names("relation", "defined fluent")
    # rules and dynamics
    is_law = len(words) > 1 and words[1] in ("causes", "may")
    if is_law and "if" not in words:
        if "=" not in stmt:
            return names("state variable")
        var = words[3] if words[1] == "may" and len(words) > 3 else words[2] \
            if len(words) > 2 else ""
        return values(var_sort(var))
    if first == "impossible" and len(words) == 1:
        return names("action")
    m = re.search(r"([A-Za-z_][A-Za-z0-9_']*)\s*!?=\s*$", stmt)
    if m and var_sort(m.group(1)):
        return values(var_sort(m.group(1)))
    i = stmt.rfind("(")
    if i > stmt.rfind(")"):
        pred = _WORD.findall(stmt[:i])
        sig = ix.signatures.get(pred[-1]) if pred else None
        if sig is not None:
            pos = stmt[i:].count(",")
            return values(sig[pos] if pos < len(sig) and sig[pos] != K.INT_SORT else None)
        return values(None)
    return names("relation", "defined fluent") + names("sort") + names("state variable")


# ---------------------------------------------------------------------------------- outline
@dataclass(frozen=True, slots=True)
class Symbol:
    name: str
    kind: str
    detail: str
    span: Span  # the whole statement
    selection: Span  # the name
    children: tuple[Symbol, ...] = ()


def _items(items, kind: str, stmt: Span) -> tuple[Symbol, ...]:
    out = []
    for it in items:
        if isinstance(it, A.ValueName):
            out.append(Symbol(it.name.text, kind, "", it.span, it.span))
        elif isinstance(it, A.NameRange):
            out.append(Symbol(f"{it.low.text}..{it.high.text}", kind, "", it.span, it.span))
        elif isinstance(it, (A.ValueInt, A.IntRange)):
            label = str(it.value) if isinstance(it, A.ValueInt) else f"{it.low}..{it.high}"
            out.append(Symbol(label, kind, "", it.span, it.span))
    return tuple(out)


def outline(ix: Index, path: str) -> list[Symbol]:
    """Document symbols of ``path``: its declarations in source order."""
    f = ix.files.get(path)
    if f is None:
        return []
    out: list[Symbol] = []
    if f.header is not None:
        out.append(Symbol(f.header.name.text, f.header.kind, f.header.kind, f.header.span,
                          f.header.name.span))
    for s in f.statements:
        sp = s.span
        if isinstance(s, A.Import):
            out.append(Symbol(s.target, "module", "import", sp, s.target_span))
        elif isinstance(s, (A.Param, A.Let)):
            kind = "param" if isinstance(s, A.Param) else "let"
            out.append(Symbol(s.name.text, kind, _source(ix, s.expr.span, 1), sp, s.name.span))
        elif isinstance(s, A.SortDecl):
            kids = _items(s.values.items, "value", sp) if s.values else ()
            out.append(Symbol(s.name.text, "sort", "sort", sp, s.name.span, kids))
        elif isinstance(s, A.ValuesStmt):
            out.append(Symbol(f"values {s.sort.text}", "values", "", sp, s.sort.span,
                              _items(s.values.items, "value", sp)))
        elif isinstance(s, A.AbstractStmt):
            first = s.items[0].span if s.items else sp
            out.append(Symbol("abstract", "values", "", sp, first,
                              _items(s.items, "abstract value", sp)))
        elif isinstance(s, A.VarDecl):
            out.append(Symbol(s.name.text, "state variable", s.sort.text, sp, s.name.span))
        elif isinstance(s, A.ObsDecl):
            out.append(Symbol(f"obs {s.variable.text}", "observation", s.sort.text, sp,
                              s.variable.span))
        elif isinstance(s, A.ActionDecl):
            mods = ", ".join(m.text for m in s.modifies)
            for n in s.names:
                out.append(Symbol(n.text, "action", f"modifies {mods}" if mods else "", sp,
                                  n.span))
        elif isinstance(s, (A.RelationDecl, A.DefinedDecl)):
            kind = "relation" if isinstance(s, A.RelationDecl) else "defined fluent"
            out.append(Symbol(s.name.text, kind, "(" + ", ".join(n.text for n in s.sorts) + ")",
                              sp, s.name.span))
        elif isinstance(s, A.PairsStmt):
            out.append(Symbol(f"pairs {s.relation.text}", "pairs", f"{len(s.tuples)} tuples", sp,
                              s.relation.span))
        elif isinstance(s, A.HierarchyStmt):
            out.append(Symbol(f"hierarchy {s.variable.text}", "hierarchy",
                              f"by {s.relation.text}", sp, s.variable.span))
        elif isinstance(s, A.TableStmt):
            acts = ", ".join(a.text for a in s.actions)
            sel = s.actions[0].span if s.actions else sp
            out.append(Symbol(f"{s.kind} {acts}", "table", f"{len(s.entries)} entries", sp, sel))
    return out
