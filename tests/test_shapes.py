"""Any hierarchy shape compiles and runs (issue 18, docs/hierarchy.md "Shapes"): levels of a
single node (one building, a room of one section, a section of one cell), chains of single
children, uneven fan-out (1 to 6 children), depth 1 to 6, goals anywhere, for HP, FP and TLP.

The worlds in tests/data/worlds/ are drawn by hand (each file's header has its map); the
``khc gen --buildings 1`` worlds are generated. Every request below must end at its goal: the
worlds' observations are sharp (sigma <= 0.4), so a failure is a bug, not noise.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import khc
from khc.check import check_file
from khc.gen import WorldSpec, generate, render
from khc.hierarchy import artefact
from khc.run.episodes import ShortestPaths
from khc.run.planners import PLANNERS, planner
from khc.run.policy import plan
from khc.run.runner import run_episode

ROOT = Path(__file__).resolve().parent.parent
WORLDS = ROOT / "tests" / "data" / "worlds"
#: world -> the SST's level sizes, root first
HAND = {
    "one_floor": [1, 1, 3, 6, 19],      # one Floor; WardB one section; SK2 one cell
    "depth1": [1, 1, 7],                # the cells straight under one root node
    "chain": [1, 1, 1, 1, 2, 3, 4, 7],  # six levels of abstract values, single children on top
    "fanout": [1, 2, 4, 7, 19],         # 1, 2, 3, 4, 5 and 6 children
}
FAST = dict(cache_dir=False, simulations=30)


def _compile(path: Path, tmp: Path):
    """Compile, write and load the artefact, as a user's ``khc compile`` and ``khc run`` do."""
    h = khc.compile_file(path, **FAST)
    out = tmp / f"{path.stem}.hpomdp"
    artefact.write(h, out, [str(path)])
    return khc.load(out)


@pytest.fixture(scope="module")
def hand(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("shapes")
    return {name: _compile(WORLDS / f"{name}.kh", tmp) for name in HAND}


def _requests(h, kind: str, *, uniform: bool = False, seed: int = 0):
    """One request to every goal (every cell: every building, room and section position),
    from the state farthest from it (a known start, or with ``uniform`` a uniform belief);
    the episodes that were not successful, with their reasons."""
    model = h.bottom.model
    paths = ShortestPaths(model)
    chosen = planner(kind, h, {})
    rng = np.random.default_rng(seed)
    failed = []
    for goal in range(model.n_states):
        d = paths.to(goal)
        start = int(np.argmax(np.where(np.isfinite(d), d, -1)))
        ep, _ = run_episode(h, goal, start, belief="uniform" if uniform else "known", rng=rng,
                            paths=paths, planner=chosen, cache={})
        if not ep.success:
            failed.append((model.states[start], model.states[goal], ep.failure, ep.detail))
    return failed


@pytest.mark.parametrize("name", sorted(HAND))
def test_hand_drawn_world_lints_clean_and_compiles(name, hand) -> None:
    assert check_file(WORLDS / f"{name}.kh").diagnostics == ()
    h = hand[name]
    assert [lvl.size for lvl in h.sst.levels] == HAND[name]
    # a level of one node has nothing to move between: no abstract actions there
    for d in range(1, h.sst.depth):
        if h.sst.levels[d].size == 1:
            assert not any(a.level == d for a in h.actions)


@pytest.mark.parametrize("kind", PLANNERS)
@pytest.mark.parametrize("name", sorted(HAND))
def test_requests_to_every_goal_succeed(name, kind, hand) -> None:
    assert _requests(hand[name], kind) == []


@pytest.mark.parametrize("name", sorted(HAND))
def test_requests_from_a_uniform_belief_succeed(name, hand) -> None:
    assert _requests(hand[name], "hp", uniform=True, seed=1) == []


def test_a_level_of_one_node_terminates_at_once(hand) -> None:
    """docs/hierarchy.md "Shapes": the local policy over a sibling group with nothing to move
    between has terminate only; it passes control down before any step."""
    h = hand["one_floor"]
    policies, _ = plan(h, "B5")
    assert [p.name for p in policies] == ["LP1:Floor", "LP2:WardB", "LP3:SB", "LP4:B5"]
    assert policies[0].local.model.actions == ("terminate",)
    run = khc.plan(h, "B5", start="A1")
    assert (run.trace[0].kind, run.trace[0].policy, run.trace[0].step) == \
        ("terminate", "LP1:Floor", 0)
    # the chain's single children: terminate (and help, below level 1) only, down to the halls
    policies, _ = plan(hand["chain"], "C5")
    assert [p.local.model.actions for p in policies[:3]] == \
        [("terminate",), ("terminate", "help"), ("terminate", "help")]


def test_tlp_with_one_building_is_one_flat_policy(hand) -> None:
    """docs/run.md "Planners": with one top-level node TLP has no legs, and its policy for
    the goal's building is over every cell (with help, which nothing outside makes useful)."""
    h = hand["one_floor"]
    chosen = planner("tlp", h, {})
    assert chosen.legs.legs == {}
    run = chosen(h, "K8", start=np.eye(19)[h.bottom.model.states.index("A1")])
    assert len(run.final.local.states) == 19 and run.final.local.help is not None


def test_one_floor_without_its_top_node(tmp_path) -> None:
    """The same floor with its rooms at the top (no Floor node) keeps working."""
    text = (WORLDS / "one_floor.kh").read_text(encoding="utf-8")
    text = text.replace("abstract Floor, ", "abstract ")
    text = re.sub(r",\s*\(WardA, Floor\), \(WardB, Floor\), \(Corridor, Floor\)", "", text)
    assert "Floor)" not in text
    path = tmp_path / "rooms_on_top.kh"
    path.write_text(text, encoding="utf-8")
    h = _compile(path, tmp_path)
    assert [lvl.size for lvl in h.sst.levels] == [1, 3, 6, 19]
    assert _requests(h, "hp") == [] and _requests(h, "tlp") == []


GENERATED = [
    pytest.param(WorldSpec(2, 1, 2, buildings=1), id="b1-rooms-of-one-section"),
    pytest.param(WorldSpec(1, 2, 1, buildings=1), id="b1-one-room-of-one-cell-sections"),
    pytest.param(WorldSpec((1, 2), (2, 1), (3, 1), buildings=1, seed=3), id="b1-rect"),
    pytest.param(WorldSpec(1, 1, 1, buildings=1), id="one-cell"),
    pytest.param(WorldSpec(1, 1, 2, buildings=3, seed=1), id="b3-one-room-each"),
]


@pytest.mark.parametrize("spec", GENERATED)
def test_generated_shapes_run_every_goal(spec, tmp_path) -> None:
    path = tmp_path / "w.kh"
    path.write_text(render(generate(spec)), encoding="utf-8")
    assert not any(d.is_error for d in check_file(path).diagnostics)
    h = _compile(path, tmp_path)
    for kind in PLANNERS:
        assert _requests(h, kind) == [], kind


def test_khc_gen_one_building_compiles_and_runs_in_every_room(run_khc, tmp_path) -> None:
    """The issue's reproduction, through the CLI: ``khc gen --buildings 1 --building 2 --room 2
    --section 2`` compiled and run; a goal in every room (its first and its last cell) from
    the world's first cell, with every planner."""
    world, art = tmp_path / "one.kh", tmp_path / "one.hpomdp"
    assert run_khc("gen", "--buildings", "1", "--building", "2", "--room", "2", "--section",
                   "2", "-o", str(world))[0] == 0
    code, _, err = run_khc("compile", str(world), "-o", str(art), "--no-cache",
                           "--simulations", "30")
    assert code == 0, err
    code, text, err = run_khc("run", str(art), "--goal", "C3", "--start", "C1")
    assert code == 0 and "reached the goal" in text, (text, err)
    h = khc.load(art)
    cells = h.sst.ancestor_map(2)                  # each cell's room
    goals = sorted({h.bottom.model.states[i] for r in range(h.sst.levels[2].size)
                    for i in np.flatnonzero(cells == r)[[0, -1]]})
    assert len(goals) == 8
    for kind in PLANNERS:
        for goal in goals:
            code, text, err = run_khc("run", str(art), "--goal", goal, "--start", "C1",
                                      "--planner", kind)
            assert code == 0 and "reached the goal" in text, (kind, goal, text, err)
