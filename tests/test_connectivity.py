"""Connectivity: KH804 for a world whose states cannot all reach each other (the lint pass
khc/check/passes/connectivity.py), and ``khc run`` / ``khc.plan`` refusing a request whose
start cannot reach its goal (khc/run/reachable.py); docs/semantics.md "Connectivity",
docs/run.md "Requests that cannot succeed"."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

import khc
from khc import diagnostics as D
from khc.errors import UnreachableGoal
from khc.pipeline import lint_file
from khc.pomdp.model import from_dense
from khc.pomdp.reach import parts, reaches, transition_graph
from khc.run.reachable import request_reach

ROOT = Path(__file__).resolve().parent.parent
CORPUS = ROOT / "tests" / "kb" / "bad_ground"
CUT = CORPUS / "cut_in_two.kh"
DOORWAY = CORPUS / "cut_doorway_closed.kh"


def _kh804(path: Path, text: str | None = None) -> list[D.Diagnostic]:
    return [d for d in lint_file(path, text=text) if d.code == D.DISCONNECTED_STATES]


# ---- the lint pass ----------------------------------------------------------------------------
def test_a_world_cut_in_two_gets_kh804_in_text_and_json(run_khc) -> None:
    code, out, _ = run_khc("lint", str(CUT))
    assert code == 0  # a warning: the world still compiles and runs inside each part
    assert "warning[KH804]" in out and "2 parts with no transition between them" in out
    code, out, _ = run_khc("lint", str(CUT), "--format", "json")
    assert code == 0
    (diag,) = [d for d in json.loads(out) if d["code"] == "KH804"]
    assert diag["severity"] == "warning" and diag["name"] == "disconnected-states"
    assert (diag["line"], diag["column"]) == (13, 1)  # the world's `values cell = ...;`
    assert "part 1, 6 states (A1, A2, A3, ...)" in diag["message"]
    assert "part 2, 6 states (B1, B2, B3, ...)" in diag["message"]
    assert "'is_above' or 'is_at_right'" in diag["hint"]
    assert [(n["message"], n["line"]) for n in diag["notes"]] == [
        ("the world's 'is_above' pairs", 16), ("the world's 'is_at_right' pairs", 17)]
    code, out, _ = run_khc("lint", str(CUT), "--errors-only")
    assert code == 0 and "KH804" not in out


def test_compile_reports_kh804_and_still_writes_the_artefact(run_khc, tmp_path) -> None:
    out = tmp_path / "cut.hpomdp"
    code, text, err = run_khc("compile", str(CUT), "-o", str(out), "--no-cache")
    assert code == 0 and out.is_file()
    assert "warning[KH804]" in text + err


def test_a_closed_doorway_names_the_moves_that_would_join_the_parts() -> None:
    (diag,) = _kh804(DOORWAY)
    assert "2 parts with no transition between them" in diag.message
    notes = {n.message: n.span.line for n in diag.notes}
    down = ("go_down(A3, B3) would lead from part 1 to part 2, but no transition uses it: "
            "'down' is not executable in A3")
    up = ("go_up(B3, A3) would lead from part 2 to part 1, but no transition uses it: "
          "'up' is not executable in B3")
    assert notes == {down: 22, up: 23}  # at the world's two `impossible` conditions
    assert "lift what forbids these moves" in diag.hint


def test_a_doorway_closed_one_way_joins_the_parts_one_way_only() -> None:
    text = DOORWAY.read_text(encoding="utf-8").replace("impossible up if robot_loc = B3.\n", "")
    (diag,) = _kh804(DOORWAY, text)
    assert "2 parts that actions join one way only" in diag.message
    messages = [n.message for n in diag.notes]
    assert any(m.startswith("go_down(A3, B3) would lead from part 1 to part 2") for m in messages)
    assert "actions lead from part 2 to part 1, never back" in messages
    # the move already possible (up through the doorway) is no joining pair
    assert not any(m.startswith("go_up") for m in messages)


def test_two_variables_cut_by_executability_conditions() -> None:
    carry = ROOT / "examples" / "carry.kh"
    text = carry.read_text(encoding="utf-8").replace(
        "impossible left if robot_loc = C2, holding = box.",
        "impossible left if robot_loc = C2.\nimpossible right if robot_loc = C1.")
    (diag,) = _kh804(carry, text)
    assert "part 1, 4 states (C2-nothing, C2-box, C3-nothing, ...)" in diag.message
    assert "part 2, 1 state (C1-nothing)" in diag.message
    lines = text.splitlines()
    by_text = {n.message.split(" would")[0]: lines[n.span.line - 1] for n in diag.notes}
    # each at the condition the world wrote for that place, not the module-style general one
    assert by_text == {"step_left(C2, C1)": "impossible left if robot_loc = C2.",
                       "step_right(C1, C2)": "impossible right if robot_loc = C1."}


@pytest.mark.parametrize("name", ["paper12.kh", "carry.kh"])
def test_connected_worlds_get_no_kh804(name: str) -> None:
    assert _kh804(ROOT / "examples" / name) == []


def test_a_generated_world_is_connected(tmp_path) -> None:
    from khc.gen import PRESETS, WorldSpec, generate, render

    p = PRESETS["2x2x2"]
    world = tmp_path / "world.kh"
    world.write_text(render(generate(WorldSpec(p.building, p.room, p.section,
                                               buildings=p.buildings))), encoding="utf-8")
    assert _kh804(world) == []


SPLIT = CORPUS / "split_section.kh"
DIAGONAL = (ROOT / "examples" / "paper12.kh").read_text(encoding="utf-8").replace(
    "(C1, S1), (C2, S1), (C3, S2), (C4, S2)", "(C1, S1), (C4, S1), (C3, S2), (C2, S2)")


def _kh805(path: Path, text: str | None = None) -> list[D.Diagnostic]:
    return [d for d in lint_file(path, text=text) if d.code == D.SPLIT_NODE]


def test_a_section_joined_only_through_another_gets_kh805_at_its_pair() -> None:
    (d,) = _kh805(SPLIT)
    assert "under S2" in d.message and "S2#1, 1 value (C4); S2#2, 1 value (C5)" in d.message
    assert (d.span.line, d.span.column) == (19, 5) and not d.is_error


def test_kh805_names_every_split_node_and_none_in_whole_ones(tmp_path) -> None:
    """paper12 with its first room's sections drawn diagonally: S1 = {C1, C4} and S2 =
    {C3, C2} are split, the room R1 over them is whole; the other sections are untouched."""
    world = tmp_path / "diagonal.kh"
    world.write_text(DIAGONAL, encoding="utf-8")
    assert sorted(d.message.split()[3] for d in _kh805(world)) == ["S1", "S2"]
    assert _kh804(world) == []


def test_a_node_of_two_variables_joined_only_through_the_other_value_gets_kh805() -> None:
    """The cells under A are joined, but with the box C1 and C3 only through A-nothing (put it
    down, walk, pick it up): KH805 names the SST's node A-box and its parts, at the pair of A."""
    (d,) = _kh805(ROOT / "tests" / "data" / "worlds" / "box_apart.kh")
    assert d.message.startswith("the states under A-box cannot all reach each other")
    assert "A-box#1, 1 state (C1-box); A-box#2, 1 state (C3-box)" in d.message
    assert (d.span.line, d.span.column) == (27, 16) and "under A or" in d.hint


@pytest.mark.parametrize("world", [ROOT / "examples" / "paper12.kh",
                                   ROOT / "examples" / "carry.kh", CUT])
def test_no_kh805_for_whole_nodes_two_variables_or_a_world_already_cut(world) -> None:
    """carry's West-box is one state (C2-box), reached only through East, but a node of one
    state is whole, and West-nothing's cells join inside it; a world cut in two has KH804,
    which already says more."""
    assert _kh805(world) == []


def test_parts_by_hand() -> None:
    # 0 <-> 1 -> 2 <-> 3, and 4 alone: parts {0,1}, {2,3}, {4}; groups {0..3}, {4}
    T = np.zeros((1, 5, 5))
    for s, s2 in [(0, 1), (1, 0), (1, 2), (2, 3), (3, 2)]:
        T[0, s, s2] = 0.5
    for s in range(5):
        T[0, s, s] = 1 - T[0, s].sum()
    graph = transition_graph(T)
    found = parts(graph)
    assert found.count == 3 and found.n_groups == 2
    assert found.sizes.tolist() == [2, 2, 1]
    assert found.label.tolist() == [0, 0, 1, 1, 2]  # ties by their first state
    assert found.group[0] == found.group[3] != found.group[4]
    assert reaches(graph, 0).tolist() == [True, True, True, True, False]
    assert reaches(transition_graph(T, reverse=True), 2).tolist() == [True] * 4 + [False]


# ---- requests -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cut(compiled_artefact):
    return compiled_artefact(CUT)


@pytest.mark.parametrize("planner", ["hp", "fp", "tlp"])
def test_run_refuses_an_unreachable_goal_at_once(cut, run_khc, planner) -> None:
    _, art = cut
    code, out, err = run_khc("run", str(art), "--start", "A1", "--goal", "B4",
                             "--planner", planner)
    assert code == 1
    assert out == ""  # nothing planned, no step taken
    assert err == ("khc: error: goal B4 cannot be reached from A1: they lie in different parts "
                   "of the world (6 and 6 states) with no transition between them; see khc "
                   "lint\n")


def test_run_refuses_a_known_start_whatever_the_belief(cut, run_khc) -> None:
    _, art = cut
    code, out, err = run_khc("run", str(art), "--start", "B1", "--goal", "A6",
                             "--belief", "uniform")
    assert code == 1 and out == "" and "cannot be reached from B1" in err
    assert "Traceback" not in err


def test_a_partly_reachable_belief_warns_once_and_goes_on(cut, run_khc) -> None:
    _, art = cut
    code, out, err = run_khc("run", str(art), "--goal", "B4", "--belief", "uniform",
                             "--episodes", "3", "--format", "json")
    assert err.count("khc: warning:") == 1, err
    assert ("goal B4 can be reached from only 50% of the start belief: 6 of its 12 states "
            "cannot reach it (A1, A2, A3, ...)") in err
    assert json.loads(out)["episodes"] == 3 and code == 0


def test_a_belief_file_over_both_parts_warns_and_one_over_neither_is_refused(
        cut, run_khc, tmp_path) -> None:
    _, art = cut
    both = tmp_path / "both.json"
    both.write_text(json.dumps({"A1": 0.5, "B2": 0.5}))
    code, out, err = run_khc("run", str(art), "--goal", "B4", "--belief", str(both))
    assert "only 50% of the start belief: 1 of its 2 states cannot reach it (A1)" in err
    assert "goal B4, start" in out  # it went on and acted
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"A1": 0.5, "A2": 0.5}))
    code, out, err = run_khc("run", str(art), "--goal", "B4", "--belief", str(other))
    assert code == 1 and out == ""
    assert "cannot be reached from any state the start belief holds (A1, A2)" in err


def test_a_request_inside_one_part_runs_without_a_word(cut, run_khc) -> None:
    _, art = cut
    code, out, err = run_khc("run", str(art), "--start", "A1", "--goal", "A6")
    assert code == 0 and "reached the goal" in out and "warning" not in err


def test_plan_refuses_and_warns(cut) -> None:
    h, _ = cut
    with pytest.raises(UnreachableGoal, match="goal B4 cannot be reached from A1") as info:
        khc.plan(h, "B4", start="A1")
    assert info.value.exit_code == 1
    with pytest.warns(UserWarning, match="only 50% of the start belief"):
        khc.plan(h, "B4")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not khc.plan(h, "A6", start="A1").done


def test_one_way_parts_at_run_time() -> None:
    # a chain 0 -> 1 -> 2 (2 stays): 2 cannot get back to 0
    T = np.zeros((1, 3, 3))
    T[0, 0, 1] = T[0, 1, 2] = T[0, 2, 2] = 1.0
    model = from_dense(("X", "Y", "Z"), ("go",), ("o",), T, np.ones((1, 3, 1)),
                       np.zeros((1, 3, 3)), 0.95)
    assert request_reach(model, 2, start=0).share == 1.0
    with pytest.raises(UnreachableGoal, match="from its part of the world .1 states. to the "
                       "goal's .1 states.: the transitions between parts go one way only"):
        request_reach(model, 0, start=2)
    with pytest.raises(UnreachableGoal, match="from any other state"):
        request_reach(model, 0)
