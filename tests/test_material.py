"""Stiffness and mass come from the material (modulus, thickness, density), not from one
constant per spring, and XPBD constraints have that stiffness whatever dt.

The strip is an equilateral triangle lattice in the x-z plane, clamped along its top
row. For such a lattice the springs k_e = E t sum A_T / L^2 (Van Gelder 1998) are an
isotropic membrane of modulus E and Poisson ratio 1/3, so a uniaxial stretch has an
exact answer at every resolution.
"""
import dataclasses

import numpy as np
import pytest

from taichi_diaphragm import default_mesh
from taichi_diaphragm import regions as R
from taichi_diaphragm.config import Params
from taichi_diaphragm.drivers import Control
from taichi_diaphragm.model import build_model, membrane_edge_geometry, model_from_springs
from taichi_diaphragm.sim import Simulation

from conftest import spring_units

QUIET = dict(arch="cpu", precision="f64", warn=lambda *a: None)
WIDTH = 16.0   # mm, the strip's width at every resolution
LOAD = 5.0     # mN, pulling the bottom row down


def lattice(nx: int, ny: int, a: float):
    """Vertices, faces and edges of an nx x ny equilateral lattice of spacing a (mm)."""
    h = a * np.sqrt(3.0) / 2.0
    x = np.array([[i * a + (j % 2) * a / 2.0, 0.0, -j * h] for j in range(ny) for i in range(nx)])
    idx = lambda i, j: j * nx + i  # noqa: E731
    faces = []
    for j in range(ny - 1):
        for i in range(nx - 1):
            if j % 2 == 0:
                faces += [(idx(i, j), idx(i + 1, j), idx(i, j + 1)),
                          (idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1))]
            else:
                faces += [(idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)),
                          (idx(i, j), idx(i + 1, j + 1), idx(i, j + 1))]
    faces = np.array(faces)
    edges = np.unique(np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]],
                                              faces[:, [2, 0]]]), axis=1), axis=0)
    return x, faces, edges


def strip(n_per_width: int):
    """A strip WIDTH wide and about 1.7 WIDTH long, clamped on top, loaded at the bottom."""
    a = WIDTH / n_per_width
    x, faces, edges = lattice(n_per_width + 1, 2 * n_per_width + 1, a)
    z = x[:, 2]
    m = model_from_springs(x, edges, mass=np.full(len(x), 1e-3), kinematic=z > z.max() - 1e-9)
    bottom = z < z.min() + 1e-9
    share = bottom / bottom.sum()
    m = dataclasses.replace(m, edge_geometry=membrane_edge_geometry(x, faces, m.edges, m.rest_length),
                            load_caudal=share[:, None] * np.array([0.0, 0.0, -1.0]))
    return m, bottom


def strip_params(constraints: str, iterations: int, dt: float, modulus: float = 0.0,
                 constraint_modulus: float = 10.0) -> Params:
    p = Params()
    s = p.solver
    s.dt, s.constraints, s.relaxation_factor = dt, constraints, 2.0
    s.viscosity = s.spring_damping = 0.0
    s.drag = 20.0
    spring_units(p)
    p.tissues.muscle.modulus = modulus
    p.tissues.muscle.constraint_modulus = constraint_modulus
    p.tissues.muscle.relaxations, p.tissues.tendon.relaxations = iterations, 0
    p.abdomen.added_mass = p.abdomen.support_stiffness = 0.0
    return p


def static_extension(model, bottom, p: Params, seconds: float = 3.0) -> float:
    sim = Simulation(model, p, **QUIET)
    hold = Control(0.0, 1.0, LOAD, 0.0, np.tile(np.eye(4)[:3], (R.N_REGIONS, 1, 1)), {})
    sim.step(int(round(seconds / p.solver.dt)), control=hold)
    x = sim.positions()
    assert np.isfinite(x).all()
    return float(model.rest_positions[bottom, 2].mean() - x[bottom, 2].mean())


@pytest.mark.parametrize("n", [4, 8, 16])
def test_springs_are_a_membrane_of_the_modulus(n):
    """Uniaxial stress (strain eps along z, -eps/3 across): the clamped row carries
    E t W eps, the interior is in equilibrium and the free sides carry nothing, at any
    resolution."""
    model, bottom = strip(n)
    E, eps = 1.0, 1e-3   # kPa (with t = 1 mm: E t = 1 N/m)
    sim = Simulation(model, strip_params("cdm", 0, 1e-3, modulus=E), **QUIET)
    x0 = model.rest_positions
    top = x0[:, 2].max()
    x = x0.copy()
    x[:, 0] *= 1.0 - eps / 3.0
    x[:, 2] = top + (x0[:, 2] - top) * (1.0 + eps)
    sim.solver.load_state(x, x, np.zeros_like(x))  # at rest: no damping force
    f = sim.forces()
    expected = E * 1.0 * WIDTH * eps           # mN
    assert f[bottom, 2].sum() == pytest.approx(expected, rel=2e-3)
    inner = np.diff(model.adj_ptr) == 6       # all six neighbours: away from the edges
    assert inner.sum() > 0
    assert np.abs(f[inner]).max() < 1e-9 * expected
    side = x0[:, 0] < x0[:, 0].min() + WIDTH / n / 2 + 1e-9
    assert abs(f[side, 0].sum()) < 2e-3 * expected


def test_xpbd_stretch_is_the_material_one_at_any_dt():
    """Converged XPBD constraints (no springs) stretch by F L / (E_c t W), and halving
    dt does not change it; the CDM's stretch instead changes with dt and iterations."""
    model, bottom = strip(8)
    length = np.ptp(model.rest_positions[:, 2])
    p = strip_params("xpbd", 20, 0.005)
    expected = LOAD * length / (p.tissues.muscle.constraint_stiffness * WIDTH)
    a = static_extension(model, bottom, p)
    b = static_extension(model, bottom, strip_params("xpbd", 20, 0.0025))
    assert a == pytest.approx(expected, rel=0.03)
    assert b == pytest.approx(a, rel=0.01)
    cdm = [static_extension(model, bottom, strip_params("cdm", it, dt))
           for it, dt in ((5, 0.005), (20, 0.005), (5, 0.0025))]
    assert max(cdm) < 0.2 * expected, cdm
    assert max(cdm) > 3.0 * min(cdm), f"the CDM's stiffness should hinge on dt and iterations: {cdm}"


def test_gauss_seidel_xpbd_converges_in_fewer_sweeps():
    """Edge-coloured Gauss-Seidel XPBD reaches the material's stretch in 5 sweeps, where
    Jacobi is still 30% soft, and halving dt leaves it where it is."""
    model, bottom = strip(8)
    length = np.ptp(model.rest_positions[:, 2])

    def run(sweep, iterations, dt):
        p = strip_params("xpbd", iterations, dt)
        p.solver.sweep, p.solver.relaxation_factor = sweep, 1.0
        return static_extension(model, bottom, p)

    expected = LOAD * length / (strip_params("xpbd", 1, 0.005).tissues.muscle.constraint_stiffness
                                * WIDTH)
    gs = run("gauss_seidel", 5, 0.005)
    assert gs == pytest.approx(expected, rel=0.01)
    assert run("gauss_seidel", 5, 0.0025) == pytest.approx(gs, rel=0.005)
    assert run("jacobi", 5, 0.005) > 1.2 * expected


def test_masses_and_springs_follow_thickness_and_density():
    model = build_model(default_mesh())
    p = Params()
    p.abdomen.added_mass = 0.0
    m, _, _ = model.masses(p.tissues, 0.0)
    base_k = model.edge_stiffness(p.tissues)
    p.tissues.muscle.thickness *= 2.0
    p.tissues.tendon.thickness *= 2.0
    p.tissues.muscle.density *= 1.5
    p.tissues.tendon.density *= 1.5
    m2, _, _ = model.masses(p.tissues, 0.0)
    np.testing.assert_allclose(m2, 3.0 * m)
    np.testing.assert_allclose(model.edge_stiffness(p.tissues), 2.0 * base_k)
    # each sheet carries half the wall: the tissue mass is rho t (A_top + A_bottom) / 2
    t = Params().tissues.muscle
    area_m2 = 2.0 * model.wall_area_m2.sum()
    assert m.sum() == pytest.approx(t.density * t.thickness * 1e-3 * area_m2 / 2.0, rel=0.02)
