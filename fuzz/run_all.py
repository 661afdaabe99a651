"""Run every fuzz target for a given time, one after the other on one core, and print the
inputs each tried and whether it found a crash.

    python fuzz/run_all.py --seconds 120 [--runs N] [--max-len BYTES] [--only kh_parser,...]
        [--out DIR]

Each target runs as ``python fuzz/TARGET.py -max_total_time=S -workers=1`` (libFuzzer through
atheris; with ``--runs N`` it also stops after N inputs, ``-runs=N``) on the corpus
``DIR/TARGET/corpus`` (seeded from the repository when empty, kept between runs); a crashing input is written to ``DIR/TARGET/crash-*`` and the run of that
target stops there (rerun it to go on). Exit status 1 when any target crashed.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
TARGETS = ("kh_parser", "kh_pipeline", "pomdp_reader", "hpomdp_reader", "lsp_server")


def run(target: str, seconds: int, out: Path, runs: int = 0,
        max_len: int = 0) -> tuple[int, bool, float, str]:
    folder = out / target
    corpus = folder / "corpus"  # kept: a later run goes on from what this one found
    corpus.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, str(HERE / f"{target}.py"), f"-max_total_time={seconds}",
         "-workers=1", "-print_final_stats=1", f"-artifact_prefix={folder}/", str(corpus)]
        + ([f"-runs={runs}"] if runs > 0 else [])
        + ([f"-max_len={max_len}"] if max_len > 0 else []),
        capture_output=True, text=True, cwd=HERE.parent)
    took = time.perf_counter() - t0
    log = proc.stdout + proc.stderr
    (folder / "log.txt").write_text(log)
    if "skipped: atheris is not installed" in log:
        return 0, False, took, "skipped: atheris is not installed"
    runs = [int(m) for m in re.findall(r"stat::number_of_executed_units:\s*(\d+)", log)]
    runs = runs or [int(m) for m in re.findall(r"Done (\d+) runs", log)]
    progress = [int(m) for m in re.findall(r"^#(\d+)\s", log, re.M)]
    n = max(runs + progress + [0])
    crashed = proc.returncode != 0
    return n, crashed, took, (f"crash: see {folder}" if crashed else "")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=int, default=60, help="time per target (default 60)")
    ap.add_argument("--runs", type=int, default=0,
                    help="also stop each target after this many inputs (default: time only)")
    ap.add_argument("--max-len", type=int, default=0,
                    help="longest input in bytes (default: 64 KiB, fuzz/common.py MAX_BYTES)")
    ap.add_argument("--only", default="", help="comma-separated targets (default: all)")
    ap.add_argument("--out", default="fuzz-out", help="where logs and crashes go")
    args = ap.parse_args()
    targets = [t for t in args.only.split(",") if t] or list(TARGETS)
    unknown = sorted(set(targets) - set(TARGETS))
    if unknown:
        print(f"khc: error: no fuzz target {unknown[0]} (there are: {', '.join(TARGETS)})")
        return 2
    out = Path(args.out)
    any_crash = False
    print(f"{'target':<15} {'inputs tried':>12} {'seconds':>8} {'per s':>7}  result")
    for t in targets:
        n, crashed, took, note = run(t, args.seconds, out, args.runs, args.max_len)
        any_crash |= crashed
        print(f"{t:<15} {n:>12,} {took:>8.0f} {n / max(took, 1e-9):>7.0f}  "
              f"{note or 'no crash'}", flush=True)
    return 1 if any_crash else 0


if __name__ == "__main__":
    raise SystemExit(main())
