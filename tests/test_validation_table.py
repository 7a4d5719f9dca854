"""validation.md, .csv and .png from the rows of `validate`: a value is shown with its
band, a preset that did not run through is said so (never drawn as a value inside a
band), and a value without a band is neither a pass nor a failure."""
import csv
import math

import pytest

from taichi_diaphragm.validate import _write, band_figure, validate

NAN = math.nan
ROWS = [
    {"preset": "quiet_breathing", "quantity": "excursion_cm", "simulated": 3.4, "lo": 1.0,
     "hi": 2.9, "unit": "cm", "pass": False, "source": "Boussuges 2009"},
    {"preset": "unstable.yaml", "quantity": "run", "simulated": NAN, "lo": NAN, "hi": NAN,
     "unit": "", "pass": False, "source": "not run, unstable time step: solver.dt <= 0.004"},
    {"preset": "spontaneous", "quantity": "diaphragm_share", "simulated": 0.6, "lo": 0.5,
     "hi": 0.9, "unit": "of VT", "pass": True, "source": "review"},
    {"preset": "cmv", "quantity": "excursion_cm", "simulated": 1.6, "lo": NAN, "hi": NAN,
     "unit": "cm", "pass": None, "source": "no literature band for this preset"},
]


def test_the_band_plot_labels_values_and_does_not_place_a_preset_that_did_not_run():
    import matplotlib.pyplot as plt

    fig = band_figure(ROWS, "mesh")
    try:
        ax = fig.axes[0]
        labels = [t.get_text() for t in ax.get_yticklabels()]
        assert labels == ["quiet_breathing: dome excursion, mean of both sides",
                          "unstable.yaml: run",
                          "spontaneous: diaphragm's share of the tidal volume"], \
            "the table's order, unbanded out, what each is rather than its CSV name"
        assert ax.get_ylim()[0] > ax.get_ylim()[1], "the first row is not on top"
        texts = [t.get_text() for t in ax.texts]
        assert "3.4 (band 1-2.9 cm)  FAIL" in texts and "0.6 (band 0.5-0.9 of VT)" in texts, \
            texts
        assert "FAIL: did not run through" in texts
        points = [line.get_ydata()[0] for line in ax.lines]
        assert sorted(points) == [0, 2], "a point was drawn for the preset that did not run"
    finally:
        plt.close(fig)


def test_the_tables_say_not_run_and_leave_pass_empty_without_a_band(tmp_path):
    _write(tmp_path, ROWS, "mesh")
    md = (tmp_path / "validation.md").read_text()
    assert "Notes:" not in md
    assert "| unstable.yaml | run | - | - | - | **FAIL** | not run, unstable time step" in md
    assert "nan" not in md and "0-0" not in md, md
    rows = list(csv.DictReader(open(tmp_path / "validation.csv")))
    assert [r["pass"] for r in rows] == ["False", "False", "True", ""]


def test_a_preset_s_note_is_in_both_tables(tmp_path):
    """What makes a value not a settled breath's (cpap's first breath onto CPAP) is said
    in validation.md and in the CSV's note column, not only on the screen."""
    note = "breath 1 starts from rest and takes the step onto CPAP 8 cmH2O"
    rows = [dict(ROWS[0], preset="cpap", note=note), dict(ROWS[2], note="")]
    _write(tmp_path, rows, "mesh")
    md = (tmp_path / "validation.md").read_text()
    assert f"Notes:\n\n- cpap: {note}" in md and md.count(note) == 1
    got = list(csv.DictReader(open(tmp_path / "validation.csv")))
    assert [r["note"] for r in got] == [note, ""]


def test_every_validation_writes_the_same_columns(tmp_path):
    """validation.csv has one set of columns, whatever its rows: a validation whose only
    preset did not run (no note, no sides, no --set) has the columns of one that ran
    with --set; the failed run's value and band are empty, not a band of 0-0, and so
    are a band-less row's, not "nan"."""
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    unstable = tmp_path / "unstable.yaml"
    unstable.write_text("solver:\n  dt: 0.05\n")   # refused by the mesh's stability bound
    validate(tmp_path / "failed", [str(unstable)], breaths=1, mesh=generate_diaphragm(2000),
             progress=lambda *_: None)
    with open(tmp_path / "failed" / "validation.csv") as fh:
        failed = list(csv.DictReader(fh))
    ran = [dict(ROWS[0], excursion_right_cm=3.5, excursion_left_cm=3.3, note="a note",
                set="breathing.breath_force=80"), ROWS[3]]
    _write(tmp_path / "ran", ran, "mesh")
    with open(tmp_path / "ran" / "validation.csv") as fh:
        got = list(csv.DictReader(fh))
    assert list(failed[0]) == list(got[0]), (list(failed[0]), list(got[0]))
    for column in ("note", "set", "excursion_right_cm", "excursion_left_cm"):
        assert column in failed[0], column
    row, = failed
    assert row["quantity"] == "run" and row["pass"] == "False"
    assert (row["simulated"], row["lo"], row["hi"]) == ("", "", ""), row
    assert "not run, unstable time step" in row["source"]
    assert (got[1]["lo"], got[1]["hi"], got[1]["pass"]) == ("", "", ""), got[1]
    assert got[1]["excursion_right_cm"] == "" and got[0]["excursion_right_cm"] == "3.5"


def test_the_band_plot_draws_a_value_outside_its_band_where_it_is_and_says_fail():
    """A 4.2 cm excursion in the 1-2.9 cm band is drawn at its place (1.68 band widths),
    not clipped to the axis edge; one too far out for the widest axis is an arrow at the
    edge whose label gives the true value; every label is inside the figure, and a
    value outside its band says FAIL in its label and in red on its row's name."""
    import matplotlib.pyplot as plt

    rows = [dict(ROWS[0], simulated=4.2), ROWS[2],
            dict(ROWS[0], preset="deep_breathing", simulated=90.0, lo=4.7, hi=8.5)]
    fig = band_figure(rows, "mesh")
    try:
        ax = fig.axes[0]
        (x0,), (x1,), (x2,) = (line.get_xdata() for line in ax.lines)
        assert x0 == pytest.approx((4.2 - 1.0) / 1.9), "the value was not drawn where it is"
        left, right = ax.get_xlim()
        assert left <= x0 <= right and left <= 0.25 <= right
        assert x2 == right < (90.0 - 4.7) / 3.8, "the value off the axis is not at its edge"
        assert ax.lines[2].get_marker() == ">"
        texts = [t.get_text() for t in ax.texts]
        assert texts == ["4.2 (band 1-2.9 cm)  FAIL", "0.6 (band 0.5-0.9 of VT)",
                         "90 (band 4.7-8.5 cm), off scale  FAIL"], texts
        red = ax.lines[0].get_color()   # the failing point's
        assert ax.lines[1].get_color() != red
        names = ax.get_yticklabels()
        assert [t.get_color() == red for t in names] == [True, False, True]
        fig.canvas.draw()
        page = fig.bbox
        for t in [*ax.texts, *fig.texts, ax.xaxis.label, *ax.get_yticklabels()]:
            box = t.get_window_extent()
            assert page.x0 <= box.x0 and box.x1 <= page.x1, f"{t.get_text()!r} is cut off"
    finally:
        plt.close(fig)


CHECKS = [
    dict(ROWS[0], simulated=1.7, **{"pass": True}, kind="model"),
    {"preset": "lung_protective_vc", "quantity": "vt_ml_per_kg", "kind": "input check",
     "simulated": 5.9, "lo": 5.5, "hi": 6.5, "unit": "mL/kg", "pass": True,
     "source": "ARDSNet 2000", "note": "breath 1 starts from rest",
     "row_note": "input check: VT is imposed by volume control"},
    {"preset": "lung_protective_vc", "quantity": "peep_cmH2O", "kind": "input check",
     "simulated": 4.0, "lo": 5.0, "hi": 25.0, "unit": "cmH2O", "pass": False,
     "source": "ARDSNet 2000", "note": "breath 1 starts from rest",
     "row_note": "input check: PEEP is an input"},
]


def test_input_checks_are_marked_in_every_table_and_counted_apart(tmp_path):
    """A band that checks the model's own inputs (an imposed VT, a PEEP set) is not
    counted as a model value within its band, in validation.md, .csv and .png."""
    import matplotlib.pyplot as plt

    _write(tmp_path, CHECKS, "mesh")
    with open(tmp_path / "validation.csv") as fh:
        got = list(csv.DictReader(fh))
    assert [r["kind"] for r in got] == ["model", "input check", "input check"]
    assert got[1]["note"] == ("breath 1 starts from rest; input check: VT is imposed by "
                              "volume control")
    md = (tmp_path / "validation.md").read_text()
    assert "Model values: **1 of 1 within their band**." in md, md
    assert "Input checks: 1 of 2 hold." in md
    assert ("| lung_protective_vc | tidal volume per kg of predicted body weight | "
            "input check | 5.9 |") in md
    assert "| quiet_breathing | dome excursion, mean of both sides | model | 1.7 |" in md
    assert md.count("breath 1 starts from rest") == 1, "the preset's note said twice"
    assert ("- lung_protective_vc, PEEP: input check: PEEP is an input") in md
    fig = band_figure(CHECKS, "mesh")
    try:
        ax = fig.axes[0]
        labels = [t.get_text() for t in ax.get_yticklabels()]
        assert labels[1:] == [
            "lung_protective_vc: tidal volume per kg of predicted body weight [input check]",
            "lung_protective_vc: PEEP [input check]"], labels
        assert "1 of 1 model values within their band; 1 of 2 input checks hold" in \
            fig.get_suptitle()
        fig.canvas.draw()
        for t in [*ax.texts, *fig.texts, ax.xaxis.label, *ax.get_yticklabels()]:
            box = t.get_window_extent()
            assert fig.bbox.x0 <= box.x0 and box.x1 <= fig.bbox.x1, f"{t.get_text()!r} cut off"
        filled = [line.get_markerfacecolor() == line.get_color() for line in ax.lines]
        assert filled == [True, False, False], "an input check drawn as a model value"
    finally:
        plt.close(fig)


def test_the_slope_row_says_it_is_a_line_through_two_presets(tmp_path):
    """The excursion-volume slope of the two spontaneous presets is a line through two
    points: its note says so, in the CSV and in validation.md."""
    from taichi_diaphragm.validate import _slope

    rows, said = [], []
    _slope(rows, [("spontaneous", (0.62, 1.69)), ("deep_spontaneous", (2.36, 5.03))],
           said.append)
    assert rows[0]["simulated"] == pytest.approx((5.03 - 1.69) / (2.36 - 0.62))
    _write(tmp_path, rows, "mesh")
    with open(tmp_path / "validation.csv") as fh:
        row, = csv.DictReader(fh)
    assert row["kind"] == "model"
    assert "a line through two points only" in row["note"], row["note"]
    assert "(spontaneous, deep_spontaneous)" in row["note"]
    assert "does not test that excursion is linear" in row["note"]
    md = (tmp_path / "validation.md").read_text()
    assert ("- spontaneous presets, dome excursion per litre of tidal volume: a line "
            "through two points only") in md, md
