"""Shared models and reference values for the solver tests."""

from __future__ import annotations

import functools
import os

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
