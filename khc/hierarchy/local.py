"""One abstract action as a local POMDP (paper section 5.2.3, ``eq:def-states-aa`` … ``eq:aa-r-8``).

The abstract action ``a_ij`` goes from node ``s_i`` to its neighbour ``s_j`` of one SST level,
over the model of the level below (:class:`LevelModel`: the bottom POMDP, or the abstract
actions of the level below as estimated by simulation). Local indices are: the children of
``s_i`` (sorted), then the other states next to them (sorted), then ``extra``, ``absb_g`` and
``absb_ng``; actions are the level's actions that move some local state to another, then
``terminate``; observations are those the local states can give, then ``none`` and ``extra``.

Decisions the paper leaves open (docs/hierarchy.md has the reasons):

* ``A_ij`` holds the actions that move some local state to a *different* local state (a
  self-loop alone does not count; otherwise every abstract action of the level below would
  qualify through ``eq:T-not-s0``);
* ``eq:aa-r-3`` (entering a state outside ``C(s_i) ∪ C(s_j)``) applies to the non-special
  states; the absorbing states are entered only by ``terminate``, which ``eq:aa-r-1-2`` rewards;
* ``terminate`` from ``absb_ng`` has reward 0: once there, nothing more can be won or lost;
* a bottom action that is not executable in a state (the weighing stage's marking) costs ``R-``
  there in an abstract action, unless ``nonexec_penalty`` is off; in a request's local policy
  it is a wait at the step cost, unless ``nonexec_wait`` is off (docs/hierarchy.md, "Waiting
  where a move cannot be made").
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from khc.pomdp.model import POMDP, with_stacks

EXTRA, ABSB_G, ABSB_NG = "extra", "absb_g", "absb_ng"
TERMINATE = "terminate"
HELP = "help"
NONE = "none"


@dataclass(frozen=True, eq=False, slots=True)
class LevelModel:
    """The POMDP of one SST level, as the level above uses it.

    ``T[a]`` is ``|S| x |S|`` and ``Z[a]`` ``|S| x |O|`` (csr), as in :mod:`khc.pomdp.model`.
    ``source[a]`` is the node an abstract action starts from (``-1`` for a concrete action);
    ``steps[a]`` the mean number of concrete steps it takes (1 for a concrete action).

    An abstract level (:meth:`abstract`) holds only ``outcomes``, each abstract action's row
    from its source (``eq:sim-prob``): everywhere else it is the identity (``eq:T-not-s0``) and
    it observes the node reached (``eq:O-aa``). Its ``T`` and ``Z`` are built one matrix at a
    time when asked for, and :meth:`gather` reads rows without building them: the level's
    matrices stacked would take ``|A| |S|`` entries (23 million at 10,000 cells, 600 million
    at 200,000), where ``outcomes`` takes a few per action.
    """

    states: tuple[str, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    T: Sequence[sp.csr_array]
    Z: Sequence[sp.csr_array]
    nonexec: np.ndarray | None
    source: np.ndarray
    steps: np.ndarray
    #: an abstract level's rows from each action's source (``|A| x |S|`` csr), else ``None``
    outcomes: sp.csr_array | None = None
    #: ``T`` and ``Z`` stacked into one csr each (row ``a * |S| + s``), built on first use
    _stacks: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @classmethod
    def abstract(cls, names: tuple[str, ...], actions: tuple[str, ...], source: np.ndarray,
                 outcomes: sp.csr_array, steps: np.ndarray) -> LevelModel:
        """The level whose actions are abstract actions from ``source[a]`` with the rows
        ``outcomes[a]`` there (the level's own nodes are its observations)."""
        source = np.asarray(source, dtype=np.int64)
        outcomes = sp.csr_array(outcomes)
        return cls(names, actions, names, _AbstractT(source, outcomes),
                   _Identities(len(actions), len(names)), None, source,
                   np.asarray(steps, dtype=np.float64), outcomes)

    def stacked(self, which: str) -> sp.csr_array:
        """``T`` (``which="T"``) or ``Z`` as one ``(|A| |S|) x n`` csr: every action's rows
        in one gather."""
        got = self._stacks.get(which)
        if got is None:
            mats = self.T if which == "T" else self.Z
            width = len(self.states) if which == "T" else len(self.observations)
            # a level without actions (a single node with no neighbours: one building) has
            # no rows to stack
            got = sp.csr_array(sp.vstack([sp.csr_array(m) for m in mats], format="csr")) \
                if len(mats) else sp.csr_array((0, width))
            self._stacks[which] = got
        return got

    def gather(self, which: str, actions: np.ndarray, states: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The entries of ``T[a][s]`` (``which="T"``) or ``Z[a][s]`` for every ``a`` in
        ``actions`` and ``s`` in ``states``, as (row ``k * len(states) + i``, column, value)
        arrays sorted by row, each row's entries in column order (:func:`_rows`'s answer on
        :meth:`stacked`, without stacking an abstract level)."""
        actions = np.asarray(actions, dtype=np.int64)
        states = np.asarray(states, dtype=np.int64)
        if self.outcomes is None:
            return _rows(self.stacked(which),
                         (actions[:, None] * len(self.states) + states[None, :]).ravel())
        n = len(states)
        k, i = np.divmod(np.arange(len(actions) * n), n)
        cols = states[i]
        own = (cols == self.source[actions[k]]) if which == "T" else np.zeros(len(k), bool)
        rest = np.flatnonzero(~own)                # the identity: the node stays (is seen)
        at = np.flatnonzero(own)
        lr, c, v = _rows(self.outcomes, actions[k[at]])
        r = np.concatenate([rest, at[lr]])
        order = np.argsort(r, kind="stable")       # each source row keeps its column order
        return (r[order], np.concatenate([cols[rest], c])[order],
                np.concatenate([np.ones(len(rest)), v])[order])


class _Matrices(Sequence):
    """A level's per-action matrices, each built when asked for (:meth:`_build`)."""

    def __getitem__(self, a):
        if isinstance(a, slice):
            return [self[x] for x in range(*a.indices(len(self)))]
        return self._build(range(len(self))[a])

    def _build(self, a: int) -> sp.csr_array:
        raise NotImplementedError


class _AbstractT(_Matrices):
    """An abstract level's ``T``: action ``a``'s matrix, the identity but for its source's row
    (:meth:`LevelModel.abstract`)."""

    def __init__(self, source: np.ndarray, outcomes: sp.csr_array) -> None:
        self.source, self.outcomes = source, outcomes

    def __len__(self) -> int:
        return len(self.source)

    def _build(self, a: int) -> sp.csr_array:
        n, s = self.outcomes.shape[1], int(self.source[a])
        lo, hi = self.outcomes.indptr[a], self.outcomes.indptr[a + 1]
        cols, vals = self.outcomes.indices[lo:hi], self.outcomes.data[lo:hi]
        indptr = np.concatenate([np.arange(s + 1), s + len(cols) + np.arange(n - s)])
        indices = np.concatenate([np.arange(s), cols, np.arange(s + 1, n)])
        data = np.concatenate([np.ones(s), vals, np.ones(n - s - 1)])
        return sp.csr_array((data, indices.astype(np.int32), indptr.astype(np.int32)),
                            shape=(n, n))


class _Identities(_Matrices):
    """``count`` identity matrices of side ``n`` (an abstract level's ``Z``)."""

    def __init__(self, count: int, n: int) -> None:
        self.count, self.n = count, n

    def __len__(self) -> int:
        return self.count

    def _build(self, a: int) -> sp.csr_array:
        return sp.identity(self.n, format="csr")


@dataclass(frozen=True, slots=True)
class Rewards:
    plus: float = 100.0
    minus: float = -100.0
    step: float = -1.0
    nonexec_penalty: bool = True
    #: reward of every step in ``absb_ng`` (0: a neutral sink; R- makes a wrong ``terminate``
    #: cost as much, discounted, as a right one gains in ``absb_g``)
    absb_ng: float = 0.0
    #: an abstract action's ``terminate`` from ``extra`` leads to ``absb_g`` and is worth an
    #: arrival this many steps late (:func:`slip_reward`); ``None``: eq:aa-t-6 (``absb_ng``)
    slip_delay: float | None = None
    #: in a request's local policies a non-executable concrete action is a wait, at the step
    #: cost, whatever ``nonexec_penalty`` (:func:`punished_rows`)
    nonexec_wait: bool = False
    #: the share of an abstract action's start belief (the one its solver plans from) spread
    #: uniformly over its area's cells outside the source and the target
    #: (:func:`spread_start`); 0: uniform over the source's children, as the paper's
    start_spread: float = 0.0


@dataclass(frozen=True, eq=False, slots=True)
class LocalPOMDP:
    model: POMDP
    #: level indices of the non-special local states (children of s_i first)
    states: np.ndarray
    n_children: int
    #: level indices of the local actions (terminate excluded)
    actions: np.ndarray
    #: level indices of the local observations (none and extra excluded)
    observations: np.ndarray
    #: local indices of the goal states (children of s_j)
    goal: np.ndarray

    @property
    def extra(self) -> int:
        return len(self.states)

    @property
    def terminate(self) -> int:
        return len(self.actions)

    @property
    def help(self) -> int | None:
        """The local index of ``help`` (local policies below level 1 only)."""
        return len(self.actions) + 1 if self.model.n_actions > len(self.actions) + 1 else None


def build_local(level: LevelModel, children_i: np.ndarray, children_j: set[int],
                neighbours: tuple[np.ndarray, ...], rewards: Rewards, discount: float,
                names: tuple[str, str], *, local_policy: bool = False,
                with_help: bool = False) -> LocalPOMDP:
    """The local POMDP of the abstract action from the node with ``children_i`` to the node
    with ``children_j`` (both as indices of ``level``'s states).

    With ``local_policy`` it is instead the local policy of a task request (paper Algorithm 2):
    ``children_i`` are the goal's siblings (the goal among them), ``children_j`` the goal alone;
    ``terminate`` is rewarded from the goal only (``eq:help-R-mod-1``), and ``with_help`` adds
    the ``help`` action that leaves ``extra`` (``eq:help-T-add-1`` … ``eq:help-R-add-2``).
    """
    return local_skeleton(level, children_i, neighbours, discount, with_help=with_help
                          ).with_goal(children_j, rewards, names, local_policy=local_policy)


@dataclass(frozen=True, eq=False, slots=True)
class LocalSkeleton:
    """The part of a local POMDP over ``children_i`` that no goal changes: its states, actions
    and observations, ``Z``, and ``T`` but for where ``terminate`` leads from the non-special
    states (:func:`local_skeleton`). Every abstract action from one node, and every local
    policy of one sibling group, shares it; :meth:`with_goal` completes it."""

    level: LevelModel
    states: np.ndarray
    n_children: int
    acts: list[int]
    obs: np.ndarray
    local_pos: np.ndarray
    T: np.ndarray
    Z: np.ndarray
    discount: float
    with_help: bool
    names: tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]
    #: built on first use: under ("R", rewards) the rewards of a request's local policies but
    #: for ``terminate`` from the non-special states and ``extra`` (:meth:`with_goal`); under
    #: "shared" what every model of the skeleton shares (:meth:`_shared`)
    _memo: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def helper(self) -> int | None:
        """The index of the ``help`` action (after ``terminate``), or ``None`` without it."""
        return len(self.acts) + 1 if self.with_help else None

    def with_goal(self, children_j: set[int], rewards: Rewards, names: tuple[str, str], *,
                  local_policy: bool = False) -> LocalPOMDP:
        """The local POMDP whose goal states are ``children_j`` (level indices): the abstract
        action's, or with ``local_policy`` a request's local policy (:func:`build_local`)."""
        states, level = self.states, self.level
        n = len(states)
        nA, nS = self.T.shape[0], self.T.shape[1]
        term = len(self.acts)
        goal = self.goal_at(children_j)                     # their local indices
        is_goal = np.zeros(nS, dtype=bool)
        is_goal[goal] = True
        T = self.T.copy()
        T[term, np.arange(n), np.where(is_goal[:n], n + 1, n + 2)] = 1.0  # eq:aa-t-5, eq:aa-t-6
        helper = self.helper
        abstract = not local_policy and helper is None      # an abstract action's (or a leg's)
        # an abstract action's slip out of its area is a late arrival (docs/hierarchy.md)
        late = abstract and rewards.slip_delay is not None
        if late:
            T[term, n, :] = 0.0
            T[term, n, n + 1] = 1.0
        if local_policy and not is_goal[self.n_children:].any():
            # a request's goal is among the children: only terminate's rewards depend on it
            # (eq:help-R-mod-1), the rest is the same for every goal of the sibling group
            R = self._request_rewards(rewards).copy()
            R[term, :n + 1, :] = terminate_rewards(is_goal[:n + 1], rewards)[:, None]
        else:
            R = _rewards(level, self.acts, states, self.local_pos, self.n_children, is_goal,
                         rewards, nA, nS, local_policy, helper)
        if late:
            R[term, n, :] = slip_reward(rewards, self.discount)
        shared = self._shared()
        start = shared["start"]
        if abstract and rewards.start_spread:
            start = spread_start(start, self.n_children, n, goal, rewards.start_spread)
        model = with_stacks(POMDP(*self.names, tuple(T), shared["Z"], tuple(R), self.discount,
                                  start, "reward", None,
                                  {"abstract_action": f"{names[0]} -> {names[1]}"}),
                            T=T, Z=self.Z, R=R)
        return LocalPOMDP(model, states, self.n_children, shared["actions"], self.obs, goal)

    def inputs_digest(self) -> bytes:
        """A digest of everything but the goal that :meth:`with_goal` builds an abstract
        action's local POMDP from: its ``T`` and ``Z``, its blocks, and what its rewards read
        of the level (which local state each action starts from, where a concrete action is
        not executable, the actions' step counts). Two skeletons with equal digests give equal
        local POMDPs for goals at the same local states (the build then builds one of them)."""
        got = self._memo.get("digest")
        if got is None:
            import hashlib

            level, acts = self.level, np.asarray(self.acts, dtype=np.int64)
            src = level.source[acts]
            src_local = np.where(src >= 0, self.local_pos[np.maximum(src, 0)], -2)
            h = hashlib.sha256(b"khc-skeleton/1\n")
            h.update(np.asarray([self.n_children, len(self.states), int(self.with_help)],
                                dtype=np.int64).tobytes())
            h.update(np.asarray([self.discount], dtype=np.float64).tobytes())
            h.update(np.ascontiguousarray(level.steps[acts], dtype=np.float64).tobytes())
            h.update(np.ascontiguousarray(src_local, dtype=np.int64).tobytes())
            if level.nonexec is None:
                h.update(b"executable everywhere")
            else:
                h.update(np.ascontiguousarray(level.nonexec[acts][:, self.states],
                                              dtype=np.bool_).tobytes())
            for a in (self.T, self.Z):
                h.update(np.asarray(a.shape, dtype=np.int64).tobytes())
                h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
            got = self._memo["digest"] = h.digest()
        return got

    def goal_at(self, children_j) -> np.ndarray:
        """The local indices of the goal states ``children_j`` (level indices) that are local
        states (what :meth:`with_goal` makes the goal)."""
        at = self.local_pos[np.fromiter(children_j, dtype=np.int64, count=len(children_j))]
        return np.sort(at[at >= 0])

    def prepare_requests(self, rewards: Rewards) -> None:
        """Build now what every request's local policy over this skeleton shares, whatever
        its goal (the rewards but for ``terminate``'s, ``Z``, the start belief), so that a
        request builds only its goal's part (a planner's initialisation)."""
        self._request_rewards(rewards)
        self._shared()

    def _request_rewards(self, rewards: Rewards) -> np.ndarray:
        """A request's rewards but for ``terminate`` from the non-special states and
        ``extra`` (:meth:`with_goal` sets those), built once per ``rewards``."""
        base = self._memo.get(("R", rewards))
        if base is None:
            nA, nS = self.T.shape[0], self.T.shape[1]
            base = self._memo[("R", rewards)] = _rewards(
                self.level, self.acts, self.states, self.local_pos, self.n_children,
                np.zeros(nS, dtype=bool), rewards, nA, nS, True,
                self.helper)
        return base

    def _shared(self) -> dict:
        """What every model of this skeleton holds the same (read-only): Z's matrices, the
        start belief (uniform over the children), the level indices of the actions."""
        got = self._memo.get("shared")
        if got is None:
            start = np.zeros(self.T.shape[1])
            start[:self.n_children] = 1.0 / self.n_children
            acts = np.asarray(self.acts, dtype=np.int64)
            for a in (start, acts, self.Z):
                a.setflags(write=False)
            got = self._memo["shared"] = {"Z": tuple(self.Z), "start": start,
                                          "actions": acts}
        return got


def local_nodes(children_i, neighbours: tuple[np.ndarray, ...]) -> tuple[set[int], set[int]]:
    """The level nodes of a local POMDP over ``children_i``: those children, and they with
    every neighbour of one of them (its non-special states, :func:`local_skeleton`)."""
    inside = {int(c) for c in children_i}
    return inside, inside | {int(n) for c in inside for n in neighbours[c]}


def local_skeleton(level: LevelModel, children_i: np.ndarray,
                   neighbours: tuple[np.ndarray, ...], discount: float, *,
                   with_help: bool = False) -> LocalSkeleton:
    """What every local POMDP over ``children_i`` shares, whatever its goal
    (:class:`LocalSkeleton`)."""
    inside_children = np.sort(np.asarray(children_i, dtype=np.int64))
    child_set, around = local_nodes(inside_children, neighbours)
    periph = sorted(around - child_set)
    states = np.concatenate([inside_children, np.asarray(periph, dtype=np.int64)])
    n = len(states)
    nS = n + 3
    x_extra, x_g, x_ng = n, n + 1, n + 2

    # eq:def-actions-aa: actions that move a local state to another local state. An abstract
    # action of the level changes only its source node, so only those starting at a local
    # state can (the others are the identity there, eq:T-not-s0).
    local_pos = np.full(len(level.states), -1, dtype=np.int64)
    local_pos[states] = np.arange(n)
    src = level.source
    candidates = np.arange(len(level.actions)) if (src < 0).all() else \
        np.flatnonzero((src >= 0) & (local_pos[np.maximum(src, 0)] >= 0))
    # every candidate's rows of the local states in one gather: local row k * n + i
    r, c, v = level.gather("T", candidates, states)
    k_of, i_of = np.divmod(r, n)
    inside = local_pos[c]
    keep = inside >= 0
    moves = np.bincount(k_of[keep & (inside != i_of) & (v > 0)], minlength=len(candidates))
    chosen = np.flatnonzero(moves > 0)
    acts: list[int] = [int(a) for a in candidates[chosen]]
    slot = np.full(len(candidates), -1, dtype=np.int64)
    slot[chosen] = np.arange(len(chosen))
    nA = len(acts) + 1 + int(with_help)
    term = len(acts)
    helper = term + 1 if with_help else None
    T = np.zeros((nA, nS, nS))
    sel = slot[k_of] >= 0                # the rows of the chosen actions
    inner = sel & keep                   # ... that stay among the local states
    np.add.at(T, (slot[k_of[inner]], i_of[inner], inside[inner]), v[inner])  # Phi^{d+1} inside
    total = np.zeros((nA, n))
    np.add.at(total, (slot[k_of[sel]], i_of[sel]), v[sel])

    # eq:def-observations-aa: what the local states can give under those actions
    if acts:
        zr, zc, zv = level.gather("Z", np.asarray(acts), states)
        pos = zv > 0
        zk, zi = np.divmod(zr[pos], n)
        zc, zv = zc[pos], zv[pos]
        obs = np.unique(zc)
    else:
        zk = zi = zc = zv = obs = np.zeros(0, dtype=np.int64)
    nO = len(obs) + 2
    o_none, o_extra = nO - 2, nO - 1
    obs_pos = np.full(len(level.observations), -1, dtype=np.int64)
    obs_pos[obs] = np.arange(len(obs))

    Z = np.zeros((nA, nS, nO))
    if acts:
        m = len(acts)
        T[:m, :n, x_extra] = np.clip(total[:m] - T[:m, :n, :n].sum(axis=2), 0.0, None)
        T[:m, x_extra, x_extra] = 1.0                          # eq:aa-t-2, eq:aa-t-3
        T[:m, x_g, x_g] = T[:m, x_ng, x_ng] = 1.0              # eq:aa-t-4
        np.add.at(Z, (zk, zi, obs_pos[zc]), zv)                # eq:aa-o-1
        Z[:m, x_g, o_none] = Z[:m, x_ng, o_none] = 1.0         # eq:aa-o-3
        Z[:m, x_extra, o_extra] = 1.0                          # eq:aa-o-4
    # terminate: eq:aa-t-4, eq:aa-o-2; from extra eq:aa-t-6 (no goal is there), or with help
    # eq:help-T-mod-1 (it stays); from the other states LocalSkeleton.with_goal (eq:aa-t-5)
    T[term, x_g, x_g] = T[term, x_ng, x_ng] = 1.0
    T[term, x_extra, x_extra if with_help else x_ng] = 1.0
    if with_help:
        T[helper, :, x_ng] = 1.0                               # eq:help-T-add-1
        T[helper, x_g, :] = 0.0
        T[helper, x_g, x_g] = 1.0                              # eq:help-T-add-2
        Z[helper, :, o_none] = 1.0                             # eq:help-O-add
    Z[term, :, o_none] = 1.0

    local_names = tuple(level.states[s] for s in states) + (EXTRA, ABSB_G, ABSB_NG)
    action_names = tuple(level.actions[a] for a in acts) + (TERMINATE,) + \
        ((HELP,) if with_help else ())
    obs_names = tuple(level.observations[o] for o in obs) + (NONE, EXTRA)
    return LocalSkeleton(level, states, len(inside_children), acts, obs, local_pos, T, Z,
                         float(discount), with_help, (local_names, action_names, obs_names))


def _rows(m, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The entries of ``rows`` of a csr matrix as (local row, column, value) arrays — one
    vectorised gather instead of scipy's fancy indexing."""
    m = m if isinstance(m, sp.csr_array) else sp.csr_array(m)
    starts, ends = m.indptr[rows], m.indptr[np.asarray(rows) + 1]
    counts = ends - starts
    total = int(counts.sum())
    offsets = np.repeat(starts - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
    idx = offsets + np.arange(total)
    local_rows = np.repeat(np.arange(len(rows)), counts)
    return local_rows, m.indices[idx].astype(np.int64), m.data[idx]


def spread_start(start: np.ndarray, n_children: int, n: int, goal: np.ndarray,
                 share: float) -> np.ndarray:
    """An abstract action's start belief with ``share`` of it spread uniformly over its
    area's other cells: the non-special local states that are neither the source's children
    nor the goal's (docs/hierarchy.md, "The start an abstract action is solved from"). An area
    without such cells keeps ``start``."""
    other = np.zeros(len(start))
    other[n_children:n] = 1.0
    other[goal] = 0.0
    if not other.any():
        return start
    out = (1.0 - share) * start + share * other / other.sum()
    out.setflags(write=False)
    return out


def slip_reward(rw: Rewards, discount: float) -> float:
    """The reward of an abstract action's ``terminate`` from ``extra`` when a slip out of its
    area is a late arrival (``rw.slip_delay`` = d steps): it leads to ``absb_g``, worth
    ``V_g = R+ / (1 - gamma)`` (``terminate`` there earns R+ at every step, eq:aa-r-6), and
    this reward makes it worth ``gamma^d V_g``, an arrival d steps late: ``(gamma^d - gamma)
    V_g``. d = 0 would make leaving the area in any direction as good as arriving."""
    v_goal = rw.plus / (1.0 - discount)
    return float((discount ** rw.slip_delay - discount) * v_goal)


def terminate_rewards(is_goal: np.ndarray, rw: Rewards) -> np.ndarray:
    """A request's ``terminate`` from each state (``eq:help-R-mod-1``): ``R+`` at the goal,
    ``R-`` anywhere else (``extra`` included). Its local policies and the episodes of
    :mod:`khc.gym` (where ``terminate`` is the agent's declaration of arrival) share it."""
    return np.where(is_goal, rw.plus, rw.minus)


def punished_rows(level: LevelModel, a: np.ndarray, states: np.ndarray, local_pos: np.ndarray,
                  nS: int, rw: Rewards, request: bool = False) -> np.ndarray:
    """``(len(a), nS)``: where taking level action ``a[k]`` in local state ``s`` costs ``R-``
    whatever follows, in place of the step cost (``eq:aa-r-7``). An abstract action (one
    with a source node, ``eq:aa-r-8``) is punished in every row but its source's own; a
    concrete one where it cannot be executed (with ``nonexec_penalty``), unless ``request``
    (a request's local policy) with ``nonexec_wait``: there it leaves the state as it is at
    the step cost, a wait (docs/hierarchy.md, "Waiting where a move cannot be made"). The
    local POMDPs' rewards (:func:`_rewards`) and the task rewards of :mod:`khc.gym` (a
    request at the bottom level, every state local) both read it."""
    n = len(states)
    bad = np.zeros((len(a), nS), dtype=bool)
    src = level.source[a]
    has_src = src >= 0
    bad[has_src] = True
    src_local = np.where(has_src, local_pos[np.maximum(src, 0)], -1)
    own = np.flatnonzero(src_local >= 0)
    bad[own, src_local[own]] = False
    if rw.nonexec_penalty and not (request and rw.nonexec_wait) and level.nonexec is not None:
        free = np.flatnonzero(~has_src)
        bad[free, :n] = level.nonexec[a[free]][:, states]
    return bad


def _rewards(level: LevelModel, acts: list[int], states: np.ndarray, local_pos: np.ndarray,
             n_children: int, is_goal: np.ndarray, rw: Rewards, nA: int, nS: int,
             local_policy: bool = False, helper: int | None = None) -> np.ndarray:
    """``R (A, S, S)`` of the local POMDP; ``local_pos[s]`` is level state ``s``'s local index
    (-1 outside)."""
    n = len(states)
    x_extra, x_g = n, n + 1
    term = len(acts)
    R = np.zeros((nA, nS, nS))
    in_children = np.zeros(nS, dtype=bool)
    in_children[:n_children] = True
    # non-special states outside C(s_i) and C(s_j): entering them is punished (eq:aa-r-3)
    avoid = np.zeros(nS, dtype=bool)
    avoid[:n] = ~(in_children[:n] | is_goal[:n])
    m = len(acts)
    if m:
        a = np.asarray(acts, dtype=np.int64)
        Rm = R[:m]
        Rm[:] = rw.step                                                  # eq:aa-r-7
        Rm[punished_rows(level, a, states, local_pos, nS, rw, local_policy)] = rw.minus
        Rm[:, :, avoid] = rw.minus                                       # eq:aa-r-3
        Rm[:, :, x_extra] = rw.minus                                     # eq:aa-r-4
        Rm[:, x_extra, :] = rw.minus                                     # eq:aa-r-5
    if local_policy:                                                      # eq:help-R-mod-1
        R[term, :n + 1, :] = terminate_rewards(is_goal[:n + 1], rw)[:, None]
    else:                                                                 # eq:aa-r-1-2
        R[term, :n + 1, :] = np.where(in_children[:n + 1], rw.minus, rw.plus)[:, None]
    R[term, x_g, :] = rw.plus                                             # eq:aa-r-6
    if rw.absb_ng:
        R[:, n + 2, :] = rw.absb_ng
    if helper is not None:                                                # eq:help-R-add-1
        R[helper, :, :] = rw.minus
        R[helper, x_extra, :] = rw.plus
        R[term, x_extra, :] = rw.minus                                    # eq:help-R-add-2
    return R
