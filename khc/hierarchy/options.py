"""The compile options (:class:`Options`), in a module of their own: reading an artefact's
manifest checks its options against them (``khc inspect``), without importing the builder and
scipy."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from khc.hierarchy.local import Rewards


def slip_delay_problem(value) -> str | None:
    """What is wrong with ``value`` as :attr:`Options.slip_delay` (``None``, the paper's, or
    a number of steps at least 0), in words, or ``None``."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not 0.0 <= value < float("inf"):
        return f"the slip delay is a number of steps, at least 0, or 'paper', not {value!r}"
    return None


def start_spread_problem(value) -> str | None:
    """What is wrong with ``value`` as :attr:`Options.start_spread` (a share, at least 0 and
    below 1), in words, or ``None``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not 0.0 <= value < 1.0:
        return f"the start spread is a share, at least 0 and below 1, not {value!r}"
    return None


@dataclass(frozen=True, slots=True)
class Options:
    """Compile options; every field is recorded in the artefact (docs/hierarchy.md)."""

    solver: str = "dense"
    time_limit: float = 2.0
    precision: float = 5.0
    belief_points: int | None = None
    max_iterations: int | None = None
    r_plus: float = 100.0
    r_minus: float = -100.0
    step_cost: float = -1.0
    discount: float = 0.95
    simulations: int = 100
    max_steps: int = 50
    seed: int = 0
    nonexec_penalty: bool = True
    absb_ng_reward: float = 0.0
    #: an abstract action's slip out of its local states (into ``extra``) is valued as an
    #: arrival this many steps late (docs/hierarchy.md, "A slip out is a late arrival");
    #: ``None``: the paper's eq:aa-t-6, a terminate there that ends the action in ``absb_ng``
    slip_delay: float | None = 6.0
    #: a request's local policies (HP's, FP's, TLP's final policy) treat an action that is not
    #: executable in a state as a wait at the step cost, not ``R-`` (docs/hierarchy.md,
    #: "Waiting where a move cannot be made"); abstract actions keep ``nonexec_penalty``
    nonexec_wait: bool = True
    #: the share of an abstract action's start belief, the one its solver plans from, spread
    #: over its area's cells outside the source and the target (docs/hierarchy.md, "The start
    #: an abstract action is solved from"); 0, the paper's: uniform over the source's children
    start_spread: float = 0.0

    def settings(self):
        """The solver settings of every local POMDP (abstract actions and local policies)."""
        from khc.solvers.result import Settings

        return Settings(time_limit=self.time_limit, precision=self.precision,
                        belief_points=self.belief_points, max_iterations=self.max_iterations,
                        seed=self.seed)

    def rewards(self) -> Rewards:
        from khc.hierarchy.local import Rewards

        return Rewards(self.r_plus, self.r_minus, self.step_cost, self.nonexec_penalty,
                       self.absb_ng_reward, self.slip_delay, self.nonexec_wait,
                       self.start_spread)

    def solve_key(self) -> dict:
        """What a solved-and-simulated abstract action depends on besides its local POMDP
        (the cache key and each simulation's random stream, :func:`khc.hierarchy.build.
        content_key`): every option but ``nonexec_wait``, which only a request's policies
        read, so that it leaves the abstract actions as they were; and ``start_spread``, which
        is in the local POMDP itself (its start belief, hashed with it), so that its default
        leaves them as they were before it existed."""
        d = asdict(self)
        del d["nonexec_wait"]
        del d["start_spread"]
        return d
