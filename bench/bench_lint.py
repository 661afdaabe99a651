"""Benchmark: lint a generated navigation world (default 10,000 cells) with all its pairs and
its hierarchy, and report wall time and peak memory.

    python bench/bench_lint.py [--cells-side 100] [--repeat 3]

The world is a square grid of cells, grouped into 5x5-cell sections, 2x2-section rooms and
rooms into two buildings; every adjacency is an explicit pair (so the file is as large as a
generated world gets: ~20,000 neighbour pairs and ~10,600 hierarchy pairs).
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path


def grid_world(side: int, section: int = 5, room: int = 2) -> str:
    def cell(r: int, c: int) -> str:
        return f"C{r * side + c + 1}"

    lines = ["world grid;", "import navigation(sigma = 0.2);",
             f"values cell = C1..C{side * side};"]
    above = [f"({cell(r, c)}, {cell(r + 1, c)})" for r in range(side - 1) for c in range(side)]
    right = [f"({cell(r, c + 1)}, {cell(r, c)})" for r in range(side) for c in range(side - 1)]
    lines.append("pairs is_above = {" + ", ".join(above) + "};")
    lines.append("pairs is_at_right = {" + ", ".join(right) + "};")
    per_side = side // section
    sec = lambda r, c: f"S{(r // section) * per_side + c // section + 1}"  # noqa: E731
    rooms_side = per_side // room
    rm = lambda sr, sc: f"R{(sr // room) * rooms_side + sc // room + 1}"  # noqa: E731
    n_sections = per_side * per_side
    n_rooms = rooms_side * rooms_side
    pairs = [f"({cell(r, c)}, {sec(r, c)})" for r in range(side) for c in range(side)]
    pairs += [f"(S{sr * per_side + sc + 1}, {rm(sr, sc)})"
              for sr in range(per_side) for sc in range(per_side)]
    pairs += [f"(R{i + 1}, B{1 if i < n_rooms // 2 else 2})" for i in range(n_rooms)]
    lines.append(f"abstract S1..S{n_sections}, R1..R{n_rooms}, B1, B2;")
    lines.append("pairs is_in = {" + ", ".join(pairs) + "};")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells-side", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    from khc.check import check_file

    text = grid_world(args.cells_side)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "grid.kh"
        path.write_text(text)
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            result = check_file(path)
            times.append(time.perf_counter() - t0)
        errors = [d for d in result.diagnostics if d.is_error]
        peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"cells: {args.cells_side ** 2}  file: {len(text) / 1e6:.2f} MB  "
          f"errors: {len(errors)}")
    print(f"lint time: best {min(times):.2f} s, mean {sum(times) / len(times):.2f} s "
          f"over {args.repeat} runs")
    print(f"peak memory (whole process, max RSS): {peak_mib:.0f} MiB")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
