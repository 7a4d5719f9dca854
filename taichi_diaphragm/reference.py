"""A plain NumPy implementation of one MSM -> CDM step, for checking the Taichi solver.

It follows the same equations as :mod:`taichi_diaphragm.solver` written the obvious way
(edge loops vectorised with ``np.add.at``), with none of its data layout. It is slow and
only meant for small meshes in tests and as the benchmark baseline.
"""
from __future__ import annotations

import numpy as np

from .config import Params
from .drivers import AttachmentAxes, advance_phase, compute_control
from .model import ATTACHED_FLOOR_PASSES, COLUMN_VOLUME_FLOOR, Model
from .regions import TISSUE_MUSCLE, TISSUE_TENDON


class ReferenceSimulation:
    """State and stepping in NumPy float64, mirroring :class:`taichi_diaphragm.sim.Simulation`."""

    def __init__(self, model: Model, params: Params):
        self.model, self.params = model, params
        self.mass, self.w, self.edge_mass = model.masses(params.tissues,
                                                         params.abdomen.added_mass)
        self.x = model.rest_positions.copy()
        self.x_prev = self.x.copy()
        self.v = np.zeros_like(self.x)
        self.axes = AttachmentAxes.from_rest(model.rest_positions, model.region)
        self.phase = 0.0

    def forces(self, load_caudal: float, load_normal: float) -> np.ndarray:
        m, p = self.model, self.params
        s = p.solver
        i, j = m.edges[:, 0], m.edges[:, 1]
        k = m.edge_stiffness(p.tissues)                                 # E t g_e
        xij = self.x[i] - self.x[j]
        length = np.linalg.norm(xij, axis=1)
        n = xij / length[:, None]
        stretch = length - m.rest_length
        if s.spring_model == "hooke":
            mag = -k * stretch                                           # eq. 24
        else:                                                            # eq. 32
            r, k1 = stretch / m.rest_length, k * m.rest_length
            k2, lc = s.basafa_k2_ratio * k1, s.basafa_limit_strain
            inner = k1 * r + k2 * r ** 3
            outer = (k1 * lc + k2 * lc ** 3 + (k1 + 3 * k2 * lc ** 2) * (np.abs(r) - lc)) * np.sign(r)
            mag = -np.where(np.abs(r) <= lc, inner, outer)
        vij = self.v[i] - self.v[j]
        crit = 2.0 * np.sqrt(self.edge_mass * k)
        fe = (mag[:, None] * n - s.viscosity * crit[:, None] * vij               # eq. 25
              - s.spring_damping * crit[:, None] * np.sum(vij * n, axis=1)[:, None] * n)  # eq. 26
        f = load_caudal * m.load_caudal + load_normal * m.load_normal
        f -= s.drag * self.mass[:, None] * self.v
        d = self.x - m.rest_positions
        f -= p.abdomen.support_stiffness * 1e3 * m.support_area_m2[:, None] * (
            1.0 + p.abdomen.stiffening_coefficient * np.sum(d * d, axis=1))[:, None] * d
        np.add.at(f, i, fe)
        np.add.at(f, j, -fe)
        return f

    def step(self) -> None:
        m, p = self.model, self.params
        dt = p.solver.dt
        self.phase, _ = advance_phase(self.phase, dt, p.breathing.period)
        c = compute_control(p.breathing, self.phase, self.axes)
        f = self.forces(c.load_caudal, c.load_normal)
        free = m.free
        x_old = self.x.copy()
        integ = p.solver.integrator
        if integ == "verlet":                                            # eq. 42
            x_new = 2 * self.x - self.x_prev + dt * dt * self.w[:, None] * f
            v_new = (x_new - self.x) / dt
        elif integ == "symplectic_euler":                                # eq. 41
            v_new = self.v + dt * self.w[:, None] * f
            x_new = self.x + dt * v_new
        else:
            x_new = self.x + dt * self.v
            v_new = self.v + dt * self.w[:, None] * f
        # attachments: x = R x_rest + t per region
        t = c.transforms[m.region]
        x_kin = np.einsum("nij,nj->ni", t[:, :, :3], m.rest_positions) + t[:, :, 3]
        x_new = np.where(free[:, None], x_new, x_kin)
        v_new = np.where(free[:, None], v_new, (x_kin - self.x) / dt)
        self.x_prev = x_old
        x_pred = x_new.copy()
        relax = {("xpbd", "jacobi"): self.relax_compliant, ("cdm", "jacobi"): self.relax,
                 ("xpbd", "gauss_seidel"): self.relax_compliant_gauss_seidel,
                 ("cdm", "gauss_seidel"): self.relax_gauss_seidel}[
            (p.solver.constraints, p.solver.sweep)]
        x_new = relax(x_new, p.tissues.muscle.relaxations, p.tissues.tendon.relaxations,
                      p.solver.relaxation_factor)
        # v = v_pred + (x - x_pred) / dt: (x - x_n) / dt plus the explicit-Euler offset
        # v_pred - (x_pred - x_n) / dt (the solver folds dt times it into x_prev)
        offset = np.where(free[:, None], v_new - (x_pred - x_old) / dt, 0.0) \
            if integ == "explicit_euler" else 0.0
        self.v = (x_new - x_old) / dt + offset
        self.x = x_new

    def relax(self, x: np.ndarray, n_muscle: int, n_tendon: int, omega: float) -> np.ndarray:
        """Jacobi CDM (eqs. 45-46), corrections averaged per vertex over its active edges."""
        m = self.model
        i, j = m.edges[:, 0], m.edges[:, 1]
        wi, wj = self.w[i], self.w[j]
        for it in range(max(n_muscle, n_tendon)):
            active = self._active(it, n_muscle, n_tendon)
            xij = x[i] - x[j]
            length = np.linalg.norm(xij, axis=1)
            d = (length - m.rest_length) / length
            wsum = np.where(active, wi + wj, 1.0)
            ci = np.where(active[:, None], -(wi / wsum * d)[:, None] * xij, 0.0)
            cj = np.where(active[:, None], (wj / wsum * d)[:, None] * xij, 0.0)
            acc = np.zeros_like(x)
            cnt = np.zeros(len(x))
            np.add.at(acc, i, ci)
            np.add.at(acc, j, cj)
            np.add.at(cnt, i, active & (wi > 0))
            np.add.at(cnt, j, active & (wj > 0))
            upd = (cnt > 0) & m.free
            x = x.copy()
            x[upd] += omega * acc[upd] / cnt[upd, None]
        return x

    def relax_compliant(self, x: np.ndarray, n_muscle: int, n_tendon: int,
                        omega: float) -> np.ndarray:
        """Jacobi XPBD (Macklin et al. 2016, eq. 18): per edge
        d_lambda = s_e (-C - alpha~ lambda) / (w_i + w_j + alpha~), alpha~ = 1 / (k_e dt^2),
        s_e = omega / max(deg_i, deg_j); x_i += w_i d_lambda n_ij, x_j -= w_j d_lambda n_ij.
        With ``solver.through_thickness`` (and link columns) the links leave the Jacobi
        pass and :meth:`relax_through_thickness` follows each one."""
        m, dt = self.model, self.params.solver.dt
        i, j = m.edges[:, 0], m.edges[:, 1]
        wi, wj = self.w[i], self.w[j]
        deg = np.bincount(m.edges.ravel(), minlength=m.n_vertices)
        scale = omega / np.maximum(deg[i], deg[j])
        alpha_t = 1.0 / (m.edge_stiffness(self.params.tissues, constraint=True) * dt * dt)
        through = self.params.solver.through_thickness and len(m.columns) > 0
        jacobi = np.arange(m.n_edges) < (m.n_sheet_edges if through else m.n_edges)
        lam = np.zeros(m.n_edges)
        lam_column = np.zeros(len(m.columns))
        for it in range(max(n_muscle, n_tendon)):
            active = self._active(it, n_muscle, n_tendon) & jacobi
            xij = x[i] - x[j]
            length = np.linalg.norm(xij, axis=1)
            d_lam = np.where(active, scale * (-(length - m.rest_length) - alpha_t * lam)
                             / (wi + wj + alpha_t), 0.0)
            lam += d_lam
            n = xij / length[:, None]
            dx = np.zeros_like(x)
            np.add.at(dx, i, (wi * d_lam)[:, None] * n)
            np.add.at(dx, j, -(wj * d_lam)[:, None] * n)
            x = x + dx
            if through:
                x = self.relax_through_thickness(x, alpha_t, lam, lam_column)
        return x

    def relax_through_thickness(self, x, alpha_t, lam, lam_column):
        """One Gauss-Seidel sweep over the links, then over the link columns, in order:
        links as in :meth:`relax_compliant` without the scale; columns C = V - V0 with
        alpha~ = V0 / (E_c dt^2) and d_lambda = (-C - alpha~ lambda) /
        (sum_k w_k |grad_k V|^2 + alpha~), x_k += w_k d grad_k V with d the larger of
        d_lambda and the volume floor's (V_min - V) / sum_k w_k |grad_k V|^2,
        V_min = ``COLUMN_VOLUME_FLOOR`` V0; then the attached columns
        (``Model.attached_columns``, colour by colour) are held at the floor again,
        ``ATTACHED_FLOOR_PASSES`` times.

        The model lists them colour by colour (``Model.link_colour_ptr`` and
        ``column_colour_ptr``), and the constraints of a colour share no vertex, so each
        colour is one vectorised update and the result is that of the serial order."""
        m, dt, w = self.model, self.params.solver.dt, self.w
        link_colours, column_colours = (
            [np.arange(lo, hi) for lo, hi in zip(ptr[:-1], ptr[1:])]
            for ptr in (m.link_colour_ptr, m.column_colour_ptr))
        x = x.copy()
        links = m.link_edges
        for group in link_colours:
            e = links[group]
            a, b = m.edges[e, 0], m.edges[e, 1]
            ws = w[a] + w[b]
            ok = ws > 0
            e, a, b, ws = e[ok], a[ok], b[ok], ws[ok]
            xij = x[a] - x[b]
            length = np.linalg.norm(xij, axis=1)
            d = (-(length - m.rest_length[e]) - alpha_t[e] * lam[e]) / (ws + alpha_t[e])
            lam[e] += d
            n = xij / length[:, None]
            x[a] += (w[a] * d)[:, None] * n
            x[b] -= (w[b] * d)[:, None] * n
        modulus = np.array([self.params.tissues.muscle.constraint_modulus,
                            self.params.tissues.tendon.constraint_modulus])
        for c in column_colours:
            q = m.columns[c]
            grads, w_sum, volume = self.column_state(x, q)
            ok = w_sum > 0
            v0 = m.column_volume[c]
            alpha = v0 / (modulus[m.column_tissue[c]] * dt * dt)
            safe = np.where(ok, w_sum, 1.0)
            d = np.where(ok, (-(volume - v0) - alpha * lam_column[c]) / (safe + alpha), 0.0)
            lam_column[c] += d
            push = np.where(ok, np.maximum(d, (COLUMN_VOLUME_FLOOR * v0 - volume) / safe), 0.0)
            for k, g in enumerate(grads):
                x[q[:, k]] += (w[q[:, k]] * push)[:, None] * g
        ids, ptr = m.attached_columns()
        for lo, hi in list(zip(ptr[:-1], ptr[1:])) * ATTACHED_FLOOR_PASSES:
            c = ids[lo:hi]
            grads, w_sum, volume = self.column_state(x, m.columns[c])
            v_min = COLUMN_VOLUME_FLOOR * m.column_volume[c]
            push = np.where((w_sum > 0) & (volume < v_min),
                            (v_min - volume) / np.where(w_sum > 0, w_sum, 1.0), 0.0)
            for k, g in enumerate(grads):
                x[m.columns[c, k]] += (w[m.columns[c, k]] * push)[:, None] * g
        return x

    def column_state(self, x, q):
        """(grad_k V for k = 0..3, sum_k w_k |grad_k V|^2, V) of the columns with corners
        q (C, 4) at ``x``."""
        w = self.w
        p0, p1, p2, p3 = (x[q[:, k]] for k in range(4))
        g1 = np.cross(p2 - p0, p3 - p0) / 6
        g2 = np.cross(p3 - p0, p1 - p0) / 6
        g3 = np.cross(p1 - p0, p2 - p0) / 6
        grads = (-(g1 + g2 + g3), g1, g2, g3)
        w_sum = sum(w[q[:, k]] * np.sum(g * g, axis=1) for k, g in enumerate(grads))
        return grads, w_sum, np.sum((p1 - p0) * g1, axis=1)

    def _active(self, it: int, n_muscle: int, n_tendon: int) -> np.ndarray:
        m = self.model
        return (((m.edge_tissue == TISSUE_MUSCLE) & (it < n_muscle))
                | ((m.edge_tissue == TISSUE_TENDON) & (it < n_tendon))) \
            & ((self.w[m.edges[:, 0]] + self.w[m.edges[:, 1]]) > 0)

    def relax_gauss_seidel(self, x: np.ndarray, n_muscle: int, n_tendon: int,
                           omega: float) -> np.ndarray:
        """CDM Gauss-Seidel: vertex colours in turn (``coloring.colour_model``); each
        vertex of a colour averages its active edges' corrections (eqs. 45-46) from the
        current positions."""
        from .coloring import colour_model

        m = self.model
        col = colour_model(m)
        i, j = m.edges[:, 0], m.edges[:, 1]
        x = x.copy()
        for it in range(max(n_muscle, n_tendon)):
            active = self._active(it, n_muscle, n_tendon)
            for c in range(col.n_colours):
                xij = x[i] - x[j]
                length = np.linalg.norm(xij, axis=1)
                d = ((length - m.rest_length) / length)[:, None] * xij
                wsum = np.where(active, self.w[i] + self.w[j], 1.0)
                acc, cnt = np.zeros_like(x), np.zeros(len(x))
                for end, other, sign in ((i, j, -1.0), (j, i, 1.0)):
                    sel = active & (col.colour[end] == c) & (self.w[end] > 0)
                    np.add.at(acc, end[sel], sign * (self.w[end] / wsum)[sel, None] * d[sel])
                    np.add.at(cnt, end[sel], 1)
                upd = cnt > 0
                x[upd] += omega * acc[upd] / cnt[upd, None]
        return x

    def relax_compliant_gauss_seidel(self, x: np.ndarray, n_muscle: int, n_tendon: int,
                                     omega: float) -> np.ndarray:
        """XPBD Gauss-Seidel: edge colours in turn (``coloring.colour_constraints``); each
        edge d_lambda = omega (-C - alpha~ lambda) / (w_i + w_j + alpha~), both ends move."""
        from .coloring import colour_constraints

        m, dt = self.model, self.params.solver.dt
        col = colour_constraints(m.edges, m.n_vertices)
        alpha_t = 1.0 / (m.edge_stiffness(self.params.tissues, constraint=True) * dt * dt)
        lam = np.zeros(m.n_edges)
        x = x.copy()
        for it in range(max(n_muscle, n_tendon)):
            active = self._active(it, n_muscle, n_tendon)
            for c in range(col.n_colours):
                g = col.group(c)
                g = g[active[g]]
                i, j = m.edges[g, 0], m.edges[g, 1]
                wi, wj = self.w[i], self.w[j]
                xij = x[i] - x[j]
                length = np.linalg.norm(xij, axis=1)
                d_lam = omega * (-(length - m.rest_length[g]) - alpha_t[g] * lam[g]) \
                    / (wi + wj + alpha_t[g])
                lam[g] += d_lam
                n = xij / length[:, None]
                x[i] += (wi * d_lam)[:, None] * n
                x[j] -= (wj * d_lam)[:, None] * n
        return x
