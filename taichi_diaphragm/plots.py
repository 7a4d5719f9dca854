"""Plots of a run's time series (matplotlib, headless)."""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from .atomic import atomic_write


def pyplot():
    """``matplotlib.pyplot`` on the Agg back end (files, no window)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def names_as_text(plot):
    """``plot`` (a function that makes figures) with matplotlib's mathtext off while it
    runs, and only then: a preset's or a run folder's name in a title is text, so
    ``$\\foo$`` in it is drawn as written instead of failing the plot, and with it the
    end of a run (status.yaml was left 'running' and dome.png unwritten). No plot here
    uses mathtext; a caller's own figures keep it."""
    @functools.wraps(plot)
    def plain(*args, **kwargs):
        import matplotlib

        with matplotlib.rc_context({"text.parse_math": False}):
            return plot(*args, **kwargs)
    return plain


def save_figure(fig, path, **savefig_options) -> Path:
    """Write ``fig`` to ``path`` as a PNG, whole or not at all (:func:`atomic_write`),
    and close it however the write ends; ``savefig_options`` go to ``fig.savefig``."""
    plt = pyplot()

    path = Path(path)
    try:
        with atomic_write(path) as fh:
            fig.savefig(fh, format="png", **savefig_options)
    finally:
        plt.close(fig)
    return path


def drive_label(metric_keys) -> str:
    """What the ``drive`` column is, for a run with the metrics ``metric_keys``: the
    breathing drive d (0-1) of the breath force, or under the lung model (which adds
    ``lung_volume_mL``) the factor the ribs and the sternum follow, the lung volume over
    :data:`~taichi_diaphragm.drivers.RIB_REFERENCE_VOLUME_L`, clipped to 0-3."""
    from .drivers import RIB_REFERENCE_VOLUME_L

    if "lung_volume_mL" not in metric_keys:
        return "breathing drive (0-1)"
    return f"rib and sternum drive:\nlung volume / {RIB_REFERENCE_VOLUME_L:g} L (0-3)"


@names_as_text
def plot_dome_series(rows: list[dict], path: Path, title: str = "") -> Path:
    """Dome apex displacement (right, left) and the drive (:func:`drive_label`) against
    time."""
    plt = pyplot()

    t = np.array([r["time_s"] for r in rows])
    fig, ax = plt.subplots(figsize=(8, 4.2), dpi=110)
    ax.plot(t, [r["dome_right_dz_mm"] for r in rows], label="right dome", color="#c0392b")
    ax.plot(t, [r["dome_left_dz_mm"] for r in rows], label="left dome", color="#2471a3")
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("cranio-caudal apex displacement (mm)")
    ax2 = ax.twinx()
    label = drive_label(rows[0])
    shade = ax2.fill_between(t, [r["drive"] for r in rows], color="0.85", alpha=0.6,
                             label=label.replace("\n", " "))
    ax2.set_ylim(0, 3)
    ax2.set_yticks([0, 1] if "lung_volume_mL" not in rows[0] else [0, 1, 2, 3])
    ax2.set_ylabel(label)
    ax.set_zorder(ax2.get_zorder() + 1)
    ax.patch.set_visible(False)
    lines, _ = ax.get_legend_handles_labels()
    # under the axes, where no curve runs (inside, it covered a breath's trough)
    ax.legend([*lines, shade], [h.get_label() for h in (*lines, shade)], loc="upper center",
              bbox_to_anchor=(0.5, -0.14), ncol=3, fontsize=8, frameon=False)
    ax.set_title(title or "Dome displacement (negative = caudal)")
    fig.tight_layout()
    return save_figure(fig, path, bbox_inches="tight")


@names_as_text
def plot_ventilator(m: dict[str, np.ndarray], sel: np.ndarray, ventilator: bool,
                    peep: float | None, title: str, path: Path,
                    span: tuple[float, float] | None = None,
                    trace: dict[str, np.ndarray] | None = None) -> Path:
    """A ventilator screen of a lung-model run (the series ``m`` of ``metrics.csv``):
    airway and muscle pressure, flow and lung volume against time, the frames ``sel``
    (the breath summarised) shaded; and that breath's loops: volume against the muscle
    pressure (left out for a passive patient) and, where a ``ventilator`` sets it, the
    airway pressure; flow against volume; and the volume the diaphragm
    displaced against the lung volume, whose slope is the diaphragm's share of it.
    ``peep``: the level drawn dashed on the pressure panel (PEEP or CPAP), or None.
    ``span``: the breath's start and end (s), shaded; the frames' first and last time
    where None (a run shorter than a breath). ``trace``: the run's ``lung.csv``, the
    lung's state at every step, which the waveforms and the first two loops then
    follow, peaks and all (frames 0.095 s apart cut the peak of an expiratory flow of
    RC 0.25 s by up to a quarter); the diaphragm's loop needs the frames' displaced
    volume either way."""
    plt = pyplot()

    shaded = span if span is not None else (m["time_s"][sel][0], m["time_s"][sel][-1])
    lung = m if trace is None else trace
    t, paw, pmus = lung["time_s"], lung["airway_pressure_cmH2O"], lung["muscle_pressure_cmH2O"]
    flow, vol = lung["flow_L_per_s"], lung["lung_volume_mL"]
    # the breath's samples: the frames ``sel``, or the steps within its span
    in_breath = sel if trace is None else (t >= shaded[0] - 1e-9) & (t <= shaded[1] + 1e-9)
    fig = plt.figure(figsize=(13, 8.5), dpi=100)
    grid = fig.add_gridspec(3, 2, width_ratios=[2.3, 1], hspace=0.5, wspace=0.3)
    ax_p, ax_q, ax_v = (fig.add_subplot(grid[k, 0]) for k in range(3))
    ax_q.sharex(ax_p)
    ax_v.sharex(ax_p)
    ax_p.plot(t, paw, color="#b7950b", label="airway pressure")
    ax_p.plot(t, pmus, color="#117a65", label="muscle pressure (patient)")
    if peep is not None:
        ax_p.axhline(peep, color="#b7950b", ls="--", lw=0.8, label=f"PEEP {peep:g}")
    ax_p.set_ylabel("pressure (cmH2O)")
    ax_q.plot(t, flow, color="#7d3c98", label="flow")
    ax_q.set_ylabel("flow (L/s,\n+ = into the lung)")
    ax_v.plot(t, vol, color="#1f618d", label="lung volume")
    ax_v.set_ylabel("volume above the\nend-expiratory\nvolume at PEEP (mL)")
    ax_v.set_xlabel("time (s)" + ("" if trace is None else ", every step"))
    for ax in (ax_p, ax_q, ax_v):
        ax.axhline(0.0, color="0.7", lw=0.7)
        ax.grid(alpha=0.3)
        ax.axvspan(*shaded, color="0.93", zorder=0)
        ax.margins(y=0.1)   # a level held at the top (CPAP) clear of the frame
        # above the panel, where no trace runs (inside, it covered CPAP's line)
        ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=3, fontsize=8,
                  frameon=False, borderaxespad=0.2)

    ax_pv, ax_fv, ax_dv = (fig.add_subplot(grid[k, 1]) for k in range(3))
    loop = np.r_[np.flatnonzero(in_breath), np.flatnonzero(in_breath)[0]]  # closed
    if pmus[in_breath].max() > 0.0:   # a passive patient's loop is a line at 0
        ax_pv.plot(pmus[loop], vol[loop], color="#117a65", label="muscle pressure")
    if ventilator:
        ax_pv.plot(paw[loop], vol[loop], color="#b7950b", label="airway pressure")
    ax_pv.set_xlabel("pressure (cmH2O)")
    ax_pv.set_ylabel("volume (mL)")
    ax_pv.set_title("pressure-volume loop", fontsize=10)
    ax_fv.plot(vol[loop], flow[loop], color="#7d3c98")
    ax_fv.axhline(0.0, color="0.7", lw=0.7)
    ax_fv.set_xlabel("volume (mL)")
    ax_fv.set_ylabel("flow (L/s)")
    ax_fv.set_title("flow-volume loop", fontsize=10)
    frames = np.r_[np.flatnonzero(sel), np.flatnonzero(sel)[0]]
    ax_dv.plot(m["lung_volume_mL"][frames], m["displaced_volume_mL"][frames], color="#a04000")
    ax_dv.set_xlabel("lung volume (mL)")
    ax_dv.set_ylabel("displaced by the\ndiaphragm (mL)")
    ax_dv.set_title("the diaphragm's part (slope: its share)", fontsize=10)
    for ax in (ax_pv, ax_fv, ax_dv):
        ax.grid(alpha=0.3)
    if ax_pv.lines:
        ax_pv.legend(loc="best", fontsize=8)   # where it covers the loops least
    else:   # no effort and no ventilator: apnoea, no breath to draw a loop of
        ax_pv.text(0.5, 0.5, "no pressure drives this breath", ha="center",
                   va="center", transform=ax_pv.transAxes, color="0.4")
    fig.suptitle(title, fontsize=11)
    return save_figure(fig, path, bbox_inches="tight")
