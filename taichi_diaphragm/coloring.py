"""Greedy vertex colouring of the spring graph, for coloured Gauss-Seidel (NumPy only).

No two vertices of one colour share an edge, so every vertex of a colour can be relaxed
at the same time, in place, reading only neighbours of other colours: one parallel
loop per colour, in colour order, is one exact Gauss-Seidel sweep
(:mod:`taichi_diaphragm.gauss_seidel`).

The colouring is greedy over the vertices in a fixed order (by default largest degree
first, ties by index), each taking the smallest colour none of its already coloured
neighbours has; so it uses at most max degree + 1 colours and the same graph always gets
the same colours.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ORDERS = ("degree", "index")


@dataclass(frozen=True)
class Colouring:
    """Colour per vertex, and the vertices grouped by colour.

    ``order[ptr[c]:ptr[c + 1]]`` are the vertices of colour ``c``, in increasing index.
    """

    colour: np.ndarray  # (N,) int32, 0 .. n_colours - 1
    order: np.ndarray   # (N,) int32, a permutation of 0 .. N - 1 sorted by colour
    ptr: np.ndarray     # (n_colours + 1,) int64

    @property
    def n_colours(self) -> int:
        return len(self.ptr) - 1

    @property
    def n_vertices(self) -> int:
        return len(self.colour)

    def group(self, c: int) -> np.ndarray:
        """Vertex ids of colour ``c``."""
        return self.order[self.ptr[c]:self.ptr[c + 1]]

    def sizes(self) -> np.ndarray:
        return np.diff(self.ptr)


def colour_vertices(adj_ptr: np.ndarray, adj_other: np.ndarray,
                    order: str = "degree") -> Colouring:
    """Greedy colouring of the graph given as CSR adjacency (``Model.adj_ptr`` and
    ``Model.adj_other``: the neighbours of vertex i are ``adj_other[adj_ptr[i]:adj_ptr[i+1]]``).

    ``order``: ``"degree"`` visits vertices by decreasing degree (ties by index), which
    usually needs fewer colours; ``"index"`` in index order. Self-loops are ignored.
    """
    if order not in ORDERS:
        raise ValueError(f"order must be one of {ORDERS}, not {order!r}")
    ptr = np.asarray(adj_ptr, np.int64)
    other = np.asarray(adj_other, np.int64)
    n = len(ptr) - 1
    if n < 0 or ptr[0] != 0 or ptr[-1] != len(other) or np.any(np.diff(ptr) < 0):
        raise ValueError("adj_ptr is not a CSR pointer array for adj_other")
    if len(other) and (other.min() < 0 or other.max() >= n):
        raise ValueError("adj_other refers to a vertex outside 0 .. N - 1")
    degree = np.diff(ptr)
    visit = (np.lexsort((np.arange(n), -degree)) if order == "degree"
             else np.arange(n))
    # a colour c is forbidden for vertex i when mark[c] == i (no clearing between vertices)
    mark = np.full(int(degree.max(initial=0)) + 2, -1, np.int64)
    ptr_l, other_l, colour_l = ptr.tolist(), other.tolist(), [-1] * n
    for i in visit.tolist():
        for j in other_l[ptr_l[i]:ptr_l[i + 1]]:
            c = colour_l[j]
            if c >= 0:
                mark[c] = i
        c = 0
        while mark[c] == i:
            c += 1
        colour_l[i] = c
    # a self-loop makes i its own neighbour, still uncoloured then: it imposes nothing
    colour = np.asarray(colour_l, np.int32)
    n_colours = int(colour.max()) + 1 if n else 0
    grouped = np.argsort(colour, kind="stable").astype(np.int32)
    gptr = np.zeros(n_colours + 1, np.int64)
    gptr[1:] = np.cumsum(np.bincount(colour, minlength=n_colours))
    return Colouring(colour=colour, order=grouped, ptr=gptr)


def colour_model(model, order: str = "degree") -> Colouring:
    """Colouring of a :class:`~taichi_diaphragm.model.Model`'s spring graph (every edge,
    whatever its tissue, so one colouring serves any relaxation schedule)."""
    return colour_vertices(model.adj_ptr, model.adj_other, order=order)


def colour_constraints(rows: np.ndarray, n_vertices: int) -> Colouring:
    """Greedy colouring of constraints, given as rows of the vertex ids each one moves
    ((E, 2) edges, (C, 4) columns), so that no two constraints of one colour share a
    vertex: each row, in order, takes the smallest colour none of its vertices has yet.
    Edges need at most 2 max degree - 1 colours. The constraints of a colour can be
    projected at once, in place, by one parallel loop (constraint-parallel
    Gauss-Seidel), and a serial sweep colour by colour gives the same result. The
    returned :class:`Colouring` is over the rows: ``colour[r]``, and ``order``/``ptr``
    group row ids by colour."""
    r = np.asarray(rows, np.int64)
    if r.ndim == 1:
        r = r[:, None]
    if r.size and (r.min() < 0 or r.max() >= n_vertices):
        raise ValueError("a constraint refers to a vertex outside 0 .. N - 1")
    used = [0] * n_vertices          # bit c set: the vertex has a constraint of colour c
    colour_l = []
    for row in r.tolist():
        taken = 0
        for v in row:
            taken |= used[v]
        c = (~taken & (taken + 1)).bit_length() - 1   # lowest clear bit
        colour_l.append(c)
        for v in row:
            used[v] |= 1 << c
    colour = np.asarray(colour_l, np.int32)
    n_colours = int(colour.max()) + 1 if len(colour) else 0
    grouped = np.argsort(colour, kind="stable").astype(np.int32)
    gptr = np.zeros(n_colours + 1, np.int64)
    gptr[1:] = np.cumsum(np.bincount(colour, minlength=n_colours))
    return Colouring(colour=colour, order=grouped, ptr=gptr)


def colour_bound(rows: np.ndarray, n_vertices: int) -> int:
    """The most colours :func:`colour_constraints` can give any subset of ``rows``:
    1 + the most rows that one row shares a vertex with, sum over its vertices v of
    (rows at v - 1). A row takes the lowest colour that none of those has, and a subset
    has no more of them. 0 for no rows."""
    r = np.asarray(rows, np.int64)
    if r.ndim == 1:
        r = r[:, None]
    if not r.size:
        return 0
    at = np.bincount(r.ravel(), minlength=n_vertices)
    return int((at[r] - 1).sum(axis=1).max()) + 1


def conflicts(edges: np.ndarray, colour: np.ndarray) -> np.ndarray:
    """Indices of the edges whose two ends have the same colour (empty for a valid
    colouring; self-loops are not counted)."""
    e = np.asarray(edges)
    same = (colour[e[:, 0]] == colour[e[:, 1]]) & (e[:, 0] != e[:, 1])
    return np.flatnonzero(same)
