"""Breathing drivers: one periodic drive, and the per-step control it sets.

All components follow the same drive d(t) in [0, 1] so their extremes coincide (thesis
section 8.1): the load on the top surface, the rotation of every rib's costal
attachment, and the translation of the sternal attachment. Exhalation is the same
motion back (d falling to 0).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from . import regions as R
from .config import BreathingParams

#: Thesis Table 1: statistical maximum rotation of the lower ribs, degrees (beta, alpha).
TABLE1 = {6: (9.4, 6.9), 7: (7.9, 6.6), 8: (7.9, 6.2), 9: (6.0, 6.3)}
REFERENCE_RIB = 9  #: the thesis's 6 degrees "roughly corresponds to the 9th rib"


def _table1_extended() -> dict[int, tuple[float, float]]:
    """Table 1 extended to ribs 10-12 by a least-squares line through ribs 6-9.

    The table stops at rib 9; the costal attachment reaches rib 12. Both angles fall
    with rib level in the table (beta by about 1.0 degree a rib, alpha by about 0.2),
    as rotation falls with rib level in human CT (Wilson 1987, Beyer 2016), so the
    linear trend is continued, floored at 1 degree for the floating ribs.
    """
    ribs = np.array(sorted(TABLE1))
    beta = np.array([TABLE1[r][0] for r in ribs])
    alpha = np.array([TABLE1[r][1] for r in ribs])
    bfit, afit = np.polyfit(ribs, beta, 1), np.polyfit(ribs, alpha, 1)
    out = dict(TABLE1)
    for r in range(10, 13):
        out[r] = (max(1.0, float(np.polyval(bfit, r))), max(1.0, float(np.polyval(afit, r))))
    return out


RIB_ANGLES = _table1_extended()


def rib_scale(rib: int) -> tuple[float, float]:
    """(beta, alpha) of ``rib`` relative to rib 9: the bucket and pump sliders set rib 9."""
    b, a = RIB_ANGLES[rib]
    b9, a9 = RIB_ANGLES[REFERENCE_RIB]
    return b / b9, a / a9


def drive(phase: float, waveform: str, ie_ratio: float = 2.0) -> float:
    """The drive d in [0, 1] at breath phase ``phase`` in [0, 1).

    - ``sine``: the thesis's F sin(pi t / T) over one period, d = sin(pi phase): it rises
      to 1 at mid-period and falls back to 0 ("opposite forces" on exhalation).
    - ``physiological``: inspiration over Ti = T / (1 + E/I) as a cosine rise
      d = (1 - cos(pi s)) / 2, s = phase / ti; passive exhalation as an exponential
      recoil with time constant Te/4, shifted and scaled to reach 0 at the period's end.
    """
    phase = phase % 1.0
    if waveform == "sine":
        return math.sin(math.pi * phase)
    if waveform == "physiological":
        ti = 1.0 / (1.0 + ie_ratio)
        if phase < ti:
            return 0.5 * (1.0 - math.cos(math.pi * phase / ti))
        te = 1.0 - ti
        tau = te / 4.0
        tail = math.exp(-te / tau)
        return (math.exp(-(phase - ti) / tau) - tail) / (1.0 - tail)
    raise ValueError(f"unknown waveform {waveform!r}")


#: a phase within this of a breath's boundary is at it: rounding in the running phase
PHASE_EPS = 1e-9


def ends_breath(phase: float) -> bool:
    """Whether a step that wrapped the phase (:func:`advance_phase`) to ``phase`` ended
    at the breath's boundary, and so was the old breath's last step. One that wrapped
    further (a period of no whole number of steps: 857.14 steps, and the wrap lands at
    phase 0.001) spans the boundary, and is the new breath's first, inspiring."""
    return phase <= PHASE_EPS


def advance_phase(phase: float, dt: float, period: float) -> tuple[float, bool]:
    """The breath phase after a step of ``dt``, and whether a period boundary was crossed.

    A phase within :data:`PHASE_EPS` of 1 counts as the boundary, so that a period of
    exactly ``period / dt`` steps wraps on its last step despite rounding in the running
    sum.
    """
    new = phase + dt / period
    if new >= 1.0 - PHASE_EPS:
        return max(0.0, new - 1.0), True
    return new, False


def peak_phase(waveform: str, ie_ratio: float = 2.0) -> float:
    """Phase at which the drive peaks (end of inspiration)."""
    return 0.5 if waveform == "sine" else 1.0 / (1.0 + ie_ratio)


@dataclass
class Control:
    """Per-step inputs computed from the parameters and the breath phase.

    Attributes:
        phase: breath phase in [0, 1).
        drive: d(phase) in [0, 1].
        load_caudal: total load pushing caudally (-Z), mN (the active contraction part).
        load_normal: total load along the inward surface normals, mN (pressure part).
        transforms: (N_REGIONS, 3, 4) rigid transform [R | t] per region applied to the
            rest positions of that region's kinematic vertices (identity where free).
        rib_angles: {region id: (beta, alpha)} in degrees, for reporting and tests.
    """

    phase: float
    drive: float
    load_caudal: float
    load_normal: float
    transforms: np.ndarray
    rib_angles: dict


@dataclass(frozen=True)
class ControlBlock:
    """The controls of consecutive steps, stacked for the kernels that step them
    (:meth:`Simulation.step <taichi_diaphragm.sim.Simulation.step>` runs up to
    ``HEALTH_CHECK_EVERY`` steps a block).

    Attributes:
        transforms: (K, N_REGIONS, 3, 4) each step's :attr:`Control.transforms`.
        loads: (K, 2) each step's caudal and normal load, mN.
    """

    transforms: np.ndarray
    loads: np.ndarray

    @classmethod
    def stack(cls, controls: list[Control], dtype=np.float64) -> "ControlBlock":
        """The block of ``controls`` in order, as C-contiguous arrays of ``dtype`` (the
        solver's precision)."""
        if not controls:
            raise ValueError("a control block needs at least one step")
        return cls(np.ascontiguousarray([c.transforms for c in controls], dtype),
                   np.array([[c.load_caudal, c.load_normal] for c in controls], dtype))

    def __len__(self) -> int:
        return len(self.loads)


def cross_matrices(axis_dir: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """([k]x, [k]x^2), each (K, 3, 3), of the unit axes along ``axis_dir`` (K, 3):
    [k]x v = k x v."""
    k = np.asarray(axis_dir, float)
    k = k / np.linalg.norm(k, axis=1, keepdims=True)
    kx = np.zeros((len(k), 3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    kx[:, 1, 0], kx[:, 2, 0], kx[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    return kx, kx @ kx


def rotations(cross: tuple[np.ndarray, np.ndarray], angle_deg: np.ndarray) -> np.ndarray:
    """(K, 3, 3) rotations by ``angle_deg`` (K,) about the axes of ``cross``
    (:func:`cross_matrices`), by Rodrigues' formula R = I + sin(th) [k]x
    + (1 - cos(th)) [k]x^2."""
    kx, kx2 = cross
    th = np.radians(np.asarray(angle_deg, float))[:, None, None]
    return np.eye(3) + np.sin(th) * kx + (1.0 - np.cos(th)) * kx2


@dataclass(frozen=True)
class AttachmentAxes:
    """Where each rib's costal attachment rotates (derived once from the rest mesh).

    - pump handle (alpha): a transverse axis through the rib's vertebral insertion,
      posterior at the spine, at a height that falls by one vertebra (25 mm) per rib
      from rib 7 to rib 12; the sign makes a positive angle raise the anterior end.
    - bucket handle (beta): an antero-posterior axis through the centre point on top of
      the diaphragm; the sign makes a positive angle move the rib's attachment out and up.
    """

    pump_point: dict
    pump_dir: dict
    bucket_point: np.ndarray
    bucket_dir: dict

    @cached_property
    def arrays(self):
        """(region ids, pump points, pump axes' and bucket axes' :func:`cross_matrices`,
        beta scale, alpha scale), computed once: the control needs them every step."""
        rids = np.array(sorted(self.pump_dir), dtype=np.int64)
        scales = np.array([rib_scale(R.costal_side_rib(r)[1]) for r in rids]).reshape(-1, 2)
        return (rids, np.array([self.pump_point[r] for r in rids]).reshape(-1, 3),
                cross_matrices(np.array([self.pump_dir[r] for r in rids]).reshape(-1, 3)),
                cross_matrices(np.array([self.bucket_dir[r] for r in rids]).reshape(-1, 3)),
                scales[:, 0], scales[:, 1])

    @classmethod
    def from_rest(cls, rest: np.ndarray, region: np.ndarray) -> "AttachmentAxes":
        centre_xy = rest[:, :2].mean(axis=0)
        near = np.linalg.norm(rest[:, :2] - centre_xy, axis=1) < 30.0
        top_z = rest[near, 2].max() if near.any() else rest[:, 2].max()
        bucket_point = np.array([centre_xy[0], centre_xy[1], top_z])
        lumbar = region == R.LUMBAR
        z_crura_tip = rest[lumbar, 2].min() if lumbar.any() else rest[:, 2].min()
        z_t12 = z_crura_tip + 60.0  # crura tips lie about 60 mm below T12 (BodyParts3D README)
        y_spine = rest[:, 1].max()
        pump_point, pump_dir, bucket_dir = {}, {}, {}
        for rid in R.COSTAL_IDS:
            side, rib = R.costal_side_rib(rid)
            sel = region == rid
            if not sel.any():
                continue
            c = rest[sel].mean(axis=0)
            sx = -1.0 if side == "R" else 1.0
            p = np.array([centre_xy[0] + sx * 20.0, y_spine, z_t12 + (12 - rib) * 25.0])
            a = np.array([1.0, 0.0, 0.0])
            if np.cross(a, c - p)[2] < 0:  # positive angle must raise the anterior part
                a = -a
            b = np.array([0.0, 1.0, 0.0])
            t = np.cross(b, c - bucket_point)
            if t[0] * sx + t[2] < 0:  # positive angle: outwards (lateral) and upwards
                b = -b
            pump_point[rid], pump_dir[rid], bucket_dir[rid] = p, a, b
        return cls(pump_point, pump_dir, bucket_point, bucket_dir)


CMH2O_PA = 98.0665          #: pascals in one cmH2O
RIB_REFERENCE_VOLUME_L = 0.5  #: lung-model modes: the rib sliders set the angles at this volume


#: (N_REGIONS, 3, 4) [I | 0] for every region: the transforms before the ribs and sternum
IDENTITY_TRANSFORMS = np.tile(np.eye(4)[:3], (R.N_REGIONS, 1, 1))


def compute_control(p: BreathingParams, phase: float, axes: AttachmentAxes,
                    lung=None, loaded_area_m2: float = 0.0) -> Control:
    """The control at ``phase`` for the breathing parameters ``p``.

    With a lung-model state ``lung`` (:class:`taichi_diaphragm.lung.LungState`), the
    load is its active and passive pressures over ``loaded_area_m2`` instead of the
    breath force; the ribs and the sternum follow the lung volume, reaching the slider
    angles at RIB_REFERENCE_VOLUME_L, and the patient fraction is the active share of
    the load.

    The patient fraction f is 1 in physiological mode, 0 in CMV, ``patient_fraction``
    when assisted. The load F d splits into an active caudal pull f F d and a passive
    pressure (1 - f) F d along the surface normals; a rib turns by
    f theta + (1 - f) min(theta, cmv_max_rib_angle), theta = slider x Table 1 ratio,
    times d; the sternal attachment translates forward and up by its maxima times d.
    """
    if lung is None:
        f = {"physiological": 1.0, "cmv": 0.0}.get(p.mode, p.patient_fraction)
        d = drive(phase, p.waveform, p.ie_ratio)
        caudal_mn = f * p.breath_force * 1e3 * d
        normal_mn = (1 - f) * p.breath_force * 1e3 * d
    else:
        total = lung.active + lung.passive
        f = lung.active / total if total > 0 else 0.0
        d = float(np.clip(lung.volume / RIB_REFERENCE_VOLUME_L, 0.0, 3.0))
        to_mn = CMH2O_PA * loaded_area_m2 * 1e3
        caudal_mn, normal_mn = lung.active * to_mn, lung.passive * to_mn
    tr = IDENTITY_TRANSFORMS.copy()
    rids, pump_p, pump_x, bucket_x, sb, sa = axes.arrays
    cap = p.cmv_max_rib_angle
    beta_full, alpha_full = p.bucket * sb, p.pump * sa
    beta = d * (f * beta_full + (1 - f) * np.minimum(beta_full, cap))
    alpha = d * (f * alpha_full + (1 - f) * np.minimum(alpha_full, cap))
    # x' = Rb (Rp (x - pp) + pp - bp) + bp: pump handle first, then bucket handle
    rb, rp = rotations(bucket_x, beta), rotations(pump_x, alpha)
    bp = axes.bucket_point
    tr[rids, :, :3] = rb @ rp
    shift = pump_p - np.einsum("kij,kj->ki", rp, pump_p) - bp
    tr[rids, :, 3] = np.einsum("kij,kj->ki", rb, shift) + bp
    angles = {int(r): (float(b), float(a)) for r, b, a in zip(rids, beta, alpha)}
    tr[R.STERNAL, :, 3] = d * np.array([0.0, -p.sternal_forward, p.sternal_up])
    return Control(phase=phase % 1.0, drive=d, load_caudal=caudal_mn,
                   load_normal=normal_mn, transforms=tr, rib_angles=angles)
