"""`taichi-diaphragm export RUN_DIR`: a run's frames as a time series that ParaView opens.

RUN_DIR/export/ gets one VTK XML unstructured grid a saved frame (``frame_00000.vtu``,
...): the wall's triangles at that frame's positions (mm, BodyParts3D frame: +X patient
left, +Y posterior, +Z superior), with the point data

- ``displacement_mm``: x - x_rest, a vector;
- ``displacement_magnitude_mm``: |x - x_rest|;
- ``cranio_caudal_mm``: z - z_rest (negative = caudal);
- ``region``: the region id (names in the .pvd's comment, ``regions.REGION_NAMES``);
- ``sheet``: 0 superior (thoracic), 1 inferior (abdominal);

and ``diaphragm.pvd``, the collection that gives each frame its time (s). meshio writes
the .vtu files (zlib-compressed binary), a format we would otherwise write by hand.

The export is written into a new folder beside the run's files and takes the place of
an earlier one only once it is whole, so an interrupted or failed export leaves the
earlier export as it was.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from . import regions as R
from .atomic import WriteError, atomic_write, check_output_dir
from .report import ReportError, not_a_run, read_positions, unfinished_run
from .runner import progress_bar, read_status

EXPORT_DIR = "export"
COLLECTION = "diaphragm.pvd"


def frame_grid(x: np.ndarray, rest: np.ndarray, faces: np.ndarray, region: np.ndarray,
               sheet: np.ndarray):
    """The meshio mesh of one frame: triangles at positions ``x`` (N, 3) mm, with the
    point data of the module docstring."""
    import meshio

    d = (x - rest).astype(np.float32)
    return meshio.Mesh(
        points=x.astype(np.float32), cells=[("triangle", faces.astype(np.int32))],
        point_data={"displacement_mm": d,
                    "displacement_magnitude_mm": np.linalg.norm(d, axis=1),
                    "cranio_caudal_mm": d[:, 2],
                    "region": region.astype(np.int32), "sheet": sheet.astype(np.int32)})


def collection_xml(files: list[str], times: np.ndarray) -> str:
    """A ParaView collection (.pvd) of the .vtu ``files`` at ``times`` (s), with the
    region ids' names in a comment."""
    names = ", ".join(f"{i} {n}" for i, n in enumerate(R.REGION_NAMES))
    sets = "\n".join(f'    <DataSet timestep="{t:.10g}" part="0" file={quoteattr(f)}/>'
                     for f, t in zip(files, times))
    return ('<?xml version="1.0"?>\n'
            '<VTKFile type="Collection" version="0.1">\n'
            f"  <!-- taichi-diaphragm; point data 'region': {names} -->\n"
            f"  <Collection>\n{sets}\n  </Collection>\n</VTKFile>\n")


def export_run(run_dir: str | os.PathLike, every: int = 1, progress: bool = True) -> Path:
    """Write RUN_DIR/export/ (the module docstring) from every ``every``-th saved frame
    of the run, its last frame always included; returns the path of the .pvd.
    :class:`ReportError` for a folder that is not a whole run, ``OutputError`` for one
    where nothing can be written, :class:`WriteError` for a file that could not be."""
    import meshio

    run = Path(run_dir)
    missing = [n for n in ("positions.npz",) if not (run / n).is_file()]
    if missing:
        unfinished_run(run, read_status(run))
        raise ReportError(not_a_run(run, missing))
    out = run / EXPORT_DIR
    check_output_dir(out, "export", fix="copy the run folder somewhere writable and "
                     "export the copy", file_fix="export writes into that folder of the "
                     "run: move or remove the file")
    pos, rest, faces, sheet, _ = read_positions(run / "positions.npz")
    with np.load(run / "positions.npz", allow_pickle=False) as z:
        times = z["times"] if "times" in z.files else np.arange(len(pos), dtype=float)
        region = z["regions"] if "regions" in z.files else np.zeros(len(rest), np.int16)
    if len(pos) == 0:
        raise ReportError(f"{run}/positions.npz holds no frames: nothing to export")
    picked = sorted(set(range(0, len(pos), every)) | {len(pos) - 1})
    tmp = run / f".{EXPORT_DIR}-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        files = []
        bar = progress_bar(len(picked), progress, desc="exporting", unit="frame")
        for k in picked:
            name = f"frame_{k:05d}.vtu"
            try:
                meshio.write(tmp / name, frame_grid(pos[k], rest, faces, region, sheet),
                             file_format="vtu")
            except OSError as exc:  # a full disk: the file meant, not the temporary folder
                raise WriteError(out / name, exc) from None
            files.append(name)
            bar.update(1)
        bar.close()
        with atomic_write(tmp / COLLECTION, "w") as fh:
            fh.write(collection_xml(files, times[picked]))
        old = run / f".{EXPORT_DIR}-old-{os.getpid()}"
        if out.exists():
            os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out / COLLECTION
