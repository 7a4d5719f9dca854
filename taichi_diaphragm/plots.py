"""Plots of a run's time series (matplotlib, headless)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import atomic_write


def plot_dome_series(rows: list[dict], path: Path, title: str = "") -> Path:
    """Dome apex displacement (right, left) and the breathing drive against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([r["time_s"] for r in rows])
    fig, ax = plt.subplots(figsize=(8, 4.2), dpi=110)
    ax.plot(t, [r["dome_right_dz_mm"] for r in rows], label="right dome", color="#c0392b")
    ax.plot(t, [r["dome_left_dz_mm"] for r in rows], label="left dome", color="#2471a3")
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("cranio-caudal apex displacement (mm)")
    ax2 = ax.twinx()
    shade = ax2.fill_between(t, [r["drive"] for r in rows], color="0.85", alpha=0.6,
                             label="breathing drive (0-1)")
    ax2.set_ylim(0, 3)
    ax2.set_yticks([0, 1])
    ax2.set_ylabel("breathing drive (0-1)")
    ax.set_zorder(ax2.get_zorder() + 1)
    ax.patch.set_visible(False)
    lines, _ = ax.get_legend_handles_labels()
    ax.legend([*lines, shade], [h.get_label() for h in (*lines, shade)], loc="lower right")
    ax.set_title(title or "Dome displacement (negative = caudal)")
    fig.tight_layout()
    path = Path(path)
    try:
        with atomic_write(path) as fh:
            fig.savefig(fh, format="png")
    finally:
        plt.close(fig)
    return path
