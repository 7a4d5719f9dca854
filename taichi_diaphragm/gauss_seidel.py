"""Graph-coloured Gauss-Seidel sweeps (CDM or XPBD) on a
:class:`~taichi_diaphragm.solver.ParallelSolver`.

``Simulation`` uses it when ``solver.sweep`` is ``gauss_seidel`` (the parallel schedule).

A Jacobi iteration (``ParallelSolver.relax_distance_constraints``) computes every
correction from the previous iterate. Gauss-Seidel uses each update as soon as it is made. With the
vertices coloured so that no edge joins two of one colour
(:mod:`taichi_diaphragm.coloring`), the vertices of a colour only read neighbours of
other colours: all of them are relaxed at once, in place, by one parallel loop, and a
sweep is one launch of one such loop per colour, in colour order (the loops of a launch
run one after the other). Each vertex gathers the same
corrections as the Jacobi kernel (``ParallelSolver.cdm_position``, eqs. 45-46) over its
active edges and moves by ``omega / count`` times their sum, so ``omega = 1`` and one colour per
vertex would be exactly the Jacobi update; what changes is only which positions it reads.
XPBD constraints are coloured by edge instead (no two edges of a colour share a vertex):
each edge updates its one multiplier and moves both its ends, as in Macklin et al. 2016.

The same inputs give bit-identical positions on the same backend: the order of the
colours is fixed and each vertex's sum runs over its adjacency in a fixed order.

Use, on the solver of a Simulation on the parallel schedule (``solver.schedule:
parallel``; the serial and split ones keep no ``x_pred``), positions in ``x``,
prediction in ``x_pred``::

    from taichi_diaphragm.coloring import colour_model
    from taichi_diaphragm.gauss_seidel import ColouredGaussSeidel
    gs = ColouredGaussSeidel(sim.solver, colour_model(sim.model))
    s = sim.solver
    s.x.copy_from(s.x_pred)
    gs.relax(s.x, n_muscle=2, n_tendon=5, omega=1.0)   # in place
    s.update_velocities(dt)                            # v = (x - x_prev) / dt
"""

import numpy as np
import taichi as ti

from .coloring import Colouring, colour_constraints
from .fields import field, vector_field
from .solver import ParallelSolver, tissue_compliance_dt2


@ti.data_oriented
class ColouredGaussSeidel:
    """Coloured Gauss-Seidel sweeps over a :class:`ParallelSolver`'s constraints.

    Reads the solver's ``inv_mass``, ``edge_rest`` (with the tendon sign), ``adj_ptr``,
    ``adj_edge`` and ``adj_other`` fields (so masses and rest lengths uploaded later are
    used as they are), and updates any position field of the solver's size in place.
    The colouring must be of the same graph (``colour_model(model)``). It depends only on
    the edges, so it stays valid when ``ParallelSolver.upload`` brings new labels, tissues or
    masses on the same edges (``Simulation.set_regions``); a model with other edges needs
    a new colouring and a new instance.

    It relaxes the thesis's CDM constraints, or the XPBD compliant ones.
    """

    def __init__(self, solver: ParallelSolver, colouring: Colouring,
                 edges: np.ndarray | None = None):
        """``colouring``: of the vertices (``colour_model``), for the CDM sweeps.
        ``edges``: the model's (E, 2) edges, for the XPBD sweeps (coloured by edge on
        first use, :func:`~taichi_diaphragm.coloring.colour_constraints`)."""
        if colouring.n_vertices != solver.n:
            raise ValueError(f"the colouring has {colouring.n_vertices} vertices, the solver "
                             f"{solver.n}")
        self.solver = solver
        self.colouring = colouring
        self.order = field(ti.i32, shape=max(solver.n, 1))
        if solver.n:
            self.order.from_numpy(np.ascontiguousarray(colouring.order, np.int32))
        #: (start, count) in ``order`` of each colour, in sweep order
        self.groups = [(int(colouring.ptr[c]), int(colouring.ptr[c + 1] - colouring.ptr[c]))
                       for c in range(colouring.n_colours)]
        self._edges = None if edges is None else np.asarray(edges, np.int32).reshape(-1, 2)
        self.edge_groups = None

    def _colour_edges(self) -> None:
        """Edge colouring and its fields: edge ids by colour, their ends, one lambda each."""
        if self._edges is None:
            raise ValueError("XPBD Gauss-Seidel sweeps need the model's edges "
                             "(ColouredGaussSeidel(solver, colouring, edges=model.edges))")
        ec = colour_constraints(self._edges, self.solver.n)
        e = max(len(self._edges), 1)
        self.edge_order = field(ti.i32, shape=e)
        self.edge_ends = vector_field(2, ti.i32, shape=e)
        self.edge_lam = field(float, shape=e)
        if len(self._edges):
            self.edge_order.from_numpy(np.ascontiguousarray(ec.order, np.int32))
            self.edge_ends.from_numpy(self._edges)
        self.edge_groups = [(int(ec.ptr[c]), int(ec.ptr[c + 1] - ec.ptr[c]))
                            for c in range(ec.n_colours)]

    @property
    def n_colours(self) -> int:
        return len(self.groups)

    @ti.kernel
    def relax_distance_constraints_coloured(self, x: ti.template(), muscle_on: ti.i32,
                                            tendon_on: ti.i32, omega: float):
        """One CDM sweep in place on ``x``, one parallel loop per vertex colour
        (:attr:`groups`, fixed for this instance) in colour order, in one launch: each
        vertex of a colour relaxed at once by :meth:`ParallelSolver.cdm_position` (no
        two of a colour are neighbours); kinematic vertices stay."""
        s = self.solver
        for g in ti.static([g for g in self.groups if g[1]]):
            for k in range(g[0], g[0] + g[1]):
                i = self.order[k]
                x[i] = s.cdm_position(i, x, muscle_on, tendon_on, omega)

    @ti.kernel
    def relax_compliant_constraints_coloured(self, x: ti.template(), muscle_on: ti.i32,
                                             tendon_on: ti.i32, omega: float, first: ti.i32,
                                             alpha_muscle: float, alpha_tendon: float):
        """One XPBD sweep in place on ``x``, one parallel loop per edge colour
        (:attr:`edge_groups`: no two edges of a colour share a vertex) in colour order,
        in one launch. Each active edge: d_lambda = omega (-C - alpha~ lambda) /
        (w_i + w_j + alpha~) (:func:`compliant_multiplier_step`), lambda += d_lambda,
        x_i += w_i d_lambda n, x_j -= w_j d_lambda n (Macklin et al. 2016, eq. 18 and
        its position update)."""
        s = self.solver
        for g in ti.static([g for g in self.edge_groups if g[1]]):
            for k in range(g[0], g[0] + g[1]):
                e = self.edge_order[k]
                i, j = self.edge_ends[e][0], self.edge_ends[e][1]
                wi, wj = s.inv_mass[i], s.inv_mass[j]
                if s.edge_active(e, muscle_on, tendon_on) and wi + wj > 0.0:
                    lam = 0.0
                    if first == 0:
                        lam = self.edge_lam[e]
                    xij = x[i] - x[j]
                    length = xij.norm()
                    d_lam = omega * s.distance_multiplier_step(e, length, wi + wj, lam,
                                                               alpha_muscle, alpha_tendon)
                    self.edge_lam[e] = lam + d_lam
                    s.move_distance_ends(x, i, j, wi, wj, d_lam, xij, length)

    def sweep(self, x, muscle_on: bool = True, tendon_on: bool = True,
              omega: float = 1.0, xpbd_tissues=None, first: bool = False,
              dt: float = 1.0) -> None:
        """One Gauss-Seidel iteration over every colour, in place on ``x``: the CDM by
        vertex colour, or with ``xpbd_tissues`` (the
        :class:`~taichi_diaphragm.config.TissuesParams`) XPBD by edge colour at time step
        ``dt``, ``first`` starting the multipliers at 0."""
        on = (int(bool(muscle_on)), int(bool(tendon_on)))
        if xpbd_tissues is None:
            self.relax_distance_constraints_coloured(x, *on, float(omega))
            return
        if self.edge_groups is None:
            self._colour_edges()
        self.relax_compliant_constraints_coloured(x, *on, float(omega), int(bool(first)),
                                                  *tissue_compliance_dt2(xpbd_tissues, dt))

    def relax(self, x, n_muscle: int, n_tendon: int, omega: float = 1.0, xpbd_tissues=None,
              dt: float = 1.0) -> int:
        """max(n_muscle, n_tendon) sweeps in place on ``x``; sweep k relaxes the muscle
        edges while k < n_muscle and the tendon ones while k < n_tendon (the schedule of
        ``Simulation._relax``). Returns the number of sweeps."""
        iters = max(int(n_muscle), int(n_tendon), 0)
        for k in range(iters):
            self.sweep(x, k < n_muscle, k < n_tendon, omega, xpbd_tissues, k == 0, dt)
        return iters
