"""Alpha-vector policies: the value function ``V(b) = max_k alpha_k . b`` with one action per vector.

Saved exactly, as ``.npz`` without pickle (float64 arrays round-trip bit for bit) or, for a
path ending in ``.policy``, as APPL's policy XML (what SARSOP's ``pomdpsol`` writes and its
``pomdpsim`` / ``pomdpeval`` read; the numbers written with ``repr``, so they too read back bit
for bit). Read from those and from pomdp-solve's ``.alpha``.

An APPL policy is a file from elsewhere, so it is read as untrusted input (docs/reliability.md):
expat, streamed, with no document type declaration allowed (so no entity can be declared or
expanded: no "billion laughs", no external entity), a size cap, and a located one-line error
for anything that is not the layout below.

>>> import numpy as np
>>> p = AlphaPolicy(np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([0, 1]))
>>> p.action(np.array([0.2, 0.8])), p.value(np.array([0.2, 0.8]))
(1, 0.8)
"""

from __future__ import annotations

import json
import os
import re
import xml.parsers.expat as expat
from dataclasses import dataclass, field

import numpy as np

from khc.errors import InputError, UsageError

FORMAT_VERSION = 1

#: The largest APPL policy file read (bytes). SARSOP's policy for a 1,458-state world with
#: a thousand vectors is ~30 MB; a file past the cap is refused before it is parsed.
APPL_MAX_BYTES = 1 << 30

#: The largest ``vectorLength`` read: the Cassandra reader's cap on states
#: (:data:`khc.pomdp.cassandra.MAX_ELEMENTS`); a ``SparseVector`` holds a dense row of it.
APPL_MAX_STATES = 1_000_000


@dataclass(frozen=True, eq=False, slots=True)
class AlphaPolicy:
    """``alphas`` is ``(K, S)``; ``actions[k]`` is the action index of vector ``k``.

    ``action_names`` (optional) lets a saved policy be checked against a model's actions.
    """

    alphas: np.ndarray
    actions: np.ndarray
    action_names: tuple[str, ...] | None = None
    meta: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        a = np.ascontiguousarray(self.alphas, dtype=np.float64)
        if a.ndim != 2:
            raise InputError(f"alpha vectors must form a (K, S) array, not shape {a.shape}")
        acts = np.asarray(self.actions, dtype=np.int64).reshape(-1)
        if acts.shape[0] != a.shape[0]:
            raise InputError(f"{a.shape[0]} alpha vectors but {acts.shape[0]} actions")
        a.setflags(write=False)
        acts.setflags(write=False)
        object.__setattr__(self, "alphas", a)
        object.__setattr__(self, "actions", acts)

    def __len__(self) -> int:
        return self.alphas.shape[0]

    @property
    def n_states(self) -> int:
        return self.alphas.shape[1]

    def best(self, belief: np.ndarray) -> int:
        """Index of the vector that is maximal at ``belief`` (lowest index on ties)."""
        return int(np.argmax(self.alphas @ np.asarray(belief, dtype=float)))

    def action(self, belief: np.ndarray) -> int:
        return int(self.actions[self.best(belief)])

    def value(self, belief: np.ndarray) -> float:
        return float((self.alphas @ np.asarray(belief, dtype=float)).max())

    def values(self, beliefs: np.ndarray) -> np.ndarray:
        """``V(b)`` for each row of an ``(N, S)`` array."""
        return (np.asarray(beliefs, dtype=float) @ self.alphas.T).max(axis=1)

    def check_model(self, n_states: int, n_actions: int, action_names=None) -> None:
        """Raise :class:`InputError` if this policy cannot belong to a model of that shape."""
        if self.n_states != n_states:
            raise InputError(f"the policy has vectors over {self.n_states} states, "
                             f"the model has {n_states}")
        if len(self) and (self.actions.min() < 0 or self.actions.max() >= n_actions):
            raise InputError(f"the policy names action {int(self.actions.max())}, "
                             f"the model has {n_actions} actions")
        if action_names is not None and self.action_names is not None \
                and tuple(action_names) != tuple(self.action_names):
            raise InputError("the policy was solved for a model with other action names")

    # -- exact save / load ---------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Write ``path``: APPL's policy XML when it ends in ``.policy``
        (:func:`write_appl_policy`), else ``.npz``: the arrays bit for bit, names and metadata
        as JSON."""
        if os.fspath(path).lower().endswith(".policy"):
            write_appl_policy(self, path)
            return
        header = {"format": "khc-alpha-policy", "version": FORMAT_VERSION,
                  "action_names": list(self.action_names) if self.action_names else None,
                  "meta": dict(self.meta)}
        try:
            with open(path, "wb") as fh:
                np.savez(fh, alphas=self.alphas, actions=self.actions,
                         header=np.array(json.dumps(header, sort_keys=True)))
        except OSError as exc:
            raise UsageError(f"cannot write policy {os.fspath(path)!r}: {exc.strerror}") from None

    @classmethod
    def load(cls, path: str | os.PathLike) -> "AlphaPolicy":
        """Read a policy written by :meth:`save`, or an APPL ``.policy`` / pomdp-solve ``.alpha``."""
        path = os.fspath(path)
        try:
            with open(path, "rb") as fh:
                head = fh.read(64)
        except OSError as exc:
            raise InputError(f"cannot read policy: {exc.strerror}", path=path) from None
        if head.startswith(b"PK"):
            return _load_npz(path)
        if head.lstrip().startswith(b"<"):
            return read_appl_policy(path)
        return read_alpha_file(path)


def _load_npz(path: str) -> AlphaPolicy:
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["header"]))
            alphas, actions = z["alphas"], z["actions"]
    except (OSError, KeyError, ValueError) as exc:
        raise InputError(f"not a khc policy file ({exc})", path=path) from None
    if header.get("format") != "khc-alpha-policy":
        raise InputError("not a khc policy file", path=path)
    if header.get("version", 0) > FORMAT_VERSION:
        raise InputError(f"policy format version {header['version']} is newer than this khc",
                         path=path)
    names = header.get("action_names")
    return AlphaPolicy(alphas, actions, tuple(names) if names else None, header.get("meta") or {})


def write_appl_policy(policy: AlphaPolicy, path: str | os.PathLike, model: str = "") -> None:
    """Write APPL's (SARSOP's) policy XML, atomically: the layout ``AlphaPlanePoolSet::
    writeToFile`` and ``AlphaPlane::write`` give (an XML declaration, ``<Policy type="value">``,
    one ``<AlphaVector vectorLength numObsValue="1" numVectors>`` holding a dense
    ``<Vector action obsValue="0">`` per alpha vector), which ``AlphaVectorPolicy::readFromFile``
    reads back for a flat ``.pomdp`` model: its states are the one unobserved variable and
    ``obsValue`` is always 0. APPL's reader is a hand-written tag scanner, not an XML parser,
    so the layout is kept as APPL writes it: one vector a line, each number followed by a
    space (it reads the numbers with ``fscanf("%s")``, so the last must not touch
    ``</Vector>``), dense vectors only (its ``<Entry>`` reader scans a double with ``%f``).
    ``model`` names the model in the ``model`` attribute (letters, digits, ``.``, ``_``, ``-``
    kept; anything else becomes ``_``: APPL's attribute scanner knows no escapes). Action names
    are not part of the format: the vectors name actions by index."""
    alphas = policy.alphas
    if not np.isfinite(alphas).all():
        raise UsageError("an APPL policy cannot hold a non-finite value")
    name = re.sub(r"[^A-Za-z0-9._-]", "_",
                  os.path.basename(model or policy.meta.get("source", "") or ""))
    k, n = alphas.shape
    parts = ['<?xml version="1.0" encoding="ISO-8859-1"?>\n',
             f'<Policy version="0.1" type="value" model="{name}" '
             'xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
             'xsi:noNamespaceSchemaLocation="policyx.xsd">\n',
             f'<AlphaVector vectorLength="{n}" numObsValue="1" numVectors="{k}">\n']
    for a, row in zip(policy.actions.tolist(), alphas.tolist()):
        parts.append(f'<Vector action="{a}" obsValue="0">')
        parts.append("".join(f"{x!r} " for x in row))
        parts.append("</Vector>\n")
    parts.append("</AlphaVector> </Policy>\n")
    from khc.fsutil import atomic_write_text

    try:
        atomic_write_text(path, "".join(parts))
    except InputError as exc:
        raise UsageError(f"cannot write policy {os.fspath(path)!r}: {exc.message}") from None


class _ApplReader:
    """The expat handlers that build an :class:`AlphaPolicy` from APPL's policy XML (the
    layout :func:`write_appl_policy` describes; ``<SparseVector>`` with ``<Entry>index
    value</Entry>`` children is read too, as APPL's reader does). Every error raises
    :class:`InputError` at the parser's current line and column."""

    def __init__(self, path: str) -> None:
        self.path = path
        p = self.parser = expat.ParserCreate()
        p.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)
        p.StartDoctypeDeclHandler = self._doctype
        p.EntityDeclHandler = self._entity
        p.ExternalEntityRefHandler = self._external
        p.StartElementHandler = self._start
        p.EndElementHandler = self._end
        p.CharacterDataHandler = self._text
        # unbuffered text: the handler runs where the text starts, so an error in it is
        # located there, not at the next tag
        p.buffer_text = False
        self.stack: list[str] = []
        self.n = -1                       # vectorLength
        self.declared: int | None = None  # numVectors
        self.vecs: list[np.ndarray] = []
        self.acts: list[int] = []
        self.text: list[str] = []
        self.sparse: np.ndarray | None = None
        self.where: tuple[int, int] = (1, 1)

    def error(self, message: str, at: tuple[int, int] | None = None) -> InputError:
        line, col = at or (self.parser.CurrentLineNumber, self.parser.CurrentColumnNumber + 1)
        return InputError(message, path=self.path, line=line, column=col)

    def _doctype(self, *args) -> None:
        raise self.error("an APPL policy has no document type declaration (DOCTYPE), and khc "
                         "reads none: it could declare entities")

    def _entity(self, *args) -> None:
        raise self.error("entity declarations are not read")

    def _external(self, *args) -> int:
        raise self.error("external entities are not read")

    def _int(self, attrs: dict, key: str, tag: str, default: int | None = None) -> int:
        raw = attrs.get(key)
        if raw is None:
            if default is not None:
                return default
            raise self.error(f"<{tag}> has no {key} attribute")
        try:
            v = int(raw.strip())
        except ValueError:
            raise self.error(f"<{tag}> {key}={raw!r} is not an integer") from None
        if v < 0:
            raise self.error(f"<{tag}> {key}={v} is negative")
        return v

    def _start(self, tag: str, attrs: dict) -> None:
        parent = self.stack[-1] if self.stack else None
        expected = {None: ("Policy",), "Policy": ("AlphaVector",),
                    "AlphaVector": ("Vector", "SparseVector"), "SparseVector": ("Entry",)}
        allowed = expected.get(parent, ())
        if tag not in allowed:
            inside = f"inside <{parent}>" if parent else "as the root"
            want = " or ".join(f"<{t}>" for t in allowed) or "no element"
            raise self.error(f"unexpected <{tag}> {inside} (expected {want})")
        self.stack.append(tag)
        if tag == "Policy":
            if attrs.get("type", "value") != "value":
                raise self.error(f"policy type {attrs['type']!r}: only \"value\" policies "
                                 "(alpha vectors) are read")
        elif tag == "AlphaVector":
            if self.n >= 0:
                raise self.error("a second <AlphaVector>")
            self.n = self._int(attrs, "vectorLength", tag)
            if not 1 <= self.n <= APPL_MAX_STATES:
                raise self.error(f"vectorLength {self.n} is outside 1..{APPL_MAX_STATES}")
            if self._int(attrs, "numObsValue", tag, 1) != 1:
                raise self.error("factored (MOMDP) APPL policies, numObsValue > 1, are not read")
            if "numVectors" in attrs:
                self.declared = self._int(attrs, "numVectors", tag)
        elif tag in ("Vector", "SparseVector"):
            self.acts.append(self._int(attrs, "action", tag))
            if self._int(attrs, "obsValue", tag, 0) != 0:
                raise self.error(f"obsValue {attrs['obsValue']} in a policy with one "
                                 "observed value (numObsValue 1)")
            self.where = (self.parser.CurrentLineNumber, self.parser.CurrentColumnNumber + 1)
            self.text = []
            if tag == "SparseVector":
                self.sparse = np.zeros(self.n)
        elif tag == "Entry":
            self.where = (self.parser.CurrentLineNumber, self.parser.CurrentColumnNumber + 1)
            self.text = []

    def _numbers(self, what: str) -> np.ndarray:
        words = "".join(self.text).split()
        self.text = []
        try:
            v = np.array([float(w) for w in words], dtype=np.float64)
        except ValueError as exc:
            raise self.error(f"{what}: {exc}", self.where) from None
        if not np.isfinite(v).all():
            raise self.error(f"{what} holds a value that is not finite", self.where)
        return v

    def _end(self, tag: str) -> None:
        self.stack.pop()
        if tag == "Vector":
            v = self._numbers("a <Vector>")
            if v.shape[0] != self.n:
                raise self.error(f"a <Vector> of {v.shape[0]} values; vectorLength is {self.n}",
                                 self.where)
            self.vecs.append(v)
        elif tag == "Entry":
            words = "".join(self.text).split()
            self.text = []
            try:
                if len(words) != 2:
                    raise ValueError(f"{len(words)} words, not 'index value'")
                i, x = int(words[0]), float(words[1])
            except ValueError as exc:
                raise self.error(f"an <Entry>: {exc}", self.where) from None
            if not 0 <= i < self.n or not np.isfinite(x):
                raise self.error(f"an <Entry> at index {i} of a vector of {self.n} (or a value "
                                 "that is not finite)", self.where)
            self.sparse[i] = x
        elif tag == "SparseVector":
            if "".join(self.text).strip():
                raise self.error("text in a <SparseVector> outside its <Entry> elements")
            self.vecs.append(self.sparse)
            self.sparse = None

    def _text(self, data: str) -> None:
        top = self.stack[-1] if self.stack else None
        if top in ("Vector", "Entry", "SparseVector"):
            self.text.append(data)
        elif data.strip():
            raise self.error(f"unexpected text {data.strip()[:20]!r}"
                             + (f" in <{top}>" if top else ""))

    def read(self, fh) -> AlphaPolicy:
        seen = 0
        try:
            while chunk := fh.read(1 << 20):
                seen += len(chunk)
                if seen > APPL_MAX_BYTES:   # (a file that grows, or a pipe, after fstat)
                    raise InputError(f"the APPL policy is more than khc reads (at most "
                                     f"{APPL_MAX_BYTES:,} bytes)", path=self.path)
                self.parser.Parse(chunk, False)
            self.parser.Parse(b"", True)
        except expat.ExpatError as exc:
            raise InputError(f"not an APPL policy file: {expat.ErrorString(exc.code)}",
                             path=self.path, line=exc.lineno, column=exc.offset + 1) from None
        if self.n < 0:
            raise InputError("no <AlphaVector> element in the APPL policy", path=self.path)
        if not self.vecs:
            raise InputError("the APPL policy holds no vectors", path=self.path)
        if self.declared is not None and self.declared != len(self.vecs):
            raise InputError(f"numVectors is {self.declared}, the file holds {len(self.vecs)}",
                             path=self.path)
        return AlphaPolicy(np.array(self.vecs), np.array(self.acts, dtype=np.int64),
                           meta={"source": self.path, "format": "appl"})


def read_appl_policy(path: str | os.PathLike) -> AlphaPolicy:
    """Read APPL's (SARSOP's) ``.policy`` XML (:func:`write_appl_policy` has the layout; only
    ``numObsValue="1"``, flat POMDPs). The file is untrusted: at most :data:`APPL_MAX_BYTES`,
    no DOCTYPE or entity declarations, and any departure from the layout is one
    :class:`InputError` at its line and column."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            if size > APPL_MAX_BYTES:
                raise InputError(f"the APPL policy is {size:,} bytes, more than khc reads "
                                 f"(at most {APPL_MAX_BYTES:,})", path=path)
            return _ApplReader(path).read(fh)
    except OSError as exc:
        raise InputError(f"cannot read policy: {exc.strerror or exc}", path=path) from None


def read_alpha_file(path: str | os.PathLike) -> AlphaPolicy:
    """Read pomdp-solve's ``.alpha``: for each vector an action line then a line of values,
    entries separated by blank lines."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            lines = [ln.split() for ln in fh]
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read policy ({exc})", path=path) from None
    tokens = [(i + 1, t) for i, t in enumerate(lines) if t]
    if not tokens or len(tokens) % 2:
        raise InputError("a .alpha file alternates an action line and a vector line", path=path)
    vecs, acts = [], []
    for (ln, a_line), (ln2, v_line) in zip(tokens[::2], tokens[1::2]):
        try:
            if len(a_line) != 1:
                raise ValueError("expected one action index")
            acts.append(int(a_line[0]))
            vecs.append([float(x) for x in v_line])
        except ValueError as exc:
            raise InputError(str(exc), path=path, line=ln) from None
        if len(vecs[-1]) != len(vecs[0]):
            raise InputError(f"vector of {len(vecs[-1])} values, the first had {len(vecs[0])}",
                             path=path, line=ln2)
    return AlphaPolicy(np.array(vecs), np.array(acts), meta={"source": path, "format": "alpha"})


def write_alpha_file(policy: AlphaPolicy, path: str | os.PathLike) -> None:
    """Write pomdp-solve's ``.alpha`` format (floats with ``repr``: lossless)."""
    with open(path, "w", encoding="utf-8") as fh:
        for a, v in zip(policy.actions, policy.alphas):
            fh.write(f"{int(a)}\n{' '.join(repr(float(x)) for x in v)}\n\n")
