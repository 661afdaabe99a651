"""Unit tests of the Cassandra reader and writer (khc.pomdp.cassandra)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from khc.errors import InputError, UsageError
from khc.pomdp import cassandra
from khc.pomdp.cassandra import dumps, loads, models_equal, read, write
from khc.pomdp.model import as_dense, from_dense

DATA = Path(__file__).resolve().parents[1] / "data" / "pomdp"

TIGER_HEAD = """discount: 0.95
values: reward
states: tiger-left tiger-right
actions: listen open-left open-right
observations: obs-left obs-right
"""
TIGER_BODY = """T: listen identity
T: open-left uniform
T: open-right uniform
O: listen
0.85 0.15
0.15 0.85
O: open-left uniform
O: open-right uniform
R: listen : * : * : * -1
R: open-left : tiger-left : * : * -100
R: open-left : tiger-right : * : * 10
R: open-right : tiger-left : * : * 10
R: open-right : tiger-right : * : * -100
"""

# file: (S, A, O, discount, values, [(matrix, action, row, col, value)], start or None)
FILES = {
    "Tiger.pomdp": (2, 3, 2, 0.95, "reward",
                    [("T", 0, 0, 0, 1.0), ("T", 1, 0, 1, 0.5), ("Z", 0, 0, 0, 0.85),
                     ("Z", 0, 1, 0, 0.15), ("R", 1, 0, 1, -100.0), ("R", 2, 0, 0, 10.0)],
                    [0.5, 0.5]),
    "tiger.95.POMDP": (2, 3, 2, 0.95, "reward", [("Z", 0, 1, 1, 0.85), ("R", 0, 1, 0, -1.0)],
                       [0.5, 0.5]),
    "4x3.95.POMDP": (11, 4, 6, 0.95, "reward", [], None),
    "cheese.95.POMDP": (11, 4, 7, 0.95, "reward", [], None),
    "shuttle.95.POMDP": (8, 3, 5, 0.95, "reward",
                         [("T", 0, 0, 1, 1.0), ("T", 2, 1, 1, 0.4), ("T", 2, 1, 4, 0.3)],
                         [0, 0, 0, 0, 0, 0, 0, 1.0]),
    "paint.95.POMDP": (4, 4, 2, 0.95, "reward", [], None),
    "parr95.95.POMDP": (7, 3, 6, 0.95, "reward", [("T", 0, 0, 1, 0.5), ("R", 0, 5, 3, 2.0)],
                        [1.0, 0, 0, 0, 0, 0, 0]),
    "1d.POMDP": (4, 2, 2, 0.75, "reward", [("T", 0, 3, 0, 0.333333), ("T", 1, 1, 3, 1.0)],
                 [0.25] * 4),
    "marking.POMDP": (9, 4, 3, 0.87, "reward", [], None),
    "mcc-example1.POMDP": (4, 3, 3, 0.75, "reward", [], None),
    "saci-s12-a6-z5.95.POMDP": (12, 6, 5, 0.95, "reward", [], None),
    "stand-tiger.95.POMDP": (4, 4, 4, 0.95, "reward", [], None),
    "4x5x2.95.POMDP": (39, 4, 4, 0.95, "reward", [], None),
    "Hallway.pomdp": (60, 5, 21, 0.95, "reward", [], None),
    "tiger-grid.POMDP": (36, 5, 17, 0.95, "reward", [], None),
    "milos-aaai97.POMDP": (20, 6, 8, 0.9, "reward", [], None),
    "iff.POMDP": (104, 4, 22, 0.999, "reward", [], None),
    "mit.POMDP": (204, 4, 28, 0.99, "reward", [], None),
    "Hallway2.pomdp": (92, 5, 17, 0.95, "reward", [], None),
    "TagAvoid.pomdp": (870, 5, 30, 0.95, "reward",
                       [("T", 4, 0, 0, 0.0), ("T", 4, 0, 29, 1.0), ("T", 3, 1, 1, 0.4), ("T", 3, 1, 2, 0.4), ("R", 0, 5, 7, -1.0), ("R", 4, 0, 0, 10.0),
                        ("R", 4, 29, 29, 0.0)], None),
    "network.POMDP": (7, 4, 2, 0.95, "reward", [], None),
}


@pytest.fixture(scope="module")
def models():
    return {name: read(DATA / name) for name in FILES}


def entry(m, label, a, r, c):
    return float(as_dense({"T": m.T, "Z": m.Z, "R": m.R}[label][a])[r, c])


@pytest.mark.parametrize("name", sorted(FILES))
def test_file_reads(models, name):
    S, A, O, discount, values, entries, start = FILES[name]
    m = models[name]
    assert (m.n_states, m.n_actions, m.n_observations) == (S, A, O)
    assert m.discount == discount and m.values == values
    assert m.validate() == []
    for label, a, r, c, v in entries:
        assert entry(m, label, a, r, c) == v, (label, a, r, c)
    if start is not None:
        assert m.start.tolist() == start
    assert m.meta["source"].endswith(name)


@pytest.mark.parametrize("name", sorted(FILES))
def test_file_round_trip(models, name):
    m = models[name]
    back = loads(dumps(m))
    assert models_equal(m, back)
    assert back.is_sparse() == m.is_sparse()


def test_tiger_expected_reward(models):
    m = models["Tiger.pomdp"]
    assert m.states == ("tiger-left", "tiger-right")
    assert m.observations == ("obs-left", "obs-right")
    np.testing.assert_array_equal(m.expected_reward(), [[-1, -1], [-100, 10], [10, -100]])


def test_numbered_names_and_numeric_references(models):
    m = models["shuttle.95.POMDP"]
    assert m.states == tuple(str(i) for i in range(8))
    assert m.actions == ("TurnAround", "GoForward", "Backup")
    text = dumps(m)
    assert "states: 8" in text and "observations: 5" in text


def test_obs_dependent_reward_kept(models):
    m = models["1d.POMDP"]  # R: * : * : goal : goal 1.0
    assert m.R_obs is not None and m.R_obs.shape == (2, 4, 4, 2)
    assert m.R_obs[0, 2, 3, 1] == 1.0 and m.R_obs[0, 2, 3, 0] == 0.0
    # R holds the expectation over the observation, so R-only solvers agree
    np.testing.assert_array_equal(m.expected_reward(), [[0, 0, 1, 0], [0, 1, 0, 0]])


# --- forms -----------------------------------------------------------------------------------

def tiger(body: str = TIGER_BODY, head: str = TIGER_HEAD, start: str = ""):
    return loads(head + start + body)


def test_comments_crlf_and_layout():
    text = (TIGER_HEAD + TIGER_BODY).replace("\n", "  # note\r\n")
    m = loads(text)
    assert models_equal(m, tiger())
    assert loads((TIGER_HEAD + TIGER_BODY).replace("\n", " ")).Z[0][0, 1] == 0.15


def test_preamble_any_order_and_signed_discount():
    head = ("observations: obs-left obs-right\nactions: listen open-left open-right\n"
            "states: tiger-left tiger-right\nvalues: cost\ndiscount: +0.5\n")
    m = tiger(head=head)
    assert m.discount == 0.5 and m.values == "cost"
    np.testing.assert_array_equal(m.expected_reward()[0], [1, 1])  # costs are negated
    assert models_equal(loads(dumps(m)), m)


def test_floats_and_ints():
    body = TIGER_BODY.replace("0.85 0.15\n0.15 0.85", "85e-2 1.5E-01\n0.15 8.5e-1")
    m = tiger(body)
    assert m.Z[0][0, 0] == 0.85 and m.Z[0][0, 1] == 0.15 and m.Z[0][1, 1] == 0.85
    m = tiger(TIGER_BODY.replace("0.85 0.15", "1 0").replace("identity", "\n1 0 0 1"))
    assert m.Z[0][0, 0] == 1.0 and m.T[0][1, 1] == 1.0


def test_start_forms():
    assert tiger(start="start: uniform\n").start.tolist() == [0.5, 0.5]
    assert tiger(start="start: tiger-right\n").start.tolist() == [0.0, 1.0]
    assert tiger(start="start: 0.25 0.75\n").start.tolist() == [0.25, 0.75]
    assert tiger(start="start include: tiger-left\n").start.tolist() == [1.0, 0.0]
    assert tiger(start="start exclude: 0\n").start.tolist() == [0.0, 1.0]
    head = TIGER_HEAD.replace("states: tiger-left tiger-right", "states: a b c")
    body = TIGER_BODY.replace("tiger-left", "a").replace("tiger-right", "b").replace(
        "0.85 0.15\n0.15 0.85", "1 0 1 0 1 0")
    m = loads(head + "start exclude: b\n" + body)
    assert m.start.tolist() == [0.5, 0.0, 0.5]


def test_start_within_tolerance_is_renormalised():
    head = TIGER_HEAD.replace("states: tiger-left tiger-right", "states: a b c")
    body = TIGER_BODY.replace("tiger-left", "a").replace("tiger-right", "b").replace(
        "0.85 0.15\n0.15 0.85", "1 0 1 0 1 0")
    m = loads(head + "start: 0.333333 0.333333 0.333333\n" + body)
    assert abs(m.start.sum() - 1.0) < 1e-15
    assert m.start[0] == m.start[1] == m.start[2]
    assert models_equal(loads(dumps(m)), m)
    with pytest.raises(InputError, match="sums to"):
        loads(head + "start: 0.3 0.3 0.3\n" + body)


def test_wildcards_and_overrides():
    body = ("T: * : * : * 0.0\nT: * : * : tiger-left 1\nT: open-left : tiger-left reset\n"
            "O: * : *\n0.5 0.5\nO: listen : * : obs-left 0.85\nO: listen : * : obs-right 0.15\n"
            "R: * : * : * : * 5\nR: listen : * : * : * 0\nR: listen : tiger-left : * : * -1\n")
    m = tiger(body, start="start: 0.25 0.75\n")
    for a in range(3):
        expect = [[0.25, 0.75], [1, 0]] if a == 1 else [[1, 0], [1, 0]]
        np.testing.assert_array_equal(as_dense(m.T[a]), expect)
    np.testing.assert_array_equal(as_dense(m.Z[0]), [[0.85, 0.15], [0.85, 0.15]])
    np.testing.assert_array_equal(as_dense(m.Z[2]), [[0.5, 0.5], [0.5, 0.5]])
    np.testing.assert_array_equal(as_dense(m.R[0]), [[-1, -1], [0, 0]])
    np.testing.assert_array_equal(as_dense(m.R[1]), [[5, 5], [5, 5]])


def test_later_general_reward_overrides_specific():
    m = tiger(TIGER_BODY + "R: * : * : * : * 7\n")
    assert (as_dense(m.R[0]) == 7).all() and (as_dense(m.R[2]) == 7).all()


def test_zero_entry_clears_earlier_value():
    body = TIGER_BODY.replace("T: listen identity",
                              "T: listen identity\nT: listen : 0 : 0 0\nT: listen : 0 : 1 1")
    np.testing.assert_array_equal(tiger(body).T[0], [[0, 1], [0, 1]])


def test_reward_vector_and_matrix_forms():
    body = TIGER_BODY + ("R: listen : tiger-left : tiger-right 3 -4\n"
                         "R: open-left : tiger-right\n1 2\n+3 -4\n")
    m = tiger(body)
    assert m.R_obs is not None
    assert m.R_obs[0, 0, 1].tolist() == [3.0, -4.0]
    assert m.R_obs[1, 1].tolist() == [[1.0, 2.0], [3.0, -4.0]]
    assert m.R_obs[0, 0, 0].tolist() == [-1.0, -1.0]
    assert m.R[0][0, 1] == 0.15 * 3 + 0.85 * -4  # expectation under Z[listen] row 1
    assert models_equal(loads(dumps(m)), m)


def test_obs_specific_but_constant_reward_has_no_r_obs():
    body = TIGER_BODY.replace("R: listen : * : * : * -1",
                              "R: listen : * : * : obs-left -1\nR: listen : * : * : obs-right -1")
    m = tiger(body)
    assert m.R_obs is None and models_equal(m, tiger())


def test_negative_zero_reward_round_trips():
    m = tiger(TIGER_BODY + "R: listen : tiger-left : tiger-left : * -0.0\n")
    assert np.signbit(m.R[0][0, 0])
    assert models_equal(loads(dumps(m)), m)


# --- errors ----------------------------------------------------------------------------------

@pytest.mark.parametrize("text, where, fragment", [
    (TIGER_HEAD + TIGER_BODY.replace("0.85", ".85"), (10, 1), "illegal character '.'"),
    (TIGER_HEAD.replace("reward", "rewards") + TIGER_BODY, (2, 9), "'reward' or 'cost'"),
    (TIGER_HEAD + TIGER_BODY.replace("T: open-left uniform", "T: open-left : 0 : 0 : 1"),
     (7, 22), "unexpected ':'"),
    (TIGER_HEAD + TIGER_BODY.replace("T: open-right uniform\n", ""), (17, 41), "no entries"),
    (TIGER_HEAD.replace("discount: 0.95\n", "") + TIGER_BODY, (5, 1), "missing 'discount:'"),
    ("", (1, 1), "missing 'discount:'"),
])
def test_errors_are_located(text, where, fragment):
    with pytest.raises(InputError) as info:
        loads(text, "x.pomdp")
    e = info.value
    assert (e.line, e.column) == where, str(e)
    assert fragment in e.message
    assert str(e).startswith(f"x.pomdp:{where[0]}:{where[1]}: ")


def test_read_missing_file(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        read(tmp_path / "nope.pomdp")


def test_read_binary_file(tmp_path):
    p = tmp_path / "bin.pomdp"
    p.write_bytes(b"discount: 0.9\n\xff\xfe")
    with pytest.raises(InputError) as info:
        read(p)
    assert (info.value.line, info.value.column) == (2, 1)


# --- writer ----------------------------------------------------------------------------------

def test_write_is_atomic_and_readable(tmp_path, models):
    target = tmp_path / "out.pomdp"
    target.write_text("old")
    write(models["Tiger.pomdp"], target)
    assert models_equal(read(target), models["Tiger.pomdp"])
    assert [p.name for p in tmp_path.iterdir()] == ["out.pomdp"]


def test_writer_uses_keywords_and_repr(models):
    text = dumps(models["Tiger.pomdp"])
    assert "T: listen identity" in text and "O: open-left uniform" in text
    assert "discount: 0.95" in text and "values: reward" in text
    m = from_dense(["a", "b"], ["x"], ["o"], np.array([[[0.1 + 0.2, 1 - (0.1 + 0.2)],
                                                        [1.0, 0.0]]]),
                   np.ones((1, 2, 1)), np.array([[1 / 3, 2 / 3]]), 0.9)
    back = loads(dumps(m))
    assert back.T[0][0, 0] == 0.1 + 0.2 and back.R[0][0, 1] == 1 / 3
    assert models_equal(back, m)


def test_writer_refuses_bad_names():
    m = from_dense(["s.1"], ["a"], ["o"], np.ones((1, 1, 1)), np.ones((1, 1, 1)),
                   np.zeros((1, 1)), 0.9)
    with pytest.raises(UsageError, match="not a Cassandra identifier"):
        dumps(m)
    m = from_dense(["start"], ["a"], ["o"], np.ones((1, 1, 1)), np.ones((1, 1, 1)),
                   np.zeros((1, 1)), 0.9)
    with pytest.raises(UsageError):
        dumps(m)


def test_models_equal_detects_differences(models):
    m = models["Tiger.pomdp"]
    other = tiger(TIGER_BODY.replace("0.85 0.15\n0.15 0.85", "0.85 0.15\n0.15000000000000002 0.85"))
    assert models_equal(m, tiger())
    assert not models_equal(m, other)
    assert not models_equal(m, tiger(head=TIGER_HEAD.replace("0.95", "0.9")))


# --- sparse models ---------------------------------------------------------------------------

def big_text(n: int = 1100) -> str:
    lines = [f"discount: 0.9\nvalues: reward\nstates: {n}\nactions: 4\nobservations: 3\n",
             "T: * : * : * 0\n"]
    for a in range(4):
        for s in range(n):
            lines.append(f"T: {a} : {s} : {(s + a) % n} 0.75\nT: {a} : {s} : {(s + 1) % n} 0.25\n"
                         if a != 1 else f"T: {a} : {s} : {(s + 2) % n} 1.0\n")
    lines.append("O: * : * uniform\nO: 2 : 5\n0 1 0\n")
    lines.append(f"R: * : * : * : * -1\nR: 3 : 7 : * : * 2.5\nR: 0 : 3 : {n // 2} : * 9\n")
    return "".join(lines)


def test_large_model_is_sparse_and_round_trips():
    n = 1100
    m = loads(big_text(n))
    assert 4 * n * n > cassandra.DENSE_MAX_ENTRIES
    assert m.is_sparse() and all(sp.issparse(x) for x in m.T + m.Z + m.R)
    assert m.validate() == []
    assert m.T[0][0, 0] == 0.75 and m.T[0][0, 1] == 0.25 and m.T[1][4, 6] == 1.0
    assert m.Z[2][5, 1] == 1.0 and m.Z[1][5, 1] == 1 / 3
    # wildcard rewards are kept on T's support; explicit (s, s') entries are kept as written
    assert m.R[0].nnz == 2 * n + 1 and m.R[0][0, 1] == -1.0 and m.R[0][3, n // 2] == 9.0
    assert m.R[3][7, 10] == 2.5 and m.R[3][7, 8] == 2.5
    er = m.expected_reward()
    assert er[3, 7] == 2.5 and er[0, 3] == -1.0
    back = loads(dumps(m))
    assert back.is_sparse() and models_equal(back, m)


def test_dense_threshold_boundary():
    assert not loads(big_text(40)).is_sparse()


def test_a_model_from_stacked_arrays_keeps_them(models):
    """``from_dense`` keeps the stacked arrays its matrices are views of, and ``stack`` gives
    them back without a copy; a model read from a file gets a new stack, equal to its
    matrices, every time."""
    from khc.pomdp.model import stacked

    T = np.array([np.eye(2), np.eye(2)[::-1]])
    Z = np.full((2, 2, 2), 0.5)
    R = np.arange(8.0).reshape(2, 2, 2)
    m = from_dense(["a", "b"], ["stay", "swap"], ["x", "y"], T, Z, R, 0.9, meta={"k": "v"})
    assert m.meta == {"k": "v"}
    for which, array in (("T", T), ("Z", Z), ("R", R)):
        got = m.stack(which)
        np.testing.assert_array_equal(got, array)
        assert got is m.stack(which) and m.has_stack(which)
        assert all(np.shares_memory(got, x) for x in getattr(m, which))
    tiger = models["Tiger.pomdp"]
    a, b = tiger.stack("T"), tiger.stack("T")
    assert a is not b and not tiger.has_stack("T")
    np.testing.assert_array_equal(a, stacked(tiger.T))


# --- every written file has an R line (APPL SARSOP aborts on a file without one) -------------

def _zero_reward(m):
    """``m`` with every reward 0, stored as ``m`` stores its matrices (dense or sparse)."""
    import dataclasses

    zero = tuple(sp.csr_array(r.shape) if sp.issparse(r) else np.zeros_like(as_dense(r))
                 for r in m.R)
    return dataclasses.replace(m, R=zero, R_obs=None)


@pytest.mark.parametrize("build", ["dense", "sparse", "obs-dependent", "benchmark"])
def test_every_written_file_carries_an_r_line_and_reads_back(build, tmp_path, models):
    """APPL SARSOP's parser builds its reward lookup from the R lines and aborts
    (``dtGetInternal: Assertion 'NULL != node' failed``) on a file with none, which is what a
    zero-reward model (a bottom POMDP) used to be written as."""
    if build == "dense":
        m = _zero_reward(models["Tiger.pomdp"])
    elif build == "sparse":
        m = _zero_reward(loads(big_text()))
        assert m.is_sparse()
    elif build == "obs-dependent":
        m = models["1d.POMDP"]                       # R: * : * : goal : goal 1.0
        assert m.R_obs is not None
        R_obs = np.zeros_like(m.R_obs)
        import dataclasses
        m = dataclasses.replace(m, R=tuple(np.zeros_like(as_dense(r)) for r in m.R),
                                R_obs=R_obs)
    else:
        m = models["Tiger.pomdp"]
    write(m, tmp_path / "m.pomdp")
    text = (tmp_path / "m.pomdp").read_text()
    r_lines = [ln for ln in text.splitlines() if ln.startswith("R:")]
    assert r_lines, "no R: line"
    if build != "benchmark":
        assert r_lines == ["R: * : * : * : * 0"]
    back = read(tmp_path / "m.pomdp")
    assert models_equal(back, m if build != "obs-dependent" else _zero_reward(m))
    assert not np.any(back.expected_reward()) or build == "benchmark"


@pytest.mark.parametrize("name", sorted(FILES))
def test_every_benchmark_written_back_has_an_r_line(models, name):
    assert any(ln.startswith("R:") for ln in dumps(models[name]).splitlines())
