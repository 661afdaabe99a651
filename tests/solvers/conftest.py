"""Shared models and reference values for the solver tests."""

from __future__ import annotations

import functools
import os
import time

import numpy as np
import pytest

from khc.pomdp.model import from_dense

DATA = os.path.join(os.path.dirname(os.path.dirname(__file__)), "data", "pomdp")

#: APPL SARSOP [lower, upper] at the start belief (/work/shared/benchmarks/README.md §2,
#: precision 0.001, all converged).
REFERENCE = {
    "Tiger.pomdp": (19.3711, 19.3721),
    "cheese.95.POMDP": (3.485, 3.486),
    "shuttle.95.POMDP": (32.889, 32.890),
    "4x3.95.POMDP": (1.890, 1.891),
    "paint.95.POMDP": (3.294, 3.295),
    "parr95.95.POMDP": (7.200, 7.201),
    "marking.POMDP": (2.751, 2.752),
    "mcc-example1.POMDP": (0.3793, 0.3802),
    "saci-s12-a6-z5.95.POMDP": (14.834, 14.835),
    "1d.POMDP": (1.260, 1.261),
}
#: The precision the reference was computed to.
PRECISION = 1e-3
#: A time limit for solves whose test checks what they converge to: no solve here comes near
#: it on any machine (they take seconds at most on an idle one), so a slow or busy machine
#: cannot cut them short. What a limit itself guarantees is tested with a clock that moves
#: only when read (:class:`Ticking`); wall times are bench/bench_time_limits.py's.
NO_LIMIT = 600.0


@functools.lru_cache(maxsize=None)
def load(name: str):
    from khc.pomdp import cassandra
    return cassandra.read(os.path.join(DATA, name))


def tiger(discount: float = 0.95):
    """The classic Tiger problem, written by hand (states: tiger-left, tiger-right)."""
    T = np.array([np.eye(2), np.full((2, 2), 0.5), np.full((2, 2), 0.5)])
    Z = np.array([[[0.85, 0.15], [0.15, 0.85]], np.full((2, 2), 0.5), np.full((2, 2), 0.5)])
    R = np.array([[-1.0, -1.0], [-100.0, 10.0], [10.0, -100.0]])
    return from_dense(["tiger-left", "tiger-right"], ["listen", "open-left", "open-right"],
                      ["obs-left", "obs-right"], T, Z, R, discount)


@pytest.fixture
def tiger_model():
    return tiger()


class Ticking:
    """A clock that moves only when read, by one second a read: a solve's time is the count
    of its looks at the clock, the same on any machine however fast or busy. What a limit
    guarantees is checked on it by what does not vary (the status, that the solve stopped, how
    many looks it took after the limit); how far a solve overshoots in wall time depends on
    the machine and is bench/bench_time_limits.py's."""

    def __init__(self) -> None:
        self.reads = 0

    def __call__(self) -> float:
        self.reads += 1
        return float(self.reads)


#: Looks at the clock a solve may take after its limit passed: the one that sees it, the
#: ends of the loops it was in, and building the result.
AFTER_LIMIT = 8


@pytest.fixture
def ticking(monkeypatch) -> Ticking:
    """The solvers' clock replaced by a :class:`Ticking` one for the test."""
    clock = Ticking()
    # every solver reads time.perf_counter through the module (khc.solvers.base.Clock, the
    # deadlines of _core and dense); the compiled loops are not run by these solvers
    monkeypatch.setattr(time, "perf_counter", clock)
    return clock
