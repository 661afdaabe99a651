"""Fast informed bound (Hauskrecht 2000): one vector per action, tighter than QMDP.

``Q(s,a) = R(s,a) + gamma sum_o max_a' sum_s2 T(s,a,s2) Z(s2,a,o) Q(s2,a')``, iterated from the
QMDP vectors: the iterates decrease monotonically and each is an upper bound, so a solve cut off
by its time limit still returns a valid upper bound.
"""

from __future__ import annotations

import numpy as np

from khc.solvers._core import bellman_tol
from khc.solvers.base import Solver


class FIBSolver(Solver):
    name = "fib"
    finite_horizon = True
    gives_lower_bound = False

    def _solve(self, model, prep, settings, clock, progress):
        if prep.gamma >= 1.0:
            Q, it, conv = prep.fib(np.zeros((prep.nA, prep.nS)), tol=-1.0,
                                   max_iter=settings.horizon, deadline=clock.deadline,
                                   monotone=False)
            status = "converged" if it == settings.horizon else "time_limit"
        else:
            max_iter = settings.max_iterations or 100_000
            Q, it, conv = prep.fib(prep.mdp_q(), tol=bellman_tol(settings.precision, prep.gamma),
                                   max_iter=max_iter, deadline=clock.deadline)
            status = "converged" if conv else ("time_limit" if clock.out() else "iteration_limit")
        upper = float((Q @ prep.start).max())
        return self._result(model, prep, settings, clock, Q, np.arange(prep.nA), upper=upper,
                            iterations=it, status=status)
