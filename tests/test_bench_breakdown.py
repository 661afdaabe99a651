"""``bench/bench_breakdown.py`` (issue 21, docs/experiments.md "Where the steps go"): every step
beyond the shortest path is put under exactly one cause, as its docstring defines them, read
from the lines ``khc run --trace`` writes."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import bench_breakdown as B  # noqa: E402


@pytest.fixture(scope="module")
def p12(compiled_artefact):
    return compiled_artefact(ROOT / "examples" / "paper12.kh")


def _line(world, k, step, action, state, believed, control=("LP4:C12",)) -> dict:
    return {"episode": k, "step": step, "action": action, "observation": state,
            "state": state, "control": list(control),
            "most_likely": {str(world.depth): believed}}


def _outcome(k, steps, start, goal, final) -> dict:
    return {"episode": k, "outcome": "success" if final == goal else "failure",
            "failure": None if final == goal else "step_bound", "detail": None,
            "steps": steps, "start": start, "goal": goal, "final": final}


def _action(world, s: str, goal: str, right: bool) -> str:
    """An action that most likely brings ``s`` nearer ``goal`` (``right``) or does not."""
    g = world.index[goal]
    for name, a in world.actions.items():
        if world.right(a, world.index[s], g) == right:
            return name
    raise AssertionError(f"no such action at {s}")


def _successor(world, s: str, action: str) -> str:
    return world.states[int(world.next_of[world.actions[action]][world.index[s]])]


def test_each_cause_as_defined(p12) -> None:
    """A hand-written episode on paper12: a slip, a misbelief and a choice en route, then
    along a shortest path, then two steps at the goal; each cause gets exactly its steps."""
    h, _ = p12
    w = B.World(h)
    # a start, a goal and a cell the filter may believe in, with an action right there and
    # wrong at the start (the misbelief)
    start, goal, believed_cell, wrong_here = next(
        (s, g, c, a) for g in w.states for s in w.states if w.distance(w.index[s], w.index[g]) >= 3
        for c in w.states for a, i in w.actions.items()
        if not w.right(i, w.index[s], w.index[g]) and w.right(i, w.index[c], w.index[g]))
    lines, here, step = [], start, 0

    def go(action, there, believe, control=("LP1:B2", "B1_to_B2")):
        nonlocal here, step
        step += 1
        lines.append(_line(w, 0, step, action, there, believe, control))
        here = there

    # a slip: the right action, but the robot stays where it was (cost 1); the filter now
    # believes it is in believed_cell
    go(_action(w, start, goal, True), start, believed_cell)
    # the misbelief: right where it is believed to be, wrong where it is; it stays (cost 1)
    go(wrong_here, start, start)
    # a choice: wrong for where it is and for what it believes (cost 1 or 2)
    bad = _action(w, start, goal, False)
    there = _successor(w, start, bad)
    choice_cost = 1.0 - (w.distance(w.index[start], w.index[goal])
                         - w.distance(w.index[there], w.index[goal]))
    aa = h.actions[0]                           # the policy that chose it: any will do
    go(bad, there, there, control=("LP2:R3", aa.name))
    while here != goal:                         # then along a shortest path to the goal
        a = _action(w, here, goal, True)
        go(a, _successor(w, here, a), _successor(w, here, a))
    go(bad, goal, goal)                         # two steps at the goal: dwell
    go(bad, goal, goal)
    lines.append(_outcome(0, step, start, goal, goal))

    got = B.breakdown(w, lines, "hand")
    assert got.episodes == 1 and got.successes == 1 and got.left == 0
    assert got.extra["slip"] == 1 and got.extra["misbelief"] == 1
    assert got.extra["choice"] == choice_cost > 0 and got.choice_by_level == {2: choice_cost}
    detour = w.right_for_node(w.actions[bad], w.index[start], (aa.level, aa.target))
    assert got.choice_kind == {"detour" if detour else "local": choice_cost}
    assert got.extra["dwell"] == 2
    assert got.steps - got.shortest == sum(got.extra[c] for c in B.CAUSES)


def test_a_policys_target(p12) -> None:
    """An abstract action heads for its target node, a request policy for its own node; an
    action is right for a node when it most likely brings the robot nearer any of its cells."""
    h, _ = p12
    w = B.World(h)
    aa = next(a for a in h.actions if a.level == h.sst.depth - 1)
    assert w.target_of(aa.name) == (aa.level, aa.target)
    assert w.target_of("LP4:C12") == (4, h.sst.levels[4].names.index("C12"))
    assert w.target_of("FP:C12") == (4, h.sst.levels[4].names.index("C12"))
    assert w.target_of("TLP:B1->B2") == (1, h.sst.levels[1].names.index("B2"))
    cells = {w.states[i] for i in range(len(w.states))
             if h.sst.ancestor_map(aa.level)[i] == aa.target}
    for s in range(len(w.states)):
        for name, a in w.actions.items():
            nearer = w.right_for_node(a, s, (aa.level, aa.target))
            d = [min(w.distance(x, w.index[c]) for c in cells)
                 for x in (s, int(w.next_of[a][s]))]
            assert nearer == (d[1] < d[0]), (w.states[s], name)


def test_the_causes_add_up_to_the_extra_steps_of_real_runs(p12, run_khc, tmp_path) -> None:
    """Traces written by ``khc run`` (HP and FP, noisy runs, several episodes): the causes of
    every trace sum to its steps beyond the shortest paths, and the table has a row each."""
    _, artefact = p12
    rows = []
    for planner in ("hp", "fp"):
        trace = tmp_path / f"{planner}.jsonl"
        code, _, err = run_khc("run", str(artefact), "--goal", "C12", "--episodes", "6",
                               "--seed", "3", "--planner", planner, "--trace", str(trace))
        assert code in (0, 1), err
        lines = B.read_trace(trace)
        assert all("start" in x for x in lines if "outcome" in x)
        b = B.breakdown(B.World(p12[0]), lines, planner)
        assert b.episodes == 6
        assert b.steps - b.shortest + b.left == pytest.approx(
            sum(b.extra[c] for c in B.CAUSES) + b.extra["toward"])
        # one entry per episode, summing to the extra steps; the interval is the normal
        # approximation's on their mean, and the table prints it beside the mean
        assert len(b.per_episode) == 6
        assert sum(b.per_episode) == pytest.approx(b.steps - b.shortest)
        x = np.asarray(b.per_episode, dtype=float)
        assert b.extra_interval() == pytest.approx(1.96 * x.std(ddof=1) / np.sqrt(6))
        rows.append(b)
    text = B.table(rows, p12[0].sst.depth)
    assert f"{(rows[0].steps - rows[0].shortest) / 6:.2f} ± {rows[0].extra_interval():.2f}" in text
    assert text.splitlines()[0].startswith("| trace | episodes | success |")
    assert len(text.splitlines()) == 4


def test_a_trace_without_true_states_is_refused(p12) -> None:
    w = B.World(p12[0])
    lines = [_line(w, 0, 1, "right", None, "C2"), _outcome(0, 1, "C1", "C12", "C2")]
    with pytest.raises(ValueError, match="no true state"):
        B.breakdown(w, lines, "x")
    old = [_line(w, 0, 1, "right", "C2", "C2"), {**_outcome(0, 1, "C1", "C12", "C2")}]
    del old[-1]["start"]
    with pytest.raises(ValueError, match="no start state"):
        B.breakdown(w, old, "x")


def test_the_command_line_reads_an_artefact_and_traces(p12, run_khc, tmp_path, capsys) -> None:
    _, artefact = p12
    trace = tmp_path / "t.jsonl"
    code, _, _ = run_khc("run", str(artefact), "--goal", "C12", "--start", "C1", "--trace",
                         str(trace))
    assert code == 0
    assert B.main([str(artefact), str(trace)]) == 0
    out = capsys.readouterr().out
    assert "| t | 1 | 1.000 |" in out
    # a .kh world in the artefact's place: one line saying so, not a traceback
    with pytest.raises(SystemExit, match="not a khc .hpomdp artefact.*khc compile"):
        B.main([str(ROOT / "examples" / "paper12.kh"), str(trace)])


def test_generate_writes_the_traces_of_bench_runs(tmp_path) -> None:
    """``--generate``: the bench's world and pairs, HP as Algorithm 4 is written, interrupted,
    and as khc runs it by default, a trace each that the breakdown reads back."""
    made = B.generate(tmp_path, ["0.2"], 3, ["hp"], "2x2x2", 0, 0.95, "paper")
    made += B.generate(tmp_path / "both", ["0.2"], 3, ["hp"], "2x2x2", 0, 0.95, "both")
    made += B.generate(tmp_path / "arrival", ["0.2"], 3, ["hp"], "2x2x2", 0, 0.95)
    assert [label for label, _, _ in made] == ["hp σ=0.2"] * 3
    for _, world, path in made:
        got = B.breakdown(world, B.read_trace(path), "x")
        assert got.episodes == 3 and got.successes == 3
        assert got.steps - got.shortest + got.left == pytest.approx(
            sum(got.extra[c] for c in B.CAUSES) + got.extra["toward"])


def test_with_sigma_sets_the_navigation_import() -> None:
    """``--world``: the σ of a hand-drawn world's ``import navigation(...)`` is set per row;
    a world without that import is refused in one line."""
    text = "world w;\nimport navigation(sigma = 0.5, p_move = 0.8);\nvalues cell = {C1};\n"
    got = B.with_sigma(text, "1.0", Path("w.kh"))
    assert "import navigation(sigma = 1.0, p_move = 0.8);" in got
    assert got.replace("1.0", "0.5", 1) == text
    with pytest.raises(SystemExit, match="no 'import navigation"):
        B.with_sigma("world w;\nvalues cell = {C1};\n", "1.0", Path("w.kh"))


def test_generate_on_a_hand_drawn_world(tmp_path) -> None:
    """``--generate --world``: bench-style runs on ``bench/data/clinic.kh`` (drawn by hand) at
    the σ asked for, a cell of each top-level node the start and the goal; the causes add up."""
    world = B.ROOT / "bench" / "data" / "clinic.kh"
    made = B.generate(tmp_path, ["0.3"], 3, ["hp"], "2x2x2", 0, 0.95,
                      world_file=world)
    (label, w, path), = made
    assert label == "hp σ=0.3"
    assert "sigma = 0.3" in (tmp_path / "world-0.3.kh").read_text(encoding="utf-8")
    b = B.breakdown(w, B.read_trace(path), label)
    assert b.episodes == 3
    top = w.sst.ancestor_map(1)
    for end, _ in B.episodes_of(B.read_trace(path)):
        assert top[w.index[end["start"]]] != top[w.index[end["goal"]]]
    assert b.steps - b.shortest + b.left == pytest.approx(
        sum(b.extra[c] for c in B.CAUSES) + b.extra["toward"])


def test_relative_is_the_benchs_path_relative_cost_by_cause(p12, run_khc, tmp_path,
                                                            capsys) -> None:
    """``--relative``: the successful episodes only, each one's steps over its shortest path,
    so ``steps`` is the mean path relative cost ``khc bench`` reports (eq:ev-rc) and the
    causes add up to it minus 1; episodes on short paths weigh more."""
    _, artefact = p12
    trace = tmp_path / "hp.jsonl"
    code, _, err = run_khc("run", str(artefact), "--goal", "C12", "--episodes", "8",
                           "--seed", "5", "--planner", "hp", "--trace", str(trace))
    assert code in (0, 1), err
    w = B.World(p12[0])
    lines = B.read_trace(trace)
    ends = [e for e, _ in B.episodes_of(lines)]
    prc = [e["steps"] / w.distance(w.index[e["start"]], w.index[e["goal"]]) for e in ends
           if e["outcome"] == "success" and e["start"] != e["goal"]]
    assert len(prc) >= 3 and len(set(prc)) > 1
    b = B.breakdown(w, lines, "hp", relative=True)
    assert b.episodes == b.successes == len(prc)
    assert b.steps / b.episodes == pytest.approx(np.mean(prc))
    assert b.shortest == pytest.approx(b.episodes)
    assert b.steps - b.shortest == pytest.approx(
        sum(b.extra[c] for c in B.CAUSES) + b.extra["toward"])
    assert sorted(b.per_episode) == pytest.approx(sorted(x - 1 for x in prc))
    # the same trace in steps: every cause is the relative one times its episodes' paths
    plain = B.breakdown(w, lines, "hp")
    assert plain.extra["dwell"] >= b.extra["dwell"] and plain.steps > b.steps
    assert B.main(["--relative", str(artefact), str(trace)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("path relative cost of the successful runs, by cause")
    assert f"| hp | {len(prc)} | 1.000 | {np.mean(prc):.3f} | 1.000 |" in out


@pytest.mark.parametrize("belief", ["known", "uniform"])
def test_declared_beliefs_replay_the_runs_filter(p12, run_khc, tmp_path, capsys,
                                                 belief) -> None:
    """``--declared``: the belief at the goal where each run declared arrival, replayed from
    the trace, is the run's own belief at its end (recorded here from the policy), and a
    replay from the other start belief is not; the table line and the command print it."""
    from khc.run.episodes import outcome_record, step_record
    from khc.run.policy import RunLimits
    from khc.run.runner import run_episode

    h, artefact = p12
    w = B.World(h)
    goal = w.index["C12"]
    rng = np.random.default_rng(5)
    lines, recorded = [], []
    for k in range(8):
        start = int(rng.integers(len(w.states)))

        def on_step(policy, stack, action, obs, state, k=k):
            lines.append(step_record(k, policy, stack, action, obs, state))
        ep, policy = run_episode(h, goal, start, belief=belief, rng=rng, on_step=on_step,
                                 limits=RunLimits(confidence=0.9))
        lines.append(outcome_record(k, ep, h.bottom.model))
        if ep.success or ep.failure == "arrived_elsewhere":
            recorded.append(policy.bottom_belief[goal])
    lines = [json.loads(json.dumps(x)) for x in lines]       # as a trace file reads back
    got = B.declared_beliefs(w, lines, belief)
    assert len(got) == len(recorded) >= 4
    assert got == pytest.approx(recorded, abs=1e-12)
    assert (got >= 0.9 - 1e-9).all()
    other = B.declared_beliefs(w, lines, "uniform" if belief == "known" else "known")
    assert not np.allclose(got, other)
    ends = [e for e, _ in B.episodes_of(lines)]
    line = B.declared_line("t", lines, got)
    x = np.concatenate([got, np.zeros(len(ends) - len(got))])
    wins = sum(e["outcome"] == "success" for e in ends)
    assert line == (f"| t | 8 | {len(got)} | {x.mean():.4f} ± "
                    f"{1.96 * x.std(ddof=1) / np.sqrt(8):.4f} | {wins / 8:.3f} |")
    trace = tmp_path / f"{belief}.jsonl"
    code, _, err = run_khc("run", str(artefact), "--goal", "C12", "--episodes", "4",
                           "--seed", "5", "--belief", belief, "--trace", str(trace))
    assert code in (0, 1), err
    assert B.main(["--declared", "--belief", belief, str(artefact), str(trace)]) == 0
    out = capsys.readouterr().out
    assert "expected success" in out and f"| {belief} | 4 | " in out
