"""Per-frame measurements of a simulated diaphragm (NumPy, from positions in mm)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import regions as R
from .drivers import CMH2O_PA
from .model import TOP, Model

APEX_PATCH_MM = 15.0  #: dome apex displacement is the mean over top vertices this close
#: the right zone of apposition, where ultrasound measures the diaphragm's thickness
#: (at the midaxillary line, where the costal margin is most lateral): the muscle
#: columns of the through-thickness element whose bottom vertex lies within ZOA_MM of
#: the most lateral right costal attachment vertex, a probe's patch (9-49 columns, 50 mm
#: front to back, on the procedural meshes of 2k-15k vertices; 40 on BodyParts3D's 6k)
ZOA_MM = 30.0


REGIONAL = tuple(f"{ap}_{side}" for ap in ("anterior", "middle", "posterior")
                 for side in ("right", "left"))


@dataclass(frozen=True)
class Probes:
    """Where the measurements look, fixed from the rest shape.

    - ``right`` / ``left``: top-sheet free vertices within APEX_PATCH_MM of each dome's
      highest point (patient right is -X);
    - ``top_faces``: faces of the top (thoracic) sheet, for the displaced volume;
    - ``costal`` / ``margin``: costal attachment vertices, and costal + sternal ones, for
      the lateral and antero-posterior diameters of the costal margin;
    - ``regional``: free top-sheet vertices by antero-posterior third (of the Y extent)
      and side, for regional displacement;
    - ``zoa``: the right zone of apposition's columns (rows of ``model.columns``, see
      :func:`zone_of_apposition`); empty without the through-thickness links, or
      without a right costal attachment.
    """

    right: np.ndarray
    left: np.ndarray
    top_faces: np.ndarray
    costal: np.ndarray
    margin: np.ndarray
    regional: dict
    zoa: np.ndarray

    @classmethod
    def from_model(cls, model: Model) -> "Probes":
        x = model.rest_positions
        free_top = (model.sheet == TOP) & model.free
        cx = np.median(x[:, 0])
        apex = []
        for side in (x[:, 0] < cx, x[:, 0] >= cx):
            cand = np.flatnonzero(free_top & side)
            if not len(cand):
                apex.append(cand)
                continue
            top = cand[np.argmax(x[cand, 2])]
            apex.append(cand[np.linalg.norm(x[cand] - x[top], axis=1) <= APEX_PATCH_MM])
        faces = model.faces
        top_faces = faces[np.all(model.sheet[faces] == TOP, axis=1)] if len(faces) else faces
        costal = np.flatnonzero(np.isin(model.region, R.COSTAL_IDS))
        margin = np.flatnonzero(np.isin(model.region, (*R.COSTAL_IDS, R.STERNAL)))
        regional = {}
        if free_top.any():
            y = x[free_top, 1]
            t1, t2 = np.quantile(y, [1 / 3, 2 / 3]) if len(y) > 2 else (y.min(), y.max())
            idx = np.flatnonzero(free_top)
            yi = x[idx, 1]
            third = {"anterior": yi < t1, "middle": (yi >= t1) & (yi < t2), "posterior": yi >= t2}
            for name in REGIONAL:
                ap, side = name.split("_")
                sel = third[ap] & ((x[idx, 0] < cx) if side == "right" else (x[idx, 0] >= cx))
                regional[name] = idx[sel]
        return cls(right=apex[0], left=apex[1], top_faces=top_faces, costal=costal,
                   margin=margin, regional=regional, zoa=zone_of_apposition(model))


def zone_of_apposition(model: Model) -> np.ndarray:
    """The columns (indices into ``model.columns``) of the right zone of apposition at
    the midaxillary line: muscle, their bottom vertex free and within ZOA_MM of the most
    lateral right costal attachment vertex (the patient's right is -X)."""
    cols = model.columns
    if not len(cols):
        return np.zeros(0, np.int64)
    x = model.rest_positions
    costal = np.flatnonzero(np.isin(model.region, [R.costal_region("R", rib)
                                                   for rib in R.COSTAL_RIBS]))
    if not len(costal):
        return np.zeros(0, np.int64)
    lateral = x[costal[np.argmin(x[costal, 0])]]
    near = np.linalg.norm(x[cols[:, 0]] - lateral, axis=1) < ZOA_MM
    sel = (model.column_tissue == R.TISSUE_MUSCLE) & model.free[cols[:, 0]] & near
    return np.flatnonzero(sel)


def column_heights(x: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """(C,) the wall's thickness at each column (mm): the distance from its bottom
    vertex b to the plane of its top triangle (t1, t2, t3),
    h = |(b - t1) . n|, n = (t2 - t1) x (t3 - t1) / |(t2 - t1) x (t3 - t1)|."""
    b, t1, t2, t3 = (x[columns[:, k]] for k in range(4))
    n = np.cross(t2 - t1, t3 - t1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return np.abs(np.einsum("ij,ij->i", b - t1, n))


def displaced_volume_ml(rest: np.ndarray, x: np.ndarray, top_faces: np.ndarray) -> float:
    """Signed volume swept by the top (thoracic) sheet from rest to ``x``, in mL.

    Each top triangle (a, b, c) -> (a', b', c') sweeps a prism, split into the
    tetrahedra (a, b, c, a'), (b, c, a', b'), (c, a', b', c'); their signed volumes
    (1/6 of the triple products) are summed. Positive means the sheet moved against its
    cranial normal, into the abdomen: volume added to the thorax (1 mL = 1000 mm^3).
    """
    if not len(top_faces):
        return 0.0
    a, b, c = (rest[top_faces[:, k]] for k in range(3))
    a2, b2, c2 = (x[top_faces[:, k]] for k in range(3))

    def tet(p, q, r, s):
        return np.einsum("ij,ij->i", q - p, np.cross(r - p, s - p)) / 6.0

    v = tet(a, b, c, a2) + tet(b, c, a2, b2) + tet(c, a2, b2, c2)
    return float(-v.sum() / 1000.0)


def dome_dz(model: Model, probes: Probes, x: np.ndarray) -> tuple[float, float]:
    """Cranio-caudal displacement (mm) of the right and left apex patches only: the
    cheap part of :func:`measure`, for a live chart."""
    dz = x[:, 2] - model.rest_positions[:, 2]
    return (float(dz[probes.right].mean()) if len(probes.right) else 0.0,
            float(dz[probes.left].mean()) if len(probes.left) else 0.0)


#: the series of the lung model (``ventilation.mode`` other than ``none``): a run
#: without it has none of them, rather than a column of zeros that reads as measured
LUNG_METRICS = ("airway_pressure_cmH2O", "muscle_pressure_cmH2O", "lung_volume_mL",
                "flow_L_per_s")
#: the columns of a run's ``lung.csv``, the lung model's state at every step
#: (:meth:`~taichi_diaphragm.sim.Simulation.take_lung_trace`): as the frames' columns of
#: the same names, without the frames' spacing, so the waveforms keep their peaks
LUNG_TRACE_COLUMNS = ("step", "time_s", "phase", "airway_pressure_cmH2O",
                      "muscle_pressure_cmH2O", "flow_L_per_s", "lung_volume_mL")
#: the lung model's figures of the last complete breath, taken every step by
#: :class:`~taichi_diaphragm.sim.BreathRecord` rather than over the saved frames (which
#: miss the peaks between them): its lung volume's max (the end-inspiratory volume) and
#: min, its peak airway and muscle pressures, the integral of P_mus dt over its
#: inspiratory time,
#: and the lung volume and flow of its last step (end-expiration). Each row holds those
#: of the breath that ended last (the rest state's before the first does), so breath k
#: is read from the first row at or after its end; the lung volume is above the
#: end-expiratory volume at PEEP, as ``lung_volume_mL``
LUNG_BREATH_METRICS = ("last_breath_lung_volume_max_mL", "last_breath_lung_volume_min_mL",
                       "last_breath_airway_pressure_max_cmH2O",
                       "last_breath_muscle_pressure_max_cmH2O",
                       "last_breath_inspiratory_pmus_time_cmH2O_s",
                       "end_expiratory_lung_volume_mL", "end_expiratory_flow_L_per_s")
#: those of :data:`LUNG_BREATH_METRICS` that runs written before them lack: a report of
#: such a run takes the others every step and these from its frames
LATER_LUNG_BREATH_METRICS = ("last_breath_muscle_pressure_max_cmH2O",)


def metric_names(lung: bool = True, zoa: bool = True) -> list[str]:
    """The columns of ``metrics.csv``, in order: those of :meth:`Simulation.metrics`;
    without the lung model (``lung`` False) the :data:`LUNG_METRICS` and
    :data:`LUNG_BREATH_METRICS` are left out, and without a zone of apposition
    (``zoa`` False: :attr:`Probes.zoa` empty) its thickness."""
    names = ["step", "time_s", "phase", "drive", "load_active_cmH2O", "load_passive_cmH2O",
             *(LUNG_METRICS + LUNG_BREATH_METRICS if lung else ()),
             "abdominal_pressure_cmH2O",
             "dome_right_dz_mm", "dome_left_dz_mm"]
    names += [f"disp_{n}_mm" for n in R.REGION_NAMES]
    names += [f"max_strain_{t}" for t in R.TISSUE_NAMES]
    names += [f"mean_strain_{t}" for t in R.TISSUE_NAMES]
    names += ["displaced_volume_mL", "costal_lateral_diameter_change_mm",
              "costal_ap_diameter_change_mm", *(("zoa_thickness_mm",) if zoa else ())]
    names += [f"regional_{r}_dz_mm" for r in REGIONAL]
    names += ["constraint_residual", "kinetic_energy_J"]
    return names


def measure(model: Model, probes: Probes, x: np.ndarray, v: np.ndarray,
            mass: np.ndarray) -> dict:
    """Displacements (mm), strains, the CDM residual and kinetic energy at positions ``x``.

    - dome_*_dz_mm: cranio-caudal (Z) displacement of the apex patch, negative = caudal;
    - disp_<region>_mm: mean displacement magnitude of the region's vertices;
    - max_strain_<tissue>, mean_strain_<tissue>: max and mean |L - L0| / L0 over that
      tissue's edges;
    - displaced_volume_mL: see :func:`displaced_volume_ml`;
    - costal_*_diameter_change_mm: change of the costal margin's lateral (X) and
      antero-posterior (Y, costal and sternal attachments) extent from rest;
    - zoa_thickness_mm: the mean :func:`column_heights` of the right zone of
      apposition (:attr:`Probes.zoa`; left out where it has no column), the wall
      thickness that ultrasound measures there (the mesh's sheet spacing, not
      ``tissues.muscle.thickness``);
    - regional_<third>_<side>_dz_mm: mean cranio-caudal displacement of the free top
      vertices in that antero-posterior third and side;
    - constraint_residual: RMS strain over the edges the CDM acts on (a free end);
    - kinetic_energy_J: sum 1/2 m v^2 (v in mm/s, hence the 1e-6).
    """
    rest = model.rest_positions
    right, left = dome_dz(model, probes, x)
    out = {"dome_right_dz_mm": right, "dome_left_dz_mm": left}
    disp = np.linalg.norm(x - rest, axis=1)
    counts = np.bincount(model.region, minlength=R.N_REGIONS)
    sums = np.bincount(model.region, weights=disp, minlength=R.N_REGIONS)
    for rid, name in enumerate(R.REGION_NAMES):
        out[f"disp_{name}_mm"] = float(sums[rid] / counts[rid]) if counts[rid] else 0.0
    e = model.edges
    length = np.linalg.norm(x[e[:, 0]] - x[e[:, 1]], axis=1)
    strain = (length - model.rest_length) / model.rest_length
    tissue = [model.edge_tissue == t for t in range(len(R.TISSUE_NAMES))]
    for stat, of in (("max", np.max), ("mean", np.mean)):  # metric_names' order
        for name, sel in zip(R.TISSUE_NAMES, tissue):
            out[f"{stat}_strain_{name}"] = float(of(np.abs(strain[sel]))) if sel.any() else 0.0
    out["displaced_volume_mL"] = displaced_volume_ml(rest, x, probes.top_faces)
    for key, idx, axis in (("costal_lateral_diameter_change_mm", probes.costal, 0),
                           ("costal_ap_diameter_change_mm", probes.margin, 1)):
        if len(idx) > 1:
            out[key] = float(np.ptp(x[idx, axis]) - np.ptp(rest[idx, axis]))
        else:
            out[key] = 0.0
    if len(probes.zoa):
        out["zoa_thickness_mm"] = float(column_heights(x, model.columns[probes.zoa]).mean())
    dz = x[:, 2] - rest[:, 2]
    for name in REGIONAL:
        idx = probes.regional.get(name, np.zeros(0, int))
        out[f"regional_{name}_dz_mm"] = float(dz[idx].mean()) if len(idx) else 0.0
    free = model.free[e[:, 0]] | model.free[e[:, 1]]
    out["constraint_residual"] = float(np.sqrt(np.mean(strain[free] ** 2))) if free.any() else 0.0
    out["kinetic_energy_J"] = float(0.5 * np.sum(mass * np.sum(v * v, axis=1)) * 1e-6)
    return out


def abdominal_pressure(model: Model, x: np.ndarray, params) -> np.ndarray:
    """(N,) pressure of the abdomen (Pa) under the loaded area, 0 elsewhere: the
    normal part of the solver's elastic foundation (``abdominal_reaction`` in
    :mod:`taichi_diaphragm.solver`) over the vertex area,

    P = k (1 + |d|^2 / d0^2) d . n,  d = x - x_rest (mm), n the rest normal towards the
    abdomen, k = ``abdomen.support_stiffness`` (Pa/mm), d0 = ``abdomen.support_stiffening``
    (mm, 0: linear).
    """
    ab = params.abdomen
    d = x - model.rest_positions
    d_n = np.sum(d * model.support_normal, axis=1)
    p = ab.support_stiffness * (1.0 + ab.stiffening_coefficient * np.sum(d * d, axis=1)) * d_n
    return np.where(model.support_area_m2 > 0, p, 0.0)


def mean_abdominal_pressure_cmh2o(model: Model, x: np.ndarray, params) -> float:
    """Area-weighted mean of :func:`abdominal_pressure` over the loaded area, cmH2O."""
    area = model.support_area_m2
    if area.sum() <= 0:
        return 0.0
    return float(np.sum(abdominal_pressure(model, x, params) * area) / area.sum() / CMH2O_PA)


def excursion(series: np.ndarray) -> float:
    """Peak-to-trough range of a displacement series (mm)."""
    series = np.asarray(series, float)
    return float(series.max() - series.min()) if len(series) else 0.0
