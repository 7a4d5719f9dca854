"""Loading diaphragm meshes from files: NPZ bundles and ordinary surface meshes.

:func:`load_mesh` reads either a bundle written by :meth:`DiaphragmMesh.save` (``.npz``)
or any surface trimesh can read (PLY, OBJ, STL, OFF, GLB/GLTF...). A surface is turned
into a :class:`DiaphragmMesh` in five steps, all NumPy/SciPy/trimesh (no Taichi):

1. **Clean-up and checks.** Scenes are concatenated, duplicate vertices merged, only the
   largest connected component kept (but a surface whose second largest piece has more
   than :data:`MAX_DROPPED_SHARE` of its faces, such as two separate sheets, is refused
   and pointed to ``mesh prepare``), faces wound consistently and oriented outward
   (positive signed volume about the centroid). Unusable input raises
   :class:`MeshError` saying what is wrong and what to do: unreadable file, unknown
   extension, empty mesh, fewer than :data:`MIN_VERTICES` vertices, NaN/Inf
   coordinates, zero area, extents that are not millimetre-scale.

2. **Sheets.** If a sidecar ``<stem>_face_is_superior.npy`` (one bool per face of the
   file, True = superior/thoracic) lies next to the file, it is used. Otherwise the
   faces of the thin closed shell are split into the superior and inferior sheet by
   :func:`split_sheets`: every face is paired with the face facing it across the shell
   (nearest centroid behind it with an opposite normal) and a labelling is found where
   neighbouring faces agree and paired faces differ (a sparse linear solve of the
   relaxed signed-graph problem). The global sign comes from a weak, area-weighted
   data term: the dot product of each outward normal with the direction from a
   reference point below and anterior to the dome centre (roughly the middle of the
   abdominal cavity; the crura hang posteriorly, so a point straight below the centroid
   sees them edge-on). A few majority-vote passes over face adjacency clean up.
   Each vertex takes the majority sheet of its faces; rim vertices shared by both
   sheets go to the top sheet. With outward orientation the top faces already point
   cranially/outward and the bottom faces caudally (the bundle convention).

3. **Regions**, a simple documented geometric rule set (:func:`label_regions`; a fuller
   automatic labelling, e.g. from bone proximity, is later work). With ``c`` the centre
   (``cx`` the middle of the x extent, the midline; ``cy`` the vertex mean: a vertex
   mean leans to where the vertices are dense, and a remeshed BodyParts3D shell's
   ``x`` mean lies 6.6 mm right of the midline, on the right crus), ``L`` the extents, the *rim* the vertices shared by both sheets (the fold
   where the sheets meet), and the azimuth ``theta`` measured around the vertical axis
   through ``c`` (0 = anterior, +-90 deg = lateral, +-180 deg = posterior):

   * **lumbar**: the crura tips: vertices in the medial zone (``|x - cx| < 0.15 Lx``),
     not in the anterior 40 % of the depth, within ``lumbar_height_mm`` (20 mm) of the
     lowest such vertex, separately on each side of ``cx`` (the right crus is longer).
   * **sternal**: vertices within ``rim_band_mm`` of the rim, anterior (``y < cy``),
     with ``|x - cx| < sternal_half_width_mm``.
   * **costal**: the rest of the rim band outside the crura zone (the medial posterior
     part, ``|x - cx| < 0.25 Lx`` and ``y > cy``), split by side (``x < cx``: patient
     right 'R') and into ribs 7..12 by equal bins of ``|theta|`` from the sternal edge
     to ``costal_max_angle_deg`` (rib 7 anterior ... rib 12 posterolateral).
   * **central tendon**: the upper part (``z`` above ``tendon_height_fraction`` of the
     height range) within ``tendon_radius_fraction * Lx`` (horizontal distance) of a
     point between the two dome apexes, shifted anteriorly by 10 % of the depth.
   * **muscle**: everything else.

   Then labels are eroded (set to muscle) wherever a mesh edge joins two different
   attachment groups or an attachment and the central tendon, until no such edge is
   left, so that free muscle separates them.

4. **Loaded** vertices (breath load): top-sheet, not attachment, outside the rim band
   and above the crura zone's tips: the part under the lungs.

5. **Links** between the sheets by :func:`taichi_diaphragm.mesh.linking.link_sheets`
   (thesis Algorithm 3); the linked fraction is stored in ``meta["linked_fraction"]``.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve
from scipy.spatial import cKDTree

from .. import regions as R
from ..text import plural
from .bundle import BOTTOM, TOP, DiaphragmMesh, MeshError
from .geometry import face_normals

#: Fewest vertices a surface must have to be a usable diaphragm.
MIN_VERTICES = 200
#: Largest extent (mm) must lie in this range; the BodyParts3D frame is in millimetres.
MIN_EXTENT_MM = 50.0
MAX_EXTENT_MM = 1000.0
#: Surface formats accepted (besides the .npz bundle).
SURFACE_FORMATS = (".ply", ".obj", ".stl", ".off", ".glb", ".gltf")
SIDECAR_SUFFIX = "_face_is_superior.npy"
#: A surface is refused when a piece besides the largest has more than this share of
#: the largest's faces (two sheets, or a mesh in pieces), rather than dropped silently.
MAX_DROPPED_SHARE = 0.25

__all__ = [
    "load_mesh", "save_mesh", "split_sheets", "label_regions", "SURFACE_FORMATS",
    "read_surface", "pair_faces", "vertex_sheet", "rim_vertices", "erode_attachments",
    "MIN_VERTICES", "load_context_meshes", "check_millimetres", "check_attachments",
    "scale_hint", "check_file", "check_folder", "context_vertices", "check_context_scale",
    "check_dome_up", "check_proportions", "check_sheets_not_swapped",
]


def save_mesh(mesh: DiaphragmMesh, path: str | os.PathLike) -> Path:
    """Write ``mesh`` as an ``.npz`` bundle (atomic); returns the path."""
    path = Path(path)
    if path.suffix.lower() != ".npz":
        raise MeshError(f"{path}: mesh bundles are saved as .npz; use a path ending in .npz")
    return mesh.save(path)


def load_mesh(path: str | os.PathLike, *, link: bool = True,
              simulate: bool = True) -> DiaphragmMesh:
    """Load a diaphragm mesh: an ``.npz`` bundle, or a surface file (see module doc).

    ``link=False`` skips the inter-sheet links (for quick inspection); ``simulate=False``
    accepts a mesh without attachments or without free vertices
    (:func:`check_attachments`), to look at it rather than simulate it.
    """
    path = Path(path)
    ext = path.suffix.lower()
    check_file(path, "a mesh file: pass a bundle (.npz) or a surface file (.ply, .obj, ...)")
    if ext == ".npz":
        mesh = DiaphragmMesh.load(path)
        check_millimetres(mesh.vertices, path)
        if simulate:
            check_attachments(mesh.region, path)
            check_two_sheets(mesh.sheet, path)
            check_dome_up(mesh.vertices, rim_vertices(mesh.faces, mesh.sheet), path)
            check_sheets_not_swapped(
                mesh.vertices, mesh.faces, mesh.sheet, path,
                "'sheet' must be 0 on the thoracic side: prepare the surface again with "
                "`taichi-diaphragm mesh prepare`, which finds the sheets from the shape")
        return mesh
    if ext not in SURFACE_FORMATS:
        raise MeshError(
            f"{path}: unknown mesh format {ext or '(no extension)'!r}; use an .npz bundle "
            f"or a surface in one of {', '.join(SURFACE_FORMATS)}"
        )
    t0 = time.perf_counter()
    tm = _read_surface(path)
    vertices, faces = _clean(tm, path)

    sidecar = path.with_name(path.stem + SIDECAR_SUFFIX)
    face_sup, sheet_source = None, "orientation"
    if sidecar.is_file():
        face_sup = _read_sidecar(sidecar, tm, vertices, faces)
        if face_sup is not None:
            sheet_source = f"sidecar {sidecar.name}"
    if face_sup is None:
        face_sup = split_sheets(vertices, faces)
    n_sup = int(face_sup.sum())
    if min(n_sup, len(faces) - n_sup) < 0.05 * len(faces):
        raise MeshError(
            f"{path}: could not find two sheets ({n_sup} of {len(faces)} faces superior); "
            "the loader needs a thin closed shell (superior and inferior sheets joined at "
            f"the rim) or a sidecar '{path.stem}{SIDECAR_SUFFIX}' with one bool per face"
        )
    sheet = vertex_sheet(len(vertices), faces, face_sup)
    region, loaded, info = label_regions(vertices, faces, sheet)
    if simulate:  # mesh show draws it as it is, upside down or swapped
        if sheet_source != "orientation":  # the split from the shape finds the thorax
            check_sheets_not_swapped(
                vertices, faces, sheet, path,
                f"the sidecar {sidecar.name} must be True for the superior (thoracic) "
                "faces: invert it, or delete it and the sheets are found from the shape")
        check_dome_up(vertices, rim_vertices(faces, sheet), path)
        check_attachments(region, path)
        check_front_found(region, path)
        check_loaded_found(loaded, info, vertices, path)
        check_proportions(vertices, path)   # after: a flat disc is no dome first

    meta = {
        "source": str(path), "sheet_source": sheet_source,
        "n_superior_faces": n_sup, "n_inferior_faces": int(len(faces) - n_sup),
        "regions": info,
    }
    links = np.zeros((0, 2), np.int32)
    if link:
        from .linking import link_sheets

        links, frac = link_sheets(vertices, faces, sheet)
        meta["linked_fraction"] = float(frac)
    meta["load_seconds"] = round(time.perf_counter() - t0, 3)
    return DiaphragmMesh(
        vertices=vertices, faces=faces, sheet=sheet, region=region, loaded=loaded,
        links=links, name=path.stem, meta=meta,
    )


# ---------------------------------------------------------------- reading, clean-up
def check_file(path: Path, what: str = "a mesh file", missing: str = "no such file") -> None:
    """:class:`MeshError` unless ``path`` is a file: ``missing`` if there is nothing
    there, 'is a folder, not {what}' if it is a folder."""
    path = Path(path)
    if path.is_dir():
        raise MeshError(f"{path}: is a folder, not {what}")
    if not path.is_file():
        raise MeshError(f"{path}: {missing}")


def check_folder(path: Path, what: str, missing: str) -> None:
    """:class:`MeshError` unless ``path`` is a folder (``what`` says what it holds)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise MeshError(f"{path}: is a file, not a folder; {what}")
    if not path.is_dir():
        raise MeshError(f"{path}: {missing}")


#: what --bones takes, for its messages
BONES_FOLDER = ("--bones takes the folder that holds the bone meshes (rib07_L.ply ... "
                "rib12_R.ply, costal_cartilage07_L.ply, xiphoid.ply, T12_vertebra.ply)")


def _read_surface(path: Path):
    import trimesh

    check_file(path)
    if path.stat().st_size == 0:
        raise MeshError(f"{path}: the file is empty; export the mesh again")
    try:
        obj = trimesh.load(str(path), process=False)
    except Exception as exc:  # noqa: BLE001 - turned into a clear message
        raise MeshError(
            f"{path}: trimesh could not read it as {path.suffix.lower()} ({type(exc).__name__}: "
            f"{exc}); check the file is a valid surface mesh in one of {', '.join(SURFACE_FORMATS)}"
        ) from None
    if isinstance(obj, trimesh.Scene):
        geoms = [g for g in obj.dump() if isinstance(g, trimesh.Trimesh)] if obj.geometry else []
        obj = trimesh.util.concatenate(geoms) if geoms else None
    if not isinstance(obj, trimesh.Trimesh) or len(obj.faces) == 0 or len(obj.vertices) == 0:
        raise MeshError(
            f"{path}: the file holds no triangles (empty mesh or a point cloud); "
            "a diaphragm needs a triangulated surface"
        )
    return obj


def read_surface(path: str | os.PathLike):
    """Read a surface file into one ``trimesh.Trimesh`` (scenes concatenated, no
    processing); :class:`MeshError` if it is empty, unreadable or holds no triangles."""
    return _read_surface(Path(path))


def merge_and_drop_degenerate(tm, path: Path):
    """A processed copy of ``tm``: finite check, duplicate vertices merged, degenerate
    and duplicate faces and unreferenced vertices removed."""
    import trimesh

    v = np.asarray(tm.vertices, dtype=np.float64)
    if not np.all(np.isfinite(v)):
        raise MeshError(f"{path}: vertex coordinates contain NaN or Inf; repair the mesh first")
    tm = trimesh.Trimesh(vertices=v, faces=np.asarray(tm.faces), process=False)
    tm.merge_vertices()
    tm.update_faces(tm.nondegenerate_faces())
    tm.update_faces(tm.unique_faces())
    tm.remove_unreferenced_vertices()
    if len(tm.faces) == 0 or tm.area <= 0:
        raise MeshError(f"{path}: the mesh is degenerate (zero surface area)")
    return tm


def face_components(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Connected component id per face (faces sharing a vertex are connected)."""
    from scipy.sparse.csgraph import connected_components

    fa = np.asarray(faces, np.int64)
    e = np.concatenate([fa[:, [0, 1]], fa[:, [1, 2]]])
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n_vertices, n_vertices))
    _, comp = connected_components(g, directed=False)
    return comp[fa[:, 0]]


def keep_faces(tm, keep: np.ndarray):
    """``tm`` reduced to the faces in ``keep`` (unreferenced vertices removed)."""
    tm.update_faces(np.asarray(keep, bool))
    tm.remove_unreferenced_vertices()
    return tm


def check_size(tm, path: Path, min_vertices: int = MIN_VERTICES) -> None:
    """:class:`MeshError` if ``tm`` has too few vertices, no area or is not in mm."""
    n = len(tm.vertices)
    if n < min_vertices:
        raise MeshError(
            f"{path}: the mesh has only {n} vertices (largest component); a diaphragm needs "
            f"at least {min_vertices}: use a finer mesh or subdivide it"
        )
    if tm.area <= 0:
        raise MeshError(f"{path}: the mesh is degenerate (zero surface area)")
    check_millimetres(tm.vertices, path)


#: units a mesh may come in, as the factor that turns them into millimetres
_UNITS = ((1000.0, "metres"), (10.0, "centimetres"), (25.4, "inches"), (0.001, "micrometres"))
#: a unit is suggested when it makes the largest extent this many mm (a diaphragm ~250)
_PLAUSIBLE_MM = (100.0, 600.0)


def scale_hint(extent: float) -> str:
    """What to scale a mesh of largest extent ``extent`` by to get millimetres: the
    units that make it diaphragm-sized, the likeliest first, else a power of ten."""
    if not extent > 0 or not np.isfinite(extent):
        return "its vertices all lie at one point; export the mesh again"
    fits = sorted(((f, u) for f, u in _UNITS
                   if _PLAUSIBLE_MM[0] <= extent * f <= _PLAUSIBLE_MM[1]),
                  key=lambda fu: abs(np.log(extent * fu[0] / 250.0)))
    if fits:
        return "scale it " + ", or ".join(f"by {f:g} if it is in {u} ({extent * f:.0f} mm)"
                                          for f, u in fits)
    f = 10.0 ** round(float(np.log10(250.0 / extent)))
    return f"scale it by {f:g} (to about {extent * f:.0f} mm)"


def check_millimetres(vertices: np.ndarray, path: Path,
                      what: str = "a diaphragm spans about 250 mm") -> None:
    """:class:`MeshError` unless the largest extent of ``vertices`` is millimetre-scale
    (:data:`MIN_EXTENT_MM` .. :data:`MAX_EXTENT_MM`), saying what to scale it by, or,
    where all but a few stray vertices are (one at 1e30 asked to 'scale it by 1e-28'),
    which vertex to remove."""
    v = np.asarray(vertices, np.float64)
    extent = float(np.ptp(v, axis=0).max())
    if MIN_EXTENT_MM <= extent <= MAX_EXTENT_MM:
        return
    if len(v) >= 100 and np.isfinite(v).all():
        # a stray vertex or two: the rest are millimetre-scale, and no factor would do
        lo, hi = np.percentile(v, [1.0, 99.0], axis=0)
        core = float((hi - lo).max())
        far = np.flatnonzero(np.abs(v - np.median(v, axis=0)).max(axis=1) > 1.5 * core)
        if MIN_EXTENT_MM <= core <= MAX_EXTENT_MM and 0 < len(far) <= 0.01 * len(v):
            raise MeshError(
                f"{path}: largest extent is {extent:.4g} mm, but 98% of the vertices span "
                f"{core:.0f} mm, with {plural(len(far), 'vertex', 'vertices')} far from "
                f"the rest (vertex "
                f"{far[0]} at {np.round(v[far[0]], 1).tolist()}); remove the stray "
                "vertices, or export the mesh again")
    raise MeshError(
        f"{path}: largest extent is {extent:.4g}, not millimetre-scale "
        f"({MIN_EXTENT_MM:g}..{MAX_EXTENT_MM:g}); the BodyParts3D frame is in mm "
        f"({what}): {scale_hint(extent)}")


def check_two_sheets(sheet: np.ndarray, path: Path) -> None:
    """:class:`MeshError` unless vertices lie on both sheets: the wall's thickness, its
    links and the displaced volume of the superior sheet all need the two."""
    n_top = int(np.sum(sheet == TOP))
    if n_top in (0, len(sheet)):
        raise MeshError(
            f"{path}: every vertex is on the {'superior' if n_top else 'inferior'} sheet "
            f"('sheet' all {TOP if n_top else BOTTOM}); the wall needs both, superior (0) "
            "and inferior (1): prepare the surface with `taichi-diaphragm mesh prepare`, "
            "which splits and links them")


def check_sheets_not_swapped(vertices: np.ndarray, faces: np.ndarray, sheet: np.ndarray,
                             path: Path, fix: str) -> None:
    """:class:`MeshError` if the superior sheet's faces point less cranially than the
    inferior one's (area-weighted mean normal z; about +0.23 and -0.24 on BodyParts3D):
    the sheets are swapped, and the breath load would act on the abdominal side.
    ``fix`` says how to swap them back for this kind of input."""
    f = np.asarray(faces, np.int64)
    on_top = (np.asarray(sheet)[f] == TOP).sum(axis=1) >= 2
    n, area = face_normals(np.asarray(vertices, np.float64), f)
    if on_top.all() or not on_top.any():
        return
    up_top, up_bottom = (float(np.average(n[s, 2], weights=area[s])) for s in (on_top, ~on_top))
    if up_top > up_bottom:
        return
    raise MeshError(
        f"{path}: the sheets are swapped: the faces of the superior sheet (0) point caudally "
        f"(mean normal z {up_top:+.2f}) and those of the inferior one (1) cranially "
        f"({up_bottom:+.2f}), so the breath load would act on the abdominal side; {fix}")


#: Least drop (share of the height) from the wall's median height to its rim's: 0.33 for
#: BodyParts3D; -0.07 upside down, 0.03 Y-up
MIN_RIM_DROP = 0.1


def check_dome_up(vertices: np.ndarray, rim: np.ndarray, path: Path) -> None:
    """:class:`MeshError` unless the dome bulges towards +Z: the rim (where the sheets
    meet, or the sheets' borders) must lie :data:`MIN_RIM_DROP` of the height below the
    wall's median height. Says how to turn an upside-down or Y-up mesh. A mesh without a
    rim is not checked."""
    if not np.any(rim):
        return
    z = np.asarray(vertices, np.float64)[:, 2]
    drop = float(np.median(z) - np.median(z[rim]))
    if drop >= MIN_RIM_DROP * float(np.ptp(z)):
        return
    where = f"{abs(drop):.0f} mm {'above' if drop < 0 else 'below'}"
    raise MeshError(
        f"{path}: the dome does not bulge towards +Z: its rim (where the sheets meet) lies "
        f"{where} the wall's median height, where a diaphragm's lies about a third of its "
        "height below (68 mm in BodyParts3D). The frame must be BodyParts3D's: +Z "
        "superior (cranial), +Y posterior, +X the patient's left. If the mesh is upside "
        "down, mirror it in z; if it is Y-up (as glTF exports are), turn (x, y, z) into "
        "(x, -z, y)")


#: Least width (x) over depth (y) of a surface the shape rules label: a diaphragm is
#: about 1.36 times as wide as it is deep (BodyParts3D 243 x 179 mm, the procedural mesh
#: 257 x 187); turned 90 degrees about z it is 0.74, one hemidiaphragm 0.68
MIN_WIDTH_OVER_DEPTH = 1.1


def check_proportions(vertices: np.ndarray, path: Path) -> None:
    """:class:`MeshError` unless the surface is wider (x, side to side) than deep (y,
    front to back) by :data:`MIN_WIDTH_OVER_DEPTH`, as the shape rules
    (:func:`label_regions`) take it: turned about z, or one hemidiaphragm, it was
    accepted with its sternal part on the side and a 'right dome' where none is."""
    width, depth = np.ptp(np.asarray(vertices, np.float64)[:, :2], axis=0)
    if width >= MIN_WIDTH_OVER_DEPTH * depth:
        return
    raise MeshError(
        f"{path}: the surface is {width:.0f} mm wide (x) and {depth:.0f} mm deep (y), "
        f"{width / max(depth, 1e-9):.2f} times as wide as deep, where a diaphragm is about "
        f"1.36 times (243 x 179 mm in BodyParts3D), so the shape rules would put its "
        "regions in the wrong places. Is it turned about z? The frame must be "
        "BodyParts3D's (+X the patient's left, +Y posterior, +Z cranial): turn (x, y) into "
        "(y, -x) or (-y, x). One hemidiaphragm alone cannot be labelled by the shape "
        "rules; give the whole diaphragm, or label it from the bones: `taichi-diaphragm "
        "mesh prepare SURFACE --bones DIR --out BUNDLE.npz`")


def check_front_found(region: np.ndarray, path: Path) -> None:
    """:class:`MeshError` if the shape rules (:func:`label_regions`) found no sternal
    attachment: its rim band at the anterior (-Y) midline is where the crura hang when
    the mesh's front and back are swapped (turned 180 degrees about Z, or mirrored in
    y), which then runs with no sternal part and a central tendon twice its size."""
    if np.any(region == R.STERNAL):
        return
    raise MeshError(
        f"{path}: no sternal attachment found at the anterior midline of the rim: is the "
        "mesh's front at -Y? The frame must be BodyParts3D's (+Y posterior, +X the "
        "patient's left, +Z cranial); if front and back are swapped, turn it 180 degrees "
        "about z ((x, y) into (-x, -y)) or mirror it in y, whichever it was, or label it "
        "from the bones: `taichi-diaphragm mesh prepare SURFACE --bones DIR --out "
        "BUNDLE.npz`")


def check_loaded_found(loaded: np.ndarray, info: dict, vertices: np.ndarray,
                       path: Path) -> None:
    """:class:`MeshError` if the shape rules (:func:`label_regions`) loaded no vertex:
    the breath load acts on the superior sheet's free vertices more than
    ``rim_band_mm`` from the rim and ``lumbar_height_mm`` above the crura's tips, and a
    surface that is not dome-shaped (a flat slab) has none. The model's own check
    spoke of a bundle's 'loaded' array, which a surface file has none of."""
    if loaded.any():
        return
    height = float(np.ptp(vertices[:, 2]))
    raise MeshError(
        f"{path}: no vertex of the superior sheet is where the breath load acts (more "
        f"than {info['rim_band_mm']:g} mm from the rim and {info['lumbar_height_mm']:g} mm "
        f"above the crura's tips, by the shape rules); this surface is {height:.0f} mm "
        "tall, not dome-shaped like a diaphragm. Give a diaphragm surface, or prepare it "
        "with `taichi-diaphragm mesh prepare SURFACE --lungs FILE --out BUNDLE.npz`, "
        "which loads the area under the lungs")


def check_attachments(region: np.ndarray, path: Path) -> None:
    """:class:`MeshError` if no vertex is an attachment (lumbar, costal, sternal): the
    diaphragm would hang from nothing; or if every vertex is one: nothing would move."""
    att = R.is_attachment(region)
    how = ("label them with `taichi-diaphragm mesh prepare SURFACE --bones DIR --out "
           "BUNDLE.npz`, or paint them in the GUI (`taichi-diaphragm gui --mesh SURFACE`, "
           "paint mode, then 'Save regions to bundle')")
    if not att.any():
        raise MeshError(
            f"{path}: no attachment vertices: every vertex is muscle or central tendon (no "
            f"lumbar, costal or sternal region), so the diaphragm would hang from nothing; {how}")
    if att.all():
        raise MeshError(f"{path}: every vertex is an attachment (lumbar, costal or sternal), "
                        f"so nothing is free to move; {how}")


def orient_outward(tm) -> tuple[np.ndarray, np.ndarray]:
    """Consistent winding, then outward orientation (positive signed volume about the
    centroid); returns contiguous (vertices float64, faces int32)."""
    import trimesh

    try:
        trimesh.repair.fix_winding(tm)
    except ImportError as exc:  # trimesh needs networkx only for inconsistent winding
        name = exc.name or "networkx"  # trimesh's ImportError may name none
        raise MeshError(f"the faces are wound inconsistently and trimesh needs {name} "
                        f"to fix that: pip install {name}") from None
    vertices = np.asarray(tm.vertices, dtype=np.float64)
    faces = np.asarray(tm.faces, dtype=np.int64)
    if _signed_volume(vertices, faces) < 0:
        faces = faces[:, ::-1]
    return np.ascontiguousarray(vertices), np.ascontiguousarray(faces, dtype=np.int32)


def _clean(tm, path: Path) -> tuple[np.ndarray, np.ndarray]:
    tm = merge_and_drop_degenerate(tm, path)
    # largest connected component (by faces), via SciPy (no networkx needed)
    fcomp = face_components(tm.faces, len(tm.vertices))
    if fcomp.max() > 0:
        counts = np.bincount(fcomp)
        big, second = np.argsort(counts)[::-1][:2]
        if counts[second] > MAX_DROPPED_SHARE * counts[big]:
            raise MeshError(
                f"{path}: the surface is in {len(counts)} pieces and the second largest "
                f"({counts[second]} faces) is {100 * counts[second] / counts[big]:.0f}% of "
                f"the largest ({counts[big]}): it looks like two separate sheets, and this "
                "loader keeps one piece only (a thin closed shell); prepare it first with "
                f"`taichi-diaphragm mesh prepare {path} [--bones DIR] --out BUNDLE.npz`, "
                "which handles two-sheet files, and run the bundle")
        keep_faces(tm, fcomp == big)
    check_size(tm, path)
    return orient_outward(tm)


def _signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    """Signed volume about the centroid (robust to small holes)."""
    c = v.mean(axis=0)
    a, b, d = v[f[:, 0]] - c, v[f[:, 1]] - c, v[f[:, 2]] - c
    return float(np.einsum("ij,ij->i", a, np.cross(b, d)).sum() / 6.0)


def _read_sidecar(sidecar: Path, tm, vertices, faces) -> np.ndarray | None:
    """The sidecar's labels mapped onto the cleaned faces (None if it does not fit)."""
    try:
        lab = np.load(sidecar, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001
        raise MeshError(f"{sidecar}: unreadable sheet sidecar ({exc}); delete or regenerate it") from None
    lab = np.asarray(lab).reshape(-1)
    if lab.dtype != bool or len(lab) != len(tm.faces):
        raise MeshError(
            f"{sidecar}: expected one bool per face of the file ({len(tm.faces)}), got "
            f"{len(lab)} values of {lab.dtype}; delete or regenerate the sidecar"
        )
    # Clean-up may drop or reorder faces: match cleaned faces to the original by centroid.
    orig_c = np.asarray(tm.vertices, np.float64)[np.asarray(tm.faces)].mean(axis=1)
    new_c = vertices[faces].mean(axis=1)
    dist, idx = cKDTree(orig_c).query(new_c)
    scale = float(np.ptp(vertices, axis=0).max())
    if np.max(dist) > 1e-6 * scale:
        raise MeshError(f"{sidecar}: its faces do not match the mesh; delete or regenerate it")
    return lab[idx]


# ---------------------------------------------------------------------- sheets
def _face_adjacency(faces: np.ndarray) -> np.ndarray:
    """Pairs of faces sharing an edge (manifold edges only)."""
    f = np.asarray(faces, np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    fid = np.tile(np.arange(len(f)), 3)
    key = e[:, 0] * (f.max() + 1) + e[:, 1]
    order = np.argsort(key, kind="stable")
    key, fid = key[order], fid[order]
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    same = np.nonzero(key[1:] == key[:-1])[0]
    same = same[counts[inv[same]] == 2]  # edges shared by exactly two faces
    return np.stack([fid[same], fid[same + 1]], axis=1)


def pair_faces(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (i, j) of faces facing each other across a thin shell: for each face i the
    nearest centroid j behind it (within 6 % of the largest extent, 15 mm for a 250 mm
    diaphragm) whose normal is opposite. Faces without such a partner are left out, so
    ``len(i) / len(faces)`` tells how much of a surface is a thin shell."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    nF = len(f)
    n, _ = face_normals(v, f)
    c = v[f].mean(axis=1)
    k = min(24, nF)
    ext = np.ptp(v, axis=0)
    max_gap = 0.06 * float(ext.max())
    dd, ii = cKDTree(c).query(c, k=k)
    disp = c[ii] - c[:, None, :]
    behind = -np.einsum("fkj,fj->fk", disp, n)
    facing = np.einsum("fkj,fj->fk", n[ii], n)
    lateral = np.sqrt(np.maximum(dd ** 2 - behind ** 2, 0.0))
    ok = (facing < -0.5) & (behind > 0) & (lateral < behind + 0.004 * ext.max()) & (dd < max_gap)
    score = np.where(ok, dd, np.inf)
    best = np.argmin(score, axis=1)
    has = np.isfinite(score[np.arange(nF), best])
    pi = np.nonzero(has)[0]
    return pi, ii[pi, best[pi]]


def split_sheets(vertices: np.ndarray, faces: np.ndarray, *, smoothing_passes: int = 5) -> np.ndarray:
    """Bool per face, True for the superior (thoracic) sheet of an outward-oriented thin shell.

    See the module docstring for the method.
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    nF = len(f)
    n, area = face_normals(v, f)
    c = v[f].mean(axis=1)
    ext = np.ptp(v, axis=0)

    # Pair each face with the face facing it across the shell.
    pi, pj = pair_faces(v, f)

    adj = _face_adjacency(f)
    rows = np.concatenate([adj[:, 0], adj[:, 1], pi, pj])
    cols = np.concatenate([adj[:, 1], adj[:, 0], pj, pi])
    vals = np.concatenate([-np.ones(2 * len(adj)), np.ones(2 * len(pi))])
    off = sp.coo_matrix((vals, (rows, cols)), shape=(nF, nF)).tocsr()
    deg = np.asarray(abs(off).sum(axis=1)).ravel()

    # Weak data term: reference point below and anterior of the centre (abdominal cavity).
    cen = v.mean(axis=0)
    ref = np.array([cen[0], cen[1] - 0.35 * ext[1], v[:, 2].min() - 0.5 * ext[2]])
    d = c - ref
    d /= np.maximum(np.linalg.norm(d, axis=1), 1e-300)[:, None]
    h = np.einsum("ij,ij->i", n, d) * area / max(area.mean(), 1e-300)
    lam = 1e-4
    A = (off + sp.diags(deg + lam)).tocsc()
    x = spsolve(A, lam * h)
    lab = np.where(x > 0, 1.0, -1.0)
    # Majority vote: adjacent faces pull to the same label, paired faces to the opposite.
    for _ in range(smoothing_passes):
        field = -(off @ lab)
        new = np.where(field > 0, 1.0, np.where(field < 0, -1.0, lab))
        if np.array_equal(new, lab):
            break
        lab = new
    return lab > 0


def vertex_sheet(nv: int, faces: np.ndarray, face_sup: np.ndarray) -> np.ndarray:
    """Per-vertex sheet: majority of incident faces; ties and unreferenced go to top."""
    f = np.asarray(faces, np.int64)
    sup = np.bincount(f.ravel(), weights=np.repeat(face_sup.astype(float), 3), minlength=nv)
    tot = np.bincount(f.ravel(), minlength=nv)
    return np.where(sup * 2 >= tot, TOP, BOTTOM).astype(np.int8)


# ---------------------------------------------------------------------- regions
def non_manifold_edges(faces: np.ndarray) -> int:
    """How many edges three or more faces share (a fin, or two surfaces meeting at a
    seam): there the sheets and the springs' rest areas are not those of one wall."""
    f = np.asarray(faces, np.int64)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    return int(np.count_nonzero(counts > 2))


def mesh_warnings(mesh: DiaphragmMesh, links: bool = True) -> list[str]:
    """What about a mesh that loads should still be looked at, one warning a line:
    edges of three or more faces (:func:`non_manifold_edges`), which the loader keeps;
    with ``links`` (a mesh to simulate, not one loaded unlinked to be drawn), two
    sheets with no link between them, which leaves the wall without its
    through-thickness element and zone-of-apposition thickness."""
    said = []
    bad = non_manifold_edges(mesh.faces)
    if bad:
        said.append(f"{mesh.name}: {bad} {'edge is' if bad == 1 else 'edges are'} shared by "
                    "three or more faces (non-manifold: a fin, or surfaces meeting at a "
                    "seam), where the two sheets and the springs are not those of one "
                    "wall; repair the surface (e.g. MeshLab's Repair non Manifold Edges) "
                    "and look at it with `taichi-diaphragm mesh show`")
    if links and len(mesh.links) == 0 and (mesh.sheet == TOP).any() \
            and (mesh.sheet == BOTTOM).any():
        said.append(f"{mesh.name}: the two sheets have no links between them, so the wall "
                    "has no through-thickness element (solver.through_thickness does "
                    "nothing) and metrics.csv no zoa_thickness_mm; link them with "
                    "`taichi-diaphragm mesh prepare SURFACE --out BUNDLE.npz`, or load "
                    "the surface file itself, which the loader links")
    return said


def _edges(faces: np.ndarray) -> np.ndarray:
    f = np.asarray(faces, np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    return np.unique(e, axis=0)


def rim_vertices(faces: np.ndarray, sheet: np.ndarray) -> np.ndarray:
    """Bool per vertex: used by faces of both sheets (the fold where the sheets meet; a
    face belongs to the sheet of at least two of its vertices)."""
    f = np.asarray(faces, np.int64)
    sheet = np.asarray(sheet)
    nv = len(sheet)
    face_top = (sheet[f] == TOP).sum(axis=1) >= 2
    on_top = np.zeros(nv, bool)
    on_bot = np.zeros(nv, bool)
    on_top[f[face_top].ravel()] = True
    on_bot[f[~face_top].ravel()] = True
    return on_top & on_bot


def erode_attachments(region: np.ndarray, edges: np.ndarray, max_passes: int = 100) -> int:
    """Set to muscle, in place, attachment vertices on an edge that joins two different
    attachment groups or an attachment and the central tendon, until no such edge is
    left (of two attachment groups the one with the larger id gives way; the tendon
    never does). Returns how many vertices were changed."""
    e = np.asarray(edges, np.int64)
    n_eroded = 0
    for _ in range(max_passes):
        ra, rb = region[e[:, 0]], region[e[:, 1]]
        att_a, att_b = R.is_attachment(ra), R.is_attachment(rb)
        bad = (ra != rb) & ((att_a & att_b) | (att_a & (rb == R.CENTRAL_TENDON))
                            | (att_b & (ra == R.CENTRAL_TENDON)))
        if not bad.any():
            break
        a, b = e[bad, 0], e[bad, 1]
        drop_a = np.where(att_a[bad] & att_b[bad], region[a] > region[b], att_a[bad])
        drop = np.unique(np.where(drop_a, a, b))
        region[drop] = R.MUSCLE
        n_eroded += len(drop)
    return n_eroded


def label_regions(
    vertices: np.ndarray,
    faces: np.ndarray,
    sheet: np.ndarray,
    *,
    rim_band_mm: float = 8.0,
    lumbar_height_mm: float = 20.0,
    sternal_half_width_mm: float = 15.0,
    costal_max_angle_deg: float = 150.0,
    tendon_radius_fraction: float = 0.2,
    tendon_height_fraction: float = 0.6,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Region id per vertex, the loaded mask, and facts about the rules (module doc)."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    sheet = np.asarray(sheet)
    nv = len(v)
    ext = np.ptp(v, axis=0)
    cx = 0.5 * (v[:, 0].min() + v[:, 0].max())
    cy = v[:, 1].mean()
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    dx = x - cx
    region = np.full(nv, R.MUSCLE, np.int16)

    rim = rim_vertices(f, sheet)
    crura_zone = (np.abs(dx) < 0.25 * ext[0]) & (y > v[:, 1].min() + 0.4 * ext[1])
    rim_pts = v[rim & ~crura_zone]
    if len(rim_pts):
        rim_dist = cKDTree(rim_pts).query(v)[0]
    else:
        rim_dist = np.full(nv, np.inf)
    band = rim_dist <= rim_band_mm

    # Lumbar: crura tips, per side.
    medial = (np.abs(dx) < 0.15 * ext[0]) & (y > v[:, 1].min() + 0.4 * ext[1])
    lumbar = np.zeros(nv, bool)
    for side in (dx < 0, dx >= 0):
        sel = medial & side
        if sel.any():
            lumbar |= sel & (z <= z[sel].min() + lumbar_height_mm)

    # Sternal: anterior midline rim.
    sternal = band & (y < v[:, 1].min() + 0.15 * ext[1]) & (np.abs(dx) < sternal_half_width_mm)
    sternal &= ~lumbar

    # Costal: rest of the rim band outside the crura zone, by side and azimuth.
    theta = np.degrees(np.arctan2(np.abs(dx), -(y - cy)))  # 0 anterior .. 180 posterior
    theta0 = np.degrees(np.arctan2(sternal_half_width_mm, max(cy - v[:, 1].min(), 1e-9)))
    costal = band & ~crura_zone & ~lumbar & ~sternal & (np.abs(dx) >= sternal_half_width_mm)
    costal &= theta <= costal_max_angle_deg
    bins = np.clip(((theta - theta0) / (costal_max_angle_deg - theta0) * 6).astype(int), 0, 5)
    for s_i, side_name in enumerate(R.SIDES):
        side = dx < 0 if side_name == "R" else dx >= 0
        for b, rib in enumerate(R.COSTAL_RIBS):
            region[costal & side & (bins == b)] = R.costal_region(side_name, rib)
    region[sternal] = R.STERNAL
    region[lumbar] = R.LUMBAR

    # Central tendon: upper part near a point between the dome apexes, a bit anterior.
    tops = []
    for side in (dx < 0, dx >= 0):
        sel = np.nonzero(side & (sheet == TOP) & (np.abs(dx) > 0.1 * ext[0]))[0]
        if len(sel) == 0:
            sel = np.nonzero(side)[0]
        tops.append(v[sel[np.argmax(z[sel])]])
    centre = 0.5 * (tops[0] + tops[1])
    centre[1] -= 0.1 * ext[1]
    rxy = np.hypot(x - centre[0], y - centre[1])
    tendon = (rxy < tendon_radius_fraction * ext[0]) & (z > z.min() + tendon_height_fraction * ext[2])
    tendon &= region == R.MUSCLE
    region[tendon] = R.CENTRAL_TENDON

    # Erode: no edge may join two attachment groups, or an attachment and the tendon.
    n_eroded = erode_attachments(region, _edges(f))

    attach = R.is_attachment(region)
    crura_tip_z = z[lumbar].max() if lumbar.any() else z.min()
    loaded = (sheet == TOP) & ~attach & (rim_dist > rim_band_mm) & (z > crura_tip_z + lumbar_height_mm)
    loaded &= ~(crura_zone & (z < z.min() + 0.5 * ext[2]))

    info = {
        "rule": "geometric v1 (taichi_diaphragm.mesh.io.label_regions)",
        "rim_band_mm": rim_band_mm, "lumbar_height_mm": lumbar_height_mm,
        "sternal_half_width_mm": sternal_half_width_mm,
        "costal_max_angle_deg": costal_max_angle_deg,
        "tendon_radius_fraction": tendon_radius_fraction,
        "tendon_height_fraction": tendon_height_fraction,
        "tendon_centre": [float(t) for t in centre],
        "n_rim_vertices": int(rim.sum()), "n_eroded": int(n_eroded),
        "n_loaded": int(loaded.sum()),
    }
    return region, loaded, info


def load_context_meshes(bones: str | os.PathLike | None,
                        lungs: str | os.PathLike | None) -> list:
    """(vertices, faces, rgb) of the bones in folder ``bones`` and of the ``lungs`` file,
    drawn as static context in frames and in the GUI (same millimetre frame).

    Only the attachment bones are taken when present (ribs 7-12, costal cartilage 7,
    xiphoid, T12): the upper rib cage would hide the superior view.
    """
    ctx = []
    if bones:
        d = Path(bones)
        check_folder(d, BONES_FOLDER, "bones folder not found")
        names = ([f"rib{r:02d}_{s}.ply" for s in "LR" for r in range(7, 13)]
                 + [f"costal_cartilage07_{s}.ply" for s in "LR"]
                 + ["xiphoid.ply", "T12_vertebra.ply"])
        files = [d / n for n in names if (d / n).is_file()] or sorted(d.glob("*.ply"))
        if not files:
            raise MeshError(f"{d}: no bone meshes (.ply) in this folder")
        parts = [context_vertices(read_surface(p), p) for p in files]
        check_context_scale([(p, v) for p, (v, _) in zip(files, parts)], d, "bones")
        ctx += [(v, f, (0.92, 0.90, 0.80)) for v, f in parts]
    if lungs:
        p = Path(lungs)
        check_file(p, "a lung mesh file: --lungs takes one surface file (.ply, .obj, ...)",
                   "lungs file not found")
        v, f = context_vertices(read_surface(p), p)
        check_context_scale([(p, v)], p, "lungs")
        ctx.append((v, f, (0.55, 0.70, 0.95)))
    return ctx


def context_vertices(tm, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of a context mesh (a bone, the lungs); :class:`MeshError` for
    NaN or Inf coordinates, which would be drawn (or sampled) anyway."""
    v = np.asarray(tm.vertices, np.float64)
    if not np.all(np.isfinite(v)):
        raise MeshError(f"{path}: vertex coordinates contain NaN or Inf; repair the mesh first")
    return v, np.asarray(tm.faces)


#: a bone file whose extent is this many times the folder's median (or as small) is in
#: other units than the rest: metres among millimetres are 1000 times off. BodyParts3D's
#: own bones lie within 4 times of their median (the xiphoid 21 mm, rib 6 190, median 79)
ODD_SCALE_RATIO = 30.0


def check_context_scale(parts: list, path: Path, what: str) -> None:
    """The millimetre check of :func:`check_millimetres` on context meshes taken together
    (a single bone may be small: the xiphoid is about 20 mm); ``parts`` are (file,
    vertices). Where the files disagree in scale, the odd ones are named, with what to
    scale each by: scaling the whole folder would break the others."""
    typical = {"bones": "the lower rib cage spans about 270 mm",
               "lungs": "the lungs span about 340 mm"}[what]
    extents = [float(np.ptp(v, axis=0).max()) for _, v in parts]
    med = float(np.median(extents))
    odd = [(f, e) for (f, _), e in zip(parts, extents)
           if e > 0 and not med / ODD_SCALE_RATIO <= e <= med * ODD_SCALE_RATIO]
    if odd and len(odd) < len(parts):
        raise MeshError(f"{path}: " + "; ".join(
            f"{Path(f).name} spans {e:.4g} against a median of {med:.3g} for the other "
            f"files, so it is in other units: scale it by "
            f"{10.0 ** round(float(np.log10(med / e))):g}" for f, e in odd)
            + " (the files of a folder must share the BodyParts3D millimetre frame)")
    check_millimetres(np.vstack([v for _, v in parts]), path, typical)
