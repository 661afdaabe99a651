"""Pass 2, parameters: each file's ``param`` and ``let`` values, with the importers' arguments
applied; imports of worlds and of parameters a module does not have.

Reads: the loaded files and import edges. Writes: ``scopes``, ``param_spans``,
``used_params``; diagnostics. :func:`probability` evaluates a table entry's expression in its
file's scope for the tables pass.
"""

from __future__ import annotations

from collections import defaultdict

from khc import diagnostics as D
from khc.check.context import RESERVED, Context
from khc.check.exprs import ExprError, evaluate, names_in
from khc.diagnostics import Diagnostic, Note, Span, did_you_mean
from khc.syntax import ast as A


def parameters(ctx: Context) -> None:
    """Evaluate every file's scope, importers first (the loader's breadth-first order), so an
    import's ``name = expr`` is evaluated in the importer's scope before the module's.

    Example: ``import navigation(sigma = 0.3);`` gives
    ``ctx.scopes[<navigation's path>]["sigma"] == 0.3``.
    """
    overrides: dict[str, dict[str, tuple[A.Assign, str]]] = defaultdict(dict)
    modules = {f.path: f for f in ctx.loaded.files}
    edges_by_importer = defaultdict(list)
    for e in ctx.loaded.edges:
        edges_by_importer[e.importer].append(e)
    for f in ctx.loaded.files:  # breadth-first: importers come first
        scope = _evaluate_scope(ctx, f, overrides.get(f.path, {}))
        ctx.scopes[f.path] = scope
        for e in edges_by_importer[f.path]:
            target = modules[e.target]
            if target.header is not None and target.header.kind == "world":
                ctx.err(D.IMPORT_NOT_MODULE, f"'{e.node.target}' is a world, not a module",
                        e.node.target_span, hint="only files that start with 'module "
                        "NAME;' can be imported")
            declared = {p.name.text for p in target.statements if isinstance(p, A.Param)}
            for arg in e.node.args:
                if arg.name.text not in declared:
                    ctx.err(D.UNKNOWN_PARAMETER, f"module '{e.node.target}' has no parameter "
                            f"'{arg.name.text}'", arg.name.span,
                            hint=did_you_mean(arg.name.text, declared) or
                            ("its parameters are " + ", ".join(sorted(declared))
                             if declared else "it declares no parameters"))
                    continue
                if arg.name.text in overrides[e.target]:
                    continue  # a second importer: the first one's value stands
                overrides[e.target][arg.name.text] = (arg, f.path)


def probability(ctx: Context, f: A.File, expr: A.Expr) -> float | None:
    """``expr`` (a table entry of ``f``) evaluated in ``f``'s scope; ``None``, reported, when
    it cannot be (a name whose own definition failed was reported at that definition)."""
    scope = ctx.scopes.get(f.path, {})
    declared = {k for (p, k) in ctx.param_spans if p == f.path}

    def lookup(name: A.Name) -> float | None:
        return scope.get(name.text)

    for n in names_in(expr):  # used, even where evaluation stops before reaching them
        if n.text in declared:
            ctx.used_params.add((f.path, n.text))
    try:
        return evaluate(expr, lookup, declared)
    except ExprError as exc:
        if not (exc.diagnostic.code == D.UNDEFINED_PARAMETER and exc.name in declared):
            ctx.diags.append(exc.diagnostic)
        return None


def _evaluate_scope(ctx: Context, f: A.File, overrides: dict[str, tuple[A.Assign, str]]
                    ) -> dict[str, float]:
    defs: dict[str, tuple[A.Expr, str]] = {}  # name → (expr, file whose scope evaluates it)
    spans: dict[str, Span] = {}
    for s in f.statements:
        if isinstance(s, (A.Param, A.Let)):
            if s.name.text in RESERVED:
                ctx.err(D.RESERVED_NAME, f"'{s.name.text}' is a built-in name and cannot be "
                        "defined", s.name.span)
                continue
            if s.name.text in spans:
                ctx.err(D.DUPLICATE, f"'{s.name.text}' is defined twice in this file",
                        s.name.span, notes=[Note("first defined here", spans[s.name.text])])
                continue
            if isinstance(s, A.Param) and (f.header is None or f.header.kind == "world"):
                ctx.err(D.PARAM_OUTSIDE_MODULE, f"'param {s.name.text}' in a world cannot be "
                        "set by anyone", s.name.span, hint="use 'let' in a world")
            spans[s.name.text] = s.name.span
            ctx.param_spans[(f.path, s.name.text)] = s.name.span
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
                ctx.used_params.add((path, name.text))
                return ctx.scopes.get(path, {}).get(name.text)
            return value_of(name)
        return lookup

    def value_of(name: A.Name, *, use: bool = True) -> float | None:
        key = name.text
        if key not in defs:
            return None
        if use:  # evaluating a definition for itself is no use of it
            ctx.used_params.add((f.path, key))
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
                ctx.diags.append(exc.diagnostic)
    return scope
