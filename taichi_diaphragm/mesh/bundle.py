"""The mesh bundle: geometry, sheets, regions and surface links, saved as one NPZ.

Everything here is NumPy; nothing imports Taichi.
"""
from __future__ import annotations

import json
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
        for name in ("sheet", "region", "loaded"):
            if getattr(self, name).shape != (n,):
                raise MeshError(f"{name} must have one entry per vertex ({n})")
        if not np.isin(self.sheet, (TOP, BOTTOM)).all():
            raise MeshError("sheet labels must be 0 (top) or 1 (bottom)")
        if self.region.min() < 0 or self.region.max() >= R.N_REGIONS:
            raise MeshError(f"region ids must be in 0..{R.N_REGIONS - 1}")
        if len(self.links) and (self.links.min() < 0 or self.links.max() >= n):
            raise MeshError("links index vertices that do not exist")

    def edges(self) -> np.ndarray:
        """Unique undirected mesh edges (E, 2), i < j, sorted."""
        f = self.faces
        e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        e.sort(axis=1)
        return np.unique(e, axis=0).astype(np.int32)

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
        """Read a bundle written by :meth:`save`."""
        path = Path(path)
        try:
            z = np.load(path, allow_pickle=False)
        except Exception as exc:  # noqa: BLE001 - turned into a clear message
            raise MeshError(f"{path}: not a readable mesh bundle (.npz): {exc}") from None
        with z:
            missing = {"vertices", "faces", "sheet", "region", "loaded"} - set(z.files)
            if missing:
                raise MeshError(f"{path}: bundle lacks {sorted(missing)}")
            names = tuple(str(s) for s in z["region_names"]) if "region_names" in z.files else R.REGION_NAMES
            if names != R.REGION_NAMES:
                raise MeshError(f"{path}: bundle's region names {names} differ from this version's")
            return cls(
                vertices=z["vertices"], faces=z["faces"], sheet=z["sheet"],
                region=z["region"], loaded=z["loaded"],
                links=z["links"] if "links" in z.files else np.zeros((0, 2), np.int32),
                name=str(z["name"]) if "name" in z.files else path.stem,
                meta=json.loads(str(z["meta"])) if "meta" in z.files else {},
            )
