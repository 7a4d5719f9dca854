"""Preparing BodyParts3D meshes into simulation bundles (taichi_diaphragm.mesh.prepare).

Real files from SHARED_MESHES, no mocks. The 6k mesh is prepared once for the module
(with bones and lungs, 6 mm target edge). Stated ranges for it (measured 6,579 vertices:
muscle ~4,300, tendon ~1,600, sternal ~19, lumbar ~26, each costal rib 20-100):

* faces with an angle under 10 deg: input ~14 %, prepared < 2 % (measured 0.1 %);
* edge lengths: median within 25 % of the target, 99 % within 0.4-2.2 x target;
* central tendon: 15-35 % of the superior-sheet area (measured ~23 %);
* sternal 5-80 vertices, lumbar 8-120, every costal rib 7-12 per side 5-250,
  costal in all 150-1,200, loaded 15-60 % of the superior sheet's vertices;
* costal vertices near their rib: median distance to the labelled rib < 10 mm for the
  ribs the rim touches (7, 10, 11, 12; measured 3-8 mm), < 50 mm for 8 and 9 (their costal cartilages
  are not in BodyParts3D: the rim there is 25-50 mm from the rib; see prepare's doc).
"""
from __future__ import annotations

import shutil

import numpy as np
import pytest
from scipy.spatial import cKDTree

from taichi_diaphragm import regions as R
from taichi_diaphragm.mesh.bundle import BOTTOM, TOP, DiaphragmMesh, MeshError
from taichi_diaphragm.mesh.prepare import format_report, load_bones, prepare_mesh, quality

from conftest import SHARED_MESHES
from test_cli import cli, read_png

MESH6 = SHARED_MESHES / "diaphragm_FJ3131_6k.ply"
MESH14 = SHARED_MESHES / "diaphragm_FJ3131_14k.ply"
BONES = SHARED_MESHES / "bones"
LUNGS = SHARED_MESHES / "lungs.ply"
TARGET = 6.0


@pytest.fixture(scope="module")
def prepared():
    return prepare_mesh(MESH6, bones_dir=BONES, lungs=LUNGS, target_edge_mm=TARGET)


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    """The same preparation through the CLI (one subprocess for the module)."""
    out = tmp_path_factory.mktemp("prep") / "bp3d_6k.npz"
    r = cli("mesh", "prepare", MESH6, "--bones", BONES, "--lungs", LUNGS,
            "--target-edge", TARGET, "--out", out)
    return r, out


def test_an_existing_bundle_is_kept_unless_overwrite_is_given(bundle, tmp_path):
    """A bundle at --out may hold regions painted by hand in the GUI: preparing again
    over it is refused before any work, and replaces it only with --overwrite."""
    r, made = bundle
    assert r.returncode == 0, r.stderr
    out = tmp_path / "painted.npz"
    shutil.copyfile(made, out)
    before = out.read_bytes()
    again = cli("mesh", "prepare", MESH6, "--out", out)
    assert again.returncode == 2, again.stderr
    assert "the file exists" in again.stderr and "--overwrite" in again.stderr, again.stderr
    assert "remeshing" not in again.stderr, "refused before the work"
    assert out.read_bytes() == before
    forced = cli("mesh", "prepare", MESH6, "--out", out, "--overwrite")
    assert forced.returncode == 0, forced.stderr
    assert out.read_bytes() != before   # without --bones, other attachments
    assert DiaphragmMesh.load(out).n_vertices > 3000


def test_remeshing_removes_slivers(prepared):
    mesh, rep = prepared
    before, after = rep["before"], rep["after"]
    assert before["share_min_angle_below_10deg"] > 0.10, before
    assert after["share_min_angle_below_10deg"] < 0.02, after
    assert after["min_angle_p5_deg"] > 25.0 > before["min_angle_p5_deg"]
    assert 0.75 * TARGET < after["edge_median_mm"] < 1.25 * TARGET
    assert after["edge_max_mm"] < 2.5 * TARGET < before["edge_max_mm"]
    e = mesh.edges()
    el = np.linalg.norm(mesh.vertices[e[:, 0]] - mesh.vertices[e[:, 1]], axis=1)
    lo, hi = np.percentile(el, [1, 99])
    assert 0.4 * TARGET < lo and hi < 2.2 * TARGET, (lo, hi)
    assert quality(mesh.vertices, mesh.faces)["vertices"] == mesh.n_vertices > 3000


def test_two_linked_sheets(prepared):
    mesh, rep = prepared
    assert rep["mode"] == "shell"
    n_top, n_bot = (mesh.sheet == TOP).sum(), (mesh.sheet == BOTTOM).sum()
    assert 0.35 < n_top / mesh.n_vertices < 0.65, (n_top, n_bot)
    assert rep["linked_fraction"] > 0.9
    assert mesh.meta["linked_fraction"] == rep["linked_fraction"]
    lk = mesh.links
    assert (mesh.sheet[lk[:, 0]] == BOTTOM).all() and (mesh.sheet[lk[:, 1]] == TOP).all()
    ll = np.linalg.norm(mesh.vertices[lk[:, 0]] - mesh.vertices[lk[:, 1]], axis=1)
    assert np.median(ll) < 8.0 and ll.max() <= 12.0 + 2 * TARGET


def test_every_region_kind_in_range(prepared):
    mesh, rep = prepared
    c = mesh.region_counts()
    assert rep["regions"]["muscle"]["vertices"] == c["muscle"]
    assert c["muscle"] > 0.4 * mesh.n_vertices
    assert 5 <= c["sternal"] <= 80, c
    assert 8 <= c["lumbar"] <= 120, c
    for side in R.SIDES:
        for rib in R.COSTAL_RIBS:
            assert 5 <= c[f"costal_{side}{rib}"] <= 250, (side, rib, c)
    costal = sum(c[f"costal_{s}{r}"] for s in R.SIDES for r in R.COSTAL_RIBS)
    assert 150 <= costal <= 1200
    assert 0.15 <= rep["tendon_share_of_top"] <= 0.35, rep["tendon_share_of_top"]
    top = mesh.sheet == TOP
    assert 0.15 < mesh.loaded[top].mean() < 0.6
    assert not mesh.loaded[~top].any()
    assert not mesh.loaded[R.is_attachment(mesh.region)].any()
    # the tendon lies on the upper dome, the lumbar tips at the bottom (the left crus's,
    # shorter, 48 mm above the right one's)
    z = mesh.vertices[:, 2]
    assert z[mesh.region == R.CENTRAL_TENDON].mean() > z[mesh.region == R.MUSCLE].mean()
    assert z[mesh.region == R.LUMBAR].max() < np.percentile(z, 15)


def test_both_crura_are_attached(prepared):
    """The tip of each crus is lumbar: the right one's at x -15..-5 mm, the left one's
    at x 10..20 mm (BodyParts3D's midline is x = 0, the xiphoid's). The sides were
    split at the vertex mean, which after remeshing lies 6.6 mm to the right, on the
    right crus: its tip then stood for both and the left crus hung free."""
    mesh, _ = prepared
    x = mesh.vertices[:, 0]
    lumbar = mesh.region == R.LUMBAR
    assert (lumbar & (x < -5.0)).sum() >= 5, "right crus"
    assert (lumbar & (x > 5.0)).sum() >= 5, "left crus"
    assert not (lumbar & (np.abs(x) <= 5.0)).any(), "lumbar on the midline, between the crura"


def test_attachment_groups_separated_by_muscle(prepared):
    mesh, _ = prepared
    e = mesh.edges()
    ra, rb = mesh.region[e[:, 0]], mesh.region[e[:, 1]]
    aa, ab = R.is_attachment(ra), R.is_attachment(rb)
    assert not np.any(aa & ab & (ra != rb)), "an edge joins two attachment groups"
    assert not np.any(aa & (rb == R.CENTRAL_TENDON)) and not np.any(ab & (ra == R.CENTRAL_TENDON))


def test_costal_vertices_near_their_rib(prepared):
    mesh, rep = prepared
    bones = load_bones(BONES)
    for rid, pts in bones["rib_points"].items():
        sel = mesh.region == rid
        med = float(np.median(cKDTree(pts).query(mesh.vertices[sel])[0]))
        side, rib = R.costal_side_rib(rid)
        limit = 50.0 if rib in (8, 9) else 10.0
        assert med < limit, (side, rib, med)
        assert rep["costal_median_distance_mm"][R.REGION_NAMES[rid]] == pytest.approx(med, abs=0.5)
    # costal vertices are on the correct side
    x = mesh.vertices[:, 0] - mesh.vertices[:, 0].mean()
    for rid in R.COSTAL_IDS:
        side, _ = R.costal_side_rib(rid)
        xs = x[mesh.region == rid]
        assert (xs < 0).all() if side == "R" else (xs > 0).all()


def test_cli_prepare_then_run(bundle, tmp_path):
    r, out = bundle
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    assert "faces with an angle < 10 deg" in r.stdout and "costal_L12" in r.stdout
    m = DiaphragmMesh.load(out)
    assert m.meta["linked_fraction"] > 0.9
    run = cli("run", "--mesh", out, "--preset", "quiet_breathing", "--arch", "cpu",
              "--no-frames", "--breaths", 1, "--no-progress", "--out", tmp_path / "run")
    assert run.returncode == 0, run.stderr
    assert "complete" in run.stdout and "dome excursion" in run.stdout
    z = np.load(tmp_path / "run" / "positions.npz")
    assert np.all(np.isfinite(z["positions"]))
    assert np.abs(z["positions"][-1] - z["rest_positions"]).max() < 100.0
    # Same preset on the procedural default: the right dome within 15 %, the left within
    # 35 % (measured 3 % and 18 %). The real left dome moves less: it is lower and
    # flatter (its apex 16 mm below the right one, against 10 mm procedurally) and the
    # lungs above it leave it 47 % of the load rather than 53 %.
    ref = cli("run", "--preset", "quiet_breathing", "--arch", "cpu", "--no-frames",
              "--breaths", 1, "--no-progress", "--out", tmp_path / "procedural")
    assert ref.returncode == 0, ref.stderr
    real = _excursions(tmp_path / "run" / "metrics.csv")
    proc = _excursions(tmp_path / "procedural" / "metrics.csv")
    assert abs(real[0] - proc[0]) < 0.15 * proc[0], (real, proc)
    assert abs(real[1] - proc[1]) < 0.35 * proc[1], (real, proc)


def _excursions(metrics_csv):
    from test_cli import read_metrics

    m = read_metrics(metrics_csv)
    return tuple(float(m[f"dome_{s}_dz_mm"].max() - m[f"dome_{s}_dz_mm"].min())
                 for s in ("right", "left"))


def test_cli_prepare_says_what_it_is_doing(bundle):
    """Remeshing to 3 mm takes 40 s on two cores, to 1 mm minutes, and prepare printed
    nothing until the end: each step is named on stderr as it starts, with the time so
    far, and the remeshing with the face count it aims at."""
    import re

    r, _ = bundle
    steps = re.findall(r"^taichi-diaphragm: \[ *[\d.]+ s\] (\w+)", r.stderr, re.M)
    assert steps == ["reading", "reading", "reading", "remeshing", "splitting", "linking",
                     "labelling"], r.stderr
    said = re.search(r"remeshing 11,842 faces to 6 mm edges \(about ([\d,]+) faces\)", r.stderr)
    assert said and 10_000 < int(said[1].replace(",", "")) < 16_000, r.stderr


def test_region_areas_are_said_to_be_of_both_sheets(bundle):
    """The region table gave 'muscle 1409.6 cm^2' under 'area (cm^2)' beside 'superior
    sheet area 1094 cm^2': its areas are of both sheets (they add up to the whole
    wall's, about twice the superior sheet's), and the header says so."""
    import re

    r, _ = bundle
    assert re.search(r"region +vertices +area, both sheets \(cm\^2\)", r.stdout), r.stdout
    areas = [float(a) for a in re.findall(r"^  (?:muscle|central_tendon|sternal|lumbar|costal_\w+)"
                                          r" +\d+ +([\d.]+)$", r.stdout, re.M)]
    top = float(re.search(r"superior sheet area (\d+) cm\^2", r.stdout)[1])
    assert len(areas) == len(R.REGION_NAMES) and 1.8 * top < sum(areas) < 2.2 * top


def test_cli_show_writes_png(bundle, tmp_path):
    _, out = bundle
    png = tmp_path / "show.png"
    r = cli("mesh", "show", out, "--out", png, "--bones", BONES, "--size", 200)
    assert r.returncode == 0, r.stderr
    assert "central_tendon" in r.stdout
    img = read_png(png)
    assert img.shape == (200, 600, 3)
    for k in range(3):  # each view shows something
        assert img[:, 200 * k:200 * (k + 1)].std() > 10


def _refused(tmp_path, path, *extra):
    r = cli("mesh", "prepare", path, "--out", tmp_path / "x.npz", *extra)
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "x.npz").exists()
    return r.stderr


def test_refuses_unusable_meshes(tmp_path):
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=4)
    sphere.apply_scale(100.0)
    sphere.export(tmp_path / "sphere.ply")
    assert "not a thin shell" in _refused(tmp_path, tmp_path / "sphere.ply")
    tiny = trimesh.creation.icosphere(subdivisions=1)
    tiny.apply_scale(100.0)
    tiny.export(tmp_path / "tiny.ply")
    assert "only 42 vertices" in _refused(tmp_path, tmp_path / "tiny.ply")
    (tmp_path / "garbage.ply").write_bytes(b"ply\nformat nonsense\x00\x01\x02" * 20)
    assert "could not read" in _refused(tmp_path, tmp_path / "garbage.ply")
    assert "no such file" in _refused(tmp_path, tmp_path / "missing.ply")
    # a flat disc without --lungs was told to check a lungs file it was never given
    disc = trimesh.creation.cylinder(radius=120, height=3, sections=128).subdivide().subdivide()
    disc.export(tmp_path / "flat_disc.ply")
    said = _refused(tmp_path, tmp_path / "flat_disc.ply")
    assert "lungs file" not in said and "is the surface a dome" in said
    assert "label_regions':" not in said, said      # the rule's words read as a sentence
    # a bundle is what mesh prepare makes: it said 'unknown surface format .npz'
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    generate_diaphragm(2000).save(tmp_path / "bundle.npz")
    said = _refused(tmp_path, tmp_path / "bundle.npz")
    assert "already a bundle" in said and "run --mesh" in said, said


def test_too_few_vertices_after_remeshing():
    # a 25 mm target leaves ~650 vertices (the remesher saturates near 20 mm edges)
    with pytest.raises(MeshError, match="too few vertices"):
        prepare_mesh(MESH6, target_edge_mm=25.0, min_vertices=1000)


def test_a_tiny_target_edge_is_refused_before_remeshing(monkeypatch):
    """--target-edge 0.01 asked pymeshlab for some 5e9 faces and was killed for memory;
    the face count is estimated from the area first, and the message gives the
    smallest edge allowed, which is allowed (and a little less is not)."""
    import re

    from taichi_diaphragm.mesh import prepare as prep

    def no_remeshing(*args, **kwargs):
        raise AssertionError("remeshing started")

    monkeypatch.setattr(prep, "_remesh", no_remeshing)
    with pytest.raises(MeshError) as info:
        prepare_mesh(MESH6, target_edge_mm=0.01)
    said = re.search(r"--target-edge 0.01 mm would make about ([\d,]+) faces .*use "
                     r"--target-edge ([\d.]+) mm or more", str(info.value))
    assert said, str(info.value)
    assert int(said[1].replace(",", "")) > 1e9
    smallest = float(said[2])
    _, v, f, _ = prep._load_clean(MESH6, prep.MIN_PREPARED_VERTICES)
    prep._check_face_budget(v, f, MESH6, smallest)
    with pytest.raises(MeshError, match="would make about 2,0"):
        prep._check_face_budget(v, f, MESH6, smallest - 0.01)


def test_without_bones_and_lungs_falls_back_to_geometry():
    mesh, rep = prepare_mesh(MESH6, target_edge_mm=0)
    assert rep["after"] is None and rep["before"]["vertices"] == mesh.n_vertices
    c = mesh.region_counts()
    assert c["lumbar"] > 0 and c["sternal"] > 0 and c["central_tendon"] > 0
    assert sum(c[f"costal_{s}{r}"] for s in R.SIDES for r in R.COSTAL_RIBS) > 50
    assert mesh.loaded.any() and rep["linked_fraction"] > 0.9
    said = format_report(rep)   # and says so: the bundle's attachments are guesses
    assert "costal attachments: without bones, " in said, said
    assert "sternal attachment: without bones, " in said and "loaded: without lungs, " in said


def test_the_report_says_where_the_attachments_come_from(prepared):
    """Prepare printed the region table and nothing of the rules behind it: a bundle
    made without --bones (attachments from the rim's shape) read like one made with."""
    _, rep = prepared
    said = format_report(rep)
    assert "costal attachments: nearest rib 7-12" in said, said
    assert ("ribs without their costal cartilage, bridged up to 50 mm: costal_R8, costal_R9, "
            "costal_L8, costal_L9") in said, said
    assert "sternal attachment: xiphoid within 15 mm" in said
    assert "loaded: top sheet, not attachment, lung within 80 mm above" in said


def test_deep_spontaneous_runs_through_its_peak_on_the_real_mesh(prepared):
    """deep_spontaneous on the prepared 6k mesh, one breath: at peak inspiration the
    muscle next to the sternum stretches to a strain of about 2.2, under the limit of
    4 (8.7 when the preset turned the ribs three times Table 1's maxima, the sternum
    moving 18 mm), and by the end of the breath the largest strain is back under 1. No
    column turns inside out (measured: none under 0.36 of its volume; -0.83 before the
    attached columns' passes, with those ribs)."""
    from taichi_diaphragm.config import load_preset
    from taichi_diaphragm.model import COLUMN_VOLUME_FLOOR
    from taichi_diaphragm.sim import Simulation
    from taichi_diaphragm.stability import edge_strains

    mesh, _ = prepared
    p = load_preset("deep_spontaneous")
    sim = Simulation(mesh, p, arch="cpu", warn=lambda *_: None)
    m = sim.model
    peak, lowest = 0.0, np.inf
    for _ in range(100):  # the breath's 2,000 steps; the health check runs every 10
        sim.step(20)
        x = sim.positions()
        peak = max(peak, float(edge_strains(m, x).max()))
        q = x[m.columns]
        v = np.einsum("ij,ij->i", q[:, 1] - q[:, 0],
                      np.cross(q[:, 2] - q[:, 0], q[:, 3] - q[:, 0])) / 6.0
        lowest = min(lowest, float((v / m.column_volume).min()))
    assert 1.0 < peak < p.solver.max_strain, peak
    assert edge_strains(m, x).max() < 1.0
    assert lowest > 0.5 * COLUMN_VOLUME_FLOOR, f"a column kept {lowest:.3f} of its volume"


def test_14k_prepares_and_runs(tmp_path):
    from taichi_diaphragm.backend import init_backend
    from taichi_diaphragm.config import load_preset
    from taichi_diaphragm.sim import Simulation

    mesh, rep = prepare_mesh(MESH14, bones_dir=BONES, lungs=LUNGS, target_edge_mm=TARGET)
    assert rep["after"]["share_min_angle_below_10deg"] < 0.02
    assert rep["linked_fraction"] > 0.9
    assert 0.15 <= rep["tendon_share_of_top"] <= 0.35
    init_backend("cpu", "f32", quiet=True)
    sim = Simulation(mesh, load_preset("quiet_breathing"), arch="cpu")
    sim.step(100)
    sim.check_health()
    x = sim.positions()
    assert np.all(np.isfinite(x))
    assert np.abs(x - mesh.vertices).max() > 0.01



def test_bones_and_lungs_paths_and_contents_are_checked(tmp_path):
    """The same checks as for the frames' context: a file for --bones, a folder for
    --lungs, a missing --input, NaN and non-millimetre bones and lungs."""
    import trimesh

    from taichi_diaphragm.mesh.prepare import _read_lungs

    with pytest.raises(MeshError, match="is a file, not a folder; --bones takes the folder"):
        load_bones(LUNGS)
    with pytest.raises(MeshError, match="is a folder, not a lung mesh file"):
        _read_lungs(tmp_path)
    with pytest.raises(MeshError, match="is a folder, not a surface file"):
        prepare_mesh(tmp_path)
    t = trimesh.load(LUNGS, process=False)
    t.apply_scale(0.001)
    t.export(tmp_path / "lungs_m.ply")
    with pytest.raises(MeshError, match="lungs_m.ply: .*not millimetre-scale.*by 1000 if it is "
                                        "in metres"):
        _read_lungs(tmp_path / "lungs_m.ply")
    bones = tmp_path / "bones"
    bones.mkdir()
    for name in ("rib07_L.ply", "rib08_L.ply"):
        b = trimesh.load(BONES / name, process=False)
        b.apply_scale(0.1)
        b.export(bones / name)
    with pytest.raises(MeshError, match="bones: .*not millimetre-scale.*centimetres"):
        load_bones(bones)
    b = trimesh.load(BONES / "rib07_L.ply", process=False)
    b.vertices[0] = np.nan
    b.export(bones / "rib07_L.ply")
    with pytest.raises(MeshError, match="rib07_L.ply: vertex coordinates contain NaN"):
        load_bones(bones)


def test_bones_of_one_side_only_are_refused_before_remeshing(tmp_path):
    """A bones folder with ribs of one side (here rib 7 left alone) left the other side
    with no costal attachment; with rib 7 alone, no costal vertex at all, and the bundle
    was written with 17 lumbar vertices holding the whole diaphragm."""
    bones = tmp_path / "bones"
    bones.mkdir()
    shutil.copy(BONES / "rib07_L.ply", bones)
    with pytest.raises(MeshError, match=r"no rib of the patient's right side \(rib07_R.ply "
                                        r"\.\.\. rib12_R.ply\); it has rib07_L.ply"):
        load_bones(bones)


def test_a_side_without_costal_attachment_is_refused(tmp_path):
    """Ribs 7 of both sides but no costal cartilage: no rim vertex is within 15 mm of
    either rib, so neither side has a costal attachment; refused, saying which bones it
    had and what to add, rather than written."""
    bones = tmp_path / "bones"
    bones.mkdir()
    for name in ("rib07_L.ply", "rib07_R.ply"):
        shutil.copy(BONES / name, bones)
    with pytest.raises(MeshError, match=r"no costal attachment on the patient's right side: "
                                        r"no rim vertex within 15 mm of rib07_R.ply"):
        prepare_mesh(MESH6, bones_dir=bones, target_edge_mm=0)


def test_bones_without_the_xiphoid_place_the_sternal_part_by_the_rims_shape(tmp_path):
    """A bones folder without xiphoid.ply gave no sternal vertex, and the report still
    said 'xiphoid within 15 mm': the sternal part hung free. It is now placed as without
    bones, by the rim's shape, and the report says why."""
    bones = tmp_path / "bones"
    bones.mkdir()
    for f in BONES.glob("*.ply"):
        if f.name != "xiphoid.ply":
            (bones / f.name).symlink_to(f)
    mesh, rep = prepare_mesh(MESH6, bones_dir=bones, target_edge_mm=0)
    assert (mesh.region == R.STERNAL).sum() > 0
    assert "no xiphoid.ply" in rep["rules"]["sternal_rule"]
    assert "no xiphoid.ply" in format_report(rep)


def _reframed(tmp_path, name, reframe):
    """The 6k surface with its vertices passed through ``reframe`` ((N, 3) -> (N, 3))."""
    import trimesh

    t = trimesh.load(MESH6, process=False)
    t.vertices = reframe(np.asarray(t.vertices))
    t.export(tmp_path / name)
    return tmp_path / name


@pytest.mark.parametrize("name, reframe, hint", [
    ("upside_down.ply", lambda v: v * [1.0, 1.0, -1.0], r"mirror it in z"),
    ("y_up.ply", lambda v: v[:, [0, 2, 1]] * [1.0, 1.0, -1.0], r"\(x, -z, y\)"),
])
def test_a_mesh_that_is_not_z_up_is_refused(tmp_path, name, reframe, hint):
    """Upside down, prepare said 'no superior-sheet vertex lies under the lungs: check the
    lungs file', with no lungs given; Y-up (as glTF exports), it wrote a bundle whose
    'costal' and 'lumbar' vertices lay anywhere. A diaphragm's rim lies a third of its
    height below the middle of its wall; these say how to turn the mesh."""
    path = _reframed(tmp_path, name, reframe)
    with pytest.raises(MeshError, match=r"does not bulge towards \+Z.*" + hint):
        prepare_mesh(path, target_edge_mm=0)


def test_each_rib_tree_is_built_once(prepared, monkeypatch):
    """The ribs without cartilage (8, 9 per side) are each compared with every other
    rib; that rebuilt the other ribs' KD-trees for each of them, 44 trees and 4 of the
    8.4 s of preparing the 6k mesh. One tree a rib, one for all the bone points."""
    from taichi_diaphragm.mesh import io as mio
    from taichi_diaphragm.mesh import prepare as prep

    built = []

    class CountingTree(cKDTree):
        def __init__(self, data, *args, **kwargs):
            built.append(len(data))
            super().__init__(data, *args, **kwargs)

    mesh, _ = prepared
    bones = load_bones(BONES)
    monkeypatch.setattr(prep, "cKDTree", CountingTree)
    region, _, _ = prep.label_prepared_regions(
        mesh.vertices, mesh.faces, mesh.sheet, rim=mio.rim_vertices(mesh.faces, mesh.sheet),
        bones=bones)
    assert np.array_equal(region, mesh.region)
    assert len(built) <= len(bones["rib_points"]) + 3, len(built)
