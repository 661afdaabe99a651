"""Every file of the shared benchmark folder: it reads and round-trips bit for bit, or it is
rejected where the reference parsers reject it (verdicts from the folder's README.md)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from khc.errors import InputError
from khc.pomdp.cassandra import dumps, loads, models_equal, read

REPO = Path(__file__).resolve().parents[2]


def shared_folder() -> Path | None:
    candidates = []
    if os.environ.get("KHC_SHARED"):
        root = Path(os.environ["KHC_SHARED"])
        candidates += [root / "benchmarks" / "pomdp", root]
    candidates += [REPO.parent / "shared" / "benchmarks" / "pomdp",
                   Path("/work/shared/benchmarks/pomdp")]
    for c in candidates:
        if (c / "Tiger.pomdp").is_file():
            return c
    return None


SHARED = shared_folder()

OK = "ok"
SARSOP_DISCOUNT = "ok (SARSOP aborts: discount 1.0)"
SARSOP_START = "ok (start renormalised; SARSOP fails with min_ratio > 1)"
SARSOP_COST = "ok (values: cost, which SARSOP ignores)"

#: file -> "ok..." or (line, column, message fragment) of the rejection.
#: Rejected by SARSOP as well: ejs4-7 ("values: rewards", no discount), mini-hall2 (a T row is
#: missing), pomdp-ex (several errors; the first one is the two-name start), tiger.symbolic
#: (a colon before the probability).
VERDICTS: dict[str, object] = {
    "1d.POMDP": OK, "1d.noisy.POMDP": SARSOP_START, "4x3.95.POMDP": OK,
    "4x4.95.POMDP": SARSOP_START, "4x5x2.95.POMDP": OK, "aloha-10max.POMDP": OK,
    "aloha.30.POMDP": OK, "baseball.POMDP": OK, "bridge-repair.POMDP": SARSOP_DISCOUNT,
    "bulkhead.A.POMDP": SARSOP_DISCOUNT, "cheese.95.POMDP": OK,
    **{f"cheng.D{n}.POMDP": SARSOP_DISCOUNT
       for n in ("3-1", "3-2", "3-3", "3-4", "3-5", "4-1", "4-2", "4-3", "4-4", "4-5", "5-1")},
    "cit.POMDP": OK, "concert.POMDP": SARSOP_DISCOUNT, "ejs-ft-counter.POMDP": OK,
    "ejs1.POMDP": SARSOP_DISCOUNT, "ejs2.POMDP": SARSOP_DISCOUNT, "ejs3.POMDP": SARSOP_DISCOUNT,
    "ejs4.POMDP": (3, 9, "'reward' or 'cost'"), "ejs5.POMDP": (3, 9, "'reward' or 'cost'"),
    "ejs6.POMDP": (3, 9, "'reward' or 'cost'"), "ejs7.POMDP": (3, 9, "'reward' or 'cost'"),
    "fourth.POMDP": OK, "Hallway.pomdp": OK, "Hallway2.pomdp": OK, "iff.POMDP": OK,
    "learning.c2.POMDP": SARSOP_DISCOUNT, "learning.c3.POMDP": SARSOP_DISCOUNT,
    "learning.c4.POMDP": SARSOP_DISCOUNT, "line4-2goals.POMDP": SARSOP_DISCOUNT,
    "machine.POMDP": OK, "manuel-hartman.2013-09-19.POMDP": SARSOP_DISCOUNT,
    "marking.POMDP": OK, "marking2.POMDP": OK, "mcc-example1.POMDP": OK,
    "mcc-example2.POMDP": OK, "milos-aaai97.POMDP": OK,
    "mini-hall2.pomdp": (76, 27, "T has no entries for action '0', state '12'"),
    "mit.POMDP": OK, "network.POMDP": OK, "paint.95.POMDP": OK, "parr95.95.POMDP": OK,
    "pentagon.POMDP": OK, "pomdp-ex.pomdp": (11, 13, "'start:' takes one state name"),
    "prism-drone-4-1-95.pomdp": OK, "prism-long-traces-95.pomdp": OK,
    "prism-network-2-8-20-95.pomdp": OK, "prism-refuel-06-95.pomdp": OK,
    "prism-refuel-20-95.pomdp": OK, "prism-rocks-12-95.pomdp": OK, "query.s2.POMDP": OK,
    "query.s3.POMDP": OK, "query.s4.POMDP": OK, "saci-s100-a10-z31.POMDP": OK,
    "saci-s12-a6-z5.95.POMDP": OK, "shuttle.95.POMDP": OK, "stand-tiger.95.POMDP": OK,
    "sunysb.POMDP": OK, "tag-avoid-repaired.pomdp": OK, "TagAvoid.pomdp": OK,
    "tiger-grid.POMDP": OK, "tiger.95.POMDP": OK, "tiger.aaai.POMDP": OK,
    "tiger.numeric.pomdp": OK, "Tiger.pomdp": OK,
    "tiger.symbolic.pomdp": (10, 37, "unexpected ':' before a probability"),
    "uav-search.raissa-bravo.orig.POMDP": OK, "web-ad.POMDP": OK, "web-mall.POMDP": OK,
}
VERDICTS["bridge-repair.POMDP"] = SARSOP_COST
VERDICTS["ejs3.POMDP"] = SARSOP_COST

needs_shared = pytest.mark.skipif(SHARED is None, reason="shared benchmark folder not found "
                                  "(set KHC_SHARED)")


def model_files() -> list[str]:
    if SHARED is None:
        return sorted(VERDICTS)
    return sorted(p.name for p in SHARED.iterdir() if p.is_file() and p.name != "README.md")


@needs_shared
def test_every_file_has_a_verdict():
    assert set(model_files()) == set(VERDICTS)


@needs_shared
@pytest.mark.parametrize("name", model_files())
def test_shared_file(name):
    verdict = VERDICTS[name]
    path = SHARED / name
    if isinstance(verdict, tuple):
        line, column, fragment = verdict
        with pytest.raises(InputError) as info:
            read(path)
        e = info.value
        assert (e.line, e.column) == (line, column), str(e)
        assert fragment in e.message and e.path == str(path)
        return
    m = read(path)
    assert m.validate() == []
    if "discount 1.0" in verdict:
        assert m.discount == 1.0
    if "cost" in verdict:
        assert m.values == "cost"
    if "renormalised" in verdict:
        assert abs(float(m.start.sum()) - 1.0) < 1e-12
    assert models_equal(loads(dumps(m)), m)
