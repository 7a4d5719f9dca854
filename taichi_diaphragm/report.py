"""`taichi-diaphragm report RUN_DIR`: plots and a markdown summary of a finished run.

Reads what `run` wrote (metrics.csv, breaths.csv, positions.npz, params.yaml,
status.yaml) and writes into RUN_DIR/report/: time series of dome excursion, displaced
volume, pressure and regional displacement, a map of the breath's displacement on the
mesh (peak inspiration against end-expiration), and report.md, which opens with the
run's status where the run did not complete. Needs matplotlib only (no Vulkan).
"""
from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from .atomic import atomic_write, check_output_dir
from .breaths import (VENTILATOR_MODES, breath_notes, last_breath, thickening_fraction,
                      unmeasured, ventilation_figures)
from .config import PresetError, differences, list_presets, load_preset
from .metrics import LUNG_TRACE_COLUMNS, REGIONAL, metric_names
from .plots import names_as_text, plot_ventilator, pyplot, save_figure
from .runner import PARTIAL_POSITIONS, STATUS_FILE, read_status, still_running
from .text import figure, plural


class ReportError(ValueError):
    """The folder is not a complete run; the message says what is missing."""


def status_note(status: dict | None, detail: bool = True) -> str | None:
    """One line on a run that did not complete, from its ``status.yaml``
    (:func:`~taichi_diaphragm.runner.read_status`), with its message where ``detail``;
    None for a complete run, or one without the file (written before it existed)."""
    if not status or status.get("status") == "complete":
        return None
    state = status.get("status", "unknown")
    if state == "running" and still_running(status):
        return (f"the run is still going (process {status.get('pid', '?')} on "
                f"{status.get('host', '?')}, started {status.get('started', '?')}): "
                "what it has written so far")
    if state == "running":
        return (f"the run did not finish: {STATUS_FILE} still says 'running' (started "
                f"{status.get('started', '?')}), and its process {status.get('pid', '?')} "
                "is gone: it was killed, or its disk filled up, which leaves the file "
                "unwritten too (run then said so)")
    said = f": {status['message']}" if status.get("message") and detail else ""
    return (f"the run did not complete ({state}{said}); it stopped after "
            f"{status.get('steps', '?')} steps and {status.get('frames', '?')} frames")


def ventilator_settings(v) -> str:
    """The settings that drive the lung model in ventilation mode ``v.mode`` (not
    "none"): "Pmus 7 cmH2O", "VT 6 mL/kg PBW, square flow, PEEP 5 cmH2O", ..."""
    return {"spontaneous": f"Pmus {v.muscle_pressure:g} cmH2O",
            "cpap": f"Pmus {v.muscle_pressure:g} cmH2O, CPAP {v.peep:g} cmH2O",
            "volume_control": f"VT {v.tidal_volume_ml_per_kg:g} mL/kg PBW, "
                              f"{v.flow_waveform} flow, PEEP {v.peep:g} cmH2O",
            "pressure_control": f"Pinsp {v.inspiratory_pressure:g} cmH2O above PEEP "
                                f"{v.peep:g}",
            "pressure_support": f"support {v.support_pressure:g} cmH2O above PEEP "
                                f"{v.peep:g}, Pmus {v.muscle_pressure:g}"}[v.mode]


def drive_mode(params) -> str:
    """The mode that drives the run, as ``taichi-diaphragm presets`` lists it: the
    breathing mode ("physiological", "cmv", "assisted") when the breath force drives
    it, or "lung/<ventilation mode>" under the lung model, which ignores the breathing
    mode."""
    v = params.ventilation
    return params.breathing.mode if v.mode == "none" else f"lung/{v.mode}"


def drive_line(params) -> str:
    """What drove the run, in its own terms: the lung model's settings, or the force."""
    v, b = params.ventilation, params.breathing
    if v.mode == "none":
        return f"mode {b.mode}, breath force {b.breath_force:g} N"
    return (f"ventilation {v.mode} ({ventilator_settings(v)}; C {v.compliance:g} "
            f"L/cmH2O, R {v.resistance:g} cmH2O s/L)")


def run_status(status: dict | None) -> str:
    """The run's status in one phrase, from its ``status.yaml``."""
    if not status:
        return f"unknown (no readable {STATUS_FILE})"
    wall = status.get("wall_s")
    def count(key, noun):
        n = status.get(key)
        return plural(n, noun) if isinstance(n, int) else f"? {noun}s"

    return (f"{status.get('status', 'unknown')}, {count('steps', 'step')}, "
            f"{count('frames', 'frame')}"
            + (f", {float(wall):.1f} s wall time" if isinstance(wall, (int, float)) else "")
            # a run killed outright: how far it had got at its last update
            + (f" at its last update ({status['updated']})"
               if status.get("status") == "running" and status.get("updated") else ""))


def clinical_figures(params, m: dict[str, np.ndarray], sel: np.ndarray) -> dict | None:
    """:func:`~taichi_diaphragm.breaths.ventilation_figures` over the frames ``sel`` of
    the series ``m``; None without the lung model."""
    if params.ventilation.mode == "none":
        return None
    return ventilation_figures(params.ventilation, m["lung_volume_mL"][sel],
                               m["displaced_volume_mL"][sel], m["airway_pressure_cmH2O"][sel],
                               m["muscle_pressure_cmH2O"][sel], m["time_s"][sel],
                               params.breathing.period, frames=m, sel=sel,
                               breathing=params.breathing)


def clinical_rows(params, f: dict | None) -> list[tuple[str, str]]:
    """(label, value) rows of the figures ``f`` (:func:`clinical_figures`); none
    without the lung model."""
    if f is None:
        return []
    rows = [("tidal volume", f"{f['tidal_volume_mL']:.0f} mL ({f['tidal_volume_mL_per_kg']:.1f} "
                             f"mL/kg PBW, {f['pbw_kg']:.1f} kg)"),
            ("diaphragm share of VT", figure(f["diaphragm_share"], ".0%"))]
    pressures = (("PEEP" if params.ventilation.mode != "cpap" else "CPAP", "peep_cmH2O", "g"),
                 ("intrinsic PEEP (before the breath: start volume / C)",
                  "intrinsic_peep_cmH2O", ".1f"),
                 ("total PEEP", "total_peep_cmH2O", ".1f"),
                 ("plateau pressure (PEEP + end-inspiratory volume / C)", "plateau_cmH2O",
                  ".1f"),
                 ("driving pressure (plateau - total PEEP)", "driving_pressure_cmH2O", ".1f"),
                 ("peak airway pressure", "peak_airway_cmH2O", ".1f"))
    rows += [(label, f"{f[key]:{fmt}} cmH2O") for label, key, fmt in pressures if key in f]
    return rows + effort_rows(f, params.ventilation.mode)


def no_effort(mode: str) -> str:
    """What a patient without muscle pressure means in the ventilation mode ``mode``: a
    passive patient whom the ventilator breathes for (volume and pressure control), or
    apnoea where a breath needs the patient's effort (pressure support, which it
    triggers) or there is no ventilator at all (spontaneous, CPAP)."""
    if mode == "pressure_support":
        return ("no muscle pressure, so nothing triggers pressure support: no breath "
                "was given (apnoea)")
    if mode in VENTILATOR_MODES:
        return "no muscle pressure: a passive patient, the ventilator does all the work"
    return ("no muscle pressure and no ventilator breath"
            + (" (CPAP holds the airway pressure, it gives no breath)" if mode == "cpap"
               else "") + ": no breath at all (apnoea)")


def effort_rows(f: dict, mode: str) -> list[tuple[str, str]]:
    """(label, value) rows of the patient's effort in the figures ``f``
    (:func:`~taichi_diaphragm.breaths.muscle_effort`) in ventilation mode ``mode``; none
    where they were not computed."""
    if "muscle_work_J" not in f:
        return []
    if f["peak_muscle_pressure"] <= 0.0:
        return [("patient effort", f"none: {no_effort(mode)}")]
    return [("peak muscle pressure", f"{f['peak_muscle_pressure']:.1f} cmH2O"),
            ("inspiratory work of breathing (Pmus dV while the lung fills)",
             f"{f['muscle_work_J']:.3f} J a breath, {f['muscle_work_J_per_L']:.2f} J/L, "
             f"{f['muscle_work_J_per_min']:.1f} J/min"),
            ("pressure-time product of Pmus", f"{f['pressure_time_product_per_min']:.0f} "
                                               "cmH2O s/min")]


def changed_from_preset(params) -> list[str]:
    """A report line for the parameters of a run that differ from the shipped preset
    of its name (``run --set``, or an edited copy of the file), with the preset's
    values; none when they are the same or no preset has that name."""
    if params.name not in list_presets():
        return []
    changed = differences(params, load_preset(params.name))
    if not changed:
        return []
    return [f"- changed from the preset `{params.name}`: "
            + ", ".join(f"{key} {new} (preset {old})" for key, new, old in changed)]


#: what rerunning a run whose file is damaged takes
RERUN = "rerun the run ('taichi-diaphragm run --overwrite --out DIR')"


def _unreadable(path: Path, exc: OSError) -> ReportError:
    """The refusal of a run's file that is there but cannot be read (its permissions)."""
    return ReportError(f"{path}: cannot be read ({exc.strerror or exc}): give this user "
                       "read access to the run's files, or report on a copy that can be "
                       "read")


def _read_csv(path: Path, required=()) -> dict[str, np.ndarray]:
    """The numbers of the table at ``path``, column name -> array ({} for a header
    alone); :class:`ReportError`, saying what to do, where it cannot be read, is not
    text, has a row cut short or not numbers, or lacks a column of ``required``."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except UnicodeDecodeError:
        raise ReportError(f"{path}: not a table of text (damaged); {RERUN}") from None
    except OSError as exc:
        raise _unreadable(path, exc) from None
    try:
        table = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]} if rows else {}
    except (KeyError, ValueError, TypeError):
        raise ReportError(f"{path}: a row is cut short or not numbers; {RERUN}") from None
    missing = [c for c in required if c not in table]
    if table and missing:
        raise ReportError(f"{path}: not a run's table: it has no column "
                          f"{', '.join(missing[:3])}{' ...' if len(missing) > 3 else ''}; "
                          f"{RERUN}")
    return table


def read_lung_trace(run: Path, m: dict[str, np.ndarray]) -> dict[str, np.ndarray] | None:
    """The run's ``lung.csv`` (the lung model's every step) up to its last frame, or
    None: a run without the lung model, or written before the file; ReportError for
    one cut short or not a run's."""
    path = run / "lung.csv"
    if not path.is_file():
        return None
    trace = _read_csv(path)
    if set(trace) != set(LUNG_TRACE_COLUMNS) or len(trace["step"]) < 2:
        raise ReportError(f"{path}: not the lung model's steps of this run (columns "
                          f"{', '.join(LUNG_TRACE_COLUMNS)}); rerun the run")
    last = m["step"][-1]
    if trace["step"][-1] < last:
        raise ReportError(f"{path} ends at step {int(trace['step'][-1])}, before the last "
                          f"frame's {int(last)}: the folder mixes two runs; rerun the run")
    keep = trace["step"] <= last
    return {k: v[keep] for k, v in trace.items()}


def _damaged(path: Path) -> str:
    """The message for a positions.npz that cannot be read, with ``{}`` for why."""
    return (f"{path}: damaged or not a run's positions ({{}}); rerun the run "
            "('taichi-diaphragm run --overwrite --out DIR')")


def check_one_run(run: Path, m: dict[str, np.ndarray], n_positions: int | None = None,
                  steps: np.ndarray | None = None) -> None:
    """:class:`ReportError` where the frames of metrics.csv (the series ``m``) and of
    positions.npz differ: the folder mixes two runs. Given ``n_positions`` (and the
    ``steps``, None in a file from before they were saved), those of positions.npz as
    read already; otherwise its steps are read (its positions' length in an older
    file), and a folder without the file yet (a run going, or killed: its positions
    are in positions.partial.f32) passes."""
    if n_positions is None:
        path = run / "positions.npz"
        if not path.is_file():
            return
        try:
            with np.load(path, allow_pickle=False) as z:
                steps = z["steps"] if "steps" in z.files else None
                n_positions = len(steps) if steps is not None else len(z["positions"])
        except PermissionError as exc:   # as read_positions
            raise _unreadable(path, exc) from None
        except Exception as exc:  # noqa: BLE001 - as read_positions
            raise ReportError(_damaged(path).format(f"{type(exc).__name__}: {exc}")) from None
    t = m["time_s"]
    if n_positions != len(t) or (steps is not None and not np.array_equal(steps, m["step"])):
        raise ReportError(f"{run}: metrics.csv has {len(t)} frames and positions.npz "
                          f"{n_positions}, of other steps: the folder mixes two runs. Rerun "
                          "into a new folder, or with 'run --overwrite'")


def read_positions(path: Path):
    """(positions, rest positions, faces, sheet, steps or None) from a run's
    positions.npz; :class:`ReportError` for a file that is cut short, damaged or not
    the shapes a run writes."""
    damaged = _damaged(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            pos, rest, faces, sheet = (z["positions"], z["rest_positions"], z["faces"],
                                       z["sheet"])
            steps = z["steps"] if "steps" in z.files else None
    except PermissionError as exc:   # the file is fine: the fix is the access
        raise _unreadable(path, exc) from None
    except Exception as exc:  # noqa: BLE001 - zip, EOF, pickle, missing key: all one fix
        raise ReportError(damaged.format(f"{type(exc).__name__}: {exc}")) from None
    n = len(rest)
    if (pos.ndim != 3 or pos.shape[1:] != (n, 3) or rest.shape != (n, 3)
            or sheet.shape != (n,) or faces.ndim != 2 or faces.shape[1] != 3
            or (len(faces) and not 0 <= faces.min() <= faces.max() < n)):
        raise ReportError(damaged.format(
            f"positions {pos.shape}, rest_positions {rest.shape}, faces {faces.shape}, "
            f"sheet {sheet.shape}"))
    return pos, rest, faces, sheet, steps


def ventilator_screen(params, m: dict[str, np.ndarray], sel: np.ndarray, n_breath: int,
                      path: Path, trace: dict[str, np.ndarray] | None = None) -> Path | None:
    """The lung model's waveforms and loops (:func:`~taichi_diaphragm.plots.plot_ventilator`)
    into ``path``, the loops over the frames ``sel`` (breath ``n_breath``, 0: the whole
    run), or over its steps in ``trace`` (the run's ``lung.csv``) where it has one;
    None without the lung model."""
    v = params.ventilation
    if v.mode == "none":
        return None
    ventilator = v.mode in VENTILATOR_MODES
    over = f"breath {n_breath}" if n_breath else "the whole run"
    period = params.breathing.period
    span = ((n_breath - 1) * period, n_breath * period) if n_breath else None
    return plot_ventilator(m, sel, ventilator, v.peep if ventilator or v.mode == "cpap"
                           else None, f"{params.name}: {drive_line(params)}\n"
                           f"loops over {over} (shaded on the left)", path, span=span,
                           trace=trace)


@names_as_text
def plot_displacement_map(rest: np.ndarray, start: np.ndarray, x: np.ndarray,
                          faces: np.ndarray, sheet: np.ndarray, t: float, t_start: float,
                          path: Path) -> Path:
    """The superior sheet (``sheet`` 0): its tidal displacement, from the positions
    ``start`` at end-expiration (time ``t_start``) to ``x`` at peak inspiration (time
    ``t``, mm), drawn on its rest shape seen from above, as the renderer's ``superior``
    view shows it: anterior up, the patient's right (-X) on the right. Two panels, the
    displacement magnitude and the cranio-caudal displacement on a scale centred on 0;
    the title gives how far the sheet sat from ``rest`` at end-expiration (PEEP and the
    abdomen's load hold it there), which the map leaves out; PNG at ``path``."""
    plt = pyplot()
    from matplotlib.tri import Triangulation

    disp = np.linalg.norm(x - start, axis=1)
    top_faces = faces[np.all(sheet[faces] == 0, axis=1)]
    on_top = np.unique(top_faces)
    held = float(np.linalg.norm(start - rest, axis=1)[on_top].max()) if len(on_top) else 0.0
    # seen from above: where the sheet overlaps itself in plan (the rim turning down),
    # the part on top is drawn last, over the part under it
    top_faces = top_faces[np.argsort(rest[top_faces, 2].mean(axis=1), kind="stable")]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.6), dpi=100)
    tri = Triangulation(rest[:, 0], rest[:, 1], top_faces)
    dz = x[:, 2] - start[:, 2]
    # the cranio-caudal scale is symmetric, so that white is no displacement
    dz_top = float(np.abs(dz[top_faces]).max()) if len(top_faces) else 0.0
    dz_top = dz_top or 1.0
    for a, values, cmap, limits, title, label in (
            (ax[0], disp, "viridis", (0.0, None), "tidal displacement magnitude", "mm"),
            (ax[1], dz, "coolwarm_r", (-dz_top, dz_top), "tidal cranio-caudal displacement",
             "mm (negative = caudal)")):
        im = a.tripcolor(tri, values, shading="gouraud", cmap=cmap, vmin=limits[0],
                         vmax=limits[1])
        a.set_title(title, fontsize=10)
        a.set_xlabel("x (mm, + patient left): the patient's right on the right")
        a.set_ylabel("y (mm, anterior up)")
        a.set_aspect("equal")
        a.invert_xaxis()  # seen from above with anterior up, -X (right) is on the right
        a.invert_yaxis()
        fig.colorbar(im, ax=a, label=label)
    fig.suptitle(f"Superior sheet seen from above: peak inspiration (t = {t:.2f} s) against "
                 f"end-expiration (t = {t_start:.2f} s)\nat end-expiration it sat up to "
                 f"{held:.1f} mm from the unloaded mesh (PEEP, the abdomen's load), which the "
                 "map leaves out", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def not_a_run(run: Path, missing: list[str]) -> str:
    """Why ``run`` is not a run folder, and what to give instead."""
    if not run.exists():
        return f"{run}: no such folder; give the --out folder of a 'taichi-diaphragm run'"
    if not run.is_dir():
        return (f"{run}: a file, not a run folder; give the --out folder of a "
                "'taichi-diaphragm run'")
    runs = sorted(p.name for p in run.iterdir() if (p / "metrics.csv").is_file())
    if runs:   # the folder of a batch of runs
        shown = ", ".join(runs[:3]) + (f" and {len(runs) - 3} more" if len(runs) > 3 else "")
        return (f"{run}: not a run folder, but it holds {len(runs)} runs ({shown}): report on "
                f"each, e.g. 'for d in {run}/*/; do taichi-diaphragm report \"$d\"; done'")
    return (f"{run}: not a run folder: missing {', '.join(missing)} (write one with "
            "'taichi-diaphragm run --out DIR')")


def unfinished_run(run: Path, status: dict | None) -> None:
    """:class:`ReportError` for a run folder without positions.npz (written at the end)
    whose status.yaml says 'running': one still going is to wait for, one killed to
    run again."""
    if not status or status.get("status") != "running":
        return
    then = ("wait for it to end, or stop it with Ctrl-C (kill -INT "
            f"{status.get('pid', '?')}), which writes positions.npz too"
            if still_running(status) else
            "rerun it ('taichi-diaphragm run --overwrite --out DIR')")
    raise ReportError(f"{run}: {status_note(status)}; positions.npz is written at the end, "
                      f"the positions so far are in {PARTIAL_POSITIONS}: {then}")


def read_run(run: Path, also: list[str] = ()) -> tuple:
    """(params, metrics series, status or None) of the run folder ``run``: its
    params.yaml, its metrics.csv (name -> array, two frames or more) and its
    status.yaml; :class:`ReportError` that says what to do where a file, or one of
    ``also``, is missing, cut short or not a run's."""
    status = read_status(run)
    need = ["metrics.csv", "params.yaml", *also]
    missing = [n for n in need if not (run / n).is_file()]
    if missing == ["positions.npz"]:
        unfinished_run(run, status)
    if missing:
        raise ReportError(not_a_run(run, missing))
    try:
        params = load_preset(run / "params.yaml")
    except PresetError as exc:
        raise ReportError(str(exc)) from None
    m = _read_csv(run / "metrics.csv", required=metric_names(lung=False, zoa=False))
    if len(m.get("step", [])) < 2:   # say why, where the run says (a first-step divergence)
        note = status_note(status)
        raise ReportError(f"{run}/metrics.csv has fewer than two frames: nothing to plot"
                          + (f"; {note}" if note else ""))
    return params, m, status


@names_as_text
def make_report(run_dir: str | os.PathLike) -> Path:
    """Write RUN_DIR/report/ and return the path of report.md."""
    plt = pyplot()

    run = Path(run_dir)
    params, m, status = read_run(run, ["positions.npz"])
    check_output_dir(run / "report", "report", fix="copy the run folder somewhere "
                     "writable and report on the copy", file_fix="report writes into that "
                     "folder of the run: move or remove the file")
    breaths = _read_csv(run / "breaths.csv") if (run / "breaths.csv").is_file() else {}
    t = m["time_s"]
    pos, rest, faces, sheet, steps = read_positions(run / "positions.npz")
    check_one_run(run, m, len(pos), steps)
    out = run / "report"
    out.mkdir(exist_ok=True)
    # the headline figures and the map: the last complete breath, as run's summary
    # and the last row of breaths.csv give it (the first breath from rest can differ)
    n_breath, sel = last_breath(t, params.breathing.period)
    over = (f"breath {n_breath}, the last complete one" if n_breath
            else "the whole run (shorter than a breath)")
    # a breath of under 2 frames has no ranges (breaths.csv leaves it out): n/a, not 0
    why = unmeasured(m["step"], n_breath, sel, params.steps_per_breath)

    # --- time series
    fig, ax = plt.subplots(4, 1, figsize=(10, 10), dpi=100, sharex=True)
    ax[0].plot(t, m["dome_right_dz_mm"], color="#c0392b", label="right dome")
    ax[0].plot(t, m["dome_left_dz_mm"], color="#2471a3", label="left dome")
    ax[0].set_ylabel("dome apex, cranio-caudal\n(mm, negative = caudal)")
    ax[1].plot(t, m["displaced_volume_mL"], color="#7d3c98", label="displaced by the diaphragm")
    if params.ventilation.mode != "none":
        ax[1].plot(t, m["lung_volume_mL"], color="#1f618d", label="lung volume above the\nend-expiratory volume at PEEP")
    ax[1].set_ylabel("volume (mL)")
    for key, label, colour in (
            ("load_active_cmH2O", "active load (caudal)", "#117a65"),
            ("load_passive_cmH2O", "pleural-side load", "#d68910"),
            ("airway_pressure_cmH2O", "airway pressure", "#2e4053"),
            ("abdominal_pressure_cmH2O", "abdominal pressure", "#a04000")):
        if key in m and np.any(m[key] != 0):
            ax[2].plot(t, m[key], color=colour, label=label)
    ax[2].set_ylabel("pressure (cmH2O)")
    for name in REGIONAL:
        ax[3].plot(t, m[f"regional_{name}_dz_mm"], label=name.replace("_", " "),
                   ls="-" if name.endswith("right") else "--")
    ax[3].set_ylabel("regional mean, cranio-caudal\n(mm, negative = caudal)")
    ax[3].set_xlabel("time (s)")
    for a in ax:
        # beside the panel, where no curve runs under it (inside, "best" still put
        # the regional one over the curves at peak inspiration)
        a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
        a.axhline(0, color="0.7", lw=0.7)
        a.grid(alpha=0.3)
        if n_breath:
            a.axvspan((n_breath - 1) * params.breathing.period,
                      n_breath * params.breathing.period, color="0.93", zorder=0)
    state = (status or {}).get("status", "complete")
    fig.suptitle(f"{params.name}: time series"
                 + (f" (shaded: breath {n_breath}, the one report.md summarises)"
                    if n_breath else "")
                 + ("" if state == "complete" else f"\nthe run did not complete: {state}"),
                 fontsize=11)
    fig.tight_layout()
    series = save_figure(fig, out / "time_series.png")

    # --- displacement map, peak inspiration against end-expiration (top sheet, from above)
    peak = dmap = screen = None
    if not why:
        # the right dome at its lowest and highest, as the thickening fraction takes them
        peak = int(np.flatnonzero(sel)[np.argmin(m["dome_right_dz_mm"][sel])])
        ee = int(np.flatnonzero(sel)[np.argmax(m["dome_right_dz_mm"][sel])])
        dmap = plot_displacement_map(rest, pos[ee], pos[peak], faces, sheet, t[peak], t[ee],
                                     out / "displacement_map.png")
        screen = ventilator_screen(params, m, sel, n_breath, out / "ventilator.png",
                                   read_lung_trace(run, m))
    else:   # not one of an earlier report, of another breath
        for stale in ("displacement_map.png", "ventilator.png"):
            (out / stale).unlink(missing_ok=True)

    # --- markdown
    def rng(k, fmt=".1f", unit="mm"):
        return f"{np.ptp(m[k][sel]):{fmt}} {unit}" if not why else "n/a"

    def top(k):
        return f"{m[k][sel].max():.2f}" if not why else "n/a"

    def zoa():
        if why or not n_breath:   # a breath's fraction: none in a run shorter than one
            return "n/a" if why else "n/a (the run is shorter than a breath)"
        t, dome = m["zoa_thickness_mm"][sel], m["dome_right_dz_mm"][sel]
        return f"{thickening_fraction(t, dome):.1%} ({t[int(np.argmax(dome))]:.2f} mm)"

    note = status_note(status)
    lines = [f"# Report: {params.name}", ""]
    if note:
        lines += [f"> **Status: {status.get('status', 'unknown')}.** {note[0].upper()}"
                  f"{note[1:]}. The figures below cover only the frames it wrote.", ""]
    changed = changed_from_preset(params)
    # the description is the preset's text: it can give values that --set changed
    lines += [params.description + (" (preset description; changed below)" if changed
                                    else ""), "", *changed,
              f"- run folder: `{run}`", f"- run status: {run_status(status)}",
              f"- mesh: {(status or {}).get('mesh', 'not recorded')}, {len(rest)} vertices",
              f"- {drive_line(params)}; period "
              f"{params.breathing.period:g} s ({params.steps_per_breath:g} steps of dt "
              f"{params.solver.dt:g} s); constraints {params.solver.constraints} "
              f"({params.solver.sweep}), relaxations {params.tissues.muscle.relaxations} muscle / "
              f"{params.tissues.tendon.relaxations} tendon",
              f"- frames: {len(t)}, simulated {t[-1]:.2f} s", "",
              f"| quantity | {over} |", "| --- | --- |",
              f"| right dome excursion | {rng('dome_right_dz_mm')} |",
              f"| left dome excursion | {rng('dome_left_dz_mm')} |",
              f"| displaced volume (peak to trough) | {rng('displaced_volume_mL', '.0f', 'mL')} |"]
    figures = clinical_figures(params, m, sel) if not why else None
    lines += [f"| {label} | {value} |" for label, value in clinical_rows(params, figures)]
    lines += [f"| costal margin, lateral diameter change (range) | "
              f"{rng('costal_lateral_diameter_change_mm')} |",
              f"| costal margin, antero-posterior diameter change (range) | "
              f"{rng('costal_ap_diameter_change_mm')} |",
              *([f"| right zone of apposition (midaxillary): thickening fraction (wall "
                 f"thickness at end-expiration, the mesh's sheet spacing) | {zoa()} |"]
                if "zoa_thickness_mm" in m
                else []),
              f"| largest muscle strain | {top('max_strain_muscle')} |",
              f"| largest tendon strain | {top('max_strain_tendon')} |", ""]
    said_why = ([why] if why else
                breath_notes(m["step"], n_breath, params) + (figures or {}).get("notes", []))
    for said in said_why:
        lines += [f"> **Note:** {said}.", ""]
    if breaths:
        cols = [("right (mm)", "dome_right_dz_mm_range", ".1f"),
                ("left (mm)", "dome_left_dz_mm_range", ".1f"),
                ("displaced (mL)", "displaced_volume_mL_range", ".0f"),
                ("tidal volume (mL)", "lung_volume_mL_range", ".0f"),
                ("diaphragm share of VT", "diaphragm_share_of_tidal_volume", ".0%"),
                ("inspiratory work of breathing (J)", "muscle_work_J", ".3f"),
                ("thickening fraction, right ZOA", "zoa_thickening_fraction", ".1%"),
                ("peak mean muscle strain", "mean_strain_muscle_peak", ".4f"),
                ("peak mean tendon strain", "mean_strain_tendon_peak", ".4f"),
                ("peak abdominal pressure (cmH2O)", "abdominal_pressure_cmH2O_peak", ".2f"),
                ("peak airway pressure (cmH2O)", "airway_pressure_cmH2O_peak", ".1f")]
        left_out = ((() if params.ventilation.mode != "none" else   # no lung model
                     ("lung_volume_mL_range", "diaphragm_share_of_tidal_volume",
                      "muscle_work_J"))
                    + (() if params.ventilation.mode in VENTILATOR_MODES else
                       ("airway_pressure_cmH2O_peak",)))                # no ventilator
        cols = [c for c in cols if c[1] in breaths and c[1] not in left_out]
        lines += ["## Per breath", "", "| breath | " + " | ".join(c[0] for c in cols) + " |",
                  "| --- " * (len(cols) + 1) + "|"]
        for i in range(len(breaths["breath"])):
            lines.append(f"| {int(breaths['breath'][i])} | "
                         + " | ".join(figure(breaths[k][i], f) for _, k, f in cols) + " |")
        lines.append("")
    lines += ["## Plots", "", f"![time series]({series.name})", ""]
    if dmap:
        lines += [f"![displacement map]({dmap.name})", ""]
    else:
        lines += [f"No displacement map{' or ventilator loops' if params.ventilation.mode != 'none' else ''}"
                  f" at the peak of {over}: it has no excursion to measure.", ""]
    if screen:
        lines += [f"![ventilator waveforms and loops]({screen.name})", ""]
    frame = run / "frames" / f"frame_{peak:05d}.png" if peak is not None else None
    if frame is not None and frame.is_file():   # one frame a metrics row
        lines += [f"The rendered frame at that peak (t = {t[peak]:.2f} s):", "",
                  f"![frame at peak inspiration](../frames/{frame.name})", ""]
    md = out / "report.md"
    with atomic_write(md, "w") as fh:
        fh.write("\n".join(lines))
    return md
