"""`taichi-diaphragm validate` end to end, in subprocesses, on the CPU: what it refuses
before any preset runs, and what its summary counts."""
import subprocess
import sys

from taichi_diaphragm.config import PRESET_DIR, PresetError
from taichi_diaphragm.validate import load_presets

from conftest import ROOT


def cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "taichi_diaphragm.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def test_a_preset_given_twice_is_refused_before_anything_runs(tmp_path):
    """It used to run twice and be counted twice in "N within their band"."""
    out = tmp_path / "v"
    r = cli("validate", "--arch", "cpu", "--breaths", 1,
            "--presets", "quiet_breathing", "quiet_breathing", "--out", out)
    assert r.returncode == 2 and "Traceback" not in r.stderr, (r.returncode, r.stderr)
    assert r.stderr.strip().splitlines() == [
        "taichi-diaphragm: error: --presets: quiet_breathing is given twice; give each "
        "preset once"], r.stderr
    assert "validate: quiet_breathing" not in r.stdout, "a preset ran before the check"
    assert not out.exists()


def test_a_preset_given_by_name_and_by_file_is_given_twice():
    shipped = PRESET_DIR / "cpap.yaml"
    try:
        load_presets(["cpap", "quiet_breathing", str(shipped)])
    except PresetError as exc:
        assert str(exc) == (f"--presets: cpap is given twice (also as {shipped}); give each "
                            "preset once")
    else:
        raise AssertionError("cpap given by name and by file was not refused")
    assert len(load_presets(["cpap", "quiet_breathing"])) == 2


def test_the_summary_counts_input_checks_apart_from_the_model_s_values(tmp_path):
    """lung_protective_vc's three bands (VT imposed, PEEP set, plateau PEEP + VT/C) hold
    by its own inputs: they used to make '4 within their band' of one model value."""
    import csv

    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    mesh = tmp_path / "mesh.npz"
    generate_diaphragm(2000).save(mesh)
    out = tmp_path / "v"
    r = cli("validate", "--arch", "cpu", "--mesh", mesh, "--breaths", 1,
            "--presets", "quiet_breathing", "lung_protective_vc", "--out", out)
    assert r.returncode == 0 and "Traceback" not in r.stderr, (r.returncode, r.stderr)
    assert (f"validation written to {out}: 1 within their band, 0 outside; and 3 of 3 "
            "input checks hold (the model's own inputs, not counted above)") in r.stdout, \
        r.stdout
    with open(out / "validation.csv") as fh:
        kinds = {(row["preset"], row["quantity"]): row["kind"] for row in csv.DictReader(fh)}
    assert kinds == {("quiet_breathing", "excursion_cm"): "model",
                     ("lung_protective_vc", "vt_ml_per_kg"): "input check",
                     ("lung_protective_vc", "plateau_cmH2O"): "input check",
                     ("lung_protective_vc", "peep_cmH2O"): "input check"}
    md = (out / "validation.md").read_text()
    assert "Model values: **1 of 1 within their band**." in md
    assert "Input checks: 3 of 3 hold." in md


def test_a_breath_of_no_whole_number_of_steps_and_a_preset_without_a_band(tmp_path):
    """At 14/min (T = 4.2857 s, 857.14 steps of 5 ms) '--breaths 1' ran 857 steps, a
    step short of the breath's end, so validate stopped with 'the run has no complete
    breath: run at least one' and wrote nothing. And cmv, which has no literature band,
    left an empty validation.png ('0 of 0 model values within their band') and a
    matplotlib warning on stderr. The run now ends its breath, and a validation with
    nothing to draw says so instead of drawing it."""
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    mesh = tmp_path / "mesh.npz"
    generate_diaphragm(2000).save(mesh)
    out = tmp_path / "v"
    r = cli("validate", "--arch", "cpu", "--mesh", mesh, "--breaths", 1, "--presets", "cmv",
            "--set", "breathing.period=4.2857", "--out", out)
    assert r.returncode == 0 and "Traceback" not in r.stderr, (r.returncode, r.stderr)
    assert "Warning" not in r.stderr, r.stderr
    assert "validate: cmv: excursion" in r.stdout, r.stdout
    md = (out / "validation.md").read_text()
    assert "Model values: none with a band (1 without one)" in md
    assert "No validation.png: no preset here has a literature band" in md
    assert "](validation.png)" not in md and not (out / "validation.png").exists()


def test_a_run_folder_is_refused_as_the_validations_out(tmp_path):
    """validate wrote validation.* among a run's files, where compare refuses a run
    folder as its --out."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "status.yaml").write_text("status: complete\n")
    r = cli("validate", "--arch", "cpu", "--breaths", 1, "--presets", "quiet_breathing",
            "--out", run)
    assert r.returncode == 2 and "Traceback" not in r.stderr, (r.returncode, r.stderr)
    assert f"--out {run} is a run folder (it has status.yaml)" in r.stderr, r.stderr
    assert "validate: quiet_breathing" not in r.stdout, "a preset ran before the check"
    assert sorted(p.name for p in run.iterdir()) == ["status.yaml"]


def test_a_share_of_no_tidal_volume_is_no_value_not_nan(tmp_path):
    """Spontaneous breathing without effort (apnoea) has no tidal volume, so no
    diaphragm share: validate printed 'share nan%' and 'diaphragm_share = nan', and
    validation.md a value of nan. It is n/a, and its band fails for want of a value."""
    import csv

    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    mesh = tmp_path / "mesh.npz"
    generate_diaphragm(2000).save(mesh)
    out = tmp_path / "v"
    r = cli("validate", "--arch", "cpu", "--mesh", mesh, "--breaths", 1,
            "--presets", "spontaneous", "--set", "ventilation.muscle_pressure=0",
            "--out", out)
    assert "Traceback" not in r.stderr, r.stderr
    assert "nan" not in r.stdout.lower(), r.stdout
    assert "share n/a" in r.stdout and "diaphragm_share = n/a" in r.stdout, r.stdout
    md = (out / "validation.md").read_text()
    assert "nan" not in md.lower()
    row = next(x for x in csv.DictReader(open(out / "validation.csv"))
               if x["quantity"] == "diaphragm_share")
    assert row["simulated"] == "" and row["pass"] == "False"


def test_a_ventilation_setting_that_presets_ignore_is_said(tmp_path):
    """validate --set ventilation.peep=5 over quiet_breathing (ventilation.mode none)
    said nothing, and validation.md read 'Every preset run with ventilation.peep=5', a
    setting that changed nothing. The presets that ignore it are named in both."""
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    mesh = tmp_path / "mesh.npz"
    generate_diaphragm(2000).save(mesh)
    out = tmp_path / "v"
    r = cli("validate", "--arch", "cpu", "--mesh", mesh, "--breaths", 1,
            "--presets", "quiet_breathing", "cpap", "--set", "ventilation.peep=6",
            "--out", out)
    assert r.returncode == 0 and "Traceback" not in r.stderr, (r.returncode, r.stderr)
    said = ("ventilation.peep ignored by quiet_breathing: their ventilation.mode is none")
    warning = next(x for x in r.stdout.splitlines() if "validate: warning:" in x)
    assert said in warning and "cpap" not in warning, warning
    md = (out / "validation.md").read_text()
    assert f"Every preset run with `ventilation.peep=6`, not as shipped ({said}" in md, md
