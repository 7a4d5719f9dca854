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
   and the column volumes (:class:`~taichi_diaphragm.through_thickness.ThroughThickness`: one serial loop, or on a GPU one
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

from .fields import field, point, point_field, points_from_numpy, vector_field, zero_point
from .model import Model
from .regions import TISSUE_TENDON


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


@ti.data_oriented
class SolverBase:
    """The fields every schedule shares (the model's per-vertex and per-edge values and
    the state) and the per-vertex and per-edge maths on them.

    A schedule adds its topology (:meth:`upload_topology`), the ``@ti.func``s
    ``forces_into`` and ``predict_vertices`` that :meth:`accumulate_forces` and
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
        rest = np.where(m.edge_tissue == TISSUE_TENDON, -m.rest_length, m.rest_length)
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
        """The (N,) point field that ``accumulate_forces`` fills, made on first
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
    def accumulate_forces(self, out: ti.template(), et_muscle: float, et_tendon: float,
                          viscosity: float, spring_damping: float, drag: float,
                          spring_model: ti.i32, k2_ratio: float, limit: float,
                          load_caudal: float, load_normal: float, support: float,
                          stiffening: float, dt: float):
        """The forces of eq. 22 (loads, drag, the abdominal support and every edge) at
        the current state into ``out`` (:meth:`forces_field`), for inspection only: the
        step computes them while it predicts the positions. The schedule's
        ``forces_into`` lays out the work; ``dt`` gives the velocities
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
    def move_distance_ends(self, x: ti.template(), i, j, wi, wj, d_lam, xij, length):
        """The position update of an XPBD distance constraint on ``x`` (Macklin et al.
        2016): x_i += w_i d_lambda n, x_j -= w_j d_lambda n, n = x_ij / |x_ij|. Plain
        stores, no atomics: the colour-by-colour and serial loops that call it give a
        vertex to one constraint at a time."""
        n = xij / ti.max(length, 1e-12)
        x[i] = x[i] + wi * d_lam * n
        x[j] = x[j] - wj * d_lam * n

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
        :class:`~taichi_diaphragm.through_thickness.ThroughThickness` solves them) are left out.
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
        ``through``'s sweep (:class:`~taichi_diaphragm.through_thickness.ThroughThickness`, ``beta`` from
        :func:`~taichi_diaphragm.through_thickness.volume_compliance_dt2`) after each pass.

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
