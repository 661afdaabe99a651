"""The three planners of the paper's section 7: HP, FP and TLP.

* **HP** (:class:`khc.run.policy.HierarchicalPolicy`): the hierarchy, one local policy per SST
  level along the goal (Algorithm 2).
* **FP** (:class:`FlatPolicy`): one flat POMDP over every bottom state, planned per request.
* **TLP** (:class:`TwoLevelPolicy`): policies from each top-level node (a building) to each
  neighbour over the bottom states, computed once (:func:`two_level_legs`, the initialisation),
  and per request a flat POMDP over the goal's building. The robot runs legs along a shortest
  path of the top level's neighbour graph until it believes it is in the goal's building, then
  that policy.

All three build their local POMDPs with the same construction
(:func:`khc.hierarchy.local.build_local`: a TLP leg is exactly an abstract action's POMDP over
the bottom level, FP and the TLP final policy are local policies of a request), solve them with
the same backend and budget (the compile options, :func:`khc.run.policy.solve_local`), and run
through the same executor (:class:`khc.run.policy.PolicyRun`: the filter, the entropy weighting,
the arrival rule, the guards) and the same episode runner (:func:`khc.run.runner.run_episode`).
So any world, not only the paper's, can be compared.
"""

from __future__ import annotations

import time
from collections.abc import Generator
from dataclasses import dataclass, field

import numpy as np

from khc.errors import UsageError
from khc.hierarchy.build import Hierarchy
from khc.hierarchy.local import LevelModel, LocalPOMDP, Rewards, local_skeleton
from khc.run import NO_PATH
from khc.run.policy import (
    Event,
    HierarchicalPolicy,
    Policy,
    PolicyRun,
    RunFailure,
    RunLimits,
    load_compiled,
    prepare_request,
    prepare_requests,
    solved_policy,
)

PLANNERS = ("hp", "fp", "tlp")


def _bottom(h: Hierarchy):
    d = h.sst.depth
    return d, h.sst.levels[d], h.models[d]


def _goal_policy(run: PolicyRun, prefix: str, states: np.ndarray, with_help: bool,
                 cache: dict | None, *, shared: bool) -> tuple[list[Policy], float]:
    """A request's one local policy over the bottom ``states``, ``terminate`` rewarded at the
    goal (FP's and TLP's final policy), and the seconds planning it took. With ``shared`` the
    goal-independent part is the hierarchy's skeleton over ``states`` (TLP builds those at
    its initialisation); otherwise ``states`` are every bottom state and the POMDP is
    :func:`flat_task`'s, built for this request (FP has no initialisation)."""
    t0 = time.perf_counter()
    d, level, model = _bottom(run.h)
    opts = run.h.options
    name = level.names[run.goal]
    if shared:
        local = run.h.local_skeleton(d, states, with_help).with_goal(
            {run.goal}, opts.rewards(), (prefix, name), local_policy=True)
    else:       # FP: every bottom state, no help
        local = flat_task(model, run.goal, opts.rewards(), opts.discount, name, level.neighbours)
    policy, saved = solved_policy(f"{prefix}:{name}", d, local, opts, model.steps, cache,
                                  key=(prefix, run.h, run.goal))
    return [policy], time.perf_counter() - t0 + saved


def flat_task(model: LevelModel, goal: int, rewards: Rewards, discount: float, name: str,
              neighbours: tuple[np.ndarray, ...] | None = None) -> LocalPOMDP:
    """FP's POMDP of the task "reach ``goal``" over every state of the bottom level ``model``
    (reference implementation, ``concModel``): the local policy of a request whose sibling
    group is every state, so the paper's rewards (``eq:help-R-mod-1``, ``eq:aa-r-6`` …
    ``eq:aa-r-8``: ``terminate`` R+ at the goal and R- elsewhere, a step cost, R- for a move
    that cannot be executed) and ``terminate`` leading to the absorbing ``absb_g`` from the
    goal (``absb_ng`` from anywhere else), where ``terminate`` keeps earning R+. What FP plans
    with, and what ``khc pomdp --goal`` writes (docs/cassandra.md, "The task POMDP of a
    goal"). ``neighbours`` (the bottom level's) may be left out: every state is in the
    group, so there is no periphery for them to add."""
    every = np.arange(len(model.states))
    if neighbours is None:
        none = np.zeros(0, dtype=np.int64)
        neighbours = tuple(none for _ in every)
    return local_skeleton(model, every, neighbours, discount).with_goal(
        {int(goal)}, rewards, ("FP", name), local_policy=True)


class FlatPolicy(PolicyRun):
    """FP: one local policy over every bottom state, rewarded for ``terminate`` at the goal."""

    kind = "fp"

    def _plan(self, cache: dict | None) -> tuple[list[Policy], float]:
        return _goal_policy(self, "FP", np.arange(self.h.bottom.model.n_states), False, cache,
                            shared=False)

    def _run(self) -> Generator[int, int, None]:
        while True:
            outcome = yield from self._execute(self.final)
            self.trace.append(Event(self.steps, outcome, self.final.level, self.final.name))
            if outcome == "terminate":
                break
            self._check_bounces()
        self.trace.append(Event(self.steps, "done", self.final.level, self.final.name))


@dataclass(frozen=True, eq=False, slots=True)
class TwoLevelLegs:
    """TLP's initialisation: a policy for every (node, neighbour) pair of the top level."""

    #: (from, to) top-level node indices -> the leg's policy over the bottom states
    legs: dict[tuple[int, int], Policy]
    #: ``next_hop[a, g]``: the neighbour of node a on a shortest path to node g (-1: none)
    next_hop: np.ndarray
    #: each bottom state's top-level node, and each node's bottom states
    node_of: np.ndarray
    cells: list[np.ndarray]
    init_time_s: float


def next_hops(neighbours: tuple[np.ndarray, ...]) -> np.ndarray:
    """For every pair of nodes, the first node of a shortest path on the neighbour graph (ties
    to the lowest index); -1 where there is no path, the node itself on the diagonal."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import shortest_path

    n = len(neighbours)
    rows = np.repeat(np.arange(n), [len(nb) for nb in neighbours])
    cols = np.concatenate([np.asarray(nb, dtype=np.int64) for nb in neighbours]) if n else rows
    graph = sp.csr_array((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    dist = shortest_path(graph, unweighted=True)          # dist[a, g]: hops from a to g
    hop = np.full((n, n), -1, dtype=np.int64)
    hop[np.arange(n), np.arange(n)] = np.arange(n)
    for a in range(n):
        for g in np.flatnonzero(np.isfinite(dist[a]) & (dist[a] > 0)):
            hop[a, g] = min(int(y) for y in neighbours[a] if dist[y, g] == dist[a, g] - 1)
    return hop


def two_level_legs(h: Hierarchy, cache: dict | None = None) -> TwoLevelLegs:
    """Solve TLP's leg policies (its initialisation, timed)."""
    if h.sst.depth < 2:
        raise UsageError("tlp needs a hierarchy of at least two levels below the root (its top "
                         "level, and the bottom states)")
    t0 = time.perf_counter()
    d, level, model = _bottom(h)
    top = h.sst.levels[1]
    node_of = h.sst.ancestor_map(1)
    cells = [np.flatnonzero(node_of == x) for x in range(top.size)]
    opts = h.options
    legs: dict[tuple[int, int], Policy] = {}
    saved = 0.0
    for x in range(top.size):
        skeleton = local_skeleton(model, cells[x], level.neighbours, opts.discount)
        for y in top.neighbours[x]:
            y = int(y)
            local = skeleton.with_goal(set(cells[y].tolist()), opts.rewards(),
                                       (top.names[x], top.names[y]))
            legs[(x, y)], s = solved_policy(f"TLP:{top.names[x]}->{top.names[y]}", d, local,
                                            opts, model.steps, cache, key=("TLP leg", h, x, y))
            saved += s
        # what each request's final policy shares
        h.local_skeleton(d, cells[x], True).prepare_requests(opts.rewards())
    hop = next_hops(top.neighbours)
    return TwoLevelLegs(legs, hop, node_of, cells, time.perf_counter() - t0 + saved)


class TwoLevelPolicy(PolicyRun):
    """TLP: legs between top-level nodes along a shortest path, then a flat policy over the
    goal's node. The current node is the most likely one under the global belief, looked at
    again after every leg (so a leg that ends short is followed by the right next one)."""

    kind = "tlp"

    def __init__(self, h: Hierarchy, goal, *, legs: TwoLevelLegs, start=None,
                 limits: RunLimits | None = None, cache: dict | None = None) -> None:
        self.legs = legs
        super().__init__(h, goal, start=start, limits=limits, cache=cache)

    def _plan(self, cache: dict | None) -> tuple[list[Policy], float]:
        node = self.legs.node_of[self.goal]
        return _goal_policy(self, "TLP", self.legs.cells[node], True, cache, shared=True)

    def _run(self) -> Generator[int, int, None]:
        target = int(self.legs.node_of[self.goal])
        while True:
            here = int(np.argmax(self.level_belief(1)))
            if here == target:
                pol = self.final
            else:
                nxt = int(self.legs.next_hop[here, target])
                if nxt < 0:
                    names = self.h.sst.levels[1].names
                    raise RunFailure(NO_PATH, f"no path from {names[here]} to {names[target]} "
                                     "at the top level")
                pol = self.legs.legs[(here, nxt)]
            outcome = yield from self._execute(pol)
            self.trace.append(Event(self.steps, outcome, pol.level, pol.name))
            if pol is self.final and outcome == "terminate":
                break
            self._check_bounces()
        self.trace.append(Event(self.steps, "done", self.final.level, self.final.name))


@dataclass(frozen=True, eq=False, slots=True)
class Planner:
    """A planner ready for requests: ``planner(h, goal, start=..., limits=..., cache=...)``
    gives the run. ``init_time_s`` is what it computed before any request: TLP's legs and the
    skeletons of its final policies; HP's request skeletons (:func:`prepare_requests`), to which
    its compile adds (measured there); FP has none.

    An HP planner made ``on_demand`` (:func:`planner`) starts with none of its skeletons and
    builds, before each request, those of the request's groups not yet built
    (:func:`prepare_request`); ``init_time_s`` is then the seconds all of that took so far:
    the same work, done for the groups the requests use only, and still outside each
    request's planning time."""

    kind: str
    eager_s: float
    legs: TwoLevelLegs | None = None
    on_demand: bool = False
    #: the seconds each on-demand preparation took (one entry per request)
    _prepared: list = field(default_factory=list, init=False, repr=False, compare=False)

    @property
    def init_time_s(self) -> float:
        return self.eager_s + sum(self._prepared)

    def __call__(self, h: Hierarchy, goal, *, start=None, limits: RunLimits | None = None,
                 cache: dict | None = None) -> PolicyRun:
        if self.kind == "hp":
            if self.on_demand:
                self._prepared.append(prepare_request(h, goal))
            return HierarchicalPolicy(h, goal, start=start, limits=limits, cache=cache)
        if self.kind == "fp":
            return FlatPolicy(h, goal, start=start, limits=limits, cache=cache)
        return TwoLevelPolicy(h, goal, legs=self.legs, start=start, limits=limits, cache=cache)


def planner(kind: str, h: Hierarchy, cache: dict | None = None, *,
            on_demand: bool = False) -> Planner:
    """The planner ``kind`` (``hp``, ``fp`` or ``tlp``) for ``h``, initialised.

    ``on_demand`` (HP only; ``khc run``): prepare each request's skeletons before it, not
    every group's now. The actions and outcomes are the same, and so is each request's
    planning time; ``khc bench`` initialises HP in full, so that its ``init_time_s`` is the
    paper's (every group, before any request)."""
    if kind not in PLANNERS:
        raise UsageError(f"unknown planner {kind!r}; known: {', '.join(PLANNERS)}")
    # loading the solver's compiled loops is loading code, as an import is: once per process,
    # before the initialisation's clock starts (docs/solvers.md, "Compiled loops")
    load_compiled(h.options)
    if kind == "tlp":
        legs = two_level_legs(h, cache)
        return Planner(kind, legs.init_time_s, legs)
    if kind == "hp":
        if on_demand:
            return Planner(kind, 0.0, on_demand=True)
        return Planner(kind, prepare_requests(h))
    return Planner(kind, 0.0)
