"""Worlds nobody wrote by hand: random valid ``.kh`` worlds unlike ``khc gen``'s, and the check
every one of them must pass (issue 18, item 3).

A :class:`DrawnWorld` is drawn by :func:`draw_world` from any source of integers
(:class:`Draw`): hypothesis's ``draw`` in the property tests (:func:`worlds`, which shrinks a
failure to a small world) or a seeded ``random.Random`` in ``bench/bench_worlds.py``
(:class:`RandomDraw`). What a world can be:

- **cells**: an irregular connected set on a grid of up to 5x5 (2..:data:`MAX_CELLS` cells):
  a random blob, a snake-like corridor, an L, a ring round a hole, or a rectangle with holes;
  numbered in a shuffled order, written as a range or as a shuffled value list;
- **walls and doorways**: of the grid-adjacent pairs, a random spanning tree is always open
  (so the world stays connected) and each other pair is open with a drawn probability;
- **hierarchy**: 1..6 abstract levels above the cells (depth 1: the cells straight under
  one or several top values), every level a partition of the one below into clusters of 1..6
  nodes that are connected through open pairs: one building, a room of one section, a section
  of one cell and chains of single children all occur; all cells sit at the same depth
  (KH607);
- **numbers**: ``sigma`` in [0.1, 1.0] and ``p_move`` in [0.6, 1.0], in steps of 0.01;
- **two variables** (in the style of ``examples/carry.kh``): a ``holding`` variable with
  ``pick`` (at some cells, with a drawn success) and ``drop``, narrow doorways the box cannot
  pass (in one direction or both), and cells the box never is in (``never``). Cells the box
  could not reach are excluded too, so every state can reach every other;
- **its own basic module** instead of ``import navigation`` (closed sort, step pairs, an
  observation that weighs the cell reached with ``seen``);
- **cut in two**: a connected region loses every open pair to the rest (KH804 expected);
- **a split group**: one cell moved into a group of cells it has no open pair to (KH805
  expected, :func:`split_nodes`; khc plans the group as its parts, docs/hierarchy.md).

:func:`try_world` is the property: the world lints with no error (KH804 exactly when it is
cut, else KH805 exactly at the abstract values the drawing splits), compiles, its bottom POMDP is the one the drawing meant (the same states, the same
one-step moves), every request across a cut is refused before acting, and every other sampled
request (goal, start, belief) runs to its end with no internal error, with each planner asked
for. docs/worlds.md, "Drawn worlds", says what is drawn and why.
"""

from __future__ import annotations

import random
import re
import tempfile
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

#: at most this many cells (a compile of such a world stays well under a second or two)
MAX_CELLS = 12
#: the grid the cells are drawn on is at most this wide and high
MAX_SIDE = 5
#: at most this many abstract levels above the cells
MAX_ABSTRACT_LEVELS = 6
#: at most this many children of one node
MAX_FAN_OUT = 6

Coord = tuple[int, int]
#: (dx, dy) of each navigation move; y grows downwards
MOVES = {"up": (0, -1), "down": (0, 1), "left": (-1, 0), "right": (1, 0)}


class Draw(Protocol):
    """A source of integers: ``integer(lo, hi)`` is one in ``lo..hi`` (both included)."""

    def integer(self, lo: int, hi: int) -> int: ...


class RandomDraw:
    """Draws from a seeded :class:`random.Random` (the bench; a str seed is hashed the same
    way on every run)."""

    def __init__(self, seed: int | str) -> None:
        self.rng = random.Random(seed)

    def integer(self, lo: int, hi: int) -> int:
        return self.rng.randint(lo, hi)


class HypothesisDraw:
    """Draws through hypothesis's ``draw`` (so a failing world shrinks)."""

    def __init__(self, draw) -> None:
        from hypothesis import strategies as st

        self._draw, self._st = draw, st

    def integer(self, lo: int, hi: int) -> int:
        return self._draw(self._st.integers(lo, hi))


def _choice(d: Draw, items):
    items = list(items)
    return items[d.integer(0, len(items) - 1)]


def _chance(d: Draw, percent: int) -> bool:
    """True with ``percent`` %. Hypothesis shrinks integers towards their lower end, so this
    shrinks towards False: a shrunk world has the fewest optional features."""
    return d.integer(0, 99) >= 100 - percent


def _shuffled(d: Draw, items) -> list:
    out = list(items)
    for i in range(len(out) - 1, 0, -1):
        j = d.integer(0, i)
        out[i], out[j] = out[j], out[i]
    return out


# ---- the world ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Load:
    """The second variable: ``holding`` in {nothing, box}."""

    pick_cells: tuple[str, ...]
    #: (cell, move) pairs a robot with the box cannot take (narrow doorways, excluded targets)
    blocked: tuple[tuple[str, str], ...]
    #: cells the box is never in (``never robot_loc = C, holding = box``)
    no_box: tuple[str, ...]
    p_pick: float
    accuracy: float


@dataclass(frozen=True)
class DrawnWorld:
    """A drawn navigation world. Pairs follow navigation.kh: ``is_above`` holds (upper, lower),
    ``is_at_right`` (right, left), ``is_in`` (child, parent)."""

    name: str
    style: str
    cells: tuple[str, ...]
    coords: tuple[Coord, ...]
    is_above: tuple[tuple[str, str], ...]
    is_at_right: tuple[tuple[str, str], ...]
    abstract: tuple[str, ...]
    is_in: tuple[tuple[str, str], ...]
    levels: int  # abstract levels above the cells
    sigma: float
    p_move: float
    #: the cells in the order ``values cell`` gives them: C1..Cn as a range, or shuffled
    declared: tuple[str, ...]
    load: Load | None = None
    requests: tuple[tuple[str, str, str], ...] = field(default=())  # (goal, start, belief)
    #: the open pairs between a connected region and the rest were removed (KH804 expected)
    cut: bool = False
    #: ``None``: the world imports navigation (sigma, p_move); a number: it writes its own
    #: basic module, in the style of examples/carry.kh, where a move observes the cell reached
    #: with this weight and each open neighbour of it with 1 - seen (renormalised)
    seen: float | None = None

    def neighbour(self, cell: str, move: str) -> str | None:
        """The cell ``move`` leads to from ``cell`` through an open pair, if any."""
        if move == "up":
            return next((u for u, low in self.is_above if low == cell), None)
        if move == "down":
            return next((low for u, low in self.is_above if u == cell), None)
        if move == "right":
            return next((r for r, lft in self.is_at_right if lft == cell), None)
        return next((lft for r, lft in self.is_at_right if r == cell), None)

    @property
    def states(self) -> tuple[str, ...]:
        """The bottom POMDP's state names, in its order."""
        if self.load is None:
            return self.declared
        no_box = set(self.load.no_box)
        return tuple(f"{c}-{v}" for c in self.declared for v in ("nothing", "box")
                     if not (v == "box" and c in no_box))

    def moves(self) -> set[tuple[str, str]]:
        """Every (state, other state) one action can lead between, with p_move > 0."""
        out: set[tuple[str, str]] = set()
        blocked = set(self.load.blocked) if self.load else set()
        no_box = set(self.load.no_box) if self.load else set()
        for c in self.cells:
            for m in MOVES:
                n = self.neighbour(c, m)
                if n is None:
                    continue
                if self.load is None:
                    out.add((c, n))
                    continue
                out.add((f"{c}-nothing", f"{n}-nothing"))
                if c not in no_box and (c, m) not in blocked:
                    out.add((f"{c}-box", f"{n}-box"))
            if self.load is not None and c not in no_box:
                out.add((f"{c}-box", f"{c}-nothing"))  # drop
                if c in self.load.pick_cells:
                    out.add((f"{c}-nothing", f"{c}-box"))
        return out

    def reachable(self, start: str) -> set[str]:
        """The states some sequence of the drawing's moves leads to from ``start``."""
        step: dict[str, list[str]] = {}
        for a, b in self.moves():
            step.setdefault(a, []).append(b)
        seen, todo = {start}, [start]
        while todo:
            for n in step.get(todo.pop(), ()):
                if n not in seen:
                    seen.add(n)
                    todo.append(n)
        return seen

    @property
    def sharp(self) -> bool:
        """Whether the cell is observed well: sigma <= 0.5, or with its own module a weight of
        at least 0.87 for the cell reached (in the open, against four neighbours, it is then
        seen with 0.62 or more, as the navigation kernel's centre at sigma 0.5)."""
        return self.sigma <= 0.5 if self.seen is None else self.seen >= 0.87

    @property
    def well_observed(self) -> bool:
        """Whether a run can become sure of every state: :attr:`sharp` and, with the box, an
        accuracy of at least 0.95. Only ``pick`` and ``drop`` observe ``holding`` (an action
        observes only the variable it modifies), and with the box held ``pick`` is not
        executable: below 0.95 one observation after a ``pick`` with success 0.6 leaves the
        belief in the box under 0.95, the arrival confidence (docs/run.md), and nothing
        affordable raises it, so a request to a box state can only end at the step bound."""
        return self.sharp and (self.load is None or self.load.accuracy >= 0.95)

    def describe(self) -> str:
        seen = f"sigma {self.sigma}" if self.seen is None else f"own module, seen {self.seen}"
        parts = [f"{self.name}: {self.style}, {len(self.cells)} cells, {self.levels} abstract "
                 f"level{'s' if self.levels != 1 else ''}, {seen}, p_move {self.p_move}"]
        if self.cut:
            parts.append("cut in two")
        if split_nodes(self):
            parts.append(f"split {', '.join(sorted(split_nodes(self)))}")
        if self.load:
            parts.append(f"box (pick at {', '.join(self.load.pick_cells)}, p_pick "
                         f"{self.load.p_pick}, accuracy {self.load.accuracy})")
        return ", ".join(parts)


# ---- drawing -----------------------------------------------------------------------------------
def _grid_neighbours(c: Coord) -> list[Coord]:
    x, y = c
    return [(x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)]


def _connected(cells: set[Coord]) -> bool:
    if not cells:
        return False
    start = min(cells)
    seen, todo = {start}, [start]
    while todo:
        for n in _grid_neighbours(todo.pop()):
            if n in cells and n not in seen:
                seen.add(n)
                todo.append(n)
    return len(seen) == len(cells)


def _draw_cells(d: Draw) -> tuple[str, set[Coord]]:
    """A connected set of grid cells, 2..MAX_CELLS of them, of a drawn style."""
    w, h = d.integer(2, MAX_SIDE), d.integer(1, MAX_SIDE)
    limit = min(w * h, MAX_CELLS)
    style = _choice(d, ("blob", "corridor", "L", "ring", "holes"))
    if style == "blob":  # grow from a cell by random frontier cells
        n = d.integer(2, limit)
        cells = {(d.integer(0, w - 1), d.integer(0, h - 1))}
        while len(cells) < n:
            frontier = sorted({m for c in cells for m in _grid_neighbours(c)
                               if m not in cells and 0 <= m[0] < w and 0 <= m[1] < h})
            cells.add(_choice(d, frontier))
        return style, cells
    if style == "corridor":  # a self-avoiding walk: one cell wide, bends anywhere
        n = d.integer(2, limit)
        here = (d.integer(0, w - 1), d.integer(0, h - 1))
        cells, path = {here}, [here]
        while len(cells) < n:
            free = [m for m in _grid_neighbours(here) if m not in cells
                    and 0 <= m[0] < w and 0 <= m[1] < h
                    and sum(k in cells for k in _grid_neighbours(m)) == 1]
            if not free:
                break
            here = _choice(d, free)
            cells.add(here)
            path.append(here)
        if len(cells) < 2:  # boxed in at once: any free neighbour will do
            cells.add(next(m for m in _grid_neighbours(here) if 0 <= m[0] < w and 0 <= m[1] < h))
        return style, cells
    if style == "L":  # two arms of thickness 1 or 2 meeting at a corner
        w, h = max(w, 2), max(h, 2)
        t = d.integer(1, 2)
        a, b = d.integer(2, w), d.integer(2, h)
        cells = {(x, y) for x in range(a) for y in range(min(t, b))} | \
                {(x, y) for x in range(min(t, a)) for y in range(b)}
        if len(cells) > MAX_CELLS:  # too thick for its length: thin it
            cells = {(x, 0) for x in range(a)} | {(0, y) for y in range(b)}
        if _chance(d, 50):  # the corner at the bottom instead
            cells = {(x, b - 1 - y) for x, y in cells}
        return style, cells
    if style == "ring":  # a rectangle's border round one hole (or a 2-wide block when small)
        rw, rh = d.integer(2, 4), d.integer(2, 3)
        cells = {(x, y) for x in range(rw) for y in range(rh)
                 if x in (0, rw - 1) or y in (0, rh - 1)}
        return style, cells
    # holes: a full rectangle with some cells removed, staying connected
    rw, rh = d.integer(2, min(w + 1, 4)), d.integer(2, 3)
    cells = {(x, y) for x in range(rw) for y in range(rh)}
    for c in sorted(cells):
        if len(cells) > MAX_CELLS or (len(cells) > 2 and _chance(d, 30)):
            if _connected(cells - {c}):
                cells.discard(c)
    return style, cells


def _spanning_tree(d: Draw, nodes: list, edges: list[tuple]) -> set[tuple]:
    """A random spanning tree of a connected graph (Kruskal over a shuffled edge order)."""
    root = {n: n for n in nodes}

    def find(n):
        while root[n] != n:
            root[n] = root[root[n]]
            n = root[n]
        return n

    tree = set()
    for a, b in _shuffled(d, edges):
        ra, rb = find(a), find(b)
        if ra != rb:
            root[ra] = rb
            tree.add((a, b))
    return tree


def _partition(d: Draw, nodes: list[int], adjacent: dict[int, set[int]], top: bool
               ) -> list[list[int]]:
    """The nodes split into clusters of 1..MAX_FAN_OUT, each connected through ``adjacent``
    (a single child often, so that chains occur and a few cells still make several levels;
    the largest fan-outs now and then); at the ``top`` level, with one chance
    in three (when few enough), all of them in one cluster: one building."""
    if top and len(nodes) <= MAX_FAN_OUT and _chance(d, 33):
        return [list(nodes)]
    left, clusters = list(nodes), []
    while left:
        size = (1 if _chance(d, 40) else d.integer(2, 3) if _chance(d, 67)
                else d.integer(4, MAX_FAN_OUT))
        cluster = [left.pop(d.integer(0, len(left) - 1))]
        while len(cluster) < size:
            options = sorted({m for c in cluster for m in adjacent[c] if m in left})
            if not options:
                break
            m = _choice(d, options)
            left.remove(m)
            cluster.append(m)
        clusters.append(cluster)
    return clusters


def _draw_load(d: Draw, cells: tuple[str, ...], step: Callable[[str, str], str | None]
               ) -> Load:
    pick = sorted({_choice(d, cells) for _ in range(d.integer(1, 2))}, key=cells.index)
    narrow_p, no_box_p = d.integer(0, 40), d.integer(0, 30)
    no_box = {c for c in cells if c not in pick and _chance(d, no_box_p)}
    narrow = {(c, m) for c in cells for m in MOVES if step(c, m) and _chance(d, narrow_p)}
    # the box goes where a robot holding it can get from a pick cell: exclude the rest
    reach, todo = set(pick), list(pick)
    while todo:
        c = todo.pop()
        for m in MOVES:
            n = step(c, m)
            if n and (c, m) not in narrow and n not in no_box and n not in reach:
                reach.add(n)
                todo.append(n)
    no_box = set(cells) - reach
    blocked = tuple((c, m) for c in cells if c in reach for m in MOVES
                    if step(c, m) and ((c, m) in narrow or step(c, m) not in reach))
    accuracy = d.integer(95, 100) if _chance(d, 50) else d.integer(60, 100)
    return Load(tuple(pick), blocked, tuple(c for c in cells if c in no_box),
                d.integer(60, 100) / 100, accuracy / 100)


def draw_world(d: Draw, name: str = "drawn", *, requests: int = 3, two_variables: int = 35,
               cut: int = 10, own: int = 25, split: int = 10) -> DrawnWorld:
    """One valid world and ``requests`` task requests on it; ``two_variables`` is the chance
    in percent of a ``holding`` variable, ``cut`` the chance that the world is then cut in two
    (a connected region loses every open pair to the rest: still valid, but KH804), ``own``
    the chance that it writes its own basic module instead of importing navigation, ``split``
    the chance that one cell is moved into a group it has no open pair to (KH805 expected)."""
    style, grid = _draw_cells(d)
    order = _shuffled(d, sorted(grid, key=lambda c: (c[1], c[0])))
    cells = tuple(f"C{i}" for i in range(1, len(order) + 1))
    at = dict(zip(order, cells))
    adjacent = sorted((a, b) for a in grid for b in ((a[0] + 1, a[1]), (a[0], a[1] + 1))
                      if b in grid)
    tree = _spanning_tree(d, sorted(grid), adjacent)
    open_p = d.integer(0, 100)
    open_pairs = [(a, b) for a, b in adjacent if (a, b) in tree or _chance(d, open_p)]
    is_above = tuple((at[a], at[b]) for a, b in open_pairs if a[0] == b[0])
    is_at_right = tuple((at[b], at[a]) for a, b in open_pairs if a[1] == b[1])

    # the hierarchy, bottom up: each level a partition of the one below into connected clusters
    index = {c: i for i, c in enumerate(cells)}
    near: dict[int, set[int]] = {i: set() for i in range(len(cells))}
    for a, b in (*is_above, *is_at_right):
        near[index[a]].add(index[b])
        near[index[b]].add(index[a])
    levels = d.integer(1, MAX_ABSTRACT_LEVELS)
    names = list(cells)
    abstract: list[str] = []
    is_in: list[tuple[str, str]] = []
    nodes = list(range(len(cells)))
    for level in range(levels):
        clusters = _partition(d, nodes, near, level == levels - 1)
        for cluster in clusters:
            abstract.append(f"A{len(abstract) + 1}")
            is_in.extend((names[n], abstract[-1]) for n in sorted(cluster))
        # the level above: one node per cluster, adjacent when their members are
        base = len(names)
        names.extend(abstract[len(abstract) - len(clusters):])
        near_up: dict[int, set[int]] = {base + k: set() for k in range(len(clusters))}
        member = {n: base + k for k, cl in enumerate(clusters) for n in cl}
        for n in nodes:
            for m in near[n]:
                if member[n] != member[m]:
                    near_up[member[n]].add(member[m])
        near, nodes = near_up, sorted(near_up)
    sigma, p_move = d.integer(10, 100) / 100, d.integer(60, 100) / 100
    declared = cells if _chance(d, 50) else tuple(_shuffled(d, cells))
    seen = d.integer(70, 100) / 100 if _chance(d, own) else None
    world = DrawnWorld(name, style, cells, tuple(order), is_above, is_at_right, tuple(abstract),
                       tuple(is_in), levels, sigma, p_move, declared, seen=seen)
    if _chance(d, split):
        world = _split(d, world)
    if _chance(d, two_variables):
        world = _with(world, load=_draw_load(d, cells, world.neighbour))
    region = None
    if _chance(d, cut):
        world, region = _cut(d, world)
    states = world.states
    reqs = [(_choice(d, states), _choice(d, states), "uniform" if _chance(d, 20) else "known")
            for _ in range(requests)]
    if region is not None and reqs:  # one request across the cut, from the region
        inside = [s for s in states if s.split("-")[0] in region]
        outside = [s for s in states if s.split("-")[0] not in region]
        reqs[0] = (_choice(d, outside), _choice(d, inside), "known")
    return _with(world, requests=tuple(reqs))


def _split(d: Draw, world: DrawnWorld) -> DrawnWorld:
    """``world`` with one cell moved from its group (of two or more cells) into another group
    of cells it has no open pair to: that group can no longer be crossed inside itself."""
    parent = dict(world.is_in)
    groups: dict[str, list[str]] = {}
    for c in world.cells:
        groups.setdefault(parent[c], []).append(c)
    moves = [(c, g) for c in world.cells if len(groups[parent[c]]) > 1 for g in groups
             if g != parent[c] and not any(world.neighbour(c, m) in groups[g] for m in MOVES)]
    if not moves:
        return world
    cell, group = _choice(d, moves)
    return _with(world, is_in=tuple((c, group if c == cell else p) for c, p in world.is_in))


def split_nodes(world: DrawnWorld) -> set[str]:
    """The abstract values whose cells the open pairs among them do not join (KH805's
    business, computed from the drawing alone)."""
    parent = dict(world.is_in)
    under: dict[str, set[str]] = {}
    for c in world.cells:
        node = c
        while node in parent:
            node = parent[node]
            under.setdefault(node, set()).add(c)
    out = set()
    for node, cells in under.items():
        start = min(cells)
        seen, todo = {start}, [start]
        while todo:
            here = todo.pop()
            for m in MOVES:
                n = world.neighbour(here, m)
                if n in cells and n not in seen:
                    seen.add(n)
                    todo.append(n)
        if seen != cells:
            out.add(node)
    return out


def _cut(d: Draw, world: DrawnWorld) -> tuple[DrawnWorld, set[str]]:
    """``world`` with a connected region of 1..n-1 cells cut off from the rest."""
    size = d.integer(1, len(world.cells) - 1)
    region = {_choice(d, world.cells)}
    while len(region) < size:
        grow = sorted({n for c in region for m in MOVES if (n := world.neighbour(c, m))
                       and n not in region}, key=world.cells.index)
        region.add(_choice(d, grow))

    def kept(pairs):
        return tuple((a, b) for a, b in pairs if (a in region) == (b in region))

    return _with(world, is_above=kept(world.is_above), is_at_right=kept(world.is_at_right),
                 cut=True), region


def _with(world: DrawnWorld, **changes) -> DrawnWorld:
    from dataclasses import replace

    return replace(world, **changes)


def worlds(*, requests: int = 3, two_variables: int = 35, cut: int = 10, own: int = 25,
           split: int = 10):
    """The hypothesis strategy: a :class:`DrawnWorld` with ``requests`` requests."""
    from hypothesis import strategies as st

    @st.composite
    def strategy(draw) -> DrawnWorld:
        return draw_world(HypothesisDraw(draw), requests=requests, two_variables=two_variables,
                          cut=cut, own=own, split=split)

    return strategy()


# ---- rendering ---------------------------------------------------------------------------------
def _pairs(name: str, pairs: Iterable[tuple]) -> str:
    body = ", ".join("(" + ", ".join(p) + ")" for p in pairs)
    return f"pairs {name} = {{{body}}};\n"


def render(world: DrawnWorld) -> str:
    """The world as ``.kh`` text: importing the navigation module, or with its own."""
    from khc.gen import ascii_map

    head = [f"% {world.describe()}.", "% Drawn by tests/worlds_strategy.py (issue 18).",
            "% Map (o a cell; | and - walls):"]
    head += [f"%   {line}" if line else "%" for line in ascii_map(world).splitlines()]
    cells = (f"C1..C{len(world.cells)}" if world.declared == world.cells
             else "{" + ", ".join(world.declared) + "}")
    abstract = (f"A1..A{len(world.abstract)}" if len(world.abstract) > 1 else world.abstract[0])
    out = ["\n".join(head), "\n", f"world {world.name};\n\n"]
    if world.seen is None:
        out += [f"import navigation(sigma = {world.sigma!r}, p_move = {world.p_move!r});\n\n",
                f"values cell = {cells};\n", f"abstract {abstract};\n\n",
                _pairs("is_above", world.is_above), _pairs("is_at_right", world.is_at_right),
                _pairs("is_in", world.is_in)]
    else:
        out += [f"sort cell = {cells};\n", f"abstract {abstract};\n",
                _render_own(world), _pairs("part_of", world.is_in)]
    if world.load:
        out.append(_render_load(world.load))
    return "".join(out)


def _render_own(world: DrawnWorld) -> str:
    """The world's own basic module (examples/carry.kh's way): ``step_M(X, Y)``, the move M
    leads from X to Y."""
    lines = ["var robot_loc : cell;\nobs robot_loc : cell;\n",
             "action up, down, left, right modifies robot_loc;\n",
             "hierarchy robot_loc by part_of;\n",
             f"let p_move = {world.p_move!r};\nlet seen = {world.seen!r};\n",
             "relation same_cell(cell, cell);\nrelation near(cell, cell);\n"]
    lines += [f"relation step_{m}(cell, cell);\nrelation has_{m}(cell);\n" for m in MOVES]
    lines += [_pairs("step_up", ((low, up) for up, low in world.is_above)),
              "step_down(X, Y) :- step_up(Y, X).\n",
              _pairs("step_right", ((left, right) for right, left in world.is_at_right)),
              "step_left(X, Y) :- step_right(Y, X).\n", "same_cell(X, X) :- cell(X).\n"]
    for m in MOVES:
        lines += [f"has_{m}(X) :- step_{m}(X, Y).\nnear(X, Y) :- step_{m}(X, Y).\n",
                  f"{m} may cause robot_loc = Y if robot_loc = X, step_{m}(X, Y).\n",
                  f"{m} may cause robot_loc = X if robot_loc = X.\n",
                  f"impossible {m} if robot_loc = X, not has_{m}(X).\n",
                  f"transition {m}: step_{m} = p_move"
                  + (", same_cell = 1 - p_move;\n" if world.p_move < 1 else ";\n")]
    lines.append("observation up, down, left, right: same_cell = seen"
                 + (", near = 1 - seen;\nrenormalize observations;\n" if world.seen < 1
                    else ";\n"))
    return "".join(lines)


def _render_load(load: Load) -> str:
    lines = [
        "\n% a box the robot may pick up at some cells and carry through most doorways\n",
        f"let p_pick = {load.p_pick!r};\n", f"let accuracy = {load.accuracy!r};\n",
        "sort load = {nothing, box};\n", "var holding : load;\n", "obs holding : load;\n",
        "action pick, drop modifies holding;\n",
        "relation same_load(load, load);\nrelation other_load(load, load);\n",
        "relation gets(load, load);\nrelation loses(load, load);\nrelation pick_cell(cell);\n",
        "pairs gets = {(nothing, box)};\npairs loses = {(box, nothing)};\n",
        _pairs("pick_cell", ((c,) for c in load.pick_cells)),
        "same_load(X, X) :- load(X).\nother_load(X, Y) :- load(X), load(Y), X != Y.\n",
        "pick may cause holding = box.\npick may cause holding = V if holding = V.\n",
        "drop causes holding = nothing.\n",
        "impossible pick if robot_loc = X, not pick_cell(X).\n",
        "impossible pick if holding = box.\nimpossible drop if holding = nothing.\n",
    ]
    lines += [f"impossible {m} if robot_loc = {c}, holding = box.\n" for c, m in load.blocked]
    lines += [f"never robot_loc = {c}, holding = box.\n" for c in load.no_box]
    pick = "gets = 1" if load.p_pick == 1 else "gets = p_pick, same_load = 1 - p_pick"
    seen = ("same_load = 1" if load.accuracy == 1
            else "same_load = accuracy, other_load = 1 - accuracy")
    lines += [f"transition pick: {pick};\n", "transition drop: loses = 1;\n",
              f"observation pick, drop: {seen};\n"]
    return "".join(lines)


# ---- the property ------------------------------------------------------------------------------
@dataclass
class Outcome:
    """What trying one world found. ``problems``: the world broke a property (lint errors, a
    failed compile, a model unlike the drawing); ``errors``: internal errors (tracebacks)."""

    world: DrawnWorld
    problems: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    requests: int = 0
    #: HP's episodes and successes (the figures the bench's bar is about)
    episodes: int = 0
    successes: int = 0
    failures: dict[str, int] = field(default_factory=dict)
    #: every planner's (successes, episodes), HP's included
    planners: dict[str, list[int]] = field(default_factory=dict)
    connected: bool = False
    #: requests across a cut, refused before acting (as they must be)
    refused: int = 0

    @property
    def ok(self) -> bool:
        return not self.problems and not self.errors


def try_world(world: DrawnWorld, *, episodes: int = 1, seed: int = 0, folder: Path | None = None,
              planners: tuple[str, ...] = ("hp",), **options) -> Outcome:
    """Lint, compile and run ``world``'s requests (``episodes`` each, with each of
    ``planners``: ``hp``, ``fp``, ``tlp``); ``options`` go to :func:`khc.compile_file`. The
    ``.kh`` file is written to ``folder`` (default: a temporary one)."""
    if folder is None:
        with tempfile.TemporaryDirectory() as tmp:
            return try_world(world, episodes=episodes, seed=seed, folder=Path(tmp),
                             planners=planners, **options)
    path = Path(folder) / f"{world.name}.kh"
    path.write_text(render(world), encoding="utf-8")
    out = Outcome(world)
    try:
        _try(world, path, out, episodes, seed, planners, options)
    except Exception:  # anything escaping khc is an internal error: keep it, with its world
        out.errors.append(traceback.format_exc())
    return out


def _try(world: DrawnWorld, path: Path, out: Outcome, episodes: int, seed: int,
         planners: tuple[str, ...], options) -> None:
    import numpy as np
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    import khc
    from khc.diagnostics import DISCONNECTED_STATES, SPLIT_NODE
    from khc.errors import UnreachableGoal
    from khc.hierarchy.compile import CompileError
    from khc.pipeline import lint_file
    from khc.run.episodes import ShortestPaths
    from khc.run.planners import planner
    from khc.run.policy import RunLimits, goal_index
    from khc.run.reachable import request_reach
    from khc.run.runner import run_episode

    diagnostics = lint_file(path)
    errors = [d for d in diagnostics if d.is_error]
    if errors:
        out.problems.append("lint: " + "; ".join(f"{d.code} {d.message}" for d in errors))
        return
    if any(d.code == DISCONNECTED_STATES for d in diagnostics) != world.cut:
        out.problems.append(f"lint: {'no ' if world.cut else ''}{DISCONNECTED_STATES} "
                            f"on a {'cut' if world.cut else 'connected'} world")
    # KH805 is said of a connected world only: with one variable, for each abstract value the
    # drawing splits; with a box, of nodes of the state space tree (``A2-box``), which the
    # box's own rules may split where the cells are whole (tests/test_split.py checks those),
    # so there every node the drawing splits must be among them
    split = {m.group(1) for d in diagnostics if d.code == SPLIT_NODE
             and (m := re.match(r"the (?:values|states) under ([^\s-]+)\S* cannot", d.message))}
    expected = set() if world.cut else split_nodes(world)
    if split != expected if world.load is None else not expected <= split:
        out.problems.append(f"lint: {SPLIT_NODE} at {sorted(split)}, but the drawing splits "
                            f"{sorted(expected)}")
    try:
        h = khc.compile_file(path, cache_dir=False, **options)
    except CompileError as exc:
        out.problems.append("compile: " + "; ".join(f"{d.code} {d.message}"
                                                    for d in exc.diagnostics if d.is_error))
        return
    # every abstract action is what its digest says: the build takes digests, numberings and
    # keys from earlier actions with the same inputs (a reader rebuilds and checks each one)
    from khc.hierarchy.build import local_digest

    for aa in h.actions:
        if local_digest(aa.local, h.models[aa.level + 1].steps) != aa.digest:
            out.problems.append(f"abstract action {aa.name}: its rebuilt local POMDP is not "
                                "the one its digest records")
    model = h.bottom.model
    if tuple(model.states) != world.states:
        out.problems.append(f"states {list(model.states)} are not the drawing's "
                            f"{list(world.states)}")
        return
    moves = {(model.states[s], model.states[t]) for a in range(model.n_actions)
             for s, t in zip(*sp.csr_array(model.T[a]).nonzero()) if s != t}
    if moves != world.moves():
        out.problems.append(f"one-step moves differ from the drawing's: extra "
                            f"{sorted(moves - world.moves())}, missing "
                            f"{sorted(world.moves() - moves)}")
    support = sum(sp.csr_array(t) for t in model.T)
    out.connected = connected_components(support, directed=True, connection="strong")[0] == 1
    if out.connected == world.cut:
        out.problems.append(f"the bottom POMDP is {'' if out.connected else 'not '}strongly "
                            f"connected, the drawing {'is cut' if world.cut else 'is not'}")
    paths = ShortestPaths(model)
    cache: dict = {}
    rng = np.random.default_rng(seed)
    chosen = {kind: planner(kind, h, cache) for kind in planners}
    for goal, start, belief in world.requests:
        out.requests += 1
        g, s = goal_index(h, goal), goal_index(h, start)
        if goal not in world.reachable(start):  # a known start: refused before acting
            try:
                request_reach(model, g, start=s)
            except UnreachableGoal:
                out.refused += 1
            else:
                out.problems.append(f"request {goal} from {start} is not refused, but the "
                                    "drawing has no path")
            continue
        if belief == "uniform":  # warned about exactly when some state cannot reach the goal
            unable = any(goal not in world.reachable(t) for t in world.states)
            warned = request_reach(model, g, belief=np.full(model.n_states, 1.0)).warning
            if unable != (warned is not None):
                out.problems.append(f"a uniform belief towards {goal} is "
                                    f"{'not ' if warned is None else ''}warned about, but "
                                    f"{'some' if unable else 'no'} state cannot reach it")
        for kind, run_with in chosen.items():
            tally = out.planners.setdefault(kind, [0, 0])
            for _ in range(episodes):
                ep, _policy = run_episode(h, g, s, belief=belief, rng=rng, limits=RunLimits(),
                                          cache=cache, paths=paths, planner=run_with)
                tally[0] += ep.success
                tally[1] += 1
                if kind != "hp":
                    continue
                out.episodes += 1
                out.successes += ep.success
                if not ep.success:  # one of khc.run.FAILURES
                    out.failures[ep.failure] = out.failures.get(ep.failure, 0) + 1
