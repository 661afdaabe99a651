#!/usr/bin/env python3
"""An external environment for `khc run --env`, speaking khc's JSON-lines protocol.

It simulates the bottom POMDP of a compiled world on its own (as a real robot or another
simulator would act on its own), reading actions on stdin and answering observations on stdout:

    khc run world.hpomdp --goal C12 --start C1 --env "python3 examples/env_corridor.py world.hpomdp C1"

Protocol (one JSON object per line): khc sends {"action": "up"}; the environment answers
{"observation": "C3", "state": "C3"} ("state", its true state, is optional and only used for
the metrics). khc sends {"done": true} at the end. --bad makes it answer one malformed line
(to test khc's error handling).
"""

from __future__ import annotations

import json
import sys

import numpy as np


def main(argv: list[str]) -> int:
    import khc

    path, start = argv[0], argv[1]
    bad = "--bad" in argv
    seed = int(argv[argv.index("--seed") + 1]) if "--seed" in argv else 7
    model = khc.load(path).bottom.model
    rng = np.random.default_rng(seed)
    s = model.states.index(start)
    for line in sys.stdin:
        msg = json.loads(line)
        if msg.get("done"):
            return 0
        if bad:
            print("this is not json", flush=True)
            continue
        a = model.actions.index(msg["action"])
        row = model.T[a][[s]].toarray().ravel() if hasattr(model.T[a], "toarray") \
            else np.asarray(model.T[a][s])
        s = int(rng.choice(len(row), p=row / row.sum()))
        z = model.Z[a][[s]].toarray().ravel() if hasattr(model.Z[a], "toarray") \
            else np.asarray(model.Z[a][s])
        o = int(rng.choice(len(z), p=z / z.sum()))
        print(json.dumps({"observation": model.observations[o], "state": model.states[s]}),
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
