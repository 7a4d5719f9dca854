"""`taichi-diaphragm validate`: every preset against the literature bands it models.

Each preset runs headless on the default mesh, or on the one given (e.g. the prepared
BodyParts3D diaphragm); its last complete breath is compared with the bands in
:data:`BANDS` (sources in ``../shared/physiology.md``). Writes
``validation.csv``, ``validation.md`` and ``validation.png`` (simulated values against
their bands) into the output folder, and returns the rows. Every preset name is checked
before the first one runs; Ctrl-C or SIGTERM writes the tables of the presets finished,
marked partial, and raises :class:`ValidationInterrupted`. A folder that holds an
earlier validation is refused unless ``overwrite`` (:func:`check_validation_dir`).
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .atomic import OutputError, atomic_write, check_output_dir
from .config import (Params, PresetError, apply_overrides, ignored_ventilation, list_presets,
                     load_preset, resolve_preset)
from .breaths import (breath_frames, breath_notes, complete_breaths, per_breath,
                      ventilation_figures)
from .plots import names_as_text, pyplot, save_figure
from .runner import STATUS_FILE, default_mesh, record
from .signals import ignoring_signals, interrupting_signals
from .text import figure


class ValidationInterrupted(Exception):
    """Ctrl-C or SIGTERM stopped ``validate``: ``rows`` of the presets in ``done`` were
    written (marked partial) unless ``done`` is empty; ``pending`` did not run."""

    def __init__(self, rows: list[dict], done: list[str], pending: list[str],
                 signum: int | None):
        super().__init__(f"interrupted after {len(done)} of {len(done) + len(pending)} "
                         "presets")
        self.rows, self.done, self.pending, self.signum = rows, done, pending, signum


#: a row's ``kind``: a value the simulation produced, held to a band that can fail it ...
MODEL = "model"
#: ... or a check of the model's own inputs, or of what follows from them by
#: construction: it holds whatever the simulation does, so it validates nothing of it
#: and is counted apart (an imposed VT, a PEEP set, a plateau PEEP + VT/C)
INPUT_CHECK = "input check"


@dataclass(frozen=True)
class Band:
    quantity: str
    lo: float
    hi: float
    unit: str
    source: str
    kind: str = MODEL
    #: for an input check: why it holds by construction (the row's note)
    why: str = ""


QUIET = ("Boussuges 2009 (physiology.md s1): quiet 1.8 +/- 0.3 (M), 1.6 +/- 0.3 (F) cm, "
         "LLN 1.0; supine 2.32 +/- 0.54 (n = 757): LLN to supine mean + 1 SD")
DEEP = "Boussuges 2009 (physiology.md s1): deep 7.0 +/- 1.1 (M), 5.7 +/- 1.0 (F) cm; LLN 4.7 M"
ARDS = "ARDSNet 2000 (physiology.md s4): VT 6 mL/kg PBW (4-8 allowed), Pplat <= 30, PEEP >= 5"
SHARE = "J Neuromuscul Dis review (physiology.md s4): the diaphragm displaces ~70% of VT"
SLOPE = Band("excursion_volume_slope_cm_per_L", 1.18, 2.14, "cm/L",
             "Thorax 1994 49:885 (physiology.md s1): 1.66 +/- 0.24 cm per litre, linear "
             "15-87% of IC; band +/- 2 SD")

#: what each quantity is, for a reader of validation.md and .png (the CSV keeps the
#: names, for a script)
QUANTITY_LABELS = {
    "excursion_cm": "dome excursion, mean of both sides",
    "vt_ml_per_kg": "tidal volume per kg of predicted body weight",
    "plateau_cmH2O": "plateau pressure",
    "peep_cmH2O": "PEEP",
    "diaphragm_share": "diaphragm's share of the tidal volume",
    SLOPE.quantity: "dome excursion per litre of tidal volume",
    "run": "run",
}

#: preset -> bands; quantities are computed by :func:`quantities`
BANDS = {
    "quiet_breathing": [Band("excursion_cm", 1.0, 2.9, "cm", QUIET)],
    "thesis_sine": [Band("excursion_cm", 1.0, 2.9, "cm", QUIET)],
    "spontaneous": [Band("excursion_cm", 1.0, 2.9, "cm", QUIET),
                    Band("diaphragm_share", 0.5, 0.9, "of VT", SHARE)],
    "cpap": [Band("excursion_cm", 1.0, 2.9, "cm", QUIET)],
    "deep_breathing": [Band("excursion_cm", 4.7, 8.5, "cm", DEEP)],
    "deep_spontaneous": [Band("excursion_cm", 4.7, 8.5, "cm", DEEP)],
    "lung_protective_vc": [
        Band("vt_ml_per_kg", 5.5, 6.5, "mL/kg", ARDS, INPUT_CHECK,
             "input check: VT is imposed by volume control "
             "(ventilation.tidal_volume_ml_per_kg)"),
        Band("plateau_cmH2O", 0.0, 30.0, "cmH2O", ARDS, INPUT_CHECK,
             "input check: the plateau is PEEP + VT/C, all three set by the preset"),
        Band("peep_cmH2O", 5.0, 25.0, "cmH2O", ARDS, INPUT_CHECK,
             "input check: PEEP is an input (ventilation.peep)")],
    "pressure_control": [
        Band("vt_ml_per_kg", 4.0, 8.0, "mL/kg", ARDS),
        Band("plateau_cmH2O", 0.0, 30.0, "cmH2O", ARDS, INPUT_CHECK,
             "consistency check: the plateau is at most PEEP + the inspiratory pressure "
             "by construction")],
    "pressure_support": [Band("vt_ml_per_kg", 4.0, 8.0, "mL/kg", ARDS)],
}


def quantities(params, rows: list[dict]) -> dict:
    """The validated quantities over the last complete breath of a run's frames: the
    excursions and displaced volume of ``breaths.csv``'s row, and with the lung model
    what ``run`` and ``report`` give over the same frames
    (:func:`~taichi_diaphragm.breaths.ventilation_figures`; NaN where a mode has none)."""
    table = per_breath(rows, params.breathing.period)
    if not table:
        raise ValueError("the run has no complete breath: run at least one")
    last = table[-1]
    nan = float("nan")
    out = {"excursion_cm": 0.5 * (last["dome_right_dz_mm_range"]
                                  + last["dome_left_dz_mm_range"]) / 10.0,
           "excursion_right_cm": last["dome_right_dz_mm_range"] / 10.0,
           "excursion_left_cm": last["dome_left_dz_mm_range"] / 10.0,
           "displaced_volume_mL": last["displaced_volume_mL_range"],
           "vt_mL": nan, "vt_ml_per_kg": nan, "diaphragm_share": nan,
           "plateau_cmH2O": nan, "peep_cmH2O": nan, "peak_airway_cmH2O": nan}
    if params.ventilation.mode != "none":
        t = np.array([r["time_s"] for r in rows])
        sel = breath_frames(t, len(table) - 1, params.breathing.period)
        series = {k: np.array([r[k] for r in rows])[sel] for k in (
            "lung_volume_mL", "displaced_volume_mL", "airway_pressure_cmH2O")}
        fig = ventilation_figures(params.ventilation, series["lung_volume_mL"],
                                  series["displaced_volume_mL"],
                                  series["airway_pressure_cmH2O"], frames=rows, sel=sel,
                                  breathing=params.breathing)
        out.update(vt_mL=fig["tidal_volume_mL"], vt_ml_per_kg=fig["tidal_volume_mL_per_kg"],
                   diaphragm_share=fig["diaphragm_share"],
                   **{k: fig[k] for k in ("plateau_cmH2O", "peep_cmH2O", "peak_airway_cmH2O")
                      if k in fig})
    return out


#: the sides of an excursion row, beside its mean, in the CSV and validation.md
SIDE_EXCURSIONS = ("excursion_right_cm", "excursion_left_cm")

#: validation.csv's columns, every one in every validation whatever its rows, empty
#: where a row has none (a side's excursion on a row that is not an excursion, ``set``
#: without --set, ``lo``/``hi`` and ``pass`` on a row with no band): a script reading
#: two validations finds the same columns in both
CSV_COLUMNS = ("mesh", "preset", "quantity", "kind", "simulated", "lo", "hi", "unit", "pass",
               *SIDE_EXCURSIONS, "set", "note", "source")

#: what ``validate`` writes into its folder
VALIDATION_FILES = ("validation.csv", "validation.md", "validation.png")


def check_validation_dir(out, overwrite: bool = False) -> Path:
    """Refuse, with an :class:`~taichi_diaphragm.atomic.OutputError` that says what to
    change, an ``--out`` that cannot be written
    (:func:`~taichi_diaphragm.atomic.check_output_dir`) or, unless ``overwrite``, one
    that holds any of :data:`VALIDATION_FILES`: a new validation, perhaps of fewer
    presets or cut short by Ctrl-C, would replace it. Other files are left alone
    either way. A run folder (one with status.yaml) is refused, as compare refuses it:
    the validation's files would sit among the run's. Creates nothing; returns the
    path."""
    out = check_output_dir(out, "--out")
    if (out / STATUS_FILE).is_file():
        raise OutputError(f"--out {out} is a run folder (it has {STATUS_FILE}): give the "
                          "validation a folder of its own, e.g. --out runs/validation")
    found = [name for name in VALIDATION_FILES if (out / name).exists()]
    if found and not overwrite:
        raise OutputError(f"--out {out}: it holds an earlier validation "
                          f"({', '.join(found)}); give another folder, or add --overwrite "
                          "to replace it")
    return out


def validate(out: Path, presets: list[str] | None = None, breaths: int = 2,
             arch: str = "cpu", progress=print, mesh=None,
             overwrite: bool = False, overrides=()) -> list[dict]:
    """Run ``presets`` (default: all), each with the ``--set`` ``overrides``
    (:func:`load_presets`), for ``breaths`` breaths each on ``mesh`` (a
    :class:`~taichi_diaphragm.mesh.bundle.DiaphragmMesh`; default: the embedded one) and
    write the tables and the plot, which name the mesh and the overrides, into ``out``
    (:func:`check_validation_dir`; ``overwrite`` replaces an earlier validation there);
    returns the rows."""
    out = check_validation_dir(out, overwrite)
    names = list(presets or list_presets())
    loaded = load_presets(names, overrides)
    ignored = _ignored_overrides(names, loaded, overrides)
    if ignored:
        progress(f"validate: warning: {ignored}")
    mesh = mesh or default_mesh()
    out.mkdir(parents=True, exist_ok=True)
    finished = []   # (name, rows, (VT L, excursion cm) or None), one append a preset
    with interrupting_signals() as signals:
        try:
            for name, params in zip(names, loaded):
                preset_rows, point, said = _run_preset(name, params, mesh, arch, breaths)
                if overrides:
                    for row in preset_rows:   # in the CSV too, beside each value
                        row["set"] = " ".join(overrides)
                finished.append((name, preset_rows, point))
                for line in said:
                    progress(line)
            interrupted = False
        except KeyboardInterrupt:
            interrupted = True
    done = [name for name, _, _ in finished]
    rows = [row for _, preset_rows, _ in finished for row in preset_rows]
    # (name, (VT L, excursion cm)) of the spontaneous-mode presets
    spontaneous = [(name, point) for name, _, point in finished if point is not None]
    with ignoring_signals("writing the validation tables (please wait)"):
        if interrupted:
            pending = names[len(done):]
            progress(f"validate: interrupted; writing the {len(done)} presets finished")
            if done:
                _slope(rows, spontaneous, progress)
                _write(out, rows, f"{mesh.name} ({mesh.n_vertices} vertices)",
                       partial=(done, pending), ignored=ignored)
            raise ValidationInterrupted(rows, done, pending, signals.signum)
        _slope(rows, spontaneous, progress)
        _write(out, rows, f"{mesh.name} ({mesh.n_vertices} vertices)", ignored=ignored)
    return rows


def load_presets(names: list[str], overrides=()) -> list:
    """The presets ``names``, each with the ``--set`` ``overrides`` applied
    (:func:`~taichi_diaphragm.config.apply_overrides`), every one checked before any
    runs: a PresetError naming each that cannot be used, or one given twice (it would
    run, and be counted, twice)."""
    _refuse_repeats(names)
    apply_overrides(Params(), overrides)  # a key, type or range wrong for all: said once
    loaded, errors = [], []
    for name in names:
        try:
            loaded.append(apply_overrides(load_preset(name), overrides)[0])
        except PresetError as exc:
            errors.append(f"{name}: {exc}" if overrides else str(exc))
    if len(errors) == 1:
        raise PresetError(f"--presets: {errors[0]}")
    if errors:
        raise PresetError(f"--presets: {len(errors)} cannot be used: " + "; ".join(errors))
    return loaded


def _refuse_repeats(names) -> None:
    """:class:`PresetError` for a preset given twice in ``names``, by name or by file
    (``quiet_breathing`` and ``presets/quiet_breathing.yaml`` are one preset). A name
    that is no preset counts by its spelling: said once, then as no preset."""
    seen = {}
    for i, name in enumerate(names):
        try:
            key = resolve_preset(name).resolve()
        except (PresetError, OSError):
            key = str(name)
        first = seen.setdefault(key, i)
        if first != i:
            first = names[first]
            also = f" (also as {name})" if str(name) != str(first) else ""
            raise PresetError(f"--presets: {first} is given twice{also}; give each preset "
                              "once")


def _run_preset(name: str, params, mesh, arch: str, breaths: int):
    """Run one preset: (its rows, its (VT L, excursion cm) for the slope or None, the
    lines that say how it went). The caller keeps the result before it prints the
    lines, so that a preset said to be done is in the tables of a Ctrl-C."""
    from .sim import Simulation
    from .stability import SimulationDiverged, UnstableTimeStep

    def failed(why: str, exc: Exception, source: str | None = None):
        """The failed row, its source ``source`` (``why: exc`` where None)."""
        nan = float("nan")   # no value and no band: not a band of 0-0
        return [{"preset": name, "quantity": "run", "kind": "", "simulated": nan,
                 "lo": nan, "hi": nan, "unit": "", "pass": False,
                 "source": source or f"{why}: {exc}"}], None, [f"validate: {name}: {why}"]

    try:  # a preset whose dt is unstable on this mesh fails alone; the others still run
        sim = Simulation(mesh, params, arch=arch, warn=lambda *_: None)
    except UnstableTimeStep as exc:   # its message opens with "unstable time step"
        return failed("not run, unstable time step", exc, f"not run, {exc}")
    try:
        frames = record(sim, breaths)
    except SimulationDiverged as exc:
        return failed("diverged", exc)
    q = quantities(params, frames)
    point = ((q["vt_mL"] / 1000.0, q["excursion_cm"])
             if params.ventilation.mode == "spontaneous" else None)
    rows = []
    bands = BANDS.get(name, [])
    for b in bands:
        val = q[b.quantity]
        rows.append({"preset": name, "quantity": b.quantity, "kind": b.kind, "simulated": val,
                     "lo": b.lo, "hi": b.hi, "unit": b.unit,
                     "pass": bool(b.lo <= val <= b.hi), "source": b.source})
    if not bands:   # "pass" left empty: nothing to pass
        rows.append({"preset": name, "quantity": "excursion_cm", "kind": MODEL,
                     "simulated": q["excursion_cm"],
                     "lo": float("nan"), "hi": float("nan"), "unit": "cm", "pass": None,
                     "source": "no literature band for this preset"})
    for row in rows:   # the mean's two sides: a real mesh's domes differ (BodyParts3D 5:4)
        if row["quantity"] == "excursion_cm":
            row.update({k: q[k] for k in SIDE_EXCURSIONS})
    t = np.array([r["time_s"] for r in frames])
    notes = breath_notes(np.array([r["step"] for r in frames]),
                         complete_breaths(t, params.breathing.period), params)
    why = {b.quantity: b.why for b in bands}
    for row in rows:   # in the tables too, beside the values they qualify
        row["note"] = "; ".join(notes)
        if why.get(row["quantity"]):   # what this row alone is (an input check's why)
            row["row_note"] = why[row["quantity"]]
    said = [f"validate: {name}: excursion {q['excursion_cm']:.2f} cm, displaced "
            f"{q['displaced_volume_mL']:.0f} mL" + (
                f", VT {q['vt_mL']:.0f} mL ({q['vt_ml_per_kg']:.1f} mL/kg), share "
                f"{figure(q['diaphragm_share'], '.0%')}" if not np.isnan(q['vt_mL']) else "")]
    return rows, point, said + [f"validate: {name}: note: {n}" for n in notes]


def slope_note(names: list[str]) -> str:
    """What the slope row is a line through, said in its note: with two presets (the
    shipped ones), the line through two points, which tests no linearity."""
    through = f"{len(names)} spontaneous presets ({', '.join(names)})"
    if len(names) == 2:
        return (f"a line through two points only, the {through}: it gives a slope but "
                "does not test that excursion is linear in volume, as Thorax 1994 found "
                "over 15-87% of IC")
    return f"a least-squares line through {through}"


def _slope(rows: list[dict], spontaneous: list, progress) -> None:
    """The excursion-volume slope row, given two spontaneous presets or more
    (``spontaneous``: (name, (VT L, excursion cm)) each)."""
    if len(spontaneous) >= 2:
        # the excursion-volume relation across the spontaneous presets: the slope of a
        # least-squares line through (VT, excursion)
        names = [name for name, _ in spontaneous]
        vt, exc = np.array([point for _, point in spontaneous]).T
        slope = float(np.polyfit(vt, exc, 1)[0])
        rows.append({"preset": "spontaneous presets", "quantity": SLOPE.quantity,
                     "kind": SLOPE.kind, "simulated": slope, "lo": SLOPE.lo,
                     "hi": SLOPE.hi, "unit": SLOPE.unit,
                     "pass": bool(SLOPE.lo <= slope <= SLOPE.hi), "source": SLOPE.source,
                     "row_note": slope_note(names)})
        progress(f"validate: excursion-volume slope over {len(spontaneous)} spontaneous "
                 f"presets: {slope:.2f} cm/L")


@dataclass
class Tally:
    """What a validation's rows come to (:func:`tally`): the model rows within and
    outside their bands, the input checks that hold and fail, apart, the model values
    without a band, and the presets that did not run through."""
    within: list
    outside: list
    checks_hold: list
    checks_fail: list
    unbanded: list
    not_run: list

    def summary(self) -> str:
        """One line: '8 within their band, 1 outside, ...; input checks ...'."""
        line = (f"{len(self.within)} within their band, {len(self.outside)} outside"
                + (f", {len(self.unbanded)} without a band" if self.unbanded else "")
                + (f", {len(self.not_run)} preset{'s' * (len(self.not_run) > 1)} did not "
                   "run through" if self.not_run else ""))
        checks = len(self.checks_hold) + len(self.checks_fail)
        if checks:
            line += (f"; and {len(self.checks_hold)} of {checks} input checks hold (the "
                     "model's own inputs, not counted above)")
        return line


def tally(rows: list[dict]) -> Tally:
    """:class:`Tally` of ``rows``: the model rows are the values that validate the
    simulation; an input check (:data:`INPUT_CHECK`) holds by construction, so it is
    never counted with them."""
    not_run = [r for r in rows if r["quantity"] == "run"]
    unbanded = [r for r in rows if r["quantity"] != "run" and np.isnan(r["lo"])]
    banded = [r for r in rows if r["quantity"] != "run" and not np.isnan(r["lo"])]
    checks = [r for r in banded if r.get("kind") == INPUT_CHECK]
    model = [r for r in banded if r.get("kind") != INPUT_CHECK]
    return Tally(within=[r for r in model if r["pass"]],
                 outside=[r for r in model if not r["pass"]],
                 checks_hold=[r for r in checks if r["pass"]],
                 checks_fail=[r for r in checks if not r["pass"]],
                 unbanded=unbanded, not_run=not_run)


#: the widest x axis of validation.png, in band widths (0 = low end, 1 = high end): the
#: axis widens from -0.5..1.5 to hold every value up to this; one further out is drawn
#: at the edge as an arrow, its label giving the true value
FIGURE_SCALE = (-2.0, 3.0)

PASS_COLOUR, FAIL_COLOUR = "#1e8449", "#c0392b"


def drawn_rows(rows: list[dict]) -> list[dict]:
    """The rows validation.png draws: those with a band, and a preset's that did not
    run through."""
    return [r for r in rows if r["quantity"] == "run" or not np.isnan(r["lo"])]


@names_as_text
def band_figure(rows: list[dict], mesh_name: str):
    """validation.png: each banded value at its place in its band (0 = low end,
    1 = high end), labelled with the value and the band, first row on top. The axis
    widens to hold the values (up to :data:`FIGURE_SCALE`; beyond, an arrow at the edge,
    labelled with the value and "off scale"); a value outside its band is red, its label
    says FAIL and its row's name is red. An input check (:data:`INPUT_CHECK`) is a
    hollow point on a grey band, its row's name saying so. A preset that did not run
    through is a row saying so, with no point."""
    plt = pyplot()

    shown = drawn_rows(rows)

    def position(r):   # NaN for a row with no value
        span = r["hi"] - r["lo"]
        return float((r["simulated"] - r["lo"]) / span) if span else 0.5

    where = [position(r) for r in shown if r["quantity"] != "run"]
    where = [x for x in where if np.isfinite(x)]
    left = max(FIGURE_SCALE[0], min([-0.5] + [x - 0.3 for x in where]))
    right = min(FIGURE_SCALE[1], max([1.5] + [x + 0.3 for x in where]))
    fig, ax = plt.subplots(figsize=(9, 0.45 * len(shown) + 1.8), dpi=100)
    for i, r in enumerate(shown):
        check = r.get("kind") == INPUT_CHECK
        ax.barh(i, 1.0, left=0.0, color="#e5e8e8" if check else "#d5f5e3", height=0.6)
        if r["quantity"] == "run":
            ax.text(0.5, i, "FAIL: did not run through", ha="center", va="center",
                    color=FAIL_COLOUR, fontsize=8)
            continue
        colour = PASS_COLOUR if r["pass"] else FAIL_COLOUR
        unit = f" {r['unit']}" if r["unit"] else ""
        label = f"{r['simulated']:.3g} (band {r['lo']:g}-{r['hi']:g}{unit})"
        x = position(r)
        if not np.isfinite(x):
            ax.text(0.5, i, f"FAIL: no value (band {r['lo']:g}-{r['hi']:g}{unit})",
                    ha="center", va="center", color=FAIL_COLOUR, fontsize=8)
            continue
        marker = "o"
        if x < left or x > right:   # off the widest axis: an arrow at its edge
            x, marker = (left, "<") if x < left else (right, ">")
            label += ", off scale"
        if not r["pass"]:
            label += "  FAIL"
        ax.plot(x, i, marker, color=colour, markersize=7 if marker == "o" else 9,
                markerfacecolor="white" if check else colour,
                clip_on=False)   # an arrow at the edge whole
        # the label on the side of the point with room, inside the axes
        to_left = x > 0.5 * (left + right)
        ax.annotate(label, (x, i), xytext=(-8 if to_left else 8, 4),
                    textcoords="offset points", fontsize=7, color=colour,
                    fontweight="normal" if r["pass"] else "bold",
                    ha="right" if to_left else "left")
    ax.set_yticks(range(len(shown)))
    ax.set_yticklabels([f"{r['preset']}: {QUANTITY_LABELS[r['quantity']]}"
                        + (f" [{INPUT_CHECK}]" if r.get("kind") == INPUT_CHECK else "")
                        for r in shown], fontsize=8)
    ax.tick_params(axis="y", pad=8)   # clear of an arrow on the left edge
    for tick, r in zip(ax.get_yticklabels(), shown):
        if not r["pass"]:
            tick.set_color(FAIL_COLOUR)
    ax.set_ylim(len(shown) - 0.5, -0.5)   # the table's order, top down
    ax.set_xlim(left, right)
    ax.set_xlabel("position in the literature band (0 = low end, 1 = high end)\n"
                  "red: outside its band; hollow on grey: an input check", fontsize=9)
    t = tally(rows)
    model = len(t.within) + len(t.outside)
    checks = len(t.checks_hold) + len(t.checks_fail)
    counts = f"{len(t.within)} of {model} model values within their band" + (
        f"; {len(t.checks_hold)} of {checks} input checks hold" if checks else "")
    # over the figure, not the axes: long row names push the axes right
    fig.suptitle(f"Simulated values against their literature bands\n{counts}\n{mesh_name}",
                 fontsize=10)
    fig.tight_layout()
    return fig


def _simulated(row: dict) -> str:
    """A row's simulated value for validation.md, an excursion's with each side's; n/a
    where the run gave none (the diaphragm's share of no tidal volume)."""
    value = figure(row["simulated"], ".3g")
    if all(k in row for k in SIDE_EXCURSIONS):
        right, left = (row[k] for k in SIDE_EXCURSIONS)
        value += f" (right {right:.3g}, left {left:.3g})"
    return value


def _csv_row(mesh_name: str, row: dict) -> dict:
    """A row as validation.csv writes it: a number that is not there (NaN: no value, no
    band) as an empty field, as a column the row lacks is, rather than "nan"; the
    preset's note and the row's own (``row_note``) in one ``note``."""
    def field(v):
        return "" if isinstance(v, (float, np.floating)) and np.isnan(v) else v

    out = {"mesh": mesh_name, **{k: field(v) for k, v in row.items() if k != "row_note"}}
    if row.get("row_note"):
        out["note"] = "; ".join(n for n in (row.get("note"), row["row_note"]) if n)
    return out


def _ignored_overrides(names, loaded, overrides) -> str:
    """What of the ``--set`` ``overrides`` some presets ignore: the ``ventilation.*``
    keys, for the presets whose ventilation.mode is none
    (:func:`~taichi_diaphragm.config.ignored_ventilation`); '' where none is."""
    keys = {item.partition("=")[0].strip() for item in overrides}
    unused = {name: [k for k in ignored_ventilation(params) if k in keys]
              for name, params in zip(names, loaded)}
    unused = {name: k for name, k in unused.items() if k}
    if not unused:
        return ""
    said = sorted({k for ks in unused.values() for k in ks})
    return (f"{', '.join(said)} ignored by {', '.join(unused)}: their ventilation.mode is "
            "none, so the breath force drives them and the lung model is off")


def _write(out: Path, rows: list[dict], mesh_name: str, partial=None,
           ignored: str = "") -> None:
    """validation.csv, .md and .png; ``partial``: (presets done, presets not run) of an
    interrupted validation, said at the top of validation.md; ``ignored``: what of the
    overrides some presets ignore (:func:`_ignored_overrides`), said with them."""
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, restval="")  # a key of no column: raises
    w.writeheader()
    w.writerows(_csv_row(mesh_name, r) for r in rows)
    with atomic_write(out / "validation.csv", "w", newline="") as fh:
        fh.write(buf.getvalue())
    lines = ["# Validation against published measurements", "", f"Mesh: {mesh_name}.", ""]
    changed = {r["set"] for r in rows if r.get("set")}
    if changed:
        lines += [f"Every preset run with `{' '.join(sorted(changed))}`, not as shipped"
                  + (f" ({ignored})." if ignored else "."), ""]
    if partial:
        done, pending = partial
        lines += [f"> **Partial: interrupted after {len(done)} of "
                  f"{len(done) + len(pending)} presets.** Not run: {', '.join(pending)}.", ""]
    t = tally(rows)
    model = len(t.within) + len(t.outside)
    lines += [(f"Model values: **{len(t.within)} of {model} within their band**"
               + (f", {len(t.unbanded)} without a band" if t.unbanded else "") if model
               else f"Model values: none with a band ({len(t.unbanded)} without one)")
              + (f"; {len(t.not_run)} preset{'s' * (len(t.not_run) > 1)} did not run "
                 "through" if t.not_run else "") + "."]
    checks = len(t.checks_hold) + len(t.checks_fail)
    if checks:
        lines += ["", f"Input checks: {len(t.checks_hold)} of {checks} hold. An input "
                  "check (kind `input check`) holds by the preset's own inputs or by "
                  "construction (an imposed VT, a PEEP set, a plateau of PEEP + VT/C), "
                  "whatever the simulation does: it validates nothing of it, and is "
                  "not counted with the model values."]
    lines += ["", "| preset | quantity | kind | simulated | band | result | source |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        if r["quantity"] == "run":   # the preset did not run through: no value, no band
            lines.append(f"| {r['preset']} | {QUANTITY_LABELS['run']} | - | - | - | "
                         f"**FAIL** | {r['source']} |")
            continue
        band = "-" if np.isnan(r["lo"]) else f"{r['lo']:g}-{r['hi']:g} {r['unit']}"
        res = "-" if np.isnan(r["lo"]) else ("pass" if r["pass"] else "**FAIL**")
        lines.append(f"| {r['preset']} | {QUANTITY_LABELS[r['quantity']]} | "
                     f"{r.get('kind') or MODEL} | {_simulated(r)} | {band} | "
                     f"{res} | {r['source']} |")
    # a preset's note once, then what a row alone is (an input check's why), each
    # with its quantity
    notes = dict.fromkeys((r["preset"], r["note"]) for r in rows if r.get("note"))
    notes.update(dict.fromkeys((f"{r['preset']}, {QUANTITY_LABELS[r['quantity']]}",
                                r["row_note"]) for r in rows if r.get("row_note")))
    if notes:
        lines += ["", "Notes:", ""] + [f"- {who}: {note}" for who, note in notes]
    drawn = drawn_rows(rows)
    lines += ["", "![simulated against bands](validation.png)" if drawn else
              "No validation.png: no preset here has a literature band (nor failed to "
              "run through), so there is nothing to draw against one.", ""]
    with atomic_write(out / "validation.md", "w") as fh:
        fh.write("\n".join(lines))
    if not drawn:   # nor one of an earlier validation, of other presets
        (out / "validation.png").unlink(missing_ok=True)
        return
    save_figure(band_figure(rows, mesh_name), out / "validation.png")
