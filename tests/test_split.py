"""Split nodes (docs/hierarchy.md, "Split nodes"): an abstract value whose values cannot all
reach each other without leaving it is planned as its parts, ``S2#1``, ``S2#2``, … .

The splitting function by hand (one level, two levels, a node joined one way, values no state
holds); the two worlds that have such nodes compile and every request of theirs succeeds with
HP, FP and TLP; a world without one gives the artefact it gave before the splitting existed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

import khc
from khc.hierarchy import artefact
from khc.hierarchy import sst as sst_module
from khc.hierarchy.split import Splitting, part_name, split_nodes
from khc.run.episodes import ShortestPaths
from khc.run.planners import PLANNERS, planner
from khc.run.runner import run_episode

ROOT = Path(__file__).resolve().parent.parent
SPLIT = ROOT / "tests" / "kb" / "bad_ground" / "split_section.kh"
PAPER12 = ROOT / "examples" / "paper12.kh"
#: paper12 with its first room's sections drawn diagonally: S1 = {C1, C4}, S2 = {C2, C3};
#: observations as sharp as tests/test_shapes.py's worlds (sigma <= 0.4), so that a failure
#: is a bug, not noise (at paper12's 0.5, FP ends 3 of the 132 requests one cell off)
DIAGONAL = PAPER12.read_text(encoding="utf-8").replace(
    "(C1, S1), (C2, S1), (C3, S2), (C4, S2)", "(C1, S1), (C4, S1), (C3, S2), (C2, S2)").replace(
    "sigma = 0.5", "sigma = 0.3")
FAST = dict(cache_dir=False, simulations=30)


def _graph(values: list[str], moves: str) -> sp.csr_matrix:
    """``"a-b c>d"``: a and b joined both ways, c leads to d one way."""
    at = {v: i for i, v in enumerate(values)}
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
    n = len(values)
    return sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))


def _parts(found: Splitting, values: list[str]) -> dict[str, list[list[str]]]:
    return {s.node: [[values[v] for v in p] for p in s.parts] for s in found.splits}


def test_a_node_joined_only_through_another_is_split_into_its_parts() -> None:
    values = ["a", "b", "c"]
    parent = {"a": "N", "b": "N", "c": "M", "N": "P", "M": "P"}
    found = split_nodes(values, parent, _graph(values, "a-c c-b"))
    assert _parts(found, values) == {"N": [["a"], ["b"]]}
    assert [s.height for s in found.splits] == [1]
    assert found.parent == {"a": "N#1", "b": "N#2", "c": "M", "N#1": "P", "N#2": "P",
                            "M": "P"}
    assert parent["a"] == "N"  # the KB's map is left as it was


def test_splits_at_two_levels_give_parts_of_whole_children() -> None:
    """Sections SA = {a1, a2} and SB = {b1, b2} are each joined only through x (room R2);
    room R1 = {SA, SB} falls into {a1, b1} and {a2, b2}: each a union of whole parts of the
    level below."""
    values = ["a1", "a2", "b1", "b2", "x"]
    parent = {"a1": "SA", "a2": "SA", "b1": "SB", "b2": "SB", "x": "SX",
              "SA": "R1", "SB": "R1", "SX": "R2", "R1": "W", "R2": "W"}
    found = split_nodes(values, parent, _graph(values, "a1-b1 a2-b2 b1-x x-b2"))
    assert _parts(found, values) == {"SA": [["a1"], ["a2"]], "SB": [["b1"], ["b2"]],
                                     "R1": [["a1", "b1"], ["a2", "b2"]]}
    assert [(s.node, s.height) for s in found.splits] == [("SA", 1), ("SB", 1), ("R1", 2)]
    assert found.parent == {
        "a1": "SA#1", "a2": "SA#2", "b1": "SB#1", "b2": "SB#2", "x": "SX",
        "SA#1": "R1#1", "SB#1": "R1#1", "SA#2": "R1#2", "SB#2": "R1#2", "SX": "R2",
        "R1#1": "W", "R1#2": "W", "R2": "W"}


def test_a_node_joined_one_way_inside_is_split() -> None:
    """a leads to b inside N, and b back to a only through c: the world is connected, N's
    values are not mutually reachable inside it."""
    values = ["a", "b", "c"]
    parent = {"a": "N", "b": "N", "c": "M"}
    found = split_nodes(values, parent, _graph(values, "a>b b>c c>a"))
    assert _parts(found, values) == {"N": [["a"], ["b"]]}
    assert found.parent == {"a": "N#1", "b": "N#2", "c": "M"}


def test_parts_are_numbered_by_their_first_value() -> None:
    values = ["a", "b", "c", "d", "e"]
    parent = dict.fromkeys(["a", "b", "c", "d"], "N") | {"e": "M"}
    found = split_nodes(values, parent, _graph(values, "b-d a-e e-b c-e"))
    assert _parts(found, values) == {"N": [["a"], ["b", "d"], ["c"]]}
    assert part_name("N", 2) == "N#3" and found.parent["c"] == "N#3"


def test_values_no_state_holds_split_nothing_and_go_to_part_one() -> None:
    values = ["a", "b", "z", "c"]
    parent = {"a": "N", "b": "N", "z": "N", "c": "M"}
    present = np.array([True, True, False, True])
    whole = split_nodes(values, parent, _graph(values, "a-b b-c"), present)
    assert whole.splits == () and whole.parent is parent
    found = split_nodes(values, parent, _graph(values, "a-c c-b"), present)
    assert _parts(found, values) == {"N": [["a"], ["b"]]}
    assert found.parent["z"] == "N#1"


def test_a_connected_hierarchy_is_its_own_map_and_a_cycle_is_refused() -> None:
    values = ["a", "b"]
    parent = {"a": "N", "b": "N"}
    found = split_nodes(values, parent, _graph(values, "a-b"))
    assert found.splits == () and found.parent is parent
    with pytest.raises(ValueError, match="cycle"):
        split_nodes(values, {"a": "N", "b": "N", "N": "M", "M": "N"}, _graph(values, "a-b"))


@pytest.fixture(scope="module")
def split_worlds(tmp_path_factory, compiled_artefact):
    diagonal = tmp_path_factory.mktemp("split") / "diagonal.kh"
    diagonal.write_text(DIAGONAL, encoding="utf-8")
    return {"split_section": compiled_artefact(SPLIT)[0],
            "diagonal": compiled_artefact(diagonal)[0]}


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


@pytest.mark.parametrize("kind", PLANNERS)
@pytest.mark.parametrize("world", ["split_section", "diagonal"])
def test_every_request_of_a_world_with_split_nodes_succeeds(split_worlds, world, kind) -> None:
    """Every (start, goal) pair, known start; before the splitting 5 of split_section's 20
    ended at the step bound or bouncing with HP (C4 -> C5 among them)."""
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


@pytest.mark.parametrize("world", [PAPER12, "2x2x2"])
def test_a_world_without_split_nodes_gives_the_same_artefact(world, tmp_path,
                                                             monkeypatch) -> None:
    """The artefact is the same with the splitting as with the KB's map used as it is."""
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
                                lambda bottom, variable, parent: Splitting((), parent))
        out = tmp_path / f"{split}.hpomdp"
        artefact.write(khc.compile_file(world, **FAST), out, [str(world)])
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
