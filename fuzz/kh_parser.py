"""atheris target: bytes → a ``.kh`` world's text → parse and check (``khc lint`` without
grounding). ``python fuzz/kh_parser.py -max_total_time=60 -workers=1``."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from fuzz import common as C  # noqa: E402

atheris = C.atheris_or_exit()
with atheris.instrument_imports(include=["khc"]):
    import khc.check.checker  # noqa: F401
    import khc.syntax.parser  # noqa: F401


def test_one(data: bytes) -> None:
    C.one_kh(data.decode("utf-8", "replace"), ground=False)


if __name__ == "__main__":
    C.main("kh_parser", test_one, [p.read_bytes() for p in C.kh_seeds()])
