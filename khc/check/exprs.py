"""Evaluate probability expressions (params, lets, arithmetic, exp/sqrt/log/abs)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

from khc import diagnostics as D
from khc.diagnostics import Diagnostic, did_you_mean
from khc.syntax import ast as A

FUNCTIONS: dict[str, Callable[[float], float]] = {
    "exp": math.exp, "sqrt": math.sqrt, "log": math.log, "abs": abs,
}


class ExprError(Exception):
    """``name`` is the undefined name when that is what went wrong; ``computed`` says the
    names all had values and computing with them failed (a division by zero, a domain error,
    an overflow): a value an import sets can be what breaks the expression."""

    def __init__(self, diagnostic: Diagnostic, name: str | None = None, *,
                 computed: bool = False) -> None:
        super().__init__(diagnostic.message)
        self.diagnostic = diagnostic
        self.name = name
        self.computed = computed


def names_in(expr: A.Expr) -> list[A.Name]:
    if isinstance(expr, A.Ref):
        return [expr.name]
    if isinstance(expr, A.Call):
        return names_in(expr.arg)
    if isinstance(expr, A.BinOp):
        return names_in(expr.left) + names_in(expr.right)
    if isinstance(expr, A.Neg):
        return names_in(expr.operand)
    return []


def evaluate(expr: A.Expr, lookup: Callable[[A.Name], float | None],
             known: Mapping[str, object]) -> float:
    """Evaluate ``expr``; ``lookup`` resolves a name (``None`` when undefined). Raises
    :class:`ExprError` carrying a located diagnostic."""
    if isinstance(expr, A.Num):
        return expr.value
    if isinstance(expr, A.Ref):
        value = lookup(expr.name)
        if value is None:
            raise ExprError(Diagnostic.make(
                D.UNDEFINED_PARAMETER, f"'{expr.name.text}' is not a param or let here",
                expr.name.span, hint=did_you_mean(expr.name.text, known)), expr.name.text)
        return value
    if isinstance(expr, A.Neg):
        return -evaluate(expr.operand, lookup, known)
    if isinstance(expr, A.Call):
        fn = FUNCTIONS.get(expr.func.text)
        if fn is None:
            raise ExprError(Diagnostic.make(
                D.UNDEFINED_PARAMETER, f"unknown function '{expr.func.text}'", expr.func.span,
                hint=did_you_mean(expr.func.text, FUNCTIONS) or
                "the functions are " + ", ".join(sorted(FUNCTIONS))))
        arg = evaluate(expr.arg, lookup, known)
        return _checked(lambda: fn(arg), expr)
    left = evaluate(expr.left, lookup, known)
    right = evaluate(expr.right, lookup, known)
    ops: dict[str, Callable[[], float]] = {
        "+": lambda: left + right, "-": lambda: left - right, "*": lambda: left * right,
        "/": lambda: left / right, "^": lambda: left ** right,
    }
    return _checked(ops[expr.op], expr)


def _checked(compute: Callable[[], float], expr: A.Expr) -> float:
    try:
        value = compute()
    except ZeroDivisionError:
        raise ExprError(Diagnostic.make(D.BAD_EXPRESSION, "division by zero", expr.span),
                        computed=True)
    except (OverflowError, ValueError) as exc:
        raise ExprError(Diagnostic.make(D.BAD_EXPRESSION, f"cannot evaluate: {exc}", expr.span),
                        computed=True)
    if isinstance(value, complex) or not math.isfinite(value):
        raise ExprError(Diagnostic.make(D.BAD_EXPRESSION, "the result is not a finite real number",
                                        expr.span), computed=True)
    return float(value)
