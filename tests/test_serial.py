"""The two schedules of the step (``solver.schedule``): which one runs, and that they
compute the same thing. Their agreement with the NumPy reference is in
test_reference.py and test_faces.py."""
import copy

import numpy as np
import pytest

from taichi_diaphragm.config import Params, PresetError, from_dict, load_preset, to_dict
from taichi_diaphragm import regions as R
from taichi_diaphragm.fields import points_from_numpy
from taichi_diaphragm.model import build_model
from taichi_diaphragm.serial import packed_degrees, tissue_order
from taichi_diaphragm.sim import SERIAL_MAX_VERTICES, Simulation, pick_schedule

from conftest import small_dome


def test_auto_picks_serial_then_split_on_the_cpu_only():
    s = Params().solver
    assert s.schedule == "auto"
    assert pick_schedule(s, 2000, "x64", 2) == "serial"
    assert pick_schedule(s, SERIAL_MAX_VERTICES, "arm64", 2) == "serial"
    assert pick_schedule(s, SERIAL_MAX_VERTICES + 1, "x64", 2) == "split"
    assert pick_schedule(s, 10**6, "x64", 1) == "serial", "split needs two threads"
    for gpu in ("cuda", "vulkan", "metal"):
        assert pick_schedule(s, 7000, gpu) == "parallel", gpu
        assert pick_schedule(s, 10**6, gpu) == "parallel", gpu
    s.sweep = "gauss_seidel"
    assert pick_schedule(s, 7000, "x64") == "parallel", "Gauss-Seidel runs parallel only"
    assert pick_schedule(s, 10**6, "x64") == "parallel", "Gauss-Seidel runs parallel only"
    s.sweep, s.schedule = "jacobi", "parallel"
    assert pick_schedule(s, 10, "x64") == "parallel"
    s.schedule = "serial"
    assert pick_schedule(s, 10**6, "cuda") == "serial", "an explicit choice is kept"


@pytest.mark.parametrize("schedule", ["serial", "split"])
def test_gauss_seidel_on_the_edge_loops_is_refused_with_the_fix(schedule):
    d = to_dict(Params())
    d["solver"].update(schedule=schedule, sweep="gauss_seidel")
    with pytest.raises(PresetError,
                       match=rf"solver.schedule: {schedule} runs Jacobi sweeps only.*auto or "
                             "parallel, or solver.sweep: jacobi"):
        from_dict(Params, d)
    d["solver"]["schedule"] = "fastest"
    with pytest.raises(PresetError, match=r"solver.schedule.*auto, serial, split, parallel"):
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


def test_tissue_order_lists_the_sheets_muscle_then_tendon_then_the_links():
    model = build_model(small_dome())
    order, sheets = tissue_order(model), model.n_sheet_edges
    assert 0 < sheets < model.n_edges, "the mesh needs sheets and links"
    assert np.array_equal(np.sort(order), np.arange(model.n_edges))
    tendon = model.edge_tissue[order[:sheets]] == R.TISSUE_TENDON
    n_muscle = int(np.sum(~tendon))
    assert 0 < n_muscle < sheets, "the sheets need both tissues"
    assert not tendon[:n_muscle].any() and tendon[n_muscle:].all()
    for part in (order[:n_muscle], order[n_muscle:sheets]):
        assert np.all(np.diff(part) > 0), "each tissue keeps the model's order"
    assert np.array_equal(order[sheets:], model.link_edges), "the links stay last"


def _sim(schedule: str, mesh, precision="f64", **solver):
    p = load_preset("quiet_breathing")
    p.solver.schedule = schedule
    for k, v in solver.items():
        setattr(p.solver, k, v)
    return Simulation(mesh, p, arch="cpu", precision=precision, warn=lambda *_: None)


@pytest.mark.parametrize("other", ["split", "parallel"])
def test_forces_health_and_relaxation_agree_between_schedules(other):
    """The inspection forces, the health check and the CDM alone give the same numbers
    on the serial schedule and the others, from the same state."""
    mesh = small_dome()
    a, b = _sim("serial", mesh), _sim(other, mesh)
    assert (a.schedule, b.schedule) == ("serial", other)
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
    v = a.velocities()
    for s in (a, b):  # the solvers' own passes, which then set v = (x - x_prev) / dt
        s.solver.start_from_positions()
        s.solver.relax(2, 5, 1.0, s.params.solver.dt)
    assert np.abs(a.velocities() - v).max() > 1e-3, "the velocities were not set"
    np.testing.assert_allclose(a.velocities(), b.velocities(), rtol=0, atol=1e-7)


@pytest.mark.parametrize("constraints,through", [("xpbd", True), ("xpbd", False),
                                                 ("cdm", False)])
def test_the_split_schedule_steps_as_the_serial_one(constraints, through):
    """Each half of the edges on a thread of its own, into its own accumulator: the
    serial schedule's positions and velocities to rounding, with the through-thickness
    element or without, XPBD or the CDM."""
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    mesh = generate_diaphragm(500)  # linked: two sheets
    a, b = (_sim(s, mesh, constraints=constraints, through_thickness=through)
            for s in ("serial", "split"))
    assert (a.through_thickness_element() is None) == (not through)
    for sim in (a, b):
        sim.step(40)
    assert np.abs(a.positions() - mesh.vertices).max() > 0.1, "the dome moved"
    np.testing.assert_allclose(b.positions(), a.positions(), rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.velocities(), a.velocities(), rtol=0, atol=1e-7)


SPLIT_ON_ONE_THREAD = """
import sys
import numpy as np
from taichi_diaphragm.backend import init_backend
init_backend("cpu", "f64", threads=1)
from taichi_diaphragm.config import load_preset
from taichi_diaphragm.mesh.procedural import generate_diaphragm
from taichi_diaphragm.sim import Simulation
p = load_preset("quiet_breathing")
p.solver.schedule = "split"
sim = Simulation(generate_diaphragm(500), p, arch="cpu", precision="f64", warn=print)
sim.step(30)
np.save(sys.argv[1], sim.positions())
"""


@pytest.mark.parametrize("schedule", ["serial", "split"])
def test_new_tendon_reorders_the_edges_and_the_step_agrees_with_parallel(schedule):
    """Painting tendon over muscle while running gives the edge loops a new tissue order
    in the same fields; they go on giving the parallel schedule's positions, on the
    passes that relax both tissues and on those that relax the tendon alone."""
    mesh = small_dome()
    a, b = _sim(schedule, mesh), _sim("parallel", mesh)
    for s in (a, b):
        s.step(20)
    tendon_from = int(a.solver.tendon_from[None])
    region = a.regions.copy()
    region[(region == R.MUSCLE) & (mesh.vertices[:, 0] > 0.0)] = R.CENTRAL_TENDON
    for s in (a, b):
        s.set_regions(region)
        s.step(30)
    assert int(a.solver.tendon_from[None]) < tendon_from, "no muscle edge became tendon"
    assert np.abs(a.positions() - mesh.vertices).max() > 1.0, "nothing moved"
    np.testing.assert_allclose(a.positions(), b.positions(), rtol=0, atol=1e-9)


def test_the_split_schedule_gives_the_same_bits_on_one_thread_and_after_a_wrap(tmp_path):
    """The two workers claim the phases' halves as they come, so which thread did what
    varies from run to run; the positions must not. On one CPU thread the first worker
    does every task and the second finds them done (no dead-lock: the subprocess has a
    time limit). The phase numbers start again past PHASE_WRAP without a change."""
    import subprocess
    import sys

    from taichi_diaphragm.backend import current_threads
    from taichi_diaphragm.mesh.procedural import generate_diaphragm
    from taichi_diaphragm.split import PHASE_WRAP

    assert current_threads() is None or current_threads() >= 2, "needs the two workers"
    out = tmp_path / "one_thread.npy"
    subprocess.run([sys.executable, "-c", SPLIT_ON_ONE_THREAD, str(out)], check=True,
                   timeout=300)
    mesh = generate_diaphragm(500)
    runs = [_sim("split", mesh) for _ in range(2)]
    runs[1].solver.phase_gen[None] = PHASE_WRAP - 100  # wraps within the first block
    for sim in runs:
        sim.step(30)
    assert 0 < runs[1].solver.phase_gen[None] < PHASE_WRAP // 2, "the numbers wrapped"
    assert np.abs(runs[0].positions() - mesh.vertices).max() > 0.1, "the dome moved"
    np.testing.assert_array_equal(runs[1].positions(), runs[0].positions())
    np.testing.assert_array_equal(np.load(out), runs[0].positions())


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


def test_switching_to_the_split_schedule_while_running_goes_on_as_serial():
    """A slider or preset may pick ``solver.schedule: split`` mid-run: the state moves to
    the new solver, and the run goes on as the serial one would, to rounding."""
    mesh = small_dome()
    sim, ref = _sim("serial", mesh), _sim("serial", mesh)
    for s in (sim, ref):
        s.step(15)
    x, v = sim.positions(), sim.velocities()
    p = sim.params
    p.breathing.instant_change = True
    p.solver.schedule = "split"
    assert sim.set_params(p) is True
    assert sim.schedule == "split"
    np.testing.assert_array_equal(sim.positions(), x)
    np.testing.assert_array_equal(sim.velocities(), v)
    for s in (sim, ref):
        s.step(25)
    assert np.abs(ref.positions() - x).max() > 0.01, "the dome moved"
    np.testing.assert_allclose(sim.positions(), ref.positions(), rtol=0, atol=1e-9)


def test_attachments_follow_their_transform_exactly_on_every_schedule():
    mesh = small_dome()
    for schedule in ("serial", "split", "parallel"):
        sim = _sim(schedule, mesh)
        sim.step(37)
        kin = sim.model.kinematic
        t = sim.control.transforms[sim.model.region[kin]]
        rest = sim.model.rest_positions[kin]
        want = np.einsum("nij,nj->ni", t[:, :, :3], rest) + t[:, :, 3]
        np.testing.assert_allclose(sim.positions()[kin], want, rtol=0, atol=1e-12,
                                   err_msg=schedule)


@pytest.mark.parametrize("schedule", ["serial", "split", "parallel"])
def test_a_block_of_steps_gives_its_steps_one_at_a_time(schedule):
    """``step(n)`` runs blocks of up to 10 steps (one launch on the serial schedule);
    the positions, the velocities, the lung model and a parameter change that waits for
    the period boundary inside a block come out as with ``step(1)`` n times."""
    mesh = small_dome()
    runs = []
    for block in (True, False):
        p = load_preset("pressure_support")
        p.solver.schedule = schedule
        p.breathing.period = 43 * p.solver.dt  # boundaries at steps 43 and 86, mid-block
        sim = Simulation(mesh, p, arch="cpu", precision="f64", warn=lambda *_: None)
        sim.step(3) if block else [sim.step(1) for _ in range(3)]
        q = copy.deepcopy(sim.params)
        q.breathing.instant_change = False
        q.tissues.tendon.relaxations = 3
        q.ventilation.support_pressure = 8.0
        assert sim.set_params(q) is False
        if block:
            sim.step(38)
            assert sim.pending_params is not None, "applied before the boundary"
            sim.step(54)
        else:
            for k in range(92):
                sim.step(1)
                assert (sim.pending_params is None) == (sim.step_count >= 43), k
        assert sim.pending_params is None and sim.params.tissues.tendon.relaxations == 3
        runs.append((sim.positions(), sim.velocities(), sim.lung.state.volume,
                     sim.step_count, sim.phase, sim.control.load_normal))
    (xa, va, *rest_a), (xb, vb, *rest_b) = runs
    assert np.abs(xa - mesh.vertices).max() > 0.1, "the dome moved"
    np.testing.assert_array_equal(xa, xb)
    np.testing.assert_array_equal(va, vb)
    assert rest_a == rest_b


def _project(x, rows, rest):
    """Distance projections of ``rows`` (r, 2) at once from the same ``x``: the same
    arithmetic per row whether the rows come one at a time or many together."""
    d = x[rows[:, 0]] - x[rows[:, 1]]
    length = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
    c = (0.5 * (length - rest) / length)[:, None] * d
    x[rows[:, 0]] -= c
    x[rows[:, 1]] += c


def test_a_serial_sweep_in_colour_order_equals_one_projection_per_colour():
    """Listed by :func:`order_by_colour`, the constraints of a colour share no vertex,
    so a serial Gauss-Seidel sweep gives, to the bit, what projecting each colour at
    once (a GPU's launch per colour) gives; rows of any width are coloured."""
    from taichi_diaphragm.model import order_by_colour

    rng = np.random.default_rng(3)
    n = 300
    rows = np.sort(rng.integers(0, n, (900, 2)), axis=1)
    rows = rows[rows[:, 0] != rows[:, 1]]
    rest = rng.uniform(0.5, 2.0, len(rows))
    x0 = rng.normal(0.0, 1.0, (n, 3))
    order, ptr = order_by_colour(rows, n)
    assert sorted(order.tolist()) == list(range(len(rows)))
    assert ptr[0] == 0 and ptr[-1] == len(rows) and np.all(np.diff(ptr) > 0)
    rows, rest = rows[order], rest[order]
    serial = x0.copy()
    for r in range(len(rows)):
        _project(serial, rows[r:r + 1], rest[r:r + 1])
    coloured = x0.copy()
    for lo, hi in zip(ptr[:-1], ptr[1:]):
        ends = rows[lo:hi].ravel()
        assert len(np.unique(ends)) == len(ends), "a colour's rows share a vertex"
        _project(coloured, rows[lo:hi], rest[lo:hi])
    assert np.array_equal(serial, coloured)
    quads = rng.integers(0, n, (200, 4))
    quads = quads[[len(set(q)) == 4 for q in quads.tolist()]]
    order, ptr = order_by_colour(quads, n)
    for lo, hi in zip(ptr[:-1], ptr[1:]):
        v = quads[order[lo:hi]].ravel()
        assert len(np.unique(v)) == len(v)


def test_the_model_lists_links_and_columns_by_colour():
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    model = build_model(generate_diaphragm(500))
    for rows, ptr in ((model.edges[model.link_edges], model.link_colour_ptr),
                      (model.columns, model.column_colour_ptr)):
        assert len(rows) > 100 and ptr[0] == 0 and ptr[-1] == len(rows)
        assert len(ptr) - 1 <= 12, "a handful of colours: a handful of launches a sweep"
        for lo, hi in zip(ptr[:-1], ptr[1:]):
            v = rows[lo:hi].ravel()
            assert len(np.unique(v)) == len(v), "two constraints of a colour share a vertex"


def test_the_attached_columns_most_attached_first_colour_by_colour():
    """Model.attached_columns lists exactly the columns with one to three corners on an
    attachment, three first, then two, then one, each count colour by colour (no two
    of a colour share a vertex); a running simulation's element takes the new list
    when regions are painted, in the same fields."""
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    mesh = generate_diaphragm(500)
    sim = _sim("serial", mesh)
    m, through = sim.model, sim.through_thickness_element()
    ids, ptr = m.attached_columns()
    attached = (~m.free[m.columns]).sum(axis=1)
    assert sorted(ids) == sorted(np.flatnonzero((attached > 0) & (attached < 4)))
    assert len(ids) >= 5 and np.all(np.diff(attached[ids]) <= 0)
    assert ptr[0] == 0 and ptr[-1] == len(ids) and np.all(np.diff(ptr) > 0)
    for lo, hi in zip(ptr[:-1], ptr[1:]):
        corners = m.columns[ids[lo:hi]].ravel()
        assert len(np.unique(corners)) == len(corners), "a colour shares a vertex"
        assert len(np.unique(attached[ids[lo:hi]])) == 1, "a colour mixes counts"
    assert through.n_attached[None] == len(ids)
    region = sim.regions.copy()
    near = np.flatnonzero(m.free & (m.region == R.MUSCLE))
    region[near[::3]] = R.STERNAL  # a third of the muscle becomes attachment
    sim.set_regions(region)
    assert sim.through_thickness_element() is through
    ids2, ptr2 = sim.model.attached_columns()
    assert len(ids2) != len(ids) and through.n_attached[None] == len(ids2)
    np.testing.assert_array_equal(through.attached.to_numpy()[:len(ids2)], ids2)
    assert through.attached_colours == ptr2.tolist()


def test_a_mesh_without_links_gets_no_colours():
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    model = build_model(generate_diaphragm(500, link=False))
    assert len(model.link_edges) == 0 and len(model.columns) == 0
    assert model.link_colour_ptr.tolist() == [0] and model.column_colour_ptr.tolist() == [0]


def test_the_coloured_sweep_gives_the_serial_sweeps_positions():
    """The through-thickness element run colour by colour in parallel launches (as on
    a GPU) gives the positions of its serial sweep, step after step."""
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    mesh = generate_diaphragm(500)
    runs = {}
    for coloured in (False, True):
        sim = _sim("parallel", mesh)
        through = sim.through_thickness_element()
        assert sim.through_thickness_sweep == "serial", "serial on the CPU"
        through.coloured = coloured
        assert sim.through_thickness_sweep == ("coloured" if coloured else "serial")
        sim.step(40)
        runs[coloured] = sim.positions()
    assert np.abs(runs[True] - runs[False]).max() < 1e-9, "the same arithmetic: rounding"


def test_the_coloured_sweep_follows_new_attachments():
    """Regions painted mid-run give the attached columns new colours, more of them
    here: the coloured sweep (one launch, the colours' bounds in a field, their number
    a template argument) still gives the serial sweep's positions."""
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    mesh = generate_diaphragm(500)
    runs, colours = {}, {}
    for coloured in (False, True):
        sim = _sim("parallel", mesh)
        through = sim.through_thickness_element()
        through.coloured = coloured
        sim.step(20)
        before = len(through.attached_colours)
        region = sim.regions.copy()
        m = sim.model
        region[np.flatnonzero(m.free & (m.region == R.MUSCLE))[::3]] = R.STERNAL
        sim.set_regions(region)
        colours[coloured] = (before, len(through.attached_colours))
        assert len(through.attached_colours) <= m.attached_colour_bound() + 1
        sim.step(20)
        runs[coloured] = sim.positions()
    assert colours[True][1] > colours[True][0], colours
    assert np.abs(runs[True] - runs[False]).max() < 1e-9, "the same arithmetic: rounding"
    assert np.abs(runs[True] - mesh.vertices).max() > 0.5, "the wall moved"


@pytest.mark.parametrize("schedule", ["serial", "split", "parallel"])
def test_a_non_finite_position_is_caught_and_rolled_back(schedule):
    """One NaN position is reported as such at the next health check, on both
    schedules, and the state goes back to the last good one."""
    from taichi_diaphragm.stability import SimulationDiverged

    sim = _sim(schedule, small_dome())
    sim.step(10)
    good, good_v = sim.positions(), sim.velocities()
    x = good.copy()
    x[int(np.flatnonzero(sim.model.free)[3])] = np.nan
    points_from_numpy(sim.solver.x, x)
    with pytest.raises(SimulationDiverged, match="non-finite positions"):
        sim.step(10)
    assert sim.step_count == 10
    np.testing.assert_array_equal(sim.positions(), good)
    np.testing.assert_array_equal(sim.velocities(), good_v)
    ref = _sim(schedule, small_dome())
    ref.step(20)
    sim.step(10)  # x_prev came back too: the run goes on as if nothing had happened
    np.testing.assert_array_equal(sim.positions(), ref.positions())


def _pulled(x, m, v, away_from, by):
    """``x`` with vertex v moved ``by`` times the rest length of edge (v, away_from) along
    it, away from that neighbour: that edge's strain is then ``by``."""
    e = np.flatnonzero(((m.edges[:, 0] == v) & (m.edges[:, 1] == away_from))
                       | ((m.edges[:, 1] == v) & (m.edges[:, 0] == away_from)))[0]
    d = x[v] - x[away_from]
    x = x.copy()
    x[v] = x[away_from] + d / np.linalg.norm(d) * m.rest_length[e] * (1.0 + by)
    return x


@pytest.mark.parametrize("schedule", ["serial", "split", "parallel"])
def test_an_edge_between_two_attachments_is_not_a_runaway_strain(schedule):
    """An attachment vertex whose neighbours are all attachments, pulled to a strain of
    0.5 on one edge: the transforms alone set such an edge's length, so the health check
    (limit 0.2) passes. A free vertex pulled so fails it (its short link to the other
    sheet stretches most), and the message names the edge and its regions."""
    from taichi_diaphragm.mesh.procedural import generate_diaphragm
    from taichi_diaphragm.stability import SimulationDiverged, edge_strains

    sim = _sim(schedule, generate_diaphragm(500), max_strain=0.2)
    sim.step(10)
    m, x = sim.model, sim.positions()
    ends = {v: m.edges[(m.edges == v).any(axis=1)].ravel() for v in range(m.n_vertices)}
    inner = [v for v in np.flatnonzero(~m.free) if not m.free[ends[v]].any()]
    v = inner[0]
    pulled = _pulled(x, m, v, next(u for u in ends[v] if u != v), 0.5)
    assert edge_strains(m, pulled).max() < 0.2  # NumPy's view of the same rule
    points_from_numpy(sim.solver.x, pulled)
    sim.check_health()
    points_from_numpy(sim.solver.x, x)
    f = int(np.flatnonzero(m.free & (m.region == R.MUSCLE))[0])
    points_from_numpy(sim.solver.x, _pulled(x, m, f, next(u for u in ends[f] if u != f), 0.5))
    with pytest.raises(SimulationDiverged, match=rf"runaway strain [0-9.]+ > solver.max_strain"
                                                 rf" 0.2, on the .*vertex {f} \(muscle\)"):
        sim.check_health()


_VULKAN_COLOURED = """
import sys
import numpy as np
from taichi_diaphragm.config import load_preset
from taichi_diaphragm.mesh.procedural import generate_diaphragm
from taichi_diaphragm.sim import Simulation
p = load_preset("quiet_breathing")
p.solver.schedule = "parallel"
sim = Simulation(generate_diaphragm(500), p, arch="vulkan", precision="f64",
                 warn=lambda *_: None)
through = sim.through_thickness_element()
through.coloured = True  # as on a GPU; lavapipe would take the serial sweep
sim.step(30)
np.save(sys.argv[1], sim.positions())
from taichi_diaphragm.config import PresetError
p.solver.schedule = "split"
for make in (lambda: sim.set_params(p),
             lambda: Simulation(generate_diaphragm(500), p, arch="vulkan", precision="f64")):
    try:
        make()
    except PresetError as exc:
        print("REFUSED:", exc)
"""


def test_the_coloured_sweep_runs_on_vulkan_and_agrees_with_the_cpu(tmp_path):
    """The launches per colour, compiled for Vulkan (lavapipe here, as a GPU would run
    them), give the CPU serial schedule's positions in f64. The split schedule, whose
    threads spin on each other, is refused there, mid-run or at the start, with the
    fix."""
    import subprocess
    import sys

    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    out = tmp_path / "vulkan.npy"
    proc = subprocess.run([sys.executable, "-c", _VULKAN_COLOURED, str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    refused = [ln for ln in proc.stdout.splitlines() if ln.startswith("REFUSED:")]
    assert len(refused) == 2, proc.stdout[-3000:]
    for line in refused:
        assert "split runs on the CPU only" in line and "auto or parallel" in line, line
    sim = _sim("serial", generate_diaphragm(500))
    sim.step(30)
    got = np.load(out)
    assert np.abs(got - sim.positions()).max() < 1e-8
    assert np.abs(got - sim.model.rest_positions).max() > 0.3, "the wall moved"


@pytest.mark.parametrize("schedule", ["serial", "split", "parallel"])
def test_relaxing_the_positions_alone_keeps_the_velocities(schedule):
    """``relax_positions`` moves x but not v: on the schedules that derive
    v = (x - x_prev) / dt, x_prev must move with x."""
    sim = _sim(schedule, small_dome())
    sim.step(20)
    x, v = sim.positions(), sim.velocities()
    assert np.abs(v).max() > 1.0, "the dome should be moving"
    sim.relax_positions(5, 5)
    assert np.abs(sim.positions() - x).max() > 1e-4, "the relaxation moved nothing"
    np.testing.assert_allclose(sim.velocities(), v, rtol=0, atol=1e-6 * np.abs(v).max())
