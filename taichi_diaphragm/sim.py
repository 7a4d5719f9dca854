"""The simulation: model + state + parameters + control, stepped by the Taichi solver.

Typical use (see README "Python API")::

    from taichi_diaphragm import Simulation, load_preset, default_mesh
    sim = Simulation(default_mesh(), load_preset("quiet_breathing"), arch="cpu")
    sim.step(100)
    x = sim.positions()          # (N, 3) mm
    m = sim.metrics()            # dict of floats
"""
from __future__ import annotations

import copy
import math
import os

import numpy as np

from . import config
from . import backend
from .backend import BackendError, current_threads, init_backend, on_gpu_hardware
from .config import Params
from .drivers import (CMH2O_PA, AttachmentAxes, Control, ControlBlock, advance_phase,
                      compute_control, ends_breath)
from .fields import points_from_numpy, points_to_numpy
from .lung import LungModel
from .mesh.bundle import DiaphragmMesh
from .metrics import (LUNG_TRACE_COLUMNS, Probes, mean_abdominal_pressure_cmh2o, measure,
                      metric_names)
from .model import Model, build_model
from .solver import tissue_compliance_dt2
from .stability import SimulationDiverged, check_time_step, describe_divergence
from .through_thickness import volume_compliance_dt2

#: steps between NaN / runaway-strain checks (and backups); also the longest block of
#: steps that ``step`` hands the solver at once (one launch on the serial and split
#: schedules)
HEALTH_CHECK_EVERY = 10
# The kernels' integer codes (solver.SolverBase.integrate_vertex, solver.edge_force):
# the index of the name in config's list.
INTEGRATOR_CODES = {name: code for code, name in enumerate(config.INTEGRATORS)}
SPRING_MODEL_CODES = {name: code for code, name in enumerate(config.SPRING_MODELS)}
#: ``solver.schedule: auto`` runs the serial schedule on the CPU up to this many vertices,
#: and the split one above, given two CPU threads or more. On 2 cores serial was the
#: faster on the 2k mesh (2,086 against 1,410 steps/s, f32), the two tied at 3.5k, serial
#: led on the 6k default mesh (686 against 615) and split from the 7k mesh on (936
#: against 662; docs/benchmarks.md, "The schedules against each other")
SERIAL_MAX_VERTICES = 6_500
CPU_BACKENDS = ("x64", "arm64", "cpu")


def pick_schedule(solver: config.SolverParams, n_vertices: int, backend: str,
                  threads: int | None = None) -> str:
    """'serial', 'split' or 'parallel': ``solver.schedule``, or for 'auto' on a CPU
    backend with Jacobi sweeps serial up to :data:`SERIAL_MAX_VERTICES` vertices or on
    one thread (``threads``, the backend's cap; None: every core), and split above;
    parallel elsewhere. A GPU would run a serial loop on one of its thousands of
    threads."""
    if solver.schedule != "auto":
        return solver.schedule
    if backend not in CPU_BACKENDS or solver.sweep != "jacobi":
        return "parallel"
    if n_vertices <= SERIAL_MAX_VERTICES or (threads or os.cpu_count() or 1) < 2:
        return "serial"
    return "split"


class BreathRecord:
    """The lung model's per-breath figures, taken every step (so exact whatever the
    frame interval): for the breath under way its volume's max and min (L, from its
    start state, where the previous breath's last step ended), its peak airway
    pressure (cmH2O, PEEP included), its peak muscle pressure (cmH2O) and the integral
    of P_mus dt over its inspiratory steps (those the lung model marks ``inspiring``,
    cmH2O s); held, for the last complete breath, the same five (``last``) and the
    volume and flow of its last step, the end of its expiration (``end_volume``,
    ``end_flow``). Before the first breath ends the held figures are those of the rest
    state (0)."""

    def __init__(self):
        self.v_max = self.v_min = self.paw_max = self.pmus_max = self.ptp = 0.0
        self.last = (0.0, 0.0, 0.0, 0.0, 0.0)
        self.end_volume = self.end_flow = 0.0

    def start(self, volume: float, flow: float, airway: float, first: bool) -> None:
        """A breath starts from the lung ``volume``, ``flow`` and ``airway`` pressure at
        the end of the step that ended the one before it, which (unless ``first``: the
        rest state) is complete."""
        if not first:
            self.last = (self.v_max, self.v_min, self.paw_max, self.pmus_max, self.ptp)
            self.end_volume, self.end_flow = volume, flow
        self.v_max = self.v_min = volume
        self.paw_max, self.pmus_max, self.ptp = airway, 0.0, 0.0   # P_mus >= 0

    def add(self, volume: float, airway: float, p_mus: float, dt: float,
            inspiring: bool) -> None:
        """One step of the breath: the lung state after it, and its muscle pressure."""
        self.v_max, self.v_min = max(self.v_max, volume), min(self.v_min, volume)
        self.paw_max = max(self.paw_max, airway)
        self.pmus_max = max(self.pmus_max, p_mus)
        if inspiring:
            self.ptp += p_mus * dt


def check_params(params) -> Params:
    """Refuse what :class:`Simulation` cannot run: ``params`` not a :class:`Params`
    (TypeError), an attribute set on it that is no parameter, which would otherwise be
    ignored (``params.solver.dtt = 1e-3``), or a value of the wrong type or out of
    range (:class:`~taichi_diaphragm.config.PresetError`, as for a preset file).
    Returns the checked copy (:func:`~taichi_diaphragm.config.check`)."""
    if not isinstance(params, Params):
        raise TypeError(f"params must be a Params (load_preset(name or path), or Params()), "
                        f"not {type(params).__name__}")
    return config.check(params)


class Simulation:
    """A running diaphragm simulation.

    The static :class:`~taichi_diaphragm.model.Model` is built once from the mesh; the
    state (x and x_prev, whence v = (x - x_prev) / dt) lives in Taichi fields;
    :attr:`params` may be replaced while running with :meth:`set_params` (no
    recompilation); the per-step :class:`~taichi_diaphragm.drivers.Control` comes from
    the breath phase.

    Taichi runs one backend per process: a Simulation with another ``arch`` or
    ``precision`` than the running one restarts Taichi, which frees the fields of the
    Simulations made before it; those then raise
    :class:`~taichi_diaphragm.backend.BackendError` when used.
    """

    def __init__(self, mesh: DiaphragmMesh | Model, params: Params, arch: str = "cpu",
                 precision: str = "f32", warn=print, quiet: bool = True):
        """Build the model of ``mesh`` and start at rest at t = 0 under ``params``.

        ``mesh``: a :class:`~taichi_diaphragm.mesh.bundle.DiaphragmMesh` (``load_mesh``,
        ``generate_diaphragm``, ``default_mesh``), or an already built :class:`Model`
        (small test cases). ``params``: a :class:`Params`, copied (changing it later
        changes nothing until :meth:`set_params`). ``arch``: one of
        :data:`~taichi_diaphragm.backend.ARCHES`; ``precision``: 'f32' or 'f64' (the
        fields' floats). ``warn``: called with a warning's text (a dt near the stability
        bound); ``quiet``: do not print the backend line.
        """
        if not isinstance(mesh, (DiaphragmMesh, Model)):
            raise TypeError(f"mesh must be a DiaphragmMesh (load_mesh(path), "
                            f"generate_diaphragm(n_vertices) or default_mesh()) or a Model, "
                            f"not {type(mesh).__name__}")
        params = check_params(params)
        self.backend = init_backend(arch, precision, quiet=quiet)
        self.precision = precision
        self._start = backend.starts()
        self._float = np.float32 if precision == "f32" else np.float64
        self.mesh = None if isinstance(mesh, Model) else mesh
        self.model = mesh if isinstance(mesh, Model) else build_model(
            mesh, params.solver.pressures)
        self._check_pressures(params)
        self._check_schedule(params)
        self.warn = warn
        self._warned: set[str] = set()
        self.stability = self._check_time_step(params)
        self.params = copy.deepcopy(params)
        self._applied = copy.deepcopy(params)  # to tell a change of params in place
        self._state_dt = self.params.solver.dt  # the dt of the velocity x - x_prev
        self._pending: Params | None = None
        self._solver = None
        self._make_solver()
        self.axes = AttachmentAxes.from_rest(self.model.rest_positions, self.model.region)
        self.probes = Probes.from_model(self.model)
        self.lung = LungModel()
        self.breath_record = BreathRecord()
        self._lung_trace: list[tuple] | None = None   # off: trace_lung() turns it on
        self._restart_clock()

    # ------------------------------------------------------------------ parameters
    def set_params(self, params: Params) -> bool:
        """Replace the parameters; returns True if they applied now.

        They apply at once when ``params.breathing.instant_change`` is set, else at the
        next period boundary (thesis Table 2, "instant change"). ``params`` is copied,
        and checked as in :func:`check_params`; an unstable dt is refused with
        :class:`~taichi_diaphragm.stability.UnstableTimeStep`. The vertex masses follow
        the tissues' density and thickness and ``abdomen.added_mass``; a change of
        ``solver.pressures`` rebuilds the model's loads, of ``solver.schedule`` the
        solver (a compilation, the state kept).
        """
        params = check_params(params)  # a copy, its values of their fields' types
        self._check_pressures(params)
        self._check_schedule(params)
        self._check_time_step(params)
        if params.breathing.instant_change:
            self._apply(params)
            return True
        self._pending = params
        self.params = copy.deepcopy(self._applied)  # the ones running until then
        return False

    @property
    def pending_params(self) -> Params | None:
        """A copy of the parameters that :meth:`set_params` holds for the next period
        boundary; None when none wait."""
        return copy.deepcopy(self._pending)

    @property
    def solver(self):
        """The solver of the running schedule, whose Taichi fields hold the state.

        Raises :class:`~taichi_diaphragm.backend.BackendError` once Taichi has been
        restarted after this Simulation was made, which freed those fields."""
        if backend.starts() != self._start:
            raise BackendError(
                f"this Simulation ({self.backend}, {self.precision}) can no longer be "
                "used: Taichi was restarted after it was made (by a Simulation or "
                "init_backend with another arch or precision), which freed its fields. "
                "Give every Simulation of a process the same arch and precision, or run "
                "the others in processes of their own")
        return self._solver

    def _check_time_step(self, params: Params, model: Model | None = None):
        """:func:`~taichi_diaphragm.stability.check_time_step` of ``params`` on ``model``
        (this one's by default): its refusal raised, and each warning given to
        :attr:`warn` unless the check before gave the same one, so that the GUI's every
        slider change does not print the same dt warning again."""
        said: list[str] = []
        report = check_time_step(self.model if model is None else model, params,
                                 warn=said.append)
        for text in said:
            if text not in self._warned:
                self.warn(text)
        self._warned = set(said)
        return report

    def _check_params_unchanged(self) -> None:
        """ValueError when :attr:`params` was changed in place since it was applied:
        such a change is neither checked nor applied in full (the masses would not
        follow a density), so it goes through :meth:`set_params`. An attribute set in
        place that is no parameter (``sim.params.solver.dtt = 1``), which the comparison
        cannot see, is a :class:`~taichi_diaphragm.config.PresetError` naming it."""
        config.check_names(self.params)
        if self.params != self._applied:
            changed = ", ".join(f"{key}: {ref!r} -> {value!r}" for key, value, ref in
                                config.differences(self.params, self._applied))
            raise ValueError(f"Simulation.params was changed in place ({changed}); pass "
                             "the changed parameters to set_params, which checks and "
                             "applies them: sim.set_params(sim.params)")

    def _check_pressures(self, params: Params) -> None:
        if self.mesh is None and params.solver.pressures != self.model.pressures:
            raise ValueError(f"solver.pressures: {params.solver.pressures} differs from the "
                             f"model's ({self.model.pressures}); a Simulation built from a "
                             "Model cannot rebuild its loads: build the Model with "
                             "build_model(mesh, pressures) or pass the mesh")

    def _check_schedule(self, params: Params) -> None:
        if params.solver.schedule == "split" and self.backend not in CPU_BACKENDS:
            raise config.PresetError(
                f"solver.schedule: split runs on the CPU only (its two threads wait on "
                f"each other, which {self.backend} does not order); use "
                "solver.schedule: auto or parallel, or --arch cpu")

    @property
    def schedule(self) -> str:
        """'serial', 'split' or 'parallel': the schedule of the running solver
        (:func:`pick_schedule`)."""
        return self.solver.SCHEDULE

    @property
    def through_thickness_sweep(self) -> str | None:
        """'serial' or 'coloured': how the through-thickness element's sweep runs
        (:meth:`through_thickness_element`); None when the element is off."""
        through = self.through_thickness_element()
        return None if through is None else ("coloured" if through.coloured else "serial")

    def _make_solver(self) -> None:
        """The solver of the schedule that ``params.solver`` picks, with the model and
        masses uploaded and the state (x, x_prev, v) of the one it replaces, if any.
        Taichi 1.7 cannot free fields one by one, so a replaced solver's fields stay
        allocated (about 200 B a vertex) until Taichi restarts."""
        from .serial import SerialSolver  # imports taichi only once a backend is chosen
        from .solver import ParallelSolver
        from .split import SplitSolver

        kind = pick_schedule(self.params.solver, self.model.n_vertices, self.backend,
                             current_threads())
        state = None if self._solver is None else self._export_state()
        self._solver = {"serial": SerialSolver, "split": SplitSolver,
                       "parallel": ParallelSolver}[kind](self.model)
        if state is not None:
            self.solver.load_state(*state)
        self._gs = None
        self._through = None
        self._mass_key = None
        self._apply_masses()

    def _apply(self, params: Params) -> None:
        self.params = params
        self._applied = copy.deepcopy(params)
        self._pending = None
        if params.solver.pressures != self.model.pressures:
            self._rebuild(self.mesh)
        if pick_schedule(params.solver, self.model.n_vertices, self.backend,
                         current_threads()) != self.schedule:
            self._make_solver()
        self.stability = check_time_step(self.model, params, warn=lambda *_: None)
        self._apply_masses()

    def through_thickness_element(self):
        """The :class:`~taichi_diaphragm.through_thickness.ThroughThickness` element when
        ``solver.through_thickness`` is on, the constraints are XPBD with Jacobi sweeps and
        the mesh has link columns; built on first use (and again after a rebuild). Its
        sweep runs colour by colour on a GPU (:func:`~taichi_diaphragm.backend.on_gpu_hardware`),
        serially on the CPU and on a CPU Vulkan (the same positions either way, to
        rounding)."""
        sp = self.params.solver
        if not (sp.through_thickness and sp.constraints == "xpbd" and sp.sweep == "jacobi"
                and len(self.model.columns)):
            return None
        if self._through is None:
            from .through_thickness import ThroughThickness
            self._through = ThroughThickness(self.solver, self.model,
                                             coloured=on_gpu_hardware(self.backend))
        return self._through

    def _apply_masses(self) -> None:
        t = self.params.tissues
        key = (t.muscle.density, t.muscle.thickness, t.tendon.density, t.tendon.thickness,
               self.params.abdomen.added_mass)
        if key != self._mass_key:
            self.mass, inv, _ = self.model.masses(t, self.params.abdomen.added_mass)
            self.solver.set_masses(self.mass, inv)
            self._mass_key = key

    # ------------------------------------------------------------------ stepping
    def step(self, n: int = 1, control: Control | None = None) -> None:
        """Advance ``n`` steps. Raises :class:`SimulationDiverged` (state rolled back to
        the last good check) on NaN, Inf or a strain above ``solver.max_strain``.

        ``control``: hold this :class:`~taichi_diaphragm.drivers.Control` (loads and
        attachment transforms) instead of the breathing driver's, e.g. a static load;
        the lung model does not run then.

        The steps go in blocks that end at the health checks, every
        :data:`HEALTH_CHECK_EVERY` steps (:meth:`_next_block`); a block gives the same
        positions as its steps one at a time."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"step(n): n is a number of steps, a whole number >= 0, "
                             f"not {n!r}")
        if control is not None and not isinstance(control, Control):
            raise TypeError(f"step(control=...): a taichi_diaphragm.drivers.Control (e.g. "
                            f"compute_control(params.breathing, phase, sim.axes)) or None, "
                            f"not {type(control).__name__}")
        self._check_params_unchanged()
        done = 0
        while done < n:
            room = HEALTH_CHECK_EVERY - self.step_count % HEALTH_CHECK_EVERY
            block = self._next_block(min(n - done, room), control)
            self._advance(block)
            done += len(block)
            if self.step_count % HEALTH_CHECK_EVERY == 0:
                self.check_health()

    def _next_block(self, limit: int, control: Control | None) -> ControlBlock:
        """The controls of the next 1 to ``limit`` steps, advancing the phase, the lung
        model, the time and the step count (the state follows in :meth:`_advance`).

        Pending parameters apply at the step that crosses a period boundary, before
        its control is computed, so that step starts a block of its own."""
        controls = []
        while len(controls) < limit:
            p = self.params
            phase, wrapped = advance_phase(self.phase, p.solver.dt, p.breathing.period)
            if wrapped and self._pending is not None:
                if controls:
                    break
                self._apply(self._pending)
                p = self.params
            c, lung = control, None
            if c is None:
                if p.ventilation.mode != "none":
                    lung = self._lung_step(p, phase, wrapped)
                c = compute_control(p.breathing, phase, self.axes, lung,
                                    self.model.loaded_area_mm2 * 1e-6)
            controls.append(c)
            self.phase, self.control = phase, c
            self.step_count += 1
            self.time += p.solver.dt
            if self._lung_trace is not None and lung is not None:
                self._lung_trace.append((self.step_count, round(self.time, 10), phase,
                                         p.ventilation.peep + lung.p_vent, lung.p_mus,
                                         lung.flow, 1000.0 * lung.volume))
        return ControlBlock.stack(controls, self._float)

    def trace_lung(self, on: bool = True) -> None:
        """Keep (``on``) or stop keeping the lung model's state of every step, for
        :meth:`take_lung_trace`: a run's ``lung.csv``, whose waveforms have the peaks
        that frames far apart miss. Off by default: it grows by a row a step until
        taken."""
        self._lung_trace = [] if on else None

    def take_lung_trace(self) -> np.ndarray:
        """The lung model's state at each step since the last call (or since
        :meth:`trace_lung`), and forget them: (steps, 7) float64, the columns of
        :data:`LUNG_TRACE_COLUMNS`; no rows where no lung model runs or none is kept."""
        rows, self._lung_trace = (self._lung_trace or []), (
            [] if self._lung_trace is not None else None)
        return np.array(rows, np.float64).reshape(-1, len(LUNG_TRACE_COLUMNS))

    def _lung_step(self, p: Params, phase: float, wrapped: bool):
        """The lung model's step to ``phase`` (``wrapped``: it crossed a breath's
        boundary, its phase back near 0), and its figures in :attr:`breath_record`. The
        first step starts the record from the rest state. A step that ends at the
        boundary (:func:`~taichi_diaphragm.drivers.ends_breath`) is the old breath's
        last, and the next breath's record starts after it; one that spans it (a period
        of no whole number of steps) is the new breath's first, its record starting
        before it."""
        v, rec = p.ventilation, self.breath_record
        first, last = self.step_count == 0, wrapped and ends_breath(phase)
        if first or (wrapped and not last):
            before = self.lung.state
            rec.start(before.volume, before.flow, v.peep + before.p_vent, first=first)
        lung = self.lung.step(v, p.breathing, phase, p.solver.dt, wrapped or first)
        rec.add(lung.volume, v.peep + lung.p_vent, lung.p_mus, p.solver.dt, lung.inspiring)
        if last:
            rec.start(lung.volume, lung.flow, v.peep + lung.p_vent, first=False)
        return lung

    def _force_arguments(self) -> tuple:
        """The step kernels' integrator and force parameters, from :attr:`params`."""
        p = self.params
        sp, t = p.solver, p.tissues
        return (INTEGRATOR_CODES[sp.integrator], sp.dt, t.muscle.membrane_stiffness,
                t.tendon.membrane_stiffness, sp.viscosity, sp.spring_damping, sp.drag,
                SPRING_MODEL_CODES[sp.spring_model], sp.basafa_k2_ratio,
                sp.basafa_limit_strain,
                p.abdomen.support_stiffness * 1e3,  # Pa/mm x m^2 = N/mm -> mN/mm
                p.abdomen.stiffening_coefficient)

    def _advance(self, block: ControlBlock) -> None:
        """The state through the steps of ``block``: on the serial and split schedules
        in one launch (:meth:`~taichi_diaphragm.serial.SerialSolver.advance_steps`), on
        the parallel one a prediction (``integrate_vertices``) and the passes per step."""
        s, p = self.solver, self.params
        sp, t = p.solver, p.tissues
        self._match_time_step()
        counts = (t.muscle.relaxations, t.tendon.relaxations)
        xpbd_tissues = t if sp.constraints == "xpbd" else None
        if self.schedule in ("serial", "split"):
            alpha, beta = ((tissue_compliance_dt2(t, sp.dt), volume_compliance_dt2(t, sp.dt))
                           if xpbd_tissues else ((0.0, 0.0), (0.0, 0.0)))
            s.advance_steps(self.through_thickness_element(), block.transforms, block.loads,
                            len(block), *self._force_arguments(), int(xpbd_tissues is not None),
                            *counts, sp.relaxation_factor, *alpha, *beta)
            return
        forces = self._force_arguments()
        for k in range(len(block)):
            s.integrate_vertices(block.transforms, block.loads, k, *forces)
            self._relax(*counts, sp.relaxation_factor, sp.dt, xpbd_tissues,
                        sp.sweep == "gauss_seidel")

    def _match_time_step(self) -> None:
        """After a change of ``solver.dt``, x_prev = x - v dt_new, so that the velocity
        (x - x_prev) / dt stays what it was: Verlet's x - x_prev would otherwise carry
        v dt_old into steps of dt_new."""
        dt = self.params.solver.dt
        if dt != self._state_dt:
            self.solver.rescale_velocity_origin(dt / self._state_dt)
            self._state_dt = dt

    def _relax(self, n_muscle: int, n_tendon: int, omega: float, dt: float,
               xpbd_tissues=None, gauss_seidel: bool = False, finalize: bool = True) -> None:
        """The constraint iterations from the prediction (the solver's ``relax``): the
        CDM, or with ``xpbd_tissues`` (the :class:`TissuesParams`) XPBD constraints of
        stiffness E_c t g_e (Macklin et al. 2016), with the through-thickness element
        when it is on. ``gauss_seidel`` (parallel schedule): coloured sweeps in place on
        ``x`` (:class:`~taichi_diaphragm.gauss_seidel.ColouredGaussSeidel`), then the
        velocity. ``finalize=False`` leaves the velocity alone (positions only).
        """
        s = self.solver
        if gauss_seidel and max(n_muscle, n_tendon):
            s.x.copy_from(s.x_pred)
            self._coloured_gauss_seidel().relax(s.x, n_muscle, n_tendon, omega, xpbd_tissues,
                                                dt)
            if finalize:
                s.update_velocities(dt)
            return
        if xpbd_tissues is None:
            s.relax(n_muscle, n_tendon, omega, dt, finalize=finalize)
            return
        s.relax(n_muscle, n_tendon, omega, dt, tissue_compliance_dt2(xpbd_tissues, dt),
                self.through_thickness_element(), volume_compliance_dt2(xpbd_tissues, dt),
                finalize)

    def _coloured_gauss_seidel(self):
        """The Gauss-Seidel sweeper, built on first use (the colouring depends only on
        the edges, which :meth:`set_regions` keeps)."""
        if self._gs is None:
            from .coloring import colour_model
            from .gauss_seidel import ColouredGaussSeidel

            self._gs = ColouredGaussSeidel(self.solver, colour_model(self.model),
                                           edges=self.model.edges)
        return self._gs

    def relax_positions(self, n_muscle: int, n_tendon: int, omega: float = 1.0) -> None:
        """Run the CDM alone on the current positions (no forces, no time step; the
        velocities are left as they are: x_prev moves with x)."""
        s = self.solver
        before = points_to_numpy(s.x)
        s.start_from_positions()
        self._relax(n_muscle, n_tendon, omega, self._state_dt, finalize=False)
        moved = points_to_numpy(s.x) - before
        points_from_numpy(s.x_prev, points_to_numpy(s.x_prev) + moved)

    def forces(self) -> np.ndarray:
        """(N, 3) forces (mN) of eq. 22 at the current state, for inspection."""
        s = self.solver
        _, _, *materials, support, stiffening = self._force_arguments()
        out = s.forces_field()
        s.accumulate_forces(out, *materials, self.control.load_caudal,
                            self.control.load_normal, support, stiffening, self._state_dt)
        return points_to_numpy(out).astype(np.float64)

    def check_health(self) -> None:
        """Measure the largest edge strain; on NaN, Inf or one above
        ``solver.max_strain`` restore the last good state and raise
        :class:`SimulationDiverged`, else make this state the last good one."""
        s = self.solver
        s.measure_health()
        strain = float(s.max_strain[None])
        if not math.isfinite(strain) or strain > self.params.solver.max_strain:
            what, fix = describe_divergence(self.model, self.params, self.stability,
                                            self.positions(), strain)
            bad_step, bad_time = self.step_count, self.time
            self._restore_good()
            raise SimulationDiverged(
                f"simulation diverged at step {bad_step} (t = {bad_time:.4g} s): {what}. "
                f"The state was rolled back to step {self.step_count}. "
                f"{self.stability.describe()}. {fix}")
        self._save_good()

    def _export_state(self) -> np.ndarray:
        """(3, N, 3): x, x_prev and v, in one launch."""
        state = np.empty((3, self.solver.n, 3), self._float)
        self.solver.export_state(state, self._state_dt)
        return state

    def _save_good(self) -> None:
        """This state as the last good one: the solver's, the clock's, the lung model's
        and the control that led to it."""
        self._good = [self._export_state(), self._state_dt, self.step_count, self.time,
                      self.phase, copy.copy(self.lung.state), copy.copy(self.breath_record),
                      self.control]

    def _restore_good(self) -> None:
        """Back to the last good state (:meth:`_save_good`), the lung model's included,
        so that its volume, flow and pressures are those of the restored step."""
        state, self._state_dt, self.step_count, self.time, self.phase, lung, record, \
            self.control = self._good
        self.lung.state = copy.copy(lung)
        self.breath_record = copy.copy(record)
        if self._lung_trace:   # the steps undone are not the lung's either
            self._lung_trace = [r for r in self._lung_trace if r[0] <= self.step_count]
        self.solver.load_state(*state)

    def set_regions(self, region: np.ndarray) -> None:
        """Relabel the vertices while running (e.g. after painting regions).

        The model is rebuilt from the mesh with the new labels (attachments, tendon and
        muscle edges, loads) and uploaded into the same fields: nothing recompiles and the
        positions are kept; vertices that became attachments follow their transform from
        the next step.
        """
        if self.mesh is None:
            raise ValueError("set_regions needs a Simulation built from a mesh")
        region = np.asarray(region)
        if region.shape != (self.model.n_vertices,):
            raise ValueError(f"region must have one id per vertex ({self.model.n_vertices})")
        if not np.issubdtype(region.dtype, np.integer):
            raise ValueError(f"region must hold integer region ids (taichi_diaphragm."
                             f"REGION_NAMES), not {region.dtype}")
        mesh = copy.copy(self.mesh)
        mesh.region = region.astype(np.int16)
        mesh.validate()
        self._rebuild(mesh)
        self._apply_masses()

    def _rebuild(self, mesh: DiaphragmMesh) -> None:
        """The model from ``mesh`` with the current ``solver.pressures``, uploaded into
        the same fields (the edges are the mesh's, so their sizes do not change); an
        unstable dt is refused before anything changes."""
        model = build_model(mesh, self.params.solver.pressures)
        self.stability = self._check_time_step(self.params, model)
        self.mesh, self.model = mesh, model
        self.solver.upload(model)
        if self._through is not None and self._through.fits(model):
            self._through.upload(model)  # the same links: no new fields
        else:
            self._through = None
        self._mass_key = None
        self.axes = AttachmentAxes.from_rest(model.rest_positions, model.region)
        self.probes = Probes.from_model(model)

    def reset(self) -> None:
        """Back to rest at t = 0, as a new Simulation (parameters kept, pending ones
        too)."""
        self.solver.reset()
        self.lung.reset()
        self.breath_record = BreathRecord()
        if self._lung_trace is not None:
            self._lung_trace = []
        self._restart_clock()

    def _restart_clock(self) -> None:
        """Step 0 at t = 0 and phase 0, with the control of phase 0; the state (at rest)
        is the last good one."""
        self.step_count, self.time, self.phase = 0, 0.0, 0.0
        self.control: Control = compute_control(self.params.breathing, 0.0, self.axes)
        self._save_good()

    # ------------------------------------------------------------------ reading
    def positions(self) -> np.ndarray:
        """(N, 3) float64 positions in mm, BodyParts3D frame."""
        return points_to_numpy(self.solver.x).astype(np.float64)

    def velocities(self) -> np.ndarray:
        """(N, 3) float64 velocities in mm/s, (x - x_prev) / dt."""
        return self._export_state()[2].astype(np.float64)

    @property
    def regions(self) -> np.ndarray:
        """(N,) int16 region id of each vertex, a copy (relabel with
        :meth:`set_regions`); its name is ``taichi_diaphragm.REGION_NAMES[id]``."""
        return self.model.region.copy()

    def metrics(self) -> dict:
        """The current measurements (see :func:`taichi_diaphragm.metrics.measure`), in
        the order of :func:`~taichi_diaphragm.metrics.metric_names`; the lung model's
        (:data:`~taichi_diaphragm.metrics.LUNG_METRICS`, and the figures of its last
        complete breath that :class:`BreathRecord` took every step,
        :data:`~taichi_diaphragm.metrics.LUNG_BREATH_METRICS`) only where it runs."""
        area_pa = self.model.loaded_area_mm2 * 1e-6 * CMH2O_PA * 1e3  # mN per cmH2O
        lung = self.lung.state
        # the time is a running sum of dt (which may change live), so it drifts in the
        # last digits (3.999999999999937 s); to 0.1 ns it is exact for any dt here
        m = {"step": self.step_count, "time_s": round(self.time, 10), "phase": self.phase,
             "drive": self.control.drive,
             "load_active_cmH2O": self.control.load_caudal / area_pa,
             "load_passive_cmH2O": self.control.load_normal / area_pa}
        if self.params.ventilation.mode != "none":
            m.update({"airway_pressure_cmH2O": self.params.ventilation.peep + lung.p_vent,
                      "muscle_pressure_cmH2O": lung.p_mus,
                      "lung_volume_mL": 1000.0 * lung.volume, "flow_L_per_s": lung.flow})
            rec = self.breath_record
            v_max, v_min, paw_max, pmus_max, ptp = rec.last
            m.update({"last_breath_lung_volume_max_mL": 1000.0 * v_max,
                      "last_breath_lung_volume_min_mL": 1000.0 * v_min,
                      "last_breath_airway_pressure_max_cmH2O": paw_max,
                      "last_breath_muscle_pressure_max_cmH2O": pmus_max,
                      "last_breath_inspiratory_pmus_time_cmH2O_s": ptp,
                      "end_expiratory_lung_volume_mL": 1000.0 * rec.end_volume,
                      "end_expiratory_flow_L_per_s": rec.end_flow})
        x = self.positions()
        m["abdominal_pressure_cmH2O"] = mean_abdominal_pressure_cmh2o(self.model, x,
                                                                      self.params)
        m.update(measure(self.model, self.probes, x, self.velocities(), self.mass))
        return {key: m[key] for key in self.metric_keys}

    @property
    def metric_keys(self) -> list[str]:
        """The keys of :meth:`metrics`, in order: :func:`~taichi_diaphragm.metrics.metric_names`
        for this simulation's ventilation mode and mesh (a zone of apposition or not)."""
        return metric_names(self.params.ventilation.mode != "none", len(self.probes.zoa) > 0)

    @property
    def equivalent_pressure_cmH2O(self) -> float:
        """Peak breath force over the loaded area, in cmH2O (1 cmH2O = 98.0665 Pa); for
        the lung-model modes, the load pressure now."""
        if self.params.ventilation.mode != "none":
            return self.lung.state.active + self.lung.state.passive
        return self.params.breathing.breath_force / (self.model.loaded_area_mm2 * 1e-6) / CMH2O_PA
