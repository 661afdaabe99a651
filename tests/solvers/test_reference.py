"""Every backend against APPL SARSOP's converged values on the small Cassandra benchmarks."""

from __future__ import annotations

import pytest

from khc.solvers import solve
from khc.solvers.result import Settings

from .conftest import NO_LIMIT, PRECISION, REFERENCE, load

MODELS = sorted(REFERENCE)
#: The README prints the bounds rounded to 3 decimals (4 for Tiger and mcc): half a unit.
ROUNDING = 5e-4


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("solver", ["qmdp", "fib"])
def test_upper_bound_backends_bound_the_reference(name, solver):
    lo, _ = REFERENCE[name]
    r = solve(load(name), solver, Settings(time_limit=5))
    assert r.upper is not None and r.upper >= lo - ROUNDING
    assert not r.lower_is_bound


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("solver", ["sarsop", "perseus", "pbvi"])
def test_lower_bound_matches_reference(name, solver):
    lo, up = REFERENCE[name]
    # belief sets capped so that the point-based runs converge in a second or two, and a
    # time limit no machine reaches (NO_LIMIT): what is checked is the value a solve converges
    # to, which a limit reached on a slow machine would cut short
    points = {"pbvi": 1000, "perseus": 300}.get(solver)
    r = solve(load(name), solver, Settings(time_limit=NO_LIMIT, precision=PRECISION / 2,
                                           belief_points=points))
    assert r.lower <= up + ROUNDING, "a lower bound above the optimal value"
    assert r.lower >= lo - PRECISION - ROUNDING, f"{r.lower} is more than {PRECISION} below {lo}"
    if r.upper is not None:
        assert r.upper >= lo - ROUNDING


def test_fib_is_tighter_than_qmdp():
    for name in MODELS:
        q = solve(load(name), "qmdp").upper
        f = solve(load(name), "fib").upper
        assert f <= q + 1e-9
