"""Task requests (paper section 6): planning, the global belief, local beliefs, entropy
weighting, help/terminate control flow, episodes and metrics, external environments."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest

import khc
from khc.errors import UsageError
from khc.hierarchy.local import EXTRA, HELP, TERMINATE
from khc.run.episodes import Episode, ShortestPaths, summarise
from khc.run.policy import RunLimits, entropy_weighted, hierarchical_state, local_belief, plan
from khc.run.runner import run_episode

ROOT = Path(__file__).resolve().parent.parent
PAPER12 = ROOT / "examples" / "paper12.kh"


@pytest.fixture(scope="module")
def p12(compiled_artefact):
    return compiled_artefact(PAPER12)


def _idx(h, name: str) -> int:
    return h.bottom.model.states.index(name)


# ---- Algorithm 2 ------------------------------------------------------------------------------
def test_hierarchical_state_of_c12(p12) -> None:
    h, _ = p12
    gh = hierarchical_state(h, _idx(h, "C12"))
    assert [h.sst.levels[d].names[i] for d, i in enumerate(gh)] == \
        ["root", "B2", "R3", "S6", "C12"]



def _same_model(a, b) -> None:
    assert (a.states, a.actions, a.observations) == (b.states, b.actions, b.observations)
    for x, y in ((a.T, b.T), (a.Z, b.Z), (a.R, b.R), ((a.start,), (b.start,))):
        assert all(np.asarray(u).tobytes() == np.asarray(v).tobytes() for u, v in zip(x, y))


def test_one_skeleton_serves_every_goal_of_its_sibling_group(p12) -> None:
    """A request's local POMDP from the sibling group's shared skeleton is, for every goal in
    the group, the one build_local makes from scratch (the skeleton is never changed), and its
    rewards (the group's shared ones but for terminate's) are those of eq:aa-r-* and
    eq:help-R-* computed for that goal alone."""
    from khc.hierarchy.local import _rewards, build_local

    h, _ = p12
    opts = h.options
    for i in range(1, h.sst.depth + 1):
        level, above = h.sst.levels[i], h.sst.levels[i - 1]
        for siblings in above.children_of(level):
            skeleton = h.local_skeleton(i, siblings, i > 1)
            for goal in siblings.tolist() + siblings.tolist()[:1]:
                names = (level.names[goal], level.names[goal])
                got = skeleton.with_goal({goal}, opts.rewards(), names, local_policy=True)
                ref = build_local(h.models[i], siblings, {goal}, level.neighbours,
                                  opts.rewards(), opts.discount, names, local_policy=True,
                                  with_help=i > 1)
                _same_model(got.model, ref.model)
                assert got.goal.tolist() == ref.goal.tolist()
                nA, nS = skeleton.T.shape[:2]
                is_goal = np.zeros(nS, dtype=bool)
                is_goal[got.goal] = True
                direct = _rewards(h.models[i], skeleton.acts, skeleton.states,
                                  skeleton.local_pos, skeleton.n_children, is_goal,
                                  opts.rewards(), nA, nS, True,
                                  len(skeleton.acts) + 1 if skeleton.with_help else None)
                assert got.model.stack("R").tobytes() == direct.tobytes()
                # the stacks are what the matrices are views of; what the group's models share
                # (Z, the start belief) cannot be written to through any of them
                for which in ("T", "Z", "R"):
                    assert np.shares_memory(got.model.stack(which), getattr(got.model, which)[0])
                assert not got.model.Z[0].flags.writeable
                assert not got.model.start.flags.writeable


def test_prepared_requests_build_no_skeleton(p12, monkeypatch) -> None:
    """HP's initialisation builds every sibling group's skeleton and the rewards its requests
    share; a request after it builds neither, and plans the same policies as one on a fresh
    hierarchy."""
    import khc.hierarchy.build as build
    import khc.hierarchy.local as local
    from khc.run.planners import planner

    h, path = p12
    fresh = khc.load(path)
    expected, _ = plan(fresh, "C7")
    hp = planner("hp", h)
    assert hp.init_time_s > 0
    groups = sum(len(h.sst.levels[i - 1].children_of(h.sst.levels[i]))
                 for i in range(1, h.sst.depth + 1))
    assert len(h._skeletons) == groups

    def refuse(*args, **kwargs):
        raise AssertionError("a request built a skeleton")
    monkeypatch.setattr(build, "local_skeleton", refuse)
    monkeypatch.setattr(local, "_rewards", refuse)
    got, _ = plan(h, "C7")
    for p, q in zip(got, expected):
        _same_model(p.local.model, q.local.model)
        np.testing.assert_array_equal(p.alphas, q.alphas)

def test_local_policies_of_a_request(p12) -> None:
    h, _ = p12
    policies, seconds = plan(h, "C12")
    assert [p.name for p in policies] == ["LP1:B2", "LP2:R3", "LP3:S6", "LP4:C12"]
    assert seconds > 0
    top, bottom_lp = policies[0], policies[-1]
    # level 1: every building, no help (nothing above to ask)
    assert top.local.model.states[:2] == ("B1", "B2") and HELP not in top.local.model.actions
    # the bottom LP: C12's siblings (C11, C12) and their neighbours; help leaves extra
    m = bottom_lp.local.model
    # C11's neighbours C9 (above) and C8 (left, in room R2), C12's C10 (above)
    assert m.states[:5] == ("C11", "C12", "C8", "C9", "C10")
    assert m.actions[-2:] == (TERMINATE, HELP)
    T, R = np.stack(m.T), np.stack(m.R)
    s, a = {n: i for i, n in enumerate(m.states)}, {n: i for i, n in enumerate(m.actions)}
    assert T[a[HELP], s["C11"], s["absb_ng"]] == 1.0                # eq:help-T-add-1
    assert T[a[HELP], s["absb_g"], s["absb_g"]] == 1.0              # eq:help-T-add-2
    assert T[a[TERMINATE], s[EXTRA], s[EXTRA]] == 1.0               # eq:help-T-mod-1
    assert T[a[TERMINATE], s["C12"], s["absb_g"]] == 1.0            # eq:help-T-mod-2
    assert T[a[TERMINATE], s["C11"], s["absb_ng"]] == 1.0           # eq:help-T-mod-3
    assert R[a[HELP], s[EXTRA], 0] == 100 and R[a[HELP], s["C11"], 0] == -100  # eq:help-R-add-1
    assert R[a["up"], s[EXTRA], 0] == -100                          # eq:help-R-add-2
    assert R[a[TERMINATE], s["C12"], 0] == 100                      # eq:help-R-mod-1
    assert R[a[TERMINATE], s["C11"], 0] == -100


# ---- Algorithm 3, eq:map-b, Algorithm 5 -------------------------------------------------------
def test_global_belief_sums_up_the_tree(p12) -> None:
    h, _ = p12
    b = np.zeros(12)
    b[_idx(h, "C1")], b[_idx(h, "C6")], b[_idx(h, "C12")] = 0.5, 0.3, 0.2
    policy = khc.plan(h, "C12", belief=b)
    assert policy.belief(3) == pytest.approx({"S1": 0.5, "S3": 0.3, "S6": 0.2})
    assert policy.belief(2) == pytest.approx({"R1": 0.5, "R2": 0.3, "R3": 0.2})
    assert policy.belief(1) == pytest.approx({"B1": 0.8, "B2": 0.2})
    assert policy.belief() == pytest.approx({"C1": 0.5, "C6": 0.3, "C12": 0.2})


def test_local_belief_mapping() -> None:
    level = np.array([0.1, 0.2, 0.3, 0.4])
    b = local_belief(level, np.array([2, 0]), 5)  # two local states + extra + two absorbing
    assert b.tolist() == pytest.approx([0.3, 0.1, 0.6, 0.0, 0.0])  # eq:map-b-1..3


def test_entropy_weighting() -> None:
    alphas = np.array([[1.0, 10.0, -20.0], [2.0, 3.0, 40.0]])
    extra = 2
    # all outside mass on one state: zero entropy, alpha unchanged
    same = entropy_weighted(alphas, extra, np.array([0.0, 0.7, 0.0]))
    assert np.array_equal(same, alphas)
    # uniform outside mass: E / E_max = 1, alpha[extra] / (1 + |alpha[extra]|)
    w = entropy_weighted(alphas, extra, np.array([0.2, 0.2, 0.2, 0.2]))
    assert w[:, extra] == pytest.approx([-20.0 / 21.0, 40.0 / 41.0])
    assert np.array_equal(w[:, :extra], alphas[:, :extra])
    # half the maximum entropy
    p = np.array([0.5, 0.5, 0.0, 0.0])
    e, e_max = 1.0, math.log2(4)
    w = entropy_weighted(alphas, extra, p)
    assert w[0, extra] == pytest.approx(-20.0 / (1 + 20.0 * e / e_max))


# ---- Algorithms 4 and 6: control flow ---------------------------------------------------------
def test_a_run_reaches_c12_with_control_passing_down(p12) -> None:
    h, _ = p12
    ep, policy = run_episode(h, _idx(h, "C12"), _idx(h, "C1"), belief="known",
                             rng=np.random.default_rng(1))
    assert ep.success and ep.final == _idx(h, "C12")
    downs = [e.policy for e in policy.trace if e.kind == "terminate"]
    assert downs[-4:] == ["LP1:B2", "LP2:R3", "LP3:S6", "LP4:C12"]
    acting = [e.policy for e in policy.trace if e.kind == "action"]
    assert any(name.startswith("S") for name in acting)  # section actions moved it


def test_leaving_a_section_makes_control_go_up_then_down(p12) -> None:
    """A forced observation sequence: while the bottom LP works in S6, an observation says the
    robot is in C1 (it was carried off, far outside the LP's local states). The LPs ask for
    help one after the other, control goes up to the buildings, then comes back down as the
    upper levels bring the robot back; the rest of the run is simulated from C1."""
    from khc.run.env import Simulator

    h, _ = p12
    policy = khc.plan(h, "C12", start="C11")
    policy.act()
    policy.observe("C1")  # impossible from C11: the filter relocalises near C1
    env = Simulator(h.bottom.model, _idx(h, "C1"), np.random.default_rng(4))
    for _ in range(80):
        if policy.done:
            break
        policy.observe(env.step(policy.act()))
    kinds = [(e.kind, e.policy) for e in policy.trace if e.kind in ("help", "terminate")]
    helps = [p for k, p in kinds if k == "help"]
    assert helps[:3] == ["LP4:C12", "LP3:S6", "LP2:R3"], kinds
    first_help = next(i for i, (k, _) in enumerate(kinds) if k == "help")
    assert [p for k, p in kinds[first_help:] if k == "terminate"][-4:] == \
        ["LP1:B2", "LP2:R3", "LP3:S6", "LP4:C12"]
    assert policy.failure is None and env.state == "C12"


def _first_abstract_step(h, **execution):
    """A run from C1 to C12 up to its first concrete step chosen by an abstract action."""
    policy = khc.plan(h, "C12", start="C1", **execution)
    policy.act()
    assert len(policy.stack) >= 2, policy.stack
    return policy


@pytest.mark.parametrize("interrupt", [True, False])
def test_an_abstract_action_ends_once_its_target_holds_the_belief(p12, interrupt) -> None:
    """``abstract_arrival``: an abstract action's policy terminates once its target holds more
    than that much of its level's belief, whatever its own alpha vectors say; at or below it
    (a uniform belief over two buildings holds exactly half), they decide."""
    h, _ = p12
    policy = _first_abstract_step(h, interrupt=interrupt)
    aa = policy._aa_policy(*_running_action(policy))
    level_names = h.sst.levels[aa.level - 1].names
    under = np.flatnonzero(h.sst.ancestor_map(aa.level - 1) == aa.target)
    source = np.flatnonzero(h.sst.ancestor_map(aa.level - 1) != aa.target)
    for share in (0.6, 0.51):
        b = np.zeros(h.bottom.model.n_states)
        b[under] = share / len(under)
        b[source[0]] += 1.0 - share
        policy.bottom_belief = b
        assert policy._choose(aa, set()) == aa.local.terminate, (level_names[aa.target], share)
    off = _first_abstract_step(h, interrupt=interrupt, abstract_arrival=None)
    aa_off = off._aa_policy(*_running_action(off))
    b = np.zeros(h.bottom.model.n_states)
    b[under] = 0.55 / len(under)
    b[source[0]] = 0.45
    off.bottom_belief = b
    policy.bottom_belief = b
    # off: the alpha vectors decide (here: not to terminate at 0.55); on: it terminates
    assert off._choose(aa_off, set()) != aa_off.local.terminate
    assert policy._choose(aa, set()) == aa.local.terminate


def test_a_request_policy_passes_control_down_once_its_goal_node_holds_the_belief(p12) -> None:
    """``request_arrival`` (the default): HP's request policies above the bottom level
    terminate, passing control down, once the goal's node at their level holds more than
    ``abstract_arrival`` of its belief; their alpha vectors decide otherwise, and always with
    the option off. Not the final policy (the arrival confidence ends a run), and not at the
    step at which the policy below asked for help (it would bounce straight back)."""
    h, _ = p12
    for interrupt in (False, True):
        on = khc.plan(h, "C12", start="C1", interrupt=interrupt)
        off = khc.plan(h, "C12", start="C1", interrupt=interrupt, request_arrival=False)
        top, top_off = on.policies[0], off.policies[0]
        assert top.level == 1 and top.target is None and top is not on.final
        goal_node = int(h.sst.ancestor_map(1)[_idx(h, "C12")])
        under = np.flatnonzero(h.sst.ancestor_map(1) == goal_node)
        b = np.zeros(h.bottom.model.n_states)
        b[under] = 0.6 / len(under)
        b[_idx(h, "C1")] = 0.4
        on.bottom_belief = off.bottom_belief = b
        # off: the alpha vectors decide (here: move the 0.4 still in the other building)
        assert off._choose(top_off, set()) != top_off.local.terminate
        assert on._choose(top, set()) == top.local.terminate
        on._helped_at = on.steps                # LP2 has just asked for help: LP1 acts
        assert on._choose(top, set()) != top.local.terminate
        on._helped_at = -1
        # at exactly half (a uniform belief over two buildings) the alpha vectors decide
        b = np.zeros(h.bottom.model.n_states)
        b[under] = 0.5 / len(under)
        b[_idx(h, "C1")] = 0.5
        on.bottom_belief = b
        assert on._choose(top, set()) != top.local.terminate
        # the final policy: only the arrival confidence ends the run
        final_node = _idx(h, "C12")
        b = np.zeros(h.bottom.model.n_states)
        b[final_node] = 0.8
        b[_idx(h, "C11")] = 0.2
        on.bottom_belief = b
        assert on._passes_down(on.final) is False
    # with the abstract actions' rule off, the request policies' is off too
    paper = khc.plan(h, "C12", start="C1", abstract_arrival=None)
    paper.bottom_belief = on.bottom_belief
    assert not any(paper._passes_down(p) for p in paper.policies)


def _running_action(policy):
    """(level, index) of the innermost abstract action in control of ``policy``."""
    h = policy.h
    name = policy.stack[-1]
    for level in range(1, h.sst.depth):
        for k, idx in enumerate(h.level_actions(level)):
            if h.actions[idx].name == name:
                return level, k
    raise AssertionError(name)


def test_interrupted_abstract_actions_follow_the_parent_each_step(p12, monkeypatch) -> None:
    """With ``interrupt`` every level decides again at each concrete step: when the top
    policy's choice changes after the first step (here: it terminates, as if the belief said
    the robot had crossed into the goal's building), it terminates before the next concrete
    step; without it the abstract action first chosen keeps control until it ends, and the top
    policy is not asked."""
    from khc.run.policy import HierarchicalPolicy

    h, _ = p12
    original = HierarchicalPolicy._choose
    tops = {}
    for interrupt in (True, False):
        policy = khc.plan(h, "C12", start="C1", interrupt=interrupt, abstract_arrival=None)
        top = policy.policies[0]

        def choose(self, pol, exclude, top=top):
            if pol is top and self.steps >= 1:
                return top.local.terminate
            return original(self, pol, exclude)

        monkeypatch.setattr(HierarchicalPolicy, "_choose", choose)
        assert policy.stack[0] == top.name and len(policy.stack) >= 2
        policy.observe(h.bottom.model.observations[int(np.argmax(policy.bottom_belief))])
        tops[interrupt] = [(e.kind, e.policy) for e in policy.trace
                           if e.step == 1 and e.kind in ("terminate", "help")]
        if not interrupt:
            assert policy.stack[0] == top.name and not policy.done
        monkeypatch.setattr(HierarchicalPolicy, "_choose", original)
    assert tops[True][:1] == [("terminate", top.name)], tops
    assert tops[False] == [], tops


def test_every_run_ends(p12) -> None:
    h, _ = p12
    policy = khc.plan(h, "C12", start="C1", max_steps=5)
    for _ in range(100):
        if policy.done:
            break
        policy.act()
        policy.observe("C1")  # the robot never seems to move
    assert policy.done and policy.failure


def test_a_run_ends_only_once_confident_of_the_goal(p12) -> None:
    """Where a move into a wall costs R- (``--no-nonexec-wait``) the bottom policy terminates
    at 0.9 on the goal; with the default arrival confidence (0.95) the robot acts on until its
    belief at the goal is high enough; with 0 (the paper's letter) the run ends at once. By
    default C12's policy waits there by itself: in a corner a move into the wall keeps the
    robot where it is at the step cost."""
    from khc.run import CONFIDENCE
    from khc.run.env import Simulator

    h, _ = p12
    b = np.zeros(12)
    b[_idx(h, "C12")], b[_idx(h, "C11")] = 0.9, 0.1
    assert not khc.plan(h, "C12", belief=b, confidence=0.0).done
    h = dataclasses.replace(h, options=dataclasses.replace(h.options, nonexec_wait=False))
    assert khc.plan(h, "C12", belief=b, confidence=0.0).done
    policy = khc.plan(h, "C12", belief=b)
    assert not policy.done and policy.act() is not None
    env = Simulator(h.bottom.model, _idx(h, "C12"), np.random.default_rng(2))
    for _ in range(50):
        if policy.done:
            break
        policy.observe(env.step(policy.act()))
    assert policy.done and policy.failure is None and policy.steps >= 1
    assert policy.bottom_belief[_idx(h, "C12")] >= CONFIDENCE


def test_lookahead_prefers_the_action_that_keeps_the_goal() -> None:
    """Two states, the goal and another; 'stay' keeps the state, 'swap' exchanges them; a
    terminate-like value function (alpha = [100, -100]) makes staying at a goal-heavy belief
    the better of the two."""
    from khc.pomdp.model import POMDP
    from khc.run.policy import lookahead

    eye, swap = np.eye(2), np.array([[0.0, 1.0], [1.0, 0.0]])
    z = np.eye(2)
    r = np.full((2, 2), -1.0)
    m = POMDP(("g", "x"), ("stay", "swap"), ("og", "ox"), (eye, swap), (z, z), (r, r), 0.95,
              np.array([0.5, 0.5]), "reward", None, {})
    alphas = np.array([[100.0, -100.0]])
    assert lookahead(m, np.array([0.8, 0.2]), alphas, exclude=set()) == 0
    assert lookahead(m, np.array([0.2, 0.8]), alphas, exclude=set()) == 1
    assert lookahead(m, np.array([0.8, 0.2]), alphas, exclude={0}) == 1
    assert lookahead(m, np.array([0.8, 0.2]), alphas, exclude={0, 1}) == -1


def test_run_limits_are_checked() -> None:
    from khc.run.policy import RunLimits

    with pytest.raises(UsageError, match="probability"):
        RunLimits(confidence=1.5)
    with pytest.raises(UsageError, match="step bound"):
        RunLimits(max_steps=-1)
    assert RunLimits().step_limit(12) == 44 and RunLimits(max_steps=7).step_limit(12) == 7


def test_api_errors(p12) -> None:
    h, _ = p12
    with pytest.raises(UsageError, match="unknown state 'C13'; did you mean"):
        khc.plan(h, "C13")
    policy = khc.plan(h, "C12", start="C1")
    policy.act()
    with pytest.raises(UsageError, match="unknown observation"):
        policy.observe("nowhere")
    with pytest.raises(UsageError, match="start belief"):
        khc.plan(h, "C12", belief=np.zeros(12))


# ---- metrics ----------------------------------------------------------------------------------
def test_metric_formulas_by_hand() -> None:
    eps = [Episode(0, 5, 5, 8, True, 4.0, 0.0, 0.01, None),
           Episode(1, 5, 3, 20, False, 5.0, 2.0, 0.03, "bouncing"),
           Episode(2, 5, 5, 6, True, 6.0, 0.0, 0.02, None)]
    s = summarise(eps)
    assert s["success_ratio"] == pytest.approx(2 / 3)                     # eq:ev-sr
    assert s["path_relative_cost_mean"] == pytest.approx((8 / 4 + 6 / 6) / 2)  # eq:ev-rc
    assert s["relative_error_mean"] == pytest.approx((0 + 2 / 5 + 0) / 3)     # eq:ev-re
    assert s["planning_time_s_mean"] == pytest.approx(0.02)
    assert s["failures"] == {"bouncing": 1}


def test_expected_success_by_hand() -> None:
    """A declared arrival counts its belief at the goal, a guard's stop 0; the mean is over
    every episode, and there is none where an episode did not record its belief."""
    eps = [Episode(0, 5, 5, 8, True, 4.0, 0.0, 0.01, None, goal_belief=0.97),
           Episode(1, 5, 4, 9, False, 4.0, 1.0, 0.01, "arrived_elsewhere", goal_belief=0.96),
           Episode(2, 5, 3, 20, False, 5.0, 2.0, 0.03, "step_bound", goal_belief=0.4)]
    assert [e.expected_success for e in eps] == [0.97, 0.96, 0.0]
    s = summarise(eps)
    assert s["expected_success_mean"] == pytest.approx((0.97 + 0.96) / 3)
    assert s["expected_success_std"] == pytest.approx(np.std([0.97, 0.96, 0.0]))
    old = Episode(3, 5, 5, 8, True, 4.0, 0.0, 0.01, None)
    assert old.expected_success is None
    assert summarise([*eps, old])["expected_success_mean"] is None
    assert summarise([])["expected_success_mean"] is None


def test_expected_success_is_the_runs_final_belief(p12, run_khc) -> None:
    """``run_episode`` records the policy's belief at the goal when the run ended; every
    success passed the arrival confidence, so its expected success is at least that; and
    ``khc run`` prints the mean."""
    h, out = p12
    goal = _idx(h, "C12")
    rng = np.random.default_rng(4)
    got = []
    for start in range(h.bottom.model.n_states):
        if start == goal:
            continue
        ep, policy = run_episode(h, goal, start, belief="uniform", rng=rng,
                                 limits=RunLimits(confidence=0.9))
        assert ep.goal_belief == policy.bottom_belief[goal]
        if ep.success:
            assert 0.9 <= ep.expected_success < 1.0
        got.append(ep)
    assert summarise(got)["expected_success_mean"] == pytest.approx(
        np.mean([e.expected_success for e in got]))
    code, text, err = run_khc("run", str(out), "--goal", "C12", "--episodes", "5",
                              "--seed", "2")
    assert code in (0, 1), err
    assert re.search(r"^expected success +[01]\.\d{3} \(the belief at the goal", text, re.M)
    code, text, err = run_khc("run", str(out), "--goal", "C12", "--episodes", "5",
                              "--seed", "2", "--format", "json")
    assert 0.0 < json.loads(text)["expected_success_mean"] <= 1.0


def test_shortest_paths_by_bfs(p12) -> None:
    h, _ = p12
    sp = ShortestPaths(h.bottom.model)
    assert sp(_idx(h, "C1"), _idx(h, "C12")) == 6
    assert sp(_idx(h, "C12"), _idx(h, "C12")) == 0
    assert sp(_idx(h, "C3"), _idx(h, "C2")) == 2


# ---- the CLI and the JSON-lines protocol ------------------------------------------------------
def test_cli_single_run_trace(p12, run_khc, tmp_path) -> None:
    _, out = p12
    trace = tmp_path / "t.jsonl"
    code, text, err = run_khc("run", str(out), "--goal", "C12", "--start", "C1", "--seed", "1",
                              "--trace", str(trace))
    assert code == 0, err
    assert "reached the goal" in text and "LP1:B2 > B1_to_B2" in text
    rows = [json.loads(line) for line in trace.read_text().splitlines()]
    assert rows[-2]["state"] == "C12" and rows[0]["control"][0] == "LP1:B2"
    assert rows[-1] == {"episode": 0, "outcome": "success", "failure": None, "detail": None,
                        "steps": rows[-2]["step"], "start": "C1", "goal": "C12",
                        "final": "C12"}


def test_cli_execution_options(p12, run_khc) -> None:
    """``--interrupt`` and ``--abstract-arrival off`` (Algorithm 4 as written) still reach the
    goal; a bad ``--abstract-arrival`` is a usage error."""
    _, out = p12
    for extra in (["--interrupt"], ["--abstract-arrival", "off"],
                  ["--interrupt", "--abstract-arrival", "0.8"], ["--no-request-arrival"]):
        code, text, err = run_khc("run", str(out), "--goal", "C12", "--start", "C1",
                                  "--format", "json", *extra)
        assert code == 0 and json.loads(text)["success_ratio"] == 1.0, (extra, err)
    for bad in ("0", "1.5", "half"):
        code, _, err = run_khc("run", str(out), "--goal", "C12", "--start", "C1",
                               "--abstract-arrival", bad)
        assert code == 2 and "--abstract-arrival is a probability" in err, err


def test_cli_request_arrival_reaches_the_run(p12, run_khc, monkeypatch) -> None:
    """``--no-request-arrival`` turns the request policies' arrival rule off in the run's
    limits; by default it is on."""
    from khc.run import runner

    _, out = p12
    seen = []
    original = runner.run_episode

    def spy(*args, **kwargs):
        seen.append(kwargs["limits"].request_arrival)
        return original(*args, **kwargs)

    monkeypatch.setattr(runner, "run_episode", spy)
    for extra, want in (([], True), (["--no-request-arrival"], False)):
        code, _, err = run_khc("run", str(out), "--goal", "C12", "--start", "C1", *extra)
        assert code == 0, err
        assert seen[-1] is want


def test_cli_episodes_json(p12, run_khc) -> None:
    _, out = p12
    code, text, err = run_khc("run", str(out), "--goal", "C12", "--episodes", "20",
                              "--format", "json", "--seed", "2")
    assert code == 0, err
    doc = json.loads(text)
    for key in ("episodes", "success_ratio", "path_relative_cost_mean",
                "path_relative_cost_std", "relative_error_mean", "relative_error_std",
                "planning_time_s_mean", "steps_mean"):
        assert key in doc
    assert doc["episodes"] == 20


def test_cli_unwritable_trace(p12, run_khc, tmp_path) -> None:
    _, out = p12
    code, _, err = run_khc("run", str(out), "--goal", "C12", "--start", "C1",
                           "--trace", str(tmp_path / "missing" / "t.jsonl"))
    assert code == 2 and "cannot write the trace" in err


def test_cli_unknown_goal(p12, run_khc) -> None:
    _, out = p12
    code, _, err = run_khc("run", str(out), "--goal", "C99")
    assert code == 2 and "unknown state 'C99'" in err
    code, _, err = run_khc("run", str(out), "--goal", "C12", "--confidence", "1.5")
    assert code == 2 and "probability" in err and "Traceback" not in err


def _env_command(out: Path, *extra: str) -> str:
    script = ROOT / "examples" / "env_corridor.py"
    return " ".join([sys.executable, str(script), str(out), "C1", *extra])


def test_external_environment_end_to_end(p12, run_khc, monkeypatch) -> None:
    _, out = p12
    monkeypatch.setenv("PYTHONPATH", str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    code, text, err = run_khc("run", str(out), "--goal", "C12", "--start", "C1",
                              "--env", _env_command(out))
    assert code == 0, err
    assert "reached the goal" in text


def test_external_environment_malformed_reply(p12, run_khc, monkeypatch) -> None:
    _, out = p12
    monkeypatch.setenv("PYTHONPATH", str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    code, _, err = run_khc("run", str(out), "--goal", "C12", "--start", "C1",
                           "--env", _env_command(out, "--bad"))
    assert code == 2
    assert "not JSON" in err and "Traceback" not in err


def test_external_environment_that_never_answers(p12, monkeypatch) -> None:
    from khc.errors import InputError
    from khc.run.env import JsonLinesEnvironment

    h, _ = p12
    env = JsonLinesEnvironment.spawn(f"{sys.executable} -c 'import time; time.sleep(30)'",
                                     h.bottom.model, timeout=0.5)
    with pytest.raises(InputError, match="no reply"):
        env.step("up")
    env.process.kill()


def test_a_cached_request_solves_nothing_and_reports_the_solving(p12, monkeypatch) -> None:
    """A request whose policies are in the cache gets them without a solve, and its planning
    time still counts the seconds solving them took; another hierarchy (the same world loaded
    again) shares no entry of the same cache, and neither do two goals."""
    import khc.run.policy as P

    h, path = p12
    cache: dict = {}
    first, _ = plan(h, "C7", cache=cache)
    assert len(cache) == len(first)
    spent = sum(entry[2] for entry in cache.values())
    calls = []
    real = P.backend_for
    monkeypatch.setattr(P, "backend_for", lambda *a: calls.append(a) or real(*a))
    again, seconds = plan(h, "C7", cache=cache)
    assert not calls and seconds >= spent
    for p, q in zip(first, again):
        np.testing.assert_array_equal(p.alphas, q.alphas)
    plan(h, "C12", cache=cache)             # another goal: its bottom policy at least is new
    assert calls
    calls.clear()
    plan(khc.load(path), "C7", cache=cache)
    assert len(calls) == len(first)         # nothing of h's reused for another hierarchy


# ---- why a run fails: every unsuccessful episode has exactly one reason ----------------------
#: two buildings of one two-cell section each, with no pair between them (the world cut in two)
CUT = """world cut;
import navigation(sigma = 0.3);
values cell = {C1, C2, C3, C4};
abstract S1, S2, R1, R2, B1, B2;
pairs is_above = {};
pairs is_at_right = {(C2, C1), (C4, C3)};
pairs is_in = {(C1, S1), (C2, S1), (C3, S2), (C4, S2), (S1, R1), (S2, R2), (R1, B1), (R2, B2)};
"""


@pytest.fixture(scope="module")
def cut(tmp_path_factory):
    path = tmp_path_factory.mktemp("cut") / "cut.kh"
    path.write_text(CUT)
    return khc.compile_file(path, cache_dir=False, simulations=20)


def _arrived_elsewhere(p12, cut):
    """The robot believes for sure it is at the goal C12, but it is in C11: the bottom policy
    terminates at once, and the run declares arrival one cell off the goal."""
    h, _ = p12
    b = np.zeros(12)
    b[_idx(h, "C12")] = 1.0
    return run_episode(h, _idx(h, "C12"), _idx(h, "C11"), belief=b)


def _step_bound(p12, cut):
    h, _ = p12
    from khc.run.policy import RunLimits

    return run_episode(h, _idx(h, "C12"), _idx(h, "C1"), limits=RunLimits(max_steps=3))


def _bouncing(p12, cut):
    """HP in the world cut in two: the level-1 policy has nothing to do (no abstract action
    joins B1 and B2) and terminates, the levels below see the goal outside their states and
    ask for help: control passes up and down without a step."""
    return run_episode(cut, _idx(cut, "C3"), _idx(cut, "C1"))


def _no_path(p12, cut):
    from khc.run.planners import planner

    return run_episode(cut, _idx(cut, "C3"), _idx(cut, "C1"), planner=planner("tlp", cut))


CASES = {"arrived_elsewhere": _arrived_elsewhere, "step_bound": _step_bound,
         "bouncing": _bouncing, "no_path": _no_path}


def test_every_documented_reason_has_a_case() -> None:
    from khc.run import FAILURES

    assert set(CASES) == set(FAILURES)
    doc = (ROOT / "docs" / "run.md").read_text(encoding="utf-8")
    assert all(f"`{reason}`" in doc for reason in FAILURES)


@pytest.mark.parametrize("reason", sorted(CASES))
def test_each_reason_can_occur(reason, p12, cut) -> None:
    ep, policy = CASES[reason](p12, cut)
    assert not ep.success and ep.failure == reason and ep.detail
    assert summarise([ep])["failures"] == {reason: 1}
    if reason != "arrived_elsewhere":            # a guard's: the policy knows it, and says so
        assert policy.failure == reason and policy.trace[-1].kind == "fail"
    else:                                        # the policy believes it arrived
        assert policy.failure is None and ep.steps == 0 and "C11" in ep.detail


def test_an_episode_succeeds_exactly_without_a_reason() -> None:
    with pytest.raises(ValueError):
        Episode(1, 5, 3, 20, False, 5.0, 2.0, 0.03, None)
    with pytest.raises(ValueError):
        Episode(1, 5, 5, 20, True, 5.0, 0.0, 0.03, "step_bound")
    with pytest.raises(ValueError):
        Episode(1, 5, 3, 20, False, 5.0, 2.0, 0.03, "stuck")


@pytest.mark.parametrize("extra", [["--max-steps", "5"],
                                   ["--confidence", "0", "--belief", "uniform", "--max-steps",
                                    "6"]])
def test_cli_failures_count_every_unsuccessful_episode(extra, p12, run_khc, tmp_path) -> None:
    """Counted over the episodes' own outcomes in the trace: the failures sum to the
    unsuccessful episodes, each under its one reason."""
    from khc.run import FAILURES

    _, out = p12
    trace = tmp_path / "t.jsonl"
    code, text, err = run_khc("run", str(out), "--goal", "C12", "--episodes", "40",
                              "--format", "json", "--seed", "3", "--trace", str(trace), *extra)
    assert code == 0, err
    doc = json.loads(text)
    ends = [r for r in map(json.loads, trace.read_text().splitlines()) if "outcome" in r]
    assert [r["episode"] for r in ends] == list(range(40))
    unsuccessful = [r for r in ends if r["outcome"] == "failure"]
    assert unsuccessful, "the case is meant to have unsuccessful episodes"
    assert sum(doc["failures"].values()) == len(unsuccessful) == \
        round(40 * (1 - doc["success_ratio"]))
    assert set(doc["failures"]) <= set(FAILURES)
    assert {k: sum(r["failure"] == k for r in unsuccessful) for k in doc["failures"]} == \
        doc["failures"]
    assert all(r["failure"] is None for r in ends if r["outcome"] == "success")


def test_cli_names_the_reason_of_a_failed_run(p12, run_khc) -> None:
    _, out = p12
    code, text, _ = run_khc("run", str(out), "--goal", "C12", "--start", "C1", "--max-steps",
                            "2")
    assert code == 1 and "failed (step_bound: no goal after 2 steps" in text


# ---- one direction between the hierarchy and the run (docs/run.md, "From Python") -------------
def _khc_imports(path: Path, module: str, package: bool) -> dict[str | None, set[str]]:
    """The khc modules ``module`` (the file ``path``) imports, by the top-level function that
    imports them (``None``: the module's body, classes and methods included), resolving
    ``from khc.x import y`` to ``khc.x.y`` where that is a module."""
    import ast

    tree = ast.parse(path.read_text(encoding="utf-8"))
    base = module.split(".") if package else module.split(".")[:-1]
    out: dict[str | None, set[str]] = {}

    def resolve(node: ast.ImportFrom) -> str:
        if not node.level:
            return node.module or ""
        parts = base[:len(base) - node.level + 1]
        return ".".join(parts + ([node.module] if node.module else []))

    def visit(tree_node: ast.AST, owner: str | None) -> None:
        for node in ast.walk(tree_node):
            found: list[str] = []
            if isinstance(node, ast.Import):
                found = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mod = resolve(node)
                # from the package khc itself: its body and the names taken (see _reaches_run)
                found = ["khc.__body__" if mod == "khc" else mod] + \
                    [f"{mod}.{a.name}" for a in node.names]
            out.setdefault(owner, set()).update(f for f in found
                                                if f == "khc" or f.startswith("khc."))

    functions = {n.name: n for n in tree.body
                 if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)}
    for name, fn in functions.items():
        visit(fn, name)
    for node in tree.body:
        if node not in functions.values():
            visit(node, None)
    return out


def _khc_modules() -> dict[str, dict[str | None, set[str]]]:
    root = ROOT / "khc"
    mods = {}
    for path in root.rglob("*.py"):
        rel = path.relative_to(ROOT).with_suffix("")
        package = rel.name == "__init__"
        name = ".".join(rel.parts[:-1] if package else rel.parts)
        mods[name] = _khc_imports(path, name, package)
    facade = mods["khc"]
    mods["khc.__body__"] = {None: facade.get(None, set())}
    for fn, names in facade.items():
        if fn is not None:
            mods.setdefault(f"khc.{fn}", {fn: names})
    for imports in mods.values():             # drop names that are attributes, not modules
        for owner, names in imports.items():
            imports[owner] = {n for n in names if n in mods}
    return mods


def _reaches_run(mods, start: str) -> list[str] | None:
    """A chain of imports from ``start`` to a module of ``khc.run``, or ``None``. ``import khc``
    follows all of the package's ``__init__``; ``from khc import __version__`` only its body
    (``khc.__body__``) and the functions it takes (``khc.plan``, ...): the façade ``khc.plan``
    imports ``khc.run`` inside the function, which ``__version__`` does not depend on."""
    seen = {start}
    todo = [[start]]
    while todo:
        chain = todo.pop()
        imports = mods[chain[-1]]
        for n in sorted(set().union(*imports.values()) if imports else ()):
            if n == "khc.run" or n.startswith("khc.run."):
                return chain + [n]
            if n not in seen:
                seen.add(n)
                todo.append(chain + [n])
    return None


def test_hierarchy_never_imports_run() -> None:
    mods = _khc_modules()
    hierarchy = [m for m in mods if m == "khc.hierarchy" or m.startswith("khc.hierarchy.")]
    assert "khc.hierarchy.build" in hierarchy and "khc.run.policy" in mods
    chains = {m: c for m in hierarchy if (c := _reaches_run(mods, m))}
    assert not chains, f"khc.hierarchy imports khc.run: {chains}"
    # ...and the façade is what keeps the Python API whole
    assert "khc.run.policy" in mods["khc"]["plan"]
    assert _reaches_run(mods, "khc.plan") and not _reaches_run(mods, "khc.__body__")
    assert khc.plan.__doc__ and "khc.run.policy.request" in khc.plan.__doc__
