"""Time the Cassandra reader and writer on benchmark files and print a table.

Run from the repository root:

    python bench/bench_cassandra.py [--shared DIR] [--repeat N] [FILE ...]

For each file: read time, peak Python memory while reading (tracemalloc; numpy and scipy
allocate through it), dumps time, size of the written text, time to read that text back, and
whether the round trip is bit-identical. Times are the best of ``--repeat`` runs; the memory
run is a separate run, since tracemalloc slows Python down.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from khc.pomdp.cassandra import dumps, loads, models_equal, read  # noqa: E402

DEFAULT_FILES = ["baseball.POMDP", "prism-rocks-12-95.pomdp", "fourth.POMDP", "aloha.30.POMDP",
                 "TagAvoid.pomdp", "Hallway2.pomdp", "Tiger.pomdp"]


def best(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", default=DEFAULT_FILES)
    ap.add_argument("--shared", default=os.environ.get("KHC_SHARED_POMDP",
                                                       "/work/shared/benchmarks/pomdp"))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    header = (f"{'file':28s} {'MB':>6s} {'S':>6s} {'A':>3s} {'O':>5s} {'kind':>6s} "
              f"{'read s':>7s} {'peak MB':>8s} {'dumps s':>8s} {'out MB':>7s} {'reread s':>9s} "
              f"{'same':>5s}")
    print(header)
    print("-" * len(header))
    for name in args.files:
        path = Path(name) if os.path.sep in name else Path(args.shared) / name
        if not path.is_file():
            print(f"{name:28s} (missing)")
            continue
        t_read, m = best(lambda: read(path), args.repeat)
        tracemalloc.start()
        read(path)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        t_dump, text = best(lambda: dumps(m), args.repeat)
        t_back, back = best(lambda: loads(text), args.repeat)
        print(f"{path.name:28s} {path.stat().st_size / 1e6:6.2f} {m.n_states:6d} {m.n_actions:3d} "
              f"{m.n_observations:5d} {'sparse' if m.is_sparse() else 'dense':>6s} "
              f"{t_read:7.2f} {peak / 2**20:8.1f} {t_dump:8.2f} {len(text) / 1e6:7.2f} "
              f"{t_back:9.2f} {str(models_equal(m, back)):>5s}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
