"""``khc show`` (docs/show.md): the layout of a world (a grid from its pairs, KH806 where they
cannot lie on one, the graph form), the trace reader and the beliefs it replays, and the
pictures, checked on the SVG's structure (ids, classes, titles), never on pixels."""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from khc.show.layout import GridPair, layout, load_world
from khc.show.trace import TraceError, check_replay, parse_trace, read_trace, replay_beliefs
from tests.kbcorpus import expectations, show_files

ROOT = Path(__file__).resolve().parent.parent
PAPER12 = ROOT / "examples" / "paper12.kh"
CARRY = ROOT / "examples" / "carry.kh"
SVG = "{http://www.w3.org/2000/svg}"

pytest.importorskip("matplotlib")
pytest.importorskip("networkx")

#: Two rooms joined by a corridor K1 K2 K3, its pair (K3, K2) missing: the world falls in two.
#:
#:     L1 L2 K1 K2 K3 R1 R2
#:     L3 L4          R3 R4
CUT = """world corridor_cut;

import navigation(sigma = 0.5);

values cell = {L1..L4, K1..K3, R1..R4};
abstract West, East;

pairs is_above = {(L1, L3), (L2, L4), (R1, R3), (R2, R4)};
pairs is_at_right = {(L2, L1), (L4, L3), (K1, L2), (K2, K1), (R1, K3), (R2, R1), (R4, R3)};

pairs is_in = {(L1, West), (L2, West), (L3, West), (L4, West), (K1, West), (K2, West),
               (K3, East), (R1, East), (R2, East), (R3, East), (R4, East)};
"""
WEST = {"L1", "L2", "L3", "L4", "K1", "K2"}
EAST = {"K3", "R1", "R2", "R3", "R4"}


@pytest.fixture(scope="module")
def cut_world(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cut") / "corridor_cut.kh"
    path.write_text(CUT, encoding="utf-8")
    return path


def _svg(path: Path) -> ET.Element:
    return ET.fromstring(path.read_bytes())


def _by_id(root: ET.Element) -> dict[str, ET.Element]:
    return {el.get("id"): el for el in root.iter() if el.get("id")}


def _title(el: ET.Element) -> str | None:
    t = el.find(f"{SVG}title")
    return t.text if t is not None else None


def test_the_foundation_modules_import_no_plotting() -> None:
    """khc.show.layout and khc.show.trace (and khc.cli.show, which khc's parser imports when
    the command line names it) import neither matplotlib nor networkx, nor numpy."""
    import subprocess
    import sys

    code = ("import sys, khc.show.layout, khc.show.trace, khc.cli.show\n"
            "print(sorted(m for m in ('matplotlib', 'networkx', 'numpy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True, timeout=120).stdout
    assert out.strip() == "[]"


# ------------------------------------------------------------------------------ the layout
def test_paper12_positions_are_its_comments_grid() -> None:
    """The grid the pairs give is the one paper12's header draws (row 1 at the top)."""
    rows = [re.findall(r"C\d+", line) for line in PAPER12.read_text().splitlines()
            if line.startswith("%     C")]
    assert len(rows) == 2 and all(len(r) == 6 for r in rows)
    lay = layout(PAPER12)
    assert lay.kind == "grid" and not lay.diagnostics and not lay.walls
    for r, names in enumerate(rows):
        for c, name in enumerate(names):
            assert (lay.cell(name).x, lay.cell(name).y) == (c, r), name
    assert lay.cell("C12").path == ("C12", "S6", "R3", "B2")
    assert lay.cell("C3").path[1] == "S2"
    assert not any(c.cut for c in lay.cells)
    assert {g.name for g in lay.groups if g.level == 1} == {"B1", "B2"}
    assert lay.level_names(2) == tuple("R1 R1 R1 R1 R2 R2 R2 R2 R3 R3 R3 R3".split())


def test_a_compiled_world_is_embedded_from_its_moves(compiled_artefact) -> None:
    """A .hpomdp keeps no pairs: its up/down/left/right moves give the same grid."""
    _, path = compiled_artefact(PAPER12)
    from_kh, from_hpomdp = layout(PAPER12), layout(path)
    assert from_hpomdp.kind == "grid" and from_hpomdp.grid_source.startswith("actions")
    assert [(c.name, c.x, c.y, c.path) for c in from_hpomdp.cells] == \
        [(c.name, c.x, c.y, c.path) for c in from_kh.cells]


def test_a_missing_inner_pair_is_a_wall(tmp_path) -> None:
    """paper12 without (C5, C2): C2 and C5 stay placed (through C4 and C7), a wall between."""
    text = PAPER12.read_text().replace("(C5, C2), ", "")
    world = tmp_path / "walled.kh"
    world.write_text(text)
    lay = layout(world)
    assert lay.kind == "grid"
    assert lay.walls == ((lay.index("C2"), lay.index("C5")),)
    assert (lay.cell("C5").x, lay.cell("C5").y) == (2, 0)


def test_a_forbidden_move_is_a_wall() -> None:
    """cut_doorway_closed.kh: the pair (A3, B3) places B3 below A3, but executability
    conditions close the doorway both ways: a wall there too, and the south corridor cut."""
    lay = layout(ROOT / "tests" / "kb" / "bad_ground" / "cut_doorway_closed.kh")
    a3, b3 = lay.index("A3"), lay.index("B3")
    assert (lay.cell("B3").x, lay.cell("B3").y) == (lay.cell("A3").x, lay.cell("A3").y + 1)
    assert (min(a3, b3), max(a3, b3)) in lay.edges and (a3, b3) in lay.walls
    assert {c.name for c in lay.cells if c.cut} == {f"B{i}" for i in range(1, 7)}


def test_the_cut_part_is_marked(cut_world) -> None:
    lay = layout(cut_world)
    assert lay.kind == "grid"
    marked = {c.name for c in lay.cells if c.unreachable and c.no_way_out}
    assert marked == EAST
    assert not any(lay.cell(n).cut for n in WEST)
    # the two halves, which no pair joins, stand side by side
    assert max(lay.cell(n).x for n in WEST) < min(lay.cell(n).x for n in EAST)


def test_non_grid_pairs_give_a_located_diagnostic() -> None:
    """Each file of tests/kb/show gives exactly the KH806 its comments expect (and lints
    clean: khc show reports it, not khc lint)."""
    from khc.pipeline import lint_file

    files = show_files(ROOT)
    assert files
    for path in files:
        assert not lint_file(path), path
        lay = layout(path)
        got = {(d.span.line, d.span.column, d.code) for d in lay.diagnostics}
        assert got == expectations(path), path
        assert lay.kind == "graph"
        d = lay.diagnostics[0]
        assert "is_above(C, A)" in d.message and d.notes[0].span.line == d.span.line - 1


@pytest.mark.parametrize("pairs,culprit", [
    # A above B, then B above A
    ([("is_above", "A", "B", (0, -1)), ("is_above", "B", "A", (0, -1))], 1),
    # a square whose fourth side does not close: D right of C, C below A, B right of A, but
    # D above B
    ([("is_at_right", "B", "A", (1, 0)), ("is_above", "A", "C", (0, -1)),
      ("is_at_right", "D", "C", (1, 0)), ("is_above", "D", "B", (0, -1))], 3),
    # two cells on one place: B and C both right of A
    ([("is_at_right", "B", "A", (1, 0)), ("is_at_right", "C", "A", (1, 0))], 1),
])
def test_the_first_contradicting_pair_is_blamed(pairs, culprit, tmp_path) -> None:
    """The embedding on hand-made pair lists (no world file needed): the pair reported is the
    first one that contradicts those before it, at its span."""
    from dataclasses import replace

    from khc.diagnostics import Span

    world = load_world(ROOT / "tests" / "kb" / "show" / "non_grid_pairs.kh")
    names = ["A", "B", "C", "D"]
    spans = [Span("w.kh", i + 1, 1, i + 1, 5) for i in range(len(pairs))]
    model = _named_model(world.model, names)
    made = tuple(GridPair(r, names.index(a), names.index(b), off, spans[i])
                 for i, (r, a, b, off) in enumerate(pairs))
    from khc.show.layout import embed

    emb = embed(replace(world, pairs=made, bottom=replace(world.bottom, model=model)))
    assert emb.positions is None
    assert emb.diagnostics[0].span == spans[culprit]
    assert emb.diagnostics[0].code == "KH806"


def _named_model(model, names):
    """A stand-in bottom POMDP with four states named ``names`` (only its names and sizes
    are read by the embedding)."""
    from types import SimpleNamespace

    return SimpleNamespace(states=tuple(names), n_states=len(names))


def test_carry_is_drawn_as_a_graph() -> None:
    lay = layout(CARRY)
    assert lay.kind == "graph" and lay.grid_source is None and not lay.walls
    assert lay.names == ("C1-nothing", "C2-nothing", "C2-box", "C3-nothing", "C3-box")
    edges = dict(zip(((lay.cells[a].name, lay.cells[b].name) for a, b in lay.edges),
                     lay.edge_actions))
    assert edges[("C1-nothing", "C2-nothing")] == "right"
    assert edges[("C3-nothing", "C3-box")] == "pick"
    assert ("C2-box", "C1-nothing") not in edges          # the doorway is too narrow
    assert {g.name for g in lay.groups} == {"West-nothing", "West-box", "East-nothing",
                                            "East-box"}
    # the same world, the same picture
    assert [(c.x, c.y) for c in layout(CARRY).cells] == [(c.x, c.y) for c in lay.cells]
    json.dumps(lay.as_dict())


# ------------------------------------------------------------------------------ the trace
def test_bad_trace_lines_are_located() -> None:
    good = ('{"episode": 0, "step": 1, "action": "right", "observation": "C2", "state": "C2", '
            '"control": ["LP4:C2"], "most_likely": {"1": "B1", "2": "R1", "3": "S1", '
            '"4": "C2"}}')
    cases = {
        "not json": (["{", good], 1, "not JSON"),
        "array": ([good, "[1, 2]"], 2, "JSON object"),
        "no action": ([good.replace('"action": "right", ', "")], 1, "'action'"),
        "bad step": ([good, good], 2, "step 1 where step 2 was due"),
        "number": ([good.replace('"C2", "state"', '7, "state"')], 1, "'observation'"),
        "levels": ([good.replace('"3": "S1", ', "")], 1, "every level"),
        "outcome": ([good, '{"episode": 0, "outcome": "maybe", "steps": 1}'], 2, "'outcome'"),
        "after": ([good, '{"episode": 0, "outcome": "success", "steps": 1, "start": "C1", '
                   '"goal": "C2", "final": "C2", "failure": null, "detail": null}', good], 3,
                  "after its outcome"),
    }
    for name, (lines, line, words) in cases.items():
        with pytest.raises(TraceError) as err:
            parse_trace(lines, "t.jsonl")
        assert str(err.value).startswith(f"t.jsonl:{line}: "), name
        assert words in str(err.value), name
    with pytest.raises(TraceError, match="no lines"):
        parse_trace(["", "  "], "t.jsonl")


@pytest.fixture(scope="module")
def p12_run(compiled_artefact, tmp_path_factory):
    """A real short run of paper12 with ``khc run --trace`` (in-process)."""
    from khc.cli.main import main

    _, artefact = compiled_artefact(PAPER12)
    trace = tmp_path_factory.mktemp("trace") / "run.jsonl"
    code = main(["run", str(artefact), "--goal", "C12", "--start", "C1", "--seed", "1",
                 "--trace", str(trace), "--format", "json"])
    assert code == 0
    return artefact, trace


def test_the_replayed_beliefs_are_the_runs(p12_run) -> None:
    """Replaying the actions and observations gives, at every step, the most likely node of
    every level the run recorded."""
    artefact, trace_path = p12_run
    trace = read_trace(trace_path)
    ep = trace.episode(0)
    assert ep.outcome.outcome == "success" and ep.start == "C1" and ep.goal == "C12"
    assert [s.step for s in ep.steps] == list(range(1, len(ep.steps) + 1))
    for world in (load_world(artefact), load_world(PAPER12)):
        b = replay_beliefs(world.model, ep)
        assert b.shape == (len(ep.steps) + 1, 12)
        assert np.allclose(b.sum(axis=1), 1.0) and b[0, world.model.states.index("C1")] == 1
        check_replay(world.sst, ep, b)
        assert world.model.states[int(np.argmax(b[-1]))] == ep.steps[-1].cell
    assert ep.control_changes(), "control passes between policies on the way to C12"


def test_a_trace_of_another_world_is_refused(p12_run) -> None:
    _, trace_path = p12_run
    ep = read_trace(trace_path).episode(0)
    world = load_world(CARRY)
    with pytest.raises(TraceError, match="not one of the world's"):
        replay_beliefs(world.model, ep, path=str(trace_path))


# ------------------------------------------------------------------------------ pictures
def test_the_cut_part_is_marked_in_the_svg(cut_world, tmp_path, run_khc) -> None:
    out = tmp_path / "cut.svg"
    code, _, err = run_khc("show", str(cut_world), "-o", str(out))
    assert code == 0
    assert "KH804" in err                       # the world's own warning, located
    ids = _by_id(_svg(out))
    for name in WEST | EAST:
        cell = ids[f"cell-{name}"]
        classes = cell.get("class").split()
        assert "cell" in classes
        assert ("unreachable" in classes) == (name in EAST), name
        assert ("no-way-out" in classes) == (name in EAST), name
        assert (f"cut-{name}" in ids) == (name in EAST), name
        assert _title(cell).startswith(name + " › ")
    assert "unreachable" in _title(ids["cell-R1"])
    assert _title(ids["cell-L1"]) == "L1 › West"


def test_the_map_of_paper12(tmp_path, run_khc) -> None:
    out = tmp_path / "p12.svg"
    code, _, err = run_khc("show", str(PAPER12), "-o", str(out))
    assert code == 0 and "wrote" in err
    ids = _by_id(_svg(out))
    assert {f"cell-C{i}" for i in range(1, 13)} <= set(ids)
    assert _title(ids["cell-C12"]) == "C12 › S6 › R3 › B2"
    assert {"level-1", "level-2", "level-3"} <= set(ids)
    assert "walls" not in ids and not any(k.startswith("cut-") for k in ids)
    png = tmp_path / "p12.png"
    assert run_khc("show", str(PAPER12), "-o", str(png))[0] == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_same_world_gives_the_same_svg_bytes(tmp_path, run_khc) -> None:
    """matplotlib salts an SVG's clip-path ids at random unless told; khc fixes the salt, so
    a committed picture changes only when the world or the drawing does."""
    first, second = tmp_path / "a.svg", tmp_path / "b.svg"
    assert run_khc("show", str(PAPER12), "-o", str(first))[0] == 0
    assert run_khc("show", str(PAPER12), "-o", str(second))[0] == 0
    assert "clip-path" in first.read_text(encoding="utf-8")
    assert first.read_bytes() == second.read_bytes()


def test_the_graph_of_carry(tmp_path, run_khc) -> None:
    out = tmp_path / "carry.svg"
    assert run_khc("show", str(CARRY), "-o", str(out))[0] == 0
    ids = _by_id(_svg(out))
    assert {"cell-C1-nothing", "cell-C3-box", "group-West-nothing"} <= set(ids)
    assert _title(ids["cell-C2-box"]) == "C2-box › West-box"
    assert any(k.startswith("edge-") for k in ids)


def test_a_run_drawn(p12_run, tmp_path, run_khc) -> None:
    artefact, trace = p12_run
    out = tmp_path / "run.svg"
    code, _, err = run_khc("show", str(artefact), "--trace", str(trace), "--steps", "0,3",
                           "-o", str(out))
    assert code == 0, err
    ids = _by_id(_svg(out))
    assert {"true-path", "likely-path", "start", "goal"} <= set(ids)
    ep = read_trace(trace).episode(0)
    assert {f"control-{ep.steps[i].step}" for i in ep.control_changes()} <= set(ids)
    # the heat maps of steps 0 and 3 only, each cell with its belief as its tooltip
    assert _title(ids["belief-0-cell-C1"]) == "C1: belief 1.000 at step 0"
    assert "belief-3-cell-C12" in ids and not any(k.startswith("belief-6-") for k in ids)


@pytest.mark.parametrize("argv,code,words", [
    (["-o", "x.gif"], 2, "suffix"),
    (["-o", "x.html"], 2, "the HTML viewer steps through a run: give --trace"),
    (["-o", "x.svg", "--steps", "0,a", "--trace", "t.jsonl"], 2, "--steps"),
    (["-o", "x.svg", "--steps", "1"], 2, "give --trace"),
])
def test_usage_errors(argv, code, words, tmp_path, run_khc) -> None:
    got, _, err = run_khc("show", str(PAPER12), *[str(tmp_path / a) if a.startswith("x.")
                                                  else a for a in argv])
    assert got == code
    assert words in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_errors_the_user_can_cause(p12_run, tmp_path, run_khc) -> None:
    _, trace = p12_run
    bad = tmp_path / "bad.jsonl"
    lines = trace.read_text().splitlines()
    bad.write_text("\n".join([lines[0], lines[1][:20]] + lines[2:]) + "\n")
    code, _, err = run_khc("show", str(PAPER12), "--trace", str(bad), "-o",
                           str(tmp_path / "x.svg"))
    assert code == 2 and f"{bad}:2: not JSON" in err and len(err.strip().splitlines()) == 1
    code, _, err = run_khc("show", str(PAPER12), "--trace", str(trace), "--steps", "99",
                           "-o", str(tmp_path / "x.svg"))
    assert code == 2 and "--steps 99" in err and "steps (0 to" in err
    broken = tmp_path / "broken.kh"
    broken.write_text(PAPER12.read_text().replace("values cell = C1..C12;", ""))
    code, _, err = run_khc("show", str(broken), "-o", str(tmp_path / "x.svg"))
    assert code == 1 and "error[" in err
    assert not (tmp_path / "x.svg").exists()
    code, _, err = run_khc("show", str(tmp_path / "none.kh"), "-o", str(tmp_path / "x.svg"))
    assert code == 2 and "no such file" in err


# ------------------------------------------------------------------------------ khc bench
def test_the_typical_run_is_the_median_success() -> None:
    from types import SimpleNamespace as E

    from khc.experiments import typical

    runs = [E(success=True, steps=9), E(success=False, steps=2), E(success=True, steps=5),
            E(success=True, steps=7)]
    assert typical(runs) == 3                  # successes 5, 7, 9: the median is 7
    assert typical([E(success=False, steps=4), E(success=False, steps=3)]) == 1


def test_bench_draws_a_typical_run_per_configuration(tmp_path, run_khc, monkeypatch,
                                                     capsys) -> None:
    out = tmp_path / "bench"
    code, _, err = run_khc("bench", "--set", "3", "--sizes", "2x2x2", "--runs", "1",
                           "--time-limit", "120", "-o", str(out))
    assert code == 0, err
    report = (out / "report.md").read_text()
    assert "## One typical run per configuration" in report
    for planner in ("hp", "tlp"):
        name = f"set3-2x2x2-s0.2-known-{planner}"
        trace = read_trace(out / "runs" / f"{name}.jsonl")
        assert trace.episode(0).outcome is not None
        assert (out / "runs" / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
        assert f"](runs/{name}.png)" in report
    assert "typical_run" not in (out / "results.json").read_text()
    # without matplotlib or networkx: no pictures, one line saying so
    from khc.cli import bench
    from khc.experiments import read_rows
    from khc.show import draw

    monkeypatch.setattr(draw, "available", lambda: False)
    rows, _ = read_rows(out)
    assert bench.run_pictures(out, rows, 0) == []
    assert "no pictures of the runs (pip install 'khc[show]')" in capsys.readouterr().err


def test_a_typical_run_without_steps_is_said_not_drawn(tmp_path) -> None:
    """A configuration none of whose runs took a step (TLP at 1,458 cells bounces between its
    policies at once) has a typical run of no steps: the bench's report says so in words
    instead of failing to draw it (the thirteenth session's full bench stopped there)."""
    from khc.cli import bench
    from khc.experiments import run_name

    out = tmp_path / "bench"
    (out / "runs").mkdir(parents=True)
    row = {"set": 3, "section": 2, "room": 2, "building": 2, "sigma": 0.2, "cells": 128,
           "belief": "known", "planner": "tlp"}
    end = {"episode": 0, "outcome": "failure", "failure": "bouncing",
           "detail": "control passed between policies 17 times without a concrete step",
           "steps": 0, "start": "C1", "goal": "C100", "final": "C1"}
    (out / "runs" / f"{run_name(row)}.jsonl").write_text(json.dumps(end) + "\n")
    (label, path, why), = bench.run_pictures(out, [row], 0)
    assert path is None and not (out / "runs" / f"{run_name(row)}.png").exists()
    assert "ended before its first concrete step (bouncing: control passed" in why
    meta = {"khc_version": "x", "machine": "m", "compiled": "c", "commands": ["khc bench"],
            "elapsed_s": 1.0, "options": {"runs": 1, "seed": 0, "solver": "dense",
                                          "time_limit": 2.0, "precision": 5.0}}
    text = bench.report([], meta, [], [(label, path, why)])
    assert f"### {label}\n\nNo picture: {why}." in text
