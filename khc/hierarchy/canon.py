"""A canonical labelling of an abstract action's local POMDP, so that abstract actions whose
local POMDPs are the same problem with their states, actions and observations numbered
differently are solved once (docs/hierarchy.md, "Isomorphic abstract actions").

The paper's worlds repeat one section shape many times, often turned or mirrored: the local
POMDP of "S1 to the section east of it" can be that of "S7 to the section north of it", with the
cells in another order and "north" where "east" was. Two local POMDPs are the same problem when
a relabelling of states, actions and observations maps one's ``T``, ``Z``, ``R``, start belief
and action step counts exactly onto the other's. The relabelling here is found by colour
refinement (1-dimensional Weisfeiler-Leman on the model's entries) with individualisation of
states where refinement alone leaves ties; the labelled model's bytes are then what the cache
key hashes.

Sound whatever the refinement finds: the key is a hash of the relabelled arrays themselves, so
two abstract actions share a solve only if their relabelled models are equal entry for entry,
and the shared policy and simulation counts are mapped back through each one's own relabelling
(exact: a relabelled solve is a solve of the same problem). A refinement that separates less
than it could (a hash collision, or a tie broken differently in two isomorphic models) only
costs a solve that could have been shared.

The relabelling keeps the blocks the rest of the hierarchy relies on: the children of ``s_i``
first, then the other non-special states, then ``extra``, ``absb_g``, ``absb_ng`` in place; the
level's actions, then ``terminate`` (and ``help``) last; the level's observations, then
``none`` and ``extra`` last.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from khc.hierarchy.local import LocalPOMDP
from khc.pomdp.model import POMDP, from_dense

#: Refinement rounds at most after each individualisation (colours stop splitting long before:
#: a round that splits no class ends refinement).
MAX_ROUNDS = 64

_U = np.uint64


def _mix(z: np.ndarray) -> np.ndarray:
    """One multiply-xorshift round of the splitmix64 finaliser, elementwise (wrapping uint64
    arithmetic): enough to spread colours, at half the cost of the full finaliser (a weak mix
    could only merge colour classes, which costs a shared solve, never a wrong one)."""
    z = z ^ (z >> _U(30))
    z *= _U(0xBF58476D1CE4E5B9)
    z ^= z >> _U(27)
    return z


def _bits(x: np.ndarray) -> np.ndarray:
    """Exact float64 values as uint64 (``+0.0`` for ``-0.0``, so equal values hash equal)."""
    return (np.asarray(x, dtype=np.float64) + 0.0).view(np.uint64)


@dataclass(frozen=True, slots=True)
class Relabelling:
    """Canonical position -> original index, for states, actions and observations."""

    states: np.ndarray
    actions: np.ndarray
    observations: np.ndarray

    @classmethod
    def identity(cls, m: POMDP) -> Relabelling:
        """``m``'s own numbering (a local POMDP keyed as numbered)."""
        return cls(np.arange(m.n_states), np.arange(m.n_actions), np.arange(m.n_observations))

    def model(self, m: POMDP) -> POMDP:
        """``m`` with its states, actions and observations in canonical order."""
        s, a, o = self.states, self.actions, self.observations
        T = m.stack("T")[np.ix_(a, s, s)]
        Z = m.stack("Z")[np.ix_(a, s, o)]
        R = m.stack("R")[np.ix_(a, s, s)]
        return from_dense(tuple(m.states[i] for i in s), tuple(m.actions[i] for i in a),
                          tuple(m.observations[i] for i in o), T, Z, R, m.discount,
                          np.asarray(m.start)[s], m.values, m.meta)

    def alphas_back(self, alphas: np.ndarray, actions: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """A canonical model's policy as a policy of the original model."""
        out = np.empty_like(alphas)
        out[:, self.states] = alphas
        return out, self.actions[np.asarray(actions, dtype=np.int64)]

    def states_back(self, values: np.ndarray) -> np.ndarray:
        """Per-state values of the canonical model's first ``len(values)`` states, in the
        original numbering (those states are a prefix in both: the blocks stay in place)."""
        n = len(values)
        out = np.zeros_like(values)
        out[self.states[:n]] = values
        return out


def _sums(idx: np.ndarray, h: np.ndarray, n: int) -> np.ndarray:
    """The wrapping sum of the hashes ``h`` by index ``idx`` (values in ``[0, n)``)."""
    out = np.zeros(n, dtype=np.uint64)
    np.add.at(out, idx, h)
    return out


#: Odd multipliers that tell the roles apart (an entry's action, source, target; a state's
#: outgoing, incoming, observation and reward-row entries; an action's).
_K = [_U(0x9E3779B97F4A7C15 + 2 * k) for k in range(14)]


def canonical(local: LocalPOMDP, steps: np.ndarray) -> Relabelling:
    """The canonical relabelling of ``local``'s model; ``steps[a]`` is local action ``a``'s
    mean number of concrete steps (part of what makes two actions the same)."""
    m = local.model
    T, Z, R = m.stack("T"), m.stack("Z"), m.stack("R")
    nA, nS, nO = T.shape[0], T.shape[1], Z.shape[2]
    n_inside, n_real_a, n_real_o = len(local.states), len(local.actions), nO - 2

    # blocks: a fixed colour per block, and every special state, action and observation alone
    s_block = np.zeros(nS, dtype=np.uint64)
    s_block[local.n_children:n_inside] = 1
    s_block[n_inside:] = np.arange(2, 2 + nS - n_inside, dtype=np.uint64)
    a_block = np.zeros(nA, dtype=np.uint64)
    a_block[n_real_a:] = np.arange(1, 1 + nA - n_real_a, dtype=np.uint64)
    o_block = np.zeros(nO, dtype=np.uint64)
    o_block[n_real_o:] = np.arange(1, 1 + nO - n_real_o, dtype=np.uint64)
    with np.errstate(over="ignore"):
        cs = _mix(s_block * _U(0x51) + _mix(_bits(m.start)))
        ca = _mix(a_block * _U(0x53) + _mix(_bits(np.asarray(steps)) + _U(1)))
        co = _mix(o_block * _U(0x55) + _U(2))

        # the transitions (with their rewards) are entries joining an action and two states;
        # a reward where T is 0 (most of R: the step cost, R- for the states to avoid) joins
        # only its action and source state, summed over the row whatever its target: taking
        # every (a, s, s') of a dense R as an entry made refinement cost |A| |S|^2 a round
        support = T != 0
        ta, ts, tt = np.nonzero(support)
        hv_t = _mix(_bits(T[ta, ts, tt]) + _mix(_bits(R[ta, ts, tt]) + _U(3)))
        off = _mix(_bits(R) + _U(5))
        off[support | (R == 0)] = 0
        ra, rs = np.nonzero(off.sum(axis=2))       # wrapping sums: order-free
        hv_r = off.sum(axis=2)[ra, rs]
        za, zs, zo = np.nonzero(Z)
        hv_z = _mix(_bits(Z[za, zs, zo]) + _U(4))
        by_state = np.concatenate([ts, tt, zs, rs])
        by_action = np.concatenate([ta, za, ra])

        def refine(cs, ca, co):
            # one round: every entry hashes its value with the colours of what it joins; a
            # state's new colour is its old one with the sums of its outgoing, incoming and
            # observation entries (each role its own multiplier), and so on for actions and
            # observations. Rounds stop once no colour class splits.
            count = -1
            for _ in range(MAX_ROUNDS):
                e = _mix(hv_t + ca[ta] * _K[0] + cs[ts] * _K[1] + cs[tt] * _K[2])
                f = _mix(hv_z + ca[za] * _K[3] + cs[zs] * _K[4] + co[zo] * _K[5])
                g = _mix(hv_r + ca[ra] * _K[0] + cs[rs] * _K[1])
                cs = _mix(cs * _K[6] + _sums(by_state, np.concatenate(
                    [e * _K[7], e * _K[8], f * _K[9], g * _K[12]]), nS))
                ca = _mix(ca * _K[6] + _sums(by_action, np.concatenate(
                    [e * _K[10], f * _K[11], g * _K[13]]), nA))
                co = _mix(co * _K[6] + _sums(zo, f, nO))
                new = len(np.unique(np.concatenate([cs, ca, co])))
                if new == count or new == nS + nA + nO:     # stable, or every colour alone
                    break
                count = new
            return cs, ca, co

        cs, ca, co = refine(cs, ca, co)
        # states tied after refinement: give the first of the smallest tied colour a colour of
        # its own and refine again, until every state has its own colour. Once they do, tied
        # actions (observations) have equal rows everywhere and their order does not matter.
        while True:
            u, counts = np.unique(cs, return_counts=True)
            if (counts == 1).all():
                break
            tied = u[np.flatnonzero(counts > 1)[0]]
            pick = int(np.flatnonzero(cs == tied)[0])
            cs = cs.copy()
            cs[pick] = _mix(cs[pick] + _U(0x9E3779B97F4A7C15))
            cs, ca, co = refine(cs, ca, co)
    return Relabelling(np.lexsort((cs, s_block)), np.lexsort((np.arange(nA), ca, a_block)),
                       np.lexsort((np.arange(nO), co, o_block)))
