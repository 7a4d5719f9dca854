"""The two schedules of the step (``solver.schedule``): which one runs, and that they
compute the same thing. Their agreement with the NumPy reference is in
test_reference.py and test_faces.py."""
import numpy as np
import pytest

from taichi_diaphragm.config import Params, PresetError, from_dict, load_preset, to_dict
from taichi_diaphragm.model import build_model
from taichi_diaphragm.serial import packed_degrees
from taichi_diaphragm.sim import SERIAL_MAX_VERTICES, Simulation, pick_schedule

from conftest import small_dome


def test_auto_picks_serial_for_small_meshes_on_the_cpu_only():
    s = Params().solver
    assert s.schedule == "auto"
    assert pick_schedule(s, 7000, "x64") == "serial"
    assert pick_schedule(s, SERIAL_MAX_VERTICES, "arm64") == "serial"
    assert pick_schedule(s, SERIAL_MAX_VERTICES + 1, "x64") == "parallel"
    for gpu in ("cuda", "vulkan", "metal"):
        assert pick_schedule(s, 7000, gpu) == "parallel", gpu
    s.sweep = "gauss_seidel"
    assert pick_schedule(s, 7000, "x64") == "parallel", "Gauss-Seidel runs parallel only"
    s.sweep, s.schedule = "jacobi", "parallel"
    assert pick_schedule(s, 10, "x64") == "parallel"
    s.schedule = "serial"
    assert pick_schedule(s, 10**6, "cuda") == "serial", "an explicit choice is kept"


def test_serial_gauss_seidel_is_refused_with_the_fix():
    d = to_dict(Params())
    d["solver"].update(schedule="serial", sweep="gauss_seidel")
    with pytest.raises(PresetError, match=r"solver.schedule: serial runs Jacobi sweeps only"):
        from_dict(Params, d)
    d["solver"]["schedule"] = "fastest"
    with pytest.raises(PresetError, match=r"solver.schedule.*auto, serial, parallel"):
        from_dict(Params, d)


def test_packed_degrees_count_each_tissue():
    model = build_model(small_dome())
    packed = packed_degrees(model)
    tendon = model.edge_tissue == 1
    for i in (0, 5, 100, model.n_vertices - 1):
        incident = np.any(model.edges == i, axis=1)
        assert packed[i] & 0xFFFF == np.sum(incident & ~tendon)
        assert packed[i] >> 16 == np.sum(incident & tendon)
    assert np.array_equal((packed & 0xFFFF) + (packed >> 16), np.diff(model.adj_ptr))


def _sim(schedule: str, mesh, precision="f64", **solver):
    p = load_preset("quiet_breathing")
    p.solver.schedule = schedule
    for k, v in solver.items():
        setattr(p.solver, k, v)
    return Simulation(mesh, p, arch="cpu", precision=precision, warn=lambda *_: None)


def test_forces_health_and_relaxation_agree_between_schedules():
    """The inspection forces, the health check and the CDM alone give the same numbers
    on both schedules, from the same state."""
    mesh = small_dome()
    a, b = _sim("serial", mesh), _sim("parallel", mesh)
    assert (a.schedule, b.schedule) == ("serial", "parallel")
    for s in (a, b):
        s.step(30)
    np.testing.assert_allclose(a.positions(), b.positions(), rtol=0, atol=1e-9)
    fa, fb = a.forces(), b.forces()
    assert np.abs(fa).max() > 1.0, "the forces are not exercised"
    np.testing.assert_allclose(fa, fb, rtol=1e-9, atol=1e-9)
    for s in (a, b):
        s.solver.measure_health()
    assert float(a.solver.max_strain[None]) > 0.0
    assert float(a.solver.max_strain[None]) == pytest.approx(float(b.solver.max_strain[None]),
                                                             rel=1e-12)
    for s in (a, b):
        s.relax_positions(2, 5)
    np.testing.assert_allclose(a.positions(), b.positions(), rtol=0, atol=1e-9)


def test_switching_the_schedule_while_running_keeps_the_state():
    """Gauss-Seidel sweeps need the parallel schedule: switching to them while running
    on auto swaps the solver and keeps positions and velocities; back to Jacobi swaps
    again, and the run goes on as if it had never switched."""
    mesh = small_dome()
    sim, ref = _sim("auto", mesh), _sim("auto", mesh)
    assert sim.schedule == "serial"
    sim.step(20)
    ref.step(20)
    x, v = sim.positions(), sim.velocities()
    p = sim.params
    p.breathing.instant_change = True
    p.solver.sweep = "gauss_seidel"
    sim.set_params(p)
    assert sim.schedule == "parallel"
    np.testing.assert_array_equal(sim.positions(), x)
    np.testing.assert_array_equal(sim.velocities(), v)
    p.solver.sweep = "jacobi"
    sim.set_params(p)
    assert sim.schedule == "serial"
    sim.step(20)
    ref.step(20)
    np.testing.assert_allclose(sim.positions(), ref.positions(), rtol=0, atol=1e-12)


def test_attachments_follow_their_transform_exactly_on_both_schedules():
    mesh = small_dome()
    for schedule in ("serial", "parallel"):
        sim = _sim(schedule, mesh)
        sim.step(37)
        kin = sim.model.kinematic
        t = sim.control.transforms[sim.model.region[kin]]
        rest = sim.model.rest_positions[kin]
        want = np.einsum("nij,nj->ni", t[:, :, :3], rest) + t[:, :, 3]
        np.testing.assert_allclose(sim.positions()[kin], want, rtol=0, atol=1e-12,
                                   err_msg=schedule)


def test_dependency_order_changes_no_sweep_result():
    """A serial Gauss-Seidel sweep in the order of :func:`order_by_dependency` gives the
    same positions, to the bit, as in the given order (projections that share no vertex
    commute), and consecutive constraints of the reordered list mostly share none."""
    from taichi_diaphragm.model import order_by_dependency

    rng = np.random.default_rng(3)
    n = 300
    rows = np.sort(rng.integers(0, n, (900, 2)), axis=1)
    rows = rows[rows[:, 0] != rows[:, 1]]
    rest = rng.uniform(0.5, 2.0, len(rows))
    x0 = rng.normal(0.0, 1.0, (n, 3))

    def sweep(order):
        x = x0.copy()
        for r in order:
            i, j = rows[r]
            d = x[i] - x[j]
            length = np.sqrt(d @ d)
            c = 0.5 * (length - rest[r]) / length * d
            x[i] -= c
            x[j] += c
        return x

    order = order_by_dependency(rows)
    assert sorted(order.tolist()) == list(range(len(rows)))
    assert not np.array_equal(order, np.arange(len(rows))), "the test must reorder"
    assert np.array_equal(sweep(order), sweep(np.arange(len(rows))))
    r = rows[order]
    shared = np.mean([len(set(a) & set(b)) > 0 for a, b in zip(r[:-1], r[1:])])
    given = np.mean([len(set(a) & set(b)) > 0 for a, b in zip(rows[:-1], rows[1:])])
    assert shared <= given


def test_the_model_lists_links_and_columns_in_dependency_order():
    from taichi_diaphragm.mesh.procedural import generate_diaphragm
    from taichi_diaphragm.model import dependency_levels

    model = build_model(generate_diaphragm(500))
    for rows in (model.edges[model.link_edges], model.columns):
        assert len(rows) > 100
        levels = dependency_levels(rows)
        assert np.array_equal(np.concatenate(levels), np.arange(len(rows))), \
            "already in level order: reordering again changes nothing"
        shared = sum(len(set(a) & set(b)) > 0 for a, b in zip(rows[:-1], rows[1:]))
        assert shared <= len(levels) - 1, "neighbours in the list share a vertex only " \
            "where one level ends"
        assert len(levels) < len(rows) / 4


@pytest.mark.parametrize("schedule", ["serial", "parallel"])
def test_a_non_finite_position_is_caught_and_rolled_back(schedule):
    """One NaN position is reported as such at the next health check, on both
    schedules, and the state goes back to the last good one."""
    from taichi_diaphragm.stability import SimulationDiverged

    sim = _sim(schedule, small_dome())
    sim.step(10)
    good = sim.positions()
    x = good.copy()
    x[int(np.flatnonzero(sim.model.free)[3])] = np.nan
    sim.solver.x.from_numpy(x)
    with pytest.raises(SimulationDiverged, match="non-finite positions"):
        sim.step(10)
    assert sim.step_count == 10
    np.testing.assert_array_equal(sim.positions(), good)
