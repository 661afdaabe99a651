"""Ground stage: the lowered program → the transition diagram, with clingo.

The only module that imports clingo. One ``ground`` call derives everything (the program is
stratified, so its single answer set is computed by the grounder; the solve call only reads
it). clingo's messages are captured with a logger and come back as diagnostics at the ``.kh``
line the offending rule came from (``AspProgram.source_map``); messages about lines khc
generated itself are internal errors, never blamed on the user.
"""

from __future__ import annotations

import re
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from khc import diagnostics as D
from khc.diagnostics import Diagnostic, Span
from khc.errors import KhcError
from khc.lower import AspProgram, Group

_MESSAGE = re.compile(r"^(?P<file>[^:\n]*):(?P<l1>\d+):(?P<c1>\d+)-(?:(?P<l2>\d+):)?(?P<c2>\d+): "
                      r"(?P<level>error|warning|info|note): (?P<msg>.*)", re.S)


@dataclass(frozen=True, slots=True)
class GroupResult:
    group: Group
    #: ``(L, A_g)``: action ``a`` of the group is not executable in local state ``l``
    nexec: np.ndarray
    #: the laws' outcomes: rows ``l * A_g + a``, columns the index of the modified variable's
    #: new value (COO pairs)
    out_rows: np.ndarray
    out_cols: np.ndarray
    #: local states a state constraint of the group rules out
    violations: np.ndarray


@dataclass(frozen=True, slots=True)
class Diagram:
    program: AspProgram
    groups: tuple[GroupResult, ...]
    #: table relation index → (I, J) index arrays of the pairs that hold
    relations: dict[int, tuple[np.ndarray, np.ndarray]]
    #: (child, parent) pairs of a hierarchy that rules derive, else None
    hierarchy: tuple[tuple[str, str], ...] | None
    diagnostics: tuple[Diagnostic, ...]


class GroundingError(KhcError):
    """clingo failed on a program khc generated (an internal error, not the user's)."""


def _to_py(sym):
    import clingo

    if sym.type == clingo.SymbolType.Number:
        return sym.number
    if sym.type == clingo.SymbolType.String:
        return sym.string
    return str(sym)


def ground(program: AspProgram, kb_sizes: dict[int, tuple[int, int]]) -> Diagram:
    """Ground and read the diagram. ``kb_sizes[g] = (local states, actions)`` per group."""
    import clingo

    messages: list[tuple[clingo.MessageCode, str]] = []

    def logger(code, message: str) -> None:
        messages.append((code, message))

    ctl = clingo.Control(["--warn=all"], logger=logger, message_limit=50)
    diags: list[Diagnostic] = []
    try:
        ctl.add("base", [], program.text)
        ctl.ground([("base", [])])
    except RuntimeError:
        diags.extend(_map_messages(messages, program))
        if not any(d.is_error for d in diags):
            raise GroundingError("clingo failed on the generated program: "
                                 + "; ".join(m for _, m in messages))
        return Diagram(program, (), {}, None, tuple(diags))
    diags.extend(_map_messages(messages, program))

    nexec: dict[int, list[int]] = defaultdict(list)
    out_r: dict[int, list[int]] = defaultdict(list)
    out_c: dict[int, list[int]] = defaultdict(list)
    viol: dict[int, list[int]] = defaultdict(list)
    rel_i: dict[int, list[int]] = defaultdict(list)
    rel_j: dict[int, list[int]] = defaultdict(list)
    hier: list[tuple[str, str]] = []
    with ctl.solve(yield_=True) as handle:
        model = next(iter(handle), None)
        if model is None:  # a stratified program always has one model
            raise GroundingError("the generated program has no answer set")
        for sym in model.symbols(shown=True):
            name = sym.name
            args = sym.arguments
            if name == "out":
                g = args[0].number
                out_r[g].append(args[1].number)
                out_c[g].append(args[2].number)
            elif name == "trel" or name == "orel":
                r = args[0].number
                rel_i[r].append(args[1].number)
                rel_j[r].append(args[2].number)
            elif name == "nexec":
                nexec[args[0].number].append(args[1].number)
            elif name == "viol":
                viol[args[0].number].append(args[1].number)
            elif name == "hier":
                hier.append((_to_py(args[0]), _to_py(args[1])))
    results = []
    for g in program.groups:
        n_local, n_act = kb_sizes[g.index]
        mask = np.zeros(n_local * max(n_act, 1), dtype=bool)
        mask[np.asarray(nexec[g.index], dtype=np.int64)] = True
        rows = np.asarray(out_r[g.index], dtype=np.int64)
        cols = np.asarray(out_c[g.index], dtype=np.int64)
        order = np.lexsort((cols, rows))  # canonical order: results never depend on clingo's
        results.append(GroupResult(g, mask.reshape(n_local, max(n_act, 1)), rows[order],
                                   cols[order], np.unique(np.asarray(viol[g.index],
                                                                     dtype=np.int64))))
    relations = {}
    for r in range(len(program.table_relations)):
        i = np.asarray(rel_i.get(r, []), dtype=np.int64)
        j = np.asarray(rel_j.get(r, []), dtype=np.int64)
        order = np.lexsort((j, i))
        relations[r] = (i[order], j[order])
    hierarchy = tuple(sorted(hier)) if program.hierarchy_relation is not None else None
    return Diagram(program, tuple(results), relations, hierarchy, tuple(diags))


def _map_messages(messages, program: AspProgram) -> list[Diagnostic]:
    import clingo

    out: list[Diagnostic] = []
    for code, text in messages:
        m = _MESSAGE.match(text)
        span: Span | None = None
        if m is not None and m.group("file") == "<block>":
            line = int(m.group("l1"))
            if 1 <= line <= len(program.source_map):
                span = program.source_map[line - 1]
        if code == clingo.MessageCode.AtomUndefined:
            if span is None:
                continue  # an internal optional predicate; declared with #defined
            atom = text.split("\n", 1)[1].strip() if "\n" in text else text
            out.append(Diagnostic.make(
                D.EMPTY_RELATION, f"no pair and no rule gives '{_unmangle(atom)}' any tuple: "
                "it is always false", span))
            continue
        if span is None:
            raise GroundingError(f"clingo reported a problem in khc's generated program: {text}")
        level = m.group("level") if m else "error"
        msg = m.group("msg").split("\n")[0] if m else text
        if level == "error":
            out.append(Diagnostic.make(D.ASP_ERROR, f"the ASP solver rejects this: {msg}", span))
        else:
            out.append(Diagnostic.make(D.ASP_WARNING, f"the ASP solver warns: {msg}", span))
    return out


def _unmangle(atom: str) -> str:
    atom = re.sub(r"\b[rsd]_(?:\d+_)?", "", atom)
    return re.sub(r"\bU_", "", atom).replace('"', "")
