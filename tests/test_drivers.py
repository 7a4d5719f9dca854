"""The breathing driver: drive waveform, components in phase, modes, Table 1, and the
'instant change' rule for parameter updates."""
from __future__ import annotations

import copy

import numpy as np
import pytest

from taichi_diaphragm import regions as R
from taichi_diaphragm.config import BreathingParams, Params
from taichi_diaphragm.drivers import (RIB_ANGLES, TABLE1, AttachmentAxes, advance_phase,
                                      compute_control, drive, peak_phase, rib_scale)
from taichi_diaphragm.model import model_from_springs
from taichi_diaphragm.sim import Simulation

from conftest import small_dome, spring_units

WAVES = [("sine", 2.0), ("physiological", 2.0), ("physiological", 0.5),
         ("physiological", 4.0)]


@pytest.fixture(scope="module")
def axes():
    mesh = small_dome()
    return AttachmentAxes.from_rest(mesh.vertices, mesh.region)


# ---------------------------------------------------------------------- drive
@pytest.mark.parametrize("waveform,ie", WAVES)
def test_drive_range_endpoints_and_periodicity(waveform, ie):
    grid = np.linspace(0.0, 1.0, 4001)[:-1]
    d = np.array([drive(p, waveform, ie) for p in grid])
    assert d.min() >= 0.0 and d.max() <= 1.0, f"drive leaves [0, 1]: {d.min()}, {d.max()}"
    assert drive(0.0, waveform, ie) == 0.0, "drive must start a breath at 0"
    pk = peak_phase(waveform, ie)
    assert drive(pk, waveform, ie) == pytest.approx(1.0, abs=1e-12), "drive is not 1 at the peak"
    assert np.all(d <= drive(pk, waveform, ie) + 1e-15), "drive exceeds its peak value"
    assert drive(1.0 - 1e-9, waveform, ie) == pytest.approx(0.0, abs=1e-6), (
        "drive does not return to 0 at the end of the period")
    for p in (0.1, 0.3, pk, 0.7, 0.95):
        for shift in (1.0, 2.0, -1.0):
            assert drive(p + shift, waveform, ie) == pytest.approx(drive(p, waveform, ie),
                                                                   abs=1e-12), (
                f"drive not periodic at phase {p} + {shift}")
    # rises to the peak, falls after it
    rise = d[grid <= pk]
    fall = d[grid >= pk]
    assert np.all(np.diff(rise) >= 0) and np.all(np.diff(fall) <= 0), "drive not unimodal"


def test_peak_phase_values():
    assert peak_phase("sine") == 0.5
    assert peak_phase("physiological", 2.0) == pytest.approx(1 / 3)
    assert peak_phase("physiological", 1.0) == pytest.approx(0.5)


def breathing(**kw) -> BreathingParams:
    b = BreathingParams(breath_force=20.0, bucket=8.0, pump=5.0, sternal_forward=3.0,
                        sternal_up=1.5, cmv_max_rib_angle=2.0)
    for k, v in kw.items():
        setattr(b, k, v)
    return b


@pytest.mark.parametrize("mode", ["physiological", "cmv", "assisted"])
@pytest.mark.parametrize("waveform,ie", WAVES[:3])
def test_every_component_peaks_with_the_drive(axes, mode, waveform, ie):
    b = breathing(mode=mode, waveform=waveform, ie_ratio=ie, patient_fraction=0.3)
    grid = np.linspace(0.0, 1.0, 2401)[:-1]
    cs = [compute_control(b, p, axes) for p in grid]
    d = np.array([c.drive for c in cs])
    k = int(np.argmax(d))
    assert abs(grid[k] - peak_phase(waveform, ie)) <= 1.0 / 2400, "drive peaks off peak_phase"
    load = np.array([c.load_caudal + c.load_normal for c in cs])
    assert int(np.argmax(load)) == k, f"load peaks at {grid[np.argmax(load)]}, drive at {grid[k]}"
    sternal = np.array([np.linalg.norm(c.transforms[R.STERNAL, :, 3]) for c in cs])
    assert int(np.argmax(sternal)) == k, "sternal translation peaks off the drive's peak"
    assert cs[0].rib_angles, "no ribs in the control"
    for rid in cs[0].rib_angles:
        for j, what in enumerate(("bucket", "pump")):
            a = np.array([c.rib_angles[rid][j] for c in cs])
            assert int(np.argmax(a)) == k, (
                f"{R.REGION_NAMES[rid]} {what} angle peaks at {grid[np.argmax(a)]}, drive at "
                f"{grid[k]}")
        rot = np.array([np.trace(c.transforms[rid][:, :3]) for c in cs])
        assert int(np.argmin(rot)) == k, f"{R.REGION_NAMES[rid]} transform peaks off the drive"


@pytest.mark.parametrize("phase", [0.1, 1 / 3, 0.6])
def test_modes_split_load_and_cap_ribs(axes, phase):
    b = breathing(waveform="physiological", ie_ratio=2.0, patient_fraction=0.3)
    d = drive(phase, "physiological", 2.0)
    force = b.breath_force * 1e3 * d
    full = {rid: (b.bucket * rib_scale(R.costal_side_rib(rid)[1])[0],
                  b.pump * rib_scale(R.costal_side_rib(rid)[1])[1]) for rid in axes.pump_dir}
    cap = b.cmv_max_rib_angle
    assert any(min(f) > cap for f in full.values()), "test needs angles above the CMV cap"

    b.mode = "physiological"
    c = compute_control(b, phase, axes)
    assert c.load_caudal == pytest.approx(force) and c.load_normal == 0.0, (
        f"physiological: caudal {c.load_caudal}, normal {c.load_normal}, expected all caudal")
    for rid, (fb, fa) in full.items():
        assert c.rib_angles[rid] == pytest.approx((d * fb, d * fa)), "physiological rib angles"

    b.mode = "cmv"
    c = compute_control(b, phase, axes)
    assert c.load_normal == pytest.approx(force) and c.load_caudal == 0.0, (
        f"cmv: caudal {c.load_caudal}, normal {c.load_normal}, expected all normal")
    for rid, (fb, fa) in full.items():
        beta, alpha = c.rib_angles[rid]
        assert beta <= cap * d + 1e-12 and alpha <= cap * d + 1e-12, (
            f"cmv rib angles {beta}, {alpha} above the cap {cap} x drive {d}")
        assert (beta, alpha) == pytest.approx((d * min(fb, cap), d * min(fa, cap)))

    b.mode = "assisted"
    f = b.patient_fraction
    c = compute_control(b, phase, axes)
    assert c.load_caudal == pytest.approx(f * force), "assisted caudal share"
    assert c.load_normal == pytest.approx((1 - f) * force), "assisted normal share"
    for rid, (fb, fa) in full.items():
        want = (d * (f * fb + (1 - f) * min(fb, cap)), d * (f * fa + (1 - f) * min(fa, cap)))
        assert c.rib_angles[rid] == pytest.approx(want), "assisted rib angles"


def test_the_lung_models_pressures_load_the_diaphragm_in_millinewtons(axes):
    """Under the lung model the load is its pressures over the loaded area: active 3 and
    passive 2 cmH2O over 0.05 m^2 pull 3 x 98.0665 x 0.05 = 14.7 N caudally and push
    9.8 N along the normals (in mN); the ribs follow the volume, at 1 L twice the angles
    of RIB_REFERENCE_VOLUME_L (0.5 L), with the active share 3/5 as the patient fraction
    (the rest capped as in CMV)."""
    from taichi_diaphragm.drivers import CMH2O_PA, RIB_REFERENCE_VOLUME_L
    from taichi_diaphragm.lung import LungState

    b = breathing(waveform="physiological", ie_ratio=2.0)
    lung = LungState(volume=1.0, active=3.0, passive=2.0)
    c = compute_control(b, 0.3, axes, lung=lung, loaded_area_m2=0.05)
    assert c.load_caudal == pytest.approx(3.0 * 98.0665 * 0.05 * 1e3)
    assert c.load_normal == pytest.approx(2.0 * CMH2O_PA * 0.05 * 1e3)
    d = 1.0 / RIB_REFERENCE_VOLUME_L
    assert c.drive == pytest.approx(2.0)
    cap, f = b.cmv_max_rib_angle, 0.6
    for rid in axes.pump_dir:
        fb, fa = (b.bucket * rib_scale(R.costal_side_rib(rid)[1])[0],
                  b.pump * rib_scale(R.costal_side_rib(rid)[1])[1])
        want = (d * (f * fb + (1 - f) * min(fb, cap)), d * (f * fa + (1 - f) * min(fa, cap)))
        assert c.rib_angles[rid] == pytest.approx(want)
    np.testing.assert_allclose(c.transforms[R.STERNAL, :, 3],
                               d * np.array([0.0, -b.sternal_forward, b.sternal_up]))
    # beyond 3 x the reference volume the ribs stop; an empty lung leaves them at rest
    assert compute_control(b, 0.3, axes, lung=LungState(volume=5.0, active=1.0),
                           loaded_area_m2=0.05).drive == 3.0
    rest = compute_control(b, 0.3, axes, lung=LungState(volume=-0.1), loaded_area_m2=0.05)
    assert rest.drive == 0.0 and rest.load_caudal == rest.load_normal == 0.0
    np.testing.assert_array_equal(rest.transforms, np.tile(np.eye(4)[:3], (R.N_REGIONS, 1, 1)))


def test_cmv_rib_angle_at_peak_equals_cap(axes):
    b = breathing(mode="cmv", waveform="sine")
    c = compute_control(b, 0.5, axes)
    for rid, (beta, alpha) in c.rib_angles.items():
        assert beta == pytest.approx(2.0) and alpha == pytest.approx(2.0), (
            f"{R.REGION_NAMES[rid]}: CMV peak angles {beta}, {alpha}, cap 2 deg")


# ---------------------------------------------------------------------- Table 1
def test_table1_values():
    thesis = {6: (9.4, 6.9), 7: (7.9, 6.6), 8: (7.9, 6.2), 9: (6.0, 6.3)}
    for rib, (beta, alpha) in thesis.items():
        assert RIB_ANGLES[rib] == (beta, alpha), f"rib {rib}: {RIB_ANGLES[rib]} != thesis {beta, alpha}"
        assert TABLE1[rib] == (beta, alpha)
    assert rib_scale(9) == (1.0, 1.0), "the sliders set rib 9"
    assert rib_scale(7) == pytest.approx((7.9 / 6.0, 6.6 / 6.3))


def test_table1_extension_decreases():
    for j, name in enumerate(("bucket (beta)", "pump (alpha)")):
        seq = [RIB_ANGLES[r][j] for r in range(9, 13)]
        assert all(b < a for a, b in zip(seq, seq[1:])), f"{name} does not fall over ribs 9-12: {seq}"
        assert min(seq) >= 1.0, f"{name} below the 1 degree floor: {seq}"
    assert set(R.COSTAL_RIBS) <= set(RIB_ANGLES), "a costal rib has no angle"


# ---------------------------------------------------------------------- instant change
DT, PERIOD = 0.005, 0.2          # 40 steps a breath


def spring_params(period: float = PERIOD, dt: float = DT) -> Params:
    p = Params()
    p.solver.dt = dt
    spring_units(p)
    p.abdomen.added_mass = 0.0
    p.breathing.period = period
    p.tissues.muscle.modulus = 1.0
    return p


def spring_sim(p: Params) -> Simulation:
    model = model_from_springs([[0, 0, 0], [10, 0, 0]], [[0, 1]], mass=[1e-3, 1e-3],
                               kinematic=[True, False])
    return Simulation(model, p, arch="cpu", precision="f32", warn=lambda *a: None)


def test_instant_change_applies_at_once():
    sim = spring_sim(spring_params())
    sim.step(7)
    new = spring_params()
    new.breathing.breath_force = 33.0
    new.breathing.instant_change = True
    assert sim.set_params(new) is True, "instant change must report that it applied"
    assert sim.params == new, "instant change did not apply at once"
    assert sim.pending_params is None


@pytest.mark.parametrize("dt,period", [
    (DT, PERIOD),
    (0.005, 0.4),   # 80 x (0.005 / 0.4) sums to just under 1 in floating point
    (0.005, 4.0),
])
def test_deferred_change_waits_for_period_boundary(dt, period):
    old = spring_params(period, dt)
    old.breathing.instant_change = False
    sim = spring_sim(old)
    steps = int(round(period / dt))
    done = 13
    sim.step(done)
    new = copy.deepcopy(old)
    new.breathing.breath_force = 33.0
    new.tissues.muscle.modulus = 0.5
    assert sim.set_params(new) is False, "a deferred change must report that it is pending"
    assert sim.params == old, "a deferred change applied at once"
    assert sim.pending_params == new
    switched_at = None
    for n in range(done + 1, 2 * steps + 1):
        before = sim.phase
        sim.step(1)
        wrapped = sim.phase < before
        if sim.params == new:
            switched_at = n
            assert wrapped, f"params switched at step {n}, phase {before} -> {sim.phase}: not a boundary"
            break
        assert sim.params == old
        assert not wrapped, f"phase wrapped at step {n} but the pending params were not applied"
    assert switched_at is not None, "the pending params never applied"
    assert switched_at == steps, (
        f"params applied after step {switched_at}; the period boundary is step {steps}")
    assert sim.pending_params is None
    assert sim.control.load_caudal == 0.0, "at the boundary the drive must be back at 0"


def test_step_takes_a_whole_number_of_steps():
    """sim.step(-5) did nothing and said nothing; step(0) is a no-op."""
    sim = spring_sim(spring_params(PERIOD, DT))
    sim.step(0)
    assert sim.step_count == 0
    for bad in (-5, 2.5, True, "3"):
        with pytest.raises(ValueError, match="a whole number >= 0"):
            sim.step(bad)
    sim.step(np.int64(3))
    assert sim.step_count == 3


@pytest.mark.parametrize("period, dt", [(3.75, 0.005), (4.2857, 0.005), (4.0, 3e-3),
                                        (5.0, 0.004), (2.5, 1e-3), (3.0, 7e-4)])
@pytest.mark.parametrize("breaths", [1, 2, 3, 1.5])
def test_the_steps_for_n_breaths_end_the_nth_and_no_fewer_do(period, dt, breaths):
    """``--breaths 1`` at 14/min (T = 4.2857 s, 857.14 steps of 5 ms) ran 857 steps, the
    last breath's end one step away, so the run had no complete breath and validate
    stopped its batch. The steps for n breaths now wrap the phase n times (for a whole
    n), and one step fewer does not end the last one."""
    p = Params()
    p.breathing.period, p.solver.dt = period, dt
    n = p.steps_for_breaths(breaths)
    phase, wraps, at = 0.0, 0, []
    for k in range(1, n + 1):
        phase, wrapped = advance_phase(phase, dt, period)
        if wrapped:
            wraps += 1
            at.append(k)
    assert wraps == int(breaths)
    if breaths == int(breaths):
        assert at[-1] == n, "the run goes on past the end of its last breath"
    else:
        assert n == pytest.approx(breaths * period / dt, abs=1)
