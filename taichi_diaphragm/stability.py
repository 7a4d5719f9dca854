"""Time-step stability: the thesis appendix B bound, checked before and while running."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import Params
from .model import Model
from .regions import REGION_NAMES, TISSUE_NAMES


#: the largest dt allowed with ``solver.pressures: faces`` (2k mesh, quiet breathing:
#: 2.5 -> 1.25 ms changes the excursion by 0.4%; at 5 ms it diverged in the first breath)
FACES_DT = 0.0025


class UnstableTimeStep(ValueError):
    """dt is above the stability bound; the message gives the numbers and the fix."""


class SimulationDiverged(RuntimeError):
    """NaN, Inf or runaway strain was detected; the last good state was kept."""


@dataclass(frozen=True)
class StabilityReport:
    """Bounds on dt for the current parameters (seconds).

    ``dt_spring``: the thesis bound dt <= 2 sqrt(m/k) (appendix B) for the stiffest single
    spring, with m the pair's reduced mass, tightened for explicit damping of ratio
    zeta to (2/omega)(sqrt(1 + zeta^2) - zeta). Above it that spring alone is unstable.
    ``dt_network``: the same for the assembled network, with omega^2 the largest
    eigenvalue of M^-1/2 L M^-1/2, L the graph Laplacian weighted by k_ij on the free
    vertices (an upper bound of the linearised 3D stiffness, since n n^T <= I), and the
    same damping factor; below it every mode of the linearised step is stable.
    """

    dt: float
    dt_spring: float
    dt_network: float
    stiffest_tissue: str
    stiffest_k: float
    stiffest_mass: float

    def describe(self) -> str:
        return (f"dt = {self.dt:.3g} s; stiffest spring ({self.stiffest_tissue}, "
                f"k = {self.stiffest_k:.3g} N/m, m = {self.stiffest_mass:.3g} kg) allows "
                f"dt <= {self.dt_spring:.3g} s; the whole network dt <= {self.dt_network:.3g} s")

    def stable_dt(self, margin: float = 0.9) -> float:
        """``dt``, or where it is above ``margin`` times the tighter bound, that times
        the bound to 2 significant digits: a preset's dt for a mesh finer than the one
        it was tuned on, whose lighter vertices need a smaller step (the benchmarks)."""
        limit = margin * min(self.dt_spring, self.dt_network)
        return self.dt if self.dt <= limit else float(f"{limit:.2g}")


def _max_network_eigenvalue(model: Model, k: np.ndarray, mass: np.ndarray) -> float:
    """Largest eigenvalue of M^-1/2 L M^-1/2 on the free vertices (1/s^2)."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import ArpackNoConvergence, eigsh

    free = model.free
    idx = -np.ones(model.n_vertices, np.int64)
    idx[free] = np.arange(int(free.sum()))
    n = int(free.sum())
    if n == 0 or not np.any(k > 0):
        return 0.0
    i, j = model.edges[:, 0], model.edges[:, 1]
    diag = np.zeros(model.n_vertices)
    np.add.at(diag, i, k)
    np.add.at(diag, j, k)
    both = free[i] & free[j]
    s = 1.0 / np.sqrt(mass[free])
    rows = np.r_[idx[i[both]], idx[j[both]], np.arange(n)]
    cols = np.r_[idx[j[both]], idx[i[both]], np.arange(n)]
    vals = np.r_[-k[both], -k[both], diag[free]]
    a = sp.csr_matrix((vals * s[rows] * s[cols], (rows, cols)), shape=(n, n))
    gershgorin = float(np.max(2.0 * diag[free] / mass[free]))
    if n < 500:
        return float(np.linalg.eigvalsh(a.toarray())[-1])
    try:
        lam = float(eigsh(a, k=1, which="LA", tol=1e-4, return_eigenvectors=False,
                          maxiter=5000)[0])
    except ArpackNoConvergence:
        return gershgorin
    return min(gershgorin, lam * 1.001)


def time_step_report(model: Model, params: Params) -> StabilityReport:
    s = params.solver
    mass, inv_mass, edge_mass = model.masses(params.tissues, params.abdomen.added_mass)
    k = model.edge_stiffness(params.tissues)
    m = edge_mass
    zeta = s.viscosity + s.spring_damping
    with np.errstate(divide="ignore"):
        omega = np.sqrt(k / m)
        bound = np.where(k > 0, 2.0 / omega * (math.sqrt(1 + zeta ** 2) - zeta), np.inf)
    moving = model.free[model.edges[:, 0]] | model.free[model.edges[:, 1]]
    bound = np.where(moving, bound, np.inf)  # an edge between two attachments never moves
    worst = int(np.argmin(bound))
    lam = _max_network_eigenvalue(model, k, mass)
    damping_factor = math.sqrt(1 + zeta ** 2) - zeta
    dt_net = 2.0 / math.sqrt(lam) * damping_factor if lam > 0 else math.inf
    if s.drag > 0:  # explicit drag: dt drag < 2
        dt_net = min(dt_net, 2.0 / s.drag)
    return StabilityReport(dt=s.dt, dt_spring=float(bound[worst]), dt_network=dt_net,
                           stiffest_tissue=TISSUE_NAMES[int(model.edge_tissue[worst])],
                           stiffest_k=float(k[worst]), stiffest_mass=float(m[worst]))


def check_time_step(model: Model, params: Params, warn=print) -> StabilityReport:
    """Refuse a dt above the single-spring bound; warn above the network bound."""
    rep = time_step_report(model, params)
    s = params.solver
    if s.drag * s.dt >= 2.0:
        raise UnstableTimeStep(f"solver.drag x solver.dt = {s.drag * s.dt:.3g} >= 2 makes "
                               f"the explicit drag unstable; lower solver.dt below "
                               f"{2.0 / s.drag:.3g} s or solver.drag")
    if rep.dt > rep.dt_spring:
        tissue = getattr(params.tissues, rep.stiffest_tissue)
        e_max = tissue.modulus * (rep.dt_spring / rep.dt) ** 2
        raise UnstableTimeStep(
            f"unstable time step: {rep.describe()}. Fix: set solver.dt <= "
            f"{0.9 * rep.dt_spring:.3g} s, or lower tissues.{rep.stiffest_tissue}.modulus "
            f"to <= {0.9 * e_max:.3g} kPa")
    if rep.dt > rep.dt_network:
        warn(f"warning: dt may be unstable for the assembled springs: {rep.describe()}; "
             f"consider solver.dt <= {0.9 * rep.dt_network:.3g} s")
    if s.pressures == "faces" and s.dt > FACES_DT + 1e-12:
        raise UnstableTimeStep(
            f"solver.pressures: faces needs solver.dt <= {FACES_DT} s (got {s.dt:g} s): at "
            "5 ms a pressure on one face outruns the through-thickness element in a step "
            "and the 2k mesh diverged in the first breath. Fix: set solver.dt <= "
            f"{FACES_DT} s, or use solver.pressures: wall")
    if s.integrator == "explicit_euler":
        warn("warning: explicit Euler is unstable for undamped springs at any dt "
             "(thesis appendix B); it is here for comparison only")
    return rep


def edge_strains(model: Model, x: np.ndarray) -> np.ndarray:
    """(E,) strain |L - L0| / L0 of every edge at positions ``x`` (mm), 0 for an edge
    between two attachments: its length is whatever their transforms make it, so it
    says nothing of the step's health (the solvers' ``measure_health`` skips it too)."""
    a, b = model.edges[:, 0], model.edges[:, 1]
    with np.errstate(invalid="ignore"):
        strain = np.abs(np.linalg.norm(x[a] - x[b], axis=1) - model.rest_length) \
            / model.rest_length
    return np.where(model.free[a] | model.free[b], strain, 0.0)


def describe_divergence(model: Model, params: Params, report: StabilityReport,
                        x: np.ndarray, strain: float) -> tuple[str, str]:
    """(what, fix) for :class:`SimulationDiverged`, from the positions ``x`` that failed
    the health check with largest edge strain ``strain`` (inf: not finite); the strain
    reported is that of the worst edge in ``x`` (:func:`edge_strains`).

    A runaway strain names its edge. Where that edge ends on an attachment and dt is
    within the stability bound (and the integrator is not explicit Euler, unstable at
    any dt), the step is most likely not diverging: the attachments' prescribed motion
    and the load pull the wall apart there, and a smaller dt would not help."""
    s = params.solver
    generic = ("Fix: lower solver.dt, raise the relaxation counts or damping, or lower "
               "the breath force or stiffness.")
    if not math.isfinite(strain):
        return "non-finite positions (NaN or Inf)", generic
    strains = edge_strains(model, x)
    e = int(np.nanargmax(strains))
    i, j = (int(v) for v in model.edges[e])
    kind = "link between the sheets" if model.edge_is_link[e] else \
        f"{TISSUE_NAMES[int(model.edge_tissue[e])]} edge"

    def end(v: int) -> str:
        name = REGION_NAMES[int(model.region[v])]
        return f"vertex {v} ({name}{'' if model.free[v] else ' attachment'})"

    what = (f"runaway strain {strains[e]:.3g} > solver.max_strain {s.max_strain}, on the "
            f"{kind} from {end(i)} to {end(j)}")
    attached = [REGION_NAMES[int(model.region[v])] for v in (i, j) if not model.free[v]]
    stable = s.dt <= min(report.dt_spring, report.dt_network) \
        and s.integrator != "explicit_euler"
    if not (attached and stable):
        return what, generic
    return what, (
        f"That edge ends on the {attached[0]} attachment and dt is within the stability "
        "bound, so the step is most likely not diverging: the attachments' prescribed "
        "motion and the load pull the wall apart there, and a smaller dt will not help. "
        "Fix: raise solver.max_strain (at most 10) if so large a stretch is expected, or "
        "lower the attachments' motion (breathing.bucket, breathing.pump, "
        "breathing.sternal_forward, breathing.sternal_up; the lung-model modes scale "
        "them with the lung volume, up to 3 times) or the load (breathing.breath_force, "
        "or ventilation.muscle_pressure with the lung model).")
