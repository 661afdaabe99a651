"""Check stage: parsed files → a resolved, typed :class:`khc.kb.KB`, or diagnostics.

The checker runs every pass even after errors (each pass skips only what an earlier error makes
meaningless), so one run reports as many independent problems as it can. The passes:

1. declarations: sorts, values, variables, observation sets, actions, relations, defined
   fluents, abstract values, the hierarchy; duplicates and name clashes;
2. parameters: each file's ``param``/``let`` values, with the importer's arguments applied;
3. specific knowledge: ``pairs`` (arity, sorts, unknown values);
4. rules and dynamics: name resolution (a declared value wins over a capitalised variable),
   arity and sorts, variable sorts, safety, stratification;
5. basic-module tables: probabilities, relation signatures, explicit entries;
6. actions and variables: each action exactly one variable, each variable at least one action,
   tables and observation sets present;
7. the hierarchy: a tree over all values of its variable, balanced;
8. warnings for unused declarations.
"""

from __future__ import annotations

import re
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from operator import eq, itemgetter

from khc import diagnostics as D
from khc import kb as K
from khc.check.exprs import FUNCTIONS, ExprError, evaluate, names_in
from khc.check.loader import Loaded
from khc.diagnostics import Diagnostic, Note, Span, did_you_mean
from khc.syntax import ast as A

#: Names a declaration may not take.
RESERVED = frozenset({K.INT_SORT, *FUNCTIONS})
_SUFFIX = re.compile(r"^(.*?)(\d+)$")
_EPS = 1e-9


@dataclass(frozen=True, slots=True)
class CheckResult:
    kb: K.KB | None
    diagnostics: tuple[Diagnostic, ...]

    @property
    def ok(self) -> bool:
        return not any(d.is_error for d in self.diagnostics)


def _is_var_name(text: str) -> bool:
    return text[:1].isupper() or text[:1] == "_"


class _Checker:
    def __init__(self, loaded: Loaded) -> None:
        self.loaded = loaded
        self.root = loaded.files[0]
        self.kind = self.root.header.kind if self.root.header else "world"
        self.diags: list[Diagnostic] = list(loaded.diagnostics)
        # declarations: name → (kind, span)
        self.names: dict[str, tuple[str, Span]] = {}
        self.sort_decl: dict[str, A.SortDecl] = {}
        self.sort_values: dict[str, list[str | int]] = {}
        self.sort_values_span: dict[str, Span] = {}
        self.value_sorts: dict[str | int, set[str]] = defaultdict(set)
        self.value_span: dict[str | int, Span] = {}
        self.variables: dict[str, A.VarDecl] = {}
        self.obs: dict[str, A.ObsDecl] = {}
        self.actions: dict[str, tuple[A.Name, tuple[A.Name, ...]]] = {}
        self.relations: dict[str, A.RelationDecl] = {}
        self.defined: dict[str, A.DefinedDecl] = {}
        self.abstract: dict[str, Span] = {}
        self.hierarchy: A.HierarchyStmt | None = None
        self.facts: dict[str, list[tuple]] = defaultdict(list)
        self.derived: set[str] = set()
        self.used: set[str] = set()  # relations, sorts, defined fluents, params referenced
        self.used_params: set[tuple[str, str]] = set()
        self.scopes: dict[str, dict[str, float]] = {}
        self.param_spans: dict[tuple[str, str], Span] = {}
        #: actions with table entries written, valid or not (no "no entries" for a typo)
        self.written: dict[str, set[str]] = {"transition": set(), "observation": set()}
        #: values in hierarchy pairs that were rejected (no "no parent" for them)
        self.hier_rejected: set[object] = set()
        self.range_reported: set[tuple[str, Span]] = set()

    # ------------------------------------------------------------------------------ helpers
    def err(self, code: str, message: str, span: Span, *, notes: Iterable[Note] = (),
            hint: str | None = None) -> None:
        self.diags.append(Diagnostic.make(code, message, span, notes=tuple(notes), hint=hint))

    def statements(self, kind: type) -> Iterable[tuple[A.File, object]]:
        # imported files first: a clash between a module and the world that imports it is
        # reported in the world, where the second declaration is
        for f in reversed(self.loaded.files):
            for s in f.statements:
                if isinstance(s, kind):
                    yield f, s

    def declare(self, name: A.Name, kind: str) -> bool:
        if name.text in RESERVED:
            self.err(D.RESERVED_NAME, f"'{name.text}' is a built-in name and cannot be declared",
                     name.span)
            return False
        prev = self.names.get(name.text)
        if prev is not None:
            prev_kind, prev_span = prev
            if prev_kind == kind:
                self.err(D.DUPLICATE, f"{kind} '{name.text}' is declared twice", name.span,
                         notes=[Note("first declared here", prev_span)])
            else:
                self.err(D.NAME_CLASH, f"'{name.text}' is already a {prev_kind}; "
                         f"it cannot also be a {kind}", name.span,
                         notes=[Note(f"the {prev_kind} is declared here", prev_span)])
            return False
        self.names[name.text] = (kind, name.span)
        return True

    def expand(self, items: Iterable[A.ValueItem]) -> list[tuple[str | int, Span]]:
        out: list[tuple[str | int, Span]] = []
        for item in items:
            if isinstance(item, A.ValueName):
                out.append((item.name.text, item.span))
            elif isinstance(item, A.ValueInt):
                out.append((item.value, item.span))
            elif isinstance(item, A.IntRange):
                if item.low > item.high:
                    self.err(D.BAD_RANGE, f"the range {item.low}..{item.high} runs backwards",
                             item.span)
                    continue
                out.extend((v, item.span) for v in range(item.low, item.high + 1))
            else:
                lo, hi = _SUFFIX.match(item.low.text), _SUFFIX.match(item.high.text)
                if lo is None or hi is None or lo.group(1) != hi.group(1):
                    self.err(D.BAD_RANGE, f"'{item.low.text}..{item.high.text}' is not a range: "
                             "both ends need the same prefix and a number at the end",
                             item.span, hint="write e.g. C1..C12")
                    continue
                a, b = int(lo.group(2)), int(hi.group(2))
                if a > b:
                    self.err(D.BAD_RANGE, f"the range {item.low.text}..{item.high.text} runs "
                             "backwards", item.span)
                    continue
                prefix = lo.group(1)
                out.extend((f"{prefix}{i}", item.span) for i in range(a, b + 1))
        return out

    # ------------------------------------------------------------------------ 1. declarations
    def declarations(self) -> None:
        for _, s in self.statements(A.SortDecl):
            if not self.declare(s.name, "sort"):
                continue
            self.sort_decl[s.name.text] = s
            if s.values is not None:
                self.set_values(s.name.text, s.values, s.values.span)
        for _, s in self.statements(A.ValuesStmt):
            decl = self.sort_decl.get(s.sort.text)
            if decl is None:
                self.undefined_sort(s.sort)
                continue
            if s.sort.text in self.sort_values:
                self.err(D.VALUES_FOR_CLOSED_SORT, f"sort '{s.sort.text}' already has values",
                         s.sort.span, notes=[Note("its values are given here",
                                                  self.sort_values_span[s.sort.text])])
                continue
            self.set_values(s.sort.text, s.values, s.values.span)
        for _, s in self.statements(A.VarDecl):
            if self.declare(s.name, "state variable"):
                self.variables[s.name.text] = s
                self.resolve_sort(s.sort)
                self.finite_sort(s.sort, "a state variable")
        for _, s in self.statements(A.ObsDecl):
            if s.variable.text not in self.variables:
                self.undefined(s.variable, D.UNDEFINED_VARIABLE, "state variable",
                               self.variables)
                continue
            if s.variable.text in self.obs:
                self.err(D.OBSERVATIONS_TWICE, f"state variable '{s.variable.text}' already has "
                         "an observation set", s.span,
                         notes=[Note("first given here", self.obs[s.variable.text].span)])
                continue
            self.obs[s.variable.text] = s
            self.resolve_sort(s.sort)
            self.finite_sort(s.sort, "an observation set")
        for _, s in self.statements(A.ActionDecl):
            for n in s.names:
                if self.declare(n, "action"):
                    self.actions[n.text] = (n, s.modifies)
        for _, s in self.statements(A.RelationDecl):
            if self.declare(s.name, "relation"):
                self.relations[s.name.text] = s
                for sort in s.sorts:
                    self.resolve_sort(sort)
        for _, s in self.statements(A.DefinedDecl):
            if self.declare(s.name, "defined fluent"):
                self.defined[s.name.text] = s
                for sort in s.sorts:
                    self.resolve_sort(sort)
        for _, s in self.statements(A.HierarchyStmt):
            if self.hierarchy is not None:
                self.err(D.HIERARCHY_TWICE, "a second hierarchical function", s.span,
                         notes=[Note("the first is here", self.hierarchy.span)])
                self.used.add(s.relation.text)  # not also "never used"
                continue
            self.hierarchy = s
            if s.relation.text in self.names:
                kind, span = self.names[s.relation.text]
                self.err(D.DUPLICATE, f"'{s.relation.text}' is already a {kind}; the hierarchy "
                         "declares its own relation", s.relation.span,
                         notes=[Note("declared here", span)])
            else:
                self.names[s.relation.text] = ("relation", s.relation.span)
        for _, s in self.statements(A.AbstractStmt):
            for value, span in self.expand(s.items):
                if not isinstance(value, str):
                    self.err(D.SORT_MISMATCH, "abstract values are names, not numbers", span)
                elif value in self.abstract:
                    self.err(D.DUPLICATE_VALUE, f"abstract value '{value}' is listed twice", span,
                             notes=[Note("first listed here", self.abstract[value])])
                else:
                    self.abstract[value] = span
        for value, span in list(self.abstract.items()):
            if value in self.value_sorts:
                self.err(D.ABSTRACT_IS_CONCRETE, f"'{value}' is both an abstract and a concrete "
                         "value", span, notes=[Note("the concrete value", self.value_span[value])])
                del self.abstract[value]  # it stays concrete: no "abstract value with no children"
        for value, span in self.value_span.items():
            if isinstance(value, str) and value in self.names and \
                    self.names[value][0] in ("state variable", "relation", "defined fluent"):
                kind, decl = self.names[value]
                self.err(D.NAME_CLASH, f"value '{value}' has the name of a {kind}", span,
                         notes=[Note(f"the {kind}", decl)])

    def set_values(self, sort: str, vs: A.ValueSet, span: Span) -> None:
        values = self.expand(vs.items)
        if not values and not vs.items:
            self.err(D.EMPTY_SORT, f"sort '{sort}' is given no values", span)
        seen: dict[str | int, Span] = {}
        ordered: list[str | int] = []
        for v, vspan in values:
            if v in seen:
                self.err(D.DUPLICATE_VALUE, f"value '{v}' is listed twice in sort '{sort}'", vspan,
                         notes=[Note("first listed here", seen[v])] if seen[v] != vspan else [])
                continue
            seen[v] = vspan
            ordered.append(v)
            self.value_sorts[v].add(sort)
            self.value_span.setdefault(v, vspan)
        self.sort_values[sort] = ordered
        self.sort_values_span[sort] = span

    def resolve_sort(self, name: A.Name) -> bool:
        if name.text == K.INT_SORT:
            return True
        if name.text in self.sort_decl:
            self.used.add(name.text)
            return True
        self.undefined_sort(name)
        return False

    def finite_sort(self, name: A.Name, what: str) -> None:
        if name.text == K.INT_SORT:
            self.err(D.SORT_WITHOUT_VALUES, f"'int' has no finite set of values and cannot be "
                     f"the sort of {what}", name.span,
                     hint="declare a finite sort, e.g. 'sort level = 0..9;'")

    def undefined_sort(self, name: A.Name) -> None:
        self.undefined(name, D.UNDEFINED_SORT, "sort", [*self.sort_decl, K.INT_SORT])

    def undefined(self, name: A.Name, code: str, what: str, candidates: Iterable[str]) -> None:
        self.err(code, f"{what} '{name.text}' is not declared", name.span,
                 hint=did_you_mean(name.text, candidates))

    # -------------------------------------------------------------------------- 2. parameters
    def parameters(self) -> None:
        overrides: dict[str, dict[str, tuple[A.Assign, str]]] = defaultdict(dict)
        modules = {f.path: f for f in self.loaded.files}
        edges_by_importer = defaultdict(list)
        for e in self.loaded.edges:
            edges_by_importer[e.importer].append(e)
        for f in self.loaded.files:  # breadth-first: importers come first
            scope = self.evaluate_scope(f, overrides.get(f.path, {}))
            self.scopes[f.path] = scope
            for e in edges_by_importer[f.path]:
                target = modules[e.target]
                if target.header is not None and target.header.kind == "world":
                    self.err(D.IMPORT_NOT_MODULE, f"'{e.node.target}' is a world, not a module",
                             e.node.target_span, hint="only files that start with 'module "
                             "NAME;' can be imported")
                declared = {p.name.text for p in target.statements if isinstance(p, A.Param)}
                for arg in e.node.args:
                    if arg.name.text not in declared:
                        self.err(D.UNKNOWN_PARAMETER, f"module '{e.node.target}' has no parameter "
                                 f"'{arg.name.text}'", arg.name.span,
                                 hint=did_you_mean(arg.name.text, declared) or
                                 ("its parameters are " + ", ".join(sorted(declared))
                                  if declared else "it declares no parameters"))
                        continue
                    if arg.name.text in overrides[e.target]:
                        continue  # a second importer: the first one's value stands
                    overrides[e.target][arg.name.text] = (arg, f.path)

    def evaluate_scope(self, f: A.File, overrides: dict[str, tuple[A.Assign, str]]
                       ) -> dict[str, float]:
        defs: dict[str, tuple[A.Expr, str]] = {}  # name → (expr, file whose scope evaluates it)
        spans: dict[str, Span] = {}
        for s in f.statements:
            if isinstance(s, (A.Param, A.Let)):
                if s.name.text in RESERVED:
                    self.err(D.RESERVED_NAME, f"'{s.name.text}' is a built-in name and cannot be "
                             "defined", s.name.span)
                    continue
                if s.name.text in spans:
                    self.err(D.DUPLICATE, f"'{s.name.text}' is defined twice in this file",
                             s.name.span, notes=[Note("first defined here", spans[s.name.text])])
                    continue
                if isinstance(s, A.Param) and (f.header is None or f.header.kind == "world"):
                    self.err(D.PARAM_OUTSIDE_MODULE, f"'param {s.name.text}' in a world cannot be "
                             "set by anyone", s.name.span, hint="use 'let' in a world")
                spans[s.name.text] = s.name.span
                self.param_spans[(f.path, s.name.text)] = s.name.span
                defs[s.name.text] = (s.expr, f.path)
                if isinstance(s, A.Param) and s.name.text in overrides:
                    arg, importer = overrides[s.name.text]
                    defs[s.name.text] = (arg.expr, importer)
        scope: dict[str, float] = {}
        failed: set[str] = set()
        active: list[str] = []

        def lookup_in(path: str):
            def lookup(name: A.Name) -> float | None:
                if path != f.path:  # an import argument: the importer's scope
                    self.used_params.add((path, name.text))
                    return self.scopes.get(path, {}).get(name.text)
                return value_of(name)
            return lookup

        def value_of(name: A.Name, *, use: bool = True) -> float | None:
            key = name.text
            if key not in defs:
                return None
            if use:  # evaluating a definition for itself is no use of it
                self.used_params.add((f.path, key))
            if key in scope:
                return scope[key]
            if key in failed:
                raise ExprError(Diagnostic.make(D.BAD_EXPRESSION, "", name.span))  # reported
            if key in active:
                failed.add(key)
                raise ExprError(Diagnostic.make(D.BAD_EXPRESSION, f"'{key}' is defined in terms "
                                                "of itself", name.span))
            active.append(key)
            try:
                expr, where = defs[key]
                scope[key] = evaluate(expr, lookup_in(where), defs)
            finally:
                active.pop()
            return scope[key]

        for key in defs:
            if key in scope or key in failed:
                continue
            try:
                value_of(A.Name(key, spans[key]), use=False)
            except ExprError as exc:
                failed.add(key)
                if exc.diagnostic.message:
                    self.diags.append(exc.diagnostic)
        return scope

    def prob(self, f: A.File, expr: A.Expr) -> float | None:
        scope = self.scopes.get(f.path, {})
        declared = {k for (p, k) in self.param_spans if p == f.path}

        def lookup(name: A.Name) -> float | None:
            return scope.get(name.text)

        for n in names_in(expr):  # used, even where evaluation stops before reaching them
            if n.text in declared:
                self.used_params.add((f.path, n.text))
        try:
            return evaluate(expr, lookup, declared)
        except ExprError as exc:
            # a declared name whose own definition failed was reported at that definition
            if not (exc.diagnostic.code == D.UNDEFINED_PARAMETER and exc.name in declared):
                self.diags.append(exc.diagnostic)
            return None

    # -------------------------------------------------------------------- 3. specific knowledge
    def pairs(self) -> None:
        hier_rel = self.hierarchy.relation.text if self.hierarchy else None
        members: dict[str, set] = {}  # sort → its values, for clean_pairs
        for _, s in self.statements(A.PairsStmt):
            rel = s.relation.text
            if rel == hier_rel:
                sorts: tuple[str, ...] | None = None
            elif rel in self.relations:
                sorts = tuple(n.text for n in self.relations[rel].sorts)
            else:
                self.undefined(s.relation, D.UNDEFINED_RELATION, "relation",
                               [*self.relations, *([hier_rel] if hier_rel else [])])
                continue
            arity = 2 if sorts is None else len(sorts)
            rows, spans = s.rows()
            if self.clean_pairs(rows, sorts, arity, members):
                self.facts[rel].extend(zip(rows, spans))
                continue
            seen: dict[tuple, Span] = {}
            for t in s.tuples:
                if len(t.items) != arity:
                    self.err(D.ARITY, f"'{rel}' takes {arity} values, this tuple has "
                             f"{len(t.items)}", t.span)
                    if rel == hier_rel:
                        self.hier_rejected.update(
                            c.name.text if isinstance(c, A.ConstName) else c.value
                            for c in t.items)
                    continue
                values = tuple(c.name.text if isinstance(c, A.ConstName) else c.value
                               for c in t.items)
                ok = True
                if sorts is not None:
                    for c, v, sort in zip(t.items, values, sorts):
                        ok &= self.check_value(v, sort, c.span, rel)
                if not ok:
                    continue
                if values in seen:
                    self.err(D.DUPLICATE_PAIR, f"{_fmt(values)} is listed twice for '{rel}'",
                             t.span, notes=[Note("first listed here", seen[values])])
                    continue
                seen[values] = t.span
                if arity == 2 and values[0] == values[1] and sorts is not None:
                    self.err(D.REFLEXIVE_PAIR, f"{_fmt(values)} relates a value to itself",
                             t.span, hint="a stay-in-place relation is better derived by a rule")
                self.facts[rel].append((values, t.span))

    def clean_pairs(self, rows: Sequence[tuple], sorts: tuple[str, ...] | None, arity: int,
                    members: dict[str, set]) -> bool:
        """Whether the tuple-by-tuple check in :meth:`pairs` would find nothing in ``rows``
        (each tuple's values): every tuple of the relation's arity, every value of its sort
        (a value of a sort with values, or an integer for 'int'), no tuple twice, no value
        related to itself (the hierarchy's relation has no sorts: only arity and repeats).
        Decided on whole columns with set operations, without the tuples' nodes (a world's
        blocks hold ~10^4 tuples); a block that is not clean is checked tuple by tuple, which
        reports what is wrong. ``members`` caches each sort's values (those
        :meth:`check_value` accepts) over one :meth:`pairs` pass."""
        if set(map(len, rows)) - {arity} or len(set(rows)) != len(rows):
            return False
        if sorts is None:
            return True
        for j, sort in enumerate(sorts):
            column = set(map(itemgetter(j), rows))
            if sort == K.INT_SORT:
                if not all(isinstance(v, int) for v in column):
                    return False
                continue
            if sort not in self.sort_decl or sort not in self.sort_values:
                return False  # check_value decides (nothing to find or an open sort)
            if sort not in members:
                members[sort] = {v for v, of in self.value_sorts.items() if sort in of}
            if not members[sort].issuperset(column):
                return False
        return arity != 2 or not any(map(eq, map(itemgetter(0), rows),
                                         map(itemgetter(1), rows)))

    def check_value(self, v: str | int, sort: str, span: Span, where: str) -> bool:
        if sort == K.INT_SORT:
            if isinstance(v, int):
                return True
            self.err(D.SORT_MISMATCH, f"'{v}' is not an integer ({where} expects int here)", span)
            return False
        if sort not in self.sort_decl:
            return False  # reported at the declaration
        if isinstance(v, str) and v not in self.value_sorts and v not in self.abstract:
            self.err(D.UNDEFINED_VALUE, f"'{v}' is not a value of any sort", span,
                     hint=did_you_mean(v, self.sort_values.get(sort, ())))
            return False
        if sort not in self.sort_values:
            return True  # an open sort in a module checked on its own
        if sort in self.value_sorts.get(v, ()):
            return True
        self.err(D.SORT_MISMATCH, f"'{v}' is not a {sort} ({where} expects {sort} here)", span,
                 hint=f"'{v}' is a {', '.join(sorted(self.value_sorts[v]))}"
                 if v in self.value_sorts else None)
        return False

    # ------------------------------------------------------------------- 4. rules and dynamics
    def rules(self) -> tuple[list, list, list, list, list]:
        statics, defs, laws, execs, nevers = [], [], [], [], []
        heads_static: dict[str, list[A.Rule]] = defaultdict(list)
        for f, s in self.statements(A.Rule):
            head = s.head.pred.text
            if s.kind == "static":
                if head in self.relations:
                    heads_static[head].append(s)
                elif head in self.defined:
                    self.err(D.HEAD_NOT_RELATION, f"'{head}' is a defined fluent: define it with "
                             "'if', not ':-'", s.head.pred.span,
                             hint=f"write '{head}(...) if ...'.")
                    continue
                elif self.hierarchy and head == self.hierarchy.relation.text:
                    pass
                elif head in self.names:
                    self.err(D.HEAD_NOT_RELATION, f"'{head}' is a {self.names[head][0]} and cannot "
                             "be the head of a rule", s.head.pred.span)
                    self.rule_body(None, s.body, s.span, static=True, check_safety=False)
                    continue
                else:
                    self.undefined(s.head.pred, D.UNDEFINED_RELATION, "relation",
                                   [*self.relations, *self.defined])
                    self.rule_body(None, s.body, s.span, static=True, check_safety=False)
                    continue
                self.derived.add(head)
                rule = self.rule_body(s.head, s.body, s.span, static=True)
                if rule is not None:
                    statics.append(K.StaticRule(rule[0], rule[1], s.span))
            else:
                if head not in self.defined:
                    if head in self.relations:
                        self.err(D.HEAD_NOT_RELATION, f"'{head}' is a relation: derive it with "
                                 "':-', or declare it 'defined' to depend on the state",
                                 s.head.pred.span)
                    else:
                        self.undefined(s.head.pred, D.UNDEFINED_RELATION, "defined fluent",
                                       self.defined)
                    continue
                self.derived.add(head)
                rule = self.rule_body(s.head, s.body, s.span, static=False)
                if rule is not None:
                    defs.append(K.DefinedRule(rule[0], rule[1], s.span))
        for _, s in self.statements(A.Law):
            act = self.actions.get(s.action.text)
            if act is None:
                self.undefined(s.action, D.UNDEFINED_ACTION, "action", self.actions)
                continue
            var = self.variables.get(s.variable.text)
            if var is None:
                self.undefined(s.variable, D.UNDEFINED_VARIABLE, "state variable", self.variables)
                continue
            modifies = [m.text for m in act[1]]
            if modifies and s.variable.text not in modifies:
                self.err(D.LAW_WRONG_VARIABLE, f"action '{s.action.text}' modifies "
                         f"'{modifies[0]}', not '{s.variable.text}'", s.variable.span)
                continue
            head = A.Comparison("=", A.TName(s.variable), s.value, s.span)
            resolved = self.rule_body(head, s.body, s.span, static=False)
            if resolved is not None:
                value_lit = resolved[0]
                laws.append(K.CausalLaw(s.action.text, s.variable.text, value_lit.value,
                                        resolved[1], s.deterministic, s.span))
        for _, s in self.statements(A.Impossible):
            if s.action.text not in self.actions:
                self.undefined(s.action, D.UNDEFINED_ACTION, "action", self.actions)
                continue
            resolved = self.rule_body(None, s.body, s.span, static=False)
            if resolved is not None:
                execs.append(K.Executability(s.action.text, resolved[1], s.span))
        for _, s in self.statements(A.Never):
            resolved = self.rule_body(None, s.body, s.span, static=False)
            if resolved is not None:
                nevers.append(K.StateConstraint(resolved[1], s.span))
        self.stratified(statics, defs)
        return statics, defs, laws, execs, nevers

    def rule_body(self, head, body: tuple, span: Span, *, static: bool,
                  check_safety: bool = True):
        """Resolve and type one rule; returns (head, body) or None when it has errors."""
        before = len([d for d in self.diags if d.is_error])
        var_sorts: dict[str, list[tuple[str, Span]]] = defaultdict(list)
        resolved_body = [self.literal(lit, var_sorts, static) for lit in body]
        resolved_head = None
        if isinstance(head, A.Atom):
            resolved_head = self.atom(head, False, var_sorts, static, is_head=True)
        elif isinstance(head, A.Comparison):
            resolved_head = self.literal(head, var_sorts, static)
        self.variable_sorts(var_sorts)
        if any(x is None for x in resolved_body) or (head is not None and resolved_head is None):
            return None
        if check_safety:
            self.safety(resolved_head, resolved_body, span)
        after = len([d for d in self.diags if d.is_error])
        if after > before:
            return None
        return resolved_head, tuple(resolved_body)

    def literal(self, lit, var_sorts, static: bool):
        if isinstance(lit, A.Atom):
            return self.atom(lit, False, var_sorts, static)
        if isinstance(lit, A.NegLiteral):
            return self.atom(lit.atom, True, var_sorts, static)
        left = lit.left
        if isinstance(left, A.TName) and left.name.text in self.variables and \
                left.name.text not in self.value_sorts and lit.op in ("=", "!="):
            if static:
                self.err(D.FLUENT_IN_STATIC_RULE, f"a ':-' rule cannot read the state variable "
                         f"'{left.name.text}'", left.span,
                         hint="relations are static; use a defined fluent ('defined' + 'if')")
                return None
            var = self.variables[left.name.text]
            right, sort = lit.right, var.sort.text
            v = right.name.text if isinstance(right, A.TName) else \
                right.value if isinstance(right, A.TInt) else None
            if v is not None and (v in self.value_sorts or isinstance(v, int)) and \
                    sort in self.sort_values and sort not in self.value_sorts.get(v, ()):
                self.err(D.FLUENT_VALUE_SORT, f"'{var.name.text}' is a {sort}, and '{v}' is not "
                         f"a {sort}", right.span, hint=f"'{v}' is a "
                         f"{', '.join(sorted(self.value_sorts[v]))}" if v in self.value_sorts
                         else None)
                return None
            value = self.term(right, var_sorts, sort, f"'{var.name.text}'")
            if value is None:
                return None
            return K.FluentEq(var.name.text, value, lit.op == "!=", lit.span)
        if isinstance(left, A.TName) and not _is_var_name(left.name.text) and \
                left.name.text not in self.value_sorts and left.name.text not in self.abstract \
                and lit.op in ("=", "!="):
            self.undefined(left.name, D.UNDEFINED_VARIABLE, "state variable", self.variables)
            return None
        numeric = lit.op in ("<", "<=", ">", ">=")
        if numeric:  # a symbol on either side: one error, and no int sort for the other side
            for side in (lit.left, lit.right):
                if isinstance(side, A.TName) and (side.name.text in self.value_sorts or
                                                  side.name.text in self.abstract):
                    return self.term(side, var_sorts, K.INT_SORT, "a comparison")
        l = self.term(lit.left, var_sorts, K.INT_SORT if numeric else None, "a comparison")
        r = self.term(lit.right, var_sorts, K.INT_SORT if numeric else None, "a comparison")
        if l is None or r is None:
            return None
        return K.Compare(lit.op, l, r, lit.span)

    def atom(self, atom: A.Atom, negated: bool, var_sorts, static: bool, *, is_head=False):
        pred = atom.pred.text
        if pred in self.relations or (self.hierarchy and pred == self.hierarchy.relation.text):
            kind = "relation"
            if pred in self.relations:
                sorts = [n.text for n in self.relations[pred].sorts]
            else:
                sorts = [None, None]
        elif pred == K.INT_SORT:
            self.err(D.UNDEFINED_RELATION, "'int' is a built-in sort with no finite set of values "
                     "and cannot be used as a literal", atom.pred.span,
                     hint="a variable is an integer where it appears at an int position")
            return None
        elif pred in self.sort_decl:
            kind, sorts = "sort", [pred]
        elif pred in self.defined:
            if static:
                self.used.add(pred)  # read, wrongly: not also "never read"
                self.err(D.FLUENT_IN_STATIC_RULE, f"a ':-' rule cannot read the defined fluent "
                         f"'{pred}'", atom.pred.span,
                         hint="relations are static; make the head a defined fluent too")
                return None
            kind, sorts = "defined", [n.text for n in self.defined[pred].sorts]
        else:
            self.undefined(atom.pred, D.UNDEFINED_RELATION, "relation",
                           [*self.relations, *self.sort_decl, *self.defined])
            return None
        if not is_head:
            self.used.add(pred)
        if len(atom.args) != len(sorts):
            code = D.DEFINED_FLUENT_ARITY if kind == "defined" else D.ARITY
            self.err(code, f"'{pred}' takes {len(sorts)} argument"
                     f"{'s' if len(sorts) != 1 else ''}, not {len(atom.args)}", atom.span)
            return None
        args = []
        for t, sort in zip(atom.args, sorts):
            r = self.term(t, var_sorts, sort, f"'{pred}'")
            if r is None:
                return None
            args.append(r)
        return K.RelAtom(pred, tuple(args), negated, kind, atom.span)

    def term(self, t, var_sorts, sort: str | None, where: str):
        if isinstance(t, A.TInt):
            if sort is not None and sort != K.INT_SORT and sort in self.sort_values and \
                    sort not in self.value_sorts.get(t.value, ()):
                self.err(D.SORT_MISMATCH, f"{t.value} is not a {sort} ({where} expects {sort} "
                         "here)", t.span)
                return None
            return K.Const(t.value, t.span)
        if isinstance(t, A.TBin):
            if sort is not None and sort != K.INT_SORT:
                # before the operands: their variables are not ints because of this mistake
                self.err(D.ARITHMETIC_ON_SYMBOL, f"arithmetic gives an integer, but {where} "
                         f"expects {sort} here", t.span)
                return None
            l = self.term(t.left, var_sorts, K.INT_SORT, "arithmetic")
            r = self.term(t.right, var_sorts, K.INT_SORT, "arithmetic")
            if l is None or r is None:
                return None
            return K.BinTerm(t.op, l, r, t.span)
        text = t.name.text
        if text in self.value_sorts or text in self.abstract:
            if sort == K.INT_SORT:
                self.err(D.ARITHMETIC_ON_SYMBOL, f"'{text}' is a name, but {where} needs an "
                         "integer here", t.span)
                return None
            if sort is not None and not self.check_value(text, sort, t.span, where):
                return None
            return K.Const(text, t.span)
        if _is_var_name(text):
            if sort is not None:
                var_sorts[text].append((sort, t.span))
            return K.Var(text, t.span)
        hint = did_you_mean(text, [*self.value_sorts, *self.abstract])
        if text in self.variables:
            hint = f"'{text}' is a state variable: compare it with '{text} = X'"
        self.err(D.UNDEFINED_VALUE, f"'{text}' is not a value of any sort", t.span, hint=hint)
        return None

    def variable_sorts(self, var_sorts: dict[str, list[tuple[str, Span]]]) -> None:
        for var, uses in var_sorts.items():
            first_sort, first_span = uses[0]
            for sort, span in uses[1:]:
                if sort == first_sort or not self.sorts_disjoint(first_sort, sort):
                    continue
                self.err(D.VARIABLE_SORT_CONFLICT, f"variable '{var}' is {_a(first_sort)} here "
                         f"and {_a(sort)} here; no value is both", span,
                         notes=[Note(f"used as a {first_sort} here", first_span)])
                break

    def sorts_disjoint(self, a: str, b: str) -> bool:
        if K.INT_SORT in (a, b):
            other = b if a == K.INT_SORT else a
            vals = self.sort_values.get(other)
            return vals is not None and not any(isinstance(v, int) for v in vals)
        va, vb = self.sort_values.get(a), self.sort_values.get(b)
        if va is None or vb is None:
            return False
        return not set(va) & set(vb)

    def safety(self, head, body, span: Span) -> None:
        bound: set[str] = set()
        changed = True
        while changed:
            changed = False
            for lit in body:
                new: set[str] = set()
                if isinstance(lit, K.RelAtom) and not lit.negated:
                    for a in lit.args:
                        if isinstance(a, K.Var):
                            new.add(a.name)
                elif isinstance(lit, K.FluentEq) and not lit.negated:
                    new |= _term_vars_if_bindable(lit.value, bound)
                elif isinstance(lit, K.Compare) and lit.op == "=":
                    if isinstance(lit.left, K.Var) and _vars(lit.right) <= bound:
                        new.add(lit.left.name)
                    if isinstance(lit.right, K.Var) and _vars(lit.left) <= bound:
                        new.add(lit.right.name)
                if new - bound:
                    bound |= new
                    changed = True
        occurrences: list[K.Var] = []
        for lit in ([head] if head is not None else []) + list(body):
            occurrences.extend(_var_nodes(lit))
        reported: set[str] = set()
        for v in occurrences:
            if v.name not in bound and v.name not in reported:
                reported.add(v.name)
                self.err(D.UNSAFE_VARIABLE, f"variable '{v.name}' is not bound by any positive "
                         "literal of the rule", v.span,
                         hint="add a literal that gives it a value, e.g. a relation or a sort "
                         f"atom such as cell({v.name})")

    def stratified(self, statics: list[K.StaticRule], defs: list[K.DefinedRule]) -> None:
        edges: dict[str, set[tuple[str, bool]]] = defaultdict(set)
        spans: dict[str, Span] = {}
        for r in [*statics, *defs]:
            spans.setdefault(r.head.pred, r.span)
            for lit in r.body:
                if isinstance(lit, K.RelAtom) and lit.kind != "sort":
                    edges[r.head.pred].add((lit.pred, lit.negated))
        # a negative edge p -> q with q reaching p is a cycle through negation
        for p, outs in edges.items():
            for q, neg in outs:
                if neg and _reaches(edges, q, p):
                    self.err(D.NEGATED_FLUENT_UNSAFE, f"'{p}' depends on 'not {q}', and '{q}' "
                             f"depends on '{p}': the rules are not stratified", spans[p])
                    return

    # ------------------------------------------------------------------------------ 5. tables
    def tables(self) -> tuple[dict, dict]:
        out: dict[str, dict[str, list]] = {"transition": defaultdict(list),
                                           "observation": defaultdict(list)}
        first: dict[tuple[str, str, object], Span] = {}
        for f, s in self.statements(A.TableStmt):
            for act_name in s.actions:
                if act_name.text not in self.actions:
                    self.undefined(act_name, D.UNDEFINED_ACTION, "action", self.actions)
            acts = [a.text for a in s.actions if a.text in self.actions]
            self.written[s.kind].update(acts)  # even where an entry has an error
            for entry in s.entries:
                p = self.prob(f, entry.expr)
                if p is not None:
                    if p < 0 or p > 1:
                        self.out_of_range(p, entry.expr, f)
                        p = None
                    elif p == 0:
                        self.err(D.ZERO_PROBABILITY, "this entry has probability 0 and no effect",
                                 entry.expr.span)
                for act in acts:
                    e = self.entry(s.kind, act, entry, p)
                    if e is None:
                        continue
                    key = (s.kind, act, e.relation if isinstance(e, K.RelationEntry)
                           else (e.source, e.target))
                    if key in first:
                        self.err(D.DUPLICATE_ENTRY, f"this {s.kind} entry for '{act}' is given "
                                 "twice; the probabilities add up", entry.span,
                                 notes=[Note("first given here", first[key])])
                    first.setdefault(key, entry.span)
                    out[s.kind][act].append(e)
        for kind, table in out.items():
            for act, entries in table.items():
                rel_sum = sum(e.probability for e in entries if isinstance(e, K.RelationEntry))
                if rel_sum > 1 + _EPS:
                    last = [e for e in entries if isinstance(e, K.RelationEntry)][-1]
                    self.err(D.TABLE_EXCEEDS_ONE, f"the {kind} entries of '{act}' already sum to "
                             f"{rel_sum:g}, more than 1", last.span,
                             hint="the entries of one action are shares of one distribution")
                per_source: dict[object, float] = defaultdict(float)
                for e in entries:
                    if isinstance(e, K.ValueEntry):
                        per_source[e.source] += e.probability
                        if per_source[e.source] > 1 + _EPS:
                            self.err(D.TABLE_EXCEEDS_ONE, f"the {kind} entries of '{act}' from "
                                     f"'{e.source}' sum to {per_source[e.source]:g}, more than 1",
                                     e.span)
                            per_source[e.source] = float("-inf")
        return dict(out["transition"]), dict(out["observation"])

    def out_of_range(self, p: float, expr: A.Expr, f: A.File) -> None:
        if f.path == self.root.path:
            self.err(D.PROBABILITY_RANGE, f"probability {p:g} is outside [0, 1]", expr.span)
            return
        # a module's entry: what makes it wrong is the world's import argument, if it sets one
        # of the entry's names; one diagnostic per argument (or import), not one per entry
        where = self.in_root(expr.span)
        names = {n.text for n in names_in(expr)}
        for e in self.loaded.edges:
            if e.importer == self.root.path and e.node.target_span == where:
                for arg in e.node.args:
                    if arg.name.text in names:
                        where = arg.expr.span
                        break
        if (D.PROBABILITY_RANGE, where) in self.range_reported:
            return
        self.range_reported.add((D.PROBABILITY_RANGE, where))
        module = f.header.name.text if f.header else f.path
        self.err(D.PROBABILITY_RANGE, f"this makes a probability of '{module}' {p:g}, outside "
                 "[0, 1]", where,
                 notes=[Note("the probability", expr.span)])

    def entry(self, kind: str, act: str, entry: A.Entry, p: float | None):
        modifies = self.actions[act][1]
        if len(modifies) != 1 or modifies[0].text not in self.variables:
            return None  # reported with the action
        var = self.variables[modifies[0].text]
        target_sort = var.sort.text
        if kind == "observation":
            obs = self.obs.get(var.name.text)
            if obs is None:
                return None  # reported with the variable
            target_sort = obs.sort.text
        if isinstance(entry, A.RelationEntry):
            rel = entry.relation.text
            if rel not in self.relations:
                self.undefined(entry.relation, D.UNDEFINED_RELATION, "relation", self.relations)
                return None
            self.used.add(rel)
            sorts = tuple(n.text for n in self.relations[rel].sorts)
            want = (var.sort.text, target_sort)
            if any(x != K.INT_SORT and x not in self.sort_decl for x in (*sorts, *want)):
                return None  # an undeclared sort, reported at its declaration
            if sorts != want:
                code = D.TRANSITION_RELATION_SORTS if kind == "transition" \
                    else D.OBSERVATION_RELATION_SORTS
                self.err(code, f"'{rel}' is over ({', '.join(sorts)}), but the {kind}s of "
                         f"'{act}' need a relation over ({', '.join(want)})", entry.relation.span,
                         notes=[Note(f"'{rel}' is declared here", self.relations[rel].span)])
                return None
            return None if p is None else K.RelationEntry(rel, p, entry.span)
        ok = True
        values = []
        for c, sort in ((entry.source, var.sort.text), (entry.target, target_sort)):
            v = c.name.text if isinstance(c, A.ConstName) else c.value
            values.append(v)
            if isinstance(v, str) and v not in self.value_sorts:
                self.err(D.UNDEFINED_VALUE, f"'{v}' is not a value of any sort", c.span,
                         hint=did_you_mean(v, self.sort_values.get(sort, ())))
                ok = False
            elif sort in self.sort_values and sort not in self.value_sorts.get(v, ()):
                self.err(D.ENTRY_VALUE_SORT, f"'{v}' is not a {sort}: the {kind}s of '{act}' "
                         f"go {'from' if c is entry.source else 'to'} {sort} values", c.span)
                ok = False
        if not ok or p is None:
            return None
        return K.ValueEntry(values[0], values[1], p, entry.span)

    # -------------------------------------------------------------- 6. actions and variables
    def actions_and_variables(self, transitions: dict, observations: dict) -> dict[str, K.Action]:
        out: dict[str, K.Action] = {}
        modified: set[str] = set()
        for name, (n, modifies) in self.actions.items():
            if not modifies:
                self.err(D.ACTION_MODIFIES_NOTHING, f"action '{name}' modifies no state variable",
                         n.span, hint=f"write 'action {name} modifies VARIABLE;'")
                continue
            if len(modifies) > 1:
                self.err(D.ACTION_MODIFIES_SEVERAL, f"action '{name}' modifies "
                         f"{len(modifies)} variables; each action modifies exactly one",
                         modifies[1].span, hint="split it into one action per variable")
                continue
            m = modifies[0]
            if m.text not in self.variables:
                self.undefined(m, D.UNDEFINED_VARIABLE, "state variable", self.variables)
                continue
            modified.add(m.text)
            out[name] = K.Action(name, m.text, n.span)
            has_obs = m.text in self.obs
            transitions_written = name in self.written["transition"]
            observations_written = name in self.written["observation"]
            if self.kind == "world" or transitions_written or observations_written:
                if not transitions_written:
                    self.err(D.ACTION_WITHOUT_TRANSITIONS, f"action '{name}' has no transition "
                             "entries", n.span, hint=f"add 'transition {name}: RELATION = p;'")
                if not observations_written and has_obs:
                    self.err(D.ACTION_WITHOUT_OBSERVATIONS, f"action '{name}' has no observation "
                             "entries", n.span, hint=f"add 'observation {name}: RELATION = p;'")
        for name, decl in self.variables.items():
            if name not in modified and not any(  # an action listing it, even wrongly
                    any(m.text == name for m in mods) for _, mods in self.actions.values()):
                self.err(D.VARIABLE_UNMODIFIED, f"no action modifies state variable '{name}'",
                         decl.name.span)
            if name not in self.obs:
                self.err(D.VARIABLE_WITHOUT_OBSERVATIONS, f"state variable '{name}' has no "
                         "observation set", decl.name.span, hint=f"add 'obs {name} : SORT;'")
        if self.kind == "world" and not self.actions and self.root.statements:
            self.err(D.NO_ACTIONS, "this world declares no actions (import a module?)",
                     self.root.header.span if self.root.header else self.root.span)
        if self.kind == "world":
            reported: set[str] = set()  # one diagnostic per sort, however many uses it has
            for name, decl in self.variables.items():
                for sort_name in (decl.sort, self.obs[name].sort if name in self.obs else None):
                    if sort_name is None or sort_name.text == K.INT_SORT:
                        continue
                    if sort_name.text in self.sort_decl and sort_name.text not in \
                            self.sort_values and sort_name.text not in reported:
                        reported.add(sort_name.text)
                        where = self.in_root(sort_name.span)
                        self.err(D.SORT_WITHOUT_VALUES, f"sort '{sort_name.text}' has no values",
                                 where, hint=f"the world gives them: 'values {sort_name.text} = "
                                 "...;'", notes=[] if where is sort_name.span else
                                 [Note(f"'{name}' is over '{sort_name.text}' here", sort_name.span)])
        return out

    def in_root(self, span: Span) -> Span:
        """``span`` if it is in the root file, else the root's import that brings its file in
        (what the world's author must fix is in the world, not in a library module)."""
        if span.path == self.root.path:
            return span
        importer_of = {}
        for e in self.loaded.edges:
            importer_of.setdefault(e.target, e)
        path, seen = span.path, set()
        while path in importer_of and path not in seen:
            seen.add(path)
            e = importer_of[path]
            if e.importer == self.root.path:
                return e.node.target_span
            path = e.importer
        return self.root.header.span if self.root.header else span

    # --------------------------------------------------------------------------- 7. hierarchy
    def check_hierarchy(self) -> K.Hierarchy | None:
        h = self.hierarchy
        if h is None:
            if self.kind == "world" and self.variables:
                self.err(D.NO_HIERARCHY, "this world has no hierarchical function; only a flat "
                         "POMDP can be built", self.root.header.span if self.root.header
                         else self.root.span, hint="add 'hierarchy VARIABLE by RELATION;'")
            return None
        var = self.variables.get(h.variable.text)
        if var is None:
            self.undefined(h.variable, D.HIERARCHY_UNKNOWN_VARIABLE, "state variable",
                           self.variables)
            return None
        rel = h.relation.text
        if rel in self.derived:
            # derived by rules: checked after grounding (docs/language.md)
            return K.Hierarchy(var.name.text, rel, tuple(self.abstract), None, h.span)
        concrete = self.sort_values.get(var.sort.text)
        if concrete is None:
            return K.Hierarchy(var.name.text, rel, tuple(self.abstract), None, h.span)
        parent, diags, rejected = check_tree(var.name.text, rel, concrete, self.abstract,
                                             self.facts.get(rel, []), self.value_span, h.span,
                                             self.hier_rejected)
        self.diags.extend(diags)
        self.hier_rejected |= rejected
        return K.Hierarchy(var.name.text, rel, tuple(self.abstract), parent, h.span)

    # ------------------------------------------------------------------------------ 8. unused
    def unused(self) -> None:
        hier_rel = self.hierarchy.relation.text if self.hierarchy else None
        for name, decl in self.relations.items():
            if name not in self.used and name != hier_rel:
                self.err(D.UNUSED_RELATION, f"relation '{name}' is never used", decl.name.span)
        for name, decl in self.sort_decl.items():
            if name not in self.used:
                self.err(D.UNUSED_SORT, f"sort '{name}' is never used", decl.name.span)
        for name, decl in self.defined.items():
            if name not in self.derived:
                self.err(D.UNDEFINED_DEFINED_FLUENT, f"no rule defines '{name}'; it is always "
                         "false", decl.name.span)
            elif name not in self.used:
                self.err(D.UNUSED_DEFINED_FLUENT, f"defined fluent '{name}' is never read",
                         decl.name.span)
        for key, span in self.param_spans.items():
            if key not in self.used_params:
                self.err(D.UNUSED_PARAMETER, f"'{key[1]}' is never used", span)

    # ------------------------------------------------------------------ syntax-error recovery
    def without_cascades(self) -> list[Diagnostic]:
        """The diagnostics less those a syntax error or a lost import may have caused.

        The parser drops a statement with a syntax error, so what it declared is unknown:
        "X is missing" diagnostics (no values, no parent, never used, ...) are dropped when any
        file has a syntax error, and "X is not declared" ones when X is written in a dropped
        statement. An import that cannot be found or read may declare anything: both kinds are
        dropped. Everything else still stands.
        """
        syntax = [d for d in self.diags if d.code in _SYNTAX_CODES]
        lost_import = any(d.code in (D.UNKNOWN_IMPORT, D.UNREADABLE) for d in self.diags)
        if not syntax and not lost_import:
            return self.diags
        maybe_declared: set[str] = set()
        for d in syntax:
            text = self.loaded.texts.get(d.span.path)
            if text is not None:
                maybe_declared |= _names_in_statement(text, d.span.start)
        out = []
        for d in self.diags:
            if d.code in _ABSENCE_CODES:
                continue
            if d.code in _UNDEFINED_CODES:
                if lost_import:  # the module that was not found may declare it
                    continue
                m = re.search(r"'([^']+)'", d.message)
                if m and m.group(1) in maybe_declared:
                    continue
            out.append(d)
        return out

    # -------------------------------------------------------------------------------- driver
    def run(self) -> CheckResult:
        self.declarations()
        self.parameters()
        self.pairs()
        statics, defs, laws, execs, nevers = self.rules()
        transitions, observations = self.tables()
        actions = self.actions_and_variables(transitions, observations)
        hierarchy = self.check_hierarchy()
        self.unused()
        if not any(f.statements for f in self.loaded.files[:1]):
            self.err(D.EMPTY_FILE, "this file declares nothing", self.root.span)
        diags = tuple(sorted(set(self.without_cascades()), key=Diagnostic.sort_key))
        if any(d.is_error for d in diags):
            return CheckResult(None, diags)
        kb = K.KB(
            name=self.root.header.name.text if self.root.header else _stem(self.root.path),
            kind=self.kind, path=self.root.path,
            sorts={n: K.Sort(n, tuple(self.sort_values[n]) if n in self.sort_values else None,
                             d.name.span) for n, d in self.sort_decl.items()},
            variables={n: K.Variable(n, d.sort.text, self.obs[n].sort.text if n in self.obs
                                     else None, d.name.span) for n, d in self.variables.items()},
            actions=actions,
            relations={n: K.Relation(n, tuple(s.text for s in d.sorts),
                                     tuple(v for v, _ in self.facts.get(n, [])), d.name.span,
                                     n in self.derived) for n, d in self.relations.items()},
            defined={n: K.DefinedFluent(n, tuple(s.text for s in d.sorts), d.name.span)
                     for n, d in self.defined.items()},
            rules=tuple(statics), definitions=tuple(defs), laws=tuple(laws),
            executability=tuple(execs), constraints=tuple(nevers),
            transitions={a: tuple(e) for a, e in transitions.items()},
            observations={a: tuple(e) for a, e in observations.items()},
            hierarchy=hierarchy,
            renormalize=frozenset(s.what for _, s in self.statements(A.Renormalize)),
            sources=tuple(f.path for f in self.loaded.files),
        )
        return CheckResult(kb, diags)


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


def _a(noun: str) -> str:
    return ("an " if noun[:1] in "aeiou" else "a ") + noun



def check_tree(variable: str, rel: str, concrete, abstract: dict[str, Span],
               facts: list[tuple[tuple, Span]], value_span: dict, default_span: Span,
               rejected: set | None = None) -> tuple[dict[str, str], list[Diagnostic], set]:
    """The hierarchy pairs ``facts`` (child, parent) over the variable's ``concrete`` values and
    the ``abstract`` ones must form a balanced tree: returns the parent map, the diagnostics,
    and the values a rejected pair named (the checker skips follow-on errors about them).
    Used by the checker for explicit pairs and after grounding for pairs rules derive."""
    out: list[Diagnostic] = []
    rejected = set(rejected or ())

    def err(code, message, span, *, notes=(), hint=None):
        out.append(Diagnostic.make(code, message, span, notes=tuple(notes), hint=hint))

    concrete_set = set(concrete)
    parent: dict[str, str] = {}
    parent_span: dict[str, Span] = {}
    children: dict[str, int] = defaultdict(int)
    for (child, par), span in facts:
        bad = False
        for v in (child, par):
            if v not in concrete_set and v not in abstract:
                err(D.HIERARCHY_UNKNOWN_VALUE, f"'{v}' is neither a value of "
                         f"'{variable}' nor an abstract value", span,
                         hint=did_you_mean(str(v), [*concrete_set, *abstract]))
                bad = True
        if bad:
            rejected.update((child, par))
            continue
        if par in concrete_set:
            err(D.HIERARCHY_CONCRETE_PARENT, f"'{par}' is a concrete value; only abstract "
                     "values can be parents", span)
            rejected.add(child)
            continue
        if child in parent:
            if parent[child] != par:
                err(D.HIERARCHY_TWO_PARENTS, f"'{child}' has two parents, "
                         f"'{parent[child]}' and '{par}'", span,
                         notes=[Note("the first parent is given here", parent_span[child])])
            continue
        parent[child] = par
        parent_span[child] = span
        children[par] += 1
    for v in concrete:
        if v not in parent and v not in rejected:
            err(D.HIERARCHY_ORPHAN, f"value '{v}' of '{variable}' has no parent in "
                     f"'{rel}'", value_span.get(v, default_span))
    for a, span in abstract.items():
        if children[a] == 0 and a not in rejected:
            err(D.HIERARCHY_UNUSED_ABSTRACT, f"abstract value '{a}' has no children",
                     span)
    # cycles
    state: dict[str, int] = {}
    for start in parent:
        path: list[str] = []
        node = start
        while node in parent and state.get(node, 0) == 0:
            state[node] = 1
            path.append(node)
            node = parent[node]
        if state.get(node) == 1 and node in path:
            cycle = path[path.index(node):]
            err(D.HIERARCHY_CYCLE, "hierarchy pairs form a cycle: "
                     + " -> ".join(map(str, cycle + [node])), parent_span[node])
        for n in path:
            state[n] = 2
    if not any(d.is_error for d in out) and not rejected:
        depths = {}
        for v in concrete:
            d, node = 0, v
            while node in parent:
                node = parent[node]
                d += 1
            depths[v] = d
        if len(set(depths.values())) > 1:
            common = max(set(depths.values()), key=list(depths.values()).count)
            for v, d in depths.items():
                if d != common:
                    err(D.HIERARCHY_UNBALANCED, f"'{v}' is {d} level{'s' if d != 1 else ''} below the top, "
                             f"but most values are {common}", parent_span[v])
                    break
    return parent, out, rejected


def _stem(path: str) -> str:
    from pathlib import Path
    return Path(path).stem


def _fmt(values: tuple) -> str:
    return "(" + ", ".join(map(str, values)) + ")"


def _vars(t) -> set[str]:
    if isinstance(t, K.Var):
        return {t.name}
    if isinstance(t, K.BinTerm):
        return _vars(t.left) | _vars(t.right)
    return set()


def _term_vars_if_bindable(t, bound: set[str]) -> set[str]:
    return {t.name} if isinstance(t, K.Var) else set()


def _var_nodes(lit) -> list[K.Var]:
    def walk(t):
        if isinstance(t, K.Var):
            yield t
        elif isinstance(t, K.BinTerm):
            yield from walk(t.left)
            yield from walk(t.right)
    out: list[K.Var] = []
    if isinstance(lit, K.RelAtom):
        for a in lit.args:
            out.extend(walk(a))
    elif isinstance(lit, K.FluentEq):
        out.extend(walk(lit.value))
    elif isinstance(lit, K.Compare):
        out.extend(walk(lit.left))
        out.extend(walk(lit.right))
    return out


def _reaches(edges: dict[str, set[tuple[str, bool]]], src: str, dst: str) -> bool:
    seen, stack = set(), [src]
    while stack:
        n = stack.pop()
        if n == dst:
            return True
        if n in seen:
            continue
        seen.add(n)
        stack.extend(q for q, _ in edges.get(n, ()))
    return False


def check_loaded(loaded: Loaded) -> CheckResult:
    return _Checker(loaded).run()
