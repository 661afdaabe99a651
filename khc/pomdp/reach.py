"""Which states of a POMDP can reach which: the graph of its possible transitions.

A state ``s2`` is one step from ``s`` when some action ``a`` has ``T[a][s, s2] > 0``
(:mod:`khc.pomdp.model`'s axes). The lint pass :mod:`khc.check.passes.connectivity` splits that graph
into its strongly connected components (the *parts* of a world: the sets of states that can all
reach each other), and ``khc run`` asks of a request whether its start can reach its goal
(:mod:`khc.run.reachable`, searching the reversed graph from the goal). Both are one pass over the graph with ``scipy.sparse.csgraph``:
linear in states plus transitions, never a solve.

>>> # graph = transition_graph(model.T); parts(graph).count
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from khc.pomdp.model import Matrix


def transition_graph(T: Sequence[Matrix], *, reverse: bool = False) -> sp.csr_matrix:
    """``(S, S)`` 0/1 matrix: ``[s, s2]`` is 1 when some action may lead from ``s`` to ``s2``
    (``[s2, s]`` with ``reverse``); self-loops are dropped, they join nothing.

    A float ``csr_matrix``, the type ``scipy.sparse.csgraph`` works on: given another, each of
    its calls converts it first (a search on a 12-state graph: 120 us instead of 5 us)."""
    n = T[0].shape[0] if len(T) else 0
    rows, cols = [], []
    for t in T:
        if sp.issparse(t):
            coo = sp.coo_array(t)
            nz = coo.data != 0
            r, c = coo.row[nz], coo.col[nz]
        else:
            r, c = np.nonzero(np.asarray(t))
        rows.append(r.astype(np.int64, copy=False))
        cols.append(c.astype(np.int64, copy=False))
    r = np.concatenate(rows) if rows else np.zeros(0, np.int64)
    c = np.concatenate(cols) if cols else np.zeros(0, np.int64)
    off = r != c
    r, c = (c, r) if reverse else (r, c)
    code = np.unique(r[off] * n + c[off])  # sorted: row by row, each row's columns in order
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(code // n, minlength=n), out=indptr[1:])
    # built from its arrays: scipy's construction from (row, col) pairs costs ~0.2 ms even
    # for a handful of them, more than the rest of a request's check
    return sp.csr_matrix((np.ones(len(code)), code % n, indptr), shape=(n, n))


@dataclass(frozen=True, eq=False, slots=True)
class Parts:
    """The strongly connected components of a transition graph.

    ``label[s]`` is the part of state ``s``; parts are numbered by size, largest first (ties:
    by their first state), so part 0 is the largest. ``group[s]`` is its weakly connected
    component: states in different groups have no transition between them either way, while
    two parts of one group are joined one way only."""

    label: np.ndarray
    sizes: np.ndarray
    group: np.ndarray
    n_groups: int

    @property
    def count(self) -> int:
        return len(self.sizes)

    def members(self, part: int) -> np.ndarray:
        return np.flatnonzero(self.label == part)


def parts(graph: sp.csr_matrix) -> Parts:
    """The parts of ``graph`` (:func:`transition_graph`)."""
    n = graph.shape[0]
    count, raw = csgraph.connected_components(graph, directed=True, connection="strong")
    n_groups, group = csgraph.connected_components(graph, directed=True, connection="weak")
    sizes = np.bincount(raw, minlength=count)
    first = np.full(count, n, dtype=np.int64)
    np.minimum.at(first, raw, np.arange(n))
    order = np.lexsort((first, -sizes))  # largest first, then by first state
    rank = np.empty(count, dtype=np.int64)
    rank[order] = np.arange(count)
    return Parts(rank[raw], sizes[order], group, int(n_groups))


def reaches(graph: sp.csr_matrix, source: int) -> np.ndarray:
    """Boolean ``(S,)``: the states some sequence of actions may reach from ``source`` (itself
    included); on the reversed graph, the states from which ``source`` may be reached."""
    found = csgraph.breadth_first_order(graph, source, directed=True, return_predecessors=False)
    out = np.zeros(graph.shape[0], dtype=bool)
    out[found] = True
    return out
