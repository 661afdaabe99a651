"""``bench/bench_scaling.py`` (docs/scaling.md): its ladder of sizes is khc gen's presets where
it says so, a measured command's peak counts its children, and rows survive being rewritten.
The benchmark itself is a script; only its end-to-end run on the 128-cell world is here, marked
``bench`` (not in the default run)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import bench_scaling  # noqa: E402
from khc.gen import PRESETS  # noqa: E402


def test_the_ladder_is_the_presets_where_they_exist() -> None:
    for name, preset in (("128", "2x2x2"), ("1458", "3x3x3"), ("10k", "10k"), ("50k", "50k")):
        p = PRESETS[preset]
        assert bench_scaling.SIZES[name] == (p.section, p.room, p.building, p.buildings)
    assert [bench_scaling.cells_of(s) for s in bench_scaling.SIZES.values()] == \
        [128, 1458, 10_000, 50_000, 100_000, 200_000]
    assert bench_scaling.parse_size("4x5x10x5") == ("4x5x10x5", (4, 5, 10, 5))
    with pytest.raises(ValueError, match="unknown size '7k'"):
        bench_scaling.parse_size("7k")


def test_a_commands_peak_counts_its_childrens() -> None:
    # the parent stays small; a forked child holds ~300 MB: compile's workers are such children
    code = ("import os\npid = os.fork()\nif pid == 0:\n    b = bytearray(300 * 2**20)\n"
            "    b[::4096] = b'x' * len(b[::4096])\n    os._exit(0)\nos.waitpid(pid, 0)\n")
    m = bench_scaling.measure(["-c", code], timeout=60, module=False)
    assert m.code == 0
    assert m.peak_mb > 300


def test_rows_are_replaced_by_size_and_flattened_for_the_csv(tmp_path) -> None:
    rows = []
    for size, cells, wall in (("10k", 10_000, 9.0), ("128", 128, 1.0), ("10k", 10_000, 7.0)):
        rows = bench_scaling.keep(rows, {"size": size, "cells": cells, "compile_wall_s": wall,
                                         "stages": {"build": wall / 2}})
        bench_scaling.write_rows(rows, tmp_path, "scaling")
    assert [(r["size"], r["compile_wall_s"]) for r in bench_scaling.read_rows(tmp_path, "scaling")] \
        == [("128", 1.0), ("10k", 7.0)]
    with open(tmp_path / "scaling.csv", newline="") as f:
        got = list(csv.DictReader(f))
    assert [(r["size"], r["stages_build"]) for r in got] == [("128", "0.5"), ("10k", "3.5")]


@pytest.mark.bench
def test_the_script_measures_the_128_cell_world(tmp_path) -> None:
    out = subprocess.run([sys.executable, str(ROOT / "bench" / "bench_scaling.py"), "--sizes",
                          "128", "--skip-dask", "--steps", "20", "--repeat", "1", "--out",
                          str(tmp_path)], capture_output=True, text=True, timeout=600,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert out.returncode == 0, out.stderr
    (row,) = json.loads((tmp_path / "scaling.json").read_text())
    assert row["cells"] == 128 and row["abstract_actions"] > 0 and row["steps"] == 20
    assert row["compile_peak_mb"] > 0 and row["run_wall_s"] > 0
    assert "| 128 | 128 |" in out.stdout
