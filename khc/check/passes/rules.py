"""Pass 4, rules and safety: static rules, defined-fluent rules, causal laws, executability
conditions and state constraints. Names resolve (a declared value wins over a capitalised
variable), predicates and arities are checked, terms get sorts (a rule variable used at two
disjoint sorts is an error), every variable is bound by a positive literal (safety), and the
rules are stratified (no cycle through negation).

Reads: ``names``, ``relations``, ``defined``, ``variables``, ``actions``, ``hierarchy``,
``sort_decl``, ``sort_values``, ``value_sorts``, ``abstract``. Writes: ``derived``,
``statics``, ``definitions``, ``laws``, ``executability``, ``constraints``; ``used`` (the
relations, sorts and defined fluents rule bodies read); diagnostics.
"""

from __future__ import annotations

from collections import defaultdict

from khc import diagnostics as D
from khc import kb as K
from khc.check.context import Context
from khc.diagnostics import Note, Span, did_you_mean
from khc.syntax import ast as A


def rules(ctx: Context) -> None:
    """Resolve and type every rule, causal law, executability condition and state constraint,
    then check the rules are stratified.

    Example: ``go_up(X, Y) :- is_above(Y, X).`` adds a :class:`khc.kb.StaticRule` to
    ``ctx.statics`` and ``"go_up"`` to ``ctx.derived``.
    """
    statics, defs = ctx.statics, ctx.definitions
    laws, execs, nevers = ctx.laws, ctx.executability, ctx.constraints
    heads_static: dict[str, list[A.Rule]] = defaultdict(list)
    for f, s in ctx.statements(A.Rule):
        head = s.head.pred.text
        if s.kind == "static":
            if head in ctx.relations:
                heads_static[head].append(s)
            elif head in ctx.defined:
                ctx.err(D.HEAD_NOT_RELATION, f"'{head}' is a defined fluent: define it with "
                         "'if', not ':-'", s.head.pred.span,
                         hint=f"write '{head}(...) if ...'.")
                continue
            elif ctx.hierarchy and head == ctx.hierarchy.relation.text:
                pass
            elif head in ctx.names:
                ctx.err(D.HEAD_NOT_RELATION, f"'{head}' is a {ctx.names[head][0]} and cannot "
                         "be the head of a rule", s.head.pred.span)
                _rule_body(ctx, None, s.body, s.span, static=True, check_safety=False)
                continue
            else:
                ctx.undefined(s.head.pred, D.UNDEFINED_RELATION, "relation",
                               [*ctx.relations, *ctx.defined])
                _rule_body(ctx, None, s.body, s.span, static=True, check_safety=False)
                continue
            ctx.derived.add(head)
            rule = _rule_body(ctx, s.head, s.body, s.span, static=True)
            if rule is not None:
                statics.append(K.StaticRule(rule[0], rule[1], s.span))
        else:
            if head not in ctx.defined:
                if head in ctx.relations:
                    ctx.err(D.HEAD_NOT_RELATION, f"'{head}' is a relation: derive it with "
                             "':-', or declare it 'defined' to depend on the state",
                             s.head.pred.span)
                else:
                    ctx.undefined(s.head.pred, D.UNDEFINED_RELATION, "defined fluent",
                                   ctx.defined)
                continue
            ctx.derived.add(head)
            rule = _rule_body(ctx, s.head, s.body, s.span, static=False)
            if rule is not None:
                defs.append(K.DefinedRule(rule[0], rule[1], s.span))
    for _, s in ctx.statements(A.Law):
        act = ctx.actions.get(s.action.text)
        if act is None:
            ctx.undefined(s.action, D.UNDEFINED_ACTION, "action", ctx.actions)
            continue
        var = ctx.variables.get(s.variable.text)
        if var is None:
            ctx.undefined(s.variable, D.UNDEFINED_VARIABLE, "state variable", ctx.variables)
            continue
        modifies = [m.text for m in act[1]]
        if modifies and s.variable.text not in modifies:
            ctx.err(D.LAW_WRONG_VARIABLE, f"action '{s.action.text}' modifies "
                     f"'{modifies[0]}', not '{s.variable.text}'", s.variable.span)
            continue
        head = A.Comparison("=", A.TName(s.variable), s.value, s.span)
        resolved = _rule_body(ctx, head, s.body, s.span, static=False)
        if resolved is not None:
            value_lit = resolved[0]
            laws.append(K.CausalLaw(s.action.text, s.variable.text, value_lit.value,
                                    resolved[1], s.deterministic, s.span))
    for _, s in ctx.statements(A.Impossible):
        if s.action.text not in ctx.actions:
            ctx.undefined(s.action, D.UNDEFINED_ACTION, "action", ctx.actions)
            continue
        resolved = _rule_body(ctx, None, s.body, s.span, static=False)
        if resolved is not None:
            execs.append(K.Executability(s.action.text, resolved[1], s.span))
    for _, s in ctx.statements(A.Never):
        resolved = _rule_body(ctx, None, s.body, s.span, static=False)
        if resolved is not None:
            nevers.append(K.StateConstraint(resolved[1], s.span))
    _stratified(ctx, statics, defs)

def _rule_body(ctx: Context, head, body: tuple, span: Span, *, static: bool,
              check_safety: bool = True):
    """Resolve and type one rule; returns (head, body) or None when it has errors."""
    before = len([d for d in ctx.diags if d.is_error])
    var_sorts: dict[str, list[tuple[str, Span]]] = defaultdict(list)
    resolved_body = [_literal(ctx, lit, var_sorts, static) for lit in body]
    resolved_head = None
    if isinstance(head, A.Atom):
        resolved_head = _atom(ctx, head, False, var_sorts, static, is_head=True)
    elif isinstance(head, A.Comparison):
        resolved_head = _literal(ctx, head, var_sorts, static)
    _variable_sorts(ctx, var_sorts)
    if any(x is None for x in resolved_body) or (head is not None and resolved_head is None):
        return None
    if check_safety:
        _safety(ctx, resolved_head, resolved_body, span)
    after = len([d for d in ctx.diags if d.is_error])
    if after > before:
        return None
    return resolved_head, tuple(resolved_body)

def _literal(ctx: Context, lit, var_sorts, static: bool):
    if isinstance(lit, A.Atom):
        return _atom(ctx, lit, False, var_sorts, static)
    if isinstance(lit, A.NegLiteral):
        return _atom(ctx, lit.atom, True, var_sorts, static)
    left = lit.left
    if isinstance(left, A.TName) and left.name.text in ctx.variables and \
            left.name.text not in ctx.value_sorts and lit.op in ("=", "!="):
        if static:
            ctx.err(D.FLUENT_IN_STATIC_RULE, f"a ':-' rule cannot read the state variable "
                     f"'{left.name.text}'", left.span,
                     hint="relations are static; use a defined fluent ('defined' + 'if')")
            return None
        var = ctx.variables[left.name.text]
        right, sort = lit.right, var.sort.text
        v = right.name.text if isinstance(right, A.TName) else \
            right.value if isinstance(right, A.TInt) else None
        if v is not None and (v in ctx.value_sorts or isinstance(v, int)) and \
                sort in ctx.sort_values and sort not in ctx.value_sorts.get(v, ()):
            ctx.err(D.FLUENT_VALUE_SORT, f"'{var.name.text}' is a {sort}, and '{v}' is not "
                     f"a {sort}", right.span, hint=f"'{v}' is a "
                     f"{', '.join(sorted(ctx.value_sorts[v]))}" if v in ctx.value_sorts
                     else None)
            return None
        value = _term(ctx, right, var_sorts, sort, f"'{var.name.text}'")
        if value is None:
            return None
        return K.FluentEq(var.name.text, value, lit.op == "!=", lit.span)
    if isinstance(left, A.TName) and not _is_var_name(left.name.text) and \
            left.name.text not in ctx.value_sorts and left.name.text not in ctx.abstract \
            and lit.op in ("=", "!="):
        ctx.undefined(left.name, D.UNDEFINED_VARIABLE, "state variable", ctx.variables)
        return None
    numeric = lit.op in ("<", "<=", ">", ">=")
    if numeric:  # a symbol on either side: one error, and no int sort for the other side
        for side in (lit.left, lit.right):
            if isinstance(side, A.TName) and (side.name.text in ctx.value_sorts or
                                              side.name.text in ctx.abstract):
                return _term(ctx, side, var_sorts, K.INT_SORT, "a comparison")
    l = _term(ctx, lit.left, var_sorts, K.INT_SORT if numeric else None, "a comparison")
    r = _term(ctx, lit.right, var_sorts, K.INT_SORT if numeric else None, "a comparison")
    if l is None or r is None:
        return None
    return K.Compare(lit.op, l, r, lit.span)

def _atom(ctx: Context, atom: A.Atom, negated: bool, var_sorts, static: bool, *, is_head=False):
    pred = atom.pred.text
    if pred in ctx.relations or (ctx.hierarchy and pred == ctx.hierarchy.relation.text):
        kind = "relation"
        if pred in ctx.relations:
            sorts = [n.text for n in ctx.relations[pred].sorts]
        else:
            sorts = [None, None]
    elif pred == K.INT_SORT:
        ctx.err(D.UNDEFINED_RELATION, "'int' is a built-in sort with no finite set of values "
                 "and cannot be used as a literal", atom.pred.span,
                 hint="a variable is an integer where it appears at an int position")
        return None
    elif pred in ctx.sort_decl:
        kind, sorts = "sort", [pred]
    elif pred in ctx.defined:
        if static:
            ctx.used.add(pred)  # read, wrongly: not also "never read"
            ctx.err(D.FLUENT_IN_STATIC_RULE, f"a ':-' rule cannot read the defined fluent "
                     f"'{pred}'", atom.pred.span,
                     hint="relations are static; make the head a defined fluent too")
            return None
        kind, sorts = "defined", [n.text for n in ctx.defined[pred].sorts]
    else:
        ctx.undefined(atom.pred, D.UNDEFINED_RELATION, "relation",
                       [*ctx.relations, *ctx.sort_decl, *ctx.defined])
        return None
    if not is_head:
        ctx.used.add(pred)
    if len(atom.args) != len(sorts):
        code = D.DEFINED_FLUENT_ARITY if kind == "defined" else D.ARITY
        ctx.err(code, f"'{pred}' takes {len(sorts)} argument"
                 f"{'s' if len(sorts) != 1 else ''}, not {len(atom.args)}", atom.span)
        return None
    args = []
    for t, sort in zip(atom.args, sorts):
        r = _term(ctx, t, var_sorts, sort, f"'{pred}'")
        if r is None:
            return None
        args.append(r)
    return K.RelAtom(pred, tuple(args), negated, kind, atom.span)

def _term(ctx: Context, t, var_sorts, sort: str | None, where: str):
    if isinstance(t, A.TInt):
        if sort is not None and sort != K.INT_SORT and sort in ctx.sort_values and \
                sort not in ctx.value_sorts.get(t.value, ()):
            ctx.err(D.SORT_MISMATCH, f"{t.value} is not a {sort} ({where} expects {sort} "
                     "here)", t.span)
            return None
        return K.Const(t.value, t.span)
    if isinstance(t, A.TBin):
        if sort is not None and sort != K.INT_SORT:
            # before the operands: their variables are not ints because of this mistake
            ctx.err(D.ARITHMETIC_ON_SYMBOL, f"arithmetic gives an integer, but {where} "
                     f"expects {sort} here", t.span)
            return None
        l = _term(ctx, t.left, var_sorts, K.INT_SORT, "arithmetic")
        r = _term(ctx, t.right, var_sorts, K.INT_SORT, "arithmetic")
        if l is None or r is None:
            return None
        return K.BinTerm(t.op, l, r, t.span)
    text = t.name.text
    if text in ctx.value_sorts or text in ctx.abstract:
        if sort == K.INT_SORT:
            ctx.err(D.ARITHMETIC_ON_SYMBOL, f"'{text}' is a name, but {where} needs an "
                     "integer here", t.span)
            return None
        if sort is not None and not ctx.check_value(text, sort, t.span, where):
            return None
        return K.Const(text, t.span)
    if _is_var_name(text):
        if sort is not None:
            var_sorts[text].append((sort, t.span))
        return K.Var(text, t.span)
    hint = did_you_mean(text, [*ctx.value_sorts, *ctx.abstract])
    if text in ctx.variables:
        hint = f"'{text}' is a state variable: compare it with '{text} = X'"
    ctx.err(D.UNDEFINED_VALUE, f"'{text}' is not a value of any sort", t.span, hint=hint)
    return None

def _variable_sorts(ctx: Context, var_sorts: dict[str, list[tuple[str, Span]]]) -> None:
    for var, uses in var_sorts.items():
        first_sort, first_span = uses[0]
        for sort, span in uses[1:]:
            if sort == first_sort or not _sorts_disjoint(ctx, first_sort, sort):
                continue
            ctx.err(D.VARIABLE_SORT_CONFLICT, f"variable '{var}' is {_a(first_sort)} here "
                     f"and {_a(sort)} here; no value is both", span,
                     notes=[Note(f"used as a {first_sort} here", first_span)])
            break

def _sorts_disjoint(ctx: Context, a: str, b: str) -> bool:
    if K.INT_SORT in (a, b):
        other = b if a == K.INT_SORT else a
        vals = ctx.sort_values.get(other)
        return vals is not None and not any(isinstance(v, int) for v in vals)
    va, vb = ctx.sort_values.get(a), ctx.sort_values.get(b)
    if va is None or vb is None:
        return False
    return not set(va) & set(vb)

def _safety(ctx: Context, head, body, span: Span) -> None:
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
            ctx.err(D.UNSAFE_VARIABLE, f"variable '{v.name}' is not bound by any positive "
                     "literal of the rule", v.span,
                     hint="add a literal that gives it a value, e.g. a relation or a sort "
                     f"atom such as cell({v.name})")

def _stratified(ctx: Context, statics: list[K.StaticRule], defs: list[K.DefinedRule]) -> None:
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
                ctx.err(D.NEGATED_FLUENT_UNSAFE, f"'{p}' depends on 'not {q}', and '{q}' "
                         f"depends on '{p}': the rules are not stratified", spans[p])
                return


def _is_var_name(text: str) -> bool:
    return text[:1].isupper() or text[:1] == "_"


def _a(noun: str) -> str:
    return ("an " if noun[:1] in "aeiou" else "a ") + noun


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
