"""Benchmark: what opening a compiled artefact costs (issue 19, item 2).

    python bench/bench_artefact.py WORLD.hpomdp [--goal C2 --start C1] [--repeat 3]

For the artefact: its zip members and size, then the wall time and peak memory, from process
start, of ``khc inspect`` and of a one-step ``khc run --max-steps 1`` (each a fresh process,
median of ``--repeat``), and, in this process, what ``khc.load`` spends and how many abstract
actions a request reads. Make a 10,000-cell world with::

    khc gen --config 10k -o /tmp/w10k.kh && khc compile /tmp/w10k.kh -o /tmp/w10k.hpomdp
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _timed(args: list[str]) -> tuple[float, float, int]:
    """Wall seconds, peak MB and exit code of ``python -m khc ARGS`` in a fresh process."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t0 = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-m", "khc", *args], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    return wall, usage.ru_maxrss / 1024, p.returncode


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("artefact")
    ap.add_argument("--goal", default="C2")
    ap.add_argument("--start", default="C1")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    path = args.artefact
    with zipfile.ZipFile(path) as z:
        infos = z.infolist()
    print(f"{path}: {len(infos)} members, {Path(path).stat().st_size / 1e6:.1f} MB "
          f"({sum(i.file_size for i in infos) / 1e6:.1f} MB uncompressed)")
    for label, cmd in (("khc inspect", ["inspect", path]),
                       ("khc run (one step)", ["run", path, "--goal", args.goal, "--start",
                                               args.start, "--max-steps", "1"])):
        runs = [_timed(cmd) for _ in range(args.repeat)]
        walls = [r[0] for r in runs]
        codes = sorted({r[2] for r in runs})
        print(f"{label:<20} wall median {statistics.median(walls):.2f} s "
              f"(min {min(walls):.2f}), peak {max(r[1] for r in runs):.0f} MB, exit {codes}")
    sys.path.insert(0, str(ROOT))
    import khc

    t0 = time.perf_counter()
    h = khc.load(path)
    t1 = time.perf_counter()
    policy = khc.plan(h, args.goal, start=args.start)
    policy.act()
    print(f"khc.load {t1 - t0:.2f} s in this process; the first decision of {args.start} -> "
          f"{args.goal} read {h.actions.loaded} of {len(h.actions)} abstract actions; peak "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
