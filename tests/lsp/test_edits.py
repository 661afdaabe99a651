"""Editing: diagnostics appear and clear; a burst of changes; the did-you-mean quick fix."""

from __future__ import annotations

import asyncio
import time

import pytest
from lsprotocol import types as T

from tests.lsp.lspclient import ROOT, Docs, uri

pytestmark = pytest.mark.asyncio(loop_scope="module")

PAPER = ROOT / "examples" / "paper12.kh"


async def wait_pushed(client, u, predicate, timeout=300.0):
    """Wait until the last pushed diagnostics for ``u`` satisfy ``predicate`` (the timeout only
    ends a test whose diagnostics never come: a slow or busy machine is far inside it)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if u in client.diagnostics and predicate(client.diagnostics[u]):
            return client.diagnostics[u]
        await asyncio.sleep(0.02)
    raise AssertionError(f"pushed diagnostics never matched: {client.diagnostics.get(u)}")


async def test_error_appears_and_clears(client, tmp_path):
    path = tmp_path / "paper12.kh"
    good = PAPER.read_text()
    path.write_text(good)
    docs = Docs(client)
    u = docs.open(path, good)
    assert list((await docs.pull(path)).items) == []
    bad = good.replace("(C1, C3), (C2, C4)", "(C1, C3), (C2, C44)")
    docs.change(path, bad)
    pushed = await wait_pushed(client, u, lambda ds: len(ds) > 0)
    assert [d.code for d in pushed] == ["KH105"]
    line = bad.splitlines().index(next(x for x in bad.splitlines() if "C44" in x))
    assert pushed[0].range.start.line == line
    docs.change(path, good)
    await wait_pushed(client, u, lambda ds: len(ds) == 0)
    assert list((await docs.pull(path)).items) == []
    # a grounding-stage problem appears and clears too
    weighed = good.replace("import navigation(sigma = 0.5);",
                           "import navigation(sigma = 0.5);\nlet extra = 1;")
    docs.change(path, weighed)
    report = await docs.pull(path)
    assert [d.code for d in report.items] == ["KH702"]
    docs.change(path, good)
    assert list((await docs.pull(path)).items) == []
    docs.close(path)


async def test_save_relints(client, tmp_path):
    path = tmp_path / "w.kh"
    path.write_text(PAPER.read_text())
    docs = Docs(client)
    u = docs.open(path)
    await docs.pull(path)
    client.diagnostics.pop(u, None)
    client.text_document_did_save(T.DidSaveTextDocumentParams(T.TextDocumentIdentifier(uri=u)))
    await wait_pushed(client, u, lambda ds: len(ds) == 0)
    docs.close(path)


async def test_fifty_rapid_changes(client, tmp_path):
    path = tmp_path / "burst.kh"
    good = PAPER.read_text()
    path.write_text(good)
    docs = Docs(client)
    u = docs.open(path, good)
    await docs.pull(path)
    for i in range(50):  # each one a different typo; no waiting in between
        docs.change(path, good.replace("(C1, C3)", f"(C1, X{i}y)" if i % 2 else f"(C1, C3{i})"))
    final = good.replace("(C1, C3)", "(C1, Cq)")
    docs.change(path, final)
    # the server still answers other requests while it catches up (how fast is
    # bench/bench_lsp.py's: a test cannot time it on any machine)
    h = await client.text_document_hover_async(T.HoverParams(
        text_document=T.TextDocumentIdentifier(uri=uri(PAPER)), position=T.Position(20, 8)))
    assert h is not None and h.contents
    report = await docs.pull(path)
    assert [d.code for d in report.items] == ["KH105"]
    assert "'Cq'" in report.items[0].message
    pushed = await wait_pushed(client, u, lambda ds: len(ds) == 1 and "'Cq'" in ds[0].message)
    assert pushed[0].range == report.items[0].range
    docs.close(path)


async def test_quick_fix_for_did_you_mean(client, tmp_path):
    path = tmp_path / "typo.kh"
    text = PAPER.read_text().replace("pairs is_above =", "pairs is_abov =")
    path.write_text(text)
    docs = Docs(client)
    u = docs.open(path, text)
    report = await docs.pull(path)
    typo = [d for d in report.items if d.code == "KH101"]
    assert len(typo) == 1 and "did you mean 'is_above'?" in typo[0].message
    actions = await client.text_document_code_action_async(T.CodeActionParams(
        text_document=T.TextDocumentIdentifier(uri=u), range=typo[0].range,
        context=T.CodeActionContext(diagnostics=typo)))
    assert len(actions) == 1
    fix = actions[0]
    assert fix.kind == T.CodeActionKind.QuickFix and fix.title == "Replace with 'is_above'"
    (edit,) = fix.edit.changes[u]
    assert edit.new_text == "is_above" and edit.range == typo[0].range
    # applying the edit clears the diagnostic
    lines = text.split("\n")
    ln = edit.range.start.line
    lines[ln] = lines[ln][:edit.range.start.character] + edit.new_text + \
        lines[ln][edit.range.end.character:]
    docs.change(path, "\n".join(lines))
    assert list((await docs.pull(path)).items) == []
    # no fix for a diagnostic without a suggestion
    none = await client.text_document_code_action_async(T.CodeActionParams(
        text_document=T.TextDocumentIdentifier(uri=u), range=typo[0].range,
        context=T.CodeActionContext(diagnostics=[T.Diagnostic(
            range=typo[0].range, message="something else", code="KH702", source="khc")])))
    assert not none
    docs.close(path)
