"""Generate the navigation worlds of Serrano et al. (section 7) as ``.kh`` worlds.

:func:`generate` is a pure function from a :class:`WorldSpec` to a :class:`World`;
:func:`render` turns a world into ``.kh`` text that imports ``stdlib/navigation.kh``. The same
spec (seed included) always gives the same world and the same bytes: all randomness comes from
one ``random.Random(spec.seed)``, never from global state.

Layout (docs/worlds.md has the full rules and how they match the paper's reference code):

- buildings B1..Bn stand in a left-to-right chain; each is a grid of rooms, each room a grid
  of sections, each section a grid of cells; no walls inside a room;
- between two adjacent rooms of a building is a wall, open in ceil(shared / 2) of the rows (or
  columns) the two rooms share, chosen at random for each wall;
- building i and i+1 are joined by a doorway one section high between building i's rightmost
  column and building i+1's leftmost column; its top row is drawn independently in each of the
  two buildings (so the buildings sit vertically offset from each other);
- naming: cells C1.. row-major within each building, building by building; rooms R1..
  row-major within each building, building by building; sections S1.. row-major within each
  room, room by room.

Coordinates: ``x`` grows to the right and ``y`` downwards (row 0 at the top), in one frame for
the whole world: building i+1 starts at the column after building i's last, shifted vertically
so that its doorway rows line up with building i's. Every open pair is then a unit step.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from numbers import Integral, Real

from khc.errors import UsageError

#: A size: cells per section side, sections per room side or rooms per building side,
#: as (width, height). A square size ``n`` is ``(n, n)``.
Size = tuple[int, int]


@dataclass(frozen=True)
class Preset:
    """A named configuration: sizes as (section, room, building) sides, as the paper's table."""

    name: str
    section: int
    room: int
    building: int
    buildings: int
    note: str


#: The paper's experiment configurations (table ``tab:exp-config``; all with 2 buildings), named
#: section x room x building as the table's columns, plus two larger worlds for benchmarks.
PRESETS: dict[str, Preset] = {p.name: p for p in (
    Preset("2x2x2", 2, 2, 2, 2, "paper sets 1-3 (sets 1 and 2 vary sigma 0.2..1.0)"),
    Preset("3x2x2", 3, 2, 2, 2, "paper set 3"),
    Preset("3x3x2", 3, 3, 2, 2, "paper set 3"),
    Preset("3x3x3", 3, 3, 3, 2, "paper set 3"),
    Preset("10k", 2, 5, 5, 4, "not in the paper: 10,000 cells, for benchmarks"),
    Preset("50k", 4, 5, 5, 5, "not in the paper: 50,000 cells, for benchmarks"),
)}


def _size(what: str, value: object) -> Size:
    if isinstance(value, tuple) and len(value) == 2:
        w, h = value
    elif isinstance(value, Integral) and not isinstance(value, bool):
        w = h = value
    else:
        raise UsageError(f"{what} must be a positive integer or a (width, height) pair, "
                         f"not {value!r}")
    for v in (w, h):
        if not isinstance(v, Integral) or isinstance(v, bool) or v < 1:
            raise UsageError(f"{what} sizes must be positive integers, not {value!r}")
    return int(w), int(h)


@dataclass(frozen=True)
class WorldSpec:
    """What to generate. Sizes are an int (square) or (width, height); they are stored as pairs.

    ``building`` is rooms per building side, ``room`` sections per room side, ``section`` cells
    per section side. Invalid values raise :class:`khc.errors.UsageError`.
    """

    building: Size | int
    room: Size | int
    section: Size | int
    buildings: int = 2
    sigma: float = 0.2
    p_move: float = 0.9
    seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.buildings, Integral) or isinstance(self.buildings, bool) \
                or self.buildings < 1:
            raise UsageError(f"the number of buildings must be a positive integer, "
                             f"not {self.buildings!r}")
        for name in ("building", "room", "section"):
            object.__setattr__(self, name, _size(name, getattr(self, name)))
        for name, ok, rule in (("sigma", lambda x: x > 0, "> 0"),
                               ("p_move", lambda x: 0 < x <= 1, "in (0, 1]")):
            v = getattr(self, name)
            if not isinstance(v, Real) or isinstance(v, bool) or not math.isfinite(v) \
                    or not ok(v):
                raise UsageError(f"{name} must be a finite number {rule}, not {v!r}")
            object.__setattr__(self, name, float(v))
        if not isinstance(self.seed, Integral) or isinstance(self.seed, bool) or self.seed < 0:
            raise UsageError(f"the seed must be a non-negative integer, not {self.seed!r}")
        object.__setattr__(self, "buildings", int(self.buildings))
        object.__setattr__(self, "seed", int(self.seed))

    @property
    def room_cells(self) -> Size:
        """(width, height) of a room in cells."""
        return self.room[0] * self.section[0], self.room[1] * self.section[1]

    @property
    def building_cells(self) -> Size:
        """(width, height) of a building in cells."""
        rw, rh = self.room_cells
        return self.building[0] * rw, self.building[1] * rh

    @property
    def n_cells(self) -> int:
        w, h = self.building_cells
        return self.buildings * w * h

    @property
    def n_rooms(self) -> int:
        return self.buildings * self.building[0] * self.building[1]

    @property
    def n_sections(self) -> int:
        return self.n_rooms * self.room[0] * self.room[1]

    def describe(self) -> str:
        """``section 2, room 2, building 2 (side lengths), 2 buildings`` style one-liner."""
        return (f"section {_fmt(self.section)} cells, room {_fmt(self.room)} sections, "
                f"building {_fmt(self.building)} rooms, {self.buildings} building"
                f"{'s' if self.buildings != 1 else ''}")

    def default_name(self) -> str:
        return (f"nav_{_fmt(self.section)}_{_fmt(self.room)}_{_fmt(self.building)}"
                f"_b{self.buildings}_seed{self.seed}")


def _fmt(size: Size) -> str:
    w, h = size
    return str(w) if w == h else f"{w}x{h}"


@dataclass(frozen=True)
class Wall:
    """The wall between two adjacent rooms of one building.

    ``side`` is ``"right"`` when ``second`` is right of ``first`` (a vertical wall; ``openings``
    are rows counted from the rooms' top row) or ``"below"`` when ``second`` is below ``first``
    (a horizontal wall; ``openings`` are columns counted from the rooms' left column).
    ``length`` is the number of rows (or columns) the rooms share.
    """

    building: str
    first: str
    second: str
    side: str
    length: int
    openings: tuple[int, ...]


@dataclass(frozen=True)
class Door:
    """The doorway from building ``left`` (its rightmost column) to ``right`` (its leftmost).

    ``left_row`` and ``right_row`` are the doorway's top rows inside each building (row 0 at
    the building's top); it is ``height`` cells high, and row ``left_row + k`` of ``left`` is
    joined to row ``right_row + k`` of ``right``.
    """

    left: str
    right: str
    left_row: int
    right_row: int
    height: int


@dataclass(frozen=True)
class World:
    """A generated world. Pairs follow navigation.kh: ``is_above`` holds (upper, lower),
    ``is_at_right`` (right, left), ``is_in`` (child, parent)."""

    spec: WorldSpec
    name: str
    cells: tuple[str, ...]
    coords: tuple[tuple[int, int], ...] = field(repr=False)
    sections: tuple[str, ...] = field(repr=False)
    rooms: tuple[str, ...] = field(repr=False)
    buildings: tuple[str, ...] = field(repr=False)
    is_above: tuple[tuple[str, str], ...] = field(repr=False)
    is_at_right: tuple[tuple[str, str], ...] = field(repr=False)
    is_in: tuple[tuple[str, str], ...] = field(repr=False)
    walls: tuple[Wall, ...] = field(repr=False)
    doors: tuple[Door, ...] = field(repr=False)


def generate(spec: WorldSpec, name: str | None = None) -> World:
    """Build the world ``spec`` describes (deterministic in ``spec.seed``)."""
    rng = random.Random(spec.seed)
    sw, sh = spec.section
    rw, rh = spec.room
    bw, bh = spec.building
    room_w, room_h = spec.room_cells
    width, height = spec.building_cells
    per_building = width * height
    n = spec.buildings
    rooms_per_building = bw * bh
    sections_per_room = rw * rh

    cells = tuple(f"C{i}" for i in range(1, spec.n_cells + 1))
    sections = tuple(f"S{i}" for i in range(1, spec.n_sections + 1))
    rooms = tuple(f"R{i}" for i in range(1, spec.n_rooms + 1))
    buildings = tuple(f"B{i}" for i in range(1, n + 1))

    # Walls: per building, per room row-major, the wall to its right then the wall below it.
    walls: list[Wall] = []
    open_right: dict[tuple[int, int, int], frozenset[int]] = {}  # (b, room row, room col)
    open_below: dict[tuple[int, int, int], frozenset[int]] = {}
    for b in range(n):
        for i in range(bh):
            for j in range(bw):
                here = rooms[b * rooms_per_building + i * bw + j]
                if j + 1 < bw:
                    rows = tuple(sorted(rng.sample(range(room_h), math.ceil(room_h / 2))))
                    open_right[b, i, j] = frozenset(rows)
                    walls.append(Wall(buildings[b], here,
                                      rooms[b * rooms_per_building + i * bw + j + 1],
                                      "right", room_h, rows))
                if i + 1 < bh:
                    cols = tuple(sorted(rng.sample(range(room_w), math.ceil(room_w / 2))))
                    open_below[b, i, j] = frozenset(cols)
                    walls.append(Wall(buildings[b], here,
                                      rooms[b * rooms_per_building + (i + 1) * bw + j],
                                      "below", room_w, cols))
    # Doorways: per doorway in chain order, the top row in the left building, then the right.
    doors: list[Door] = []
    for b in range(n - 1):
        left_row = rng.randrange(height - sh + 1)
        right_row = rng.randrange(height - sh + 1)
        doors.append(Door(buildings[b], buildings[b + 1], left_row, right_row, sh))

    above: list[tuple[str, str]] = []
    right: list[tuple[str, str]] = []
    for b in range(n):
        base = b * per_building
        for r in range(height):
            i, rr = divmod(r, room_h)
            row = base + r * width
            for c in range(width):
                j, cc = divmod(c, room_w)
                if r > 0 and (rr > 0 or cc in open_below[b, i - 1, j]):
                    above.append((cells[row - width + c], cells[row + c]))
                if c + 1 < width and (cc + 1 < room_w or rr in open_right[b, i, j]):
                    right.append((cells[row + c + 1], cells[row + c]))
    for k, d in enumerate(doors):
        left_base = k * per_building + width - 1
        right_base = (k + 1) * per_building
        for t in range(d.height):
            right.append((cells[right_base + (d.right_row + t) * width],
                          cells[left_base + (d.left_row + t) * width]))

    # Vertical offsets that line doorways up, normalised so the topmost building starts at 0.
    offsets = [0]
    for d in doors:
        offsets.append(offsets[-1] + d.left_row - d.right_row)
    top = min(offsets)
    coords = tuple((b * width + c, offsets[b] - top + r)
                   for b in range(n) for r in range(height) for c in range(width))

    is_in: list[tuple[str, str]] = []
    for b in range(n):
        for r in range(height):
            i, rr = divmod(r, room_h)
            si = rr // sh
            row = b * per_building + r * width
            for c in range(width):
                j, cc = divmod(c, room_w)
                room = b * rooms_per_building + i * bw + j
                is_in.append((cells[row + c],
                              sections[room * sections_per_room + si * rw + cc // sw]))
    is_in.extend((s, rooms[k // sections_per_room]) for k, s in enumerate(sections))
    is_in.extend((rm, buildings[k // rooms_per_building]) for k, rm in enumerate(rooms))

    return World(spec=spec, name=name or spec.default_name(), cells=cells, coords=coords,
                 sections=sections, rooms=rooms, buildings=buildings, is_above=tuple(above),
                 is_at_right=tuple(right), is_in=tuple(is_in), walls=tuple(walls),
                 doors=tuple(doors))


def _range(prefix: str, count: int) -> str:
    return f"{prefix}1" if count == 1 else f"{prefix}1..{prefix}{count}"


def _value_list(prefix: str, count: int) -> str:
    """A ``values`` declaration's list: one value is a set of one (``values cell = C1;`` is
    not a value list, ``{C1}`` is)."""
    return _range(prefix, count) if count > 1 else f"{{{prefix}1}}"


def _pairs(name: str, pairs: tuple[tuple[str, str], ...], width: int = 100) -> str:
    if not pairs:
        return f"pairs {name} = {{}};\n"
    lines, line, used = [], [], 4
    for a, b in pairs:
        item = f"({a}, {b})"
        if line and used + len(item) + 2 > width:
            lines.append("    " + ", ".join(line))
            line, used = [], 4
        line.append(item)
        used += len(item) + 2
    lines.append("    " + ", ".join(line))
    return f"pairs {name} = {{\n" + ",\n".join(lines) + "\n};\n"


def command_line(spec: WorldSpec, name: str | None = None) -> str:
    """The ``khc gen`` command that regenerates ``spec`` (and ``name``, if not the default)."""
    def opt(size: Size) -> str:
        return str(size[0]) if size[0] == size[1] else f"{size[0]}x{size[1]}"
    sizes = (f"--buildings {spec.buildings} --building {opt(spec.building)} "
             f"--room {opt(spec.room)} --section {opt(spec.section)}")
    for p in PRESETS.values():
        if (spec.buildings, spec.building, spec.room, spec.section) == (
                p.buildings, (p.building,) * 2, (p.room,) * 2, (p.section,) * 2):
            sizes = f"--config {p.name}"
            break
    return (f"khc gen {sizes} --sigma {spec.sigma!r} --p-move {spec.p_move!r} "
            f"--seed {spec.seed}"
            + (f" --name {name}" if name and name != spec.default_name() else ""))


def ascii_map(world: World) -> str:
    """A picture of the world: ``o`` a cell, ``|`` and ``-`` walls, gaps the open pairs.

    A cell at (x, y) is drawn at column 2x + 1 of line 2y + 1; the characters between two
    cells are blank where the pair is open. Buildings are shifted vertically as in the world's
    coordinates, so the doorways show as gaps between the facing columns.
    """
    width = max(x for x, _ in world.coords) + 1
    height = max(y for _, y in world.coords) + 1
    grid = [[" "] * (2 * width + 1) for _ in range(2 * height + 1)]
    at = dict(zip(world.cells, world.coords))
    for x, y in world.coords:
        grid[2 * y + 1][2 * x + 1] = "o"
        for dx, dy, ch in ((-1, 0, "|"), (1, 0, "|"), (0, -1, "-"), (0, 1, "-")):
            grid[2 * y + 1 + dy][2 * x + 1 + dx] = ch
    for _, lower in world.is_above:
        x, y = at[lower]
        grid[2 * y][2 * x + 1] = " "
    for _, lft in world.is_at_right:
        x, y = at[lft]
        grid[2 * y + 1][2 * x + 2] = " "
    for r in range(0, 2 * height + 1, 2):  # a corner where any wall meets it
        for c in range(0, 2 * width + 1, 2):
            if (r > 0 and grid[r - 1][c] == "|") or (r < 2 * height and grid[r + 1][c] == "|") \
                    or (c > 0 and grid[r][c - 1] == "-") \
                    or (c < 2 * width and grid[r][c + 1] == "-"):
                grid[r][c] = "+"
    return "\n".join("".join(row).rstrip() for row in grid) + "\n"


#: Worlds up to this many cells get their map in the file's header comment.
MAP_IN_HEADER_CELLS = 700


def _command_comment(cmd: str, width: int = 100) -> list[str]:
    if len(cmd) + 14 <= width:
        return [f"% Regenerate: {cmd}"]
    head, _, tail = cmd.partition(" --sigma ")
    return ["% Regenerate:", f"%   {head} \\", f"%     --sigma {tail}"]


def render(world: World) -> str:
    """The world as ``.kh`` text (a world file importing the navigation module)."""
    spec = world.spec
    width, height = spec.building_cells
    room_w, room_h = spec.room_cells
    n = spec.buildings
    head = [
        f"% {world.name}: a navigation world of Serrano et al. (section 7), generated by khc gen.",
        "%",
        f"% Spec: {spec.describe()};",
        f"%       sigma = {spec.sigma!r}, p_move = {spec.p_move!r}, seed = {spec.seed}.",
        *_command_comment(command_line(spec, world.name)),
        "%",
        f"% {spec.n_cells} cells, {spec.n_sections} sections, {spec.n_rooms} rooms,"
        f" {n} building{'s' if n != 1 else ''}. Sizes in cells (width x height):",
        f"% building {width}x{height}, room {room_w}x{room_h},"
        f" section {spec.section[0]}x{spec.section[1]}.",
        "% Buildings stand left to right. No walls inside a room; each wall between two rooms is",
        "% open in ceil(shared/2) of the rows or columns they share, chosen at random.",
        "% Names: cells row-major within each building, building by building; rooms row-major",
        "% within each building; sections row-major within each room, room by room.",
    ]
    if world.doors:
        head.append("% Doorways (one section high; rows counted from each building's top,"
                    " 0-based):")
        for d in world.doors:
            head.append(f"%   {d.left} rows {d.left_row}..{d.left_row + d.height - 1} (right"
                        f" column) <-> {d.right} rows {d.right_row}..{d.right_row + d.height - 1}"
                        " (left column)")
    if len(world.cells) <= MAP_IN_HEADER_CELLS:
        head.append("% Map (o a cell; | and - walls; + corners):")
        head.extend(f"%   {line}" if line else "%" for line in ascii_map(world).splitlines())
    out = ["\n".join(head), "\n", f"world {world.name};\n\n",
           f"import navigation(sigma = {spec.sigma!r}, p_move = {spec.p_move!r});\n\n",
           f"values cell = {_value_list('C', len(world.cells))};\n",
           f"abstract {_range('S', len(world.sections))}, {_range('R', len(world.rooms))}, "
           f"{_range('B', len(world.buildings))};\n\n",
           _pairs("is_above", world.is_above), "\n",
           _pairs("is_at_right", world.is_at_right), "\n",
           _pairs("is_in", world.is_in)]
    return "".join(out)
