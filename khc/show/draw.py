"""The pictures of ``khc show`` (matplotlib, the ``show`` extra: ``pip install 'khc[show]'``).

A :class:`~khc.show.layout.Layout` is drawn as a map (grid form: one square per cell, walls,
the hierarchy's nodes as nested outlines over one fill colour per top-level node) or as a graph
(one disc per state, arrows for the most likely transitions, each top-level node's states
framed). A run (:class:`~khc.show.trace.Episode` with its replayed beliefs) adds the true path,
the most likely cell per step, the steps where control passed between policies, and one heat
map of the bottom belief per chosen step.

Everything is matplotlib artists; the SVG is then post-processed only to add what matplotlib
does not write: a ``<title>`` (the browser's tooltip: the cell's name, its hierarchy path and
whether it is cut off) and a ``class`` on each cell's group (``cell``, plus ``unreachable`` /
``no-way-out``), found by the ``gid`` each artist was given (:func:`svg_id`). Tests read that
structure, never pixels.
"""

from __future__ import annotations

import io
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from khc.errors import UsageError

if TYPE_CHECKING:
    import numpy as np

    from khc.show.layout import Layout
    from khc.show.trace import Episode

#: Cells drawn with their names (and levels with their nodes' names) up to these counts.
NAMED_CELLS = 200
NAMED_GROUPS = 40
#: the graph form's edges drawn with their actions up to this count
NAMED_EDGES = 60
#: the figure's longest side in inches, whatever the world's size
MAX_INCHES = 22.0
#: line width (points) of each hierarchy level's outlines, top level first
LEVEL_WIDTHS = (3.2, 2.0, 1.1, 0.6)
WALL_WIDTH = 4.5
CUT_COLOUR = "#d62728"
PATH_COLOUR = "#111111"
LIKELY_COLOUR = "#ff7f0e"
CONTROL_COLOUR = "#9467bd"
#: steps drawn as heat maps when none are chosen: the start, the middle and the last
DEFAULT_PANELS = 3
#: the least width (inches) of one heat-map panel
PANEL_INCHES = 3.4
#: outline colour of each hierarchy level, top level first
LEVEL_COLOURS = ("#1b2a49", "#2a6f8f", "#6f7f8f", "#9aa5b1")
SVG_NS = "http://www.w3.org/2000/svg"


def available() -> bool:
    import importlib.util

    return all(importlib.util.find_spec(m) is not None for m in ("matplotlib", "networkx"))


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise UsageError("khc show needs matplotlib and networkx: pip install 'khc[show]'") \
            from exc
    return plt


def svg_id(kind: str, name: str) -> str:
    """The SVG id of a drawn thing: ``cell-C12``, ``cut-C3``, ``belief-5-C12``; characters an
    XML id cannot hold become ``_`` (``S2#1`` → ``S2_1``)."""
    return f"{kind}-" + re.sub(r"[^A-Za-z0-9_.-]", "_", name)


@dataclass(frozen=True)
class Run:
    """What a picture of a run needs: the episode, the beliefs replayed for it
    (``(len(steps) + 1, S)``, :func:`khc.show.trace.replay_beliefs`) and the steps whose
    belief is drawn (0: before the first action)."""

    episode: Episode
    beliefs: np.ndarray
    panels: tuple[int, ...]


def default_panels(n_steps: int) -> tuple[int, ...]:
    """:data:`DEFAULT_PANELS` steps spread over the run: 0, the middle, the last."""
    return tuple(sorted({0, n_steps // 2, n_steps}))[:DEFAULT_PANELS]


# ------------------------------------------------------------------------------ the figure
def render(lay: Layout, fmt: str, *, run: Run | None = None, title: str | None = None) -> bytes:
    """The picture as bytes, ``fmt`` ``svg`` or ``png``."""
    plt = _pyplot()
    width, height = _extent(lay)
    scale = min(0.9, MAX_INCHES / max(width, height, 1.0))
    map_w, map_h = max(width * scale, 6.0), max(height * scale, 1.6)
    panels = run.panels if run is not None else ()
    legend_h = 0.9 if run is None else 1.2
    if panels:
        cols = len(panels)
        fig_w = max(map_w, PANEL_INCHES * cols)
        panel_w = fig_w / cols
        panel_h = max(panel_w * height / max(width, 1.0), 0.8) + 0.8   # its title
        fig = plt.figure(figsize=(fig_w, map_h + legend_h + panel_h + 0.8))
        grid = fig.add_gridspec(2, cols, height_ratios=[map_h + legend_h, panel_h])
        main = fig.add_subplot(grid[0, :])
        axes = [fig.add_subplot(grid[1, i]) for i in range(cols)]
    else:
        fig = plt.figure(figsize=(map_w, map_h + legend_h + 0.6))
        main = fig.add_subplot(1, 1, 1)
        axes = []
    # the SVG's tooltips and classes by id; a PNG has none (its cells go in one collection)
    tips: dict[str, tuple[str, str]] | None = {} if fmt == "svg" else None
    _draw_world(main, lay, tips, names=True, prefix="", corner=run is not None)
    if run is not None:
        _draw_run(main, lay, run)
        for ax, k in zip(axes, panels):
            _draw_belief(ax, lay, run, k, tips)
        if axes:
            from matplotlib.cm import ScalarMappable

            cmap, norm = _belief_scale()
            cax = axes[-1].inset_axes([1.04, 0.05, 0.035, 0.9])
            bar = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), cax=cax)
            bar.set_label("belief", fontsize=8)
            bar.ax.tick_params(labelsize=7)
    # text in points: a large world's figure is wider, its title and legend grow with it
    big = max(1.0, map_w / 12.0)
    main.set_title(title or _default_title(lay, run), fontsize=11 * big, loc="left")
    _legend(main, lay, run, size=8 * big)
    fig.tight_layout()
    buf = io.BytesIO()
    # a fixed salt for the SVG's clip-path ids (random per process otherwise): the same
    # world and run give the same bytes
    with plt.rc_context({"svg.hashsalt": "khc"}):
        fig.savefig(buf, format=fmt, dpi=110 if fmt == "png" else 72,
                    metadata={"Date": None} if fmt == "svg" else None)
    plt.close(fig)
    data = buf.getvalue()
    return add_svg_titles(data, tips) if fmt == "svg" else data


def _default_title(lay: Layout, run: Run | None) -> str:
    from pathlib import Path

    what = f"{Path(lay.path).name}: {len(lay.cells)} states, " + (
        f"grid from {lay.grid_source}" if lay.kind == "grid" else
        "graph of the most likely transitions")
    if run is None:
        return what
    ep = run.episode
    end = f", {ep.outcome.outcome}" if ep.outcome is not None else ""
    return f"{what}\nepisode {ep.index}: {ep.start or '?'} to {ep.goal or '?'}, " \
           f"{len(ep.steps)} steps{end}"


def _extent(lay: Layout) -> tuple[float, float]:
    xs = [c.x for c in lay.cells]
    ys = [c.y for c in lay.cells]
    return max(xs) - min(xs) + 1.0, max(ys) - min(ys) + 1.0


def _colours(lay: Layout) -> list:
    """A fill colour per cell: its top-level node's (light), grey without a hierarchy."""
    import matplotlib

    top = [g for g in lay.groups if g.level == 1]
    cmap = matplotlib.colormaps["Pastel1" if len(top) <= 9 else "tab20"]
    out = ["#eeeeee"] * len(lay.cells)
    for i, g in enumerate(top):
        for s in g.cells:
            out[s] = cmap(i % cmap.N)
    return out


def _tip(lay: Layout, c) -> str:
    path = " › ".join(c.path)
    marks = []
    if c.unreachable:
        marks.append("unreachable from the rest of the world")
    if c.no_way_out:
        marks.append("no way back to the rest of the world")
    return path + (f" ({'; '.join(marks)})" if marks else "")


def _draw_world(ax, lay: Layout, tips: dict | None, *, names: bool, prefix: str,
                fill: Sequence | None = None, corner: bool = False) -> None:
    """The world into ``ax``; ``fill`` overrides the cells' colours (a heat map), ``prefix``
    makes the ids unique per panel; ``corner`` writes the cells' names in their top-left
    corners (a run's path goes through the centres)."""
    if lay.kind == "grid":
        _draw_grid(ax, lay, tips, names=names, prefix=prefix, fill=fill, corner=corner)
    else:
        _draw_graph(ax, lay, tips, names=names, prefix=prefix, fill=fill)
    ax.set_aspect("equal")
    ax.invert_yaxis()
    ax.set_xticks([])
    ax.set_yticks([])
    for side in ax.spines.values():
        side.set_visible(False)


def _draw_grid(ax, lay: Layout, tips: dict | None, *, names: bool, prefix: str,
               fill: Sequence | None, corner: bool = False) -> None:
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Rectangle

    from matplotlib.collections import PatchCollection

    colours = fill if fill is not None else _colours(lay)
    show_names = names and len(lay.cells) <= NAMED_CELLS
    squares, cuts = [], []
    for c in lay.cells:
        square = Rectangle((c.x - 0.5, c.y - 0.5), 1.0, 1.0)
        cut = Rectangle((c.x - 0.5, c.y - 0.5), 1.0, 1.0) if c.cut and not prefix else None
        if tips is None:           # a PNG: one collection, no ids
            squares.append(square)
            if cut is not None:
                cuts.append(cut)
        else:
            gid = svg_id(prefix + "cell", c.name)
            square.update({"facecolor": colours[c.index], "edgecolor": "#bbbbbb",
                           "linewidth": 0.4, "gid": gid})
            _add(ax, square)
            classes = "cell" + (" unreachable" if c.unreachable else "") + \
                (" no-way-out" if c.no_way_out else "")
            tips[gid] = (_tip(lay, c), classes)
            if cut is not None:
                cut_id = svg_id("cut", c.name)
                cut.update({"facecolor": "none", "edgecolor": CUT_COLOUR, "hatch": "///",
                            "linewidth": 1.2, "gid": cut_id})
                _add(ax, cut)
                tips[cut_id] = (_tip(lay, c), classes.replace("cell", "cut"))
        if show_names:
            size = max(5.0, min(9.0, 60.0 / max(1.0, len(lay.cells) ** 0.5)))
            if corner:
                ax.text(c.x - 0.44, c.y - 0.42, c.name, ha="left", va="top",
                        fontsize=size * 0.85, color="#333333")
            else:
                ax.text(c.x, c.y, c.name, ha="center", va="center", fontsize=size,
                        color="#333333")
    if squares:
        ax.add_collection(PatchCollection(squares, facecolors=colours, edgecolors="#bbbbbb",
                                          linewidths=0.4), autolim=False)
    if cuts:
        marks = PatchCollection(cuts, facecolors="none", edgecolors=CUT_COLOUR, linewidths=1.2,
                                hatch="///")
        ax.add_collection(marks, autolim=False)
    # the hierarchy: a cell side is an outline of level d where the cell across it is under
    # another level-d node (or there is none); drawn at the coarsest such level
    at = {(c.x, c.y): c for c in lay.cells}
    segments: dict[int, list] = {}
    for c in lay.cells:
        for dx, dy, seg in ((1, 0, ((0.5, -0.5), (0.5, 0.5))), (0, 1, ((-0.5, 0.5), (0.5, 0.5))),
                            (-1, 0, ((-0.5, -0.5), (-0.5, 0.5))),
                            (0, -1, ((-0.5, -0.5), (0.5, -0.5)))):
            other = at.get((c.x + dx, c.y + dy))
            if other is not None and (dx < 0 or dy < 0):
                continue                   # an inner side: drawn once, from its other cell
            level = _outline_level(lay, c, other)
            if level is not None:
                segments.setdefault(level, []).append(
                    [(c.x + seg[0][0], c.y + seg[0][1]), (c.x + seg[1][0], c.y + seg[1][1])])
    for level in sorted(segments, reverse=True):
        width = _level_width(level)
        ax.add_collection(LineCollection(segments[level], colors=_level_colour(level),
                                         linewidths=width,
                                         gid=f"{prefix}level-{level}", capstyle="round"))
    if lay.walls:
        walls = []
        for a, b in lay.walls:
            ca, cb = lay.cells[a], lay.cells[b]
            mx, my = (ca.x + cb.x) / 2, (ca.y + cb.y) / 2
            if ca.y == cb.y:       # side by side: a vertical wall
                walls.append([(mx, my - 0.5), (mx, my + 0.5)])
            else:
                walls.append([(mx - 0.5, my), (mx + 0.5, my)])
        ax.add_collection(LineCollection(walls, colors="black", linewidths=WALL_WIDTH,
                                         gid=f"{prefix}walls", capstyle="butt"))
    if names and not prefix:
        _group_labels(ax, lay)
    xs = [c.x for c in lay.cells]
    ys = [c.y for c in lay.cells]
    ax.set_xlim(min(xs) - 0.7, max(xs) + 0.7)
    ax.set_ylim(min(ys) - 0.7, max(ys) + 0.7)


def _level_colour(level: int) -> str:
    return LEVEL_COLOURS[min(level - 1, len(LEVEL_COLOURS) - 1)]


def _level_width(level: int) -> float:
    return LEVEL_WIDTHS[min(level - 1, len(LEVEL_WIDTHS) - 1)]


def _add(ax, patch) -> None:
    """A patch into ``ax`` without the autoscaling and tight-layout bookkeeping ``add_patch``
    does per patch (the limits are set once): 10,000 cells took ~40 s that way."""
    patch.set_in_layout(False)
    ax.add_artist(patch)


def _outline_level(lay: Layout, c, other) -> int | None:
    """The coarsest hierarchy level (1 .. depth - 1) whose node differs across the side, or
    ``None`` (no hierarchy, or the same node all the way down)."""
    for level in range(1, lay.depth):
        k = lay.depth - level
        if other is None or c.path[k] != other.path[k]:
            return level
    return None


def _width_inches(ax) -> float:
    return float(ax.figure.get_size_inches()[0])


def _group_labels(ax, lay: Layout) -> None:
    """Each hierarchy node's name at its cells' centre, for the levels with at most
    :data:`NAMED_GROUPS` nodes; nodes of several levels on one spot are stacked."""
    import numpy as np

    placed: dict[tuple[float, float], int] = {}
    centres = {(c.x, c.y) for c in lay.cells} if len(lay.cells) <= NAMED_CELLS else set()
    # a cell's width in points, the figure's width over the map's (about: margins aside)
    cell_points = _width_inches(ax) * 72.0 / max(_extent(lay)[0], 1.0)
    for g in sorted(lay.groups, key=lambda g: g.level):
        if sum(1 for h in lay.groups if h.level == g.level) > NAMED_GROUPS:
            continue
        xy = np.array([(lay.cells[s].x, lay.cells[s].y) for s in g.cells])
        cx, cy = (float(v) for v in xy.mean(axis=0))
        if (cx, cy) in centres:     # on a cell's name: below it
            cy += 0.3
        key = (round(cx, 2), round(cy, 2))
        k = placed.get(key, 0)
        placed[key] = k + 1
        # text is in points: a large world's figure is wider, its labels grow with it
        size = max(6.0, 10.5 - 1.5 * g.level) * max(1.0, _width_inches(ax) / 12.0)
        # stacked a share of a cell apart, or the label's own height where that is more:
        # a large world's cells are small and its labels grown (the 3x3x3 map's B1 on R5)
        step = max(0.28, 1.6 * size / cell_points)
        ax.text(cx, cy + step * k, g.name, ha="center", va="center", fontsize=size,
                fontweight="bold" if g.level == 1 else "normal", color="#1f3a68",
                bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "alpha": 0.75,
                      "edgecolor": "none"}, zorder=4)


def _draw_graph(ax, lay: Layout, tips: dict | None, *, names: bool, prefix: str,
                fill: Sequence | None) -> None:
    import numpy as np
    from matplotlib.patches import Circle, FancyArrowPatch, FancyBboxPatch

    colours = fill if fill is not None else _colours(lay)
    radius = 0.18
    if not prefix:
        for g in (g for g in lay.groups if g.level == 1):
            xy = np.array([(lay.cells[s].x, lay.cells[s].y) for s in g.cells])
            lo, hi = xy.min(axis=0) - 0.35, xy.max(axis=0) + 0.35
            ax.add_patch(FancyBboxPatch(tuple(lo), *(hi - lo), boxstyle="round,pad=0.05",
                                        facecolor="none", edgecolor="#4a5a7a", linewidth=1.2,
                                        linestyle="--", gid=svg_id("group", g.name)))
            if names:
                ax.text(lo[0], lo[1] - 0.08, g.name, fontsize=9, color="#1f3a68",
                        va="bottom", ha="left")
        labelled = len(lay.edges) <= NAMED_EDGES
        for i, (a, b) in enumerate(lay.edges):
            ca, cb = lay.cells[a], lay.cells[b]
            # from rim to rim: the arrowhead outside the target's disc
            d = np.array([cb.x - ca.x, cb.y - ca.y])
            u = d / (np.linalg.norm(d) or 1.0)
            p, q = np.array([ca.x, ca.y]) + radius * u, np.array([cb.x, cb.y]) - radius * u
            _add(ax, FancyArrowPatch(tuple(p), tuple(q), arrowstyle="-|>", mutation_scale=10,
                                     color="#777777", linewidth=0.9, shrinkA=0, shrinkB=0,
                                     connectionstyle="arc3,rad=0.15", gid=f"edge-{a}-{b}"))
            if labelled and lay.edge_actions:
                # beside the arc's middle, on the side it bows to (arc3's rad 0.15 bows it
                # left of a→b on the screen, whose rows run downwards)
                m = (p + q) / 2 + 0.1 * np.array([-u[1], u[0]]) * np.linalg.norm(q - p)
                ax.text(m[0], m[1], lay.edge_actions[i], fontsize=6.5, color="#444444",
                        ha="center", va="center", zorder=2,
                        bbox={"boxstyle": "round,pad=0.08", "facecolor": "white",
                              "alpha": 0.8, "edgecolor": "none"})
    show_names = names and len(lay.cells) <= NAMED_CELLS
    for c in lay.cells:
        gid = svg_id(prefix + "cell", c.name)
        _add(ax, Circle((c.x, c.y), radius, facecolor=colours[c.index],
                        edgecolor=CUT_COLOUR if c.cut else "#555555",
                        linewidth=2.0 if c.cut else 0.8, gid=gid, zorder=3))
        if tips is not None:
            tips[gid] = (_tip(lay, c), "cell" + (" unreachable" if c.unreachable else "") +
                         (" no-way-out" if c.no_way_out else ""))
        if show_names and not prefix:
            ax.text(c.x, c.y - radius - 0.05, c.name, ha="center", va="bottom", fontsize=8,
                    zorder=4)
    xs = [c.x for c in lay.cells]
    ys = [c.y for c in lay.cells]
    ax.set_xlim(min(xs) - 0.6, max(xs) + 0.6)
    ax.set_ylim(min(ys) - 0.7, max(ys) + 0.6)


# ------------------------------------------------------------------------------ runs
def _points(lay: Layout, names: Sequence[str | None]):
    import numpy as np

    # (n, 2) also when empty: a run of no steps from a uniform belief has no likely cell
    return np.array([(lay.cell(n).x, lay.cell(n).y) if n is not None else (np.nan, np.nan)
                     for n in names], dtype=float).reshape(-1, 2)


def _draw_run(ax, lay: Layout, run: Run) -> None:
    ep = run.episode
    true = [ep.start] + [s.state for s in ep.steps]
    # the most likely cell before the first step, where the start belief has one
    b0 = run.beliefs[0]
    first = [lay.cells[int(b0.argmax())].name] if b0.max() >= 0.5 else []
    likely = first + [s.cell for s in ep.steps]
    tp = _points(lay, true)
    lp = _points(lay, likely)
    # the two paths side by side where they share cells: the true one a little up-left
    ax.plot(tp[:, 0] - 0.06, tp[:, 1] - 0.06, color=PATH_COLOUR, linewidth=2.2, marker="o",
            markersize=3.5, gid="true-path", label="true path", zorder=5)
    ax.plot(lp[:, 0] + 0.06, lp[:, 1] + 0.06, color=LIKELY_COLOUR, linewidth=1.8,
            linestyle="--", marker="s", markersize=3.0, gid="likely-path",
            label="most likely cell per step", zorder=5)
    if ep.start is not None:
        c = lay.cell(ep.start)
        ax.plot([c.x], [c.y], marker="o", markersize=11, markerfacecolor="none",
                markeredgecolor=PATH_COLOUR, markeredgewidth=2, gid="start", zorder=6)
    if ep.goal is not None:
        c = lay.cell(ep.goal)
        ax.plot([c.x], [c.y], marker="*", markersize=15, color="#2ca02c", gid="goal",
                label="goal", zorder=6)
    changes = ep.control_changes()
    for i in changes:
        before = ep.steps[i - 1]
        where = before.state if before.state is not None else before.cell
        c = lay.cell(where)
        ax.plot([c.x - 0.06], [c.y - 0.06], marker="D", markersize=7, color=CONTROL_COLOUR,
                gid=f"control-{ep.steps[i].step}", zorder=7,
                label="control passes" if i == changes[0] else None)
        ax.annotate(f"{ep.steps[i].step}: {_innermost(ep.steps[i].control)}", (c.x, c.y),
                    xytext=(6, -12), textcoords="offset points", fontsize=7.5,
                    color=CONTROL_COLOUR, zorder=8,
                    bbox={"boxstyle": "round,pad=0.1", "facecolor": "white", "alpha": 0.8,
                          "edgecolor": "none"})


def _innermost(control: Sequence[str]) -> str:
    return control[-1] if control else "?"


def _belief_scale():
    """The heat maps' one scale, 0 to 1 for every panel (a square root, so that a belief
    spread over many cells still shows): colour map and norm."""
    import matplotlib
    from matplotlib.colors import PowerNorm

    return matplotlib.colormaps["magma_r"], PowerNorm(0.5, vmin=0.0, vmax=1.0)


def _draw_belief(ax, lay: Layout, run: Run, k: int, tips: dict | None) -> None:
    import numpy as np

    BELIEF_CMAP, BELIEF_NORM = _belief_scale()  # noqa: N806

    b = run.beliefs[k]
    fill = [BELIEF_CMAP(BELIEF_NORM(float(v))) if v > 0 else "#f7f7f7" for v in b]
    _draw_world(ax, lay, tips, names=False, prefix=f"belief-{k}-", fill=fill)
    ep = run.episode
    state = ep.start if k == 0 else ep.steps[k - 1].state
    if state is not None:
        c = lay.cell(state)
        ax.plot([c.x], [c.y], marker="o", markersize=9, markerfacecolor="none",
                markeredgecolor="#1f77b4", markeredgewidth=2, gid=f"belief-{k}-true")
    head = "step 0 (start)" if k == 0 else \
        f"step {k}: {ep.steps[k - 1].action}, obs {ep.steps[k - 1].observation}"
    best = int(np.argmax(b))
    ax.set_title(f"belief at {head}\nmost likely {lay.cells[best].name} ({b[best]:.2f})",
                 fontsize=8.5)
    for i, v in enumerate(b if tips is not None else ()):
        gid = svg_id(f"belief-{k}-cell", lay.cells[i].name)
        tips[gid] = (f"{lay.cells[i].name}: belief {v:.3f} at step {k}", "belief")


def _legend(ax, lay: Layout, run: Run | None, size: float = 8.0) -> None:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = []
    if lay.kind == "grid":
        if lay.walls:
            handles.append(Line2D([], [], color="black", linewidth=WALL_WIDTH, label="wall"))
        for level in range(1, lay.depth):
            nodes = [g.name for g in lay.groups if g.level == level]
            listed = ", ".join(nodes) if len(nodes) <= 3 else f"{nodes[0]} … {nodes[-1]}"
            handles.append(Line2D([], [], color=_level_colour(level),
                                  linewidth=_level_width(level),
                                  label=f"level {level}: {listed}"))
    if any(c.cut for c in lay.cells):
        handles.append(Patch(facecolor="none", edgecolor=CUT_COLOUR, hatch="///",
                             label="cut off (unreachable / no way out)"))
    if run is not None:
        handles.append(Line2D([], [], color=PATH_COLOUR, linewidth=2.2, marker="o",
                              label="true path"))
        handles.append(Line2D([], [], color=LIKELY_COLOUR, linewidth=1.8, linestyle="--",
                              marker="s", label="most likely cell"))
        handles.append(Line2D([], [], color=CONTROL_COLOUR, marker="D", linestyle="none",
                              label="control passes (step: policy)"))
    if handles:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.0, -0.01),
                  ncol=min(3, len(handles)), fontsize=size, frameon=False)


# ------------------------------------------------------------------------------ SVG
def add_svg_titles(svg: bytes, tips: dict[str, tuple[str, str]]) -> bytes:
    """``svg`` with a ``<title>`` child and a ``class`` on each element whose id is a key of
    ``tips`` (id → (tooltip, classes))."""
    import xml.etree.ElementTree as ET

    ET.register_namespace("", SVG_NS)
    ET.register_namespace("xlink", "http://www.w3.org/1999/xlink")
    root = ET.fromstring(svg)
    for el in root.iter():
        key = el.get("id")
        if key in tips:
            text, classes = tips[key]
            title = ET.Element(f"{{{SVG_NS}}}title")
            title.text = text
            el.insert(0, title)
            el.set("class", classes)
    return b'<?xml version="1.0" encoding="utf-8" standalone="no"?>\n' + \
        ET.tostring(root, encoding="utf-8", xml_declaration=False)
