"""``.hpomdp`` → :class:`khc.hierarchy.build.Hierarchy` (verified; never executes code)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from khc.errors import InputError
from khc.hierarchy import artefact
from khc.hierarchy.build import AbstractAction, Hierarchy, Options, abstract_level, bottom_level
from khc.hierarchy.local import LocalPOMDP
from khc.hierarchy.sst import SST, Level
from khc.pomdp.model import from_dense
from khc.weigh import Bottom


def load(path: str | Path) -> Hierarchy:
    art = artefact.read(path)
    m = art.manifest
    try:
        model = art.pomdp("bottom.pomdp")
        variables = tuple(m["variables"])
        values = {v: tuple(m["values"][v]) for v in variables}
        bottom = Bottom(model, variables, values, art.array("bottom/state_values.npy"),
                        art.array("bottom/nonexec.npy"))
        levels = []
        for entry in m["levels"]:
            doc = art.json(f"levels/{entry['depth']}.json")
            levels.append(Level(doc["depth"], tuple(doc["names"]),
                                np.asarray(doc["parent"], dtype=np.int64),
                                tuple(np.asarray(nb, dtype=np.int64) for nb in doc["neighbours"])))
        sst = SST(tuple(levels), m["hierarchy_variable"])
        options = Options(**m["options"])
        actions = []
        models = [None] * (sst.depth + 1)
        models[sst.depth] = bottom_level(bottom)
        for n, meta in enumerate(m["abstract_actions"]):
            idx = art.json(f"aa/{n}.json")
            lm = from_dense(idx["state_names"], idx["action_names"], idx["observation_names"],
                            art.array(f"aa/{n}.T.npy"), art.array(f"aa/{n}.Z.npy"),
                            art.array(f"aa/{n}.R.npy"), idx["discount"],
                            np.asarray(idx["start"], dtype=np.float64))
            problems = lm.validate()
            if problems:
                raise InputError(f"damaged artefact (abstract action {n}: "
                                 f"{problems[0].message})", path=str(path))
            local = LocalPOMDP(lm,
                               np.asarray(idx["states"], dtype=np.int64), idx["n_children"],
                               np.asarray(idx["actions"], dtype=np.int64),
                               np.asarray(idx["observations"], dtype=np.int64),
                               np.asarray(idx["goal"], dtype=np.int64))
            actions.append(AbstractAction(
                meta["name"], meta["level"], meta["source"], meta["target"], local,
                art.array(f"aa/{n}.alphas.npy"), art.array(f"aa/{n}.actions.npy"),
                {int(k): v for k, v in meta["row"].items()}, meta["mean_steps"],
                meta["lower"], meta["upper"], 0.0, meta["status"], meta["key"], True))
        for d in range(sst.depth - 1, 0, -1):
            models[d] = abstract_level(sst.levels[d].names,
                                       [a for a in actions if a.level == d],
                                       options.simulations)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise InputError(f"damaged artefact (inconsistent manifest: {exc})", path=str(path)) \
            from exc
    return Hierarchy(sst, bottom, tuple(models), tuple(actions), options, {})
