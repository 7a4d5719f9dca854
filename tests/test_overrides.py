"""``--set KEY=VALUE``: one parameter of a preset changed from the command line, checked
as a preset file is (config.apply_overrides), and end to end through ``run``."""
import csv
import dataclasses

import pytest
import yaml

from taichi_diaphragm.config import PresetError, apply_overrides, differences, load_preset

from test_cli import cli


def test_set_changes_only_the_keys_given_with_the_preset_file_types():
    p = load_preset("quiet_breathing")
    new, changes = apply_overrides(p, ["breathing.breath_force=40", "solver.dt=1e-3",
                                       "solver.integrator=symplectic_euler",
                                       "solver.through_thickness=false"])
    assert new.breathing.breath_force == 40.0 and isinstance(new.breathing.breath_force, float)
    assert new.solver.dt == 1e-3, "1e-3 is the number a shell user means, not text"
    assert new.solver.integrator == "symplectic_euler" and new.solver.through_thickness is False
    assert changes == [("breathing.breath_force", 30.0, 40.0), ("solver.dt", p.solver.dt, 1e-3),
                       ("solver.integrator", p.solver.integrator, "symplectic_euler"),
                       ("solver.through_thickness", True, False)]
    # nothing else moved, and the preset itself is untouched
    back, _ = apply_overrides(new, [f"breathing.breath_force={p.breathing.breath_force}",
                                    f"solver.dt={p.solver.dt}",
                                    f"solver.integrator={p.solver.integrator}",
                                    "solver.through_thickness=true"])
    assert back == p and p == load_preset("quiet_breathing")
    assert apply_overrides(p, []) == (p, [])


@pytest.mark.parametrize("item, said", [
    ("breathing", "expected KEY=VALUE, e.g. --set breathing.breath_force=40"),
    ("=3", "expected KEY=VALUE"),
    ("breathing.breath_forc=3", "unknown key 'breath_forc' (did you mean breath_force?) in "
                                "breathing; allowed: mode,"),
    ("lungs.peep=5", "unknown key 'lungs' in top level; allowed: name,"),
    ("breathing=3", "breathing is a section; set one of its keys: breathing.mode,"),
    ("name.x=1", "name is a value, not a section"),
    ("breathing.breath_force=abc", "breathing.breath_force: expected a number, got 'abc'"),
    ("breathing.breath_force=6000", "6000.0 is out of range; allowed >= 0.0 and <= 600.0 N"),
    ("solver.through_thickness=1", "expected true or false, got 1"),
    ("solver.integrator=rk4", "'rk4' is not one of"),
])
def test_a_wrong_set_says_which_and_what_to_change(item, said):
    with pytest.raises(PresetError) as caught:
        apply_overrides(load_preset("quiet_breathing"), [item])
    assert said in str(caught.value) and str(caught.value).startswith("--set")


def test_a_key_set_twice_is_refused():
    with pytest.raises(PresetError, match="solver.dt: the key is given twice; keep one"):
        apply_overrides(load_preset("quiet_breathing"), ["solver.dt=0.001", "solver.dt=0.002"])


def test_run_with_set_runs_and_records_the_changed_parameters(tmp_path):
    out = tmp_path / "run"
    r = cli("run", "--preset", "quiet_breathing", "--set", "breathing.breath_force=45",
            "--set", "solver.dt=2.5e-3", "--arch", "cpu", "--steps", 80, "--no-frames",
            "--out", out)
    assert r.returncode == 0, r.stderr
    assert "--set breathing.breath_force = 45.0 (the preset has 30.0)" in r.stdout
    assert "breath force 45 N" in r.stdout and "dt = 0.0025 s" in r.stdout
    saved = yaml.safe_load((out / "params.yaml").read_text())
    assert saved["breathing"]["breath_force"] == 45.0 and saved["solver"]["dt"] == 0.0025
    assert "--set breathing.breath_force=45" in yaml.safe_load(
        (out / "status.yaml").read_text())["command"]
    assert load_preset(out / "params.yaml").breathing.breath_force == 45.0
    # the report says what differs from the preset, with the preset's values
    assert cli("report", out).returncode == 0
    md = (out / "report" / "report.md").read_text()
    assert ("- changed from the preset `quiet_breathing`: solver.dt 0.0025 (preset 0.005), "
            "breathing.breath_force 45.0 (preset 30.0)\n") in md


def test_differences_lists_every_changed_parameter_in_file_order():
    p = load_preset("quiet_breathing")
    assert differences(p, p) == []
    q, _ = apply_overrides(p, ["tissues.tendon.relaxations=9", "solver.dt=0.001"])
    q = dataclasses.replace(q, name="other", description="not a parameter")
    assert differences(q, p) == [("solver.dt", 0.001, p.solver.dt),
                                 ("tissues.tendon.relaxations", 9,
                                  p.tissues.tendon.relaxations)]


def test_run_with_a_wrong_set_writes_nothing(tmp_path):
    out = tmp_path / "bad"
    r = cli("run", "--set", "breathing.breath_force=6000", "--arch", "cpu", "--no-frames",
            "--out", out)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "--set: breathing.breath_force: 6000.0 is out of range" in r.stderr
    assert not out.exists()


def test_presets_name_lists_every_parameter_as_set_takes_it():
    """`presets NAME` shows each parameter's key, value, range and meaning; every key
    shown, given its shown value through --set, gives the preset back unchanged."""
    from taichi_diaphragm.config import parameter_rows

    r = cli("presets", "deep_breathing")
    assert r.returncode == 0, r.stderr
    assert "\nbreathing.breath_force = 120.0 N   (>= 0, <= 600 N)\n" in r.stdout
    assert "\nsolver.through_thickness = true   (true or false)\n" in r.stdout
    assert "\nsolver.integrator = verlet   (verlet | symplectic_euler | explicit_euler)\n" \
        in r.stdout
    p = load_preset("deep_breathing")
    rows = [row for row in parameter_rows(p) if row[0] not in ("name", "description")]
    assert all(f"\n{key} = " in r.stdout and doc for key, _, _, doc in rows)
    sets = []
    for key, value, _, _ in rows:
        unit = value.split(" ", 1)[1] if " " in value else ""
        sets.append(f"{key}={value[: len(value) - len(unit)].strip()}")
    assert apply_overrides(p, sets)[0] == p
    bad = cli("presets", "deep_breathin")
    assert bad.returncode == 2 and "did you mean deep_breathing?" in bad.stderr


def test_validate_with_set_runs_every_preset_so_and_says_it(tmp_path):
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    mesh = tmp_path / "mesh.npz"
    generate_diaphragm(2000).save(mesh)
    out = tmp_path / "v"
    r = cli("validate", "--arch", "cpu", "--mesh", mesh, "--presets", "quiet_breathing",
            "--breaths", 1, "--set", "tissues.tendon.relaxations=8", "--out", out)
    assert r.returncode in (0, 1) and "Traceback" not in r.stderr, r.stderr
    md = (out / "validation.md").read_text()
    assert "Every preset run with `tissues.tendon.relaxations=8`, not as shipped." in md
    rows = list(csv.DictReader(open(out / "validation.csv")))
    assert rows and all(row["set"] == "tissues.tendon.relaxations=8" for row in rows)
    bad = cli("validate", "--arch", "cpu", "--set", "solver.dtt=1", "--out", tmp_path / "w")
    assert bad.returncode == 2 and "did you mean dt?" in bad.stderr
    assert not (tmp_path / "w").exists()
