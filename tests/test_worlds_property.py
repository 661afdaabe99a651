"""Property-based tests over worlds nobody wrote by hand (issue 18, item 3).

``tests/worlds_strategy.py`` draws valid navigation worlds unlike ``khc gen``'s (irregular cell
sets, random walls, hierarchies of any shape, two-variable worlds with a box, worlds cut in
two). Every drawn world must lint with no error, compile, give the bottom POMDP the drawing
meant, and run every sampled request with no internal error, with HP, FP and TLP. The slice
here is seeded (``derandomize``): the same 80 worlds on every run, ~0.2 s each;
``bench/bench_worlds.py`` runs the long version and measures success. Worlds it found failing
are kept in ``tests/data/drawn/`` and run by :func:`test_drawn_regressions`.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings

from tests.worlds_strategy import MAX_ABSTRACT_LEVELS, MAX_CELLS, MAX_FAN_OUT, MOVES, \
    DrawnWorld, RandomDraw, draw_world, render, split_nodes, try_world, worlds

ROOT = Path(__file__).resolve().parent.parent
DRAWN = ROOT / "tests" / "data" / "drawn"

#: the default run's slice: fixed examples, no database, no deadline (a compile is ~1 s)
SLICE = settings(max_examples=80, derandomize=True, deadline=None, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
                 print_blob=True)


def _report(out) -> str:
    return f"{out.world.describe()}\n{render(out.world)}\n" + "\n".join(
        out.problems + out.errors)


@SLICE
@given(worlds(requests=2))
def test_every_drawn_world_lints_compiles_and_runs(world: DrawnWorld) -> None:
    out = try_world(world, episodes=1, planners=("hp", "fp", "tlp"), simulations=30)
    assert out.ok, _report(out)
    assert out.connected != world.cut, _report(out)
    assert out.refused >= world.cut  # a cut world's first request crosses the cut
    assert out.episodes + out.refused == len(world.requests)
    assert {kind: ran for kind, (_, ran) in out.planners.items()} == (
        {kind: out.episodes for kind in ("hp", "fp", "tlp")} if out.episodes else {})


# ---- the strategy draws what it says ---------------------------------------------------------
def _tree(world: DrawnWorld) -> tuple[dict[str, str], dict[str, list[str]]]:
    parent = dict(world.is_in)
    children: dict[str, list[str]] = {}
    for c, p in world.is_in:
        children.setdefault(p, []).append(c)
    return parent, children


def _depth(parent: dict[str, str], node: str) -> int:
    d = 0
    while node in parent:
        node, d = parent[node], d + 1
    return d


def _check_shape(world: DrawnWorld) -> None:
    """The invariants of a drawn world, without compiling it."""
    assert 2 <= len(world.cells) <= MAX_CELLS
    at = dict(zip(world.cells, world.coords))
    assert len(set(world.coords)) == len(world.cells)
    for upper, lower in world.is_above:
        assert (at[upper][0], at[upper][1] + 1) == at[lower]
    for right, left in world.is_at_right:
        assert (at[left][0] + 1, at[left][1]) == at[right]
    # connected through the open pairs
    seen, todo = {world.cells[0]}, [world.cells[0]]
    while todo:
        c = todo.pop()
        for m in MOVES:
            n = world.neighbour(c, m)
            if n and n not in seen:
                seen.add(n)
                todo.append(n)
    assert (seen == set(world.cells)) != world.cut
    # a tree over every cell, the cells at one depth, 1..MAX_FAN_OUT children per node
    parent, children = _tree(world)
    tops = {a for a in world.abstract if a not in parent}
    assert tops and set(parent) == set(world.cells) | (set(world.abstract) - tops)
    assert {_depth(parent, c) for c in world.cells} == {world.levels}
    assert all(1 <= len(v) <= MAX_FAN_OUT for v in children.values())
    assert set(children) == set(world.abstract)
    assert sorted(world.declared) == sorted(world.cells)
    if world.load:
        assert set(world.load.pick_cells) <= set(world.cells) - set(world.load.no_box)
    assert {g for g, _, _ in world.requests} | {s for _, s, _ in world.requests} <= \
        set(world.states)


def test_the_strategy_covers_the_shapes_it_promises() -> None:
    """Over 300 seeds every cell style, every number of abstract levels, one top node, a node
    of one child (a room of one section, a section of one cell), fan-out 6, chains of single
    children, walls, shuffled value lists, two-variable worlds, worlds cut in two, worlds with
    their own basic module and split groups all occur, and every world keeps the
    invariants."""
    seen: dict[str, set] = {k: set() for k in ("style", "levels", "flags")}
    for k in range(300):
        w = draw_world(RandomDraw(k), f"w{k}")
        _check_shape(w)
        parent, children = _tree(w)
        tops = [a for a in w.abstract if a not in parent]
        seen["style"].add(w.style)
        seen["levels"].add(w.levels)
        flags = seen["flags"]
        if len(tops) == 1:
            flags.add("one top node")
        if any(len(v) == 1 and v[0] in w.cells for v in children.values()):
            flags.add("a section of one cell")
        if any(len(v) == 1 and v[0] in w.abstract for v in children.values()):
            flags.add("a node of one abstract child")
        if any(len(v) == MAX_FAN_OUT for v in children.values()):
            flags.add("fan-out 6")
        chain = [c for c in w.cells if all(len(children[p]) == 1 for p in _ancestors(parent, c))]
        if chain and w.levels >= 2:
            flags.add("a chain of single children")
        grid = {(a, b) for a in w.coords for b in w.coords
                if abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1}
        if len(w.is_above) + len(w.is_at_right) < len(grid) // 2:
            flags.add("walls")
        if w.declared != w.cells:
            flags.add("shuffled values")
        if w.load:
            flags.add("two variables")
            if w.load.no_box:
                flags.add("never")
            if w.load.blocked:
                flags.add("narrow doorways")
        if any(b == "uniform" for _, _, b in w.requests):
            flags.add("uniform belief")
        if w.cut:
            flags.add("cut in two")
        if w.seen is not None:
            flags.add("own module")
        if split_nodes(w) and not w.cut:
            flags.add("split group")
    assert seen["style"] == {"blob", "corridor", "L", "ring", "holes"}
    assert seen["levels"] == set(range(1, MAX_ABSTRACT_LEVELS + 1))
    assert seen["flags"] == {
        "one top node", "a section of one cell", "a node of one abstract child", "fan-out 6",
        "a chain of single children", "walls", "shuffled values", "two variables", "never",
        "narrow doorways", "uniform belief", "cut in two",
        "own module", "split group"}


def _ancestors(parent: dict[str, str], node: str) -> list[str]:
    out = []
    while node in parent:
        node = parent[node]
        out.append(node)
    return out


def test_sigma_and_p_move_span_their_ranges() -> None:
    ws = [draw_world(RandomDraw(k), "w") for k in range(300)]
    sigmas, moves = [w.sigma for w in ws], [w.p_move for w in ws]
    assert 0.1 <= min(sigmas) < 0.2 and 0.9 < max(sigmas) <= 1.0
    assert 0.6 <= min(moves) < 0.65 and max(moves) == 1.0


def test_the_same_seed_draws_the_same_world() -> None:
    assert render(draw_world(RandomDraw(7), "w")) == render(draw_world(RandomDraw(7), "w"))
    assert render(draw_world(RandomDraw(7), "w")) != render(draw_world(RandomDraw(8), "w"))


def test_a_broken_world_is_reported_not_passed(tmp_path, monkeypatch) -> None:
    """The property can fail: a lint error, a model unlike the drawing and a run that raises
    are each reported, never passed."""
    from dataclasses import replace

    w = draw_world(RandomDraw(6), "w", cut=0, own=0)
    out = try_world(replace(w, sigma=0.0), folder=tmp_path, simulations=5)
    assert out.problems and out.problems[0].startswith("lint: KH123")
    out = try_world(replace(w, requests=(("C99", w.cells[0], "known"),)), folder=tmp_path,
                    simulations=5)
    assert out.errors and "C99" in out.errors[0]
    monkeypatch.setattr(DrawnWorld, "moves", lambda self: set())
    out = try_world(replace(w, requests=()), folder=tmp_path, simulations=5)
    assert out.problems and out.problems[0].startswith("one-step moves differ")


# ---- regressions: worlds the bench found failing ----------------------------------------------
REQUEST = re.compile(r"^% request: (\S+) (\S+) (known|uniform)$", re.M)


def _regression_files() -> list[Path]:
    return sorted(DRAWN.glob("*.kh")) if DRAWN.is_dir() else []


@pytest.mark.parametrize("path", _regression_files(), ids=lambda p: p.stem)
def test_drawn_regressions(path: Path) -> None:
    """Each file is a world the bench found failing, minimised by hand; its header lists the
    requests that failed (``% request: GOAL START BELIEF``)."""
    import numpy as np

    import khc
    from khc.pipeline import lint_file
    from khc.run.runner import run_episode

    assert not [d for d in lint_file(path) if d.is_error]
    h = khc.compile_file(path, cache_dir=False)
    states = h.bottom.model.states
    requests = REQUEST.findall(path.read_text(encoding="utf-8"))
    assert requests, f"{path.name} lists no '% request:' line"
    rng = np.random.default_rng(0)
    for goal, start, belief in requests:
        ep, _ = run_episode(h, states.index(goal), states.index(start), belief=belief, rng=rng)
        assert ep.final in range(len(states))


#: Requests on kept worlds that failed without an internal error: each must succeed in at
#: least 90 % of 20 episodes. Those still open, for reasons outside this test's scope (the
#: run's arrival rule), carry the reason and are marked xfail (strict) until they do. The
#: file's header says why each failed.
REQUESTS = [
    # ended at the step bound in 19 of 20 episodes (the file's header) until abstract actions
    # valued a slip out of their area as a late arrival (docs/hierarchy.md, thirteenth
    # session): 18-19 of 20 over three seeds since, 1-2 of 20 with --slip-delay paper
    ("box_corridor_arrival", "C2-nothing", "C1-nothing", "known", None),
    # fixed by planning a split node of the state space tree as its parts (docs/hierarchy.md)
    ("box_split_siblings", "C3-box", "C1-nothing", "known", None),
    ("box_split_siblings", "C3-box", "C1-nothing", "uniform", None),
    # bounced (a split node's policy terminated where the level below asked for help) until
    # the compile keyed local POMDPs alone in their signature in their own numbering: their
    # policies changed, and it now succeeds in 59 of 60 episodes over three seeds. The cause
    # is not fixed by design (issue 21): kept as a regression that must succeed
    ("box_uniform_bounce", "C1-box", "C4-box", "uniform", None),
]


@pytest.mark.parametrize("name, goal, start, belief", [
    pytest.param(n, g, s, b, id=f"{n}-{g}-{b}",
                 marks=[pytest.mark.xfail(strict=True, reason=why)] if why else [])
    for n, g, s, b, why in REQUESTS])
def test_drawn_requests_succeed(name: str, goal: str, start: str, belief: str) -> None:
    import numpy as np

    import khc
    from khc.run.runner import run_episode

    h = khc.compile_file(DRAWN / f"{name}.kh", cache_dir=False)
    states = h.bottom.model.states
    rng = np.random.default_rng(0)
    cache: dict = {}
    wins = sum(run_episode(h, states.index(goal), states.index(start), belief=belief, rng=rng,
                           cache=cache)[0].success for _ in range(20))
    assert wins >= 18
