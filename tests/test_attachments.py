"""Attachments through one breath: lumbar fixed, ribs rigid and turned by their Table 1
angle at the drive's peak, sternum translated with the drive.

Runs on the small test dome and, when it can be generated, on the procedural mesh.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from taichi_diaphragm import regions as R
from taichi_diaphragm.config import Params
from taichi_diaphragm.drivers import peak_phase, rib_scale
from taichi_diaphragm.sim import Simulation

from conftest import small_dome

PERIOD = 0.4
ANGLE_TOL_DEG = 0.05
CONFIGS = {
    # name: (waveform, ie_ratio, bucket, pump)
    "bucket": ("sine", 2.0, 6.0, 0.0),
    "pump": ("physiological", 3.0, 0.0, 6.0),
}


def _mesh(kind: str):
    if kind == "dome":
        return small_dome(), 0.005
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    return generate_diaphragm(2000), 0.001


@pytest.fixture(scope="module", params=[(m, c) for m in ("dome", "procedural") for c in CONFIGS],
                ids=lambda mc: f"{mc[0]}-{mc[1]}")
def breath(request):
    """One full period stepped; every frame recorded (frame 0 is the rest state)."""
    kind, cfg = request.param
    mesh, dt = _mesh(kind)
    waveform, ie, bucket, pump = CONFIGS[cfg]
    p = Params()
    p.solver.dt = dt
    b = p.breathing
    b.period, b.waveform, b.ie_ratio, b.bucket, b.pump = PERIOD, waveform, ie, bucket, pump
    b.sternal_forward, b.sternal_up = 3.0, 1.5
    b.mode = "physiological"
    sim = Simulation(mesh, p, arch="cpu", precision="f32", warn=lambda *a: None)
    frames, drives, phases, transforms = [sim.positions()], [0.0], [0.0], [None]
    for _ in range(int(round(PERIOD / dt))):
        sim.step(1)
        frames.append(sim.positions())
        drives.append(sim.control.drive)
        phases.append(sim.phase)
        transforms.append(sim.control.transforms.copy())
    rest32 = sim.model.rest_positions.astype(np.float32).astype(np.float64)
    scale = float(np.abs(rest32).max())
    return dict(sim=sim, params=p, x=np.array(frames), drive=np.array(drives),
                phase=np.array(phases), transforms=transforms, rest=rest32,
                tol=16 * np.finfo(np.float32).eps * scale, cfg=cfg)


def costal_groups(sim):
    return {rid: np.flatnonzero(sim.regions == rid) for rid in R.COSTAL_IDS
            if np.any(sim.regions == rid)}


def peak_frame(bt) -> int:
    b = bt["params"].breathing
    pk = peak_phase(b.waveform, b.ie_ratio)
    i = int(np.argmin(np.abs(bt["phase"] - pk)))
    assert abs(bt["phase"][i] - pk) < 1e-6, (
        f"no step lands on the peak phase {pk} (closest {bt['phase'][i]}); fix the test timing")
    return i


def test_lumbar_vertices_stay_exactly_put(breath):
    lumbar = np.flatnonzero(breath["sim"].regions == R.LUMBAR)
    assert len(lumbar) > 0, "mesh has no lumbar attachment"
    x = breath["x"][:, lumbar]
    moved = np.abs(x - breath["rest"][lumbar]).max(axis=(1, 2))
    assert np.all(moved == 0.0), (
        f"lumbar vertices moved (max {moved.max():.3g} mm, first at step "
        f"{int(np.argmax(moved > 0))})")


def test_each_rib_moves_rigidly(breath):
    sim, x, rest, tol = breath["sim"], breath["x"], breath["rest"], breath["tol"]
    groups = costal_groups(sim)
    assert len(groups) >= 6, f"only {len(groups)} costal regions in the mesh"
    for rid, idx in groups.items():
        name = R.REGION_NAMES[rid]
        assert len(idx) >= 2, f"{name}: one vertex, rigidity untestable"
        i, j = np.triu_indices(len(idx), 1)
        d0 = np.linalg.norm(rest[idx[i]] - rest[idx[j]], axis=1)
        d = np.linalg.norm(x[:, idx[i]] - x[:, idx[j]], axis=2)
        err = np.abs(d - d0).max()
        assert err <= tol, f"{name}: pairwise distances changed by {err:.3g} mm (tol {tol:.2g})"
        # and the motion is the rigid transform the control asked for
        for f in (1, len(x) // 2, len(x) - 1):
            tr = breath["transforms"][f][rid]
            want = rest[idx] @ tr[:, :3].T + tr[:, 3]
            got = x[f, idx]
            assert np.abs(got - want).max() <= tol, f"{name}: step {f} differs from R x0 + t"
    moved = max(np.abs(x[:, idx] - rest[idx]).max() for idx in groups.values())
    assert moved > 1.0, f"the ribs hardly moved ({moved:.3g} mm): rigidity is vacuous"


def angle_about_axis(p0, p1, point, axis):
    """Signed rotation (deg) about the line (point, axis) taking p0 to p1, per vertex."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    r0, r1 = p0 - point, p1 - point
    r0p = r0 - np.outer(r0 @ a, a)
    r1p = r1 - np.outer(r1 @ a, a)
    ang = np.degrees(np.arctan2(np.cross(r0p, r1p) @ a, np.einsum("ij,ij->i", r0p, r1p)))
    axial_shift = np.abs(r1 @ a - r0 @ a)
    return ang, axial_shift


def kabsch_angle(p0, p1):
    """Rotation angle (deg) of the best rigid fit p1 ~ R p0 + t, or None if degenerate."""
    c0, c1 = p0 - p0.mean(0), p1 - p1.mean(0)
    sv = np.linalg.svd(c0, compute_uv=False)
    if len(p0) < 3 or sv[1] < 1e-3 * sv[0]:
        return None
    u, _, vt = np.linalg.svd(c0.T @ c1)
    dfix = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T))])
    rot = vt.T @ dfix @ u.T
    return math.degrees(math.acos(np.clip((np.trace(rot) - 1) / 2, -1, 1)))


def test_rib_rotation_reaches_table1_angle_at_peak(breath):
    sim, cfg, b = breath["sim"], breath["cfg"], breath["params"].breathing
    f = peak_frame(breath)
    assert breath["drive"][f] == pytest.approx(1.0, abs=1e-9), "drive is not 1 at the peak"
    rest, x = breath["rest"], breath["x"][f]
    ax = sim.axes
    checked_kabsch = 0
    for rid, idx in costal_groups(sim).items():
        side, rib = R.costal_side_rib(rid)
        sb, sa = rib_scale(rib)
        name = R.REGION_NAMES[rid]
        if cfg == "bucket":
            want, point, axis = b.bucket * sb, ax.bucket_point, ax.bucket_dir[rid]
        else:
            want, point, axis = b.pump * sa, ax.pump_point[rid], ax.pump_dir[rid]
        ang, shift = angle_about_axis(rest[idx], x[idx], point, axis)
        assert np.all(np.abs(ang - want) < ANGLE_TOL_DEG), (
            f"{name} ({cfg}): rotation {ang} deg at the peak, Table 1 gives {want:.4f} deg")
        assert shift.max() < 1e-3, f"{name}: moved along its rotation axis by {shift.max():.3g} mm"
        got_k = kabsch_angle(rest[idx], x[idx])
        if got_k is not None:
            checked_kabsch += 1
            assert got_k == pytest.approx(want, abs=ANGLE_TOL_DEG), (
                f"{name}: Kabsch angle {got_k:.4f} deg, Table 1 gives {want:.4f} deg")
        tr = breath["transforms"][f][rid][:, :3]
        tr_angle = math.degrees(math.acos(np.clip((np.trace(tr) - 1) / 2, -1, 1)))
        assert tr_angle == pytest.approx(want, abs=ANGLE_TOL_DEG), f"{name}: control angle"
        # directions: bucket handle swings the rib out and up, pump handle raises it
        dx = (x[idx] - rest[idx]).mean(0)
        if cfg == "bucket":
            sx = -1.0 if side == "R" else 1.0
            assert dx[0] * sx + dx[2] > 0, f"{name}: bucket handle moved it in/down {dx}"
        else:
            assert dx[2] > 0, f"{name}: pump handle lowered it {dx}"
    if len(rest) > 1000:  # the procedural mesh has ribs with 3+ vertices off a line
        assert checked_kabsch > 0, "no rib could be checked with a Kabsch fit"


def test_rib_angle_follows_drive_through_breath(breath):
    sim, cfg, b = breath["sim"], breath["cfg"], breath["params"].breathing
    rest = breath["rest"]
    ax = sim.axes
    for rid, idx in costal_groups(sim).items():
        _, rib = R.costal_side_rib(rid)
        sb, sa = rib_scale(rib)
        full = b.bucket * sb if cfg == "bucket" else b.pump * sa
        point = ax.bucket_point if cfg == "bucket" else ax.pump_point[rid]
        axis = ax.bucket_dir[rid] if cfg == "bucket" else ax.pump_dir[rid]
        for f in range(1, len(breath["x"]), 7):
            ang, _ = angle_about_axis(rest[idx], breath["x"][f, idx], point, axis)
            want = full * breath["drive"][f]
            assert np.all(np.abs(ang - want) < ANGLE_TOL_DEG), (
                f"{R.REGION_NAMES[rid]} step {f}: {ang} deg, drive x Table 1 = {want:.4f}")


def test_sternal_translation_follows_drive(breath):
    sim, x, rest, tol = breath["sim"], breath["x"], breath["rest"], breath["tol"]
    b = breath["params"].breathing
    st = np.flatnonzero(sim.regions == R.STERNAL)
    assert len(st) > 0, "mesh has no sternal attachment"
    full = np.array([0.0, -b.sternal_forward, b.sternal_up])
    for f in range(len(x)):
        want = rest[st] + breath["drive"][f] * full
        err = np.abs(x[f, st] - want).max()
        assert err <= tol, (f"step {f}: sternal vertices {err:.3g} mm off rest + "
                            f"drive x (0, -forward, up)")
    pk = peak_frame(breath)
    np.testing.assert_allclose((x[pk, st] - rest[st]).mean(0), full, atol=1e-3,
                               err_msg="sternal translation at the peak")


def test_the_breath_load_fades_in_from_the_attachments_by_smoothstep():
    """model.load_taper: 0 on an attachment, 3t^2 - 2t^3 of t = distance / width
    between (0.5 halfway, 0.15625 at a quarter), 1 from the width on; 1 everywhere
    where nothing is attached."""
    from taichi_diaphragm.model import load_taper

    x = np.array([[0.0, 0, 0], [5.0, 0, 0], [10.0, 0, 0], [20.0, 0, 0], [35.0, 0, 0]])
    kinematic = np.array([True, False, False, False, False])
    np.testing.assert_allclose(load_taper(x, kinematic, width_mm=20.0),
                               [0.0, 0.15625, 0.5, 1.0, 1.0])
    np.testing.assert_array_equal(load_taper(x, np.zeros(5, bool), width_mm=20.0), 1.0)
