"""The single-compartment lung: analytic cases, and the clinical presets' bands."""
import math
import re

import numpy as np
import pytest

from taichi_diaphragm.config import BreathingParams, VentilationParams, load_preset
from taichi_diaphragm.drivers import advance_phase, peak_phase
from taichi_diaphragm.lung import LungModel, predicted_body_weight, tidal_volume_l

DT = 0.001


def run(v: VentilationParams, b: BreathingParams, breaths: float = 1.0):
    lung, phase, out = LungModel(), 0.0, []
    for k in range(int(round(breaths * b.period / DT))):
        phase, wrapped = advance_phase(phase, DT, b.period)
        s = lung.step(v, b, phase, DT, wrapped or k == 0)
        out.append((phase, s.volume, s.flow, s.p_vent, s.active, s.passive, s.support_on))
    return np.array(out, dtype=float)


def test_predicted_body_weight_ardsnet():
    assert predicted_body_weight(175.0, "male") == pytest.approx(50 + 0.91 * 22.6)
    assert predicted_body_weight(160.0, "female") == pytest.approx(45.5 + 0.91 * 7.6)
    v = VentilationParams(tidal_volume_ml_per_kg=6.0, height=175.0, sex="male")
    assert tidal_volume_l(v) == pytest.approx(6.0 * 70.566 / 1000)


def test_pressure_control_fills_exponentially():
    """Passive patient: V(t) = P C (1 - exp(-t / RC)) during the inspiratory time."""
    v = VentilationParams(mode="pressure_control", inspiratory_pressure=10.0,
                          compliance=0.05, resistance=10.0)
    b = BreathingParams(period=6.0, waveform="physiological", ie_ratio=2.0)
    r = run(v, b)
    ti = peak_phase(b.waveform, b.ie_ratio) * b.period
    k = int(ti / DT) - 2
    expected = 10.0 * 0.05 * (1 - math.exp(-(k + 1) * DT / (10.0 * 0.05)))
    assert r[k, 1] == pytest.approx(expected, rel=5e-3)
    assert r[-1, 1] < 0.02 * expected, "passive exhalation did not empty the lung"


@pytest.mark.parametrize("waveform", ["square", "ramp", "decelerating"])
def test_volume_control_delivers_the_tidal_volume(waveform):
    v = VentilationParams(mode="volume_control", flow_waveform=waveform, compliance=0.05,
                          resistance=5.0, peep=5.0)
    b = BreathingParams(period=4.0, ie_ratio=2.0)
    r = run(v, b)
    assert r[:, 1].max() == pytest.approx(tidal_volume_l(v), rel=5e-3)
    insp = r[:, 0] < peak_phase(b.waveform, b.ie_ratio)
    q = r[insp, 2]
    if waveform == "square":
        assert np.ptp(q[5:-5]) < 1e-9
    elif waveform == "ramp":
        assert q[-5] > q[5] > 0
    else:
        assert q[5] > q[-5] > 0
    # the ventilator's pressure is what the equation of motion needs: V/C + R Q
    i = int(np.argmax(r[:, 3]))
    assert r[i, 3] == pytest.approx(r[i, 1] / v.compliance + v.resistance * r[i, 2], rel=1e-2)


@pytest.mark.parametrize("period", [1.8, 3.75, 4.5])
def test_volume_control_imposes_its_flow_for_the_inspiratory_steps_alone(period):
    """Ti = T / 3 is a whole number of steps here, so the square flow VT / Ti over those
    steps delivers VT exactly. The step that ends a breath (its phase wraps to 0) was
    counted as inspiring too: 121 steps of flow instead of 120 at T 1.8 s, 0.8% over."""
    v = VentilationParams(mode="volume_control", compliance=0.05, resistance=5.0)
    b = BreathingParams(period=period, ie_ratio=2.0)
    r = run(v, b, breaths=3.0)
    n = int(round(b.period / DT))
    for k in range(3):
        q = r[k * n:(k + 1) * n, 2]
        assert np.count_nonzero(q > 0) == round(n / 3)
        assert q[q > 0].sum() * DT == pytest.approx(tidal_volume_l(v), rel=1e-9)


def test_pressure_support_cycles_off_on_flow():
    v = VentilationParams(mode="pressure_support", support_pressure=8.0, muscle_pressure=2.0,
                          compliance=0.06, resistance=6.0, cycle_off_fraction=0.25)
    b = BreathingParams(period=4.0, ie_ratio=2.0)
    r = run(v, b)[:-1]          # the last step starts the next breath
    on = r[:, 6] > 0
    first_on = int(np.argmax(on))
    assert first_on > 0 and on[first_on] and not on[-1]
    first_off = first_on + int(np.argmin(on[first_on:]))
    assert np.all(~on[first_off:]), "support came back within the breath"
    peak = r[first_on:first_off, 2].max()
    assert r[first_off, 2] < 0.25 * peak + 1e-9 <= r[first_off - 1, 2] + 0.01 * peak
    assert np.all(r[first_off:, 3] == 0.0)


def test_pressure_support_is_triggered_by_the_patients_flow():
    """The support came on at phase 0, by the clock, before the patient's effort
    (pressure_support at t = 3.75 s: Paw 10, Pmus 0, flow 0.82 L/s, the breath's peak
    flow). A ventilator's flow trigger gives it once the flow that the effort draws on
    its own, at PEEP (P_vent = 0: Q = (Pmus - V/C) / R), reaches the trigger
    sensitivity; the trigger delay comes from the Pmus ramp, longer for a stiffer
    trigger."""
    b = BreathingParams(period=3.75, ie_ratio=2.0)
    delays = []
    for trigger in (2.0, 5.0):
        v = VentilationParams(mode="pressure_support", support_pressure=5.0,
                              muscle_pressure=3.0, compliance=0.06, resistance=6.0,
                              peep=5.0, trigger_flow=trigger)
        r = run(v, b, breaths=2)
        second = r[int(round(b.period / DT)):]      # the second breath, from its phase 0
        on = second[:, 6] > 0
        k = int(np.argmax(on))
        assert 0 < k and on[k], "no trigger, or at the breath's first step"
        assert np.all(second[:k, 3] == 0.0), "support before the trigger"
        # until the trigger the patient's own flow is under the sensitivity, and at the
        # step that triggers it the effort alone (V/C from the step before) reaches it
        assert np.all(second[:k, 2] < trigger / 60.0)
        p_mus, v_before = second[k, 4], second[k - 1, 1]
        assert (p_mus - v_before / v.compliance) / v.resistance >= trigger / 60.0
        assert second[k, 3] == 5.0 and second[k, 2] > 0.1
        assert second[k, 0] < peak_phase(b.waveform, b.ie_ratio)   # while breathing in
        delays.append(k * DT)
    assert 0.1 < delays[0] < delays[1] < 1.25, delays


def test_an_effort_too_weak_to_trigger_gets_no_support():
    """A Pmus of 0.01 cmH2O got a full supported breath (about 230 mL). An effort
    whose own flow never reaches the trigger is an ineffective effort: no support
    that breath, the patient's own small breath only, and the next breath the same."""
    v = VentilationParams(mode="pressure_support", support_pressure=5.0,
                          muscle_pressure=0.01, compliance=0.06, resistance=6.0, peep=5.0)
    b = BreathingParams(period=3.75, ie_ratio=2.0)
    r = run(v, b, breaths=2)
    assert not r[:, 6].any() and np.all(r[:, 3] == 0.0)
    assert 0.0 < r[:, 1].max() < 0.001           # under 1 mL: his own, not the support's
    # at 0.3 cmH2O (0.2 cmH2O is R x 2 L/min) still none: the flow that a slow ramp
    # draws is about C dPmus/dt, 1.4 L/min at its steepest
    v.muscle_pressure = 0.3
    assert not run(v, b, breaths=2)[:, 6].any()
    v.muscle_pressure = 3.0
    assert run(v, b, breaths=2)[:, 6].any()


def test_pressure_support_without_an_effort_gives_no_breath():
    """Pressure support is triggered by the patient: with no muscle pressure it gave
    its support at every breath anyway, a controlled breath that no ventilator in
    that mode gives. A passive patient on it is apnoeic, and the figures say so."""
    from taichi_diaphragm.breaths import ventilation_figures

    v = VentilationParams(mode="pressure_support", support_pressure=8.0, muscle_pressure=0.0)
    r = run(v, BreathingParams(period=4.0), breaths=2.0)
    assert not r[:, 6].any() and np.all(r[:, 1] == 0.0) and np.all(r[:, 3] == 0.0)
    f = ventilation_figures(v, r[:, 1] * 1e3, r[:, 1], r[:, 3] + v.peep)
    assert f["tidal_volume_mL"] == 0.0
    assert any("no breath was given (apnoea)" in n for n in f["notes"]), f["notes"]
    v.muscle_pressure = 2.0
    assert not any("apnoea" in n for n in ventilation_figures(
        v, r[:, 1], r[:, 1], r[:, 3])["notes"])


def test_cpap_only_holds_peep():
    v = VentilationParams(mode="cpap", peep=8.0, muscle_pressure=6.0)
    r = run(v, BreathingParams(period=4.0))
    assert np.all(r[:, 3] == 0.0)
    assert r[:, 1].max() > 0.3          # the patient breathes
    # PEEP pushes the diaphragm through the chest wall even at end-expiration
    assert r[-1, 5] == pytest.approx(8.0 * 0.1 / 0.2, rel=0.02)


def test_stiff_lung_passes_less_pressure_to_the_diaphragm():
    b = BreathingParams(period=4.0)
    soft = run(VentilationParams(mode="pressure_control", compliance=0.1), b)
    stiff = run(VentilationParams(mode="pressure_control", compliance=0.03), b)
    assert stiff[:, 5].max() < soft[:, 5].max()


def test_lung_protective_preset_settings():
    """ARDSNet (physiology.md section 4): VT 6 mL/kg PBW, PEEP >= 5, rate 6-35 (the
    preset: 16/min), I:E 1:2, plateau <= 30 cmH2O."""
    p = load_preset("lung_protective_vc")
    v, b = p.ventilation, p.breathing
    assert v.mode == "volume_control" and v.tidal_volume_ml_per_kg == 6.0 and v.peep >= 5
    assert 14 <= 60.0 / b.period <= 20 and b.ie_ratio == 2.0
    r = run(v, b, breaths=2)
    vt_ml_kg = 1000 * np.ptp(r[:, 1]) / predicted_body_weight(v.height, v.sex)
    assert vt_ml_kg == pytest.approx(6.0, rel=0.02)
    plateau = v.peep + r[:, 1].max() / v.compliance
    assert plateau <= 30.0


def test_validate_command_asserts_the_bands(tmp_path):
    """The clinical presets, run through `validate`, land in their literature bands:
    spontaneous quiet breathing 1.0-2.9 cm and deep 4.7-8.5 cm (Boussuges 2009) with the
    diaphragm moving 50-90% of the tidal volume (~70%, physiology.md s4), and
    lung-protective volume control at 6 mL/kg PBW (5.5-6.5), plateau <= 30 cmH2O,
    PEEP >= 5 (ARDSNet 2000). The excursion-volume slope across the spontaneous presets
    is computed and reported with its band (1.18-2.14 cm/L); `validate` exits 1 when
    any value, the slope included, is outside its band."""
    import csv

    from test_cli import cli

    r = cli("validate", "--arch", "cpu", "--breaths", 1, "--out", tmp_path,
            "--presets", "spontaneous", "deep_spontaneous", "lung_protective_vc")
    rows = list(csv.DictReader(open(tmp_path / "validation.csv")))
    per_preset = [row for row in rows if row["preset"] != "spontaneous presets"]
    assert len(per_preset) == 6
    assert all(row["pass"] == "True" for row in per_preset), per_preset
    slope = [row for row in rows if row["preset"] == "spontaneous presets"]
    assert len(slope) == 1 and slope[0]["pass"] == "True", slope   # 1.18-2.14 cm/L
    assert sum(row["kind"] == "model" for row in per_preset) == 3   # the rest inputs
    assert r.returncode == 0, r.stdout
    md = (tmp_path / "validation.md").read_text()
    assert md.count("| pass |") >= 6
    # both tables name the mesh they ran on, once
    assert {row["mesh"] for row in rows} == {"procedural diaphragm (6048 vertices)"}
    assert "Mesh: procedural diaphragm (6048 vertices)." in md and md.count("vertices") == 1
    assert (tmp_path / "validation.png").stat().st_size > 5000
    share = [float(row["simulated"]) for row in rows if row["quantity"] == "diaphragm_share"]
    assert share and all(0.5 <= v <= 0.9 for v in share)


def test_a_compliance_above_the_chest_walls_is_refused(tmp_path):
    """The respiratory system is the lung and the chest wall in series, 1/C = 1/C_L +
    1/C_cw, so C < C_cw. compliance 0.5 with chest_wall_compliance 0.05 was accepted,
    and the chest wall's share C/C_cw silently clamped to 1. A lung mode refuses it,
    in a preset file, a --set and a changed dataclass, naming both values and what to
    change; without the lung model the two are not used and not checked."""
    from taichi_diaphragm.config import PresetError, Params, apply_overrides, check

    preset = tmp_path / "stiff_wall.yaml"
    preset.write_text("ventilation:\n  mode: spontaneous\n  muscle_pressure: 5.0\n"
                      "  compliance: 0.5\n  chest_wall_compliance: 0.05\n")
    with pytest.raises(PresetError) as exc:
        load_preset(preset)
    said = str(exc.value)
    assert str(preset) in said
    assert "ventilation.compliance: 0.5 L/cmH2O is not below " \
           "ventilation.chest_wall_compliance (0.05 L/cmH2O)" in said, said
    assert "1/C = 1/C_lung + 1/C_cw" in said and "lower ventilation.compliance or raise " \
           "ventilation.chest_wall_compliance" in said, said
    spontaneous = load_preset("spontaneous")
    with pytest.raises(PresetError, match=r"^--set: ventilation.compliance: 0.2 L/cmH2O "
                                          r"is not below"):
        apply_overrides(spontaneous, ["ventilation.compliance=0.2"])   # equal: refused
    new, _ = apply_overrides(spontaneous, ["ventilation.compliance=0.19"])
    assert new.ventilation.compliance == 0.19
    spontaneous.ventilation.chest_wall_compliance = 0.05
    with pytest.raises(PresetError, match="not below ventilation.chest_wall_compliance"):
        check(spontaneous)
    p = Params()
    p.ventilation.compliance, p.ventilation.chest_wall_compliance = 0.5, 0.05
    check(p)                                           # mode none: the lung is unused


# ------------------------------------------------ per-breath figures, taken every step
def every_step(params, breaths: int, extra: int = 40):
    """The metrics rows of a run of ``params`` on the small dome, one every step, for
    ``breaths`` breaths and ``extra`` steps (so that any interval up to ``extra`` has a
    frame after the last breath's end)."""
    from conftest import small_dome
    from taichi_diaphragm import Simulation

    sim = Simulation(small_dome(), params, arch="cpu")
    rows = [sim.metrics()]
    for _ in range(breaths * int(round(params.steps_per_breath)) + extra):
        sim.step(1)
        rows.append(sim.metrics())
    return rows


def figures(params, rows, n: int):
    """ventilation_figures of breath ``n`` (from 1) of the frames ``rows``, as run's
    summary takes them."""
    from taichi_diaphragm.breaths import breath_frames, ventilation_figures

    t = np.array([r["time_s"] for r in rows])
    sel = breath_frames(t, n - 1, params.breathing.period)

    def series(key):
        return np.array([r[key] for r in rows])[sel]
    return ventilation_figures(params.ventilation, series("lung_volume_mL"),
                               series("displaced_volume_mL"), series("airway_pressure_cmH2O"),
                               series("muscle_pressure_cmH2O"), t[sel],
                               params.breathing.period, frames=rows, sel=sel,
                               breathing=params.breathing)


@pytest.fixture(scope="module")
def vc_rows():
    p = load_preset("lung_protective_vc")
    return p, every_step(p, 2)


def test_volume_control_reports_its_set_tidal_volume_whatever_the_frame_interval(vc_rows):
    """The tidal volume, peak airway pressure and plateau were ranges and peaks over
    the saved frames: at the default 37.5 frames a breath volume control set to 6.0
    mL/kg reported 405 mL (5.7 mL/kg), the end-inspiratory peak falling between
    frames. Taken every step by the simulation, they are the set volume at any
    interval, in the summary and in breaths.csv alike."""
    from taichi_diaphragm.breaths import breath_frames, per_breath

    p, rows = vc_rows
    set_ml = tidal_volume_l(p.ventilation) * 1000.0
    exact = figures(p, rows, 2)
    assert exact["tidal_volume_mL"] == pytest.approx(set_ml, rel=1e-9)
    assert exact["tidal_volume_mL_per_kg"] == pytest.approx(6.0, rel=1e-9)
    t = np.array([r["time_s"] for r in rows])
    breath2 = breath_frames(t, 1, p.breathing.period)
    paw = np.array([r["airway_pressure_cmH2O"] for r in rows])[breath2]
    assert exact["peak_airway_cmH2O"] == pytest.approx(paw.max(), abs=1e-9)
    assert exact["plateau_cmH2O"] == pytest.approx(p.ventilation.peep + set_ml / 1000.0
                                                   / p.ventilation.compliance, abs=0.01)
    for every in (7, 20, 37):
        frames = rows[::every]
        volume = np.array([r["lung_volume_mL"] for r in frames])
        sel = breath_frames(np.array([r["time_s"] for r in frames]), 1,
                               p.breathing.period)
        if every == 7:   # frames that miss the end of inspiration miss the peak (2%)
            assert np.ptp(volume[sel]) < 0.99 * set_ml
        f = figures(p, frames, 2)
        for key in ("tidal_volume_mL", "peak_airway_cmH2O", "plateau_cmH2O",
                    "driving_pressure_cmH2O"):
            assert f[key] == pytest.approx(exact[key], rel=1e-12), (every, key)
        row = per_breath(frames, p.breathing.period)[-1]
        assert row["lung_volume_mL_range"] == pytest.approx(set_ml, rel=1e-9)
        assert row["airway_pressure_cmH2O_peak"] == pytest.approx(paw.max(), abs=1e-9)


def test_intrinsic_peep_is_what_the_rc_decay_leaves_before_the_breath(vc_rows):
    """A passive lung with RC = 2 s given 1.2 s to empty (33/min, R 20): each breath
    leaves a = exp(-Te / RC) of its end-inspiratory volume, so the end-expiratory volume
    climbs breath to breath, V_ee(n) = (V_ee(n-1) + VT) a. The summary said only
    'plateau 10.5' (PEEP + VT/C, as if every breath started at the PEEP volume). It gives
    the intrinsic PEEP V_ee(n-1) / C, which an end-expiratory hold reads just before
    breath n, the total PEEP, the plateau PEEP + V_end-insp / C and the driving pressure
    between the two, VT / C; and a note that the breath has not settled, with the volume
    it leaves for the next one. A healthy lung gets neither. The driving pressure once
    took the intrinsic PEEP at the breath's own end, 12% under VT / C at R 25."""
    p = load_preset("lung_protective_vc")
    p.breathing.period, p.ventilation.resistance = 1.8, 20.0
    p.ventilation.tidal_volume_ml_per_kg = 8.0
    v, rows = p.ventilation, every_step(p, 3)
    t = np.array([r["time_s"] for r in rows])
    rc = v.resistance * v.compliance
    a = math.exp(-(1.0 - peak_phase(p.breathing.waveform, p.breathing.ie_ratio))
                 * p.breathing.period / rc)
    ee = 0.0
    for n in (1, 2, 3):
        f = figures(p, rows, n)
        vt = f["tidal_volume_mL"]       # from the breath's start, the volume it left
        assert vt == pytest.approx(tidal_volume_l(v) * 1000.0, rel=0.01)
        start, ee = ee, (ee + vt) * a
        # the step that ends breath n (at t = n T) is its last: the record's end state is
        # that frame's own (it was the step before, and breath n + 1 took its fall)
        end = rows[int(np.argmin(np.abs(t - n * p.breathing.period)))]
        assert end["end_expiratory_lung_volume_mL"] == end["lung_volume_mL"], n
        assert end["end_expiratory_flow_L_per_s"] == end["flow_L_per_s"], n
        assert f["intrinsic_peep_cmH2O"] == pytest.approx(start / 1000.0 / v.compliance,
                                                          rel=5e-3, abs=1e-9), n
        assert f["total_peep_cmH2O"] == pytest.approx(v.peep + f["intrinsic_peep_cmH2O"])
        assert f["plateau_cmH2O"] == pytest.approx(
            v.peep + (start + vt) / 1000.0 / v.compliance, rel=5e-3), n
        assert f["driving_pressure_cmH2O"] == pytest.approx(
            f["plateau_cmH2O"] - f["total_peep_cmH2O"])
        assert f["driving_pressure_cmH2O"] == pytest.approx(vt / 1000.0 / v.compliance,
                                                            rel=1e-6), n
        note = [s for s in f["notes"] if s.startswith("the breath has not settled")]
        assert len(note) == 1, n
        said = re.search(r"holds (\d+) mL .*intrinsic PEEP of ([\d.]+) cmH2O", note[0])
        assert float(said[1]) == pytest.approx(ee, abs=0.5 + 5e-3 * ee), n
        assert float(said[2]) == pytest.approx(ee / 1000.0 / v.compliance, abs=0.06), n
        assert "breathing.ie_ratio" in note[0] and "shorter I:E" not in note[0]
    # breath 3: 4.3 cmH2O of auto-PEEP before it, and a plateau that much above PEEP + VT/C
    assert f["intrinsic_peep_cmH2O"] > 4.0
    assert f["plateau_cmH2O"] > v.peep + vt / 1e3 / v.compliance + 4.0
    healthy = figures(vc_rows[0], vc_rows[1], 2)
    assert healthy["intrinsic_peep_cmH2O"] < 0.01
    assert not any("not settled" in note for note in healthy["notes"])


def test_a_plateau_above_the_peak_is_noted_only_where_it_shows():
    """The note that the patient's effort put the plateau above the peak airway pressure
    read 'the plateau (15.0 cmH2O) is above the peak airway pressure (15.0)' for
    15.04 against 15.0: a plateau above the peak by less than half the 0.1 cmH2O shown
    reads as equal, and gets no note."""
    from taichi_diaphragm.breaths import PRESSURE_SHOWN_CMH2O, ventilation_figures

    v = VentilationParams(mode="pressure_support", peep=5.0, support_pressure=10.0,
                          compliance=0.1, muscle_pressure=5.0)

    def notes(volume_ml):
        f = ventilation_figures(v, np.array([0.0, volume_ml]), np.zeros(2),
                                np.array([5.0, 15.0]))
        assert f["plateau_cmH2O"] == pytest.approx(5.0 + volume_ml / 1e3 / v.compliance)
        return [n for n in f["notes"] if "above the peak airway pressure" in n]

    assert PRESSURE_SHOWN_CMH2O == 0.05
    assert notes(1004.0) == []                     # 15.04 against 15.0
    assert notes(1000.0) == []
    said = notes(1020.0)                           # 15.2 against 15.0
    assert len(said) == 1 and "(15.2 cmH2O" in said[0] and "(15.0)" in said[0]


def test_the_peak_muscle_pressure_is_every_steps_whatever_the_frame_interval():
    """The peak Pmus was the frames' highest: 6.8 cmH2O for a set 7.0 at --frame-every
    40, with no note (20 frames a breath is enough for the ranges). It is taken every
    step, as the peak airway pressure is."""
    from taichi_diaphragm.breaths import breath_frames

    p = load_preset("spontaneous")
    rows = every_step(p, 2)
    exact = figures(p, rows, 2)["peak_muscle_pressure"]
    assert exact == pytest.approx(p.ventilation.muscle_pressure, rel=1e-4)
    assert exact == max(r["muscle_pressure_cmH2O"] for r in rows[1:])
    for every in (7, 37, 40):
        frames = rows[::every]
        sel = breath_frames(np.array([r["time_s"] for r in frames]), 1, p.breathing.period)
        said = figures(p, frames, 2)["peak_muscle_pressure"]
        assert said == exact, every
        if every == 40:   # the frames' own highest misses it
            assert max(r["muscle_pressure_cmH2O"] for r, s in zip(frames, sel) if s) < exact


def test_the_lung_trace_is_every_step_kept_only_when_asked_and_undone_with_the_steps():
    """Simulation.take_lung_trace, lung.csv's source: off by default (a GUI session
    would grow it without end), then a row a step with the lung model's state as
    metrics() gives it; a rollback to the last good state drops the steps it undoes,
    and reset forgets the rest."""
    from conftest import small_dome
    from taichi_diaphragm import Simulation
    from taichi_diaphragm.metrics import LUNG_TRACE_COLUMNS

    sim = Simulation(small_dome(), load_preset("lung_protective_vc"), arch="cpu")
    sim.step(3)
    assert sim.take_lung_trace().shape == (0, len(LUNG_TRACE_COLUMNS))
    sim.trace_lung()
    sim.step(12)
    trace = sim.take_lung_trace()
    assert list(trace[:, 0]) == list(range(4, 16))
    m = sim.metrics()
    assert list(trace[-1]) == [float(m[k]) for k in LUNG_TRACE_COLUMNS]
    assert sim.take_lung_trace().shape[0] == 0, "taken rows are forgotten"
    sim.step(8)                     # 16-20 (a health check at 20 saves it as good), 21-23
    sim._restore_good()             # as a divergence found at step 30 would
    assert list(sim.take_lung_trace()[:, 0]) == list(range(16, 21))
    sim.step(4)
    sim.reset()
    assert sim.take_lung_trace().shape[0] == 0
    sim.step(2)
    assert list(sim.take_lung_trace()[:, 0]) == [1, 2]


@pytest.mark.parametrize("preset", ["lung_protective_vc", "pressure_control"])
def test_a_step_that_spans_the_breaths_boundary_is_the_new_breaths(preset):
    """At 14/min (857.14 steps of 5 ms a breath) the step that wraps the phase ends at
    phase 0.001, inspiring: filed as the old breath's last, it put the ventilator's
    inflow into that breath's end-expiratory flow, and a healthy lung (RC 0.25 s) read
    'has not settled: the flow is still 0.30 L/s'. Such a step starts the new breath;
    one that ends at the boundary still ends the old one."""
    p = load_preset(preset)
    p.breathing.period = 4.2857
    rows = every_step(p, 2, extra=5)
    t = np.array([r["time_s"] for r in rows])
    wrap = int(np.flatnonzero(t >= p.breathing.period)[0])   # the step past the boundary
    assert rows[wrap]["phase"] > 1e-4 and rows[wrap]["flow_L_per_s"] > 0.1, "no span"
    for n in (1, 2):
        f = figures(p, rows, n)
        assert not any("not settled" in note for note in f["notes"]), (n, f["notes"])
        assert f["intrinsic_peep_cmH2O"] < 0.05, n
        after = rows[int(np.flatnonzero(t >= n * p.breathing.period)[0])]
        # the end of breath n is the step before the wrap: expiratory, nearly still
        assert -0.05 < after["end_expiratory_flow_L_per_s"] <= 0.0, n
        assert after["end_expiratory_lung_volume_mL"] == pytest.approx(
            rows[int(np.flatnonzero(t >= n * p.breathing.period)[0]) - 1]["lung_volume_mL"])


def test_a_run_written_before_the_peak_muscle_column_keeps_its_every_step_figures():
    """Runs written before last_breath_muscle_pressure_max_cmH2O lack it, and report fell
    back to the frames for every lung figure: VT 398 for 423 mL, no intrinsic PEEP, a
    driving pressure of 5.7 for a VT/C of 4.2. The others still come from every step;
    only the peak Pmus is the frames'."""
    p = load_preset("spontaneous")
    rows = every_step(p, 2)
    new = figures(p, rows[::19], 2)
    old_rows = [{k: v for k, v in r.items() if k != "last_breath_muscle_pressure_max_cmH2O"}
                for r in rows[::19]]
    old = figures(p, old_rows, 2)
    assert old["every_step"] and new["every_step"]
    for key in ("tidal_volume_mL", "intrinsic_peep_cmH2O", "pressure_time_product_per_min"):
        if key in new:
            assert old[key] == new[key], key
    frames_peak = max(r["muscle_pressure_cmH2O"] for r in old_rows
                      if p.breathing.period - 1e-9 <= r["time_s"] <= 2 * p.breathing.period)
    assert old["peak_muscle_pressure"] == frames_peak < new["peak_muscle_pressure"]


def test_a_time_step_too_long_for_the_lungs_time_constant_is_refused_or_warned_of():
    """R C = 0.5 x 0.005 = 2.5 ms against dt = 5 ms: the explicit lung step made the
    flow flip sign every step (+-24 L/s in lung.csv) and the run said 'complete', a
    passive patient 'inflated by its own effort'. From dt = R C on it is refused;
    between R C / 10 and R C it runs, with a warning of how far off the flow is."""
    from taichi_diaphragm.mesh.procedural import generate_diaphragm
    from taichi_diaphragm.model import build_model
    from taichi_diaphragm.stability import UnstableTimeStep, check_time_step

    model = build_model(generate_diaphragm(2000))
    p = load_preset("pressure_control")
    p.ventilation.compliance, p.ventilation.resistance = 0.005, 0.5
    p.ventilation.chest_wall_compliance = 0.01
    said = []
    with pytest.raises(UnstableTimeStep, match=r"R C = .* = 0\.0025 s against solver\.dt = "
                                               r"0\.005 s: .* flips sign every step.*Fix: set "
                                               r"solver\.dt <= 0\.00025 s"):
        check_time_step(model, p, warn=said.append)
    p.solver.dt = 0.001                     # R C / 2.5: runs, with how far off it is
    check_time_step(model, p, warn=said.append)
    assert len(said) == 1 and re.search(r"R C = .* time constant 22% short; to keep "
                                        r"it within 5%, set solver\.dt <= 0\.00025 s",
                                        said[0]), said
    p.solver.dt = 0.00025                   # at R C / 10: nothing to say
    said.clear()
    check_time_step(model, p, warn=said.append)
    assert not [x for x in said if "lung model" in x], said
    p.ventilation.mode = "none"          # the breath force: no lung model to step
    p.solver.dt = 0.005
    check_time_step(model, p, warn=said.append)
    assert not [x for x in said if "lung model" in x], said
