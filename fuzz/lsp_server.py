"""atheris target: bytes → a sequence of opens, edits, closes and requests (hover, completion,
definition, references, symbols, pulled diagnostics and their code actions) against an
in-process language server (:func:`fuzz.common.lsp_session`).
``python fuzz/lsp_server.py -max_total_time=60 -workers=1``."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from fuzz import common as C  # noqa: E402

atheris = C.atheris_or_exit()
with atheris.instrument_imports(include=["khc"]):
    import khc.lsp.features  # noqa: F401
    import khc.lsp.index  # noqa: F401
    import khc.lsp.positions  # noqa: F401
    import khc.lsp.server  # noqa: F401

SEEDS = C.kh_seed_texts()


def test_one(data: bytes) -> None:
    C.lsp_session(C.lsp_ops_from_bytes(data, SEEDS))


if __name__ == "__main__":
    import random

    rng = random.Random(20)
    C.main("lsp_server", test_one, [rng.randbytes(64) for _ in range(16)])
