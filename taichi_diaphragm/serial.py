"""The serial schedule of the step: each edge computed once, on one thread.

The equations are those of :mod:`taichi_diaphragm.solver`; only the order of the work
changes. A pass is a serial loop over the edges, which adds each edge's term to both of
its ends in an accumulator ``dx``, then one over the vertices, which applies it and
clears ``dx``. So an edge's spring, damping or constraint is evaluated once instead of
once per end, nothing needs atomics (one thread writes), and no pass wakes the CPU's
threads: on 2 cores a parallel loop costs about 65 us in thread wake-up alone, more than
a whole serial pass over the thesis's 7k vertices (docs/benchmarks.md). The Jacobi
passes read ``x`` and write only ``dx``, so they are still Jacobi: every correction of a
pass comes from the same iterate. The positions are relaxed in place on ``x``, and the
through-thickness sweep (:class:`~taichi_diaphragm.solver.ThroughThickness`) runs on it
as in the parallel schedule.

The velocity is not stored: the state is x and x_prev, and a force that needs v reads
(x - x_prev) / dt (:meth:`~taichi_diaphragm.solver.SolverBase.velocity`), which saves
12 B a vertex and the loop that would set it.

Since nothing here is parallel, a whole block of steps, forces and passes, is one
launch (:meth:`SerialSolver.advance_steps`) over the stacked controls of its
steps (:class:`~taichi_diaphragm.drivers.ControlBlock`): at the thesis's 7k vertices,
one launch a pass ran 472 steps/s against 667 (docs/benchmarks.md, "Steps per launch").

The sums run over the edges in a fixed order, so the same inputs give bit-identical
positions on the same backend. They differ from :class:`ParallelSolver`'s only by the
order of the floating-point additions (``tests/test_serial.py``).
"""
import numpy as np
import taichi as ti

from .model import Model
from .solver import SolverBase, distance_correction

#: ``degree`` packs a vertex's muscle edges in its low bits and its tendon edges above
DEGREE_SHIFT = 16


def packed_degrees(m: Model) -> np.ndarray:
    """(N,) int32: n_muscle + 2^16 n_tendon incident edges of each vertex (links
    included); the CDM averages over the active ones, XPBD scales by the total."""
    tendon = np.repeat(m.edge_tissue == 1, 2)
    ends = m.edges.ravel()
    n_muscle = np.bincount(ends[~tendon], minlength=m.n_vertices)
    n_tendon = np.bincount(ends[tendon], minlength=m.n_vertices)
    if max(n_muscle.max(initial=0), n_tendon.max(initial=0)) >= 1 << (DEGREE_SHIFT - 1):
        raise ValueError(f"a vertex has {1 << (DEGREE_SHIFT - 1)} or more edges of a tissue")
    return (n_muscle + (n_tendon << DEGREE_SHIFT)).astype(np.int32)


def is_element(through) -> bool:
    """Whether ``through`` is a through-thickness element (else None), for ``ti.static``,
    which cannot compare with ``is``."""
    return through is not None


def sheet_edges(solver, through) -> int:
    """How many of ``solver``'s edges (the first ones) the Jacobi passes relax: all, or
    those before ``through``'s links."""
    return through.links_from if is_element(through) else solver.e


@ti.data_oriented
class SerialSolver(SolverBase):
    """The serial schedule: edge loops that add to both ends, then vertex loops.

    Fields beyond :class:`SolverBase`'s: the edge list, the packed vertex degrees, one
    XPBD multiplier per edge and the accumulator ``dx`` (zero between loops). Within a
    step, after :meth:`predict_vertices`, ``x`` holds the prediction and ``x_prev`` the
    velocity's origin; the passes relax ``x`` in place, and v = (x - x_prev) / dt
    follows without a loop of its own.
    """

    SCHEDULE = "serial"
    SERIAL_LOOPS = True

    def __init__(self, model: Model):
        super().__init__(model)
        n, e = model.n_vertices, model.n_edges
        self.edge_ends = ti.Vector.field(2, ti.i32, shape=e)
        self.degree = ti.field(ti.i32, shape=n)
        self.dx = ti.Vector.field(3, float, shape=n)
        self.lam = ti.field(float, shape=e)  # XPBD multiplier of each edge
        self.upload(model)
        self.reset()

    def upload_topology(self, m: Model) -> None:
        self.edge_ends.from_numpy(m.edges.astype(np.int32))
        self.degree.from_numpy(packed_degrees(m))

    def reset(self) -> None:
        super().reset()
        self.dx.fill(0.0)

    @ti.func
    def total_degree(self, i):
        d = self.degree[i]
        return (d & ((1 << DEGREE_SHIFT) - 1)) + (d >> DEGREE_SHIFT)

    @ti.func
    def active_degree(self, i, muscle_on, tendon_on):
        d = self.degree[i]
        return muscle_on * (d & ((1 << DEGREE_SHIFT) - 1)) + tendon_on * (d >> DEGREE_SHIFT)

    # ------------------------------------------------------------------ kernels
    @ti.func
    def add_edge_forces(self, out: ti.template(), et_muscle, et_tendon, viscosity,
                        spring_damping, spring_model, k2_ratio, limit, inv_dt):
        """out_i += f_ij, out_j -= f_ij for every edge (:meth:`add_edge_force`), serially."""
        ti.loop_config(serialize=True)
        for e in range(self.e):
            self.add_edge_force(e, out, et_muscle, et_tendon, viscosity, spring_damping,
                                spring_model, k2_ratio, limit, inv_dt)

    @ti.func
    def add_edge_force(self, e, out: ti.template(), et_muscle, et_tendon, viscosity,
                       spring_damping, spring_model, k2_ratio, limit, inv_dt):
        """out_i += f_ij, out_j -= f_ij for edge e = ij (:meth:`edge_force`)."""
        i, j = self.edge_ends[e][0], self.edge_ends[e][1]
        f = self.edge_force(e, i, j, et_muscle, et_tendon, viscosity, spring_damping,
                            spring_model, k2_ratio, limit, inv_dt)
        out[i] = out[i] + f
        out[j] = out[j] - f

    @ti.func
    def forces_into(self, out: ti.template(), et_muscle, et_tendon, viscosity,
                    spring_damping, drag, spring_model, k2_ratio, limit, load_caudal,
                    load_normal, support, stiffening, inv_dt):
        """Every vertex's external force into ``out``, then every edge's added to both
        ends (:meth:`add_edge_forces`)."""
        ti.loop_config(serialize=True)
        for i in range(self.n):
            out[i] = self.external_force(i, drag, load_caudal, load_normal, support,
                                         stiffening, inv_dt)
        self.add_edge_forces(out, et_muscle, et_tendon, viscosity, spring_damping,
                             spring_model, k2_ratio, limit, inv_dt)

    @ti.func
    def predict_vertices(self, transforms: ti.template(), k, integrator, dt, et_muscle,
                         et_tendon, viscosity, spring_damping, drag, spring_model, k2_ratio,
                         limit, load_caudal, load_normal, support, stiffening):
        """The edge forces at x_n into ``dx``, then per vertex the prediction
        (:meth:`integrate_vertex`, at step k of the block ``transforms``) into ``x``, and
        the velocity's origin into ``x_prev``."""
        inv_dt = 1.0 / dt
        self.add_edge_forces(self.dx, et_muscle, et_tendon, viscosity, spring_damping,
                             spring_model, k2_ratio, limit, inv_dt)
        ti.loop_config(serialize=True)
        for i in range(self.n):
            force = self.dx[i] + self.external_force(i, drag, load_caudal, load_normal,
                                                     support, stiffening, inv_dt)
            x_new, x_from = self.integrate_vertex(i, force, integrator, dt, transforms, k)
            self.x_prev[i] = x_from
            self.x[i] = x_new
            self.dx[i] = ti.Vector([0.0, 0.0, 0.0])

    @ti.func
    def add_distance_corrections(self, muscle_on, tendon_on):
        """One Jacobi CDM iteration's corrections into ``dx``, every edge's
        (:meth:`add_distance_correction`) from the same iterate ``x``."""
        ti.loop_config(serialize=True)
        for e in range(self.e):
            self.add_distance_correction(e, self.dx, muscle_on, tendon_on)

    @ti.func
    def add_distance_correction(self, e, out: ti.template(), muscle_on, tendon_on):
        """Edge e = ij, if active, adds its CDM corrections of i and j into ``out``
        (eqs. 45-46, :func:`distance_correction`)."""
        i, j = self.edge_ends[e][0], self.edge_ends[e][1]
        wi, wj = self.inv_mass[i], self.inv_mass[j]
        if self.edge_active(e, muscle_on, tendon_on) and wi + wj > 0.0:
            xij = self.x[i] - self.x[j]
            rest = self.rest_length(e)
            out[i] = out[i] + distance_correction(xij, rest, wi, wj)
            out[j] = out[j] + distance_correction(-xij, rest, wj, wi)

    @ti.func
    def apply_averaged_corrections(self, muscle_on, tendon_on, omega):
        """Every vertex to its :meth:`averaged_position` from ``dx``; dx = 0."""
        ti.loop_config(serialize=True)
        for i in range(self.n):
            self.x[i] = self.averaged_position(i, self.dx[i], muscle_on, tendon_on, omega)
            self.dx[i] = ti.Vector([0.0, 0.0, 0.0])

    @ti.func
    def averaged_position(self, i, acc, muscle_on, tendon_on, omega):
        """x_i + omega / n_i acc, acc = sum_j dx_i over i's n_i active edges: the CDM's
        average (eq. 46); kinematic vertices stay (w = 0)."""
        x_new = self.x[i]
        count = self.active_degree(i, muscle_on, tendon_on)
        if count > 0 and self.inv_mass[i] > 0.0:
            x_new = x_new + omega / count * acc
        return x_new

    @ti.func
    def add_compliant_corrections(self, muscle_on, tendon_on, omega, first, alpha_muscle,
                                  alpha_tendon, links_from):
        """One Jacobi XPBD iteration's corrections into ``dx``, every edge's before
        ``links_from`` (:meth:`add_compliant_correction`) from the same iterate."""
        ti.loop_config(serialize=True)
        for e in range(links_from):
            self.add_compliant_correction(e, self.dx, muscle_on, tendon_on, omega, first,
                                          alpha_muscle, alpha_tendon)

    @ti.func
    def add_compliant_correction(self, e, out: ti.template(), muscle_on, tendon_on, omega,
                                 first, alpha_muscle, alpha_tendon):
        """Edge e = ij, if active, one Jacobi XPBD iteration: d_lambda = s (-C - alpha~
        lambda) / (w_i + w_j + alpha~) (:func:`compliant_multiplier_step`) with
        s = omega / max(deg_i, deg_j), as :meth:`ParallelSolver.xpbd_position`;
        lambda += d_lambda, out_i += w_i d_lambda n_ij, out_j -= w_j d_lambda n_ij.
        ``first`` starts the step at lambda = 0."""
        i, j = self.edge_ends[e][0], self.edge_ends[e][1]
        wi, wj = self.inv_mass[i], self.inv_mass[j]
        if self.edge_active(e, muscle_on, tendon_on) and wi + wj > 0.0:
            lam = 0.0
            if first == 0:
                lam = self.lam[e]
            xij = self.x[i] - self.x[j]
            length = xij.norm()
            d_lam = omega / ti.max(self.total_degree(i), self.total_degree(j)) \
                * self.distance_multiplier_step(e, length, wi + wj, lam, alpha_muscle,
                                                alpha_tendon)
            self.lam[e] = lam + d_lam
            g = d_lam / ti.max(length, 1e-12) * xij
            out[i] = out[i] + wi * g
            out[j] = out[j] - wj * g

    @ti.func
    def apply_corrections(self):
        """x += dx and dx = 0."""
        ti.loop_config(serialize=True)
        for i in range(self.n):
            self.x[i] = self.x[i] + self.dx[i]
            self.dx[i] = ti.Vector([0.0, 0.0, 0.0])

    @ti.func
    def relax_pass(self, through: ti.template(), compliant, muscle_on, tendon_on, omega,
                   first, alpha_muscle, alpha_tendon, beta_muscle, beta_tendon):
        """One Jacobi pass in place on ``x``: the CDM (``compliant`` 0,
        :meth:`add_distance_corrections` then :meth:`apply_averaged_corrections`) or XPBD
        (:meth:`add_compliant_corrections` then :meth:`apply_corrections`) over the
        sheets' edges; then, when ``through`` is a
        :class:`~taichi_diaphragm.solver.ThroughThickness` and not None, its serial
        Gauss-Seidel sweep over the links and columns
        (:meth:`~taichi_diaphragm.solver.ThroughThickness.sweep`)."""
        if compliant == 0:
            self.add_distance_corrections(muscle_on, tendon_on)
            self.apply_averaged_corrections(muscle_on, tendon_on, omega)
        else:
            self.add_compliant_corrections(muscle_on, tendon_on, omega, first, alpha_muscle,
                                           alpha_tendon, ti.static(sheet_edges(self, through)))
            self.apply_corrections()
            if ti.static(is_element(through)):
                through.sweep(self.x, first, alpha_muscle, alpha_tendon, beta_muscle,
                              beta_tendon)

    @ti.func
    def relax_passes(self, through: ti.template(), compliant, n_muscle, n_tendon, omega,
                     alpha_muscle, alpha_tendon, beta_muscle, beta_tendon):
        """max(n_muscle, n_tendon) passes (:meth:`relax_pass`): pass p relaxes the muscle
        edges while p < n_muscle and the tendon edges while p < n_tendon; the first pass
        starts XPBD's multipliers at 0. The counts are run-time values: changing them
        compiles nothing."""
        ti.loop_config(serialize=True)
        for p in range(ti.max(n_muscle, n_tendon)):
            self.relax_pass(through, compliant, 1 if p < n_muscle else 0,
                            1 if p < n_tendon else 0, omega, 1 if p == 0 else 0,
                            alpha_muscle, alpha_tendon, beta_muscle, beta_tendon)

    @ti.kernel
    def relax_constraints(self, through: ti.template(), compliant: ti.i32, n_muscle: ti.i32,
                          n_tendon: ti.i32, omega: float, alpha_muscle: float,
                          alpha_tendon: float, beta_muscle: float, beta_tendon: float):
        """The constraint passes alone (:meth:`relax_passes`) in place on ``x``, in one
        launch."""
        self.relax_passes(through, compliant, n_muscle, n_tendon, omega, alpha_muscle,
                          alpha_tendon, beta_muscle, beta_tendon)

    @ti.kernel
    def advance_steps(self, through: ti.template(), transforms: ti.types.ndarray(ndim=4),
                      loads: ti.types.ndarray(ndim=2), n_steps: ti.i32, integrator: ti.i32,
                      dt: float, et_muscle: float, et_tendon: float, viscosity: float,
                      spring_damping: float, drag: float, spring_model: ti.i32,
                      k2_ratio: float, limit: float, support: float, stiffening: float,
                      compliant: ti.i32, n_muscle: ti.i32, n_tendon: ti.i32, omega: float,
                      alpha_muscle: float, alpha_tendon: float, beta_muscle: float,
                      beta_tendon: float):
        """``n_steps`` whole steps in one launch, the first ``n_steps`` of a
        :class:`~taichi_diaphragm.drivers.ControlBlock` (``transforms`` (K, N_REGIONS,
        3, 4), ``loads`` (K, 2) caudal and normal, mN). Step k: the prediction from the
        forces at x_n under step k's control (:meth:`predict_vertices`), then the
        constraint passes (:meth:`relax_passes`); v = (x - x_prev) / dt follows.

        One launch instead of one a pass: on 2 CPU cores a launch with its arguments
        costs tens of microseconds, and each of a kernel's top-level loops is a task of
        its own (docs/benchmarks.md)."""
        ti.loop_config(serialize=True)
        for k in range(n_steps):
            self.predict_vertices(transforms, k, integrator, dt, et_muscle, et_tendon,
                                  viscosity, spring_damping, drag, spring_model, k2_ratio,
                                  limit, loads[k, 0], loads[k, 1], support, stiffening)
            self.relax_passes(through, compliant, n_muscle, n_tendon, omega, alpha_muscle,
                              alpha_tendon, beta_muscle, beta_tendon)

    @ti.kernel
    def measure_health(self):
        """Largest edge strain |L - L0| / L0 into ``max_strain``; inf if a position is
        not finite."""
        self.max_strain[None] = 0.0
        ti.loop_config(serialize=True)
        for e in range(self.e):
            self.max_strain[None] = ti.max(self.max_strain[None], ti.cast(self.strain(
                e, self.edge_ends[e][0], self.edge_ends[e][1]), ti.f32))
        ti.loop_config(serialize=True)
        for i in range(self.n):
            if not self.is_finite(self.x[i]):
                self.max_strain[None] = ti.math.inf

    # ------------------------------------------------------------------ schedule
    def start_from_positions(self) -> None:
        """The passes start from ``x`` itself: nothing to copy."""

    def relax(self, n_muscle: int, n_tendon: int, omega: float, dt: float, alpha=None,
              through=None, beta=None, finalize: bool = True) -> None:
        """The Jacobi passes in place on ``x`` (the prediction), in one launch
        (:meth:`relax_constraints`): the CDM, or with ``alpha`` XPBD followed by
        ``through``'s sweep after each pass, as :meth:`ParallelSolver.relax`. The
        velocity, (x - x_prev) / dt, moves with x, so ``dt`` and ``finalize`` change
        nothing here (:meth:`Simulation.relax_positions` moves x_prev along)."""
        self.relax_constraints(through, int(alpha is not None), n_muscle, n_tendon, omega,
                               *(alpha or (0.0, 0.0)), *(beta or (0.0, 0.0)))
