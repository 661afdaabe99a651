"""Pass 3, specific knowledge: the ``pairs`` blocks (relation declared, arity, each value of
its position's sort, no tuple twice, no value related to itself).

Reads: ``relations``, ``hierarchy``, ``sort_decl``, ``sort_values``, ``value_sorts``,
``abstract``. Writes: ``facts``, ``hier_rejected``; diagnostics.
"""

from __future__ import annotations

from collections.abc import Sequence
from operator import eq, itemgetter

from khc import diagnostics as D
from khc import kb as K
from khc.check.context import Context
from khc.diagnostics import Note, Span
from khc.syntax import ast as A


def pairs(ctx: Context) -> None:
    """Check every ``pairs`` block and keep its valid tuples as facts.

    Example: ``pairs is_in = {(C1, S1)};`` gives ``ctx.facts["is_in"] == [(("C1", "S1"),
    span)]``.
    """
    hier_rel = ctx.hierarchy.relation.text if ctx.hierarchy else None
    members: dict[str, set] = {}  # sort → its values, for clean_pairs
    for _, s in ctx.statements(A.PairsStmt):
        rel = s.relation.text
        if rel == hier_rel:
            sorts: tuple[str, ...] | None = None
        elif rel in ctx.relations:
            sorts = tuple(n.text for n in ctx.relations[rel].sorts)
        else:
            ctx.undefined(s.relation, D.UNDEFINED_RELATION, "relation",
                          [*ctx.relations, *([hier_rel] if hier_rel else [])])
            continue
        arity = 2 if sorts is None else len(sorts)
        rows, spans = s.rows()
        if clean_pairs(ctx, rows, sorts, arity, members):
            ctx.facts[rel].extend(zip(rows, spans))
            continue
        seen: dict[tuple, Span] = {}
        for t in s.tuples:
            if len(t.items) != arity:
                ctx.err(D.ARITY, f"'{rel}' takes {arity} values, this tuple has "
                        f"{len(t.items)}", t.span)
                if rel == hier_rel:
                    ctx.hier_rejected.update(
                        c.name.text if isinstance(c, A.ConstName) else c.value
                        for c in t.items)
                continue
            values = tuple(c.name.text if isinstance(c, A.ConstName) else c.value
                           for c in t.items)
            ok = True
            if sorts is not None:
                for c, v, sort in zip(t.items, values, sorts):
                    ok &= ctx.check_value(v, sort, c.span, rel)
            if not ok:
                continue
            if values in seen:
                ctx.err(D.DUPLICATE_PAIR, f"{_fmt(values)} is listed twice for '{rel}'",
                        t.span, notes=[Note("first listed here", seen[values])])
                continue
            seen[values] = t.span
            if arity == 2 and values[0] == values[1] and sorts is not None:
                ctx.err(D.REFLEXIVE_PAIR, f"{_fmt(values)} relates a value to itself",
                        t.span, hint="a stay-in-place relation is better derived by a rule")
            ctx.facts[rel].append((values, t.span))


def clean_pairs(ctx: Context, rows: Sequence[tuple], sorts: tuple[str, ...] | None,
                arity: int, members: dict[str, set]) -> bool:
    """Whether the tuple-by-tuple check in :func:`pairs` would find nothing in ``rows``
    (each tuple's values): every tuple of the relation's arity, every value of its sort
    (a value of a sort with values, or an integer for 'int'), no tuple twice, no value
    related to itself (the hierarchy's relation has no sorts: only arity and repeats).
    Decided on whole columns with set operations, without the tuples' nodes (a world's
    blocks hold ~10^4 tuples); a block that is not clean is checked tuple by tuple, which
    reports what is wrong. ``members`` caches each sort's values (those
    :meth:`Context.check_value` accepts) over one :func:`pairs` pass."""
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
        if sort not in ctx.sort_decl or sort not in ctx.sort_values:
            return False  # check_value decides (nothing to find or an open sort)
        if sort not in members:
            members[sort] = {v for v, of in ctx.value_sorts.items() if sort in of}
        if not members[sort].issuperset(column):
            return False
    return arity != 2 or not any(map(eq, map(itemgetter(0), rows),
                                     map(itemgetter(1), rows)))


def _fmt(values: tuple) -> str:
    return "(" + ", ".join(map(str, values)) + ")"
