"""Measurements: analytic cases for the displaced volume and the margin diameters."""
import numpy as np
import pytest

from taichi_diaphragm.metrics import Probes, displaced_volume_ml, measure, metric_names
from taichi_diaphragm.model import build_model

from conftest import small_dome


@pytest.fixture(scope="module")
def model():
    return build_model(small_dome())


@pytest.fixture(scope="module")
def linked():
    """The 2k procedural mesh: each bottom vertex linked to a top triangle (columns)."""
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    return build_model(generate_diaphragm(2000))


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


def test_zone_of_apposition_is_free_muscle_at_the_right_midaxillary_line(linked):
    """Ultrasound measures the zone of apposition at the midaxillary line: the columns
    are muscle, with a free bottom vertex, next to the right costal margin's most
    lateral point (it was the anterior margin next to ribs 8-9 before), a patch of a
    probe's size midway from front to back."""
    from taichi_diaphragm import regions as R
    from taichi_diaphragm.metrics import ZOA_MM

    model = linked
    p = Probes.from_model(model)
    assert len(p.zoa) > 3
    cols = model.columns[p.zoa]
    x = model.rest_positions
    assert np.all(model.column_tissue[p.zoa] == R.TISSUE_MUSCLE)
    assert model.free[cols[:, 0]].all()
    right = np.flatnonzero(np.isin(model.region, [R.costal_region("R", k)
                                                  for k in R.COSTAL_RIBS]))
    lateral = x[right[np.argmin(x[right, 0])]]             # the patient's right is -X
    assert np.linalg.norm(x[cols[:, 0]] - lateral, axis=1).max() < ZOA_MM
    at = x[cols[:, 0]]
    width, front, back = np.ptp(x[:, 0]), x[:, 1].min(), x[:, 1].max()
    assert np.all(at[:, 0] < x[:, 0].min() + 0.2 * width)
    # a probe's patch, midway from front to back
    assert front + 0.3 * (back - front) < at[:, 1].min() and \
        at[:, 1].max() < front + 0.7 * (back - front)


def test_zone_of_apposition_thickness_is_the_distance_to_the_top_plane(linked):
    """A column's thickness is the distance from its bottom vertex b to its top
    triangle's plane: moving each b by 0.5 mm along that plane's normal, away from it,
    thickens the wall by 0.5 mm, and moving it within a plane parallel to it changes
    nothing; a rigid motion keeps the thickness, and scaling the mesh scales it."""
    model = linked
    p = Probes.from_model(model)
    x = model.rest_positions
    cols = model.columns[p.zoa]
    b, t1, t2, t3 = (x[cols[:, k]] for k in range(4))
    n = np.cross(t2 - t1, t3 - t1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    side = np.sign(np.einsum("ij,ij->i", b - t1, n))[:, None]
    expected = np.mean(np.abs(np.einsum("ij,ij->i", b - t1, n)))
    assert 2.5 < expected < 3.5     # the procedural mesh's sheets are 3 mm apart

    def thickness(y):
        return measure(model, p, y, np.zeros_like(y), np.ones(len(y)))["zoa_thickness_mm"]

    assert thickness(x) == pytest.approx(expected, rel=1e-12)
    thicker = x.copy()
    thicker[cols[:, 0]] += 0.5 * side * n
    assert thickness(thicker) == pytest.approx(expected + 0.5, rel=1e-9)
    slid = x.copy()
    slid[cols[:, 0]] += 0.7 * np.cross(n, [0.0, 0.0, 1.0])   # in the plane's direction
    assert thickness(slid) == pytest.approx(expected, rel=1e-9)
    c, s = np.cos(0.7), np.sin(0.7)
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ \
        np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    assert thickness(x @ turn.T + [40.0, -7.0, 900.0]) == pytest.approx(expected, rel=1e-9)
    assert thickness(1.5 * x) == pytest.approx(1.5 * expected, rel=1e-12)


def test_no_links_no_zone_of_apposition():
    """Without the links between the sheets there are no columns to measure: no
    zoa_thickness_mm, rather than a column of zeros that reads as measured."""
    from taichi_diaphragm.metrics import zone_of_apposition

    mesh = small_dome()
    unlinked = build_model(type(mesh)(**{**mesh.__dict__, "links": np.zeros((0, 2), np.int32)}))
    assert not len(zone_of_apposition(unlinked))
    p = Probes.from_model(unlinked)
    x = unlinked.rest_positions
    assert "zoa_thickness_mm" not in measure(unlinked, p, x, np.zeros_like(x), np.ones(len(x)))
    assert "zoa_thickness_mm" not in metric_names(zoa=False)


def test_the_abdominal_pressure_of_a_push_along_the_normals_in_cmh2o(model):
    """Every supported vertex moved 5 mm along its normal towards the abdomen: the
    support reads k 5 (1 + 25 / d0^2) Pa, k = 40 Pa/mm, d0 = 120 mm, 203.5 Pa = 2.075
    cmH2O; moved 5 mm the other way, its negative; moved along the wall (normal to n),
    nothing. A units slip (Pa for cmH2O) or a lost stiffening term would show here."""
    from taichi_diaphragm.config import Params
    from taichi_diaphragm.metrics import abdominal_pressure, mean_abdominal_pressure_cmh2o

    p = Params()
    p.abdomen.support_stiffness, p.abdomen.support_stiffening = 40.0, 120.0
    rest, n = model.rest_positions, model.support_normal
    on = model.support_area_m2 > 0
    assert on.any()
    want = 40.0 * 5.0 * (1.0 + 25.0 / 120.0 ** 2)
    np.testing.assert_allclose(abdominal_pressure(model, rest + 5.0 * n, p)[on], want)
    assert mean_abdominal_pressure_cmh2o(model, rest + 5.0 * n, p) == pytest.approx(
        want / 98.0665)
    assert mean_abdominal_pressure_cmh2o(model, rest - 5.0 * n, p) == pytest.approx(
        -want / 98.0665)
    along = np.cross(n, [0.0, 0.0, 1.0])
    along[on] /= np.maximum(np.linalg.norm(along[on], axis=1, keepdims=True), 1e-12)
    flat = abdominal_pressure(model, rest + 5.0 * along, p)
    np.testing.assert_allclose(flat, 0.0, atol=1e-9)
    assert np.all(abdominal_pressure(model, rest + 5.0 * n, p)[~on] == 0.0)


def test_the_added_mass_is_shared_equally_by_the_free_vertices(model):
    """abdomen.added_mass (3 kg by default, which dominates the inertia) goes to the free
    vertices in equal shares and none to the attachments; every other test sets it to
    0, and the NumPy reference takes its masses from the same Model.masses."""
    from taichi_diaphragm.config import TissuesParams

    t = TissuesParams()
    m0, _, _ = model.masses(t, 0.0)
    m3, inv3, _ = model.masses(t, 3.0)
    extra = m3 - m0
    free = model.free
    np.testing.assert_allclose(extra[free], 3.0 / free.sum())
    assert np.all(extra[~free] == 0.0) and np.all(inv3[~free] == 0.0)
    assert extra.sum() == pytest.approx(3.0)
    # the wall's own mass, with one tissue: rho t times the mean of the sheets' areas
    # (each sheet carries half the wall)
    from taichi_diaphragm.mesh.geometry import face_normals

    t.tendon = t.muscle
    m0, _, _ = model.masses(t, 0.0)
    area_m2 = face_normals(model.rest_positions, model.faces)[1].sum() * 1e-6
    assert m0.sum() == pytest.approx(t.muscle.density * t.muscle.thickness * 1e-3
                                     * area_m2 / 2.0)
