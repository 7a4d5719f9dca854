"""The Taichi step equals a plain NumPy implementation of the same step, on both
schedules (``solver.schedule``: the serial edge loops and the parallel vertex gathers)."""
import numpy as np
import pytest

from taichi_diaphragm.config import Params
from taichi_diaphragm.model import build_model
from taichi_diaphragm.reference import ReferenceSimulation
from taichi_diaphragm.sim import Simulation

from conftest import small_dome

N_STEPS = 120
SCHEDULES = ["serial", "parallel"]


def _params(integrator: str, spring_model: str = "hooke", schedule: str = "auto") -> Params:
    p = Params()
    p.solver.schedule = schedule
    p.solver.integrator = integrator
    p.solver.spring_model = spring_model
    p.solver.viscosity = 0.2
    p.solver.spring_damping = 0.3
    p.tissues.muscle.modulus = 0.3
    p.tissues.tendon.modulus = 0.6
    p.breathing.breath_force = 10.0
    p.breathing.period = 0.3   # a whole breath, with rib and sternal motion, in 120 steps
    p.breathing.waveform = "sine"
    p.solver.relaxation_factor = 1.3
    p.solver.constraints = "cdm"
    return p


def _compare(p: Params, precision: str):
    mesh = small_dome()
    sim = Simulation(mesh, p, arch="cpu", precision=precision, warn=lambda *_: None)
    if p.solver.schedule != "auto":
        assert sim.schedule == p.solver.schedule
    ref = ReferenceSimulation(build_model(mesh), p)
    for _ in range(N_STEPS):
        sim.step(1)
        ref.step()
    moved = np.abs(ref.x - sim.model.rest_positions).max()
    assert moved > 1.0, f"the reference barely moved ({moved} mm): the comparison is void"
    return np.abs(sim.positions() - ref.x).max(), moved


@pytest.mark.parametrize("schedule", SCHEDULES)
@pytest.mark.parametrize("integrator", ["verlet", "symplectic_euler", "explicit_euler"])
def test_taichi_matches_numpy_f64(integrator, schedule):
    err, moved = _compare(_params(integrator, schedule=schedule), "f64")
    assert err < 1e-9, f"{integrator}, {schedule}: Taichi f64 differs from NumPy by {err} mm"


@pytest.mark.parametrize("schedule", SCHEDULES)
def test_taichi_matches_numpy_basafa_f64(schedule):
    err, _ = _compare(_params("verlet", "basafa", schedule), "f64")
    assert err < 1e-9, f"Basafa springs, {schedule}: Taichi f64 differs from NumPy by {err} mm"


@pytest.mark.parametrize("schedule", SCHEDULES)
def test_taichi_matches_numpy_xpbd_f64(schedule):
    p = _params("verlet", schedule=schedule)
    p.solver.constraints = "xpbd"
    p.tissues.muscle.constraint_modulus, p.tissues.tendon.constraint_modulus = 5.0, 20.0
    err, _ = _compare(p, "f64")
    assert err < 1e-9, f"XPBD constraints, {schedule}: Taichi f64 differs from NumPy by {err} mm"


@pytest.mark.parametrize("constraints", ["cdm", "xpbd"])
def test_taichi_matches_numpy_gauss_seidel_f64(constraints):
    p = _params("verlet")
    p.solver.sweep, p.solver.constraints, p.solver.relaxation_factor = \
        "gauss_seidel", constraints, 1.0
    p.tissues.muscle.constraint_modulus, p.tissues.tendon.constraint_modulus = 5.0, 20.0
    err, _ = _compare(p, "f64")
    assert err < 1e-9, f"{constraints} Gauss-Seidel: Taichi f64 differs from NumPy by {err} mm"


@pytest.mark.parametrize("schedule", SCHEDULES)
def test_taichi_f32_within_tolerance(schedule):
    # f32 has ~7 digits: positions of ~100 mm round at ~1e-5 mm per operation, and 120
    # steps of 5 relaxations accumulate that; the stated tolerance is 0.01 mm, 1/300 of
    # the 3 mm wall thickness and well under 0.1% of the motion
    err, moved = _compare(_params("verlet", schedule=schedule), "f32")
    assert err < 1e-2, f"{schedule}: Taichi f32 differs from the NumPy f64 reference by {err} mm"
