"""Coloured Gauss-Seidel CDM sweeps (taichi_diaphragm.gauss_seidel) on small networks."""
from __future__ import annotations

import numpy as np
import pytest

from taichi_diaphragm.backend import init_backend
from taichi_diaphragm.coloring import colour_model
from taichi_diaphragm.fields import points_from_numpy, points_to_numpy
from taichi_diaphragm.model import model_from_springs


def residual(x, model, tissue=None):
    """RMS of |L - L0| / L0 over the edges (of one tissue if given)."""
    e = model.edges
    s = np.abs(np.linalg.norm(x[e[:, 0]] - x[e[:, 1]], axis=1) - model.rest_length) / model.rest_length
    if tissue is not None:
        s = s[model.edge_tissue == tissue]
    return float(np.sqrt(np.mean(s * s)))


@pytest.fixture(scope="module")
def network():
    """A 7 x 6 triangulated sheet (10 mm spacing), its left column kinematic, the middle
    third of its edges tendon; perturbed positions from a seeded generator."""
    init_backend("cpu", "f32", quiet=True)
    from taichi_diaphragm.solver import ParallelSolver

    nx, ny, h = 7, 6, 10.0
    gx, gy = np.meshgrid(np.arange(nx) * h, np.arange(ny) * h)
    rest = np.stack([gx.ravel(), gy.ravel(), np.zeros(nx * ny)], 1)
    idx = np.arange(nx * ny).reshape(ny, nx)
    edges = np.concatenate([np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),
                            np.stack([idx[:-1, :].ravel(), idx[1:, :].ravel()], 1),
                            np.stack([idx[:-1, :-1].ravel(), idx[1:, 1:].ravel()], 1)])
    kin = np.zeros(nx * ny, bool)
    kin[idx[:, 0]] = True
    mid = rest[edges].mean(1)[:, 0]
    tissue = ((mid > 20) & (mid < 40)).astype(np.int8)
    mass = np.full(nx * ny, 1e-3)
    model = model_from_springs(rest, edges, mass=mass, kinematic=kin, tissue=tissue)
    solver = ParallelSolver(model)
    inv = np.where(model.free, 1.0 / mass, 0.0)
    solver.set_masses(mass, inv)
    rng = np.random.default_rng(7)
    x0 = rest + rng.normal(0.0, 1.5, rest.shape)
    x0[kin] = rest[kin] + [0.0, 0.0, 2.0]   # attachments moved, and must stay there
    return model, solver, x0.astype(np.float32)


def gs_run(network, sweeps, muscle_on=True, tendon_on=True, omega=1.0):
    from taichi_diaphragm.gauss_seidel import ColouredGaussSeidel

    model, solver, x0 = network
    gs = ColouredGaussSeidel(solver, colour_model(model))
    points_from_numpy(solver.x, x0)
    for _ in range(sweeps):
        gs.sweep(solver.x, muscle_on, tendon_on, omega)
    return points_to_numpy(solver.x), gs


def test_sweep_reduces_residual_keeps_attachments_no_nan(network):
    model, _, x0 = network
    r = [residual(x0.astype(float), model)]
    for k in (1, 2, 5):
        x, gs = gs_run(network, k)
        assert np.isfinite(x).all()
        assert np.array_equal(x[~model.free], x0[~model.free]), "kinematic vertices stay put"
        r.append(residual(x.astype(float), model))
    assert gs.n_colours >= 3
    assert r[1] < r[0] and r[2] < r[1] and r[3] < r[2], r


def test_inactive_tissue_is_not_relaxed_and_sweep_is_deterministic(network):
    model, _, x0 = network
    x, _ = gs_run(network, 1, muscle_on=True, tendon_on=False)
    # a free vertex all of whose edges are tendon does not move when tendon is off
    only_tendon = [i for i in range(model.n_vertices) if model.free[i] and np.all(
        model.edge_tissue[model.adj_edge[model.adj_ptr[i]:model.adj_ptr[i + 1]]] == 1)]
    assert only_tendon and np.array_equal(x[only_tendon], x0[only_tendon])
    assert residual(x.astype(float), model, tissue=0) < residual(x0.astype(float), model, tissue=0)
    x2, _ = gs_run(network, 1, muscle_on=True, tendon_on=False)
    assert np.array_equal(x, x2), "same inputs, bit-identical positions"


def test_relax_schedule_and_velocities(network):
    from taichi_diaphragm.gauss_seidel import ColouredGaussSeidel

    model, s, x0 = network
    gs = ColouredGaussSeidel(s, colour_model(model))
    points_from_numpy(s.x_prev, x0)
    points_from_numpy(s.x, x0)
    assert gs.relax(s.x, 2, 5, 1.0) == 5
    dt = 1e-3
    s.update_velocities(dt)
    x = points_to_numpy(s.x)
    np.testing.assert_allclose(points_to_numpy(s.v), (x - x0) / dt, rtol=1e-4, atol=1e-2)
    with pytest.raises(ValueError):
        ColouredGaussSeidel(s, colour_model(model_from_springs(
            np.zeros((2, 3)) + [[0, 0, 0], [1, 0, 0]], [[0, 1]], mass=[1.0, 1.0],
            kinematic=[False, False])))
