"""Read and write Cassandra ``.pomdp`` files (the format of pomdp-solve and APPL SARSOP).

The rules are those of ``/work/shared/formats/cassandra.md`` (the reference parsers' behaviour);
where khc departs from the reference, ``docs/cassandra.md`` says so and why.

Public API::

    read(path) -> POMDP                 loads(text, source="<string>") -> POMDP
    write(model, path) -> None          dumps(model) -> str
    models_equal(a, b) -> bool          (bit-for-bit comparison, for round-trip tests)

Every malformed input raises :class:`khc.errors.InputError` with ``path``, ``line`` and
``column`` (1-based; columns count characters, a tab is one column).

How the reader works, in three passes:

1. one ``re.findall`` turns the text into a list of token strings (comments dropped); token
   positions are *not* tracked, they are recomputed by re-scanning the text only when an error
   is reported;
2. a hand-written recursive-descent parser walks the list once. T and O entries go to a
   :class:`_Sink` as COO triples in file order (later entries win when resolved);
   statements that would expand to many zeros (``T: * : * : * 0``, ``identity``, rows with
   wildcards) become *barriers* that clear earlier entries instead of writing the zeros;
   R lines become an ordered list of records, as in the reference parsers;
3. the COO triples are resolved (last write wins, numpy stable sort), rows are checked, and the
   reward records are evaluated with numpy (per action, per wildcard pattern, a sorted key
   table and ``searchsorted``: the last matching record wins).
"""

from __future__ import annotations

import math
import os
import re
from typing import Literal

import numpy as np
import scipy.sparse as sp

from khc.errors import InputError, UsageError
from khc.fsutil import atomic_write_text
from khc.pomdp.model import POMDP, Matrix, as_dense

__all__ = ["read", "loads", "dumps", "write", "models_equal", "EPSILON", "DENSE_MAX_ENTRIES",
           "R_OBS_MAX_ENTRIES"]

#: Row sums of T and O, and the start belief, must be 1 within this absolute tolerance
#: (the reference parsers' ``EPSILON``). Rows are used as written, not renormalised.
EPSILON = 1e-5

#: Models with ``A * S * S`` at most this many entries get dense ``ndarray`` matrices; larger
#: ones get ``scipy.sparse.csr_array`` (TagAvoid, 5 x 870 x 870 = 3.8M, is dense; fourth,
#: 4 x 1052 x 1052 = 4.4M, is sparse). 2**22 doubles is 32 MiB per stacked array.
DENSE_MAX_ENTRIES = 1 << 22

#: Rewards that really depend on the observation are held in the dense ``(A, S, S, O)`` array
#: ``POMDP.R_obs``; a file that needs a larger one is refused rather than silently averaged.
R_OBS_MAX_ENTRIES = 1 << 25

#: A start vector whose sum is off 1 by more than this (but within :data:`EPSILON`) is divided
#: by its sum: SARSOP fails on start vectors that sum to 0.999999. The threshold sits far above
#: the rounding error of a renormalised vector, so reading what :func:`dumps` wrote is stable.
START_RENORMALISE_ABOVE = 1e-10

#: Largest count accepted in ``states:`` / ``actions:`` / ``observations:`` (a guard against
#: a typo allocating gigabytes; the largest benchmark has 7681 states). 10^6 states read in
#: ~1-2 s; 10^7, given by a count in a file of a few bytes, took ~100 s (found by fuzzing).
MAX_ELEMENTS = 1_000_000

#: Largest ``actions:`` accepted: a model holds one matrix per action, so each action costs
#: Python objects, and 10^6 of them took ~45 s to read (the benchmarks have at most 6).
MAX_ACTIONS = 10_000

#: Most T or O entries one file may expand to (wildcards, ``uniform``, rows and matrices,
#: before zeros are dropped): each held entry costs ~40 bytes until the matrices are built, so
#: this is ~700 MB. ``states: 100000 ... T: * uniform`` (10^10 entries) is refused here.
MAX_ENTRIES = 1 << 24

RESERVED = frozenset(
    "discount values states actions observations T O R uniform identity reward cost start "
    "include exclude reset".split())
_PREAMBLE = ("discount", "values", "states", "actions", "observations")
_SECTION_START = frozenset(("T", "O", "R", ""))
_DIGITS = frozenset("0123456789")
_NAME_RE = re.compile(r"[A-Za-z][A-Za-z0-9_\-]*\Z")

# One pass over the text. Group 1 is a token; a match without it is a comment. Every
# non-whitespace character is part of some match, so an illegal character becomes a
# one-character token that the parser rejects with its position.
_TOKEN_RE = re.compile(
    r"#[^\n]*"
    r"|([0-9]+(?:\.[0-9]*)?(?:[eE][+-]?[0-9]+)?"  # INT or FLOAT (".5" is not a number)
    r"|[A-Za-z][A-Za-z0-9_\-]*"  # STRING or reserved word
    r"|[^ \t\r\n])")  # ':' '*' '+' '-' or an illegal character

_KIND_PLURAL = {"state": "states", "action": "actions", "observation": "observations"}


# ---------------------------------------------------------------------------------------------
# public API

def read(path: str | os.PathLike[str]) -> POMDP:
    """Read a ``.pomdp`` file.

    >>> m = read("tests/data/pomdp/Tiger.pomdp")      # doctest: +SKIP
    >>> m.states, m.discount
    (('tiger-left', 'tiger-right'), 0.95)
    """
    source = os.fspath(path)
    try:
        with open(source, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise InputError(f"cannot read the file: {exc.strerror or exc}", path=source) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        head = data[:exc.start]
        line = head.count(b"\n") + 1
        col = len(head) - (head.rfind(b"\n") + 1) + 1
        raise InputError(f"the file is not text (byte 0x{data[exc.start]:02x} is not UTF-8)",
                         path=source, line=line, column=col) from None
    return loads(text, source)


def loads(text: str, source: str = "<string>") -> POMDP:
    """Parse the text of a ``.pomdp`` file; ``source`` names it in error messages.

    >>> m = loads("discount: 0.9 values: reward states: 1 actions: a observations: o "
    ...           "T: a identity O: a uniform")
    >>> m.states, m.actions, m.observations
    (('0',), ('a',), ('o',))
    """
    return _Parser(text, source).parse()


def write(model: POMDP, path: str | os.PathLike[str]) -> None:
    """Write ``model`` to ``path`` atomically (a temporary file in the same folder, then
    ``os.replace``), so readers never see a half-written file."""
    atomic_write_text(path, dumps(model))


def dumps(model: POMDP) -> str:
    """The Cassandra text of ``model``; :func:`loads` gives back an identical model.

    Floats are written with ``repr`` (shortest text that reads back bit-identical), names
    as explicit lists (``states: n`` only when the names are exactly ``"0" .. "n-1"``), and
    ``discount:`` and ``values:`` always. Raises :class:`UsageError` for a model the format
    cannot hold (names that are not Cassandra identifiers, non-finite numbers).
    """
    return _Writer(model).text()


def models_equal(a: POMDP, b: POMDP) -> bool:
    """True when the two models are the same bit for bit: names, discount, values, start,
    T, Z, R and R_obs (dense and sparse storage of the same matrix compare equal; ``meta``
    is ignored)."""
    if (a.states, a.actions, a.observations, a.values) != (
            b.states, b.actions, b.observations, b.values):
        return False
    if not _same_bits(np.float64(a.discount), np.float64(b.discount)):
        return False
    if not _same_bits(np.asarray(a.start, dtype=float), np.asarray(b.start, dtype=float)):
        return False
    for ma, mb in zip(a.T + a.Z + a.R, b.T + b.Z + b.R):
        if not _same_matrix(ma, mb):
            return False
    if len(a.T + a.Z + a.R) != len(b.T + b.Z + b.R):
        return False
    if (a.R_obs is None) != (b.R_obs is None):
        return False
    return a.R_obs is None or _same_bits(a.R_obs, b.R_obs)


def _same_bits(x: np.ndarray, y: np.ndarray) -> bool:
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    return x.shape == y.shape and bool(np.array_equal(x.view(np.int64), y.view(np.int64)))


def _canonical_csr(m: Matrix) -> sp.csr_array:
    c = sp.csr_array(m, dtype=np.float64, copy=True)
    c.sum_duplicates()
    c.eliminate_zeros()
    c.sort_indices()
    return c


def _same_matrix(x: Matrix, y: Matrix) -> bool:
    if x.shape != y.shape:
        return False
    if not sp.issparse(x) and not sp.issparse(y):
        return _same_bits(x, y)
    cx, cy = _canonical_csr(x), _canonical_csr(y)
    return (np.array_equal(cx.indptr, cy.indptr) and np.array_equal(cx.indices, cy.indices)
            and _same_bits(cx.data, cy.data))


# ---------------------------------------------------------------------------------------------
# reader

class _Numbered:
    """The name → index map of a kind given by a count (``states: 1000000``): the indices'
    decimal strings and ``*``, answered without building a dict of ``n`` entries (which took
    ~3 s of a 4 s read at 10^6 states)."""

    __slots__ = ("n",)

    def __init__(self, n: int) -> None:
        self.n = n

    def get(self, key: str, default=None):
        if key == "*":
            return -1
        if key.isdigit() and key.isascii() and (key == "0" or key[0] != "0") \
                and len(key) <= len(str(self.n)) and int(key) < self.n:
            return int(key)
        return default


class _TooLarge(Exception):
    """A T or O statement that would expand past :data:`MAX_ENTRIES` (made an
    :class:`InputError` at that statement by the parser)."""

    def __init__(self, label: str, total: int, tok: int) -> None:
        super().__init__(label, total, tok)
        self.label, self.total, self.tok = label, total, tok


class _Sink:
    """T or O entries in file order, resolved at the end (the last write of an entry wins).

    Single entries are appended to Python lists (cheap); expansions of wildcards, rows and
    keywords are appended as numpy chunks. A *barrier* ``(position, a, r, c)`` (-1 = all)
    zeroes every entry written before ``position`` in that block: it stands for the zeros of
    a statement without materialising them.
    """

    __slots__ = ("label", "n_rows", "n_cols", "la", "lr", "lc", "lv", "lt", "chunks", "count",
                 "barriers")

    def __init__(self, label: str, n_rows: int, n_cols: int) -> None:
        self.label = label
        self.n_rows = n_rows
        self.n_cols = n_cols
        self.la: list[int] = []
        self.lr: list[int] = []
        self.lc: list[int] = []
        self.lv: list[float] = []
        self.lt: list[int] = []
        self.chunks: list[tuple[np.ndarray, ...]] = []
        self.count = 0
        self.barriers: list[tuple[int, int, int, int]] = []

    def _grow(self, n: int, tok: int) -> None:
        """Count ``n`` more entries, refusing past :data:`MAX_ENTRIES`."""
        if self.count + len(self.lv) + n > MAX_ENTRIES:
            raise _TooLarge(self.label, self.count + len(self.lv) + n, tok)

    def _flush(self) -> None:
        if self.lv:
            self.count += len(self.lv)
            self.chunks.append((np.array(self.la, dtype=np.int64), np.array(self.lr, dtype=np.int64),
                                np.array(self.lc, dtype=np.int64), np.array(self.lv, dtype=np.float64),
                                np.array(self.lt, dtype=np.int64)))
            self.la, self.lr, self.lc, self.lv, self.lt = [], [], [], [], []

    def block(self, n_actions: int, a: int, r: int, c: int, values: np.ndarray, tok: int,
              explicit_count: int) -> None:
        """Assign ``values`` (broadcast to ``(actions, rows, cols)``) to the block
        ``a x r x c`` (each an index or -1 for all)."""
        acts = np.arange(n_actions) if a < 0 else np.array([a])
        rows = np.arange(self.n_rows) if r < 0 else np.array([r])
        cols = np.arange(self.n_cols) if c < 0 else np.array([c])
        total = acts.size * rows.size * cols.size
        self._grow(total, tok)
        full = np.broadcast_to(values, (acts.size, rows.size, cols.size))
        if total <= max(explicit_count, 1):
            keep = None  # no multiplication: write the zeros too, in file order
        else:
            keep = full != 0
        self._flush()
        if keep is None:
            ia, ir, ic = (x.ravel() for x in np.indices(full.shape))
            vv = np.array(full, dtype=np.float64).ravel()
        else:
            if not keep.all():
                self.barriers.append((self.count, a, r, c))
            ia, ir, ic = np.nonzero(keep)
            vv = np.asarray(full)[keep].astype(np.float64)
        if vv.size:
            self.chunks.append((acts[ia].astype(np.int64), rows[ir].astype(np.int64),
                                cols[ic].astype(np.int64), vv,
                                np.full(vv.size, tok, dtype=np.int64)))
        self.count += vv.size

    def identity(self, n_actions: int, a: int, tok: int) -> None:
        """``T: a identity`` as its diagonal and a barrier (the zeros off it), never the dense
        ``S x S`` block (10^10 entries at 10^5 states)."""
        acts = np.arange(n_actions) if a < 0 else np.array([a])
        n = self.n_rows
        self._grow(acts.size * n, tok)
        self._flush()
        self.barriers.append((self.count, a, -1, -1))
        diag = np.tile(np.arange(n, dtype=np.int64), acts.size)
        self.chunks.append((np.repeat(acts.astype(np.int64), n), diag, diag.copy(),
                            np.ones(diag.size), np.full(diag.size, tok, dtype=np.int64)))
        self.count += diag.size

    def resolve(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(keys, values, statement tokens)`` of the winning writes, sorted by key
        ``(a * n_rows + r) * n_cols + c``; zero values are still present."""
        self._flush()
        if self.chunks:
            a, r, c, v, t = (np.concatenate(x) for x in zip(*self.chunks))
        else:
            a = r = c = t = np.zeros(0, dtype=np.int64)
            v = np.zeros(0)
        self.chunks = [(a, r, c, v, t)]
        alive = np.ones(v.size, dtype=bool)
        for pos, ba, br, bc in self.barriers:
            if pos == 0:
                continue
            hit = np.ones(pos, dtype=bool)
            if ba >= 0:
                hit &= a[:pos] == ba
            if br >= 0:
                hit &= r[:pos] == br
            if bc >= 0:
                hit &= c[:pos] == bc
            alive[:pos] &= ~hit
        keys = (a * self.n_rows + r) * self.n_cols + c
        idx = np.flatnonzero(alive)
        order = idx[np.argsort(keys[idx], kind="stable")]
        sk = keys[order]
        last = np.ones(sk.size, dtype=bool)
        last[:-1] = sk[1:] != sk[:-1]
        win = order[last]
        return keys[win], v[win], t[win]


class _Parser:
    def __init__(self, text: str, source: str) -> None:
        self.text = text
        self.source = source
        self.toks: list[str] = [t for t in _TOKEN_RE.findall(text) if t]
        self.n = len(self.toks)
        self.toks.extend([""] * 16)  # end-of-file sentinels: never a valid token
        self.decl: dict[str, int] = {}  # preamble keyword -> token index
        self.discount = 1.0
        self.values: Literal["reward", "cost"] = "reward"
        self.names: dict[str, tuple[str, ...]] = {}
        self.numbered: dict[str, bool] = {}
        self.maps: dict[str, dict[str, int]] = {}
        self.start: np.ndarray | None = None
        self.start_seen = False

    # -- errors ---------------------------------------------------------------------------
    def _offset(self, k: int) -> int:
        count = 0
        last_end = 0
        for m in _TOKEN_RE.finditer(self.text):
            if m.group(1) is None:
                continue
            if count == k:
                return m.start()
            count += 1
            last_end = m.end()
        return last_end

    def error(self, message: str, k: int) -> InputError:
        off = self._offset(k)
        line = self.text.count("\n", 0, off) + 1
        col = off - (self.text.rfind("\n", 0, off) + 1) + 1
        return InputError(message, path=self.source, line=line, column=col)

    def describe(self, k: int) -> str:
        t = self.toks[k]
        if t == "":
            return "the end of the file"
        if t[0] in _DIGITS:
            return f"the number {t}"
        if t[0].isalpha():
            return f"the reserved word '{t}'" if t in RESERVED else f"'{t}'"
        if t in ":*+-":
            return f"'{t}'"
        return f"an illegal character {t!r}"

    def unexpected(self, k: int, expected: str) -> InputError:
        t = self.toks[k]
        if t == ".":
            nxt = self.toks[k + 1]
            hint = f" (write 0.{nxt}, not .{nxt})" if nxt[:1] in _DIGITS else ""
            return self.error(f"illegal character '.'{hint}", k)
        if t and not t[0].isalnum() and t not in ":*+-":
            return self.error(f"illegal character {t!r}", k)
        return self.error(f"expected {expected}, found {self.describe(k)}", k)

    # -- small pieces ---------------------------------------------------------------------
    def colon(self, k: int, after: str) -> None:
        if self.toks[k] != ":":
            raise self.unexpected(k, f"':' after {after}")

    def number(self, k: int, what: str) -> tuple[float, int]:
        """An optionally signed number at token ``k``; returns (value, next index)."""
        t = self.toks[k]
        sign = 1.0
        j = k
        if t == "-" or t == "+":
            sign = -1.0 if t == "-" else 1.0
            j = k + 1
            t = self.toks[j]
        if t[:1] not in _DIGITS:
            raise self.unexpected(j, what)
        v = float(t)
        if not math.isfinite(v):
            raise self.error(f"the number {t} is too large", j)
        return (-v if sign < 0 else v), j + 1

    def prob(self, k: int, what: str) -> float:
        t = self.toks[k]
        if t[:1] in _DIGITS:
            p = float(t)
            if p > 1.0:
                raise self.error(f"probability {t} is greater than 1", k)
            return p
        if t == "-":
            raise self.error("a probability cannot be negative (no sign is allowed here)", k)
        if t == ":":
            raise self.error(f"unexpected ':' before {what} (write e.g. 'T: a : s : s2 0.5', "
                             "with no colon before the number)", k)
        raise self.unexpected(k, what)

    def probs(self, k: int, count: int, what: str, stmt: int) -> tuple[np.ndarray, int]:
        """Exactly ``count`` probabilities from token ``k``; returns (values, next index)."""
        toks = self.toks
        end = k
        digits = _DIGITS
        while toks[end][:1] in digits:
            end += 1
        got = end - k
        if got < count:
            if toks[end] not in _SECTION_START:
                if toks[end] == "-":
                    raise self.error("a probability cannot be negative (no sign is allowed here)",
                                     end)
                raise self.unexpected(end, f"{count} probabilities for {what}")
            raise self.error(f"{what} has {got} probabilit{'y' if got == 1 else 'ies'}, "
                             f"needs {count}", stmt)
        if got > count:
            raise self.error(f"{what} has {got} probabilities, needs {count} "
                             "(the first extra value is here)", k + count)
        vals = np.array([float(x) for x in toks[k:end]], dtype=np.float64)
        if count and vals.max() > 1.0:
            bad = int(np.argmax(vals > 1.0))
            raise self.error(f"probability {toks[k + bad]} is greater than 1", k + bad)
        return vals, end

    def numbers(self, k: int, count: int, what: str, stmt: int) -> tuple[np.ndarray, int]:
        """Exactly ``count`` optionally signed numbers from token ``k``."""
        toks = self.toks
        vals: list[float] = []
        j = k
        first_extra = None
        while True:
            t = toks[j]
            if t == "-" or t == "+":
                u = toks[j + 1]
                if u[:1] not in _DIGITS:
                    raise self.unexpected(j + 1, f"a number after '{t}'")
                if len(vals) == count and first_extra is None:
                    first_extra = j
                v = float(u)
                if not math.isfinite(v):
                    raise self.error(f"the number {u} is too large", j + 1)
                vals.append(-v if t == "-" else v)
                j += 2
            elif t[:1] in _DIGITS:
                if len(vals) == count and first_extra is None:
                    first_extra = j
                v = float(t)
                if not math.isfinite(v):
                    raise self.error(f"the number {t} is too large", j)
                vals.append(v)
                j += 1
            else:
                break
        if len(vals) < count:
            if toks[j] not in _SECTION_START:
                raise self.unexpected(j, f"{count} numbers for {what}")
            raise self.error(f"{what} has {len(vals)} value{'' if len(vals) == 1 else 's'}, "
                             f"needs {count}", stmt)
        if len(vals) > count:
            raise self.error(f"{what} has {len(vals)} values, needs {count} "
                             "(the first extra value is here)", first_extra)
        return np.array(vals, dtype=np.float64), j

    def ref(self, k: int, kind: str) -> int:
        """An action / state / observation at token ``k``: its index, or -1 for ``*``."""
        idx = self.maps[kind].get(self.toks[k])
        if idx is not None:
            return idx
        t = self.toks[k]
        n = len(self.names[kind])
        plural = _KIND_PLURAL[kind]
        if t[:1] in _DIGITS:
            if not t.isdigit():
                raise self.error(f"expected {kind} name or number, found the number {t}", k)
            if int(t) < n:
                return int(t)
            raise self.error(f"{kind} number {t} is out of range: there are {n} {plural}, "
                             f"numbered 0..{n - 1}", k)
        if t[:1].isalpha():
            if t in RESERVED:
                raise self.error(f"expected {kind}, found the reserved word '{t}'", k)
            if self.numbered[kind]:
                raise self.error(f"unknown {kind} '{t}': this file numbers its {plural} "
                                 f"0..{n - 1} ({plural}: {n})", k)
            raise self.error(f"unknown {kind} '{t}'", k)
        raise self.unexpected(k, f"{kind} (a name, a number or '*')")

    # -- file structure -------------------------------------------------------------------
    def parse(self) -> POMDP:
        try:
            return self._parse()
        except _TooLarge as exc:
            raise self.error(f"the {exc.label} entries expand to {exc.total:,}, more than khc "
                             f"reads ({MAX_ENTRIES:,})", exc.tok) from None

    def _parse(self) -> POMDP:
        i = self.preamble(0)
        if self.toks[i] == "start":
            self.start_seen = True
            i = self.start_section(i)
        else:
            self.start = np.full(self.nS, 1.0 / self.nS)
        self.specs(i)
        return self.build()

    def preamble(self, i: int) -> int:
        toks = self.toks
        while toks[i] in _PREAMBLE:
            key = toks[i]
            if key in self.decl:
                first = self.decl[key]
                line = self.text.count("\n", 0, self._offset(first)) + 1
                raise self.error(f"'{key}:' appears twice (first on line {line})", i)
            self.decl[key] = i
            self.colon(i + 1, f"'{key}'")
            if key == "discount":
                v, j = self.number(i + 2, "a number after 'discount:'")
                if not 0.0 <= v <= 1.0:
                    raise self.error(f"discount {v!r} is outside [0, 1]", i + 2)
                self.discount = v
                i = j
            elif key == "values":
                t = toks[i + 2]
                if t not in ("reward", "cost"):
                    raise self.unexpected(i + 2, "'reward' or 'cost' after 'values:'")
                self.values = t  # type: ignore[assignment]
                i += 3
            else:
                i = self.elements(i, key[:-1])
        for key in _PREAMBLE:
            if key not in self.decl:
                found = f"'{toks[i]}'" if toks[i] else "the end of the file"
                extra = " (files without observations are MDPs, which khc does not read)" \
                    if key == "observations" else ""
                raise self.error(f"missing '{key}:'{extra}: the preamble (discount, values, "
                                 f"states, actions, observations) must be complete before "
                                 f"{found}", i)
        self.nS = len(self.names["state"])
        self.nA = len(self.names["action"])
        self.nO = len(self.names["observation"])
        return i

    def elements(self, i: int, kind: str) -> int:
        """``states:`` / ``actions:`` / ``observations:`` at token ``i``."""
        toks = self.toks
        j = i + 2
        t = toks[j]
        plural = _KIND_PLURAL[kind]
        if t[:1] in _DIGITS:
            if not t.isdigit():
                raise self.error(f"expected a count or a list of {kind} names after "
                                 f"'{plural}:', found the number {t}", j)
            n = int(t)
            if n < 1:
                raise self.error(f"a model needs at least one {kind}", j)
            if n > MAX_ELEMENTS:
                raise self.error(f"{n} {plural} is more than khc reads (at most {MAX_ELEMENTS})",
                                 j)
            if kind == "action" and n > MAX_ACTIONS:
                raise self.error(f"{n} actions is more than khc reads (at most {MAX_ACTIONS})",
                                 j)
            names = tuple(str(x) for x in range(n))
            self.numbered[kind] = True
            j += 1
            if toks[j][:1].isalpha() and toks[j] not in RESERVED:
                raise self.error(f"unexpected name '{toks[j]}' after '{plural}: {t}': give either "
                                 "a count or a list of names (a name cannot start with a digit)",
                                 j)
        else:
            seen: dict[str, int] = {}
            while True:
                t = toks[j]
                if not t[:1].isalpha() or t in RESERVED:
                    break
                if t in seen:
                    raise self.error(f"{kind} name '{t}' is listed twice", j)
                seen[t] = j
                j += 1
            if t in RESERVED:
                nxt = toks[j + 1]
                ends = (nxt == ":" and t in ("discount", "values", "states", "actions",
                                             "observations", "start", "T", "O", "R")) or (
                    t == "start" and nxt in ("include", "exclude"))
                if not ends:
                    raise self.error(f"'{t}' is a reserved word and cannot be a {kind} name", j)
            elif t != "":
                if not seen:
                    raise self.unexpected(j, f"a count or a list of {kind} names after "
                                          f"'{plural}:'")
                raise self.unexpected(j, f"a {kind} name")
            if not seen:
                raise self.unexpected(j, f"a count or a list of {kind} names after '{plural}:'")
            names = tuple(seen)
            self.numbered[kind] = False
            if kind == "action" and len(names) > MAX_ACTIONS:
                raise self.error(f"{len(names)} actions is more than khc reads (at most "
                                 f"{MAX_ACTIONS})", i + 2)
        self.names[kind] = names
        if self.numbered[kind]:
            self.maps[kind] = _Numbered(len(names))
            return j
        m = {str(x): x for x in range(len(names))}
        m.update({nm: x for x, nm in enumerate(names)})
        m["*"] = -1
        self.maps[kind] = m
        return j

    def start_section(self, i: int) -> int:
        toks = self.toks
        nS = self.nS
        mode = toks[i + 1]
        if mode in ("include", "exclude"):
            self.colon(i + 2, f"'start {mode}'")
            j = i + 3
            chosen: set[int] = set()
            while toks[j] not in _SECTION_START:
                if toks[j] == "*":
                    raise self.error(f"'*' is not allowed in 'start {mode}:'; list the states", j)
                chosen.add(self.ref(j, "state"))
                j += 1
            if not chosen:
                raise self.unexpected(j, f"a state after 'start {mode}:'")
            mask = np.zeros(nS, dtype=bool)
            mask[list(chosen)] = True
            if mode == "exclude":
                mask = ~mask
            k = int(mask.sum())
            if k == 0:
                raise self.error("'start exclude:' leaves no state with any probability", i)
            self.start = np.where(mask, 1.0 / k, 0.0)
            return j
        self.colon(i + 1, "'start'")
        t = toks[i + 2]
        if t == "uniform":
            self.start = np.full(nS, 1.0 / nS)
            return i + 3
        if t[:1].isalpha() and t not in RESERVED:
            s = self.ref(i + 2, "state")
            if toks[i + 3][:1].isalpha() and toks[i + 3] not in RESERVED:
                raise self.error("'start:' takes one state name; write 'start include: "
                                 "s1 s2 ...' for several", i + 3)
            self.start = np.zeros(nS)
            self.start[s] = 1.0
            return i + 3
        vals, j = self.probs(i + 2, nS, "the start belief", i)
        total = math.fsum(vals)
        if abs(total - 1.0) > EPSILON:
            raise self.error(f"the start belief sums to {total:.10g}, not 1 "
                             f"(tolerance {EPSILON})", i)
        if abs(total - 1.0) > START_RENORMALISE_ABOVE:
            vals = vals / total
        self.start = vals
        return j

    def specs(self, i: int) -> None:
        toks = self.toks
        n = self.n
        nA, nS, nO = self.nA, self.nS, self.nO
        self.dense = nA * nS * nS <= DENSE_MAX_ENTRIES
        T = self.T = _Sink("T", nS, nS)
        Z = self.Z = _Sink("O", nS, nO)
        # reward records, in file order: a, s, s2, o (-1 = any), pool offset, s2/o strides
        self.r_rec: list[tuple[int, int, int, int, int, int, int]] = []
        self.r_pool: list[float] = []
        self.r_chunks: list[np.ndarray] = []
        self.r_tok: list[int] = []
        amap, smap, omap = self.maps["action"], self.maps["state"], self.maps["observation"]
        while i < n:
            t = toks[i]
            if t == "T" or t == "O":
                acc, cmap, ncols = (T, smap, nS) if t == "T" else (Z, omap, nO)
                # fast path: T: a : s : s2 p (O: a : s2 : o p), named or numbered, no wildcard
                if toks[i + 1] == ":" and toks[i + 3] == ":" and toks[i + 5] == ":":
                    a = amap.get(toks[i + 2])
                    r = smap.get(toks[i + 4])
                    c = cmap.get(toks[i + 6])
                    if a is not None and r is not None and c is not None \
                            and a >= 0 and r >= 0 and c >= 0:
                        p = self.prob(i + 7, "a probability")
                        acc.la.append(a)
                        acc.lr.append(r)
                        acc.lc.append(c)
                        acc.lv.append(p)
                        acc.lt.append(i)
                        i += 8
                        continue
                i = self.tz_statement(i, acc, t, cmap, ncols)
            elif t == "R":
                i = self.r_statement(i)
            elif t in _PREAMBLE:
                raise self.error(f"'{t}:' must come before 'start' and the T/O/R lines", i)
            elif t == "start":
                if self.start_seen:
                    raise self.error("'start' appears twice", i)
                raise self.error("'start' must come before the first T/O/R line", i)
            else:
                raise self.unexpected(i, "'T:', 'O:', 'R:' or the end of the file")

    def tz_statement(self, i: int, sink: _Sink, label: str, cmap: dict[str, int],
                     n_cols: int) -> int:
        """A T or O statement at token ``i`` (any form); returns the next index."""
        toks = self.toks
        nS, nA = self.nS, self.nA
        col_kind = "state" if label == "T" else "observation"
        self.colon(i + 1, f"'{label}'")
        a = self.ref(i + 2, "action")
        t = toks[i + 3]
        if t == ":":
            r = self.ref(i + 4, "state")
            t = toks[i + 5]
            if t == ":":
                c = self.ref(i + 6, col_kind)
                p = self.prob(i + 7, "a probability")
                if a >= 0 and r >= 0 and c >= 0:
                    sink.la.append(a)
                    sink.lr.append(r)
                    sink.lc.append(c)
                    sink.lv.append(p)
                    sink.lt.append(i)
                else:
                    sink.block(nA, a, r, c, np.float64(p), i, 1)
                return i + 8
            what = f"{'an' if label == 'O' else 'a'} {label} row"
            if t == "uniform":
                sink.block(nA, a, r, -1, np.full(n_cols, 1.0 / n_cols), i, 0)
                return i + 6
            if t == "reset":
                if label != "T":
                    raise self.error("the keyword 'reset' is allowed only in a T row", i + 5)
                sink.block(nA, a, r, -1, np.asarray(self.start, dtype=np.float64), i, 0)
                return i + 6
            if t == "identity":
                raise self.error("the keyword 'identity' is allowed only for a whole T matrix "
                                 "('T: a identity'), not a row", i + 5)
            if t in _SECTION_START:
                raise self.error(f"{what} needs {n_cols} probabilities, 'uniform'"
                                 + (" or 'reset'" if label == "T" else "")
                                 + f", found {self.describe(i + 5)}", i + 5)
            vals, j = self.probs(i + 5, n_cols, what, i)
            sink.block(nA, a, r, -1, vals, i, vals.size)
            return j
        if t == "uniform":
            sink.block(nA, a, -1, -1, np.full(n_cols, 1.0 / n_cols), i, 0)
            return i + 4
        if t == "identity":
            if label != "T":
                raise self.error("the keyword 'identity' is allowed only for a T matrix", i + 3)
            sink.identity(nA, a, i)
            return i + 4
        if t == "reset":
            raise self.error("the keyword 'reset' is allowed only in a T row "
                             "('T: a : s reset')", i + 3)
        what = f"{'an' if label == 'O' else 'a'} {label} matrix"
        if t in _SECTION_START:
            raise self.error(f"{what} needs {nS * n_cols} probabilities or 'uniform'"
                             + (" or 'identity'" if label == "T" else "")
                             + f", found {self.describe(i + 3)}", i + 3)
        vals, j = self.probs(i + 3, nS * n_cols, what, i)
        sink.block(nA, a, -1, -1, vals.reshape(nS, n_cols), i, vals.size)
        return j

    def r_statement(self, i: int) -> int:
        toks = self.toks
        nS, nO = self.nS, self.nO
        self.colon(i + 1, "'R'")
        a = self.ref(i + 2, "action")
        if toks[i + 3] != ":":
            raise self.unexpected(i + 3, "':' and a start state ('R: action : state ...')")
        s = self.ref(i + 4, "state")
        pool = self.r_pool
        if toks[i + 5] == ":":
            s2 = self.ref(i + 6, "state")
            if toks[i + 7] == ":":
                o = self.ref(i + 8, "observation")
                t = toks[i + 9]
                if t == ":":
                    raise self.error("unexpected ':' before the reward value", i + 9)
                v, j = self.number(i + 9, "a reward value")
                self.r_rec.append((a, s, s2, o, len(pool), 0, 0))
                pool.append(v)
            else:
                vals, j = self.numbers(i + 7, nO, "an R vector (one value per observation)", i)
                self.r_rec.append((a, s, s2, -1, len(pool), 0, 1))
                pool.extend(vals.tolist())
        else:
            vals, j = self.numbers(i + 5, nS * nO,
                                   "an R matrix (end states x observations)", i)
            self.r_rec.append((a, s, -1, -1, len(pool), nO, 1))
            pool.extend(vals.tolist())
        self.r_tok.append(i)
        return j

    # -- building the model ---------------------------------------------------------------
    def matrices(self, sink: _Sink, what: str) -> tuple[Matrix, ...]:
        nA, nS = self.nA, self.nS
        n_cols = sink.n_cols
        keys, vals, toks = sink.resolve()
        rows = keys // n_cols
        sums = np.bincount(rows, weights=vals, minlength=nA * nS)
        bad = np.flatnonzero(np.abs(sums - 1.0) > EPSILON)
        if bad.size:
            row = int(bad[0])
            a, s = divmod(row, nS)
            an, sn = self.names["action"][a], self.names["state"][s]
            state_word = "state" if what == "T" else "end state"
            here = rows == row
            if not here.any():
                raise self.error(f"{what} has no entries for action '{an}', {state_word} '{sn}': "
                                 f"every {what} row must sum to 1", self.n)
            last = int(toks[here].max())
            raise self.error(f"{what} row for action '{an}', {state_word} '{sn}' sums to "
                             f"{float(sums[row]):.10g}, not 1 (tolerance {EPSILON}); the last "
                             f"line that sets it is here", last)
        nz = vals != 0
        keys, vals = keys[nz], vals[nz]
        if self.dense:
            full = np.zeros(nA * nS * n_cols)
            full[keys] = vals
            full = full.reshape(nA, nS, n_cols)
            return tuple(full[a] for a in range(nA))
        out = []
        bounds = np.searchsorted(keys, np.arange(nA + 1) * (nS * n_cols))
        for a in range(nA):
            k = keys[bounds[a]:bounds[a + 1]] - a * nS * n_cols
            r, c = np.divmod(k, n_cols)
            indptr = np.searchsorted(r, np.arange(nS + 1)).astype(np.int64)
            m = sp.csr_array((vals[bounds[a]:bounds[a + 1]].copy(), c.astype(np.int64), indptr),
                             shape=(nS, n_cols))
            out.append(m)
        return tuple(out)

    def build(self) -> POMDP:
        T = self.matrices(self.T, "T")
        Z = self.matrices(self.Z, "O")
        R, R_obs = self.rewards(T, Z)
        return POMDP(self.names["state"], self.names["action"], self.names["observation"],
                     T, Z, R, float(self.discount), np.asarray(self.start, dtype=np.float64),
                     self.values, R_obs, {"source": self.source})

    def rewards(self, T: tuple[Matrix, ...], Z: tuple[Matrix, ...]
                ) -> tuple[tuple[Matrix, ...], np.ndarray | None]:
        nA, nS, nO = self.nA, self.nS, self.nO
        if self.r_rec:
            rec = np.array(self.r_rec, dtype=np.int64).reshape(-1, 7)
        else:
            rec = np.zeros((0, 7), dtype=np.int64)
        pool = np.array(self.r_pool, dtype=np.float64)
        obs_dep = bool(((rec[:, 3] >= 0) | (rec[:, 6] > 0)).any())
        # the (s, s2) cells to evaluate, per action
        cells: list[np.ndarray] = []
        for a in range(nA):
            if self.dense:
                cells.append(np.arange(nS * nS, dtype=np.int64))
            else:
                t = T[a]
                rows = np.repeat(np.arange(nS, dtype=np.int64), np.diff(t.indptr))
                sel = ((rec[:, 0] == a) | (rec[:, 0] < 0)) & (rec[:, 1] >= 0) & (rec[:, 2] >= 0)
                explicit = rec[sel, 1] * nS + rec[sel, 2]
                cells.append(np.unique(np.concatenate([rows * nS + t.indices, explicit])))
        n_cells = sum(c.size for c in cells)
        if obs_dep and n_cells * nO > R_OBS_MAX_ENTRIES:
            raise self.error(
                f"the rewards depend on the observation and would need {n_cells * nO} "
                f"(a, s, s', o) entries; khc holds such rewards in a dense array of at most "
                f"{R_OBS_MAX_ENTRIES}", self.r_tok[0] if self.r_tok else self.n)
        values = [self.eval_rewards(rec, pool, a, cells[a], obs_dep) for a in range(nA)]
        if obs_dep:
            constant = all(bool((v.view(np.int64) == v[:, :1].view(np.int64)).all())
                           for v in values)
            if not constant:
                if not self.dense:
                    raise self.error(
                        "the rewards depend on the observation, which khc supports only for "
                        f"models with A*S*S <= {DENSE_MAX_ENTRIES}",
                        self.r_tok[0] if self.r_tok else self.n)
                R_obs = np.stack([v.reshape(nS, nS, nO) for v in values])
                R = tuple(np.einsum("xyo,yo->xy", R_obs[a], as_dense(Z[a])) for a in range(nA))
                return R, R_obs
            values = [v[:, 0].copy() for v in values]
        if self.dense:
            return tuple(v.reshape(nS, nS) for v in values), None
        out = []
        for a in range(nA):
            v = values[a]
            nz = v != 0
            k = cells[a][nz]
            r, c = np.divmod(k, nS)
            indptr = np.searchsorted(r, np.arange(nS + 1)).astype(np.int64)
            out.append(sp.csr_array((v[nz], c, indptr), shape=(nS, nS)))
        return tuple(out), None

    def eval_rewards(self, rec: np.ndarray, pool: np.ndarray, a: int, cells: np.ndarray,
                     obs_dep: bool) -> np.ndarray:
        """Reward of every cell ``s * S + s2`` of action ``a`` (shape ``(N,)``, or ``(N, O)``
        when ``obs_dep``): the value of the last record that matches, 0 where none does."""
        nS, nO = self.nS, self.nO
        s_c, s2_c = np.divmod(cells, nS)
        if obs_dep:
            s_c = np.repeat(s_c, nO)
            s2_c = np.repeat(s2_c, nO)
            o_c = np.tile(np.arange(nO, dtype=np.int64), cells.size)
        else:
            o_c = np.zeros(cells.size, dtype=np.int64)
        winner = np.full(s_c.size, -1, dtype=np.int64)
        sel = np.flatnonzero((rec[:, 0] == a) | (rec[:, 0] < 0))
        if sel.size:
            pattern = ((rec[sel, 1] >= 0).astype(np.int64) + 2 * (rec[sel, 2] >= 0)
                       + 4 * (rec[sel, 3] >= 0))
            for pat in np.unique(pattern):
                rs = sel[pattern == pat]
                use_s, use_s2, use_o = bool(pat & 1), bool(pat & 2), bool(pat & 4)
                zr = np.zeros(rs.size, dtype=np.int64)
                rkey = ((rec[rs, 1] if use_s else zr) * nS + (rec[rs, 2] if use_s2 else zr)) * nO \
                    + (rec[rs, 3] if use_o else zr)
                ckey = ((s_c if use_s else 0) * nS + (s2_c if use_s2 else 0)) * nO \
                    + (o_c if use_o else 0)
                order = np.argsort(rkey, kind="stable")
                sk = rkey[order]
                last = np.ones(sk.size, dtype=bool)
                last[:-1] = sk[1:] != sk[:-1]
                ukeys, uidx = sk[last], rs[order][last]
                if np.ndim(ckey) == 0:
                    ckey = np.full(s_c.size, ckey, dtype=np.int64)
                pos = np.minimum(np.searchsorted(ukeys, ckey), ukeys.size - 1)
                hit = ukeys[pos] == ckey
                np.maximum(winner, np.where(hit, uidx[pos], -1), out=winner)
        out = np.zeros(s_c.size)
        w = winner >= 0
        r = winner[w]
        if r.size:
            out[w] = pool[rec[r, 4] + s2_c[w] * rec[r, 5] + o_c[w] * rec[r, 6]]
        return out.reshape(cells.size, nO) if obs_dep else out


# ---------------------------------------------------------------------------------------------
# writer

def _fmt(x: float) -> str:
    """Shortest text that reads back as exactly ``x`` (``0`` and ``1`` for those values)."""
    x = float(x)
    if x == 0.0 and math.copysign(1.0, x) > 0:
        return "0"
    if x == 1.0:
        return "1"
    if not math.isfinite(x):
        raise UsageError(f"the Cassandra format cannot hold the number {x!r}")
    return repr(x)


def _pfmt(x: float) -> str:
    """A probability: like :func:`_fmt`, but -0.0 is written ``0`` (no sign is allowed)."""
    return "0" if x == 0.0 else _fmt(x)


class _Writer:
    def __init__(self, model: POMDP) -> None:
        self.m = model
        problems = model.validate()
        if problems:
            raise UsageError(f"cannot write an invalid model: {problems[0].message}")
        self.sn = self._names(model.states, "state")
        self.an = self._names(model.actions, "action")
        self.on = self._names(model.observations, "observation")
        self.lines: list[str] = []

    @staticmethod
    def _names(names: tuple[str, ...], kind: str) -> list[str]:
        if names == tuple(str(i) for i in range(len(names))):
            return list(names)
        for n in names:
            if not isinstance(n, str) or not _NAME_RE.match(n) or n in RESERVED:
                raise UsageError(f"{kind} name {n!r} is not a Cassandra identifier (a letter, "
                                 "then letters, digits, '-' or '_'; not a reserved word)")
        return list(names)

    def _decl(self, key: str, names: list[str]) -> str:
        if names == [str(i) for i in range(len(names))]:
            return f"{key}: {len(names)}"
        return f"{key}: " + " ".join(names)

    def text(self) -> str:
        m = self.m
        out = self.lines
        out.append(f"discount: {_fmt(m.discount)}")
        out.append(f"values: {m.values}")
        out.append(self._decl("states", self.sn))
        out.append(self._decl("actions", self.an))
        out.append(self._decl("observations", self.on))
        self._start()
        out.append("")
        for a in range(m.n_actions):
            self._tz("T", a, m.T[a], self.sn, identity_ok=True)
        out.append("")
        for a in range(m.n_actions):
            self._tz("O", a, m.Z[a], self.on, identity_ok=False)
        out.append("")
        first_r = len(out)
        if m.R_obs is not None:
            self._r_obs()
        else:
            for a in range(m.n_actions):
                self._r(a, m.R[a])
        if len(out) == first_r:
            # Every reward is 0 (a bottom POMDP has none), so no R line was needed; but APPL
            # SARSOP's parser builds its reward lookup from the R lines and aborts on a file
            # with none (``dtGetInternal: Assertion 'NULL != node' failed``). A zero line
            # reads back as the same model (entries no record sets are 0).
            out.append("R: * : * : * : * 0")
        out.append("")
        return "\n".join(out)

    def _start(self) -> None:
        st = np.asarray(self.m.start, dtype=np.float64)
        nS = st.size
        if not np.isfinite(st).all():
            raise UsageError("the start belief holds a non-finite number")
        if _same_bits(st, np.full(nS, 1.0 / nS)):
            self.lines.append("start: uniform")
            return
        nz = np.flatnonzero(st)
        k = nz.size
        if k and _same_bits(st, np.where(st != 0, 1.0 / k, 0.0)) \
                and not np.signbit(st[st == 0]).any():
            if k == 1:
                self.lines.append(f"start: {self.sn[nz[0]]}" if not self.sn[nz[0]].isdigit()
                                  else "start include: " + self.sn[nz[0]])
            else:
                self.lines.append("start include: " + " ".join(self.sn[i] for i in nz))
            return
        self.lines.append("start: " + " ".join(_pfmt(x) for x in st.tolist()))

    def _tz(self, label: str, a: int, mat: Matrix, col_names: list[str],
            identity_ok: bool) -> None:
        out = self.lines
        an = self.an[a]
        n_rows, n_cols = mat.shape
        if sp.issparse(mat):
            c = _canonical_csr(mat)
            indptr, indices, data = c.indptr, c.indices, c.data
            if not np.isfinite(data).all():
                raise UsageError(f"{label} of action {an!r} holds a non-finite number")
            for s in range(n_rows):
                lo, hi = indptr[s], indptr[s + 1]
                if lo == hi:
                    continue
                self._row(label, an, s, indices[lo:hi], data[lo:hi], n_cols, col_names)
            return
        d = np.asarray(mat, dtype=np.float64)
        if not np.isfinite(d).all():
            raise UsageError(f"{label} of action {an!r} holds a non-finite number")
        if identity_ok and n_rows == n_cols and _same_bits(d, np.eye(n_rows)):
            out.append(f"{label}: {an} identity")
            return
        if _same_bits(d, np.full(d.shape, 1.0 / n_cols)):
            out.append(f"{label}: {an} uniform")
            return
        for s in range(n_rows):
            row = d[s]
            idx = np.flatnonzero(row)
            if idx.size == 0:
                continue
            self._row(label, an, s, idx, row[idx], n_cols, col_names, full=row)

    def _row(self, label: str, an: str, s: int, idx: np.ndarray, vals: np.ndarray, n_cols: int,
             col_names: list[str], full: np.ndarray | None = None) -> None:
        sname = self.sn[s]
        prefix = f"{label}: {an} : {sname}"
        texts = [_pfmt(v) for v in vals.tolist()]
        single_len = sum(len(prefix) + len(col_names[j]) + len(t) + 5
                         for j, t in zip(idx.tolist(), texts))
        row_len = len(prefix) + 1 + sum(len(t) + 1 for t in texts) + 2 * (n_cols - idx.size)
        if single_len <= row_len:
            for j, t in zip(idx.tolist(), texts):
                self.lines.append(f"{prefix} : {col_names[j]} {t}")
            return
        row = full if full is not None else np.zeros(n_cols)
        if full is None:
            row[idx] = vals
        self.lines.append(prefix)
        self.lines.append(" ".join(_pfmt(v) for v in row.tolist()))

    def _r(self, a: int, mat: Matrix) -> None:
        out = self.lines
        an = self.an[a]
        if sp.issparse(mat):
            c = _canonical_csr(mat)
            if not np.isfinite(c.data).all():
                raise UsageError(f"R of action {an!r} holds a non-finite number")
            # The reader evaluates wildcard rewards of a sparse model on T's support only, so a
            # row that is constant exactly on T's support is one 'R: a : s : * : *' line.
            t = _canonical_csr(self.m.T[a])
            for s in range(c.shape[0]):
                lo, hi = c.indptr[s], c.indptr[s + 1]
                row = c.data[lo:hi]
                if hi - lo > 1 and (row == row[0]).all() and not np.signbit(row[0]) and \
                        np.array_equal(c.indices[lo:hi], t.indices[t.indptr[s]:t.indptr[s + 1]]):
                    out.append(f"R: {an} : {self.sn[s]} : * : * {_fmt(row[0])}")
                    continue
                for j, v in zip(c.indices[lo:hi].tolist(), row.tolist()):
                    out.append(f"R: {an} : {self.sn[s]} : {self.sn[j]} : * {_fmt(v)}")
            return
        d = np.asarray(mat, dtype=np.float64)
        if not np.isfinite(d).all():
            raise UsageError(f"R of action {an!r} holds a non-finite number")
        bits = d.view(np.int64)
        if (bits == bits.flat[0]).all():
            if bits.flat[0] != 0:
                out.append(f"R: {an} : * : * : * {_fmt(d.flat[0])}")
            return
        for s in range(d.shape[0]):
            rb = bits[s]
            vals, counts = np.unique(rb, return_counts=True)
            mode = vals[np.argmax(counts)]
            base = 0
            if mode != 0 and counts.max() > 1:
                out.append(f"R: {an} : {self.sn[s]} : * : * {_fmt(d[s][rb == mode][0])}")
                base = mode
            for j in np.flatnonzero(rb != base).tolist():
                out.append(f"R: {an} : {self.sn[s]} : {self.sn[j]} : * {_fmt(d[s, j])}")

    def _r_obs(self) -> None:
        R_obs = np.asarray(self.m.R_obs, dtype=np.float64)
        if not np.isfinite(R_obs).all():
            raise UsageError("R_obs holds a non-finite number")
        bits = R_obs.view(np.int64)
        nA, nS, _, nO = R_obs.shape
        for a in range(nA):
            an = self.an[a]
            for o in range(nO):
                b = bits[a, :, :, o]
                if (b == b.flat[0]).all():
                    if b.flat[0] != 0:
                        self.lines.append(f"R: {an} : * : * : {self.on[o]} "
                                          f"{_fmt(R_obs[a, 0, 0, o])}")
                    continue
                for s, s2 in zip(*(x.tolist() for x in np.nonzero(b))):
                    self.lines.append(f"R: {an} : {self.sn[s]} : {self.sn[s2]} : {self.on[o]} "
                                      f"{_fmt(R_obs[a, s, s2, o])}")
