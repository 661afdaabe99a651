"""What every backend shares: the ``Solver`` protocol, model checks and the time keeper."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from khc.errors import InputError, UsageError
from khc.pomdp.model import POMDP
from khc.solvers._core import Prepared
from khc.solvers.policy import AlphaPolicy
from khc.solvers.result import Progress, Settings, SolveResult, Status

ProgressFn = Callable[[Progress], None]


class Clock:
    """Wall-clock budget of one solve. Backends call :meth:`out` inside their inner loops.

    ``margin`` is the share of the limit kept for the work after the last check (building the
    result), so that a solve ends within its limit rather than just after it.
    """

    def __init__(self, limit: float, margin: float = 0.03) -> None:
        self.t0 = time.perf_counter()
        self.limit = limit
        self.deadline = self.t0 + limit * (1.0 - margin)

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def out(self) -> bool:
        return time.perf_counter() >= self.deadline


class Solver:
    """A backend. Subclasses set ``name``, ``finite_horizon`` and implement :meth:`_solve`."""

    name: str = ""
    #: Whether the backend can plan for a finite ``horizon`` on a ``discount == 1`` model.
    finite_horizon: bool = False
    #: Whether ``lower`` in the result is a lower bound on the optimal value.
    gives_lower_bound: bool = True
    #: Bumped whenever the backend's answer for the same model and settings changes (it is part
    #: of the compile cache's keys).
    revision: int = 1

    def __init__(self, *, compiled: bool = False) -> None:
        #: whether the backend may run its compiled loops where it has them (numba, the
        #: ``fast`` extra; only ``dense`` has one): their sums run in another order than
        #: numpy's, so a compile never asks, and its artefacts do not depend on the extra
        self.compiled = compiled

    def load_compiled(self, *, build: bool = True) -> float | None:
        """Compile (or load from their cache) the loops a solve may run, so that the first
        solve does not pay for them; the seconds it took (0: none, or already loaded).
        ``build=False``: load them only where they are already built; ``None``: they were not,
        and this process solves without them (``dense``: :func:`khc.solvers.dense.load_compiled`)."""
        return 0.0

    def fits(self, model: POMDP) -> bool | str:
        """``True``, or why ``model`` is too large for this backend (sizes only: cheap, no
        validation; :meth:`supports` checks both)."""
        return True

    def supports(self, model: POMDP, settings: Settings | None = None, *,
                 validate: bool = True) -> bool | str:
        """``True``, or a one-line reason why this backend cannot solve ``model``
        (``validate=False``: without checking the model's invariants)."""
        problems = model.validate() if validate else []
        if problems:
            p = problems[0]
            where = "".join(f" ({k} {v!r})" for k, v in (("action", p.action), ("state", p.state))
                            if v is not None)
            return f"the model is invalid: {p.message}{where}"
        if model.discount >= 1.0:
            horizon = settings.horizon if settings is not None else None
            if horizon is None:
                return ("the model has discount 1 and no horizon: the value is unbounded; "
                        "give a finite horizon (--horizon) or a discount below 1")
            if not self.finite_horizon:
                return (f"solver {self.name!r} plans for discounted models only; "
                        "for discount 1 with a horizon use pbvi, qmdp or fib")
        return True

    def solve(self, model: POMDP, settings: Settings | None = None,
              progress: ProgressFn | None = None, *, trusted: bool = False) -> SolveResult:
        """Solve ``model``. ``trusted``: the model was built by khc itself (a local POMDP), so
        its invariants hold by construction and only the size limits are checked."""
        settings = settings or Settings()
        ok = self.supports(model, settings, validate=not trusted)
        if ok is not True:
            cls = InputError if str(ok).startswith("the model is invalid") else UsageError
            raise cls(str(ok))
        r = constant_reward(model)
        if r is not None:
            return self._constant(model, r, settings, Clock(settings.time_limit),
                                  progress or (lambda p: None))
        self.load_compiled()              # (before the clock: loading code is not solving)
        clock = Clock(settings.time_limit)
        prep = self.prepare(model)
        return self._solve(model, prep, settings, clock, progress or (lambda p: None))

    def _constant(self, model: POMDP, r: float, settings: Settings, clock: Clock,
                  progress: ProgressFn) -> SolveResult:
        """The answer for a model whose every expected reward ``R(s, a)`` is ``r``: every
        policy earns ``r`` a step, so the value of every belief is ``r / (1 - gamma)`` (``r``
        times the horizon at discount 1) and one constant vector is the exact value function,
        lower and upper bound alike. A point-based search would spend seconds and hundreds
        of megabytes finding that (4.9 s, 204 MB for a zero-reward 1,458-state model)."""
        gamma = float(model.discount)
        value = r * settings.horizon if gamma >= 1.0 else r / (1.0 - gamma)
        alphas = np.full((1, model.n_states), value)
        policy = AlphaPolicy(alphas, np.zeros(1, dtype=np.int64), tuple(model.actions),
                             {"solver": self.name, "source": model.meta.get("source", ""),
                              "constant_reward": repr(r)})
        record = Progress(clock.elapsed(), value, value, 1, 0)
        progress(record)
        return SolveResult(self.name, policy, value, value, 0, clock.elapsed(), "converged",
                           settings, gamma, True, 0, (record,))

    def prepare(self, model: POMDP) -> Prepared:
        """The model's arrays as the backend's backups use them (a backend may prepare less)."""
        return Prepared(model)

    def _solve(self, model: POMDP, prep: Prepared, settings: Settings, clock: Clock,
               progress: ProgressFn) -> SolveResult:
        raise NotImplementedError

    def _result(self, model: POMDP, prep: Prepared, settings: Settings, clock: Clock,
                alphas: np.ndarray, actions: np.ndarray, *, upper: float | None,
                iterations: int, status: Status, beliefs: int = 0,
                history: list[Progress] | tuple = ()) -> SolveResult:
        policy = AlphaPolicy(alphas, actions, tuple(model.actions),
                             {"solver": self.name, "source": model.meta.get("source", "")})
        lower = policy.value(prep.start)
        if upper is not None and self.gives_lower_bound \
                and lower - 1e-9 * max(1.0, abs(lower)) <= upper < lower:
            upper = lower  # round-off only; a larger crossing is left visible (it would be a bug)
        return SolveResult(self.name, policy, float(lower),
                           None if upper is None else float(upper), int(iterations),
                           clock.elapsed(), status, settings, prep.gamma,
                           self.gives_lower_bound, int(beliefs), tuple(history))


#: How far from 1 a transition row of a constant-reward model may sum for the closed form to
#: hold (rows are used as written, within 1e-5 of 1; a row summing to 1 + d changes the value
#: by about r d / (1 - gamma)^2, so such a model is searched like any other).
CONSTANT_ROW_TOLERANCE = 1e-12


def constant_reward(model: POMDP) -> float | None:
    """``r`` when every expected reward ``R(s, a)`` of ``model`` is ``r`` (equal within
    round-off: ``1e-12`` relative), else ``None``. A non-zero ``r`` also needs every
    transition row to sum to 1 (:data:`CONSTANT_ROW_TOLERANCE`), or the closed form
    ``r / (1 - gamma)`` would not be the value."""
    er = model.expected_reward()
    if er.size == 0:
        return None
    lo, hi = float(er.min()), float(er.max())
    if not hi - lo <= 1e-12 * max(1.0, abs(hi)):
        return None
    r = 0.0 if lo == hi == 0.0 else (lo + hi) / 2.0
    if r != 0.0:
        for t in model.T:
            sums = np.asarray(t.sum(axis=1)).ravel()
            if np.abs(sums - 1.0).max(initial=0.0) > CONSTANT_ROW_TOLERANCE:
                return None
    return r


def finite_blind(prep: Prepared, horizon: int) -> np.ndarray:
    """Value of repeating each action for ``horizon`` steps (the ``discount == 1`` blind bound)."""
    out = np.zeros((prep.nA, prep.nS))
    for a in range(prep.nA):
        v = np.zeros(prep.nS)
        for _ in range(horizon):
            v = prep.R[a] + prep.gamma * prep.back(v[None, :], a)[0]
        out[a] = v
    return out
