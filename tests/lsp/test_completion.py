"""Completion offers only what the grammar allows where the cursor is (khc.syntax.parser's
``next_words``, from lark's LALR tables), and the declared names that fit."""

from __future__ import annotations

import pytest
from lsprotocol import types as T

from tests.lsp.lspclient import ROOT, Docs, uri
from tests.test_parser import NOT_AT_START, STARTS

pytestmark = pytest.mark.asyncio(loop_scope="module")

PAPER = ROOT / "examples" / "paper12.kh"


async def labels(client, path, text) -> list[str]:
    """Completion labels at the end of ``text`` (opened as ``path``)."""
    docs = Docs(client)
    docs.open(path, text)
    await docs.pull(path)
    end = T.Position(text.count("\n"), len(text.rsplit("\n", 1)[-1]))
    r = await client.text_document_completion_async(T.CompletionParams(
        text_document=T.TextDocumentIdentifier(uri=uri(path)), position=end))
    docs.close(path)
    return [i.label for i in r.items]


async def test_statement_start_offers_only_words_that_start_one(client, tmp_path):
    path = tmp_path / "w.kh"
    got = set(await labels(client, path, PAPER.read_text() + "\n"))
    assert STARTS <= got
    assert not got & NOT_AT_START
    assert not got & {"module", "world"}  # paper12 has its header
    assert {"up", "go_up", "is_above"} <= got  # a law's action, a rule's head
    # the word being typed is not context: the same list
    assert set(await labels(client, path, PAPER.read_text() + "\nmo")) == got


async def test_a_header_is_offered_first_and_only_once(client, tmp_path):
    path = tmp_path / "new.kh"
    got = set(await labels(client, path, "% a new world\n"))
    assert {"module", "world"} <= got and not got & NOT_AT_START
    # above the header a world already has: no second one
    text = "\n" + PAPER.read_text()
    docs = Docs(client)
    docs.open(path, text)
    await docs.pull(path)
    r = await client.text_document_completion_async(T.CompletionParams(
        text_document=T.TextDocumentIdentifier(uri=uri(path)), position=T.Position(0, 0)))
    docs.close(path)
    above = {i.label for i in r.items}
    assert STARTS <= above and not above & {"module", "world"}


async def test_inside_a_statement_the_grammar_decides_keyword_or_name(client, tmp_path):
    path = tmp_path / "w.kh"
    base = PAPER.read_text() + "\n"
    assert await labels(client, path, base + "action wait ") == ["modifies"]
    assert await labels(client, path, base + "hierarchy robot_loc ") == ["by"]
    assert set(await labels(client, path, base + "up ")) == {"causes", "may", "if"}
    assert await labels(client, path, base + "action wait modifies ") == ["robot_loc"]
    body = set(await labels(client, path, base + "go_up(X, Y) :- "))
    assert {"is_above", "not", "robot_loc"} <= body and not body & {"if", "modifies", "by"}
