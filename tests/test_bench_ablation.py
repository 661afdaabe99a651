"""``bench/bench_ablation.py`` (issue 21, docs/experiments.md "Ablation"): its intervals, its
variants as the run options they name, and a short run printing a row per variant."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import bench_ablation as A  # noqa: E402


def test_intervals() -> None:
    row = {"runs": 100, "success_ratio": 0.9, "path_relative_cost_std": 0.5}
    assert A.interval(row) == pytest.approx(1.96 * 0.5 / math.sqrt(90))
    lo, hi = A.success_interval(row)
    assert lo < 0.9 < hi and lo == pytest.approx(0.8256, abs=1e-3)
    lo, hi = A.success_interval({"runs": 233, "success_ratio": 1.0})
    assert hi == pytest.approx(1.0) and lo == pytest.approx(0.9838, abs=1e-3)
    assert math.isnan(A.interval({"runs": 10, "success_ratio": 0.1,
                                  "path_relative_cost_std": 0.0}))


def test_variants_are_the_run_options() -> None:
    from khc.experiments import BenchOptions
    from khc.run import ABSTRACT_ARRIVAL

    from khc.hierarchy.options import Options

    default = BenchOptions()
    # the default (bench and compile): the arrival rule for abstract actions and request
    # policies, the slip delay, requests that wait
    assert A.VARIANTS["down"] == {"interrupt": default.interrupt,
                                  "abstract_arrival": ABSTRACT_ARRIVAL,
                                  "slip_delay": default.slip_delay,
                                  "nonexec_wait": default.nonexec_wait,
                                  "request_arrival": default.request_arrival}
    assert default.request_arrival is True
    assert A.VARIANTS["wait"] == {**A.VARIANTS["down"], "request_arrival": False}
    assert default.slip_delay == Options().slip_delay is not None
    assert default.nonexec_wait is Options().nonexec_wait is True
    assert A.VARIANTS["slip"] == {**A.VARIANTS["wait"], "nonexec_wait": False}
    assert A.VARIANTS["arrival"] == {**A.VARIANTS["slip"], "slip_delay": None}
    assert A.VARIANTS["paper"] == {"interrupt": False, "abstract_arrival": None,
                                   "slip_delay": None, "nonexec_wait": False,
                                   "request_arrival": False}
    assert {v["interrupt"] for v in A.VARIANTS.values()} == {True, False}
    # the fifteenth session's lead, a compile option that is not the default
    assert A.VARIANTS["spread"] == {**A.VARIANTS["wait"], "start_spread": 0.3}
    # every variant but the default says how its request policies end, so that it stays
    # what it was when it was measured
    assert all("request_arrival" in v for v in A.VARIANTS.values())
    assert BenchOptions(**A.VARIANTS["spread"]).compile_options()["start_spread"] == 0.3
    assert Options().start_spread == default.start_spread == 0.0
    # four times the paper's M simulations per abstract action (sixteenth session)
    assert A.VARIANTS["m400"] == {**A.VARIANTS["wait"], "simulations": 400}
    assert BenchOptions(**A.VARIANTS["m400"]).compile_options()["simulations"] == 400
    assert Options().simulations == default.simulations == 100
    assert "simulations" not in default.compile_options()     # older benches resume
    for v in A.VARIANTS.values():           # every variant is a set of bench options
        compiled = BenchOptions(**v).compile_options()
        assert (compiled["slip_delay"], compiled["nonexec_wait"]) == \
            (v["slip_delay"], v["nonexec_wait"])


def test_a_short_run_prints_a_row_per_variant(capsys) -> None:
    assert A.main(["--runs", "2", "--sets", "1", "--sigmas", "0.2",
                   "--variants", "paper,wait", "--fp", ""]) == 0
    rows = [x for x in capsys.readouterr().out.splitlines() if x.startswith("| 1 | 0.2 |")]
    assert [r.split("|")[3].strip() for r in rows] == ["paper", "wait"]
    # the expected success beside the counted one: a probability ± its interval
    mean, half = (float(x) for x in rows[0].split("|")[5].split("±"))
    assert 0.0 <= mean <= 1.0 and half >= 0.0


def test_expected_success_cell() -> None:
    row = {"runs": 100, "expected_success_mean": 0.97, "expected_success_std": 0.1}
    assert A.expected(row) == f"0.9700 ± {1.96 * 0.1 / 10:.4f}"
    assert A.expected({"runs": 100, "expected_success_mean": None,
                       "expected_success_std": None}) == "–"
