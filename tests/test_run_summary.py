"""The closing lines of `run` (cli._said_run) from a run's result, without Taichi: what
they say for a run that stopped before its first step."""
import types

import numpy as np
import pytest

from taichi_diaphragm.breaths import summarise
from taichi_diaphragm.cli import _said_run
from taichi_diaphragm.config import load_preset
from taichi_diaphragm.runner import RunResult


def fake_sim(params):
    model = types.SimpleNamespace(loaded_area_mm2=42700.0)
    return types.SimpleNamespace(params=params, backend="x64", model=model,
                                 equivalent_pressure_cmH2O=7.16)


def said(tmp_path, capsys, **result):
    params = load_preset("quiet_breathing")
    sim = fake_sim(params)
    res = RunResult(out_dir=tmp_path, **result)
    rows = [{"step": 0, "time_s": 0.0, "dome_right_dz_mm": 0.0, "dome_left_dz_mm": 0.0,
             "displaced_volume_mL": 0.0}][:res.frames]
    res.summary = summarise(rows, params, sim)
    args = types.SimpleNamespace(disp_max=20.0, no_frames=True)
    code = _said_run(res, args, sim, tmp_path, False)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_a_run_stopped_before_its_first_step_prints_no_rate(tmp_path, capsys):
    """It printed 'nan physics steps/s', an excursion of 0.0 mm over its one frame, and
    nothing on why dome.png was missing."""
    code, out, err = said(tmp_path, capsys, steps=0, frames=1, wall_s=0.1, physics_s=0.0,
                          status="interrupted", message="stopped by SIGTERM", signum=15)
    assert code == 143
    assert "nan" not in out and "physics steps/s" not in out and "no step ran" in out
    assert "0.0 mm" not in out
    assert "the run saved only 1 frame (it stopped before its first step)" in out
    assert "no dome.png: a plot needs 2 frames, and the run saved 1" in out


def test_a_run_that_stepped_gives_its_rate(tmp_path, capsys):
    _, out, _ = said(tmp_path, capsys, steps=100, frames=1, wall_s=1.0, physics_s=0.5)
    assert "200 physics steps/s on x64" in out


def test_counts_agree_with_their_nouns_and_short_times_keep_their_digits(tmp_path, capsys):
    """'1 frames', '1 steps', metrics rows called frames with --no-frames, and a
    0.025 s run printed as 0.03 s."""
    from taichi_diaphragm.text import plural, seconds

    assert (plural(1, "frame"), plural(0, "frame"), plural(2, "preset")) == (
        "1 frame", "0 frames", "2 presets")
    assert (seconds(0.025), seconds(1.0), seconds(12.345), seconds(250.4)) == (
        "0.025", "1", "12.3", "250")
    _, out, err = said(tmp_path, capsys, steps=1, frames=1, wall_s=0.025, physics_s=0.01,
                       status="interrupted", message="stopped by SIGTERM", signum=15)
    assert "interrupted: 1 step, 1 metrics row in 0.025 s" in out, out
    assert "the 1 metrics row written is complete" in err, err


def test_a_note_on_sparse_frames_counts_them_in_words():
    from taichi_diaphragm.breaths import sampling_note

    said = sampling_note(np.array([0, 600, 1200]), 800)
    assert said.startswith("1 frame a breath:"), said


def breath_rows(thickness, dome, period=4.0):
    """One breath of frames, evenly over ``period`` s, with the zone of apposition's
    thickness and the right dome's displacement given."""
    t = np.linspace(0.0, period, len(thickness))
    return [{"step": k, "time_s": float(tk), "dome_right_dz_mm": float(d),
             "dome_left_dz_mm": float(d), "displaced_volume_mL": 0.0,
             "zoa_thickness_mm": float(h)} for k, (tk, d, h) in enumerate(zip(t, dome, thickness))]


def test_the_thickening_fraction_is_taken_where_the_dome_is_highest_and_lowest():
    """TF = (T_ei - T_ee) / T_ee, T_ee where the right dome is highest (end-expiration)
    and T_ei where it is lowest (end-inspiration), not at the thickest frame nor at the
    breath's first frame, which sparse frames can put in mid-inspiration: 2.0 mm
    thickening to 2.5 is 25%, whatever the wall does after it; a wall that thins as
    the dome descends gives a negative fraction."""
    from taichi_diaphragm.breaths import per_breath, thickening_fraction

    dome = [0.0, -6.0, -12.0, -6.0, 0.0]
    assert thickening_fraction([2.0, 2.2, 2.5, 2.8, 2.0], dome) == pytest.approx(0.25)
    assert thickening_fraction([3.0, 2.95, 2.91, 2.95, 3.0], dome) == pytest.approx(-0.03)
    assert thickening_fraction([0.0, 0.0, 0.0, 0.0, 0.0], dome) == 0.0   # no NaN
    # the first frame already in inspiration: T_ee is the highest dome's, 3.0
    assert thickening_fraction([2.9, 3.0, 2.7, 2.9], [-5.0, 0.0, -12.0, -6.0]) == \
        pytest.approx(-0.1)
    rows = breath_rows([2.0, 2.2, 2.5, 2.8, 2.0], dome)
    (row,) = per_breath(rows, 4.0)
    assert row["zoa_thickening_fraction"] == pytest.approx(0.25)
    params = load_preset("quiet_breathing")
    s = summarise(rows, params, fake_sim(params))
    assert s["zoa_thickness_mm"] == 2.0 and s["zoa_thickening_fraction"] == pytest.approx(0.25)
    # a run shorter than a breath has no breath's fraction (it would read 0.0%)
    half = breath_rows([3.0, 2.95, 2.91], [0.0, -3.0, -6.0], period=2.0)   # 2 s of 4
    short = summarise(half, params, fake_sim(params))
    assert short["breath"] == 0 and "zoa_thickening_fraction" not in short


@pytest.mark.parametrize("preset, low, note", [
    ("quiet_breathing", True, True),     # the patient breathes: the fraction is low
    ("quiet_breathing", False, False),
    ("cmv", True, False)])               # a passive patient's diaphragm does not thicken
def test_run_gives_the_thickening_fraction_and_what_a_low_one_means(tmp_path, capsys,
                                                                    preset, low, note):
    """run prints the zone of apposition's wall thickness (the mesh's) and thickening
    fraction; below the 20% cut-off of dysfunction, where the patient's own muscle
    breathes, a note says that the model's muscle is passive; a passive patient's, or a
    fraction within the band, needs none."""
    import taichi_diaphragm.breaths as B

    dome = [0.0, -6.0, -12.0, -6.0, 0.0]
    thickness = [3.0, 2.95, 2.91, 2.95, 3.0] if low else [2.0, 2.2, 2.5, 2.2, 2.0]
    params = load_preset(preset)
    sim = fake_sim(params)
    res = RunResult(out_dir=tmp_path, steps=800, frames=5, wall_s=1.0, physics_s=0.5)
    res.summary = B.summarise(breath_rows(thickness, dome, params.breathing.period),
                              params, sim)
    _said_run(res, types.SimpleNamespace(disp_max=20.0, no_frames=True), sim, tmp_path,
              False)
    out = capsys.readouterr().out
    line = next(s for s in out.splitlines() if "zone of apposition" in s)
    assert f"wall {thickness[0]:.2f} mm thick at end-expiration (the mesh's sheet " \
           f"spacing" in line, line
    assert line.endswith(f"thickening fraction {'-3.0%' if low else '25.0%'}"), line
    assert ("this model's muscle is passive" in out) == note, out


def test_a_patient_breathes_where_the_muscle_makes_some_of_the_breath():
    """assisted with a patient fraction of 0 is as passive as cmv, and got the note on
    a low thickening fraction that a passive patient's diaphragm needs none of."""
    from taichi_diaphragm.breaths import patient_breathes
    from taichi_diaphragm.gui.controls import with_value

    def given(preset, **changes):
        p = load_preset(preset)
        for path, value in changes.items():
            p = with_value(p, path.replace("__", "."), value)
        return patient_breathes(p)

    assert given("quiet_breathing") and given("assisted") and given("spontaneous")
    assert not given("cmv") and not given("assisted", breathing__patient_fraction=0.0)
    assert not given("spontaneous", ventilation__muscle_pressure=0.0)
