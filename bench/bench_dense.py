"""The dense backend against sarsop on khc's own local POMDPs (bench/data/local).

For every model: the solve time of each backend (precision 5, time limit 2 s, the compile
defaults), its lower bound at the start belief, and what the hierarchy cares about: the greedy
alpha-vector policy run from a child of the source (drawn uniformly, point-mass belief, as
:func:`khc.hierarchy.build.simulate` starts its runs), ``--episodes`` episodes of at most
``--max-steps`` steps; *success* is the share of episodes that end with ``terminate`` from a goal
state (entering ``absb_g``), *steps* the mean number of actions taken. Both backends see the same
random numbers. Prints one row per model and a summary (markdown with ``--markdown``).

    python bench/bench_dense.py                      # 3 timed repeats per backend and model
    python bench/bench_dense.py --repeats 1 --markdown
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

from khc.pomdp import cassandra  # noqa: E402
from khc.solvers import solve  # noqa: E402
from khc.solvers.result import Settings  # noqa: E402

SOLVERS = ("sarsop", "dense")


def episodes(model, policy, runs: int, max_steps: int, seed: int) -> tuple[float, float]:
    """(success share, mean actions) of the greedy policy from the children of the source."""
    T = np.stack([np.asarray(t) for t in model.T])
    Z = np.stack([np.asarray(z) for z in model.Z])
    nA, nS = T.shape[0], T.shape[1]
    term, g = nA - 1, model.states.index("absb_g")
    children = np.flatnonzero(model.start > 0)
    rng = np.random.default_rng(seed)
    state = children[rng.integers(len(children), size=runs)]
    belief = np.zeros((runs, nS))
    belief[np.arange(runs), state] = 1.0
    active = np.ones(runs, dtype=bool)
    success = np.zeros(runs, dtype=bool)
    steps = np.zeros(runs)
    for _ in range(max_steps):
        idx = np.flatnonzero(active)
        if not len(idx):
            break
        act = policy.actions[np.argmax(belief[idx] @ policy.alphas.T, axis=1)]
        stop = act == term
        success[idx[stop]] = T[term, state[idx[stop]], g] > 0.5
        active[idx[stop]] = False
        idx, act = idx[~stop], act[~stop]
        steps[idx] += 1
        nxt = _draw(rng, T[act, state[idx]])
        obs = _draw(rng, Z[act, nxt])
        state[idx] = nxt
        b = np.einsum("ms,mst->mt", belief[idx], T[act]) * Z[act, :, obs]
        norm = b.sum(axis=1)
        ok = norm > 0
        active[idx[~ok]] = False
        belief[idx[ok]] = b[ok] / norm[ok, None]
        # runs that left the local states (extra) or sit in an absorbing state are over
        gone = nxt >= nS - 3
        active[idx[gone]] = False
    return float(success.mean()), float(steps.mean())


def _draw(rng, p):
    c = np.cumsum(p, axis=1)
    u = rng.random(len(p))[:, None] * c[:, -1:]
    return np.minimum((c <= u).sum(axis=1), p.shape[1] - 1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--max-steps", type=int, default=50)
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args(argv)
    paths = sorted(glob.glob(os.path.join(ROOT, "bench", "data", "local", "*.pomdp")))
    settings = Settings(precision=5.0, time_limit=2.0)
    solve(cassandra.read(paths[0]), "dense", settings)  # imports, caches
    solve(cassandra.read(paths[0]), "sarsop", settings)
    rows = []
    for k, path in enumerate(paths):
        m = cassandra.read(path)
        row = {"model": os.path.basename(path)[:-6], "S": m.n_states, "A": m.n_actions,
               "O": m.n_observations}
        for name in SOLVERS:
            times = []
            for _ in range(args.repeats):  # the backends alternate: same machine load
                t = time.perf_counter()
                r = solve(m, name, settings)
                times.append(time.perf_counter() - t)
            succ, steps = episodes(m, r.policy, args.episodes, args.max_steps, seed=k)
            row[name] = {"ms": 1e3 * float(np.median(times)), "lower": r.lower,
                         "status": r.status, "success": succ, "steps": steps}
        rows.append(row)
        if not args.markdown:
            s, d = row["sarsop"], row["dense"]
            print(f"{row['model']:28s} S{row['S']:3d} A{row['A']:3d} O{row['O']:3d} | "
                  f"sarsop {s['ms']:8.2f} ms L {s['lower']:8.2f} ok {s['success']:.3f} "
                  f"steps {s['steps']:5.2f} | dense {d['ms']:7.2f} ms L {d['lower']:8.2f} "
                  f"ok {d['success']:.3f} steps {d['steps']:5.2f}", flush=True)
    _summary(rows, args.markdown)
    return 0


def _summary(rows, markdown: bool) -> None:
    if markdown:
        print("| model | S | A | O | sarsop ms | sarsop lower | sarsop success | sarsop steps "
              "| dense ms | dense lower | dense success | dense steps |")
        print("|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|")
        for r in rows:
            s, d = r["sarsop"], r["dense"]
            print(f"| {r['model']} | {r['S']} | {r['A']} | {r['O']} | {s['ms']:.1f} | "
                  f"{s['lower']:.1f} | {s['success']:.3f} | {s['steps']:.2f} | {d['ms']:.2f} | "
                  f"{d['lower']:.1f} | {d['success']:.3f} | {d['steps']:.2f} |")
        print()
        print("| backend | median ms | p95 ms | max ms | mean success | mean steps |")
        print("|---|--:|--:|--:|--:|--:|")
    for name in SOLVERS:
        ms = np.array([r[name]["ms"] for r in rows])
        su = np.mean([r[name]["success"] for r in rows])
        st = np.mean([r[name]["steps"] for r in rows])
        if markdown:
            print(f"| {name} | {np.median(ms):.2f} | {np.percentile(ms, 95):.2f} | "
                  f"{ms.max():.2f} | {su:.3f} | {st:.2f} |")
        else:
            print(f"{name:7s} median {np.median(ms):8.2f} ms  p95 {np.percentile(ms, 95):8.2f} ms"
                  f"  max {ms.max():8.2f} ms  mean success {su:.3f}  mean steps {st:.2f}")


if __name__ == "__main__":
    raise SystemExit(main())
