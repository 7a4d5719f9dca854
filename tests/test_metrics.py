"""Measurements: analytic cases for the displaced volume and the margin diameters."""
import numpy as np
import pytest

from taichi_diaphragm.metrics import Probes, displaced_volume_ml, measure, metric_names
from taichi_diaphragm.model import build_model

from conftest import small_dome


@pytest.fixture(scope="module")
def model():
    return build_model(small_dome())


def test_displaced_volume_of_a_translation_is_projected_area_times_distance(model):
    p = Probes.from_model(model)
    x = model.rest_positions
    a, b, c = (x[p.top_faces[:, k]] for k in range(3))
    projected = 0.5 * np.cross(b - a, c - a)[:, 2].sum()          # mm^2, top faces face +Z
    assert projected > 0
    assert displaced_volume_ml(x, x - [0, 0, 10.0], p.top_faces) == pytest.approx(
        projected * 10.0 / 1000.0, rel=1e-9)
    assert displaced_volume_ml(x, x + [0, 0, 4.0], p.top_faces) == pytest.approx(
        -projected * 4.0 / 1000.0, rel=1e-9)
    # a sideways slide sweeps no volume
    assert abs(displaced_volume_ml(x, x + [7.0, -3.0, 0.0], p.top_faces)) < 1e-9 * projected


def test_displaced_volume_of_a_dome_pushed_flat(model):
    """Flattening the small dome, the paraboloid z = h (1 - r^2/a^2) with h = 40 mm and
    a = 100 mm, onto its rim plane displaces its volume, pi a^2 h / 2."""
    p = Probes.from_model(model)
    x = model.rest_positions.copy()
    top = model.sheet == 0
    flat = x.copy()
    flat[top, 2] = 0.0
    v = displaced_volume_ml(x, flat, p.top_faces)
    expected = np.pi * 100.0 ** 2 * 40.0 / 2 / 1000.0
    assert v == pytest.approx(expected, rel=0.03)   # the mesh is a coarse polygon


def test_margin_diameters_and_regions(model):
    p = Probes.from_model(model)
    x = model.rest_positions.copy()
    x[p.costal, 0] *= 1.1                                            # costal ring 10% wider
    m = measure(model, p, x, np.zeros_like(x), np.ones(len(x)))
    rest_width = np.ptp(model.rest_positions[p.costal, 0])
    assert m["costal_lateral_diameter_change_mm"] == pytest.approx(0.1 * rest_width)
    assert set(metric_names()) >= {k for k in m}
    names = [k for k in metric_names() if k in m]   # measure's own keys, in that order
    assert list(m) == names, list(m)
    assert len(p.regional) == 6 and all(len(v) for v in p.regional.values())
    x = model.rest_positions.copy()
    x[p.regional["posterior_left"], 2] -= 5.0
    m = measure(model, p, x, np.zeros_like(x), np.ones(len(x)))
    assert m["regional_posterior_left_dz_mm"] == pytest.approx(-5.0)
    assert m["regional_anterior_right_dz_mm"] == 0.0
