"""A Gymnasium environment over a compiled world (docs/gym.md):
``khc.gym.make("world.hpomdp", goal="C12")``.

The environment is the task ``khc run`` performs, seen from the agent's side:

* **Spaces.** Actions are the bottom POMDP's (``Discrete``, in its order), then
  ``terminate``: the agent's declaration that it has arrived, as the request's policies
  declare it (paper Algorithm 6; ``khc run`` ends there). Observations are the bottom POMDP's,
  then ``none``, what the paper's local POMDPs observe after ``terminate`` (``eq:aa-o-2``) and
  what :meth:`KhcEnv.reset` returns (an episode starts without a perception). The names are
  :attr:`KhcEnv.action_names` and :attr:`KhcEnv.observation_names`, and every ``info`` names
  its step's action and observation.
* **Rewards**, the paper's for a request (section 7's flat task, as FP plans it: the compile
  options' ``R+``, ``R-`` and step cost): a move costs the step cost, or ``R-`` where the
  action cannot be executed (:func:`khc.hierarchy.local.punished_rows`, ``eq:aa-r-7``);
  ``terminate`` gives ``R+`` at the goal and ``R-`` anywhere else
  (:func:`khc.hierarchy.local.terminate_rewards`, ``eq:help-R-mod-1``). Undiscounted: the
  return is their sum (the compile options' discount is for the solvers).
* **Episodes** are *terminated* by ``terminate`` (a success exactly when the robot is at the
  goal, as ``khc run`` judges a declared arrival), and *truncated* by the move that reaches
  the step bound (``khc run``'s: 2 x states + 20 unless given). Reaching the goal does not
  end an episode: the agent cannot see where it is, and an episode that stopped there would
  tell it (docs/gym.md, "Why the agent declares arrival").
* **Seeds** as ``khc run --seed S``: ``reset(seed=S)`` makes ``np_random`` the generator
  ``khc run`` makes (``np.random.default_rng(S)``, the same stream), the start is drawn from
  it as ``khc run`` draws it (:func:`khc.run.episodes.sample_start`) and every step by
  ``khc run``'s own simulator (:class:`khc.run.env.Simulator`) on it. So HP through this
  environment takes ``khc run``'s steps (:class:`PolicyAgent`; tests/test_gym.py), episode
  after episode when ``reset()`` is called without a seed.

Each step reads one reward from an ``(actions + 1, states)`` table made at construction and
samples two sparse rows: nothing per step grows with the world.

gymnasium is an optional dependency (``pip install 'khc[gym]'``): ``import khc`` never imports
this module, and importing it without gymnasium raises :class:`ModuleNotFoundError` saying
what to install.
"""

from __future__ import annotations

import os
import warnings

import numpy as np

#: what importing this module without gymnasium says
MISSING = ("khc.gym needs gymnasium, which is not installed: pip install 'khc[gym]' "
           "(or pip install gymnasium)")

try:
    import gymnasium
    from gymnasium import spaces
    from gymnasium.error import ResetNeeded
except ImportError as _exc:                                  # gymnasium is an optional extra
    raise ModuleNotFoundError(MISSING, name="gymnasium") from _exc

from khc.errors import UsageError
from khc.hierarchy.build import Hierarchy
from khc.hierarchy.local import NONE, TERMINATE, punished_rows, terminate_rewards
from khc.run import ABSTRACT_ARRIVAL, ARRIVED_ELSEWHERE, CONFIDENCE, STEP_BOUND
from khc.run.env import Simulator
from khc.run.episodes import ShortestPaths, sample_start
from khc.run.policy import RunLimits, goal_index
from khc.run.reachable import request_reach
from khc.run.runner import start_belief

#: the id :func:`make` makes (``gymnasium.make(ENV_ID, world=..., goal=...)`` does the same)
ENV_ID = "khc/World-v0"
BELIEFS = ("known", "uniform")


class KhcEnv(gymnasium.Env):
    """One goal in a compiled world (module docstring; docs/gym.md).

    ``world``: a ``.hpomdp`` path or a loaded :class:`~khc.hierarchy.build.Hierarchy`.
    ``goal`` and ``start``: state names (``C12``, or ``var=value,...``) or indices; without a
    ``start`` each episode draws one as ``khc run`` does. ``belief``: ``known`` (``khc run``'s
    default: the robot knows where it starts, so ``reset``'s info names the start) or
    ``uniform`` (it does not; the info leaves it out). ``max_steps``: the bound on moves
    (``None``: 2 x states + 20, ``khc run``'s)."""

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(self, world, goal: str | int, *, start: str | int | None = None,
                 belief: str = "known", max_steps: int | None = None,
                 render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise UsageError(f"render_mode {render_mode!r} is not one of "
                             f"{', '.join(self.metadata['render_modes'])} (docs/gym.md)")
        if belief not in BELIEFS:
            raise UsageError(f"belief is 'known' or 'uniform', not {belief!r}")
        if isinstance(world, Hierarchy):
            h = world
        elif isinstance(world, (str, os.PathLike)):
            import khc

            h = khc.load(world)
        else:
            raise UsageError(f"world is a .hpomdp path or a loaded hierarchy, not "
                             f"{type(world).__name__}")
        model = h.bottom.model
        n = model.n_states
        for name, names in ((TERMINATE, model.actions), (NONE, model.observations)):
            if name in names:
                raise UsageError(f"the world already has a {name!r}, the name khc.gym adds "
                                 "(docs/gym.md)")
        self.hierarchy = h
        self.model = model
        self.goal = _state(h, goal)
        self.start = None if start is None else _state(h, start)
        self.belief = belief
        self.render_mode = render_mode
        # refused (UnreachableGoal) or warned about as khc run does, before any episode
        uniform = np.full(n, 1.0 / n) if belief == "uniform" else None
        reach = request_reach(model, self.goal, start=self.start, belief=uniform)
        if reach.warning:
            warnings.warn(reach.warning, UserWarning, stacklevel=2)
        self._able = reach.able
        self.max_steps = RunLimits(max_steps=max_steps or 0).step_limit(n)
        self.action_names: tuple[str, ...] = (*model.actions, TERMINATE)
        self.observation_names: tuple[str, ...] = (*model.observations, NONE)
        self.terminate = model.n_actions
        self.none = len(model.observations)
        self.action_space = spaces.Discrete(len(self.action_names))
        self.observation_space = spaces.Discrete(len(self.observation_names))
        self.rewards = task_rewards(h, self.goal)
        self._obs_index = {o: i for i, o in reversed(list(enumerate(model.observations)))}
        self._paths: ShortestPaths | None = None       # built at the first drawn start
        self._sim: Simulator | None = None
        self._done = False
        self._moves = 0
        self._last: tuple[int, int] | None = None      # the last step's action, observation
        #: this episode's start and its moves (action, observation, true state after): what
        #: ``rgb_array`` draws
        self._start: int | None = None
        self._history: list[tuple[int, int, int]] = []
        self._layout = None                            # khc.show's layout, at the first picture

    # -- Gymnasium's API ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A new episode: ``seed`` reseeds ``np_random`` (as ``khc run --seed``); without
        one the generator goes on from the last episode, as ``khc run --episodes`` does.
        ``options={"start": "C3"}`` fixes this episode's start."""
        super().reset(seed=seed)
        start = (options or {}).get("start")
        s0 = _state(self.hierarchy, start) if start is not None else self.start
        if s0 is None:
            if self._paths is None:
                self._paths = ShortestPaths(self.model)
            s0 = sample_start(self.np_random, self._able, self.goal, self._paths)
        self._sim = Simulator(self.model, s0, self.np_random)
        self._done = False
        self._moves = 0
        self._last = None
        self._start = s0
        self._history = []
        info = {"observation": NONE, "goal": self.model.states[self.goal]}
        if self.belief == "known":
            info["start"] = self.model.states[s0]
        return self.none, info

    def step(self, action):
        if self._sim is None:
            raise ResetNeeded("call reset() before step()")
        if self._done:
            raise ResetNeeded("the episode is over (terminated or truncated): call reset()")
        if not self.action_space.contains(action):
            raise UsageError(f"action {action!r} is not in {self.action_space} "
                             f"({', '.join(self.action_names)})")
        a = int(action)
        s = self._sim.s
        reward = float(self.rewards[a, s])
        terminated = truncated = False
        if a == self.terminate:
            obs, terminated = self.none, True
        else:
            obs = self._obs_index[self._sim.step(self.model.actions[a])]
            self._moves += 1
            truncated = self._moves >= self.max_steps
        self._last = (a, obs)
        if a != self.terminate:
            self._history.append((a, obs, self._sim.s))
        info = {"action": self.action_names[a], "observation": self.observation_names[obs],
                "steps": self._moves}
        if terminated or truncated:
            self._done = True
            at_goal = self._sim.s == self.goal
            info["is_success"] = bool(terminated and at_goal)
            info["failure"] = None if info["is_success"] else \
                ARRIVED_ELSEWHERE if terminated else STEP_BOUND
            info["final"] = self._sim.state
        return obs, reward, terminated, truncated, info

    def render(self):
        """``ansi``: the step, and where the robot and the goal are in the hierarchy (their
        paths, and the cells of their lowest abstract node). ``rgb_array``: the map of the
        world as ``khc show`` draws it (an ``(H, W, 3)`` uint8 array) with the episode so
        far: the true path, the most likely cell per step under the filter of what was
        observed, the start and the goal (needs the ``show`` extra: matplotlib, networkx).
        ``None`` without a render mode."""
        if self.render_mode == "rgb_array":
            return self._picture()
        if self.render_mode != "ansi":
            return None
        states = self.model.states
        if self._last is None:
            head = f"step 0 of at most {self.max_steps}"
        else:
            a, o = self._last
            head = (f"step {self._moves} of at most {self.max_steps}: "
                    f"{self.action_names[a]} -> observation {self.observation_names[o]}")
        lines = [head]
        robot = self._sim.s if self._sim is not None else None
        for label, s in (("robot", robot), ("goal", self.goal)):
            if s is None:
                lines.append(f"{label:<6}(reset first)")
                continue
            lines.append(f"{label:<6}{states[s]:<8}{self._where(s, robot)}")
        return "\n".join(lines) + "\n"

    def _picture(self) -> np.ndarray:
        from khc.show import draw
        from khc.show.layout import build_layout, world_of
        from khc.run.policy import BeliefFilter
        from khc.run.runner import start_belief
        from khc.show.trace import Episode, Outcome, Step

        if not draw.available():
            raise UsageError("render_mode 'rgb_array' draws with matplotlib and networkx: "
                             "pip install 'khc[show]'")
        if self._layout is None:
            self._layout = build_layout(world_of(self.hierarchy, "khc.gym"))
        if self._sim is None:
            return self._decode(draw.render(self._layout, "png"))
        m = self.model
        names = m.states
        # the belief after each move under the filter of what was observed, from the start
        # belief khc run would give the agent
        filt = BeliefFilter(m)
        beliefs = [start_belief(m.n_states, self._start, self.belief)]
        for a, o, _ in self._history:
            beliefs.append(filt.step(beliefs[-1], a, o))
        steps = tuple(Step(0, k, m.actions[a], m.observations[o], names[s], ("khc.gym",),
                           (names[int(np.argmax(beliefs[k]))],), 0)
                      for k, (a, o, s) in enumerate(self._history, start=1))
        start, goal = names[self._start], names[self.goal]
        head = Outcome(0, "running", len(steps), None, None, start, goal, None, 0)
        run = draw.Run(Episode(0, steps, head), np.array(beliefs), ())
        title = (f"khc.gym: {start} to {goal}, step {self._moves} of at most "
                 f"{self.max_steps}")
        return self._decode(draw.render(self._layout, "png", run=run, title=title))

    @staticmethod
    def _decode(png: bytes) -> np.ndarray:
        import io

        from matplotlib.image import imread

        rgba = imread(io.BytesIO(png), format="png")
        return (np.asarray(rgba)[..., :3] * 255).round().astype(np.uint8)

    def close(self) -> None:
        self._sim = None

    # -- for evaluation (what a policy may not read) --------------------------------------------
    @property
    def state(self) -> str | None:
        """The true state's name (``None`` before the first reset)."""
        return None if self._sim is None else self._sim.state

    def _where(self, s: int, robot: int | None) -> str:
        """``B1 > R1 > S2 > C4   S2: C3 [C4] *C5``: the path from the top level down, and the
        cells of the lowest abstract node (``[]`` the robot, ``*`` the goal)."""
        sst = self.hierarchy.sst
        path = list(reversed(sst.ancestors(s)))[1:]   # without the root
        names = [sst.levels[d + 1].names[x] for d, x in enumerate(path)]
        text = " > ".join(names)
        if sst.depth < 2:
            return text
        parent = sst.ancestor_map(sst.depth - 1)
        cells = np.flatnonzero(parent == parent[s])
        marked = []
        for c in cells[:24]:
            name = self.model.states[c]
            name = f"*{name}" if c == self.goal else name
            marked.append(f"[{name}]" if c == robot else name)
        more = f" ... ({len(cells)} cells)" if len(cells) > 24 else ""
        return f"{text:<32}{names[-2]}: {' '.join(marked)}{more}"


def task_rewards(h: Hierarchy, goal: int) -> np.ndarray:
    """``(actions + 1, states)``: the reward of each bottom action, then of ``terminate``, in
    each state, with the compile options' rewards: the local POMDPs' own rules for a request
    whose local states are every bottom state (FP's task; tests/test_gym.py compares them
    with FP's model). A move's reward does not depend on where it leads there, so one row
    per action holds it."""
    rw = h.options.rewards()
    model = h.bottom.model
    n, m = model.n_states, model.n_actions
    level = h.models[h.sst.depth]
    every = np.arange(n)
    bad = punished_rows(level, np.arange(m), every, every, n, rw, request=True)
    moves = np.where(bad, rw.minus, rw.step)
    return np.vstack([moves, terminate_rewards(every == goal, rw)[None, :]])


def _state(h: Hierarchy, s: str | int) -> int:
    if isinstance(s, (int, np.integer)) and not isinstance(s, bool):
        if not 0 <= int(s) < h.bottom.model.n_states:
            raise UsageError(f"state index {s} is outside 0..{h.bottom.model.n_states - 1}")
        return int(s)
    return goal_index(h, str(s))


if ENV_ID not in gymnasium.registry:
    gymnasium.register(ENV_ID, entry_point=KhcEnv)


def make(world, goal: str | int, **kwargs) -> gymnasium.Env:
    """``gymnasium.make`` of :class:`KhcEnv` (with Gymnasium's own checking and ordering
    wrappers; ``env.unwrapped`` is the :class:`KhcEnv`). The keywords are its own
    (``start``, ``belief``, ``max_steps``, ``render_mode``)."""
    return gymnasium.make(ENV_ID, world=world, goal=goal, **kwargs)


class PolicyAgent:
    """One of khc's planners (``hp``, the default; ``fp``, ``tlp``) acting in a
    :class:`KhcEnv` from what an agent is given: the world's model and the goal, at
    :meth:`reset` the start where the belief is known (the info's ``start``), then the
    observations. It plans and executes exactly as ``khc run`` does (the same planner
    objects, step bound, arrival confidence and options) and declares arrival
    (``terminate``) when its run ends: a guard's end (``bouncing``) too, which ``khc run``
    counts a failure wherever the robot is.

    >>> # agent = PolicyAgent(env); obs, info = env.reset(seed=1); agent.reset(info)
    >>> # while True:
    >>> #     obs, r, term, trunc, info = env.step(agent.act())
    >>> #     if term or trunc: break
    >>> #     agent.observe(obs)
    """

    def __init__(self, env: gymnasium.Env, planner: str = "hp", *,
                 confidence: float = CONFIDENCE, interrupt: bool = False,
                 abstract_arrival: float | None = ABSTRACT_ARRIVAL,
                 request_arrival: bool = True) -> None:
        from khc.cli._loops import for_run
        from khc.run.planners import planner as make_planner

        self.env: KhcEnv = env.unwrapped
        h = self.env.hierarchy
        self.cache: dict = {}
        for_run(h.options)                  # as khc run: never waits for numba's first build
        self.planner = make_planner(planner, h, self.cache, on_demand=planner == "hp")
        self.limits = RunLimits(max_steps=self.env.max_steps, confidence=confidence,
                                interrupt=interrupt, abstract_arrival=abstract_arrival,
                                request_arrival=request_arrival)
        self.policy = None

    def reset(self, info: dict) -> None:
        """A new run from ``reset``'s info: a point mass on its ``start``, or uniform."""
        model = self.env.model
        start = info.get("start")
        belief = start_belief(model.n_states, model.states.index(start), "known") \
            if start is not None else start_belief(model.n_states, 0, "uniform")
        self.policy = self.planner(self.env.hierarchy, self.env.goal, start=belief,
                                   limits=self.limits, cache=self.cache)

    def act(self) -> int:
        """The next action's index: the run's next concrete action, or ``terminate`` once
        the run has ended."""
        name = self.policy.act()
        return self.env.terminate if name is None else self.env.model.actions.index(name)

    def observe(self, observation: int) -> None:
        self.policy.observe(int(observation))
