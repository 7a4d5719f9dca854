"""The split schedule: the serial schedule's loops cut in two, one half a thread, a block
of steps in one launch.

The equations and the per-edge and per-vertex ``@ti.func``s are the serial schedule's
(:mod:`taichi_diaphragm.serial`); only the loops change. Each loop of a step is a
*phase* of two *tasks*, its two halves: the edge loops add each half's terms to the
half's own accumulator (``dx`` and ``dx2``), so nothing needs atomics and every edge is
still computed once (an edge's XPBD multiplier belongs to its half); the vertex loops
apply their sum; the through-thickness sweep runs colour by colour
(:func:`~taichi_diaphragm.model.order_by_colour`), each colour's halves at once, which
is the serial sweep's order, since no two constraints of a colour share a vertex.

Taichi parallelises only a kernel's top-level loops, and each parallel loop costs a
thread wake-up (about 65 us on these 2 cores), more than a whole serial pass over the
thesis's 7k vertices. So the whole block is one parallel loop with two workers
(:meth:`SplitSolver.advance_steps`), which go through the same phases in the same order
and meet after each one (:meth:`SplitSolver.run_phase`):

- phase g's task h is claimed by whichever worker first raises ``claimed[h]`` to g
  (``ti.atomic_max``; each worker tries its own half first, so the halves stay in their
  cores' caches), and marked done by raising ``done[h]`` to g;
- a worker leaves phase g once both ``done`` are at least g.

Phases are numbered on from launch to launch (``phase_gen``), so a worker that lags
behind finds its phases claimed and done and catches up, and the counters never need
clearing. A worker waits only for a task that the other has claimed, so this cannot
dead-lock: when the runtime gives both workers to one thread (one CPU thread, or both
iterations in one chunk), the first does every task and the second finds them done. The
results do not depend on who did what: the tasks' data are fixed by the phase.

Taichi's CPU runtime keeps a short parallel range on one thread, so the two workers are
iterations 0 and :data:`HALF_STRIDE` of a loop over 2 x ``HALF_STRIDE`` iterations, whose
others do nothing: the runtime then gives them to different threads. The workers spin
while they wait, so this is for the CPU only: on a GPU nothing orders one thread's plain
writes before another's reads, and the parallel schedule runs there.
"""
import taichi as ti

from .fields import field, point_field, zero_point
from .model import Model
from .serial import SerialSolver, is_element, relaxed_links_from

#: the second worker's iteration in the loop over the workers (see the module docstring)
HALF_STRIDE = 1024
#: phases are numbered from 1 up to this, then the counters start again from 0
PHASE_WRAP = 1 << 30


@ti.data_oriented
class SplitSolver(SerialSolver):
    """The split schedule: :class:`~taichi_diaphragm.serial.SerialSolver`'s fields and
    per-edge maths, plus the second half's accumulator ``dx2`` and the phase counters.
    ``advance_steps`` and ``relax_constraints`` have the serial schedule's arguments, so
    ``relax`` and the simulation drive both alike."""

    SCHEDULE = "split"
    SERIAL_LOOPS = False

    def __init__(self, model: Model):
        self.dx2 = point_field(float, shape=model.n_vertices)
        self.claimed = field(ti.i32, shape=2)  # the last phase whose task h is claimed
        self.done = field(ti.i32, shape=2)  # the last phase whose task h is done
        self.phase_gen = field(ti.i32, shape=())  # the last phase of the last launch
        self.phase_next = field(ti.i32, shape=())  # ... of this launch
        super().__init__(model)

    def reset(self) -> None:
        super().reset()
        self.dx2.fill(0.0)

    # ------------------------------------------------------------------ the meeting
    @ti.func
    def run_phase(self, g, t, task: ti.template(), args: ti.template()):
        """Phase g for worker t (0 or 1): ``task(h, *args)`` for each half h it claims,
        its own first (``claimed[h]`` raised to g), then the wait until both halves of
        the phase are done. Returns g + 1, the next phase."""
        for r in range(2):
            h = (t + r) % 2
            if ti.atomic_max(self.claimed[h], g) < g:
                task(h, *args)
                ti.atomic_max(self.done[h], g)
        # the atomics read the counters from memory on every turn
        while ti.atomic_max(self.done[0], 0) < g or ti.atomic_max(self.done[1], 0) < g:
            pass
        return g + 1

    @ti.func
    def first_phase(self):
        """The number of this launch's first phase."""
        return self.phase_gen[None] + 1

    @ti.func
    def end_launch(self):
        """After the workers: the next launch numbers on from here, or from 1 once the
        numbers pass :data:`PHASE_WRAP` (both workers are done, so the counters can
        start again)."""
        ti.loop_config(serialize=True)
        for _ in range(1):
            g = self.phase_next[None]
            if g > PHASE_WRAP:
                g = 0
                for h in ti.static(range(2)):
                    self.claimed[h] = 0
                    self.done[h] = 0
            self.phase_gen[None] = g

    @ti.func
    def half_range(self, h, lo, hi):
        """Items [a, b) of half h (0 or 1) of the items [lo, hi)."""
        mid = lo + (hi - lo) // 2
        return lo + h * (mid - lo), mid + h * (hi - mid)

    # ------------------------------------------------------------------ the tasks
    @ti.func
    def scatter_half(self, h, end, edge_term: ti.template(), args: ti.template()):
        """``edge_term(e, out, *args)`` for the edges of half h of the first ``end``,
        ``out`` being half h's accumulator (``dx`` for half 0, ``dx2`` for half 1)."""
        lo, hi = self.half_range(h, 0, end)
        if h == 0:
            for e in range(lo, hi):
                edge_term(e, self.dx, *args)
        else:
            for e in range(lo, hi):
                edge_term(e, self.dx2, *args)

    @ti.func
    def take_sum(self, i):
        """dx_i + dx2_i, and both cleared."""
        acc = self.dx[i] + self.dx2[i]
        self.dx[i] = zero_point()
        self.dx2[i] = zero_point()
        return acc

    @ti.func
    def add_forces_half(self, h, et_muscle, et_tendon, viscosity, spring_damping,
                        spring_model, k2_ratio, limit, inv_dt):
        """Half h's edge forces (:meth:`add_edge_force`) into its accumulator."""
        self.scatter_half(h, self.e, self.add_edge_force,
                          (et_muscle, et_tendon, viscosity, spring_damping, spring_model,
                           k2_ratio, limit, inv_dt))

    @ti.func
    def predict_half(self, h, transforms: ti.template(), k, integrator, dt, drag,
                     load_caudal, load_normal, support, stiffening):
        """Half h's vertices: the prediction (:meth:`integrate_vertex`, at step k of the
        block ``transforms``) from the summed edge forces and the external force into
        ``x``, the velocity's origin into ``x_prev``."""
        lo, hi = self.half_range(h, 0, self.n)
        for i in range(lo, hi):
            force = self.take_sum(i) + self.external_force(i, drag, load_caudal,
                                                           load_normal, support, stiffening,
                                                           1.0 / dt)
            x_new, x_from = self.integrate_vertex(i, force, integrator, dt, transforms, k)
            self.x_prev[i] = x_from
            self.x[i] = x_new

    @ti.func
    def add_corrections_half(self, h, links_from, compliant, muscle_on, tendon_on, omega,
                             first, alpha_muscle, alpha_tendon):
        """Half h's CDM (``compliant`` 0) or XPBD corrections into its accumulator
        (:meth:`add_corrections`): of half the active sheet edges
        (:meth:`relaxed_sheet_edges`), and of half the links from ``links_from``."""
        lo, hi = self.relaxed_sheet_edges(muscle_on, tendon_on)
        a, b = self.half_range(h, lo, hi)
        link_a, link_b = self.half_range(h, links_from, self.e)
        if h == 0:
            self.add_corrections(self.dx, a, b, link_a, link_b, compliant, muscle_on,
                                 tendon_on, omega, first, alpha_muscle, alpha_tendon)
        else:
            self.add_corrections(self.dx2, a, b, link_a, link_b, compliant, muscle_on,
                                 tendon_on, omega, first, alpha_muscle, alpha_tendon)

    @ti.func
    def apply_half(self, h, compliant, muscle_on, tendon_on, omega):
        """Half h's vertices take the summed corrections: the CDM's average
        (:meth:`averaged_position`) or XPBD's sum."""
        lo, hi = self.half_range(h, 0, self.n)
        for i in range(lo, hi):
            acc = self.take_sum(i)
            if compliant == 0:
                self.x[i] = self.averaged_position(i, acc, muscle_on, tendon_on, omega)
            else:
                self.x[i] = self.x[i] + acc

    @ti.func
    def project_half(self, h, project: ti.template(), lo, hi, args: ti.template()):
        """Half h of the constraints lo .. hi - 1, one colour of the through-thickness
        element: ``project(x, k, *args)`` for each, its ``project_link`` or
        ``project_column``."""
        a, b = self.half_range(h, lo, hi)
        for k in range(a, b):
            project(self.x, k, *args)

    @ti.func
    def floor_half(self, h, floor: ti.template(), n):
        """Half 0 holds the n attached columns at the volume floor, in the serial sweep's
        order (``floor``: :meth:`~taichi_diaphragm.through_thickness.ThroughThickness.floor_attached`);
        half 1 has none: they are few (88 of the 6k mesh's 2,971 columns)."""
        if h == 0:
            floor(self.x, n)

    # ------------------------------------------------------------------ a worker's phases
    @ti.func
    def relax_passes_split(self, g, t, through: ti.template(), compliant, n_muscle,
                           n_tendon, omega, alpha_muscle, alpha_tendon, beta_muscle,
                           beta_tendon):
        """Worker t's phases of max(n_muscle, n_tendon) Jacobi passes from phase g, as
        the serial schedule's :meth:`relax_passes`: the corrections, their sum, then
        with ``through`` its links and columns colour by colour and its attached columns'
        floors. Returns the next phase."""
        links_from = ti.static(relaxed_links_from(self, through))
        for p in range(ti.max(n_muscle, n_tendon)):
            muscle_on, tendon_on = 1 if p < n_muscle else 0, 1 if p < n_tendon else 0
            first = 1 if p == 0 else 0
            g = self.run_phase(g, t, self.add_corrections_half,
                               (links_from, compliant, muscle_on, tendon_on, omega, first,
                                alpha_muscle, alpha_tendon))
            g = self.run_phase(g, t, self.apply_half,
                               (compliant, muscle_on, tendon_on, omega))
            if ti.static(is_element(through)):
                if compliant != 0:
                    links = ti.static(through.link_colour_start)
                    columns = ti.static(through.column_colour_start)
                    for c in range(links.shape[0] - 1):
                        g = self.run_phase(g, t, self.project_half,
                                           (through.project_link, links[c], links[c + 1],
                                            (first, alpha_muscle, alpha_tendon)))
                    for c in range(columns.shape[0] - 1):
                        g = self.run_phase(g, t, self.project_half,
                                           (through.project_column, columns[c],
                                            columns[c + 1], (first, beta_muscle, beta_tendon)))
                    g = self.run_phase(g, t, self.floor_half,
                                       (through.floor_attached, through.n_attached[None]))
        return g

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def relax_constraints(self, through: ti.template(), compliant: ti.i32, n_muscle: ti.i32,
                          n_tendon: ti.i32, omega: float, alpha_muscle: float,
                          alpha_tendon: float, beta_muscle: float, beta_tendon: float):
        """The constraint passes alone (:meth:`relax_passes_split`) in place on ``x``,
        in one launch."""
        for u in range(2 * HALF_STRIDE):
            if u % HALF_STRIDE == 0:
                t = u // HALF_STRIDE
                g = self.relax_passes_split(self.first_phase(), t, through, compliant,
                                            n_muscle, n_tendon, omega, alpha_muscle,
                                            alpha_tendon, beta_muscle, beta_tendon)
                if t == 0:
                    self.phase_next[None] = g - 1
        self.end_launch()

    @ti.kernel
    def advance_steps(self, through: ti.template(), transforms: ti.types.ndarray(ndim=4),
                      loads: ti.types.ndarray(ndim=2), n_steps: ti.i32, integrator: ti.i32,
                      dt: float, et_muscle: float, et_tendon: float, viscosity: float,
                      spring_damping: float, drag: float, spring_model: ti.i32,
                      k2_ratio: float, limit: float, support: float, stiffening: float,
                      compliant: ti.i32, n_muscle: ti.i32, n_tendon: ti.i32, omega: float,
                      alpha_muscle: float, alpha_tendon: float, beta_muscle: float,
                      beta_tendon: float):
        """``n_steps`` whole steps in one launch on two workers, with the serial
        schedule's arguments (:meth:`SerialSolver.advance_steps`). Step k: the edge
        forces and the prediction under step k's control (:meth:`add_forces_half`,
        :meth:`predict_half`), then the passes (:meth:`relax_passes_split`), each a
        phase (:meth:`run_phase`)."""
        for u in range(2 * HALF_STRIDE):
            if u % HALF_STRIDE == 0:
                t = u // HALF_STRIDE
                g = self.first_phase()
                for k in range(n_steps):
                    g = self.run_phase(g, t, self.add_forces_half,
                                       (et_muscle, et_tendon, viscosity, spring_damping,
                                        spring_model, k2_ratio, limit, 1.0 / dt))
                    g = self.run_phase(g, t, self.predict_half,
                                       (transforms, k, integrator, dt, drag, loads[k, 0],
                                        loads[k, 1], support, stiffening))
                    g = self.relax_passes_split(g, t, through, compliant, n_muscle,
                                                n_tendon, omega, alpha_muscle, alpha_tendon,
                                                beta_muscle, beta_tendon)
                if t == 0:
                    self.phase_next[None] = g - 1
        self.end_launch()
