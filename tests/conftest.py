from __future__ import annotations

import os
import sys
from pathlib import Path

# the tests run the CLI in this process: give numpy the BLAS thread limits `khc` sets for
# itself (khc.cli.main.BLAS_THREADS), before anything imports numpy
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def _shared_dir() -> Path | None:
    for candidate in (os.environ.get("KHC_SHARED"), ROOT.parent / "shared", "/work/shared"):
        if candidate and Path(candidate).is_dir():
            return Path(candidate)
    return None


def pytest_addoption(parser) -> None:
    parser.addoption("--update-golden", action="store_true",
                     help="rewrite tests/golden/ files from the current output")


@pytest.fixture
def golden(request):
    """``golden(relative_path, actual_text)``: compare with tests/golden/<path>, or rewrite it
    under ``--update-golden``."""
    update = request.config.getoption("--update-golden")

    def check(rel: str, actual: str) -> None:
        path = ROOT / "tests" / "golden" / rel
        if update or not path.exists():
            if not update:
                pytest.fail(f"golden file {rel} is missing (run pytest --update-golden)")
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(actual, encoding="utf-8")
            return
        expected = path.read_text(encoding="utf-8")
        assert actual == expected, f"{rel} differs from the golden file (pytest --update-golden)"

    return check


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    d = _shared_dir()
    if d is None:
        pytest.skip("../shared is not present")
    return d


@pytest.fixture(scope="session")
def compiled_artefact(tmp_path_factory):
    """``compiled_artefact(world)``: compile a ``.kh`` world quickly (a coarse solve, 50
    simulations, no cache), write its ``.hpomdp`` and return (the loaded hierarchy, its path)."""
    import khc
    from khc.hierarchy import artefact

    def build(world: Path):
        h = khc.compile_file(world, cache_dir=False, precision=5.0, simulations=50)
        out = tmp_path_factory.mktemp(world.stem) / f"{world.stem}.hpomdp"
        artefact.write(h, out, [str(world)])
        return khc.load(out), out

    return build


@pytest.fixture
def run_khc(monkeypatch, capsys):
    """Run the CLI in-process: returns (exit code, stdout, stderr)."""
    from khc.cli.main import main

    def run(*argv: str, cwd: Path | None = None):
        if cwd is not None:
            monkeypatch.chdir(cwd)
        code = main(list(argv))
        out, err = capsys.readouterr()
        return code, out, err

    return run


sys.path.insert(0, str(ROOT))


def pytest_sessionstart(session) -> None:
    """Build the solver's compiled loops before the first test, with their progress shown
    (khc.cli._loops.build: about a minute once after installing, ~0.3 s to load them later),
    so that every test, and every ``khc`` the tests start, finds them built: a cold cache
    would otherwise make ``khc run`` plan with numpy in this process (docs/run.md)."""
    from khc.cli import _loops

    capture = session.config.pluginmanager.getplugin("capturemanager")
    with capture.global_and_fixture_disabled():
        _loops.build(sys.stderr)
