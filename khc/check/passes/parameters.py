"""Pass 2, parameters: each file's ``param`` and ``let`` values, with the importers' arguments
applied; imports of worlds and of parameters a module does not have.

Reads: the loaded files and import edges. Writes: ``scopes``, ``param_spans``,
``used_params``, ``param_exprs``, ``set_by_import``, ``reported_at_import``; diagnostics.
:func:`probability` evaluates a table entry's expression in its file's scope for the tables
pass; :func:`import_to_blame` and :func:`report_at_import` put what a value an import sets
breaks in a module at that import (docs/language.md).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable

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
                ctx.set_by_import[(e.target, arg.name.text)] = (arg, f.path)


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
            _report(ctx, f, expr, exc)
        return None


def import_to_blame(ctx: Context, path: str, expr: A.Expr,
                    fine: Callable[[float], bool] = lambda value: True) -> A.Assign | None:
    """The import argument ``name = value`` to blame for what ``expr`` (written in the file
    ``path``) gives: one that sets a param ``expr`` reads, directly or through the file's lets
    and params, where ``expr`` on the file's own values (every param at its default) gives a
    value that is ``fine``. Where that argument's value reads params its importer was given,
    the argument that gave those, and so on up. ``None`` where no import sets a param ``expr``
    reads, or where ``expr`` is wrong on the file's own values too (the file's mistake). Of
    several arguments, the first written.

    Example: in navigation, ``exp(-1 / (2 * sigma^2))`` under a world's
    ``import navigation(sigma = 0);`` gives that ``sigma = 0``.
    """
    found = _set_by_import(ctx, path, expr)
    if not found:
        return None
    own = _on_own_values(ctx, path, expr)
    if own is None or not fine(own):
        return None
    while found:  # up the imports while the argument's value reads what its importer was given
        arg, importer = min(found, key=lambda a: a[0].span.start)
        found = _set_by_import(ctx, importer, arg.expr)
    return arg


def _set_by_import(ctx: Context, path: str, expr: A.Expr) -> list[tuple[A.Assign, str]]:
    """The import arguments (with their importers) that set a param ``expr``, written in
    ``path``, reads directly or through the file's lets and params."""
    found: list[tuple[A.Assign, str]] = []
    seen: set[str] = set()
    todo = list(names_in(expr))
    while todo:
        name = todo.pop().text
        if name in seen:
            continue
        seen.add(name)
        if (path, name) in ctx.set_by_import:
            found.append(ctx.set_by_import[(path, name)])
        elif (path, name) in ctx.param_exprs:
            todo.extend(names_in(ctx.param_exprs[(path, name)]))
    return found


def _on_own_values(ctx: Context, path: str, expr: A.Expr) -> float | None:
    """``expr`` evaluated with the file's own definitions only (no import's arguments), or
    ``None`` where it cannot be; reports nothing and marks nothing used."""
    values: dict[str, float | None] = {}

    def lookup(name: A.Name) -> float | None:
        if name.text not in values:
            values[name.text] = None  # a cycle reads None: cannot be evaluated
            own = ctx.param_exprs.get((path, name.text))
            values[name.text] = None if own is None else evaluate(own, lookup, {})
        return values[name.text]

    try:
        return evaluate(expr, lookup, {})
    except ExprError:
        return None


def report_at_import(ctx: Context, arg: A.Assign, code: str, message: str,
                     notes: tuple[Note, ...]) -> None:
    """Report ``message`` at the import argument ``arg``, once per argument and code."""
    if (code, arg.expr.span) in ctx.reported_at_import:
        return
    ctx.reported_at_import.add((code, arg.expr.span))
    ctx.err(code, message, arg.expr.span, notes=notes)


def _report(ctx: Context, f: A.File, expr: A.Expr, exc: ExprError) -> None:
    """Report an expression of ``f`` that cannot be evaluated: where computing it failed on a
    value an import sets, at that import, with a note at the expression (the user wrote the
    import; the module may be an installed one); otherwise where it failed."""
    d = exc.diagnostic
    arg = import_to_blame(ctx, f.path, expr) if exc.computed else None
    if arg is None:
        ctx.diags.append(d)
        return
    module = f.header.name.text if f.header else f.path
    report_at_import(ctx, arg, d.code, f"this makes an expression of '{module}' fail: "
                     f"{d.message}", (Note(d.message, d.span), *d.notes))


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
            ctx.param_exprs[(f.path, s.name.text)] = s.expr
            defs[s.name.text] = (s.expr, f.path)
            if isinstance(s, A.Param) and s.name.text in overrides:
                arg, importer = overrides[s.name.text]
                defs[s.name.text] = (arg.expr, importer)
    scope: dict[str, float] = {}
    failed: set[str] = set()
    active: list[str] = []
    origin: dict[ExprError, str] = {}  # an error → the innermost definition it came from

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
        except ExprError as exc:
            origin.setdefault(exc, key)
            raise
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
            if not exc.diagnostic.message:
                continue
            expr, where = defs[origin.get(exc, key)]
            if where == f.path:
                _report(ctx, f, expr, exc)
            else:  # an import argument's own value: the error is in the importer already
                ctx.diags.append(exc.diagnostic)
    return scope
