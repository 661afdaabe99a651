"""QMDP (Littman et al. 1995): the fully observable MDP's Q vectors, one per action.

``max_a Q_a . b`` is an upper bound on the POMDP value (it assumes the state becomes known after
one step). The policy acting greedily on it is a common baseline; its vectors are not a lower bound.
"""

from __future__ import annotations

import numpy as np

from khc.solvers.base import Solver


class QMDPSolver(Solver):
    name = "qmdp"
    finite_horizon = True
    gives_lower_bound = False

    def _solve(self, model, prep, settings, clock, progress):
        if prep.gamma >= 1.0:
            Q = np.zeros((prep.nA, prep.nS))
            it = 0
            for it in range(1, settings.horizon + 1):
                V = Q.max(axis=0)
                Q = prep.R + np.stack([prep.back(V[None, :], a)[0] for a in range(prep.nA)])
                if clock.out():
                    break
            status = "converged" if it == settings.horizon else "time_limit"
        else:
            Q = prep.mdp_q()
            it, status = 1, "converged"
        upper = float((Q @ prep.start).max())
        return self._result(model, prep, settings, clock, Q, np.arange(prep.nA), upper=upper,
                            iterations=it, status=status)
