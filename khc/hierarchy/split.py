"""Split nodes: abstract values whose values cannot all reach each other through moves that stay
under them, and the parts HP plans them as (docs/hierarchy.md, "Split nodes").

HP plans inside a node over its children and their neighbours only (``eq:def-states-aa``,
Algorithm 2): where two children of a node are joined only through another node, no local
POMDP holds the way between them, and a request from one to the other ends at the step bound.
So before the SST is built (:func:`khc.hierarchy.sst.build_sst`) each such node is replaced by
its *parts*, the strongly connected components of its values under the moves that stay under
it, each a node of its own with the node's parent, named ``NODE#1``, ``NODE#2``, … in the
order of their first value (``#`` is in no name a KB can write). Then every node is connected
and the paper's construction applies as it stands.

The graph is over the hierarchy variable's values: ``v -> w`` when some state holding ``v``
may lead to one holding ``w``, whatever the other variables do (a box carried or not). One
strongly-connected-components pass per height, bottom-up: each value labelled by its node at
that height, the moves between two nodes dropped. A part of a node is a union of whole
children: a child's values, joined by moves under the child, are joined under the node too.
The lint's KH805 (:mod:`khc.check.passes.connectivity`) reports the same splits, from this
same computation.

>>> # split_hierarchy(bottom, "robot_loc", parent).parent["C4"] == "S2#1"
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
    """One abstract value whose values fall into several parts.

    ``height`` is the node's height above the variable's values (1: their parents);
    ``parts[k]`` holds the indices of the values of part k (sorted), the parts in the order of
    their first value; values no state holds are in none."""

    node: str
    height: int
    parts: tuple[np.ndarray, ...]

    def name(self, k: int) -> str:
        return part_name(self.node, k)


@dataclass(frozen=True, slots=True)
class Splitting:
    """What :func:`split_nodes` found: the splits, bottom-up (by height, then by name), and the
    parent map in which each split node is replaced by its parts (the map given, the same
    object, when no node is split)."""

    splits: tuple[Split, ...]
    parent: Mapping


def part_name(node: str, k: int) -> str:
    """The name of part ``k`` (from 0) of ``node``: ``part_name("S2", 0) == "S2#1"``."""
    return f"{node}{SEPARATOR}{k + 1}"


def value_moves(bottom: Bottom, variable: str) -> tuple[sp.csr_matrix, np.ndarray]:
    """The moves of the bottom POMDP projected onto ``variable``'s values: an ``(n, n)`` 0/1
    matrix over them (``[v, w]`` when some state holding ``v`` may lead to one holding ``w``,
    ``v != w``), and which values some state holds."""
    from khc.pomdp.reach import transition_graph

    moves = transition_graph(bottom.model.T).tocoo()
    value_of = bottom.state_values[:, bottom.variables.index(variable)]
    n = len(bottom.values[variable])
    src, dst = value_of[moves.row], value_of[moves.col]
    off = src != dst
    graph = sp.coo_matrix((np.ones(int(off.sum())), (src[off], dst[off])), shape=(n, n))
    graph.sum_duplicates()
    present = np.zeros(n, dtype=bool)
    present[value_of] = True
    return sp.csr_matrix(graph), present


def split_hierarchy(bottom: Bottom, variable: str, parent: Mapping) -> Splitting:
    """:func:`split_nodes` of the world's hierarchy over ``variable`` (``parent``: child value
    -> parent value, the KB's hierarchy pairs), on the bottom POMDP's moves."""
    graph, present = value_moves(bottom, variable)
    return split_nodes(bottom.values[variable], parent, graph, present)


def split_nodes(values: Sequence, parent: Mapping, graph: sp.spmatrix,
                present: np.ndarray | None = None) -> Splitting:
    """The nodes of the tree ``parent`` (child -> parent, over ``values`` and the abstract
    values above them) whose values cannot all reach each other under the moves ``graph``
    (``(n, n)`` over ``values``) that stay under them, and the parent map with each of them
    replaced by its parts.

    ``present``: which values count (default: all); a value no state holds has no moves, and
    would otherwise be a part of its own. A child whose values are all absent goes to part 1.

    Example: values ``a, b, c`` under ``N`` with moves ``a <-> c <-> b`` and ``c`` under
    ``M``: ``N`` falls into ``N#1 = {a}`` and ``N#2 = {b}``, and the parent map becomes
    ``{a: N#1, b: N#2, c: M, N#1: P, N#2: P, M: P}`` where ``N`` was under ``P``."""
    n = len(values)
    present = np.ones(n, dtype=bool) if present is None else np.asarray(present, dtype=bool)
    coo = sp.coo_matrix(graph)
    row, col = coo.row.astype(np.int64), coo.col.astype(np.int64)
    splits: list[Split] = []
    out: dict | None = None           # the new parent map, copied at the first split
    nodes: list = list(values)        # each value's ancestor at this height (the KB's names)
    current: list = list(values)      # ... one height below, under the new map
    height = 0
    while True:
        height += 1
        nodes = [parent.get(v) if v is not None else None for v in nodes]
        if all(v is None for v in nodes):
            break
        if height > len(parent):  # a tree of k pairs is at most k high
            raise ValueError("the parent map has a cycle")
        names = sorted({v for v in nodes if v is not None})
        code = {v: i for i, v in enumerate(names)}
        under = np.array([code.get(v, -1) for v in nodes], dtype=np.int64)
        label = np.where(present, under, -1)
        inside = (label[row] == label[col]) & (label[row] >= 0)
        kept = sp.csr_matrix((np.ones(int(inside.sum())), (row[inside], col[inside])),
                             shape=(n, n))
        _, comp = csgraph.connected_components(kept, directed=True, connection="strong")
        held = label >= 0
        seen = np.unique(np.stack([label[held], comp[held]], axis=1), axis=0)
        counts = np.bincount(seen[:, 0], minlength=len(names))
        for i in np.flatnonzero(counts > 1):
            members = np.flatnonzero(label == i)
            # parts numbered by their first value (members are sorted)
            _, first, inverse = np.unique(comp[members], return_index=True,
                                          return_inverse=True)
            rank = np.empty(len(first), dtype=np.int64)
            rank[np.argsort(first)] = np.arange(len(first))
            part = rank[inverse.ravel()]
            split = Split(names[i], height, tuple(members[part == k]
                                                  for k in range(len(first))))
            splits.append(split)
            out = dict(parent) if out is None else out
            node = split.node
            for v, k in zip(members, part):
                out[current[v]] = split.name(int(k))
            for v in np.flatnonzero(under == i):  # children under the node with no state
                if out.get(current[v]) == node:
                    out[current[v]] = split.name(0)
            above = out.pop(node, None)
            if above is not None:
                for k in range(len(split.parts)):
                    out[split.name(k)] = above
        now = parent if out is None else out
        current = [now.get(c) if c is not None else None for c in current]
    return Splitting(tuple(splits), parent if out is None else out)
