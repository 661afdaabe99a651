"""Honest bounds: the lower bound is the policy's value, so simulation must agree with it."""

from __future__ import annotations

import pytest

from khc.solvers import solve
from khc.solvers.belief import evaluate
from khc.solvers.result import Settings

from .conftest import NO_LIMIT, load

CASES = [  # (model, solver, seed, episodes, horizon)
    ("Tiger.pomdp", "sarsop", 0, 1500, 150),
    ("Tiger.pomdp", "perseus", 1, 1500, 150),
    ("shuttle.95.POMDP", "pbvi", 2, 400, 150),
    ("cheese.95.POMDP", "sarsop", 3, 400, 150),
    ("1d.POMDP", "perseus", 4, 400, 40),
    ("paint.95.POMDP", "sarsop", 5, 400, 150),
]


@pytest.mark.parametrize("name, solver, seed, episodes, horizon", CASES)
def test_lower_bound_agrees_with_simulation(name, solver, seed, episodes, horizon):
    m = load(name)
    # NO_LIMIT: the policy, and so the simulation it is checked against, is the same on any
    # machine (a limit that binds would stop it wherever the machine got to)
    r = solve(m, solver, Settings(time_limit=NO_LIMIT, seed=seed, belief_points=1000))
    ev = evaluate(m, r.policy, episodes=episodes, horizon=horizon, seed=seed)
    assert ev.ci_low <= r.lower <= ev.ci_high, (r.lower, ev)
