"""Strip charts of the dome displacement and of the ventilator's scalars, drawn as 2-D
line segments (pure NumPy)."""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


class StripChart:
    """The last ``window_s`` seconds of several series, as segments in a canvas rectangle.

    ``rect`` is (x0, y0, width, height) in canvas units (0..1, y up). :meth:`segments`
    returns, per series, a (2 * (capacity - 1), 2) array of segment end points; unused
    segments collapse onto the rectangle's corner, so the arrays keep a fixed size. The
    scale covers the data in the window and at least -``least`` to +``least``
    (``unit``), and is said in words to ``digits`` decimals (:meth:`scale_text`).
    """

    def __init__(self, n_series: int, capacity: int = 400, window_s: float = 12.0,
                 rect=(0.32, 0.02, 0.48, 0.17), unit: str = "mm", least: float = 1.0,
                 digits: int = 1):
        self.n_series, self.capacity, self.window_s = n_series, capacity, window_s
        self.rect, self.unit, self.least, self.digits = rect, unit, least, digits
        self.t: deque = deque(maxlen=capacity)
        self.y: deque = deque(maxlen=capacity)

    def clear(self) -> None:
        self.t.clear()
        self.y.clear()

    @property
    def spacing_s(self) -> float:
        """The least time between two kept points, the newest aside: the points of a
        whole window fit in ``capacity`` however often they come."""
        return self.window_s / (self.capacity - 2)

    def push(self, t: float, values) -> None:
        values = np.asarray(values, dtype=np.float64).reshape(self.n_series)
        # time went back (a reset, or the rollback after a divergence): the points from
        # t on go, and the trace keeps what came before
        while self.t and t <= self.t[-1]:
            self.t.pop()
            self.y.pop()
        if len(self.t) >= 2 and self.t[-1] - self.t[-2] < self.spacing_s:
            self.t.pop()  # the newest point moves on until it is a spacing past the last
            self.y.pop()
        self.t.append(float(t))
        self.y.append(values)

    def window(self) -> tuple[np.ndarray, np.ndarray]:
        """The times and the (n, n_series) values of the points in the last ``window_s``."""
        t = np.array(self.t)
        y = np.array(self.y).reshape(-1, self.n_series)
        keep = t >= t[-1] - self.window_s if len(t) else np.zeros(0, bool)
        return t[keep], y[keep]

    def y_range(self) -> tuple[float, float]:
        """The range covering the data in the window and at least +-``least``, padded."""
        _, y = self.window()
        lo = min(float(y.min()), -self.least) if len(y) else -self.least
        hi = max(float(y.max()), self.least) if len(y) else self.least
        pad = 0.08 * (hi - lo)
        return lo - pad, hi + pad

    def range_text(self) -> str:
        """The chart's bottom and top edges in words, with the unit."""
        lo, hi = self.y_range()
        return f"{lo:+.{self.digits}f} to {hi:+.{self.digits}f} {self.unit}"

    def scale_text(self) -> str:
        """The chart's scale in words: its bottom and top edges and its width."""
        return f"{self.range_text()}, last {self.window_s:.0f} s"

    def to_canvas(self, t: np.ndarray, y: np.ndarray) -> np.ndarray:
        x0, y0, w, h = self.rect
        t_end = self.t[-1] if self.t else 0.0
        lo, hi = self.y_range()
        u = x0 + w * np.clip((t - (t_end - self.window_s)) / self.window_s, 0.0, 1.0)
        v = y0 + h * np.clip((y - lo) / (hi - lo), 0.0, 1.0)
        return np.stack([u, v], axis=-1)

    def segments(self) -> list[np.ndarray]:
        n = 2 * (self.capacity - 1)
        corner = np.array(self.rect[:2], dtype=np.float32)
        out = []
        t, y = self.window()
        for k in range(self.n_series):
            seg = np.tile(corner, (n, 1))
            if len(t) >= 2:
                pts = self.to_canvas(t, y[:, k]).astype(np.float32)
                pairs = np.stack([pts[:-1], pts[1:]], axis=1).reshape(-1, 2)
                seg[: len(pairs)] = pairs
            out.append(seg)
        return out

    def frame_segments(self) -> np.ndarray:
        """The rectangle's outline and the zero line, as 10 segment end points."""
        x0, y0, w, h = self.rect
        lo, hi = self.y_range()
        z = y0 + h * (0.0 - lo) / (hi - lo)
        c = [(x0, y0), (x0 + w, y0), (x0 + w, y0), (x0 + w, y0 + h), (x0 + w, y0 + h),
             (x0, y0 + h), (x0, y0 + h), (x0, y0), (x0, z), (x0 + w, z)]
        return np.array(c, dtype=np.float32)

    def state(self) -> dict:
        """What the chart shows, for ``gui --dump``: its edges, and the data in it."""
        t, y = self.window()
        lo, hi = self.y_range()
        data = {"min": float(y.min()), "max": float(y.max()),
                "t_first": float(t[0]), "t_last": float(t[-1])} if len(t) else {}
        return {"bottom": lo, "top": hi, "points": len(t), **data}


@dataclass(frozen=True)
class Trace:
    """A ventilator scalar on a chart of its own: the :meth:`Simulation.metrics` key it
    plots, the name the panel gives it, its unit, its scale's least half-range (in the
    unit) and the decimals its scale is said to."""

    key: str
    label: str
    unit: str
    least: float
    digits: int


#: the ventilator screen's traces, top to bottom (``metrics.LUNG_METRICS``' names)
VENTILATOR_TRACES = (Trace("airway_pressure_cmH2O", "Paw", "cmH2O", 1.0, 1),
                     Trace("flow_L_per_s", "flow", "L/s", 0.1, 2),
                     Trace("lung_volume_mL", "volume", "mL", 10.0, 0))


def stacked(rect, n: int, gap: float) -> list[tuple[float, float, float, float]]:
    """``n`` rectangles in ``rect`` (x0, y0, width, height; y up), one above the other,
    top first, ``gap`` apart."""
    x0, y0, w, h = rect
    each = (h - (n - 1) * gap) / n
    return [(x0, y0 + h - (k + 1) * each - k * gap, w, each) for k in range(n)]


def ventilator_charts(rect, window_s: float, gap: float = 0.012) -> list[StripChart]:
    """One one-series :class:`StripChart` per :data:`VENTILATOR_TRACES`, stacked in
    ``rect``, each on its own scale."""
    return [StripChart(1, window_s=window_s, rect=r, unit=tr.unit, least=tr.least,
                       digits=tr.digits)
            for tr, r in zip(VENTILATOR_TRACES, stacked(rect, len(VENTILATOR_TRACES), gap))]
