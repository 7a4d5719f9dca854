"""A last complete breath with fewer than 2 frames (frames further apart than a
breath): `run` refuses such a --frame-every up front, and where such a folder exists
anyway (the Python API, an older run) the summary, `report` and `compare` say there is
no excursion to measure (n/a), as breaths.csv leaves the breath out, never 0.0 mm or a
traceback."""
import subprocess
import sys

import pytest
import yaml

import test_cli
from conftest import ROOT

cli, read_metrics = test_cli.cli, test_cli.read_metrics
small_mesh = test_cli.small_mesh   # the module-scoped 2k procedural mesh fixture

API_RUN = """
import sys
from pathlib import Path
from taichi_diaphragm import Simulation, load_preset
from taichi_diaphragm.mesh.bundle import DiaphragmMesh
from taichi_diaphragm.runner import run
params = load_preset("quiet_breathing")          # 800 steps a breath
sim = Simulation(DiaphragmMesh.load(sys.argv[1]), params, arch="cpu")
res = run(sim, params, Path(sys.argv[2]), 1700, 1700, frames=False, progress=False)
print(res.status, res.frames)
print(res.summary.get("unmeasured"))
"""


@pytest.fixture(scope="module")
def sparse_run(tmp_path_factory, small_mesh):
    """1700 steps with a frame every 1700 (frames at steps 0 and 1700): breath 2, the
    last complete one (steps 800-1600), has none."""
    out = tmp_path_factory.mktemp("sparse") / "sparse"
    r = subprocess.run([sys.executable, "-c", API_RUN, str(small_mesh), str(out)],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    return r, out


def test_the_summary_of_a_breath_without_frames_says_so(sparse_run):
    r, out = sparse_run
    status, why = r.stdout.splitlines()[-2:]
    assert status == "complete 2", r.stdout
    assert "breath 2, the last complete one, has no frame" in why
    assert "no excursion to measure" in why and "--frame-every 20" in why
    assert yaml.safe_load((out / "status.yaml").read_text())["status"] == "complete"
    # breaths.csv leaves the breath out, as the summary does
    assert (out / "breaths.csv").read_text().count("\n") == 1
    assert (out / "dome.png").is_file()


def test_report_gives_n_a_for_a_breath_without_frames(sparse_run):
    _, out = sparse_run
    r = cli("report", out)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    md = (out / "report" / "report.md").read_text()
    assert "| right dome excursion | n/a |" in md
    assert "| displaced volume (peak to trough) | n/a |" in md
    assert "0.0 mm" not in md and "has no frame" in md
    assert "No displacement map" in md and not (out / "report" / "displacement_map.png").exists()


def test_compare_gives_n_a_for_a_breath_without_frames(sparse_run, small_mesh, tmp_path):
    _, out = sparse_run
    other = tmp_path / "other"
    r = cli("run", "--mesh", small_mesh, "--arch", "cpu", "--steps", 40, "--no-frames",
            "--no-progress", "--out", other)
    assert r.returncode == 0, r.stderr
    r = cli("compare", out, other, "--out", tmp_path / "cmp")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    md = (tmp_path / "cmp" / "compare.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith(f"| {out.name} |"))
    # the five figures of a run without the lung model, and its thickening fraction
    assert row.count("n/a") == 6, row
    assert "has no frame" in md
    assert ("n/a for other's thickening fraction: the run is shorter than a breath" in md), md
    rows = (tmp_path / "cmp" / "compare.csv").read_text().splitlines()
    assert rows[1].split(",")[2] == "n/a"


@pytest.mark.parametrize("how", [("--steps", 1700), ("--breaths", 2)])
def test_run_refuses_frames_more_than_half_a_breath_apart(how, small_mesh, tmp_path):
    r = cli("run", "--mesh", small_mesh, "--arch", "cpu", *how, "--frame-every", 1700,
            "--no-frames", "--out", tmp_path / "r")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "--frame-every 1700 is more than half a breath (800 steps" in r.stderr
    assert "give --frame-every 400 or less" in r.stderr
    assert not (tmp_path / "r").exists()


def test_a_run_shorter_than_a_breath_takes_any_frame_spacing(small_mesh, tmp_path):
    r = cli("run", "--mesh", small_mesh, "--arch", "cpu", "--steps", 30, "--frame-every",
            1000, "--no-frames", "--no-progress", "--out", tmp_path / "r")
    assert r.returncode == 0, r.stderr
    assert "less than one breath: right" in r.stdout
