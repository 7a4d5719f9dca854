"""Headless runs: step a preset on a mesh and write frames, metrics, positions, params,
a per-breath summary (``breaths.csv``) and a plot of the dome's displacement
(``dome.png``).

Every file is complete at all times: PNG frames and ``positions.npz`` are written to a
temporary name and renamed, ``metrics.csv`` is appended one whole row at a time and
flushed. A run stopped by Ctrl-C or by divergence still finalises what it has.
"""
from __future__ import annotations

import csv
import math
import os
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import regions as R
from .atomic import OutputError, atomic_write, check_output_dir
from .config import Params, dump_preset, save_preset
from .mesh.bundle import DiaphragmMesh
from .metrics import excursion, metric_names

DEFAULT_MESH = Path(__file__).resolve().parent.parent / "meshes" / "default_6k.npz"
#: the files a run writes into its folder (``report`` adds report/): ``--overwrite``
#: removes these, the frames and the report, and nothing else
RUN_FILES = ("metrics.csv", "positions.npz", "params.yaml", "breaths.csv", "dome.png")
RUN_FOLDERS = {"frames": ("frame_*.png",),
               "report": ("report.md", "time_series.png", "displacement_map.png")}


def default_mesh() -> DiaphragmMesh:
    """The embedded procedural diaphragm (thesis size, about 6k vertices)."""
    if DEFAULT_MESH.is_file():
        return DiaphragmMesh.load(DEFAULT_MESH)
    from .mesh.procedural import generate_diaphragm

    return generate_diaphragm(6000)


@dataclass
class RunResult:
    out_dir: Path
    steps: int
    frames: int
    wall_s: float
    physics_s: float = 0.0
    status: str = "complete"          # complete | interrupted | diverged
    message: str = ""
    summary: dict = field(default_factory=dict)
    #: displacement colours: the largest share of the vertices in a frame above the
    #: scale's top, and the largest 95th percentile of a frame's displacements (mm)
    above_scale: float = 0.0
    displacement_p95_mm: float = 0.0


def check_run_dir(out: str | os.PathLike, overwrite: bool = False) -> Path:
    """Refuse, with an :class:`~taichi_diaphragm.atomic.OutputError` that says what to
    change, an ``--out`` folder that cannot be written
    (:func:`~taichi_diaphragm.atomic.check_output_dir`) or, unless ``overwrite``, one
    that holds anything: a new run would mix its files with what is there. Creates
    nothing; returns the path."""
    out = check_output_dir(out, "--out")
    if out.is_dir() and not overwrite:
        names = sorted(p.name for p in out.iterdir())
        if names:
            shown = ", ".join(names[:3]) + (f" and {len(names) - 3} more"
                                            if len(names) > 3 else "")
            raise OutputError(f"--out {out}: the folder is not empty ({shown}); give a new "
                              "or empty folder, or add --overwrite to replace the previous "
                              "run's outputs in it")
    return out


def _previous_outputs(folder: Path, patterns) -> list[Path]:
    """The files in ``folder`` that match ``patterns``, and their temporary files."""
    found = []
    for pattern in patterns:
        for path in (*folder.glob(pattern), *folder.glob(f".{pattern}.*.tmp")):
            if path.is_file() or path.is_symlink():
                found.append(path)
    return found


def remove_previous_run(out: Path) -> None:
    """Remove what an earlier run and its report wrote in ``out``: :data:`RUN_FILES`,
    the frames and the report (:data:`RUN_FOLDERS`, each folder too once empty) and
    their temporary files; nothing else."""
    if not out.is_dir():
        return
    try:
        for path in _previous_outputs(out, RUN_FILES):
            path.unlink()
        for name, patterns in RUN_FOLDERS.items():
            folder = out / name
            if folder.is_dir() and not folder.is_symlink():
                for path in _previous_outputs(folder, patterns):
                    path.unlink()
                if not any(folder.iterdir()):
                    folder.rmdir()   # a folder that holds something else is kept
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot remove the previous run's outputs "
                          f"({exc.strerror or exc}: {exc.filename}); remove them by hand "
                          "or choose another folder") from None


class _Outputs:
    """The files of one run, kept complete after every frame."""

    def __init__(self, out: Path, sim, params: Params, frames: bool):
        self.out = out
        out.mkdir(parents=True, exist_ok=True)
        self.frames_dir = out / "frames"
        if frames:
            self.frames_dir.mkdir(exist_ok=True)
        save_preset(params, out / "params.yaml")
        self.sim = sim
        self.params = params
        self.names = metric_names()
        self.csv_fh = open(out / "metrics.csv", "w", newline="")
        self.csv = csv.DictWriter(self.csv_fh, fieldnames=self.names)
        self.csv.writeheader()
        self.csv_fh.flush()
        self.positions: list[np.ndarray] = []
        self.rows: list[dict] = []

    def add(self, metrics: dict, x: np.ndarray) -> None:
        if not np.all(np.isfinite(x)) or not all(
                math.isfinite(float(metrics[k])) for k in self.names):
            raise FloatingPointError("refusing to write a non-finite frame")
        self.csv.writerow({k: metrics[k] for k in self.names})
        self.csv_fh.flush()
        self.positions.append(x.astype(np.float32))
        self.rows.append(metrics)

    def close(self) -> None:
        self.csv_fh.close()
        model = self.sim.model
        with atomic_write(self.out / "positions.npz") as fh:
            np.savez_compressed(
                fh,
                positions=np.array(self.positions, np.float32).reshape(-1, model.n_vertices, 3),
                times=np.array([r["time_s"] for r in self.rows], np.float64),
                steps=np.array([r["step"] for r in self.rows], np.int64),
                faces=model.faces, regions=model.region.astype(np.int16),
                region_names=np.array(R.REGION_NAMES), sheet=model.sheet,
                rest_positions=model.rest_positions.astype(np.float32),
                params=np.array(dump_preset(self.params)))


BREATH_COLUMNS = ("dome_right_dz_mm", "dome_left_dz_mm", "displaced_volume_mL",
                  "lung_volume_mL", "costal_lateral_diameter_change_mm",
                  "costal_ap_diameter_change_mm")
#: series summarised per breath by their peak (max) instead of their range
PEAK_COLUMNS = ("max_strain_muscle", "max_strain_tendon", "mean_strain_muscle",
                "mean_strain_tendon", "abdominal_pressure_cmH2O", "airway_pressure_cmH2O")


def breath_columns(metric_keys) -> list[str]:
    """The columns of :func:`per_breath`'s rows (and of ``breaths.csv``) for frames with
    the metrics ``metric_keys``."""
    keys = list(BREATH_COLUMNS) + [k for k in metric_keys if k.startswith("regional_")]
    return ["breath", "start_s", *(f"{k}_range" for k in keys),
            *(f"{k}_peak" for k in PEAK_COLUMNS if k in metric_keys),
            "diaphragm_share_of_tidal_volume"]


def complete_breaths(t: np.ndarray, period: float) -> int:
    """How many whole breaths of ``period`` s the frame times ``t`` (s) cover."""
    return int((t[-1] + 1e-9) // period)


def breath_frames(t: np.ndarray, k: int, period: float) -> np.ndarray:
    """Mask of the frames of breath k (from 0): k T <= t <= (k + 1) T, both ends in, so
    that a range over it spans the whole breath."""
    return (t >= k * period - 1e-9) & (t <= (k + 1) * period + 1e-9)


def per_breath(rows: list[dict], period: float) -> list[dict]:
    """One row per complete breath: the range (max - min) of each BREATH_COLUMNS series
    and of each regional displacement over the frames of that breath, the peak of each
    PEAK_COLUMNS series (strain per tissue, pressures), and the diaphragm's share of
    the tidal volume (displaced volume / lung volume range)."""
    if not rows:
        return []
    t = np.array([r["time_s"] for r in rows])
    keys = list(BREATH_COLUMNS) + [k for k in rows[0] if k.startswith("regional_")]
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
        vt = row["lung_volume_mL_range"]
        # the diaphragm's share of the tidal volume (lung-model modes only)
        row["diaphragm_share_of_tidal_volume"] = (row["displaced_volume_mL_range"] / vt
                                                  if vt > 1.0 else 0.0)
        out.append(row)
    return out


def record(sim, breaths: float, frames_per_breath: int = 40) -> list[dict]:
    """Step ``sim`` for ``breaths`` breaths in memory, returning the metrics of about
    ``frames_per_breath`` frames a breath (and of the start)."""
    spb = sim.params.steps_per_breath
    every = max(1, round(spb / frames_per_breath))
    rows = [sim.metrics()]
    remaining = int(round(breaths * spb))
    while remaining > 0:
        k = min(every, remaining)
        sim.step(k)
        remaining -= k
        rows.append(sim.metrics())
    return rows


def write_breaths(rows: list[dict], period: float, path: Path) -> Path:
    """``breaths.csv``: :func:`per_breath`, written atomically; a run without a complete
    breath gets the header row alone."""
    table = per_breath(rows, period)
    with atomic_write(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=breath_columns(rows[0] if rows else metric_names()))
        w.writeheader()
        w.writerows(table)
    return path


def summarise(rows: list[dict], params: Params, sim) -> dict:
    """Dome excursion per side, displaced volume and peak descents over the last
    complete breath, the frames that ``breaths.csv`` gives it (:func:`breath_frames`;
    ``breath`` = its number), or over the whole run when it is shorter than a breath
    (``breath`` = 0); the breath force as a pressure, and the loaded area."""
    if not rows:
        return {}
    t = np.array([r["time_s"] for r in rows])
    n = complete_breaths(t, params.breathing.period)
    sel = (breath_frames(t, n - 1, params.breathing.period) if n
           else np.ones(len(t), dtype=bool))
    right = np.array([r["dome_right_dz_mm"] for r in rows])[sel]
    left = np.array([r["dome_left_dz_mm"] for r in rows])[sel]
    volume = np.array([r["displaced_volume_mL"] for r in rows])[sel]
    return {"breath": n, "time_s": float(t[-1]),
            "dome_excursion_right_mm": excursion(right),
            "displaced_volume_mL": excursion(volume),
            "dome_excursion_left_mm": excursion(left),
            "peak_descent_right_mm": float(-right.min()), "peak_descent_left_mm": float(-left.min()),
            "equivalent_pressure_cmH2O": sim.equivalent_pressure_cmH2O,
            "loaded_area_cm2": sim.model.loaded_area_mm2 / 100.0}


def run(sim, params: Params, out: Path, n_steps: int, frame_every: int,
        frames: bool = True, colour: str = "region", disp_max_mm: float = 20.0,
        view: str = "oblique", res=(960, 720), progress: bool = True,
        context_meshes=None, overwrite: bool = False) -> RunResult:
    """Step ``sim`` ``n_steps`` times, saving a frame every ``frame_every`` steps, each
    from a state that passed the health check.

    ``out`` must be new or empty, or with ``overwrite`` hold a previous run, whose
    outputs are removed first (:func:`check_run_dir`, :func:`remove_previous_run`;
    an :class:`~taichi_diaphragm.atomic.OutputError` otherwise)."""
    from tqdm import tqdm

    from .sim import HEALTH_CHECK_EVERY
    from .stability import SimulationDiverged

    out = check_run_dir(out, overwrite)
    renderer = None
    if frames:
        from .render import Renderer, colour_by_region, colour_by_scalar

        renderer = Renderer(sim.model.faces, sim.model.n_vertices, res=res,
                            attachment_mask=sim.model.kinematic,
                            context_meshes=context_meshes or None)
        renderer.lock_camera(sim.model.rest_positions, view=view)
        region_colours = colour_by_region(sim.model.region)
    if overwrite:
        remove_previous_run(out)
    outputs = _Outputs(out, sim, params, frames)
    result = RunResult(out_dir=out, steps=0, frames=0, wall_s=0.0)
    bar = tqdm(total=n_steps, unit="step", disable=not progress, dynamic_ncols=True,
               desc="simulating")
    t0 = time.perf_counter()

    def save_frame():
        if sim.step_count % HEALTH_CHECK_EVERY:
            sim.check_health()   # step() checks every HEALTH_CHECK_EVERY steps only
        x = sim.positions()
        m = sim.metrics()
        if renderer is not None:
            if colour == "displacement":
                d = np.linalg.norm(x - sim.model.rest_positions, axis=1)
                result.above_scale = max(result.above_scale, float(np.mean(d > disp_max_mm)))
                result.displacement_p95_mm = max(result.displacement_p95_mm,
                                                 float(np.percentile(d, 95)))
                c = colour_by_scalar(d, 0.0, disp_max_mm)
            else:
                c = region_colours
            renderer.render(x, c)
            renderer.save(outputs.frames_dir / f"frame_{result.frames:05d}.png")
        outputs.add(m, x)
        result.frames += 1

    # Ctrl-C sets a flag that the loop reads between frames, so no file is ever cut
    # mid-write; a second Ctrl-C interrupts at once (the default handler is back).
    stop = {"requested": False}

    def on_sigint(signum, frame):
        stop["requested"] = True
        signal.signal(signal.SIGINT, previous)

    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, on_sigint) if in_main else None
    try:
        save_frame()
        done = 0
        while done < n_steps and not stop["requested"]:
            k = min(frame_every, n_steps - done)
            t1 = time.perf_counter()
            sim.step(k)
            result.physics_s += time.perf_counter() - t1
            done += k
            bar.update(k)
            if done % frame_every == 0 or done == n_steps:
                save_frame()
        result.steps = done
        if stop["requested"]:
            result.status, result.message = "interrupted", "interrupted by the user (Ctrl-C)"
    except KeyboardInterrupt:
        result.status, result.message = "interrupted", "interrupted by the user (Ctrl-C)"
    except SimulationDiverged as exc:
        result.status, result.message = "diverged", str(exc)
    finally:
        if in_main and not stop["requested"]:
            signal.signal(signal.SIGINT, previous)
        bar.close()
        result.steps = sim.step_count
        result.wall_s = time.perf_counter() - t0
        outputs.close()
        if renderer is not None:
            renderer.close()
    result.summary = summarise(outputs.rows, params, sim)
    write_breaths(outputs.rows, params.breathing.period, out / "breaths.csv")
    if len(outputs.rows) > 1:
        from .plots import plot_dome_series

        plot_dome_series(outputs.rows, out / "dome.png",
                         title=f"{params.name}: dome displacement (negative = caudal)")
    return result
