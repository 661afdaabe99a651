"""khc gen: the paper's navigation worlds (Serrano et al., section 7) as .kh files.

Every structural property is checked from the generated pairs and coordinates, not from the
generator's own records (those are checked against the pairs).
"""

from __future__ import annotations

import math
import os
from collections import Counter, defaultdict, deque

import pytest

from khc.check import check_file
from khc.errors import UsageError
from khc.gen import PRESETS, World, WorldSpec, generate, render

#: The paper's table tab:exp-config (section, room, building; 2 buildings) and its cell counts.
PAPER = {"2x2x2": 128, "3x2x2": 288, "3x3x2": 648, "3x3x3": 1458}


def preset(name: str, seed: int = 0, **kw) -> WorldSpec:
    p = PRESETS[name]
    return WorldSpec(p.building, p.room, p.section, buildings=p.buildings, seed=seed, **kw)


SPECS = [pytest.param(preset(n), id=n) for n in PAPER] + [
    pytest.param(WorldSpec((3, 2), (2, 1), (3, 2), buildings=3, seed=5), id="rect-3b"),
    pytest.param(WorldSpec(1, 1, 2, buildings=1), id="one-room"),
    pytest.param(WorldSpec(2, 3, 1, buildings=2, seed=9), id="1-cell-sections"),
    pytest.param(WorldSpec(2, 2, 2, buildings=1), id="one-building"),
    pytest.param(WorldSpec(1, 1, 1, buildings=1), id="one-cell"),
]


class Facts:
    """Ground truth derived from a World's pairs, coordinates and is_in."""

    def __init__(self, w: World) -> None:
        self.w = w
        self.xy = dict(zip(w.cells, w.coords))
        self.parent = dict(w.is_in)
        self.section = {c: self.parent[c] for c in w.cells}
        self.room = {c: self.parent[self.section[c]] for c in w.cells}
        self.building = {c: self.parent[self.room[c]] for c in w.cells}
        self.pairs = [("above", y, x) for y, x in w.is_above] + \
                     [("right", y, x) for y, x in w.is_at_right]


@pytest.fixture(scope="module")
def facts_cache():
    return {}


def facts(spec: WorldSpec, cache) -> Facts:
    if spec not in cache:
        cache[spec] = Facts(generate(spec))
    return cache[spec]


@pytest.mark.parametrize("name,cells", PAPER.items())
def test_paper_configurations_cell_counts(name, cells):
    w = generate(preset(name))
    s = w.spec
    assert len(w.cells) == s.n_cells == cells == len(set(w.cells))
    assert w.cells[0] == "C1" and w.cells[-1] == f"C{cells}"
    assert len(w.buildings) == 2
    assert len(w.rooms) == 2 * PRESETS[name].building ** 2
    assert len(w.sections) == len(w.rooms) * PRESETS[name].room ** 2


@pytest.mark.parametrize("spec", SPECS)
def test_lints_clean(spec, tmp_path):
    path = tmp_path / "w.kh"
    path.write_text(render(generate(spec)))
    result = check_file(path)
    errors = [d for d in result.diagnostics if d.is_error]
    assert errors == []
    assert result.kb is not None


@pytest.mark.parametrize("sigma", [0.2, 0.3, 0.5, 1.0])
def test_paper_set1_sigmas_lint(sigma, tmp_path):
    path = tmp_path / "w.kh"
    text = render(generate(preset("2x2x2", sigma=sigma)))
    assert f"import navigation(sigma = {sigma}, p_move = 0.9);" in text
    path.write_text(text)
    assert check_file(path).ok


@pytest.mark.parametrize("spec", SPECS)
def test_every_cell_reaches_every_other(spec, facts_cache):
    f = facts(spec, facts_cache)
    adj = defaultdict(list)
    for _, y, x in f.pairs:
        adj[x].append(y)
        adj[y].append(x)
    seen = {f.w.cells[0]}
    todo = deque(seen)
    while todo:
        for n in adj[todo.popleft()]:
            if n not in seen:
                seen.add(n)
                todo.append(n)
    assert len(seen) == len(f.w.cells)


@pytest.mark.parametrize("spec", SPECS)
def test_pairs_are_unit_steps_and_unique(spec, facts_cache):
    f = facts(spec, facts_cache)
    assert len(set(f.w.coords)) == len(f.w.coords)
    for kind, y, x in f.pairs:
        (xx, xy), (yx, yy) = f.xy[x], f.xy[y]
        assert (yx, yy) == ((xx, xy - 1) if kind == "above" else (xx + 1, xy)), (kind, y, x)
    assert len(set(f.w.is_above)) == len(f.w.is_above)
    assert len(set(f.w.is_at_right)) == len(f.w.is_at_right)


@pytest.mark.parametrize("spec", SPECS)
def test_no_walls_inside_a_room(spec, facts_cache):
    f = facts(spec, facts_cache)
    at = {xy: c for c, xy in f.xy.items()}
    opened = {(y, x) for _, y, x in f.pairs}
    for c, (x, y) in f.xy.items():
        for other in (at.get((x, y - 1)), at.get((x + 1, y))):
            if other is not None and f.room[other] == f.room[c]:
                assert (other, c) in opened


@pytest.mark.parametrize("spec", SPECS)
def test_walls_have_half_the_shared_rows_open(spec, facts_cache):
    f = facts(spec, facts_cache)
    rw, rh = spec.room_cells
    crossings = defaultdict(list)
    for kind, y, x in f.pairs:
        if f.room[x] != f.room[y] and f.building[x] == f.building[y]:
            crossings[(f.room[x], f.room[y], kind)].append(x)
    records = {(wl.first, wl.second, "right" if wl.side == "right" else "above"): wl
               for wl in f.w.walls}
    # (second, first) for 'above': the upper room is 'first', the pair is (upper, lower)
    normal = {}
    for (a, b, kind), xs in crossings.items():
        key = (a, b, "right") if kind == "right" else (b, a, "above")
        normal[key] = xs
    assert set(normal) == set(records)
    bw, bh = spec.building
    assert len(records) == spec.buildings * ((bw - 1) * bh + bw * (bh - 1))
    for key, xs in normal.items():
        wl = records[key]
        shared = rh if key[2] == "right" else rw
        assert wl.length == shared
        assert len(xs) == len(wl.openings) == math.ceil(shared / 2)
        # the openings recorded are the rows (columns) the crossing pairs use
        first_cells = [c for c in f.w.cells if f.room[c] == wl.first]
        top = min(f.xy[c][1] for c in first_cells)
        left = min(f.xy[c][0] for c in first_cells)
        if key[2] == "right":
            used = sorted(f.xy[x][1] - top for x in xs)
        else:  # x is the lower cell; columns relative to the rooms' left edge
            used = sorted(f.xy[x][0] - left for x in xs)
        assert tuple(used) == wl.openings


@pytest.mark.parametrize("spec", SPECS)
def test_building_doorways(spec, facts_cache):
    f = facts(spec, facts_cache)
    width, height = spec.building_cells
    door = defaultdict(list)
    for kind, y, x in f.pairs:
        if f.building[x] != f.building[y]:
            assert kind == "right"
            door[(f.building[x], f.building[y])].append((x, y))
    names = f.w.buildings
    assert sorted(door) == [(names[i], names[i + 1]) for i in range(len(names) - 1)]
    assert len(f.w.doors) == len(names) - 1
    for d in f.w.doors:
        pairs = door[(d.left, d.right)]
        assert len(pairs) == d.height == spec.section[1]  # one section high
        lx = {f.xy[x][0] for x, _ in pairs}
        rx = {f.xy[y][0] for _, y in pairs}
        left_cells = [c for c in f.w.cells if f.building[c] == d.left]
        right_cells = [c for c in f.w.cells if f.building[c] == d.right]
        assert lx == {max(f.xy[c][0] for c in left_cells)}   # the left building's last column
        assert rx == {min(f.xy[c][0] for c in right_cells)}  # the right building's first
        ltop = min(f.xy[c][1] for c in left_cells)
        rtop = min(f.xy[c][1] for c in right_cells)
        lrows = sorted(f.xy[x][1] - ltop for x, _ in pairs)
        rrows = sorted(f.xy[y][1] - rtop for _, y in pairs)
        assert lrows == list(range(d.left_row, d.left_row + d.height))
        assert rrows == list(range(d.right_row, d.right_row + d.height))
        assert 0 <= d.left_row <= height - d.height and 0 <= d.right_row <= height - d.height


def test_doorway_rows_are_drawn_per_building_at_any_row():
    """As in the reference code the top row is any cell row (so a doorway may straddle two
    sections or rooms), drawn independently on each side."""
    rows = [(d.left_row, d.right_row) for s in range(40)
            for d in generate(preset("3x3x3", seed=s)).doors]
    assert any(a != b for a, b in rows)
    assert any(a % 3 for a, _ in rows) and any(b % 3 for _, b in rows)


@pytest.mark.parametrize("spec", SPECS)
def test_hierarchy_is_a_balanced_tree(spec, facts_cache):
    f = facts(spec, facts_cache)
    w = f.w
    children = [c for c, _ in w.is_in]
    assert len(children) == len(set(children))  # one parent each
    assert set(children) == set(w.cells) | set(w.sections) | set(w.rooms)
    for c in w.cells:  # depth: cell -> section -> room -> building (root above)
        assert f.section[c] in w.sections and f.room[c] in w.rooms
        assert f.building[c] in w.buildings
    counts = Counter(f.parent.values())
    sw, sh = spec.section
    rw, rh = spec.room
    bw, bh = spec.building
    assert {counts[s] for s in w.sections} == {sw * sh}
    assert {counts[r] for r in w.rooms} == {rw * rh}
    assert {counts[b] for b in w.buildings} == {bw * bh}
    # every section, room and building is a solid rectangle of cells
    for group, (gw, gh) in ((f.section, (sw, sh)), (f.room, spec.room_cells),
                            (f.building, spec.building_cells)):
        members = defaultdict(list)
        for c, g in group.items():
            members[g].append(f.xy[c])
        for pts in members.values():
            xs, ys = {p[0] for p in pts}, {p[1] for p in pts}
            assert len(pts) == gw * gh == len(xs) * len(ys)
            assert max(xs) - min(xs) == gw - 1 and max(ys) - min(ys) == gh - 1


def test_naming_order():
    w = generate(WorldSpec(2, 2, 2))  # buildings 8x8 cells
    xy = dict(zip(w.cells, w.coords))
    parent = dict(w.is_in)
    top = xy["C1"][1]
    assert xy["C1"] == (0, top) and xy["C8"] == (7, top) and xy["C9"] == (0, top + 1)
    assert xy["C65"][0] == 8  # building 2 starts after building 1's 64 cells
    assert parent["C1"] == "S1" and parent["C3"] == "S2" and parent["C9"] == "S1"
    assert parent["C5"] == "S5" and parent["C17"] == "S3"  # S1-S4 in R1, row-major
    assert [parent[r] for r in ("S1", "S4", "S5", "S8")] == ["R1", "R1", "R2", "R2"]
    assert parent["C33"] == "S9" and parent["S9"] == "R3"  # rooms row-major
    assert [parent[f"R{i}"] for i in range(1, 9)] == ["B1"] * 4 + ["B2"] * 4


@pytest.mark.parametrize("name,low,high", [("2x2x2", 18, 20), ("3x2x2", 18, 20),
                                           ("3x3x2", 18, 20), ("3x3x3", 50, 52)])
def test_room_neighbourhoods_match_reference_sizes(name, low, high):
    """The reference's printed room-level sizes (directed room neighbour pairs): 18-20 for
    2x2-room buildings, 50-52 for 3x3 (notes/reference-implementation.md)."""
    for seed in range(10):
        w = generate(preset(name, seed=seed))
        parent = dict(w.is_in)
        room = lambda c: parent[parent[c]]  # noqa: E731
        pairs = {(room(a), room(b)) for a, b in (*w.is_above, *w.is_at_right)
                 if room(a) != room(b)}
        directed = len(pairs | {(b, a) for a, b in pairs})
        assert low <= directed <= high


def test_same_seed_same_text_different_seed_different_walls():
    a, b = render(generate(preset("3x2x2", seed=3))), render(generate(preset("3x2x2", seed=3)))
    assert a == b
    walls = {generate(preset("3x2x2", seed=s)).walls for s in range(5)}
    assert len(walls) == 5
    assert render(generate(preset("3x2x2", seed=4))) != a


def test_rendered_text_shape():
    text = render(generate(preset("2x2x2", seed=1)))
    assert text.startswith("% nav_2_2_2_b2_seed1: a navigation world")
    assert "seed = 1" in text and "khc gen --config 2x2x2 --sigma 0.2 --p-move 0.9 --seed 1" in text
    for line in ("world nav_2_2_2_b2_seed1;", "values cell = C1..C128;",
                 "abstract S1..S32, R1..R8, B1..B2;", "pairs is_above = {",
                 "pairs is_at_right = {", "pairs is_in = {"):
        assert line in text.splitlines()
    assert max(len(line) for line in text.splitlines()) <= 100
    big = render(generate(WorldSpec((3, 2), 5, 4, buildings=3, seed=2)))
    assert max(len(line) for line in big.splitlines()) <= 100
    assert "khc gen --buildings 3 --building 3x2 --room 5 --section 4" in big


def test_large_worlds_generate():
    for name, cells in (("10k", 10_000), ("50k", 50_000)):
        w = generate(preset(name))
        assert len(w.cells) == cells
        assert len(render(w)) > cells * 20


@pytest.mark.parametrize("kw", [dict(building=0), dict(room=-1), dict(section=(2, 0)),
                                dict(building=True), dict(buildings=0), dict(sigma=0),
                                dict(sigma=-1.0), dict(sigma=float("inf")), dict(p_move=0),
                                dict(p_move=1.01), dict(seed=-1), dict(section=2.5)])
def test_spec_rejects_bad_values(kw):
    args = dict(building=2, room=2, section=2) | kw
    with pytest.raises(UsageError):
        WorldSpec(**args)


def test_spec_accepts_edges():
    s = WorldSpec(1, 1, 1, buildings=1, p_move=1, sigma=1e-3)
    assert s.p_move == 1.0 and s.section == (1, 1) and s.n_cells == 1


# ---------------------------------------------------------------------------------- the CLI
@pytest.mark.parametrize("argv", [
    ["--building", "2", "--room", "0", "--section", "2"],
    ["--building", "2", "--room", "-1", "--section", "2"],
    ["--building", "0x2", "--room", "2", "--section", "2"],
    ["--building", "two", "--room", "2", "--section", "2"],
    ["--config", "2x2x2", "--section", "-3"],
    ["--config", "2x2x2", "--buildings", "0"],
    ["--config", "2x2x2", "--buildings", "-2"],
    ["--config", "2x2x2", "--sigma", "0"],
    ["--config", "2x2x2", "--sigma", "-0.5"],
    ["--config", "2x2x2", "--sigma", "abc"],
    ["--config", "2x2x2", "--p-move", "0"],
    ["--config", "2x2x2", "--p-move", "1.5"],
    ["--config", "2x2x2", "--p-move", "-0.1"],
    ["--config", "2x2x2", "--seed", "-1"],
    ["--config", "4x4x4"],
    ["--building", "2", "--room", "2"],
    ["--config", "2x2x2", "--name", "9lives"],
])
def test_cli_bad_arguments(run_khc, argv, tmp_path):
    code, out, err = run_khc("gen", *argv, "-o", str(tmp_path / "w.kh"))
    assert code == 2
    assert out == ""
    assert len(err.strip().splitlines()) == 1 and err.startswith("khc: error: ")
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_cli_stdout_matches_api(run_khc):
    code, out, err = run_khc("gen", "--config", "3x2x2", "--sigma", "0.5", "--seed", "11")
    assert (code, err) == (0, "")
    assert out == render(generate(preset("3x2x2", seed=11, sigma=0.5)))
    code2, out2, _ = run_khc("gen", "--buildings", "2", "--building", "2", "--room", "2",
                             "--section", "3", "--sigma", "0.5", "--seed", "11", "-o", "-")
    assert code2 == 0 and out2 == out


def test_cli_rect_and_overrides(run_khc):
    code, out, _ = run_khc("gen", "--config", "2x2x2", "--building", "3x2", "--buildings", "3",
                           "--p-move", "0.8")
    assert code == 0
    assert "values cell = C1..C288;" in out  # 3 buildings of (3*4) x (2*4) cells
    assert "import navigation(sigma = 0.2, p_move = 0.8);" in out


def test_cli_list_configs(run_khc):
    code, out, _ = run_khc("gen", "--list-configs")
    assert code == 0
    for name, cells in PAPER.items():
        assert any(line.startswith(name) and f" {cells} " in line for line in out.splitlines())


def test_cli_writes_atomically(run_khc, tmp_path, monkeypatch):
    target = tmp_path / "world.kh"
    code, out, err = run_khc("gen", "--config", "2x2x2", "-o", str(target))
    assert (code, out, err) == (0, "", "")
    assert target.read_text() == render(generate(preset("2x2x2")))
    assert [p.name for p in tmp_path.iterdir()] == ["world.kh"]
    assert check_file(target).ok

    calls = []
    real_replace = os.replace

    def failing_replace(src, dst):
        calls.append((os.path.dirname(src), os.path.basename(src), dst))
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", failing_replace)
    before = target.read_bytes()
    code, out, err = run_khc("gen", "--config", "3x3x3", "-o", str(target))
    assert code == 2 and "cannot write" in err and len(err.strip().splitlines()) == 1
    assert target.read_bytes() == before  # the old file is untouched
    assert [p.name for p in tmp_path.iterdir()] == ["world.kh"]  # no temporary left behind
    assert calls and calls[0][0] == str(tmp_path) and calls[0][1].endswith(".tmp")

    monkeypatch.setattr(os, "replace", real_replace)
    code, _, _ = run_khc("gen", "--config", "3x3x3", "-o", str(target))
    assert code == 0 and "C1458" in target.read_text()
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600


def test_cli_relative_output(run_khc, tmp_path):
    code, _, _ = run_khc("gen", "--config", "2x2x2", "-o", "rel.kh", cwd=tmp_path)
    assert code == 0 and (tmp_path / "rel.kh").is_file()


def test_ascii_map_in_small_headers():
    from khc.gen import MAP_IN_HEADER_CELLS, ascii_map

    w = generate(preset("2x2x2", seed=2))
    picture = ascii_map(w)
    assert picture.count("o") == 128
    # one gap per open pair: between horizontal neighbours on cell lines, vertical on others
    lines = picture.splitlines()
    gaps_right = sum(line[c] == " " for line in lines[1::2] for c in range(2, len(line), 2)
                     if line[c - 1] == "o" and c + 1 < len(line) and line[c + 1] == "o")
    assert gaps_right == len(w.is_at_right)
    assert "% Map (o a cell" in render(w)
    assert "% Map" not in render(generate(preset("3x3x3")))
    assert MAP_IN_HEADER_CELLS >= 648
