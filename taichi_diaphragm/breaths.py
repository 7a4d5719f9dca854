"""A run's metrics breath by breath: the ranges and peaks of ``breaths.csv``
(:func:`per_breath`) and the closing summary of ``run`` (:func:`summarise`), over the
same frames of each breath (:func:`breath_frames`). NumPy only."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .atomic import atomic_write
from .config import Params
from .drivers import CMH2O_PA
from .lung import predicted_body_weight
from .metrics import excursion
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
    return (f"{plural(round(per_breath), 'frame')} a breath: the excursion and volumes are "
            "ranges over "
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


def diaphragm_share(displaced_ml: float, tidal_ml: float) -> float:
    """The diaphragm's share of the tidal volume (displaced volume / lung volume range);
    0 without one (no lung model, or under 1 mL)."""
    return displaced_ml / tidal_ml if tidal_ml > 1.0 else 0.0


def plateau_pressure(ventilation, tidal_ml: float) -> float:
    """Plateau pressure (cmH2O) of a single-compartment lung: the alveolar pressure at
    end-inspiration, PEEP + VT / C."""
    return ventilation.peep + tidal_ml / 1000.0 / ventilation.compliance


#: the lung-model modes in which a ventilator sets the airway pressure, and gives PEEP,
#: plateau and peak airway pressure
VENTILATOR_MODES = ("volume_control", "pressure_control", "pressure_support")


#: joules in one cmH2O x mL (98.0665 Pa x 1e-6 m^3)
CMH2O_ML_J = CMH2O_PA * 1e-6


def muscle_work_j(muscle_cmh2o, lung_volume_ml) -> float:
    """The inspiratory work of breathing over the frames given (J): the work of the
    muscle pressure on the lung while it fills, W = integral of P_mus dV over the
    intervals between frames where V rises (trapezoids), cmH2O x mL x
    :data:`CMH2O_ML_J`. A muscle pressure still held while the lung empties (the
    muscles braking the exhalation) does not count against it, as in the Campbell
    diagram's inspiratory work."""
    p, v = np.asarray(muscle_cmh2o, float), np.asarray(lung_volume_ml, float)
    dv = np.diff(v)
    return float(np.sum(np.where(dv > 0.0, 0.5 * (p[1:] + p[:-1]) * dv, 0.0))) * CMH2O_ML_J


def muscle_effort(muscle_cmh2o, lung_volume_ml, time_s, period_s: float) -> dict:
    """The patient's inspiratory effort over one breath's frames, as the ICU literature
    measures it: the peak muscle pressure (cmH2O), the inspiratory work of breathing
    (:func:`muscle_work_j`) per breath (J), per litre of tidal volume (J/L; 0 without
    one) and per minute (J/min), and the pressure-time product, integral of P_mus dt
    per minute (cmH2O s/min). All are 0 for a passive patient."""
    p, t = np.asarray(muscle_cmh2o, float), np.asarray(time_s, float)
    work = muscle_work_j(p, lung_volume_ml)
    vt_l = float(np.ptp(lung_volume_ml)) / 1000.0
    per_min = 60.0 / period_s
    return {"peak_muscle_pressure": float(p.max()), "muscle_work_J": work,
            "muscle_work_J_per_L": work / vt_l if vt_l > 1e-3 else 0.0,
            "muscle_work_J_per_min": work * per_min,
            "pressure_time_product_per_min": float(
                np.sum(0.5 * (p[1:] + p[:-1]) * np.diff(t))) * per_min}


def ventilation_figures(ventilation, lung_volume_ml, displaced_ml, airway_cmh2o,
                        muscle_cmh2o=None, time_s=None, period_s: float = 0.0) -> dict:
    """What a clinician reads off the lung model over one breath's frames (the series
    given): tidal volume (mL, and mL/kg of predicted body weight ``pbw_kg``) and the
    diaphragm's share of it; with a ventilator (:data:`VENTILATOR_MODES`) PEEP, plateau,
    driving pressure (plateau - PEEP) and peak airway pressure (cmH2O), with CPAP its
    pressure as ``peep_cmH2O``; a patient breathing on their own has none of these.
    Given the muscle pressure ``muscle_cmh2o``, the frames' ``time_s`` and the breath's
    ``period_s``, also the patient's effort (:func:`muscle_effort`). ``notes``: what
    makes a figure read oddly (a plateau above the peak, where the patient's effort
    added volume)."""
    vt = float(np.ptp(lung_volume_ml))
    pbw = predicted_body_weight(ventilation.height, ventilation.sex)
    out = {"tidal_volume_mL": vt, "pbw_kg": pbw, "tidal_volume_mL_per_kg": vt / pbw,
           "diaphragm_share": diaphragm_share(float(np.ptp(displaced_ml)), vt)}
    if muscle_cmh2o is not None:
        out.update(muscle_effort(muscle_cmh2o, lung_volume_ml, time_s, period_s))
    if ventilation.mode in VENTILATOR_MODES or ventilation.mode == "cpap":
        out["peep_cmH2O"] = ventilation.peep
    out["notes"] = []
    if ventilation.mode == "pressure_support" and ventilation.muscle_pressure <= 0.0:
        out["notes"].append(
            "pressure support is triggered by the patient's effort, and with "
            "ventilation.muscle_pressure 0 there is none: no breath was given (apnoea). "
            "For a passive patient use volume_control or pressure_control")
    if ventilation.mode in VENTILATOR_MODES:
        out["plateau_cmH2O"] = plateau_pressure(ventilation, vt)
        out["driving_pressure_cmH2O"] = out["plateau_cmH2O"] - ventilation.peep
        out["peak_airway_cmH2O"] = float(np.max(airway_cmh2o))
        if out["plateau_cmH2O"] > out["peak_airway_cmH2O"]:
            # Paw + Pmus = PEEP + V/C + R V': with the patient's muscles pulling, the
            # lung fills past what the airway pressure alone holds it at
            out["notes"].append(
                f"the plateau ({out['plateau_cmH2O']:.1f} cmH2O, PEEP + VT/C: what an "
                "end-inspiratory hold reads once the muscles relax) is above the peak "
                f"airway pressure ({out['peak_airway_cmH2O']:.1f}): the patient's own "
                "effort inflated the lung beyond what the ventilator's pressure gives")
    return out


def per_breath(rows: list[dict], period: float) -> list[dict]:
    """One row per complete breath: the range (max - min) of each BREATH_COLUMNS series
    and of each regional displacement over the frames of that breath, the peak of each
    PEAK_COLUMNS series (strain per tissue, pressures), and with the lung model the
    diaphragm's share of the tidal volume (displaced volume / lung volume range) and the
    muscles' work on the lung (:func:`muscle_work_j`): the columns of
    :func:`breath_columns`."""
    if not rows:
        return []
    t = np.array([r["time_s"] for r in rows])
    keys = range_keys(rows[0])
    out = []
    for k in range(complete_breaths(t, period)):
        sel = breath_frames(t, k, period)
        if sel.sum() < 2:
            continue
        row = {"breath": k + 1, "start_s": k * period}
        for key in keys:
            v = np.array([r[key] for r, s in zip(rows, sel) if s])
            row[f"{key}_range"] = float(v.max() - v.min())
        for key in PEAK_COLUMNS:
            if key in rows[0]:
                row[f"{key}_peak"] = float(max(r[key] for r, s in zip(rows, sel) if s))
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
    (``breath`` = 0); the breath force as a pressure, and the loaded area;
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
    if params.ventilation.mode != "none":
        def series(key):
            return np.array([r[key] for r in rows])[sel]
        out["ventilation"] = ventilation_figures(
            params.ventilation, series("lung_volume_mL"), volume,
            series("airway_pressure_cmH2O"), series("muscle_pressure_cmH2O"),
            t[sel], params.breathing.period)
        out["notes"] += out["ventilation"]["notes"]
    return out
