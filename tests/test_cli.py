"""End to end through the ``taichi-diaphragm`` command, in subprocesses, on the CPU."""
import csv
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from taichi_diaphragm import regions as R
from taichi_diaphragm.config import load_preset
from taichi_diaphragm.mesh.procedural import generate_diaphragm
from taichi_diaphragm.metrics import LUNG_METRICS

from conftest import ROOT, SHARED_MESHES

BACKGROUND = np.array([0.13, 0.14, 0.17]) * 255


def cli(*args, env=None, timeout=300):
    e = dict(os.environ)
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "taichi_diaphragm.cli", *map(str, args)],
                          capture_output=True, text=True, env=e, timeout=timeout, cwd=ROOT)


def read_metrics(path: Path) -> dict:
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    assert rows, f"{path} has no rows"
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def read_png(path: Path) -> np.ndarray:
    import matplotlib.image as mpimg  # test-only reader
    return (mpimg.imread(path)[..., :3] * 255).astype(np.uint8)


def caption_box(img: np.ndarray) -> tuple[slice, slice]:
    """The rows and columns of a frame's caption (its text and legend, in an imgui
    window that is nearly black, unlike the background and the mesh)."""
    ys, xs = np.nonzero(img.max(axis=2) < 25)
    assert len(ys) > 1000, "the frame has no caption"
    return slice(0, ys.max() + 3), slice(0, xs.max() + 3)


@pytest.fixture(scope="module")
def small_mesh(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("mesh") / "procedural_2k.npz"
    generate_diaphragm(2000).save(path)
    return path


@pytest.fixture(scope="module")
def quiet_run(tmp_path_factory, small_mesh):
    out = tmp_path_factory.mktemp("run") / "quiet"
    r = cli("run", "--preset", "quiet_breathing", "--mesh", small_mesh, "--arch", "cpu",
            "--breaths", 1, "--frame-every", 80, "--out", out)
    return r, out


def test_run_writes_everything(quiet_run):
    r, out = quiet_run
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    assert r.stdout.count("backend x64") == 1, "the backend in use is printed, once"
    assert "[Taichi]" not in r.stdout, "Taichi's banner is in what a script reads"
    assert str(out) in r.stdout, "the output folder is printed"
    assert "dome excursion" in r.stdout
    assert "of bottom vertices linked" in r.stdout
    frames = sorted((out / "frames").glob("frame_*.png"))
    m = read_metrics(out / "metrics.csv")
    assert len(frames) == len(m["step"]) == 11, (len(frames), len(m["step"]))
    for k, v in m.items():
        assert np.all(np.isfinite(v)), f"{k} has NaN/Inf"
    z = np.load(out / "positions.npz")
    assert z["positions"].shape == (11, len(z["rest_positions"]), 3)
    assert z["positions"].dtype == np.float32 and np.all(np.isfinite(z["positions"]))
    assert list(z["region_names"]) == list(R.REGION_NAMES)
    assert z["regions"].max() < len(z["region_names"])
    np.testing.assert_allclose(z["times"], m["time_s"])
    # the times are the steps times dt, not a running sum's last-digit drift
    dt = load_preset("quiet_breathing").solver.dt
    assert list(m["time_s"]) == [round(s * dt, 10) for s in m["step"]], m["time_s"]
    assert load_preset(out / "params.yaml") == load_preset("quiet_breathing")
    plot = read_png(out / "dome.png")
    assert plot.shape[0] > 200 and plot.std() > 10, "dome.png is blank"
    status = yaml.safe_load((out / "status.yaml").read_text())
    assert status["status"] == "complete" and status["frames"] == 11, status
    assert not (out / "positions.partial.f32").exists(), "the partial positions were left"


def test_frames_show_the_mesh(quiet_run):
    _, out = quiet_run
    frames = sorted((out / "frames").glob("frame_*.png"))
    first, peak = read_png(frames[0]), read_png(frames[4])
    box = caption_box(first)  # the preset, time, dome displacement and legend
    for img in (first, peak):
        differs = np.abs(img.astype(float) - BACKGROUND).sum(axis=2) > 30
        differs[box] = False
        assert differs.mean() > 0.15, f"only {differs.mean():.1%} of the frame shows the mesh"
    assert np.abs(first.astype(float) - peak.astype(float)).mean() > 1.0, \
        "the frame at peak inspiration looks like the first one: nothing moved"
    assert np.abs(first[box].astype(float) - peak[box].astype(float)).max() > 100, \
        "the caption did not change with the time"


def test_colour_by_displacement(tmp_path, small_mesh, quiet_run):
    out = tmp_path / "disp"
    r = cli("run", "--mesh", small_mesh, "--arch", "cpu", "--steps", 300, "--frame-every", 300,
            "--colour", "displacement", "--no-progress", "--out", out)
    assert r.returncode == 0, r.stderr
    region_frame = read_png(quiet_run[1] / "frames" / "frame_00003.png").astype(float)
    disp_frames = [read_png(f).astype(float) for f in sorted((out / "frames").glob("*.png"))]
    assert len(disp_frames) == 2
    assert np.abs(disp_frames[0] - disp_frames[1]).mean() > 1.0, "colours did not follow motion"
    assert np.abs(disp_frames[1] - region_frame).mean() > 5.0, "displacement looks like regions"


def test_options_that_do_nothing_are_warned_of(tmp_path, small_mesh):
    """An option the run ignores gets one warning line saying what and why (exit 0):
    the frame options with --no-frames, --disp-max with region colouring, a --set
    ventilation.* other than the mode without a lung mode; none where they are used."""
    base = ["run", "--mesh", small_mesh, "--arch", "cpu", "--steps", 5, "--no-progress"]

    def warnings(*extra):
        r = cli(*base, *extra, "--out", tmp_path / str(len(list(tmp_path.iterdir()))))
        assert r.returncode == 0, r.stderr
        return [x for x in r.stderr.splitlines() if "warning:" in x]

    said = warnings("--no-frames", "--colour", "displacement", "--disp-max", 30,
                    "--view", "superior", "--lungs", SHARED_MESHES / "lungs.ply")
    assert len(said) == 1, said
    assert ("--colour, --disp-max, --view, --lungs only change the frames, and "
            "--no-frames writes none: ignored") in said[0]
    said = warnings("--disp-max", 30, "--frame-every", 5)
    assert len(said) == 1 and "--disp-max 30 has no effect without --colour displacement" \
        in said[0], said
    said = warnings("--no-frames", "--set", "ventilation.peep=3", "--set",
                    "ventilation.compliance=0.05")
    assert len(said) == 1, said
    assert ("ventilation.compliance, ventilation.peep (set by the preset or --set): "
            "ignored: with ventilation.mode none") in said[0]
    # the same keys in a preset file, without a mode, were taken silently
    preset = tmp_path / "peep_without_a_mode.yaml"
    preset.write_text("ventilation:\n  peep: 8.0\n  compliance: 0.05\n")
    said = warnings("--no-frames", "--preset", preset)
    assert len(said) == 1 and "ventilation.compliance, ventilation.peep (set by" in said[0], \
        said
    assert warnings("--colour", "displacement", "--disp-max", 30, "--frame-every", 5,
                    "--set", "ventilation.mode=cpap", "--set", "ventilation.peep=3") == []


def test_the_displacement_scale_is_set_and_a_saturated_one_is_reported(tmp_path, small_mesh):
    """--disp-max sets the top of the colour scale in every frame: at 0.001 mm the moved
    wall is all the map's top (yellow) and the run says what --disp-max would fit; at
    1000 mm it is all the bottom (dark) and nothing is said. A scale of 0 is refused."""
    def run(top):
        out = tmp_path / f"scale_{top}"
        r = cli("run", "--mesh", small_mesh, "--arch", "cpu", "--steps", 100,
                "--frame-every", 100, "--colour", "displacement", "--disp-max", top,
                "--no-progress", "--out", out)
        assert r.returncode == 0, r.stderr
        img = read_png(out / "frames" / "frame_00001.png").astype(float)
        mesh = np.abs(img - BACKGROUND).sum(axis=2) > 30
        mesh[caption_box(img)] = False
        yellow = (img[..., 0] > 1.3 * img[..., 2]) & (img[..., 1] > 1.3 * img[..., 2])
        return r.stdout, yellow[mesh].mean()

    said, yellow_small = run(0.001)
    assert "viridis from 0 to 0.001 mm" in said
    assert "--disp-max" in said.split("note:")[1], said
    said, yellow_large = run(1000)
    assert "note:" not in said
    assert yellow_small > 0.8 and yellow_large < 0.1, (yellow_small, yellow_large)
    r = cli("run", "--mesh", small_mesh, "--steps", 10, "--colour", "displacement",
            "--disp-max", 0, "--out", tmp_path / "zero")
    assert r.returncode == 2 and "expected a length in mm above 0" in r.stderr
    assert "Traceback" not in r.stderr


def test_dome_descends_on_inspiration_and_returns(quiet_run):
    _, out = quiet_run
    m = read_metrics(out / "metrics.csv")
    for side in ("right", "left"):
        dz = m[f"dome_{side}_dz_mm"]
        peak = int(np.argmin(dz))
        assert dz[peak] < -5.0, f"{side} dome moved only {dz[peak]:.1f} mm"
        assert 0.2 < m["phase"][peak] < 0.5 or m["phase"][peak] == 0, \
            f"{side} dome deepest at phase {m['phase'][peak]:.2f}, not near end-inspiration (1/3)"
        assert abs(dz[-1]) < 0.1 * abs(dz[peak]), \
            f"{side} dome at end-expiration is still {dz[-1]:.1f} mm from rest"


def test_quiet_breathing_excursion_in_physiological_band(tmp_path):
    """Quiet breathing on the default mesh: dome excursion 1.0-2.9 cm.

    Band: physiology.md section 1 - quiet breathing 1.8 +/- 0.3 cm (men) and 1.6 +/- 0.3
    (women), lower limit of normal 1.0 / 0.9 cm (Boussuges 2009, M-mode); supine
    2.32 +/- 0.54 cm (n = 757). The lower limit of normal and one SD above the supine
    mean (2.86 cm) bound it.
    """
    out = tmp_path / "quiet_band"
    r = cli("run", "--preset", "quiet_breathing", "--arch", "cpu", "--breaths", 2,
            "--no-frames", "--no-progress", "--out", out)
    assert r.returncode == 0, r.stderr
    m = read_metrics(out / "metrics.csv")
    last = m["time_s"] >= m["time_s"][-1] - load_preset("quiet_breathing").breathing.period
    for side in ("right", "left"):
        dz = m[f"dome_{side}_dz_mm"][last]
        exc_cm = (dz.max() - dz.min()) / 10
        assert 1.0 <= exc_cm <= 2.9, f"{side} dome excursion {exc_cm:.2f} cm outside 1.0-2.9"


def test_a_support_too_stiff_for_dt_is_named_before_and_when_it_diverges(tmp_path, small_mesh):
    """abdomen.support_stiffness 6,000 Pa/mm (in range, up to 1e4) diverged in the first
    steps at dt 5 ms, with no warning and a fix naming dt, the relaxations and the
    breath force, not the support: a vertex on it alone allows dt <= 2.6 ms."""
    r = cli("run", "--mesh", small_mesh, "--arch", "cpu", "--set",
            "abdomen.support_stiffness=6000", "--steps", 50, "--no-frames", "--no-progress",
            "--out", tmp_path / "r")
    assert r.returncode == 3 and "Traceback" not in r.stderr, (r.returncode, r.stderr)
    warning = next(x for x in r.stderr.splitlines() if "warning:" in x)
    assert re.search(r"unstable for the abdominal support: at abdomen.support_stiffness = "
                     r"6000 Pa/mm a vertex on the abdominal support alone allows "
                     r"dt <= 0\.002\d+ s, under dt = 0\.005 s; consider solver\.dt <= "
                     r"0\.002\d* s, or abdomen\.support_stiffness <= \d+ Pa/mm", warning), warning
    error = next(x for x in r.stderr.splitlines() if "error:" in x)
    assert "diverged" in error and "The abdominal support is the likeliest cause" in error
    assert "lower the breath force" not in error, error
    # its one frame is nothing to plot, and report said only that, not why
    rep = cli("report", tmp_path / "r")
    assert rep.returncode == 2 and "fewer than two frames" in rep.stderr, rep.stderr
    assert "the run did not complete (diverged: simulation diverged at step" in rep.stderr


def test_the_split_schedule_off_the_cpu_is_refused_in_one_line(tmp_path, small_mesh):
    """solver.schedule: split on Vulkan was the right message as a traceback (exit 1):
    the command caught the simulation's mesh and time-step refusals only."""
    r = cli("run", "--mesh", small_mesh, "--arch", "vulkan", "--set", "solver.schedule=split",
            "--steps", 5, "--no-frames", "--no-progress", "--out", tmp_path / "r")
    assert r.returncode == 2 and "Traceback" not in r.stderr, (r.returncode, r.stderr)
    assert "solver.schedule: split runs on the CPU only" in r.stderr, r.stderr
    assert not (tmp_path / "r").exists()


def test_no_vulkan_says_how_to_install_and_no_frames_still_works(tmp_path, small_mesh):
    env = {"VK_ICD_FILENAMES": "/nonexistent/icd.json", "VK_DRIVER_FILES": "/nonexistent/icd.json"}
    r = cli("run", "--mesh", small_mesh, "--arch", "cpu", "--steps", 20,
            "--out", tmp_path / "a", env=env)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "mesa-vulkan-drivers" in r.stderr and "--no-frames" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    r = cli("run", "--mesh", small_mesh, "--arch", "cpu", "--steps", 20, "--no-frames",
            "--out", tmp_path / "b", env=env)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "b" / "positions.npz").is_file()
    assert len(read_metrics(tmp_path / "b" / "metrics.csv")["step"]) >= 2


def _png_complete(path: Path) -> bool:
    data = path.read_bytes()
    return data.startswith(b"\x89PNG\r\n\x1a\n") and data.endswith(b"IEND\xaeB`\x82")


def test_ctrl_c_leaves_complete_files(tmp_path, small_mesh):
    out = tmp_path / "interrupted"
    proc = subprocess.Popen(
        [sys.executable, "-m", "taichi_diaphragm.cli", "run", "--mesh", str(small_mesh),
         "--arch", "cpu", "--breaths", "20", "--frame-every", "5", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "frames").glob("*.png"))) < 4:
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (proc.returncode, err)
    assert "Traceback" not in err and "interrupted" in err
    frames = sorted((out / "frames").glob("frame_*.png"))
    assert len(frames) >= 4 and all(_png_complete(f) for f in frames)
    assert not list(out.rglob("*.tmp")), "a temporary file was left behind"
    m = read_metrics(out / "metrics.csv")
    z = np.load(out / "positions.npz")
    assert len(z["positions"]) == len(m["step"]) >= len(frames) - 1
    assert np.all(np.isfinite(z["positions"]))
    status = yaml.safe_load((out / "status.yaml").read_text())
    assert status["status"] == "interrupted" and status["signal"] == "SIGINT", status
    assert status["frames"] == len(m["step"])


def test_bad_preset_and_unstable_dt_fail_clearly(tmp_path, small_mesh):
    bad = tmp_path / "bad.yaml"
    bad.write_text("breathing:\n  breath_force: 1000\n")
    r = cli("run", "--preset", bad, "--mesh", small_mesh, "--out", tmp_path / "o")
    assert r.returncode == 2 and "breathing.breath_force" in r.stderr and "Traceback" not in r.stderr
    unstable = tmp_path / "unstable.yaml"
    unstable.write_text("solver:\n  dt: 0.05\n")
    r = cli("run", "--preset", unstable, "--mesh", small_mesh, "--arch", "cpu",
            "--no-frames", "--out", tmp_path / "o2")
    assert r.returncode == 2, r.stderr
    assert "solver.dt <=" in r.stderr and "Traceback" not in r.stderr
    r = cli("run", "--mesh", tmp_path / "nope.ply", "--out", tmp_path / "o3")
    assert r.returncode == 2 and "Traceback" not in r.stderr


@pytest.mark.parametrize("args, said", [
    (["run", "--breaths", "0"], "--breaths: expected a number of breaths above 0, got '0'"),
    (["run", "--breaths", "-1"], "--breaths: expected a number of breaths above 0"),
    (["run", "--breaths", "nan"], "--breaths: expected a number of breaths above 0"),
    (["run", "--steps", "0"], "--steps: expected a whole number above 0, got '0'"),
    (["run", "--frame-every", "0"], "--frame-every: expected a whole number above 0"),
    (["validate", "--breaths", "1.5"], "--breaths: expected a whole number above 0"),
    (["gui", "--res", "12x"], "--res: expected WIDTHxHEIGHT in pixels, e.g. 1280x800"),
    (["gui", "--res", "10x10"], "--res: expected a width and a height of 64-16384 pixels"),
    (["gui", "--steps-per-frame", "0"], "--steps-per-frame: expected a whole number above 0"),
    (["mesh", "show", "b.npz", "--size", "-5"], "--size: expected a whole number of pixels"),
    (["mesh", "show", "b.npz", "--size", "20000"], "64-4096, got '20000'"),
    (["mesh", "prepare", "s.ply", "--out", "b.npz", "--target-edge", "-1"],
     "--target-edge: expected a length in mm, 0 (no remeshing) or above, got '-1'"),
    (["mesh", "prepare", "s.ply", "--out", "b.npz", "--target-edge", "six"],
     "--target-edge: expected a length in mm, 0 (no remeshing) or above, got 'six'"),
    (["mesh", "prepare", "s.ply", "--out", "b.npz", "--target-edge", "nan"],
     "--target-edge: expected a length in mm"),
])
def test_counts_and_sizes_out_of_range_are_refused_before_anything_runs(args, said, capsys):
    """A count of 0, a negative or NaN one, or a window size that is not WxH is refused
    by the parser (exit 2, the flag named), not run as a default or a traceback."""
    from taichi_diaphragm.cli import main

    with pytest.raises(SystemExit) as stop:
        main([*args, "--out", "unused"] if args[0] == "run" else args)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert said in err and "Traceback" not in err, err


def test_a_backend_that_crashes_on_start_is_an_error_not_a_segfault(tmp_path, small_mesh):
    """Taichi's OpenGL back end segfaults on start on a machine without a GL context
    (these ones): the run says so and exits 2; where it works, the run runs."""
    r = cli("run", "--arch", "opengl", "--mesh", small_mesh, "--steps", 5, "--no-frames",
            "--no-progress", "--out", tmp_path / "gl")
    assert r.returncode in (0, 2), (r.returncode, r.stderr[-2000:])
    if r.returncode == 2:
        assert "backend 'opengl'" in r.stderr and "--arch cpu" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_ctrl_c_before_a_run_takes_over_is_one_line_not_a_traceback(monkeypatch, capsys):
    """Ctrl-C while the mesh loads or the kernels compile, before run() handles the
    signals itself: exit 130 with one line."""
    import taichi_diaphragm.cli as command_line

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(command_line, "cmd_presets", interrupted)
    assert command_line.main(["presets"]) == 130
    err = capsys.readouterr().err
    assert "interrupted by the user (Ctrl-C)" in err and "Traceback" not in err


def test_the_command_line_loads_the_simulator_only_for_a_command_that_needs_it():
    """The package's names load their modules on first use (PEP 562): importing the
    command line loads neither Taichi nor NumPy, so `--help` answers at once, without
    Taichi's banner, and a Ctrl-C while a command loads them is main()'s one line."""
    heavy = "{'taichi', 'numpy', 'scipy', 'trimesh'}"
    r = subprocess.run([sys.executable, "-c", "import sys, taichi_diaphragm.cli; "
                        f"print(sorted({heavy} & set(sys.modules)))"],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "[]", (r.stdout, r.stderr)
    r = subprocess.run([sys.executable, "-m", "taichi_diaphragm", "--help"],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 0 and r.stdout.startswith("usage: taichi-diaphragm"), r
    assert "[Taichi]" not in r.stdout + r.stderr
    import taichi_diaphragm
    from taichi_diaphragm.sim import Simulation

    assert taichi_diaphragm.Simulation is Simulation and "Simulation" in dir(taichi_diaphragm)
    with pytest.raises(AttributeError, match="no attribute 'Simulaton'"):
        taichi_diaphragm.Simulaton


def test_output_into_a_closed_pipe_ends_quietly():
    """`taichi-diaphragm presets | head -1`: once the reader has gone, the command stops
    with 141 (128 + SIGPIPE), as other tools do, and no BrokenPipeError traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "taichi_diaphragm", "presets"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT)
    proc.stdout.close()  # before it writes its first line
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == 141, err
    assert "Traceback" not in err and "BrokenPipe" not in err, err


def test_divergence_stops_cleanly_without_nan(tmp_path, small_mesh):
    p = tmp_path / "explode.yaml"
    p.write_text("solver:\n  max_strain: 0.05\nbreathing:\n  breath_force: 600\n")
    out = tmp_path / "boom"
    r = cli("run", "--preset", p, "--mesh", small_mesh, "--arch", "cpu", "--no-frames",
            "--steps", 400, "--frame-every", 10, "--out", out)
    assert r.returncode == 3, (r.returncode, r.stderr)
    assert "diverged" in r.stderr and "rolled back" in r.stderr and "Traceback" not in r.stderr
    m = read_metrics(out / "metrics.csv")
    assert all(np.all(np.isfinite(v)) for v in m.values())
    assert np.all(np.isfinite(np.load(out / "positions.npz")["positions"]))


def test_presets_command_lists_them():
    """A line a preset, its name first; a lung-model preset shows the ventilator's
    settings, not a breath force that it does not apply."""
    from taichi_diaphragm.config import list_presets

    r = cli("presets")
    assert r.returncode == 0
    lines = r.stdout.splitlines()
    assert [line.split()[0] for line in lines] == list_presets()
    row = {line.split()[0]: line for line in lines}
    assert "physiological" in row["quiet_breathing"] and "F=30 N" in row["quiet_breathing"]
    assert "lung/volume_control" in row["lung_protective_vc"]
    assert "VT 6 mL/kg PBW" in row["lung_protective_vc"] and "F=" not in row["lung_protective_vc"]
    assert "lung/spontaneous" in row["spontaneous"] and "Pmus 7 cmH2O" in row["spontaneous"]


def test_bodyparts3d_mesh_runs_a_few_steps(tmp_path):
    ply = SHARED_MESHES / "diaphragm_FJ3131_6k.ply"
    r = cli("run", "--mesh", ply, "--arch", "cpu", "--steps", 60, "--frame-every", 20,
            "--no-frames", "--out", tmp_path / "bp3d")
    assert r.returncode == 0, r.stderr
    m = read_metrics(tmp_path / "bp3d" / "metrics.csv")
    assert all(np.all(np.isfinite(v)) for v in m.values())
    assert m["dome_right_dz_mm"][-1] < 0, "the BodyParts3D dome did not start to descend"


def test_bones_and_lungs_as_context_in_frames(tmp_path, small_mesh):
    args = ["run", "--mesh", small_mesh, "--arch", "cpu", "--steps", 10, "--frame-every", 10,
            "--no-progress"]
    r = cli(*args, "--out", tmp_path / "plain")
    assert r.returncode == 0, r.stderr
    r = cli(*args, "--bones", SHARED_MESHES / "bones", "--lungs", SHARED_MESHES / "lungs.ply",
            "--out", tmp_path / "ctx")
    assert r.returncode == 0, r.stderr
    plain = read_png(tmp_path / "plain" / "frames" / "frame_00001.png").astype(float)
    ctx = read_png(tmp_path / "ctx" / "frames" / "frame_00001.png").astype(float)
    assert np.abs(plain - ctx).mean() > 5, "bones and lungs do not show in the frame"
    r = cli(*args, "--bones", tmp_path / "no_such_dir", "--out", tmp_path / "bad")
    assert r.returncode == 2 and "bones folder not found" in r.stderr


def test_rendering_frames_leaves_nothing_in_the_working_folder(small_mesh, tmp_path):
    """ImGui, inside GGUI, wrote its window layout (imgui.ini) into the folder a run
    was started from; it now goes to a folder of the process's own, removed at exit."""
    here, tmp = tmp_path / "here", tmp_path / "tmp"
    here.mkdir(), tmp.mkdir()
    r = subprocess.run([sys.executable, "-m", "taichi_diaphragm.cli", "run", "--preset",
                        "quiet_breathing", "--mesh", str(small_mesh), "--arch", "cpu",
                        "--breaths", "0.05", "--out", "out"], capture_output=True, text=True,
                       cwd=here, env={**os.environ, "TMPDIR": str(tmp)}, timeout=300)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in here.iterdir()) == ["out"]
    assert len(list((here / "out" / "frames").glob("*.png"))) > 1, "no frames rendered"
    assert not list(tmp.iterdir()), "the process's own folder is left behind"


def test_breaths_csv_and_report(quiet_run, tmp_path):
    r, out = quiet_run
    b = read_metrics(out / "breaths.csv")
    m = read_metrics(out / "metrics.csv")
    assert list(b["breath"]) == [1.0]
    # the printed summary is breaths.csv's last breath, to the digits printed
    said = re.search(r"over breath 1, the last complete one: right ([\d.]+) mm, left "
                     r"([\d.]+) mm; displaced volume (\d+) mL", r.stdout)
    assert said, r.stdout
    assert float(said[1]) == pytest.approx(b["dome_right_dz_mm_range"][0], abs=0.051)
    assert float(said[2]) == pytest.approx(b["dome_left_dz_mm_range"][0], abs=0.051)
    assert float(said[3]) == pytest.approx(b["displaced_volume_mL_range"][0], abs=0.51)
    # the zone of apposition's thickness: the frames' own, and its fraction the row's
    said = re.search(r"right zone of apposition \(midaxillary\): wall ([\d.]+) mm thick at "
                     r"end-expiration \(.*\), thickening fraction (-?[\d.]+)%", r.stdout)
    assert said, r.stdout
    ee = m["zoa_thickness_mm"][np.argmax(m["dome_right_dz_mm"])]   # the dome highest
    assert float(said[1]) == pytest.approx(ee, abs=0.0051)
    assert 2.0 < ee < 4.0, "the 2k mesh's sheets are 3 mm apart"
    assert float(said[2]) == pytest.approx(100 * b["zoa_thickening_fraction"][0], abs=0.051)
    assert -0.2 < b["zoa_thickening_fraction"][0] < 0.0, "the passive wall thins"
    # every file can be read as a plain open() would have made it, none private
    modes = {p.name: p.stat().st_mode & 0o777 for p in out.rglob("*") if p.is_file()}
    assert len(set(modes.values())) == 1, modes
    assert b["dome_right_dz_mm_range"][0] == pytest.approx(np.ptp(m["dome_right_dz_mm"]))
    assert b["displaced_volume_mL_range"][0] > 50.0, "the dome descent displaced no volume"
    assert b["max_strain_muscle_peak"][0] == pytest.approx(m["max_strain_muscle"].max())
    assert b["abdominal_pressure_cmH2O_peak"][0] == pytest.approx(m["abdominal_pressure_cmH2O"].max())
    assert b["abdominal_pressure_cmH2O_peak"][0] > 0.5, "a descent must raise the abdominal pressure"
    # without the lung model there is no lung volume or airway pressure to write: no
    # column of zeros that reads as measured
    assert not set(LUNG_METRICS) & set(m), "lung columns in a run without the lung model"
    assert not {"lung_volume_mL_range", "airway_pressure_cmH2O_peak",
                "diaphragm_share_of_tidal_volume"} & set(b)
    r = cli("report", out)
    assert r.returncode == 0, r.stderr
    md = (out / "report" / "report.md").read_text()
    assert "right dome excursion" in md and "time_series.png" in md
    assert "tidal volume" not in md, "a run without the lung model has no tidal volume"
    for name in ("time_series.png", "displacement_map.png"):
        img = read_png(out / "report" / name)
        assert img.std() > 10, f"{name} is blank"
    r = cli("report", tmp_path)
    assert r.returncode == 2 and "not a run folder" in r.stderr and "Traceback" not in r.stderr


def test_validate_runs_on_the_mesh_given(tmp_path, small_mesh):
    """`validate --mesh` runs the presets on that mesh and says so in validation.md; a
    folder holding that validation is refused for the next unless --overwrite; a
    missing mesh file is refused before anything runs."""
    from taichi_diaphragm.mesh.bundle import DiaphragmMesh

    r = cli("validate", "--arch", "cpu", "--mesh", small_mesh, "--presets", "quiet_breathing",
            "--breaths", 1, "--out", tmp_path / "v")
    assert r.returncode in (0, 1) and "Traceback" not in r.stderr, r.stderr
    mesh = DiaphragmMesh.load(small_mesh)
    md = (tmp_path / "v" / "validation.md").read_text()
    assert f"Mesh: {mesh.name} ({mesh.n_vertices} vertices)." in md
    assert "| quiet_breathing | dome excursion, mean of both sides |" in md
    # and each side's: on BodyParts3D the left dome moves a fifth less than the right
    row, = csv.DictReader(open(tmp_path / "v" / "validation.csv"))
    sides = float(row["excursion_right_cm"]), float(row["excursion_left_cm"])
    assert float(row["simulated"]) == pytest.approx(sum(sides) / 2, rel=1e-6)
    assert f"{float(row['simulated']):.3g} (right {sides[0]:.3g}, left {sides[1]:.3g})" in md
    # the folder now holds a validation: another is refused before it runs, unless
    # --overwrite (here with a preset of its own)
    r = cli("validate", "--arch", "cpu", "--mesh", small_mesh, "--presets", "deep_breathing",
            "--breaths", 1, "--out", tmp_path / "v")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "holds an earlier validation" in r.stderr and "--overwrite" in r.stderr
    assert "validate: deep_breathing" not in r.stdout, "it ran before the check"
    assert (tmp_path / "v" / "validation.md").read_text() == md
    r = cli("validate", "--arch", "cpu", "--mesh", small_mesh, "--presets", "deep_breathing",
            "--breaths", 1, "--out", tmp_path / "v", "--overwrite")
    assert r.returncode in (0, 1) and "Traceback" not in r.stderr, r.stderr
    md = (tmp_path / "v" / "validation.md").read_text()
    assert "| deep_breathing | dome excursion, mean of both sides |" in md
    assert "quiet_breathing" not in md
    r = cli("validate", "--mesh", tmp_path / "nope.ply", "--out", tmp_path / "w")
    assert r.returncode == 2 and "no such file" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "w").exists()


def test_mesh_show_names_each_view(tmp_path, small_mesh):
    """The three views came out side by side with nothing to say which is which, nor
    which side of an image is the patient's right."""
    png = tmp_path / "show.png"
    r = cli("mesh", "show", small_mesh, "--out", png, "--size", 200)
    assert r.returncode == 0, r.stderr
    # a surface is drawn without linking its sheets: that is not warned of (it was,
    # with the advice to load the surface file, which the user had done)
    ply = cli("mesh", "show", SHARED_MESHES / "diaphragm_FJ3131_6k.ply", "--out",
              tmp_path / "ply.png", "--size", 64)
    assert ply.returncode == 0 and "no links between them" not in ply.stderr, ply.stderr
    img = read_png(png)
    for k in range(3):
        corner = img[:40, 200 * k:200 * k + 120]
        assert (corner.max(axis=2) < 25).sum() > 500, f"view {k} has no caption"



def test_mesh_show_gives_the_region_legend_once(tmp_path, small_mesh):
    """The views said their names only: the region colours (and the bones', given
    --bones) were not told in the picture. The first view's caption box holds the
    legend under its two lines, the others only their two lines."""
    from taichi_diaphragm.colours import legend_for_regions
    from taichi_diaphragm.mesh.io import load_mesh

    png, size = tmp_path / "show.png", 480
    r = cli("mesh", "show", small_mesh, "--bones", SHARED_MESHES / "bones", "--out", png,
            "--size", size)
    assert r.returncode == 0, r.stderr
    img = read_png(png).astype(int)
    panel = img.max(axis=2) <= 32  # the caption box, read down column 3 of each view
    heights = [int(np.argmin(panel[:, size * k + 3])) for k in range(3)]
    legend = len(legend_for_regions(load_mesh(small_mesh, link=False, simulate=False).region,
                                    join_ribs=True)) + 1  # and "bones"
    assert heights[1] == heights[2] and heights[0] - heights[1] >= legend * 17 - 2, heights


def _readme_commands() -> dict[str, str]:
    """README's "Command line" block: each subcommand's line, continuations joined."""
    text = (ROOT / "README.md").read_text()
    block = text.split("```text\n", 1)[1].split("```", 1)[0]
    commands: dict[str, str] = {}
    for line in block.splitlines():
        if line.startswith("taichi-diaphragm "):
            words = line.split()
            name = " ".join(words[1:3] if words[1] == "mesh" else words[1:2])
            commands[name] = line
        else:
            commands[name] += " " + line.strip()
    return commands


def test_each_subcommands_help_names_its_options_as_the_readme_does():
    """--help said --preset PRESET, --out OUT, --frame-every STEPS where README's usage
    says NAME|FILE, DIR and K: every flag and its argument's name must agree."""
    import argparse

    from taichi_diaphragm.cli import build_parser

    subs = {}
    for action in build_parser()._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                subs[name] = sub
                for a in sub._actions:
                    if isinstance(a, argparse._SubParsersAction):
                        subs.update({f"{name} {n}": s for n, s in a.choices.items()})
    readme = _readme_commands()
    assert set(readme) == set(subs) - {"mesh"}
    assert "XPBD (default)" in build_parser().description  # it said "mass-spring + CDM"
    for name, line in readme.items():
        said = dict(re.findall(r"\[?(--[a-z-]+)(?: ([A-Z][A-Za-z_|.=]*|\{[^}]*\}))?", line))
        options = {o: a for a in subs[name]._actions for o in a.option_strings if o != "-h"
                   and o != "--help"}
        assert set(said) == set(options), name
        for flag, metavar in said.items():
            a = options[flag]
            if a.choices and not metavar.startswith("{"):
                continue  # README shortens a list of choices (--arch A)
            shown = (a.metavar if a.metavar else
                     "{" + ",".join(a.choices) + "}" if a.choices else "")
            assert metavar == shown, f"{name} {flag}: README {metavar!r}, --help {shown!r}"


def test_mesh_show_leaves_out_a_caption_that_would_hide_the_mesh(tmp_path, small_mesh):
    """At --size 128 the legend's box was larger than the view: the mesh could not be
    framed clear of it and lay under it. At 240 the legend is left out, and said so,
    and the views keep their names; at 128 the names, wrapped at the view's width, would
    cover most of it too, and go. The image is written whole either way."""
    for size, said, named in ((240, "the legend would cover over 40% of the view, and is "
                                    "left out", True),
                              (128, "the legend, the anterior view's caption, the superior "
                                    "view's caption and the left view's caption would "
                                    "cover over 40% of the view, and are left out", False)):
        png = tmp_path / f"show_{size}.png"
        r = cli("mesh", "show", small_mesh, "--out", png, "--size", size)
        assert r.returncode == 0, r.stderr
        assert f"at --size {size} {said}" in r.stdout, r.stdout
        img = read_png(png)
        assert img.shape == (size, 3 * size, 3)
        for k in range(3):
            view = img[:, size * k:size * (k + 1)].astype(int)
            caption = (view[:30, :60].max(axis=2) < 25).sum() > 300
            assert caption == named, f"view {k}"
            assert (np.abs(view - [33, 36, 43]).max(axis=2) > 40)[size // 2:].sum() > 500, \
                f"view {k} shows no mesh"
    r = cli("mesh", "show", small_mesh, "--out", tmp_path / "big.png")
    assert r.returncode == 0 and "left out" not in r.stdout, r.stdout
