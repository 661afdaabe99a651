"""Lower stage: a checked :class:`khc.kb.KB` → one clingo program, with a source map.

The encoding is the *reified, stratified* one of ``notes/asp-grounding.md`` §3(c), factored by
action footprint (§3(d)):

* every action modifies one variable; its **footprint** is that variable plus every variable
  its laws and executability conditions read (through defined fluents too). Actions with the
  same footprint form a **group**; state constraints form groups by the variables they read;
* a group's *local states* are the tuples over its footprint, and the state is an argument of
  every atom, so clingo's grounder alone derives, for every local state ``L`` and action,
  whether the action is executable and which values its laws allow — one pass, no search;
* results come out as integers (``vidx`` indices of values) so reading them back costs one
  symbol per fact.

Names are made safe for clingo: values become strings (``"C1"``), relations ``r_NAME``, sorts
``s_NAME``, defined fluents ``d_NAME``, rule variables ``U_NAME``. Every line of the program
that comes from a ``.kh`` construct is recorded in :attr:`AspProgram.source_map`, so the
grounding driver can report clingo's messages at the user's lines.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from functools import cache

import jinja2

from khc import kb as K
from khc.diagnostics import Span


@dataclass(frozen=True, slots=True)
class Group:
    """Actions (and state constraints) that read the same variables."""

    index: int
    variables: tuple[str, ...]
    actions: tuple[str, ...]
    constraints: tuple[int, ...]

    def local_size(self, kb: K.KB) -> int:
        n = 1
        for v in self.variables:
            n *= len(kb.sorts[kb.variables[v].sort].values or ())
        return n


@dataclass(frozen=True, slots=True)
class TableRelation:
    """A relation one action's table uses, read back as index pairs of the variable's values
    (``kind='transition'``) or of values × observations (``'observation'``)."""

    index: int
    relation: str
    variable: str
    kind: str


@dataclass(frozen=True, slots=True)
class AspProgram:
    text: str
    #: ``source_map[i]`` is the span of the construct that line ``i + 1`` comes from, or
    #: ``None`` for lines khc generates itself.
    source_map: tuple[Span | None, ...]
    groups: tuple[Group, ...]
    table_relations: tuple[TableRelation, ...]
    #: variable → its values in index order; the same for observation sets.
    values: dict[str, tuple[str | int, ...]]
    observations: dict[str, tuple[str | int, ...]]
    #: the hierarchy relation, shown when rules derive it
    hierarchy_relation: str | None
    #: (relation, variable, "transition" | "observation") of a table entry → the index of the
    #: shown relation that holds its pairs (``table_relations``)
    relation_index: dict[tuple[str, str, str], int]


# ---------------------------------------------------------------------------- name mangling
def const(v: str | int) -> str:
    if isinstance(v, int):
        return str(v)
    return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'


def rel(name: str) -> str:
    return f"r_{name}"


def sort_pred(name: str) -> str:
    return f"s_{name}"


def uvar(name: str) -> str:
    """A rule variable's clingo name: ``X`` -> ``U_X``, ``_X`` -> ``U__X`` (distinct)."""
    return "U_" + name if name != "_" else "_"


def term(t: K.Term) -> str:
    if isinstance(t, K.Var):
        return uvar(t.name)
    if isinstance(t, K.Const):
        return const(t.value)
    return f"({term(t.left)}{t.op}{term(t.right)})"


# ------------------------------------------------------------------------------- footprints
def _reads(body: Iterable[K.Literal_], defined_reads: dict[str, set[str]]) -> set[str]:
    out: set[str] = set()
    for lit in body:
        if isinstance(lit, K.FluentEq):
            out.add(lit.variable)
        elif isinstance(lit, K.RelAtom) and lit.kind == "defined":
            out |= defined_reads.get(lit.pred, set())
    return out


def _defined_reads(kb: K.KB) -> dict[str, set[str]]:
    reads: dict[str, set[str]] = {d: set() for d in kb.defined}
    changed = True
    while changed:  # a fixpoint: defined fluents may read each other
        changed = False
        for r in kb.definitions:
            new = _reads(r.body, reads)
            if not new <= reads[r.head.pred]:
                reads[r.head.pred] |= new
                changed = True
    return reads


def _defined_used(bodies: Iterable[Iterable[K.Literal_]], kb: K.KB) -> list[str]:
    """Defined fluents the bodies need, with the ones those need (in declaration order)."""
    need: set[str] = set()
    stack = [lit.pred for body in bodies for lit in body
             if isinstance(lit, K.RelAtom) and lit.kind == "defined"]
    while stack:
        d = stack.pop()
        if d in need:
            continue
        need.add(d)
        for r in kb.definitions:
            if r.head.pred == d:
                stack.extend(lit.pred for lit in r.body
                             if isinstance(lit, K.RelAtom) and lit.kind == "defined")
    return [d for d in kb.defined if d in need]


def groups(kb: K.KB) -> tuple[Group, ...]:
    order = list(kb.variables)
    reads = _defined_reads(kb)
    footprint: dict[tuple[str, ...], tuple[list[str], list[int]]] = {}

    def key(vs: set[str]) -> tuple[str, ...]:
        return tuple(v for v in order if v in vs)

    for a in kb.actions.values():
        vs = {a.variable}
        for law in kb.laws:
            if law.action == a.name:
                vs |= _reads(law.body, reads)
        for ex in kb.executability:
            if ex.action == a.name:
                vs |= _reads(ex.body, reads)
        footprint.setdefault(key(vs), ([], []))[0].append(a.name)
    for i, c in enumerate(kb.constraints):
        vs = _reads(c.body, reads)
        footprint.setdefault(key(vs), ([], []))[1].append(i)
    return tuple(Group(i, vs, tuple(acts), tuple(cons))
                 for i, (vs, (acts, cons)) in enumerate(sorted(footprint.items(),
                                                                key=lambda kv: order_key(kv[0], order))))


def order_key(vs: tuple[str, ...], order: list[str]) -> tuple[int, ...]:
    return tuple(order.index(v) for v in vs)


# ------------------------------------------------------------------------------- templates
#: The program: one header line, then the body (one construct a line), then the fixed tail.
_TEMPLATE = """\
% khc: {{ name }} ({{ path }}). Generated by khc/lower.py; do not edit.
{{ body }}
#defined trel/3. #defined orel/3. #defined viol/2. #defined hier/2. #defined out/3.
#defined nexec/2. #defined abstract_/1. #defined conflict/2.
#show conflict/2. #show nexec/2. #show out/3. #show trel/3. #show orel/3. #show viol/2. #show hier/2.
"""
HEADER_LINES = 1


@cache
def _template() -> jinja2.Template:
    env = jinja2.Environment(undefined=jinja2.StrictUndefined, autoescape=False,
                             keep_trailing_newline=True)
    return env.from_string(_TEMPLATE)


class _Emitter:
    def __init__(self) -> None:
        self.lines: list[str] = []
        self.spans: list[Span | None] = []

    def emit(self, line: str, span: Span | None = None) -> None:
        self.lines.append(line)
        self.spans.append(span)


def _literal(lit: K.Literal_, state: str | None, var_pos: dict[str, int], g: int) -> str:
    if isinstance(lit, K.FluentEq):
        atom = f"val_{g}({state},{var_pos[lit.variable]},{term(lit.value)})"
        return ("not " if lit.negated else "") + atom
    if isinstance(lit, K.Compare):
        return f"{term(lit.left)}{lit.op}{term(lit.right)}"
    args = [term(a) for a in lit.args]
    if lit.kind == "relation":
        atom = rel(lit.pred) + (f"({','.join(args)})" if args else "")
    elif lit.kind == "sort":
        atom = f"{sort_pred(lit.pred)}({args[0]})"
    else:
        atom = f"d_{g}_{lit.pred}({','.join([state or '_', *args])})"
    return ("not " if lit.negated else "") + atom


def lower(kb: K.KB) -> AspProgram:
    """Lower a checked KB to its clingo program.

    >>> # see tests/test_lower.py for golden programs
    """
    e = _Emitter()
    values = {v: tuple(kb.sorts[var.sort].values or ()) for v, var in kb.variables.items()}
    observations = {v: tuple(kb.sorts[var.obs_sort].values or ()) if var.obs_sort else ()
                    for v, var in kb.variables.items()}
    var_index = {v: i for i, v in enumerate(kb.variables)}

    e.emit("% sorts")
    for s in kb.sorts.values():
        for v in s.values or ():
            e.emit(f"{sort_pred(s.name)}({const(v)}).", s.span)
    if kb.hierarchy is not None:
        for a in kb.hierarchy.abstract:
            e.emit(f"abstract_({const(a)}).", kb.hierarchy.span)
    e.emit("% value indices of each state variable and observation set")
    for v, vals in values.items():
        for i, x in enumerate(vals):
            e.emit(f"vidx({var_index[v]},{const(x)},{i}).")
    for v, vals in observations.items():
        for i, x in enumerate(vals):
            e.emit(f"oidx({var_index[v]},{const(x)},{i}).")
    e.emit("% neighbourhood pairs")
    for r in kb.relations.values():
        for t in r.facts:
            e.emit(f"{rel(r.name)}({','.join(const(x) for x in t)}).", r.span)
    if kb.hierarchy is not None and kb.hierarchy.parent is not None:
        for child, parent in kb.hierarchy.parent.items():
            e.emit(f"{rel(kb.hierarchy.relation)}({const(child)},{const(parent)}).",
                   kb.hierarchy.span)
    e.emit("% static rules")
    for r in kb.rules:
        head = _literal(r.head, None, {}, 0)
        body = ", ".join(_literal(lit, None, {}, 0) for lit in r.body)
        e.emit(f"{head} :- {body}." if body else f"{head}.", r.span)
    if kb.hierarchy is not None and kb.hierarchy.parent is None:
        e.emit(f"hier(C,P) :- {rel(kb.hierarchy.relation)}(C,P).", kb.hierarchy.span)

    e.emit("% relations of the basic-module tables, as value indices")
    table_relations: list[TableRelation] = []
    seen: dict[tuple[str, str, str], int] = {}
    relation_index: dict[tuple[str, str, str], int] = {}
    for kind, tables in (("transition", kb.transitions), ("observation", kb.observations)):
        for act, entries in tables.items():
            variable = kb.actions[act].variable
            var = kb.variables[variable]
            for entry in entries:
                if not isinstance(entry, K.RelationEntry):
                    continue
                # an observation set that is the variable's own sort indexes its values the
                # same way: the pairs are the transition relation's, shown once
                shown_kind = "transition" if kind == "transition" or var.obs_sort == var.sort \
                    else "observation"
                k = (entry.relation, variable, shown_kind)
                if k not in seen:
                    seen[k] = len(table_relations)
                    table_relations.append(TableRelation(seen[k], entry.relation, variable,
                                                         shown_kind))
                    vi = var_index[variable]
                    if shown_kind == "transition":
                        e.emit(f"trel({seen[k]},I,J) :- {rel(entry.relation)}(V,W), "
                               f"vidx({vi},V,I), vidx({vi},W,J).", entry.span)
                    else:
                        e.emit(f"orel({seen[k]},I,J) :- {rel(entry.relation)}(V,O), "
                               f"vidx({vi},V,I), oidx({vi},O,J).", entry.span)
                relation_index[(entry.relation, variable, kind)] = seen[k]

    gs = groups(kb)
    for g in gs:
        _emit_group(e, kb, g, var_index)
    text = _template().render(name=kb.name, path=kb.path, body="\n".join(e.lines))
    source_map = (*([None] * HEADER_LINES), *e.spans, None, None, None)
    return AspProgram(text, source_map, gs, tuple(table_relations), values, observations,
                      kb.hierarchy.relation if kb.hierarchy and kb.hierarchy.parent is None
                      else None, relation_index)


def _emit_group(e: _Emitter, kb: K.KB, g: Group, var_index: dict[str, int]) -> None:
    gi = g.index
    pos = {v: i for i, v in enumerate(g.variables)}
    e.emit(f"% group {gi}: footprint ({', '.join(g.variables)}); actions "
           f"{', '.join(g.actions) or '-'}")
    vs = [f"V{i}" for i in range(len(g.variables))]
    state = vs[0] if len(vs) == 1 else "(" + ",".join(vs) + ")"
    if not vs:  # constraints that read no variable
        state = "empty"
    sizes = [len(kb.sorts[kb.variables[v].sort].values or ()) for v in g.variables]
    idx_atoms = [f"vidx({var_index[v]},{vs[i]},I{i})" for i, v in enumerate(g.variables)]
    linear = "0"
    for i, n in enumerate(sizes):
        linear = f"({linear})*{n}+I{i}" if i else f"I{i}"
    e.emit(f"st_{gi}({state},L) :- {', '.join(idx_atoms) or 'L=0'}, L={linear}."
           if vs else f"st_{gi}(empty,0).")
    for v in g.variables:
        e.emit(f"val_{gi}({state},{pos[v]},{vs[pos[v]]}) :- st_{gi}({state},_).")
    bodies = [law.body for law in kb.laws if law.action in g.actions]
    bodies += [ex.body for ex in kb.executability if ex.action in g.actions]
    bodies += [kb.constraints[c].body for c in g.constraints]
    for d in _defined_used(bodies, kb):
        for r in kb.definitions:
            if r.head.pred != d:
                continue
            head = _literal(r.head, "S", pos, gi)
            body = ", ".join(_literal(lit, "S", pos, gi) for lit in r.body)
            e.emit(f"{head} :- st_{gi}(S,_){', ' + body if body else ''}.", r.span)
    action_index = {a: i for i, a in enumerate(g.actions)}
    n_act = max(len(g.actions), 1)
    for ex in kb.executability:
        if ex.action not in action_index:
            continue
        body = ", ".join(_literal(lit, "S", pos, gi) for lit in ex.body)
        e.emit(f"nexec_{gi}(S,{action_index[ex.action]}) :- st_{gi}(S,_)"
               f"{', ' + body if body else ''}.", ex.span)
    for law in kb.laws:
        if law.action not in action_index:
            continue
        ai = action_index[law.action]
        body = ", ".join(_literal(lit, "S", pos, gi) for lit in law.body)
        pred = "det" if law.deterministic else "may"
        e.emit(f"{pred}_{gi}(S,{ai},{term(law.value)}) :- st_{gi}(S,_), not nexec_{gi}(S,{ai})"
               f"{', ' + body if body else ''}.", law.span)
    for a, ai in action_index.items():
        vi = var_index[kb.actions[a].variable]
        # a deterministic law, where one applies, overrides the non-deterministic ones
        e.emit(f"hasdet_{gi}(S,{ai}) :- det_{gi}(S,{ai},_).")
        e.emit(f"conflict({gi},L*{n_act}+{ai}) :- det_{gi}(S,{ai},V), det_{gi}(S,{ai},W), V<W, "
               f"st_{gi}(S,L).")
        e.emit(f"out({gi},L*{n_act}+{ai},J) :- det_{gi}(S,{ai},V), st_{gi}(S,L), "
               f"vidx({vi},V,J).")
        e.emit(f"out({gi},L*{n_act}+{ai},J) :- may_{gi}(S,{ai},V), not hasdet_{gi}(S,{ai}), "
               f"st_{gi}(S,L), vidx({vi},V,J).")
        e.emit(f"nexec({gi},L*{n_act}+{ai}) :- nexec_{gi}(S,{ai}), st_{gi}(S,L).")
    for c in g.constraints:
        con = kb.constraints[c]
        body = ", ".join(_literal(lit, "S", pos, gi) for lit in con.body)
        e.emit(f"viol({gi},L) :- st_{gi}(S,L){', ' + body if body else ''}.", con.span)
    # make the group's predicates known even when no rule defines them (no clingo info noise)
    e.emit(f"#defined det_{gi}/3. #defined may_{gi}/3. #defined nexec_{gi}/2. "
           f"#defined hasdet_{gi}/2.")

