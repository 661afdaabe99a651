"""The bottom POMDP (paper section 5.1): golden files, row sums, hand-computed rows."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from khc.pipeline import bottom_pomdp
from khc.pomdp import cassandra
from khc.pomdp.model import as_dense

ROOT = Path(__file__).resolve().parent.parent


def _bottom(name: str):
    result = bottom_pomdp(ROOT / "examples" / name)
    assert result.bottom is not None, result.diagnostics
    assert not result.diagnostics, result.diagnostics
    return result.bottom


@pytest.mark.parametrize("name", ["paper12", "carry"])
def test_golden_pomdp(name: str, golden) -> None:
    golden(f"pomdp/{name}.pomdp", cassandra.dumps(_bottom(f"{name}.kh").model))


def test_value_list_without_braces_compiles_to_the_golden_pomdp(golden, tmp_path) -> None:
    """paper12 with its cells written as two ranges without braces (``values cell = C1..C6,
    C7..C12;``) is the same world: the same bottom POMDP, byte for byte."""
    text = (ROOT / "examples" / "paper12.kh").read_text(encoding="utf-8")
    assert "values cell = C1..C12;" in text
    world = tmp_path / "paper12.kh"
    world.write_text(text.replace("values cell = C1..C12;", "values cell = C1..C6, C7..C12;"),
                     encoding="utf-8")
    result = bottom_pomdp(world)
    assert result.bottom is not None and not result.diagnostics, result.diagnostics
    golden("pomdp/paper12.pomdp", cassandra.dumps(result.bottom.model))


@pytest.mark.parametrize("name", ["paper12", "carry"])
def test_golden_asp(name: str, golden) -> None:
    from khc.check import check_file
    from khc.lower import lower

    kb = check_file(ROOT / "examples" / f"{name}.kh").kb
    golden(f"lower/{name}.lp", lower(kb).text.replace(str(ROOT) + "/", ""))


def test_paper12_shape_and_rows() -> None:
    m = _bottom("paper12.kh").model
    assert (m.n_states, m.n_actions, m.n_observations) == (12, 4, 12)
    assert m.states == tuple(f"C{i}" for i in range(1, 13))
    assert m.actions == ("up", "down", "left", "right")
    assert m.validate() == []
    for a in range(m.n_actions):
        np.testing.assert_allclose(as_dense(m.T[a]).sum(axis=1), 1.0, atol=1e-12)
        np.testing.assert_allclose(as_dense(m.Z[a]).sum(axis=1), 1.0, atol=1e-12)


def test_paper12_moves_and_walls() -> None:
    b = _bottom("paper12.kh")
    m = b.model
    T = {a: as_dense(m.T[i]) for i, a in enumerate(m.actions)}
    s = {n: i for i, n in enumerate(m.states)}
    # right from C2 reaches C5 (C2 and C5 are adjacent), or stays
    assert T["right"][s["C2"], s["C5"]] == pytest.approx(0.9)
    assert T["right"][s["C2"], s["C2"]] == pytest.approx(0.1)
    # no cell above C1: up is not executable there, a self-loop marked as such
    assert T["up"][s["C1"], s["C1"]] == 1.0
    assert b.nonexec[m.actions.index("up"), s["C1"]]
    assert not b.nonexec[m.actions.index("down"), s["C1"]]
    # in the 2x6 grid every cell lacks a neighbour above or below (12), and the end columns
    # lack one to the left or right (4)
    assert b.nonexec.sum() == 16


def test_paper12_observation_kernel_is_renormalised_at_corners() -> None:
    m = _bottom("paper12.kh").model
    Z = as_dense(m.Z[0])
    s = {n: i for i, n in enumerate(m.states)}
    # sigma 0.5: centre 0.6193, side 0.0838, corner 0.0113 before renormalising
    centre, side, corner = 1.0, np.exp(-2.0), np.exp(-4.0)
    # C1 (top-left corner): itself, C2 right, C3 below, C4 diagonal
    total = centre + 2 * side + corner
    assert Z[s["C1"], s["C1"]] == pytest.approx(centre / total)
    assert Z[s["C1"], s["C2"]] == pytest.approx(side / total)
    assert Z[s["C1"], s["C4"]] == pytest.approx(corner / total)
    assert Z[s["C1"], s["C5"]] == 0.0


def test_two_variables_product_minus_constraints_by_hand() -> None:
    b = _bottom("carry.kh")
    m = b.model
    assert m.states == ("C1-nothing", "C2-nothing", "C2-box", "C3-nothing", "C3-box")
    assert m.observations == ("C1", "C2", "C3", "nothing", "box")
    s = {n: i for i, n in enumerate(m.states)}
    T = {a: as_dense(m.T[i]) for i, a in enumerate(m.actions)}

    def row(action: str, state: str) -> dict[str, float]:
        r = T[action][s[state]]
        return {m.states[j]: float(p) for j, p in enumerate(r) if p}

    assert row("left", "C2-nothing") == pytest.approx({"C1-nothing": 0.8, "C2-nothing": 0.2})
    assert row("left", "C2-box") == {"C2-box": 1.0}  # the narrow doorway: not executable
    assert row("left", "C3-box") == pytest.approx({"C2-box": 0.8, "C3-box": 0.2})
    assert row("left", "C1-nothing") == {"C1-nothing": 1.0}
    assert row("right", "C2-box") == pytest.approx({"C3-box": 0.8, "C2-box": 0.2})
    assert row("pick", "C3-nothing") == pytest.approx({"C3-box": 0.7, "C3-nothing": 0.3})
    assert row("pick", "C2-nothing") == {"C2-nothing": 1.0}
    assert row("drop", "C2-box") == {"C2-nothing": 1.0}
    assert row("drop", "C3-box") == {"C3-nothing": 1.0}
    ne = {a: set(np.asarray(m.states)[b.nonexec[i]]) for i, a in enumerate(m.actions)}
    assert ne["left"] == {"C1-nothing", "C2-box"}
    assert ne["pick"] == {"C1-nothing", "C2-nothing", "C2-box", "C3-box"}
    assert ne["drop"] == {"C1-nothing", "C2-nothing", "C3-nothing"}
    Z = {a: as_dense(m.Z[i]) for i, a in enumerate(m.actions)}
    o = {n: i for i, n in enumerate(m.observations)}
    assert Z["pick"][s["C3-box"], o["box"]] == pytest.approx(0.9)
    assert Z["pick"][s["C3-box"], o["nothing"]] == pytest.approx(0.1)
    assert Z["left"][s["C2-box"], o["C2"]] == 1.0
    assert m.validate() == []


def test_written_file_reads_back_identically(tmp_path) -> None:
    m = _bottom("carry.kh").model
    cassandra.write(m, tmp_path / "carry.pomdp")
    assert cassandra.models_equal(cassandra.read(tmp_path / "carry.pomdp"), m)


def test_row_sums_do_not_depend_on_column_order() -> None:
    """Renormalising a row gives the same bits whatever columns hold its values, so cells whose
    kernels are turned copies of each other get equal rows (and equal local POMDPs)."""
    import scipy.sparse as sp

    from khc.weigh import row_sums

    rng = np.random.default_rng(0)
    vals = rng.random(9)
    rows = []
    for _ in range(40):
        rows.append(rng.permutation(vals))
    m = sp.csr_array(np.vstack(rows + [np.zeros(9)]))
    sums = row_sums(m)
    assert len(set(sums[:-1].tolist())) == 1 and sums[-1] == 0.0
    assert sums[0] == pytest.approx(vals.sum(), abs=1e-15)
    # scipy's own sums differ in the last bit for some orders: what the fix is for
    assert len(set(np.asarray(m.sum(axis=1)).ravel()[:-1].tolist())) > 1
