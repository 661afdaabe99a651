"""Where a planner's steps go beyond the shortest path (issue 21), from ``khc run --trace``
files.

    python bench/bench_breakdown.py [--relative] [--declared [--belief uniform]] ARTEFACT TRACE ...
    python bench/bench_breakdown.py --generate DIR [--sigmas 0.5,1.0] [--runs 60]
        [--planners hp,fp] [--config 2x2x2 | --world FILE] [--seed 0] [--confidence 0.95]
        [--variant down|wait|spread|m400|slip|paper|interrupt|arrival|both] [--belief known|uniform]

The first form reads traces of runs on the world of ARTEFACT (the true state must be in them:
the simulator's, or an external environment's ``"state"``) and prints one row per trace. The
second generates the bench's world for each σ (``khc gen --config``, seed; or ``--world
FILE``, a world of one's own whose ``import navigation(sigma = ...)`` is set to each σ, as
``bench/data/clinic.kh``, drawn by hand), compiles it, runs
each planner on the bench's start/goal pairs (``khc.experiments.draw_pairs``; a known start,
or ``--belief uniform`` as set 2),
writes ``DIR/<planner>-<sigma>.jsonl`` (the lines ``khc run --trace`` writes) and prints the
breakdown of each; ``--variant`` is how HP ends its abstract actions and its request policies
and values a slip out of them, and whether the requests' policies wait where a move cannot be
made
(``bench_ablation.py``'s variants: ``paper`` is the paper's letter, ``down`` the default).

Every step beyond the shortest path is put under one cause (docs/experiments.md, "Where the
steps go"). With ``d`` the true distance to the goal (``khc.run.episodes.ShortestPaths``), a
step costs ``1 - (d_before - d_after)`` extra steps (0 for a step along a shortest path, 1 for
one that leaves the distance as it was, 2 for one that increases it on a grid). Steps after the
robot first stood on the goal are **dwell** (waiting for the arrival confidence, or leaving the
goal and coming back). A costly step before that is

* **slip**: the action was right where the robot truly was (its most likely successor there is
  nearer the goal) and the transition's noise took the robot elsewhere;
* **misbelief**: the action was wrong where the robot was but right where the filter believed
  it was (the most likely bottom state before the step);
* **choice**: the action was right for neither: the planner's own decision. It is a
  **detour** when the action was right for the target of the policy that chose it (the
  abstract action's target node, or the request policy's goal node: the hierarchy's way there
  is not a shortest way to the goal), and **local** when it was not right for that either (an
  abstract action making sure of its target, a local policy's poor choice at that belief).

An episode that never reached the goal has its steps' causes add up to its steps beyond the
shortest path plus the distance it had still to go (**left**). Choices are also split by the
request policy in control (``LP1`` … ``LPn``: which level of the
request was running, with its abstract actions below it), where the steps are lost.

``--relative`` prints the same causes in the bench's unit, the path relative cost
(``eq:ev-rc``: steps over the shortest path, over the successful runs only): each successful
episode's extra steps are divided by its shortest path, so ``steps`` is the bench's path
relative cost of the trace, ``extra`` that minus 1, and the causes add up to it. The bench's
mean weighs a step lost on a short run more than one on a long run; this shows which causes
its figures are made of.

``--declared`` adds, for each trace, the belief at the goal when its runs declared arrival
(the run's filter replayed over the trace's actions and observations, from a known start or,
with ``--belief uniform``, a uniform one). The filter is exact, so its mean is the expected
success ratio of those runs, with an interval about a tenth as wide as that of the success
ratio counted over the same runs.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

CAUSES = ("dwell", "slip", "misbelief", "choice")


@dataclass
class Breakdown:
    """The extra steps of a set of episodes, by cause (sums over the episodes)."""

    label: str
    episodes: int = 0
    successes: int = 0
    #: the episodes' steps (with ``relative``: the sum of their path relative costs)
    steps: float = 0
    shortest: float = 0.0
    extra: Counter = field(default_factory=Counter)
    #: the extra steps of ``choice``, by the request policy in control (its level)
    choice_by_level: Counter = field(default_factory=Counter)
    #: the extra steps of ``choice``: "detour" and "local"
    choice_kind: Counter = field(default_factory=Counter)
    #: the distance still to go at the end of the episodes that never reached the goal: their
    #: causes add up to their steps beyond the shortest path *plus* this
    left: float = 0.0
    #: each episode's steps beyond its shortest path (for the interval on their mean)
    per_episode: list = field(default_factory=list)
    #: in the bench's unit (:func:`breakdown`'s ``relative``)
    relative: bool = False

    def extra_interval(self) -> float:
        """The half-width of the 95 % interval on the mean extra steps per episode (normal
        approximation; 0 below two episodes)."""
        x = np.asarray(self.per_episode, dtype=np.float64)
        return 1.96 * float(x.std(ddof=1)) / np.sqrt(len(x)) if len(x) > 1 else 0.0

    def row(self, levels: int) -> list[str]:
        n = max(self.episodes, 1)
        d = 3 if self.relative else 2            # path relative costs differ in the third
        per = [f"{self.extra[c] / n:.{d}f}" for c in CAUSES]
        per += [f"{self.choice_kind[c] / n:.{d}f}" for c in ("detour", "local")]
        by = [f"{self.choice_by_level[k] / n:.{d}f}" for k in range(1, levels + 1)]
        return [self.label, str(self.episodes), f"{self.successes / n:.3f}",
                f"{self.steps / n:.{d}f}", f"{self.shortest / n:.{d}f}",
                f"{(self.steps - self.shortest) / n:.{d}f} ± {self.extra_interval():.{d}f}",
                *per, f"{self.left / n:.{d}f}", *by]


class World:
    """What the breakdown needs of a compiled world: distances to each goal and every
    action's most likely successor of every state."""

    def __init__(self, h) -> None:
        from khc.run.episodes import ShortestPaths, most_likely_successors

        model = h.bottom.model
        self.model = model
        self.depth = h.sst.depth
        self.states = model.states
        self.index = {s: i for i, s in enumerate(model.states)}
        self.actions = {a: i for i, a in enumerate(model.actions)}
        self.paths = ShortestPaths(model)
        self.sst = h.sst
        #: each abstract action's target node (level, index), by name
        self.aa_targets = {a.name: (a.level, a.target) for a in h.actions}
        self._to_node: dict[tuple[int, int], np.ndarray] = {}
        #: next_of[a][s]: the most likely successor of s under a (what the shortest paths
        #: count as a step)
        self.next_of = [most_likely_successors(T) for T in model.T]

    def distance(self, s: int, goal: int) -> float:
        return self.paths(s, goal)

    def right(self, action: int, s: int, goal: int) -> bool:
        """Whether ``action`` taken in ``s`` most likely brings the robot nearer ``goal``."""
        return self.distance(int(self.next_of[action][s]), goal) < self.distance(s, goal)

    def target_of(self, policy: str) -> tuple[int, int]:
        """The node a policy in a trace's ``control`` heads for: an abstract action's target,
        a request policy's node (``LP3:S6``; FP's and TLP's final ``FP:C12``), or a TLP leg's
        building (``TLP:B1->B2``)."""
        if policy in self.aa_targets:
            return self.aa_targets[policy]
        prefix, _, node = policy.partition(":")
        node = node.rpartition("->")[2]
        if prefix.startswith("LP") and prefix[2:].isdigit():
            level = int(prefix[2:])
            return level, self.sst.levels[level].names.index(node)
        for level in range(self.depth, 0, -1):       # the deepest level naming it
            if node in self.sst.levels[level].names:
                return level, self.sst.levels[level].names.index(node)
        raise ValueError(f"no node {node!r} for policy {policy!r} in this world")

    def right_for_node(self, action: int, s: int, node: tuple[int, int]) -> bool:
        """Whether ``action`` in ``s`` most likely brings the robot nearer the bottom states
        under ``node``."""
        d = self._to_node.get(node)
        if d is None:
            from scipy.sparse.csgraph import shortest_path

            level, k = node
            cells = np.flatnonzero(self.sst.ancestor_map(level) == k)
            d = shortest_path(self.paths.graph.T, unweighted=True, indices=cells)
            d = self._to_node[node] = d.min(axis=0) if d.ndim == 2 else d
        return d[int(self.next_of[action][s])] < d[s]


def episodes_of(lines: list[dict]) -> list[tuple[dict, list[dict]]]:
    """The trace's episodes: each outcome line with the step lines before it."""
    out, steps = [], []
    for line in lines:
        if "outcome" in line:
            out.append((line, steps))
            steps = []
        else:
            steps.append(line)
    return out


def breakdown(world: World, lines: list[dict], label: str, relative: bool = False
              ) -> Breakdown:
    """:class:`Breakdown` of every episode in ``lines`` (a trace's JSON objects).
    ``relative``: in the bench's unit (the module's doc): successful episodes only, each
    one's steps divided by its shortest path."""
    b = Breakdown(label, relative=relative)
    for end, steps in episodes_of(lines):
        if end["outcome"] == "error":
            continue                       # stopped by an environment that misbehaved
        if "start" not in end:
            raise ValueError("the trace has no start state in its outcome lines (written by "
                             "a khc before issue 21): run it again")
        start, goal = world.index[end["start"]], world.index[end["goal"]]
        shortest = world.distance(start, goal)
        if relative and (end["outcome"] != "success" or not 0 < shortest < np.inf):
            continue                       # no path relative cost (khc.run.episodes)
        unit = 1.0 / shortest if relative else 1.0
        b.episodes += 1
        b.successes += end["outcome"] == "success"
        b.steps += len(steps) * unit
        b.shortest += shortest * unit
        b.per_episode.append((len(steps) - shortest) * unit)
        here, believed, arrived = start, start, start == goal
        for line in steps:
            if line["state"] is None:
                raise ValueError(f"step {line['step']} of episode {line['episode']} has no "
                                 "true state: the breakdown needs the simulator's or an "
                                 "environment's \"state\"")
            there = world.index[line["state"]]
            cost = unit * (1.0 - (world.distance(here, goal) - world.distance(there, goal)))
            a = world.actions[line["action"]]
            if arrived:
                b.extra["dwell"] += unit           # every step once the goal was reached
            elif cost > 0:
                if world.right(a, here, goal):
                    cause = "slip"
                elif believed != here and world.right(a, believed, goal):
                    cause = "misbelief"
                else:
                    cause = "choice"
                    control = line["control"]
                    level = int(control[0].split(":")[0][2:]) \
                        if control and control[0].startswith("LP") else 0
                    b.choice_by_level[level] += cost
                    kind = "detour" if control and world.right_for_node(
                        a, here, world.target_of(control[-1])) else "local"
                    b.choice_kind[kind] += cost
                b.extra[cause] += cost
            else:
                b.extra["toward"] += cost          # negative only where d is not a grid's
            here = there
            believed = world.index[line["most_likely"][str(world.depth)]]
            arrived = arrived or here == goal
        if not arrived:
            b.left += world.distance(here, goal)
    return b


def declared_beliefs(world: World, lines: list[dict], belief: str = "known") -> np.ndarray:
    """The belief at the goal at the end of each episode in ``lines`` that declared arrival
    (a success, or ``arrived_elsewhere``), replayed with the run's filter from the start
    belief (``known``: a point mass on the trace's start; ``uniform``) by ``khc show``'s
    replay (:func:`khc.show.trace.replay_beliefs`)."""
    from khc.show.trace import parse_trace, replay_beliefs

    out = []
    for ep in parse_trace(json.dumps(x) for x in lines).episodes:
        end = ep.outcome
        if end is None or (end.outcome != "success" and end.failure != "arrived_elsewhere"):
            continue
        b = replay_beliefs(world.model, ep, belief=belief)[-1]
        out.append(float(b[world.index[end.goal]]))
    return np.asarray(out, dtype=np.float64)


def declared_line(label: str, lines: list[dict], got: np.ndarray) -> str:
    """One trace's expected success (the mean of :func:`declared_beliefs`) ± its 95 %
    interval, beside the success ratio counted over the same runs."""
    ends = [e for e, _ in episodes_of(lines) if e["outcome"] != "error"]
    wins = sum(e["outcome"] == "success" for e in ends)
    if not ends:
        return f"| {label} | 0 | 0 | – | – |"
    # the runs that never declared arrival are failures: a belief of 0 in the mean
    x = np.concatenate([got, np.zeros(len(ends) - len(got))])
    half = 1.96 * float(x.std(ddof=1)) / np.sqrt(len(x)) if len(x) > 1 else 0.0
    return (f"| {label} | {len(ends)} | {len(got)} | {x.mean():.4f} ± {half:.4f} | "
            f"{wins / len(ends):.3f} |")


def table(rows: list[Breakdown], levels: int) -> str:
    head = ["trace", "episodes", "success", "steps", "shortest", "extra", *CAUSES,
            "detour", "local", "left",
            *(f"choice LP{k}" for k in range(1, levels + 1))]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(r.row(levels)) + " |" for r in rows]
    return "\n".join(out)


def read_trace(path: Path) -> list[dict]:
    with open(path, encoding="utf-8") as f:
        return [json.loads(x) for x in f if x.strip()]


def generate(folder: Path, sigmas: list[str], runs: int, planners: list[str], config: str,
             seed: int, confidence: float, variant: str = "down", belief: str = "known",
             world_file: Path | None = None) -> list[tuple[str, World, Path]]:
    """Bench-style runs written as traces (see the module's doc); returns (label, world,
    trace) for each. ``world_file``: a .kh world of one's own instead of ``khc gen``'s, its
    ``import navigation(sigma = ...)`` set to each σ (:func:`with_sigma`)."""
    import khc
    from khc.experiments import BenchOptions, draw_pairs, seed_of
    from khc.gen import PRESETS
    from khc.run.episodes import outcome_record, step_record
    from khc.run.planners import planner as make_planner
    from khc.run.runner import run_episode
    from bench_ablation import VARIANTS
    from khc.cli import _loops

    _loops.build()           # every planner's solves run the compiled loops, as in khc bench
    # the variant's compile options and run limits, as khc bench and bench_ablation read them
    opts = BenchOptions(seed=seed, confidence=confidence, **VARIANTS[variant])
    limits = opts.limits()
    preset = PRESETS[config]
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for sigma in sigmas:
        kh = folder / f"world-{sigma}.kh"
        if world_file is None:
            subprocess.run([sys.executable, "-m", "khc", "gen", "--config", config, "--sigma",
                            sigma, "--seed", str(seed), "-o", str(kh)], check=True,
                           stdout=subprocess.DEVNULL)
            key = (preset.section, preset.room, preset.building, float(sigma))
        else:
            kh.write_text(with_sigma(world_file.read_text(encoding="utf-8"), sigma,
                                     world_file), encoding="utf-8")
            key = (world_file.stem, float(sigma))
        h = khc.compile_file(kh, cache_dir=False, **opts.compile_options())
        world = World(h)
        pairs = draw_pairs(h, runs, seed, key)
        for kind in planners:
            chosen = make_planner(kind, h)
            rng = np.random.default_rng(seed_of(seed, *key, belief, kind))
            path = folder / f"{kind}-{sigma}.jsonl"
            with open(path, "w", encoding="utf-8") as f:
                for k, (start, goal) in enumerate(pairs):
                    def on_step(policy, stack, action, obs, state, k=k):
                        f.write(json.dumps(step_record(k, policy, stack, action, obs, state))
                                + "\n")
                    ep, _ = run_episode(h, goal, start, belief=belief, rng=rng, planner=chosen,
                                        limits=limits,
                                        paths=world.paths, on_step=on_step)
                    f.write(json.dumps(outcome_record(k, ep, h.bottom.model)) + "\n")
            out.append((f"{kind} σ={sigma}", world, path))
    return out


def with_sigma(text: str, sigma: str, path: Path) -> str:
    """``text`` (a .kh world) with the σ of its ``import navigation(...)`` set to ``sigma``."""
    got, n = re.subn(r"(import\s+navigation\s*\([^)]*?\bsigma\s*=\s*)[0-9.eE+-]+",
                     lambda m: m.group(1) + sigma, text, count=1)
    if not n:
        raise SystemExit(f"{path}: no 'import navigation(sigma = ...)' to set σ in")
    return got


def main(argv: list[str] | None = None) -> int:
    sys.path.insert(0, str(ROOT))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", help="ARTEFACT TRACE [TRACE ...]")
    ap.add_argument("--generate", metavar="DIR", help="run the bench's pairs, write traces")
    ap.add_argument("--sigmas", default="0.5,1.0")
    ap.add_argument("--runs", type=int, default=60)
    ap.add_argument("--planners", default="hp,fp")
    ap.add_argument("--config", default="2x2x2")
    ap.add_argument("--world", metavar="FILE", help="with --generate: this .kh world (one "
                    "importing navigation(sigma = ...), σ set from --sigmas) instead of "
                    "khc gen's --config")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--confidence", type=float, default=0.95)
    ap.add_argument("--belief", default="known", choices=("known", "uniform"))
    ap.add_argument("--declared", action="store_true", help="the belief at the goal when "
                    "the runs declared arrival: the expected success ratio (with --belief "
                    "uniform for traces from a uniform start)")
    ap.add_argument("--relative", action="store_true", help="in the bench's unit: the path "
                    "relative cost of the successful runs, by cause")
    ap.add_argument("--variant", default="down", help="how HP ends abstract actions and "
                    "values a slip out of them, and whether requests wait where a move cannot "
                    "be made, and how its request policies pass control down: paper, "
                    "interrupt, arrival, both, slip, wait, down (the default), spread (its "
                    "abstract actions solved from a wider start) or m400 (M = 400; "
                    "bench_ablation.py's VARIANTS)")
    args = ap.parse_args(argv)
    if args.generate:
        made = generate(Path(args.generate), args.sigmas.split(","), args.runs,
                        args.planners.split(","), args.config, args.seed, args.confidence,
                        args.variant, args.belief,
                        Path(args.world) if args.world else None)
        traces = [(label, w, read_trace(p)) for label, w, p in made]
        levels = made[0][1].depth if made else 0
    else:
        if len(args.files) < 2:
            ap.error("give an artefact and at least one trace (or --generate DIR)")
        import khc
        from khc.errors import KhcError

        try:
            world = World(khc.load(args.files[0]))
        except KhcError as exc:
            # a .kh world, a damaged file: say which, as khc does (compile it first)
            raise SystemExit(f"bench_breakdown.py: {exc}; the first file is a compiled "
                             ".hpomdp artefact (khc compile WORLD.kh)") from None
        traces = [(Path(p).stem, world, read_trace(Path(p))) for p in args.files[1:]]
        levels = world.depth
    rows = [breakdown(w, lines, label, args.relative) for label, w, lines in traces]
    print("path relative cost of the successful runs, by cause" if args.relative else
          "extra steps per episode, by cause", "(bench/bench_breakdown.py; docs/experiments.md)")
    print(table(rows, levels))
    if args.declared:
        print("\nexpected success: the mean belief at the goal where arrival was declared "
              "(0 for runs that never declared)")
        print("| trace | episodes | declared | expected success ± 95 % | success |")
        print("|---|---|---|---|---|")
        for label, w, lines in traces:
            print(declared_line(label, lines, declared_beliefs(w, lines, args.belief)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
