"""Painting regions without a window: ray pick, brush, undo, save, live relabelling."""
import numpy as np
import pytest

from taichi_diaphragm import regions as R
from taichi_diaphragm.config import Params
from taichi_diaphragm.gui.paint import PaintSession, brush, camera_ray, pick
from taichi_diaphragm.mesh.bundle import DiaphragmMesh
from taichi_diaphragm.sim import Simulation

from conftest import small_dome


def test_camera_ray_through_centre_and_corner():
    pose = ((0.0, -10.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    o, d = camera_ray((0.5, 0.5), pose, 60.0, 1.5)
    np.testing.assert_allclose(o, [0, -10, 0])
    np.testing.assert_allclose(d, [0, 1, 0], atol=1e-12)
    _, d = camera_ray((1.0, 1.0), pose, 60.0, 1.5)
    t = np.tan(np.radians(30))
    np.testing.assert_allclose(d, np.array([1.5 * t, 1.0, t]) / np.linalg.norm([1.5 * t, 1, t]))


def test_pick_hits_the_top_of_the_dome_from_above():
    m = small_dome()
    hit = pick(m.vertices, m.faces, (0.0, 0.0, 500.0), (0.0, 0.0, -1.0))
    assert hit is not None and hit[2] == pytest.approx(40.0, abs=0.5)   # apex of the top sheet
    assert pick(m.vertices, m.faces, (0.0, 0.0, 500.0), (0.0, 0.0, 1.0)) is None


def test_brush_paint_undo_and_save(tmp_path):
    m = small_dome()
    s = PaintSession(m.region)
    idx = brush(m.vertices, (0.0, 0.0, 40.0), 30.0)
    assert len(idx) > 5 and np.all(np.linalg.norm(m.vertices[idx] - [0, 0, 40], axis=1) <= 30)
    assert s.paint(idx, R.MUSCLE) > 0
    assert np.all(s.region[idx] == R.MUSCLE)
    assert s.paint(idx, R.MUSCLE) == 0, "repainting the same label is not a change"
    assert s.undo() and np.array_equal(s.region, m.region)
    assert not s.undo()
    s.paint(idx, R.STERNAL)
    path = s.save(m, tmp_path / "painted.npz")
    back = DiaphragmMesh.load(path)
    assert np.array_equal(back.region, s.region) and back.meta["painted"]


def test_painted_regions_apply_to_the_running_simulation():
    m = small_dome()
    p = Params()
    p.breathing.breath_force = 5.0
    sim = Simulation(m, p, arch="cpu", warn=lambda *_: None)
    sim.step(100)
    before = sim.positions()
    s = PaintSession(sim.regions)
    idx = brush(m.vertices, (0.0, 0.0, 40.0), 25.0)
    s.paint(idx, R.LUMBAR)                       # pin the top of the dome
    sim.set_regions(s.region)
    assert np.array_equal(sim.regions, s.region)
    sim.step(100)
    after = sim.positions()
    # pinned vertices sit at their rest position (lumbar: identity transform) ...
    np.testing.assert_allclose(after[idx], m.vertices[idx], atol=1e-4)
    assert np.abs(before[idx] - m.vertices[idx]).max() > 0.1, "they had moved before"
    # ... and the rest of the mesh kept running from where it was
    assert np.all(np.isfinite(after))
