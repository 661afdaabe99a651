"""Pass 5, tables: the basic modules' ``transition`` and ``observation`` entries. Each
probability is evaluated in its file's scope and lies in [0, 1]; each relation entry's relation
is over the sorts its action needs (from the modified variable's sort to that sort, or to the
observation set's); each value entry's values are of those sorts; no entry is given twice and
no action's entries sum to more than 1.

Reads: ``actions``, ``variables``, ``obs``, ``relations``, ``sort_decl``, ``sort_values``,
``value_sorts``, ``scopes``, ``param_spans``, ``param_exprs`` and ``set_by_import`` (through
:mod:`parameters`).
Writes: ``written``, ``transitions``, ``observations``; ``used`` (the relations entries
name), ``used_params``, ``reported_at_import``; diagnostics.
"""

from __future__ import annotations

from collections import defaultdict

from khc import diagnostics as D
from khc import kb as K
from khc.check.context import Context
from khc.check.passes.parameters import import_to_blame, probability, report_at_import
from khc.diagnostics import Note, Span, did_you_mean
from khc.syntax import ast as A

_EPS = 1e-9


def tables(ctx: Context) -> None:
    """Evaluate and check every ``transition`` and ``observation`` entry; keep the valid
    ones, per action.

    Example: ``transition up: go_up = p_move;`` in navigation adds a
    :class:`khc.kb.RelationEntry` of probability 0.9 to ``ctx.transitions["up"]``.
    """
    out: dict[str, dict[str, list]] = {"transition": defaultdict(list),
                                       "observation": defaultdict(list)}
    first: dict[tuple[str, str, object], Span] = {}
    for f, s in ctx.statements(A.TableStmt):
        for act_name in s.actions:
            if act_name.text not in ctx.actions:
                ctx.undefined(act_name, D.UNDEFINED_ACTION, "action", ctx.actions)
        acts = [a.text for a in s.actions if a.text in ctx.actions]
        ctx.written[s.kind].update(acts)  # even where an entry has an error
        for entry in s.entries:
            p = probability(ctx, f, entry.expr)
            if p is not None:
                if p < 0 or p > 1:
                    _out_of_range(ctx, p, entry.expr, f)
                    p = None
                elif p == 0:
                    ctx.err(D.ZERO_PROBABILITY, "this entry has probability 0 and no effect",
                             entry.expr.span)
            for act in acts:
                e = _entry(ctx, s.kind, act, entry, p)
                if e is None:
                    continue
                key = (s.kind, act, e.relation if isinstance(e, K.RelationEntry)
                       else (e.source, e.target))
                if key in first:
                    ctx.err(D.DUPLICATE_ENTRY, f"this {s.kind} entry for '{act}' is given "
                             "twice; the probabilities add up", entry.span,
                             notes=[Note("first given here", first[key])])
                first.setdefault(key, entry.span)
                out[s.kind][act].append(e)
    for kind, table in out.items():
        for act, entries in table.items():
            rel_sum = sum(e.probability for e in entries if isinstance(e, K.RelationEntry))
            if rel_sum > 1 + _EPS:
                last = [e for e in entries if isinstance(e, K.RelationEntry)][-1]
                ctx.err(D.TABLE_EXCEEDS_ONE, f"the {kind} entries of '{act}' already sum to "
                         f"{rel_sum:g}, more than 1", last.span,
                         hint="the entries of one action are shares of one distribution")
            per_source: dict[object, float] = defaultdict(float)
            for e in entries:
                if isinstance(e, K.ValueEntry):
                    per_source[e.source] += e.probability
                    if per_source[e.source] > 1 + _EPS:
                        ctx.err(D.TABLE_EXCEEDS_ONE, f"the {kind} entries of '{act}' from "
                                 f"'{e.source}' sum to {per_source[e.source]:g}, more than 1",
                                 e.span)
                        per_source[e.source] = float("-inf")
    ctx.transitions, ctx.observations = dict(out["transition"]), dict(out["observation"])

def _out_of_range(ctx: Context, p: float, expr: A.Expr, f: A.File) -> None:
    if f.path == ctx.root.path:
        ctx.err(D.PROBABILITY_RANGE, f"probability {p:g} is outside [0, 1]", expr.span)
        return
    # a module's entry: what makes it wrong is the import argument that sets one of the
    # params it reads, if one does and the module's own values give a probability, else the
    # world's import of the module; one diagnostic per argument (or import), not per entry
    module = f.header.name.text if f.header else f.path
    message = f"this makes a probability of '{module}' {p:g}, outside [0, 1]"
    notes = (Note("the probability", expr.span),)
    arg = import_to_blame(ctx, f.path, expr, lambda own: 0 <= own <= 1)
    if arg is not None:
        report_at_import(ctx, arg, D.PROBABILITY_RANGE, message, notes)
        return
    where = ctx.in_root(expr.span)
    if (D.PROBABILITY_RANGE, where) not in ctx.reported_at_import:
        ctx.reported_at_import.add((D.PROBABILITY_RANGE, where))
        ctx.err(D.PROBABILITY_RANGE, message, where, notes=notes)


def _entry(ctx: Context, kind: str, act: str, entry: A.Entry, p: float | None):
    modifies = ctx.actions[act][1]
    if len(modifies) != 1 or modifies[0].text not in ctx.variables:
        return None  # reported with the action
    var = ctx.variables[modifies[0].text]
    target_sort = var.sort.text
    if kind == "observation":
        obs = ctx.obs.get(var.name.text)
        if obs is None:
            return None  # reported with the variable
        target_sort = obs.sort.text
    if isinstance(entry, A.RelationEntry):
        rel = entry.relation.text
        if rel not in ctx.relations:
            ctx.undefined(entry.relation, D.UNDEFINED_RELATION, "relation", ctx.relations)
            return None
        ctx.used.add(rel)
        sorts = tuple(n.text for n in ctx.relations[rel].sorts)
        want = (var.sort.text, target_sort)
        if any(x != K.INT_SORT and x not in ctx.sort_decl for x in (*sorts, *want)):
            return None  # an undeclared sort, reported at its declaration
        if sorts != want:
            code = D.TRANSITION_RELATION_SORTS if kind == "transition" \
                else D.OBSERVATION_RELATION_SORTS
            ctx.err(code, f"'{rel}' is over ({', '.join(sorts)}), but the {kind}s of "
                     f"'{act}' need a relation over ({', '.join(want)})", entry.relation.span,
                     notes=[Note(f"'{rel}' is declared here", ctx.relations[rel].span)])
            return None
        return None if p is None else K.RelationEntry(rel, p, entry.span)
    ok = True
    values = []
    for c, sort in ((entry.source, var.sort.text), (entry.target, target_sort)):
        v = c.name.text if isinstance(c, A.ConstName) else c.value
        values.append(v)
        if isinstance(v, str) and v not in ctx.value_sorts:
            ctx.err(D.UNDEFINED_VALUE, f"'{v}' is not a value of any sort", c.span,
                     hint=did_you_mean(v, ctx.sort_values.get(sort, ())))
            ok = False
        elif sort in ctx.sort_values and sort not in ctx.value_sorts.get(v, ()):
            ctx.err(D.ENTRY_VALUE_SORT, f"'{v}' is not a {sort}: the {kind}s of '{act}' "
                     f"go {'from' if c is entry.source else 'to'} {sort} values", c.span)
            ok = False
    if not ok or p is None:
        return None
    return K.ValueEntry(values[0], values[1], p, entry.span)
