"""Split nodes (docs/hierarchy.md, "Split nodes"): a node of the state space tree whose states
cannot all reach each other without leaving it is planned as its parts, ``S2#1``, ``S2#2``,
``A-box#1``, … .

The splitting function by hand (one level, two levels, a node joined one way, a node of two
variables joined only through the other variable's value); the worlds that have such nodes
(split_section, paper12 drawn diagonally, a box carried nowhere at two depths) compile and
every request of theirs succeeds with HP, FP and TLP; a world without one gives the artefact it
gives with the KB's nodes as they are.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.sparse as sp

import khc
from khc.hierarchy import artefact
from khc.hierarchy import sst as sst_module
from khc.hierarchy.split import Splitting, node_keys, part_name, split_levels
from khc.run.episodes import ShortestPaths
from khc.run.planners import PLANNERS, planner
from khc.run.runner import run_episode

ROOT = Path(__file__).resolve().parent.parent
SPLIT = ROOT / "tests" / "kb" / "bad_ground" / "split_section.kh"
PAPER12 = ROOT / "examples" / "paper12.kh"
CARRY = ROOT / "examples" / "carry.kh"
#: paper12 with its first room's sections drawn diagonally: S1 = {C1, C4}, S2 = {C2, C3};
#: observations as sharp as tests/test_shapes.py's worlds (sigma <= 0.4), so that a failure
#: is a bug, not noise (at paper12's 0.5, FP ends 3 of the 132 requests one cell off)
DIAGONAL = PAPER12.read_text(encoding="utf-8").replace(
    "(C1, S1), (C2, S1), (C3, S2), (C4, S2)", "(C1, S1), (C4, S1), (C3, S2), (C2, S2)").replace(
    "sigma = 0.5", "sigma = 0.3")
#: a box that can be carried nowhere (tests/data/worlds/box_apart.kh): A-box's states are
#: joined only through A-nothing
BOX = ROOT / "tests" / "data" / "worlds" / "box_apart.kh"
#: the world as hypothesis drew it: each cell its own value under A4 (a level more); there
#: the requests to C3-box from C1 ended "bouncing" between LP2:A3-box and LP3:C3-box
BOX_DEEP = BOX.read_text(encoding="utf-8").replace("abstract A;", "abstract A1..A4;").replace(
    "{(C1, A), (C2, A), (C3, A)}", "{(C1, A1), (C2, A2), (C3, A3), (A1, A4), (A2, A4), (A3, A4)}")
FAST = dict(cache_dir=False, simulations=30)


def _graph(states: list[str], moves: str) -> sp.csr_matrix:
    """``"a-b c>d"``: a and b joined both ways, c leads to d one way."""
    at = {v: i for i, v in enumerate(states)}
    rows, cols = [], []
    for move in moves.split():
        if "-" in move:
            a, b = move.split("-")
            rows += [at[a], at[b]]
            cols += [at[b], at[a]]
        else:
            a, b = move.split(">")
            rows.append(at[a])
            cols.append(at[b])
    n = len(states)
    return sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))


def _bottom(values: dict[str, list[str]], states: list[tuple[str, ...]]) -> SimpleNamespace:
    """What :func:`node_keys` reads of a bottom POMDP: its variables, their values, and each
    state's value indices."""
    variables = tuple(values)
    sv = np.array([[values[v].index(x) for v, x in zip(variables, s)] for s in states])
    return SimpleNamespace(variables=variables, values=values, state_values=sv)


def _split(values: list[str], parent: dict[str, str], moves: str) -> Splitting:
    """A world of one variable: its states are its values."""
    keys = node_keys(_bottom({"loc": values}, [(v,) for v in values]), "loc", parent)
    return split_levels(keys, _graph(values, moves))


def _parts(found: Splitting, states: list[str]) -> dict[str, list[list[str]]]:
    return {s.node: [[states[v] for v in p] for p in s.parts] for s in found.splits}


def test_a_node_joined_only_through_another_is_split_into_its_parts() -> None:
    values = ["a", "b", "c"]
    parent = {"a": "N", "b": "N", "c": "M", "N": "P", "M": "P"}
    found = _split(values, parent, "a-c c-b")
    assert _parts(found, values) == {"N": [["a"], ["b"]]}
    assert [s.height for s in found.splits] == [1]
    assert found.keys == (["N#1", "N#2", "M"], ["P", "P", "P"])
    assert parent["a"] == "N"  # the KB's map is left as it was


def test_splits_at_two_levels_give_parts_of_whole_children() -> None:
    """Sections SA = {a1, a2} and SB = {b1, b2} are each joined only through x (room R2);
    room R1 = {SA, SB} falls into {a1, b1} and {a2, b2}: each a union of whole parts of the
    level below."""
    values = ["a1", "a2", "b1", "b2", "x"]
    parent = {"a1": "SA", "a2": "SA", "b1": "SB", "b2": "SB", "x": "SX",
              "SA": "R1", "SB": "R1", "SX": "R2", "R1": "W", "R2": "W"}
    found = _split(values, parent, "a1-b1 a2-b2 b1-x x-b2")
    assert _parts(found, values) == {"SA": [["a1"], ["a2"]], "SB": [["b1"], ["b2"]],
                                     "R1": [["a1", "b1"], ["a2", "b2"]]}
    assert [(s.node, s.height) for s in found.splits] == [("SA", 1), ("SB", 1), ("R1", 2)]
    assert found.keys == (["SA#1", "SA#2", "SB#1", "SB#2", "SX"],
                          ["R1#1", "R1#2", "R1#1", "R1#2", "R2"], ["W"] * 5)


def test_a_node_joined_one_way_inside_is_split() -> None:
    """a leads to b inside N, and b back to a only through c: the world is connected, N's
    values are not mutually reachable inside it."""
    values = ["a", "b", "c"]
    found = _split(values, {"a": "N", "b": "N", "c": "M"}, "a>b b>c c>a")
    assert _parts(found, values) == {"N": [["a"], ["b"]]}
    assert found.keys == (["N#1", "N#2", "M"],)


def test_parts_are_numbered_by_their_first_state() -> None:
    values = ["a", "b", "c", "d", "e"]
    parent = dict.fromkeys(["a", "b", "c", "d"], "N") | {"e": "M"}
    found = _split(values, parent, "b-d a-e e-b c-e")
    assert _parts(found, values) == {"N": [["a"], ["b", "d"], ["c"]]}
    assert part_name("N", 2) == "N#3" and found.keys[0][2] == "N#3"


def test_a_node_of_two_variables_joined_only_through_the_other_value_is_split() -> None:
    """Cells a, b under N (joined), c under M; with the box the robot cannot move, and picks
    it up at a and b only. The location values under N are joined, and N-nothing is whole;
    N-box's two states reach each other only by putting the box down (through N-nothing):
    N-box is split, N-nothing and M-nothing are not."""
    values = {"loc": ["a", "b", "c"], "load": ["nothing", "box"]}
    states = [("a", "nothing"), ("a", "box"), ("b", "nothing"), ("b", "box"), ("c", "nothing")]
    names = ["an", "ab", "bn", "bb", "cn"]  # a-nothing, a-box, ...
    keys = node_keys(_bottom(values, states), "loc", {"a": "N", "b": "N", "c": "M"})
    assert keys == [["N-nothing", "N-box", "N-nothing", "N-box", "M-nothing"]]
    found = split_levels(keys, _graph(names, "an-bn bn-cn an-ab bn-bb"))
    assert _parts(found, names) == {"N-box": [["ab"], ["bb"]]}
    assert [(s.name(0), s.height) for s in found.splits] == [("N-box#1", 1)]
    assert found.keys == (["N-nothing", "N-box#1", "N-nothing", "N-box#2", "M-nothing"],)
    # the value graph (every state holding a, whatever the box) joins a and b inside N
    assert split_levels(node_keys(_bottom({"loc": values["loc"]}, [("a",), ("b",), ("c",)]),
                                  "loc", {"a": "N", "b": "N", "c": "M"}),
                        _graph(values["loc"], "a-b b-c")).splits == ()


def test_a_connected_hierarchy_keeps_its_names_and_a_cycle_is_refused() -> None:
    values = ["a", "b"]
    bottom = _bottom({"loc": values}, [("a",), ("b",)])
    keys = node_keys(bottom, "loc", {"a": "N", "b": "N"})
    found = split_levels(keys, _graph(values, "a-b"))
    assert found.splits == () and found.keys[0] is keys[0]
    with pytest.raises(ValueError, match="cycle"):
        node_keys(bottom, "loc", {"a": "N", "b": "N", "N": "M", "M": "N"})


@pytest.fixture(scope="module")
def split_worlds(tmp_path_factory, compiled_artefact):
    diagonal = tmp_path_factory.mktemp("split") / "diagonal.kh"
    diagonal.write_text(DIAGONAL, encoding="utf-8")
    deep = diagonal.with_name("box_deep.kh")
    deep.write_text(BOX_DEEP, encoding="utf-8")
    return {"split_section": compiled_artefact(SPLIT)[0],
            "diagonal": compiled_artefact(diagonal)[0],
            "box": compiled_artefact(BOX)[0], "box_deep": compiled_artefact(deep)[0]}


def test_split_nodes_are_nodes_of_the_sst(split_worlds) -> None:
    names = [lv.names for lv in split_worlds["split_section"].sst.levels]
    assert names[1:3] == [("Ward",), ("S1", "S2#1", "S2#2")]
    sections = split_worlds["diagonal"].sst.levels[3].names
    assert set(sections) == {"S1#1", "S1#2", "S2#1", "S2#2", "S3", "S4", "S5", "S6"}
    rooms = split_worlds["diagonal"].sst.levels[2]
    r1 = rooms.names.index("R1")
    assert sorted(sections[i] for i in np.flatnonzero(split_worlds["diagonal"].sst.levels[3]
                                                       .parent == r1)) == \
        ["S1#1", "S1#2", "S2#1", "S2#2"]


def test_split_nodes_of_two_variables_are_nodes_of_the_sst(split_worlds) -> None:
    """The cells under A (A4) are joined, A-box's states only through A-nothing."""
    box = split_worlds["box"].sst
    assert [lv.names for lv in box.levels[:2]] == [("root",), ("A-nothing", "A-box#1",
                                                               "A-box#2")]
    assert [box.levels[1].names[p] for p in box.levels[2].parent] == \
        ["A-nothing", "A-box#1", "A-nothing", "A-nothing", "A-box#2"]
    assert box.levels[2].names == ("C1-nothing", "C1-box", "C2-nothing", "C3-nothing",
                                   "C3-box")
    deep = split_worlds["box_deep"].sst
    assert deep.levels[1].names == ("A4-nothing", "A4-box#1", "A4-box#2")
    assert [deep.levels[1].names[p] for p in deep.levels[2].parent] == \
        ["A4-nothing", "A4-box#1", "A4-nothing", "A4-nothing", "A4-box#2"]


@pytest.mark.parametrize("kind", PLANNERS)
@pytest.mark.parametrize("world", ["split_section", "diagonal", "box", "box_deep"])
def test_every_request_of_a_world_with_split_nodes_succeeds(split_worlds, world, kind) -> None:
    """Every (start, goal) pair, known start; before the splitting 5 of split_section's 20
    ended at the step bound or bouncing with HP (C4 -> C5 among them); before the splitting
    was done on the states, 5 of box's 20 ended at the step bound and 5 of box_deep's
    bouncing (C1-nothing -> C3-box among them, in both)."""
    h = split_worlds[world]
    model = h.bottom.model
    paths = ShortestPaths(model)
    chosen = planner(kind, h, {})
    failed = []
    for s in range(model.n_states):
        for g in range(model.n_states):
            if s != g:
                ep, _ = run_episode(h, g, s, planner=chosen, cache={}, paths=paths,
                                    rng=np.random.default_rng(s * model.n_states + g))
                if not ep.success:
                    failed.append((model.states[s], model.states[g], ep.failure))
    assert failed == []


def test_a_trace_names_the_parts(split_worlds) -> None:
    h = split_worlds["split_section"]
    ep, run = run_episode(h, h.bottom.model.states.index("C5"),
                          h.bottom.model.states.index("C4"))
    assert ep.success
    assert "LP2:S2#2" in {e.policy for e in run.trace}
    assert any(e.policy.startswith("S2#1_to_") for e in run.trace)


@pytest.mark.parametrize("world", [PAPER12, "2x2x2", CARRY])
def test_a_world_without_split_nodes_gives_the_same_artefact(world, tmp_path,
                                                             monkeypatch) -> None:
    """The artefact is the same with the splitting as with the KB's nodes used as they are
    (carry: two variables; its West-box is reached only through East, but it is one state)."""
    if world == "2x2x2":
        from khc.gen import PRESETS, WorldSpec, generate, render

        p = PRESETS["2x2x2"]
        world = tmp_path / "w222.kh"
        world.write_text(render(generate(WorldSpec(p.building, p.room, p.section,
                                                   buildings=p.buildings))), encoding="utf-8")
    outs = []
    for split in (True, False):
        if not split:
            monkeypatch.setattr(sst_module, "split_hierarchy",
                                lambda bottom, variable, parent: Splitting(
                                    (), tuple(node_keys(bottom, variable, parent))))
        out = tmp_path / f"{split}.hpomdp"
        artefact.write(khc.compile_file(world, **FAST), out, [str(world)])
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
