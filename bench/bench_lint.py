"""Benchmark: lint a generated navigation world (default 10,000 cells) with all its pairs and
its hierarchy, and report wall time and peak memory.

    python bench/bench_lint.py [--cells-side 100] [--repeat 3] [--ground] [--cut]

With ``--ground`` it lints the whole way (``khc lint``: check, lower, ground, weigh, and the
passes over the bottom POMDP) and gives each stage's time, the connectivity pass (KH804)
among them; without, only the check stage (``khc lint --check-only``). ``--cut`` removes the
pairs between the grid's upper and lower halves, so that the pass has a world in two parts to
report (with ``--ground``: the diagnostic's own cost, the search for joining pairs included).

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


def grid_world(side: int, section: int = 5, room: int = 2, cut: bool = False) -> str:
    """The grid; with ``cut``, no pair joins its upper and lower halves (a world in two parts,
    KH804)."""
    def cell(r: int, c: int) -> str:
        return f"C{r * side + c + 1}"

    lines = ["world grid;", "import navigation(sigma = 0.2);",
             f"values cell = C1..C{side * side};"]
    above = [f"({cell(r, c)}, {cell(r + 1, c)})" for r in range(side - 1) for c in range(side)
             if not (cut and r == side // 2 - 1)]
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
    ap.add_argument("--ground", action="store_true",
                    help="lint through grounding and weighing, with each stage's time")
    ap.add_argument("--cut", action="store_true",
                    help="no pairs between the grid's upper and lower halves")
    args = ap.parse_args(argv)
    from khc.check import check_file
    from khc.pipeline import Timings, bottom_pomdp

    text = grid_world(args.cells_side, cut=args.cut)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "grid.kh"
        path.write_text(text)
        times = []
        stages: list[dict[str, float]] = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            if args.ground:
                result = bottom_pomdp(path, timings=Timings())
                stages.append(result.timings.stages)
            else:
                result = check_file(path)
            times.append(time.perf_counter() - t0)
        errors = [d for d in result.diagnostics if d.is_error]
        warnings = sorted({d.code for d in result.diagnostics if not d.is_error})
        peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"cells: {args.cells_side ** 2}  file: {len(text) / 1e6:.2f} MB  "
          f"errors: {len(errors)}  warnings: {', '.join(warnings) or 'none'}")
    print(f"lint time: best {min(times):.2f} s, mean {sum(times) / len(times):.2f} s "
          f"over {args.repeat} runs")
    if stages:
        print("stages (best of the runs): " + ", ".join(
            f"{name} {min(st.get(name, 0.0) for st in stages):.3f} s" for name in stages[0]))
    print(f"peak memory (whole process, max RSS): {peak_mib:.0f} MiB")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
