"""`taichi-diaphragm compare RUN_DIR ... --out DIR`: several runs side by side.

For a sweep (``run --set`` in a loop, or presets against each other): ``compare.csv`` and
``compare.md`` give a row a run, with the mesh where the runs differ in it (from their
status.yaml; else the heading names it) and the parameters in which they differ, then the
figures of each run's last complete breath as ``run`` prints them and ``breaths.csv``'s
last row gives them (dome excursion per side, displaced volume, peak strain per tissue,
and with the lung model the tidal volume, the diaphragm's share, the ventilator's
pressures and the patient's effort); ``compare.png`` draws each run's dome displacement over that breath against
its phase, so that runs of other periods line up. Needs matplotlib only.
"""
from __future__ import annotations

import csv
import io
import os
from pathlib import Path

import numpy as np

from .atomic import atomic_write, check_output_dir
from .breaths import last_breath, thickening_fraction, unmeasured
from .config import flat_params
from .plots import names_as_text, pyplot, save_figure
from .report import ReportError, check_one_run, clinical_figures, read_run, run_status
from .text import figure

#: the figures of a run's row, in order: (column, what it is, format); the first five
#: every run has, then the lung model's, then the zone of apposition's (where the mesh
#: has one), which run_figures relies on
FIGURES = (("dome_excursion_right_mm", "right dome excursion (mm)", ".1f"),
           ("dome_excursion_left_mm", "left dome excursion (mm)", ".1f"),
           ("displaced_volume_mL", "displaced volume (mL)", ".0f"),
           ("max_strain_muscle", "largest muscle strain", ".2f"),
           ("max_strain_tendon", "largest tendon strain", ".2f"),
           ("tidal_volume_mL", "tidal volume (mL)", ".0f"),
           ("tidal_volume_mL_per_kg", "VT (mL/kg PBW)", ".1f"),
           ("diaphragm_share", "diaphragm share of VT", ".0%"),
           ("intrinsic_peep_cmH2O", "intrinsic PEEP (cmH2O)", ".1f"),
           ("total_peep_cmH2O", "total PEEP (cmH2O)", ".1f"),
           ("plateau_cmH2O", "plateau (cmH2O)", ".1f"),
           ("driving_pressure_cmH2O", "driving pressure (cmH2O)", ".1f"),
           ("peak_airway_cmH2O", "peak airway (cmH2O)", ".1f"),
           ("peak_muscle_pressure", "peak Pmus (cmH2O)", ".1f"),
           ("muscle_work_J_per_L", "work of breathing (J/L)", ".2f"),
           ("muscle_work_J_per_min", "work of breathing (J/min)", ".1f"),
           ("pressure_time_product_per_min", "PTP of Pmus (cmH2O s/min)", ".0f"),
           ("zoa_thickening_fraction", "thickening fraction, right ZOA", ".1%"))


#: a figure the run cannot give: its breath has too few frames (breaths.unmeasured)
NOT_MEASURED = "n/a"


def run_figures(params, m: dict) -> tuple[int, dict]:
    """(breath, figures): the number of the run's last complete breath (0: shorter than
    one, then the whole run) and the :data:`FIGURES` over its frames that the run has;
    where that breath has too few frames to measure, each of them :data:`NOT_MEASURED`
    and ``unmeasured`` saying why."""
    n, sel = last_breath(m["time_s"], params.breathing.period)
    why = unmeasured(m["step"], n, sel, params.steps_per_breath)
    if why:
        lung = params.ventilation.mode != "none"
        keys = [k for k, _, _ in FIGURES[:5]] + [k for k, _, _ in FIGURES[5:-1] if lung] \
            + (["zoa_thickening_fraction"] if "zoa_thickness_mm" in m else [])
        return n, {**dict.fromkeys(keys, NOT_MEASURED), "unmeasured": why}
    f = {"dome_excursion_right_mm": float(np.ptp(m["dome_right_dz_mm"][sel])),
         "dome_excursion_left_mm": float(np.ptp(m["dome_left_dz_mm"][sel])),
         "displaced_volume_mL": float(np.ptp(m["displaced_volume_mL"][sel])),
         "max_strain_muscle": float(m["max_strain_muscle"][sel].max()),
         "max_strain_tendon": float(m["max_strain_tendon"][sel].max())}
    if "zoa_thickness_mm" in m:   # a breath's: none for a run shorter than one
        f["zoa_thickening_fraction"] = (thickening_fraction(m["zoa_thickness_mm"][sel],
                                                            m["dome_right_dz_mm"][sel])
                                        if n else NOT_MEASURED)
    v = clinical_figures(params, m, sel)   # what report.md gives, with the lung model
    if v is not None:
        f.update({k: v[k] for k, _, _ in FIGURES if k in v})
    return n, f


def mesh_of(status: dict | None) -> str:
    """The mesh a run used, as its status.yaml names it: 'name (N vertices)'."""
    if not status or "mesh" not in status:
        return "unknown (no mesh in status.yaml)"
    return f"{status['mesh']} ({status.get('vertices', '?')} vertices)"


def meshes_of(statuses: list) -> list[str]:
    """:func:`mesh_of` each run, told apart by the fingerprint of its mesh's content
    (status.yaml's ``mesh_fingerprint``) where meshes of one name and size differ in
    it: 'name (N vertices, mesh 1a2b3c4d5e6f)'. A bundle prepared with and without the
    lungs has one name and size but another loaded area. Where a run of that name
    has no fingerprint (written before them), none can be told apart, and none is."""
    names = [mesh_of(s) for s in statuses]
    prints = [(s or {}).get("mesh_fingerprint") for s in statuses]
    told = []
    for name, fp in zip(names, prints):
        others = {q for n, q in zip(names, prints) if n == name}
        told.append(f"{name[:-1]}, mesh {fp})" if len(others) > 1 and None not in others
                    else name)
    return told


@names_as_text
def compare_runs(run_dirs, out: str | os.PathLike) -> Path:
    """Write compare.csv, .md and .png into ``out`` (created; files of an earlier
    comparison there are replaced, each written whole) for the runs ``run_dirs``, two
    or more; returns the path of compare.md. :class:`ReportError` for a run given twice
    or a folder that is not a run or mixes two
    (:func:`~taichi_diaphragm.report.check_one_run`), ``OutputError`` for an ``out``
    that cannot be written, all before anything is written."""
    plt = pyplot()

    runs = [Path(r) for r in run_dirs]
    if len(runs) < 2:
        raise ReportError("compare needs two runs or more")
    seen = {}
    for run in runs:
        first = seen.setdefault(run.resolve(), run)
        if first is not run:
            also = f" (also as {run})" if str(run) != str(first) else ""
            raise ReportError(f"{first} is given twice{also}; give each run once")
    out = check_output_dir(out, "--out")
    if (out / "status.yaml").is_file():
        # a run's own files would be mixed with the comparison's, which its
        # --overwrite keeps
        raise ReportError(f"--out {out} is a run folder (it has status.yaml): give the "
                          "comparison a folder of its own, e.g. --out compare_"
                          f"{'_'.join(r.resolve().name for r in runs[:2])}")
    names = [r.resolve().name for r in runs]
    if len(set(names)) < len(names):
        names = [str(r) for r in runs]  # folders of one name in other places
    loaded = [read_run(r) for r in runs]
    for run, (_, m, _) in zip(runs, loaded):
        check_one_run(run, m)   # as report does: not two runs mixed in one folder
    flat = [flat_params(p) for p, _, _ in loaded]
    varied = [k for k in flat[0] if k != "description"
              and any(f.get(k) != flat[0][k] for f in flat[1:])]
    meshes = meshes_of([status for _, _, status in loaded])
    # the mesh is a column where it differs (not a parameter: params.yaml lacks it)
    by_mesh = ["mesh"] if len(set(meshes)) > 1 else []
    rows, shown, unmeasured_rows, short_rows = [], set(), {}, []
    for name, (params, m, status), f, mesh in zip(names, loaded, flat, meshes):
        breath, figures = run_figures(params, m)
        shown |= set(figures)
        unmeasured_rows[name] = figures.pop("unmeasured", None)
        if not unmeasured_rows[name] and figures.get("zoa_thickening_fraction") == NOT_MEASURED:
            short_rows.append(name)
        rows.append({"run": name, **dict.fromkeys(by_mesh, mesh), **{k: f[k] for k in varied},
                     "breath": breath, **figures, "status": run_status(status)})
    columns = [c for c, _, _ in FIGURES if c in shown]
    out.mkdir(parents=True, exist_ok=True)

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=["run", *by_mesh, *varied, "breath", *columns, "status"],
                       restval="")
    w.writeheader()
    w.writerows(rows)
    with atomic_write(out / "compare.csv", "w", newline="") as fh:
        fh.write(buf.getvalue())

    labels = dict((c, label) for c, label, _ in FIGURES)
    formats = dict((c, fmt) for c, _, fmt in FIGURES)
    head = ["run", *by_mesh, *varied, "breath", *(labels[c] for c in columns)]
    differ = ["the mesh" if k == "mesh" else f"`{k}`" for k in [*by_mesh, *varied]]
    lines = ["# Comparison of runs", "",
             "Each run's last complete breath (breath 0: the run is shorter than one, and "
             "its figures are over the whole run)"
             + (f"; the runs differ in {', '.join(differ)}."
                if differ else "; the runs have the same parameters.")
             + ("" if by_mesh else f" All on the mesh {meshes[0]}."), "",
             "| " + " | ".join(head) + " |", "| --- " * len(head) + "|"]
    for r in rows:
        cells = [r["run"], *(str(r[k]) for k in [*by_mesh, *varied]), str(r["breath"]),
                 *(figure(r[c], formats[c]) if c in r and r[c] != NOT_MEASURED
                   else r.get(c, "-") for c in columns)]
        lines.append("| " + " | ".join(cells) + " |")
    incomplete = [r for r in rows if not r["status"].startswith("complete")]
    if incomplete:
        lines += ["", "Runs that did not complete: "
                  + "; ".join(f"{r['run']} ({r['status']})" for r in incomplete) + "."]
    lines += [f"\n{NOT_MEASURED} for {run}: {why}." for run, why in unmeasured_rows.items()
              if why]
    lines += [f"\n{NOT_MEASURED} for {run}'s thickening fraction: the run is shorter than a "
              "breath, and the fraction is a breath's (end-inspiration against "
              "end-expiration)." for run in short_rows]
    lines += ["", "![dome displacement over the breath compared](compare.png)", ""]
    with atomic_write(out / "compare.md", "w") as fh:
        fh.write("\n".join(lines))

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2), dpi=100, sharey=True)
    for name, (params, m, _), r in zip(names, loaded, rows):
        if unmeasured_rows[name]:
            continue   # no breath to draw
        period = params.breathing.period
        n, sel = last_breath(m["time_s"], period)
        phase = (m["time_s"][sel] - ((n - 1) * period if n else 0.0)) / period
        # a sweep's one or two parameters in the legend; more are in the table
        label = name + ("".join(f", {k.rsplit('.', 1)[-1]} {r[k]}" for k in varied)
                        if len(varied) <= 2 else "")
        for a, key in zip(ax, ("dome_right_dz_mm", "dome_left_dz_mm")):
            a.plot(phase, m[key][sel], label=label)
    for a, side in zip(ax, ("right", "left")):
        a.set_title(f"{side} dome apex", fontsize=10)
        a.set_xlabel("phase of the breath (0-1)")
        a.axhline(0, color="0.7", lw=0.7)
        a.grid(alpha=0.3)
    ax[0].set_ylabel("cranio-caudal displacement\n(mm, negative = caudal)")
    handles, labels = ax[0].get_legend_handles_labels()
    rows_of_legend = -(-len(labels) // 3)
    fig.legend(handles, labels, loc="lower center", ncol=max(1, min(3, len(labels))), fontsize=8,
               frameon=False)
    fig.suptitle("Dome displacement over each run's last complete breath")
    fig.tight_layout(rect=(0.0, 0.05 + 0.05 * rows_of_legend, 1.0, 1.0))
    save_figure(fig, out / "compare.png")
    return out / "compare.md"
