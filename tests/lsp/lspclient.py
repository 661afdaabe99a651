"""Helpers for driving ``khc lsp`` with a real LSP client (pytest-lsp), in a subprocess.

The server is ``sys.executable -m khc lsp`` with this worktree first on PYTHONPATH. One server
per test module (module-scoped fixtures) keeps the suite fast.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

pytest_lsp = pytest.importorskip("pytest_lsp")
pytest.importorskip("pygls")

from lsprotocol import types as T  # noqa: E402
from pytest_lsp import ClientServerConfig, LanguageClient  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def server_config() -> ClientServerConfig:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return ClientServerConfig(server_command=[sys.executable, "-m", "khc", "lsp"],
                              server_env=env)


async def initialize(client: LanguageClient) -> None:
    await client.initialize_session(T.InitializeParams(
        capabilities=pytest_lsp.client_capabilities("visual-studio-code"),
        root_uri=ROOT.as_uri()))


def uri(path: Path) -> str:
    return path.resolve().as_uri()


class Docs:
    """Open documents and ask for their diagnostics (pull, which waits for the latest text)."""

    def __init__(self, client: LanguageClient) -> None:
        self.client = client
        self.versions: dict[str, int] = {}

    def open(self, path: Path, text: str | None = None) -> str:
        u = uri(path)
        if u in self.versions:
            self.close(path)
        text = path.read_text(encoding="utf-8") if text is None else text
        self.versions[u] = 1
        self.client.text_document_did_open(T.DidOpenTextDocumentParams(
            T.TextDocumentItem(uri=u, language_id="kh", version=1, text=text)))
        return u

    def change(self, path: Path, text: str) -> None:
        u = uri(path)
        self.versions[u] += 1
        self.client.text_document_did_change(T.DidChangeTextDocumentParams(
            T.VersionedTextDocumentIdentifier(uri=u, version=self.versions[u]),
            [T.TextDocumentContentChangeWholeDocument(text=text)]))

    def close(self, path: Path) -> None:
        u = uri(path)
        self.versions.pop(u, None)
        self.client.text_document_did_close(T.DidCloseTextDocumentParams(
            T.TextDocumentIdentifier(uri=u)))

    async def pull(self, path: Path) -> T.RelatedFullDocumentDiagnosticReport:
        return await self.client.text_document_diagnostic_async(T.DocumentDiagnosticParams(
            T.TextDocumentIdentifier(uri=uri(path))))


def position_of(path: Path, needle: str, nth: int = 0, offset: int = 0) -> T.Position:
    """The position of the ``nth`` occurrence of ``needle`` in ``path`` (plus ``offset``
    characters); ASCII files, so characters are UTF-16 units."""
    text = path.read_text(encoding="utf-8")
    i = -1
    for _ in range(nth + 1):
        i = text.index(needle, i + 1)
    i += offset
    line = text.count("\n", 0, i)
    return T.Position(line, i - (text.rfind("\n", 0, i) + 1))


def line_of(path: Path, needle: str) -> int:
    """0-based line of the first line of ``path`` that starts with ``needle``."""
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines()):
        if line.startswith(needle):
            return n
    raise AssertionError(f"no line starting {needle!r} in {path}")
