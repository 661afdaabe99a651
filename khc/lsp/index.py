"""A symbol index of loaded ``.kh`` files: every declaration and every use of a name.

``index(loaded) -> Index`` is a pure function of the ASTs the loader returns (the root and
everything it imports, stdlib included). It does not decide whether a KB is correct (that is the
checker's job, and the checker is not changed for it); it records where names are declared and
written, with the role the grammar gives each position (a sort, a value, a relation, ...), so a
language server can answer definition, references, hover, completion and symbols.

Names in a KB share one global namespace across its files, except ``param``/``let`` names
(scoped to their file; an import's ``name = expr`` sets a parameter of the imported module) and
rule variables (scoped to their rule).
"""

from __future__ import annotations

import re
from bisect import bisect_right
from collections import defaultdict
from dataclasses import dataclass, field

from khc.check.loader import Loaded
from khc.diagnostics import Span
from khc.syntax import ast as A

_SUFFIX = re.compile(r"^(.*?)(\d+)$")

#: role of a position → declaration kinds it may name, best first
ROLE_KINDS: dict[str, tuple[str, ...]] = {
    "sort": ("sort",),
    "value": ("value", "abstract value"),
    "relation": ("relation", "defined fluent", "sort"),
    "variable": ("state variable",),
    "action": ("action",),
    "param": ("param", "let"),
    "module": ("module", "world"),
    "term": ("value", "abstract value", "state variable"),
}


@dataclass(frozen=True, slots=True)
class Decl:
    name: str
    kind: str  # sort, value, abstract value, state variable, action, relation, defined fluent,
    #            param, let, module, world, rule variable
    span: Span  # the declared name (a value from a range: the range)
    stmt: Span  # the whole declaring statement
    sort: str | None = None  # a value's sort; a state variable's sort
    scope: object = None  # params: the file; rule variables: (file, statement start)
    detail: str = ""  # e.g. "cell, cell" for a relation; "robot_loc" for an action


@dataclass(frozen=True, slots=True)
class Occ:
    """One written name: its span, the role its position gives it, whether it declares it."""

    name: str
    span: Span
    role: str
    scope: object = None
    is_decl: bool = False


@dataclass
class Index:
    decls: dict[str, list[Decl]] = field(default_factory=lambda: defaultdict(list))
    #: path → occurrences sorted by start offset
    occs: dict[str, list[Occ]] = field(default_factory=dict)
    by_name: dict[str, list[Occ]] = field(default_factory=lambda: defaultdict(list))
    files: dict[str, A.File] = field(default_factory=dict)
    texts: dict[str, str] = field(default_factory=dict)
    #: action → [(kind, entry, file path)] in source order
    tables: dict[str, list[tuple[str, A.Entry, str]]] = field(
        default_factory=lambda: defaultdict(list))
    #: import statement (by target span) → imported file path
    imports: dict[Span, str] = field(default_factory=dict)
    #: state variable → observation sort
    obs: dict[str, str] = field(default_factory=dict)
    #: relation → the sorts of its arguments (relations and defined fluents)
    signatures: dict[str, tuple[str, ...]] = field(default_factory=dict)
    #: file path → top-level statements (for outlines)
    statements: dict[str, tuple] = field(default_factory=dict)
    #: relation → the value tuples its ``pairs`` blocks give, in source order
    pairs: dict[str, list[tuple[str | int, ...]]] = field(
        default_factory=lambda: defaultdict(list))
    #: the first ``hierarchy VAR by REL;``: (VAR, REL)
    hierarchy: tuple[str, str] | None = None
    _starts: dict[str, list[int]] = field(default_factory=dict)
    _parents: dict[str, str] | None = None

    # ------------------------------------------------------------------------------ lookup
    def at(self, path: str, offset: int) -> Occ | None:
        """The occurrence covering ``offset`` in ``path`` (its end is inclusive, so a cursor
        just after a name still finds it)."""
        occs = self.occs.get(path)
        if not occs:
            return None
        starts = self._starts[path]
        i = bisect_right(starts, offset) - 1
        best = None
        for j in (i, i - 1):
            if 0 <= j < len(occs):
                o = occs[j]
                if o.span.start <= offset <= o.span.end:
                    if best is None or o.span.start > best.span.start:
                        best = o
        return best

    def resolve(self, occ: Occ) -> list[Decl]:
        """The declarations ``occ`` names (usually one; several for a duplicated name)."""
        cands = self.decls.get(occ.name, [])
        if occ.role == "param":
            return [d for d in cands if d.kind in ("param", "let") and d.scope == occ.scope]
        if occ.role == "module":
            target = self.imports.get(occ.span)
            if target is not None:
                mods = [d for d in cands if d.span.path == target and d.kind in ("module", "world")]
                if mods:
                    return mods
                f = self.files.get(target)
                if f is not None:
                    return [Decl(occ.name, "module", _head(target), f.span)]
        kinds = ROLE_KINDS.get(occ.role, ())
        if occ.role == "term" or occ.role == "rulevar":
            found = [d for d in cands if d.kind in kinds]
            if found:
                return found
            if occ.scope is not None:
                return [d for d in cands if d.kind == "rule variable" and d.scope == occ.scope]
            return []
        for k in kinds:
            found = [d for d in cands if d.kind == k]
            if found:
                return found
        return [d for d in cands if d.kind not in ("param", "let", "rule variable")]

    def references(self, decls: list[Decl]) -> list[Occ]:
        """Every occurrence that names one of ``decls`` (declarations included)."""
        if not decls:
            return []
        wanted = set(decls)
        name = decls[0].name
        out = [o for o in self.by_name.get(name, []) if wanted.intersection(self.resolve(o))]
        for d in decls:  # a value declared inside a range (C5 of C1..C12): the range
            if not any(o.span.path == d.span.path and d.span.start <= o.span.start
                       and o.span.end <= d.span.end for o in out):
                out.append(Occ(name, d.span, "value", None, True))
        return sorted(out, key=lambda o: (o.span.path, o.span.start))

    def names_of(self, *kinds: str, scope: object = None) -> list[Decl]:
        out = []
        for ds in self.decls.values():
            for d in ds:
                if d.kind in kinds and (d.kind not in ("param", "let") or scope is None
                                        or d.scope == scope):
                    out.append(d)
                    break
        return out

    def values_of(self, sort: str) -> list[Decl]:
        return [ds[0] for ds in self.decls.values()
                if ds and ds[0].kind == "value" and ds[0].sort == sort]

    def parents(self) -> dict[str, str]:
        """Child → parent of the hierarchy as its relation's ``pairs`` write it (the first
        pair of a child wins, as a two-parent child is an error anyway); empty when rules
        derive the pairs (the server then has the grounded map)."""
        if self._parents is None:
            out: dict[str, str] = {}
            if self.hierarchy is not None:
                for t in self.pairs.get(self.hierarchy[1], ()):
                    if len(t) == 2:
                        out.setdefault(str(t[0]), str(t[1]))
            self._parents = out
        return self._parents


def _head(path: str) -> Span:
    return Span(path, 1, 1, 1, 1, 0, 0)


# ---------------------------------------------------------------------------------- building
class _Builder:
    def __init__(self, loaded: Loaded) -> None:
        self.ix = Index()
        self.loaded = loaded
        self.occs: dict[str, list[Occ]] = defaultdict(list)

    def decl(self, name: A.Name, kind: str, stmt: Span, *, sort=None, scope=None, detail="",
             span: Span | None = None) -> None:
        self.ix.decls[name.text].append(Decl(name.text, kind, span or name.span, stmt, sort,
                                             scope, detail))
        self.occ(name, kind if kind in ROLE_KINDS else _role_of_kind(kind), scope, True)

    def occ(self, name: A.Name, role: str, scope=None, is_decl=False) -> None:
        self.occs[name.span.path].append(Occ(name.text, name.span, role, scope, is_decl))

    # -- values
    def value_items(self, items, stmt: Span, kind: str, sort: str | None) -> None:
        for item in items:
            if isinstance(item, A.ValueName):
                self.decl(item.name, kind, stmt, sort=sort)
            elif isinstance(item, A.NameRange):
                lo, hi = _SUFFIX.match(item.low.text), _SUFFIX.match(item.high.text)
                if lo and hi and lo.group(1) == hi.group(1):
                    prefix = lo.group(1)
                    for i in range(int(lo.group(2)), int(hi.group(2)) + 1):
                        self.ix.decls[f"{prefix}{i}"].append(
                            Decl(f"{prefix}{i}", kind, item.span, stmt, sort))
                self.occ(item.low, "value", None, True)
                self.occ(item.high, "value", None, True)

    # -- expressions, terms, literals
    def expr(self, e, scope) -> None:
        if isinstance(e, A.Ref):
            self.occ(e.name, "param", scope)
        elif isinstance(e, A.Call):
            self.expr(e.arg, scope)
        elif isinstance(e, A.BinOp):
            self.expr(e.left, scope)
            self.expr(e.right, scope)
        elif isinstance(e, A.Neg):
            self.expr(e.operand, scope)

    def term(self, t, scope, seen: set[str], stmt: Span) -> None:
        if isinstance(t, A.TName):
            n = t.name
            if (n.text[:1].isupper() or n.text[:1] == "_") and n.text not in seen:
                seen.add(n.text)
                self.ix.decls[n.text].append(Decl(n.text, "rule variable", n.span, stmt,
                                                  scope=scope))
            self.occ(n, "term", scope)
        elif isinstance(t, A.TBin):
            self.term(t.left, scope, seen, stmt)
            self.term(t.right, scope, seen, stmt)

    def atom(self, a: A.Atom, scope, seen, stmt) -> None:
        self.occ(a.pred, "relation")
        for t in a.args:
            self.term(t, scope, seen, stmt)

    def literal(self, lit, scope, seen, stmt) -> None:
        if isinstance(lit, A.Atom):
            self.atom(lit, scope, seen, stmt)
        elif isinstance(lit, A.NegLiteral):
            self.atom(lit.atom, scope, seen, stmt)
        elif isinstance(lit, A.Comparison):
            self.term(lit.left, scope, seen, stmt)
            self.term(lit.right, scope, seen, stmt)

    # -- statements
    def file(self, f: A.File, edges) -> None:
        path = f.path
        self.ix.files[path] = f
        self.ix.statements[path] = f.statements
        if f.header is not None:
            self.decl(f.header.name, f.header.kind, f.header.span)
        for s in f.statements:
            self.statement(s, path, edges)

    def statement(self, s, path: str, edges) -> None:
        sp = s.span
        if isinstance(s, A.Import):
            target = edges.get((path, s.target_span))
            if target is not None:
                self.ix.imports[s.target_span] = target
            if not s.is_path:
                self.occ(A.Name(s.target, s.target_span), "module")
            for a in s.args:
                self.occ(a.name, "param", target)
                self.expr(a.expr, path)
        elif isinstance(s, (A.Param, A.Let)):
            kind = "param" if isinstance(s, A.Param) else "let"
            self.decl(s.name, kind, sp, scope=path)
            self.expr(s.expr, path)
        elif isinstance(s, A.SortDecl):
            self.decl(s.name, "sort", sp)
            if s.values is not None:
                self.value_items(s.values.items, sp, "value", s.name.text)
        elif isinstance(s, A.ValuesStmt):
            self.occ(s.sort, "sort")
            self.value_items(s.values.items, sp, "value", s.sort.text)
        elif isinstance(s, A.VarDecl):
            self.decl(s.name, "state variable", sp, sort=s.sort.text)
            self.occ(s.sort, "sort")
        elif isinstance(s, A.ObsDecl):
            self.occ(s.variable, "variable")
            self.occ(s.sort, "sort")
            self.ix.obs.setdefault(s.variable.text, s.sort.text)
        elif isinstance(s, A.ActionDecl):
            modifies = ", ".join(m.text for m in s.modifies)
            for n in s.names:
                self.decl(n, "action", sp, detail=modifies)
            for m in s.modifies:
                self.occ(m, "variable")
        elif isinstance(s, (A.RelationDecl, A.DefinedDecl)):
            kind = "relation" if isinstance(s, A.RelationDecl) else "defined fluent"
            sorts = tuple(n.text for n in s.sorts)
            self.decl(s.name, kind, sp, detail=", ".join(sorts))
            self.ix.signatures.setdefault(s.name.text, sorts)
            for n in s.sorts:
                self.occ(n, "sort")
        elif isinstance(s, A.AbstractStmt):
            self.value_items(s.items, sp, "abstract value", None)
        elif isinstance(s, A.PairsStmt):
            self.occ(s.relation, "relation")
            self.ix.pairs[s.relation.text].extend(s.rows()[0])
            for t in s.tuples:
                for c in t.items:
                    if isinstance(c, A.ConstName):
                        self.occ(c.name, "value")
        elif isinstance(s, A.HierarchyStmt):
            if self.ix.hierarchy is None:
                self.ix.hierarchy = (s.variable.text, s.relation.text)
            self.occ(s.variable, "variable")
            if not any(d.kind == "relation" for d in self.ix.decls.get(s.relation.text, ())):
                self.decl(s.relation, "relation", sp, detail="the hierarchy's relation")
            else:
                self.occ(s.relation, "relation")
        elif isinstance(s, A.TableStmt):
            for a in s.actions:
                self.occ(a, "action")
                for e in s.entries:
                    self.ix.tables[a.text].append((s.kind, e, path))
            for e in s.entries:
                if isinstance(e, A.RelationEntry):
                    self.occ(e.relation, "relation")
                else:
                    for c in (e.source, e.target):
                        if isinstance(c, A.ConstName):
                            self.occ(c.name, "value")
                self.expr(e.expr, path)
        elif isinstance(s, (A.Rule, A.Law, A.Impossible, A.Never)):
            scope = (path, sp.start)
            seen: set[str] = set()
            if isinstance(s, A.Rule):
                self.atom(s.head, scope, seen, sp)
            elif isinstance(s, A.Law):
                self.occ(s.action, "action")
                self.occ(s.variable, "variable")
            elif isinstance(s, A.Impossible):
                self.occ(s.action, "action")
            for lit in s.body:
                self.literal(lit, scope, seen, sp)
            if isinstance(s, A.Law):
                self.term(s.value, scope, seen, sp)

    def build(self) -> Index:
        edges = {(e.importer, e.node.target_span): e.target for e in self.loaded.edges}
        # imported files first, as the checker declares them: a duplicate's first declaration
        # is the module's
        for f in reversed(self.loaded.files):
            self.file(f, edges)
        self.ix.texts = dict(self.loaded.texts)
        # rule variables that turn out to be values are values: drop their variable decls
        for name, ds in list(self.ix.decls.items()):
            if any(d.kind in ("value", "abstract value", "state variable") for d in ds):
                kept = [d for d in ds if d.kind != "rule variable"]
                if kept != ds:
                    self.ix.decls[name] = kept
        for path, occs in self.occs.items():
            occs.sort(key=lambda o: o.span.start)
            self.ix.occs[path] = occs
            self.ix._starts[path] = [o.span.start for o in occs]
            for o in occs:
                self.ix.by_name[o.name].append(o)
        return self.ix


def _role_of_kind(kind: str) -> str:
    return {"abstract value": "value", "state variable": "variable",
            "defined fluent": "relation", "let": "param", "world": "module",
            "rule variable": "term"}.get(kind, kind)


def index(loaded: Loaded) -> Index:
    """Declarations and references of every name in ``loaded`` (see the module docstring)."""
    return _Builder(loaded).build()
