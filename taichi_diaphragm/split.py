"""The split schedule: the serial schedule's edge loops cut in two, one half a thread.

The equations and the per-edge and per-vertex ``@ti.func``s are the serial schedule's
(:mod:`taichi_diaphragm.serial`); only the loops change. Each pass runs the first half of
the edges on one thread and the second half on the other, each half adding its terms
to its own accumulator (``dx`` and ``dx2``), so nothing needs atomics and every edge is
still computed once; an edge's XPBD multiplier belongs to its half. The vertex loops,
which add the two accumulators, are parallel; the through-thickness sweep stays one
serial loop.

Taichi parallelises only a kernel's top-level loops, so a pass is a launch, as on the
parallel schedule, and each of its parallel loops pays a thread wake-up (about 65 us on
these 2 cores). That loses to the serial schedule's one launch a block on small meshes
and wins on large ones, where each thread's half of the scatter costs more than the
wake-up (``sim.pick_schedule``, docs/benchmarks.md).

Taichi's CPU runtime keeps a short parallel range on one thread, so the two halves are
iterations 0 and :data:`HALF_STRIDE` of a loop over 2 x ``HALF_STRIDE`` iterations, whose
others do nothing: the runtime then gives them to different threads. Where it does not,
the halves run one after the other, with the same results.
"""
import taichi as ti

from .model import Model
from .serial import SerialSolver, is_element, sheet_edges

#: the second half's iteration in the loop over the halves (see the module docstring)
HALF_STRIDE = 1024


@ti.data_oriented
class SplitSolver(SerialSolver):
    """The split schedule: :class:`~taichi_diaphragm.serial.SerialSolver`'s fields and
    per-edge maths, plus the second half's accumulator ``dx2``; one launch a pass
    (:meth:`relax_constraint_pass`) and one for the prediction
    (:meth:`integrate_vertices`, with :meth:`predict_vertices` here), as
    :class:`~taichi_diaphragm.solver.ParallelSolver`.
    """

    SCHEDULE = "split"
    SERIAL_LOOPS = False

    def __init__(self, model: Model):
        self.dx2 = ti.Vector.field(3, float, shape=model.n_vertices)
        super().__init__(model)
        self.accumulators = (self.dx, self.dx2)  # half h adds into accumulators[h]

    def reset(self) -> None:
        super().reset()
        self.dx2.fill(0.0)

    @ti.func
    def half_edges(self, h, end):
        """The edges [lo, hi) of half h (0 or 1) of the first ``end`` edges."""
        mid = end // 2
        return h * mid, mid + h * (end - mid)

    @ti.func
    def predict_vertices(self, transforms: ti.template(), k, integrator, dt, et_muscle,
                         et_tendon, viscosity, spring_damping, drag, spring_model, k2_ratio,
                         limit, load_caudal, load_normal, support, stiffening):
        """Each half's edge forces (:meth:`add_edge_force`) into its accumulator, then per
        vertex, in parallel, the prediction (:meth:`integrate_vertex`, at step k of the
        block ``transforms``) from their sum into ``x`` and the velocity's origin into
        ``x_prev``; for :meth:`integrate_vertices`, where both loops are top-level."""
        for u in range(2 * HALF_STRIDE):
            for h in ti.static(range(2)):
                if u == h * HALF_STRIDE:
                    lo, hi = self.half_edges(h, self.e)
                    for e in range(lo, hi):
                        self.add_edge_force(e, ti.static(self.accumulators[h]), et_muscle,
                                            et_tendon, viscosity, spring_damping,
                                            spring_model, k2_ratio, limit)
        for i in range(self.n):
            force = self.dx[i] + self.dx2[i] + self.external_force(
                i, drag, load_caudal, load_normal, support, stiffening)
            x_new, x_from = self.integrate_vertex(i, force, integrator, dt, transforms, k)
            self.x_prev[i] = x_from
            self.x[i] = x_new
            self.dx[i] = ti.Vector([0.0, 0.0, 0.0])
            self.dx2[i] = ti.Vector([0.0, 0.0, 0.0])

    @ti.kernel
    def relax_constraint_pass(self, through: ti.template(), compliant: ti.i32,
                              muscle_on: ti.i32, tendon_on: ti.i32, omega: float,
                              first: ti.i32, finalize: ti.i32, dt: float,
                              alpha_muscle: float, alpha_tendon: float, beta_muscle: float,
                              beta_tendon: float):
        """One Jacobi pass in place on ``x``, as the serial schedule's
        (:meth:`~taichi_diaphragm.serial.SerialSolver.relax_pass`): each half's CDM
        (``compliant`` 0, :meth:`add_distance_correction`) or XPBD
        (:meth:`add_compliant_correction`) corrections into its accumulator; per vertex,
        in parallel, their sum applied (the CDM's average,
        :meth:`averaged_position`); ``through``'s serial sweep when it is an element;
        then, with ``finalize``, the velocity."""
        end = ti.static(sheet_edges(self, through))
        for u in range(2 * HALF_STRIDE):
            for h in ti.static(range(2)):
                if u == h * HALF_STRIDE:
                    lo, hi = self.half_edges(h, end)
                    for e in range(lo, hi):
                        if compliant == 0:
                            self.add_distance_correction(
                                e, ti.static(self.accumulators[h]), muscle_on, tendon_on)
                        else:
                            self.add_compliant_correction(
                                e, ti.static(self.accumulators[h]), muscle_on, tendon_on,
                                omega, first, alpha_muscle, alpha_tendon)
        for i in range(self.n):
            acc = self.dx[i] + self.dx2[i]
            if compliant == 0:
                self.x[i] = self.averaged_position(i, acc, muscle_on, tendon_on, omega)
            else:
                self.x[i] = self.x[i] + acc
            self.dx[i] = ti.Vector([0.0, 0.0, 0.0])
            self.dx2[i] = ti.Vector([0.0, 0.0, 0.0])
        if ti.static(is_element(through)):
            through.sweep(self.x, first, alpha_muscle, alpha_tendon, beta_muscle,
                          beta_tendon)
        for i in range(self.n):
            if finalize != 0:
                self.finalize_vertex(i, self.x[i], dt)

    @ti.kernel
    def update_velocities(self, dt: float):
        """v = (x - x_prev) / dt, in parallel: the velocity of a step without passes."""
        for i in range(self.n):
            self.finalize_vertex(i, self.x[i], dt)

    def relax(self, n_muscle: int, n_tendon: int, omega: float, dt: float, alpha=None,
              through=None, beta=None, finalize: bool = True) -> None:
        """Python-side loop of Jacobi passes in place on ``x`` (the prediction), one
        launch a pass (:meth:`relax_constraint_pass`), as
        :meth:`~taichi_diaphragm.serial.SerialSolver.relax`; the last one sets the
        velocity, and ``finalize=False`` leaves it alone."""
        iters = max(n_muscle, n_tendon)
        for k in range(iters):
            self.relax_constraint_pass(through, int(alpha is not None), int(k < n_muscle),
                                       int(k < n_tendon), omega, int(k == 0),
                                       int(finalize and k == iters - 1), dt,
                                       *(alpha or (0.0, 0.0)), *(beta or (0.0, 0.0)))
        if finalize and iters == 0:
            self.update_velocities(dt)
