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
from .config import Params, PresetError, apply_overrides, list_presets, load_preset
from .breaths import (breath_frames, breath_notes, complete_breaths, per_breath,
                      ventilation_figures)
from .runner import default_mesh, record
from .signals import ignoring_signals, interrupting_signals


class ValidationInterrupted(Exception):
    """Ctrl-C or SIGTERM stopped ``validate``: ``rows`` of the presets in ``done`` were
    written (marked partial) unless ``done`` is empty; ``pending`` did not run."""

    def __init__(self, rows: list[dict], done: list[str], pending: list[str],
                 signum: int | None):
        super().__init__(f"interrupted after {len(done)} of {len(done) + len(pending)} "
                         "presets")
        self.rows, self.done, self.pending, self.signum = rows, done, pending, signum


@dataclass(frozen=True)
class Band:
    quantity: str
    lo: float
    hi: float
    unit: str
    source: str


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
    "lung_protective_vc": [Band("vt_ml_per_kg", 5.5, 6.5, "mL/kg", ARDS),
                           Band("plateau_cmH2O", 0.0, 30.0, "cmH2O", ARDS),
                           Band("peep_cmH2O", 5.0, 25.0, "cmH2O", ARDS)],
    "pressure_control": [Band("vt_ml_per_kg", 4.0, 8.0, "mL/kg", ARDS),
                         Band("plateau_cmH2O", 0.0, 30.0, "cmH2O", ARDS)],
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

#: what ``validate`` writes into its folder
VALIDATION_FILES = ("validation.csv", "validation.md", "validation.png")


def check_validation_dir(out, overwrite: bool = False) -> Path:
    """Refuse, with an :class:`~taichi_diaphragm.atomic.OutputError` that says what to
    change, an ``--out`` that cannot be written
    (:func:`~taichi_diaphragm.atomic.check_output_dir`) or, unless ``overwrite``, one
    that holds any of :data:`VALIDATION_FILES`: a new validation, perhaps of fewer
    presets or cut short by Ctrl-C, would replace it. Other files are left alone
    either way. Creates nothing; returns the path."""
    out = check_output_dir(out, "--out")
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
    # (VT L, excursion cm) of the spontaneous-mode presets
    spontaneous = [point for _, _, point in finished if point is not None]
    with ignoring_signals("writing the validation tables (please wait)"):
        if interrupted:
            pending = names[len(done):]
            progress(f"validate: interrupted; writing the {len(done)} presets finished")
            if done:
                _slope(rows, spontaneous, progress)
                _write(out, rows, f"{mesh.name} ({mesh.n_vertices} vertices)",
                       partial=(done, pending))
            raise ValidationInterrupted(rows, done, pending, signals.signum)
        _slope(rows, spontaneous, progress)
        _write(out, rows, f"{mesh.name} ({mesh.n_vertices} vertices)")
    return rows


def load_presets(names: list[str], overrides=()) -> list:
    """The presets ``names``, each with the ``--set`` ``overrides`` applied
    (:func:`~taichi_diaphragm.config.apply_overrides`), every one checked before any
    runs: a PresetError naming each that cannot be used."""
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


def _run_preset(name: str, params, mesh, arch: str, breaths: int):
    """Run one preset: (its rows, its (VT L, excursion cm) for the slope or None, the
    lines that say how it went). The caller keeps the result before it prints the
    lines, so that a preset said to be done is in the tables of a Ctrl-C."""
    from .sim import Simulation
    from .stability import SimulationDiverged, UnstableTimeStep

    def failed(why: str, exc: Exception):
        return [{"preset": name, "quantity": "run", "simulated": float("nan"),
                 "lo": 0.0, "hi": 0.0, "unit": "", "pass": False,
                 "source": f"{why}: {exc}"}], None, [f"validate: {name}: {why}"]

    try:  # a preset whose dt is unstable on this mesh fails alone; the others still run
        sim = Simulation(mesh, params, arch=arch, warn=lambda *_: None)
    except UnstableTimeStep as exc:
        return failed("not run, unstable time step", exc)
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
        rows.append({"preset": name, "quantity": b.quantity, "simulated": val,
                     "lo": b.lo, "hi": b.hi, "unit": b.unit,
                     "pass": bool(b.lo <= val <= b.hi), "source": b.source})
    if not bands:   # "pass" left empty: nothing to pass
        rows.append({"preset": name, "quantity": "excursion_cm", "simulated": q["excursion_cm"],
                     "lo": float("nan"), "hi": float("nan"), "unit": "cm", "pass": None,
                     "source": "no literature band for this preset"})
    for row in rows:   # the mean's two sides: a real mesh's domes differ (BodyParts3D 5:4)
        if row["quantity"] == "excursion_cm":
            row.update({k: q[k] for k in SIDE_EXCURSIONS})
    t = np.array([r["time_s"] for r in frames])
    notes = breath_notes(np.array([r["step"] for r in frames]),
                         complete_breaths(t, params.breathing.period), params)
    for row in rows:   # in the tables too, beside the values they qualify
        row["note"] = "; ".join(notes)
    said = [f"validate: {name}: excursion {q['excursion_cm']:.2f} cm, displaced "
            f"{q['displaced_volume_mL']:.0f} mL" + (
                f", VT {q['vt_mL']:.0f} mL ({q['vt_ml_per_kg']:.1f} mL/kg), share "
                f"{q['diaphragm_share']:.0%}" if not np.isnan(q['vt_mL']) else "")]
    return rows, point, said + [f"validate: {name}: note: {n}" for n in notes]


def _slope(rows: list[dict], spontaneous: list, progress) -> None:
    """The excursion-volume slope row, given two spontaneous presets or more."""
    if len(spontaneous) >= 2:
        # the excursion-volume relation across the spontaneous presets: the slope of a
        # least-squares line through (VT, excursion)
        vt, exc = np.array(spontaneous).T
        slope = float(np.polyfit(vt, exc, 1)[0])
        rows.append({"preset": "spontaneous presets", "quantity": SLOPE.quantity,
                     "simulated": slope, "lo": SLOPE.lo, "hi": SLOPE.hi, "unit": SLOPE.unit,
                     "pass": bool(SLOPE.lo <= slope <= SLOPE.hi), "source": SLOPE.source})
        progress(f"validate: excursion-volume slope over {len(spontaneous)} spontaneous "
                 f"presets: {slope:.2f} cm/L")


def band_figure(rows: list[dict], mesh_name: str):
    """validation.png: each banded value at its place in its band (0 = low end,
    1 = high end), labelled with the value and the band, first row on top; a preset that
    did not run through is a row saying so, with no point."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = [r for r in rows if r["quantity"] == "run" or not np.isnan(r["lo"])]
    fig, ax = plt.subplots(figsize=(9, 0.45 * len(shown) + 1.2), dpi=100)
    for i, r in enumerate(shown):
        ax.barh(i, 1.0, left=0.0, color="#d5f5e3", height=0.6)
        if r["quantity"] == "run":
            ax.text(0.5, i, "did not run through", ha="center", va="center",
                    color="#c0392b", fontsize=8)
            continue
        span = r["hi"] - r["lo"]
        x = float(np.clip((r["simulated"] - r["lo"]) / span if span else 0.5, -0.5, 1.5))
        ax.plot(x, i, "o", color="#1e8449" if r["pass"] else "#c0392b")
        unit = f" {r['unit']}" if r["unit"] else ""
        ax.annotate(f"{r['simulated']:.3g} (band {r['lo']:g}-{r['hi']:g}{unit})", (x, i),
                    xytext=(6, 4), textcoords="offset points", fontsize=7,
                    ha="right" if x > 1.0 else "left")
    ax.set_yticks(range(len(shown)))
    ax.set_yticklabels([f"{r['preset']}: {QUANTITY_LABELS[r['quantity']]}" for r in shown],
                       fontsize=8)
    ax.set_ylim(len(shown) - 0.5, -0.5)   # the table's order, top down
    ax.set_xlim(-0.5, 1.5)
    ax.set_xlabel("position in the literature band (0 = low end, 1 = high end)")
    ax.set_title(f"Simulated values against their literature bands\n{mesh_name}",
                 fontsize=10)
    fig.tight_layout()
    return fig


def _simulated(row: dict) -> str:
    """A row's simulated value for validation.md, an excursion's with each side's."""
    value = f"{row['simulated']:.3g}"
    if all(k in row for k in SIDE_EXCURSIONS):
        right, left = (row[k] for k in SIDE_EXCURSIONS)
        value += f" (right {right:.3g}, left {left:.3g})"
    return value


def _write(out: Path, rows: list[dict], mesh_name: str, partial=None) -> None:
    """validation.csv, .md and .png; ``partial``: (presets done, presets not run) of an
    interrupted validation, said at the top of validation.md."""
    import io

    import matplotlib.pyplot as plt

    buf = io.StringIO()
    # every row's keys in their order ("note" only on the presets' rows)
    w = csv.DictWriter(buf, fieldnames=["mesh", *dict.fromkeys(k for r in rows for k in r)],
                       restval="")
    w.writeheader()
    w.writerows({"mesh": mesh_name, **r} for r in rows)
    with atomic_write(out / "validation.csv", "w", newline="") as fh:
        fh.write(buf.getvalue())
    lines = ["# Validation against published measurements", "", f"Mesh: {mesh_name}.", ""]
    changed = {r["set"] for r in rows if r.get("set")}
    if changed:
        lines += [f"Every preset run with `{' '.join(sorted(changed))}`, not as shipped.", ""]
    if partial:
        done, pending = partial
        lines += [f"> **Partial: interrupted after {len(done)} of "
                  f"{len(done) + len(pending)} presets.** Not run: {', '.join(pending)}.", ""]
    lines += ["| preset | quantity | simulated | band | result | source |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        if r["quantity"] == "run":   # the preset did not run through: no value, no band
            lines.append(f"| {r['preset']} | {QUANTITY_LABELS['run']} | - | - | **FAIL** | "
                         f"{r['source']} |")
            continue
        band = "-" if np.isnan(r["lo"]) else f"{r['lo']:g}-{r['hi']:g} {r['unit']}"
        res = "-" if np.isnan(r["lo"]) else ("pass" if r["pass"] else "**FAIL**")
        lines.append(f"| {r['preset']} | {QUANTITY_LABELS[r['quantity']]} | "
                     f"{_simulated(r)} | {band} | "
                     f"{res} | {r['source']} |")
    notes = dict.fromkeys((r["preset"], r["note"]) for r in rows if r.get("note"))
    if notes:
        lines += ["", "Notes:", ""] + [f"- {preset}: {note}" for preset, note in notes]
    lines += ["", "![simulated against bands](validation.png)", ""]
    with atomic_write(out / "validation.md", "w") as fh:
        fh.write("\n".join(lines))
    fig = band_figure(rows, mesh_name)
    try:
        with atomic_write(out / "validation.png") as fh:
            fig.savefig(fh, format="png")
    finally:
        plt.close(fig)
