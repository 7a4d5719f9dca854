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
through-thickness sweep (:class:`~taichi_diaphragm.through_thickness.ThroughThickness`) runs on it
as in the parallel schedule.

The edges are in the solver's own order (:func:`tissue_order`): the sheets' muscle
edges, then their tendon edges, then the links. A pass over the tissues still relaxing
is then one range of edges, all of them active, and the three tendon-only passes of the
thesis's 2/5 step skip the muscle edges without looking at them (docs/benchmarks.md).

The velocity is not stored: the state is x and x_prev, and a force that needs v reads
(x - x_prev) / dt (:meth:`~taichi_diaphragm.solver.SolverBase.velocity`), which saves
a point (16 B in f32) a vertex and the loop that would set it.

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

from .fields import field, point_field, vector_field, vertex_index_type, zero_point
from .model import Model
from .regions import TISSUE_TENDON
from .solver import SolverBase, distance_correction

#: ``degree`` packs a vertex's muscle edges in its low bits and its tendon edges above
DEGREE_SHIFT = 16


def tissue_order(m: Model) -> np.ndarray:
    """(E,) the model's edge of each of the serial schedule's edges: the sheets' muscle
    edges, then their tendon edges, each in the model's order, then the links as the
    model lists them (colour by colour, as :class:`~taichi_diaphragm.through_thickness.ThroughThickness`
    reads them)."""
    tendon = m.edge_tissue[:m.n_sheet_edges] == TISSUE_TENDON
    return np.concatenate([np.flatnonzero(~tendon), np.flatnonzero(tendon),
                           np.arange(m.n_sheet_edges, m.n_edges)])


def packed_degrees(m: Model) -> np.ndarray:
    """(N,) int32: n_muscle + 2^16 n_tendon incident edges of each vertex (links
    included); the CDM averages over the active ones, XPBD scales by the total."""
    tendon = np.repeat(m.edge_tissue == TISSUE_TENDON, 2)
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


def relaxed_links_from(solver, through) -> int:
    """The first of ``solver``'s links that the Jacobi passes relax: the first link, or
    none (the edge count) when ``through``'s sweep relaxes them."""
    return solver.e if is_element(through) else solver.sheets


@ti.data_oriented
class SerialSolver(SolverBase):
    """The serial schedule: edge loops that add to both ends, then vertex loops.

    Fields beyond :class:`SolverBase`'s: the edge list in :func:`tissue_order`, where
    its tendon edges start (``tendon_from``), the packed vertex degrees, one XPBD
    multiplier per edge and the accumulator ``dx`` (zero between loops). Within a
    step, after :meth:`predict_vertices`, ``x`` holds the prediction and ``x_prev`` the
    velocity's origin; the passes relax ``x`` in place, and v = (x - x_prev) / dt
    follows without a loop of its own.
    """

    SCHEDULE = "serial"
    SERIAL_LOOPS = True

    def __init__(self, model: Model):
        super().__init__(model)
        n, e = model.n_vertices, model.n_edges
        self.sheets = model.n_sheet_edges  # edges [0, sheets) are the sheets'
        self.edge_ends = vector_field(2, vertex_index_type(n), shape=e)
        self.tendon_from = field(ti.i32, shape=())  # the first tendon edge of the sheets
        self.degree = field(ti.i32, shape=n)
        self.dx = point_field(float, shape=n)
        self.lam = field(float, shape=e)  # XPBD multiplier of each edge
        self.upload(model)
        self.reset()

    def edge_order(self, m: Model) -> np.ndarray:
        """:func:`tissue_order`; new regions give a new order, in the same fields."""
        if m.n_sheet_edges != self.sheets:
            raise ValueError(f"the model has {m.n_sheet_edges} sheet edges, the solver "
                             f"{self.sheets}")
        return tissue_order(m)

    def upload_topology(self, m: Model, order: np.ndarray) -> None:
        self.edge_ends.from_numpy(m.edges[order].astype(np.int32))  # cast to its type
        self.tendon_from[None] = int(np.count_nonzero(m.edge_tissue[:self.sheets]
                                                      != TISSUE_TENDON))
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
            self.dx[i] = zero_point()

    @ti.func
    def relaxed_sheet_edges(self, muscle_on, tendon_on):
        """[lo, hi): the sheets' edges of the active tissues, all of them active (the
        muscle edges, then the tendon edges from ``tendon_from``: :func:`tissue_order`)."""
        lo = self.tendon_from[None]
        hi = lo
        if muscle_on != 0:
            lo = 0
        if tendon_on != 0:
            hi = self.sheets
        return lo, hi

    @ti.func
    def add_corrections(self, out: ti.template(), lo, hi, link_lo, link_hi, compliant,
                        muscle_on, tendon_on, omega, first, alpha_muscle, alpha_tendon):
        """One Jacobi iteration's corrections into ``out``, each from the same iterate
        ``x`` (:meth:`scatter_relaxed` over [lo, hi) and the links [link_lo, link_hi)):
        the CDM's (``compliant`` 0, :meth:`add_distance_correction`) or XPBD's
        (:meth:`add_compliant_correction`)."""
        if compliant == 0:
            self.scatter_relaxed(out, lo, hi, link_lo, link_hi, muscle_on, tendon_on,
                                 self.add_distance_correction, ())
        else:
            self.scatter_relaxed(out, lo, hi, link_lo, link_hi, muscle_on, tendon_on,
                                 self.add_compliant_correction,
                                 (omega, first, alpha_muscle, alpha_tendon))

    @ti.func
    def scatter_relaxed(self, out: ti.template(), lo, hi, link_lo, link_hi, muscle_on,
                        tendon_on, edge_term: ti.template(), args: ti.template()):
        """``edge_term(e, out, *args)`` for the sheets' edges [lo, hi), all active
        (:meth:`relaxed_sheet_edges`), then for the links [link_lo, link_hi) whose tissue
        is active."""
        for e in range(lo, hi):
            edge_term(e, out, *args)
        for e in range(link_lo, link_hi):
            if self.edge_active(e, muscle_on, tendon_on):
                edge_term(e, out, *args)

    @ti.func
    def add_distance_correction(self, e, out: ti.template()):
        """Edge e = ij adds its CDM corrections of i and j into ``out`` (eqs. 45-46,
        :func:`distance_correction`), unless both ends are kinematic."""
        i, j = self.edge_ends[e][0], self.edge_ends[e][1]
        wi, wj = self.inv_mass[i], self.inv_mass[j]
        if wi + wj > 0.0:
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
            self.dx[i] = zero_point()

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
    def compliant_correction(self, e, omega, first, alpha_muscle, alpha_tendon):
        """Edge e = ij's Jacobi XPBD iteration, without a store: d_lambda = s (-C -
        alpha~ lambda) / (w_i + w_j + alpha~) (:func:`compliant_multiplier_step`) with
        s = omega / max(deg_i, deg_j), as :meth:`ParallelSolver.xpbd_position`. Returns
        i, j, their corrections w_i d_lambda n_ij and -w_j d_lambda n_ij, and the new
        lambda + d_lambda; nothing moves, and lambda stays, if both ends are kinematic.
        ``first`` starts the step at lambda = 0."""
        i, j = self.edge_ends[e][0], self.edge_ends[e][1]
        wi, wj = self.inv_mass[i], self.inv_mass[j]
        lam_stored = self.lam[e]
        lam = ti.select(first == 0, lam_stored, 0.0)
        xij = self.x[i] - self.x[j]
        length = xij.norm()
        d_lam = omega / ti.max(self.total_degree(i), self.total_degree(j)) \
            * self.distance_multiplier_step(e, length, wi + wj, lam, alpha_muscle,
                                            alpha_tendon)
        moves = wi + wj > 0.0
        d_lam = ti.select(moves, d_lam, 0.0)  # a select: d_lam may be 0 / 0 there
        g = d_lam / ti.max(length, 1e-12) * xij
        return i, j, wi * g, -wj * g, ti.select(moves, lam + d_lam, lam_stored)

    @ti.func
    def add_compliant_correction(self, e, out: ti.template(), omega, first, alpha_muscle,
                                 alpha_tendon):
        """Edge e = ij's XPBD iteration (:meth:`compliant_correction`): lambda_e, and its
        corrections added into ``out``."""
        i, j, gi, gj, lam = self.compliant_correction(e, omega, first, alpha_muscle,
                                                      alpha_tendon)
        self.lam[e] = lam
        out[i] = out[i] + gi
        out[j] = out[j] + gj

    @ti.func
    def apply_corrections(self):
        """x += dx and dx = 0."""
        ti.loop_config(serialize=True)
        for i in range(self.n):
            self.x[i] = self.x[i] + self.dx[i]
            self.dx[i] = zero_point()

    @ti.func
    def relax_pass(self, through: ti.template(), compliant, muscle_on, tendon_on, omega,
                   first, alpha_muscle, alpha_tendon, beta_muscle, beta_tendon):
        """One Jacobi pass in place on ``x``: the corrections of the active edges
        (:meth:`add_corrections`, the links too unless ``through`` relaxes them), then
        the CDM's average (``compliant`` 0, :meth:`apply_averaged_corrections`) or XPBD's
        sum (:meth:`apply_corrections`); then, when ``through`` is a
        :class:`~taichi_diaphragm.through_thickness.ThroughThickness` and not None, its serial
        Gauss-Seidel sweep over the links and columns
        (:meth:`~taichi_diaphragm.through_thickness.ThroughThickness.sweep`)."""
        lo, hi = self.relaxed_sheet_edges(muscle_on, tendon_on)
        self.add_corrections(self.dx, lo, hi, ti.static(relaxed_links_from(self, through)),
                             self.e, compliant, muscle_on, tendon_on, omega, first,
                             alpha_muscle, alpha_tendon)
        if compliant == 0:
            self.apply_averaged_corrections(muscle_on, tendon_on, omega)
        else:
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
