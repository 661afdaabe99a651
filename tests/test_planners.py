"""FP and TLP beside HP (paper section 7): their local POMDPs, the building path, one executor
and one episode runner for all three, and the metrics on a tiny world."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import khc
from khc.errors import UsageError
from khc.hierarchy.local import TERMINATE
from khc.run.episodes import ShortestPaths, summarise
from khc.run.planners import (
    PLANNERS,
    FlatPolicy,
    TwoLevelPolicy,
    next_hops,
    planner,
    two_level_legs,
)
from khc.run.policy import HierarchicalPolicy, PolicyRun, RunLimits
from khc.run.runner import run_episode

ROOT = Path(__file__).resolve().parent.parent
PAPER12 = ROOT / "examples" / "paper12.kh"


@pytest.fixture(scope="module")
def h12():
    return khc.compile_file(PAPER12, cache_dir=False, precision=5.0, simulations=50)


def _idx(h, name: str) -> int:
    return h.bottom.model.states.index(name)


def test_next_hops_on_a_chain_and_a_disconnected_node() -> None:
    # 0 - 1 - 2 - 3, and 4 alone
    nb = (np.array([1]), np.array([0, 2]), np.array([1, 3]), np.array([2]),
          np.array([], dtype=np.int64))
    hop = next_hops(nb)
    assert hop[0, 3] == 1 and hop[1, 3] == 2 and hop[2, 3] == 3
    assert hop[3, 0] == 2 and hop[2, 2] == 2
    assert hop[0, 4] == -1 and hop[4, 0] == -1


def test_next_hops_breaks_ties_to_the_lowest_node() -> None:
    # a square 0-1, 0-2, 1-3, 2-3: from 0 to 3 via 1 or 2
    nb = (np.array([1, 2]), np.array([0, 3]), np.array([0, 3]), np.array([1, 2]))
    assert next_hops(nb)[0, 3] == 1


def test_fp_is_one_policy_over_every_cell(h12) -> None:
    policy = FlatPolicy(h12, "C12", start=None)
    (pol,) = policy.policies
    local = pol.local
    assert sorted(local.states.tolist()) == list(range(12))
    assert local.model.actions == ("up", "down", "left", "right", TERMINATE)
    assert [local.model.states[g] for g in local.goal] == ["C12"]
    assert policy.final is pol and policy.planning_time > 0


def test_tlp_legs_and_final_policy(h12) -> None:
    legs = two_level_legs(h12)
    top = h12.sst.levels[1]
    assert {(top.names[a], top.names[b]) for a, b in legs.legs} == {("B1", "B2"), ("B2", "B1")}
    leg = legs.legs[(top.names.index("B1"), top.names.index("B2"))].local
    names = {leg.model.states[i] for i in range(len(leg.states))}
    # B1's eight cells and the B2 cells next to them (C9 beside C6, C11 beside C8)
    assert names == {f"C{i}" for i in range(1, 9)} | {"C9", "C11"}
    assert {leg.model.states[g] for g in leg.goal} == {"C9", "C11"}
    assert legs.init_time_s > 0
    policy = TwoLevelPolicy(h12, "C12", legs=legs, start=None)
    (final,) = policy.policies
    assert {final.local.model.states[i] for i in range(final.local.n_children)} == \
        {"C9", "C10", "C11", "C12"}
    assert "help" in final.local.model.actions   # it hands back to the legs if the robot leaves


def test_every_planner_reaches_the_goal_through_one_runner(h12) -> None:
    paths = ShortestPaths(h12.bottom.model)
    for kind, cls in zip(PLANNERS, (HierarchicalPolicy, FlatPolicy, TwoLevelPolicy)):
        pl = planner(kind, h12)
        ep, policy = run_episode(h12, _idx(h12, "C12"), _idx(h12, "C1"), planner=pl,
                                 paths=paths, rng=np.random.default_rng(3))
        assert type(policy) is cls and isinstance(policy, PolicyRun)
        assert ep.success, (kind, policy.failure)
        # the executor is shared: no planner has its own policy loop
        assert cls._loop is PolicyRun._loop and cls._execute is PolicyRun._execute
    assert planner("tlp", h12).init_time_s > 0 and planner("fp", h12).init_time_s == 0


def test_tlp_runs_legs_then_the_goal_building(h12) -> None:
    pl = planner("tlp", h12)
    _, policy = run_episode(h12, _idx(h12, "C12"), _idx(h12, "C1"), planner=pl,
                            rng=np.random.default_rng(1))
    ran = [e.policy for e in policy.trace if e.kind == "terminate"]
    assert ran[0] == "TLP:B1->B2" and ran[-1] == "TLP:C12"


def test_unknown_planner(h12) -> None:
    with pytest.raises(UsageError, match="unknown planner 'xp'"):
        planner("xp", h12)


class Scripted:
    """An environment that replays a list of (observation, true state) whatever the action."""

    def __init__(self, replies: list[tuple[str, str]], start: str) -> None:
        self.replies, self._state = list(replies), start

    @property
    def state(self) -> str:
        return self._state

    def step(self, action: str) -> str:
        obs, self._state = self.replies.pop(0) if len(self.replies) > 1 else self.replies[0]
        return obs

    def close(self) -> None:
        return None


def test_metrics_on_hand_computed_episodes(h12) -> None:
    """paper12 is a 2 x 6 grid without walls: SP(C1, C12) = 5 right + 1 down = 6 and
    SP(C7, C12) = 3. A run stopped by its step bound after 3 steps on C7 fails with relative
    error 3/6 (eq:ev-re) and no path relative cost; a run that ends on C12 after k steps has
    path relative cost k/6 (eq:ev-rc) and relative error 0. Success ratio (eq:ev-sr): 1/2."""
    c1, c12 = _idx(h12, "C1"), _idx(h12, "C12")
    fail, _ = run_episode(h12, c12, c1, planner=planner("fp", h12),
                          env=Scripted([("C2", "C2"), ("C5", "C5"), ("C7", "C7")], "C1"),
                          limits=RunLimits(max_steps=3))
    assert not fail.success and fail.steps == 3 and fail.failure == "step_bound"
    assert "step bound" in fail.detail
    assert (fail.sp_initial, fail.sp_final) == (6, 3) and fail.final == _idx(h12, "C7")
    assert fail.relative_error == pytest.approx(0.5) and fail.path_relative_cost is None
    ok, _ = run_episode(h12, c12, c1, planner=planner("fp", h12),
                        env=Scripted([("C2", "C2"), ("C12", "C12")], "C1"))
    assert ok.success and ok.final == c12 and ok.steps >= 1
    assert ok.path_relative_cost == pytest.approx(ok.steps / 6) and ok.relative_error == 0
    s = summarise([fail, ok])
    assert s["success_ratio"] == pytest.approx(0.5)
    assert s["path_relative_cost_mean"] == pytest.approx(ok.steps / 6)
    assert s["relative_error_mean"] == pytest.approx((0.5 + 0.0) / 2)
    assert s["steps_mean"] == pytest.approx((3 + ok.steps) / 2)


@pytest.mark.parametrize("kind", ["fp", "tlp"])
def test_flat_planners_reuse_a_cached_final_policy(h12, kind, monkeypatch) -> None:
    """FP's and TLP's final policy for a goal is cached under that goal: a second request for it
    solves nothing (TLP's legs are cached at its initialisation), another goal solves its own."""
    import khc.run.policy as P

    h = h12
    cache: dict = {}
    p = planner(kind, h, cache)
    first = p(h, 0, cache=cache)
    calls = []
    real = P.backend_for
    monkeypatch.setattr(P, "backend_for", lambda *a: calls.append(a) or real(*a))
    again = p(h, 0, cache=cache)
    assert not calls and again.planning_time >= cache[(kind.upper(), h, 0)][2]
    np.testing.assert_array_equal(first.final.alphas, again.final.alphas)
    p(h, 1, cache=cache)
    assert len(calls) == 1
