"""``khc gen``: generate a navigation world of the paper (section 7) as a ``.kh`` file.

    khc gen --config 3x3x3 -o world.kh
    khc gen --buildings 2 --building 2 --room 2 --section 3 --sigma 0.2 --seed 7 -o world.kh

Sizes are side lengths: ``--building`` rooms per building side, ``--room`` sections per room
side, ``--section`` cells per section side; each is ``N`` (square) or ``WxH``. ``--config``
presets the sizes (``khc gen --list-configs`` lists them); explicit options override it.
The file is written atomically (a temporary file in the same folder, then a rename); ``-o -``
or no ``-o`` prints to stdout. Exit 0 done, 2 on a bad argument or an unwritable file.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from khc.errors import UsageError

_SIZE = re.compile(r"^\s*(\d+)\s*(?:[xX]\s*(\d+)\s*)?$")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_']*$")


def register(sub) -> None:
    p = sub.add_parser(
        "gen", help="generate a navigation world of the paper as a .kh file",
        description="Generate a navigation world (buildings of rooms of sections of cells, "
        "as in Serrano et al., section 7) as a .kh world importing the navigation module. "
        "Same options and seed, same bytes. See docs/worlds.md.")
    p.add_argument("--config", metavar="NAME",
                   help="preset sizes: the paper's 2x2x2, 3x2x2, 3x3x2, 3x3x3 (section x room "
                   "x building, as the paper's table), or 10k, 50k; see --list-configs")
    p.add_argument("--list-configs", action="store_true", help="list the presets and exit")
    p.add_argument("--buildings", metavar="N", help="number of buildings (default 2)")
    p.add_argument("--building", metavar="R", help="rooms per building side: N or WxH")
    p.add_argument("--room", metavar="S", help="sections per room side: N or WxH")
    p.add_argument("--section", metavar="C", help="cells per section side: N or WxH")
    p.add_argument("--sigma", metavar="X", help="observation kernel sigma, > 0 (default 0.2)")
    p.add_argument("--p-move", metavar="P", dest="p_move",
                   help="probability that a move succeeds, in (0, 1] (default 0.9)")
    p.add_argument("--seed", metavar="K", help="random seed, a non-negative integer (default 0)")
    p.add_argument("--name", help="the world's name (default nav_SECTION_ROOM_BUILDING_bN_seedK)")
    p.add_argument("-o", "--output", metavar="FILE", default="-",
                   help="where to write the world; '-' (the default) is stdout")
    p.set_defaults(run=run)


def _size(option: str, text: str) -> int | tuple[int, int]:
    m = _SIZE.match(text)
    if m is None:
        raise UsageError(f"{option} takes N or WxH with positive integers, not {text!r}")
    w = int(m.group(1))
    h = int(m.group(2)) if m.group(2) is not None else w
    if w < 1 or h < 1:
        raise UsageError(f"{option} sizes must be at least 1, not {text!r}")
    return w if w == h else (w, h)


def _int(option: str, text: str, minimum: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise UsageError(f"{option} takes an integer, not {text!r}") from None
    if value < minimum:
        raise UsageError(f"{option} must be at least {minimum}, not {value}")
    return value


def _float(option: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise UsageError(f"{option} takes a number, not {text!r}") from None


def list_configs() -> str:
    from khc.gen import PRESETS, WorldSpec

    rows = ["name    section room building buildings  cells  note"]
    for p in PRESETS.values():
        cells = WorldSpec(p.building, p.room, p.section, p.buildings).n_cells
        rows.append(f"{p.name:<7} {p.section:>7} {p.room:>4} {p.building:>8} {p.buildings:>9}"
                    f" {cells:>6}  {p.note}")
    return "\n".join(rows) + "\n"


def spec_from_args(args: argparse.Namespace):
    from khc.gen import PRESETS, WorldSpec

    sizes: dict[str, object] = {}
    buildings = 2
    if args.config is not None:
        preset = PRESETS.get(args.config)
        if preset is None:
            raise UsageError(f"unknown --config {args.config!r}; one of: {', '.join(PRESETS)}")
        sizes = {"building": preset.building, "room": preset.room, "section": preset.section}
        buildings = preset.buildings
    for option in ("building", "room", "section"):
        text = getattr(args, option)
        if text is not None:
            sizes[option] = _size(f"--{option}", text)
    missing = [f"--{o}" for o in ("building", "room", "section") if o not in sizes]
    if missing:
        raise UsageError(f"give {', '.join(missing)} (or --config NAME; see --list-configs)")
    if args.buildings is not None:
        buildings = _int("--buildings", args.buildings, 1)
    kwargs: dict[str, object] = {}
    if args.sigma is not None:
        kwargs["sigma"] = _float("--sigma", args.sigma)
    if args.p_move is not None:
        kwargs["p_move"] = _float("--p-move", args.p_move)
    if args.seed is not None:
        kwargs["seed"] = _int("--seed", args.seed, 0)
    return WorldSpec(buildings=buildings, **sizes, **kwargs)


def write_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically; an unwritable path is a usage error (exit 2)."""
    from khc.errors import InputError
    from khc.fsutil import atomic_write_text

    try:
        atomic_write_text(path, text)
    except InputError as exc:
        raise UsageError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    from khc.gen import generate, render

    if args.list_configs:
        sys.stdout.write(list_configs())
        return 0
    spec = spec_from_args(args)
    if args.name is not None:
        from khc.syntax.parser import _keywords

        if not _NAME.match(args.name) or args.name in _keywords():
            raise UsageError(f"--name must be a .kh name (letters, digits, '_'; not a keyword), "
                             f"not {args.name!r}")
    text = render(generate(spec, args.name))
    if args.output == "-":
        sys.stdout.write(text)
    else:
        write_atomic(args.output, text)
    return 0
