"""Greedy vertex colouring of the spring graph (taichi_diaphragm.coloring), NumPy only."""
from __future__ import annotations

import numpy as np
import pytest

from taichi_diaphragm.coloring import (colour_bound, colour_constraints, colour_model, colour_vertices,
                                       conflicts)
from taichi_diaphragm.mesh.procedural import generate_diaphragm
from taichi_diaphragm.model import build_adjacency, build_model


def grid_edges(nx: int, ny: int) -> np.ndarray:
    """A triangulated nx x ny grid (horizontal, vertical and one diagonal per cell)."""
    idx = np.arange(nx * ny).reshape(ny, nx)
    e = [np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),
         np.stack([idx[:-1, :].ravel(), idx[1:, :].ravel()], 1),
         np.stack([idx[:-1, :-1].ravel(), idx[1:, 1:].ravel()], 1)]
    return np.concatenate(e).astype(np.int32)


def check(edges: np.ndarray, n: int, c) -> None:
    assert c.colour.shape == (n,) and c.colour.min() >= 0, "every vertex is coloured"
    assert len(conflicts(edges, c.colour)) == 0, "no edge joins two vertices of one colour"
    assert np.array_equal(np.sort(c.order), np.arange(n)), "order is a permutation"
    assert c.ptr[0] == 0 and c.ptr[-1] == n and np.all(np.diff(c.ptr) > 0)
    for k in range(c.n_colours):
        g = c.group(k)
        assert np.all(c.colour[g] == k) and np.all(np.diff(g) > 0), "groups by colour, sorted"


@pytest.mark.parametrize("order", ["degree", "index"])
def test_grid_colouring_is_valid_and_small(order):
    edges = grid_edges(9, 7)
    n = 63
    ptr, _, other = build_adjacency(n, edges)
    c = colour_vertices(ptr, other, order=order)
    check(edges, n, c)
    degree = np.diff(ptr)
    assert c.n_colours <= degree.max() + 1, "greedy: at most max degree + 1 colours"
    # this grid's triangles need 3 colours; greedy should not be far off
    assert 3 <= c.n_colours <= 5


def test_procedural_mesh_colouring_is_valid_and_deterministic():
    model = build_model(generate_diaphragm(800))
    a, b = colour_model(model), colour_model(model)
    check(model.edges, model.n_vertices, a)
    assert np.array_equal(a.colour, b.colour) and np.array_equal(a.order, b.order)
    assert np.array_equal(a.ptr, b.ptr), "the same graph always gets the same colours"
    assert a.n_colours <= np.diff(model.adj_ptr).max() + 1


def test_edge_cases():
    # no edges: one colour; isolated vertices; a self-loop imposes nothing
    c = colour_vertices(np.zeros(4, np.int32), np.zeros(0, np.int32))
    assert c.n_colours == 1 and np.all(c.colour == 0)
    edges = np.array([[0, 1], [1, 2], [2, 0], [3, 3]], np.int32)
    ptr, _, other = build_adjacency(5, edges)
    c = colour_vertices(ptr, other)
    check(edges, 5, c)
    assert c.n_colours == 3 and c.colour[3] == 0 and c.colour[4] == 0
    with pytest.raises(ValueError):
        colour_vertices(ptr, other, order="random")
    with pytest.raises(ValueError):
        colour_vertices(np.array([0, 2]), np.array([0, 5]))


def test_edge_colouring_has_no_shared_vertex_in_a_colour():
    model = build_model(generate_diaphragm(2000))
    c = colour_constraints(model.edges, model.n_vertices)
    assert np.array_equal(np.sort(c.order), np.arange(model.n_edges)), "every edge, once"
    degree = np.diff(model.adj_ptr)
    assert c.n_colours <= 2 * degree.max() - 1
    for k in range(c.n_colours):
        ends = model.edges[c.group(k)].ravel()
        assert len(np.unique(ends)) == len(ends), f"colour {k}: two edges share a vertex"
    again = colour_constraints(model.edges, model.n_vertices)
    assert np.array_equal(c.colour, again.colour), "the same edges get the same colours"
    with pytest.raises(ValueError, match="outside"):
        colour_constraints(np.array([[0, 5]]), 3)


def test_no_subset_of_the_columns_takes_more_colours_than_the_bound():
    """colour_bound: 1 + the most rows a row shares a vertex with bounds the greedy
    colouring of the columns and of random subsets of them, and is reached on a star
    (every row shares the centre)."""
    m = build_model(generate_diaphragm(500))
    bound = colour_bound(m.columns, m.n_vertices)
    rng = np.random.default_rng(3)
    for keep in (1.0, 0.5, 0.1):
        rows = m.columns[rng.random(len(m.columns)) < keep]
        assert colour_constraints(rows, m.n_vertices).n_colours <= bound
    star = np.array([[0, 1], [0, 2], [0, 3], [0, 4]])
    assert colour_bound(star, 5) == colour_constraints(star, 5).n_colours == 4
    assert colour_bound(np.zeros((0, 4), int), 5) == 0
    assert m.attached_colour_bound() == 3 * bound
