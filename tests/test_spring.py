"""One spring, analytically: integrator periods and energies, the dt check, Basafa's law.

Vertex 0 is kinematic (fixed at the origin), vertex 1 of mass M hangs on a spring of
stiffness K along +X. Units: mm, kg, s, N/m (= mN/mm), so omega = sqrt(K / M) in rad/s.
No damping, drag, support, load or CDM relaxation: a bare harmonic oscillator.
"""
from __future__ import annotations

import copy
import math
import re

import numpy as np
import pytest

from taichi_diaphragm.config import Params
from taichi_diaphragm.model import model_from_springs
from taichi_diaphragm.sim import Simulation
from taichi_diaphragm.stability import SimulationDiverged, UnstableTimeStep, time_step_report

from conftest import spring_units

M = 1e-3          # kg
K = 1.0           # N/m
L0 = 10.0         # mm
OMEGA = math.sqrt(K / M)
T_EXACT = 2 * math.pi / OMEGA
DT_BOUND = 2 * math.sqrt(M / K)   # thesis appendix B: dt <= 2 sqrt(m/k)


def spring_model():
    x = np.array([[0.0, 0.0, 0.0], [L0, 0.0, 0.0]])
    return model_from_springs(x, [[0, 1]], mass=[M, M], kinematic=[True, False])


def bare_params(dt: float, integrator: str = "verlet", spring_model: str = "hooke") -> Params:
    p = Params()
    s = p.solver
    s.dt, s.integrator, s.spring_model = dt, integrator, spring_model
    s.viscosity = s.spring_damping = s.drag = 0.0
    spring_units(p)                       # masses and k exactly the given ones
    p.abdomen.added_mass = 0.0
    p.abdomen.support_stiffness = 0.0
    p.breathing.breath_force = 0.0
    p.tissues.muscle.modulus = K
    p.tissues.muscle.relaxations = 0
    p.tissues.tendon.relaxations = 0
    return p


def make_sim(params: Params, warnings: list | None = None) -> Simulation:
    warn = (lambda *a: None) if warnings is None else (lambda msg: warnings.append(msg))
    return Simulation(spring_model(), params, arch="cpu", precision="f32", warn=warn)


def displace(sim: Simulation, stretch: float) -> None:
    """Put vertex 1 at rest length + ``stretch`` on X, at rest (x = x_prev, v = 0)."""
    x = np.array([[0.0, 0.0, 0.0], [L0 + stretch, 0.0, 0.0]], np.float32)
    sim.solver.load_state(x, x, np.zeros_like(x))
    sim._save_good()


def run_x(sim: Simulation, n: int) -> np.ndarray:
    """X coordinate of vertex 1 before the first step and after each of ``n`` steps."""
    xs = [sim.positions()[1, 0]]
    for _ in range(n):
        sim.step(1)
        xs.append(sim.positions()[1, 0])
    return np.array(xs)


def measured_period(u: np.ndarray, dt: float) -> float:
    """Period from the upward zero crossings of ``u`` (linear interpolation)."""
    i = np.flatnonzero((u[:-1] < 0) & (u[1:] >= 0))
    assert len(i) >= 3, f"only {len(i)} upward zero crossings: the spring did not oscillate"
    t = (i + u[i] / (u[i] - u[i + 1])) * dt
    return float(np.mean(np.diff(t)))


def test_masses_are_the_given_ones():
    sim = make_sim(bare_params(1e-3))
    assert sim.mass[1] == pytest.approx(M, rel=1e-12), f"vertex mass {sim.mass[1]} != {M}"
    assert float(sim.solver.inv_mass[0]) == 0.0, "the kinematic vertex must have w = 0"


def test_symplectic_euler_period_matches_hooke():
    dt = 0.02 / OMEGA                              # omega dt = 0.02
    sim = make_sim(bare_params(dt, "symplectic_euler"))
    displace(sim, 0.1)
    u = run_x(sim, int(4.5 * T_EXACT / dt)) - L0
    period = measured_period(u, dt)
    assert period == pytest.approx(T_EXACT, rel=5e-3), (
        f"symplectic Euler period {period:.6g} s, expected 2 pi sqrt(m/k) = {T_EXACT:.6g} s")
    assert np.abs(u).max() <= 0.1 * 1.02, "amplitude grew: symplectic Euler must stay bounded"


def energy_from_positions(x: np.ndarray, dt: float) -> np.ndarray:
    """1/2 k stretch^2 + 1/2 m v^2 at the inner samples, v by central differences (Verlet)."""
    stretch = x[1:-1] - L0
    v = (x[2:] - x[:-2]) / (2 * dt)
    return 0.5 * K * stretch ** 2 + 0.5 * M * v ** 2     # mN mm = uJ


def test_verlet_energy_bounded_over_50_periods():
    dt = 0.1 * DT_BOUND                            # omega dt = 0.2
    sim = make_sim(bare_params(dt, "verlet"))
    displace(sim, 0.5)
    n = int(50 * T_EXACT / dt) + 2
    x = run_x(sim, n)
    e = energy_from_positions(x, dt)
    e0 = 0.5 * K * 0.5 ** 2
    dev = np.abs(e - e0).max() / e0
    assert dev < 0.03, f"Verlet energy strayed {100 * dev:.2f}% from its initial value"
    per = int(round(T_EXACT / dt))
    drift = abs(e[-per:].mean() - e[:per].mean()) / e0
    assert drift < 5e-3, f"Verlet energy drifted {100 * drift:.3f}% over 50 periods"
    period = measured_period(x - L0, dt)
    # Verlet's numerical frequency: sin(omega_h dt / 2) = omega dt / 2
    expect = 2 * math.pi * dt / (2 * math.asin(OMEGA * dt / 2))
    assert period == pytest.approx(expect, rel=2e-3), (
        f"Verlet period {period:.5g} s, expected {expect:.5g} s")


def test_explicit_euler_energy_grows():
    dt = 0.1 * DT_BOUND
    warnings: list = []
    sim = make_sim(bare_params(dt, "explicit_euler"), warnings)
    assert any("explicit Euler" in w for w in warnings), (
        f"no warning that explicit Euler is unstable; got {warnings}")
    displace(sim, 0.01)
    n = int(2 * T_EXACT / dt)
    x, v = [sim.positions()[1, 0]], [0.0]
    for _ in range(n):
        sim.step(1)
        x.append(sim.positions()[1, 0])
        v.append(sim.velocities()[1, 0])
    x, v = np.array(x) - L0, np.array(v)
    e = 0.5 * K * x ** 2 + 0.5 * M * v ** 2
    growth = e[-1] / e[0]
    # explicit Euler on x'' = -w^2 x multiplies the energy by exactly (1 + (w dt)^2) a step
    expect = (1 + (OMEGA * dt) ** 2) ** n
    assert growth > 2.0, f"explicit Euler energy grew only x{growth:.3g} over 2 periods"
    assert growth == pytest.approx(expect, rel=0.02), (
        f"explicit Euler energy growth x{growth:.4g}, theory (1 + (w dt)^2)^n = x{expect:.4g}")
    assert np.all(np.diff(e) > 0), "explicit Euler energy must grow at every step"
    with pytest.raises(SimulationDiverged):
        sim.step(int(48 * T_EXACT / dt))


def test_stability_report_single_spring():
    rep = time_step_report(spring_model(), bare_params(1e-3))
    assert rep.dt_spring == pytest.approx(DT_BOUND, rel=1e-9), (
        f"single-spring bound {rep.dt_spring}, expected 2 sqrt(m/k) = {DT_BOUND}")


def test_stable_dt_keeps_a_stable_step_and_lowers_an_unstable_one():
    """What the benchmarks run finer meshes at: the preset's dt when it is at most 0.9
    of the bound, else 0.9 of the bound to 2 digits, which the solver then accepts."""
    assert time_step_report(spring_model(), bare_params(1e-3)).stable_dt() == 1e-3
    dt = time_step_report(spring_model(), bare_params(1.5 * DT_BOUND)).stable_dt()
    assert dt == float(f"{0.9 * DT_BOUND:.2g}") and dt < 0.95 * DT_BOUND
    make_sim(bare_params(dt))  # accepted


def test_unstable_dt_refused_with_bound_and_fix():
    with pytest.raises(UnstableTimeStep) as exc:
        make_sim(bare_params(1.05 * DT_BOUND))
    msg = str(exc.value)
    assert f"{DT_BOUND:.3g}" in msg, f"message does not give the bound {DT_BOUND:.3g}: {msg}"
    assert "solver.dt" in msg, f"message does not name the fix (solver.dt): {msg}"
    assert "Fix" in msg, msg


def test_dt_below_bound_accepted():
    warnings: list = []
    sim = make_sim(bare_params(0.9 * DT_BOUND), warnings)
    assert sim.stability.dt_spring == pytest.approx(DT_BOUND, rel=1e-9)
    # one spring to a fixed point is the whole network: the network bound is the same
    assert sim.stability.dt_network == pytest.approx(DT_BOUND, rel=1e-6)
    assert not any("may be unstable" in w for w in warnings), warnings


def test_a_dt_warning_is_given_again_only_once_it_had_gone():
    """Every change of parameters checks dt again; the GUI printed the same network
    warning at each slider move. It is given when it first holds, not while it stays,
    and again once a change had made it go."""
    m, k = 1e-3, 1.0
    model = model_from_springs([[0, 0, 0], [10, 0, 0], [20, 0, 0]], [[0, 1], [1, 2]],
                               [m, m, m], [True, False, False])
    risky = 0.95 * 2.0 * np.sqrt(m / (2 * k))   # above the network bound only
    p = bare_params(risky)
    warnings: list = []
    sim = Simulation(model, p, arch="cpu", warn=warnings.append)
    assert len(warnings) == 1 and "may be unstable" in warnings[0], warnings
    p.breathing.breath_force = 1.0
    sim.set_params(p)
    sim.set_params(p)
    assert len(warnings) == 1, warnings
    p.solver.dt = 0.5 * risky
    sim.set_params(p)
    assert len(warnings) == 1, warnings
    p.solver.dt = risky
    sim.set_params(p)
    assert len(warnings) == 2 and warnings[1] == warnings[0], warnings


def test_network_bound_warns_for_a_chain():
    """Two springs in series (fixed - m - m): omega_max^2 = (3 + sqrt 5)/2 k/m exceeds
    that of either spring alone (2 k/m for the free pair, reduced mass m/2), so a dt
    just under the single-spring bound is accepted but warns for the network."""
    m, k = 1e-3, 1.0
    model = model_from_springs([[0, 0, 0], [10, 0, 0], [20, 0, 0]], [[0, 1], [1, 2]],
                               [m, m, m], [True, False, False])
    p = bare_params(0.95 * 2.0 * np.sqrt(m / (2 * k)))
    warnings: list = []
    sim = Simulation(model, p, arch="cpu", warn=warnings.append)
    expected = 2.0 / np.sqrt((3 + np.sqrt(5)) / 2 * k / m)
    assert sim.stability.dt_network == pytest.approx(expected, rel=1e-6)
    assert any("may be unstable" in w for w in warnings), warnings


def test_the_fix_of_a_refused_dt_meets_the_network_bound_too():
    """The chain's network bound is under its springs' own: the refusal's dt fixed the
    spring bound only, and a user who followed it got the network warning. Both the dt
    and the moduli it offers must now start without a refusal or a warning."""
    m, k = 1e-3, 1.0
    model = model_from_springs([[0, 0, 0], [10, 0, 0], [20, 0, 0]], [[0, 1], [1, 2]],
                               [m, m, m], [True, False, False])
    p = bare_params(1.5 * 2.0 * np.sqrt(m / (2 * k)))
    with pytest.raises(UnstableTimeStep) as exc:
        Simulation(model, p, arch="cpu", warn=lambda msg: None)
    fix = re.search(r"set solver.dt <= ([\d.e-]+) s, or lower the spring moduli [\d.]+ "
                    r"times: tissues.muscle.modulus <= ([\d.e-]+) kPa, tissues.tendon.modulus "
                    r"<= ([\d.e-]+) kPa", str(exc.value))
    assert fix, str(exc.value)
    for change in ({"dt": float(fix[1])},
                   {"muscle": float(fix[2]), "tendon": float(fix[3])}):
        q = copy.deepcopy(p)
        q.solver.dt = change.get("dt", q.solver.dt)
        q.tissues.muscle.modulus = change.get("muscle", q.tissues.muscle.modulus)
        q.tissues.tendon.modulus = change.get("tendon", q.tissues.tendon.modulus)
        warnings: list = []
        Simulation(model, q, arch="cpu", warn=warnings.append)
        assert not any("may be unstable" in w for w in warnings), (change, warnings)


def star_model(n_springs: int):
    """A free vertex of mass M at the origin on ``n_springs`` springs of stiffness K
    along X to fixed vertices at +-L0, +-2 L0, ...: one mode along X of omega^2 =
    n K / M, whose springs' dampers all act on it."""
    ends = [[s * L0 * (1 + r // 2), 0.0, 0.0] for r, s in
            zip(range(n_springs), [1, -1] * n_springs)]
    x = np.array([[0.0, 0.0, 0.0]] + ends)
    return model_from_springs(x, [[0, 1 + r] for r in range(n_springs)],
                              mass=[M] * (n_springs + 1),
                              kinematic=[False] + [True] * n_springs)


def test_network_bound_counts_the_damping_of_all_springs_on_a_mode():
    """Six springs on one vertex, each damped at 0.1 + 0.1 of its own critical damping
    2 sqrt(M K): the mode along X has omega = sqrt(6 K / M) and the damping of all six,
    a ratio of sqrt(6) x 0.2 = 0.49, not 0.2. With Verlet and the velocity
    (x_n - x_{n-1}) / dt in the damping, it is stable only for dt < (2 / omega)
    (sqrt(1 + zeta^2) - zeta). A dt between that and the bound with zeta = 0.2 was
    accepted without a warning, and the vertex ran away."""
    n = 6
    omega = math.sqrt(n * K / M)
    zeta = math.sqrt(n) * 0.2
    exact = 2.0 / omega * (math.sqrt(1 + zeta ** 2) - zeta)
    p = bare_params(1.18 * exact)  # under the old bound, 1.32 x exact
    p.solver.viscosity = p.solver.spring_damping = 0.1
    warnings: list = []
    sim = Simulation(star_model(n), p, arch="cpu", precision="f64",
                     warn=warnings.append)
    assert sim.stability.dt_network == pytest.approx(exact, rel=1e-6), (
        f"network bound {sim.stability.dt_network:.4g} s, exact {exact:.4g} s")
    assert any("may be unstable" in w for w in warnings), warnings
    lighter = copy.deepcopy(p)
    lighter.solver.viscosity = 0.0  # zeta sqrt(6) x 0.1: the bound rises again
    zeta_light = math.sqrt(n) * 0.1
    assert time_step_report(sim.model, lighter).dt_network == pytest.approx(
        2.0 / omega * (math.sqrt(1 + zeta_light ** 2) - zeta_light), rel=1e-6)
    x = np.array([[0.1, 0.0, 0.0]] + [list(r) for r in sim.model.rest_positions[1:]])
    sim.solver.load_state(x, x, np.zeros_like(x))
    sim._save_good()
    with pytest.raises(SimulationDiverged):  # above the bound it does run away
        sim.step(200)
    p.solver.dt = 0.98 * exact  # and just under it, it settles
    sim = Simulation(star_model(n), p, arch="cpu", precision="f64",
                     warn=warnings.append)
    sim.solver.load_state(x, x, np.zeros_like(x))
    sim.step(2000)
    assert abs(sim.positions()[0, 0]) < 1e-3


@pytest.mark.parametrize("instant", [True, False])
def test_set_params_refuses_unstable_dt(instant):
    good = bare_params(0.5 * DT_BOUND)
    sim = make_sim(good)
    bad = bare_params(1.05 * DT_BOUND)
    bad.breathing.instant_change = instant
    bad.breathing.breath_force = 1.0
    with pytest.raises(UnstableTimeStep, match="solver.dt"):
        sim.set_params(bad)
    assert sim.params == good, "a refused set_params changed the parameters"
    assert sim.pending_params is None, "a refused set_params left a pending change"
    sim.step(3)  # and the simulation still runs with the old dt
    assert sim.time == pytest.approx(3 * 0.5 * DT_BOUND)


def test_set_params_accepts_stable_dt():
    sim = make_sim(bare_params(0.5 * DT_BOUND))
    new = bare_params(0.25 * DT_BOUND)
    assert sim.set_params(new) is True
    assert sim.params == new and sim.params is not new, "set_params must apply a copy"


def test_edges_between_kinematic_vertices_do_not_limit_dt():
    # regression: vertices 0 and 1 are attachments joined by a spring with a tiny mass
    # (their edge never moves and must not set the bound); 2 is free
    x = np.array([[0.0, 0.0, 0.0], [0.0, 5.0, 0.0], [L0, 0.0, 0.0]])
    model = model_from_springs(x, [[0, 1], [0, 2]], mass=[1e-9, 1e-9, M],
                               kinematic=[True, True, False])
    rep = time_step_report(model, bare_params(1e-3))
    assert rep.dt_spring == pytest.approx(DT_BOUND, rel=1e-9), (
        f"bound {rep.dt_spring:.3g} s set by an edge that cannot move; expected {DT_BOUND:.3g}")


# ---------------------------------------------------------------------- Basafa
def test_basafa_small_strain_period_matches_hooke():
    dt = 0.02 / OMEGA
    sim = make_sim(bare_params(dt, "symplectic_euler", "basafa"))
    displace(sim, 0.01)                            # strain 1e-3: cubic term 5e-5 of linear
    period = measured_period(run_x(sim, int(4.5 * T_EXACT / dt)) - L0, dt)
    assert period == pytest.approx(T_EXACT, rel=1e-2), (
        f"Basafa small-strain period {period:.6g} s, Hooke's {T_EXACT:.6g} s")


def spring_force(sim: Simulation, strain: float, model: int, k2_ratio: float,
                 limit: float) -> float:
    """X force (mN) on vertex 1 at the given strain, from the solver kernel."""
    x = np.array([[0.0, 0.0, 0.0], [L0 * (1 + strain), 0.0, 0.0]], np.float32)
    sim.solver.load_state(x, x, np.zeros_like(x))
    out = sim.solver.forces_field()
    sim.solver.accumulate_forces(out, K, K, 0.0, 0.0, 0.0, model, k2_ratio, limit,
                                        0.0, 0.0, 0.0, 0.0, sim.params.solver.dt)
    return float(out.to_numpy()[1, 0])


def basafa_expected(r: float, k2_ratio: float, limit: float) -> float:
    k1 = K * L0
    k2 = k2_ratio * k1
    if abs(r) <= limit:
        f = k1 * r + k2 * r ** 3
    else:
        f = (k1 * limit + k2 * limit ** 3 + (k1 + 3 * k2 * limit ** 2) * (abs(r) - limit)) \
            * math.copysign(1.0, r)
    return -f


def test_basafa_force_law_and_continuity_at_limit():
    k2_ratio, lc = 50.0, 0.15
    sim = make_sim(bare_params(1e-3, spring_model="basafa"))
    # Hooke at small strain, and eq. 32 values on both sides and in compression
    for r in (1e-3, 0.05, 0.1, 0.2, 0.4, -0.05, -0.3):
        got = spring_force(sim, r, 1, k2_ratio, lc)
        want = basafa_expected(r, k2_ratio, lc)
        assert got == pytest.approx(want, rel=1e-4), f"Basafa force at strain {r}: {got} != {want}"
    assert spring_force(sim, 1e-3, 0, k2_ratio, lc) == pytest.approx(-K * L0 * 1e-3, rel=1e-3)
    for sign in (1, -1):
        h = 1e-4
        below = spring_force(sim, sign * lc * (1 - h), 1, k2_ratio, lc)
        above = spring_force(sim, sign * lc * (1 + h), 1, k2_ratio, lc)
        slope = (1 + 3 * k2_ratio * lc ** 2) * K * L0          # B, df/dr at Lc
        jump = abs(above - below)
        assert jump <= 1.5 * slope * 2 * h * lc + 1e-5 * abs(below), (
            f"Basafa force jumps by {jump:.4g} mN across |r| = Lc (sign {sign}); "
            f"expected at most {slope * 2 * h * lc:.3g}")
        # slope continuity (eq. 32 is C1 at Lc)
        d = 1e-2
        s_in = (spring_force(sim, sign * lc, 1, k2_ratio, lc)
                - spring_force(sim, sign * lc * (1 - d), 1, k2_ratio, lc)) / (lc * d)
        s_out = (spring_force(sim, sign * lc * (1 + d), 1, k2_ratio, lc)
                 - spring_force(sim, sign * lc, 1, k2_ratio, lc)) / (lc * d)
        assert s_out == pytest.approx(s_in, rel=0.05), (
            f"Basafa stiffness changes across Lc: {s_in:.4g} inside, {s_out:.4g} outside")


@pytest.mark.parametrize("schedule", ["serial", "parallel"])
@pytest.mark.parametrize("integrator", ["verlet", "symplectic_euler"])
def test_a_new_time_step_keeps_the_velocity(schedule, integrator):
    """Halving dt mid-swing keeps the oscillator's energy: the state is x and x_prev,
    so the velocity's origin x_prev must be rescaled, or Verlet's x - x_prev would
    carry twice the velocity into the smaller steps."""
    dt = 0.02 * DT_BOUND
    params = bare_params(dt, integrator)
    params.solver.schedule = schedule
    sim = make_sim(params)
    assert sim.schedule == schedule
    displace(sim, 0.5)
    e0 = 0.5 * K * 0.5 ** 2

    def energy() -> float:
        u, v = sim.positions()[1, 0] - L0, sim.velocities()[1, 0]
        return 0.5 * K * u ** 2 + 0.5 * M * v ** 2

    sim.step(10 * round(0.03 * T_EXACT / dt))         # mid-swing: v far from 0
    v_before, e_before = sim.velocities()[1, 0], energy()
    assert abs(v_before) > 0.5 * OMEGA * 0.5, "not mid-swing"
    new = copy.deepcopy(sim.params)
    new.solver.dt = dt / 2
    new.breathing.instant_change = True
    assert sim.set_params(new)
    assert sim.velocities()[1, 0] == pytest.approx(v_before, rel=1e-5), (
        "the velocity changed with the time step")
    sim.step(3)
    sim._restore_good()  # as a roll-back does: to the last check, under the old dt
    assert sim.velocities()[1, 0] == pytest.approx(v_before, rel=1e-5), (
        "the velocity changed when the state saved under the old dt came back")
    x = run_x(sim, int(2 * T_EXACT / (dt / 2)))
    amplitude = np.abs(x - L0).max()
    assert amplitude == pytest.approx(0.5, rel=0.01), (
        f"amplitude {amplitude:.4g} mm after dt was halved, 0.5 mm before")
    assert energy() == pytest.approx(e0, rel=0.02) and e_before == pytest.approx(e0, rel=0.02)


def test_a_strain_at_an_attachment_within_the_dt_bound_is_blamed_on_the_motion():
    """describe_divergence: a muscle vertex pulled off its sternal attachment to a strain
    of 3, at a dt within the bound, points at the attachments' motion and the load and
    says a smaller dt will not help; explicit Euler (unstable at any dt), a strain
    between two free vertices and non-finite positions get the usual fix."""
    from taichi_diaphragm import regions as R
    from taichi_diaphragm.config import load_preset
    from taichi_diaphragm.mesh.procedural import generate_diaphragm
    from taichi_diaphragm.model import build_model
    from taichi_diaphragm.stability import describe_divergence

    # no links, whose short rest length would make them the worst edge of a pulled vertex
    m = build_model(generate_diaphragm(500, link=False))
    p = load_preset("quiet_breathing")
    rep = time_step_report(m, p)
    assert p.solver.dt <= min(rep.dt_spring, rep.dt_network)
    a, b = m.edges[:, 0], m.edges[:, 1]
    e = int(np.flatnonzero(m.free[a] & (m.region[b] == R.STERNAL))[0])
    free_end, attached = int(a[e]), int(b[e])
    x = m.rest_positions.copy()
    x[free_end] = x[attached] + 4.0 * (x[free_end] - x[attached])  # strain 3
    what, fix = describe_divergence(m, p, rep, x, 3.0)
    assert what.startswith("runaway strain 3 > solver.max_strain")
    assert f"vertex {attached} (sternal attachment)" in what
    assert "ends on the sternal attachment" in fix and "a smaller dt will not help" in fix
    assert "breathing.sternal_forward" in fix and "solver.max_strain" in fix
    euler = copy.deepcopy(p)
    euler.solver.integrator = "explicit_euler"
    assert describe_divergence(m, euler, rep, x, 3.0)[1].startswith("Fix: lower solver.dt")
    inner = int(np.flatnonzero(m.free[a] & m.free[b] & (m.region[a] == R.MUSCLE)
                               & (m.region[b] == R.MUSCLE))[0])
    y = m.rest_positions.copy()
    y[a[inner]] = y[b[inner]] + 4.0 * (y[a[inner]] - y[b[inner]])
    what, fix = describe_divergence(m, p, rep, y, 3.0)
    assert "(muscle) to vertex" in what and fix.startswith("Fix: lower solver.dt")
    y[0] = np.nan
    assert describe_divergence(m, p, rep, y, math.inf)[0] == "non-finite positions (NaN or Inf)"


def test_a_runaway_sliver_within_the_dt_bound_points_to_remeshing():
    """describe_divergence: a runaway edge a twentieth of the median edge long (as on an
    unprepared BodyParts3D surface, where a 0.29 mm edge among 5.5 mm ones ran away at
    strain 4 after a 1.2 mm stretch) says so and points to `mesh prepare`, not to a
    smaller dt; the same stretch on an ordinary edge still gets the usual fix."""
    import dataclasses

    from taichi_diaphragm import regions as R
    from taichi_diaphragm.config import load_preset
    from taichi_diaphragm.mesh.procedural import generate_diaphragm
    from taichi_diaphragm.model import build_model
    from taichi_diaphragm.stability import describe_divergence

    m = build_model(generate_diaphragm(500, link=False))
    p = load_preset("quiet_breathing")
    rep = time_step_report(m, p)
    a, b = m.edges[:, 0], m.edges[:, 1]
    e = int(np.flatnonzero(m.free[a] & m.free[b] & (m.region[a] == R.MUSCLE)
                           & (m.region[b] == R.MUSCLE))[0])
    typical = float(np.median(m.rest_length))
    rest = m.rest_length.copy()
    rest[e] = typical / 20.0
    sliver = dataclasses.replace(m, rest_length=rest)
    x = m.rest_positions.copy()
    x[a[e]] = x[b[e]] + 5.0 * rest[e] * (x[a[e]] - x[b[e]]) / m.rest_length[e]  # strain 4
    what, fix = describe_divergence(sliver, p, rep, x, 4.0)
    assert what.startswith("runaway strain 4 > solver.max_strain")
    assert "20 times shorter than the median edge" in fix, fix
    assert "mesh prepare" in fix and "lower solver.dt" not in fix
    _, fix = describe_divergence(m, p, rep, x, 4.0)
    assert fix.startswith("Fix: lower solver.dt")


def test_a_max_strain_below_breathings_own_is_named_when_it_stops_the_run():
    """solver.max_strain 0.05 stopped quiet breathing at step 40 on a muscle edge at
    0.064, with 'lower solver.dt, raise the relaxation counts ...': the threshold, not
    the step, was at fault."""
    from taichi_diaphragm.config import load_preset
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    p = load_preset("quiet_breathing")
    p.solver.max_strain = 0.05
    sim = Simulation(generate_diaphragm(2000), p, arch="cpu", warn=lambda *_: None)
    with pytest.raises(SimulationDiverged, match=r"solver.max_strain is 0.05, below its "
                                                 r"default of 4.*Fix: raise solver.max_strain"
                       ) as err:
        sim.step(400)
    assert "lower solver.dt" not in str(err.value)
