"""The MSM -> CDM step in Taichi: fields for the model and the state, and one kernel a pass.

Per step (thesis Algorithm 1, "MSM followed by CDM"):

1. ``integrate_vertices``  the forces (springs eq. 24 or 32, damping eqs. 25-26, loads)
   and their integration (Verlet eq. 42, symplectic Euler eq. 41 or explicit Euler) into a
   prediction; attachment vertices take their rigid transform instead.
2. the constraint passes, max of the tissue relaxation counts, Jacobi (eqs. 45-46): the
   CDM (``relax_distance_constraints``) or, with ``solver.constraints: xpbd``, compliant
   constraints whose multipliers persist over the step's iterations
   (``relax_compliant_constraints``). With ``solver.through_thickness`` (XPBD) the Jacobi
   passes leave the links out, and after each one a Gauss-Seidel sweep solves the links
   and the column volumes (:class:`ThroughThickness`: one serial loop, or on a GPU one
   parallel loop per colour, in one launch).
   With ``solver.sweep: gauss_seidel`` the constraints are swept by colour instead
   (:mod:`taichi_diaphragm.gauss_seidel`).
3. the velocity, v = (x - x_prev) / dt, from the step's motion: the state is x and
   x_prev, as in position Verlet. The serial and split schedules derive v from them
   where a force needs it; the parallel one keeps a copy in ``v``, because its
   prediction overwrites ``x_prev`` while other threads still gather from it.

Three schedules run these same equations (``solver.schedule``, picked by mesh size):

- :class:`ParallelSolver` (here): every pass is a parallel loop over the vertices, each
  gathering its edge terms over its adjacency in a fixed order, so no floating-point
  atomics are needed; the Jacobi passes ping-pong between ``x_pred`` and ``x``.
- :class:`~taichi_diaphragm.serial.SerialSolver`: every pass is a serial loop over the
  edges, each computed once and added to both ends, then one over the vertices. No thread
  wakes, which is what a parallel loop costs at the thesis's mesh sizes, and a block of
  whole steps is one launch (``advance_steps``).
- :class:`~taichi_diaphragm.split.SplitSolver`: the serial schedule's loops in two
  halves, each on a thread of its own (the edge loops with their own accumulators), the
  two meeting after each loop, and a block of steps in one launch.

Each gives the same positions from the same inputs on the same backend, every time.
Tunable parameters are kernel arguments; relaxation counts are a Python loop here and a
run-time loop bound on the serial schedule; nothing recompiles when they change.
Units: mm, kg, s; forces in mN, stiffness in N/m (= mN/mm).

Memory is kept to what a step needs: the tendon flag rides on the sign of the rest length,
the attachment flag is w = 0, a pair's reduced mass is 1 / (w_i + w_j) from the inverse
masses, the caudal load is a scalar share, explicit Euler's velocity offset rides on
``x_prev`` (:meth:`SolverBase.integrate_vertex`), the velocity itself is (x - x_prev) /
dt on the serial and split schedules (:meth:`SolverBase.velocity`), and the forces for
inspection get a field only when :meth:`SolverBase.forces_field` is first asked for.
"""

import numpy as np
import taichi as ti

from .fields import (cross_points, field, point, point_field, points_from_numpy, vector_field,
                     zero_point)
from .model import ATTACHED_FLOOR_PASSES, COLUMN_VOLUME_FLOOR, Model


@ti.func
def hooke_force(stretch, k):
    """Hooke's law (eq. 24): magnitude of the restoring force, -k (|x_ij| - L_ij)."""
    return -k * stretch


@ti.func
def basafa_force(stretch, rest, k, k2_ratio, limit):
    """Basafa nonlinear spring (eq. 32) on strain r = (|x_ij| - L) / L, returned as a force.

    f(r) = k1 r + k2 r^3 for |r| <= Lc, (A + B (|r| - Lc)) sgn(r) beyond, with
    A = k1 Lc + k2 Lc^3 and B = k1 + 3 k2 Lc^2; k1 = k L makes small strains match Hooke.
    """
    r = stretch / rest
    k1 = k * rest
    k2 = k2_ratio * k1
    f = 0.0
    if ti.abs(r) <= limit:
        f = k1 * r + k2 * r * r * r
    else:
        a = k1 * limit + k2 * limit ** 3
        b = k1 + 3.0 * k2 * limit ** 2
        f = (a + b * (ti.abs(r) - limit)) * ti.math.sign(r)
    return -f


@ti.func
def spring_damper_force(xij, vij, rest, k, m_ij, viscosity, spring_damping, spring_model,
                        k2_ratio, limit):
    """Force on vertex i of edge ij (eq. 22's edge term), with x_ij = x_i - x_j,
    v_ij = v_i - v_j and n = x_ij / |x_ij|:

    f_ij = f(|x_ij| - L_ij) n - gamma v_ij - delta (v_ij . n) n, the spring f of eq. 24
    (``spring_model`` 0) or eq. 32 (1), the viscous (25) and the axial (26) damping at
    ``viscosity`` and ``spring_damping`` times the critical 2 sqrt(m_ij k_ij). Vertex j
    takes -f_ij.
    """
    length = xij.norm()
    n = xij / ti.max(length, 1e-12)
    stretch = length - rest
    mag = 0.0
    if spring_model == 0:
        mag = hooke_force(stretch, k)
    else:
        mag = basafa_force(stretch, rest, k, k2_ratio, limit)
    crit = 2.0 * ti.sqrt(m_ij * k)
    return mag * n - viscosity * crit * vij - spring_damping * crit * vij.dot(n) * n


@ti.func
def distance_correction(xij, rest, wi, wj):
    """CDM correction of vertex i for edge ij (eqs. 45-46).

    d = (|x_ij| - L_ij) / |x_ij|;  dx_i = -w_i / (w_i + w_j) d x_ij.
    """
    length = xij.norm()
    d = (length - rest) / ti.max(length, 1e-12)
    return -wi / (wi + wj) * d * xij


@ti.func
def abdominal_reaction(d, area, k, s):
    """Reaction of the abdomen on a loaded vertex, an elastic foundation:

    F = -k A (1 + s |d|^2) d,  d = x - x_rest (mm), A the vertex area (m^2),
    s = 1 / d0^2 (0: linear). Its normal part over A is the abdominal pressure
    (:func:`taichi_diaphragm.metrics.abdominal_pressure`).
    """
    return -k * area * (1.0 + s * d.dot(d)) * d


def tissue_compliance_dt2(tissues, dt: float) -> tuple[float, float]:
    """1 / (E_c t dt^2) of the muscle and of the tendon (1/kg with E_c t in N/m): the
    XPBD compliance over dt^2 of an edge of unit geometry (k_e = E_c t g_e)."""
    return tuple(1.0 / (t.constraint_stiffness * dt * dt)
                 for t in (tissues.muscle, tissues.tendon))


def volume_compliance_dt2(tissues, dt: float) -> tuple[float, float]:
    """1 / (E_c dt^2) of the muscle and of the tendon, E_c in kPa = kg/(mm s^2): times a
    column's rest volume V0 it is the alpha~ of its volume constraint (energy
    E_c (V - V0)^2 / (2 V0), :meth:`ThroughThickness.relax_through_thickness`)."""
    return tuple(1.0 / (t.constraint_modulus * dt * dt) for t in (tissues.muscle,
                                                                  tissues.tendon))


@ti.func
def compliant_multiplier_step(c, w_sum, lam, alpha_tilde):
    """XPBD multiplier update (Macklin, Mueller, Chentanez 2016, eq. 18):

    d_lambda = (-C - alpha~ lambda) / (sum_k w_k |grad_k C|^2 + alpha~),
    alpha~ = alpha / dt^2; for a distance constraint C = |x_ij| - L_ij, the sum is
    w_i + w_j and alpha = 1 / k_ij. The converged positions satisfy C = -alpha~ lambda,
    i.e. the force lambda / dt^2 = -C / alpha of a backward-Euler step, whatever dt and
    however many iterations it took to converge.
    """
    return (-c - alpha_tilde * lam) / (w_sum + alpha_tilde)


@ti.func
def volume_floor_step(volume, v_min, w_sum):
    """The hard, one-sided constraint C = V - V_min >= 0 (zero compliance), on the
    linearisation V + d sum_k w_k |grad_k V|^2 of the volume after a step d along
    x_k += w_k d grad_k V: the least step that meets it,

    d_min = (V_min - V) / sum_k w_k |grad_k V|^2,

    negative while V is above V_min; exact when one vertex moves (V is affine in each).
    """
    return (v_min - volume) / w_sum


@ti.func
def tet_volume(p0, p1, p2, p3):
    """V = (p1 - p0) . ((p2 - p0) x (p3 - p0)) / 6, the signed volume of tetrahedron
    p0 p1 p2 p3 (points), as :func:`tet_volume_gradients` gives it with its grad_1."""
    return (p1 - p0).dot(cross_points(p2 - p0, p3 - p0) / 6.0)


@ti.func
def tet_volume_gradients(p0, p1, p2, p3):
    """Gradients of V = (p1 - p0) . ((p2 - p0) x (p3 - p0)) / 6, the signed volume of
    tetrahedron p0 p1 p2 p3 (points, :func:`~taichi_diaphragm.fields.point`), as the
    columns of a 4 x 4 matrix (its last row 0):

    grad_1 = (p2 - p0) x (p3 - p0) / 6, grad_2 = (p3 - p0) x (p1 - p0) / 6,
    grad_3 = (p1 - p0) x (p2 - p0) / 6, grad_0 = -(grad_1 + grad_2 + grad_3);
    V = (p1 - p0) . grad_1.
    """
    g1 = cross_points(p2 - p0, p3 - p0) / 6.0
    g2 = cross_points(p3 - p0, p1 - p0) / 6.0
    g3 = cross_points(p1 - p0, p2 - p0) / 6.0
    g0 = -(g1 + g2 + g3)
    return ti.Matrix.cols([g0, g1, g2, g3])


@ti.data_oriented
class SolverBase:
    """The fields both schedules share (the model's per-vertex and per-edge values and
    the state) and the per-vertex and per-edge maths on them.

    A schedule adds its topology (:meth:`upload_topology`), the ``@ti.func``s
    ``forces_into`` and ``predict_vertices`` that :meth:`accumulate_spring_forces` and
    :meth:`integrate_vertices` call, the kernels of its passes
    (:class:`ParallelSolver`: one launch a pass, after ``integrate_vertices``, per step;
    :class:`~taichi_diaphragm.serial.SerialSolver` and
    :class:`~taichi_diaphragm.split.SplitSolver`: ``advance_steps``, a block of steps in
    one launch), ``measure_health``, and ``relax``, the constraint passes alone.
    """

    #: the schedule's name (``solver.schedule``)
    SCHEDULE = ""
    #: whether the schedule's loops run on one thread (a compile-time constant)
    SERIAL_LOOPS = False

    def __init__(self, model: Model):
        n, e = model.n_vertices, model.n_edges
        self.n, self.e = n, e
        vec = vector_field
        # static model (its vectors are read once a vertex a step, and stay 3-vectors)
        self.x_rest = vec(3, float, shape=n)
        self.inv_mass = field(float, shape=n)
        self.mass = field(float, shape=n)
        self.region = field(ti.i32, shape=n)
        self.load_caudal = field(float, shape=n)  # share of the caudal (-Z) load
        self.load_normal = vec(3, float, shape=n)
        self.support_area = field(float, shape=n)
        self.edge_rest = field(float, shape=e)  # rest length, negative on tendon edges
        self.edge_inv_geom = field(float, shape=e)  # 1 / g_e (k_e = E t / this)
        # state: x and the velocity's origin x_prev, v = (x - x_prev) / dt after every
        # step (integrate_vertex, velocity); points, (x, y, z, 0) (fields.point_field)
        self.x = point_field(float, shape=n)
        self.x_prev = point_field(float, shape=n)
        self.force = None                       # allocated by forces_field()
        # diagnostics
        # largest edge strain, inf for non-finite positions; f32 whatever the precision,
        # because an f64 atomic_max on Vulkan (lavapipe) wrote garbage into it and into
        # the 4 bytes beside it, while the positions were right
        self.max_strain = field(ti.f32, shape=())

    def upload(self, m: Model) -> None:
        """Copy the static model into the fields (same sizes); the state is kept."""
        if np.any(m.load_caudal[:, :2] != 0):
            raise ValueError("the caudal load must point along -Z")
        self.x_rest.from_numpy(m.rest_positions)
        self.region.from_numpy(m.region.astype(np.int32))
        self.load_caudal.from_numpy(-m.load_caudal[:, 2])
        self.load_normal.from_numpy(m.load_normal)
        self.support_area.from_numpy(m.support_area_m2)
        order = self.edge_order(m)
        rest = np.where(m.edge_tissue == 1, -m.rest_length, m.rest_length)
        self.edge_rest.from_numpy(rest[order])
        self.edge_inv_geom.from_numpy(1.0 / np.maximum(m.edge_geometry[order], 1e-9))
        self.upload_topology(m, order)

    def edge_order(self, m: Model) -> np.ndarray:
        """(E,) the model's edge of each of the solver's edges: the model's order."""
        return np.arange(m.n_edges)

    def upload_topology(self, m: Model, order: np.ndarray) -> None:
        """The schedule's topology fields, its edges in ``order`` (:meth:`edge_order`)."""
        raise NotImplementedError

    def set_masses(self, mass: np.ndarray, inv_mass: np.ndarray) -> None:
        """Upload masses (from :meth:`Model.masses`; w = 0 marks an attachment); no kernel
        recompiles."""
        self.mass.from_numpy(mass)
        self.inv_mass.from_numpy(inv_mass)

    def reset(self) -> None:
        self.start_at_rest()

    def load_state(self, x: np.ndarray, x_prev: np.ndarray, v: np.ndarray) -> None:
        """Set the state from (N, 3) arrays, as :meth:`export_state` gives them; ``v``
        must be (x - x_prev) / dt (the schedules that keep no ``v`` derive it)."""
        points_from_numpy(self.x, x)
        points_from_numpy(self.x_prev, x_prev)

    @ti.kernel
    def start_at_rest(self):
        """x = x_prev = x_rest: at rest."""
        ti.loop_config(serialize=self.SERIAL_LOOPS)
        for i in range(self.n):
            self.x[i] = point(self.x_rest[i])
            self.x_prev[i] = self.x[i]

    @ti.kernel
    def rescale_velocity_origin(self, ratio: float):
        """x_prev = x - ratio (x - x_prev): with ratio = dt_new / dt_old the velocity
        (x - x_prev) / dt stays the same when the time step changes."""
        ti.loop_config(serialize=self.SERIAL_LOOPS)
        for i in range(self.n):
            self.x_prev[i] = self.x[i] - ratio * (self.x[i] - self.x_prev[i])

    def forces_field(self):
        """The (N,) point field that ``accumulate_spring_forces`` fills, made on first
        use."""
        if self.force is None:
            self.force = point_field(float, shape=self.n)
        return self.force

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def export_state(self, out: ti.types.ndarray(ndim=3), dt: float):
        """x, x_prev and v (:meth:`velocity`) into out[0], out[1] and out[2], a
        (3, N, 3) array, in one launch: the health check's backup, ten times faster than
        three ``to_numpy`` at 6k vertices (serially where the schedule's loops are,
        :attr:`SERIAL_LOOPS`)."""
        inv_dt = 1.0 / dt
        ti.loop_config(serialize=self.SERIAL_LOOPS)
        for i in range(self.n):
            v = self.velocity(i, inv_dt)
            for c in ti.static(range(3)):
                out[0, i, c] = self.x[i][c]
                out[1, i, c] = self.x_prev[i][c]
                out[2, i, c] = v[c]

    @ti.kernel
    def accumulate_spring_forces(self, out: ti.template(), et_muscle: float, et_tendon: float,
                                 viscosity: float,
                                 spring_damping: float, drag: float, spring_model: ti.i32,
                                 k2_ratio: float, limit: float, load_caudal: float,
                                 load_normal: float, support: float, stiffening: float,
                                 dt: float):
        """The forces of the current state into ``out`` (:meth:`forces_field`), for
        inspection only: the step computes them while it predicts the positions. The
        schedule's ``forces_into`` lays out the work; ``dt`` gives the velocities
        (:meth:`velocity`)."""
        self.forces_into(out, et_muscle, et_tendon, viscosity, spring_damping, drag,
                         spring_model, k2_ratio, limit, load_caudal, load_normal, support,
                         stiffening, 1.0 / dt)

    @ti.kernel
    def integrate_vertices(self, transforms: ti.types.ndarray(ndim=4),
                           loads: ti.types.ndarray(ndim=2), k: ti.i32, integrator: ti.i32,
                           dt: float, et_muscle: float, et_tendon: float, viscosity: float,
                           spring_damping: float, drag: float, spring_model: ti.i32,
                           k2_ratio: float, limit: float, support: float, stiffening: float):
        """Step k of a :class:`~taichi_diaphragm.drivers.ControlBlock` (``transforms``
        its (K, N_REGIONS, 3, 4) [R | t] per region, ``loads`` its (K, 2) caudal and
        normal loads, mN): the prediction of every vertex from the forces at x_n, laid out
        by the schedule's ``predict_vertices``. The serial schedule runs its
        ``predict_vertices`` inside ``advance_steps`` instead."""
        self.predict_vertices(transforms, k, integrator, dt, et_muscle, et_tendon, viscosity,
                              spring_damping, drag, spring_model, k2_ratio, limit,
                              loads[k, 0], loads[k, 1], support, stiffening)

    # ------------------------------------------------------------------ per vertex
    @ti.func
    def external_force(self, i, drag, load_caudal, load_normal, support, stiffening,
                       inv_dt):
        """F_ext - drag m_i v_i + the abdomen's reaction under the loaded area
        (:func:`abdominal_reaction`, A_i = ``support_area``, zero elsewhere): eq. 22
        without its edge terms; v_i from :meth:`velocity`."""
        f = load_normal * point(self.load_normal[i])
        f[2] -= load_caudal * self.load_caudal[i]
        f -= drag * self.mass[i] * self.velocity(i, inv_dt)
        f += abdominal_reaction(self.x[i] - point(self.x_rest[i]), self.support_area[i],
                                support, stiffening)
        return f

    @ti.func
    def edge_force(self, e, i, j, et_muscle, et_tendon, viscosity, spring_damping,
                   spring_model, k2_ratio, limit, inv_dt):
        """Force on i of edge e = ij at the current state (:func:`spring_damper_force`):
        k_ij = E t g_ij, with ``et_*`` the tissue's E t and g_ij the edge's geometry;
        gamma and delta are fractions of the critical 2 sqrt(m_ij k_ij); v_ij from
        :meth:`relative_velocity`."""
        k = (et_tendon if self.is_tendon(e) else et_muscle) / self.edge_inv_geom[e]
        xij = self.x[i] - self.x[j]
        return spring_damper_force(xij, self.relative_velocity(i, j, xij, inv_dt),
                                   self.rest_length(e), k, self.reduced_mass(i, j),
                                   viscosity, spring_damping, spring_model, k2_ratio,
                                   limit)

    @ti.func
    def attachment_position(self, i, transforms: ti.template(), k):
        """x_i = R_g x_i^rest + t_g, the rigid transform [R | t] of vertex i's region g at
        step k of the block (``transforms``: the (K, N_REGIONS, 3, 4) array of a
        :class:`~taichi_diaphragm.drivers.ControlBlock`, a kernel argument), as a point."""
        g = self.region[i]
        p = self.x_rest[i]
        return point(ti.Vector([transforms[k, g, r, 0] * p[0] + transforms[k, g, r, 1] * p[1]
                                + transforms[k, g, r, 2] * p[2] + transforms[k, g, r, 3]
                                for r in ti.static(range(3))]))

    @ti.func
    def velocity(self, i, inv_dt):
        """v_i = (x_i - x_prev_i) / dt, with ``inv_dt`` = 1 / dt; the parallel schedule
        reads its copy instead."""
        return (self.x[i] - self.x_prev[i]) * inv_dt

    @ti.func
    def relative_velocity(self, i, j, xij, inv_dt):
        """v_i - v_j = (x_ij - (x_prev_i - x_prev_j)) / dt, from x_ij = x_i - x_j (as
        :meth:`velocity`, in fewer operations)."""
        return (xij - (self.x_prev[i] - self.x_prev[j])) * inv_dt

    @ti.func
    def integrate_vertex(self, i, force, integrator, dt, transforms: ti.template(), k):
        """Prediction x_{n+1} of vertex i from the force F_n at x_n, and the position the
        step's velocity is measured from, x_prev, so that v = (x - x_prev) / dt once the
        constraints moved x:

        - Verlet (eq. 42): x_{n+1} = 2 x_n - x_{n-1} + dt^2 w F_n, x_prev = x_n;
        - symplectic Euler (eq. 41): x_{n+1} = x_n + dt (v_n + dt w F_n), x_prev = x_n;
        - explicit Euler: x_{n+1} = x_n + dt v_n and v_{n+1} = v_n + dt w F_n, so
          x_prev = x_n - dt^2 w F_n (then 2 x - x_prev is also Verlet's next step);
        - attachments (w = 0): x_{n+1} = R_g x^rest + t_g (:meth:`attachment_position`
          at step k of the block), x_prev = x_n.

        v_n is :meth:`velocity`; it must be read before x_prev_i is written.
        """
        x = self.x[i]
        x_new, x_from = x, x
        w = self.inv_mass[i]
        if w == 0.0:
            x_new = self.attachment_position(i, transforms, k)
        else:
            a = w * force
            if integrator == 0:
                x_new = 2.0 * x - self.x_prev[i] + dt * dt * a
            elif integrator == 1:
                x_new = x + dt * (self.velocity(i, 1.0 / dt) + dt * a)
            else:
                x_new = x + dt * self.velocity(i, 1.0 / dt)
                x_from = x - dt * dt * a
        return x_new, x_from

    @ti.func
    def is_finite(self, p):
        return ti.abs(p[0]) < 1e30 and ti.abs(p[1]) < 1e30 and ti.abs(p[2]) < 1e30

    # ------------------------------------------------------------------ per edge
    @ti.func
    def rest_length(self, e):
        return ti.abs(self.edge_rest[e])

    @ti.func
    def is_tendon(self, e):
        return self.edge_rest[e] < 0.0

    @ti.func
    def edge_active(self, e, muscle_on, tendon_on):
        tendon = self.is_tendon(e)
        return (not tendon and muscle_on != 0) or (tendon and tendon_on != 0)

    @ti.func
    def reduced_mass(self, i, j):
        """m_ij = 1 / (w_i + w_j), the free end's mass if one end is an attachment, the
        lighter one if both are (as :meth:`Model.masses`)."""
        w = self.inv_mass[i] + self.inv_mass[j]
        m = ti.min(self.mass[i], self.mass[j])
        if w > 0.0:
            m = 1.0 / w
        return m

    @ti.func
    def compliance_dt2(self, e, alpha_muscle, alpha_tendon):
        """alpha~ = alpha / dt^2 = 1 / (k_e dt^2) with k_e = E_c t g_e (XPBD eq. 18), from
        the tissue's 1 / (E_c t dt^2) (``alpha_*``, see :func:`tissue_compliance_dt2`)
        times 1 / g_e: no division in the sweeps."""
        return (alpha_tendon if self.is_tendon(e) else alpha_muscle) * self.edge_inv_geom[e]

    @ti.func
    def distance_multiplier_step(self, e, length, w_sum, lam, alpha_muscle, alpha_tendon):
        """d_lambda of edge e's XPBD distance constraint C = |x_ij| - L_e at ``length``
        (:func:`compliant_multiplier_step` with w_i + w_j = ``w_sum`` and alpha~ from
        :meth:`compliance_dt2`), before any scale of the sweep."""
        return compliant_multiplier_step(length - self.rest_length(e), w_sum, lam,
                                         self.compliance_dt2(e, alpha_muscle, alpha_tendon))

    @ti.func
    def strain(self, e, i, j):
        """|L - L0| / L0 of edge e = ij; 0 between two attachments, whose transforms
        alone set its length (:func:`~taichi_diaphragm.stability.edge_strains`)."""
        rest = self.rest_length(e)
        s = ti.abs((self.x[i] - self.x[j]).norm() - rest) / rest
        return ti.select(self.inv_mass[i] + self.inv_mass[j] > 0.0, s, 0.0)


@ti.data_oriented
class ParallelSolver(SolverBase):
    """The parallel schedule: per-vertex gathers over a CSR adjacency, in parallel loops.

    Every per-vertex sum runs over the vertex's incident edges in a fixed order, so the
    same inputs give bit-identical positions on the same backend without atomics. The
    Jacobi passes ping-pong between ``x_pred`` and ``x``; the XPBD multipliers keep one
    copy per edge end, both updated from the same inputs.

    The velocity has a field of its own, ``v`` = (x - x_prev) / dt, set at the end of
    each step (:meth:`finalize_vertex`): the prediction writes x_prev_i while other
    threads still gather the velocities of i's neighbours.
    """

    SCHEDULE = "parallel"

    def __init__(self, model: Model):
        self.v = point_field(float, shape=model.n_vertices)
        super().__init__(model)
        n, e = model.n_vertices, model.n_edges
        self.adj_ptr = field(ti.i32, shape=n + 1)
        self.adj_edge = field(ti.i32, shape=2 * e)
        self.adj_other = field(ti.i32, shape=2 * e)
        self.x_pred = point_field(float, shape=n)
        self.lam = field(float, shape=2 * e)  # XPBD multiplier, one copy per edge end
        self.upload(model)
        self.reset()

    def upload_topology(self, m: Model, order: np.ndarray) -> None:
        self.adj_ptr.from_numpy(m.adj_ptr)
        self.adj_edge.from_numpy(m.adj_edge)
        self.adj_other.from_numpy(m.adj_other)

    def reset(self) -> None:
        super().reset()
        self.v.fill(0.0)

    def load_state(self, x: np.ndarray, x_prev: np.ndarray, v: np.ndarray) -> None:
        super().load_state(x, x_prev, v)
        points_from_numpy(self.v, v)

    @ti.func
    def velocity(self, i, inv_dt):
        """v_i, the copy set at the end of the last step."""
        return self.v[i]

    @ti.func
    def relative_velocity(self, i, j, xij, inv_dt):
        """v_i - v_j, from the copies."""
        return self.v[i] - self.v[j]

    @ti.func
    def finalize_vertex(self, i, x_new, dt):
        """The velocity takes the step's motion: v = (x - x_prev) / dt, computed as
        :meth:`SolverBase.velocity` computes it."""
        self.v[i] = (x_new - self.x_prev[i]) * (1.0 / dt)

    # ------------------------------------------------------------------ kernels
    @ti.func
    def vertex_force(self, i, et_muscle, et_tendon, viscosity, spring_damping, drag,
                     spring_model, k2_ratio, limit, load_caudal, load_normal, support,
                     stiffening, inv_dt):
        """F_i = external (:meth:`external_force`) + sum_j f_ij (:meth:`edge_force`),
        gathered over i's adjacency."""
        f = self.external_force(i, drag, load_caudal, load_normal, support, stiffening,
                                inv_dt)
        for a in range(self.adj_ptr[i], self.adj_ptr[i + 1]):
            f += self.edge_force(self.adj_edge[a], i, self.adj_other[a], et_muscle,
                                 et_tendon, viscosity, spring_damping, spring_model,
                                 k2_ratio, limit, inv_dt)
        return f

    @ti.func
    def forces_into(self, out: ti.template(), et_muscle, et_tendon, viscosity,
                    spring_damping, drag, spring_model, k2_ratio, limit, load_caudal,
                    load_normal, support, stiffening, inv_dt):
        """Every vertex's force gathered into ``out`` (:meth:`vertex_force`)."""
        for i in range(self.n):
            out[i] = self.vertex_force(i, et_muscle, et_tendon, viscosity,
                                       spring_damping, drag, spring_model, k2_ratio,
                                       limit, load_caudal, load_normal, support,
                                       stiffening, inv_dt)

    @ti.func
    def predict_vertices(self, transforms: ti.template(), k, integrator, dt, et_muscle,
                         et_tendon, viscosity, spring_damping, drag, spring_model, k2_ratio,
                         limit, load_caudal, load_normal, support, stiffening):
        """Prediction ``x_pred`` of every vertex (:meth:`integrate_vertex`, at step k of
        the block ``transforms``) from the gathered forces; ``x`` is only read, so the
        gathers see one consistent state, and ``x_prev`` takes the velocity's origin."""
        for i in range(self.n):
            force = zero_point()
            if self.inv_mass[i] != 0.0:
                force = self.vertex_force(i, et_muscle, et_tendon, viscosity,
                                          spring_damping, drag, spring_model, k2_ratio,
                                          limit, load_caudal, load_normal, support,
                                          stiffening, 1.0 / dt)
            x_new, x_from = self.integrate_vertex(i, force, integrator, dt, transforms, k)
            self.x_prev[i] = x_from
            self.x_pred[i] = x_new

    @ti.func
    def cdm_position(self, i, src: ti.template(), muscle_on, tendon_on, omega):
        """Vertex i after one CDM relaxation from ``src``: x_i + omega/n_i sum_j dx_i
        (eqs. 45-46) over its n_i active edges; kinematic vertices stay."""
        xi = src[i]
        wi = self.inv_mass[i]
        acc = zero_point()
        count = 0
        if wi > 0.0:
            for a in range(self.adj_ptr[i], self.adj_ptr[i + 1]):
                e = self.adj_edge[a]
                if self.edge_active(e, muscle_on, tendon_on):
                    j = self.adj_other[a]
                    acc += distance_correction(xi - src[j], self.rest_length(e), wi,
                                               self.inv_mass[j])
                    count += 1
        x_new = xi
        if count > 0:
            x_new = xi + omega / count * acc
        return x_new

    @ti.func
    def xpbd_position(self, i, src: ti.template(), muscle_on, tendon_on, omega, first,
                      alpha_muscle, alpha_tendon, links_from):
        """Vertex i after one Jacobi XPBD relaxation from ``src``, updating its multipliers.

        Per active edge, d_lambda = s (-C - alpha~ lambda) / (w_i + w_j + alpha~)
        (:func:`compliant_multiplier_step`, alpha~ from :meth:`compliance_dt2`), with
        s = omega / max(deg_i, deg_j) so that no vertex takes more than omega times the
        average of its corrections; lambda += d_lambda and
        x_i += w_i d_lambda n_ij. Both ends of an edge keep a copy of lambda and update it
        from the same inputs, so the copies stay equal without atomics. ``first`` starts
        the step at lambda = 0. Edges from ``links_from`` on (the links, when
        :class:`ThroughThickness` solves them) are left out.
        """
        xi = src[i]
        wi = self.inv_mass[i]
        acc = zero_point()
        if wi > 0.0:
            deg_i = self.adj_ptr[i + 1] - self.adj_ptr[i]
            for a in range(self.adj_ptr[i], self.adj_ptr[i + 1]):
                e = self.adj_edge[a]
                if e < links_from and self.edge_active(e, muscle_on, tendon_on):
                    j = self.adj_other[a]
                    lam = 0.0
                    if first == 0:
                        lam = self.lam[a]
                    xij = xi - src[j]
                    length = xij.norm()
                    d_lam = omega / ti.max(deg_i, self.adj_ptr[j + 1] - self.adj_ptr[j]) \
                        * self.distance_multiplier_step(e, length, wi + self.inv_mass[j], lam,
                                                        alpha_muscle, alpha_tendon)
                    self.lam[a] = lam + d_lam
                    acc += wi * d_lam / ti.max(length, 1e-12) * xij
        return xi + acc

    @ti.kernel
    def relax_distance_constraints(self, src: ti.template(), dst: ti.template(),
                                   muscle_on: ti.i32, tendon_on: ti.i32, omega: float,
                                   finalize: ti.i32, dt: float):
        """One Jacobi CDM iteration, dst_i from src (:meth:`cdm_position`): every active
        edge computes its correction from ``src``; each free vertex averages them. On the
        last iteration (``finalize``) the velocity takes the corrections
        (:meth:`finalize_vertex`)."""
        for i in range(self.n):
            x_new = self.cdm_position(i, src, muscle_on, tendon_on, omega)
            dst[i] = x_new
            if finalize != 0:
                self.finalize_vertex(i, x_new, dt)

    @ti.kernel
    def relax_compliant_constraints(self, src: ti.template(), dst: ti.template(),
                                    muscle_on: ti.i32, tendon_on: ti.i32, omega: float,
                                    first: ti.i32, finalize: ti.i32, dt: float,
                                    alpha_muscle: float, alpha_tendon: float,
                                    links_from: ti.i32):
        """One Jacobi XPBD iteration, dst_i from src (:meth:`xpbd_position`); ``finalize``
        as in :meth:`relax_distance_constraints`."""
        for i in range(self.n):
            x_new = self.xpbd_position(i, src, muscle_on, tendon_on, omega, first,
                                       alpha_muscle, alpha_tendon, links_from)
            dst[i] = x_new
            if finalize != 0:
                self.finalize_vertex(i, x_new, dt)

    @ti.kernel
    def finalize_step(self, dt: float):
        """``x_pred`` (the prediction, or the last relaxation when they are even) becomes
        the new state: x = x_pred, v = (x - x_prev) / dt."""
        for i in range(self.n):
            self.x[i] = self.x_pred[i]
            self.finalize_vertex(i, self.x_pred[i], dt)

    @ti.kernel
    def update_velocities(self, dt: float):
        """v = (x - x_prev) / dt, after relaxing ``x`` in place."""
        for i in range(self.n):
            self.finalize_vertex(i, self.x[i], dt)

    @ti.kernel
    def measure_health(self):
        """Largest edge strain |L - L0| / L0 into ``max_strain``; inf if a position is
        not finite."""
        self.max_strain[None] = 0.0
        for i in range(self.n):
            if not self.is_finite(self.x[i]):
                ti.atomic_max(self.max_strain[None], ti.math.inf)
            for a in range(self.adj_ptr[i], self.adj_ptr[i + 1]):
                ti.atomic_max(self.max_strain[None], ti.cast(
                    self.strain(self.adj_edge[a], i, self.adj_other[a]), ti.f32))

    # ------------------------------------------------------------------ schedule
    def start_from_positions(self) -> None:
        """Make the current positions the prediction that :meth:`relax` starts from."""
        self.x_pred.copy_from(self.x)

    def relax(self, n_muscle: int, n_tendon: int, omega: float, dt: float, alpha=None,
              through=None, beta=None, finalize: bool = True) -> None:
        """Python-side loop of Jacobi passes from the prediction ``x_pred`` into ``x``:
        the CDM, or with ``alpha`` (:func:`tissue_compliance_dt2`) XPBD, followed by
        ``through``'s sweep (:class:`ThroughThickness`, ``beta`` from
        :func:`volume_compliance_dt2`) after each pass.

        The passes ping-pong between ``x_pred`` and ``x``, starting so that an odd count
        ends in ``x``, where that last pass also sets the velocity; an even count ends in
        ``x_pred`` and ``finalize_step`` copies it. ``finalize=False`` leaves the
        velocity alone (positions only).
        """
        iters = max(n_muscle, n_tendon)
        links_from = through.links_from if through is not None else self.e
        src, dst = self.x_pred, self.x
        for k in range(iters):
            last = int(finalize and through is None and k == iters - 1 and dst is self.x)
            on = (int(k < n_muscle), int(k < n_tendon))
            if alpha is None:
                self.relax_distance_constraints(src, dst, *on, omega, last, dt)
            else:
                self.relax_compliant_constraints(src, dst, *on, omega, int(k == 0), last, dt,
                                                 *alpha, links_from)
                if through is not None:  # the links and column volumes, every iteration
                    through.relax(dst, k == 0, alpha, beta)
            src, dst = dst, src
        if src is self.x_pred:          # an even count (or none) ended in x_pred
            if finalize:
                self.finalize_step(dt)
            else:
                self.x.copy_from(self.x_pred)
        elif through is not None and finalize:
            self.update_velocities(dt)


@ti.data_oriented
class ThroughThickness:
    """The wall's through-thickness element (``solver.through_thickness``): the links
    between the sheets and one volume per linked bottom vertex
    (:func:`taichi_diaphragm.model.link_columns`), both XPBD constraints at the
    tissue's constraint modulus.

    Three distances from a bottom vertex to a top triangle are also met by the bottom
    vertex's mirror image through the triangle, and the Jacobi passes, which average a
    vertex's corrections over all its edges, leave the links far from converged. So the
    top sheet could pass through the bottom one: 1.7% of the columns of the 6k mesh in
    quiet breathing, and 15% on the 2k mesh with the pressures on the faces, where the
    load must cross the wall. The signed column volume keeps the sheets apart, one
    Gauss-Seidel sweep over the links and then the columns after each Jacobi pass
    carries the load, and a hard floor under each column's volume
    (:data:`~taichi_diaphragm.model.COLUMN_VOLUME_FLOOR`) stops the strong pull of a
    deep inspiration squeezing it through zero; the columns at the attachments are held
    at it again after all the columns
    (:meth:`~taichi_diaphragm.model.Model.attached_columns`).

    The links and the columns are listed colour by colour
    (:func:`~taichi_diaphragm.model.order_by_colour`): no two of a colour share a
    vertex. A sweep is either one serial loop over them (:meth:`relax_through_thickness`,
    for the CPU) or one parallel loop per colour (:meth:`relax_colour_by_colour`, for a
    GPU, which would run a serial loop on one of its threads), each one launch; both do
    the same arithmetic for every constraint, so they agree to
    rounding (5e-12 mm after 40 steps in f64, ``tests/test_serial.py``). :attr:`coloured`
    picks one and may change at any time.

    On the serial schedule the links' ends and multipliers are the solver's own edge
    list and per-edge multipliers (``link_offset`` = the first link's edge id); on the
    parallel one the element keeps a copy.
    """

    def __init__(self, solver: SolverBase, model: Model, coloured: bool = False):
        self.solver = solver
        self.coloured = coloured
        self.links_from = model.n_sheet_edges
        links = model.link_edges
        if len(links) and links[0] != self.links_from:
            raise ValueError("the links must be the model's last edges (build_model)")
        self.n_links, self.n_columns = len(links), len(model.columns)
        if self.n_links == 0 or self.n_columns == 0:
            raise ValueError("the through-thickness element needs a two-sheet mesh with "
                             "links and link columns")
        for name, n in (("link_colour_ptr", self.n_links),
                        ("column_colour_ptr", self.n_columns)):
            ptr = np.asarray(getattr(model, name))
            if ptr[0] != 0 or ptr[-1] != n or np.any(np.diff(ptr) <= 0):
                raise ValueError(f"model.{name} does not group the {n} constraints by "
                                 "colour (build_model lists them so)")
        self.link_colours = np.asarray(model.link_colour_ptr).tolist()
        self.column_colours = np.asarray(model.column_colour_ptr).tolist()
        # the same colour starts, for a kernel that loops over the colours
        self.link_colour_start = field(ti.i32, shape=len(self.link_colours))
        self.column_colour_start = field(ti.i32, shape=len(self.column_colours))
        self.link_colour_start.from_numpy(np.asarray(self.link_colours, np.int32))
        self.column_colour_start.from_numpy(np.asarray(self.column_colours, np.int32))
        if getattr(solver, "edge_ends", None) is not None:
            # the serial solver's edge list and per-edge multipliers hold the links too
            self.link_ends, self.link_lam = solver.edge_ends, solver.lam
            self.link_offset, self.owns_links = self.links_from, False
        else:
            self.link_ends = vector_field(2, ti.i32, shape=self.n_links)
            self.link_lam = field(float, shape=self.n_links)
            self.link_offset, self.owns_links = 0, True
        self.column = vector_field(4, ti.i32, shape=self.n_columns)
        self.column_volume = field(float, shape=self.n_columns)  # V0, negative: tendon
        self.column_lam = field(float, shape=self.n_columns)
        # Model.attached_columns, room for all: painted attachments change them
        self.attached = field(ti.i32, shape=self.n_columns)
        self.n_attached = field(ti.i32, shape=())
        self.attached_colours = [0]
        # ... and where their colours start, room for as many as they can have
        self.attached_colour_start = field(ti.i32, shape=model.attached_colour_bound() + 1)
        self.upload(model)

    def fits(self, model: Model) -> bool:
        """Whether ``model`` has this element's links and columns, in the same colours."""
        return (np.array_equal(model.link_colour_ptr, self.link_colours)
                and np.array_equal(model.column_colour_ptr, self.column_colours))

    def upload(self, model: Model) -> None:
        """Copy the links and columns of ``model`` (same sizes, :meth:`fits`) into the
        fields, e.g. after the regions changed; no kernel recompiles."""
        if not self.fits(model):
            raise ValueError("the model's links or columns changed in number or colours")
        if self.owns_links:
            self.link_ends.from_numpy(model.edges[model.link_edges].astype(np.int32))
        self.column.from_numpy(model.columns.astype(np.int32))
        self.column_volume.from_numpy(np.where(model.column_tissue == 1, -1.0, 1.0)
                                      * model.column_volume)
        ids, ptr = model.attached_columns()
        self.attached.from_numpy(np.pad(ids, (0, self.n_columns - len(ids))))
        self.n_attached[None] = len(ids)
        self.attached_colours = ptr.tolist()
        self.attached_colour_start.from_numpy(
            np.pad(ptr, (0, self.attached_colour_start.shape[0] - len(ptr))))

    def relax(self, x, first: bool, alpha, beta) -> None:
        """One Gauss-Seidel sweep in place on ``x`` (:meth:`sweep`): serially, or colour
        by colour when :attr:`coloured` (:meth:`relax_colour_by_colour`); ``alpha`` and
        ``beta`` as in :meth:`sweep`."""
        if not self.coloured:
            self.relax_through_thickness(x, int(first), *alpha, *beta)
            return
        self.relax_colour_by_colour(x, int(first), *alpha, *beta,
                                    len(self.attached_colours) - 1)

    @ti.kernel
    def relax_through_thickness(self, x: ti.template(), first: ti.i32, alpha_muscle: float,
                                alpha_tendon: float, beta_muscle: float, beta_tendon: float):
        """One serial Gauss-Seidel sweep in place on ``x`` (:meth:`sweep`)."""
        self.sweep(x, first, alpha_muscle, alpha_tendon, beta_muscle, beta_tendon)

    @ti.kernel
    def relax_colour_by_colour(self, x: ti.template(), first: ti.i32, alpha_muscle: float,
                               alpha_tendon: float, beta_muscle: float, beta_tendon: float,
                               n_attached_colours: ti.template()):
        """One Gauss-Seidel sweep in place on ``x`` in one launch of one parallel loop
        per colour, for a GPU: the links colour by colour (:meth:`project_link`), the
        columns (:meth:`project_column`), then the attached columns at the floor
        (:meth:`floor_column`), :data:`~taichi_diaphragm.model.ATTACHED_FLOOR_PASSES`
        times. No two constraints of a colour share a vertex, so each colour's loop does
        the arithmetic of the serial sweep (:meth:`sweep`), and the loops of a launch
        run one after the other.

        The colours' bounds are read from the fields, so new regions recompile nothing,
        unless they change the number of the attached columns' colours (at most
        :meth:`~taichi_diaphragm.model.Model.attached_colour_bound`), a template
        argument. One launch instead of one a colour (32 a sweep on the 7k mesh): on
        the CPU backend's threads a sweep took 1.1 ms instead of 3.8, each launch from
        Python costing about 80 us more than a loop inside one (docs/benchmarks.md).
        """
        for c in ti.static(range(len(self.link_colours) - 1)):
            for l in range(self.link_colour_start[c], self.link_colour_start[c + 1]):
                self.project_link(x, l, first, alpha_muscle, alpha_tendon)
        for c in ti.static(range(len(self.column_colours) - 1)):
            for k in range(self.column_colour_start[c], self.column_colour_start[c + 1]):
                self.project_column(x, k, first, beta_muscle, beta_tendon)
        for _ in ti.static(range(ATTACHED_FLOOR_PASSES)):
            for c in ti.static(range(n_attached_colours)):
                for k in range(self.attached_colour_start[c],
                               self.attached_colour_start[c + 1]):
                    self.floor_column(x, self.attached[k])

    @ti.func
    def sweep(self, x: ti.template(), first, alpha_muscle, alpha_tendon, beta_muscle,
              beta_tendon):
        """One serial Gauss-Seidel sweep in place on ``x``: every link
        (:meth:`project_link`), then every column (:meth:`project_column`), in the
        model's order, then the attached columns at the floor again
        (:meth:`floor_attached`); ``first`` starts the step's multipliers at 0."""
        ti.loop_config(serialize=True)
        for l in range(self.n_links):
            self.project_link(x, l, first, alpha_muscle, alpha_tendon)
        ti.loop_config(serialize=True)
        for c in range(self.n_columns):
            self.project_column(x, c, first, beta_muscle, beta_tendon)
        self.floor_attached(x, self.n_attached[None])

    @ti.func
    def floor_attached(self, x: ti.template(), n):
        """The n attached columns, most attached corners first
        (:meth:`~taichi_diaphragm.model.Model.attached_columns`), held at the volume
        floor serially, :data:`~taichi_diaphragm.model.ATTACHED_FLOOR_PASSES` times, in
        place on ``x`` (:meth:`floor_column`)."""
        ti.loop_config(serialize=True)
        for r in range(ATTACHED_FLOOR_PASSES * n):
            self.floor_column(x, self.attached[r % n])

    @ti.func
    def project_link(self, x: ti.template(), l, first, alpha_muscle, alpha_tendon):
        """XPBD projection of link l = ij in place on ``x``: C = |x_ij| - L_ij,
        alpha~ = 1 / (E_c t g_ij dt^2) (``alpha_*``, as the sheets' edges), d_lambda from
        :func:`compliant_multiplier_step`, x_i += w_i d_lambda n, x_j -= w_j d_lambda n
        with n = x_ij / |x_ij|; ``first`` starts its multiplier at 0."""
        s = self.solver
        e = self.links_from + l  # the links are the last edges
        k = self.link_offset + l
        i, j = self.link_ends[k][0], self.link_ends[k][1]
        wi, wj = s.inv_mass[i], s.inv_mass[j]
        lam = 0.0
        if first == 0:
            lam = self.link_lam[k]
        if wi + wj > 0.0:
            xij = x[i] - x[j]
            length = xij.norm()
            d_lam = s.distance_multiplier_step(e, length, wi + wj, lam, alpha_muscle,
                                               alpha_tendon)
            n = xij / ti.max(length, 1e-12)
            x[i] = x[i] + wi * d_lam * n  # plain stores: no atomics in a parallel loop
            x[j] = x[j] - wj * d_lam * n
            lam += d_lam
        self.link_lam[k] = lam

    @ti.func
    def project_column(self, x: ti.template(), c, first, beta_muscle, beta_tendon):
        """XPBD projection of column c = (b, t1, t2, t3) in place on ``x``: C = V - V0
        with V the signed volume (:func:`tet_volume_gradients`), alpha~ = V0 / (E_c dt^2)
        (``beta_*``, :func:`volume_compliance_dt2`), the energy E_c (V - V0)^2 / (2 V0) of
        a through-thickness strain (V - V0) / V0 at modulus E_c; d_lambda from
        :func:`compliant_multiplier_step` with sum_k w_k |grad_k C|^2, and
        x_k += w_k d grad_k C with d = max(d_lambda, d_min): the column also keeps
        :data:`~taichi_diaphragm.model.COLUMN_VOLUME_FLOOR` V0 at least, a hard
        constraint (d_min, :func:`volume_floor_step`) whose push does not enter lambda,
        the compliant constraint's multiplier; ``first`` starts that at 0."""
        q = self.column[c]
        g, w_sum, volume = self.column_state(x, q)
        v0 = ti.abs(self.column_volume[c])
        beta = beta_tendon if self.column_volume[c] < 0.0 else beta_muscle
        lam = 0.0
        if first == 0:
            lam = self.column_lam[c]
        if w_sum > 0.0:
            d_lam = compliant_multiplier_step(volume - v0, w_sum, lam, beta * v0)
            d = ti.max(d_lam, volume_floor_step(volume, COLUMN_VOLUME_FLOOR * v0, w_sum))
            self.move_column(x, q, d, g)
            lam += d_lam
        self.column_lam[c] = lam

    @ti.func
    def floor_column(self, x: ti.template(), c):
        """Column c held at the volume floor alone, in place on ``x``: where V <
        :data:`~taichi_diaphragm.model.COLUMN_VOLUME_FLOOR` V0, x_k += w_k d_min grad_k V
        (:func:`volume_floor_step`); its multiplier stays. The volume alone
        (:func:`tet_volume`) decides; the gradients follow only under the floor."""
        q = self.column[c]
        v_min = COLUMN_VOLUME_FLOOR * ti.abs(self.column_volume[c])
        if tet_volume(x[q[0]], x[q[1]], x[q[2]], x[q[3]]) < v_min:
            g, w_sum, volume = self.column_state(x, q)
            if w_sum > 0.0 and volume < v_min:
                self.move_column(x, q, volume_floor_step(volume, v_min, w_sum), g)

    @ti.func
    def column_state(self, x: ti.template(), q):
        """(grad V as a 4 x 4 matrix, sum_k w_k |grad_k V|^2, V) of the column with
        corners q at ``x`` (:func:`tet_volume_gradients`)."""
        g = tet_volume_gradients(x[q[0]], x[q[1]], x[q[2]], x[q[3]])
        w_sum = 0.0
        for k in ti.static(range(4)):
            w_sum += self.solver.inv_mass[q[k]] * g[:, k].dot(g[:, k])
        return g, w_sum, (x[q[1]] - x[q[0]]).dot(g[:, 1])

    @ti.func
    def move_column(self, x: ti.template(), q, d, g):
        """x_k += w_k d grad_k V for the corners q of a column."""
        for k in ti.static(range(4)):
            x[q[k]] = x[q[k]] + self.solver.inv_mass[q[k]] * d * g[:, k]
