"""atheris target: bytes → a Cassandra ``.pomdp`` file → :func:`khc.pomdp.cassandra.read`.
``python fuzz/pomdp_reader.py -max_total_time=60 -workers=1``."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from fuzz import common as C  # noqa: E402

atheris = C.atheris_or_exit()
with atheris.instrument_imports(include=["khc"]):
    import khc.pomdp.cassandra  # noqa: F401
    import khc.pomdp.model  # noqa: F401


def test_one(data: bytes) -> None:
    C.one_pomdp(data)


if __name__ == "__main__":
    C.main("pomdp_reader", test_one, [p.read_bytes() for p in C.pomdp_seeds()])
