"""The patient's effort and the ventilator screen: the inspiratory work of breathing and
the pressure-time product against their closed forms, and what `run`, `breaths.csv`
and `report` give of them for a patient breathing and for a passive one."""
import csv
import math
import re

import numpy as np
import pytest

import test_cli
import test_report
from taichi_diaphragm.breaths import CMH2O_ML_J, muscle_effort, muscle_work_j
from taichi_diaphragm.config import load_preset

cli, read_metrics, read_png = test_cli.cli, test_cli.read_metrics, test_cli.read_png
small_mesh = test_cli.small_mesh   # the module-scoped 2k procedural mesh fixture


def test_the_work_on_an_elastic_lung_is_half_vt_squared_over_c():
    """P_mus = V / C filling the lung to VT: W = VT^2 / (2 C), whatever the sampling,
    since the trapezoids are exact on a line; emptying it again adds nothing."""
    c_ml = 100.0                                 # 0.1 L/cmH2O
    up = np.linspace(0.0, 600.0, 7)
    for volume in (up, np.r_[up, up[::-1]]):
        assert muscle_work_j(volume / c_ml, volume) == pytest.approx(
            600.0 ** 2 / (2 * c_ml) * CMH2O_ML_J)
    assert CMH2O_ML_J == pytest.approx(98.0665e-6)   # 1 cmH2O x 1 mL in J


def test_a_pressure_held_while_the_lung_empties_does_not_count():
    """A muscle pressure still on as the lung empties brakes the exhalation: the net
    integral of P dV over the breath would be negative, the inspiratory work is not."""
    volume = np.array([0.0, 300.0, 600.0, 300.0, 0.0])
    pressure = np.array([0.0, 1.0, 2.0, 8.0, 8.0])
    net = np.sum(0.5 * (pressure[1:] + pressure[:-1]) * np.diff(volume)) * CMH2O_ML_J
    assert net < 0.0
    assert muscle_work_j(pressure, volume) == pytest.approx(
        (0.5 * 300.0 + 1.5 * 300.0) * CMH2O_ML_J)


def test_effort_per_minute_and_per_litre():
    """A square 10 cmH2O held for 1 s of a 4 s breath: PTP 10 cmH2O s a breath, 150 a
    minute; the work scales by 15 breaths a minute and by 1 / VT."""
    t = np.array([0.0, 1e-9, 1.0, 1.0 + 1e-9, 4.0])
    p = np.array([0.0, 10.0, 10.0, 0.0, 0.0])
    v = np.array([0.0, 0.0, 500.0, 500.0, 0.0])
    e = muscle_effort(p, v, t, 4.0)
    assert e["peak_muscle_pressure"] == 10.0
    assert e["pressure_time_product_per_min"] == pytest.approx(150.0, rel=1e-6)
    assert e["muscle_work_J"] == pytest.approx(10.0 * 500.0 * CMH2O_ML_J)
    assert e["muscle_work_J_per_min"] == pytest.approx(15 * e["muscle_work_J"])
    assert e["muscle_work_J_per_L"] == pytest.approx(e["muscle_work_J"] / 0.5)
    passive = muscle_effort(np.zeros(5), v, t, 4.0)
    assert passive["muscle_work_J"] == 0.0 and passive["pressure_time_product_per_min"] == 0.0


@pytest.fixture(scope="module")
def spontaneous_run(tmp_path_factory, small_mesh):
    return test_report.run_and_report(tmp_path_factory, small_mesh, "spontaneous")


def test_a_breathing_patient_does_the_lungs_elastic_and_resistive_work(spontaneous_run):
    """Spontaneous breathing, P_mus = V / C + R Q: the inspiratory work is the elastic
    VT^2 / 2C plus the resistive R integral of Q^2 dt over inspiration, both read off
    the run's own frames; breaths.csv, run and report.md give the same figure."""
    r, out, md = spontaneous_run
    v = load_preset("spontaneous").ventilation
    m, b = read_metrics(out / "metrics.csv"), read_metrics(out / "breaths.csv")
    last = m["time_s"] >= b["start_s"][-1] - 1e-9
    volume, flow, t = m["lung_volume_mL"][last], m["flow_L_per_s"][last], m["time_s"][last]
    vt = np.ptp(volume)
    filling = np.diff(volume) > 0
    q2 = 0.5 * (flow[1:] ** 2 + flow[:-1] ** 2)
    resistive = v.resistance * np.sum(np.where(filling, q2 * np.diff(t), 0.0)) * 1e3
    expected = (vt ** 2 / (2 * v.compliance * 1e3) + resistive) * CMH2O_ML_J
    work = b["muscle_work_J"][-1]
    assert work == pytest.approx(expected, rel=0.05)
    assert work == pytest.approx(muscle_work_j(m["muscle_pressure_cmH2O"][last], volume))
    said = re.search(r"patient effort: peak muscle pressure ([\d.]+) cmH2O; inspiratory "
                     r"work of breathing ([\d.]+) J/L, ([\d.]+) J/min; pressure-time "
                     r"product (\d+) cmH2O s/min", r.stdout)
    assert said, r.stdout
    assert float(said[1]) == pytest.approx(v.muscle_pressure, abs=0.051)
    # per litre of the tidal volume the simulation took every step (breaths.csv's)
    assert float(said[2]) == pytest.approx(
        work / (b["lung_volume_mL_range"][-1] / 1000.0), abs=0.0051)
    assert float(said[3]) == pytest.approx(work * 60 / 4.0, abs=0.051)
    row = next(line for line in md.splitlines() if line.startswith("| inspiratory work"))
    assert f"{work:.3f} J a breath, {said[2]} J/L, {said[3]} J/min" in row, row
    assert "| pressure-time product of Pmus | " + said[4] + " cmH2O s/min |" in md


def test_the_report_draws_a_ventilator_screen_with_the_lung_model_only(
        spontaneous_run, tmp_path, small_mesh):
    _, out, md = spontaneous_run
    screen = out / "report" / "ventilator.png"
    img = read_png(screen)
    assert img.shape[0] > 600 and img.shape[1] > 1000
    assert "![ventilator waveforms and loops](ventilator.png)" in md
    # the muscle pressure's trace (its colour) is drawn for a patient who breathes
    assert np.any(np.all(np.abs(img.astype(int) - (0x11, 0x7a, 0x65)) < 8, axis=-1))
    quiet = tmp_path / "quiet"
    r = cli("run", "--preset", "quiet_breathing", "--mesh", small_mesh, "--arch", "cpu",
            "--breaths", 1, "--no-frames", "--no-progress", "--out", quiet)
    assert r.returncode == 0, r.stderr
    assert "patient effort" not in r.stdout
    assert cli("report", quiet).returncode == 0
    assert not (quiet / "report" / "ventilator.png").exists()
    assert "ventilator" not in (quiet / "report" / "report.md").read_text()


@pytest.mark.parametrize("mode, said", [
    ("volume_control", "the ventilator does all the work"),
    ("pressure_control", "the ventilator does all the work"),
    ("pressure_support", "no breath was given (apnoea)"),
    ("spontaneous", "no breath at all (apnoea)"),
    ("cpap", "no breath at all (apnoea)")])
def test_no_effort_is_said_as_what_it_means_in_the_mode(mode, said):
    """Without muscle pressure only a mode whose ventilator breathes for the patient
    does the work; pressure support (triggered by the effort), spontaneous breathing
    and CPAP give no breath: apnoea, not a ventilator doing the work."""
    from taichi_diaphragm.cli import _effort
    from taichi_diaphragm.report import effort_rows

    f = muscle_effort(np.zeros(5), np.zeros(5), np.linspace(0.0, 4.0, 5), 4.0)
    line = _effort(f, mode)
    assert line.startswith("none (no muscle pressure") and said in line, line
    (label, value), = effort_rows(f, mode)
    assert label == "patient effort" and value.startswith("none: no muscle pressure")
    assert said in value, value
    if "apnoea" in said:
        assert "ventilator does" not in line + value


def test_a_spontaneous_run_without_effort_is_said_to_be_apnoea(tmp_path, small_mesh):
    out = tmp_path / "sp_pmus0"
    r = cli("run", "--preset", "spontaneous", "--set", "ventilation.muscle_pressure=0.0",
            "--mesh", small_mesh, "--arch", "cpu", "--breaths", 1, "--no-frames",
            "--no-progress", "--out", out)
    assert r.returncode == 0, r.stderr
    line = next(x for x in r.stdout.splitlines() if "patient effort" in x)
    assert "apnoea" in line and "ventilator does" not in line, line
    # no tidal volume, no share of it: n/a, not the 0% it said
    lung = next(x for x in r.stdout.splitlines() if "lung model" in x)
    assert "tidal volume 0 mL" in lung and "no diaphragm share (no tidal volume)" in lung
    assert "%" not in lung, lung
    with open(out / "breaths.csv") as fh:
        row, = csv.DictReader(fh)
    assert math.isnan(float(row["diaphragm_share_of_tidal_volume"]))
    assert cli("report", out).returncode == 0
    md = (out / "report" / "report.md").read_text()
    assert test_report.cell(md, "patient effort").endswith("no breath at all (apnoea)")
    assert test_report.cell(md, "diaphragm share of VT") == "n/a"
    assert "nan" not in md


def test_figures_over_the_frames_are_not_said_to_be_every_steps(tmp_path, small_mesh):
    """A run shorter than a breath has its lung figures from the frames, not from the
    simulation's every step (whose per-breath columns hold no breath yet), and the
    summary said 'the same breath, every step' of them."""
    out = tmp_path / "short"
    r = cli("run", "--preset", "spontaneous", "--mesh", small_mesh, "--arch", "cpu",
            "--steps", 300, "--frame-every", 30, "--no-frames", "--no-progress",
            "--out", out)
    assert r.returncode == 0, r.stderr
    lung = next(x for x in r.stdout.splitlines() if "lung model" in x)
    assert "lung model, the same run, over its frames: tidal volume" in lung, lung
    assert "every step" not in lung


def test_the_pressure_time_product_is_over_the_inspiratory_time_only():
    """PTP is the integral of P_mus dt over the inspiratory (neural) time (Sassoon,
    Collett): a muscle pressure of 10 held through inspiration (a third of a 4 s
    breath) and 5 through expiration gives 10 x 4/3 cmH2O s a breath, not the whole
    breath's 10 x 4/3 + 5 x 8/3, whatever the frames; the work of breathing keeps its
    window, the intervals where the lung fills."""
    t = np.linspace(0.0, 4.0, 13)
    phase = (t / 4.0) % 1.0
    phase[-1] = 0.0                                      # the next breath's start
    p = np.where(phase < 1 / 3 - 1e-12, 10.0, 5.0)
    p[4] = 10.0                                          # held to the end of inspiration
    v = np.minimum(t, 4 / 3) * 300.0
    e = muscle_effort(p, v, t, 4.0, phase=phase, inspiratory_fraction=1 / 3)
    assert e["pressure_time_product_per_min"] == pytest.approx(10.0 * 4 / 3 * 15, rel=1e-9)
    assert e["muscle_work_J"] == muscle_effort(p, v, t, 4.0)["muscle_work_J"]
    # an inspiratory end between frames: the interval is cut there
    t2, ph2 = np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.25, 0.5])
    e2 = muscle_effort(np.array([0.0, 10.0, 10.0]), np.zeros(3), t2, 4.0, phase=ph2,
                       inspiratory_fraction=1 / 3)
    assert e2["pressure_time_product_per_min"] == pytest.approx((5.0 + 10.0 / 3) * 15)


def test_a_breathing_patients_pressure_time_is_the_cosine_rise_over_ti():
    """spontaneous: P_mus = Pmax (1 - cos(pi t / Ti)) / 2 over Ti, then an exponential
    relaxation. Its PTP a breath is Pmax Ti / 2; it was printed nearly twice that (135
    against 72 cmH2O s/min on the 6k mesh), the relaxation counted, and sampled over the
    frames. The simulation takes it every step, the same at any frame interval."""
    import test_lung
    from taichi_diaphragm.drivers import peak_phase

    p = load_preset("spontaneous")
    rows = test_lung.every_step(p, 1)
    ti = peak_phase(p.breathing.waveform, p.breathing.ie_ratio) * p.breathing.period
    expected = p.ventilation.muscle_pressure * ti / 2 * 60.0 / p.breathing.period
    for every in (1, 20, 37):
        f = test_lung.figures(p, rows[::every], 1)
        assert f["pressure_time_product_per_min"] == pytest.approx(expected, rel=0.01), every


def test_the_ventilator_screen_shades_the_whole_breath_not_its_first_to_last_frame(tmp_path):
    """The summarised breath was shaded from its first frame (3.8 s) rather than its
    start (3.75 s). Frames every 0.5 s from 0.3 s: breath 2 of a 4 s period is 4-8 s,
    where its frames span only 4.3-7.8 s; the shade over the breath is 4 / 3.5 times as
    wide as the one over its frames, the traces being the same."""
    from taichi_diaphragm.config import load_preset
    from taichi_diaphragm.report import ventilator_screen

    params = load_preset("spontaneous")
    assert params.breathing.period == 4.0

    t = np.arange(0.3, 8.31, 0.5)
    wave = np.sin(2 * np.pi * t / 4.0).clip(0)
    m = {"time_s": t, "airway_pressure_cmH2O": 0 * t, "muscle_pressure_cmH2O": 7 * wave,
         "flow_L_per_s": np.cos(2 * np.pi * t / 4.0), "lung_volume_mL": 400 * wave,
         "displaced_volume_mL": 100 * wave}
    sel = (t >= 4.0) & (t <= 8.0)

    def shaded_pixels(n_breath, name):   # 0: a run shorter than a breath, its frames
        img = read_png(ventilator_screen(params, m, sel, n_breath, tmp_path / name))
        left = img[:, : int(0.62 * img.shape[1]), :3]   # the time-series panels
        return np.count_nonzero(np.all(left == 237, axis=-1))   # matplotlib's 0.93 grey

    ratio = shaded_pixels(2, "breath.png") / shaded_pixels(0, "frames.png")
    assert ratio == pytest.approx(4.0 / 3.5, rel=0.03)


def test_an_apnoeic_breath_gets_a_ventilator_screen_without_a_loop(tmp_path):
    """Spontaneous breathing at Pmus 0 has no pressure to draw a pressure-volume loop of:
    matplotlib warned of a legend with no entries; the panel says why it is empty."""
    import warnings

    from taichi_diaphragm.plots import plot_ventilator

    t = np.linspace(0.0, 8.0, 81)
    zero = 0 * t
    m = {"time_s": t, "airway_pressure_cmH2O": zero, "muscle_pressure_cmH2O": zero,
         "flow_L_per_s": zero, "lung_volume_mL": zero, "displaced_volume_mL": zero}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        path = plot_ventilator(m, t >= 4.0, False, None, "apnoea", tmp_path / "v.png",
                               span=(4.0, 8.0))
    assert read_png(path).shape[0] > 600
