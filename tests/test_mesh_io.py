"""Loading meshes from files: the BodyParts3D diaphragm, NPZ bundles, refusals."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh

from taichi_diaphragm import regions as R
from taichi_diaphragm.mesh.bundle import BOTTOM, TOP, MeshError
from taichi_diaphragm.mesh.io import load_mesh, save_mesh

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes" / "bodyparts3d"
PLY_6K = SHARED / "diaphragm_FJ3131_6k.ply"
SIDECAR_6K = SHARED / "diaphragm_FJ3131_6k_face_is_superior.npy"


@pytest.fixture(scope="module")
def bp3d():
    return load_mesh(PLY_6K)


@pytest.fixture(scope="module")
def bp3d_no_sidecar(tmp_path_factory):
    d = tmp_path_factory.mktemp("nosidecar")
    shutil.copy(PLY_6K, d / PLY_6K.name)
    return load_mesh(d / PLY_6K.name)


def test_bodyparts3d_loads_with_both_sheets(bp3d):
    m = bp3d
    assert m.n_vertices > 5000
    assert m.meta["sheet_source"].startswith("sidecar")
    n_top = int((m.sheet == TOP).sum())
    n_bot = int((m.sheet == BOTTOM).sum())
    assert n_top > 0.3 * m.n_vertices and n_bot > 0.3 * m.n_vertices
    assert 0 < m.loaded.sum() and not m.loaded[m.sheet == BOTTOM].any()
    assert not R.is_attachment(m.region[m.loaded]).any()


def test_top_faces_point_outward_and_up(bp3d):
    m = bp3d
    v, f = m.vertices, m.faces
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    top_face = (m.sheet[f] == TOP).all(axis=1)
    upper = v[f].mean(axis=1)[:, 2] > np.percentile(v[:, 2], 80)
    # on the upper domes, top faces point up, bottom faces down
    assert np.mean(n[top_face & upper, 2] > 0) > 0.9
    assert np.mean(n[~top_face & upper, 2] < 0) > 0.9


def test_all_region_kinds_present(bp3d):
    counts = np.bincount(bp3d.region, minlength=R.N_REGIONS)
    for rid in (R.MUSCLE, R.CENTRAL_TENDON, R.STERNAL, R.LUMBAR):
        assert counts[rid] > 0, R.REGION_NAMES[rid]
    assert counts[list(R.COSTAL_IDS)].sum() > 0
    # both sides carry costal attachments
    for side in R.SIDES:
        assert sum(counts[R.costal_region(side, r)] for r in R.COSTAL_RIBS) > 0, side
    # lumbar at the crura tips: the lowest part of the mesh
    z = bp3d.vertices[:, 2]
    assert z[bp3d.region == R.LUMBAR].min() == pytest.approx(z.min())
    assert bp3d.region[np.argmin(z)] == R.LUMBAR


def test_attachment_groups_separated_by_muscle(bp3d):
    e = bp3d.edges()
    ra, rb = bp3d.region[e[:, 0]], bp3d.region[e[:, 1]]
    att_a, att_b = R.is_attachment(ra), R.is_attachment(rb)
    differ = ra != rb
    assert not (differ & att_a & att_b).any()
    assert not (att_a & (rb == R.CENTRAL_TENDON)).any()
    assert not (att_b & (ra == R.CENTRAL_TENDON)).any()


def test_links_reported(bp3d):
    frac = bp3d.meta["linked_fraction"]
    print(f"linked fraction (6k, sidecar sheets): {frac:.3f}")
    assert frac > 0.5
    assert len(bp3d.links) > 0
    assert (bp3d.sheet[bp3d.links[:, 0]] == BOTTOM).all()
    assert (bp3d.sheet[bp3d.links[:, 1]] == TOP).all()


def test_sheet_split_without_sidecar_agrees(bp3d_no_sidecar):
    m = bp3d_no_sidecar
    assert m.meta["sheet_source"] == "orientation"
    sup = np.load(SIDECAR_6K)
    # same face order as the file (clean-up keeps it for this mesh)
    assert len(m.faces) == len(sup)
    # recover the face labels from vertex sheets is lossy; compare face labels directly
    from taichi_diaphragm.mesh.io import split_sheets

    lab = split_sheets(m.vertices, m.faces)
    agree = float(np.mean(lab == sup))
    print(f"sheet split agreement with sidecar: {agree:.4f}")
    assert agree > 0.9
    vs_agree = float(np.mean(m.sheet == load_mesh(PLY_6K, link=False).sheet))
    assert vs_agree > 0.9
    assert m.meta["linked_fraction"] > 0.5


def test_npz_round_trip(bp3d, tmp_path):
    p = save_mesh(bp3d, tmp_path / "d.npz")
    m2 = load_mesh(p)
    for name in ("vertices", "faces", "sheet", "region", "loaded", "links"):
        np.testing.assert_array_equal(getattr(m2, name), getattr(bp3d, name))
    assert m2.meta["linked_fraction"] == bp3d.meta["linked_fraction"]
    with pytest.raises(MeshError, match=r"\.npz"):
        save_mesh(bp3d, tmp_path / "d.ply")


def test_garbage_ply(tmp_path):
    p = tmp_path / "garbage.ply"
    p.write_text("this is not a mesh\n" * 20)
    with pytest.raises(MeshError, match="garbage.ply"):
        load_mesh(p)


def test_unknown_extension(tmp_path):
    p = tmp_path / "mesh.xyz"
    p.write_text("1 2 3\n")
    with pytest.raises(MeshError, match=r"unknown mesh format.*\.ply"):
        load_mesh(p)


def test_tiny_mesh(tmp_path):
    p = tmp_path / "tet.ply"
    t = trimesh.creation.box(extents=(100, 100, 100))  # 8 vertices, mm-scale
    t.export(p)
    with pytest.raises(MeshError, match=r"only 8 vertices.*at least 200"):
        load_mesh(p)
    p2 = tmp_path / "tetra.stl"
    tet = trimesh.Trimesh(vertices=[[0, 0, 0], [100, 0, 0], [0, 100, 0], [0, 0, 100]],
                          faces=[[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    tet.export(p2)
    with pytest.raises(MeshError, match="only 4 vertices"):
        load_mesh(p2)


def test_mesh_in_metres(tmp_path):
    t = trimesh.load(PLY_6K, process=False)
    t.apply_scale(0.001)
    p = tmp_path / "metres.ply"
    t.export(p)
    with pytest.raises(MeshError, match=r"not millimetre-scale.*mm.*scale it by 1000 if it "
                                        r"is in metres \(243 mm\)$"):
        load_mesh(p)


@pytest.mark.parametrize("unit, factor, hint", [
    ("centimetres", 0.1, "scale it by 10 if it is in centimetres (243 mm)"),
    ("inches", 1 / 25.4, "scale it by 25.4 if it is in inches (243 mm)"),
    ("tenths", 10.0, "scale it by 0.1 (to about 243 mm)"),
])
def test_mesh_in_other_units_gets_the_right_factor(tmp_path, unit, factor, hint):
    """A centimetre mesh was told to scale by 1000 'if it is in metres'."""
    t = trimesh.load(PLY_6K, process=False)
    t.apply_scale(factor)
    p = tmp_path / f"{unit}.ply"
    t.export(p)
    with pytest.raises(MeshError) as info:
        load_mesh(p)
    assert str(info.value).endswith(hint), str(info.value)


def test_empty_file(tmp_path):
    p = tmp_path / "empty.ply"
    p.write_bytes(b"")
    with pytest.raises(MeshError, match="empty"):
        load_mesh(p)


def test_missing_file(tmp_path):
    with pytest.raises(MeshError, match="no such file"):
        load_mesh(tmp_path / "nope.ply")


def test_nan_coordinates(tmp_path):
    t = trimesh.creation.icosphere(subdivisions=3, radius=100.0)
    t.vertices[5] = np.nan
    p = tmp_path / "nan.obj"
    t.export(p)
    with pytest.raises(MeshError, match="NaN"):
        load_mesh(p)


def test_two_separate_sheets_are_refused_not_halved(tmp_path):
    """The shipped default mesh exported to PLY (two sheets of 3,024 vertices) loaded as
    one sheet, 10% linked, and diverged; it is pointed to `mesh prepare` instead."""
    from taichi_diaphragm.mesh.bundle import DiaphragmMesh

    m = DiaphragmMesh.load(Path(__file__).resolve().parents[1] / "meshes" / "default_6k.npz")
    p = tmp_path / "two_sheets.ply"
    trimesh.Trimesh(m.vertices, m.faces, process=False).export(p)
    with pytest.raises(MeshError, match=r"two_sheets.ply: the surface is in 2 pieces.*100% "
                                        r"of the largest.*two separate sheets.*mesh prepare"):
        load_mesh(p, link=False)


def test_a_small_stray_piece_is_still_dropped(tmp_path):
    """A piece under a quarter of the largest is dropped, as before (here 1%)."""
    t = trimesh.load(PLY_6K, process=False)
    stray = trimesh.creation.icosphere(subdivisions=1, radius=5.0)
    stray.apply_translation(t.vertices.mean(axis=0) + [0.0, 0.0, 300.0])
    p = tmp_path / "with_stray.ply"
    trimesh.util.concatenate([t, stray]).export(p)
    m = load_mesh(p, link=False)
    assert m.n_vertices == len(np.unique(t.faces))


def test_paths_of_the_wrong_kind_say_so(tmp_path):
    """A missing --lungs file was a FileNotFoundError; a file given as --bones was 'not
    found'; a folder given as --mesh was 'no such file'."""
    from taichi_diaphragm.mesh.io import load_context_meshes

    with pytest.raises(MeshError, match="nope.ply: lungs file not found"):
        load_context_meshes(None, tmp_path / "nope.ply")
    with pytest.raises(MeshError, match="is a folder, not a lung mesh file"):
        load_context_meshes(None, tmp_path)
    with pytest.raises(MeshError, match=r"lungs.ply: is a file, not a folder; --bones takes "
                                        r"the folder"):
        load_context_meshes(SHARED / "lungs.ply", None)
    with pytest.raises(MeshError, match="bones folder not found"):
        load_context_meshes(tmp_path / "no_such_dir", None)
    with pytest.raises(MeshError, match=r"is a folder, not a mesh file: pass a bundle"):
        load_mesh(tmp_path)


def test_a_missing_lungs_file_is_exit_2_not_a_traceback(tmp_path):
    from test_cli import cli

    r = cli("run", "--lungs", tmp_path / "nope.ply", "--no-frames", "--out", tmp_path / "o")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "nope.ply: lungs file not found" in r.stderr


def _sphere(path, radius=150.0, nan=False):
    t = trimesh.creation.icosphere(subdivisions=2, radius=radius)
    if nan:
        t.vertices[5] = np.nan
    t.export(path)
    return path


def test_context_meshes_must_be_finite_and_in_millimetres(tmp_path):
    """NaN vertices or lungs in metres were drawn anyway."""
    from taichi_diaphragm.mesh.io import load_context_meshes

    assert len(load_context_meshes(None, _sphere(tmp_path / "lungs.ply"))) == 1
    with pytest.raises(MeshError, match="nan.ply: vertex coordinates contain NaN"):
        load_context_meshes(None, _sphere(tmp_path / "nan.ply", nan=True))
    with pytest.raises(MeshError, match=r"metres.ply: .*not millimetre-scale.*lungs.*scale it "
                                        r"by 1000 if it is in metres \(300 mm\)"):
        load_context_meshes(None, _sphere(tmp_path / "metres.ply", radius=0.15))
    bones = tmp_path / "bones"
    bones.mkdir()
    for name in ("rib07_L.ply", "rib07_R.ply", "xiphoid.ply"):
        t = trimesh.load(SHARED / "bones" / name, process=False)
        t.apply_scale(0.1)
        t.export(bones / name)
    with pytest.raises(MeshError, match=r"bones: .*not millimetre-scale.*rib cage.*by 10 if it "
                                        r"is in centimetres"):
        load_context_meshes(bones, None)
    _sphere(bones / "xiphoid.ply", radius=10.0, nan=True)
    with pytest.raises(MeshError, match="xiphoid.ply: vertex coordinates contain NaN"):
        load_context_meshes(bones, None)


def test_one_bone_in_other_units_is_named(tmp_path):
    """One rib in metres among millimetre bones: the folder was told to scale itself by
    0.1, which would break the other files, and the odd one was not named."""
    from taichi_diaphragm.mesh.io import load_context_meshes
    from taichi_diaphragm.mesh.prepare import load_bones

    bones = tmp_path / "bones"
    shutil.copytree(SHARED / "bones", bones)
    t = trimesh.load(bones / "rib09_R.ply", process=False)
    t.apply_scale(0.001)
    t.export(bones / "rib09_R.ply")
    for load in (lambda: load_context_meshes(bones, None), lambda: load_bones(bones)):
        with pytest.raises(MeshError, match=r"rib09_R.ply spans 0.\d+ against .* scale it by "
                                            r"1000 \(the files of a folder must share"):
            load()


def test_an_upside_down_surface_is_refused(tmp_path):
    """run --mesh with the 6k surface mirrored in z: refused with how to turn it, rather
    than labelled with its crura at the top."""
    t = trimesh.load(PLY_6K, process=False)
    t.vertices[:, 2] *= -1.0
    t.export(tmp_path / "upside_down.ply")
    with pytest.raises(MeshError, match=r"upside_down.ply: the dome does not bulge towards \+Z"):
        load_mesh(tmp_path / "upside_down.ply")
    assert load_mesh(tmp_path / "upside_down.ply", link=False, simulate=False).n_vertices > 0


def test_a_surface_with_front_and_back_swapped_is_refused(tmp_path):
    """The 6k surface turned 180 degrees about z ran with no sternal vertex and a central
    tendon twice its size: the shape rules put the crura where the xiphoid belongs."""
    t = trimesh.load(PLY_6K, process=False)
    t.vertices[:, :2] *= -1.0
    t.export(tmp_path / "turned.ply")
    with pytest.raises(MeshError, match=r"turned.ply: no sternal attachment found .* front "
                                        r"at -Y\?"):
        load_mesh(tmp_path / "turned.ply")
    assert load_mesh(tmp_path / "turned.ply", link=False, simulate=False).n_vertices > 0


@pytest.mark.parametrize("how", ["turned_90", "one_side"])
def test_a_surface_turned_about_z_or_half_of_one_is_refused(tmp_path, how):
    """Turned 90 degrees about z, the 6k surface ran with its 'sternal' part on the side
    and no vertex of costal_R10; its x > 0 half ran as two domes, 'right 24.9 mm, left
    25.0'. The shape rules need a surface wider than deep; mesh prepare too."""
    from taichi_diaphragm.mesh.prepare import prepare_mesh

    t = trimesh.load(PLY_6K, process=False)
    if how == "turned_90":
        t.vertices[:, :2] = np.stack([-t.vertices[:, 1], t.vertices[:, 0]], axis=1)
        said = r"turned about z\?"
    else:
        centre = 0.5 * (t.vertices[:, 0].min() + t.vertices[:, 0].max())
        t.update_faces(np.all(t.vertices[t.faces][:, :, 0] > centre, axis=1))
        t.remove_unreferenced_vertices()
        said = r"One hemidiaphragm alone"
    t.export(tmp_path / f"{how}.ply")
    with pytest.raises(MeshError, match=rf"{how}.ply: the surface is \d+ mm wide \(x\) and "
                                        rf"\d+ mm deep \(y\), 0\.\d\d times .*{said}"):
        load_mesh(tmp_path / f"{how}.ply")
    with pytest.raises(MeshError, match=r"times as wide as deep"):
        prepare_mesh(tmp_path / f"{how}.ply")
    assert load_mesh(tmp_path / f"{how}.ply", link=False, simulate=False).n_vertices > 0


def test_a_flat_surface_is_refused_as_a_surface_not_as_a_bundle(tmp_path):
    """A 3 mm slab of 200 x 150 mm loads with sheets, attachments and a front, but the
    shape rules load none of it, and the model said 'The bundle's 'loaded' marks no
    free vertex...' of a surface file. It is refused when the surface is read, saying
    what the surface lacks."""
    slab = trimesh.creation.box(extents=(200.0, 150.0, 3.0)).subdivide_to_size(max_edge=8.0)
    slab.export(tmp_path / "slab.ply")
    with pytest.raises(MeshError, match=r"slab.ply: no vertex of the superior sheet is where "
                                        r"the breath load acts .* 3 mm tall, not dome-shaped"
                       ) as err:
        load_mesh(tmp_path / "slab.ply")
    assert "bundle's 'loaded'" not in str(err.value)
    assert load_mesh(tmp_path / "slab.ply", link=False, simulate=False).n_vertices > 0


def test_an_inverted_sidecar_is_refused(tmp_path):
    """A sidecar True for the inferior faces was used as it was: the breath load acted on
    the abdominal side and the 'central tendon' shrank to 293 vertices."""
    shutil.copy(PLY_6K, tmp_path / PLY_6K.name)
    np.save(tmp_path / SIDECAR_6K.name, ~np.load(SIDECAR_6K))
    with pytest.raises(MeshError, match=r"the sheets are swapped.*invert it"):
        load_mesh(tmp_path / PLY_6K.name)
    assert load_mesh(tmp_path / PLY_6K.name, link=False, simulate=False).n_vertices > 0


def test_a_bundle_with_swapped_sheets_is_refused(tmp_path):
    """A bundle whose 'sheet' has 0 and 1 the other way round: `run` said only 'no loaded
    top-sheet vertices: the breath load has nowhere to act'."""
    bundle = tmp_path / "swapped.npz"
    mesh = load_mesh(PLY_6K)
    mesh.sheet = (1 - mesh.sheet).astype(mesh.sheet.dtype)
    mesh.links = mesh.links[:, ::-1].copy()
    mesh.loaded[:] = False
    mesh.loaded[mesh.sheet == TOP] = True
    save_mesh(mesh, bundle)
    with pytest.raises(MeshError, match=r"swapped.npz: the sheets are swapped.*mesh prepare"):
        load_mesh(bundle)
    assert load_mesh(bundle, simulate=False).n_vertices == mesh.n_vertices  # mesh show


def test_an_upside_down_bundle_is_refused(tmp_path):
    """A bundle mirrored in z ran to exit 0 with 1.8 / 0.6 mm of 'excursion': only the
    surfaces were checked for the dome's direction."""
    mesh = load_mesh(PLY_6K)
    mesh.vertices = mesh.vertices * np.array([1.0, 1.0, -1.0])
    save_mesh(mesh, tmp_path / "upside.npz")
    with pytest.raises(MeshError, match=r"upside.npz: the dome does not bulge towards \+Z"):
        load_mesh(tmp_path / "upside.npz")
    assert load_mesh(tmp_path / "upside.npz", simulate=False).n_vertices == mesh.n_vertices


def test_inconsistently_wound_faces_are_rewound(tmp_path, bp3d):
    """Every 7th face flipped: refused with 'trimesh needs None to fix that: pip install
    None' (trimesh's repair needs networkx). Rewound, it labels as the original."""
    t = trimesh.load(PLY_6K, process=False)
    t.faces[::7] = t.faces[::7, ::-1]
    t.export(tmp_path / "bad_winding.ply")
    shutil.copy(SIDECAR_6K, tmp_path / "bad_winding_face_is_superior.npy")
    mesh = load_mesh(tmp_path / "bad_winding.ply")
    assert mesh.n_vertices == bp3d.n_vertices
    assert np.array_equal(mesh.region, bp3d.region)
    assert np.array_equal(mesh.sheet, bp3d.sheet)


def test_the_labels_do_not_depend_on_where_the_origin_is(tmp_path, bp3d):
    """The same surface moved so that its origin lies inside it (z from -103 to 103 mm
    rather than 986 to 1193): the loaded area stopped at z = 20 mm, whatever the crura,
    as the crura's height was clipped at 0, and 2000 loaded vertices became 1568."""
    t = trimesh.load(PLY_6K, process=False)
    t.apply_translation([0.0, 100.0, -1090.0])
    t.export(tmp_path / "centred.ply")
    shutil.copy(SIDECAR_6K, tmp_path / "centred_face_is_superior.npy")  # the same sheets
    moved = load_mesh(tmp_path / "centred.ply", link=False)
    assert np.array_equal(moved.region, bp3d.region)
    assert moved.loaded.sum() == bp3d.loaded.sum() and np.array_equal(moved.loaded, bp3d.loaded)


def test_a_non_manifold_surface_is_warned_of(bp3d, tmp_path):
    """A fin (a triangle on an edge that two faces already share) loaded and ran
    without a word; now the edges of three or more faces are counted and `run` warns
    of them. The shipped BodyParts3D surface has none."""
    from taichi_diaphragm.mesh.io import mesh_warnings, non_manifold_edges

    from test_cli import cli

    assert non_manifold_edges(bp3d.faces) == 0 and mesh_warnings(bp3d) == []
    tm = trimesh.load(PLY_6K, process=False)
    v, f = np.asarray(tm.vertices), np.asarray(tm.faces)
    a, b = f[100, 0], f[100, 1]
    tip = 0.5 * (v[a] + v[b]) + 15.0 * np.cross(v[b] - v[a], [0.0, 0.0, 1.0]) / \
        np.linalg.norm(v[b] - v[a])
    finned = tmp_path / "finned.ply"
    trimesh.Trimesh(np.vstack([v, tip]), np.vstack([f, [a, b, len(v)]]),
                    process=False).export(finned)
    assert non_manifold_edges(np.vstack([f, [a, b, len(v)]])) == 1
    (said, unlinked) = mesh_warnings(load_mesh(finned, link=False))
    assert said.startswith("finned: 1 edge is shared by three or more faces"), said
    assert "the two sheets have no links between them" in unlinked, unlinked
    r = cli("run", "--mesh", finned, "--arch", "cpu", "--steps", 1, "--no-frames",
            "--no-progress", "--out", tmp_path / "run")
    assert r.returncode == 0, r.stderr
    assert "warning: finned: 1 edge is shared by three or more faces" in r.stderr, r.stderr


def test_a_face_that_names_a_vertex_twice_is_refused_by_its_row(tmp_path):
    """A bundle with one face [0, 0, 0] passed the bundle's checks; run then said
    'mesh has 1 zero-length edges (duplicate vertices); merge duplicate vertices',
    though no two vertices coincide."""
    from taichi_diaphragm.mesh.bundle import DiaphragmMesh
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    m = generate_diaphragm(2000, link=False)
    with pytest.raises(MeshError, match=r"faces: 1 face\(s\) name a vertex twice, which is no "
                                        r"triangle \(the first, row 7: \[5, 9, 5\]\)"):
        DiaphragmMesh(m.vertices, np.insert(m.faces, 7, [5, 9, 5], axis=0), m.sheet,
                      m.region, m.loaded, name="bad")


def test_duplicate_vertices_are_named_by_their_ids_and_place():
    """'mesh has 1 zero-length edges (duplicate vertices)' named neither the mesh nor
    the vertices to merge."""
    from taichi_diaphragm.mesh.bundle import DiaphragmMesh
    from taichi_diaphragm.mesh.procedural import generate_diaphragm
    from taichi_diaphragm.model import build_model

    m = generate_diaphragm(2000, link=False)
    a, b = (int(i) for i in m.faces[40, :2])
    v = m.vertices.copy()
    v[b] = v[a]
    bad = DiaphragmMesh(v, m.faces, m.sheet, m.region, m.loaded, name="dup")
    with pytest.raises(MeshError, match=r"mesh 'dup' has 1 zero-length edge \(duplicate "
                                        r"vertices: \d+-\d+ at \[") as err:
        build_model(bad)
    assert f"{a}-{b}" in str(err.value) or f"{b}-{a}" in str(err.value), err.value


@pytest.mark.parametrize("stray", [1e30, 900.0])
def test_a_stray_vertex_is_named_rather_than_a_scale(tmp_path, stray):
    """One vertex at 1e30 mm (or 900 mm off) made the 6k surface 'not millimetre-scale:
    scale it by 1e-28' (or 'by 0.1'); the other vertices span 243 mm."""
    t = trimesh.load(PLY_6K, process=False)
    t.vertices[17, 2] += stray
    t.export(tmp_path / "stray.ply")
    with pytest.raises(MeshError, match=r"stray.ply: largest extent is .* mm, but 98% of the "
                                        r"vertices span 2\d\d mm, with 1 vertex far from the "
                                        r"rest \(vertex 17 at .*remove the stray vertices"):
        load_mesh(tmp_path / "stray.ply")
    t.vertices *= 0.001                                  # a mesh in metres is still one
    t.vertices[17, 2] = t.vertices[16, 2]
    t.export(tmp_path / "metres.ply")
    with pytest.raises(MeshError, match="scale it by 1000 if it is in metres"):
        load_mesh(tmp_path / "metres.ply")
