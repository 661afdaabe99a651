"""``khc show WORLD -o map.svg [--trace run.jsonl]``: the map of a world, and of a run on it
(docs/show.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("show", help="draw a world's map, or a run on it (SVG, PNG, an HTML viewer)",
                       description="Draw the bottom states of a world (a .kh, or a compiled "
                       ".hpomdp): on a grid found from its neighbourhood pairs, with walls, "
                       "the hierarchy's nodes and the cells cut off from the rest marked, or "
                       "as a graph of its most likely transitions; with --trace, a run of "
                       "'khc run --trace' on it, as a picture or as a self-contained HTML page "
                       "that steps through it (docs/show.md). The output's format is its "
                       "suffix.")
    p.add_argument("file", metavar="WORLD", help="the world: a .kh file or a .hpomdp artefact")
    p.add_argument("-o", "--output", required=True, metavar="FILE",
                   help="the picture: .svg (with tooltips) or .png; with --trace, .html: "
                   "a page stepping through the run in a browser")
    p.add_argument("--trace", metavar="FILE", help="a 'khc run --trace' file to draw")
    p.add_argument("--episode", type=int, default=0, metavar="N",
                   help="the trace's episode to draw (default 0)")
    p.add_argument("--steps", metavar="LIST",
                   help="steps whose belief is drawn as a heat map, e.g. 0,5,10 (0: before "
                   "the first action; default: the start, the middle and the last)")
    p.add_argument("--belief", choices=("known", "uniform"), default="known",
                   help="the run's start belief, to replay its beliefs from (as khc run's "
                   "--belief; default known)")
    p.add_argument("--title", help="the picture's title (default: the world and the run)")
    p.set_defaults(run=run)


def _steps(text: str | None) -> tuple[int, ...] | None:
    from khc.errors import UsageError

    if text is None:
        return None
    try:
        out = tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise UsageError(f"--steps is a list of step numbers such as 0,5,10, not {text!r}") \
            from None
    if not out or any(k < 0 for k in out):
        raise UsageError(f"--steps is a list of step numbers (0 or more), not {text!r}")
    return out


def _html(args: argparse.Namespace, world, lay) -> bytes:
    """The browser trace viewer's page (:mod:`khc.show.html`): every episode of the trace,
    each step's belief replayed, opening at ``--episode``."""
    from khc.errors import UsageError
    from khc.show import html
    from khc.show.trace import read_trace

    if not args.trace:
        raise UsageError(f"{args.output}: the HTML viewer steps through a run: give --trace "
                         "(the map alone: write .svg or .png)")
    if args.steps is not None:
        raise UsageError("--steps chooses the heat maps of an .svg or .png picture; the HTML "
                         "viewer shows every step")
    trace = read_trace(args.trace)
    trace.episode(args.episode)          # refused at once where the trace has no such episode
    return html.page(world, lay, trace, belief=args.belief, title=args.title,
                     episode=args.episode).encode("utf-8")


#: output suffix → the picture's format for :func:`khc.show.draw.render`; ``.html`` goes to
#: :func:`_html` (the browser viewer)
FORMATS = {".svg": "svg", ".png": "png"}


def run(args: argparse.Namespace) -> int:
    from khc.errors import UsageError
    from khc.fsutil import atomic_write_bytes, check_writable

    suffix = Path(args.output).suffix.lower()
    if suffix not in FORMATS and suffix != ".html":
        raise UsageError(f"{args.output}: the picture's format is its suffix: .svg, .png or "
                         ".html")
    steps = _steps(args.steps)
    if steps is not None and not args.trace:
        raise UsageError("--steps chooses a run's steps: give --trace")
    check_writable(args.output)
    from khc.show import draw

    if suffix != ".html" and not draw.available():
        raise UsageError("khc show needs matplotlib and networkx: pip install 'khc[show]'")
    from khc.cli._report import print_diagnostics
    from khc.show.layout import WorldError, build_layout, load_world

    try:
        world = load_world(args.file)
    except WorldError as exc:
        print_diagnostics(list(exc.diagnostics), "text")
        return 1
    lay = build_layout(world)
    # the world's own warnings (KH804: cut in two) and why it is not drawn on a grid (KH806)
    print_diagnostics(sorted({*world.diagnostics, *lay.diagnostics},
                             key=lambda d: d.sort_key()), "text")
    if suffix == ".html":
        data = _html(args, world, lay)
    else:
        picture = None
        if args.trace:
            picture = run_picture(world, args.trace, episode=args.episode, steps=steps,
                                  belief=args.belief)
        data = draw.render(lay, FORMATS[suffix], run=picture, title=args.title)
    atomic_write_bytes(args.output, data)
    what = "a graph" if lay.kind == "graph" else "a grid"
    print(f"wrote {args.output}: {len(lay.cells)} states as {what}"
          + ((f", every episode of {args.trace}" if suffix == ".html" else
              f", episode {args.episode} of {args.trace}") if args.trace else ""),
          file=sys.stderr)
    return 0


def run_picture(world, trace_path: str, *, episode: int = 0, steps=None, belief="known"):
    """The :class:`khc.show.draw.Run` of one episode of a trace file on ``world``: its
    beliefs replayed (and checked against the trace's most likely nodes), the heat-map steps
    ``steps`` (default :func:`khc.show.draw.default_panels`)."""
    from khc.errors import UsageError
    from khc.show.draw import Run, default_panels
    from khc.show.trace import check_replay, read_trace, replay_beliefs

    trace = read_trace(trace_path)
    ep = trace.episode(episode)
    if not ep.steps:
        raise UsageError(f"{trace_path}: episode {episode} has no steps to draw")
    beliefs = replay_beliefs(world.model, ep, belief=belief, path=trace_path)
    if world.sst is not None:
        check_replay(world.sst, ep, beliefs, path=trace_path)
    n = len(ep.steps)
    chosen = steps if steps is not None else default_panels(n)
    late = [k for k in chosen if k > n]
    if late:
        raise UsageError(f"--steps {late[0]}: episode {episode} has {n} steps (0 to {n})")
    return Run(ep, beliefs, tuple(chosen))
