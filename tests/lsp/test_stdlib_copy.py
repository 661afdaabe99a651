"""Navigation into an installed stdlib lands in read-only copies (khc.lsp.readonly).

The server runs from a khc laid out as a wheel installs it (the package with ``khc/_data/``
beside its modules, in a folder of its own standing for site-packages), with its own user
cache; in this checkout the stdlib is the project's source and stays editable (the other
tests here go to ``stdlib/navigation.kh`` itself).
"""

from __future__ import annotations

import os
import shutil
import stat
import sys
from pathlib import Path

import pytest
import pytest_asyncio
from lsprotocol import types as T
from pytest_lsp import LanguageClient, client_capabilities
from pygls.uris import to_fs_path
from pytest_lsp.client import make_test_lsp_client

from khc.lsp import readonly
from tests.lsp.lspclient import ROOT, Docs, line_of, position_of, uri

def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


# -------------------------------------------------------------------------- in this process
@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    return tmp_path / "cache" / "khc" / "stdlib"


def test_a_copy_is_read_only_named_by_its_content_and_repaired(tmp_path, cache):
    stdlib = tmp_path / "site" / "khc" / "_data" / "stdlib"
    stdlib.mkdir(parents=True)
    nav = stdlib / "navigation.kh"
    nav.write_text("module navigation;\nsort cell;\n")
    copy = readonly.copy_for(nav, stdlib)
    assert copy is not None and copy.parent.parent == cache and copy.name == "navigation.kh"
    assert copy.read_bytes() == nav.read_bytes() and _mode(copy) == readonly.READ_ONLY
    assert readonly.original_of(copy, stdlib) == nav
    assert readonly.copy_for(nav, stdlib) == copy  # made once
    # a copy someone made writable and changed is replaced before it is shown again
    os.chmod(copy, 0o644)
    copy.write_text("module navigation;\nsort edited;\n")
    assert readonly.copy_for(nav, stdlib) == copy
    assert copy.read_bytes() == nav.read_bytes() and _mode(copy) == readonly.READ_ONLY
    # another version of the module gets another copy; the old one stands for nothing now
    nav.write_text("module navigation;\nsort cell;\nvar robot_loc : cell;\n")
    newer = readonly.copy_for(nav, stdlib)
    assert newer != copy and newer.read_bytes() == nav.read_bytes()
    assert readonly.original_of(copy, stdlib) is None
    assert readonly.original_of(newer, stdlib) == nav
    # files that are not the installed stdlib's are never copied or mapped
    other = tmp_path / "world.kh"
    other.write_text("world w;\n")
    assert readonly.copy_for(other, stdlib) is None and readonly.original_of(other, stdlib) is None
    assert readonly.copy_for(ROOT / "stdlib" / "navigation.kh") is None  # this checkout's


def test_no_copy_where_the_cache_cannot_be_written(tmp_path, monkeypatch):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    stdlib = tmp_path / "stdlib"
    stdlib.mkdir()
    (stdlib / "m.kh").write_text("module m;\n")
    assert readonly.copy_for(stdlib / "m.kh", stdlib) is None  # the caller shows the original


# ------------------------------------------------------------- a server from an installed khc
@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict:
    base = tmp_path_factory.mktemp("installed")
    site = base / "site-packages"
    pkg = site / "khc"
    shutil.copytree(ROOT / "khc", pkg, ignore=shutil.ignore_patterns("__pycache__", "_data"))
    shutil.copytree(ROOT / "grammar", pkg / "_data" / "grammar")
    shutil.copytree(ROOT / "stdlib", pkg / "_data" / "stdlib")
    work = base / "work"
    work.mkdir()
    world = work / "paper12.kh"
    shutil.copy(ROOT / "examples" / "paper12.kh", world)
    return {"site": site, "stdlib": pkg / "_data" / "stdlib", "cache": base / "cache",
            "work": work, "world": world}


@pytest_asyncio.fixture(scope="module", loop_scope="module")
async def server(installed):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(installed["site"])  # not this checkout
    env["XDG_CACHE_HOME"] = str(installed["cache"])
    client: LanguageClient = make_test_lsp_client()
    # run from the world's folder: `python -m` puts the working directory on sys.path
    await client.start_io(sys.executable, "-m", "khc", "lsp", env=env, cwd=str(installed["work"]))
    await client.initialize_session(T.InitializeParams(
        capabilities=client_capabilities("visual-studio-code"),
        root_uri=installed["work"].as_uri()))
    yield client
    await client.shutdown_session()
    await client.stop()


async def _definition(client, path, needle, offset):
    return await client.text_document_definition_async(T.DefinitionParams(
        text_document=T.TextDocumentIdentifier(uri=uri(path)),
        position=position_of(path, needle, 0, offset)))


@pytest.mark.asyncio(loop_scope="module")
async def test_definition_into_the_installed_stdlib_opens_a_read_only_copy(server, installed):
    world, nav = installed["world"], installed["stdlib"] / "navigation.kh"
    before = (nav.read_bytes(), nav.stat().st_mtime_ns, _mode(nav))
    docs = Docs(server)
    docs.open(world)
    report = await docs.pull(world)
    assert not [d for d in report.items if d.severity == T.DiagnosticSeverity.Error]
    mod = await _definition(server, world, "import navigation", len("import n"))
    copy = Path(to_fs_path(mod[0].uri))
    assert copy.parent.parent == installed["cache"] / "khc" / "stdlib"
    assert copy.name == "navigation.kh" and copy.read_bytes() == nav.read_bytes()
    assert _mode(copy) == readonly.READ_ONLY
    rel = await _definition(server, world, "pairs is_above", len("pairs is_"))
    assert [(loc.uri, loc.range.start.line) for loc in rel] == \
        [(uri(copy), line_of(nav, "relation is_above("))]
    hover = await server.text_document_hover_async(T.HoverParams(
        text_document=T.TextDocumentIdentifier(uri=uri(world)),
        position=position_of(world, "import navigation", 0, len("import n"))))
    assert "installed stdlib: go to definition opens a read-only copy" in hover.contents.value

    # the copy opened in the editor is the module the world imports: clean, and its
    # references reach the world's pairs
    docs.open(copy)
    assert not (await docs.pull(copy)).items
    refs = await server.text_document_references_async(T.ReferenceParams(
        text_document=T.TextDocumentIdentifier(uri=uri(copy)),
        position=position_of(copy, "relation is_above", 0, len("relation is")),
        context=T.ReferenceContext(include_declaration=False)))
    got = {(loc.uri, loc.range.start.line) for loc in refs}
    assert (uri(world), line_of(world, "pairs is_above")) in got
    assert all(loc.uri in (uri(world), uri(copy)) for loc in refs)  # never the installed file
    docs.close(copy)
    docs.close(world)
    assert (nav.read_bytes(), nav.stat().st_mtime_ns, _mode(nav)) == before
