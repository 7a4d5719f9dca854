"""An orbit camera: orbit, pan and zoom about a target (pure NumPy)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..views import VIEWS, camera_basis

PITCH_LIMIT = 89.0


def view_angles(d, up) -> tuple[float, float]:
    """(yaw, pitch) in degrees of the orbit camera (:meth:`OrbitCamera.direction`) that
    looks from ``d`` with ``up`` at the image's top, a view of :data:`VIEWS`: pitch =
    asin(d_z), within the pitch limit, and yaw = atan2(d_x, -d_y); seen from straight
    above or below, the yaw that turns the image's top to ``up`` instead (the image's
    up is then about (-sin yaw, cos yaw, 0) from above, its opposite from below)."""
    d = np.asarray(d, float) / np.linalg.norm(d)
    pitch = float(np.clip(math.degrees(math.asin(d[2])), -PITCH_LIMIT, PITCH_LIMIT))
    if abs(d[2]) < 0.99:
        yaw = math.degrees(math.atan2(d[0], -d[1]))
    else:
        sign = 1.0 if d[2] > 0 else -1.0
        yaw = math.degrees(math.atan2(-sign * up[0] + 0.0, sign * up[1]))   # no -0.0
    return round(yaw, 1), round(pitch, 1)


#: preset views: (yaw, pitch) in degrees of the renderer's :data:`VIEWS`; yaw 0 looks
#: from anterior (-Y) towards +Y, yaw 90 from the patient's left (+X)
VIEW_ANGLES = {name: view_angles(*VIEWS[name]) for name in VIEWS}


@dataclass
class OrbitCamera:
    """Camera on a sphere about ``target``: yaw about +Z, pitch above the XY plane."""

    target: np.ndarray = field(default_factory=lambda: np.zeros(3))
    distance: float = 3.5
    yaw: float = 36.0
    pitch: float = 27.0

    def direction(self) -> np.ndarray:
        """Unit vector from the target towards the camera."""
        y, p = math.radians(self.yaw), math.radians(self.pitch)
        return np.array([math.cos(p) * math.sin(y), -math.cos(p) * math.cos(y), math.sin(p)])

    def basis(self):
        """(d, right, up) unit vectors of the camera (:func:`~taichi_diaphragm.views.camera_basis`)."""
        return camera_basis(self.direction())

    def pose(self):
        """(position, target, up) for the renderer."""
        d, _, up = self.basis()
        return self.target + self.distance * d, self.target.copy(), up

    def orbit(self, dx: float, dy: float, degrees_per_unit: float = 180.0) -> None:
        """Drag by (dx, dy) in window units (0..1) turns the camera about the target."""
        self.yaw = (self.yaw - dx * degrees_per_unit + 180.0) % 360.0 - 180.0
        self.pitch = float(np.clip(self.pitch - dy * degrees_per_unit, -PITCH_LIMIT, PITCH_LIMIT))

    def pan(self, dx: float, dy: float) -> None:
        """Drag moves the target in the view plane, by the visible extent at the target."""
        _, right, up = self.basis()
        scale = self.distance * 0.8
        self.target = self.target - right * dx * scale - up * dy * scale

    def zoom(self, amount: float) -> None:
        """Positive zooms in; the distance scales by exp(-amount)."""
        self.distance = float(np.clip(self.distance * math.exp(-amount), 0.2, 50.0))

    def reset(self, view: str, distance: float = 3.5) -> None:
        self.yaw, self.pitch = VIEW_ANGLES[view]
        self.target = np.zeros(3)
        self.distance = distance

    def fit(self, points: np.ndarray, rect, aspect: float, fov_deg: float) -> None:
        """Target and distance, for the present yaw and pitch, that put every one of
        ``points`` into ``rect`` = (x0, y0, x1, y1), fractions of the window from its
        top-left corner (the room the panels leave), as large as it can be.

        A point q (from the points' box centre c) of depth D = dist - z, z = q.d, seen
        by a pinhole camera at c + s + dist d (s = s_r right + s_u up) looking at
        c + s, lies at X = (x - s_r) / (t_x D), x = q.right, t_x = tan(fov / 2) aspect,
        in the image's coordinates (-1 to 1; Y likewise, y = q.up, t_y = tan(fov / 2)).
        X0 <= X <= X1 for every point iff max(x + X1 t_x z) - X1 t_x dist <= s_r <=
        min(x + X0 t_x z) - X0 t_x dist, which has room from
        dist = (max(x + X1 t_x z) - min(x + X0 t_x z)) / ((X1 - X0) t_x); the larger of
        that in x and y (and a depth in front of every point) is the distance, and the
        shift is the middle of its interval."""
        d, right, up = self.basis()
        c = 0.5 * (points.min(axis=0) + points.max(axis=0))
        q = np.asarray(points, np.float64) - c
        x, y, z = q @ right, q @ up, q @ d
        ty = math.tan(math.radians(fov_deg) / 2.0)
        x0, y0, x1, y1 = rect
        axes = ((x, ty * aspect, 2.0 * x0 - 1.0, 2.0 * x1 - 1.0),
                (y, ty, 1.0 - 2.0 * y1, 1.0 - 2.0 * y0))   # Y up, the rect's y down

        def bounds(u, t, lo, hi, dist):
            return (float((u + hi * t * z).max()) - hi * t * dist,
                    float((u + lo * t * z).min()) - lo * t * dist)

        dist = max([float(z.max()) + 1e-3] + [
            (float((u + hi * t * z).max()) - float((u + lo * t * z).min())) / ((hi - lo) * t)
            for u, t, lo, hi in axes])
        s_r, s_u = (0.5 * sum(bounds(u, t, lo, hi, dist)) for u, t, lo, hi in axes)
        self.target = c + s_r * right + s_u * up
        self.distance = dist
