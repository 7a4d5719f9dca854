"""Tests of the procedural two-sheet diaphragm (taichi_diaphragm.mesh.procedural)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from taichi_diaphragm import regions as R
from taichi_diaphragm.mesh.bundle import BOTTOM, TOP, DiaphragmMesh
from taichi_diaphragm.mesh.procedural import generate_diaphragm

ROOT = Path(__file__).parents[1]
REAL_DIR = Path(__file__).parents[1].parent / "shared" / "meshes" / "bodyparts3d"
REAL = REAL_DIR / "diaphragm_FJ3131_6k.ply"
THICK = 3.0


@pytest.fixture(scope="module")
def mesh6k() -> DiaphragmMesh:
    return generate_diaphragm(6000, thickness_mm=THICK)


def _top_faces(m):
    return m.faces[np.all(m.sheet[m.faces] == TOP, axis=1)]


@pytest.mark.parametrize("n", [2000, 6000, 60000])
def test_vertex_count_near_target(n):
    m = generate_diaphragm(n, link=False) if n != 6000 else generate_diaphragm(n)
    assert abs(m.n_vertices - n) <= 0.10 * n
    assert (m.sheet == TOP).sum() == (m.sheet == BOTTOM).sum()


def test_sheets_separate_and_connected(mesh6k):
    m = mesh6k
    e = m.edges()
    assert not np.any(m.sheet[e[:, 0]] != m.sheet[e[:, 1]]), "an edge joins the sheets"
    for sh in (TOP, BOTTOM):
        f = m.faces[np.all(m.sheet[m.faces] == sh, axis=1)]
        tm = trimesh.Trimesh(m.vertices, f, process=False)
        comps = trimesh.graph.connected_components(tm.edges, nodes=np.unique(f))
        assert len(comps) == 1, f"sheet {sh} has {len(comps)} pieces"


def test_orientation(mesh6k):
    m = mesh6k
    V = m.vertices
    ft = _top_faces(m)
    n = np.cross(V[ft[:, 1]] - V[ft[:, 0]], V[ft[:, 2]] - V[ft[:, 0]])
    # on the domes (upper part) the top sheet faces the thorax (+Z)
    high = V[ft].mean(1)[:, 2] > 1150
    assert np.mean(n[high, 2] > 0) > 0.97
    # consistent winding: every interior top edge is used once in each direction
    d = np.concatenate([ft[:, [0, 1]], ft[:, [1, 2]], ft[:, [2, 0]]])
    und = np.sort(d, axis=1)
    _, inv, cnt = np.unique(und, axis=0, return_inverse=True, return_counts=True)
    fwd = (d[:, 0] < d[:, 1]).astype(int)
    s = np.bincount(inv.ravel(), weights=fwd, minlength=len(cnt))
    interior = cnt == 2
    assert np.all(s[interior] == 1), "inconsistent face orientation"
    assert cnt.max() <= 2, "non-manifold edge"


def test_triangle_quality(mesh6k):
    m = mesh6k
    T = m.vertices[m.faces]
    L = np.stack([np.linalg.norm(T[:, (i + 1) % 3] - T[:, (i + 2) % 3], axis=1) for i in range(3)], 1)
    cos = [(L[:, (i + 1) % 3] ** 2 + L[:, (i + 2) % 3] ** 2 - L[:, i] ** 2)
           / (2 * L[:, (i + 1) % 3] * L[:, (i + 2) % 3]) for i in range(3)]
    min_angle = np.degrees(np.arccos(np.clip(np.max(cos, axis=0), -1, 1)))
    # measured at 6k: 1st percentile ~7.5 deg, ~15 % of faces under 20 deg (the
    # posterior notch and the rim are the worst); guard against regressions
    assert np.percentile(min_angle, 5) > 10.0
    assert np.mean(min_angle < 20.0) < 0.25
    e = L.ravel()
    assert np.percentile(e, 99) < 2.5 * np.median(e)


def test_thickness(mesh6k):
    m = mesh6k
    nt = (m.sheet == TOP).sum()
    top, bot = m.vertices[:nt], m.vertices[nt:]
    assert np.allclose(np.linalg.norm(top - bot, axis=1), THICK)
    # and the bottom sheet lies ~thickness from the top surface
    tm = trimesh.Trimesh(m.vertices, _top_faces(m), process=False)
    _, d, _ = trimesh.proximity.closest_point(tm, bot[::7])
    assert np.median(d) == pytest.approx(THICK, abs=0.3)


def test_anatomy_size_and_domes(mesh6k):
    m = mesh6k
    V = m.vertices[m.sheet == TOP]
    ext = np.ptp(m.vertices, axis=0)
    assert np.all(np.abs(ext / np.array([243.0, 179.0, 207.0]) - 1) < 0.15), ext
    assert np.allclose(m.vertices.mean(0), [-1, -106, 1108], atol=15)
    right = V[V[:, 0] < 0, 2].max()
    left = V[V[:, 0] > 0, 2].max()
    assert 8.0 <= right - left <= 25.0, (right, left)


def test_regions(mesh6k):
    m = mesh6k
    counts = np.bincount(m.region, minlength=R.N_REGIONS)
    assert np.all(counts > 0), dict(zip(R.REGION_NAMES, counts))
    e = m.edges()
    ra, rb = m.region[e[:, 0]], m.region[e[:, 1]]
    att_a, att_b = R.is_attachment(ra), R.is_attachment(rb)
    assert not np.any(att_a & att_b & (ra != rb)), "two attachment groups touch"
    assert not np.any(att_a & (rb == R.CENTRAL_TENDON)), "attachment touches the tendon"
    assert not np.any(att_b & (ra == R.CENTRAL_TENDON)), "attachment touches the tendon"
    # costal side by the sign of X
    V = m.vertices
    for side in R.SIDES:
        for rib in R.COSTAL_RIBS:
            x = V[m.region == R.costal_region(side, rib), 0]
            assert np.all(x < 0) if side == "R" else np.all(x >= 0)
    # loaded: top sheet only, no attachment, no crus
    assert not np.any(m.loaded & (m.sheet == BOTTOM))
    assert not np.any(m.loaded & R.is_attachment(m.region))
    # the domes facing the lungs: a large share of the top sheet, none of it steep
    assert m.loaded.sum() > 0.3 * (m.sheet == TOP).sum()
    from taichi_diaphragm.mesh.geometry import vertex_normals
    from taichi_diaphragm.mesh.procedural import LOAD_MIN_NORMAL_Z
    faces_top = m.faces[np.all(m.sheet[m.faces] == TOP, axis=1)]
    nz = vertex_normals(m.vertices, faces_top, weighted=False)[:, 2]
    assert np.all(nz[m.loaded] >= LOAD_MIN_NORMAL_Z - 1e-9), "a steep vertex is loaded"


def test_central_tendon_share(mesh6k):
    m = mesh6k
    ft = _top_faces(m)
    tm = trimesh.Trimesh(m.vertices, ft, process=False)
    share = np.sum(tm.area_faces * np.mean(m.region[ft] == R.CENTRAL_TENDON, axis=1)) / tm.area
    # documented rule in procedural.py: 25-35 % of the top-sheet area
    assert 0.25 <= share <= 0.35, share


def test_links(mesh6k):
    m = mesh6k
    assert m.meta["linked_fraction"] > 0.95
    b, t = m.links[:, 0], m.links[:, 1]
    assert np.all(m.sheet[b] == BOTTOM) and np.all(m.sheet[t] == TOP)
    L = np.linalg.norm(m.vertices[b] - m.vertices[t], axis=1)
    # a link goes to a vertex of the top face above: thickness away at its foot, up to
    # about sqrt(thickness^2 + edge^2) for the other two vertices of that face
    edge = m.meta["max_edge_mm"]
    assert L.max() <= np.hypot(THICK, edge) + 1.0
    # the nearest of each vertex's three links is ~ the thickness
    nearest = np.minimum.reduceat(L, np.arange(0, len(L), 3))
    assert np.median(nearest) == pytest.approx(THICK, abs=0.3)
    assert np.mean(np.abs(nearest - THICK) < 1.0) > 0.9


def test_mean_surface_distance_to_bodyparts3d(mesh6k):
    m = mesh6k
    real = trimesh.load(REAL, process=False)
    _, d1, _ = trimesh.proximity.closest_point(real, m.vertices[m.sheet == TOP])
    proc = trimesh.Trimesh(m.vertices, m.faces, process=False)
    _, d2, _ = trimesh.proximity.closest_point(proc, np.asarray(real.vertices))
    sym = 0.5 * (d1.mean() + d2.mean())
    # Measured: 3.4 mm (procedural top -> real) and 2.6 mm (real -> procedural), 3.0 mm
    # symmetric. The bound of 5 mm leaves margin for platform differences while staying
    # well under the 10 mm aim; the residual sits in the posterior notch (smoothed by
    # the low-order rim series) and on the crura.
    assert d1.mean() < 6.0 and d2.mean() < 6.0
    assert sym < 5.0, (d1.mean(), d2.mean())


def test_shipped_default_bundle_matches(mesh6k):
    shipped = DiaphragmMesh.load(ROOT / "meshes" / "default_6k.npz")
    assert shipped.n_vertices == mesh6k.n_vertices
    assert np.allclose(shipped.vertices, mesh6k.vertices, atol=1e-6)
    assert np.array_equal(shipped.region, mesh6k.region)
    assert np.array_equal(shipped.faces, mesh6k.faces)
    assert np.array_equal(shipped.loaded, mesh6k.loaded)
    assert (ROOT / "meshes" / "default_6k.npz").stat().st_size < 2_000_000


def test_sizes_out_of_range_or_of_the_wrong_type_are_refused():
    """generate_diaphragm(10**12) ran until killed, "3000" failed comparing a str with
    an int, and NaN deep in int(); each is refused at once, saying what to give."""
    for bad, error, said in (("3000", TypeError, "whole number of vertices"),
                             (float("nan"), TypeError, "whole number of vertices"),
                             (True, TypeError, "whole number of vertices"),
                             (10 ** 12, ValueError, "out of range; use 500 to 4,000,000"),
                             (100, ValueError, "out of range; use 500")):
        with pytest.raises(error, match=said):
            generate_diaphragm(bad)
    assert generate_diaphragm(np.int64(2000), link=False).n_vertices > 1900


def test_a_mesh_shows_its_size_not_its_arrays():
    m = generate_diaphragm(2000, link=False)
    assert repr(m) == (f"DiaphragmMesh({m.name!r}: {m.n_vertices:,} vertices, "
                       f"{len(m.faces):,} faces, 0 links)")
