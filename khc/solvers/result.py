"""The settings every solver takes and the frozen result every solver returns."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Literal

from khc.errors import UsageError
from khc.solvers.policy import AlphaPolicy

Status = Literal["converged", "time_limit", "precision_reached", "iteration_limit"]


@dataclass(frozen=True, slots=True)
class Settings:
    """What a solve may spend and aim for. Every field is recorded in the :class:`SolveResult`.

    ``belief_points`` and ``max_iterations`` of ``None`` mean "the solver's own default", which
    the result records as the value actually used. ``horizon`` is only for ``discount == 1``
    models (finite-horizon planning); the discount itself always comes from the model.
    """

    time_limit: float = 10.0
    precision: float = 1e-3
    belief_points: int | None = None
    max_iterations: int | None = None
    seed: int = 0
    horizon: int | None = None

    def __post_init__(self) -> None:
        if not (self.time_limit > 0 and math.isfinite(self.time_limit)):
            raise UsageError(f"time limit must be a positive number of seconds, not {self.time_limit}")
        if not self.precision > 0:
            raise UsageError(f"precision must be positive, not {self.precision}")
        for name in ("belief_points", "max_iterations", "horizon"):
            v = getattr(self, name)
            if v is not None and v < 1:
                raise UsageError(f"{name.replace('_', ' ')} must be at least 1, not {v}")

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True, slots=True)
class Progress:
    """One improvement reported while solving (the CLI prints one line per record)."""

    time_s: float
    lower: float
    upper: float | None
    alphas: int
    beliefs: int

    @property
    def gap(self) -> float | None:
        return None if self.upper is None else self.upper - self.lower


@dataclass(frozen=True, slots=True)
class SolveResult:
    """What a solve produced. ``lower`` is the value of ``policy`` at the start belief (a lower
    bound on the optimal value); ``upper`` an upper bound, or ``None`` where the solver has none.
    For the upper-bound-only backends (``qmdp``, ``fib``) ``lower`` is the policy's alpha value,
    which is then *not* a lower bound: ``lower_is_bound`` says which."""

    solver: str
    policy: AlphaPolicy
    lower: float
    upper: float | None
    iterations: int
    time_s: float
    status: Status
    settings: Settings
    discount: float
    lower_is_bound: bool = True
    beliefs: int = 0
    history: tuple[Progress, ...] = field(default=(), repr=False)

    @property
    def gap(self) -> float | None:
        return None if self.upper is None else self.upper - self.lower

    def summary(self) -> dict:
        """A JSON-ready dict (what ``khc solve --format json`` prints)."""
        return {
            "solver": self.solver,
            # qmdp/fib have no lower bound: their policy's alpha value goes to "value" only
            "lower": self.lower if self.lower_is_bound else None,
            "value": self.lower,
            "upper": self.upper,
            "gap": self.gap if self.lower_is_bound else None,
            "lower_is_bound": self.lower_is_bound,
            "time_s": self.time_s,
            "alphas": len(self.policy),
            "beliefs": self.beliefs,
            "iterations": self.iterations,
            "status": self.status,
            "discount": self.discount,
            "settings": self.settings.as_dict(),
        }
