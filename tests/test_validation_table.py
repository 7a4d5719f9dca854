"""validation.md, .csv and .png from the rows of `validate`: a value is shown with its
band, a preset that did not run through is said so (never drawn as a value inside a
band), and a value without a band is neither a pass nor a failure."""
import csv
import math

from taichi_diaphragm.validate import _write, band_figure

NAN = math.nan
ROWS = [
    {"preset": "quiet_breathing", "quantity": "excursion_cm", "simulated": 3.4, "lo": 1.0,
     "hi": 2.9, "unit": "cm", "pass": False, "source": "Boussuges 2009"},
    {"preset": "unstable.yaml", "quantity": "run", "simulated": NAN, "lo": 0.0, "hi": 0.0,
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
