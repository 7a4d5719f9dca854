"""taichi_diaphragm.fields: on Vulkan in f64, a 4-byte field of odd length no longer
shifts the f64 field after it onto its own last element (taichi-dev/taichi#8803); the
points keep their fourth lane 0; vertex indices take 2 bytes on the CPU where they fit."""
import subprocess
import sys

import numpy as np
import pytest
import taichi as ti

from taichi_diaphragm.backend import init_backend
from taichi_diaphragm.fields import (POINT_LANES, point_field, points_from_numpy, points_to_numpy,
                                     vertex_index_type)

_SCRIPT = """
import sys
import taichi as ti
ti.init(arch=ti.vulkan, default_fp=ti.f64, log_level=ti.ERROR)
from taichi_diaphragm.fields import field
make = {"raw": lambda dtype, shape: ti.field(dtype, shape=shape),
        "padded": field}[sys.argv[1]]
flag = make(ti.i32, ())          # 4 B: the next field would start at 4 mod 8
ints = make(ti.i32, 1000)        # 4,000 B
doubles = make(float, 1000)      # f64


@ti.kernel
def write():
    for i in doubles:
        doubles[i] = 1.0


ints.fill(7)
flag[None] = 5
write()
print(ints.to_numpy()[-1], flag[None], doubles.to_numpy().min())
"""


def _run(script, kind: str) -> list[float]:
    r = subprocess.run([sys.executable, str(script), kind], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return [float(v) for v in r.stdout.split()[-3:]]


def test_padded_fields_keep_f64_fields_off_their_neighbours_on_vulkan(tmp_path):
    script = tmp_path / "layout.py"  # a file: Taichi reads a kernel's source from it
    script.write_text(_SCRIPT)
    raw_last, _, raw_doubles = _run(script, "raw")
    # the upstream bug, shown so that this test cannot pass for want of it: writing
    # the doubles clears the last int (the low half of 1.0). If it stops, Taichi has
    # fixed #8803, and fields.py can go.
    assert raw_doubles == 1.0 and raw_last == 0.0, "taichi-dev/taichi#8803 looks fixed"
    last, flag, doubles = _run(script, "padded")
    assert (last, flag, doubles) == (7.0, 5.0, 1.0)


def _point_fields(*holders):
    """(name, field) of every float field of four lanes that ``holders`` hold."""
    from taichi.lang.matrix import MatrixField

    return [(name, f) for h in holders for name, f in vars(h).items()
            if isinstance(f, MatrixField) and f.n == POINT_LANES and f.m == 1
            and f.dtype in (ti.f32, ti.f64)]


@pytest.mark.parametrize("schedule", ["serial", "split", "parallel"])
def test_every_point_keeps_a_zero_fourth_lane_while_it_breathes(schedule):
    """Positions and accumulators are points (x, y, z, 0): after 40 steps of quiet
    breathing from rest, with the attachments moving and the through-thickness element
    on, every point field of the solver has exactly 0 in its fourth lane, so its norms
    and dot products are those of (x, y, z); and the state reads back as (N, 3)."""
    from taichi_diaphragm.config import load_preset
    from taichi_diaphragm.mesh.procedural import generate_diaphragm
    from taichi_diaphragm.sim import Simulation

    p = load_preset("quiet_breathing")
    p.solver.schedule = schedule
    sim = Simulation(generate_diaphragm(500), p, arch="cpu", precision="f32",
                     warn=lambda *_: None)
    sim.step(40)
    sim.forces()  # fills the inspection field too
    fields = _point_fields(sim.solver)
    names = {name for name, _ in fields}
    assert {"x", "x_prev", "force"} <= names
    assert {"serial": {"dx"}, "split": {"dx", "dx2"}, "parallel": {"v", "x_pred"}}[
        schedule] <= names
    for name, f in fields:
        lanes = f.to_numpy()
        assert np.isfinite(lanes).all() and np.count_nonzero(lanes[:, 3]) == 0, name
    x = sim.positions()
    assert x.shape == (sim.model.n_vertices, 3)
    assert np.abs(x - sim.model.rest_positions).max() > 0.1  # it moved


def test_points_move_to_and_from_numpy_as_n_by_3():
    init_backend("cpu")
    f = point_field(ti.f32, shape=5)
    a = np.arange(15, dtype=np.float32).reshape(5, 3)
    points_from_numpy(f, a)
    np.testing.assert_array_equal(points_to_numpy(f), a)
    assert np.count_nonzero(f.to_numpy()[:, 3]) == 0
    for bad in (np.zeros((5, 4)), np.zeros((4, 3)), np.zeros(15)):
        with pytest.raises(ValueError, match=r"expected \(5, 3\) positions"):
            points_from_numpy(f, bad)


def test_vertex_indices_take_two_bytes_on_the_cpu_where_they_fit():
    """u16 below 65,536 vertices on the CPU, i32 from there; the serial schedule's edge
    list holds the ends (and the links' ends) in that type, all of them."""
    from taichi_diaphragm.mesh.procedural import generate_diaphragm
    from taichi_diaphragm.model import build_model
    from taichi_diaphragm.serial import SerialSolver, tissue_order

    init_backend("cpu")
    assert vertex_index_type(65_535) == ti.u16 and vertex_index_type(65_536) == ti.i32
    m = build_model(generate_diaphragm(500))
    s = SerialSolver(m)
    assert s.edge_ends.dtype == ti.u16
    np.testing.assert_array_equal(s.edge_ends.to_numpy(), m.edges[tissue_order(m)])
