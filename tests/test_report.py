"""`report` on a ventilation run: its headline figures are the last complete breath's,
as `run` prints them and breaths.csv gives them, and it says what a clinician reads
off a ventilator (tidal volume per kg of predicted body weight, PEEP, plateau and peak
airway pressure) and how the run ended."""
import re

import numpy as np
import pytest

import test_cli
from taichi_diaphragm.config import load_preset
from taichi_diaphragm.lung import predicted_body_weight

cli, read_metrics = test_cli.cli, test_cli.read_metrics
small_mesh = test_cli.small_mesh   # the module-scoped 2k procedural mesh fixture


def cell(md: str, label: str) -> str:
    """The value of the headline table's row ``label``."""
    found = re.search(rf"^\| {re.escape(label)} \| (.+?) \|$", md, re.M)
    assert found, f"no row '{label}' in\n{md}"
    return found[1]


def run_and_report(tmp_path_factory, mesh, preset: str):
    """A 2-breath run of ``preset`` on ``mesh`` and its report: the run's process, its
    folder and report.md's text."""
    out = tmp_path_factory.mktemp("run") / preset
    r = cli("run", "--preset", preset, "--mesh", mesh, "--arch", "cpu",
            "--breaths", 2, "--no-frames", "--no-progress", "--out", out)
    assert r.returncode == 0, r.stderr
    rep = cli("report", out)
    assert rep.returncode == 0, rep.stderr
    return r, out, (out / "report" / "report.md").read_text()


@pytest.fixture(scope="module")
def vc_run(tmp_path_factory, small_mesh):
    return run_and_report(tmp_path_factory, small_mesh, "lung_protective_vc")


def test_the_headline_is_the_last_breath_as_run_prints_it(vc_run):
    r, out, md = vc_run
    b = read_metrics(out / "breaths.csv")
    assert list(b["breath"]) == [1.0, 2.0]
    # the first breath, from rest onto PEEP, moves the dome further: the headline
    # must not be the range over the whole run
    assert b["dome_right_dz_mm_range"][0] > b["dome_right_dz_mm_range"][1] + 1.0
    assert "| quantity | breath 2, the last complete one |" in md
    said = re.search(r"right ([\d.]+) mm, left ([\d.]+) mm; displaced volume (\d+) mL",
                     r.stdout)
    assert said, r.stdout
    assert cell(md, "right dome excursion") == f"{said[1]} mm"
    assert cell(md, "left dome excursion") == f"{said[2]} mm"
    assert cell(md, "displaced volume (peak to trough)") == f"{said[3]} mL"
    assert float(said[1]) == pytest.approx(b["dome_right_dz_mm_range"][1], abs=0.051)


def test_a_ventilation_report_gives_vt_per_kg_and_the_pressures(vc_run):
    _, out, md = vc_run
    v = load_preset("lung_protective_vc").ventilation
    b = read_metrics(out / "breaths.csv")
    vt = b["lung_volume_mL_range"][-1]
    assert b["diaphragm_share_of_tidal_volume"][-1] == pytest.approx(
        b["displaced_volume_mL_range"][-1] / vt)
    pbw = predicted_body_weight(v.height, v.sex)
    found = re.fullmatch(r"(\d+) mL \(([\d.]+) mL/kg PBW, ([\d.]+) kg\)",
                         cell(md, "tidal volume"))
    assert found, cell(md, "tidal volume")
    assert float(found[1]) == pytest.approx(vt, abs=0.51)
    assert float(found[2]) == pytest.approx(vt / pbw, abs=0.051)
    assert 5.0 < float(found[2]) < 7.0, "volume control at 6 mL/kg PBW"
    assert cell(md, "PEEP") == f"{v.peep:g} cmH2O"
    plateau = float(cell(md, "plateau pressure (PEEP + end-inspiratory volume / C)").split()[0])
    assert plateau == pytest.approx(v.peep + vt / 1000.0 / v.compliance, abs=0.051)
    peak = float(cell(md, "peak airway pressure").split()[0])
    m = read_metrics(out / "metrics.csv")
    last = m["time_s"] >= b["start_s"][-1] - 1e-9
    # the peak the simulation took every step (breaths.csv's), which the frames can miss
    assert peak == pytest.approx(b["airway_pressure_cmH2O_peak"][-1], abs=0.051)
    assert m["airway_pressure_cmH2O"][last].max() <= b["airway_pressure_cmH2O_peak"][-1]
    assert peak >= plateau - 0.05, "the peak airway pressure includes the resistive part"
    header = next(line for line in md.splitlines() if line.startswith("| breath |"))
    assert "peak airway pressure (cmH2O)" in header and "tidal volume (mL)" in header


def test_the_report_says_how_the_run_ended_and_on_which_mesh(vc_run, small_mesh):
    from taichi_diaphragm.mesh.bundle import DiaphragmMesh

    _, _, md = vc_run
    mesh = DiaphragmMesh.load(small_mesh)
    assert f"- mesh: {mesh.name}, {mesh.n_vertices} vertices" in md, md
    assert re.search(r"^- run status: complete, 1500 steps, \d+ frames, [\d.]+ s wall time$",
                     md, re.M), md


def test_run_prints_the_ventilator_figures_that_report_gives(vc_run):
    r, _, md = vc_run
    assert "breath force" not in r.stdout, "the lung model, not the force, drives it"
    assert "ventilation volume_control (VT 6 mL/kg PBW" in r.stdout, r.stdout
    said = re.search(r"lung model, the same breath, every step: tidal volume (\d+) mL \(([\d.]+) mL/kg PBW\), "
                     r"diaphragm (\d+)% of it; PEEP ([\d.]+), intrinsic PEEP ([\d.]+), "
                     r"total PEEP ([\d.]+), plateau ([\d.]+), driving "
                     r"([\d.]+), peak airway ([\d.]+) cmH2O", r.stdout)
    assert said, r.stdout
    assert cell(md, "tidal volume").startswith(f"{said[1]} mL ({said[2]} mL/kg PBW")
    assert cell(md, "diaphragm share of VT") == f"{said[3]}%"
    assert cell(md, "PEEP") == f"{said[4]} cmH2O"
    assert cell(md, "intrinsic PEEP (before the breath: start volume / C)") == f"{said[5]} cmH2O"
    assert cell(md, "total PEEP") == f"{said[6]} cmH2O"
    assert cell(md, "plateau pressure (PEEP + end-inspiratory volume / C)") == f"{said[7]} cmH2O"
    assert cell(md, "driving pressure (plateau - total PEEP)") == f"{said[8]} cmH2O"
    assert cell(md, "peak airway pressure") == f"{said[9]} cmH2O"
    assert "patient effort: none (no muscle pressure" in r.stdout, r.stdout
    assert cell(md, "patient effort").startswith("none: no muscle pressure")


def test_the_first_line_names_the_mode_that_drives_the_run_as_presets_does(vc_run):
    """Under the lung model the breathing mode (cmv here) is ignored: the first line
    names the ventilation mode, as 'taichi-diaphragm presets' lists it."""
    r, _, _ = vc_run
    listed = next(line.split()[1] for line in cli("presets").stdout.splitlines()
                  if line.split()[0] == "lung_protective_vc")
    assert listed == "lung/volume_control"
    assert f"preset lung_protective_vc ({listed}), mesh" in r.stdout, r.stdout


def test_report_on_what_is_not_a_run_says_what_it_is(tmp_path):
    def said(path):
        r = cli("report", path)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        return r.stderr

    assert "no such folder" in said(tmp_path / "nope")
    (tmp_path / "notes.txt").write_text("x")
    assert "a file, not a run folder" in said(tmp_path / "notes.txt")
    for name in ("quiet", "deep"):   # the folder of a batch of runs
        (tmp_path / "batch" / name).mkdir(parents=True)
        (tmp_path / "batch" / name / "metrics.csv").write_text("step\n")
    text = said(tmp_path / "batch")
    assert "holds 2 runs (deep, quiet)" in text and "for d in" in text, text


@pytest.mark.parametrize("damage", ["status_not_utf8", "metrics_column_renamed",
                                    "breaths_not_numbers"])
def test_report_and_compare_on_a_damaged_run_say_which_file(tmp_path, vc_run, damage):
    """A status.yaml of bytes that are not UTF-8 gave UnicodeDecodeError, a renamed
    metrics.csv column KeyError: 'dome_right_dz_mm', a breaths.csv cell that is no
    number ValueError, each as a traceback from report (and compare)."""
    import shutil

    run = tmp_path / damage
    shutil.copytree(vc_run[1], run, ignore=shutil.ignore_patterns("report"))
    if damage == "status_not_utf8":
        (run / "status.yaml").write_bytes(b"\xff\xfe status: complete\n")
    elif damage == "metrics_column_renamed":
        text = (run / "metrics.csv").read_text()
        (run / "metrics.csv").write_text(text.replace("dome_right_dz_mm", "dome_r", 1))
    else:
        lines = (run / "breaths.csv").read_text().splitlines()
        lines[1] = ",".join(["x"] * len(lines[1].split(",")))
        (run / "breaths.csv").write_text("\n".join(lines) + "\n")
    r = cli("report", run)
    assert "Traceback" not in r.stderr, r.stderr
    if damage == "status_not_utf8":      # no status to go by: reported as it stands
        assert r.returncode == 0, r.stderr
        return
    file = "metrics.csv" if damage == "metrics_column_renamed" else "breaths.csv"
    assert r.returncode == 2 and f"{run}/{file}: " in r.stderr, r.stderr
    assert ("no column dome_right_dz_mm" if file == "metrics.csv"
            else "not numbers; rerun the run") in r.stderr, r.stderr
    if file == "metrics.csv":
        c = cli("compare", run, vc_run[1], "--out", tmp_path / "cmp")
        assert c.returncode == 2 and "Traceback" not in c.stderr, c.stderr
        assert "no column dome_right_dz_mm" in c.stderr


@pytest.mark.parametrize("preset, pressures", [
    ("spontaneous", set()), ("cpap", {"peep_cmH2O"}),
    ("lung_protective_vc", {"peep_cmH2O", "plateau_cmH2O", "driving_pressure_cmH2O",
                            "peak_airway_cmH2O"}),
    ("pressure_support", {"peep_cmH2O", "plateau_cmH2O", "driving_pressure_cmH2O",
                          "peak_airway_cmH2O"})])
def test_airway_pressures_only_where_a_ventilator_sets_them(preset, pressures):
    """A patient breathing on their own has no PEEP, plateau or peak airway pressure to
    report (the old report gave spontaneous breathing a 'plateau' of PEEP + VT/C)."""
    from taichi_diaphragm.breaths import ventilation_figures

    v = load_preset(preset).ventilation
    f = ventilation_figures(v, np.array([0.0, 500.0, 20.0]), np.array([0.0, 300.0, 10.0]),
                            np.array([5.0, 12.0, 5.0]))
    assert f["tidal_volume_mL"] == 500.0 and f["diaphragm_share"] == pytest.approx(0.6)
    assert f["tidal_volume_mL_per_kg"] == pytest.approx(
        500.0 / predicted_body_weight(v.height, v.sex))
    assert {k for k in f if k.endswith("cmH2O")} == pressures
    if "plateau_cmH2O" in f:
        assert f["plateau_cmH2O"] == pytest.approx(v.peep + 0.5 / v.compliance)
        assert f["driving_pressure_cmH2O"] == pytest.approx(0.5 / v.compliance)
        assert f["peak_airway_cmH2O"] == 12.0


def test_a_plateau_above_the_peak_is_explained():
    """pressure_support printed 'plateau 11.3, peak airway 10.0 cmH2O', which reads as
    impossible: PEEP + VT/C holds the volume the patient's own effort added. That is
    said where it happens, and only there."""
    from taichi_diaphragm.breaths import plateau_pressure, ventilation_figures

    v = load_preset("pressure_support").ventilation
    volume = np.array([0.0, 500.0, 20.0])
    plateau = plateau_pressure(v, 500.0)
    for peak, said in ((plateau - 1.0, True), (plateau + 1.0, False)):
        f = ventilation_figures(v, volume, volume / 2, np.array([v.peep, peak, v.peep]))
        assert bool(f["notes"]) == said, (peak, f["notes"])
        if said:
            assert f"the plateau ({plateau:.1f} cmH2O" in f["notes"][0]
            assert f"peak airway pressure ({peak:.1f})" in f["notes"][0]
            assert "the patient's own effort" in f["notes"][0]


def test_frames_too_far_apart_for_the_ranges_are_said(tmp_path, small_mesh, vc_run):
    """At 8 frames a breath the ranges miss the peaks between frames (quiet breathing:
    about 15 mm of excursion for 17): run and report.md say so, and what to give."""
    out = tmp_path / "sparse"
    r = cli("run", "--mesh", small_mesh, "--arch", "cpu", "--breaths", 1, "--frame-every",
            100, "--no-frames", "--no-progress", "--out", out)
    assert r.returncode == 0, r.stderr
    assert "note: 8 frames a breath" in r.stdout and "--frame-every 20 samples 40" in r.stdout
    assert cli("report", out).returncode == 0
    assert "> **Note:** 8 frames a breath" in (out / "report" / "report.md").read_text()
    run_default, _, md = vc_run
    assert "frames a breath" not in run_default.stdout and "Note:" not in md


def test_a_first_breath_onto_peep_is_said_not_to_be_settled(tmp_path, small_mesh):
    """Breath 1 of a preset with PEEP starts from rest and takes the step onto it (cpap:
    25 mm of excursion, 16 in breath 2); summarised alone, run and report.md say so.
    Quiet breathing, without PEEP, gets no such note."""
    from taichi_diaphragm.breaths import breath_notes

    out = tmp_path / "cpap"
    r = cli("run", "--preset", "cpap", "--mesh", small_mesh, "--arch", "cpu", "--breaths", 1,
            "--no-frames", "--no-progress", "--out", out)
    assert r.returncode == 0, r.stderr
    assert "note: breath 1 starts from rest and takes the step onto CPAP 8" in r.stdout
    assert "run 2 breaths or more" in r.stdout
    assert cli("report", out).returncode == 0
    md = (out / "report" / "report.md").read_text()
    assert "> **Note:** breath 1 starts from rest" in md
    steps = np.arange(0, 801, 20)
    assert breath_notes(steps, 1, load_preset("quiet_breathing")) == []
    assert breath_notes(steps, 2, load_preset("cpap")) == []
    assert breath_notes(steps, 0, load_preset("cpap")) == [], "a partial run says so itself"


def test_a_report_on_a_run_with_frames_shows_the_frame_at_the_peak(tmp_path, small_mesh, vc_run):
    out = tmp_path / "frames_run"
    r = cli("run", "--mesh", small_mesh, "--arch", "cpu", "--breaths", 1, "--frame-every", 40,
            "--no-progress", "--out", out)
    assert r.returncode == 0, r.stderr
    assert cli("report", out).returncode == 0
    md = (out / "report" / "report.md").read_text()
    linked = re.search(r"!\[frame at peak inspiration\]\(\.\./frames/(frame_(\d+)\.png)\)", md)
    assert linked, md
    m = read_metrics(out / "metrics.csv")
    assert int(linked[2]) == int(np.argmin(m["dome_right_dz_mm"])), "not the deepest frame"
    assert (out / "frames" / linked[1]).is_file()
    assert "frame at peak" not in vc_run[2], "a run without frames links none"


def flat_sheet():
    """(rest positions, faces): a flat 200 x 200 mm sheet of 21 x 21 vertices at z 0."""
    g = np.linspace(-100.0, 100.0, 21)
    X, Y = np.meshgrid(g, g)
    rest = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    n = len(g)
    quads = [(i * n + j, i * n + j + 1, (i + 1) * n + j, (i + 1) * n + j + 1)
             for i in range(n - 1) for j in range(n - 1)]
    return rest, np.array([f for a, b, c, d in quads for f in ((a, b, d), (a, d, c))])


def test_the_displacement_map_is_seen_from_above_with_the_right_on_the_right(tmp_path):
    """Titled "seen from above" with anterior up, the map put +X (the patient's left)
    on the right: the view from below. A sheet whose right half (-X) alone moves must
    show its bright half on the image's right, as the renderer's superior view does."""
    import matplotlib.image as mpimg

    from taichi_diaphragm.report import plot_displacement_map

    rest, faces = flat_sheet()
    x = rest.copy()
    x[rest[:, 0] < 0, 2] -= 10.0                      # the patient's right descends
    img = mpimg.imread(plot_displacement_map(rest, rest, x, faces, np.zeros(len(rest), int),
                                             1.0, 0.0, tmp_path / "map.png"))[..., :3]
    panel = img[:, : img.shape[1] // 2 - 60]           # the magnitude panel, no colourbar
    yellow = (panel[..., 0] > 0.8) & (panel[..., 1] > 0.8) & (panel[..., 2] < 0.4)
    cols = np.flatnonzero(yellow.any(axis=0))
    purple = (panel[..., 0] > 0.2) & (panel[..., 1] < 0.1) & (panel[..., 2] > 0.3)
    assert len(cols) and purple.any()
    assert cols.mean() > np.flatnonzero(purple.any(axis=0)).mean(), \
        "the patient's right is drawn on the left: the view from below"


def test_the_displacement_map_is_the_breaths_not_the_static_shift(tmp_path, monkeypatch):
    """The map measured from the unloaded mesh, so at PEEP 15 it ran to 28 mm for 7 mm
    of tidal motion, the sheet held 21 mm down before the breath began. It now maps
    peak inspiration against end-expiration: a sheet held 15 mm down at end-expiration
    whose right half then descends 10 mm more shows its left half at 0 (the bottom of
    the scale), and says in its title how far it sat from rest."""
    import matplotlib.figure
    import matplotlib.image as mpimg

    from taichi_diaphragm import report

    rest, faces = flat_sheet()
    start = rest - [0.0, 0.0, 15.0]
    x = start.copy()
    x[rest[:, 0] < 0, 2] -= 10.0
    titles = []
    real_suptitle = matplotlib.figure.Figure.suptitle

    def keep(fig, text, **kw):
        titles.append(text)
        return real_suptitle(fig, text, **kw)
    monkeypatch.setattr(matplotlib.figure.Figure, "suptitle", keep)
    path = report.plot_displacement_map(rest, start, x, faces, np.zeros(len(rest), int),
                                        2.0, 1.0, tmp_path / "map.png")
    img = mpimg.imread(path)[..., :3]
    panel = img[:, : img.shape[1] // 2 - 60]
    purple = (panel[..., 0] > 0.2) & (panel[..., 1] < 0.1) & (panel[..., 2] > 0.3)
    yellow = (panel[..., 0] > 0.8) & (panel[..., 1] > 0.8) & (panel[..., 2] < 0.4)
    # the patient's left (the image's left) does not move in the breath: at 0, as
    # large an area as the right at the top of the scale (from rest it was 15 of 25 mm)
    assert purple.sum() > 0.8 * yellow.sum()
    assert (np.flatnonzero(yellow.any(axis=0)).mean()
            > np.flatnonzero(purple.any(axis=0)).mean())
    assert "up to 15.0 mm from the unloaded mesh" in titles[0]
    assert "(t = 2.00 s) against end-expiration (t = 1.00 s)" in titles[0]


def test_dome_png_labels_the_drive_for_what_it_is(monkeypatch, tmp_path):
    """Under the lung model the ``drive`` column is the ribs' factor, the lung volume
    over 0.5 L clipped to 0-3 (3.0 in deep_spontaneous, 0.84 in passive volume
    control), not a 0-1 breathing drive of the patient."""
    import matplotlib.pyplot as plt

    from taichi_diaphragm import plots

    drawn = []
    monkeypatch.setattr(plt, "close", lambda fig: drawn.append(fig))
    row = {"time_s": 0.0, "dome_right_dz_mm": 0.0, "dome_left_dz_mm": 0.0, "drive": 0.0}
    rows = [dict(row, time_s=t, drive=d) for t, d in ((0.0, 0.0), (1.0, 3.0), (2.0, 0.5))]
    for lung in (False, True):
        extra = {"lung_volume_mL": 0.0} if lung else {}
        plots.plot_dome_series([dict(r, **extra) for r in rows], tmp_path / f"{lung}.png")
        drive_axis = drawn[-1].axes[1]
        label = drive_axis.get_ylabel().replace("\n", " ")
        if lung:
            assert label == "rib and sternum drive: lung volume / 0.5 L (0-3)"
            assert list(drive_axis.get_yticks()) == [0, 1, 2, 3]
        else:
            assert label == "breathing drive (0-1)"


def test_the_lung_volume_is_labelled_above_the_end_expiratory_volume_at_peep(
        vc_run, monkeypatch):
    """The model's V is above the end-expiratory volume at PEEP, not above FRC (PEEP
    adds no volume to it): time_series.png and ventilator.png say so."""
    import matplotlib.pyplot as plt

    from taichi_diaphragm.report import make_report

    _, out, _ = vc_run
    drawn, close = [], plt.close
    monkeypatch.setattr(plt, "close", lambda fig: (drawn.append(fig), close(fig)))
    make_report(out)
    texts = [t.get_text().replace("\n", " ") for fig in drawn for ax in fig.axes
             for t in [ax.yaxis.label, *(ax.get_legend().get_texts() if ax.get_legend()
                                         else [])]]
    said = [t for t in texts if "volume above" in t]
    assert "lung volume above the end-expiratory volume at PEEP" in said, texts
    assert "volume above the end-expiratory volume at PEEP (mL)" in said, texts
    assert not any("FRC" in t or "above end-expiration" in t for t in texts), said


def test_a_changed_run_marks_the_description_as_the_presets(vc_run, tmp_path, small_mesh):
    """The description gives the preset's values (6 mL/kg, 16/min): after --set changed
    them, report.md says it is the preset's and lists the changes under it."""
    _, _, md = vc_run
    description = load_preset("lung_protective_vc").description
    assert md.splitlines()[2] == description, "an unchanged run: the description alone"
    out = tmp_path / "vc8"
    r = cli("run", "--preset", "lung_protective_vc", "--mesh", small_mesh, "--arch", "cpu",
            "--set", "ventilation.tidal_volume_ml_per_kg=8.0", "--steps", 40, "--no-frames",
            "--no-progress", "--out", out)
    assert r.returncode == 0, r.stderr
    assert cli("report", out).returncode == 0
    lines = (out / "report" / "report.md").read_text().splitlines()
    assert lines[2] == f"{description} (preset description; changed below)", lines[:6]
    assert lines[4].startswith("- changed from the preset `lung_protective_vc`: "
                               "ventilation.tidal_volume_ml_per_kg 8"), lines[:6]


def test_figures_past_the_lung_protective_limits_or_impossible_are_noted():
    """A plateau over 30 cmH2O (ARDSNet), a driving pressure over 15 (Amato 2015) and a
    diaphragm that displaced more than the lung took in were printed without a word
    (pressure_control at 50 over PEEP 25 on C 0.005: 'plateau 75.0, driving 50.0'); a
    spontaneous patient on PEEP 10 was never told the PEEP. Each is now said, and only
    where it holds."""
    from taichi_diaphragm.breaths import ventilation_figures

    v = load_preset("pressure_control").ventilation
    v.compliance = 0.02
    volume = np.array([0.0, 400.0, 10.0])                # plateau PEEP + 20, driving 20
    f = ventilation_figures(v, volume, 1.2 * volume, np.array([v.peep, 40.0, v.peep]))
    said = " | ".join(f["notes"])
    assert f["plateau_cmH2O"] == pytest.approx(v.peep + 20.0)
    assert (f"driving pressure {f['driving_pressure_cmH2O']:.1f} cmH2O, above 15" in said
            and "Amato" in said and "not in physiology.md" in said), said
    assert "more than the lung took in" in said and "120%" in said, said
    assert "above the lung-protective limit" not in said   # PEEP 5 + 20 = 25 <= 30
    v.peep = 15.0
    f = ventilation_figures(v, volume, 0.5 * volume, np.array([v.peep, 40.0, v.peep]))
    said = " | ".join(f["notes"])
    assert "plateau 35.0 cmH2O, above the lung-protective limit of 30 (ARDSNet" in said
    assert "more than the lung took in" not in said
    v.compliance = 0.1                                   # plateau 19, driving 4
    f = ventilation_figures(v, volume, 0.5 * volume, np.array([v.peep, 40.0, v.peep]))
    assert not f["notes"], f["notes"]
    s = load_preset("spontaneous").ventilation
    s.peep = 10.0
    f = ventilation_figures(s, volume, 0.5 * volume, np.full(3, 10.0))
    assert f["peep_cmH2O"] == 10.0 and "plateau_cmH2O" not in f


def test_lung_csv_holds_every_step_and_the_ventilator_screen_draws_it(
        vc_run, monkeypatch, tmp_path):
    """ventilator.png drew the frames, 0.095 s apart against an RC of 0.25 s, so volume
    control's expiratory flow peaked at -1.25 and -1.5 L/s in two identical breaths, not
    -VT / RC = -1.69. lung.csv holds the lung model's state at every step, the same as
    the frames' where there is one, and the screen's waveforms and loops follow it."""
    import csv

    import matplotlib.pyplot as plt

    from taichi_diaphragm import report
    from taichi_diaphragm.lung import tidal_volume_l
    from taichi_diaphragm.metrics import LUNG_TRACE_COLUMNS

    _, out, _ = vc_run
    with open(out / "lung.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == list(LUNG_TRACE_COLUMNS)
    lung = {k: np.array([float(r[k]) for r in rows]) for k in LUNG_TRACE_COLUMNS}
    m = read_metrics(out / "metrics.csv")
    assert list(lung["step"]) == list(range(int(m["step"][-1]) + 1)), "a step left out"
    at = np.searchsorted(lung["step"], m["step"])
    for k in LUNG_TRACE_COLUMNS:   # bit for bit where a frame is
        assert np.array_equal(lung[k][at], m[k]), k
    p = load_preset("lung_protective_vc")
    v = p.ventilation
    # the exact exponential's peak, one step of 5 ms into the expiration
    peak = -tidal_volume_l(v) / (v.resistance * v.compliance)
    assert lung["flow_L_per_s"].min() == pytest.approx(peak, rel=0.03)
    assert m["flow_L_per_s"].min() > 0.9 * peak, "the frames had the peak: no test"

    drawn = []
    monkeypatch.setattr(plt, "close", lambda fig: drawn.append(fig))
    params, m, _ = report.read_run(out)
    t = m["time_s"]
    sel = (t >= p.breathing.period - 1e-9) & (t <= 2 * p.breathing.period + 1e-9)
    report.ventilator_screen(params, m, sel, 2, tmp_path / "v.png",
                             report.read_lung_trace(out, m))
    flow_panel = next(a for a in drawn[-1].axes if a.get_ylabel().startswith("flow (L/s,"))
    flow = flow_panel.get_lines()[0].get_ydata()
    assert len(flow) == len(rows) and flow.min() == lung["flow_L_per_s"].min()
    loop = next(a for a in drawn[-1].axes if a.get_title() == "flow-volume loop")
    y = loop.get_lines()[0].get_ydata()
    assert len(y) == int(round(p.steps_per_breath)) + 2   # the breath's steps, closed
    assert y.min() == pytest.approx(lung["flow_L_per_s"].min())


def test_a_run_without_the_lung_model_has_no_lung_csv(tmp_path, small_mesh):
    out = tmp_path / "quiet"
    r = cli("run", "--mesh", small_mesh, "--arch", "cpu", "--steps", 20, "--frame-every", 10,
            "--no-frames", "--no-progress", "--out", out)
    assert r.returncode == 0, r.stderr
    assert not (out / "lung.csv").exists()
