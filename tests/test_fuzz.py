"""The front ends under mutated and random inputs (issue 20, item 3): the deterministic slice.

Every input must end in diagnostics whose spans lie inside the text, a clean result, or a
one-line refusal (:class:`khc.errors.KhcError`); never any other exception. The property is
:mod:`fuzz.common`'s, the one the atheris targets under ``fuzz/`` check; here hypothesis draws
a few hundred inputs per front end from the seed corpora with a fixed seed (``derandomize``),
so the default run is the same every time. Longer runs: ``python fuzz/run_all.py --seconds N``
(docs/fuzzing.md), and ``pytest -m slow`` for a few hundred atheris inputs per target.

Crashes the fuzzers found are replayed from tests/data/fuzz/<target>/.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fuzz import common as C

ROOT = Path(__file__).resolve().parent.parent
FUZZ_DATA = ROOT / "tests/data/fuzz"


def _slice(n: int):
    return settings(max_examples=n, derandomize=True, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.fixture(autouse=True)
def _no_timer(monkeypatch):
    # wall time is the fuzz runs' to judge, never a unit test's (a shared, noisy machine)
    monkeypatch.setenv("KHC_FUZZ_NO_TIMER", "1")


KH_SEEDS = C.kh_seed_texts()
POMDP_SEEDS = [p.read_bytes() for p in C.pomdp_seeds()]
HPOMDP_SEEDS = [p.read_bytes() for p in C.hpomdp_seeds()]
#: pieces of .kh a mutation inserts: keywords, punctuation, numbers at the edges
KH_PIECES = ["world w;", "module m;", "import navigation;", "values cell = C1..C9;", "..",
             "(", ")", "{", "}", ",", ";", ".", ":-", "not ", "=", "!=", "<", "+", "*", "/",
             "0", "-1", "1e308", "99999999999999999999", "0.5", "nan", "inf", "exp(", "%",
             "\n", "\r\n", "\t", "é", "𝔘", "\x00", "\ufeff", "abstract ", "pairs ", "sort ",
             "action ", "state ", "observe ", "let ", "param ", "is_in", "C1", "S1"]


@st.composite
def mutated(draw, seeds, pieces, alphabet):
    """A seed with up to six edits: a slice deleted, duplicated or replaced by a piece or by
    random characters."""
    text = draw(st.sampled_from(seeds))
    for _ in range(draw(st.integers(0, 6))):
        n = len(text)
        a = draw(st.integers(0, n))
        b = draw(st.integers(a, min(n, a + 40)))
        kind = draw(st.integers(0, 3))
        if kind == 0:
            text = text[:a] + text[b:]
        elif kind == 1:
            text = text[:a] + text[a:b] * 2 + text[b:]
        elif kind == 2:
            text = text[:a] + draw(st.sampled_from(pieces)) + text[b:]
        else:
            text = text[:a] + draw(alphabet) + text[b:]
    return text


# --------------------------------------------------------------------------- .kh front end
@_slice(250)
@given(mutated(KH_SEEDS, KH_PIECES, st.text(max_size=12)))
def test_kh_mutations_end_in_diagnostics(text):
    C.one_kh(text, ground=True)


@_slice(100)
@given(st.text(max_size=300))
def test_kh_random_text_ends_in_diagnostics(text):
    C.one_kh(text, ground=False)


# -------------------------------------------------------------------------- Cassandra reader
POMDP_PIECES = [b"discount:", b"values:", b"reward", b"cost", b"states:", b"actions:",
                b"observations:", b"start:", b"start include:", b"T:", b"O:", b"R:", b"*",
                b"identity", b"uniform", b"reset", b" 0 ", b" 1 ", b"-1", b"1e400", b"nan",
                b"0.5", b"\n", b"\r\n", b"\xff", b"99999999999", b":", b"a0", b"s1"]


@_slice(300)
@given(mutated(POMDP_SEEDS, POMDP_PIECES, st.binary(max_size=12)))
def test_pomdp_mutations_are_read_or_refused(data):
    C.one_pomdp(data)


# ----------------------------------------------------------------------------- .hpomdp reader
@st.composite
def damaged_artefact(draw):
    data = bytearray(draw(st.sampled_from(HPOMDP_SEEDS)))
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.integers(0, 2))
        i = draw(st.integers(0, len(data) - 1))
        if kind == 0:
            data[i] = draw(st.integers(0, 255))
        elif kind == 1:
            del data[i:i + draw(st.integers(1, 64))]
        else:
            data[i:i] = draw(st.binary(min_size=1, max_size=16))
        if not data:
            data = bytearray(b"PK")
    data = bytes(data)
    return C.reseal(data) if draw(st.booleans()) else data


@_slice(300)
@given(damaged_artefact())
def test_hpomdp_damage_is_refused(data):
    C.one_hpomdp(data)


# ---------------------------------------------------------------------------- language server
_pos = st.integers(0, 2000)
LSP_OP = st.one_of(
    st.tuples(st.just("open"), st.integers(0, 2), mutated(KH_SEEDS, KH_PIECES, st.text(max_size=8))),
    st.tuples(st.just("edit"), st.integers(0, 2), _pos, _pos,
              st.one_of(st.sampled_from(KH_PIECES), st.text(max_size=8))),
    st.tuples(st.just("close"), st.integers(0, 2)),
    st.tuples(st.just("wait"), st.integers(0, 2)),
    st.tuples(st.just("ask"), st.integers(0, 2), st.sampled_from(C.ASKS), st.integers(0, 80),
              st.integers(0, 80)),
)


@_slice(150)
@given(st.lists(LSP_OP, min_size=1, max_size=12))
def test_lsp_opens_and_edits_keep_serving(ops):
    C.lsp_session(ops)


# ------------------------------------------------------------------- what the fuzzers found
def _cases(folder: str) -> list[Path]:
    return sorted((FUZZ_DATA / folder).glob("*")) if (FUZZ_DATA / folder).is_dir() else []


@pytest.mark.parametrize("path", _cases("kh"), ids=lambda p: p.name)
def test_kh_regressions(path):
    C.one_kh(path.read_bytes().decode("utf-8", "replace"), ground=True)


def test_an_unknown_value_where_a_sort_has_integer_values_is_kh105() -> None:
    """kh_pipeline's crash (tests/data/fuzz/kh/did-you-mean-integer-values.kh): the "did you
    mean" hint compared the unknown name with a sort's integer values (``TypeError`` out of
    difflib, a traceback from ``khc lint``)."""
    diags = C.one_kh("sort load = 25;\nrelation gets(load, load);\n"
                     "pairs gets = {(nothing, box)};\n", ground=False)
    assert [d.code for d in diags if d.code == "KH105"] == ["KH105", "KH105"]


@pytest.mark.parametrize("path", _cases("pomdp"), ids=lambda p: p.name)
def test_pomdp_regressions(path):
    C.one_pomdp(path.read_bytes())


@pytest.mark.parametrize("path", _cases("hpomdp"), ids=lambda p: p.name)
def test_hpomdp_regressions(path):
    """The reader's crashes the fuzzers found (zipfile's NotImplementedError for a zip version
    or flag it lacks, zlib.error from an older artefact's deflated manifest): now refusals."""
    C.one_hpomdp(path.read_bytes())


# ---------------------------------------------------------------------- the atheris targets
TARGETS = ("kh_parser", "kh_pipeline", "pomdp_reader", "hpomdp_reader", "lsp_server")


@pytest.mark.slow
@pytest.mark.parametrize("target", TARGETS)
def test_atheris_target_runs(target, tmp_path):
    pytest.importorskip("atheris", reason="atheris is not installed (pip install 'khc[fuzz]')")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "fuzz" / f"{target}.py"), "-runs=300", "-workers=1",
         f"-artifact_prefix={tmp_path}/"],
        capture_output=True, text=True, cwd=ROOT, timeout=600,
        env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "Done 300 runs" in proc.stderr + proc.stdout


def test_targets_skip_cleanly_without_atheris(tmp_path):
    """With atheris hidden, a target prints one line saying so and exits 0."""
    (tmp_path / "atheris.py").write_text("raise ImportError('hidden')\n")
    proc = subprocess.run([sys.executable, str(ROOT / "fuzz" / "pomdp_reader.py")],
                          capture_output=True, text=True, cwd=ROOT, timeout=120,
                          env={**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{ROOT}"})
    assert proc.returncode == 0
    assert proc.stdout.strip().splitlines() == [
        "skipped: atheris is not installed (pip install 'khc[fuzz]')"]
