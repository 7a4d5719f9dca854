"""An orbit camera: orbit, pan and zoom about a target (pure NumPy)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: preset views: (yaw, pitch) in degrees; yaw 0 looks from anterior (-Y) towards +Y
VIEW_ANGLES = {
    "anterior": (0.0, 0.0),
    "posterior": (180.0, 0.0),
    "left": (90.0, 0.0),     # from the patient's left (+X)
    "right": (-90.0, 0.0),
    "superior": (0.0, 89.0),
    "oblique": (36.0, 27.0),
}
PITCH_LIMIT = 89.0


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
        d = self.direction()
        forward = -d
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        return d, right, up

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
