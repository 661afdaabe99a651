"""The trace viewer: one self-contained HTML file for a world and a run (``khc show WORLD
--trace run.jsonl -o run.html``).

The page needs no server and fetches nothing: the CSS, the JavaScript and the *scene* (the map
and every step of the run, as JSON) are written into it, and the script draws the map as SVG
in the browser. Python decides everything about the picture (positions, walls, outlines,
which cell is which state); the script only draws the scene and steps through it, so what a
step shows is what the scene says, and a test can check the page against the scene.

The scene (a JSON object, checked by :func:`check_scene`):

``title``, ``subtitle``
    text for the page's header.
``notes``
    lines under it (optional): the world's warnings, and why it is not drawn on a grid.
``form``
    ``"grid"``: each cell a unit square at column ``x``, row ``y`` (row 0 at the top);
    ``"graph"``: each state a disc centred at ``(x + 0.5, y + 0.5)``, joined by ``edges``.
``width``, ``height``
    the drawing's extent in cell units.
``cells``
    one ``{"name", "x", "y", "path", "cut"?, "group"?}`` per bottom state, in the bottom
    POMDP's state order; ``path`` is its hierarchy path, top level first (shown in the
    tooltip), ``cut`` whether it is cut off from the rest of the world (hatched).
``walls``
    ``[x1, y1, x2, y2]`` segments in cell units (grid lines between neighbouring positions
    that are not connected).
``edges``
    ``[i, j]`` pairs of cell indices (graph form).
``outlines``
    ``{"level", "segments", "name"?}``: the boundaries of the hierarchy's regions at a level
    (1 = top), drawn thickest for the top level (grid form).
``groups``
    the top level's node names (graph form; optional): a cell's ``"group"`` indexes them,
    and its disc's edge has that group's colour.
``open``
    the index in ``episodes`` of the episode the page shows first (optional, default 0).
``episodes``
    one ``{"episode", "start", "goal", "outcome", "failure", "steps"}`` per episode of the
    trace; each step ``{"step", "action", "observation", "state", "likely", "control",
    "most_likely", "belief"}``: ``state`` and ``likely`` are cell indices (or null where not
    known), ``control`` the policies in control top first, ``most_likely`` the trace's most
    likely node per level, ``belief`` ``{"i": [cell indices], "p": [probabilities]}`` with
    the cells under :data:`BELIEF_FLOOR` of the step's largest left out (a 10,000-cell
    belief is mostly zeros).
"""

from __future__ import annotations

import math
import re
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import jinja2
from markupsafe import Markup

from khc import __version__

if TYPE_CHECKING:
    import numpy as np

    from khc.show.layout import Layout, World
    from khc.show.trace import Episode, Trace

__all__ = ["SceneError", "check_scene", "render", "scene", "page", "write"]

# probabilities below this share of the step's largest are not written: the heat map's
# colours are shares of the largest, so they would be white anyway, and they would make a
# long run's page grow with the number of cells times the number of steps. (A share, not a
# probability: a uniform belief over 50,000 cells is 2e-5 everywhere, and must be drawn.)
BELIEF_FLOOR = 1e-4
# significant digits kept for a written probability
BELIEF_DIGITS = 4


class SceneError(ValueError):
    """A scene that the viewer cannot draw (a bug in what built it, not a user error)."""


def _template_text(name: str) -> str:
    return resources.files("khc.show").joinpath("templates", name).read_text(encoding="utf-8")


def _environment() -> jinja2.Environment:
    # PackageLoader reads through importlib.resources: an installed khc finds its templates
    # inside the wheel as this checkout finds them under khc/show/templates/
    return jinja2.Environment(loader=jinja2.PackageLoader("khc.show", "templates"),
                              autoescape=True, undefined=jinja2.StrictUndefined,
                              keep_trailing_newline=True)


def sparse_belief(b) -> dict:
    """``{"i": [...], "p": [...]}`` for a belief vector: the cells holding at least
    :data:`BELIEF_FLOOR` of the largest belief, each probability rounded to
    :data:`BELIEF_DIGITS` significant digits.

    >>> sparse_belief([0.0, 0.75, 0.25, 0.00001])
    {'i': [1, 2], 'p': [0.75, 0.25]}
    """
    import numpy as np

    b = np.asarray(b, dtype=float)
    top = b.max() if b.size else 0.0
    if top <= 0:
        return {"i": [], "p": []}
    i = np.flatnonzero(b >= BELIEF_FLOOR * top)
    p = b[i]
    scale = 10.0 ** (BELIEF_DIGITS - 1 - np.floor(np.log10(p)))
    return {"i": i.tolist(), "p": (np.round(p * scale) / scale).tolist()}


def check_scene(scene: dict) -> None:
    """Raise :class:`SceneError` where the viewer's script would draw nonsense or fail:
    missing keys, indices out of range, probabilities outside [0, 1], mismatched belief
    lists. A scene that passes draws every step."""
    for key in ("title", "subtitle", "form", "width", "height", "cells", "episodes"):
        if key not in scene:
            raise SceneError(f"the scene has no {key!r}")
    if scene["form"] not in ("grid", "graph"):
        raise SceneError(f"the scene's form is {scene['form']!r}, not 'grid' or 'graph'")
    n = len(scene["cells"])
    if n == 0:
        raise SceneError("the scene has no cells")
    for c in scene["cells"]:
        if not all(k in c for k in ("name", "x", "y")):
            raise SceneError(f"cell {c!r} lacks a name or a position")
    for i, j in scene.get("edges", []):
        if not (0 <= i < n and 0 <= j < n):
            raise SceneError(f"edge {[i, j]} names a cell out of range (0..{n - 1})")
    if not scene["episodes"]:
        raise SceneError("the scene has no episode")
    if not 0 <= scene.get("open", 0) < len(scene["episodes"]):
        raise SceneError(f"the scene opens at episode {scene['open']}, out of range")
    for ep in scene["episodes"]:
        if not ep.get("steps"):
            raise SceneError(f"episode {ep.get('episode')} has no steps")
        for s in ep["steps"]:
            where = f"episode {ep.get('episode')}, step {s.get('step')}"
            for key in ("state", "likely"):
                v = s.get(key)
                if v is not None and not (isinstance(v, int) and 0 <= v < n):
                    raise SceneError(f"{where}: {key} {v!r} is not a cell index")
            b = s.get("belief")
            if b is None or len(b["i"]) != len(b["p"]):
                raise SceneError(f"{where}: the belief is missing or its lists differ in length")
            if any(not (0 <= i < n) for i in b["i"]):
                raise SceneError(f"{where}: the belief names a cell out of range")
            if any(not (0.0 <= p <= 1.0) or math.isnan(p) for p in b["p"]):
                raise SceneError(f"{where}: a belief probability is outside [0, 1]")


def render(scene: dict) -> str:
    """The page for ``scene``: HTML with the stylesheet, the script and the scene inline.

    The scene goes in a ``<script type="application/json">`` through jinja2's ``tojson``,
    which escapes ``<``, ``>``, ``&`` and ``'``: a state named ``</script>`` cannot end
    the element early.
    """
    check_scene(scene)
    template = _environment().get_template("viewer.html.j2")
    # the stylesheet and the script are not templates: passed as they are, never escaped
    return template.render(scene=scene, version=__version__,
                           css=Markup(_template_text("viewer.css")),
                           js=Markup(_template_text("viewer.js")))


# ------------------------------------------------------------------------------ the scene
def scene(world: World, lay: Layout, trace: Trace, *, belief="known",
          title: str | None = None, episode: int | None = None) -> dict:
    """The scene of ``trace`` on ``world`` as ``lay`` places it: every episode, each step's
    belief replayed through the run's filter (:func:`khc.show.trace.replay_beliefs`, from
    ``belief``: ``known``, ``uniform`` or a vector) and checked against the trace's most
    likely nodes (:func:`khc.show.trace.check_replay`), so a trace of another world is refused
    at its line (:class:`khc.show.trace.TraceError`) rather than drawn wrong.

    Step 0 of each episode is the belief before the first action (the start, if known).
    The page opens at the trace's episode numbered ``episode`` (default: its first)."""
    cells = [{"name": c.name, "x": c.x, "y": c.y, "path": list(reversed(c.path[1:])),
              "cut": c.cut} for c in lay.cells]
    grid = lay.kind == "grid"
    if grid:
        width = max(c.x for c in lay.cells) + 1
        height = max(c.y for c in lay.cells) + 1
        edges: list[list[int]] = []
    else:
        _spread(cells)
        if lay.depth > 1:       # the top level's node of each state, as its disc's edge
            tops = lay.level_names(1)
            groups = sorted(set(tops), key=_natural)
            for c, top in zip(cells, tops):
                c["group"] = groups.index(top)
        width = max(c["x"] for c in cells) + 1
        height = max(c["y"] for c in cells) + 1
        edges = sorted({(min(a, b), max(a, b)) for a, b in lay.edges if a != b})
        edges = [list(e) for e in edges]
    source = f"grid from its {lay.grid_source}" if grid else "graph of its most likely moves"
    return {
        "title": title or f"{Path(world.path).name}: {Path(trace.path).name}",
        "subtitle": f"{world.path} ({len(lay.cells)} states, drawn as a {source}); "
                    f"trace {trace.path}, {len(trace.episodes)} episode(s)",
        "notes": [f"{d.span}: {d.severity}[{d.code}]: {d.message}" for d in
                  sorted({*world.diagnostics, *lay.diagnostics}, key=lambda d: d.sort_key())],
        "form": lay.kind, "width": float(width), "height": float(height),
        "cells": cells, "edges": edges,
        "walls": _wall_segments(lay) if grid else [],
        "outlines": _outlines(lay) if grid else [],
        "groups": groups if not grid and lay.depth > 1 else [],
        "episodes": [_episode(world, lay, ep, belief, trace.path) for ep in trace.episodes],
        "open": 0 if episode is None else trace.episodes.index(trace.episode(episode)),
    }


#: the graph form's median distance from a state to its nearest one, in the viewer's units
#: (where a state's disc is 0.7 across)
GRAPH_SPACING = 1.6


def _spread(cells: list[dict]) -> None:
    """Scale the graph layout's coordinates (in place) so that a state's disc (the viewer
    draws one of diameter 0.7 per unit) rarely touches its nearest neighbour's: the spring
    layout's own scale depends on the group sizes, not on the discs."""
    import numpy as np
    from scipy.spatial import cKDTree

    if len(cells) < 2:
        return
    xy = np.array([[c["x"], c["y"]] for c in cells], dtype=np.float64)
    xy -= xy.min(axis=0)
    d, _ = cKDTree(xy).query(xy, k=2)
    nearest = float(np.median(d[:, 1]))
    if nearest > 0:
        xy *= GRAPH_SPACING / nearest
    for c, (x, y) in zip(cells, xy.round(3).tolist()):
        c["x"], c["y"] = x, y


def _wall_segments(lay: Layout) -> list[list[float]]:
    """A wall between two grid-adjacent cells is the grid line they share."""
    out = []
    for s, t in lay.walls:
        a, b = lay.cells[s], lay.cells[t]
        (x, y), (x2, y2) = sorted([(a.x, a.y), (b.x, b.y)])
        if y == y2:       # side by side: the vertical line between them
            out.append([x + 1, y, x + 1, y + 1])
        else:             # one above the other
            out.append([x, y + 1, x + 1, y + 1])
    return out


def _outlines(lay: Layout) -> list[dict]:
    """The hierarchy's region boundaries on the grid, per level: a grid line is drawn at the
    top level where the cells on its two sides differ (and at level 1 where one side is no
    cell: the world's outer edge), so each line is drawn once, as its coarsest boundary."""
    import numpy as np

    levels = lay.depth - 1                  # the levels above the bottom
    if levels < 1:
        return []
    xs = np.array([int(c.x) for c in lay.cells])
    ys = np.array([int(c.y) for c in lay.cells])
    # codes[d - 1, i]: cell i's node at level d, as an integer
    codes = np.empty((levels, len(lay.cells)), dtype=np.int64)
    for d in range(1, levels + 1):
        codes[d - 1] = np.unique(np.array(lay.level_names(d)), return_inverse=True)[1]
    # the grid padded by one empty row and column on every side
    grid = np.full((ys.max() + 3, xs.max() + 3), -1, dtype=np.int64)
    grid[ys + 1, xs + 1] = np.arange(len(lay.cells))
    out = []

    def level_between(a, b):
        """The first level where cells a and b differ (levels + 1: none; 1 where one side
        is empty and the other a cell; 0 where both are empty)."""
        both = (a >= 0) & (b >= 0)
        lv = np.where((a >= 0) ^ (b >= 0), 1, 0)
        if both.any():
            diff = codes[:, a[both]] != codes[:, b[both]]          # (levels, pairs)
            first = np.where(diff.any(axis=0), diff.argmax(axis=0) + 1, levels + 1)
            lv[both] = first
        return lv

    # vertical grid lines: between columns c and c + 1 of the padded grid
    left, right = grid[:, :-1], grid[:, 1:]
    vert = level_between(left.ravel(), right.ravel()).reshape(left.shape)
    # horizontal lines: between rows r and r + 1
    top, bottom = grid[:-1, :], grid[1:, :]
    horiz = level_between(top.ravel(), bottom.ravel()).reshape(top.shape)
    for d in range(1, levels + 1):
        r, c = np.nonzero(vert == d)        # padded row r, line after padded column c
        segs = [[float(cc), float(rr - 1), float(cc), float(rr)] for rr, cc in zip(r, c)]
        r, c = np.nonzero(horiz == d)
        segs += [[float(cc - 1), float(rr), float(cc), float(rr)] for rr, cc in zip(r, c)]
        if segs:
            names = sorted({g.name for g in lay.groups if g.level == d}, key=_natural)
            out.append({"level": d, "name": _level_name(d, names), "segments": segs})
    return out


#: a level's legend lists its nodes up to this many, then counts them
LEGEND_NAMES = 6


def _natural(name: str) -> list:
    """``S2`` before ``S10``."""
    return [(0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", name)]


def _level_name(level: int, names: list[str]) -> str:
    """``level 1: B1, B2``; a long level ``level 3: 162 nodes, S1 … S162``."""
    if len(names) <= LEGEND_NAMES:
        return f"level {level}: {', '.join(names)}"
    return f"level {level}: {len(names)} nodes, {names[0]} \u2026 {names[-1]}"


def _most_likely(world: World, b: np.ndarray) -> dict[str, str]:
    """The most likely node of each level under a bottom belief, as the trace writes it."""
    import numpy as np

    sst = world.sst
    if sst is None:
        return {"1": world.model.states[int(np.argmax(b))]}
    out = {}
    for d in range(1, sst.depth + 1):
        lv = sst.levels[d]
        w = b if d == sst.depth else np.bincount(sst.ancestor_map(d), weights=b,
                                                 minlength=lv.size)
        out[str(d)] = lv.names[int(np.argmax(w))]
    return out


def _episode(world: World, lay: Layout, ep: Episode, belief, path: str) -> dict:
    import numpy as np

    from khc.show.trace import check_replay, replay_beliefs

    beliefs = replay_beliefs(world.model, ep, belief=belief, path=path)
    if world.sst is not None:
        check_replay(world.sst, ep, beliefs, path)
    start = ep.start
    steps = [{"step": 0, "action": None, "observation": None,
              "state": lay.index(start) if start is not None else None,
              "likely": int(np.argmax(beliefs[0])), "control": [],
              "most_likely": _most_likely(world, beliefs[0]),
              "belief": sparse_belief(beliefs[0])}]
    for k, s in enumerate(ep.steps, start=1):
        steps.append({"step": s.step, "action": s.action, "observation": s.observation,
                      "state": lay.index(s.state) if s.state is not None else None,
                      "likely": lay.index(s.cell), "control": list(s.control),
                      "most_likely": {str(d): n for d, n in enumerate(s.most_likely, 1)},
                      "belief": sparse_belief(beliefs[k])})
    o = ep.outcome
    return {"episode": ep.index, "start": start, "goal": ep.goal,
            "outcome": o.outcome if o is not None else "cut short",
            "failure": (o.failure or (o.detail if o.outcome == "error" else None))
            if o is not None else None,
            "steps": steps}


def page(world: World, lay: Layout, trace: Trace, **options) -> str:
    """The viewer's HTML for a trace on a world (``options``: those of :func:`scene`)."""
    return render(scene(world, lay, trace, **options))


def write(out: str | Path, world: World, lay: Layout, trace: Trace, **options) -> Path:
    """Write :func:`page` to ``out`` (UTF-8) and return its path."""
    out = Path(out)
    out.write_text(page(world, lay, trace, **options), encoding="utf-8")
    return out
