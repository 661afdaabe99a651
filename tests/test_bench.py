"""``khc bench``: the paper's table of configurations, the units of work, the outputs, the
argument errors and ``--resume``."""

from __future__ import annotations

import csv
import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from khc import experiments
from khc.experiments import TIME_COLUMNS, Config, configurations, units

ROOT = Path(__file__).resolve().parent.parent


def test_the_papers_table_has_22_configurations() -> None:
    configs = configurations()
    assert len(configs) == 22
    assert [c.sigma for c in configs if c.set == 1] == list(experiments.SIGMAS)
    assert {c.belief for c in configs if c.set == 2} == {"uniform"}
    assert [(c.section, c.room, c.building) for c in configs if c.set == 3] == \
        list(experiments.SIZES)
    # set 2 has no TLP (it needs the initial building), set 3 no FP
    assert {c.planners for c in configs} == {("hp", "tlp", "fp"), ("hp", "fp"), ("hp", "tlp")}
    assert sum(len(c.planners) for c in configs) == 53
    assert [c.cells for c in configs if c.set == 3] == [128, 288, 648, 1458]


def test_units_group_rows_by_world_and_planner() -> None:
    configs = configurations()
    us = units(configs)
    # sets 1 and 2 at the same sigma share a world, and set 3's 2x2x2 is set 1's at 0.2
    hp_02 = next(u for u in us if u.planner == "hp" and u.world == (2, 2, 2, 0.2))
    assert sorted(c.set for c in hp_02.configs) == [1, 2, 3]
    assert sum(len(u.configs) for u in us) == 53
    done = {configs[0].key("hp")}
    assert sum(len(u.configs) for u in units(configs, done)) == 52


def test_filters_and_bad_sets() -> None:
    assert len(configurations((1,), sigmas=(0.2, 1.0))) == 2
    assert len(configurations((3,), sizes=((3, 2, 2),))) == 1
    with pytest.raises(Exception, match="no experiment set 4"):
        configurations((4,))


def _row(**kw) -> dict:
    base = {"set": 1, "sigma": 0.2, "section": 2, "room": 2, "building": 2, "cells": 128,
            "belief": "known", "planner": "hp", "runs": 3, "success_ratio": 1.0,
            "path_relative_cost_mean": 1.1, "path_relative_cost_std": 0.1,
            "relative_error_mean": 0.0, "relative_error_std": 0.0, "init_time_s": 0.5,
            "planning_time_s_mean": 0.01, "planning_time_s_std": 0.001,
            "planning_time_s_median": 0.01, "steps_mean": 12.0, "wall_s": 1.0,
            "khc_version": "0", "seed": 0, "options": "{}", "failures": {}}
    base.update(kw)
    return base


def test_outputs_are_in_the_tables_order_with_the_issues_columns() -> None:
    rows = [_row(planner="fp", init_time_s=None, planning_time_s_mean=0.5),
            _row(sigma=1.0), _row(planner="tlp", planning_time_s_mean=0.2), _row()]
    text = experiments.to_csv(rows)
    got = list(csv.DictReader(io.StringIO(text)))
    assert [(r["sigma"], r["planner"]) for r in got] == \
        [("0.2", "hp"), ("0.2", "tlp"), ("0.2", "fp"), ("1.0", "hp")]
    for col in ("set", "sigma", "section", "room", "building", "belief", "planner", "runs",
                "success_ratio", "expected_success_mean", "expected_success_std",
                "path_relative_cost_mean", "path_relative_cost_std",
                "relative_error_mean", "relative_error_std", "init_time_s",
                "planning_time_s_mean", "planning_time_s_std", "steps_mean", "khc_version",
                "seed", "options"):
        assert col in got[0]
    assert got[2]["init_time_s"] == ""        # FP has no initialisation
    s = experiments.summary(rows)
    assert s["hp_min_success"] == 1.0
    assert s["min_speedup_fp"] == pytest.approx(50.0)
    assert s["min_speedup_tlp"] == pytest.approx(20.0)
    assert "| 1 | 2,2,2 (128) | 0.2 | known | TLP |" in experiments.table(rows)


def test_figures() -> None:
    pytest.importorskip("matplotlib")
    from khc import plots

    rows = [_row(sigma=s, planner=p, success_ratio=1.0 - s / 3, init_time_s=None if p == "fp"
                 else 0.5) for s in (0.2, 0.6, 1.0) for p in ("hp", "tlp", "fp")]
    rows += [_row(set=3, section=k, cells=c, planner=p) for k, c in ((2, 128), (3, 288))
             for p in ("hp", "tlp")]
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        for s in (1, 3):
            path = plots.set_figure(rows, s, Path(tmp))
            assert path.name == f"set{s}.png"
            assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _bench(out: Path, *args: str) -> subprocess.Popen:
    # a time limit no solve reaches, so that the results depend on the seed alone (a solve
    # that stops on its time limit depends on the machine's speed; docs/experiments.md)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, "-m", "khc", "bench", "--set", "1", "--sigmas",
                             "0.2", "--runs", "3", "--time-limit", "120", "--no-plots", "-o", str(out),
                             *args],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _without_times(path: Path) -> list[dict]:
    rows = list(csv.DictReader(io.StringIO(path.read_text())))
    return [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in rows]


def test_resume_after_a_kill_gives_the_same_csv(tmp_path) -> None:
    """An uninterrupted bench, and one killed after its first row then resumed, end with the
    same CSV (the measured times aside)."""
    whole = _bench(tmp_path / "whole")
    out, err = whole.communicate(timeout=600)
    assert whole.returncode == 0, err
    killed_dir = tmp_path / "killed"
    killed = _bench(killed_dir)
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and killed.poll() is None:
        results = killed_dir / "results.json"
        if results.exists() and json.loads(results.read_text())["rows"]:
            break
        time.sleep(0.05)
    killed.kill()
    killed.communicate()
    partial = json.loads((killed_dir / "results.json").read_text())["rows"]
    assert 1 <= len(partial) < 3, "the kill came too late to test a resume"
    resumed = _bench(killed_dir, "--resume")
    out, err = resumed.communicate(timeout=600)
    assert resumed.returncode == 0, err
    assert _without_times(killed_dir / "results.csv") == \
        _without_times(tmp_path / "whole" / "results.csv")
    assert len(_without_times(killed_dir / "results.csv")) == 3
    report = (killed_dir / "report.md").read_text()
    assert "Rules every planner follows" in report and report.count("--resume") == 1
    assert "a move that cannot be made is a wait at the step cost" in report
    from khc.solvers.dense import compiled_loops

    meta = json.loads((killed_dir / "results.json").read_text())["meta"]
    assert meta["compiled"] == (compiled_loops() or "none (numba is not installed: numpy only)")
    assert f"compiled loops where they apply: {meta['compiled']}." in report


def test_no_nonexec_wait_reaches_the_compile_and_the_report(run_khc, tmp_path) -> None:
    """``khc bench --no-nonexec-wait`` compiles the worlds with a move into a wall costing R- in
    the requests' policies too, records it with the results, and says so in the report."""
    code, _, err = run_khc("bench", "--set", "1", "--sigmas", "0.2", "--runs", "1",
                           "--no-plots", "--no-nonexec-wait", "-o", str(tmp_path))
    assert code == 0, err
    meta = json.loads((tmp_path / "results.json").read_text())["meta"]
    assert meta["options"]["nonexec_wait"] is False
    row = next(csv.DictReader(io.StringIO((tmp_path / "results.csv").read_text())))
    assert json.loads(row["options"])["nonexec_wait"] is False
    # the run's belief at the goal where it declared arrival: the expected success
    assert 0.95 <= float(row["expected_success_mean"]) <= 1.0
    report = (tmp_path / "report.md").read_text()
    assert "a move that cannot be made costs R−, as in the abstract actions" in report
    assert "*Expected success* is the mean over a row's runs" in report
    assert "| success | expected success | path rel. cost |" in report


def test_start_spread_reaches_the_compile_and_the_report(run_khc, tmp_path) -> None:
    """``khc bench --start-spread P`` compiles the worlds with it, records it with the results
    and says so in the report; a bench without it records no such option, so one made before
    it existed resumes as it was."""
    code, _, err = run_khc("bench", "--set", "1", "--sigmas", "0.2", "--runs", "1",
                           "--no-plots", "--start-spread", "0.3", "-o", str(tmp_path / "w"))
    assert code == 0, err
    meta = json.loads((tmp_path / "w" / "results.json").read_text())["meta"]
    assert meta["options"]["start_spread"] == 0.3
    row = next(csv.DictReader(io.StringIO((tmp_path / "w" / "results.csv").read_text())))
    assert json.loads(row["options"])["start_spread"] == 0.3
    report = (tmp_path / "w" / "report.md").read_text()
    assert "solved from a start belief with 0.3 of it on their area's cells" in report
    assert "start_spread" not in experiments.BenchOptions().compile_options()
    with pytest.raises(SystemExit) as exc:                     # argparse's usage error
        run_khc("bench", "--set", "1", "--sigmas", "0.2", "--start-spread", "1",
                "-o", str(tmp_path / "x"))
    assert exc.value.code == 2


def test_request_arrival_is_recorded_and_said(run_khc, tmp_path) -> None:
    """HP's request policies pass control down on the belief by default; ``khc bench
    --no-request-arrival`` turns that off. Both are recorded with the results and said in the
    report, and a bench made before the option existed does not resume under it."""
    for extra, want in (([], True), (["--no-request-arrival"], False)):
        folder = tmp_path / f"w{want}"
        code, _, err = run_khc("bench", "--set", "1", "--sigmas", "0.2", "--runs", "1",
                               "--no-plots", *extra, "-o", str(folder))
        assert code == 0, err
        meta = json.loads((folder / "results.json").read_text())["meta"]
        assert meta["options"]["request_arrival"] is want
        row = next(csv.DictReader(io.StringIO((folder / "results.csv").read_text())))
        assert json.loads(row["options"])["request_arrival"] is want
        said = "the request's policies above the bottom level pass control down" in \
            (folder / "report.md").read_text()
        assert said is want
    results = tmp_path / "wTrue" / "results.json"
    data = json.loads(results.read_text())
    del data["meta"]["options"]["request_arrival"]          # as a bench before it wrote it
    results.write_text(json.dumps(data))
    code, _, err = run_khc("bench", "--set", "1", "--sigmas", "0.2", "--runs", "1",
                           "--no-plots", "--resume",
                           "-o", str(tmp_path / "wTrue"))
    assert code != 0 and "other options" in err, err


def test_argument_errors(run_khc, tmp_path) -> None:
    for args, message in ((("--set", "5"), "--set takes"), (("--runs", "0"), "--runs"),
                          (("--sizes", "3x2"), "--sizes takes"),
                          (("--set", "1", "--sigmas", "0.25"), "no configuration matches"),
                          (("--solver", "nope"), "unknown solver")):
        code, _, err = run_khc("bench", "-o", str(tmp_path / "x"), *args)
        assert code == 2 and message in err and "Traceback" not in err, (args, err)
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "results.json").write_text(json.dumps(
        {"meta": {"options": {"runs": 20, "seed": 0}}, "rows": [_row()]}))
    code, _, err = run_khc("bench", "--set", "1", "--sigmas", "0.2", "-o", str(tmp_path / "old"))
    assert code == 2 and "--resume continues them" in err
    code, _, err = run_khc("bench", "--set", "1", "--sigmas", "0.2", "--resume", "-o",
                           str(tmp_path / "old"))
    assert code == 2 and "other options" in err
    (tmp_path / "old" / "results.json").write_text("{not json")
    code, _, err = run_khc("bench", "--set", "1", "--resume", "-o", str(tmp_path / "old"))
    assert code == 2 and "not the results of a khc bench" in err


def test_config_key_matches_row_key() -> None:
    c = Config(1, 2, 2, 2, 0.5, "known", ("hp",))
    row = _row(sigma=0.5)
    assert experiments.row_key(row) == c.key("hp")
