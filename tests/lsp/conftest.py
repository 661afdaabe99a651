"""The ``client`` fixture: a pytest-lsp client connected to ``khc lsp`` (one per module)."""

from __future__ import annotations

import pytest

pytest_lsp = pytest.importorskip("pytest_lsp")
pytest.importorskip("pygls")

from pytest_lsp import LanguageClient  # noqa: E402

from tests.lsp.lspclient import initialize, server_config  # noqa: E402


@pytest_lsp.fixture(config=server_config(), scope="module")
async def client(lsp_client: LanguageClient):
    await initialize(lsp_client)
    yield
    await lsp_client.shutdown_session()
