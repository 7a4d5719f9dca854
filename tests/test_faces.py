"""solver.pressures: faces -- the pleural pressure on the superior sheet, the abdominal
one on the inferior sheet, carried through the wall by the links and a volume per link
column (taichi_diaphragm.through_thickness.ThroughThickness)."""
import functools

import numpy as np
import pytest

from taichi_diaphragm import Simulation, load_preset
from taichi_diaphragm.config import Params, PresetError, from_dict, to_dict
from taichi_diaphragm.mesh.bundle import BOTTOM, TOP
from taichi_diaphragm.mesh.procedural import generate_diaphragm
from taichi_diaphragm.model import COLUMN_VOLUME_FLOOR, build_model
from taichi_diaphragm.reference import ReferenceSimulation
from taichi_diaphragm.breaths import per_breath
from taichi_diaphragm.stability import UnstableTimeStep


@pytest.fixture(scope="module")
def mesh_2k():
    return generate_diaphragm(2000)


def signed_column_volumes(model, x):
    q = model.columns
    p0 = x[q[:, 0]]
    return np.einsum("ij,ij->i", x[q[:, 1]] - p0,
                     np.cross(x[q[:, 2]] - p0, x[q[:, 3]] - p0)) / 6.0


def test_loads_sit_on_their_faces(mesh_2k):
    wall, faces = build_model(mesh_2k, "wall"), build_model(mesh_2k, "faces")
    top, bottom = faces.sheet == TOP, faces.sheet == BOTTOM
    # the whole pleural load on the top sheet, the whole support under the bottom one
    assert faces.load_caudal[top, 2].sum() == pytest.approx(-1.0)
    assert np.all(faces.load_caudal[bottom] == 0) and np.all(faces.load_normal[bottom] == 0)
    assert np.all(faces.support_area_m2[top] == 0) and faces.support_area_m2[bottom].sum() > 0
    # the top sheet's normals point towards the abdomen, i.e. down on the dome
    dome = top & (faces.load_caudal[:, 2] < 0)
    assert np.all(faces.load_normal[dome, 2] <= 0)
    # the wall split puts half on each sheet
    assert wall.load_caudal[top, 2].sum() == pytest.approx(-0.5)
    # links come after the sheets' edges; every column is a bottom vertex under a top
    # triangle, linked to its three corners, with a positive rest volume
    assert not faces.edge_is_link[:faces.n_membrane_edges].any()
    assert faces.edge_is_link[faces.link_edges].all()
    c = faces.columns
    assert len(c) > 0.9 * (bottom.sum() - (~faces.free & bottom).sum()) * 0.9
    assert np.all(faces.sheet[c[:, 0]] == BOTTOM) and np.all(faces.sheet[c[:, 1:]] == TOP)
    assert np.allclose(signed_column_volumes(faces, faces.rest_positions), faces.column_volume)
    assert np.all(faces.column_volume > 0)
    links = {tuple(e) for e in np.sort(faces.edges[faces.link_edges], axis=1)}
    for b, *tri in c[:50]:
        assert all(tuple(sorted((b, t))) in links for t in tri)


def test_faces_preset_checks():
    p = Params()
    p.solver.pressures = "faces"
    p.solver.sweep = "gauss_seidel"
    with pytest.raises(PresetError, match="pressures: faces needs solver.constraints: xpbd, solver.sweep: jacobi"):
        from_dict(Params, to_dict(p))


def test_faces_refuses_a_large_dt(mesh_2k):
    p = load_preset("quiet_breathing")
    p.solver.pressures = "faces"
    with pytest.raises(UnstableTimeStep, match=r"solver.dt <= 0.0025"):
        Simulation(mesh_2k, p, arch="cpu", warn=lambda *_: None)


FACES_STEPS = 40


def _faces_case(modulus, size, force):
    """The mesh and parameters of a fast breath with the pressures on the faces."""
    mesh = generate_diaphragm(size)
    p = Params()
    p.solver.pressures, p.solver.dt = "faces", 0.0025
    p.breathing.breath_force, p.breathing.period, p.breathing.waveform = force, 0.2, "sine"
    p.tissues.muscle.constraint_modulus = p.tissues.tendon.constraint_modulus = modulus
    return mesh, p


@functools.lru_cache(maxsize=None)
def _faces_reference(modulus, size, force) -> np.ndarray:
    """NumPy's positions after FACES_STEPS steps of :func:`_faces_case`, once for the
    three schedules (3-7 s each)."""
    mesh, p = _faces_case(modulus, size, force)
    ref = ReferenceSimulation(build_model(mesh, "faces"), p)
    for _ in range(FACES_STEPS):
        ref.step()
    return ref.x


@pytest.mark.parametrize("schedule", ["serial", "split", "parallel"])
@pytest.mark.parametrize("modulus, size, force", [(60.0, 500, 40.0), (5.0, 2000, 10.0)],
                         ids=["stiff", "soft"])
def test_taichi_matches_numpy_faces_f64(schedule, modulus, size, force):
    """A fast breath with the pressures on the faces: every schedule gives NumPy's
    positions to 1e-9 mm in f64. With stiff columns (E_c 60 kPa, 500 mesh, 40 N) none
    reaches the volume floor. With soft ones (5 kPa, 2k mesh, 10 N) some are squeezed
    down to it (COLUMN_VOLUME_FLOOR V0) and none much further, and the sweeps hold the
    2k mesh's 41 attached columns at the floor again (116 times in these 40 steps)."""
    mesh, p = _faces_case(modulus, size, force)
    p.solver.schedule = schedule
    sim = Simulation(mesh, p, arch="cpu", precision="f64", warn=lambda *_: None)
    floored, lowest = 0, np.inf
    for _ in range(FACES_STEPS):
        sim.step(1)
        v = signed_column_volumes(sim.model, sim.positions()) / sim.model.column_volume
        floored, lowest = max(floored, int(np.sum(v < COLUMN_VOLUME_FLOOR + 1e-3))), \
            min(lowest, float(v.min()))
    ref_x = _faces_reference(modulus, size, force)
    moved = np.abs(ref_x - sim.model.rest_positions).max()
    assert moved > 0.2, f"the reference barely moved ({moved} mm): the comparison is void"
    err = np.abs(sim.positions() - ref_x).max()
    assert err < 1e-9, f"faces, {schedule}: Taichi f64 differs from NumPy by {err} mm"
    if modulus < 10.0:
        assert floored >= 3, f"only {floored} columns reached the floor: the test is void"
        assert lowest > 0.99 * COLUMN_VOLUME_FLOOR, f"a column was squeezed to {lowest:.3f} V0"
    else:
        assert lowest > 0.5, f"a column was squeezed to {lowest:.3f} V0"


def test_faces_converges_in_dt_and_never_inverts(mesh_2k):
    """Quiet breathing on the 2k mesh: the columns keep their orientation through the
    breath, the wall comes back to rest, and halving dt from 2.5 ms changes the
    excursion by under 3% (measured 0.4%), within 5% of the 'wall' split (measured 3%)."""
    def run(pressures, dt):
        p = load_preset("quiet_breathing")
        p.solver.pressures, p.solver.dt = pressures, dt
        sim = Simulation(mesh_2k, p, arch="cpu", warn=lambda *_: None)
        every = int(round(p.breathing.period / dt / 40))
        rows, lowest = [sim.metrics()], np.inf
        for _ in range(40):
            sim.step(every)
            rows.append(sim.metrics())
            if pressures == "faces":
                v = signed_column_volumes(sim.model, sim.positions())
                lowest = min(lowest, float(np.min(v / sim.model.column_volume)))
        b = per_breath(rows, p.breathing.period)[-1]
        return (b["dome_right_dz_mm_range"], b["dome_left_dz_mm_range"]), rows, lowest

    a, rows, lowest = run("faces", 0.0025)
    b, _, _ = run("faces", 0.00125)
    w, _, _ = run("wall", 0.0025)
    assert lowest > 0.0, "a column turned inside out"
    assert abs(rows[-1]["dome_right_dz_mm"]) < 0.1, "the dome did not come back to rest"
    for x, y, z in zip(a, b, w):
        assert abs(x - y) < 0.03 * y, (a, b)
        assert abs(x - z) < 0.05 * z, (a, w)


@pytest.mark.parametrize("through_thickness", [True, False])
def test_the_wall_never_turns_inside_out(through_thickness):
    """Quiet breathing on the default 6k mesh at dt 5 ms with the pressures on the wall:
    with the through-thickness element no column's volume changes sign; without it (the
    links relaxed by Jacobi with the rest) some do, which is what the element is for."""
    from taichi_diaphragm import default_mesh

    mesh = default_mesh()
    p = load_preset("quiet_breathing")
    p.solver.through_thickness = through_thickness
    sim = Simulation(mesh, p, arch="cpu", warn=lambda *_: None)
    columns = build_model(mesh, "faces")
    lowest = np.inf
    for _ in range(16):  # one breath, through the peak of inspiration
        sim.step(int(round(p.breathing.period / p.solver.dt / 16)))
        v = signed_column_volumes(columns, sim.positions()) / columns.column_volume
        lowest = min(lowest, float(v.min()))
    if through_thickness:
        assert lowest > 0.5, f"a column was squeezed to {lowest:.2f} of its volume or turned"
    else:
        assert lowest < 0.0, "no column turned inside out without the element"


@pytest.mark.parametrize("preset", ["deep_breathing", "deep_spontaneous"])
def test_deep_inspiration_stops_the_columns_at_the_volume_floor(preset):
    """The deep presets on the default mesh, through their peak (steps 380-800 of 2,000),
    every 5 steps: the contraction folds the wall at the costal attachments, where a
    column may have three of its corners on a rib. Those columns are squeezed against
    the volume floor and stop there (both: 0.200 V0), or a little under it where two of
    them need their shared corner on opposite sides (deep_spontaneous, when it turned
    the ribs three times Table 1's maxima: 0.13 V0). Without the floor one turned inside
    out in deep_breathing, to -0.02 of its volume, and three in that deep_spontaneous,
    to -1.12; with the floor but without the attached columns' passes, one still
    turned there, to -0.39, and with one pass to -0.11."""
    from taichi_diaphragm import default_mesh

    mesh = default_mesh()
    p = load_preset(preset)
    sim = Simulation(mesh, p, arch="cpu", warn=lambda *_: None)
    columns = build_model(mesh, "faces")
    lowest = np.inf
    for _ in range(200):  # steps 5 .. 1,000, every 5
        sim.step(5)
        v = signed_column_volumes(columns, sim.positions()) / columns.column_volume
        lowest = min(lowest, float(v.min()))
    assert 0.5 * COLUMN_VOLUME_FLOOR < lowest < 1.5 * COLUMN_VOLUME_FLOOR, \
        f"the lowest column kept {lowest:.3f} of its volume (the floor is {COLUMN_VOLUME_FLOOR})"


def test_switching_pressures_while_running_rebuilds_the_loads(mesh_2k):
    p = load_preset("quiet_breathing")
    p.solver.dt = 0.0025
    sim = Simulation(mesh_2k, p, arch="cpu", warn=lambda *_: None)
    sim.step(20)
    x = sim.positions()
    q = load_preset("quiet_breathing")
    q.solver.dt, q.solver.pressures = 0.0025, "faces"
    assert sim.set_params(q)
    top = sim.model.sheet == TOP
    assert sim.model.pressures == "faces"
    assert np.all(sim.model.load_caudal[~top] == 0) and np.all(sim.model.support_area_m2[top] == 0)
    assert np.array_equal(sim.positions(), x), "the state must survive the rebuild"
    assert sim.through_thickness_element() is not None
    sim.step(20)
    assert np.isfinite(sim.positions()).all()
    # a Simulation built from a Model cannot rebuild its loads: it says so
    bare = Simulation(build_model(mesh_2k), p, arch="cpu", warn=lambda *_: None)
    with pytest.raises(ValueError, match="cannot rebuild its loads"):
        bare.set_params(q)
