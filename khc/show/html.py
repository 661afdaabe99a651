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
``form``
    ``"grid"``: each cell a unit square at column ``x``, row ``y`` (row 0 at the top);
    ``"graph"``: each state a disc centred at ``(x + 0.5, y + 0.5)``, joined by ``edges``.
``width``, ``height``
    the drawing's extent in cell units.
``cells``
    one ``{"name", "x", "y", "path"}`` per bottom state, in the bottom POMDP's state order;
    ``path`` is its hierarchy path, top level first (shown in the tooltip).
``walls``
    ``[x1, y1, x2, y2]`` segments in cell units (grid lines between neighbouring positions
    that are not connected).
``edges``
    ``[i, j]`` pairs of cell indices (graph form).
``outlines``
    ``{"level", "segments", "name"?}``: the boundaries of the hierarchy's regions at a level
    (1 = top), drawn thickest for the top level.
``episodes``
    one ``{"episode", "start", "goal", "outcome", "failure", "steps"}`` per episode of the
    trace; each step ``{"step", "action", "observation", "state", "likely", "control",
    "most_likely", "belief"}``: ``state`` and ``likely`` are cell indices (or null where not
    known), ``control`` the policies in control top first, ``most_likely`` the trace's most
    likely node per level, ``belief`` ``{"i": [cell indices], "p": [probabilities]}`` with
    the cells of zero belief left out (a 10,000-cell belief is mostly zeros).
"""

from __future__ import annotations

import math
from importlib import resources

import jinja2
from markupsafe import Markup

from khc import __version__

__all__ = ["SceneError", "check_scene", "render"]

# probabilities below this are not written: invisible on the heat map and they would make a
# long run's page grow with the number of cells times the number of steps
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
    """``{"i": [...], "p": [...]}`` for a belief vector: the cells at or above
    :data:`BELIEF_FLOOR`, each probability rounded to :data:`BELIEF_DIGITS` significant
    digits.

    >>> sparse_belief([0.0, 0.75, 0.25, 0.00001])
    {'i': [1, 2], 'p': [0.75, 0.25]}
    """
    import numpy as np

    b = np.asarray(b, dtype=float)
    i = np.flatnonzero(b >= BELIEF_FLOOR)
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
