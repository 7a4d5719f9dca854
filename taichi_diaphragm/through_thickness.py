"""The wall's through-thickness element: the links between the two sheets and one
signed volume per linked bottom vertex, XPBD constraints solved by a Gauss-Seidel sweep
after each Jacobi pass (``solver.through_thickness``, :class:`ThroughThickness`).

The sweep runs on any schedule's positions: the serial and split schedules call its
per-constraint functions from inside their own launches
(:class:`~taichi_diaphragm.serial.SerialSolver`,
:class:`~taichi_diaphragm.split.SplitSolver`), the parallel one launches it
(:meth:`ThroughThickness.relax`). Units: mm, kg, s; moduli in kPa = kg/(mm s^2).
"""

import numpy as np
import taichi as ti

from .fields import cross_points, field, vector_field
from .model import ATTACHED_FLOOR_PASSES, COLUMN_VOLUME_FLOOR, Model
from .regions import TISSUE_TENDON
from .solver import SolverBase, compliant_multiplier_step


def volume_compliance_dt2(tissues, dt: float) -> tuple[float, float]:
    """1 / (E_c dt^2) of the muscle and of the tendon, E_c in kPa = kg/(mm s^2): times a
    column's rest volume V0 it is the alpha~ of its volume constraint (energy
    E_c (V - V0)^2 / (2 V0), :meth:`ThroughThickness.project_column`)."""
    return tuple(1.0 / (t.constraint_modulus * dt * dt) for t in (tissues.muscle,
                                                                  tissues.tendon))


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
    for the CPU) or one parallel loop per colour
    (:meth:`relax_through_thickness_coloured`, for a GPU, which would run a serial loop
    on one of its threads), each one launch; both do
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
        self.column_volume.from_numpy(np.where(model.column_tissue == TISSUE_TENDON, -1.0, 1.0)
                                      * model.column_volume)
        ids, ptr = model.attached_columns()
        self.attached.from_numpy(np.pad(ids, (0, self.n_columns - len(ids))))
        self.n_attached[None] = len(ids)
        self.attached_colours = ptr.tolist()
        self.attached_colour_start.from_numpy(
            np.pad(ptr, (0, self.attached_colour_start.shape[0] - len(ptr))))

    def relax(self, x, first: bool, alpha, beta) -> None:
        """One Gauss-Seidel sweep in place on ``x`` (:meth:`sweep`): serially, or colour
        by colour when :attr:`coloured` (:meth:`relax_through_thickness_coloured`);
        ``alpha`` and ``beta`` as in :meth:`sweep`."""
        if not self.coloured:
            self.relax_through_thickness(x, int(first), *alpha, *beta)
            return
        self.relax_through_thickness_coloured(x, int(first), *alpha, *beta,
                                              len(self.attached_colours) - 1)

    @ti.kernel
    def relax_through_thickness(self, x: ti.template(), first: ti.i32, alpha_muscle: float,
                                alpha_tendon: float, beta_muscle: float, beta_tendon: float):
        """One serial Gauss-Seidel sweep in place on ``x`` (:meth:`sweep`)."""
        self.sweep(x, first, alpha_muscle, alpha_tendon, beta_muscle, beta_tendon)

    @ti.kernel
    def relax_through_thickness_coloured(self, x: ti.template(), first: ti.i32,
                                         alpha_muscle: float, alpha_tendon: float,
                                         beta_muscle: float, beta_tendon: float,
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
            s.move_distance_ends(x, i, j, wi, wj, d_lam, xij, length)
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
