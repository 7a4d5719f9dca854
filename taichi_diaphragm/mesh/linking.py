"""Links between the two sheets of a diaphragm mesh (thesis Algorithm 3).

For every bottom-sheet vertex a ray is cast along its vertex normal; if it hits a
top-sheet face, the bottom vertex is linked to that face's three vertices.
"""
from __future__ import annotations

import numpy as np
import trimesh

from .bundle import BOTTOM, TOP
from .geometry import vertex_normals


def link_sheets(vertices: np.ndarray, faces: np.ndarray, sheet: np.ndarray,
                max_distance: float = 12.0) -> tuple[np.ndarray, float]:
    """Link each bottom vertex to the three vertices of the top face its normal ray hits.

    Exactly what is done: the vertex normal of a bottom vertex is the normalised mean of
    the unit normals of its adjacent *bottom* faces (by the mesh convention these point
    caudally, away from the top sheet).  Two rays are cast from the vertex, along
    ``-normal`` (where the top sheet lies for a correctly oriented mesh) and along
    ``+normal`` (so that a mesh with flipped bottom faces still links), with
    ``trimesh.Trimesh(top faces).ray.intersects_location(..., multiple_hits=False)``.
    Of the hits, the nearest within ``max_distance`` (mm) is kept; the bottom vertex is
    then linked to the three vertices of the hit top face.  A vertex whose rays both
    miss (a ray through an exact top vertex or boundary edge can slip through) is tried
    once more from a point a quarter of the way towards the mean of its bottom-sheet
    neighbours, same directions.  Bottom vertices still without a hit stay unlinked.
    The queries run per spatial tile (bottom vertices in a cube of side
    ``max(max_distance, 3 mean edges)`` against the top faces near that cube), which
    gives the same nearest hits within ``max_distance`` and keeps queries small.

    Args:
        vertices: (N, 3) positions.
        faces: (F, 3) triangles of both sheets.
        sheet: (N,) ``TOP`` / ``BOTTOM`` labels.
        max_distance: longest accepted ray length (use a few sheet thicknesses).

    Returns:
        links: (M, 2) int32 rows (bottom vertex, top vertex), three per linked vertex.
        linked_fraction: linked bottom vertices / all bottom vertices.
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    sheet = np.asarray(sheet)
    is_top = sheet == TOP
    top_faces = F[np.all(is_top[F], axis=1)]
    bot_faces = F[np.all(sheet[F] == BOTTOM, axis=1)]
    bottom = np.nonzero(sheet == BOTTOM)[0]
    if len(bottom) == 0 or len(top_faces) == 0:
        return np.zeros((0, 2), np.int32), 0.0
    normals = vertex_normals(V, bot_faces, weighted=False)[bottom]
    # Spatial tiles keep each trimesh query small (without embree, trimesh tests every
    # ray against the faces its line's bounding box touches): the rays of the bottom
    # vertices in one cube are cast against the top faces within ``max_distance`` of it.
    e = V[top_faces[:, 0]] - V[top_faces[:, 1]]
    mean_edge = float(np.linalg.norm(e, axis=1).mean())
    cell = max(max_distance, 3.0 * mean_edge)
    origin = V[bottom].min(axis=0)
    key = np.floor((V[bottom] - origin) / cell).astype(np.int64)
    key_id = np.unique(key, axis=0, return_inverse=True)[1].ravel()
    order = np.argsort(key_id, kind="stable")
    splits = np.nonzero(np.diff(key_id[order]))[0] + 1
    fc = V[top_faces].mean(axis=1)
    fr = np.linalg.norm(V[top_faces] - fc[:, None], axis=2).max(axis=1)
    best_d = np.full(len(bottom), np.inf)
    best_f = np.full(len(bottom), -1, np.int64)
    # neighbour means, for the retry of rays that slip past an edge or vertex
    be = np.concatenate([bot_faces[:, [0, 1]], bot_faces[:, [1, 2]], bot_faces[:, [2, 0]]])
    nb_sum = np.zeros_like(V)
    np.add.at(nb_sum, be[:, 0], V[be[:, 1]])
    np.add.at(nb_sum, be[:, 1], V[be[:, 0]])
    nb_cnt = np.bincount(be[:, 0], minlength=len(V)) + np.bincount(be[:, 1], minlength=len(V))
    nb_mean = nb_sum / np.maximum(nb_cnt, 1)[:, None]
    groups = np.split(order, splits)
    for retry in (False, True):
        for grp in groups:
            if retry:  # a ray that slipped past an edge: start a quarter-way inward
                grp = grp[best_f[grp] < 0]
                if len(grp) == 0:
                    continue
            o_all = V[bottom[grp]]
            if retry:
                o_all = o_all + 0.25 * (nb_mean[bottom[grp]] - o_all)
            lo = o_all.min(axis=0) - max_distance
            hi = o_all.max(axis=0) + max_distance
            near = np.nonzero(np.all((fc + fr[:, None] >= lo) & (fc - fr[:, None] <= hi),
                                     axis=1))[0]
            if len(near) == 0:
                continue
            tmesh = trimesh.Trimesh(V, top_faces[near], process=False)
            for sign in (-1.0, 1.0):
                loc, ray_idx, tri_idx = tmesh.ray.intersects_location(
                    o_all, sign * normals[grp], multiple_hits=False)
                if len(ray_idx) == 0:
                    continue
                dist = np.linalg.norm(loc - o_all[ray_idx], axis=1)
                gi = grp[ray_idx]
                better = (dist <= max_distance) & (dist < best_d[gi])
                best_d[gi[better]] = dist[better]
                best_f[gi[better]] = near[tri_idx[better]]
    hit = best_f >= 0
    b = bottom[hit]
    tv = top_faces[best_f[hit]]
    links = np.stack([np.repeat(b, 3), tv.ravel()], axis=1).astype(np.int32)
    return links, float(hit.mean())
