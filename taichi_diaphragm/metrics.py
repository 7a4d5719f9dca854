"""Per-frame measurements of a simulated diaphragm (NumPy, from positions in mm)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import regions as R
from .model import TOP, Model

APEX_PATCH_MM = 15.0  #: dome apex displacement is the mean over top vertices this close


@dataclass(frozen=True)
class DomeApices:
    """Top-sheet vertex patches around the highest point of each dome at rest."""

    right: np.ndarray
    left: np.ndarray

    @classmethod
    def from_model(cls, model: Model) -> "DomeApices":
        x = model.rest_positions
        free_top = (model.sheet == TOP) & model.free
        cx = np.median(x[:, 0])
        out = []
        for side in (x[:, 0] < cx, x[:, 0] >= cx):  # patient right is -X
            cand = np.flatnonzero(free_top & side)
            if not len(cand):
                out.append(cand)
                continue
            apex = cand[np.argmax(x[cand, 2])]
            d = np.linalg.norm(x[cand] - x[apex], axis=1)
            out.append(cand[d <= APEX_PATCH_MM])
        return cls(right=out[0], left=out[1])


def metric_names() -> list[str]:
    names = ["step", "time_s", "phase", "drive", "dome_right_dz_mm", "dome_left_dz_mm"]
    names += [f"disp_{n}_mm" for n in R.REGION_NAMES]
    names += [f"max_strain_{t}" for t in R.TISSUE_NAMES]
    names += ["constraint_residual", "kinetic_energy_J"]
    return names


def dome_dz(model: Model, apices: DomeApices, x: np.ndarray) -> tuple[float, float]:
    """Cranio-caudal displacement (mm) of the right and left apex patches only: the
    cheap part of :func:`measure`, for a live chart."""
    dz = x[:, 2] - model.rest_positions[:, 2]
    return (float(dz[apices.right].mean()) if len(apices.right) else 0.0,
            float(dz[apices.left].mean()) if len(apices.left) else 0.0)


def measure(model: Model, apices: DomeApices, x: np.ndarray, v: np.ndarray,
            mass: np.ndarray) -> dict:
    """Displacements (mm), strains, the CDM residual and kinetic energy at positions ``x``.

    - dome_*_dz_mm: cranio-caudal (Z) displacement of the apex patch, negative = caudal;
    - disp_<region>_mm: mean displacement magnitude of the region's vertices;
    - max_strain_<tissue>: max |L - L0| / L0 over that tissue's edges;
    - constraint_residual: RMS strain over the edges the CDM acts on (a free end);
    - kinetic_energy_J: sum 1/2 m v^2 (v in mm/s, hence the 1e-6).
    """
    rest = model.rest_positions
    right, left = dome_dz(model, apices, x)
    out = {"dome_right_dz_mm": right, "dome_left_dz_mm": left}
    disp = np.linalg.norm(x - rest, axis=1)
    counts = np.bincount(model.region, minlength=R.N_REGIONS)
    sums = np.bincount(model.region, weights=disp, minlength=R.N_REGIONS)
    for rid, name in enumerate(R.REGION_NAMES):
        out[f"disp_{name}_mm"] = float(sums[rid] / counts[rid]) if counts[rid] else 0.0
    e = model.edges
    length = np.linalg.norm(x[e[:, 0]] - x[e[:, 1]], axis=1)
    strain = (length - model.rest_length) / model.rest_length
    for t, name in enumerate(R.TISSUE_NAMES):
        sel = model.edge_tissue == t
        out[f"max_strain_{name}"] = float(np.abs(strain[sel]).max()) if sel.any() else 0.0
    free = model.free[e[:, 0]] | model.free[e[:, 1]]
    out["constraint_residual"] = float(np.sqrt(np.mean(strain[free] ** 2))) if free.any() else 0.0
    out["kinetic_energy_J"] = float(0.5 * np.sum(mass * np.sum(v * v, axis=1)) * 1e-6)
    return out


def excursion(series: np.ndarray) -> float:
    """Peak-to-trough range of a displacement series (mm)."""
    series = np.asarray(series, float)
    return float(series.max() - series.min()) if len(series) else 0.0
