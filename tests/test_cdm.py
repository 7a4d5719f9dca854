"""The constrained-distance (CDM) relaxation (thesis eqs. 45-46) and run determinism."""
from __future__ import annotations

import numpy as np
import pytest

from taichi_diaphragm.config import Params
from taichi_diaphragm.metrics import measure
from taichi_diaphragm.model import model_from_springs
from taichi_diaphragm.sim import Simulation

from conftest import small_dome, spring_units

L0 = 10.0
QUIET = dict(arch="cpu", precision="f32", warn=lambda *a: None)


def bare_params(relaxations: int = 1, stiffness: float = 0.0) -> Params:
    p = Params()
    s = p.solver
    s.dt = 1e-4
    s.viscosity = s.spring_damping = s.drag = 0.0
    s.relaxation_factor, s.constraints = 1.0, "cdm"
    spring_units(p)
    p.abdomen.added_mass = p.abdomen.support_stiffness = 0.0
    p.breathing.breath_force = 0.0
    p.tissues.muscle.modulus = stiffness
    p.tissues.muscle.relaxations = relaxations
    p.tissues.tendon.relaxations = 0
    return p


def set_state(sim: Simulation, x: np.ndarray) -> None:
    x = np.asarray(x, np.float32)
    sim.solver.load_state(x, x, np.zeros_like(x))


def lone_edge(masses, kinematic):
    rest = np.array([[0.0, 0.0, 0.0], [L0, 0.0, 0.0]])
    return model_from_springs(rest, [[0, 1]], mass=masses, kinematic=kinematic)


STRETCHED = np.array([[-1.0, 0.3, 0.2], [11.5, -0.4, 0.1]])


def expected_projection(x, w):
    """Eqs. 45-46 for one edge, in float64."""
    xij = x[0] - x[1]
    length = np.linalg.norm(xij)
    d = (length - L0) / length
    return np.array([x[0] - w[0] / (w[0] + w[1]) * d * xij,
                     x[1] + w[1] / (w[0] + w[1]) * d * xij])


@pytest.mark.parametrize("via", ["relax", "step"])
def test_one_relaxation_restores_rest_length_by_inverse_mass(via):
    ma, mb = 1e-3, 3e-3
    sim = Simulation(lone_edge([ma, mb], [False, False]), bare_params(1), **QUIET)
    set_state(sim, STRETCHED)
    x0 = sim.positions()                      # the f32-rounded start
    if via == "relax":
        sim.relax_positions(1, 0, 1.0)
    else:                                     # k = 0, v = 0: the step is the relaxation
        sim.step(1)
    x1 = sim.positions()
    length = np.linalg.norm(x1[1] - x1[0])
    assert abs(length - L0) / L0 < 1e-5, f"edge length {length!r} after one relaxation, rest {L0}"
    da, db = x1[0] - x0[0], x1[1] - x0[1]
    edge = (x0[1] - x0[0]) / np.linalg.norm(x0[1] - x0[0])
    for name, d in (("a", da), ("b", db)):
        perp = d - d.dot(edge) * edge
        assert np.linalg.norm(perp) < 1e-5 * np.linalg.norm(d), f"end {name} moved off the edge"
    ratio = np.linalg.norm(da) / np.linalg.norm(db)
    assert ratio == pytest.approx(mb / ma, rel=1e-4), (
        f"|dx_a| / |dx_b| = {ratio:.6g}; eqs. 45-46 give w_a / w_b = {mb / ma}")
    assert da.dot(edge) > 0 > db.dot(edge), "a stretched edge must pull both ends inwards"
    np.testing.assert_allclose(x1, expected_projection(x0, [1 / ma, 1 / mb]), atol=2e-5,
                               err_msg="positions differ from eqs. 45-46")
    com0, com1 = ma * x0[0] + mb * x0[1], ma * x1[0] + mb * x1[1]
    np.testing.assert_allclose(com1, com0, atol=1e-8, err_msg="relaxation moved the centre of mass")


def test_kinematic_end_never_moves():
    sim = Simulation(lone_edge([1e-3, 2e-3], [True, False]), bare_params(1), **QUIET)
    assert float(sim.solver.inv_mass[0]) == 0.0
    set_state(sim, STRETCHED)
    x0 = sim.positions()
    for k in (1, 2, 3):
        sim.relax_positions(k, 0, 1.0)
        x1 = sim.positions()
        assert np.array_equal(x1[0], x0[0]), f"the kinematic vertex moved after {k} relaxations"
    length = np.linalg.norm(x1[1] - x1[0])
    assert abs(length - L0) / L0 < 1e-5, f"free end not at rest length: {length!r}"
    np.testing.assert_allclose(x1, expected_projection(x0, [0.0, 1 / 2e-3]), atol=2e-5,
                               err_msg="the free end must take the whole correction")


def test_relaxation_count_zero_changes_nothing():
    sim = Simulation(lone_edge([1e-3, 1e-3], [False, False]), bare_params(0), **QUIET)
    set_state(sim, STRETCHED)
    x0 = sim.positions()
    sim.relax_positions(0, 0, 1.0)
    assert np.array_equal(sim.positions(), x0), "zero relaxations moved vertices"


def dome_params() -> Params:
    p = Params()
    p.breathing.breath_force = 0.0
    return p


def test_residual_falls_monotonically_with_relaxations():
    sim = Simulation(small_dome(), dome_params(), **QUIET)
    model = sim.model
    rng = np.random.default_rng(1234)
    x = model.rest_positions.copy()
    x[model.free] += rng.normal(scale=0.3, size=(int(model.free.sum()), 3))
    zero_v = np.zeros_like(x)
    res = []
    for k in (0, 1, 2, 4, 8):
        set_state(sim, x)
        sim.relax_positions(k, k, 1.0)
        xk = sim.positions()
        res.append(measure(model, sim.probes, xk, zero_v, sim.mass)["constraint_residual"])
        assert np.array_equal(xk[~model.free], x[~model.free].astype(np.float32)), (
            "relaxation moved attachment vertices")
    res = np.array(res)
    assert res[0] > 0.01, f"the perturbation did not strain the mesh: residual {res[0]:.3g}"
    assert np.all(np.diff(res) < 0), f"residual did not fall monotonically: {res}"
    assert res[-1] < 0.5 * res[0], f"8 relaxations removed too little of the residual: {res}"


def test_determinism_two_fresh_simulations():
    p = Params()
    p.breathing.breath_force = 5.0
    p.breathing.period = 1.0
    runs = []
    for _ in range(2):
        sim = Simulation(small_dome(), p, **QUIET)
        sim.step(200)
        runs.append((sim.positions(), sim.velocities()))
    (xa, va), (xb, vb) = runs
    rest = small_dome().vertices
    assert np.abs(xa - rest).max() > 0.1, "the loaded dome did not move: determinism is vacuous"
    assert np.array_equal(xa, xb), (
        f"positions differ between identical runs (max {np.abs(xa - xb).max():.3g} mm)")
    assert np.array_equal(va, vb), "velocities differ between identical runs"
