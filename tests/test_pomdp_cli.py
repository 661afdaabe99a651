"""``khc pomdp``: every file it writes carries an ``R:`` line (APPL SARSOP aborts on a file
without one) and reads back with khc's reader as the model it was written from; ``--goal G``
writes FP's task POMDP of G, which khc's solvers solve."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import khc
from khc.hierarchy.local import ABSB_G, ABSB_NG, EXTRA, TERMINATE
from khc.pipeline import bottom_pomdp
from khc.pomdp import cassandra
from khc.run.planners import FlatPolicy
from khc.solvers import solve
from khc.solvers.result import Settings

ROOT = Path(__file__).resolve().parent.parent
PAPER12 = ROOT / "examples" / "paper12.kh"
CARRY = ROOT / "examples" / "carry.kh"


@pytest.fixture(scope="module")
def world222(tmp_path_factory) -> Path:
    from khc.cli.main import main

    out = tmp_path_factory.mktemp("gen") / "w222.kh"
    assert main(["gen", "--config", "2x2x2", "-o", str(out)]) == 0
    return out


def _r_lines(path: Path) -> list[str]:
    return [ln for ln in path.read_text().splitlines() if ln.startswith("R:")]


@pytest.mark.parametrize("which", ["paper12", "carry", "2x2x2"])
def test_the_bottom_pomdp_file_has_an_r_line_and_reads_back(which, world222, tmp_path,
                                                           run_khc):
    world = {"paper12": PAPER12, "carry": CARRY, "2x2x2": world222}[which]
    out = tmp_path / "bottom.pomdp"
    code, _, err = run_khc("pomdp", str(world), "-o", str(out))
    assert code == 0, err
    assert _r_lines(out) == ["R: * : * : * : * 0"]
    expected = bottom_pomdp(world).bottom.model
    assert cassandra.models_equal(cassandra.read(out), expected)


@pytest.fixture(scope="module")
def h12():
    return khc.compile_file(PAPER12, cache_dir=False, precision=5.0, simulations=50)


def test_the_task_pomdp_is_fps_and_reads_back(h12, tmp_path, run_khc):
    """What ``--goal C12`` writes is, read back, the POMDP FP plans with for C12."""
    out = tmp_path / "task.pomdp"
    code, _, err = run_khc("pomdp", str(PAPER12), "--goal", "C12", "-o", str(out))
    assert code == 0, err
    assert _r_lines(out)
    back = cassandra.read(out)
    fp = FlatPolicy(h12, "C12", start=None).policies[0].local.model
    assert cassandra.models_equal(back, fp)


def test_the_task_pomdp_has_the_papers_rewards_and_an_absorbing_goal(tmp_path, run_khc):
    out = tmp_path / "task.pomdp"
    code, _, err = run_khc("pomdp", str(PAPER12), "--goal", "C12", "-o", str(out))
    assert code == 0, err
    m = cassandra.read(out)
    cells = [f"C{i}" for i in range(1, 13)]
    assert m.states == (*cells, EXTRA, ABSB_G, ABSB_NG)
    assert m.actions == ("up", "down", "left", "right", TERMINATE)
    S = {s: i for i, s in enumerate(m.states)}
    term = m.actions.index(TERMINATE)
    R = m.expected_reward()
    T = [np.asarray(cassandra.as_dense(t)) for t in m.T]
    # terminate: R+ at the goal (into absb_g), R- anywhere else (into absb_ng)
    assert R[term, S["C12"]] == 100.0 and T[term][S["C12"], S[ABSB_G]] == 1.0
    assert all(R[term, S[c]] == -100.0 and T[term][S[c], S[ABSB_NG]] == 1.0
               for c in cells[:-1])
    # absb_g is absorbing under every action, and terminate keeps earning R+ there
    # (eq:aa-r-6): the paper's reason, "retrieve a larger accumulated reward"
    assert all(t[S[ABSB_G], S[ABSB_G]] == 1.0 for t in T)
    assert R[term, S[ABSB_G]] == 100.0
    # a possible move costs the step cost; the start is uniform over the cells
    assert R[m.actions.index("up"), S["C3"]] == -1.0
    assert m.start.tolist() == [1 / 12] * 12 + [0.0] * 3


def test_the_task_pomdp_is_solved_by_khc(tmp_path, run_khc):
    out = tmp_path / "task.pomdp"
    assert run_khc("pomdp", str(PAPER12), "--goal", "C12", "-o", str(out))[0] == 0
    res = solve(cassandra.read(out), "sarsop", Settings(time_limit=3.0, precision=5.0))
    assert res.lower <= res.upper
    # near R+/(1-gamma) = 2000, less the few steps to reach C12 and the wrong ends
    assert 1000 < res.lower <= 2000 and res.upper <= 2000


def test_reward_options_change_the_task(tmp_path, run_khc):
    out = tmp_path / "task.pomdp"
    code, _, err = run_khc("pomdp", str(PAPER12), "--goal", "C1", "--r-plus", "10",
                           "--step-cost", "-2", "--discount", "0.9", "-o", str(out))
    assert code == 0, err
    m = cassandra.read(out)
    term = m.actions.index(TERMINATE)
    assert m.discount == 0.9
    assert m.expected_reward()[term, m.states.index("C1")] == 10.0
    assert m.expected_reward()[m.actions.index("down"), m.states.index("C1")] == -2.0


def test_a_goal_as_values_is_accepted(world222, tmp_path, run_khc):
    from khc.weigh import value_name

    bottom = bottom_pomdp(world222).bottom
    goal = ",".join(f"{v}={value_name(bottom.values[v][bottom.state_values[7, k]])}"
                    for k, v in enumerate(bottom.variables))
    out = tmp_path / "task.pomdp"
    code, _, err = run_khc("pomdp", str(world222), "--goal", goal, "-o", str(out))
    assert code == 0, err
    m = cassandra.read(out)
    term = m.actions.index(TERMINATE)
    assert m.expected_reward()[term, 7] == 100.0


@pytest.mark.parametrize("argv, fragment", [
    (["--goal", "C99"], "--goal: unknown state 'C99'; did you mean 'C9'?"),
    (["--step-cost", "-2"], "give --goal too"),
])
def test_a_bad_goal_is_one_located_line(argv, fragment, tmp_path, run_khc):
    out = tmp_path / "task.pomdp"
    code, stdout, err = run_khc("pomdp", str(PAPER12), *argv, "-o", str(out))
    assert code == 2 and stdout == "" and not out.exists()
    assert len(err.splitlines()) == 1 and fragment in err
    if "C99" in fragment:
        assert err.startswith(f"khc: error: {PAPER12}: ")
