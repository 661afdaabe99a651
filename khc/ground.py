"""Ground stage: the lowered program → the transition diagram, with clingo.

The only module that imports clingo. One ``ground`` call derives everything (the program is
stratified, so its single answer set is computed by the grounder; the solve call only reads
it). clingo's messages are captured with a logger and come back as diagnostics at the ``.kh``
line the offending rule came from (``AspProgram.source_map``); messages about lines khc
generated itself are internal errors, never blamed on the user.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from itertools import groupby
from operator import itemgetter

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
    #: rows ``l * A_g + a`` where deterministic laws give the variable two values
    conflicts: np.ndarray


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

    with ctl.solve(yield_=True) as handle:
        model = next(iter(handle), None)
        if model is None:  # a stratified program always has one model
            raise GroundingError("the generated program has no answer set")
        # One string for the whole model, split by one regex per predicate: about twice as
        # fast as reading 10^5 symbols' arguments one by one through the API.
        shown = model_text(model)
    found = _int_atoms(shown)
    nexec = _by_first(_as_array(found, "nexec", 2))
    outs = _as_array(found, "out", 3)
    viol = _by_first(_as_array(found, "viol", 2))
    conflicts = _by_first(_as_array(found, "conflict", 2))
    rels = np.concatenate([_as_array(found, "trel", 3), _as_array(found, "orel", 3)])
    hier = [(_string(a), _string(b)) for a, b in _HIER.findall(shown)] \
        if program.hierarchy_relation is not None else []
    results = []
    for g in program.groups:
        n_local, n_act = kb_sizes[g.index]
        mask = np.zeros(n_local * max(n_act, 1), dtype=bool)
        mask[nexec.get(g.index, np.zeros(0, dtype=np.int64))] = True
        mine = outs[outs[:, 0] == g.index]
        order = np.lexsort((mine[:, 2], mine[:, 1]))  # canonical: never clingo's order
        results.append(GroupResult(g, mask.reshape(n_local, max(n_act, 1)), mine[order, 1],
                                   mine[order, 2],
                                   np.unique(viol.get(g.index, np.zeros(0, dtype=np.int64))),
                                   np.unique(conflicts.get(g.index,
                                                           np.zeros(0, dtype=np.int64)))))
    relations = {}
    for r in range(len(program.table_relations)):
        mine = rels[rels[:, 0] == r]
        order = np.lexsort((mine[:, 2], mine[:, 1]))
        relations[r] = (mine[order, 1], mine[order, 2])
    hierarchy = tuple(sorted(hier)) if program.hierarchy_relation is not None else None
    return Diagram(program, tuple(results), relations, hierarchy, tuple(diags))


def model_text(model) -> str:
    """``str(model)`` (the shown symbols, space-separated), 3-4x faster on large models.

    clingo's ``Model.__str__`` wraps every symbol in a Python object and allocates two cffi
    buffers per symbol; here the symbols stay raw and one buffer is reused. This goes through
    clingo's C API as its own Python module binds it (``clingo._internal``); where that is not
    available (another clingo build), it falls back to ``str(model)``, which gives the same
    text (``tests/test_ground.py`` compares the two)."""
    try:
        from clingo._internal import _ffi, _lib

        rep = model._rep
        show = _lib.clingo_show_type_shown
        n = _ffi.new("size_t*")
        if not _lib.clingo_model_symbols_size(rep, show, n):
            return str(model)
        symbols = _ffi.new("clingo_symbol_t[]", n[0])
        if not _lib.clingo_model_symbols(rep, show, symbols, n[0]):
            return str(model)
    except (ImportError, AttributeError, TypeError):
        return str(model)
    size_of, write, string = (_lib.clingo_symbol_to_string_size, _lib.clingo_symbol_to_string,
                              _ffi.string)
    # one buffer far longer than khc's shown atoms (integers, the hierarchy's value names):
    # each symbol is written without asking its length first, and read up to its NUL; one
    # that does not fit fails (clingo writes nothing then) and is sized and written again
    cap = 4096
    buf = _ffi.new("char[]", cap)
    parts = []
    for sym in _ffi.unpack(symbols, n[0]):
        if not write(sym, buf, cap):
            if not size_of(sym, n):
                return str(model)
            cap = max(2 * cap, n[0])
            buf = _ffi.new("char[]", cap)
            if not write(sym, buf, cap):
                return str(model)
        parts.append(string(buf))
    return b" ".join(parts).decode()


_HIER = re.compile(r'\bhier\(("(?:[^"\\]|\\.)*"|-?\d+),("(?:[^"\\]|\\.)*"|-?\d+)\)')


_INT_ATOM = re.compile(r"\b(nexec|out|trel|orel|viol|conflict)\(([-0-9,]+)\)")


def _int_atoms(shown: str) -> dict[str, list[str]]:
    """The argument texts of every integer atom khc shows, by predicate, comma-joined in
    chunks: one regex pass over the model's text, grouped run by run (clingo lists a
    predicate's atoms together, so there are a few runs, not one per atom)."""
    out: dict[str, list[str]] = {}
    for name, run in groupby(_INT_ATOM.findall(shown), key=itemgetter(0)):
        out.setdefault(name, []).append(",".join(map(itemgetter(1), run)))
    return out


def _as_array(found: dict[str, list[str]], name: str, arity: int) -> np.ndarray:
    """``(n, arity)`` int64 array of the arguments of every ``name/arity`` atom."""
    chunks = found.get(name)
    if not chunks:
        return np.zeros((0, arity), dtype=np.int64)
    text = ",".join(chunks)
    flat = np.fromstring(text, dtype=np.int64, sep=",")  # parsed in C
    if flat.size != text.count(",") + 1:  # never for clingo's integers; but never guess
        flat = np.array(text.split(","), dtype=np.int64)
    return flat.reshape(-1, arity)


def _by_first(rows: np.ndarray) -> dict[int, np.ndarray]:
    return {int(g): rows[rows[:, 0] == g, 1] for g in np.unique(rows[:, 0])}


def _string(text: str) -> str | int:
    if text.startswith('"'):
        return text[1:-1].replace('\\"', '"').replace("\\\\", "\\")
    return int(text)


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
