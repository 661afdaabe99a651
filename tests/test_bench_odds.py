"""bench/bench_odds.py: the odds that a bench passes issue 21's bar by chance."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import bench_odds as O  # noqa: E402

FIELDS = ["set", "sigma", "planner", "runs", "success_ratio", "expected_success_mean",
          "path_relative_cost_mean", "path_relative_cost_std"]


def _bench(folder: Path, rows: list[tuple]) -> Path:
    folder.mkdir()
    with open(folder / "results.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(FIELDS)
        w.writerows(rows)
    return folder


def test_certain_rows_pass_or_fail_for_certain(tmp_path) -> None:
    """Rows without spread and with success 1 pass every redraw when HP's cost is FP's, and
    fail every one on cost at 1.5 x FP's; TLP's rows and set 3's are not read."""
    same = _bench(tmp_path / "same", [
        (1, 0.5, "hp", 233, 1.0, 1.0, 1.2, 0.0), (1, 0.5, "fp", 233, 1.0, 1.0, 1.2, 0.0),
        (2, 0.5, "hp", 233, 1.0, 1.0, 1.3, 0.0), (2, 0.5, "fp", 233, 1.0, 1.0, 1.3, 0.0),
        (1, 0.5, "tlp", 233, 0.5, 0.5, 9.0, 0.0), (3, 0.2, "hp", 10, 0.0, 0.0, 9.0, 0.0)])
    rows = O.read_rows(same)
    assert sorted(rows) == [("1", "0.5"), ("2", "0.5")]
    assert O.odds(rows, 500, 0) == (1.0, 1.0, 1.0)
    assert O.odds(rows, 500, 0, O.scaled(1.5)) == (0.0, 1.0, 0.0)
    assert O.odds(rows, 500, 0, O.scaled(1.05)) == (1.0, 1.0, 1.0)


def test_success_is_drawn_from_the_expected_success(tmp_path) -> None:
    """A row whose count says 1.0 but whose expected success is 0.96 fails the 0.97 clause
    in most redraws; with no expected-success column the count is used."""
    folder = _bench(tmp_path / "b", [
        (1, 0.6, "hp", 233, 1.0, 0.96, 1.2, 0.1), (1, 0.6, "fp", 233, 1.0, 0.96, 1.2, 0.1)])
    _, success, _ = O.odds(O.read_rows(folder), 4000, 1)
    assert 0.1 < success < 0.5
    old = _bench(tmp_path / "old", [
        (1, 0.6, "hp", 233, 1.0, "", 1.2, 0.1), (1, 0.6, "fp", 233, 1.0, "", 1.2, 0.1)])
    assert O.odds(O.read_rows(old), 500, 1)[1] == 1.0


def test_the_script_prints_its_table(tmp_path, capsys) -> None:
    folder = _bench(tmp_path / "b", [
        (1, 0.6, "hp", 233, 0.98, 0.975, 1.35, 0.4), (1, 0.6, "fp", 233, 0.97, 0.975, 1.24, 0.4)])
    assert O.main([str(folder), "--draws", "200", "--ratios", "1"]) == 0
    out = capsys.readouterr().out
    assert "| as good as FP |" in out and "| cost 1 x FP's, FP's success |" in out
    assert "FP's lowest expected success is 0.9750" in out
    with pytest.raises(SystemExit, match="no such file"):
        O.main([str(tmp_path / "nowhere")])
