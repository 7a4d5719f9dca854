"""Painting regions: pick the surface under the cursor, brush, undo, save (no window).

The thesis names an in-simulator selection tool as the ideal (section 10.1). A stroke
assigns one region to every vertex within the brush radius of the picked surface point
(both sheets, since they share the label); each stroke can be undone. The labels go to
the running simulation with :meth:`Simulation.set_regions` and back to the bundle with
:meth:`PaintSession.save`.
"""
from __future__ import annotations

import math
import os

import numpy as np

from ..mesh.bundle import DiaphragmMesh
from ..views import camera_basis


def camera_ray(cursor, pose, fov_deg: float, aspect: float):
    """World ray (origin, unit direction) through window point ``cursor`` (0..1, y up).

    ``pose`` = (position, target, up) of a perspective camera with vertical field of
    view ``fov_deg``; ``aspect`` = width / height.
    """
    pos, tgt, up = (np.asarray(v, dtype=np.float64) for v in pose)
    back, right, true_up = camera_basis(pos - tgt, up)
    forward = -back
    th = math.tan(math.radians(fov_deg) / 2.0)
    u, v = 2.0 * cursor[0] - 1.0, 2.0 * cursor[1] - 1.0
    d = forward + u * th * aspect * right + v * th * true_up
    return pos, d / np.linalg.norm(d)


def pick(positions: np.ndarray, faces: np.ndarray, origin, direction):
    """The first surface point hit by the ray, or None (trimesh's ray queries)."""
    import trimesh

    mesh = trimesh.Trimesh(positions, faces, process=False)
    locs, _, _ = mesh.ray.intersects_location([origin], [direction], multiple_hits=True)
    if len(locs) == 0:
        return None
    return locs[np.argmin(np.linalg.norm(locs - np.asarray(origin), axis=1))]


def brush(positions: np.ndarray, centre, radius_mm: float) -> np.ndarray:
    """Indices of the vertices within ``radius_mm`` of ``centre``."""
    return np.flatnonzero(np.linalg.norm(positions - np.asarray(centre), axis=1) <= radius_mm)


class PaintSession:
    """Region labels being edited, with an undo stack of strokes."""

    def __init__(self, region: np.ndarray):
        self.region = np.array(region, dtype=np.int16)
        self._undo: list[tuple[np.ndarray, np.ndarray]] = []

    def paint(self, indices: np.ndarray, region_id: int) -> int:
        """Assign ``region_id`` to ``indices``; returns how many labels changed."""
        indices = np.asarray(indices, dtype=np.int64)
        changed = indices[self.region[indices] != region_id]
        if len(changed):
            self._undo.append((changed, self.region[changed].copy()))
            self.region[changed] = region_id
        return len(changed)

    def undo(self) -> bool:
        if not self._undo:
            return False
        idx, old = self._undo.pop()
        self.region[idx] = old
        return True

    def save(self, mesh: DiaphragmMesh, path: str | os.PathLike):
        """Write ``mesh`` with the painted labels to the bundle ``path`` (atomically)."""
        out = DiaphragmMesh(vertices=mesh.vertices, faces=mesh.faces, sheet=mesh.sheet,
                            region=self.region, loaded=mesh.loaded, links=mesh.links,
                            name=mesh.name, meta={**mesh.meta, "painted": True})
        return out.save(path)
