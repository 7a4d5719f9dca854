"""Presets: every shipped one loads; bad input gets a specific message; round trips."""
import argparse
from pathlib import Path

import pytest

from taichi_diaphragm.config import (PRESET_DIR, Params, PresetError, apply_overrides, list_presets,
                                     load_preset, save_preset)

REQUIRED = {"quiet_breathing", "deep_breathing", "cmv", "assisted"}


def test_required_presets_exist_and_load():
    names = set(list_presets())
    assert REQUIRED <= names, f"missing presets: {REQUIRED - names}"
    for name in names:
        p = load_preset(name)
        assert p.name == name
        assert p.description, f"{name} has no description"
    assert load_preset("cmv").breathing.mode == "cmv"
    assert load_preset("assisted").breathing.mode == "assisted"


@pytest.mark.parametrize("name", sorted(REQUIRED))
def test_save_load_round_trip(tmp_path, name):
    p = load_preset(name)
    path = save_preset(p, tmp_path / "saved.yaml")
    assert load_preset(path) == p
    assert load_preset(str(path)) == p


def _write(tmp_path, text):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    return f


@pytest.mark.parametrize("text, expected", [
    ("breathing:\n  perod: 4\n", ["breathing", "unknown key", "perod", "period"]),
    ("colour: red\n", ["top level", "unknown key", "colour"]),
    ("breathing:\n  period: fast\n", ["breathing.period", "expected a number", "'fast'"]),
    ("tissues:\n  muscle:\n    relaxations: 2.5\n",
     ["tissues.muscle.relaxations", "expected an integer", "2.5"]),
    ("breathing:\n  instant_change: 1\n", ["breathing.instant_change", "true or false"]),
    ("breathing:\n  breath_force: 900\n",
     ["breathing.breath_force", "900", "out of range", "<= 600", "N"]),
    ("tissues:\n  tendon:\n    relaxations: 21\n",
     ["tissues.tendon.relaxations", "21", "<= 20"]),
    ("solver:\n  dt: 0\n", ["solver.dt", "out of range", "> 1e-06"]),
    ("solver:\n  integrator: rk4\n", ["solver.integrator", "rk4", "verlet", "symplectic_euler"]),
    ("breathing:\n  mode: hfov\n", ["breathing.mode", "physiological", "cmv", "assisted"]),
    ("breathing: 3\n", ["breathing", "expected a mapping"]),
    ("breathing:\n  period: .nan\n", ["breathing.period", "finite"]),
    ("breathing: [period: 4\n", ["not valid YAML", "line"]),
    ("", ["empty"]),
])
def test_bad_input_gets_specific_message(tmp_path, text, expected):
    with pytest.raises(PresetError) as info:
        load_preset(_write(tmp_path, text))
    msg = str(info.value)
    for part in expected:
        assert part in msg, f"{part!r} not in message {msg!r}"


def test_unknown_preset_name_lists_available():
    with pytest.raises(PresetError) as info:
        load_preset("quiet_breathin")
    assert "quiet_breathing" in str(info.value) and "available" in str(info.value)


def test_a_mesh_or_a_runs_status_given_as_the_preset_says_what_to_give(tmp_path):
    """--preset mesh.npz said 'not UTF-8 text ... save it as UTF-8', and a run's
    status.yaml listed its 15 keys as unknown parameters."""
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    generate_diaphragm(2000).save(tmp_path / "mesh.npz")
    with pytest.raises(PresetError, match=r"mesh.npz: a mesh file, not a preset: give it to "
                                          r"--mesh"):
        load_preset(tmp_path / "mesh.npz")
    (tmp_path / "surface.ply").write_text("ply\nformat ascii 1.0\n")
    with pytest.raises(PresetError, match=r"surface.ply: a mesh file, not a preset"):
        load_preset(tmp_path / "surface.ply")
    run = tmp_path / "run"
    run.mkdir()
    save_preset(Params(), run / "params.yaml")
    (run / "metrics.csv").write_text("step\n")
    (run / "status.yaml").write_text("status: complete\nsteps: 10\n")
    for name in ("status.yaml", "metrics.csv"):   # the table was dumped whole, 62 kB
        with pytest.raises(PresetError, match=rf"{name}: a file of a run folder, not a "
                                              rf"preset: give the run's parameters, "
                                              rf".*params.yaml$"):
            load_preset(run / name)
    assert load_preset(run / "params.yaml") == Params()
    save_preset(Params(), run / "gui_preset_0001.yaml")   # a preset saved into a run
    assert load_preset(run / "gui_preset_0001.yaml") == Params()


def test_missing_file():
    with pytest.raises(PresetError, match="does not exist"):
        load_preset("/nonexistent/preset.yaml")


def test_a_folder_named_like_a_preset_does_not_hide_it(tmp_path, monkeypatch):
    """``run --preset deep_breathing --out deep_breathing`` leaves a folder of the
    preset's name in the working directory; the name still means the preset."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "deep_breathing").mkdir()
    (tmp_path / "no_such_preset").mkdir()
    assert load_preset("deep_breathing") == load_preset(PRESET_DIR / "deep_breathing.yaml")
    with pytest.raises(PresetError, match=r"no preset named 'no_such_preset' \(no_such_preset "
                                          r"is a folder\); available: .*deep_breathing"):
        load_preset("no_such_preset")
    (tmp_path / "folder.yaml").mkdir()
    with pytest.raises(PresetError, match="preset file folder.yaml is not a file"):
        load_preset("folder.yaml")


def test_partial_preset_fills_defaults(tmp_path):
    p = load_preset(_write(tmp_path, "breathing:\n  period: 5\n"))
    assert p.breathing.period == 5.0 and p.solver == Params().solver
    assert p.steps_per_breath == pytest.approx(5.0 / p.solver.dt)


@pytest.mark.parametrize("data, expected", [
    ("breathing:\n  period: 5\n".encode("utf-16"), "UTF-16, which Windows Notepad calls"),
    ("breathing:\n  period: 5\n".encode("utf-16-le"), "NUL bytes"),
    (bytes(range(128, 256)) * 3, "byte 0x80 at offset 0"),
], ids=["utf16", "utf16_without_bom", "binary"])
def test_a_preset_that_is_not_utf8(tmp_path, data, expected):
    """UTF-16 (Notepad's 'Unicode') or binary gave a UnicodeDecodeError."""
    f = tmp_path / "notepad.yaml"
    f.write_bytes(data)
    with pytest.raises(PresetError) as info:
        load_preset(f)
    msg = str(info.value)
    assert msg.startswith(f"{f}: not UTF-8 text") and msg.endswith("save it as UTF-8"), msg
    assert expected in msg, msg


def test_a_utf8_byte_order_mark_is_fine(tmp_path):
    f = tmp_path / "bom.yaml"
    f.write_bytes(b"\xef\xbb\xbfbreathing:\n  period: 5\n")
    assert load_preset(f).breathing.period == 5.0


def test_the_presets_command_survives_a_bad_file(tmp_path, monkeypatch, capsys):
    """One UTF-16 file in presets/ made `taichi-diaphragm presets` crash."""
    from taichi_diaphragm import cli, config

    (tmp_path / "good.yaml").write_text((PRESET_DIR / "cmv.yaml").read_text())
    (tmp_path / "notepad.yaml").write_bytes("name: notepad\n".encode("utf-16"))
    monkeypatch.setattr(config, "PRESET_DIR", tmp_path)
    assert cli.cmd_presets(argparse.Namespace(preset=None)) == 0
    out = capsys.readouterr().out
    assert "good" in out and "notepad" in out and "not UTF-8 text" in out, out


@pytest.mark.parametrize("text, written", [
    ("1e-3", "1.0e-3"), ("5E-3", "5.0e-3"), ("25e-4", "2.5e-3")])
def test_a_number_yaml_reads_as_text_gets_a_hint(tmp_path, text, written):
    """PyYAML reads 1e-3 as the string '1e-3' (YAML 1.1 wants a dot and a signed
    exponent); the message says how to write it, and what it says is read as a number."""
    with pytest.raises(PresetError) as info:
        load_preset(_write(tmp_path, f"solver:\n  dt: {text}\n"))
    msg = str(info.value)
    assert f"solver.dt: expected a number, got '{text}'" in msg and f"write {written}" in msg
    assert load_preset(_write(tmp_path, f"solver:\n  dt: {written}\n")).solver.dt == float(text)


def test_no_number_hint_for_words(tmp_path):
    with pytest.raises(PresetError) as info:
        load_preset(_write(tmp_path, "breathing:\n  period: fast\n"))
    assert "write" not in str(info.value)


@pytest.mark.parametrize("text, expected", [
    ("solver:\n  dt: 0.001\n  integrator: verlet\n  dt: 0.002\n",
     "solver.dt: the key is given twice, at lines 2 and 4; keep one"),
    ("name: a\ndescription: b\nname: c\n", "name: the key is given twice, at lines 1 and 3; keep one"),
    ("solver:\n  dt: 0.001\nbreathing:\n  period: 5\nsolver:\n  dt: 0.002\n",
     "solver: the key is given twice, at lines 1 and 5; keep one"),
])
def test_duplicate_keys_are_refused(tmp_path, text, expected):
    """PyYAML keeps the last of two equal keys, silently."""
    f = _write(tmp_path, text)
    with pytest.raises(PresetError) as info:
        load_preset(f)
    assert str(info.value) == f"{f}: {expected}"


def test_a_preset_name_with_its_suffix_is_pointed_to_the_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for given in ("quiet_breathing.yaml", "quiet_breathing.yml"):
        with pytest.raises(PresetError) as info:
            load_preset(given)
        assert str(info.value) == (f"preset file {given} does not exist; for the preset, give "
                                   f"its name without {given[15:]}: quiet_breathing")
    with pytest.raises(PresetError) as info:
        load_preset("no_such_preset.yaml")
    assert str(info.value) == "preset file no_such_preset.yaml does not exist"


@pytest.mark.parametrize("text, meant", [
    ("breathing:\n  breath_forse: 40\n", "breathing: unknown key(s) breath_forse (did you mean "
                                         "breath_force?)"),
    ("ventilation:\n  tidal_volume: 6\n", "unknown key(s) tidal_volume (did you mean "
                                          "tidal_volume_ml_per_kg?)"),
    ("breathing:\n  mode: physiologic\n", "(did you mean physiological?)"),
])
def test_a_near_miss_names_what_was_meant(tmp_path, text, meant):
    """A typo among a dozen allowed keys or choices left the user to spot the one meant."""
    with pytest.raises(PresetError) as info:
        load_preset(_write(tmp_path, text))
    assert meant in str(info.value), str(info.value)


def test_a_misspelt_preset_name_names_the_preset_meant():
    with pytest.raises(PresetError) as info:
        load_preset("quiet_breething")
    assert str(info.value).startswith("no preset named 'quiet_breething' (did you mean "
                                      "quiet_breathing?); available: "), str(info.value)
    with pytest.raises(PresetError) as info:
        load_preset("xyz")
    assert "did you mean" not in str(info.value)


def test_a_run_folder_as_preset_points_to_its_params(tmp_path, monkeypatch):
    """README: a run's params.yaml is loadable with --preset DIR/params.yaml; the folder
    itself was refused as an unknown preset name, without saying so."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "run1").mkdir()
    save_preset(load_preset("cmv"), tmp_path / "run1" / "params.yaml")
    with pytest.raises(PresetError) as info:
        load_preset("run1")
    assert str(info.value) == ("no preset named 'run1' (run1 is a run folder: give its "
                               f"parameters, {Path('run1') / 'params.yaml'})")


def test_check_sees_a_misspelt_attribute_and_a_replaced_section():
    """config.check round-trips through a dict, which sees only fields: a misspelt
    attribute (params.solver.dtt) passed, and the GUI or a script ran on without it."""
    from taichi_diaphragm.config import check

    p = load_preset("quiet_breathing")
    check(p)
    p.breathing.breath_forse = 40.0
    with pytest.raises(PresetError, match=r"^breathing\.breath_forse: no such parameter "
                                          r"\(did you mean breath_force\?\); breathing has"):
        check(p)
    del p.breathing.breath_forse
    p.tissues = {"muscle": {}}
    with pytest.raises(PresetError, match="^tissues: expected a TissuesParams, got dict"):
        check(p)


@pytest.mark.parametrize("key, value, said", [
    ("tissues.muscle.relaxations", "010",
     r"tissues.muscle.relaxations: YAML reads 010 as an octal number \(a leading 0\), 8: "
     r"to mean 10, write it without the leading 0"),
    ("breathing.period", "1:00",
     r"breathing.period: YAML reads 1:00 as a base-60 number \(h:m:s\), 60"),
])
def test_a_number_yaml_reads_as_another_is_refused(tmp_path, key, value, said):
    """YAML 1.1 read relaxations: 010 as 8 and period: 1:00 as 60 s, silently; --set
    did the same. A hexadecimal or grouped number (0x10, 1_000) is written so on
    purpose and is kept."""
    section, *rest = key.split(".")
    written = f"{section}:\n" + "".join(f"{'  ' * (k + 1)}{part}:" + ("\n" if k < len(rest) - 1
                                      else f" {value}\n") for k, part in enumerate(rest))
    f = tmp_path / "p.yaml"
    f.write_text(written)
    with pytest.raises(PresetError, match=said + r".*\(line \d\)"):
        load_preset(f)
    with pytest.raises(PresetError, match=rf"--set {key}={value}: .*YAML reads"):
        apply_overrides(Params(), [f"{key}={value}"])
    f.write_text("breathing:\n  breath_force: 4_0\n  period: 0x4\n")
    p = load_preset(f)
    assert (p.breathing.breath_force, p.breathing.period) == (40.0, 4.0)
    # a leading 0 that reads as it looks is kept: 05 is 5 in octal too, and 08 (no
    # octal) or 01e-3 (text to YAML) are --set's numbers as written
    f.write_text("tissues:\n  muscle:\n    relaxations: 05\n")
    assert load_preset(f).tissues.muscle.relaxations == 5
    new, _ = apply_overrides(Params(), ["tissues.muscle.relaxations=08", "solver.dt=01e-3"])
    assert (new.tissues.muscle.relaxations, new.solver.dt) == (8, 0.001)


def test_a_name_yaml_reads_as_true_or_a_number_says_to_quote_it():
    """--set name=yes said 'expected a string, got True', with no way out named."""
    with pytest.raises(PresetError, match=r"name: expected a string, got True \(YAML reads "
                                          r"yes, no, .* --set 'name=\"yes\"'\)"):
        apply_overrides(Params(), ["name=yes"])
    with pytest.raises(PresetError, match=r"got 1\.5 .* name: \"1\.5\" in a file"):
        apply_overrides(Params(), ["name=1.5"])
    assert apply_overrides(Params(), ['name="yes"'])[0].name == "yes"


def test_numbers_that_read_as_they_look_pass_the_yaml_check():
    """.inf and .nan crashed the check (TypeError), and an integer above 2^53 was taken
    for an octal; both read as written (the range check then speaks)."""
    for value in (".inf", ".nan", "-.inf", "12345678901234567891"):
        with pytest.raises(PresetError) as err:
            apply_overrides(Params(), [f"solver.max_strain={value}"])
        assert "octal" not in str(err.value) and "base-60" not in str(err.value), err.value
    with pytest.raises(PresetError, match=r'got False .* name: "no" in a file'):
        apply_overrides(Params(), ["name=off"])
