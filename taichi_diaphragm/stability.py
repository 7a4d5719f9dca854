"""Time-step stability: the thesis appendix B bound, checked before and while running."""
from __future__ import annotations

import math
import dataclasses
from dataclasses import dataclass

import numpy as np

from .config import Params, SolverParams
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
    ``dt_network``: the same for the assembled network. With the velocity
    (x_n - x_{n-1}) / dt in the damping, the linearised step x_{n+1} = 2 x_n - x_{n-1}
    - dt^2 K x_n - dt C (x_n - x_{n-1}) (mass-normalised K and C, both symmetric and
    >= 0) can leave the unit circle only through z = -1, so it is stable while
    4 I - dt^2 K - 2 dt C stays positive definite. Its bound here is the root of
    dt^2 lambda_K + 2 dt lambda_C = 4 (:class:`_EdgeOperator`): lambda_K the
    largest eigenvalue of K (the springs' k_ij n n^T at rest), lambda_C that of C (the
    viscous gamma_ij I and the axial delta_ij n n^T, eqs. 25-26, plus the drag); as
    lambda_max(dt^2 K + 2 dt C) <= dt^2 lambda_K + 2 dt lambda_C, every mode of the
    linearised step is stable below it. For one spring it is ``dt_spring``. A mode
    that many springs share takes the damping of all of them: on a vertex with six
    springs along one line its damping ratio is sqrt 6 times each spring's, and the
    single-spring factor (sqrt(1 + zeta^2) - zeta) had put the bound 32% too high
    (``tests/test_spring.py``); on the 6k mesh at viscosity 1 it said 2.9 ms where the
    step runs away above 1.4 ms.
    """

    dt: float
    dt_spring: float
    dt_network: float
    stiffest_tissue: str
    stiffest_k: float
    stiffest_mass: float
    #: 2 / omega of the stiffest abdominal support on a free vertex, omega^2 =
    #: k A_i / m_i (``abdomen.support_stiffness``; inf without one): the bound of that
    #: vertex alone on its support. The constraints hold it somewhat beyond (quiet
    #: breathing ran at 2,000 Pa/mm, 4.6 ms, at dt 5 ms and diverged at 3,000, 3.8 ms)
    dt_support: float = math.inf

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


class _EdgeOperator:
    """M^-1/2 A M^-1/2 on the free vertices' 3D displacements u, for per-edge
    coefficients a and b: A u = sum over the edges ij of (a_ij n n^T + b_ij I)(u_i -
    u_j) at i and its negative at j (u = 0 on attachments), n the rest direction of
    the edge. With a = k it is the linearised stiffness at rest (1/s^2); with the
    dampers' axial and isotropic coefficients, the damping (1/s). Applied edge by edge,
    so it needs the memory of the edges, not of a 3n x 3n matrix (1M vertices)."""

    def __init__(self, model: Model, mass: np.ndarray):
        from scipy.sparse import csr_matrix

        free = model.free
        self.n = n = int(free.sum())
        i, j = model.edges[:, 0], model.edges[:, 1]
        x = model.rest_positions
        self.nv = (x[i] - x[j]) / model.rest_length[:, None]
        idx = -np.ones(model.n_vertices, np.int64)
        idx[free] = np.arange(n)
        # incidence (E, n): +1 at a free i, -1 at a free j, so G u = u_i - u_j
        rows = np.r_[np.flatnonzero(free[i]), np.flatnonzero(free[j])]
        cols = np.r_[idx[i[free[i]]], idx[j[free[j]]]]
        vals = np.r_[np.ones(int(free[i].sum())), -np.ones(int(free[j].sum()))]
        self.g = csr_matrix((vals, (rows, cols)), shape=(len(i), n))
        self.g_t = self.g.T.tocsr()
        self.s = 1.0 / np.sqrt(mass[free])
        self.ends, self.free_mass = (i, j), mass[free]
        self.free, self.n_vertices = free, model.n_vertices

    def largest_eigenvalue(self, a: np.ndarray, b: np.ndarray | None = None) -> float:
        """The largest eigenvalue for a_ij = ``a``, b_ij = ``b`` (None: 0), from above:
        ARPACK's Ritz value within 1%, times 1.01 (1e-4 took 8 s at 60k vertices), or
        the Gershgorin bound if lower or ARPACK fails; dense under 500 free vertices."""
        from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, eigsh

        b = np.zeros_like(a) if b is None else b
        n = self.n
        if n == 0 or not np.any((a > 0) | (b > 0)):
            return 0.0

        def apply(y):
            u = y.reshape(-1, 3) * self.s[:, None]
            du = self.g @ u
            t = b[:, None] * du + (a * np.einsum("ec,ec->e", self.nv, du))[:, None] * self.nv
            return ((self.g_t @ t) * self.s[:, None]).ravel()

        diag = np.zeros(self.n_vertices)
        for end in self.ends:
            np.add.at(diag, end, a + b)
        gershgorin = float(np.max(2.0 * diag[self.free] / self.free_mass))
        if 3 * n < 1500:
            dense = np.column_stack([apply(e) for e in np.eye(3 * n)])
            return float(np.linalg.eigvalsh(0.5 * (dense + dense.T))[-1])
        tol = 1e-2
        try:
            v0 = np.random.default_rng(0).standard_normal(3 * n)  # the same every time
            lam = float(eigsh(LinearOperator((3 * n, 3 * n), matvec=apply, dtype=float),
                              k=1, which="LA", tol=tol, ncv=8, v0=v0,
                              return_eigenvectors=False, maxiter=5000)[0])
        except ArpackNoConvergence:
            return gershgorin
        return min(gershgorin, lam * (1.0 + tol))


class _NetworkEigenvalues:
    """lambda_K, and lambda_C without the drag, of :class:`StabilityReport`'s network
    bound, for the springs' k and the dampers gamma + delta = (viscosity +
    spring_damping) 2 sqrt(m_ij k_ij) (:class:`_EdgeOperator`). The operator is kept
    for the last model, thicknesses, densities and added mass (the masses), lambda_K
    for the last moduli too and lambda_C for the last damping, so that a check on a
    slider that leaves them alone (the load, the ribs) costs nothing, and one on the
    damping or a modulus one or two eigenvalues (20-50 ms at 6k vertices)."""

    def __init__(self):
        self._model = self._masses = self._op = self._moduli = self._damping = None

    def __call__(self, model: Model, params: Params, k: np.ndarray, edge_mass: np.ndarray,
                 mass: np.ndarray) -> tuple[float, float]:
        s, t = params.solver, params.tissues
        tissues = (t.muscle, t.tendon)
        masses = (params.abdomen.added_mass, *((x.thickness, x.density) for x in tissues))
        if self._model is not model or self._masses != masses:
            self._op, self._model, self._masses = _EdgeOperator(model, mass), model, masses
            self._moduli = self._damping = None
        moduli = tuple(x.modulus for x in tissues)
        if self._moduli != moduli:
            self._lam_k, self._moduli, self._damping = self._op.largest_eigenvalue(k), moduli, None
        damping = (s.spring_damping, s.viscosity)
        if self._damping != damping:
            crit = 2.0 * np.sqrt(edge_mass * k)  # each spring's critical damping, kg/s
            self._lam_c = (self._op.largest_eigenvalue(s.spring_damping * crit,
                                                        s.viscosity * crit)
                           if sum(damping) > 0 else 0.0)
            self._damping = damping
        return self._lam_k, self._lam_c


#: the last model's :class:`_NetworkEigenvalues`
_network_eigenvalues = _NetworkEigenvalues()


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
    lam, lam_c = _network_eigenvalues(model, params, k, m, mass)
    lam_c += s.drag
    # the positive root of dt^2 lam + 2 dt lam_c = 4 (explicit drag alone: dt drag < 2)
    dt_net = 4.0 / (lam_c + math.sqrt(lam_c ** 2 + 4.0 * lam)) if lam > 0 or lam_c > 0 \
        else math.inf
    support = params.abdomen.support_stiffness * 1e3 * model.support_area_m2   # N/m
    omega2 = float(np.max(np.where(model.free, support / mass, 0.0), initial=0.0))
    return StabilityReport(dt=s.dt, dt_spring=float(bound[worst]), dt_network=dt_net,
                           stiffest_tissue=TISSUE_NAMES[int(model.edge_tissue[worst])],
                           stiffest_k=float(k[worst]), stiffest_mass=float(m[worst]),
                           dt_support=2.0 / math.sqrt(omega2) if omega2 > 0 else math.inf)


#: the lung model (:mod:`taichi_diaphragm.lung`) steps V' = (P - V / C) / R explicitly:
#: a dt of h R C makes its flow decay by 1 - h a step, with the time constant
#: -dt / ln(1 - h), 1 - h / -ln(1 - h) short (about h / 2: 5% at h = 1/10, warned of
#: above it); from dt = R C on the flow flips sign every step (refused)
LUNG_STEPS_PER_TIME_CONSTANT = 10


def check_time_step(model: Model, params: Params, warn=print) -> StabilityReport:
    """Refuse a dt above the single-spring bound, or at the lung model's time constant
    or above; warn above the network bound, or above a tenth of that time constant."""
    rep = time_step_report(model, params)
    s = params.solver
    if s.drag * s.dt >= 2.0:
        raise UnstableTimeStep(f"solver.drag x solver.dt = {s.drag * s.dt:.3g} >= 2 makes "
                               f"the explicit drag unstable; lower solver.dt below "
                               f"{2.0 / s.drag:.3g} s or solver.drag")
    if rep.dt > rep.dt_spring:
        # the fix meets both bounds: a dt that met the spring's only would be warned of
        # by the network's; and the moduli all scale by one factor, since both bounds go
        # as 1 / sqrt(k) (the damping ratios stay), where lowering the stiffest tissue's
        # alone leaves the next one over the bound
        bound = 0.9 * min(rep.dt_spring, rep.dt_network)
        scale = (bound / rep.dt) ** 2
        moduli = ", ".join(f"tissues.{f.name}.modulus <= "
                           f"{scale * getattr(params.tissues, f.name).modulus:.3g} kPa"
                           for f in dataclasses.fields(params.tissues))
        raise UnstableTimeStep(
            f"unstable time step: {rep.describe()}. Fix: set solver.dt <= {bound:.3g} s, "
            f"or lower the spring moduli {1 / scale:.3g} times: {moduli}")
    if rep.dt > rep.dt_network:
        warn(f"warning: dt may be unstable for the assembled springs: {rep.describe()}; "
             f"consider solver.dt <= {0.9 * rep.dt_network:.3g} s")
    if rep.dt > rep.dt_support:
        warn(f"warning: dt may be unstable for the abdominal support: "
             f"{support_text(params, rep)}; consider {support_fix(params, rep)}")
    if s.pressures == "faces" and s.dt > FACES_DT + 1e-12:
        raise UnstableTimeStep(
            f"solver.pressures: faces needs solver.dt <= {FACES_DT} s (got {s.dt:g} s): at "
            "5 ms a pressure on one face outruns the through-thickness element in a step "
            "and the 2k mesh diverged in the first breath. Fix: set solver.dt <= "
            f"{FACES_DT} s, or use solver.pressures: wall")
    v = params.ventilation
    rc = v.resistance * v.compliance
    if v.mode != "none" and s.dt > rc / LUNG_STEPS_PER_TIME_CONSTANT * (1 + 1e-9):
        accurate = rc / LUNG_STEPS_PER_TIME_CONSTANT
        said = (f"the lung model's time constant R C = ventilation.resistance x "
                f"ventilation.compliance = {v.resistance:g} x {v.compliance:g} = {rc:.3g} s "
                f"against solver.dt = {s.dt:g} s: its equation of motion is stepped "
                "explicitly")
        fix = (f"set solver.dt <= {accurate:.3g} s (R C / {LUNG_STEPS_PER_TIME_CONSTANT}), or "
               "raise ventilation.resistance or ventilation.compliance")
        if s.dt >= rc:
            raise UnstableTimeStep(f"{said}, and from dt = R C on its flow flips sign every "
                                   f"step (a passive lung read as inflated by its own "
                                   f"effort). Fix: {fix}")
        warn(f"warning: {said}, and above R C / {LUNG_STEPS_PER_TIME_CONSTANT} its flow "
             f"decays with a time constant "
             f"{100.0 * (1.0 + (s.dt / rc) / math.log1p(-s.dt / rc)):.0f}% short; to keep it "
             f"within 5%, {fix}")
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


#: a strain up to this is taken for the breath's own (quiet breathing strains the default
#: mesh's muscle edges by up to 0.8, its tendon's by 0.3), where a solver.max_strain
#: below the default stopped a stable run (:func:`describe_divergence`)
BREATH_STRAIN = 1.0
#: a runaway edge shorter than this fraction of the median edge is a sliver
#: (:func:`describe_divergence`)
SHORT_EDGE_FRACTION = 0.1


def support_text(params: Params, report: StabilityReport) -> str:
    """What the abdominal support's bound (:attr:`StabilityReport.dt_support`) says."""
    return (f"at abdomen.support_stiffness = {params.abdomen.support_stiffness:g} Pa/mm a "
            f"vertex on the abdominal support alone allows dt <= {report.dt_support:.3g} s, "
            f"under dt = {report.dt:.3g} s")


def support_fix(params: Params, report: StabilityReport) -> str:
    """The two ways under :attr:`StabilityReport.dt_support`: a smaller dt, or a softer
    support (the bound goes as 1 / sqrt(k))."""
    k = params.abdomen.support_stiffness * (0.9 * report.dt_support / report.dt) ** 2
    return (f"solver.dt <= {0.9 * report.dt_support:.2g} s, or "
            f"abdomen.support_stiffness <= {k:.0f} Pa/mm")


def describe_divergence(model: Model, params: Params, report: StabilityReport,
                        x: np.ndarray, strain: float) -> tuple[str, str]:
    """(what, fix) for :class:`SimulationDiverged`, from the positions ``x`` that failed
    the health check with largest edge strain ``strain`` (inf: not finite); the strain
    reported is that of the worst edge in ``x`` (:func:`edge_strains`).

    A runaway strain names its edge. Where that edge is a sliver (under
    :data:`SHORT_EDGE_FRACTION` of the median edge) and dt is within the stability
    bound, a small stretch is a large strain, and the mesh wants remeshing. Where it
    ends on an attachment and dt is within the stability bound (and the integrator is not explicit Euler, unstable at
    any dt), the step is most likely not diverging: the attachments' prescribed motion
    and the load pull the wall apart there, and a smaller dt would not help."""
    s = params.solver
    generic = ("Fix: lower solver.dt, raise the relaxation counts or damping, or lower "
               "the breath force or stiffness.")
    if s.dt > report.dt_support:   # the likeliest cause, which the generic fix missed
        generic = (f"The abdominal support is the likeliest cause: "
                   f"{support_text(params, report)}. Fix: {support_fix(params, report)}.")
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
    stable = s.dt <= min(report.dt_spring, report.dt_network, report.dt_support) \
        and s.integrator != "explicit_euler"
    rest, typical = float(model.rest_length[e]), float(np.median(model.rest_length))
    default = SolverParams().max_strain
    if stable and s.max_strain < default and strains[e] <= BREATH_STRAIN:
        return what, (
            f"solver.max_strain is {s.max_strain:g}, below its default of {default:g}, and "
            f"dt is within the stability bound: a strain of {strains[e]:.3g} is most likely "
            "the breath's own stretch, not a runaway (quiet breathing strains the default "
            "mesh's muscle edges by up to 0.8 and its tendon's by 0.3). Fix: raise "
            f"solver.max_strain (default {default:g}).")
    if stable and rest < SHORT_EDGE_FRACTION * typical:
        return what, (
            f"That edge is {rest:.2g} mm long at rest, {typical / rest:.0f} times shorter "
            f"than the median edge ({typical:.2g} mm), so its strain is a stretch of only "
            f"{strains[e] * rest:.2g} mm; dt is within the stability bound. Such slivers "
            "come from a surface that was not remeshed. Fix: prepare the mesh first "
            "(taichi-diaphragm mesh prepare FILE --out BUNDLE.npz, which remeshes it to "
            "even edges; README 'Preparing anatomical meshes') and run on the bundle, or "
            "raise solver.max_strain (at most 10).")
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
