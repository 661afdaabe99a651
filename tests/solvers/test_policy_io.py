"""Alpha-vector policies: exact save/load and the APPL / pomdp-solve readers."""

from __future__ import annotations

import numpy as np
import pytest

from khc.errors import InputError
from khc.solvers.policy import AlphaPolicy, read_alpha_file, read_appl_policy, write_alpha_file


def _policy():
    rng = np.random.default_rng(3)
    return AlphaPolicy(rng.normal(size=(5, 4)) * 1e3, np.array([0, 2, 1, 1, 0]), ("a", "b", "c"))


def test_npz_round_trip_is_bit_identical(tmp_path):
    p = _policy()
    path = tmp_path / "p.npz"
    p.save(path)
    q = AlphaPolicy.load(path)
    assert q.alphas.tobytes() == p.alphas.tobytes()
    assert q.actions.tolist() == p.actions.tolist()
    assert q.action_names == ("a", "b", "c")


def test_npz_is_read_without_pickle(tmp_path):
    path = tmp_path / "p.npz"
    _policy().save(path)
    with np.load(path, allow_pickle=False) as z:
        assert set(z.files) == {"alphas", "actions", "header"}


def test_action_and_value():
    p = AlphaPolicy(np.array([[1.0, 0.0], [0.0, 1.0], [0.4, 0.4]]), np.array([0, 1, 2]))
    assert p.action(np.array([0.9, 0.1])) == 0
    assert p.action(np.array([0.5, 0.5])) == 0  # tie: lowest index
    assert p.value(np.array([0.2, 0.8])) == pytest.approx(0.8)
    assert p.values(np.eye(2)).tolist() == [1.0, 1.0]


APPL = """<?xml version='1.0' encoding='ISO-8859-1'?>
<Policy version="0.1" type="value" model="Tiger.pomdp">
<AlphaVector vectorLength="2" numObsValue="1" numVectors="3">
<Vector action="0" obsValue="0">-81.5975 3.01448 </Vector>
<Vector action="1" obsValue="0">3.01448 -81.5975 </Vector>
<SparseVector action="2" obsValue="0"><Entry>1 5.5</Entry></SparseVector>
</AlphaVector> </Policy>
"""


def test_read_appl_policy(tmp_path):
    path = tmp_path / "t.policy"
    path.write_text(APPL)
    p = read_appl_policy(path)
    assert p.actions.tolist() == [0, 1, 2]
    assert p.alphas.tolist() == [[-81.5975, 3.01448], [3.01448, -81.5975], [0.0, 5.5]]
    assert AlphaPolicy.load(path).alphas.shape == (3, 2)


def test_alpha_file_round_trip(tmp_path):
    p = _policy()
    path = tmp_path / "p.alpha"
    write_alpha_file(p, path)
    q = read_alpha_file(path)
    assert q.alphas.tobytes() == p.alphas.tobytes()
    assert AlphaPolicy.load(path).actions.tolist() == p.actions.tolist()


@pytest.mark.parametrize("text", ["0\n1.0 2.0\n\n1\n", "x\n1 2\n", "0\n1 2\n\n1\n1 2 3\n"])
def test_bad_alpha_file_is_an_input_error(tmp_path, text):
    path = tmp_path / "bad.alpha"
    path.write_text(text)
    with pytest.raises(InputError):
        read_alpha_file(path)


def test_bad_appl_file_is_an_input_error(tmp_path):
    path = tmp_path / "bad.policy"
    path.write_text("<Policy><AlphaVector vectorLength='3'><Vector action='0'>1 2</Vector>"
                    "</AlphaVector></Policy>")
    with pytest.raises(InputError):
        read_appl_policy(path)


def test_policy_checked_against_model():
    p = _policy()
    with pytest.raises(InputError):
        p.check_model(3, 3)
    with pytest.raises(InputError):
        p.check_model(4, 2)
    p.check_model(4, 3, ("a", "b", "c"))


def test_unwritable_policy_path_is_a_usage_error(tmp_path):
    from khc.errors import UsageError
    with pytest.raises(UsageError):
        _policy().save(tmp_path)  # a directory
