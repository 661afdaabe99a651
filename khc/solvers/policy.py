"""Alpha-vector policies: the value function ``V(b) = max_k alpha_k . b`` with one action per vector.

Saved exactly (``.npz`` without pickle: float64 arrays round-trip bit for bit) and read from the
two formats other solvers write: APPL's ``.policy`` XML (SARSOP) and pomdp-solve's ``.alpha``.

>>> import numpy as np
>>> p = AlphaPolicy(np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([0, 1]))
>>> p.action(np.array([0.2, 0.8])), p.value(np.array([0.2, 0.8]))
(1, 0.8)
"""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

from khc.errors import InputError, UsageError

FORMAT_VERSION = 1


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
        """Write ``path`` (``.npz``): the arrays bit for bit, names and metadata as JSON."""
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


def read_appl_policy(path: str | os.PathLike) -> AlphaPolicy:
    """Read APPL's (SARSOP's) ``.policy`` XML: ``<AlphaVector vectorLength numObsValue
    numVectors>`` holding ``<Vector action obsValue>`` (dense) or ``<SparseVector>`` with
    ``<Entry>index value</Entry>`` children. Only ``numObsValue="1"`` (flat POMDPs) is read."""
    path = os.fspath(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise InputError(f"not an APPL policy file ({exc})", path=path) from None
    av = root if root.tag == "AlphaVector" else root.find("AlphaVector")
    if av is None:
        raise InputError("no <AlphaVector> element in the APPL policy", path=path)
    try:
        n = int(av.get("vectorLength", "0"))
        if int(av.get("numObsValue", "1")) != 1:
            raise InputError("factored (MOMDP) APPL policies are not supported", path=path)
        vecs, acts = [], []
        for el in av:
            if el.tag == "Vector":
                v = np.array([float(x) for x in (el.text or "").split()], dtype=float)
            elif el.tag == "SparseVector":
                v = np.zeros(n)
                for e in el.findall("Entry"):
                    i, x = (e.text or "").split()
                    v[int(i)] = float(x)
            else:
                continue
            if v.shape[0] != n:
                raise InputError(f"a vector has {v.shape[0]} entries, vectorLength is {n}",
                                 path=path)
            vecs.append(v)
            acts.append(int(el.get("action")))
    except (TypeError, ValueError) as exc:
        raise InputError(f"malformed APPL policy ({exc})", path=path) from None
    if not vecs:
        raise InputError("the APPL policy holds no vectors", path=path)
    return AlphaPolicy(np.array(vecs), np.array(acts), meta={"source": path, "format": "appl"})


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
