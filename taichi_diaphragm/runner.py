"""Headless runs: step a preset on a mesh and write frames, metrics, positions, params,
a per-breath summary (``breaths.csv``), a plot of the dome's displacement (``dome.png``)
and the run's status (``status.yaml``).

Every file is complete at all times: PNG frames, ``positions.npz`` and ``status.yaml``
are written to a temporary name and renamed; ``metrics.csv`` and the positions so far
(``positions.partial.f32``, assembled into ``positions.npz`` at the end) grow one whole
frame at a time. A run stopped by Ctrl-C, SIGTERM or divergence still finalises what it
has; one killed outright leaves ``status.yaml`` saying ``running`` and its positions in
``positions.partial.f32``.
"""
from __future__ import annotations

import contextlib
import csv
import io
import math
import os
import shlex
import signal
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from . import regions as R
from .atomic import OutputError, WriteError, atomic_write, check_output_dir
from .breaths import summarise, write_breaths
from .config import Params, dump_preset, save_preset
from .metrics import LUNG_TRACE_COLUMNS
from .mesh.bundle import DiaphragmMesh
from .signals import STOPPED_BY, RunSignals, note
from .text import plural

DEFAULT_MESH = Path(__file__).resolve().parent.parent / "meshes" / "default_6k.npz"
STATUS_FILE = "status.yaml"
#: the positions of the frames so far, float32 (frames x vertices x 3), one frame per
#: row of metrics.csv; removed once positions.npz holds them
PARTIAL_POSITIONS = "positions.partial.f32"
#: the files a run writes into its folder (``report`` adds report/, ``export``
#: export/): ``--overwrite`` removes these, the frames, the report and the export, and
#: nothing else
RUN_FILES = ("metrics.csv", "lung.csv", "positions.npz", "params.yaml", "breaths.csv",
             "dome.png", STATUS_FILE, PARTIAL_POSITIONS)
#: while a run steps, status.yaml's steps, frames and wall_s are brought up to date at
#: most this often (s), so that a run killed outright (SIGKILL) says how far it got
STATUS_EVERY_S = 2.0
RUN_FOLDERS = {"frames": ("frame_*.png",),
               "report": ("report.md", "time_series.png", "displacement_map.png",
                          "ventilator.png"),
               # export.EXPORT_DIR and its files (export imports this module)
               "export": ("frame_*.vtu", "diaphragm.pvd")}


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
    status: str = "complete"          # complete | interrupted | diverged | failed
    message: str = ""
    summary: dict = field(default_factory=dict)
    #: displacement colours: the largest share of the vertices in a frame above the
    #: scale's top, and the largest 95th percentile of a frame's displacements (mm)
    above_scale: float = 0.0
    displacement_p95_mm: float = 0.0
    #: the signal that stopped an interrupted run (SIGINT or SIGTERM)
    signum: int | None = None
    #: the files that could not be written, each "could not write PATH (reason)"
    write_errors: list = field(default_factory=list)


def check_run_dir(out: str | os.PathLike, overwrite: bool = False) -> Path:
    """Refuse, with an :class:`~taichi_diaphragm.atomic.OutputError` that says what to
    change, an ``--out`` folder that cannot be written
    (:func:`~taichi_diaphragm.atomic.check_output_dir`) or, unless ``overwrite``, one
    that holds anything: a new run would mix its files with what is there. Creates
    nothing; returns the path."""
    out = check_output_dir(out, "--out")
    names = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    if not names:
        return out
    if not overwrite:
        shown = ", ".join(names[:3]) + (f" and {len(names) - 3} more"
                                        if len(names) > 3 else "")
        raise OutputError(f"--out {out}: the folder is not empty ({shown}); give a new "
                          "or empty folder, or add --overwrite to replace the previous "
                          "run's outputs in it")
    status = read_status(out)
    if status is None:
        raise OutputError(f"--out {out}: --overwrite replaces a previous run, and this "
                          f"folder holds no readable {STATUS_FILE}, so what is in it was "
                          "not written by a run (or is damaged); give a new or empty "
                          "folder, or remove its files by hand")
    if status.get("status") == "running" and still_running(status):
        raise OutputError(f"--out {out}: the run writing there is still going (process "
                          f"{status['pid']} on {status['host']}, started "
                          f"{status.get('started', '?')}); stop it first, or give another "
                          "folder")
    return out


def still_running(status: dict) -> bool:
    """Whether the process that wrote a 'running' status is alive on this machine (on
    another one, assume it is)."""
    pid = status.get("pid")
    if not isinstance(pid, int):
        return False
    if status.get("host") != socket.gethostname():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, someone else's
        return True
    return True


def _previous_outputs(folder: Path, patterns) -> list[Path]:
    """The files in ``folder`` that match ``patterns``, and their temporary files."""
    found = []
    for pattern in patterns:
        for path in (*folder.glob(pattern), *folder.glob(f".{pattern}.*.tmp")):
            if path.is_file() or path.is_symlink():
                found.append(path)
    return found


def remove_previous_run(out: Path) -> None:
    """Remove what an earlier run, its report and its export wrote in ``out``:
    :data:`RUN_FILES`, the frames, the report and the export (:data:`RUN_FOLDERS`, each
    folder too once empty) and their temporary files; nothing else."""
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


def read_status(run_dir: str | os.PathLike) -> dict | None:
    """The run's ``status.yaml`` as a dict, or None where there is none (or it cannot
    be read: a run from before the file existed)."""
    try:
        data = yaml.safe_load((Path(run_dir) / STATUS_FILE).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return None
    return data if isinstance(data, dict) else None


def write_status(out: Path, status: dict) -> Path:
    """``status.yaml``, atomically."""
    with atomic_write(out / STATUS_FILE, "w") as fh:
        fh.write(yaml.safe_dump(status, sort_keys=False, allow_unicode=True))
    return out / STATUS_FILE


class _AppendOnly:
    """A file that grows one whole record at a time: a record that cannot be written in
    full (disk full) is cut off again, so the file ends on a whole record; the failure
    comes out as a :class:`~taichi_diaphragm.atomic.WriteError`. Unbuffered: a record is
    in the file (the operating system's cache) once :meth:`append` returns."""

    def __init__(self, path: Path):
        self.path = path
        try:
            self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
        except OSError as exc:
            raise WriteError(path, exc) from None
        self.size = 0

    def append(self, data: bytes) -> None:
        view = memoryview(data)
        try:
            while view:
                view = view[os.write(self.fd, view):]
        except OSError as exc:
            self.truncate(self.size)
            raise WriteError(self.path, exc) from None
        self.size += len(data)

    def truncate(self, size: int) -> None:
        try:
            os.ftruncate(self.fd, size)
            self.size = size
        except OSError:
            pass

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


class _Outputs:
    """The files of one run, kept complete after every frame."""

    def __init__(self, out: Path, sim, params: Params, frames: bool, status: dict):
        self.out = out
        self.frames_dir = out / "frames"
        try:
            out.mkdir(parents=True, exist_ok=True)
            if frames:
                self.frames_dir.mkdir(exist_ok=True)
        except OSError as exc:
            raise WriteError(exc.filename or out, exc) from None
        write_status(out, status)
        save_preset(params, out / "params.yaml")
        self.sim = sim
        self.params = params
        self.names = sim.metric_keys
        self.metrics = _AppendOnly(out / "metrics.csv")
        self.positions = _AppendOnly(out / PARTIAL_POSITIONS)
        # with the lung model, its state at every step (the frames' far apart)
        self.lung = None
        if params.ventilation.mode != "none":
            sim.trace_lung(True)
            self.lung = _AppendOnly(out / "lung.csv")
            self.lung.append((",".join(LUNG_TRACE_COLUMNS) + "\n").encode())
        self.frame_bytes = sim.model.n_vertices * 3 * 4
        self.metrics.append(self._line(None))
        self.rows: list[dict] = []

    def _line(self, metrics: dict | None) -> bytes:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=self.names)
        if metrics is None:
            w.writeheader()
        else:
            w.writerow({k: metrics[k] for k in self.names})
        return buf.getvalue().encode()

    def _lung_lines(self, metrics: dict) -> bytes:
        """lung.csv's rows of the steps up to this frame (the first frame's: its own
        state, the rest state), each number as Python writes it back exactly."""
        rows = self.sim.take_lung_trace()
        if not self.rows:
            rows = np.vstack([[[metrics[k] for k in LUNG_TRACE_COLUMNS]], rows])
        if not np.all(np.isfinite(rows)):
            raise FloatingPointError("refusing to write a non-finite lung state")
        return "".join(f"{int(r[0])}," + ",".join(repr(float(v)) for v in r[1:]) + "\n"
                       for r in rows).encode()

    def add(self, metrics: dict, x: np.ndarray) -> None:
        """One frame: the lung model's steps up to it (with the lung model), its
        positions, then its metrics row; where one cannot be written those before it
        are cut off again, so all hold the same frames."""
        if not np.all(np.isfinite(x)) or not all(
                math.isfinite(float(metrics[k])) for k in self.names):
            raise FloatingPointError("refusing to write a non-finite frame")
        line = self._line(metrics)
        lung = self._lung_lines(metrics) if self.lung is not None else b""
        sizes = self.positions.size, self.lung.size if self.lung is not None else 0
        if self.lung is not None:
            self.lung.append(lung)
        try:
            self.positions.append(np.ascontiguousarray(x, np.float32).tobytes())
            self.metrics.append(line)
        except WriteError:
            self.positions.truncate(sizes[0])
            if self.lung is not None:
                self.lung.truncate(sizes[1])
            raise
        self.rows.append(metrics)

    def close(self) -> list[WriteError]:
        """``positions.npz`` from the frames so far; ``positions.partial.f32`` is removed
        once it is written, and kept where it could not be. Returns the failures."""
        self.metrics.close()
        self.positions.close()
        if self.lung is not None:
            self.lung.close()
        model = self.sim.model
        n = len(self.rows)
        raw = self.out / PARTIAL_POSITIONS
        try:
            with atomic_write(self.out / "positions.npz") as fh:
                positions = (np.memmap(raw, np.float32, "r", shape=(n, model.n_vertices, 3))
                             if n else np.zeros((0, model.n_vertices, 3), np.float32))
                np.savez(
                    fh, positions=positions,
                    times=np.array([r["time_s"] for r in self.rows], np.float64),
                    steps=np.array([r["step"] for r in self.rows], np.int64),
                    faces=model.faces, regions=model.region.astype(np.int16),
                    region_names=np.array(R.REGION_NAMES), sheet=model.sheet,
                    rest_positions=model.rest_positions.astype(np.float32),
                    params=np.array(dump_preset(self.params)))
                del positions
        except WriteError as exc:
            return [exc]
        try:
            raw.unlink()
        except OSError:
            pass
        return []


class _LogProgress:
    """The progress of a run whose stderr is not a terminal (a log file, a pipe): a
    line when a new tenth of the steps is done, with the share done and the time left,
    at most one every ``every_s`` seconds (a short run prints none), where a bar
    redrawn in place would fill the log with carriage returns."""

    def __init__(self, total: int, desc: str, every_s: float = 5.0, unit: str = "step"):
        self.total, self.desc, self.every_s, self.unit = total, desc, every_s, unit
        self.done, self.shown = 0, 0
        self.t0 = self.last = time.perf_counter()

    def update(self, k: int) -> None:
        self.done += k
        tenth = 10 * self.done // max(self.total, 1)
        now = time.perf_counter()
        if tenth > self.shown and self.done < self.total and now - self.last >= self.every_s:
            self.shown, self.last = tenth, now
            spent = now - self.t0
            left = spent * (self.total - self.done) / self.done
            print(f"taichi-diaphragm: {self.desc}: {100 * self.done // self.total}% "
                  f"({self.done}/{self.total} "
                  f"{self.unit}s, {spent:.0f} s, about {left:.0f} s left)", file=sys.stderr,
                  flush=True)

    def close(self) -> None:
        pass


def progress_bar(total: int, progress: bool, desc: str = "simulating", unit: str = "step"):
    """A tqdm bar of ``total`` ``unit``s on a terminal, :class:`_LogProgress` lines
    elsewhere, nothing without ``progress``. A terminal that reports no width (a pty
    with no size, as ``script`` opens) gets the lines too: tqdm draws nothing there."""
    from tqdm import tqdm

    if progress and not (sys.stderr.isatty() and _terminal_columns() > 0):
        return _LogProgress(total, desc, unit=unit)
    return tqdm(total=total, unit=unit, disable=not progress, dynamic_ncols=True, desc=desc)


def _terminal_columns() -> int:
    """stderr's terminal width in columns, 0 where it reports none."""
    try:
        return os.get_terminal_size(sys.stderr.fileno()).columns
    except (OSError, ValueError):
        return 0


def record(sim, breaths: float, frames_per_breath: int = 40) -> list[dict]:
    """Step ``sim`` for ``breaths`` breaths in memory, returning the metrics of about
    ``frames_per_breath`` frames a breath (and of the start)."""
    spb = sim.params.steps_per_breath
    every = max(1, round(spb / frames_per_breath))
    rows = [sim.metrics()]
    remaining = sim.params.steps_for_breaths(breaths)
    while remaining > 0:
        k = min(every, remaining)
        sim.step(k)
        remaining -= k
        rows.append(sim.metrics())
    return rows


def frame_caption(params: Params, m: dict, colour: str) -> str:
    """The text in a saved frame's corner: the preset and the time, the breath's phase,
    the domes' cranio-caudal displacement from rest, and what the colours show. The
    renderer puts the view and where the patient's right lies above it, and the
    colours' legend under it (:meth:`~taichi_diaphragm.render.Renderer.render`)."""
    shown = ("distance from the rest position" if colour == "displacement"
             else "regions")
    return (f"{params.name}   t = {m['time_s']:.2f} s, phase {m['phase']:.2f} of "
            f"{params.breathing.period:g} s\n"
            f"domes up/down from rest: right {m['dome_right_dz_mm']:+.1f} mm, "
            f"left {m['dome_left_dz_mm']:+.1f} mm\n"
            f"colour: {shown}")


def saved(n: int, frames: bool = True) -> str:
    """What ``n`` saved frames are, in words: '1 frame', '3 frames', or with
    ``run --no-frames`` (no PNGs) '3 metrics rows' (with their positions)."""
    return plural(n, "frame") if frames else plural(n, "metrics row")


def _version() -> str:
    from . import __version__
    return __version__


def run(sim, params: Params, out: Path, n_steps: int, frame_every: int,
        frames: bool = True, colour: str = "region", disp_max_mm: float = 20.0,
        view: str = "oblique", res=(960, 720), progress: bool = True,
        context_meshes=None, overwrite: bool = False, command: str | None = None,
        signals: RunSignals | None = None) -> RunResult:
    """Step ``sim`` ``n_steps`` times, saving a frame every ``frame_every`` steps (and
    the last one), each from a state that passed the health check.

    ``out`` must be new or empty, or with ``overwrite`` hold a previous run, whose
    outputs are removed first (:func:`check_run_dir`, :func:`remove_previous_run`;
    an :class:`~taichi_diaphragm.atomic.OutputError` otherwise). ``command``: the
    command line recorded in ``status.yaml`` (default: this process's). A file that
    cannot be written stops the run (status ``failed``) and is named in
    :attr:`RunResult.write_errors`; what was written stays. ``signals``: the caller's
    :class:`~taichi_diaphragm.signals.RunSignals`, already entered, so that a signal
    before this call stops the run too (the command line enters it as it says where the
    run writes); None: the run takes the signals once it has checked ``out``."""
    from .sim import HEALTH_CHECK_EVERY
    from .render import BlankFrame
    from .stability import SimulationDiverged

    out = check_run_dir(out, overwrite)
    status = {"status": "running", "message": "", "steps": 0, "frames": 0, "wall_s": 0.0,
              "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
              "command": command or shlex.join([Path(sys.argv[0]).name, *sys.argv[1:]]),
              "version": _version(), "pid": os.getpid(), "host": socket.gethostname(),
              "preset": params.name,
              "mesh": getattr(sim.mesh, "name", "unknown"),
              "vertices": int(sim.model.n_vertices),
              **({"mesh_fingerprint": sim.mesh.fingerprint()}
                 if hasattr(sim.mesh, "fingerprint") else {}),
              "positions_so_far": f"{PARTIAL_POSITIONS}: float32, frames x "
                                  f"{sim.model.n_vertices} x 3, one frame per row of "
                                  "metrics.csv (until positions.npz is written)"}
    result = RunResult(out_dir=out, steps=0, frames=0, wall_s=0.0)
    saved_at = [None]   # the step of the last frame saved
    failed: list[WriteError] = []   # the files that could not be written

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
            renderer.render(x, c, caption=frame_caption(params, m, colour), legend=legend)
            renderer.save(outputs.frames_dir / f"frame_{result.frames:05d}.png")
        outputs.add(m, x)
        result.frames += 1
        saved_at[0] = sim.step_count

    # from here on a signal is a request to stop (a first one during the set-up too)
    with RunSignals() if signals is None else contextlib.nullcontext(signals) as signals:
        renderer = None
        try:
            if frames:
                from .colours import (colour_by_region, colour_by_scalar, legend_for_regions,
                                      scale_legend)
                from .render import Renderer

                renderer = Renderer(sim.model.faces, sim.model.n_vertices, res=res,
                                    attachment_mask=sim.model.kinematic,
                                    context_meshes=context_meshes or None)
                region_colours = colour_by_region(sim.model.region)
                legend = (scale_legend(disp_max_mm, " mm") if colour == "displacement"
                          else legend_for_regions(sim.model.region, join_ribs=True))
                # the mesh framed clear of the caption box, which is as wide as the
                # first frame's caption and a few digits more (a later time, a deeper
                # dome)
                box = renderer.caption_size(frame_caption(params, sim.metrics(), colour),
                                            legend, view, slack_chars=4)
                renderer.lock_camera(sim.model.rest_positions, view=view, reserve_px=box)
            if overwrite:
                remove_previous_run(out)
            outputs = _Outputs(out, sim, params, frames, status)
        except BaseException:
            if renderer is not None:
                renderer.close()
            raise
        bar = progress_bar(n_steps, progress)
        t0 = status_at = time.perf_counter()
        try:
            save_frame()
            done = 0
            while done < n_steps and signals.signum is None:
                # up to the next frame, the end or the next health check, whichever
                # comes first: the blocks sim.step would make, and a signal is seen
                # within one
                k = min(frame_every - done % frame_every, n_steps - done,
                        HEALTH_CHECK_EVERY - sim.step_count % HEALTH_CHECK_EVERY)
                signals.state = "stepping"
                t1 = time.perf_counter()
                sim.step(k)
                result.physics_s += time.perf_counter() - t1
                signals.state = "writing"
                done += k
                bar.update(k)
                if done % frame_every == 0 or done == n_steps:
                    save_frame()
                now = time.perf_counter()
                if now - status_at >= STATUS_EVERY_S and done < n_steps:
                    # how far it got, for a run killed outright: one small atomic write
                    status.update(steps=int(sim.step_count), frames=int(result.frames),
                                  wall_s=round(now - t0, 3),
                                  updated=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
                    write_status(out, status)
                    status_at = now
            if signals.signum is not None and saved_at[0] != sim.step_count:
                save_frame()   # where it stopped
        except KeyboardInterrupt:
            signals.state = "finalising"
            signals.signum = signals.signum or signal.SIGINT
        except (SimulationDiverged, FloatingPointError) as exc:
            result.status, result.message = "diverged", str(exc)
        except WriteError as exc:
            failed.append(exc)
            result.status, result.message = "failed", f"stopped at step {sim.step_count}"
        except BlankFrame as exc:
            result.status = "failed"
            result.message = (f"stopped at step {sim.step_count}: frame {result.frames} "
                              f"not saved, {exc}")
        except BaseException as exc:   # a bug: status.yaml says so, the caller sees it
            result.status, result.message = "failed", f"{type(exc).__name__}: {exc}"
            raise
        finally:
            signals.state = "finalising"
            bar.close()
            if signals.signum is not None and result.status == "complete":
                result.status, result.signum = "interrupted", signals.signum
                result.message = STOPPED_BY.get(signals.signum, "stopped")
            if result.status != "complete":
                note(f"finalising {saved(result.frames, frames)} in {out} (please wait)")
            result.steps = sim.step_count
            result.wall_s = time.perf_counter() - t0
            if renderer is not None:
                renderer.close()
            _finalise(outputs, result, params, sim, status, failed)
    return result


def _describe_failures(errors: list[WriteError], out: Path) -> str:
    """'could not write a, b (reason); c (other reason) in OUT': the files by reason."""
    by_reason: dict[str, list[str]] = {}
    for e in errors:
        path = Path(e.filename)
        name = str(path.relative_to(out)) if path.is_relative_to(out) else str(path)
        by_reason.setdefault(e.strerror, []).append(name)
    return "could not write " + "; ".join(f"{', '.join(names)} ({reason})"
                                          for reason, names in by_reason.items()) + \
        f" in {out}"


def _finalise(outputs: _Outputs, result: RunResult, params: Params, sim,
              status: dict, errors: list[WriteError]) -> None:
    """positions.npz, breaths.csv, dome.png and status.yaml from the frames saved; a
    file that cannot be written (``errors``: those that already failed) is named in
    ``result.write_errors`` and the message (status ``failed``), and the others are
    still written."""
    out = outputs.out
    errors = errors + outputs.close()
    rows = outputs.rows
    result.summary = summarise(rows, params, sim)
    try:
        write_breaths(rows, params.breathing.period, out / "breaths.csv",
                      outputs.names)
    except WriteError as exc:
        errors.append(exc)
    if len(rows) > 1:
        from .plots import plot_dome_series

        try:
            plot_dome_series(rows, out / "dome.png",
                             title=f"{params.name}: dome displacement (negative = caudal)")
        except WriteError as exc:
            errors.append(exc)
    kept = (out / PARTIAL_POSITIONS).exists()
    was, why = result.status, result.message

    def describe() -> str:
        said = _describe_failures(errors, out)
        if was == "failed":                 # stopped by the failure
            said += f"; the run {why}"
        else:                               # finalising a run that ended as it did
            said += f"; the run itself: {why or was}"
        if kept:
            said += (f"; the positions stay in {PARTIAL_POSITIONS} (float32, frames x "
                     f"{sim.model.n_vertices} x 3, one frame per row of metrics.csv)")
        return said

    if errors:
        result.message, result.status = describe(), "failed"
    status.pop("updated", None)   # the counts are final
    status.update(status=result.status, message=result.message, steps=int(result.steps),
                  frames=int(result.frames), wall_s=round(float(result.wall_s), 3),
                  finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    if result.signum is not None:
        status["signal"] = signal.Signals(result.signum).name
    if errors:
        status["write_errors"] = [str(e) for e in errors]
    if not kept:
        status.pop("positions_so_far", None)
    try:
        write_status(out, status)
    except WriteError as exc:
        errors.append(exc)
        result.message, result.status = describe(), "failed"
    result.write_errors = [str(e) for e in errors]
