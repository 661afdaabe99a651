"""atheris target: bytes → a ``.hpomdp`` artefact → :func:`khc.hierarchy.load.load` and every
abstract action in it. An input whose first byte is odd is resealed first
(:func:`fuzz.common.reseal`: its whole-file digest recomputed), so mutations also reach the zip
structure and the members behind the digest check.
``python fuzz/hpomdp_reader.py -max_total_time=60 -workers=1``."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from fuzz import common as C  # noqa: E402

atheris = C.atheris_or_exit()
with atheris.instrument_imports(include=["khc"]):
    import khc.hierarchy.artefact  # noqa: F401
    import khc.hierarchy.load  # noqa: F401


def test_one(data: bytes) -> None:
    if not data:
        return
    body = data[1:]
    C.one_hpomdp(C.reseal(body) if data[0] & 1 else body)


if __name__ == "__main__":
    seeds = [p.read_bytes() for p in C.hpomdp_seeds()]
    C.main("hpomdp_reader", test_one, [b"\1" + s for s in seeds] + [b"\0" + s for s in seeds])
