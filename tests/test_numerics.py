"""The answers do not hinge on the numerics: dome excursion against mesh size and dt.

Stated tolerances (measured by scripts/numerics_check.py, see README): meshes of 2k and
25k vertices within 10% of the 6k one (measured 4% and 0.3%), halving dt within 3%
(measured 0.4%). The pressure load and
the abdominal support are both per unit area, so the quasi-static excursion is set by
them rather than by the constraints (whose stiffness, with XPBD, is the material's only
once the iterations converge: tests/test_material.py).
"""
import pytest

from taichi_diaphragm import Simulation, load_preset
from taichi_diaphragm.mesh.procedural import generate_diaphragm
from taichi_diaphragm.breaths import per_breath
from taichi_diaphragm.runner import record


def excursion(mesh, params, breaths):
    sim = Simulation(mesh, params, arch="cpu", warn=lambda *_: None)
    b = per_breath(record(sim, breaths), params.breathing.period)[-1]
    return b["dome_right_dz_mm_range"], b["dome_left_dz_mm_range"]


@pytest.fixture(scope="module")
def meshes():
    return {n: generate_diaphragm(n) for n in (2000, 6000)}


def test_mesh_resolution(meshes):
    """2k, 6k and 25k vertices, at dt 2.5 ms (the 25k mesh's stable dt is 3.7 ms)."""
    p = load_preset("quiet_breathing")
    p.solver.dt = 0.0025
    middle = excursion(meshes[6000], p, 1)
    for mesh in (meshes[2000], generate_diaphragm(25000)):
        other = excursion(mesh, p, 1)
        for o, m in zip(other, middle):
            assert abs(o - m) < 0.10 * m, (mesh.n_vertices, other, middle)


def test_halving_dt(meshes):
    p = load_preset("quiet_breathing")
    a = excursion(meshes[2000], p, 1)
    p.solver.dt /= 2
    b = excursion(meshes[2000], p, 1)
    for x, y in zip(a, b):
        assert abs(x - y) < 0.03 * y, (a, b)
