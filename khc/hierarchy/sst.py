"""The state space tree (paper section 5.2.1) and neighbour states (5.2.2).

Levels are numbered from the top: level 0 is the root, level ``depth`` the bottom POMDP's
states. A node is an n-tuple of values; its parent replaces the hierarchy variable's value by
its parent value (``eq:parent_rel``), the other variables ride along. When the hierarchy has
several top values (or other variables make several top tuples), a virtual root joins them.

Two bottom states are neighbours when an action moves one to the other with a positive
probability (in either direction); two nodes of a higher level are neighbours when they have
neighbouring children with different parents.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from khc.errors import KhcError
from khc.hierarchy.split import split_hierarchy
from khc.weigh import Bottom

ROOT = "root"


@dataclass(frozen=True, eq=False, slots=True)
class Level:
    depth: int
    names: tuple[str, ...]
    #: index of each node's parent in the level above (-1 for the root)
    parent: np.ndarray
    #: ``neighbours[i]``: sorted indices of node i's neighbours at this level
    neighbours: tuple[np.ndarray, ...]
    #: :meth:`children_of` by the level below's depth, computed on first use
    _children: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def size(self) -> int:
        return len(self.names)

    def children_of(self, below: "Level") -> tuple[np.ndarray, ...]:
        """``children_of(below)[i]``: the sorted indices of node i's children in ``below``
        (every task request asks for them: computed once per level pair)."""
        got = self._children.get(below.depth)
        if got is None or got[0] is not below:
            order = np.argsort(below.parent, kind="stable")
            counts = np.bincount(below.parent, minlength=self.size)
            got = (below, tuple(np.split(order, np.cumsum(counts)[:-1])))
            self._children[below.depth] = got
        return got[1]


@dataclass(frozen=True, eq=False, slots=True)
class SST:
    """``levels[0]`` is the root level, ``levels[-1]`` the bottom POMDP's states."""

    levels: tuple[Level, ...]
    variable: str

    @property
    def depth(self) -> int:
        return len(self.levels) - 1

    def ancestor_map(self, level: int) -> np.ndarray:
        """For every bottom state, the index of its node at ``level``."""
        out = np.arange(self.levels[-1].size)
        for d in range(self.depth, level, -1):
            out = self.levels[d].parent[out]
        return out

    def ancestors(self, state: int) -> list[int]:
        """Node indices from the bottom state up to the root, one per level (bottom first)."""
        out = [state]
        for d in range(self.depth, 0, -1):
            out.append(int(self.levels[d].parent[out[-1]]))
        return out


class HierarchyError(KhcError):
    """The KB's hierarchy cannot make a tree over the bottom POMDP's states."""


def build_sst(bottom: Bottom, variable: str, parent_of: dict) -> SST:
    """Build the SST of ``bottom`` from the hierarchy pairs (child value → parent value).

    A node whose states cannot all reach each other without leaving it is first replaced by
    its parts, ``S2#1``, ``S2#2``, ``A4-box#1`` … (:mod:`khc.hierarchy.split`;
    docs/hierarchy.md, "Split nodes"); a hierarchy without such a node gives the SST of its
    pairs as they are."""
    values = bottom.values[variable]
    # depth of the tree: ancestors of the first value (the checker made it balanced)
    chain = [values[0]]
    while chain[-1] in parent_of:
        chain.append(parent_of[chain[-1]])
        if len(chain) > 64:
            raise HierarchyError("the hierarchy has a cycle or is deeper than 64 levels")
    if len(chain) == 1:
        raise HierarchyError(f"no value of '{variable}' has a parent: the hierarchy is flat")
    try:
        keys = split_hierarchy(bottom, variable, parent_of).keys
    except KeyError as exc:
        raise HierarchyError(f"value '{exc.args[0]}' has no parent") from None
    # nodes per level, top first; the bottom level is the states
    keys_per_level = [*keys[::-1], None]
    levels: list[Level] = []
    # level index per state, for each level (bottom: identity)
    index_per_level = []
    for d, level_keys in enumerate(keys_per_level):
        if level_keys is None:
            names = tuple(bottom.model.states)
            idx = np.arange(len(names))
        else:
            uniq: dict[str, int] = {}
            idx = np.empty(len(level_keys), dtype=np.int64)
            for s, k in enumerate(level_keys):
                idx[s] = uniq.setdefault(k, len(uniq))
            names = tuple(uniq)
        index_per_level.append((names, idx))
    # the root is always virtual: it joins the top values (one or several)
    levels.append(Level(0, (ROOT,), np.array([-1]), (np.zeros(0, dtype=np.int64),)))
    for d, (names, idx) in enumerate(index_per_level, start=1):
        if d == 1:
            parent = np.zeros(len(names), dtype=np.int64)
        else:
            above_idx = index_per_level[d - 2][1]
            parent = np.full(len(names), -1, dtype=np.int64)
            parent[idx] = above_idx
        levels.append(Level(d, names, parent, ()))
    # neighbours: bottom from transition support, then upwards
    n_states = bottom.model.n_states
    support = sp.csr_array((n_states, n_states))
    for t in bottom.model.T:
        support = support + (sp.csr_array(t) != 0).astype(np.float64)
    support = support + support.T
    support.setdiag(0)
    support.eliminate_zeros()
    adjacency = sp.csr_array(support != 0)
    for d in range(len(levels) - 1, 0, -1):
        lvl = levels[d]
        nb = tuple(np.asarray(adjacency.indices[adjacency.indptr[i]:adjacency.indptr[i + 1]],
                              dtype=np.int64) for i in range(lvl.size))
        levels[d] = Level(lvl.depth, lvl.names, lvl.parent, nb)
        if d == 1:
            break
        # lift: parents of neighbouring nodes with different parents are neighbours
        coo = adjacency.tocoo()
        pa, pb = lvl.parent[coo.row], lvl.parent[coo.col]
        keep = pa != pb
        size_up = levels[d - 1].size
        adjacency = sp.csr_array((np.ones(int(keep.sum())), (pa[keep], pb[keep])),
                                 shape=(size_up, size_up))
        adjacency.sum_duplicates()
        adjacency = sp.csr_array(adjacency != 0)
    return SST(tuple(levels), variable)
