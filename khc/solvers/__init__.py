"""Solver backends behind one registry: name -> lazily imported class.

>>> from khc.solvers import available
>>> available()
('sarsop', 'perseus', 'pbvi', 'fib', 'qmdp', 'dense')

Use :func:`solve` (or :func:`get` for the backend object). Each backend's ``supports(model)``
returns ``True`` or a one-line reason; :func:`solve` raises :class:`khc.errors.UsageError` with
that reason. Importing this package does not import numpy or scipy.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from khc.errors import UsageError

if TYPE_CHECKING:  # pragma: no cover
    from khc.pomdp.model import POMDP
    from khc.solvers.base import ProgressFn, Solver
    from khc.solvers.result import Settings, SolveResult

#: name -> (module, class, one-line description). The first entry is the default.
REGISTRY: dict[str, tuple[str, str, str]] = {
    "sarsop": ("khc.solvers.sarsop", "SarsopSolver",
               "heuristic belief-tree search with lower and sawtooth upper bounds (HSVI2/SARSOP)"),
    "perseus": ("khc.solvers.perseus", "PerseusSolver",
                "randomised point-based value iteration over a sampled belief set"),
    "pbvi": ("khc.solvers.pbvi", "PBVISolver",
             "point-based value iteration with belief-set expansion (Pineau et al. 2003)"),
    "fib": ("khc.solvers.fib", "FIBSolver", "fast informed bound (upper bound, one vector per action)"),
    "qmdp": ("khc.solvers.qmdp", "QMDPSolver", "QMDP (MDP upper bound, one vector per action)"),
    "dense": ("khc.solvers.dense", "DenseSolver",
              "vectorised point-based value iteration for small dense models (khc's local POMDPs)"),
}
DEFAULT = "sarsop"


def available() -> tuple[str, ...]:
    return tuple(REGISTRY)


def get(name: str, *, compiled: bool = False) -> "Solver":
    """The backend called ``name``; :class:`UsageError` naming the known ones otherwise.
    ``compiled``: it may run its compiled loops (:attr:`Solver.compiled`)."""
    try:
        module, cls, _ = REGISTRY[name]
    except KeyError:
        raise UsageError(f"unknown solver {name!r}; known: {', '.join(REGISTRY)}") from None
    return getattr(importlib.import_module(module), cls)(compiled=compiled)


def solve(model: "POMDP", solver: str = DEFAULT, settings: "Settings | None" = None,
          progress: "ProgressFn | None" = None, *, trusted: bool = False) -> "SolveResult":
    """Solve ``model`` with the backend ``solver`` under ``settings`` (defaults: 10 s, 1e-3);
    ``trusted`` skips validating a model khc built itself (:meth:`Solver.solve`)."""
    return get(solver).solve(model, settings, progress, trusted=trusted)
