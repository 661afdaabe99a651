"""``.hpomdp`` → :class:`khc.hierarchy.build.Hierarchy` (verified; never executes code).

Loading reads the manifest, the bottom POMDP, the state space tree and each level's index of
abstract actions — what every request needs, whatever the world's size. An abstract action's
policy is read (and its chunk verified) when first used, and its local POMDP rebuilt from the
level below and checked against the digest the compile recorded: :class:`LazyActions` stands
for ``Hierarchy.actions``.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from khc.errors import InputError
from khc.hierarchy import artefact
from khc.hierarchy.build import AbstractAction, Hierarchy, Options, abstract_level, bottom_level, \
    local_digest, rebuild_local
from khc.hierarchy.sst import SST, Level
from khc.pomdp.model import POMDP
from khc.weigh import Bottom


@dataclass(frozen=True, slots=True)
class ActionSummary:
    """What a level's index says of one abstract action: all but its local POMDP and policy
    (enough for the level's model, :func:`khc.hierarchy.build.abstract_level`)."""

    name: str
    level: int
    source: int
    target: int
    counts: dict[int, int]
    mean_steps: float
    lower: float
    upper: float | None
    status: str
    key: str
    #: :func:`khc.hierarchy.build.local_digest` of its local POMDP
    digest: str
    #: where its chunk lies in ``levels/<level>.aa.bin`` (:meth:`artefact.Artefact.chunk`)
    chunk: dict


class LazyActions(Sequence):
    """A loaded hierarchy's abstract actions, in the order the compile built them (the levels
    from the bottom up): each one's policy is read from the artefact and its local POMDP
    rebuilt, both verified, when it is first used, then kept."""

    def __init__(self, art: artefact.Artefact, summaries: list[ActionSummary],
                 sst: SST, models: list, options: Options) -> None:
        self._art, self._sst, self._models, self._options = art, sst, models, options
        self.summaries = tuple(summaries)
        #: each abstract action's SST level, without reading any
        self.levels = tuple(s.level for s in summaries)
        self._loaded: dict[int, AbstractAction] = {}

    def __len__(self) -> int:
        return len(self.summaries)

    def __getitem__(self, n):
        if isinstance(n, slice):
            return [self[i] for i in range(*n.indices(len(self)))]
        n = operator.index(n)
        if n < 0:
            n += len(self)
        if not 0 <= n < len(self):
            raise IndexError("abstract action index out of range")
        got = self._loaded.get(n)
        if got is None:
            got = self._loaded[n] = _action(self._art, self.summaries[n], self._sst,
                                            self._models, self._options)
        return got

    def check_all(self) -> None:
        """Read every abstract action's policy and rebuild its local POMDP, each checked as
        when first used, keeping none (``khc inspect --verify``)."""
        for n, summary in enumerate(self.summaries):
            if n not in self._loaded:
                _action(self._art, summary, self._sst, self._models, self._options)

    @property
    def loaded(self) -> int:
        """How many have been read so far."""
        return len(self._loaded)


def load(path: str | Path) -> Hierarchy:
    return from_artefact(artefact.read(path))


def from_artefact(art: artefact.Artefact) -> Hierarchy:
    """The hierarchy of an artefact already opened (:func:`artefact.read`)."""
    m = art.manifest
    path = art.path
    try:
        bottom = _bottom(art)
        levels = []
        for entry in m["levels"]:
            doc = art.json(f"levels/{entry['depth']}.json")
            levels.append(Level(doc["depth"], tuple(doc["names"]),
                                np.asarray(doc["parent"], dtype=np.int64),
                                tuple(np.asarray(nb, dtype=np.int64) for nb in doc["neighbours"])))
        sst = SST(tuple(levels), m["hierarchy_variable"])
        # an artefact from before an option existed was compiled without it
        options = Options(**{**artefact.OPTIONS_BEFORE, **m["options"]})
        by_level: dict[int, list[ActionSummary]] = {}
        for entry in m["levels"]:
            d = entry["depth"]
            if entry["abstract_actions"]:
                doc = art.json(f"levels/{d}.actions.json")
                by_level[d] = [ActionSummary(
                    s["name"], d, s["source"], s["target"],
                    {int(k): v for k, v in s["row"].items()}, s["mean_steps"], s["lower"],
                    s["upper"], s["status"], s["key"], s["local"], s["chunk"])
                    for s in doc["abstract_actions"]]
                if len(by_level[d]) != entry["abstract_actions"]:
                    raise ValueError(f"level {d}'s index does not list its abstract actions")
        models = [None] * (sst.depth + 1)
        models[sst.depth] = bottom_level(bottom)
        for d in range(sst.depth - 1, 0, -1):
            models[d] = abstract_level(sst.levels[d].names, by_level.get(d, []),
                                       options.simulations)
        summaries = [s for d in range(sst.depth - 1, 0, -1) for s in by_level.get(d, [])]
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        raise InputError(f"damaged artefact (inconsistent manifest: {exc})", path=path) \
            from exc
    return Hierarchy(sst, bottom, tuple(models), LazyActions(art, summaries, sst, models, options),
                     options, {})


def _bottom(art: artefact.Artefact) -> Bottom:
    doc = art.json("bottom.json")
    arrays = art.arrays("bottom.bin", doc["arrays"])
    T, Z, R = (tuple(artefact.matrix(arrays, desc) for desc in doc["matrices"][which])
               for which in ("T", "Z", "R"))
    model = POMDP(tuple(doc["states"]), tuple(doc["actions"]), tuple(doc["observations"]),
                  T, Z, R, float(doc["discount"]), arrays["start"], doc["values"], None,
                  {"source": f"{art.path}:bottom"})
    problems = model.validate()
    if problems:
        raise InputError(f"damaged artefact (the bottom POMDP: {problems[0].message})",
                         path=art.path)
    variables = tuple(doc["variables"])
    values = {v: tuple(doc["variable_values"][v]) for v in variables}
    return Bottom(model, variables, values, arrays["state_values"], arrays["nonexec"])


def _action(art: artefact.Artefact, s: ActionSummary, sst: SST, models: list,
            options: Options) -> AbstractAction:
    """Abstract action ``s``: its policy read from its (verified) chunk, its local POMDP
    rebuilt from the level below and checked against the digest the compile recorded."""
    label = f"abstract action {s.name}"
    policy = art.chunk(f"levels/{s.level}.aa.bin", s.chunk, label)
    try:
        level, below = sst.levels[s.level], sst.levels[s.level + 1]
        children = level.children_of(below)
        below_model = models[s.level + 1]
        local = rebuild_local(below_model, children[s.source], below.neighbours,
                              options.discount, frozenset(children[s.target].tolist()),
                              options.rewards(), (level.names[s.source], level.names[s.target]))
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise InputError(f"damaged artefact ({label}: {exc})", path=art.path) from exc
    if local_digest(local, below_model.steps) != s.digest:
        raise InputError(f"{label}: its local POMDP, rebuilt by this khc, is not the one the "
                         "compile solved (damaged, or compiled by another khc): recompile the "
                         "world with this khc", path=art.path)
    alphas, alpha_actions = policy["alphas"], policy["alpha_actions"]
    if alphas.ndim != 2 or alphas.shape[1] != local.model.n_states or \
            alpha_actions.shape != alphas.shape[:1] or \
            not ((alpha_actions >= 0) & (alpha_actions < local.model.n_actions)).all():
        raise InputError(f"damaged artefact ({label}: its policy does not fit its "
                         f"{local.model.n_states} states and {local.model.n_actions} actions)",
                         path=art.path)
    return AbstractAction(s.name, s.level, s.source, s.target, lambda: local, alphas,
                          alpha_actions, s.counts, s.mean_steps, s.lower, s.upper, 0.0,
                          s.status, s.key, True, s.digest)
