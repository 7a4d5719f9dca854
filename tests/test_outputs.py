"""Outputs that survive: an --out folder is checked before anything runs, a run never
mixes with an earlier one, signals and full disks leave complete files, and a run's
status is recorded in its folder and shown by `report`."""
import csv
import os
import re
import resource
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

import test_cli
from conftest import ROOT
from taichi_diaphragm.atomic import (OutputError, WriteError, check_output_dir,
                                     check_output_file)
from taichi_diaphragm.breaths import breath_columns, per_breath, write_breaths
from taichi_diaphragm.metrics import metric_names
from taichi_diaphragm.runner import (PARTIAL_POSITIONS, STATUS_FILE, check_run_dir,
                                     remove_previous_run)

cli, read_metrics = test_cli.cli, test_cli.read_metrics
small_mesh = test_cli.small_mesh   # the module-scoped 2k procedural mesh fixture

IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


def sys_refuses_files() -> bool:
    """Whether /sys (sysfs) refuses a new file, as it does even to root."""
    import tempfile

    if not os.path.isdir("/sys"):
        return False
    try:
        fd, tmp = tempfile.mkstemp(dir="/sys")
    except OSError:
        return True
    os.close(fd)
    os.unlink(tmp)
    return False


def run_args(mesh, out, *extra):
    return ["run", "--mesh", mesh, "--arch", "cpu", "--no-progress", *extra, "--out", out]


def no_traceback(r):
    assert "Traceback" not in r.stderr, r.stderr


def one_line_error(r, code=2) -> str:
    """The error of a refused command: exit ``code``, one error line, no traceback."""
    assert r.returncode == code, (r.returncode, r.stdout, r.stderr)
    no_traceback(r)
    errors = [line for line in r.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1, r.stderr
    return errors[0]


def popen(*args, env=None):
    e = dict(os.environ, PYTHONUNBUFFERED="1", **(env or {}))
    return subprocess.Popen([sys.executable, "-m", "taichi_diaphragm.cli", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT, env=e)


def read_until(proc, text: str) -> list[str]:
    """The lines of ``proc``'s stdout up to the first that holds ``text``."""
    said = []
    for line in proc.stdout:
        said.append(line)
        if text in line:
            break
    return said


def wait_for_rows(path: Path, n: int, proc, timeout=120.0) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        if path.is_file() and path.read_text().count("\n") > n:
            return
        time.sleep(0.1)
    raise AssertionError(f"{path} did not reach {n} rows (exit {proc.poll()})")


def status_of(out: Path) -> dict:
    return yaml.safe_load((out / STATUS_FILE).read_text())


# ------------------------------------------------------------- 1: a folder of its own
def test_a_folder_that_holds_files_is_refused_unless_overwrite(tmp_path, small_mesh):
    """A second run into a run's folder is refused (exit 2, the folder and --overwrite
    named) and changes nothing; with --overwrite the old run's files go, frames and
    report included, and a file of the user's stays."""
    out = tmp_path / "run"
    r = cli(*run_args(small_mesh, out, "--steps", 30, "--frame-every", 10))
    assert r.returncode == 0, r.stderr
    (out / "report").mkdir()
    (out / "report" / "report.md").write_text("old report\n")
    (out / "notes.txt").write_text("mine\n")
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert len(list((out / "frames").glob("*.png"))) == 4

    r = cli(*run_args(small_mesh, out, "--steps", 10, "--frame-every", 10))
    said = one_line_error(r)
    assert str(out) in said and "--overwrite" in said and "not empty" in said, said
    assert "preset" not in r.stdout, "refused only after the simulation was built"
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before

    lone = tmp_path / "lone"
    lone.mkdir()
    (lone / "notes.txt").write_text("mine\n")
    r = cli(*run_args(small_mesh, lone, "--steps", 10, "--no-frames"))
    assert "not empty" in one_line_error(r)

    r = cli(*run_args(small_mesh, out, "--steps", 10, "--frame-every", 10, "--overwrite"))
    assert r.returncode == 0, r.stderr
    assert len(list((out / "frames").glob("*.png"))) == 2, "old frames were left in"
    m = read_metrics(out / "metrics.csv")
    assert list(m["step"]) == [0, 10]
    assert len(np.load(out / "positions.npz")["positions"]) == 2
    assert not (out / "report").exists(), "the old run's report was kept"
    assert (out / "notes.txt").read_text() == "mine\n"
    r = cli("report", out)
    assert r.returncode == 0, r.stderr


def test_overwrite_removes_the_known_outputs_and_nothing_else(tmp_path):
    for name in ("metrics.csv", "positions.npz", "params.yaml", "breaths.csv", "dome.png",
                 STATUS_FILE, PARTIAL_POSITIONS, ".positions.npz.x1.tmp", "notes.txt",
                 "metrics.csv.bak"):
        (tmp_path / name).write_text("x")
    for sub, names in (("frames", ["frame_00000.png", "frame_00001.png", "mine.txt"]),
                       ("report", ["report.md", "time_series.png",
                                   "displacement_map.png"])):
        (tmp_path / sub).mkdir()
        for name in names:
            (tmp_path / sub / name).write_text("x")
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "metrics.csv").write_text("x")
    remove_previous_run(tmp_path)
    left = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    assert left == ["data", "data/metrics.csv", "frames", "frames/mine.txt",
                    "metrics.csv.bak", "notes.txt"], left


def test_overwrite_removes_the_export_and_the_ventilator_screen(tmp_path):
    """export/ (the VTK series of the run replaced) and report/ventilator.png were
    kept beside the new run."""
    (tmp_path / STATUS_FILE).write_text("status: complete\n")
    for sub, names in (("export", ["frame_00000.vtu", "frame_00004.vtu", "diaphragm.pvd",
                                   ".diaphragm.pvd.x1.tmp"]),
                       ("report", ["report.md", "ventilator.png"])):
        (tmp_path / sub).mkdir()
        for name in names:
            (tmp_path / sub / name).write_text("x")
    remove_previous_run(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_run_folder_checks(tmp_path):
    assert check_run_dir(tmp_path / "new") == tmp_path / "new"
    assert not (tmp_path / "new").exists(), "a check must create nothing"
    check_run_dir(tmp_path)                       # empty
    (tmp_path / "a").write_text("x")
    with pytest.raises(OutputError, match="not empty.*--overwrite"):
        check_run_dir(tmp_path)
    # --overwrite replaces a run, never a folder of the user's own files (report/,
    # metrics.csv of their own would have gone)
    with pytest.raises(OutputError, match="holds no readable status.yaml"):
        check_run_dir(tmp_path, overwrite=True)
    (tmp_path / STATUS_FILE).write_text(yaml.safe_dump({"status": "complete"}))
    check_run_dir(tmp_path, overwrite=True)
    # ... nor one whose run is still going here (this process plays it)
    alive = {"status": "running", "pid": os.getpid(), "host": socket.gethostname()}
    (tmp_path / STATUS_FILE).write_text(yaml.safe_dump(alive))
    with pytest.raises(OutputError, match="still going"):
        check_run_dir(tmp_path, overwrite=True)
    # a pid above the kernel's largest is no process's (a finished child's pid could
    # be given to another process meanwhile)
    dead = int(Path("/proc/sys/kernel/pid_max").read_text()) + 1
    (tmp_path / STATUS_FILE).write_text(yaml.safe_dump({**alive, "pid": dead}))
    check_run_dir(tmp_path, overwrite=True)   # a killed run's folder can be replaced


@pytest.mark.parametrize("command", ["run", "validate", "report"])
def test_an_empty_out_is_refused(command, capsys):
    from taichi_diaphragm.cli import main

    args = {"run": ["run", "--out", ""], "validate": ["validate", "--out", " "],
            "report": ["report", ""]}[command]
    with pytest.raises(SystemExit) as stop:
        main(args)
    assert stop.value.code == 2
    assert "expected a path, got an empty one" in capsys.readouterr().err


# ------------------------------------------------------------- 2: signals, kills
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP], ids=["TERM", "HUP"])
def test_sigterm_finalises_like_ctrl_c(tmp_path, small_mesh, signum):
    """`timeout 60 taichi-diaphragm run` sends SIGTERM, a closed terminal or a dropped
    ssh session SIGHUP: the run stops at the next frame and writes everything, as for
    Ctrl-C, and exits 128 + the signal."""
    out = tmp_path / "term"
    proc = popen(*run_args(small_mesh, out, "--breaths", 50, "--frame-every", 5,
                           "--no-frames"))
    wait_for_rows(out / "metrics.csv", 5, proc)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    name = signal.Signals(signum).name
    assert proc.returncode == 128 + signum, (proc.returncode, err)
    assert "Traceback" not in err and f"stopped by {name}" in err, err
    m = read_metrics(out / "metrics.csv")
    z = np.load(out / "positions.npz")
    assert len(z["positions"]) == len(m["step"]) >= 5
    np.testing.assert_array_equal(z["steps"], m["step"])
    assert z["positions"].dtype == np.float32 and np.all(np.isfinite(z["positions"]))
    assert not (out / PARTIAL_POSITIONS).exists(), "the partial positions were left"
    assert (out / "breaths.csv").is_file() and (out / "dome.png").is_file()
    s = status_of(out)
    assert s["status"] == "interrupted" and s["signal"] == name, s
    assert s["frames"] == len(m["step"])


def test_a_signal_as_the_run_starts_stops_it(tmp_path, small_mesh):
    """A SIGTERM just after 'writing to' (before the run had taken the signals) was
    noted as 'finishing (please wait)' and dropped: the run then went to its end and
    exited 0. It is a request to stop, as later in the run."""
    out = tmp_path / "early"
    proc = popen(*run_args(small_mesh, out, "--breaths", 5, "--no-frames"))
    said = read_until(proc, "writing to")
    proc.send_signal(signal.SIGTERM)
    rest, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM, (proc.returncode, "".join(said) + rest,
                                                     err)
    assert "Traceback" not in err and "stopped by SIGTERM" in err, err
    s = status_of(out)
    assert s["status"] == "interrupted" and s["signal"] == "SIGTERM", s
    assert s["steps"] < 5 * 800, s


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP], ids=["TERM", "HUP"])
def test_a_signal_once_the_outputs_are_final_leaves_exit_0(tmp_path, small_mesh, signum):
    """In the half second after 'output in' (the interpreter and Taichi shutting
    down) a SIGTERM or SIGHUP gave exit 143 or 129, with no word, for a complete run."""
    out = tmp_path / "late"
    proc = popen(*run_args(small_mesh, out, "--steps", 20, "--no-frames"))
    said = read_until(proc, "output in")
    assert proc.poll() is None, "the process had ended: the signal would test nothing"
    proc.send_signal(signum)
    rest, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, (proc.returncode, "".join(said) + rest, err)
    assert "Traceback" not in err and status_of(out)["status"] == "complete"


def test_an_in_process_run_gives_the_signals_back(tmp_path, small_mesh):
    """Only the command line's own process ignores the signals to its end: main(argv)
    called in a caller's process gives them back."""
    from taichi_diaphragm.cli import main

    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    assert main(run_args(small_mesh, tmp_path / "r", "--steps", 10, "--no-frames")) == 0
    assert {s: signal.getsignal(s) for s in before} == before


def test_signals_while_finalising_are_ignored(tmp_path, small_mesh):
    """Ctrl-C again while the files are written at the end is noted, not obeyed: no
    traceback, and positions.npz holds every frame."""
    out = tmp_path / "again"
    proc = popen(*run_args(small_mesh, out, "--breaths", 50, "--frame-every", 1,
                           "--no-frames"))
    wait_for_rows(out / "metrics.csv", 1500, proc)  # ~36 MB of positions to write
    proc.send_signal(signal.SIGINT)
    err = []
    for line in proc.stderr:
        err.append(line)
        if "finalising" in line:
            break
    for _ in range(3):
        time.sleep(0.03)
        proc.send_signal(signal.SIGINT)
    rest = proc.communicate(timeout=120)[1]
    err = "".join(err) + rest
    assert proc.returncode == 130, (proc.returncode, err)
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert "finalising the outputs (please wait)" in err, err
    m = read_metrics(out / "metrics.csv")
    z = np.load(out / "positions.npz")
    assert len(z["positions"]) == len(m["step"]) >= 1500
    assert status_of(out)["status"] == "interrupted"


def test_a_killed_run_leaves_its_positions_and_says_running(tmp_path, small_mesh):
    """SIGKILL cannot be caught: status.yaml still says 'running', the positions so far
    are in positions.partial.f32, one frame per metrics row, and `report` says what
    happened instead of a traceback."""
    out = tmp_path / "killed"
    proc = popen(*run_args(small_mesh, out, "--breaths", 50, "--frame-every", 5,
                           "--no-frames"))
    wait_for_rows(out / "metrics.csv", 20, proc)
    assert status_of(out)["status"] == "running"
    # while it runs: to wait for, not to rerun (run --overwrite refuses a live run)
    for command in ("report", "export"):
        said = one_line_error(cli(command, out))
        assert "the run is still going (process" in said and "wait for it to end" in said
        assert "rerun" not in said and "not a run folder" not in said, said
    proc.kill()
    proc.communicate(timeout=60)
    s = status_of(out)
    assert s["status"] == "running" and s["vertices"] > 0
    rows = read_metrics(out / "metrics.csv")
    raw = np.fromfile(out / PARTIAL_POSITIONS, np.float32)
    assert raw.size % (s["vertices"] * 3) == 0, "a frame was cut in half"
    raw = raw.reshape(-1, s["vertices"], 3)
    # the positions of a frame are written just before its metrics row
    assert len(rows["step"]) <= len(raw) <= len(rows["step"]) + 1
    assert np.all(np.isfinite(raw))
    for command in ("report", "export"):   # export said 'not a run folder'
        said = one_line_error(cli(command, out))
        assert "did not finish" in said and PARTIAL_POSITIONS in said, said
        assert "is gone: it was killed" in said and "rerun it" in said, said


def test_a_killed_run_says_how_far_it_got(tmp_path, small_mesh):
    """status.yaml said 'steps: 0, frames: 0, wall_s: 0.0' after a SIGKILL, and compare
    printed 'running, 0 steps, 0 frames': while it steps, the counts are brought up to
    date every few seconds (runner.STATUS_EVERY_S), atomically."""
    out = tmp_path / "killed"
    proc = popen(*run_args(small_mesh, out, "--breaths", 50, "--frame-every", 5,
                           "--no-frames"))
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        s = status_of(out) if (out / STATUS_FILE).is_file() else None
        if s and s.get("frames", 0) > 1:
            break
        time.sleep(0.1)
    proc.kill()
    proc.communicate(timeout=60)
    s = status_of(out)
    assert s["status"] == "running" and s.get("updated"), s
    rows = read_metrics(out / "metrics.csv")
    assert 1 < s["frames"] <= len(rows["step"]) and 0 < s["steps"] <= rows["step"][-1]
    assert s["wall_s"] > 0
    other = tmp_path / "other"
    assert cli(*run_args(small_mesh, other, "--steps", 20, "--no-frames")).returncode == 0
    r = cli("compare", out, other, "--out", tmp_path / "cmp")
    assert r.returncode == 0, r.stderr
    md = (tmp_path / "cmp" / "compare.md").read_text()
    assert f"running, {s['steps']} steps, {s['frames']} frames" in md
    assert "at its last update" in md


# ------------------------------------------------------------- 3: only checked states
def test_a_diverging_run_writes_no_frame_past_its_last_good_state(tmp_path, small_mesh):
    """The health check runs every 10 steps; frames saved in between are checked first,
    so none holds a strain above solver.max_strain, and the summary printed is that of
    the frames written."""
    preset = tmp_path / "explode.yaml"
    preset.write_text("breathing:\n  period: 0.2\n  breath_force: 600\n")
    out = tmp_path / "div"
    r = cli(*run_args(small_mesh, out, "--preset", preset, "--steps", 100,
                      "--frame-every", 1, "--no-frames"))
    assert r.returncode == 3, (r.returncode, r.stderr)
    no_traceback(r)
    back = int(re.search(r"rolled back to step (\d+)", r.stderr)[1])
    m = read_metrics(out / "metrics.csv")
    assert list(m["step"]) == list(range(back + 1)), (list(m["step"]), back)
    limit = 4.0   # solver.max_strain's default
    assert m["max_strain_muscle"].max() <= limit and m["max_strain_tendon"].max() <= limit
    z = np.load(out / "positions.npz")
    np.testing.assert_array_equal(z["steps"], m["step"])
    said = re.search(r"right ([\d.]+) mm", r.stdout)
    assert said and float(said[1]) == pytest.approx(np.ptp(m["dome_right_dz_mm"]), abs=0.051)
    s = status_of(out)
    assert s["status"] == "diverged" and "diverged at step" in s["message"]


# ------------------------------------------------------------- 4: the status file
def test_the_status_file_of_a_run(tmp_path, small_mesh):
    """status.yaml: how the run ended, its size, time, command line and version."""
    out = tmp_path / "ok"
    r = cli(*run_args(small_mesh, out, "--steps", 20, "--frame-every", 10, "--no-frames"))
    assert r.returncode == 0, r.stderr
    s = status_of(out)
    from taichi_diaphragm import __version__
    assert s["status"] == "complete" and s["steps"] == 20 and s["frames"] == 3
    assert s["version"] == __version__ and "--steps 20" in s["command"]
    assert s["wall_s"] > 0 and PARTIAL_POSITIONS not in str(s)
    # called in-process (main(argv)), the command is the one given, not the host's argv
    from taichi_diaphragm.cli import main

    inner = tmp_path / "in_process"
    assert main(run_args(small_mesh, inner, "--steps", 10, "--no-frames")) == 0
    assert status_of(inner)["command"] == "taichi-diaphragm " + " ".join(
        str(a) for a in run_args(small_mesh, inner, "--steps", 10, "--no-frames"))


def test_report_shows_a_run_that_did_not_complete(tmp_path, small_mesh):
    out = tmp_path / "ok"
    r = cli(*run_args(small_mesh, out, "--steps", 20, "--frame-every", 10, "--no-frames"))
    assert r.returncode == 0, r.stderr
    r = cli("report", out)
    assert r.returncode == 0 and "note:" not in r.stdout, r.stdout
    assert "Status:" not in (out / "report" / "report.md").read_text()

    preset = tmp_path / "explode.yaml"
    preset.write_text("breathing:\n  period: 0.2\n  breath_force: 600\n")
    bad = tmp_path / "div"
    r = cli(*run_args(small_mesh, bad, "--preset", preset, "--steps", 100,
                      "--frame-every", 1, "--no-frames"))
    assert r.returncode == 3
    r = cli("report", bad)
    assert r.returncode == 0, r.stderr
    assert "did not complete (diverged)" in r.stdout, r.stdout
    md = (bad / "report" / "report.md").read_text()
    assert "**Status: diverged.**" in md.split("\n## ")[0] and "rolled back" in md


def test_report_refuses_a_folder_that_mixes_two_runs(tmp_path, small_mesh):
    """metrics.csv of one run beside positions.npz of another (what a killed second run
    left before --overwrite existed) is refused, not an IndexError."""
    a, b = tmp_path / "a", tmp_path / "b"
    for out, steps in ((a, 20), (b, 40)):
        r = cli(*run_args(small_mesh, out, "--steps", steps, "--frame-every", 10,
                          "--no-frames"))
        assert r.returncode == 0, r.stderr
    (a / "metrics.csv").write_bytes((b / "metrics.csv").read_bytes())
    said = one_line_error(cli("report", a))
    assert "mixes two runs" in said and "--overwrite" in said, said
    # a positions.npz cut short, emptied, of text, without a key, or of other shapes
    good = (b / "positions.npz").read_bytes()
    with np.load(b / "positions.npz") as z:
        arrays = dict(z)
    wrecks = {"cut short": good[: len(good) // 2], "empty": b"", "text": b"positions\n"}
    for what, data in wrecks.items():
        (b / "positions.npz").write_bytes(data)
        said = one_line_error(cli("report", b))
        assert "positions.npz: damaged or not a run's positions" in said, (what, said)
    for what, change in (("no faces", {"faces": None}),
                         ("other shape", {"positions": arrays["positions"][:, :10]})):
        changed = {k: v for k, v in {**arrays, **change}.items() if v is not None}
        np.savez(b / "positions.npz", **changed)
        said = one_line_error(cli("report", b))
        assert "damaged or not a run's positions" in said and "--overwrite" in said, \
            (what, said)


# ------------------------------------------------------------- 5: unusable places
def test_output_checks_name_the_problem(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    with pytest.raises(OutputError, match="is a file, not a folder"):
        check_output_dir(a_file)
    with pytest.raises(OutputError, match="a_file is a file, so no folder"):
        check_output_dir(a_file / "sub" / "deeper")
    with pytest.raises(OutputError, match="the path is empty"):
        check_output_dir("")
    assert check_output_dir(tmp_path / "x" / "y") == tmp_path / "x" / "y"
    assert not (tmp_path / "x").exists()
    with pytest.raises(OutputError, match="is a folder; give a file path ending in .png"):
        check_output_file(tmp_path, suffix=".png")
    with pytest.raises(OutputError, match="written as PNG; use a path ending in .png"):
        check_output_file(tmp_path / "s.jpg", suffix=".png")
    with pytest.raises(OutputError, match="a_file is a file, not a folder"):
        check_output_file(a_file / "s.png", suffix=".png")
    check_output_file(tmp_path / "new" / "S.PNG", suffix=".png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"], "a check left a file"


def test_a_folder_without_write_permission_is_refused(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if IS_ROOT:
            pytest.skip("running as root: chmod 0o500 does not stop root from writing "
                        "(see test_a_read_only_system_folder_is_refused)")
        with pytest.raises(OutputError, match=r"cannot write in .*ro \(Permission denied\)"):
            check_output_dir(ro / "run")
        with pytest.raises(OutputError, match="Permission denied"):
            check_output_file(ro / "s.png", suffix=".png")
    finally:
        ro.chmod(0o700)


def test_a_read_only_system_folder_is_refused():
    """/sys refuses new files even to root: the write test, not the mode bits, decides."""
    if not sys_refuses_files():
        pytest.skip("no /sys that refuses new files here")
    with pytest.raises(OutputError, match=r"cannot write in /sys \("):
        check_output_dir("/sys/taichi_diaphragm_run")


def test_an_unusable_run_out_fails_in_one_line_before_anything_runs(tmp_path, small_mesh):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for out, said in ((a_file, "is a file, not a folder"),
                      (a_file / "sub", "a_file is a file, so no folder")):
        r = cli(*run_args(small_mesh, out, "--steps", 10, "--no-frames"))
        assert said in one_line_error(r)
        assert "preset" not in r.stdout, "refused only after the simulation was built"
    if sys_refuses_files():   # a place no one may write in, root included
        r = cli(*run_args(small_mesh, "/sys/taichi_diaphragm_run", "--steps", 10,
                          "--no-frames"))
        assert "cannot write in /sys" in one_line_error(r)


def test_an_unusable_validate_out_fails_in_one_line(tmp_path, small_mesh):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for out, said in ((a_file, "is a file, not a folder"),
                      (a_file / "sub", "a_file is a file, so no folder")):
        r = cli("validate", "--arch", "cpu", "--presets", "quiet_breathing", "--breaths", 1,
                "--mesh", small_mesh, "--out", out)
        assert said in one_line_error(r)
        assert "validate: quiet_breathing" not in r.stdout


def test_an_unusable_mesh_show_out_fails_in_one_line(tmp_path, small_mesh):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for out, said in ((tmp_path, "is a folder; give a file path ending in .png"),
                      (tmp_path / "s.jpg", "use a path ending in .png"),
                      (a_file / "s.png", "a_file is a file, not a folder")):
        r = cli("mesh", "show", small_mesh, "--out", out)
        assert said in one_line_error(r)
        assert "vertices" not in r.stdout, "refused only after the mesh was loaded"
    assert not (tmp_path / "s.jpg").exists()


def test_an_unusable_mesh_prepare_out_is_refused_before_the_remeshing(tmp_path):
    """mesh prepare remeshed for minutes, then could not write its --out (and under a
    file said 'File exists'); the place is checked first."""
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    surface = ROOT.parent / "shared" / "meshes" / "bodyparts3d" / "diaphragm_FJ3131_6k.ply"
    for out, said in ((tmp_path / "b.ply", "use a path ending in .npz"),
                      (a_file / "b.npz", "a_file is a file, not a folder"),
                      (tmp_path, "is a folder; give a file path ending in .npz")):
        r = cli("mesh", "prepare", surface, "--out", out)
        assert said in one_line_error(r), r.stderr
        assert "remesh" not in r.stdout.lower(), "refused only after the work"


def test_report_on_a_folder_it_cannot_write_to(tmp_path, small_mesh):
    out = tmp_path / "run"
    r = cli(*run_args(small_mesh, out, "--steps", 20, "--frame-every", 10, "--no-frames"))
    assert r.returncode == 0, r.stderr
    for command in ("report", "export"):   # neither has a path to choose: the fix is
        (out / command).write_text("in the way")
        said = one_line_error(cli(command, out))
        assert command in said and "is a file, not a folder" in said, said
        assert "move or remove the file" in said and "choose another path" not in said
        (out / command).unlink()
    if IS_ROOT:   # the file-in-the-way checks above ran; the permission one cannot
        pytest.skip("running as root: chmod 0o500 does not stop root from writing, so "
                    "report's 'Permission denied ... copy the run folder' is not reached")
    out.chmod(0o500)
    try:
        said = one_line_error(cli("report", out))
        assert "Permission denied" in said and "copy the run folder" in said, said
    finally:
        out.chmod(0o700)


# ------------------------------------------------------------- 6: disk full
def _file_size_limit(n_bytes):
    def limit():   # Python ignores SIGXFSZ, so a write past the limit fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (n_bytes, resource.RLIM_INFINITY))
    return limit


def test_a_file_that_cannot_be_written_is_named_and_the_rest_kept(tmp_path, small_mesh):
    """A write that fails at the end (here: positions.npz over a file-size limit, as a
    full disk would) is one line naming the file and the reason, exit 4; the files
    written stay whole, and the positions stay in positions.partial.f32."""
    out = tmp_path / "full"
    args = [sys.executable, "-m", "taichi_diaphragm.cli",
            *map(str, run_args(small_mesh, out, "--steps", 20, "--frame-every", 10,
                               "--no-frames"))]
    # 3 frames: positions.partial.f32 72 kB, positions.npz ~100 kB, dome.png ~50 kB
    r = subprocess.run(args, capture_output=True, text=True, cwd=ROOT, timeout=300,
                       preexec_fn=_file_size_limit(80_000))
    said = one_line_error(r, code=4)
    assert "could not write positions.npz (File too large)" in said, said
    assert PARTIAL_POSITIONS in said
    m = read_metrics(out / "metrics.csv")
    assert len(m["step"]) == 3
    raw = np.fromfile(out / PARTIAL_POSITIONS, np.float32).reshape(3, -1, 3)
    assert np.all(np.isfinite(raw))
    assert not (out / "positions.npz").exists() and not list(out.rglob("*.tmp"))
    assert (out / "breaths.csv").read_text().startswith("breath,start_s,")
    assert (out / "dome.png").stat().st_size > 1000
    s = status_of(out)
    assert s["status"] == "failed" and "positions.npz" in s["write_errors"][0], s


def test_lung_csv_ends_on_the_last_whole_frame_when_a_frame_cannot_be_written(
        tmp_path, small_mesh):
    """With the lung model a frame writes its steps into lung.csv first, then its
    positions and its metrics row: where its positions do not fit (a full disk), its
    steps are cut off again, so lung.csv ends where metrics.csv does."""
    out = tmp_path / "full"
    args = [sys.executable, "-m", "taichi_diaphragm.cli",
            *map(str, run_args(small_mesh, out, "--preset", "lung_protective_vc",
                               "--steps", 60, "--frame-every", 10, "--no-frames"))]
    from taichi_diaphragm.mesh.bundle import DiaphragmMesh

    n = DiaphragmMesh.load(small_mesh).n_vertices
    # room for the positions of 2 frames and not 3 (lung.csv grows 10 steps a frame)
    r = subprocess.run(args, capture_output=True, text=True, cwd=ROOT, timeout=300,
                       preexec_fn=_file_size_limit(int(2.5 * n * 12)))
    assert r.returncode == 4, (r.returncode, r.stderr)
    assert f"could not write {PARTIAL_POSITIONS}" in r.stderr, r.stderr
    m = read_metrics(out / "metrics.csv")
    lung = read_metrics(out / "lung.csv")
    assert list(m["step"]) == [0, 10]
    assert list(lung["step"]) == list(range(11)), "the failed frame's steps were kept"


def test_a_frame_that_renders_empty_stops_the_run_and_keeps_what_was_saved(
        tmp_path, small_mesh, monkeypatch, capsys):
    """A frame that comes back as background alone (GGUI has done so in some suite
    runs) is not saved as a blank PNG: the run stops there with exit 4 and one line
    that says which frame, and the frames before it and the other files are whole."""
    from taichi_diaphragm import render as RD
    from taichi_diaphragm.cli import main

    real_frame, calls = RD.Renderer._frame, [0]

    def frame_then_nothing(self, *args):
        calls[0] += 1
        img = real_frame(self, *args)
        if calls[0] > 4:   # a warm-up frame and 3 frames of its own, then nothing
            img[:] = np.round(np.array(self.background) * 255)
        return img

    monkeypatch.setattr(RD.Renderer, "_frame", frame_then_nothing)
    out = tmp_path / "blank"
    code = main(run_args(small_mesh, out, "--steps", 40, "--frame-every", 10))
    err = capsys.readouterr().err
    assert code == 4, err
    errors = [line for line in err.splitlines() if "error:" in line]
    assert len(errors) == 1 and "frame 3 not saved" in errors[0], err
    assert "GGUI handed back an empty image" in errors[0], err
    pngs = sorted(p.name for p in (out / "frames").iterdir())
    assert pngs == [f"frame_{k:05d}.png" for k in range(3)], pngs
    assert len(read_metrics(out / "metrics.csv")["step"]) == 3
    assert (out / "positions.npz").is_file() and not list(out.rglob("*.tmp"))
    s = status_of(out)
    assert s["status"] == "failed" and s["frames"] == 3 and "frame 3 not saved" in s["message"]


def test_a_record_that_does_not_fit_is_cut_off_again(tmp_path):
    """metrics.csv and the partial positions grow whole records: one cut short by a full
    disk is removed, and the failure names the file."""
    script = (
        "import resource, sys\n"
        "from pathlib import Path\n"
        "from taichi_diaphragm.runner import _AppendOnly\n"
        "from taichi_diaphragm.atomic import WriteError\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (1000, resource.RLIM_INFINITY))\n"
        "f = _AppendOnly(Path(sys.argv[1]))\n"
        "f.append(b'a' * 600)\n"
        "try:\n"
        "    f.append(b'b' * 600)\n"
        "except WriteError as exc:\n"
        "    print(exc)\n")
    path = tmp_path / "metrics.csv"
    r = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True,
                       text=True, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[-1] == f"could not write {path} (File too large)"
    assert path.read_bytes() == b"a" * 600


def test_write_error_names_the_file_not_its_temporary(tmp_path):
    from taichi_diaphragm.atomic import atomic_write

    (tmp_path / "blocker").write_text("x")
    with pytest.raises(WriteError) as caught:
        with atomic_write(tmp_path / "blocker" / "x.png") as fh:
            fh.write(b"")
    assert str(caught.value).startswith(f"could not write {tmp_path / 'blocker' / 'x.png'} (")


# ------------------------------------------------------------- 7: breaths.csv header
def _rows(times, lung=True):
    names = metric_names(lung)
    return [{**{k: 0.0 for k in names}, "time_s": t, "dome_right_dz_mm": -t} for t in times]


def test_breaths_csv_has_its_header_without_a_complete_breath(tmp_path):
    path = write_breaths(_rows([0.0, 0.5, 1.0]), 4.0, tmp_path / "breaths.csv",
                         metric_names())
    with open(path, newline="") as fh:
        lines = list(csv.reader(fh))
    assert lines == [breath_columns(metric_names())]
    path = write_breaths([], 4.0, tmp_path / "empty.csv", metric_names(lung=False))
    assert path.read_text().startswith("breath,start_s,dome_right_dz_mm_range,")
    # the header is that of a run with breaths, with or without the lung model
    for lung in (True, False):
        rows = _rows(np.linspace(0, 8, 17), lung)
        assert list(per_breath(rows, 4.0)[0]) == breath_columns(metric_names(lung))
        assert ("diaphragm_share_of_tidal_volume" in per_breath(rows, 4.0)[0]) == lung


# ------------------------------------------------------------- 8: validate
def test_validate_checks_every_preset_name_first(tmp_path, small_mesh):
    out = tmp_path / "v"
    r = cli("validate", "--arch", "cpu", "--mesh", small_mesh, "--breaths", 1,
            "--presets", "quiet_breathing", "nope", "--out", out)
    said = one_line_error(r)
    assert "no preset named 'nope'" in said and "--presets" in said
    assert "validate: quiet_breathing" not in r.stdout, "a preset ran before the check"
    assert not out.exists()


def test_a_preset_that_cannot_run_fails_alone_in_validate(tmp_path, small_mesh):
    """A preset whose dt is above this mesh's stability bound is a failing row of the
    tables, with why; the presets after it still run (it used to lose them all)."""
    unstable = tmp_path / "unstable.yaml"
    unstable.write_text("solver:\n  dt: 0.05\n")
    out = tmp_path / "v"
    r = cli("validate", "--arch", "cpu", "--mesh", small_mesh, "--breaths", 1,
            "--presets", unstable, "quiet_breathing", "--out", out)
    assert r.returncode == 1 and "Traceback" not in r.stderr, (r.returncode, r.stderr)
    rows = list(csv.DictReader(open(out / "validation.csv")))
    failed = [row for row in rows if row["pass"] == "False"]
    assert len(failed) == 1 and failed[0]["quantity"] == "run", rows
    assert "not run, unstable time step" in failed[0]["source"]
    assert failed[0]["source"].count("unstable time step") == 1, failed[0]["source"]
    assert "solver.dt <=" in failed[0]["source"]
    assert any(row["preset"] == "quiet_breathing" and row["pass"] == "True" for row in rows)
    assert "1 within their band, 0 outside, 1 preset did not run through" in r.stdout
    assert f"{unstable}: not run, unstable time step" in r.stdout, r.stdout


def test_ctrl_c_during_validate_writes_the_presets_finished(tmp_path, small_mesh):
    out = tmp_path / "v"
    proc = popen("validate", "--arch", "cpu", "--mesh", small_mesh, "--breaths", 3,
                 "--presets", "quiet_breathing", "deep_breathing", "--out", out)
    for line in proc.stdout:
        if line.startswith("validate: quiet_breathing:"):
            break
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (proc.returncode, err)
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert "interrupted after 1 of 2 presets" in err, err
    md = (out / "validation.md").read_text()
    assert "Partial: interrupted after 1 of 2 presets" in md and "Not run: deep_breathing" in md
    assert "| quiet_breathing | dome excursion, mean of both sides |" in md
    rows = list(csv.DictReader(open(out / "validation.csv")))
    assert {row["preset"] for row in rows} == {"quiet_breathing"}


def test_a_name_with_dollar_signs_is_plotted_as_written(tmp_path, small_mesh):
    """A preset named '$\\foo$' failed the run's end in matplotlib's mathtext (status
    left 'running', no dome.png), then report; a run folder of that name failed compare
    after it had written compare.md, beside the plot of an earlier comparison."""
    out = tmp_path / "r$_$"
    r = test_cli.cli(*run_args(small_mesh, out, "--steps", 20, "--no-frames",
                               "--set", "name=$\\foo$"))
    assert r.returncode == 0, r.stderr
    no_traceback(r)
    assert status_of(out)["status"] == "complete" and (out / "dome.png").is_file()
    r = test_cli.cli("report", out)
    assert r.returncode == 0, r.stderr
    assert (out / "report" / "time_series.png").is_file()
    other = tmp_path / "plain"
    assert test_cli.cli(*run_args(small_mesh, other, "--steps", 20, "--no-frames")
                        ).returncode == 0
    r = test_cli.cli("compare", out, other, "--out", tmp_path / "cmp")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "cmp" / "compare.png").is_file()


def test_a_broken_link_or_a_name_too_long_as_out_is_refused_for_what_it_is(tmp_path):
    """A symbolic link to nothing (or a loop of them) as --out was 'a file, not a
    folder'; a 300-character name gave OSError: [Errno 36] File name too long, as a
    traceback, from run, report and --mesh alike."""
    (tmp_path / "dangling").symlink_to(tmp_path / "missing")
    (tmp_path / "loop1").symlink_to(tmp_path / "loop2")
    (tmp_path / "loop2").symlink_to(tmp_path / "loop1")
    for name in ("dangling", "loop1"):
        said = one_line_error(test_cli.cli("run", "--steps", 5, "--no-frames",
                                           "--out", tmp_path / name))
        assert "is a symbolic link to nothing" in said, said
    long = tmp_path / ("a" * 300)
    for args in (("run", "--steps", 5, "--no-frames", "--out", long), ("report", long),
                 ("run", "--steps", 5, "--no-frames", "--mesh", f"{long}.npz",
                  "--out", tmp_path / "r")):
        said = one_line_error(test_cli.cli(*args))
        assert "a name in the path is too long for the file system" in said, said


def test_mathtext_is_off_only_while_the_projects_plots_are_drawn():
    """A Python caller's own figures keep mathtext: only the project's plotting
    functions turn it off, while they run (it was set for the whole process)."""
    import matplotlib

    from taichi_diaphragm.plots import names_as_text, pyplot

    pyplot()

    @names_as_text
    def inside():
        return matplotlib.rcParams["text.parse_math"]

    assert inside() is False
    assert matplotlib.rcParams["text.parse_math"] is True
