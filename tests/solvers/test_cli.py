"""``khc solve`` and ``khc evaluate`` end to end (in process)."""

from __future__ import annotations

import json
import os

import pytest

from khc.cli.main import main

from .conftest import DATA

TIGER = os.path.join(DATA, "Tiger.pomdp")


def test_solve_json_and_evaluate(tmp_path, capsys):
    pol = tmp_path / "tiger.npz"
    # a limit no machine reaches: the test checks where sarsop converges, not how fast
    assert main(["solve", TIGER, "--time-limit", "600", "--format", "json", "-o", str(pol)]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("lower", "upper", "time_s", "alphas", "status", "solver"):
        assert key in out
    assert out["solver"] == "sarsop" and out["status"] == "precision_reached"
    assert out["lower"] == pytest.approx(19.371, abs=2e-3)
    assert main(["evaluate", TIGER, str(pol), "--episodes", "300", "--horizon", "100",
                 "--seed", "1", "--format", "json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["ci95"][0] <= ev["mean"] <= ev["ci95"][1] and ev["episodes"] == 300


def test_solve_text_prints_progress_and_summary(capsys):
    assert main(["solve", TIGER, "--solver", "pbvi", "--time-limit", "600"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["time", "lower", "upper", "gap", "#alpha", "#beliefs"]
    assert len(lines) >= 3 and lines[-1].startswith("pbvi: ")


def test_fib_json_has_null_lower(capsys):
    assert main(["solve", TIGER, "--solver", "fib", "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["lower"] is None and out["upper"] > 19.37


def test_discount_one_is_exit_2(tmp_path, capsys):
    src = open(TIGER).read().replace("discount: 0.95", "discount: 1.0")
    path = tmp_path / "t1.pomdp"
    path.write_text(src)
    assert main(["solve", str(path)]) == 2
    err = capsys.readouterr().err
    assert "horizon" in err and "Traceback" not in err
    assert main(["solve", str(path), "--solver", "qmdp", "--horizon", "3", "--format", "json"]) == 0


@pytest.mark.parametrize("argv", [["solve", "/nonexistent.pomdp"],
                                  ["solve", TIGER, "-o", "/nonexistent/dir/p.npz"],
                                  ["solve", TIGER, "--time-limit", "-1"],
                                  ["evaluate", TIGER, "/nonexistent.npz"]])
def test_user_errors_exit_2(argv, capsys):
    assert main(argv) == 2
    assert "Traceback" not in capsys.readouterr().err


def test_registry_and_cli_modules_import_no_numpy():
    import subprocess
    import sys
    code = ("import sys, khc.solvers, khc.cli.solve, khc.cli.evaluate; "
            "print('numpy' in sys.modules, 'scipy' in sys.modules)")
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root,
                         env=dict(os.environ, PYTHONPATH=root)).stdout.split()
    assert out == ["False", "False"]
