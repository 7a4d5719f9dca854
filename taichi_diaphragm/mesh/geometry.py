"""Triangle-mesh geometry that the loaders, the model and the renderer share (NumPy).

A face (a, b, c) has the normal (b - a) x (c - a): its length is twice the face's area,
and it points to the side from which the corners run anticlockwise.
"""

from __future__ import annotations

import numpy as np


def _face_cross(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(F, 3) (b - a) x (c - a) of every face."""
    return np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])


def _unit_rows(a: np.ndarray) -> np.ndarray:
    """Rows of ``a`` scaled to unit length; zero rows stay zero."""
    return a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-300)


def face_normals(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F, 3) unit face normals and (F,) face areas |(b - a) x (c - a)| / 2 (mm^2); a
    degenerate face has a zero normal."""
    cross = _face_cross(v, f)
    twice_area = np.linalg.norm(cross, axis=1)
    return cross / np.maximum(twice_area, 1e-300)[:, None], 0.5 * twice_area


def vertex_areas(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(N,) area of each vertex: a third of each adjacent face's (mm^2)."""
    _, area = face_normals(v, f)
    return np.bincount(f.ravel(), weights=np.repeat(area / 3.0, 3), minlength=len(v))


def vertex_normals(v: np.ndarray, f: np.ndarray, weighted: bool = True) -> np.ndarray:
    """(N, 3) unit vertex normals: the sum of the adjacent faces' normals, each
    weighted by its face's area (``weighted``) or of unit length (not); zero where they
    cancel or where a vertex is in no face."""
    fn = _face_cross(v, f) if weighted else face_normals(v, f)[0]
    vn = np.zeros((len(v), 3))
    for corner in range(3):
        vn += np.stack([np.bincount(f[:, corner], fn[:, k], len(v)) for k in range(3)], 1)
    return _unit_rows(vn)
