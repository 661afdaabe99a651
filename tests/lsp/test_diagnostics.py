"""Diagnostics through LSP are exactly ``khc.pipeline.lint_file``'s: same codes, same ranges.

The server lints every file with grounding (as ``khc lint`` does), so each corpus file is
compared with ``lint_file(path)`` run here; the grounding corpus is also compared with its
inline ``%!`` expectations.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from lsprotocol import types as T
from pytest_lsp import client_capabilities
from pytest_lsp.client import make_test_lsp_client

from khc.pipeline import lint_file
from tests.kbcorpus import all_corpus_files, expectations_at
from tests.lsp.lspclient import ROOT, Docs, server_config

pytestmark = pytest.mark.asyncio(loop_scope="module")

CASES = all_corpus_files(ROOT)


def utf16(line: str, column: int) -> int:
    """A 1-based character column → 0-based UTF-16 units (independent of khc.lsp)."""
    return len(line[:max(column - 1, 0)].encode("utf-16-le")) // 2


def expected_ranges(path: Path) -> set[tuple]:
    out = set()
    for d in lint_file(path):
        p = Path(d.span.path).resolve()
        lines = p.read_text(encoding="utf-8").split("\n")

        def pos(line, col):
            if line > len(lines):
                return (len(lines) - 1, utf16(lines[-1], len(lines[-1]) + 1))
            text = lines[line - 1]
            return (line - 1, utf16(text, min(col, len(text) + 1)))

        out.add((p.as_uri(), pos(d.span.line, d.span.column),
                 pos(d.span.end_line, d.span.end_column), d.code))
    return out


def lsp_ranges(report, root_uri: str) -> set[tuple]:
    out = set()
    docs = {root_uri: report.items}
    for u, sub in (report.related_documents or {}).items():
        docs[u] = sub.items
    for u, items in docs.items():
        for d in items:
            out.add((u, (d.range.start.line, d.range.start.character),
                     (d.range.end.line, d.range.end.character), d.code))
    return out


@pytest.mark.parametrize("path,ground", CASES, ids=[f"{p.parent.name}/{p.stem}" for p, _ in CASES])
async def test_corpus_through_lsp(client, path: Path, ground: bool):
    docs = Docs(client)
    u = docs.open(path)
    try:
        report = await docs.pull(path)
    finally:
        docs.close(path)
    got = lsp_ranges(report, u)
    assert got == expected_ranges(path)
    assert got, f"{path.name}: no diagnostics at all"
    if ground:  # the grounding corpus: also its inline expectations (line, column, code)
        assert {(Path(x[0].removeprefix("file://")).resolve(), x[1][0] + 1, x[1][1] + 1, x[3])
                for x in got} == expectations_at(path)


async def test_pushed_diagnostics_match_pulled(client):
    path = ROOT / "tests" / "kb" / "bad" / "multi_error_world.kh"
    docs = Docs(client)
    u = docs.open(path)
    try:
        report = await docs.pull(path)
        pushed = client.diagnostics.get(u)
    finally:
        docs.close(path)
    assert [d.code for d in pushed] == [d.code for d in report.items]
    assert len(report.items) >= 2


async def test_non_ascii_columns_are_utf16(client, tmp_path):
    # an astral-plane character (one Python character, two UTF-16 units) before an unknown
    # module on the same line: LSP columns count UTF-16 units
    path = tmp_path / "emoji.kh"
    text = 'module emoji;\nimport "\U0001F600.kh"; import navigatoin;\n'
    path.write_text(text, encoding="utf-8")
    docs = Docs(client)
    u = docs.open(path, text)
    report = await docs.pull(path)
    docs.close(path)
    assert lsp_ranges(report, u) == expected_ranges(path)
    line = text.split("\n")[1]
    col = line.index("navigatoin")  # 0-based, in Python characters
    typo = [d for d in report.items if d.range.start.character == col + 1]
    assert [d.code for d in typo] == ["KH120"]
    assert typo[0].range.end.character == col + 1 + len("navigatoin")


async def _server_capabilities(client_caps: T.ClientCapabilities) -> T.ServerCapabilities:
    client = make_test_lsp_client()
    await client.start_io(*server_config().server_command, env=server_config().server_env)
    try:
        result = await client.initialize_session(T.InitializeParams(
            capabilities=client_caps, root_uri=ROOT.as_uri()))
        await client.shutdown_session()
    finally:
        await client.stop()
    return result.capabilities


async def test_diagnostics_are_pushed_or_pulled_never_both():
    """A client that takes pushed diagnostics and pulls them too (VS Code; Neovim 0.12)
    shows each one twice when the server offers both: pull is offered only to a client
    that cannot take pushes."""
    pull = T.DiagnosticClientCapabilities(related_document_support=True)
    both = client_capabilities("visual-studio-code")
    assert both.text_document.publish_diagnostics is not None
    both.text_document.diagnostic = pull  # as vscode-languageclient 8 and later declare
    assert (await _server_capabilities(both)).diagnostic_provider is None
    pull_only = T.ClientCapabilities(
        text_document=T.TextDocumentClientCapabilities(diagnostic=pull))
    offered = (await _server_capabilities(pull_only)).diagnostic_provider
    assert offered is not None and offered.inter_file_dependencies
