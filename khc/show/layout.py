"""Where each bottom state of a world is drawn: a grid found from its neighbourhood pairs, or a
graph of its most likely transitions (docs/show.md).

A world (a ``.kh`` through khc's own parse → check → ground → weigh pipeline, or a compiled
``.hpomdp`` through :func:`khc.hierarchy.load.load`) is read once into a :class:`World`; then
:func:`build_layout` places it. The KB writes no coordinates: a world of one state variable
whose values are related by the grid relations of :data:`GRID_RELATIONS` (the navigation
module's ``is_above`` / ``is_at_right``), or whose bottom POMDP has the moves of
:data:`GRID_ACTIONS` (a ``.hpomdp``, which keeps no pairs), gets a grid *embedding*: every pair
says where one cell lies relative to another, and the pairs are placed in the order they are
written with a union-find that keeps each cell's offset from its component's root. A pair that
contradicts those before it (A above B and B above A, a cycle that does not close, two cells
on one place) is the diagnostic KH806 at the pair's span, and the world is drawn as a graph
instead. Components the pairs do not join are laid out side by side, largest first.

Everything else is the world's own data: the hierarchy path of each state comes from the state
space tree (:func:`khc.hierarchy.sst.build_sst`, the compile's), the cells that cannot be
reached from the rest or cannot get back to it from :mod:`khc.pomdp.reach` (the parts KH804
reports), the graph form's edges from :func:`khc.run.episodes.most_likely_graph` (those
``khc run`` counts shortest paths on) and its positions from networkx's spring layout, one
hierarchy group at a time.

>>> # lay = layout("examples/paper12.kh"); lay.cell("C12").path  ->  ('C12', 'S6', 'R3', 'B2')
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from khc import diagnostics as D
from khc.diagnostics import Diagnostic, Note, Span
from khc.errors import InputError, KhcError

if TYPE_CHECKING:  # numpy, scipy and the pipeline are imported when a world is read
    from khc.hierarchy.sst import SST
    from khc.weigh import Bottom

#: Relations whose pairs place cells on a grid: ``R(Y, X)`` puts Y at X + (columns, rows),
#: rows counted downwards (the navigation module: ``is_above(Y, X)``, Y directly above X).
GRID_RELATIONS: dict[str, tuple[int, int]] = {"is_above": (0, -1), "is_at_right": (1, 0)}
#: Actions whose one possible move (other than staying) goes that far on the grid: how a
#: compiled ``.hpomdp``, which keeps no pairs, is embedded.
GRID_ACTIONS: dict[str, tuple[int, int]] = {"up": (0, -1), "down": (0, 1), "left": (-1, 0),
                                            "right": (1, 0)}
#: KH806 diagnostics reported at most (the first contradictions in the pairs' order).
CONFLICTS_SHOWN = 3
#: Columns left empty between two components of the grid the pairs do not join.
COMPONENT_GAP = 1
#: the graph form's spring weight of an edge inside one top-level node, against 1 across
GROUP_PULL = 3.0


class WorldError(KhcError):
    """The world cannot be read: a ``.kh`` with errors (``diagnostics`` says which; the CLI
    prints them and exits 1)."""

    exit_code = 1

    def __init__(self, path: str, diagnostics: tuple[Diagnostic, ...]) -> None:
        n = sum(d.is_error for d in diagnostics)
        super().__init__(f"{path}: {n} error(s) in the knowledge base")
        self.diagnostics = diagnostics


@dataclass(frozen=True, slots=True)
class GridPair:
    """One neighbourhood fact: bottom state ``first`` lies at ``second`` + ``offset``
    (columns, rows downwards). ``relation`` is the KB relation (``is_above``) or, from a
    ``.hpomdp``, the action (``up``: ``first`` is where it leads from ``second``); ``span``
    the pair's place in the ``.kh`` (``None`` for an action)."""

    relation: str
    first: int
    second: int
    offset: tuple[int, int]
    span: Span | None = None

    def text(self, names) -> str:
        a, b = names[self.first], names[self.second]
        if self.span is None:
            return f"'{self.relation}' from {b} to {a}"
        return f"{self.relation}({a}, {b})"


@dataclass(frozen=True, eq=False)
class World:
    """A world read for drawing: its bottom POMDP, its state space tree (``None`` for a world
    without a hierarchy) and its grid pairs (empty when it has none)."""

    path: str
    #: ``kh`` or ``hpomdp``
    kind: str
    bottom: Bottom
    sst: SST | None
    pairs: tuple[GridPair, ...]
    #: what the pairs come from, in words (``pairs is_above, is_at_right``), or ``None``
    grid_source: str | None
    #: the check's warnings about a ``.kh`` (KH804 for a world cut in two, ...)
    diagnostics: tuple[Diagnostic, ...] = ()

    @property
    def model(self):
        return self.bottom.model


@dataclass(frozen=True, slots=True)
class Cell:
    """One bottom state as drawn. ``x`` is its column and ``y`` its row (downwards) in the grid
    form, integers there; in the graph form the layout's coordinates (same orientation)."""

    index: int
    name: str
    x: float
    y: float
    #: its hierarchy path, bottom first and the root left out: ``('C12', 'S6', 'R3', 'B2')``
    path: tuple[str, ...]
    #: its part (strongly connected component of the possible transitions; 0 the largest)
    part: int
    #: no sequence of actions leads to it from the largest part
    unreachable: bool
    #: no sequence of actions leads from it back to the largest part
    no_way_out: bool

    @property
    def cut(self) -> bool:
        """Outside the largest part, whichever way."""
        return self.unreachable or self.no_way_out


@dataclass(frozen=True, slots=True)
class Group:
    """A node of the state space tree above the bottom: ``level`` its depth (1 the top level
    below the root), ``cells`` the bottom states under it."""

    level: int
    name: str
    cells: tuple[int, ...]


@dataclass(frozen=True, slots=True)
class Layout:
    """Where every bottom state of a world is drawn, and what is drawn between them.

    ``cells[i]`` is bottom state ``i``. In the ``grid`` form ``edges`` are the pairs
    (unordered, ``a < b``) and ``walls`` the grid-adjacent cells between which no action moves
    (no pair, or one the world's conditions forbid); in
    the ``graph`` form ``edges`` are the most likely transitions (``a`` to ``b``, directed) and
    there are no walls. ``groups`` are the hierarchy's nodes, top level first, ``depth`` the
    number of levels below the root (the bottom's depth; 1 for a world without hierarchy).
    ``diagnostics`` say why a world with grid pairs is drawn as a graph (KH806)."""

    path: str
    kind: Literal["grid", "graph"]
    cells: tuple[Cell, ...]
    edges: tuple[tuple[int, int], ...]
    walls: tuple[tuple[int, int], ...]
    groups: tuple[Group, ...]
    depth: int
    grid_source: str | None = None
    diagnostics: tuple[Diagnostic, ...] = ()
    #: the graph form's edges' actions (``left, right``), one string per edge; empty for a grid
    edge_actions: tuple[str, ...] = ()
    _by_name: dict = field(init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_by_name", {c.name: c.index for c in self.cells})

    def cell(self, name: str) -> Cell:
        """The cell of a bottom state by its name (``KeyError`` if none)."""
        return self.cells[self._by_name[name]]

    def index(self, name: str) -> int:
        return self._by_name[name]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.cells)

    def level_names(self, level: int) -> tuple[str, ...]:
        """Each cell's node at ``level`` (1 .. depth; ``depth`` is the cell itself)."""
        return tuple(c.path[self.depth - level] for c in self.cells)

    def as_dict(self) -> dict:
        """Plain JSON data (for the HTML viewer and tools): the same fields, cells as dicts."""
        return {"path": self.path, "kind": self.kind, "depth": self.depth,
                "grid_source": self.grid_source,
                "cells": [{"index": c.index, "name": c.name, "x": c.x, "y": c.y,
                           "path": list(c.path), "part": c.part, "unreachable": c.unreachable,
                           "no_way_out": c.no_way_out} for c in self.cells],
                "edges": [list(e) for e in self.edges], "edge_actions": list(self.edge_actions),
                "walls": [list(w) for w in self.walls],
                "groups": [{"level": g.level, "name": g.name, "cells": list(g.cells)}
                           for g in self.groups],
                "diagnostics": [f"{d.span}: {d.code} {d.message}" for d in self.diagnostics]}


# ------------------------------------------------------------------------------ reading
def load_world(path: str | Path) -> World:
    """Read a ``.kh`` world (raises :class:`WorldError` with its diagnostics when it has
    errors) or a ``.hpomdp`` artefact (:class:`khc.errors.InputError` when unreadable)."""
    path = str(path)
    if path.endswith(".hpomdp"):
        return _from_artefact(path)
    if not Path(path).is_file():
        raise InputError("no such file", path=path)
    return _from_kh(path)


def _from_kh(path: str) -> World:
    from khc.check.checker import check_loaded
    from khc.check.loader import load
    from khc.pipeline import bottom_pomdp

    loaded = load(path)
    checked = check_loaded(loaded)
    if checked.kb is None or checked.kb.kind != "world":
        if checked.kb is not None:
            raise InputError("a module, not a world: nothing to draw", path=path)
        raise WorldError(path, checked.diagnostics)
    result = bottom_pomdp(path, checked=checked, loaded=loaded)
    if result.bottom is None:
        raise WorldError(path, result.diagnostics)
    kb, bottom = checked.kb, result.bottom
    sst = None
    if kb.hierarchy is not None and result.parent:
        from khc.hierarchy.sst import HierarchyError, build_sst

        try:
            sst = build_sst(bottom, kb.hierarchy.variable, result.parent)
        except HierarchyError:   # a flat hierarchy: the world is drawn without levels
            sst = None
    pairs, source = _kb_pairs(kb, bottom, loaded.files)
    return World(path, "kh", bottom, sst, pairs, source, result.diagnostics)


def _kb_pairs(kb, bottom: Bottom, files) -> tuple[tuple[GridPair, ...], str | None]:
    """The grid relations' pairs in the files' text, in their order, as bottom states."""
    from khc.syntax import ast as A

    if len(bottom.variables) != 1:
        return (), None
    variable = bottom.variables[0]
    sort = kb.variables[variable].sort
    relations = [r for r in GRID_RELATIONS if r in kb.relations
                 and kb.relations[r].sorts == (sort, sort)]
    if not relations:
        return (), None
    value_index = {v: i for i, v in enumerate(bottom.values[variable])}
    state_of = {int(v): s for s, v in enumerate(bottom.state_values[:, 0])}
    out: list[GridPair] = []
    for file in files:
        for stmt in file.statements:
            if not isinstance(stmt, A.PairsStmt) or stmt.relation.text not in relations:
                continue
            offset = GRID_RELATIONS[stmt.relation.text]
            values, spans = stmt.rows()
            for row, span in zip(values, spans):
                if len(row) != 2:
                    continue
                a, b = (state_of.get(value_index.get(v, -1)) for v in row)
                if a is None or b is None or a == b:   # a value no state has, or (x, x)
                    continue
                out.append(GridPair(stmt.relation.text, a, b, offset, span))
    if not out:
        return (), None
    return tuple(out), "pairs " + ", ".join(relations)


def _from_artefact(path: str) -> World:
    from khc.hierarchy.load import load

    h = load(path)
    pairs = _action_pairs(h.bottom)
    source = "actions " + ", ".join(a for a in GRID_ACTIONS if a in h.bottom.model.actions) \
        if pairs else None
    return World(path, "hpomdp", h.bottom, h.sst, pairs, source)


def _action_pairs(bottom: Bottom) -> tuple[GridPair, ...]:
    """From the moves of :data:`GRID_ACTIONS`: where each one's only move (other than
    staying) leads. Empty unless the world has one variable, every such action, and no
    action of them leads anywhere else than one cell."""
    import numpy as np
    import scipy.sparse as sp

    model = bottom.model
    if len(bottom.variables) != 1 or not set(GRID_ACTIONS) <= set(model.actions):
        return ()
    out: list[GridPair] = []
    for name, offset in GRID_ACTIONS.items():
        coo = sp.coo_array(model.T[model.actions.index(name)])
        keep = (coo.data > 0) & (coo.row != coo.col)
        src, dst = coo.row[keep].astype(np.int64), coo.col[keep].astype(np.int64)
        if len(np.unique(src)) != len(src):    # a move with two possible targets: no grid
            return ()
        for s, t in sorted(zip(src.tolist(), dst.tolist())):
            out.append(GridPair(name, t, s, offset))
    return tuple(out)


# ------------------------------------------------------------------------------ the embedding
@dataclass(frozen=True, slots=True)
class Embedding:
    """The grid positions the pairs give (``None`` where they contradict each other) and the
    KH806 diagnostics that say where."""

    positions: tuple[tuple[int, int], ...] | None
    diagnostics: tuple[Diagnostic, ...]


def embed(world: World) -> Embedding:
    """Place every bottom state on the grid from ``world.pairs`` (see the module's
    docstring); components the pairs do not join stand side by side, largest first."""
    n = world.model.n_states
    parent = list(range(n))
    offset = [(0, 0)] * n          # position relative to the parent
    #: each root's cells by their position relative to it
    occupied: dict[int, dict[tuple[int, int], int]] = {s: {(0, 0): s} for s in range(n)}
    placed_by: dict[int, GridPair] = {}   # the pair that first placed a cell beside another
    diags: list[Diagnostic] = []

    def find(s: int) -> tuple[int, tuple[int, int]]:
        path = []
        while parent[s] != s:
            path.append(s)
            s = parent[s]
        root, acc = s, (0, 0)
        for t in reversed(path):    # compress: every cell on the path points at the root
            acc = (acc[0] + offset[t][0], acc[1] + offset[t][1])
            parent[t], offset[t] = root, acc
        return root, offset[path[0]] if path else (0, 0)

    for pair in world.pairs:
        (ra, pa), (rb, pb) = find(pair.first), find(pair.second)
        want = (pb[0] + pair.offset[0], pb[1] + pair.offset[1])   # first's place in rb's frame
        if ra == rb:
            if pa != want:
                diags.append(_conflict(world, pair, (pa[0] - pb[0], pa[1] - pb[1]), placed_by))
        else:
            # put the smaller component into the larger's frame; a cell landing on another
            # is a conflict, and the pair is not used
            if len(occupied[ra]) > len(occupied[rb]):
                small, big, shift = rb, ra, (pa[0] - want[0], pa[1] - want[1])
            else:
                small, big, shift = ra, rb, (want[0] - pa[0], want[1] - pa[1])
            moved = {(p[0] + shift[0], p[1] + shift[1]): s for p, s in occupied[small].items()}
            clash = next((p for p in moved if p in occupied[big]), None)
            if clash is not None:
                diags.append(_clash(world, pair, moved[clash], occupied[big][clash], placed_by))
            else:
                parent[small], offset[small] = big, shift
                occupied[big].update(moved)
                del occupied[small]
                placed_by.setdefault(pair.first, pair)
                placed_by.setdefault(pair.second, pair)
        if len(diags) >= CONFLICTS_SHOWN:
            break
    if diags:
        return Embedding(None, tuple(diags))
    # components side by side, largest first (ties: by their first state)
    comps = sorted(occupied.items(), key=lambda kv: (-len(kv[1]), min(kv[1].values())))
    positions: list[tuple[int, int]] = [(0, 0)] * n
    left = 0
    for _, cells in comps:
        c0 = min(p[0] for p in cells)
        r0 = min(p[1] for p in cells)
        for p, s in cells.items():
            positions[s] = (p[0] - c0 + left, p[1] - r0)
        left += max(p[0] for p in cells) - c0 + 1 + COMPONENT_GAP
    return Embedding(tuple(positions), ())


def _where(d: tuple[int, int]) -> str:
    """``1 row above``, ``2 columns to the right and 1 row below``, ``on the place of``: where
    an offset puts a cell relative to the one named after it."""
    cols = f"{abs(d[0])} column{'s' if abs(d[0]) != 1 else ''} to the " \
        f"{'right' if d[0] > 0 else 'left'}" if d[0] else ""
    rows = f"{abs(d[1])} row{'s' if abs(d[1]) != 1 else ''} " \
        f"{'below' if d[1] > 0 else 'above'}" if d[1] else ""
    if cols and rows:
        return f"{cols} and {rows}"
    return rows or (cols + " of" if cols else "on the place of")


def _span(world: World, pair: GridPair | None) -> Span:
    from khc.check.loader import file_span

    return pair.span if pair is not None and pair.span is not None else file_span(world.path)


def _placing_note(world: World, placed_by: dict, cell: int) -> tuple[Note, ...]:
    pair = placed_by.get(cell)
    if pair is None:
        return ()
    return (Note(f"{world.model.states[cell]} was placed by {pair.text(world.model.states)}",
                 pair.span),)


def _conflict(world: World, pair: GridPair, actual: tuple[int, int],
              placed_by: dict) -> Diagnostic:
    names = world.model.states
    a, b = names[pair.first], names[pair.second]
    return Diagnostic.make(
        D.NON_GRID_PAIRS,
        f"{pair.text(names)} cannot lie on a grid with the pairs before it: they put {a} "
        f"{_where(actual)} {b}, this pair puts it {_where(pair.offset)} it",
        _span(world, pair), notes=_placing_note(world, placed_by, pair.first),
        hint="khc show draws the world as a graph of its moves instead; if the world is a "
             "grid, one of these pairs is wrong")


def _clash(world: World, pair: GridPair, landing: int, there: int,
           placed_by: dict) -> Diagnostic:
    names = world.model.states
    return Diagnostic.make(
        D.NON_GRID_PAIRS,
        f"{pair.text(names)} cannot lie on a grid with the pairs before it: with it "
        f"{names[landing]} and {names[there]} fall on one place",
        _span(world, pair), notes=_placing_note(world, placed_by, there),
        hint="khc show draws the world as a graph of its moves instead; if the world is a "
             "grid, one of these pairs is wrong")


# ------------------------------------------------------------------------------ the layout
def layout(path: str | Path) -> Layout:
    """:func:`build_layout` of :func:`load_world`."""
    return build_layout(load_world(path))


def build_layout(world: World, *, seed: int = 0) -> Layout:
    """The grid form when the world's pairs embed, else the graph form (``seed``: the
    graph layout's, so the same world gives the same picture)."""
    import numpy as np

    from khc.pomdp.reach import parts, reaches, transition_graph

    model = world.model
    n = model.n_states
    graph = transition_graph(model.T)
    found = parts(graph)
    main = int(found.members(0)[0])
    unreachable = ~reaches(graph, main)
    no_way_out = ~reaches(transition_graph(model.T, reverse=True), main)
    paths, groups, depth = _hierarchy(world)
    diags: tuple[Diagnostic, ...] = ()
    if world.pairs:
        emb = embed(world)
        diags = emb.diagnostics
    if world.pairs and emb.positions is not None:
        xy = np.asarray(emb.positions, dtype=np.float64)
        edges = sorted({(min(p.first, p.second), max(p.first, p.second)) for p in world.pairs})
        coo = graph.tocoo()
        moves = {(min(a, b), max(a, b)) for a, b in zip(coo.row.tolist(), coo.col.tolist())}
        walls = _walls(emb.positions, moves)
        kind = "grid"
        actions: tuple[str, ...] = ()
    else:
        edges, actions = _likely_edges(model)
        xy = _graph_positions(n, edges, groups, seed)
        walls = []
        kind = "graph"
    cells = tuple(Cell(s, model.states[s], float(xy[s, 0]), float(xy[s, 1]), paths[s],
                       int(found.label[s]), bool(unreachable[s]), bool(no_way_out[s]))
                  for s in range(n))
    return Layout(world.path, kind, cells, tuple(edges), tuple(walls), groups, depth,
                  world.grid_source if kind == "grid" else None, diags, actions)


def _hierarchy(world: World) -> tuple[list[tuple[str, ...]], tuple[Group, ...], int]:
    """Each state's path (bottom first, root left out), the groups top level first, and
    the depth."""
    import numpy as np

    names = world.model.states
    sst = world.sst
    if sst is None:
        return [(s,) for s in names], (), 1
    per_level = {d: sst.ancestor_map(d) for d in range(1, sst.depth)}
    paths = [tuple([names[s]] + [sst.levels[d].names[per_level[d][s]]
                                 for d in range(sst.depth - 1, 0, -1)])
             for s in range(len(names))]
    groups = []
    for d in range(1, sst.depth):
        anc = per_level[d]
        order = np.argsort(anc, kind="stable")
        bounds = np.searchsorted(anc[order], np.arange(sst.levels[d].size + 1))
        for i, name in enumerate(sst.levels[d].names):
            members = order[bounds[i]:bounds[i + 1]]
            if len(members):
                groups.append(Group(d, name, tuple(int(s) for s in members)))
    return paths, tuple(groups), sst.depth


def _walls(positions, moves: set[tuple[int, int]]) -> list[tuple[int, int]]:
    """Grid-adjacent cells (right or below) between which no action moves, either way
    (``moves``: the pairs ``(a, b)``, ``a < b``, of the possible transitions): where a pair is
    missing, and where the world's conditions forbid the move a pair would allow."""
    at = {p: s for s, p in enumerate(positions)}
    out = []
    for s, (c, r) in enumerate(positions):
        for nb in ((c + 1, r), (c, r + 1)):
            t = at.get(nb)
            if t is not None and (min(s, t), max(s, t)) not in moves:
                out.append((s, t))
    return sorted(out)


def _likely_edges(model) -> tuple[list[tuple[int, int]], tuple[str, ...]]:
    """The most likely transitions (:func:`khc.run.episodes.most_likely_successors` of each
    action, where it is another state), one edge per (state, successor) with the actions
    that lead there."""
    import numpy as np

    from khc.run.episodes import most_likely_successors

    states = np.arange(model.n_states)
    by_edge: dict[tuple[int, int], list[str]] = {}
    for name, t in zip(model.actions, model.T):
        succ = most_likely_successors(t)
        for a in np.flatnonzero(succ != states).tolist():
            by_edge.setdefault((a, int(succ[a])), []).append(name)
    edges = sorted(by_edge)
    return edges, tuple(", ".join(by_edge[e]) for e in edges)


def _graph_positions(n: int, edges: list[tuple[int, int]], groups: tuple[Group, ...],
                     seed: int):
    """networkx's spring layout of the states, a state's edges to states of its own
    top-level node weighted :data:`GROUP_PULL` times the others (so each node's states lie
    together), seeded; rows downwards."""
    import networkx as nx
    import numpy as np

    top = np.full(n, -1)
    for i, g in enumerate(g for g in groups if g.level == 1):
        top[list(g.cells)] = i
    graph = nx.Graph()
    graph.add_nodes_from(range(n))
    for a, b in edges:
        graph.add_edge(a, b, weight=GROUP_PULL if top[a] == top[b] else 1.0)
    pos = nx.spring_layout(graph, seed=seed, weight="weight", scale=0.6 * np.sqrt(n))
    xy = np.array([pos[s] for s in range(n)], dtype=np.float64)
    return xy - xy.min(axis=0)
