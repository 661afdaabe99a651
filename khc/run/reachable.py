"""Can a request's start reach its goal? Checked before planning, from the bottom POMDP alone.

One breadth-first search from the goal over the reversed graph of possible transitions
(:mod:`khc.pomdp.reach`) gives the states from which some sequence of actions may
reach it; no policy is solved. A known start outside them is refused
(:class:`khc.errors.UnreachableGoal`: ``khc run`` exits 1 before acting, docs/run.md); a start
belief with only part of its mass there is allowed, with a warning (the robot may be in the
part that can reach the goal; if it is not, the run ends at its step bound).

>>> # reach = request_reach(h.bottom.model, goal=11, start=0)   # raises if C1 cannot reach C12
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from khc.errors import UnreachableGoal
from khc.pomdp.model import POMDP
from khc.pomdp.reach import parts, reaches, transition_graph

#: States named in a message.
SHOWN = 3


@dataclass(frozen=True, slots=True)
class Reach:
    """What a request's start can reach: ``able[s]`` is whether state ``s`` can reach the goal;
    ``share`` the start belief's mass on those states (1 for a known start that can)."""

    able: np.ndarray
    share: float
    #: one line for the user when only part of the belief can reach the goal, else ``None``
    warning: str | None


def request_reach(model: POMDP, goal: int, *, start: int | None = None,
                  belief: np.ndarray | None = None) -> Reach:
    """Check a request (``goal``, a known ``start`` state or a ``belief`` over the states).

    Raises :class:`UnreachableGoal` when the start, or every state the belief holds, cannot
    reach the goal. With neither ``start`` nor ``belief``, at least one other state must reach
    it (a start is drawn among those)."""
    able = reaches(transition_graph(model.T, reverse=True), goal)
    names = model.states
    see = "; see khc lint"
    if start is not None and not able[start]:
        raise UnreachableGoal(f"goal {names[goal]} cannot be reached from {names[start]}: "
                              + _why(model, start, goal) + see)
    if belief is not None:
        b = np.asarray(belief, dtype=np.float64)
        if b.shape != (model.n_states,) or not np.isfinite(b).all() or (b < 0).any() \
                or b.sum() <= 0:
            return Reach(able, 1.0, None)  # not a belief: the policy refuses it (UsageError)
        held = b > 0
        share = float(b[able].sum() / b.sum())
        if start is None and not (held & able).any():
            shown = ", ".join(names[s] for s in np.flatnonzero(held)[:SHOWN])
            raise UnreachableGoal(f"goal {names[goal]} cannot be reached from any state the "
                                  f"start belief holds ({shown}{_more(held.sum())}){see}")
        unable = np.flatnonzero(held & ~able)
        if len(unable):
            shown = ", ".join(names[s] for s in unable[:SHOWN])
            return Reach(able, share, f"goal {names[goal]} can be reached from only "
                         f"{share:.0%} of the start belief: {len(unable)} of its "
                         f"{int(held.sum())} states cannot reach it ({shown}"
                         f"{_more(len(unable))}){see}")
        return Reach(able, share, None)
    if start is None and able.sum() <= 1 and model.n_states > 1:
        raise UnreachableGoal(f"goal {names[goal]} cannot be reached from any other state: "
                              f"no action leads to it{see}")
    return Reach(able, 1.0, None)


def _why(model: POMDP, start: int, goal: int) -> str:
    found = parts(transition_graph(model.T))
    if found.group[start] != found.group[goal]:
        sizes = np.bincount(found.group)
        return (f"they lie in different parts of the world ({sizes[found.group[start]]} and "
                f"{sizes[found.group[goal]]} states) with no transition between them")
    return (f"no sequence of actions leads from its part of the world "
            f"({found.sizes[found.label[start]]} states) to the goal's "
            f"({found.sizes[found.label[goal]]} states): the transitions between parts go one "
            "way only")


def _more(n: int) -> str:
    return ", ..." if n > SHOWN else ""


def warn_unreachable(model: POMDP, goal: int, *, start: int | None = None,
                     belief: np.ndarray | None = None) -> Reach:
    """:func:`request_reach` for the Python API: its warning as a ``UserWarning`` (the caller's
    line), its refusal as the same :class:`UnreachableGoal`."""
    reach = request_reach(model, goal, start=start, belief=belief)
    if reach.warning:
        warnings.warn(reach.warning, UserWarning, stacklevel=3)
    return reach
