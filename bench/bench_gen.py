"""Benchmark: generate and write navigation worlds with khc gen, and lint them.

    python bench/bench_gen.py [--lint] [--repeat 3]

Times ``generate`` + ``render`` + an atomic write (what ``khc gen -o`` does, without the
interpreter start-up) for the paper's largest configuration and two larger worlds.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

WORLDS = [("2x2x2", 128), ("3x3x3", 1458), ("10k", 10_000), ("50k", 50_000)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--lint", action="store_true", help="also time khc lint on each world")
    args = ap.parse_args(argv)
    from khc.check import check_file
    from khc.cli.gen import write_atomic
    from khc.gen import PRESETS, WorldSpec, generate, render

    with tempfile.TemporaryDirectory() as tmp:
        for name, cells in WORLDS:
            p = PRESETS[name]
            spec = WorldSpec(p.building, p.room, p.section, buildings=p.buildings)
            path = Path(tmp) / f"{name}.kh"
            times = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                write_atomic(path, render(generate(spec)))
                times.append(time.perf_counter() - t0)
            line = (f"{name:>6} {cells:>6} cells  {path.stat().st_size / 1e6:6.2f} MB  "
                    f"gen+write best {min(times):.3f} s")
            if args.lint:
                t0 = time.perf_counter()
                ok = check_file(path).ok
                line += f"  lint {time.perf_counter() - t0:.2f} s ({'ok' if ok else 'ERRORS'})"
            print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
