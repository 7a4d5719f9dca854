"""A strip chart of the dome displacement, drawn as 2-D line segments (pure NumPy)."""
from __future__ import annotations

from collections import deque

import numpy as np


class StripChart:
    """The last ``window_s`` seconds of several series, as segments in a canvas rectangle.

    ``rect`` is (x0, y0, width, height) in canvas units (0..1, y up). :meth:`segments`
    returns, per series, a (2 * (capacity - 1), 2) array of segment end points; unused
    segments collapse onto the rectangle's corner, so the arrays keep a fixed size.
    """

    def __init__(self, n_series: int, capacity: int = 400, window_s: float = 12.0,
                 rect=(0.32, 0.02, 0.48, 0.17)):
        self.n_series, self.capacity, self.window_s = n_series, capacity, window_s
        self.rect = rect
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
        """The range covering the data in the window and at least +-1 mm, padded."""
        _, y = self.window()
        if not len(y):
            return -1.0, 1.0
        lo, hi = min(float(y.min()), -1.0), max(float(y.max()), 1.0)
        pad = 0.08 * (hi - lo)
        return lo - pad, hi + pad

    def scale_text(self) -> str:
        """The chart's scale in words: its bottom and top edges (mm) and its width."""
        lo, hi = self.y_range()
        return f"{lo:+.1f} to {hi:+.1f} mm, last {self.window_s:.0f} s"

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
