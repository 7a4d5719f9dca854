"""validation.md, .csv and .png from the rows of `validate`: a value is shown with its
band, a preset that did not run through is said so (never drawn as a value inside a
band), and a value without a band is neither a pass nor a failure."""
import csv
import math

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
        assert "3.4 (band 1-2.9 cm)" in texts and "0.6 (band 0.5-0.9 of VT)" in texts, texts
        assert "did not run through" in texts
        points = [line.get_ydata()[0] for line in ax.lines]
        assert sorted(points) == [0, 2], "a point was drawn for the preset that did not run"
    finally:
        plt.close(fig)


def test_the_tables_say_not_run_and_leave_pass_empty_without_a_band(tmp_path):
    _write(tmp_path, ROWS, "mesh")
    md = (tmp_path / "validation.md").read_text()
    assert "Notes:" not in md
    assert "| unstable.yaml | run | - | - | **FAIL** | not run, unstable time step" in md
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
