"""APPL (SARSOP) policy XML: khc writes it for ``-o FILE.policy`` and reads it back, bit for
bit; a hostile or malformed file is one located error (khc/solvers/policy.py)."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from khc.errors import InputError
from khc.solvers import policy as policy_mod
from khc.solvers.policy import AlphaPolicy, read_appl_policy, write_appl_policy

DATA = Path(__file__).resolve().parent / "data" / "pomdp"
TIGER = str(DATA / "Tiger.pomdp")

#: What SARSOP's pomdpsol wrote for Tiger (its layout: ofstream's 6 significant digits,
#: a space after each number; a SparseVector added as its writeSparse gives one).
SARSOP_TIGER = """<?xml version="1.0" encoding="ISO-8859-1"?>
<Policy version="0.1" type="value" model="Tiger.pomdp" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="policyx.xsd">
<AlphaVector vectorLength="2" numObsValue="1" numVectors="3">
<Vector action="0" obsValue="0">-81.5975 3.01448 </Vector>
<Vector action="0" obsValue="0">3.01448 -81.5975 </Vector>
<SparseVector action="2" obsValue="0"><Entry>1 5.5</Entry></SparseVector>
</AlphaVector> </Policy>
"""


def _awkward() -> AlphaPolicy:
    """Values whose text is easy to get wrong: round-off sums, -0.0, subnormals, huge."""
    rng = np.random.default_rng(7)
    alphas = rng.normal(size=(6, 5)) * 1e3
    alphas[0] = [0.1 + 0.2, -0.0, 5e-324, 1.7976931348623157e308, -1e-300]
    alphas[1] = 1 / 3
    return AlphaPolicy(alphas, np.array([0, 3, 1, 2, 0, 3]), ("n", "e", "s", "w"))


def test_round_trip_is_bit_identical(tmp_path):
    p = _awkward()
    path = tmp_path / "p.policy"
    p.save(path)
    assert path.read_bytes().startswith(b"<?xml")
    for q in (read_appl_policy(path), AlphaPolicy.load(path)):
        assert q.alphas.tobytes() == p.alphas.tobytes()
        assert q.actions.tolist() == p.actions.tolist()
        assert q.meta["format"] == "appl"
    # and again: what khc read, written again, is the same file
    again = tmp_path / "again.policy"
    AlphaPolicy.load(path).save(again)
    assert read_appl_policy(again).alphas.tobytes() == p.alphas.tobytes()


def test_the_layout_is_appls(tmp_path):
    """The lines APPL's hand-written scanner expects (AlphaVectorPolicy::readFromFile): the
    XML declaration first, Policy type="value", AlphaVector with vectorLength, one dense
    Vector a line with action and obsValue and a space after every number."""
    p = _awkward()
    path = tmp_path / "p.policy"
    write_appl_policy(p, path, model="/some/dir/my world.pomdp")
    lines = path.read_text(encoding="ascii").splitlines()
    assert lines[0] == '<?xml version="1.0" encoding="ISO-8859-1"?>'
    assert lines[1].startswith('<Policy version="0.1" type="value" model="my_world.pomdp" ')
    assert lines[2] == '<AlphaVector vectorLength="5" numObsValue="1" numVectors="6">'
    vec = lines[3:-1]
    assert len(vec) == 6 and lines[-1] == "</AlphaVector> </Policy>"
    for line, a in zip(vec, p.actions.tolist()):
        assert line.startswith(f'<Vector action="{a}" obsValue="0">')
        assert line.endswith(" </Vector>")
    root = ET.parse(path).getroot()            # well-formed XML as well
    assert root.tag == "Policy" and len(root.find("AlphaVector")) == 6


def test_other_suffixes_stay_npz(tmp_path):
    p = _awkward()
    for name in ("p.npz", "p.pol", "p"):
        p.save(tmp_path / name)
        assert (tmp_path / name).read_bytes()[:2] == b"PK"
        assert AlphaPolicy.load(tmp_path / name).action_names == ("n", "e", "s", "w")
    p.save(tmp_path / "UPPER.POLICY")
    assert (tmp_path / "UPPER.POLICY").read_bytes().startswith(b"<?xml")


def test_reads_what_sarsop_writes(tmp_path):
    path = tmp_path / "sarsop.policy"
    path.write_text(SARSOP_TIGER, encoding="latin-1")
    p = AlphaPolicy.load(path)
    assert p.actions.tolist() == [0, 0, 2]
    assert p.alphas.tolist() == [[-81.5975, 3.01448], [3.01448, -81.5975], [0.0, 5.5]]


def test_solve_writes_a_policy_that_evaluate_reads(tmp_path, run_khc):
    """``khc solve -o FILE.policy`` then ``khc evaluate`` on that file: the policy moves
    out and back in, and the value at the start is the solve's."""
    pol = tmp_path / "tiger.policy"
    code, out, err = run_khc("solve", TIGER, "--time-limit", "600", "--format", "json",
                             "-o", str(pol))
    assert code == 0, err
    summary = json.loads(out)
    assert summary["policy"] == str(pol)
    back = read_appl_policy(pol)
    assert len(back) == summary["alphas"]
    assert back.value(np.array([0.5, 0.5])) == summary["lower"]
    code, out, err = run_khc("evaluate", TIGER, str(pol), "--episodes", "200", "--horizon",
                             "60", "--format", "json")
    assert code == 0, err
    assert json.loads(out)["mean"] == pytest.approx(summary["lower"], abs=6.0)


BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE Policy [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]>
<Policy type="value"><AlphaVector vectorLength="1">&b;</AlphaVector></Policy>
"""
EXTERNAL = """<?xml version="1.0"?>
<!DOCTYPE Policy SYSTEM "file:///etc/passwd">
<Policy/>
"""
GOOD_HEAD = '<?xml version="1.0"?>\n<Policy type="value">\n<AlphaVector vectorLength="2">\n'
GOOD_TAIL = "</AlphaVector></Policy>\n"


@pytest.mark.parametrize("text, line, fragment", [
    (BILLION_LAUGHS, 2, "DOCTYPE"),
    (EXTERNAL, 2, "DOCTYPE"),
    (GOOD_HEAD + '<Vector action="0">&x; 1 </Vector>\n' + GOOD_TAIL, 4, "undefined entity"),
    (GOOD_HEAD + '<Vector action="0">1 2 </Vector>\n', 5, "no element found"),
    (GOOD_HEAD + '<Vector action="0">1 2 </Vectr>\n' + GOOD_TAIL, 4, "mismatched tag"),
    (GOOD_HEAD + '<Vector action="0">1 2 3 </Vector>\n' + GOOD_TAIL, 4, "3 values"),
    (GOOD_HEAD + '<Vector action="0">1 zwei </Vector>\n' + GOOD_TAIL, 4, "zwei"),
    (GOOD_HEAD + '<Vector action="0">1 nan </Vector>\n' + GOOD_TAIL, 4, "not finite"),
    (GOOD_HEAD + '<Vector>1 2 </Vector>\n' + GOOD_TAIL, 4, "no action attribute"),
    (GOOD_HEAD + '<Vector action="-1">1 2 </Vector>\n' + GOOD_TAIL, 4, "negative"),
    (GOOD_HEAD + '<Vector action="0" obsValue="1">1 2 </Vector>\n' + GOOD_TAIL, 4,
     "obsValue"),
    (GOOD_HEAD + '<Table>1 2 </Table>\n' + GOOD_TAIL, 4, "unexpected <Table>"),
    (GOOD_HEAD + 'stray words\n' + GOOD_TAIL, 4, "unexpected text"),
    (GOOD_HEAD + '<SparseVector action="0"><Entry>2 1.0</Entry></SparseVector>\n'
     + GOOD_TAIL, 4, "index 2"),
    (GOOD_HEAD.replace('vectorLength="2"', 'vectorLength="2" numObsValue="3"')
     + GOOD_TAIL, 3, "MOMDP"),
    (GOOD_HEAD.replace('vectorLength="2"', 'vectorLength="0"') + GOOD_TAIL, 3, "outside"),
    (GOOD_HEAD.replace('type="value"', 'type="graph"') + GOOD_TAIL, 2, "graph"),
    ("<AlphaVector vectorLength='2'/>", 1, "as the root"),
    ("not xml at all", 1, "syntax error"),
])
def test_a_bad_policy_is_one_located_error(tmp_path, text, line, fragment):
    path = tmp_path / "bad.policy"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        read_appl_policy(path)
    assert info.value.path == str(path) and info.value.line == line, str(info.value)
    assert fragment in str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("text, fragment", [
    (GOOD_HEAD.replace('vectorLength="2"', 'vectorLength="2" numVectors="2"')
     + '<Vector action="0">1 2 </Vector>\n' + GOOD_TAIL, "numVectors is 2"),
    (GOOD_HEAD + GOOD_TAIL, "no vectors"),
    ('<?xml version="1.0"?>\n<Policy type="value"></Policy>', "no <AlphaVector>"),
])
def test_a_policy_that_does_not_add_up_is_refused(tmp_path, text, fragment):
    path = tmp_path / "bad.policy"
    path.write_text(text)
    with pytest.raises(InputError, match=fragment):
        read_appl_policy(path)


def test_a_file_over_the_size_cap_is_refused_before_parsing(tmp_path, monkeypatch):
    path = tmp_path / "big.policy"
    _awkward().save(path)
    monkeypatch.setattr(policy_mod, "APPL_MAX_BYTES", path.stat().st_size - 1)
    with pytest.raises(InputError, match="more than khc reads"):
        read_appl_policy(path)


def test_evaluate_names_the_bad_line(tmp_path, run_khc):
    path = tmp_path / "bad.policy"
    path.write_text(BILLION_LAUGHS)
    code, out, err = run_khc("evaluate", TIGER, str(path))
    assert code == 2 and out == ""
    assert err.startswith(f"khc: error: {path}:2:") and len(err.splitlines()) == 1
