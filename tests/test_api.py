"""The Python API as a script uses it: misuse gets a specific error, results are exact."""
from __future__ import annotations

import copy
import subprocess
import sys

import numpy as np
import pytest

import taichi_diaphragm as td
from taichi_diaphragm import PresetError, Simulation, generate_diaphragm, load_preset
from taichi_diaphragm.backend import BackendError
from taichi_diaphragm.metrics import metric_names


@pytest.fixture(scope="module")
def mesh():
    return generate_diaphragm(2000)


@pytest.fixture
def params():
    return load_preset("quiet_breathing")


@pytest.fixture
def sim(mesh, params):
    return Simulation(mesh, params, arch="cpu")


def test_import_starts_no_taichi():
    code = "import sys, taichi_diaphragm; print('taichi' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "False"


def test_every_public_member_of_simulation_says_what_it_does():
    public = [name for name in dir(Simulation) if not name.startswith("_")]
    assert [name for name in public if not getattr(Simulation, name).__doc__] == []


@pytest.mark.parametrize("n", [-1, 2.5, 2.0, "3", True])
def test_step_refuses_what_is_no_number_of_steps(sim, n):
    with pytest.raises(ValueError, match="whole number >= 0"):
        sim.step(n)


@pytest.mark.parametrize("control", ["x", 1.0, {"drive": 0.5}])
def test_step_refuses_a_control_that_is_no_control(sim, control):
    """step(control="x") failed six frames deep: 'str' object has no attribute
    'transforms'."""
    before = sim.step_count
    with pytest.raises(TypeError, match=r"step\(control=...\): a taichi_diaphragm.drivers."
                                        r"Control .* not (str|float|dict)"):
        sim.step(1, control=control)
    assert sim.step_count == before


def test_wrong_kinds_of_mesh_and_params_are_named(mesh, params):
    with pytest.raises(TypeError, match=r"mesh must be a DiaphragmMesh \(load_mesh"):
        Simulation("my.ply", params)
    with pytest.raises(TypeError, match="params must be a Params"):
        Simulation(mesh, "quiet_breathing")


def test_set_params_refuses_a_misspelt_or_replaced_parameter(sim, params):
    params.solver.dtt = 1e-3
    with pytest.raises(PresetError, match=r"solver\.dtt: no such parameter \(did you mean dt\?\)"):
        sim.set_params(params)
    del params.solver.dtt
    params.solver = {"dt": 1e-3}
    with pytest.raises(PresetError, match="solver: expected a SolverParams, got dict"):
        sim.set_params(params)
    with pytest.raises(TypeError, match="params must be a Params"):
        sim.set_params(None)


def test_set_params_refuses_an_out_of_range_value_set_by_attribute(sim, params):
    params.solver.dt = -1
    with pytest.raises(PresetError, match=r"solver\.dt: -1\.0 is out of range"):
        sim.set_params(params)


def test_params_changed_in_place_are_refused_until_given_to_set_params(sim):
    mass = sim.mass.copy()
    sim.params.tissues.muscle.density = 2000.0
    with pytest.raises(ValueError, match=r"tissues\.muscle\.density: 1060\.0 -> 2000\.0"):
        sim.step(1)
    assert sim.set_params(sim.params)
    sim.step(1)
    assert (sim.mass > mass).any(), "the masses did not follow the density"


def test_a_misspelt_parameter_set_in_place_is_named_at_the_next_step(sim):
    """The comparison with the applied parameters cannot see an attribute that is no
    parameter: the step took it silently and ran on the old dt."""
    sim.params.solver.dtt = 1e-3
    with pytest.raises(PresetError, match=r"solver\.dtt: no such parameter \(did you mean "
                                          r"dt\?\)"):
        sim.step(1)


def test_params_held_for_the_period_boundary_are_a_copy(sim, params):
    params.breathing.instant_change = False
    params.breathing.breath_force = 45.0
    assert not sim.set_params(params)
    params.breathing.breath_force = 99.0          # the caller's object, after the call
    sim.pending_params.breathing.breath_force = 600.0
    assert sim.pending_params.breathing.breath_force == 45.0
    sim.step(1)  # the running parameters were not changed in place
    assert sim.params.breathing.breath_force != 99.0


def test_same_inputs_give_the_same_positions_bit_for_bit(mesh, params):
    a, b = Simulation(mesh, params), Simulation(mesh, params)
    a.step(30)
    b.step(30)
    assert np.array_equal(a.positions(), b.positions())
    a.set_params(copy.deepcopy(params))  # the same parameters: nothing changes
    a.step(20)
    b.step(20)
    assert np.array_equal(a.positions(), b.positions())


def test_metrics_come_in_the_order_of_metric_names(sim):
    sim.step(2)
    assert list(sim.metrics()) == metric_names(lung=False)


def test_reset_gives_the_state_and_readings_of_a_new_simulation(mesh, params, sim):
    sim.step(37)
    sim.reset()
    fresh = Simulation(mesh, params)
    assert np.array_equal(sim.positions(), fresh.positions())
    assert sim.metrics() == fresh.metrics()


def test_set_regions_refuses_fractional_region_ids(sim):
    with pytest.raises(ValueError, match="integer region ids"):
        sim.set_regions(sim.regions + 0.5)


def test_regions_changed_in_a_script_do_not_relabel_the_model(sim):
    before = sim.regions.copy()
    painted = sim.regions
    painted[:] = 0
    assert np.array_equal(sim.regions, before), "only set_regions relabels"


def test_a_restart_of_taichi_makes_an_earlier_simulation_say_so(mesh, params):
    first = Simulation(mesh, params, precision="f32")
    Simulation(mesh, params, precision="f64")  # restarts Taichi: first's fields are freed
    with pytest.raises(BackendError, match="Taichi was restarted after it was made"):
        first.step(1)
    with pytest.raises(BackendError, match="same arch and precision"):
        first.positions()


def test_numpy_scalars_are_taken_as_their_python_values(sim, params):
    """A script holds NumPy scalars: np.float32(40.0) and np.int64(3) were refused as
    'expected a number'. They are taken, and stored as Python numbers (params.yaml
    could not write an np.float32)."""
    import yaml

    from taichi_diaphragm.config import to_dict

    params.breathing.breath_force = np.float32(40.0)
    params.tissues.muscle.relaxations = np.int64(3)
    params.breathing.instant_change = True
    assert sim.set_params(params)
    assert type(sim.params.breathing.breath_force) is float
    assert sim.params.breathing.breath_force == 40.0
    assert type(sim.params.tissues.muscle.relaxations) is int
    yaml.safe_dump(to_dict(sim.params))
    sim.step(2)
    params.breathing.breath_force = "40"   # not a YAML 1.1 exponent: no YAML hint
    with pytest.raises(PresetError, match=r"expected a number, got '40'$"):
        sim.set_params(params)


def test_a_backend_that_is_not_there_leaves_the_running_one_alone(mesh, params):
    """Asking for CUDA where there is none ran ti.init (Taichi fell back to the CPU)
    before the refusal, which freed every Simulation made before it: 'try CUDA, else
    keep my CPU run' was impossible in one process. With a backend running, the start
    is tried in a child process first, and the refusal leaves the running one and its
    simulations as they were."""
    from taichi_diaphragm import backend

    first = Simulation(mesh, params, arch="cpu", precision="f32")
    first.step(2)
    starts = backend.starts()
    try:
        Simulation(mesh, params, arch="cuda", precision="f64")
    except BackendError as exc:
        assert "not available" in str(exc) and "is kept" in str(exc), str(exc)
    else:
        pytest.skip("CUDA starts on this machine")
    assert backend.starts() == starts, "Taichi was restarted"
    first.step(2)
    assert np.isfinite(first.positions()).all()
    import taichi as ti

    second = Simulation(mesh, params, arch="cpu", precision="f64")   # a real restart
    assert second.solver.x.dtype == ti.f64
    with pytest.raises(BackendError, match="Taichi was restarted after it was made"):
        first.step(1)


def test_exported_names_import():
    for name in td.__all__:
        assert getattr(td, name) is not None, name


def test_a_rollback_takes_the_lung_model_back_with_the_wall(mesh):
    """After a divergence the state goes back to the last good check; the lung model's
    volume, flow and pressures went with it only in part: they stayed those of the
    diverged step, which the GUI's readouts and ventilator charts then showed."""
    from taichi_diaphragm import SimulationDiverged

    p = load_preset("spontaneous")
    ref, sim = Simulation(mesh, p, arch="cpu"), Simulation(mesh, p, arch="cpu")
    ref.step(100)
    sim.step(100)
    strict = copy.deepcopy(p)
    strict.solver.max_strain = 0.05      # the next check fails: the wall strains ~0.3
    sim.set_params(strict)
    with pytest.raises(SimulationDiverged, match="rolled back to step 100"):
        sim.step(10)
    assert sim.lung.state == ref.lung.state
    assert sim.metrics() == ref.metrics()
    np.testing.assert_array_equal(sim.positions(), ref.positions())
