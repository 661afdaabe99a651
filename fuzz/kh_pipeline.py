"""atheris target: bytes → a ``.kh`` world → parse, check and, for a world that checks clean,
lower, ground (clingo) and weigh: what ``khc lint`` does. Seeded with every ``.kh`` of the
repository, as ``kh_parser``: those that check clean mutate into worlds that reach grounding.
``python fuzz/kh_pipeline.py -max_total_time=60 -workers=1``."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from fuzz import common as C  # noqa: E402

atheris = C.atheris_or_exit()
with atheris.instrument_imports(include=["khc"]):
    import khc.ground  # noqa: F401
    import khc.lower  # noqa: F401
    import khc.pipeline  # noqa: F401
    import khc.weigh  # noqa: F401


def test_one(data: bytes) -> None:
    C.one_kh(data.decode("utf-8", "replace"), ground=True)


if __name__ == "__main__":
    C.main("kh_pipeline", test_one, [p.read_bytes() for p in C.kh_seeds()])
