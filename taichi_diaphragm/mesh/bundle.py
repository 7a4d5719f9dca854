"""The mesh bundle: geometry, sheets, regions and surface links, saved as one NPZ.

Everything here is NumPy; nothing imports Taichi.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import regions as R
from ..atomic import atomic_write

TOP = 0     #: superior (thoracic) sheet
BOTTOM = 1  #: inferior (abdominal) sheet
FORMAT_VERSION = 1


class MeshError(ValueError):
    """A mesh that cannot be used, with a message that says why and what to do."""


@dataclass
class DiaphragmMesh:
    """A two-sheet diaphragm mesh in the BodyParts3D frame.

    Attributes:
        vertices: (N, 3) float64, millimetres; +X patient left, +Y posterior, +Z superior.
        faces: (F, 3) int32 triangles; normals of top-sheet faces point cranially
            (towards the thorax), those of bottom-sheet faces caudally.
        sheet: (N,) int8, ``TOP`` (0) or ``BOTTOM`` (1).
        region: (N,) int16 region ids from :mod:`taichi_diaphragm.regions`.
        loaded: (N,) bool, top-sheet vertices under the lungs, where the breath load acts.
        links: (M, 2) int32 (bottom vertex, top vertex) springs joining the sheets
            (thesis Algorithm 3); each linked bottom vertex appears three times.
        name: a short description of where the mesh came from.
        meta: free-form JSON-serialisable facts (generator parameters, link fraction...).
    """

    vertices: np.ndarray
    faces: np.ndarray
    sheet: np.ndarray
    region: np.ndarray
    loaded: np.ndarray
    links: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int32))
    name: str = "mesh"
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int32)
        self.sheet = np.ascontiguousarray(self.sheet, dtype=np.int8)
        self.region = np.ascontiguousarray(self.region, dtype=np.int16)
        self.loaded = np.ascontiguousarray(self.loaded, dtype=bool)
        self.links = np.ascontiguousarray(self.links, dtype=np.int32).reshape(-1, 2)
        self.validate()

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    def __repr__(self) -> str:
        """Its size, not its arrays (the dataclass's own repr printed every vertex)."""
        return (f"DiaphragmMesh({self.name!r}: {self.n_vertices:,} vertices, "
                f"{len(self.faces):,} faces, {len(self.links):,} links)")

    def validate(self) -> None:
        """Raise :class:`MeshError` if the arrays are inconsistent or unusable."""
        n = len(self.vertices)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise MeshError(f"vertices must be (N, 3), got {self.vertices.shape}")
        if n < 50:
            raise MeshError(f"mesh has only {n} vertices; a diaphragm needs at least 50")
        if not np.all(np.isfinite(self.vertices)):
            raise MeshError("mesh vertices contain NaN or Inf")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3 or len(self.faces) == 0:
            raise MeshError(f"faces must be a non-empty (F, 3) array, got {self.faces.shape}")
        if self.faces.min() < 0 or self.faces.max() >= n:
            raise MeshError("faces index vertices that do not exist")
        f = self.faces
        repeated = np.flatnonzero((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2])
                                  | (f[:, 0] == f[:, 2]))
        if len(repeated):   # no triangle: an edge of length 0, read as duplicate vertices
            row = int(repeated[0])
            raise MeshError(
                f"faces: {len(repeated)} face(s) name a vertex twice, which is no triangle "
                f"(the first, row {row}: {f[row].tolist()}); remove them, or prepare the "
                "mesh again with `taichi-diaphragm mesh prepare`")
        for name in ("sheet", "region", "loaded"):
            if getattr(self, name).shape != (n,):
                raise MeshError(f"{name} must have one entry per vertex ({n})")
        if not np.isin(self.sheet, (TOP, BOTTOM)).all():
            raise MeshError("sheet labels must be 0 (top) or 1 (bottom)")
        if self.region.min() < 0 or self.region.max() >= R.N_REGIONS:
            raise MeshError(f"region ids must be in 0..{R.N_REGIONS - 1}")
        if len(self.links):
            if self.links.min() < 0 or self.links.max() >= n:
                raise MeshError("links index vertices that do not exist")
            n_top = int((self.sheet == TOP).sum())
            if n_top in (0, n):
                raise MeshError(
                    f"'sheet' puts all {n} vertices on the {'top' if n_top else 'bottom'} "
                    f"sheet ({TOP if n_top else BOTTOM}), but 'links' holds "
                    f"{len(self.links)} links between the sheets: a two-sheet mesh needs "
                    "vertices on both (0 top, 1 bottom); prepare it again with "
                    "`taichi-diaphragm mesh prepare`")
            same = np.flatnonzero(self.sheet[self.links[:, 0]] == self.sheet[self.links[:, 1]])
            if len(same):
                a, b = (int(i) for i in self.links[same[0]])
                raise MeshError(
                    f"'links': {len(same)} of {len(self.links)} join two vertices of the same "
                    f"sheet (the first, row {same[0]}: vertices {a} and {b}, both on the "
                    f"{'top' if self.sheet[a] == TOP else 'bottom'} sheet); a link joins a "
                    "bottom-sheet vertex to a top-sheet one: prepare the mesh again with "
                    "`taichi-diaphragm mesh prepare`")
            self._check_links_run_upwards()

    def _check_links_run_upwards(self) -> None:
        """:class:`MeshError` unless every link is (bottom vertex, top vertex), as the
        model reads them (the bottom vertices under the load from the top ones)."""
        backwards = np.flatnonzero(self.sheet[self.links[:, 0]] == TOP)
        if not len(backwards):
            return
        count = (f"all {len(self.links)}" if len(backwards) == len(self.links)
                 else f"{len(backwards)}")
        raise MeshError(
            f"'links': {count} of {len(self.links)} run from the top sheet to the bottom "
            f"one (the first, row {backwards[0]}); a link is (bottom vertex, top vertex): "
            "swap the columns of those rows"
            + (", or, if 'sheet' has 0 and 1 the wrong way round, swap them there"
               if len(backwards) == len(self.links) else "")
            + "; or prepare the mesh again with `taichi-diaphragm mesh prepare`")

    def linked_fraction(self) -> float | None:
        """The share of bottom-sheet vertices that have a link to the top sheet, from the
        links themselves; None for a mesh without a bottom sheet."""
        bottom = self.sheet == BOTTOM
        if not bottom.any():
            return None
        ends = np.unique(self.links.ravel()) if len(self.links) else np.zeros(0, int)
        return float(bottom[ends].sum() / bottom.sum())

    def edges(self) -> np.ndarray:
        """Unique undirected mesh edges (E, 2), i < j, sorted."""
        f = self.faces
        e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        e.sort(axis=1)
        return np.unique(e, axis=0).astype(np.int32)

    def fingerprint(self) -> str:
        """12 hex digits of a SHA-256 over what the simulation takes from the mesh (the
        vertices, faces, sheets, regions, loaded vertices and links), not its name: two
        bundles of one name prepared with and without the lungs (another loaded area)
        differ in it, and so do the runs on them (status.yaml's ``mesh_fingerprint``)."""
        import hashlib

        h = hashlib.sha256()
        for a in (self.vertices, self.faces, self.sheet, self.region, self.loaded, self.links):
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()[:12]

    def region_counts(self) -> dict[str, int]:
        counts = np.bincount(self.region, minlength=R.N_REGIONS)
        return {R.REGION_NAMES[i]: int(c) for i, c in enumerate(counts)}

    # ------------------------------------------------------------------ I/O
    def save(self, path: str | os.PathLike) -> Path:
        """Write the bundle to ``path`` (.npz) atomically (temp file, then rename)."""
        path = Path(path)
        with atomic_write(path) as fh:
            np.savez_compressed(
                fh,
                format_version=np.int32(FORMAT_VERSION),
                vertices=self.vertices, faces=self.faces, sheet=self.sheet,
                region=self.region, loaded=self.loaded, links=self.links,
                region_names=np.array(R.REGION_NAMES),
                name=np.array(self.name), meta=np.array(json.dumps(self.meta)))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "DiaphragmMesh":
        """Read a bundle written by :meth:`save`; :class:`MeshError`, naming the file and
        the key, for anything that is not a usable bundle of this format."""
        path = Path(path)
        _check_is_npz(path)
        try:
            z = np.load(path, allow_pickle=False)
        except Exception as exc:  # noqa: BLE001 - turned into a clear message
            raise MeshError(f"{path}: not a readable mesh bundle (.npz): {exc}") from None
        with z:
            arrays = _read_arrays(z, path)
        _check_indices(arrays, len(arrays["vertices"]), path)
        meta = _read_meta(arrays.get("meta"), path)
        try:
            return cls(
                vertices=arrays["vertices"], faces=arrays["faces"], sheet=arrays["sheet"],
                region=arrays["region"], loaded=arrays["loaded"],
                links=arrays.get("links", np.zeros((0, 2), np.int32)),
                name=str(arrays["name"][()]) if "name" in arrays else path.stem,
                meta=meta,
            )
        except MeshError as exc:
            raise MeshError(f"{path}: {exc}") from None


# ------------------------------------------------------------------ bundle reading
#: what each array of a bundle must be: (dtype kinds allowed, number of dimensions, wording)
_ARRAYS = {
    "vertices": ("fiu", 2, "an (N, 3) array of numbers (mm)"),
    "faces": ("iu", 2, "an (F, 3) array of integer vertex indices"),
    "sheet": ("iu", 1, "one integer per vertex, 0 (top) or 1 (bottom)"),
    "region": ("iu", 1, f"one integer region id per vertex, 0..{R.N_REGIONS - 1}"),
    "loaded": ("biu", 1, "one bool per vertex"),
    "links": ("iu", 2, "an (M, 2) array of integer vertex indices"),
    "region_names": ("U", 1, "the region names, as text"),
    "name": ("U", 0, "text"),
    "meta": ("U", 0, "a JSON text"),
    "format_version": ("iu", 0, "an integer"),
}
_REQUIRED = ("vertices", "faces", "sheet", "region", "loaded")
_WRITE_AGAIN = "write the bundle again with `taichi-diaphragm mesh prepare` or DiaphragmMesh.save"


def _check_is_npz(path: Path) -> None:
    """An .npz is a zip archive: say so for anything else, before numpy offers to
    unpickle it."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(64)
    except OSError as exc:
        raise MeshError(f"{path}: cannot read the bundle ({exc.strerror})") from None
    if not head:
        raise MeshError(f"{path}: the file is empty; {_WRITE_AGAIN}")
    if head.startswith(b"\x93NUMPY"):
        raise MeshError(f"{path}: a single NumPy array (.npy data), not a mesh bundle; a "
                        f"bundle is an .npz archive of named arrays: {_WRITE_AGAIN}")
    if not head.startswith((b"PK\x03\x04", b"PK\x05\x06")):
        try:
            head.decode("utf-8")
            what = "this file is text"
        except UnicodeDecodeError:
            what = "this file does not start like one"
        raise MeshError(f"{path}: not a mesh bundle: an .npz is a zip archive of NumPy "
                        f"arrays and {what}; pass a bundle written by `taichi-diaphragm "
                        "mesh prepare` or DiaphragmMesh.save, or a surface file (.ply, "
                        ".obj, .stl, ...)")


def _read_arrays(z, path: Path) -> dict:
    """The bundle's known arrays, each checked for its kind and number of dimensions."""
    missing = [k for k in _REQUIRED if k not in z.files]
    if missing:
        raise MeshError(f"{path}: bundle lacks {missing} (it holds {sorted(z.files)}); "
                        f"{_WRITE_AGAIN}")
    out = {}
    for key, (kinds, ndim, wording) in _ARRAYS.items():
        if key not in z.files:
            continue
        try:
            a = z[key]
        except ValueError as exc:
            if "allow_pickle" not in str(exc):
                raise MeshError(f"{path}: key {key!r} cannot be read ({exc}); "
                                f"{_WRITE_AGAIN}") from None
            raise MeshError(f"{path}: key {key!r} holds Python objects (pickled data), which "
                            f"a bundle never does and which are not loaded, for safety: it "
                            f"must be {wording}; {_WRITE_AGAIN}") from None
        except Exception as exc:  # noqa: BLE001 - a damaged member (zip, zlib, EOF)
            raise MeshError(f"{path}: key {key!r} cannot be read ({type(exc).__name__}: "
                            f"{exc}); the file is damaged: {_WRITE_AGAIN}") from None
        if not isinstance(a, np.ndarray):  # a zip member that is not an .npy array
            raise MeshError(f"{path}: key {key!r} is not a NumPy array (.npy) in the "
                            f"archive; it must be {wording}; {_WRITE_AGAIN}")
        cols = {"vertices": 3, "faces": 3, "links": 2}.get(key)
        if a.dtype.kind not in kinds or a.ndim != ndim or (cols and a.shape[1] != cols):
            raise MeshError(f"{path}: key {key!r} must be {wording}, got "
                            f"{'a scalar' if a.ndim == 0 else f'shape {a.shape}'} of "
                            f"{a.dtype}; {_WRITE_AGAIN}")
        out[key] = a
    if "format_version" in out:
        version = int(out["format_version"])
        if version > FORMAT_VERSION:
            raise MeshError(f"{path}: key 'format_version' is {version}, a newer bundle "
                            f"format than this version of taichi_diaphragm reads (up to "
                            f"{FORMAT_VERSION}); upgrade taichi_diaphragm, or prepare the "
                            "bundle again with this version")
        if version < 1:
            raise MeshError(f"{path}: key 'format_version' is {version}, not a bundle "
                            f"format (this version writes {FORMAT_VERSION}); {_WRITE_AGAIN}")
    if "region_names" in out:
        names = tuple(str(s) for s in out["region_names"])
        if names != R.REGION_NAMES:
            raise MeshError(f"{path}: bundle's region names {names} differ from this "
                            f"version's {R.REGION_NAMES}")
    return out


def _check_indices(arrays: dict, n: int, path: Path) -> None:
    """Integer arrays in range, before they are cast to their narrower types."""
    def first_bad(a, ok):
        bad = np.flatnonzero(~ok.reshape(len(a), -1).all(axis=1)) if len(a) else []
        return (int(bad[0]), a[bad[0]].tolist(), len(bad)) if len(bad) else None

    for key in ("faces", "links"):
        a = arrays.get(key)
        if a is None:
            continue
        bad = first_bad(a, (a >= 0) & (a < n))
        if bad:
            row, val, count = bad
            raise MeshError(f"{path}: key {key!r}: {count} row(s) index vertices that do not "
                            f"exist (the first, row {row}: {val}; the bundle has {n} "
                            f"vertices, numbered from 0); {_WRITE_AGAIN}")
    for key, lo, hi in (("sheet", 0, 1), ("region", 0, R.N_REGIONS - 1), ("loaded", 0, 1)):
        a = arrays[key]
        if a.dtype.kind == "b" or not len(a):
            continue
        bad = first_bad(a, (a >= lo) & (a <= hi))
        if bad:
            row, val, count = bad
            raise MeshError(f"{path}: key {key!r}: {count} value(s) outside {lo}..{hi} (the "
                            f"first: {val} at vertex {row}); {_WRITE_AGAIN}")


#: meta keys the simulator reads: (check, what is allowed)
_META_NUMBERS = {
    "thickness_mm": (lambda v: 0 < v <= 50, "the sheet spacing in mm, a number above 0 "
                     "and at most 50 (3 is used when the key is absent)"),
    "linked_fraction": (lambda v: 0 <= v <= 1, "a number from 0 to 1"),
}


def _read_meta(a: np.ndarray | None, path: Path) -> dict:
    if a is None:
        return {}
    try:
        meta = json.loads(str(a[()]))
    except json.JSONDecodeError as exc:
        raise MeshError(f"{path}: key 'meta' is not valid JSON ({exc.msg} at line "
                        f"{exc.lineno}, column {exc.colno}); fix it, or {_WRITE_AGAIN}") from None
    if not isinstance(meta, dict):
        raise MeshError(f"{path}: key 'meta' must be a JSON object ({{...}}), got "
                        f"{type(meta).__name__}; fix it, or {_WRITE_AGAIN}")
    for key, (ok, allowed) in _META_NUMBERS.items():
        if key not in meta:
            continue
        v = meta[key]
        if (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
                or not ok(v)):
            raise MeshError(f"{path}: meta {key!r} is {v!r}; it must be {allowed}: fix or "
                            "remove it")
    return meta
