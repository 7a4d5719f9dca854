"""Preparing a simulation-ready bundle from an anatomical surface (e.g. BodyParts3D).

:func:`prepare_mesh` turns a raw diaphragm surface into a :class:`DiaphragmMesh`:

1. **Load and clean** (the pieces of :mod:`taichi_diaphragm.mesh.io`): duplicate
   vertices merged, degenerate/duplicate faces dropped, then either the largest
   connected component is kept (a *thin closed shell*, sheets joined at the rim, like
   BodyParts3D) or, when the two largest components are of similar size (the smaller
   has at least half the faces of the larger, together at least 90 % of all faces) and
   one lies above the other, both are kept as *two separate sheets* (as in the
   thesis). A shell is oriented outward; of two sheets the upper one is wound so its
   normals point cranially and the lower one caudally.
2. **Remesh** isotropically to ``target_edge_mm`` with pymeshlab
   (``meshing_isotropic_explicit_remeshing``, ``PureValue(target)``, crease angle
   ``feature_deg`` = 90 deg so that only the rim fold is kept as a feature: at the default 30
   deg the remesher keeps many slivers along slightly creased lines of a decimated mesh).
   pymeshlab is optional (``pip install 'taichi-diaphragm[mesh]'``); ``target_edge_mm=0``
   skips remeshing. Vertices closer than a quarter of the target are then merged
   (the remesher leaves a few 0.1-0.5 mm edges by the holes' borders, which a deep breath
   strains many-fold), non-manifold edges/vertices repaired, and a 3-iteration remeshing
   pass relaxes the result, which is cleaned again.
3. **Sheets**: a shell must be thin: at least :data:`MIN_THIN_FRACTION` of its faces must
   have a face facing them across the wall within 6 % of the extent
   (:func:`io.pair_faces`); then :func:`io.split_sheets`. Two sheets are their
   components. Then :func:`link_sheets` (thesis Algorithm 3).
4. **Regions** (:func:`label_prepared_regions`), all per vertex, both sheets:

   * **lumbar**: the crura tips, :func:`io.label_regions`' rule (medial, posterior,
     within 20 mm of the lowest point of each crus).
   * **costal R7..L12**: with ``bones_dir``: vertices within ``attach_distance_mm``
     (15 mm) of rib 7..12 or of costal cartilage 7 of their side (``ribNN_S.ply``,
     ``costal_cartilage07_S.ply``, which in BodyParts3D is the whole costal margin,
     cartilages 7-10), and within ``rim_band_mm`` (12 mm) of the rim (the fold where the
     sheets meet, or the boundary of two separate sheets), so that the zone of
     apposition higher up the ribs stays free (the *outer* rim: rim vertices at an
     elliptical radius above 0.6 of the half extents, not the borders of the foramina
     near the top). A vertex takes the rib whose surface is
     nearest; a cartilage point counts for the rib (7-10, same side) nearest to it.
     BodyParts3D has costal cartilages 1-7 only, so the rim between cartilage 7's
     lateral end and rib 10 lies 25-50 mm from any bone; there, rim-band vertices whose
     nearest rib is 8 or 9 (ribs whose ``costal_cartilageNN_S.ply`` is missing) attach
     to that rib up to ``cartilage_gap_mm`` (50 mm) away, standing in for the missing
     cartilages, so the costal attachment runs round the rim without a 60 mm gap.
     Without bones: :func:`io.label_regions`' geometric rim band split by azimuth.
   * **sternal**: with bones, rim-band vertices within ``attach_distance_mm`` of the
     xiphoid, nearer to it than to any rib; else the anterior midline rim band.
   * **central tendon**: a boomerang in the horizontal plane: vertices within a
     half-width (``0.19 Lx`` in the middle, ``0.13 Lx`` at the tips) of a circular arc
     whose centre lies ``0.30 Ly`` behind the midpoint between the two dome apexes
     (``L`` the extents), radius ``0.30 Ly``, spanning +-100 deg around the anterior
     direction (so the middle leaflet lies just in front of the midpoint and the two
     side leaflets reach back towards the apexes), restricted to the upper part
     (``z`` above ``z_min + 0.55 Lz``) and at least ``tendon_margin_mm`` (20 mm)
     from any attachment.
   * **muscle**: the rest. Then :func:`io.erode_attachments`: no edge joins two
     attachment groups, or an attachment and the tendon.

5. **Loaded** (breath load): top-sheet, non-attachment vertices under the lungs. With
   ``lungs``: the lung surface, sampled at about one point per mm^2, has a point within
   ``lung_ray_radius_mm`` (5 mm) horizontally of the vertex and between 0 and
   ``lung_ray_mm`` (80 mm) above it: a vertical ray of that thickness, cast upwards,
   meets a lung. Without lungs: :func:`io.label_regions`' rule.

Unusable input raises :class:`MeshError` saying why.
"""
from __future__ import annotations

import os

import time
from pathlib import Path
from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from .. import regions as R
from . import io as mio
from .bundle import TOP, DiaphragmMesh, MeshError
from .geometry import face_normals, vertex_areas
from .linking import link_sheets

#: Fewest vertices a prepared mesh may have (after remeshing).
MIN_PREPARED_VERTICES = 500
#: Share of faces of a shell that must face another face across a thin wall.
MIN_THIN_FRACTION = 0.5
#: Most faces remeshing may aim at (estimated from the area before it starts): about a
#: million vertices, the largest meshes benchmarked; a 0.01 mm edge on BodyParts3D
#: would ask for some 3e9 and exhaust the memory.
MAX_PREPARED_FACES = 2_000_000
MESH_EXTRA_HINT = "pip install 'taichi-diaphragm[mesh]'"
COSTAL_MARGIN_RIBS = (7, 8, 9, 10)
#: the patient's sides, in the order of :data:`regions.SIDES`, for messages
SIDE_NAMES = ("right", "left")

__all__ = ["prepare_mesh", "label_prepared_regions", "quality", "format_report",
           "load_bones", "MIN_PREPARED_VERTICES"]


# ---------------------------------------------------------------------- quality
def quality(vertices: np.ndarray, faces: np.ndarray) -> dict:
    """Edge lengths (mm) and smallest-angle statistics of a triangle mesh."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    e = mio._edges(f)
    el = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    t = v[f]
    a = np.linalg.norm(t[:, 1] - t[:, 2], axis=1)
    b = np.linalg.norm(t[:, 2] - t[:, 0], axis=1)
    c = np.linalg.norm(t[:, 0] - t[:, 1], axis=1)

    def ang(x, y, z):  # angle opposite x
        cos = (y * y + z * z - x * x) / np.maximum(2 * y * z, 1e-300)
        return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))

    amin = np.minimum(np.minimum(ang(a, b, c), ang(b, c, a)), ang(c, a, b))
    return {
        "vertices": int(len(v)), "faces": int(len(f)),
        "edge_min_mm": float(el.min()), "edge_median_mm": float(np.median(el)),
        "edge_max_mm": float(el.max()),
        "min_angle_p5_deg": float(np.percentile(amin, 5)),
        "share_min_angle_below_10deg": float(np.mean(amin < 10.0)),
    }


# ---------------------------------------------------------------------- loading
def _components_plan(tm, path: Path) -> tuple[str, np.ndarray]:
    """('shell', keep mask) or ('two_sheets', component label 0=upper/1=lower per kept face)."""
    fcomp = mio.face_components(tm.faces, len(tm.vertices))
    counts = np.bincount(fcomp)
    order = np.argsort(counts)[::-1]
    nF = len(fcomp)
    if len(order) >= 2:
        a, b = order[0], order[1]
        if counts[b] >= 0.5 * counts[a] and counts[a] + counts[b] >= 0.9 * nF:
            v = np.asarray(tm.vertices)
            f = np.asarray(tm.faces)
            va, vb = np.unique(f[fcomp == a]), np.unique(f[fcomp == b])
            lo = np.maximum(v[va, :2].min(0), v[vb, :2].min(0))
            hi = np.minimum(v[va, :2].max(0), v[vb, :2].max(0))
            span = np.ptp(v[:, :2], axis=0)
            overlap = np.all(hi - lo > 0.5 * span)
            za, zb = v[va, 2].mean(), v[vb, 2].mean()
            if overlap and za != zb:
                upper, lower = (a, b) if za > zb else (b, a)
                lab = np.full(nF, -1)
                lab[fcomp == upper] = 0
                lab[fcomp == lower] = 1
                return "two_sheets", lab
    big = order[0]
    if counts[big] < 0.5 * nF:
        raise MeshError(
            f"{path}: the mesh falls apart into {len(counts)} pieces, the largest holding only "
            f"{100 * counts[big] / nF:.0f}% of the faces; it is damaged beyond repair here: "
            "give one closed thin shell or two sheets (superior above inferior)")
    return "shell", fcomp == big


def _orient_sheets(tm, comp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two separate sheets: fix winding per sheet, upper normals up, lower normals down.
    Returns vertices, faces, per-face sheet (0 upper / 1 lower)."""
    import trimesh

    v = np.asarray(tm.vertices, np.float64)
    out_f, out_s = [], []
    for s in (0, 1):
        sub = trimesh.Trimesh(v, np.asarray(tm.faces)[comp == s], process=False)
        trimesh.repair.fix_winding(sub)
        f = np.asarray(sub.faces, np.int64)
        n, area = face_normals(v, f)
        nz = float((n[:, 2] * area).sum())
        if (s == 0 and nz < 0) or (s == 1 and nz > 0):
            f = f[:, ::-1]
        out_f.append(f)
        out_s.append(np.full(len(f), s))
    faces = np.concatenate(out_f)
    return v, np.ascontiguousarray(faces, np.int32), np.concatenate(out_s)


def _load_clean(path: Path, min_vertices: int):
    tm = mio.read_surface(path)
    tm = mio.merge_and_drop_degenerate(tm, path)
    mode, lab = _components_plan(tm, path)
    if mode == "shell":
        mio.keep_faces(tm, lab)
        mio.check_size(tm, path, min(min_vertices, mio.MIN_VERTICES))
        v, f = mio.orient_outward(tm)
        return mode, v, f, None
    keep = lab >= 0
    mio.keep_faces(tm, keep)
    mio.check_size(tm, path, min(min_vertices, mio.MIN_VERTICES))
    v, f, fs = _orient_sheets(tm, lab[keep])
    return mode, v, f, fs


def _remesh(v, f, target: float, iterations: int, feature_deg: float):
    try:
        import pymeshlab
    except ImportError:
        raise MeshError(
            "remeshing needs pymeshlab, which is not installed: "
            f"{MESH_EXTRA_HINT} (or pass --target-edge 0 / target_edge_mm=0 to skip remeshing)"
        ) from None
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.asarray(v, np.float64),
                               face_matrix=np.asarray(f, np.int32)))
    try:
        ms.meshing_isotropic_explicit_remeshing(
            iterations=int(iterations), targetlen=pymeshlab.PureValue(float(target)),
            featuredeg=float(feature_deg))
        # the remesher leaves a few edges of 0.1-0.5 mm next to the holes' borders,
        # which a breath strains many-fold: merge vertices closer than a quarter of the
        # target, repair what that makes non-manifold, and relax with a short pass
        ms.meshing_merge_close_vertices(threshold=pymeshlab.PureValue(0.25 * float(target)))
        ms.meshing_repair_non_manifold_edges()
        ms.meshing_repair_non_manifold_vertices()
        ms.meshing_re_orient_faces_coherently()
        ms.meshing_isotropic_explicit_remeshing(
            iterations=3, targetlen=pymeshlab.PureValue(float(target)),
            featuredeg=float(feature_deg))
    except Exception as exc:  # noqa: BLE001 - pymeshlab raises its own types
        raise MeshError(f"pymeshlab could not remesh the surface ({exc})") from None
    m = ms.current_mesh()
    return np.asarray(m.vertex_matrix(), np.float64), np.asarray(m.face_matrix(), np.int64)


# ---------------------------------------------------------------------- bones, lungs
def _sample_surface(tm, per_mm2: float = 1.0, seed: int = 0) -> np.ndarray:
    import trimesh

    n = int(np.clip(tm.area * per_mm2, 200, 400_000))
    pts, _ = trimesh.sample.sample_surface(tm, n, seed=seed)
    return np.vstack([np.asarray(tm.vertices), pts])


def load_bones(bones_dir: str | os.PathLike) -> dict:
    """Point samples of the attachment bones: ``{'points', 'label', 'rib_points'}``.

    ``label`` per point: a costal region id (ribs 7-12; costal cartilage 7 points take
    the rib 7-10 of their side nearest to them) or ``R.STERNAL`` (xiphoid).
    ``rib_points``: ``{region id: points of that rib alone}`` for distance checks.
    """
    import trimesh

    d = Path(bones_dir)
    mio.check_folder(d, mio.BONES_FOLDER, "bones folder not found")
    pts, lab, rib_points, bridged = [], [], {}, {}
    read_vertices = []

    def read(p: Path):
        try:
            m = trimesh.load(str(p), process=False)
        except Exception as exc:  # noqa: BLE001
            raise MeshError(f"{p}: unreadable bone mesh ({exc})") from None
        if isinstance(m, trimesh.Scene):
            m = trimesh.util.concatenate(list(m.dump()))
        if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
            raise MeshError(f"{p}: bone file holds no triangles")
        read_vertices.append((p, mio.context_vertices(m, p)[0]))
        return m

    for side in R.SIDES:
        for rib in R.COSTAL_RIBS:
            p = d / f"rib{rib:02d}_{side}.ply"
            if not p.is_file():
                continue
            q = _sample_surface(read(p))
            rid = R.costal_region(side, rib)
            rib_points[rid] = q
            pts.append(q)
            lab.append(np.full(len(q), rid))
        cart = d / f"costal_cartilage07_{side}.ply"
        margin = [R.costal_region(side, r) for r in COSTAL_MARGIN_RIBS
                  if R.costal_region(side, r) in rib_points]
        if cart.is_file() and margin:
            q = _sample_surface(read(cart))
            rp = np.vstack([rib_points[r] for r in margin])
            rl = np.concatenate([np.full(len(rib_points[r]), r) for r in margin])
            near = rl[cKDTree(rp).query(q)[1]]
            pts.append(q)
            lab.append(near)
            for r in margin:  # the cartilage counts as part of its rib
                rib_points[r] = np.vstack([rib_points[r], q[near == r]])
        # ribs whose costal cartilage is not in the folder (BodyParts3D has 1-7 only:
        # 8 and 9 reach the costal margin through cartilages it lacks)
        bridged[side] = [R.costal_region(side, r) for r in (8, 9)
                         if R.costal_region(side, r) in rib_points
                         and not (d / f"costal_cartilage{r:02d}_{side}.ply").is_file()]
    xi = d / "xiphoid.ply"
    if xi.is_file():
        q = _sample_surface(read(xi), per_mm2=4.0)
        pts.append(q)
        lab.append(np.full(len(q), R.STERNAL))
    if not rib_points:
        raise MeshError(f"{d}: no rib files (rib07_L.ply ... rib12_R.ply) in the bones folder")
    mio.check_context_scale(read_vertices, d, "bones")
    _check_ribs_of_both_sides(rib_points, d)
    return {"points": np.vstack(pts), "label": np.concatenate(lab).astype(np.int16),
            "rib_points": rib_points, "bridged": sorted(sum(bridged.values(), [])),
            "dir": str(d)}


def _rib_file(region_id: int) -> str:
    """The bone file of a costal region's rib: ``rib07_L.ply`` for costal_L7."""
    side, rib = R.costal_side_rib(region_id)
    return f"rib{rib:02d}_{side}.ply"


def _check_ribs_of_both_sides(rib_points: dict, folder: Path) -> None:
    """:class:`MeshError` unless the bones folder has a rib 7-12 of each side: the
    costal attachment of a side without one would be left out, and the diaphragm would
    hang from the other side alone."""
    for side, name in zip(R.SIDES, SIDE_NAMES):
        if not any(R.costal_side_rib(r)[0] == side for r in rib_points):
            found = ", ".join(_rib_file(r) for r in sorted(rib_points))
            raise MeshError(
                f"{folder}: no rib of the patient's {name} side (rib07_{side}.ply ... "
                f"rib12_{side}.ply); it has {found}: give ribs 7-12 and "
                f"costal_cartilage07 of both sides, or leave out --bones to place the "
                "costal attachments geometrically")


def _check_costal_sides(region: np.ndarray, rib_points: dict, path: Path,
                        attach_distance_mm: float) -> None:
    """:class:`MeshError` unless both sides have costal vertices (after labelling
    from bones), saying which ribs the side had."""
    for side, name in zip(R.SIDES, SIDE_NAMES):
        ribs = [r for r in sorted(rib_points) if R.costal_side_rib(r)[0] == side]
        if not np.isin(region, ribs).any():
            raise MeshError(
                f"{path}: no costal attachment on the patient's {name} side: no rim vertex "
                f"within {attach_distance_mm:g} mm of {', '.join(_rib_file(r) for r in ribs)}; "
                f"check the bones are in the diaphragm's frame, and give ribs 7-12 and "
                f"costal_cartilage07_{side}.ply (the costal margin) of that side")


def _read_lungs(lungs: str | os.PathLike) -> np.ndarray:
    p = Path(lungs)
    mio.check_file(p, "a lung mesh file: --lungs takes one surface file (.ply, .obj, ...)",
                   "lungs file not found")
    tm = mio.read_surface(p)
    mio.check_context_scale([(p, mio.context_vertices(tm, p)[0])], p, "lungs")
    return _sample_surface(tm, per_mm2=1.0)


def under_lungs(vertices: np.ndarray, lung_points: np.ndarray, *, ray_mm: float = 80.0,
                radius_mm: float = 5.0) -> np.ndarray:
    """Bool per vertex: a lung point lies within ``radius_mm`` horizontally and between
    0 and ``ray_mm`` above the vertex (a thick vertical ray cast upwards)."""
    tree = cKDTree(lung_points[:, :2])
    hits = tree.query_ball_point(vertices[:, :2], r=radius_mm)
    out = np.zeros(len(vertices), bool)
    lz = lung_points[:, 2]
    for i, h in enumerate(hits):
        if h:
            dz = lz[h] - vertices[i, 2]
            out[i] = bool(np.any((dz >= 0) & (dz <= ray_mm)))
    return out


# ---------------------------------------------------------------------- regions
def _tendon_mask(v: np.ndarray, sheet: np.ndarray) -> tuple[np.ndarray, dict]:
    ext = np.ptp(v, axis=0)
    cx = v[:, 0].mean()
    dx = v[:, 0] - cx
    tops = []
    for side in (dx < 0, dx >= 0):
        sel = np.nonzero(side & (sheet == TOP) & (np.abs(dx) > 0.1 * ext[0]))[0]
        if len(sel) == 0:
            sel = np.nonzero(side)[0]
        tops.append(v[sel[np.argmax(v[sel, 2])]])
    mid = 0.5 * (tops[0][:2] + tops[1][:2])
    radius = 0.30 * ext[1]
    centre = mid + np.array([0.0, radius])          # behind the midpoint (+Y posterior)
    half_span = np.radians(100.0)
    hw_mid, hw_tip = 0.19 * ext[0], 0.13 * ext[0]
    d = v[:, :2] - centre
    rho = np.hypot(d[:, 0], d[:, 1])
    ang = np.arctan2(d[:, 0], -d[:, 1])              # 0 = anterior (-Y) of the centre
    u = np.clip(np.abs(ang) / half_span, 0.0, 1.0)
    hw = hw_mid + (hw_tip - hw_mid) * u ** 2
    on_arc = np.abs(ang) <= half_span
    end_ang = np.sign(ang) * half_span
    ends = centre + radius * np.stack([np.sin(end_ang), -np.cos(end_ang)], axis=1)
    dist = np.where(on_arc, np.abs(rho - radius), np.linalg.norm(v[:, :2] - ends, axis=1))
    upper = v[:, 2] > v[:, 2].min() + 0.55 * ext[2]
    info = {"tendon_arc_centre_xy": [float(c) for c in centre], "tendon_arc_radius_mm": float(radius),
            "tendon_half_width_mm": [float(hw_mid), float(hw_tip)],
            "dome_apexes": [[float(c) for c in t] for t in tops]}
    return (dist <= hw) & upper, info


def label_prepared_regions(
    vertices: np.ndarray, faces: np.ndarray, sheet: np.ndarray, *, rim: np.ndarray,
    bones: dict | None = None, lung_points: np.ndarray | None = None,
    attach_distance_mm: float = 15.0, rim_band_mm: float = 12.0,
    tendon_margin_mm: float = 20.0, lung_ray_mm: float = 80.0,
    lung_ray_radius_mm: float = 5.0, cartilage_gap_mm: float = 50.0,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Region per vertex, loaded mask and facts about the rules (see the module doc)."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    sheet = np.asarray(sheet)
    geo_region, geo_loaded, geo_info = mio.label_regions(v, f, sheet)
    region = np.full(len(v), R.MUSCLE, np.int16)
    lumbar = geo_region == R.LUMBAR
    info: dict = {"lumbar_rule": "io.label_regions crura tips"}
    if bones is not None:
        # the outer rim only: the sheets also meet round the foramina near the top
        ext = np.ptp(v, axis=0)
        c = v.mean(axis=0)
        r_ell = np.hypot((v[:, 0] - c[0]) / (0.5 * ext[0]), (v[:, 1] - c[1]) / (0.5 * ext[1]))
        outer = rim & (r_ell > 0.6)
        rim_d = cKDTree(v[outer]).query(v)[0] if outer.any() else np.full(len(v), np.inf)
        dist, idx = cKDTree(bones["points"]).query(v)
        lab = bones["label"][idx]
        cand = (dist <= attach_distance_mm) & (rim_d <= rim_band_mm) & ~lumbar
        region[cand] = lab[cand]
        # missing cartilages: rim-band vertices whose nearest rib is one without its
        # cartilage (8, 9) attach to it up to cartilage_gap_mm away
        bridged = bones.get("bridged", ())
        rib_dist = {rid: cKDTree(p).query(v)[0] for rid, p in bones["rib_points"].items()
                    } if bridged else {}
        for rid in bridged:
            rd = rib_dist[rid]
            others = [d for r2, d in rib_dist.items() if r2 != rid]
            nearest = rd <= np.min(others, axis=0) if others else np.ones(len(v), bool)
            sel = (nearest & (rd <= cartilage_gap_mm) & (rim_d <= rim_band_mm) & ~lumbar
                   & (region == R.MUSCLE) & (dist > attach_distance_mm))
            region[sel] = rid
        sternal_rule = f"xiphoid within {attach_distance_mm:g} mm, rim band"
        if not (bones["label"] == R.STERNAL).any():
            # no xiphoid.ply: the sternal part would hang free, or costal cartilage 7
            # (the whole costal margin) take it; the rim's shape places it
            region[(geo_region == R.STERNAL) & ~lumbar] = R.STERNAL
            sternal_rule = ("no xiphoid.ply in the bones folder, so io.label_regions' "
                            "anterior midline rim band")
        info.update(costal_rule="nearest rib 7-12 / costal cartilage 7 (as its rib) within "
                    f"{attach_distance_mm:g} mm and within {rim_band_mm:g} mm of the rim",
                    bridged=[R.REGION_NAMES[r] for r in bones.get("bridged", ())],
                    cartilage_gap_mm=cartilage_gap_mm, sternal_rule=sternal_rule,
                    bones=bones.get("dir"))
    else:
        geo_att = R.is_attachment(geo_region) & (geo_region != R.LUMBAR)
        region[geo_att] = geo_region[geo_att]
        info.update(costal_rule="without bones, io.label_regions' rim band by azimuth",
                    sternal_rule="without bones, io.label_regions' anterior midline rim band")
    region[lumbar] = R.LUMBAR
    tendon, tinfo = _tendon_mask(v, sheet)
    info.update(tinfo)
    attach = R.is_attachment(region)
    if attach.any():
        d_att = cKDTree(v[attach]).query(v)[0]
        tendon &= d_att >= tendon_margin_mm
    region[tendon & (region == R.MUSCLE)] = R.CENTRAL_TENDON
    info["n_eroded"] = mio.erode_attachments(region, mio._edges(f))
    attach = R.is_attachment(region)
    if lung_points is not None:
        loaded = (sheet == TOP) & ~attach & under_lungs(
            v, lung_points, ray_mm=lung_ray_mm, radius_mm=lung_ray_radius_mm)
        info["loaded_rule"] = (f"top sheet, not attachment, lung within {lung_ray_mm:g} mm "
                               f"above (vertical ray of radius {lung_ray_radius_mm:g} mm)")
    else:
        loaded = geo_loaded & ~attach
        info["loaded_rule"] = ("without lungs, the shape rules' (io.label_regions): the "
                               "top sheet away from the rim and the crura")
    return region, loaded, info


# ---------------------------------------------------------------------- main entry
def prepare_mesh(
    input: str | os.PathLike,
    bones_dir: str | os.PathLike | None = None,
    lungs: str | os.PathLike | None = None,
    target_edge_mm: float = 6.0,
    *,
    attach_distance_mm: float = 15.0,
    rim_band_mm: float = 12.0,
    tendon_margin_mm: float = 20.0,
    lung_ray_mm: float = 80.0,
    remesh_iterations: int = 10,
    feature_deg: float = 90.0,
    min_vertices: int = MIN_PREPARED_VERTICES,
    link_max_distance_mm: float = 12.0,
    progress: Callable[[str], None] | None = None,
) -> tuple[DiaphragmMesh, dict]:
    """Prepare a simulation-ready two-sheet bundle from a surface file (module doc).

    ``progress``, if given, is called with a line naming each step as it starts (with
    the seconds so far): remeshing a fine target takes minutes.

    Returns the mesh and a report dict: ``before``/``after`` quality (see
    :func:`quality`; ``after`` is ``None`` when not remeshed), ``mode`` ('shell' or
    'two_sheets'), ``linked_fraction``, ``regions`` ({name: {'vertices', 'area_cm2'}}),
    ``top_area_cm2``, ``tendon_share_of_top``, ``loaded_area_cm2`` and ``seconds``.
    """
    t0 = time.perf_counter()
    say = _step_teller(progress, t0)
    path = Path(input)
    mio.check_file(path, f"a surface file: pass one of {', '.join(mio.SURFACE_FORMATS)}")
    ext = path.suffix.lower()
    if ext == ".npz":
        raise MeshError(f"{path}: already a bundle (.npz), which mesh prepare makes from a "
                        "surface file: simulate it with `taichi-diaphragm run --mesh "
                        f"{path}`, or prepare its source surface "
                        f"({', '.join(mio.SURFACE_FORMATS)})")
    if ext not in mio.SURFACE_FORMATS:
        raise MeshError(f"{path}: unknown surface format {ext or '(no extension)'!r}; "
                        f"use one of {', '.join(mio.SURFACE_FORMATS)}")
    if not np.isfinite(target_edge_mm) or target_edge_mm < 0:
        raise MeshError(f"target edge length must be >= 0 mm (0 = no remeshing), got {target_edge_mm}")
    bones = lung_points = None
    if bones_dir is not None:
        say(f"reading the bones in {bones_dir}")
        bones = load_bones(bones_dir)
    if lungs is not None:
        say(f"reading the lungs in {lungs}")
        lung_points = _read_lungs(lungs)

    say(f"reading {path}")
    mode, v, f, face_sheet = _load_clean(path, min_vertices)
    if target_edge_mm > 0:
        aim = _check_face_budget(v, f, path, target_edge_mm)
    report: dict = {"source": str(path), "mode": mode, "before": quality(v, f),
                    "target_edge_mm": float(target_edge_mm), "after": None}
    if mode == "shell":
        pi, _ = mio.pair_faces(v, f)
        thin = len(pi) / len(f)
        report["thin_fraction_before"] = float(thin)
        if thin < MIN_THIN_FRACTION:
            raise MeshError(
                f"{path}: not a thin shell: only {100 * thin:.0f}% of the faces face another "
                f"across a thin wall (need {100 * MIN_THIN_FRACTION:.0f}%), and it is not two "
                "separate sheets either; give a closed thin shell (superior and inferior "
                "sheets joined at the rim) or two sheets, one above the other")
    if target_edge_mm > 0:
        import trimesh

        say(f"remeshing {len(f):,} faces to {target_edge_mm:g} mm edges (about {aim:,.0f} "
            "faces) with pymeshlab")
        if mode == "shell":
            v2, f2 = _remesh(v, f, target_edge_mm, remesh_iterations, feature_deg)
            tm = mio.merge_and_drop_degenerate(trimesh.Trimesh(v2, f2, process=False), path)
            fc = mio.face_components(tm.faces, len(tm.vertices))
            mio.keep_faces(tm, fc == np.argmax(np.bincount(fc)))
            _check_prepared_size(len(tm.vertices), path, min_vertices, target_edge_mm)
            v, f = mio.orient_outward(tm)
        else:
            parts_v, parts_f, parts_s, off = [], [], [], 0
            for s in (0, 1):
                sub = f[face_sheet == s]
                used = np.unique(sub)
                remap = -np.ones(len(v), np.int64)
                remap[used] = np.arange(len(used))
                v2, f2 = _remesh(v[used], remap[sub], target_edge_mm, remesh_iterations, feature_deg)
                parts_v.append(v2)
                parts_f.append(f2 + off)
                parts_s.append(np.full(len(f2), s))
                off += len(v2)
            tm = mio.merge_and_drop_degenerate(
                trimesh.Trimesh(np.vstack(parts_v), np.vstack(parts_f), process=False), path)
            _check_prepared_size(len(tm.vertices), path, min_vertices, target_edge_mm)
            fc = mio.face_components(tm.faces, len(tm.vertices))
            mode2, lab = _components_plan(tm, path)
            if mode2 != "two_sheets":
                raise MeshError(f"{path}: remeshing merged or broke the two sheets; try a "
                                "smaller --target-edge")
            keep = lab >= 0
            mio.keep_faces(tm, keep)
            v, f, face_sheet = _orient_sheets(tm, lab[keep])
        report["after"] = quality(v, f)
    _check_prepared_size(len(v), path, min_vertices, target_edge_mm)

    say(f"splitting the sheets of {len(v):,} vertices")
    if mode == "shell":
        pi, _ = mio.pair_faces(v, f)
        report["thin_fraction"] = float(len(pi) / len(f))
        face_sup = mio.split_sheets(v, f)
        sheet = mio.vertex_sheet(len(v), f, face_sup)
        rim = mio.rim_vertices(f, sheet)
    else:
        face_sup = face_sheet == 0
        sheet = mio.vertex_sheet(len(v), f, face_sup)
        # two open sheets: their rim is the outer boundary of each sheet
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        u, cnt = np.unique(e, axis=0, return_counts=True)
        rim = np.zeros(len(v), bool)
        rim[u[cnt == 1].ravel()] = True
    mio.check_dome_up(v, rim, path)
    n_sup = int(face_sup.sum())
    if min(n_sup, len(f) - n_sup) < 0.2 * len(f):
        raise MeshError(
            f"{path}: could not find two sheets ({n_sup} of {len(f)} faces superior); give a "
            "closed thin shell (superior and inferior sheets joined at the rim) or two sheets")
    say("linking the sheets")
    links, frac = link_sheets(v, f, sheet, max_distance=link_max_distance_mm)
    if frac < 0.5:
        raise MeshError(f"{path}: only {100 * frac:.0f}% of the inferior sheet could be linked "
                        "to the superior one: the sheets do not face each other")

    say("labelling the regions" + (" from the bones" if bones is not None else ""))
    region, loaded, rinfo = label_prepared_regions(
        v, f, sheet, rim=rim, bones=bones, lung_points=lung_points,
        attach_distance_mm=attach_distance_mm, rim_band_mm=rim_band_mm,
        tendon_margin_mm=tendon_margin_mm, lung_ray_mm=lung_ray_mm)
    if bones is not None:
        _check_costal_sides(region, bones["rib_points"], path, attach_distance_mm)
    if not loaded.any():
        raise MeshError(
            f"{path}: no superior-sheet vertex lies under the lungs: check the lungs file is "
            "in the same frame as the diaphragm" if lung_points is not None else
            f"{path}: no superior-sheet vertex away from the rim and above the crura to "
            f"load ({rinfo['loaded_rule']}): is the surface a dome, with +Z cranial?")
    if bones is None:   # the shape rules placed the regions (a flat disc is no dome first)
        mio.check_proportions(v, path)
    if not (~R.is_attachment(region)).any() or not R.is_attachment(region).any():
        raise MeshError(f"{path}: found no attachment vertices; check the bones folder frame")

    area = vertex_areas(v, np.asarray(f, np.int64))
    regions = {}
    for i, nm in enumerate(R.REGION_NAMES):
        sel = region == i
        regions[nm] = {"vertices": int(sel.sum()), "area_cm2": float(area[sel].sum() / 100.0)}
    top = sheet == TOP
    top_area = float(area[top].sum())
    ll = np.linalg.norm(v[links[:, 0]] - v[links[:, 1]], axis=1) if len(links) else np.zeros(1)
    report.update(
        linked_fraction=float(frac), regions=regions, top_area_cm2=top_area / 100.0,
        tendon_share_of_top=float(area[top & (region == R.CENTRAL_TENDON)].sum() / top_area),
        loaded_area_cm2=float(area[loaded].sum() / 100.0), n_loaded=int(loaded.sum()),
        link_length_mm={"median": float(np.median(ll)), "max": float(ll.max())},
        rules=rinfo,
    )
    if bones is not None:
        report["costal_median_distance_mm"] = _costal_distance(v, region, bones)
    report["seconds"] = round(time.perf_counter() - t0, 2)
    meta = {
        "source": str(path), "prepared_by": "taichi_diaphragm.mesh.prepare", "mode": mode,
        "target_edge_mm": float(target_edge_mm), "linked_fraction": float(frac),
        "bones": str(bones_dir) if bones_dir is not None else None,
        "lungs": str(lungs) if lungs is not None else None,
        "quality_before": report["before"], "quality_after": report["after"],
        "tendon_share_of_top": report["tendon_share_of_top"],
        "regions": {k: val for k, val in rinfo.items() if k != "bones"},
    }
    mesh = DiaphragmMesh(vertices=v, faces=f, sheet=sheet, region=region, loaded=loaded,
                         links=links, name=path.stem + "_prepared", meta=meta)
    return mesh, report


def _costal_distance(v: np.ndarray, region: np.ndarray, bones: dict) -> dict:
    """Median distance (mm) of each costal region's vertices to its own rib."""
    out = {}
    for rid, pts in bones["rib_points"].items():
        sel = region == rid
        if sel.any():
            out[R.REGION_NAMES[rid]] = float(np.median(cKDTree(pts).query(v[sel])[0]))
    return out


def _step_teller(progress: Callable[[str], None] | None, t0: float) -> Callable[[str], None]:
    """A function that passes a step's name to ``progress`` with the seconds since
    ``t0`` (``[  4.2 s] linking the sheets``); one that does nothing without it."""
    def say(step: str) -> None:
        if progress is not None:
            progress(f"[{time.perf_counter() - t0:5.1f} s] {step}")
    return say


def _check_face_budget(v: np.ndarray, f: np.ndarray, path: Path, target: float) -> float:
    """The faces remeshing to ``target`` (mm) aims at: area / (sqrt(3)/4 target^2),
    equilateral faces; :class:`MeshError` before remeshing if that is more than
    :data:`MAX_PREPARED_FACES`."""
    area = float(face_normals(np.asarray(v, np.float64), np.asarray(f, np.int64))[1].sum())
    per_face = np.sqrt(3.0) / 4.0
    estimate = area / (per_face * target ** 2)
    if estimate > MAX_PREPARED_FACES:
        smallest = np.sqrt(area / (per_face * MAX_PREPARED_FACES))
        smallest = np.ceil(smallest * 100.0) / 100.0  # rounded up: allowed as printed
        raise MeshError(
            f"{path}: --target-edge {target:g} mm would make about {estimate:,.0f} faces from "
            f"this surface's {area / 100.0:,.0f} cm^2 (at most {MAX_PREPARED_FACES:,}); use "
            f"--target-edge {smallest:g} mm or more (the default is 6)")
    return estimate


def _check_prepared_size(n: int, path: Path, min_vertices: int, target: float) -> None:
    if n < min_vertices:
        raise MeshError(
            f"{path}: too few vertices ({n}) after preparation (need at least {min_vertices}); "
            f"use a smaller --target-edge than {target:g} mm or a larger/finer mesh")


def format_report(report: dict) -> str:
    """The report as readable tables (quality before/after, regions)."""
    lines = []
    b, a = report["before"], report.get("after")
    lines.append(f"mesh quality ({report.get('mode', '')}, target edge "
                 f"{report.get('target_edge_mm', 0):g} mm)")
    lines.append(f"  {'':34s}{'input':>12s}{'prepared':>12s}")
    rows = [("vertices", "vertices", "{:d}"), ("faces", "faces", "{:d}"),
            ("edge length min (mm)", "edge_min_mm", "{:.2f}"),
            ("edge length median (mm)", "edge_median_mm", "{:.2f}"),
            ("edge length max (mm)", "edge_max_mm", "{:.2f}"),
            ("min angle, 5th percentile (deg)", "min_angle_p5_deg", "{:.1f}"),
            ("faces with an angle < 10 deg (%)", "share_min_angle_below_10deg", "pct")]
    for label, key, fmt in rows:
        def cell(q):
            if q is None:
                return "-"
            return f"{100 * q[key]:.1f}" if fmt == "pct" else fmt.format(q[key])
        lines.append(f"  {label:34s}{cell(b):>12s}{cell(a):>12s}")
    if "linked_fraction" in report:
        lines.append(f"  linked fraction of the inferior sheet: {100 * report['linked_fraction']:.1f}%")
    if "rules" in report:
        lines += _format_rules(report["rules"])
    if "regions" in report:
        lines.append(format_regions(report["regions"]))
        lines.append(f"  superior sheet area {report['top_area_cm2']:.0f} cm^2; central tendon "
                     f"{100 * report['tendon_share_of_top']:.1f}% of it; loaded "
                     f"{report['loaded_area_cm2']:.0f} cm^2 ({report['n_loaded']} vertices)")
    return "\n".join(lines)


def _format_rules(rules: dict) -> list[str]:
    """Lines that say how the attachments and the loaded area were found."""
    lines = [f"  costal attachments: {rules['costal_rule']}"]
    if rules.get("bridged"):
        lines.append(f"  ribs without their costal cartilage, bridged up to "
                     f"{rules['cartilage_gap_mm']:g} mm: {', '.join(rules['bridged'])}")
    lines += [f"  sternal attachment: {rules['sternal_rule']}",
              f"  lumbar attachment: {rules['lumbar_rule']}",
              f"  loaded: {rules['loaded_rule']}"]
    return lines


def format_regions(regions: dict) -> str:
    """The region table: vertices and area of each region, both sheets together (the
    wall's two faces: about twice the region's share of the superior sheet)."""
    lines = [f"  {'region':18s}{'vertices':>10s}{'area, both sheets (cm^2)':>27s}"]
    for nm, r in regions.items():
        lines.append(f"  {nm:18s}{r['vertices']:>10d}{r['area_cm2']:>27.1f}")
    return "\n".join(lines)


def region_table(mesh: DiaphragmMesh) -> dict:
    """{name: {'vertices', 'area_cm2'}} of a bundle."""
    area = vertex_areas(mesh.vertices, np.asarray(mesh.faces, np.int64))
    return {nm: {"vertices": int((mesh.region == i).sum()),
                 "area_cm2": float(area[mesh.region == i].sum() / 100.0)}
            for i, nm in enumerate(R.REGION_NAMES)}



