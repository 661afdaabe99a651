"""Split nodes: nodes of the state space tree whose states cannot all reach each other through
moves that stay under them, and the parts HP plans them as (docs/hierarchy.md, "Split nodes").

HP plans inside a node over its children and their neighbours only (``eq:def-states-aa``,
Algorithm 2): where two children of a node are joined only through another node, no local
POMDP holds the way between them, and a request from one to the other ends at the step bound.
So before the SST is built (:func:`khc.hierarchy.sst.build_sst`) each such node is replaced by
its *parts*, the strongly connected components of its states under the moves that stay under
it, each a node of its own with the node's parent, named ``NODE#1``, ``NODE#2``, … in the
order of their first state (``#`` is in no name a KB can write). Then every node is connected
and the paper's construction applies as it stands.

The graph is the bottom POMDP's (``s -> s2`` when some action may lead from ``s`` to ``s2``),
each state labelled by its node at one level: a node is the hierarchy variable's ancestor
value with the other variables' values (``A4-box``), so a node whose cells are joined only
while the box is put down (outside ``A4-box``, in ``A4-nothing``) is split too. One
strongly-connected-components pass per level, bottom-up, the moves between two nodes dropped.
A part of a node is a union of whole children: a child's states, joined by moves under the
child, are joined under the node too. In a world of one variable a state is a value, and the
parts are those of the values. The lint's KH805 (:mod:`khc.check.passes.connectivity`)
reports the same splits, from this same computation.

>>> # split_hierarchy(bottom, "robot_loc", parent).keys[0]  -> each state's node at height 1
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

if TYPE_CHECKING:
    from khc.weigh import Bottom

#: Between a node's name and its part's number: no KB name holds it (grammar's ``NAME``).
SEPARATOR = "#"


@dataclass(frozen=True, slots=True)
class Split:
    """One node of the SST whose states fall into several parts.

    ``node`` is its name (``S2``; ``A4-box`` in a world of several variables), ``height`` its
    height above the bottom states (1: the nodes of the hierarchy variable's parents);
    ``parts[k]`` holds the indices of the states of part k (sorted), the parts in the order of
    their first state."""

    node: str
    height: int
    parts: tuple[np.ndarray, ...]

    def name(self, k: int) -> str:
        return part_name(self.node, k)


@dataclass(frozen=True, slots=True)
class Splitting:
    """What :func:`split_levels` found: the splits, bottom-up (by height, then by name), and
    ``keys[h - 1][s]``, the name of state ``s``'s node at height ``h`` with each split node
    replaced by its parts (the lists given, the same objects, where no node is split)."""

    splits: tuple[Split, ...]
    keys: tuple[Sequence[str], ...]


def part_name(node: str, k: int) -> str:
    """The name of part ``k`` (from 0) of ``node``: ``part_name("S2", 0) == "S2#1"``."""
    return f"{node}{SEPARATOR}{k + 1}"


def node_keys(bottom: Bottom, variable: str, parent: Mapping) -> list[list[str]]:
    """``out[h - 1][s]``: the name of state ``s``'s node at height ``h`` (``eq:parent_rel``):
    its ``variable``'s ancestor ``h`` steps up, joined by ``-`` with the other variables'
    values in the variables' order (``A4-box``); the ancestor alone in a world of one
    variable. As many heights as the first value has ancestors (the checker made the tree
    balanced); ``KeyError`` for a value without a parent below that height."""
    from khc.weigh import value_name

    j = bottom.variables.index(variable)
    values = bottom.values[variable]
    height = 0
    v = values[0]
    while v in parent:
        v = parent[v]
        height += 1
        if height > len(parent):  # a tree of k pairs is at most k high
            raise ValueError("the parent map has a cycle")
    sv = bottom.state_values
    n_vars = sv.shape[1]
    other = [[value_name(bottom.values[bottom.variables[c]][i]) for i in sv[:, c]]
             for c in range(n_vars)]
    current = [values[i] for i in sv[:, j]]
    out = []
    for _ in range(height):
        current = [parent[v] for v in current]
        col = [value_name(v) for v in current]
        if n_vars == 1:
            out.append(col)
        else:
            out.append(["-".join(col[s] if c == j else other[c][s] for c in range(n_vars))
                        for s in range(len(col))])
    return out


def split_hierarchy(bottom: Bottom, variable: str, parent: Mapping) -> Splitting:
    """:func:`split_levels` of the world's SST (``parent``: child value -> parent value, the
    KB's hierarchy pairs, over ``variable``'s values), on the bottom POMDP's moves: the one
    computation of the compile (:func:`khc.hierarchy.sst.build_sst`) and of KH805."""
    from khc.pomdp.reach import transition_graph

    return split_levels(node_keys(bottom, variable, parent), transition_graph(bottom.model.T))


def split_levels(keys: Sequence[Sequence[str]], graph: sp.spmatrix) -> Splitting:
    """The nodes whose states cannot all reach each other under the moves ``graph`` (``(n,
    n)`` over the states) that stay under them, and the nodes' names with each of them
    replaced by its parts. ``keys[h - 1][s]`` names state ``s``'s node at height ``h``.

    Example: states ``a, b, c``, ``a`` and ``b`` under ``N``, ``c`` under ``M``, with moves ``a
    <-> c <-> b``: ``N`` falls into ``N#1 = {a}`` and ``N#2 = {b}``, and the keys at height 1
    become ``[N#1, N#2, M]``."""
    coo = sp.coo_matrix(graph)
    row, col = coo.row.astype(np.int64), coo.col.astype(np.int64)
    n = graph.shape[0]
    splits: list[Split] = []
    out: list[Sequence[str]] = []
    for height, names in enumerate(keys, start=1):
        nodes, label = np.unique(np.asarray(names, dtype=object), return_inverse=True)
        label = label.ravel().astype(np.int64)
        inside = label[row] == label[col]
        kept = sp.csr_matrix((np.ones(int(inside.sum())), (row[inside], col[inside])),
                             shape=(n, n))
        _, comp = csgraph.connected_components(kept, directed=True, connection="strong")
        seen = np.unique(np.stack([label, comp], axis=1), axis=0)
        counts = np.bincount(seen[:, 0], minlength=len(nodes))
        split_here = np.flatnonzero(counts > 1)
        if not len(split_here):
            out.append(names)
            continue
        renamed = list(names)
        for i in split_here:
            members = np.flatnonzero(label == i)
            # parts numbered by their first state (members are sorted)
            _, first, inverse = np.unique(comp[members], return_index=True,
                                          return_inverse=True)
            rank = np.empty(len(first), dtype=np.int64)
            rank[np.argsort(first)] = np.arange(len(first))
            part = rank[inverse.ravel()]
            split = Split(str(nodes[i]), height,
                          tuple(members[part == k] for k in range(len(first))))
            splits.append(split)
            for s, k in zip(members, part):
                renamed[s] = split.name(int(k))
        out.append(renamed)
    return Splitting(tuple(splits), tuple(out))
