"""Hierarchical policies for task requests (paper section 6).

:func:`plan` is Algorithm 2: one local policy per SST level below the root, along the goal's
hierarchical state. :class:`HierarchicalPolicy` executes them (Algorithms 3–6) step by step:
``act()`` gives the next concrete action, ``observe(o)`` takes what the robot perceived, and
``done`` says when it has finished. The recursion of Algorithm 4 (a policy whose actions are
abstract actions runs their policies, down to concrete actions) is a Python generator, so the
same code serves the simulator, an external robot and an embedding program.

Guards make every run end: a bound on concrete steps and a bound on control passing up and
down between levels without a concrete step ("bouncing"); a policy never runs an abstract action
again that returned without a concrete step before the next one. Each ends the run with its
reason (:data:`khc.run.FAILURES`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Generator
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from khc.diagnostics import did_you_mean
from khc.errors import UsageError
from khc.hierarchy.build import Hierarchy, Options
from khc.hierarchy.local import LocalPOMDP
from khc.run import ABSTRACT_ARRIVAL, BOUNCING, CONFIDENCE, STEP_BOUND
from khc.run.reachable import warn_unreachable


@dataclass(frozen=True, eq=False, slots=True)
class Policy:
    """A solved local POMDP: an abstract action's, or one level's local policy of a request.

    ``level`` is the SST level of its states; its actions (but ``terminate``/``help``) are the
    actions of that level's model.
    """

    name: str
    level: int
    local: LocalPOMDP
    alphas: np.ndarray
    alpha_actions: np.ndarray
    #: an abstract action's target node (an index of level ``level - 1``); ``None`` for a
    #: request's policy
    target: int | None = None

    @property
    def extra(self) -> int:
        return self.local.extra


@dataclass(frozen=True, slots=True)
class RunLimits:
    """How a run, and HP's abstract actions in it, end (docs/run.md, "How a run goes").

    ``max_steps`` 0: 2 x the bottom states + 20. ``confidence``: the bottom-level policy's
    ``terminate`` ends the run only once the belief at the goal is at least this (0: whenever
    it chooses terminate, the paper's letter). ``interrupt``: HP's levels all decide again
    at every concrete step, so an abstract action ends as soon as the policy that chose it
    would choose another (False, the default: it runs until its own policy terminates,
    Algorithm 4 as written). ``abstract_arrival``: an abstract action also ends once its
    target holds more than this share of its level's belief (``None``: only when its own
    policy terminates). ``request_arrival``: with ``abstract_arrival``, HP's request policies
    above the bottom level also pass control down once the goal's node at their level holds
    more than that share (docs/run.md, "Executing a policy")."""

    max_steps: int = 0
    bounce: int = 0  # 0: 4 x the number of levels
    confidence: float = CONFIDENCE
    interrupt: bool = False
    abstract_arrival: float | None = ABSTRACT_ARRIVAL
    request_arrival: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.confidence <= 1.0:
            raise UsageError(f"the arrival confidence is a probability, not {self.confidence}")
        if self.abstract_arrival is not None and not 0.0 < self.abstract_arrival <= 1.0:
            raise UsageError(f"the abstract actions' arrival is a probability above 0, not "
                             f"{self.abstract_arrival}")
        if self.max_steps < 0:
            raise UsageError(f"the step bound must be positive, not {self.max_steps}")

    def step_limit(self, n_states: int) -> int:
        return self.max_steps or 2 * n_states + 20

    def bounce_limit(self, depth: int) -> int:
        return self.bounce or 4 * depth


@dataclass
class Event:
    """One entry of a run's trace (``--trace``)."""

    step: int
    kind: str           # "action", "terminate", "help", "fail", "done"
    level: int
    policy: str
    action: str | None = None
    observation: str | None = None
    detail: str | None = None


def goal_index(h: Hierarchy, goal: str) -> int:
    """The bottom state a goal names: a state name (``C12``) or ``var=value,...``."""
    return bottom_state(h.bottom, goal)


def bottom_state(bottom, goal: str) -> int:
    """The state of the bottom POMDP ``bottom`` (:class:`khc.weigh.Bottom`) that ``goal``
    names (:func:`goal_index` without a hierarchy: ``khc pomdp --goal``)."""
    states = bottom.model.states
    if goal in states:
        return states.index(goal)
    if "=" in goal:
        wanted = dict(part.split("=", 1) for part in goal.split(",") if "=" in part)
        unknown = sorted(set(wanted) - set(bottom.variables))
        if unknown:
            raise UsageError(f"unknown variable {unknown[0]!r} in goal {goal!r}; the variables "
                             f"are {', '.join(bottom.variables)}")
        vals = []
        for v in bottom.variables:
            if v not in wanted:
                raise UsageError(f"goal {goal!r} gives no value for variable {v!r}")
            names = [str(x) for x in bottom.values[v]]
            if wanted[v] not in names:
                raise UsageError(f"{wanted[v]!r} is not a value of {v!r}" +
                                 _hint(wanted[v], names))
            vals.append(names.index(wanted[v]))
        match = np.flatnonzero((bottom.state_values == np.asarray(vals)).all(axis=1))
        if not len(match):
            raise UsageError(f"goal {goal!r} is a state the constraints rule out")
        return int(match[0])
    raise UsageError(f"unknown state {goal!r}" + _hint(goal, states))


def _hint(name: str, names) -> str:
    hint = did_you_mean(name, names, cutoff=0.5)
    return f"; {hint}" if hint else ""


# ---------------------------------------------------------------------------------- planning
def hierarchical_state(h: Hierarchy, goal: int) -> list[int]:
    """Node indices from the root (level 0) down to the goal state (``[root, B2, R3, S6, C12]``)."""
    return list(reversed(h.sst.ancestors(goal)))


#: The backend for local policies the compile options' solver does not take (too large for
#: ``dense``: FP and TLP on large worlds).
FALLBACK_SOLVER = "sarsop"


def backend_for(model, options: Options):
    """The compile options' solver (a backend object) if ``model`` fits it, else
    :data:`FALLBACK_SOLVER`'s. Either may run its compiled loops where it has them
    (:attr:`khc.solvers.base.Solver.compiled`): a planner's policies are solved for its
    run, not stored in an artefact, and every planner solves through here."""
    from khc.solvers import get

    solver = get(options.solver, compiled=True)
    return solver if solver.fits(model) is True else get(FALLBACK_SOLVER, compiled=True)


def load_compiled(options: Options, *, build: bool = True) -> float | None:
    """Load the compiled loops that :func:`backend_for`'s solver may run (once per process;
    the seconds it took). ``build=False``: only where they are already built (``None``: they
    were not, and this process plans without them; :meth:`khc.solvers.base.Solver.load_compiled`)."""
    from khc.solvers import get

    return get(options.solver, compiled=True).load_compiled(build=build)


def solve_local(local: LocalPOMDP, options: Options, steps: np.ndarray, cache=None,
                settings=None, key=None) -> tuple[np.ndarray, np.ndarray, float]:
    """Solve a local POMDP with the compile options' backend (:func:`backend_for`); returns
    alphas, their actions and the seconds computing them took (also when ``cache``, a dict,
    already held them). With a ``cache``, ``key`` names the local POMDP in it exactly (the
    planners name theirs by hierarchy, level and node, which fix the model)."""
    if cache is not None and key is None:
        raise ValueError("a cached local policy needs the key that names its local POMDP")
    if cache is not None and key in cache:
        # the time reported is that of computing the policy, never of fetching it
        return cache[key]
    t0 = time.perf_counter()
    result = backend_for(local.model, options).solve(
        local.model, settings or options.settings(), trusted=True)
    elapsed = time.perf_counter() - t0
    alphas = np.asarray(result.policy.alphas)
    actions = np.asarray(result.policy.actions)
    if cache is not None:
        cache[key] = (alphas, actions, elapsed)
    return alphas, actions, elapsed


def solved_policy(name: str, level: int, local: LocalPOMDP, options: Options,
                  steps: np.ndarray, cache=None, settings=None, key=None
                  ) -> tuple[Policy, float]:
    """The solved :class:`Policy`, and the seconds a cache hit saved (to be added back to a
    planning time, which is always that of computing the policies). ``settings``: the
    options' solver settings, where the caller has them already; ``key``: as
    :func:`solve_local`'s."""
    t0 = time.perf_counter()
    alphas, actions, spent = solve_local(local, options, steps, cache, settings, key)
    saved = max(spent - (time.perf_counter() - t0), 0.0)
    return Policy(name, level, local, alphas, actions), saved


def plan(h: Hierarchy, goal: int | str, *, cache: dict | None = None) -> tuple[list[Policy], float]:
    """Algorithm 2: the local policies for reaching ``goal``, top level first, and the seconds
    spent building and solving them. What does not depend on the goal (each sibling group's
    :meth:`Hierarchy.local_skeleton`) is built once per hierarchy: by :func:`prepare_requests`
    (every group) or :func:`prepare_request` (this goal's groups) before the request, or else
    by the first request over that group, inside its planning time."""
    if isinstance(goal, str):
        goal = goal_index(h, goal)
    t0 = time.perf_counter()
    saved = 0.0
    gh = hierarchical_state(h, goal)
    out: list[Policy] = []
    opts = h.options
    rewards, settings = opts.rewards(), opts.settings()
    for i, siblings in request_groups(h, gh):
        level, model = h.sst.levels[i], h.models[i]
        local = h.local_skeleton(i, siblings, i > 1).with_goal(
            {gh[i]}, rewards, (level.names[gh[i]], level.names[gh[i]]), local_policy=True)
        # level i's node fixes this local POMDP within h (its sibling group and goal)
        policy, s = solved_policy(f"LP{i}:{level.names[gh[i]]}", i, local, opts, model.steps,
                                  cache, settings, key=("LP", h, i, gh[i]))
        out.append(policy)
        saved += s
    return out, time.perf_counter() - t0 + saved


def request_groups(h: Hierarchy, gh: list[int]) -> list[tuple[int, np.ndarray]]:
    """The sibling groups a request for the goal with hierarchical state ``gh`` plans over:
    ``(level, the level's indices of the goal's ancestor's siblings)``, top level first — one
    per level, the groups whose skeletons :func:`plan` uses."""
    out = []
    for i in range(1, h.sst.depth + 1):
        level, above = h.sst.levels[i], h.sst.levels[i - 1]
        out.append((i, above.children_of(level)[gh[i - 1]]))
    return out


def prepare_requests(h: Hierarchy) -> float:
    """Build every sibling group's request skeleton and what its requests share
    (:meth:`khc.hierarchy.local.LocalSkeleton.prepare_requests`): what :func:`plan` needs
    whatever the goal, as an initialisation before requests (``khc bench``'s HP
    initialisation); returns the seconds it took."""
    t0 = time.perf_counter()
    rewards = h.options.rewards()
    for i in range(1, h.sst.depth + 1):
        for siblings in h.sst.levels[i - 1].children_of(h.sst.levels[i]):
            if len(siblings):
                h.local_skeleton(i, siblings, i > 1).prepare_requests(rewards)
    return time.perf_counter() - t0


def prepare_request(h: Hierarchy, goal: int | str) -> float:
    """:func:`prepare_requests` for the groups one goal's request plans over only (one per
    level, :func:`request_groups`): the same skeletons and shared parts, built where they are
    not yet, so that the request's planning time is its goal's part and its solves, as after
    the whole initialisation. A large world's run (``khc run``) touches a handful of its
    thousands of groups; returns the seconds it took (0 when all were built)."""
    if isinstance(goal, str):
        goal = goal_index(h, goal)
    t0 = time.perf_counter()
    rewards = h.options.rewards()
    for i, siblings in request_groups(h, hierarchical_state(h, goal)):
        h.local_skeleton(i, siblings, i > 1).prepare_requests(rewards)
    return time.perf_counter() - t0


# --------------------------------------------------------------------------------- execution
def entropy_weighted(alphas: np.ndarray, extra: int, outside: np.ndarray) -> np.ndarray:
    """Algorithm 5: divide each alpha vector's ``extra`` entry by ``1 + |alpha·E/E_max|``, where
    E is the entropy of the belief mass outside the local states (normalised) and E_max that of
    a uniform distribution over them."""
    n = len(outside)
    total = float(outside.sum())
    if n <= 1 or total <= 0.0:
        return alphas
    p = outside[outside > 0] / total
    e = float(-(p * np.log2(p)).sum())
    e_max = math.log2(n)
    if e <= 0.0:
        return alphas
    out = alphas.copy()
    col = out[:, extra]
    out[:, extra] = col / (1.0 + np.abs(col * (e / e_max)))
    return out


def lookahead(model, b: np.ndarray, alphas: np.ndarray, exclude: set) -> int:
    """The action with the best one-step lookahead value at local belief ``b``:
    ``R(b, a) + gamma * sum_o Pr(o | b, a) * max_alpha alpha . b_ao``, over the actions not in
    ``exclude``. Used when the policy's own choice (terminate) is overruled."""
    from khc.pomdp.model import as_dense

    rewards = model.expected_reward() @ b
    best, best_q = -1, -np.inf
    for a in range(model.n_actions):
        if a in exclude:
            continue
        T, Z = as_dense(model.T[a]), as_dense(model.Z[a])
        joint = (b @ T)[:, None] * Z                     # Pr(s2, o | b, a)
        p_o = joint.sum(axis=0)
        seen = p_o > 1e-12
        nxt = joint[:, seen] / p_o[seen]                 # successor beliefs, one per column
        q = float(rewards[a]) + model.discount * float(p_o[seen] @ (alphas @ nxt).max(axis=0))
        if q > best_q:
            best, best_q = a, q
    return best


def filter_step(t_transposed, z: np.ndarray, b: np.ndarray) -> np.ndarray:
    """One step of the run's Bayes filter: the belief ``b`` after an action whose transposed
    transition matrix is ``t_transposed`` and an observation whose likelihood over the states
    is ``z``. Every planner runs it (:meth:`PolicyRun._update`), and ``khc show`` replays a
    trace's beliefs with it (:func:`khc.show.trace.replay_beliefs`): one arithmetic, the same
    beliefs."""
    b = (t_transposed @ b) * z
    total = b.sum()
    if total <= 0:
        # the observation is impossible where the robot believed it was (it was moved, or
        # the model is wrong): relocalise from the observation alone
        b, total = z.astype(np.float64), float(z.sum())
    return b / total if total > 0 else np.full(len(b), 1.0 / len(b))


class BeliefFilter:
    """:func:`filter_step` over one model's actions and observations by index, with what each
    action needs made once: its transposed transition matrix, and its observation matrix as
    csc (a column of a csr matrix costs a pass over all its entries; the csc copy, ~1 ms at
    10,000 cells, makes each step read one column). The run's filter
    (:meth:`PolicyRun._update`) and ``khc show``'s replay of a trace
    (:func:`khc.show.trace.replay_beliefs`) are both one of these."""

    def __init__(self, model) -> None:
        self.model = model
        self._z_csc: dict[int, object] = {}
        self._t_transposed: dict[int, object] = {}

    def column(self, action: int, observation: int) -> np.ndarray:
        """``Z[action][:, observation]`` as a dense vector over the states."""
        z = self.model.Z[action]
        if not sp.issparse(z):
            return np.asarray(z)[:, observation]
        csc = self._z_csc.get(action)
        if csc is None:
            csc = self._z_csc[action] = sp.csc_array(z)
        lo, hi = csc.indptr[observation], csc.indptr[observation + 1]
        col = np.zeros(csc.shape[0])
        np.add.at(col, csc.indices[lo:hi], csc.data[lo:hi])
        return col

    def step(self, b: np.ndarray, action: int, observation: int) -> np.ndarray:
        """The belief after ``action`` and ``observation`` from ``b``."""
        t = self._t_transposed.get(action)
        if t is None:
            t = self._t_transposed[action] = self.model.T[action].T
        return filter_step(t, self.column(action, observation), b)


def local_belief(level_belief: np.ndarray, states: np.ndarray, n_local: int) -> np.ndarray:
    """``eq:map-b-1`` … ``eq:map-b-3``: the local states keep their mass, ``extra`` gets the
    rest, the absorbing states none."""
    b = np.zeros(n_local)
    inside = level_belief[states]
    b[:len(states)] = inside
    b[len(states)] = max(float(level_belief.sum() - inside.sum()), 0.0)
    return b


class RunFailure(Exception):
    """A guard ended the run: ``reason`` is one of :data:`khc.run.FAILURES`, ``detail`` says
    what happened in words."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason, self.detail = reason, detail


class PolicyRun:
    """A plan for one goal, executed step by step against any environment: the part every
    planner shares (the filter, the API, the execution of one local policy with Algorithms
    4-5 and the arrival rule). A planner says which local policies it plans (:meth:`_plan`) and
    in which order control passes between them (:meth:`_run`); see :mod:`khc.run.planners`.

    >>> # policy = khc.plan(khc.load("world.hpomdp"), "C12", start="C1")
    >>> # while not policy.done: policy.observe(robot.do(policy.act()))
    """

    #: the planner's short name (``hp``, ``fp``, ``tlp``)
    kind = ""

    def __init__(self, h: Hierarchy, goal: int | str, *, start: np.ndarray | None = None,
                 limits: RunLimits | None = None, cache: dict | None = None) -> None:
        self.h = h
        self.goal = goal_index(h, goal) if isinstance(goal, str) else int(goal)
        self.policies, self.planning_time = self._plan(cache)
        #: the policy whose ``terminate`` ends the run
        self.final = self.policies[-1]
        n = h.bottom.model.n_states
        if start is None:
            self.bottom_belief = np.full(n, 1.0 / n)
        else:
            b0 = np.asarray(start, dtype=np.float64)
            if b0.shape != (n,) or not np.isfinite(b0).all() or (b0 < 0).any() or b0.sum() <= 0:
                raise UsageError(f"a start belief is {n} non-negative numbers with a positive "
                                 "sum")
            self.bottom_belief = b0 / b0.sum()
        self.limits = limits or RunLimits()
        self.max_steps = self.limits.step_limit(n)
        self._ancestors = {d: h.sst.ancestor_map(d) for d in range(1, h.sst.depth + 1)}
        # indices only: a loaded hierarchy reads an abstract action when it first runs
        self._by_level = {d: h.level_actions(d) for d in range(1, h.sst.depth)}
        self._aa_policies: dict[tuple[int, int], Policy] = {}
        self._filter = BeliefFilter(h.bottom.model)
        self._obs_index: dict[str, int] | None = None
        self.steps = 0
        #: names of the policies in control, outermost first (the run's call stack)
        self.stack: list[str] = []
        self.trace: list[Event] = []
        self.done = False
        #: why a guard ended the run (one of :data:`khc.run.FAILURES`), or ``None``
        self.failure: str | None = None
        #: the failure in words
        self.failure_detail: str | None = None
        self._pending: int | None = None
        self._since_step_bounces = 0
        self._gen = self._run()
        self._advance(None)

    # -- the API ------------------------------------------------------------------------------
    def act(self) -> str | None:
        """The next concrete action to perform (``None`` once done)."""
        if self.done:
            return None
        return self.h.bottom.model.actions[self._pending]

    def observe(self, observation: str | int) -> None:
        """What the robot perceived after the last action."""
        if self.done:
            raise UsageError("the policy is done; it takes no more observations")
        if isinstance(observation, str):
            if self._obs_index is None:
                # a large world has one observation per cell: a search of the names per step
                # cost ~0.4 ms at 50,000 cells
                self._obs_index = {o: i for i, o in
                                   reversed(list(enumerate(self.h.bottom.model.observations)))}
            got = self._obs_index.get(observation)
            if got is None:
                obs = self.h.bottom.model.observations
                raise UsageError(f"unknown observation {observation!r}" + _hint(observation, obs))
            observation = got
        self._update(self._pending, int(observation))
        self._advance(int(observation))

    def belief(self, level: int | None = None) -> dict[str, float]:
        """The global belief at ``level`` (default: the bottom), as name → probability."""
        level = self.h.sst.depth if level is None else level
        b = self.level_belief(level)
        names = self.h.sst.levels[level].names
        return {names[i]: float(b[i]) for i in np.flatnonzero(b)}

    def level_belief(self, level: int) -> np.ndarray:
        """Algorithm 3: the bottom belief summed up the tree to ``level``."""
        if level == self.h.sst.depth:
            return self.bottom_belief
        return np.bincount(self._ancestors[level], weights=self.bottom_belief,
                           minlength=self.h.sst.levels[level].size)

    def believes_at_goal(self) -> bool:
        return int(np.argmax(self.bottom_belief)) == self.goal

    # -- what a planner defines ---------------------------------------------------------------
    def _plan(self, cache: dict | None) -> tuple[list[Policy], float]:
        """The request's local policies and the seconds computing them took."""
        raise NotImplementedError

    def _run(self) -> Generator[int, int, None]:
        """Control: which policy runs when (a generator of concrete actions)."""
        raise NotImplementedError

    # -- internals ------------------------------------------------------------------------------
    def _advance(self, observation: int | None) -> None:
        try:
            self._pending = self._gen.send(observation) if observation is not None \
                else next(self._gen)
        except StopIteration:
            self.done = True
            self._pending = None
        except RunFailure as exc:
            self.failure, self.failure_detail = exc.reason, exc.detail
            self.trace.append(Event(self.steps, "fail", 0, "", detail=str(exc)))
            self.done = True
            self._pending = None

    def _update(self, action: int, observation: int) -> None:
        self.bottom_belief = self._filter.step(self.bottom_belief, action, observation)
        self.steps += 1
        self._since_step_bounces = 0

    def _aa_policy(self, level: int, k: int) -> Policy:
        key = (level, k)
        if key not in self._aa_policies:
            aa = self.h.actions[self._by_level[level][k]]
            self._aa_policies[key] = Policy(aa.name, level + 1, aa.local, aa.alphas,
                                            aa.alpha_actions, aa.target)
        return self._aa_policies[key]

    def _check_bounces(self) -> None:
        self._since_step_bounces += 1
        if self._since_step_bounces > self.limits.bounce_limit(self.h.sst.depth):
            raise RunFailure(BOUNCING, f"control passed between policies "
                             f"{self._since_step_bounces} times without a concrete step")

    def _execute(self, pol: Policy) -> Generator[int, int, str]:
        """Algorithm 4: run one policy until it chooses terminate (or help)."""
        depth = self.h.sst.depth
        local = pol.local
        term, helper = local.terminate, local.help
        self.stack.append(pol.name)
        try:
            return (yield from self._loop(pol, local, term, helper, depth))
        finally:
            self.stack.pop()

    def _choose(self, pol: Policy, exclude: set[int]) -> int:
        """Algorithms 4-5 for one decision: the local action ``pol`` takes at the current
        belief (its best alpha vector's, on the entropy-weighted vectors), none of
        ``exclude`` (abstract actions that returned without a concrete step at this belief).
        An abstract action's policy terminates once its target holds more than
        ``limits.abstract_arrival`` of its level's belief; the final policy's terminate is
        overruled below the arrival confidence (docs/run.md, "Arriving")."""
        local = pol.local
        term, helper = local.terminate, local.help
        arrival = self.limits.abstract_arrival
        if pol.target is not None and arrival is not None and \
                self.level_belief(pol.level - 1)[pol.target] > arrival:
            return term
        if self._passes_down(pol):
            return term
        level_b = self.level_belief(pol.level)
        b = local_belief(level_b, local.states, local.model.n_states)
        outside = np.delete(level_b, local.states)
        alphas = entropy_weighted(pol.alphas, local.extra, outside)
        values = alphas @ b
        if exclude:
            values = np.where(np.isin(pol.alpha_actions, list(exclude)), -np.inf, values)
        a = term if not np.isfinite(values).any() else \
            int(pol.alpha_actions[int(np.argmax(values))])
        if a == term and pol is self.final and \
                self.bottom_belief[self.goal] < self.limits.confidence:
            # not yet sure enough of having arrived: act on (docs/run.md, "Arriving")
            a = lookahead(local.model, b, alphas, exclude={term, helper} | exclude)
            a = term if a < 0 else a
        return a

    def _passes_down(self, pol: Policy) -> bool:
        """Whether ``pol`` terminates on the belief before it chooses (HP's request policies:
        :meth:`HierarchicalPolicy._passes_down`)."""
        return False

    def _loop(self, pol: Policy, local: LocalPOMDP, term: int, helper: int | None,
              depth: int) -> Generator[int, int, str]:
        # Local actions (abstract actions) that returned without a concrete step since the
        # belief last changed: running one again at the same belief cannot do anything else,
        # so the policy takes its best other action (docs/run.md, "Executing a policy").
        idle: set[int] = set()
        while True:
            a = self._choose(pol, idle)
            if a == term:
                return "terminate"
            if helper is not None and a == helper:
                return "help"
            level_action = int(local.actions[a])
            if pol.level == depth:
                yield from self._step(pol, level_action)
                idle.clear()
                continue
            steps_before = self.steps
            yield from self._execute(self._aa_policy(pol.level, level_action))
            if self.steps > steps_before:
                idle.clear()
            else:
                idle.add(a)

    def _step(self, pol: Policy, level_action: int) -> Generator[int, int, None]:
        """One concrete action, chosen by ``pol``: yielded, and its observation traced."""
        if self.steps >= self.max_steps:
            raise RunFailure(STEP_BOUND, f"no goal after {self.steps} steps (the step bound)")
        obs = yield level_action
        self.trace.append(Event(self.steps, "action", pol.level, pol.name,
                                self.h.bottom.model.actions[level_action],
                                self.h.bottom.model.observations[obs]))


class HierarchicalPolicy(PolicyRun):
    """HP, the paper's planner: one local policy per SST level (Algorithm 2), run top-down
    (Algorithm 6); abstract actions run their own policies one level down (Algorithm 4)."""

    kind = "hp"
    #: the concrete step at which a request's policy last asked for help (-1: never)
    _helped_at = -1

    def _plan(self, cache: dict | None) -> tuple[list[Policy], float]:
        return plan(self.h, self.goal, cache=cache)

    def _passes_down(self, pol: Policy) -> bool:
        """A request's policy above the bottom level passes control down (terminates) once
        the goal's node at its level holds more than ``limits.abstract_arrival`` of the
        level's belief, as an abstract action ends at its target; not at the step at which the
        policy below asked for help, which would bounce (docs/run.md, "Executing a
        policy")."""
        arrival = self.limits.abstract_arrival
        if not self.limits.request_arrival or arrival is None or pol is self.final or \
                pol.target is not None or self._helped_at == self.steps:
            return False
        node = int(self._ancestors[pol.level][self.goal])
        return bool(self.level_belief(pol.level)[node] > arrival)

    def _run(self) -> Generator[int, int, None]:
        """Algorithm 6: run the local policies top-down; terminate passes control down, help
        up."""
        i = 0
        while i < len(self.policies):
            if self.limits.interrupt:
                outcome = yield from self._interrupting(self.policies[i])
            else:
                outcome = yield from self._execute(self.policies[i])
            self.trace.append(Event(self.steps, outcome, self.policies[i].level,
                                    self.policies[i].name))
            if outcome == "terminate":
                i += 1
            else:
                i = max(i - 1, 0)
                self._helped_at = self.steps
            self._check_bounces()
        self.trace.append(Event(self.steps, "done", self.h.sst.depth, self.policies[-1].name))

    def _interrupting(self, top: Policy) -> Generator[int, int, str]:
        """Run the request's policy ``top`` with its abstract actions interrupted: at every
        concrete step the chain of decisions is made again from ``top`` down (``top``
        chooses an action; an abstract action's policy chooses one of its own; ... down to a
        concrete action), so an abstract action lasts while the policy that chose it would
        choose it again. Within one decision, an abstract action whose own policy terminates
        (or asks for help) is left out and its parent chooses again, as
        :meth:`_loop` does for one that returned without a step. Returns ``top``'s
        ``terminate`` or ``help``."""
        depth = self.h.sst.depth
        while True:
            chain, chosen, exclude = [top], [], [set()]
            while True:
                pol = chain[-1]
                a = self._choose(pol, exclude[-1])
                local = pol.local
                if a == local.terminate or (local.help is not None and a == local.help):
                    if len(chain) == 1:
                        self.stack[:] = []
                        return "terminate" if a == local.terminate else "help"
                    chain.pop()
                    exclude.pop()
                    exclude[-1].add(chosen.pop())
                    continue
                level_action = int(local.actions[a])
                if pol.level == depth:
                    break
                chosen.append(a)
                chain.append(self._aa_policy(pol.level, level_action))
                exclude.append(set())
            self.stack[:] = [p.name for p in chain]
            yield from self._step(chain[-1], level_action)


def request(h: Hierarchy, goal: str | int, *, start: str | int | None = None,
            belief=None, max_steps: int | None = None, confidence: float | None = None,
            cache: dict | None = None, interrupt: bool = False,
            abstract_arrival: float | None = ABSTRACT_ARRIVAL,
            request_arrival: bool = True) -> HierarchicalPolicy:
    """A :class:`HierarchicalPolicy` for ``goal`` (a state name, or ``var=value,...``):
    ``act()``, ``observe(o)``, ``belief(level)``, ``done``. The Python API's one entry for a
    request (``khc.plan`` is this function).

    ``start`` (a state) gives a point-mass initial belief; ``belief`` a vector over the
    bottom states (default: uniform). ``confidence``: the belief at the goal the run must
    reach before it ends (default :data:`khc.run.CONFIDENCE`; 0 for the paper's letter).
    ``interrupt``, ``abstract_arrival`` and ``request_arrival``: how abstract actions and the
    request's policies end (:class:`RunLimits`).

    Raises :class:`khc.errors.UnreachableGoal` when the start (or every state the belief
    holds) cannot reach the goal, and warns (``UserWarning``) when only part of the
    belief can (:func:`khc.run.reachable.request_reach`).

    >>> # policy = request(khc.load("world.hpomdp"), "C12", start="C1")
    """
    n = h.bottom.model.n_states
    b0 = None
    s0 = None
    if start is not None:
        s0 = goal_index(h, start) if isinstance(start, str) else int(start)
        b0 = np.zeros(n)
        b0[s0] = 1.0
    elif belief is not None:
        b0 = np.asarray(belief, dtype=np.float64)
    goal = goal_index(h, goal) if isinstance(goal, str) else int(goal)
    warn_unreachable(h.bottom.model, goal, start=s0,
                     belief=np.full(n, 1.0 / n) if b0 is None else b0)
    limits = RunLimits(max_steps=max_steps or 0,
                       confidence=CONFIDENCE if confidence is None else confidence,
                       interrupt=interrupt, abstract_arrival=abstract_arrival,
                       request_arrival=request_arrival)
    return HierarchicalPolicy(h, goal, start=b0, limits=limits, cache=cache)
