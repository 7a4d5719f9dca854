"""A run's metrics breath by breath: the ranges and peaks of ``breaths.csv``
(:func:`per_breath`) and the closing summary of ``run`` (:func:`summarise`), over the
same frames of each breath (:func:`breath_frames`). NumPy only."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .atomic import atomic_write
from .config import Params
from .drivers import CMH2O_PA, peak_phase
from .lung import predicted_body_weight
from .metrics import LATER_LUNG_BREATH_METRICS, LUNG_BREATH_METRICS, excursion
from .text import plural

#: series summarised per breath by their range (max - min), those a run has
BREATH_COLUMNS = ("dome_right_dz_mm", "dome_left_dz_mm", "displaced_volume_mL",
                  "lung_volume_mL", "costal_lateral_diameter_change_mm",
                  "costal_ap_diameter_change_mm")
#: series summarised per breath by their peak (max) instead of their range, those a
#: run has
PEAK_COLUMNS = ("max_strain_muscle", "max_strain_tendon", "mean_strain_muscle",
                "mean_strain_tendon", "abdominal_pressure_cmH2O", "airway_pressure_cmH2O")


def range_keys(metric_keys) -> list[str]:
    """The series :func:`per_breath` takes the range of: those of BREATH_COLUMNS and
    each regional displacement among ``metric_keys``."""
    return [k for k in BREATH_COLUMNS if k in metric_keys] + [
        k for k in metric_keys if k.startswith("regional_")]


def breath_columns(metric_keys) -> list[str]:
    """The columns of :func:`per_breath`'s rows (and of ``breaths.csv``) for frames with
    the metrics ``metric_keys``: the diaphragm's share of the tidal volume only with
    the lung model's volume."""
    return ["breath", "start_s", *(f"{k}_range" for k in range_keys(metric_keys)),
            *(f"{k}_peak" for k in PEAK_COLUMNS if k in metric_keys),
            *(["zoa_thickening_fraction"] if "zoa_thickness_mm" in metric_keys else []),
            *(["diaphragm_share_of_tidal_volume", "muscle_work_J"]
              if "lung_volume_mL" in metric_keys else [])]


def complete_breaths(t: np.ndarray, period: float) -> int:
    """How many whole breaths of ``period`` s the frame times ``t`` (s) cover."""
    return int((t[-1] + 1e-9) // period)


def breath_frames(t: np.ndarray, k: int, period: float) -> np.ndarray:
    """Mask of the frames of breath k (from 0): k T <= t <= (k + 1) T, both ends in, so
    that a range over it spans the whole breath."""
    return (t >= k * period - 1e-9) & (t <= (k + 1) * period + 1e-9)


#: fewer frames a breath than this, and the ranges taken over the frames can miss the
#: peaks between them (quiet breathing at 8 a breath: 14.9 mm of excursion, not 17.3)
MIN_FRAMES_PER_BREATH = 20


def sampling_note(steps: np.ndarray, steps_per_breath: float) -> str | None:
    """A warning where the frames at ``steps`` are too far apart for the per-breath
    ranges (fewer than :data:`MIN_FRAMES_PER_BREATH` a breath), saying what
    ``--frame-every`` samples enough; None otherwise."""
    if len(steps) < 2:
        return None
    per_breath = steps_per_breath / float(np.median(np.diff(steps)))
    if per_breath >= MIN_FRAMES_PER_BREATH:
        return None
    return (f"{plural(round(per_breath), 'frame')} a breath: the excursion, volumes and "
            "thickening fraction are taken over "
            "the frames and can miss the peaks between them; --frame-every "
            f"{max(1, round(steps_per_breath / 40))} samples 40 a breath (the default)")


def breath_notes(steps: np.ndarray, n_breath: int, params: Params) -> list[str]:
    """What may make the figures of breath ``n_breath`` (the last complete one of frames
    at ``steps``; 0: none) not a settled breath's: frames too far apart
    (:func:`sampling_note`), or, with PEEP, the first breath, which starts from rest
    and takes the step onto PEEP (cpap: 25 mm of excursion, against 16 in breath 2).
    Empty for a run shorter than a breath, which says so itself."""
    if not n_breath:
        return []
    notes = [sampling_note(steps, params.steps_per_breath)]
    v = params.ventilation
    if n_breath == 1 and v.mode != "none" and v.peep > 0:
        notes.append(f"breath 1 starts from rest and takes the step onto "
                     f"{'CPAP' if v.mode == 'cpap' else 'PEEP'} {v.peep:g} cmH2O, so its "
                     "excursion and volumes exceed a settled breath's; run 2 breaths or more")
    return [n for n in notes if n]


def last_breath(t: np.ndarray, period: float) -> tuple[int, np.ndarray]:
    """(n, mask): the number of the last complete breath and the mask of its frames
    (:func:`breath_frames`), or (0, every frame) for a run shorter than a breath. The
    frames over which ``run``'s summary and ``report``'s headline figures are taken."""
    n = complete_breaths(t, period)
    return n, (breath_frames(t, n - 1, period) if n else np.ones(len(t), dtype=bool))


#: the fewest frames a range is taken over: :func:`per_breath` leaves out a breath with
#: fewer, and :func:`summarise`, ``report`` and ``compare`` give no figures for it
MIN_FRAMES_TO_MEASURE = 2


def unmeasured(steps: np.ndarray, n: int, sel: np.ndarray,
               steps_per_breath: float) -> str | None:
    """Why the figures of breath ``n`` (0: the whole run, shorter than a breath) over
    its frames ``sel`` (:func:`last_breath`) cannot be measured, with what to change:
    under :data:`MIN_FRAMES_TO_MEASURE` frames, so that a range over them would read
    0 mm, and ``breaths.csv`` has no row for it. None where they can. ``steps``: the
    step of every frame."""
    k = int(np.count_nonzero(sel))
    if k >= MIN_FRAMES_TO_MEASURE:
        return None
    if not n:
        return (f"the run saved {'no frame' if not k else 'only 1 frame'} (it stopped "
                "before its first step), so there is no excursion to measure")
    every = (f"a frame every {int(np.median(np.diff(steps)))} steps, "
             if len(steps) > 1 else "")
    return (f"breath {n}, the last complete one, has {'no frame' if not k else 'only 1 frame'} "
            f"({every}{steps_per_breath:g} steps a breath), so there is no excursion to "
            "measure and breaths.csv has no row for it; --frame-every "
            f"{max(1, round(steps_per_breath / 40))} saves 40 frames a breath (the default)")


#: the thickening fraction in the zone of apposition that went with a stable diaphragm
#: thickness over the first week of ventilation, 15-30% (Goligher et al. 2018;
#: physiology.md section 2, a figure not checked there), and the cut-off below which it
#: reads as dysfunction, 20% (the ICM Exp 2019 VIDD review, Table 1)
THICKENING_FRACTION_BAND = (0.15, 0.30)
THICKENING_FRACTION_CUTOFF = 0.20


def thickening_fraction(thickness_mm, dome_right_mm) -> float:
    """The breath's thickening fraction at the zone of apposition, as ultrasound takes
    it: TF = (T_ei - T_ee) / T_ee, T_ee the thickness at end-expiration, the frame
    where the right dome is highest, and T_ei at end-inspiration, where it is lowest.
    Negative where the wall thins as it descends; 0 for a wall of no thickness (which
    the volume floor of the through-thickness element keeps a simulated one from)."""
    t, dome = np.asarray(thickness_mm, float), np.asarray(dome_right_mm, float)
    t_ee, t_ei = t[int(np.argmax(dome))], t[int(np.argmin(dome))]
    return float((t_ei - t_ee) / t_ee) if t_ee > 0.0 else 0.0


def patient_breathes(params: Params) -> bool:
    """Whether the patient's own muscle makes the breath (or part of it): without the
    lung model in ``physiological`` breathing, or ``assisted`` with a patient fraction
    above 0 (not in ``cmv``); with it under a muscle pressure. A passive patient's
    diaphragm does not contract, so it neither shortens nor thickens."""
    v, b = params.ventilation, params.breathing
    if v.mode != "none":
        return v.muscle_pressure > 0.0
    return b.mode == "physiological" or (b.mode == "assisted" and b.patient_fraction > 0.0)


def diaphragm_share(displaced_ml: float, tidal_ml: float) -> float:
    """The diaphragm's share of the tidal volume (displaced volume / tidal volume); NaN
    without one (under 1 mL: apnoea), which the outputs give as n/a, not 0%. Above 1
    where the dome displaced more than the lung took in, which
    :func:`ventilation_figures` notes."""
    return displaced_ml / tidal_ml if tidal_ml > 1.0 else float("nan")


def plateau_pressure(ventilation, end_inspiratory_ml: float) -> float:
    """Plateau pressure (cmH2O) of a single-compartment lung: the alveolar pressure at
    end-inspiration, PEEP + V_end-inspiration / C, with the model's volume, above the
    end-expiratory volume at PEEP. That is PEEP + VT / C only for a breath that starts
    from the PEEP volume; under auto-PEEP it is total PEEP + VT / C."""
    return ventilation.peep + end_inspiratory_ml / 1000.0 / ventilation.compliance


#: the lung-model modes in which a ventilator sets the airway pressure, and gives PEEP,
#: plateau and peak airway pressure
VENTILATOR_MODES = ("volume_control", "pressure_control", "pressure_support")

#: an expiratory flow still above this (L/s, in magnitude) at the end of a breath: the
#: lung has not emptied to its PEEP volume, so the next breath stacks on the rest.
#: Passively the flow is -V / RC, so at 0.05 L/s the lung still holds 0.05 x RC above
#: the PEEP volume (13 mL for the healthy RC of 0.25 s, 0.1 L for RC 2 s, intrinsic
#: PEEP R x 0.05: 0.1 cmH2O at R 2.5, 1 at R 20); a healthy expiration of several RC
#: ends far below it (the shipped presets under 1e-4 L/s), and a ventilator's flow
#: sensors read to about that
END_EXPIRATORY_FLOW_L_PER_S = 0.05
#: intrinsic PEEP above this (cmH2O) is noted: auto-PEEP
INTRINSIC_PEEP_CMH2O = 1.0
#: half the 0.1 cmH2O that pressures are shown to: a plateau above the peak airway
#: pressure by less reads as equal to it, and is not noted
PRESSURE_SHOWN_CMH2O = 0.05
#: the lung-protective limits: plateau 30 cmH2O (ARDSNet 2000, physiology.md section 4)
#: and driving pressure 15 cmH2O (Amato et al. 2015 NEJM 372:747, mortality rose above
#: it in ARDS; not in physiology.md)
PLATEAU_LIMIT_CMH2O = 30.0
DRIVING_LIMIT_CMH2O = 15.0


#: joules in one cmH2O x mL (98.0665 Pa x 1e-6 m^3)
CMH2O_ML_J = CMH2O_PA * 1e-6


def muscle_work_j(muscle_cmh2o, lung_volume_ml) -> float:
    """The inspiratory work of breathing over the frames given (J): the work of the
    muscle pressure on the lung while it fills, W = integral of P_mus dV over the
    intervals between frames where V rises (trapezoids), cmH2O x mL x
    :data:`CMH2O_ML_J`. A muscle pressure still held while the lung empties (the
    muscles braking the exhalation) does not count against it, as in the Campbell
    diagram's inspiratory work. Its window is thus wherever the lung fills, which is
    the inspiration, whatever its timing."""
    p, v = np.asarray(muscle_cmh2o, float), np.asarray(lung_volume_ml, float)
    dv = np.diff(v)
    return float(np.sum(np.where(dv > 0.0, 0.5 * (p[1:] + p[:-1]) * dv, 0.0))) * CMH2O_ML_J


def inspiratory_pressure_time(muscle_cmh2o, time_s, phase, inspiratory_fraction: float) -> float:
    """Integral of P_mus dt (cmH2O s) over the inspiratory part of the frames given:
    where the breath phase is below ``inspiratory_fraction`` (the end of neural
    inspiration, :func:`~taichi_diaphragm.drivers.peak_phase`). Trapezoids, each
    interval between frames cut where its phase (taken linear in it) leaves [0, ti):
    the part of the breath after it, where P_mus relaxes, does not count."""
    p, t = np.asarray(muscle_cmh2o, float), np.asarray(time_s, float)
    ph, ti = np.asarray(phase, float), inspiratory_fraction
    total = 0.0
    for k in range(len(t) - 1):
        a, b = ph[k], ph[k + 1]
        if b < a:
            b += 1.0                      # crosses into the next breath: [a, 1) + [1, b)
        span = b - a
        if span <= 0.0 or t[k + 1] <= t[k]:
            continue
        for lo, hi in ((max(a, 0.0), min(b, ti)), (max(a, 1.0), min(b, 1.0 + ti))):
            if hi > lo:
                f0, f1 = (lo - a) / span, (hi - a) / span
                p0, p1 = (p[k] + f * (p[k + 1] - p[k]) for f in (f0, f1))
                total += 0.5 * (p0 + p1) * (f1 - f0) * (t[k + 1] - t[k])
    return total


def muscle_effort(muscle_cmh2o, lung_volume_ml, time_s, period_s: float, *,
                  tidal_ml: float | None = None, pressure_time: float | None = None,
                  peak: float | None = None, phase=None,
                  inspiratory_fraction: float | None = None) -> dict:
    """The patient's inspiratory effort over one breath's frames, as the ICU literature
    measures it: the peak muscle pressure (cmH2O), the inspiratory work of breathing
    (:func:`muscle_work_j`, over the intervals where the lung fills) per breath (J),
    per litre of tidal volume (J/L; 0 without one) and per minute (J/min), and the
    pressure-time product, integral of P_mus dt over the inspiratory (neural) time per
    minute (cmH2O s/min), as Sassoon and Collett define it: the muscle pressure's
    relaxation after inspiration does not count. All are 0 for a passive patient.

    ``tidal_ml``: the breath's tidal volume (mL; default the frames' volume range);
    ``peak``: its peak muscle pressure (cmH2O), taken every step by the simulation;
    default the frames' highest, which can fall between them;
    ``pressure_time``: the breath's inspiratory integral of P_mus dt (cmH2O s), taken
    every step by the simulation; else :func:`inspiratory_pressure_time` of the frames
    given their ``phase`` and ``inspiratory_fraction``, or without them the integral
    over every frame given."""
    p, t = np.asarray(muscle_cmh2o, float), np.asarray(time_s, float)
    work = muscle_work_j(p, lung_volume_ml)
    vt_l = (float(np.ptp(lung_volume_ml)) if tidal_ml is None else tidal_ml) / 1000.0
    if pressure_time is None:
        pressure_time = (inspiratory_pressure_time(p, t, phase, inspiratory_fraction)
                         if phase is not None else
                         float(np.sum(0.5 * (p[1:] + p[:-1]) * np.diff(t))))
    per_min = 60.0 / period_s
    return {"peak_muscle_pressure": float(p.max()) if peak is None else peak,
            "muscle_work_J": work,
            "muscle_work_J_per_L": work / vt_l if vt_l > 1e-3 else 0.0,
            "muscle_work_J_per_min": work * per_min,
            "pressure_time_product_per_min": pressure_time * per_min}


def _columns(frames, keys) -> dict[str, np.ndarray]:
    """The series ``keys`` (those there) of ``frames``: a mapping of name to series, or
    a list of rows (dicts)."""
    if isinstance(frames, dict):
        return {k: np.asarray(frames[k], float) for k in keys if k in frames}
    if not frames:
        return {}
    return {k: np.array([r[k] for r in frames], float) for k in keys if k in frames[0]}


def lung_breath(frames, sel, period_s: float, inspiratory_fraction: float | None = None
                ) -> dict:
    """The lung model's figures of the breath whose frames are ``sel`` (a mask over the
    frames ``frames``, every frame of the run: a mapping of metric name to series, or
    the rows): ``volume_max_mL`` (the end-inspiratory volume) and ``volume_min_mL``
    (mL above the end-expiratory volume at PEEP), ``peak_airway_cmH2O``, and where
    known ``peak_muscle_cmH2O``, ``pressure_time_cmH2O_s`` (P_mus dt over its inspiratory time),
    ``start_volume_mL`` (the volume it starts from: the end of the expiration before it)
    and its own end's ``end_expiratory_volume_mL`` and ``end_expiratory_flow_L_per_s``;
    ``exact``: whether they come from the figures the simulation took every step
    (:data:`~taichi_diaphragm.metrics.LUNG_BREATH_METRICS`, read from the first frame at
    or after the breath's end, which holds them), not from the frames alone.

    Without those columns (a run written before them) or a frame at the end of the
    breath (a run shorter than a breath), the figures are the frames' extremes, which
    miss the peaks between frames; the pressure-time from the frames'
    :func:`inspiratory_pressure_time` (given ``inspiratory_fraction``); the start and
    the end-expiratory state from the breath's first and last frames where they are at
    its start and end. A breath's start is where the one before it ended, which any of
    its frames holds (the rest state's 0 for the first breath: a run starts at rest)."""
    keys = ("time_s", "phase", "lung_volume_mL", "flow_L_per_s", "airway_pressure_cmH2O",
            "muscle_pressure_cmH2O", *LUNG_BREATH_METRICS)
    m = _columns(frames, keys)
    sel = np.asarray(sel, bool)
    t, idx = m["time_s"], np.flatnonzero(sel)
    k = int((t[idx[0]] + 1e-9) // period_s)
    end = (k + 1) * period_s
    # the step that ends the breath wraps the phase within 1e-9 of it (advance_phase)
    tol = 2e-9 * period_s + 1e-9
    after = np.flatnonzero((t >= end - tol) & (t < end + period_s - tol))
    within = idx[t[idx] < end - tol]
    needed = [c for c in LUNG_BREATH_METRICS if c not in LATER_LUNG_BREATH_METRICS]
    if all(c in m for c in needed) and len(after) and len(within):
        j = after[0]
        out = {"start_volume_mL": float(m["end_expiratory_lung_volume_mL"][within[0]]),
               "volume_max_mL": float(m["last_breath_lung_volume_max_mL"][j]),
               "volume_min_mL": float(m["last_breath_lung_volume_min_mL"][j]),
               "peak_airway_cmH2O": float(m["last_breath_airway_pressure_max_cmH2O"][j]),
               "pressure_time_cmH2O_s": float(
                   m["last_breath_inspiratory_pmus_time_cmH2O_s"][j]),
               "end_expiratory_volume_mL": float(m["end_expiratory_lung_volume_mL"][j]),
               "end_expiratory_flow_L_per_s": float(m["end_expiratory_flow_L_per_s"][j]),
               "exact": True}
        if "last_breath_muscle_pressure_max_cmH2O" in m:   # else the frames' peak
            out["peak_muscle_cmH2O"] = float(m["last_breath_muscle_pressure_max_cmH2O"][j])
        return out
    v = m["lung_volume_mL"][sel]
    out = {"volume_max_mL": float(v.max()), "volume_min_mL": float(v.min()),
           "peak_airway_cmH2O": float(m["airway_pressure_cmH2O"][sel].max()),
           "exact": False}
    if abs(t[idx[0]] - k * period_s) <= tol:
        out["start_volume_mL"] = float(m["lung_volume_mL"][idx[0]])
    if inspiratory_fraction is not None and "phase" in m and "muscle_pressure_cmH2O" in m:
        out["pressure_time_cmH2O_s"] = inspiratory_pressure_time(
            m["muscle_pressure_cmH2O"][sel], t[sel], m["phase"][sel], inspiratory_fraction)
    if t[idx[-1]] >= end - tol and "flow_L_per_s" in m:
        out["end_expiratory_volume_mL"] = float(m["lung_volume_mL"][idx[-1]])
        out["end_expiratory_flow_L_per_s"] = float(m["flow_L_per_s"][idx[-1]])
    return out


def ventilation_figures(ventilation, lung_volume_ml, displaced_ml, airway_cmh2o,
                        muscle_cmh2o=None, time_s=None, period_s: float = 0.0, *,
                        frames=None, sel=None, breathing=None) -> dict:
    """What a clinician reads off the lung model over one breath (the series given,
    its frames): tidal volume (mL, and mL/kg of predicted body weight ``pbw_kg``) and
    the diaphragm's share of it; PEEP (``peep_cmH2O``: with a ventilator,
    :data:`VENTILATOR_MODES`, with CPAP its level, and in spontaneous breathing where it
    is set above 0); with a ventilator also the plateau (PEEP + end-inspiratory volume
    / C: :func:`plateau_pressure`), the peak airway pressure and, where the volume the
    breath starts from is known, the intrinsic PEEP (that volume above the PEEP volume /
    C: the alveolar pressure left at the end of the expiration before the breath,
    auto-PEEP, what an end-expiratory hold reads just before it), the total PEEP (PEEP +
    intrinsic) and the driving pressure (plateau - total PEEP, the breath's inspired
    volume / C); where not known, plateau - PEEP. Given the muscle pressure
    ``muscle_cmh2o``, the frames' ``time_s`` and the breath's ``period_s``, also the
    patient's effort (:func:`muscle_effort`).

    ``frames`` (every frame of the run: a mapping of metric name to series, or the
    rows), ``sel`` (the mask of this breath's frames in it) and ``breathing`` (its
    :class:`~taichi_diaphragm.config.BreathingParams`) give the figures
    :func:`lung_breath` takes from the simulation's every step, exact whatever the frame
    interval; without them, or for a run shorter than a breath, they are the extremes
    of the frames given, and the pressure-time product is over all of them;
    ``every_step`` says which.

    ``notes``: what makes a figure read oddly or needs a clinician's eye: a plateau above
    the peak (the patient's effort added volume; by more than
    :data:`PRESSURE_SHOWN_CMH2O`); a breath that has not settled (at its own end the
    expiratory flow not back near zero, :data:`END_EXPIRATORY_FLOW_L_PER_S`, or the
    volume left above :data:`INTRINSIC_PEEP_CMH2O` x C: the next breath's intrinsic
    PEEP); a diaphragm share above 100%; a plateau or driving pressure above the
    lung-protective limits (:data:`PLATEAU_LIMIT_CMH2O`, :data:`DRIVING_LIMIT_CMH2O`)."""
    if frames is not None:
        ti = (None if breathing is None else
              peak_phase(breathing.waveform, breathing.ie_ratio))
        lung = lung_breath(frames, sel, breathing.period if breathing else period_s, ti)
    else:
        v = np.asarray(lung_volume_ml, float)
        lung = {"volume_max_mL": float(v.max()), "volume_min_mL": float(v.min()),
                "peak_airway_cmH2O": float(np.max(airway_cmh2o)), "exact": False}
    vt = lung["volume_max_mL"] - lung["volume_min_mL"]
    pbw = predicted_body_weight(ventilation.height, ventilation.sex)
    displaced = float(np.ptp(displaced_ml))
    out = {"tidal_volume_mL": vt, "pbw_kg": pbw, "tidal_volume_mL_per_kg": vt / pbw,
           "diaphragm_share": diaphragm_share(displaced, vt),
           "every_step": bool(lung["exact"])}
    if muscle_cmh2o is not None:
        out.update(muscle_effort(muscle_cmh2o, lung_volume_ml, time_s, period_s,
                                 tidal_ml=vt, pressure_time=lung.get("pressure_time_cmH2O_s"),
                                 peak=lung.get("peak_muscle_cmH2O")))
    ventilator = ventilation.mode in VENTILATOR_MODES
    if ventilator or ventilation.mode == "cpap" or ventilation.peep > 0.0:
        out["peep_cmH2O"] = ventilation.peep
    notes = out["notes"] = []
    if ventilation.mode == "pressure_support" and ventilation.muscle_pressure <= 0.0:
        notes.append(
            "pressure support is triggered by the patient's effort, and with "
            "ventilation.muscle_pressure 0 there is none: no breath was given (apnoea). "
            "For a passive patient use volume_control or pressure_control")
    def intrinsic_peep(volume_ml):
        """The alveolar pressure above PEEP that ``volume_ml`` left in the lung holds."""
        return None if volume_ml is None else max(0.0, volume_ml / 1e3 / ventilation.compliance)

    intrinsic = intrinsic_peep(lung.get("start_volume_mL"))
    ee_volume = lung.get("end_expiratory_volume_mL")
    if ventilator:
        out["plateau_cmH2O"] = plateau_pressure(ventilation, lung["volume_max_mL"])
        total = ventilation.peep + (intrinsic or 0.0)
        if intrinsic is not None:
            out["intrinsic_peep_cmH2O"], out["total_peep_cmH2O"] = intrinsic, total
        out["driving_pressure_cmH2O"] = out["plateau_cmH2O"] - total
        out["peak_airway_cmH2O"] = lung["peak_airway_cmH2O"]
        if out["plateau_cmH2O"] > out["peak_airway_cmH2O"] + PRESSURE_SHOWN_CMH2O:
            # Paw + Pmus = PEEP + V/C + R V': with the patient's muscles pulling, the
            # lung fills past what the airway pressure alone holds it at
            notes.append(
                f"the plateau ({out['plateau_cmH2O']:.1f} cmH2O, PEEP + end-inspiratory "
                "volume / C: what an end-inspiratory hold reads once the muscles relax) is "
                f"above the peak airway pressure ({out['peak_airway_cmH2O']:.1f}): the "
                "patient's own effort inflated the lung beyond what the ventilator's "
                "pressure gives")
        if out["plateau_cmH2O"] > PLATEAU_LIMIT_CMH2O:
            notes.append(
                f"plateau {out['plateau_cmH2O']:.1f} cmH2O, above the lung-protective limit "
                f"of {PLATEAU_LIMIT_CMH2O:g} (ARDSNet 2000, physiology.md section 4): lower "
                "the tidal volume or the inspiratory pressure")
        if out["driving_pressure_cmH2O"] > DRIVING_LIMIT_CMH2O:
            notes.append(
                f"driving pressure {out['driving_pressure_cmH2O']:.1f} cmH2O, above "
                f"{DRIVING_LIMIT_CMH2O:g}, beyond which mortality rose in ARDS (Amato et "
                "al. 2015, NEJM 372:747; not in physiology.md): the tidal volume is large "
                "for this compliance")
    flow = lung.get("end_expiratory_flow_L_per_s")
    left = intrinsic_peep(ee_volume)
    if flow is not None and (abs(flow) > END_EXPIRATORY_FLOW_L_PER_S
                             or left > INTRINSIC_PEEP_CMH2O):
        rc = ventilation.resistance * ventilation.compliance
        notes.append(
            f"the breath has not settled: at the end of its expiration the flow is still "
            f"{flow:.2f} L/s and the lung holds {ee_volume:.0f} mL above its PEEP volume "
            f"(an intrinsic PEEP of {left:.1f} cmH2O, auto-PEEP, for the next breath), so "
            f"the next breath stacks on it; the lung's time constant RC is {rc:.2f} s. "
            "Give the expiration more time (a longer breathing.period, or a higher "
            "breathing.ie_ratio, the expiration over the inspiration) or lower "
            "ventilation.resistance")
    if out["diaphragm_share"] > 1.0:
        notes.append(
            f"the diaphragm displaced {displaced:.0f} mL, more than the lung took in "
            f"({vt:.0f} mL; a share of {out['diaphragm_share']:.0%}), which a real chest "
            "cannot do: in the lung-model modes the wall is loaded by the muscle pressure, "
            "not by the lung volume, so the dome moves as the muscle pulls whatever a "
            "stiff or obstructed lung takes in (README, Known limits)")
    return out


def per_breath(rows: list[dict], period: float) -> list[dict]:
    """One row per complete breath: the range (max - min) of each BREATH_COLUMNS series
    and of each regional displacement over the frames of that breath, the peak of each
    PEAK_COLUMNS series (strain per tissue, pressures), the zone of apposition's
    :func:`thickening_fraction` where the frames have its thickness, and with the lung model the
    diaphragm's share of the tidal volume (displaced volume / lung volume range) and the
    muscles' work on the lung (:func:`muscle_work_j`): the columns of
    :func:`breath_columns`. With the simulation's every-step figures
    (:data:`~taichi_diaphragm.metrics.LUNG_BREATH_METRICS`) the lung volume's range and
    the peak airway pressure are theirs (:func:`lung_breath`), exact whatever the frame
    interval, not the frames'."""
    if not rows:
        return []
    t = np.array([r["time_s"] for r in rows])
    keys = range_keys(rows[0])
    exact = all(k in rows[0] for k in LUNG_BREATH_METRICS)
    lung_frames = _columns(rows, ("time_s", "lung_volume_mL", "airway_pressure_cmH2O",
                                  *LUNG_BREATH_METRICS)) if exact else None
    out = []
    for k in range(complete_breaths(t, period)):
        sel = breath_frames(t, k, period)
        if sel.sum() < MIN_FRAMES_TO_MEASURE:
            continue
        row = {"breath": k + 1, "start_s": k * period}
        for key in keys:
            v = np.array([r[key] for r, s in zip(rows, sel) if s])
            row[f"{key}_range"] = float(v.max() - v.min())
        for key in PEAK_COLUMNS:
            if key in rows[0]:
                row[f"{key}_peak"] = float(max(r[key] for r, s in zip(rows, sel) if s))
        if "zoa_thickness_mm" in rows[0]:
            row["zoa_thickening_fraction"] = thickening_fraction(
                *([r[key] for r, s in zip(rows, sel) if s]
                  for key in ("zoa_thickness_mm", "dome_right_dz_mm")))
        if exact:
            lung = lung_breath(lung_frames, sel, period)
            row["lung_volume_mL_range"] = lung["volume_max_mL"] - lung["volume_min_mL"]
            row["airway_pressure_cmH2O_peak"] = lung["peak_airway_cmH2O"]
        if "lung_volume_mL_range" in row:
            row["diaphragm_share_of_tidal_volume"] = diaphragm_share(
                row["displaced_volume_mL_range"], row["lung_volume_mL_range"])
            row["muscle_work_J"] = muscle_work_j(
                *([r[key] for r, s in zip(rows, sel) if s]
                  for key in ("muscle_pressure_cmH2O", "lung_volume_mL")))
        out.append(row)
    return out


def write_breaths(rows: list[dict], period: float, path: Path, metric_keys) -> Path:
    """``breaths.csv``: :func:`per_breath` of ``rows``, frames with the metrics
    ``metric_keys``, written atomically; a run without a complete breath gets the
    header row alone."""
    table = per_breath(rows, period)
    with atomic_write(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=breath_columns(metric_keys))
        w.writeheader()
        w.writerows(table)
    return path


def summarise(rows: list[dict], params: Params, sim) -> dict:
    """Dome excursion per side, displaced volume and peak descents over the last
    complete breath, the frames that ``breaths.csv`` gives it (:func:`breath_frames`;
    ``breath`` = its number), or over the whole run when it is shorter than a breath
    (``breath`` = 0); the breath force as a pressure, and the loaded area; where the
    frames have it and the run has a complete breath, the zone of apposition's
    end-expiratory thickness and :func:`thickening_fraction`;
    ``notes``: :func:`breath_notes`; with the lung model, ``ventilation``:
    :func:`ventilation_figures` over the same frames, whose notes join ``notes``.
    Where that breath has too few frames to measure (:func:`unmeasured`, the breath
    that ``breaths.csv`` leaves out), no figures: ``unmeasured`` says why."""
    if not rows:
        return {}
    t = np.array([r["time_s"] for r in rows])
    steps = np.array([r["step"] for r in rows])
    n, sel = last_breath(t, params.breathing.period)
    why = unmeasured(steps, n, sel, params.steps_per_breath)
    if why:   # no figures, rather than ranges of 0 over one frame (or a traceback)
        return {"breath": n, "time_s": float(t[-1]), "unmeasured": why,
                "equivalent_pressure_cmH2O": sim.equivalent_pressure_cmH2O,
                "loaded_area_cm2": sim.model.loaded_area_mm2 / 100.0, "notes": []}
    right = np.array([r["dome_right_dz_mm"] for r in rows])[sel]
    left = np.array([r["dome_left_dz_mm"] for r in rows])[sel]
    volume = np.array([r["displaced_volume_mL"] for r in rows])[sel]
    out = {"breath": n, "time_s": float(t[-1]),
           "dome_excursion_right_mm": excursion(right),
           "displaced_volume_mL": excursion(volume),
           "dome_excursion_left_mm": excursion(left),
           "peak_descent_right_mm": float(-right.min()), "peak_descent_left_mm": float(-left.min()),
           "equivalent_pressure_cmH2O": sim.equivalent_pressure_cmH2O,
           "loaded_area_cm2": sim.model.loaded_area_mm2 / 100.0,
           "notes": breath_notes(steps, n, params)}
    if "zoa_thickness_mm" in rows[0] and n:   # a fraction of a breath, not of a run
        thickness = np.array([r["zoa_thickness_mm"] for r in rows])[sel]
        out["zoa_thickness_mm"] = float(thickness[int(np.argmax(right))])
        out["zoa_thickening_fraction"] = thickening_fraction(thickness, right)
    if params.ventilation.mode != "none":
        def series(key):
            return np.array([r[key] for r in rows])[sel]
        out["ventilation"] = ventilation_figures(
            params.ventilation, series("lung_volume_mL"), volume,
            series("airway_pressure_cmH2O"), series("muscle_pressure_cmH2O"),
            t[sel], params.breathing.period, frames=rows, sel=sel,
            breathing=params.breathing)
        out["notes"] += out["ventilation"]["notes"]
    return out
