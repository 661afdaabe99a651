"""Episodes and the paper's metrics (``eq:ev-sr``, ``eq:ev-rc``, ``eq:ev-re``).

Shortest paths are counted on the bottom POMDP's most likely transitions: from each state, the
most likely successor of each action (when it is another state) is one step; a breadth-first
search gives SP(s, g) for every s. That works for any KB, not only grid worlds.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import shortest_path

from khc.pomdp.model import POMDP
from khc.run import ARRIVED_ELSEWHERE, FAILURES


def most_likely_successors(t) -> np.ndarray:
    """Each state's most likely successor under one action's transition matrix ``t`` (the
    first of equally likely ones, in the row's stored order, as ``np.argmax`` chooses); the
    state itself where its row is empty. Vectorised over the rows: a Python loop over the
    states took ~0.3 s at 10,000 cells, before any request."""
    m = sp.csr_array(t)
    n = m.shape[0]
    out = np.arange(n, dtype=np.int64)
    counts = np.diff(m.indptr)
    owned = np.flatnonzero(counts > 0)                 # the states with a successor
    if not len(owned):
        return out
    row_of = np.repeat(np.arange(n), counts)
    best = np.maximum.reduceat(m.data, m.indptr[owned])
    top = np.zeros(n)
    top[owned] = best
    # the first stored entry of each row equal to the row's maximum
    at = np.flatnonzero(m.data == top[row_of])
    first = at[np.unique(row_of[at], return_index=True)[1]]
    out[owned] = m.indices[first]
    return out


def most_likely_graph(model: POMDP) -> sp.csr_array:
    """One edge from each state to each action's most likely successor
    (:func:`most_likely_successors`), where that is another state."""
    n = model.n_states
    states = np.arange(n, dtype=np.int64)
    rows, cols = [], []
    for t in model.T:
        j = most_likely_successors(t)
        keep = j != states
        rows.append(states[keep])
        cols.append(j[keep])
    r = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
    c = np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64)
    return sp.csr_array((np.ones(len(r)), (r, c)), shape=(n, n))


class ShortestPaths:
    """SP(s, goal) by breadth-first search, one goal at a time (cached)."""

    def __init__(self, model: POMDP) -> None:
        self.graph = most_likely_graph(model)
        self._to: dict[int, np.ndarray] = {}

    def to(self, goal: int) -> np.ndarray:
        if goal not in self._to:
            # distances *to* the goal: search the reversed graph from it
            d = shortest_path(self.graph.T, unweighted=True, indices=goal)
            self._to[goal] = d
        return self._to[goal]

    def __call__(self, s: int, goal: int) -> float:
        return float(self.to(goal)[s])


def sample_start(rng: np.random.Generator, able: np.ndarray, goal: int,
                 paths: ShortestPaths) -> int:
    """An episode's start when none is given (``khc run`` without ``--start``, and
    :mod:`khc.gym`): a state with a shortest path to the goal, else one that can reach it at
    all (``able``, :func:`khc.run.reachable.request_reach`), drawn with ``rng``. One draw
    from the generator the episode's steps then use, so a seed fixes the whole run."""
    d = paths.to(goal)
    candidates = np.flatnonzero(np.isfinite(d) & (d > 0))
    if not len(candidates):
        candidates = np.flatnonzero(able & (np.arange(len(able)) != goal))
    return int(rng.choice(candidates)) if len(candidates) else goal


@dataclass(frozen=True, slots=True)
class Episode:
    """One run's outcome. It is a success exactly when it has no ``failure``: an unsuccessful
    episode has one reason, one of :data:`khc.run.FAILURES`, and ``detail`` says it in
    words."""

    start: int
    goal: int
    final: int
    steps: int
    success: bool
    sp_initial: float
    sp_final: float
    planning_time_s: float
    failure: str | None
    detail: str | None = None
    #: the bottom belief at the goal when the run ended (``None``: not recorded)
    goal_belief: float | None = None

    def __post_init__(self) -> None:
        if self.success == (self.failure is not None) or \
                (self.failure is not None and self.failure not in FAILURES):
            raise ValueError(f"an episode succeeds exactly when it has no failure, and a "
                             f"failure is one of {', '.join(FAILURES)}: success "
                             f"{self.success}, failure {self.failure!r}")

    @property
    def path_relative_cost(self) -> float | None:
        """``eq:ev-rc``: concrete actions over SP(initial, goal), for successful runs."""
        if not self.success or self.sp_initial <= 0:
            return None
        return self.steps / self.sp_initial

    @property
    def expected_success(self) -> float | None:
        """The probability, under the model, that this run ended at the goal given all it
        saw: the belief at the goal where it declared arrival (a success, or
        ``arrived_elsewhere``), 0 where a guard stopped it. The filter is exact, so over
        simulated runs its mean estimates the success ratio with a far smaller spread
        (docs/run.md, "Expected success")."""
        if self.goal_belief is None:
            return None
        declared = self.success or self.failure == ARRIVED_ELSEWHERE
        return float(self.goal_belief) if declared else 0.0

    @property
    def relative_error(self) -> float | None:
        """``eq:ev-re``: SP(final, goal) over SP(initial, goal)."""
        if self.sp_initial <= 0 or not np.isfinite(self.sp_initial):
            return None
        return self.sp_final / self.sp_initial


def _mean_std(xs: list[float]) -> tuple[float | None, float | None]:
    if not xs:
        return None, None
    return statistics.fmean(xs), (statistics.pstdev(xs) if len(xs) > 1 else 0.0)


def summarise(episodes: list[Episode]) -> dict:
    """The metrics over a set of runs (the keys ``khc run --format json`` prints)."""
    n = len(episodes)
    prc = [e.path_relative_cost for e in episodes if e.path_relative_cost is not None]
    rel = [e.relative_error for e in episodes if e.relative_error is not None]
    # every episode or none: a mean over some would not be the success ratio's estimate
    expected = [e.expected_success for e in episodes]
    exp_m, exp_s = _mean_std(expected) if n and None not in expected else (None, None)
    plan = [e.planning_time_s for e in episodes]
    prc_m, prc_s = _mean_std(prc)
    rel_m, rel_s = _mean_std(rel)
    plan_m, plan_s = _mean_std(plan)
    failures: dict[str, int] = {}       # every unsuccessful episode under its one reason
    for e in episodes:
        if e.failure is not None:
            failures[e.failure] = failures.get(e.failure, 0) + 1
    return {
        "episodes": n,
        "success_ratio": sum(e.success for e in episodes) / n if n else None,  # eq:ev-sr
        "expected_success_mean": exp_m, "expected_success_std": exp_s,
        "path_relative_cost_mean": prc_m, "path_relative_cost_std": prc_s,
        "relative_error_mean": rel_m, "relative_error_std": rel_s,
        "planning_time_s_mean": plan_m, "planning_time_s_std": plan_s,
        "planning_time_s_median": statistics.median(plan) if plan else None,
        "steps_mean": statistics.fmean(e.steps for e in episodes) if n else None,
        "failures": failures,
    }


@dataclass
class Timer:
    t0: float = field(default_factory=time.perf_counter)

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0


# ------------------------------------------------------------------------- the trace's lines
def step_record(episode: int, policy, stack: list[str], action: str, observation: str,
                state: str | None) -> dict:
    """One step's line of a ``--trace`` file (docs/run.md): the action, the observation, the
    true state (``None`` where the environment does not say), the policies in control
    (outermost first) and the most likely node of every level after the step."""
    sst = policy.h.sst
    likely = {str(d): sst.levels[d].names[int(np.argmax(policy.level_belief(d)))]
              for d in range(1, sst.depth + 1)}
    return {"episode": episode, "step": policy.steps, "action": action,
            "observation": observation, "state": state, "control": stack,
            "most_likely": likely}


def outcome_record(episode: int, ep: Episode, model: POMDP) -> dict:
    """An episode's last line of a ``--trace`` file: how it ended (docs/run.md, "Why a run
    fails"), from where to where."""
    return {"episode": episode, "outcome": "success" if ep.success else "failure",
            "failure": ep.failure, "detail": ep.detail, "steps": ep.steps,
            "start": model.states[ep.start], "goal": model.states[ep.goal],
            "final": model.states[ep.final]}
