"""`taichi-diaphragm compare RUN_DIR ... --out DIR`: runs side by side, the parameters
they differ in found from their params.yaml, the figures those of breaths.csv."""
import csv

import numpy as np
import pytest

from taichi_diaphragm.config import load_preset

import test_cli

cli = test_cli.cli
read_metrics = test_cli.read_metrics
small_mesh = test_cli.small_mesh   # the module-scoped 2k procedural mesh fixture


@pytest.fixture(scope="module")
def sweep(tmp_path_factory, small_mesh):
    """A sweep of the breath force over two runs of one breath."""
    root = tmp_path_factory.mktemp("sweep")
    for force in (20, 40):
        r = cli("run", "--mesh", small_mesh, "--arch", "cpu", "--breaths", 1, "--no-frames",
                "--no-progress", "--set", f"breathing.breath_force={force}",
                "--out", root / f"f{force}")
        assert r.returncode == 0, r.stderr
    return root


def test_compare_finds_the_swept_parameter_and_gives_breaths_csv_figures(sweep, tmp_path):
    out = tmp_path / "cmp"
    r = cli("compare", sweep / "f20", sweep / "f40", "--out", out)
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(open(out / "compare.csv")))
    assert [row["run"] for row in rows] == ["f20", "f40"]
    assert [float(row["breathing.breath_force"]) for row in rows] == [20.0, 40.0]
    assert not {"name", "solver.dt", "description"} & set(rows[0]), "only what differs"
    for row in rows:
        b = read_metrics(sweep / row["run"] / "breaths.csv")
        assert row["breath"] == "1"
        assert float(row["dome_excursion_right_mm"]) == pytest.approx(
            b["dome_right_dz_mm_range"][-1], rel=1e-6)
        assert float(row["displaced_volume_mL"]) == pytest.approx(
            b["displaced_volume_mL_range"][-1], rel=1e-6)
        assert float(row["max_strain_muscle"]) == pytest.approx(
            b["max_strain_muscle_peak"][-1], rel=1e-6)
        assert "tidal_volume_mL" not in row, "no lung model, no tidal volume column"
    assert float(rows[1]["dome_excursion_right_mm"]) > 1.5 * float(
        rows[0]["dome_excursion_right_mm"]), "twice the force, a deeper breath"
    md = (out / "compare.md").read_text()
    assert "the runs differ in `breathing.breath_force`." in md
    assert "| f40 | 40.0 | 1 |" in md
    assert (out / "compare.png").stat().st_size > 10000


def test_compare_refuses_one_run_or_a_folder_that_is_no_run(sweep, tmp_path):
    r = cli("compare", sweep / "f20", "--out", tmp_path / "a")
    assert r.returncode == 2 and "two runs or more" in r.stderr
    r = cli("compare", sweep / "f20", tmp_path / "nope", "--out", tmp_path / "b")
    assert r.returncode == 2 and "Traceback" not in r.stderr and "nope" in r.stderr
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_a_lung_model_run_brings_its_figures_and_the_others_leave_them_empty(
        sweep, small_mesh, tmp_path):
    vc = tmp_path / "vc"
    r = cli("run", "--mesh", small_mesh, "--arch", "cpu", "--preset", "lung_protective_vc",
            "--breaths", 1, "--no-frames", "--no-progress", "--out", vc)
    assert r.returncode == 0, r.stderr
    r = cli("compare", sweep / "f20", vc, "--out", tmp_path / "cmp")
    assert r.returncode == 0, r.stderr
    rows = {row["run"]: row for row in csv.DictReader(open(tmp_path / "cmp" / "compare.csv"))}
    b = read_metrics(vc / "breaths.csv")
    assert float(rows["vc"]["tidal_volume_mL"]) == pytest.approx(
        b["lung_volume_mL_range"][-1], rel=1e-6)
    v = load_preset("lung_protective_vc").ventilation
    assert float(rows["vc"]["plateau_cmH2O"]) == pytest.approx(
        v.peep + float(rows["vc"]["tidal_volume_mL"]) / 1000.0 / v.compliance)
    # driving pressure is over the total PEEP, the set one and what the expiration left
    assert float(rows["vc"]["total_peep_cmH2O"]) == pytest.approx(
        v.peep + float(rows["vc"]["intrinsic_peep_cmH2O"]))
    assert 0.0 <= float(rows["vc"]["intrinsic_peep_cmH2O"]) < 0.01
    assert float(rows["vc"]["driving_pressure_cmH2O"]) == pytest.approx(
        float(rows["vc"]["plateau_cmH2O"]) - float(rows["vc"]["total_peep_cmH2O"]))
    # a passive patient: no muscle pressure, no work of breathing
    assert float(rows["vc"]["peak_muscle_pressure"]) == 0.0
    assert float(rows["vc"]["muscle_work_J_per_L"]) == 0.0
    assert float(rows["vc"]["muscle_work_J_per_min"]) == 0.0
    assert rows["f20"]["tidal_volume_mL"] == "" and rows["f20"]["plateau_cmH2O"] == ""
    assert rows["f20"]["muscle_work_J_per_L"] == ""
    assert rows["vc"]["ventilation.mode"] == "volume_control"
    md = (tmp_path / "cmp" / "compare.md").read_text()
    head = next(line for line in md.splitlines() if line.startswith("| run |"))
    assert " work of breathing (J/L) |" in head and " driving pressure (cmH2O) |" in head
    # per litre the work falls as the support's breaths grow, a minute it need not
    assert " work of breathing (J/min) |" in head


def test_runs_on_other_meshes_are_told_apart(sweep, tmp_path):
    """The same parameters on another mesh (the 3k procedural one against the sweep's
    2k): compare said 'the runs have the same parameters' and gave no mesh, so a
    comparison of the BodyParts3D 6k and 14k bundles read as one run twice. The mesh is
    a column where the runs differ in it, and named in the heading where they do not."""
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    mesh = tmp_path / "procedural_3k.npz"
    generate_diaphragm(3000).save(mesh)
    r = cli("run", "--mesh", mesh, "--arch", "cpu", "--steps", 40, "--frame-every", 20,
            "--no-frames", "--no-progress", "--set", "breathing.breath_force=20",
            "--out", tmp_path / "other")
    assert r.returncode == 0, r.stderr
    r = cli("compare", sweep / "f20", tmp_path / "other", "--out", tmp_path / "cmp")
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(open(tmp_path / "cmp" / "compare.csv")))
    meshes = [row["mesh"] for row in rows]
    assert meshes[0] != meshes[1] and all("vertices)" in m for m in meshes), meshes
    md = (tmp_path / "cmp" / "compare.md").read_text()
    assert "the runs differ in the mesh." in md, md
    r = cli("compare", sweep / "f20", sweep / "f40", "--out", tmp_path / "same")
    md = (tmp_path / "same" / "compare.md").read_text()
    assert "All on the mesh procedural" in md and "| mesh |" not in md, md


def test_a_run_given_twice_is_refused(sweep, tmp_path):
    """`compare runs/f20 runs/f20` (a typo for f40) wrote a table of one run twice, 'the
    runs have the same parameters'; it is refused, naming the run, before anything is
    written."""
    r = cli("compare", sweep / "f20", sweep / "f40", sweep / "f20", "--out", tmp_path / "c")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert f"{sweep / 'f20'} is given twice" in r.stderr, r.stderr
    assert not (tmp_path / "c").exists()


def test_a_folder_that_mixes_two_runs_is_refused_as_report_refuses_it(sweep, tmp_path):
    """compare took a folder whose metrics.csv and positions.npz hold other frames
    (metrics.csv cut short), which report refuses: it runs report's check."""
    import shutil

    mixed = tmp_path / "mixed"
    shutil.copytree(sweep / "f20", mixed)
    lines = (mixed / "metrics.csv").read_text().splitlines(keepends=True)
    (mixed / "metrics.csv").write_text("".join(lines[:10]))
    r = cli("compare", mixed, sweep / "f40", "--out", tmp_path / "cmp")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "the folder mixes two runs" in r.stderr and str(mixed) in r.stderr
    assert not (tmp_path / "cmp").exists()
    assert "the folder mixes two runs" in cli("report", mixed).stderr


def test_a_run_folder_is_refused_as_the_comparisons_out(sweep):
    """compare --out RUN wrote compare.md/.csv/.png among a run's files, which a later
    run --overwrite keeps."""
    before = sorted(p.name for p in (sweep / "f40").iterdir())
    r = cli("compare", sweep / "f20", sweep / "f40", "--out", sweep / "f40")
    assert r.returncode == 2 and "is a run folder (it has status.yaml)" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert sorted(p.name for p in (sweep / "f40").iterdir()) == before


def test_meshes_of_one_name_and_size_are_told_apart_by_their_content(sweep, tmp_path):
    """A BodyParts3D bundle prepared with the lungs and one without have one name and
    vertex count but other loaded areas (16.4 against 10.2 mm of excursion), and compare
    said 'All on the mesh diaphragm_FJ3131_6k_prepared'. status.yaml has a fingerprint
    of the mesh's content, and compare names it where the names agree."""
    import yaml

    from taichi_diaphragm.mesh.bundle import DiaphragmMesh
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    mesh = generate_diaphragm(2000)
    fewer = DiaphragmMesh(mesh.vertices, mesh.faces, mesh.sheet, mesh.region,
                          mesh.loaded & (mesh.vertices[:, 1] < np.median(mesh.vertices[:, 1])),
                          mesh.links, name=mesh.name, meta=mesh.meta)
    assert fewer.fingerprint() != mesh.fingerprint()
    assert mesh.fingerprint() == generate_diaphragm(2000).fingerprint()
    runs = []
    for name, m in (("all", mesh), ("fewer", fewer)):
        path = m.save(tmp_path / f"{name}.npz")
        runs.append(tmp_path / name)
        r = cli("run", "--mesh", path, "--arch", "cpu", "--steps", 40, "--frame-every", 20,
                "--no-frames", "--no-progress", "--out", runs[-1])
        assert r.returncode == 0, r.stderr
        status = yaml.safe_load((runs[-1] / "status.yaml").read_text())
        assert status["mesh_fingerprint"] == m.fingerprint()
    r = cli("compare", *runs, "--out", tmp_path / "cmp")
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(open(tmp_path / "cmp" / "compare.csv")))
    assert [row["mesh"] for row in rows] == [
        f"{mesh.name} ({mesh.n_vertices} vertices, mesh {m.fingerprint()})"
        for m in (mesh, fewer)]
    assert "the runs differ in the mesh." in (tmp_path / "cmp" / "compare.md").read_text()


def test_a_run_without_a_mesh_fingerprint_is_not_told_apart_by_it():
    """A run written before status.yaml held the fingerprint, beside one written after
    on the same mesh, read as 'the runs differ in the mesh': only one had a fingerprint
    to show. Where any run of a name has none, none of them is told apart by it."""
    from taichi_diaphragm.compare import meshes_of

    old = {"mesh": "m", "vertices": 5}
    new = dict(old, mesh_fingerprint="1a2b3c4d5e6f")
    other = dict(old, mesh_fingerprint="0f0f0f0f0f0f")
    assert meshes_of([old, new]) == ["m (5 vertices)"] * 2
    assert meshes_of([new, dict(new)]) == ["m (5 vertices)"] * 2
    assert meshes_of([new, other]) == ["m (5 vertices, mesh 1a2b3c4d5e6f)",
                                       "m (5 vertices, mesh 0f0f0f0f0f0f)"]
    assert meshes_of([old, new, other])[0] == "m (5 vertices)"
