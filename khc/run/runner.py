"""One episode: plan for a goal, act in an environment until done, measure."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from khc.run import ARRIVED_ELSEWHERE
from khc.run.env import Environment, Simulator
from khc.run.episodes import Episode, ShortestPaths
from khc.run.policy import HierarchicalPolicy, PolicyRun, RunLimits

#: called after each concrete step with the policy, the stack of policies that chose the
#: action (outermost first), the action, the observation and the true state (if known)
StepFn = Callable[[PolicyRun, list, str, str, str | None], None]


def start_belief(n_states: int, start: int, belief) -> np.ndarray:
    """``known``: a point mass on the true start; ``uniform``; or a given vector."""
    if isinstance(belief, str):
        if belief == "uniform":
            return np.full(n_states, 1.0 / n_states)
        b = np.zeros(n_states)
        b[start] = 1.0
        return b
    return np.asarray(belief, dtype=np.float64)


def run_episode(h, goal: int, start: int, *, belief="known", env: Environment | None = None,
                rng: np.random.Generator | None = None, limits: RunLimits | None = None,
                cache: dict | None = None, paths: ShortestPaths | None = None,
                on_step: StepFn | None = None, planner=None) -> tuple[Episode, PolicyRun]:
    """Plan for ``goal`` with ``planner`` (a :class:`khc.run.planners.Planner`; default HP) and
    act until the run ends; every planner goes through this one function."""
    model = h.bottom.model
    rng = rng if rng is not None else np.random.default_rng(0)
    env = env or Simulator(model, start, rng)
    make = planner or HierarchicalPolicy
    policy = make(h, goal, start=start_belief(model.n_states, start, belief), limits=limits,
                  cache=cache)
    try:
        while not policy.done:
            action = policy.act()
            stack = list(policy.stack)
            obs = env.step(action)
            policy.observe(obs)
            if on_step:
                on_step(policy, stack, action, obs, env.state)
    finally:
        env.close()
    paths = paths or ShortestPaths(model)
    final_name = env.state
    final = model.states.index(final_name) if final_name is not None \
        else int(np.argmax(policy.bottom_belief))
    sp_initial, sp_final = paths(start, goal), paths(final, goal)
    failure, detail = outcome(policy, final)
    return Episode(start, goal, final, policy.steps, failure is None, sp_initial, sp_final,
                   policy.planning_time, failure, detail,
                   float(policy.bottom_belief[goal])), policy


def outcome(policy: PolicyRun, final: int) -> tuple[str | None, str | None]:
    """Why the run that ended in bottom state ``final`` is unsuccessful (one of
    :data:`khc.run.FAILURES`) and that in words, or ``(None, None)`` for a success.

    A guard's failure is the policy's; a run that ended without one declared arrival at the
    goal, so it failed when the robot is elsewhere (only the environment's state, or without
    one the belief's most likely state, can say so: the policy believes it arrived)."""
    if policy.failure is not None:
        return policy.failure, policy.failure_detail
    if final == policy.goal:
        return None, None
    states = policy.h.bottom.model.states
    return ARRIVED_ELSEWHERE, (
        f"declared arrival at {states[policy.goal]} (belief "
        f"{policy.bottom_belief[policy.goal]:.2f}) but is in {states[final]}")
