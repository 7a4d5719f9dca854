"""Simulation parameters as typed dataclasses, loaded from and saved to YAML presets.

Every field carries its unit, its allowed range and its meaning in ``field(metadata=...)``;
:func:`load_preset` rejects unknown keys, wrong types and out-of-range values with the
key's dotted path, the value, and what is allowed. A preset written by :func:`save_preset`
loads back to identical parameters (``dataclasses`` equality).

Units (see README "Units"): positions in millimetres, masses in kilograms, time in
seconds. Then a force in millinewtons and a stiffness in N/m (= mN/mm) are consistent,
and accelerations come out in mm/s^2.
"""
from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import numbers
import os
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .atomic import atomic_write

PRESET_DIR = Path(__file__).resolve().parent.parent / "presets"


class PresetError(ValueError):
    """A preset that cannot be used; the message names the key and what to change."""


def _p(default, lo=None, hi=None, unit="", doc="", choices=None, lo_open=False):
    """A dataclass field with its range, unit and description in the metadata."""
    return field(default=default, metadata=dict(lo=lo, hi=hi, unit=unit, doc=doc,
                                                choices=choices, lo_open=lo_open))


INTEGRATORS = ("verlet", "symplectic_euler", "explicit_euler")
VENTILATION_MODES = ("none", "spontaneous", "volume_control", "pressure_control",
                     "pressure_support", "cpap")
FLOW_WAVEFORMS = ("square", "ramp", "decelerating")
SEXES = ("male", "female")
SPRING_MODELS = ("hooke", "basafa")
CONSTRAINT_SOLVERS = ("cdm", "xpbd")
SWEEPS = ("jacobi", "gauss_seidel")
PRESSURES = ("wall", "faces")
SCHEDULES = ("auto", "serial", "split", "parallel")
WAVEFORMS = ("sine", "physiological")
MODES = ("physiological", "cmv", "assisted")


@dataclass
class TissueParams:
    """Material of one tissue (muscle or central tendon).

    The springs and masses come from the material and the mesh geometry, not from one
    constant per spring, so that refining the mesh keeps the same wall:

    - spring stiffness of edge e (Van Gelder 1998, "Approximate simulation of elastic
      membranes by triangulated spring meshes"): k_e = E t sum_T A_T / L_e^2 over the
      one or two triangles T beside e; for equilateral triangles k = (sqrt 3 / 2) E t,
      whatever the edge length (capped at 4 times that, for slivers:
      ``model.MEMBRANE_GEOMETRY_CAP``). A link between the sheets, a column of cross-section
      A_c (its bottom vertex's area over its links) across the sheet spacing s, gets
      k = E t A_c / s^2 (= E A_c / t, a column of the wall, when t = s);
    - vertex mass: m_i = rho t A_i / 2 (each sheet carries half the wall), plus the
      abdominal added mass.

    With E in kPa and t in mm, E t is in N/m (= mN/mm, the solver's units).
    """

    modulus: float = _p(0.6, 0.0, 1e5, "kPa",
                        "Young's modulus E of the springs (membrane, eq. 24 with k_e above)")
    thickness: float = _p(1.9, 0.1, 20.0, "mm",
                          "wall thickness t: sets the springs (E t) and the mass (rho t)")
    density: float = _p(1060.0, 100.0, 5000.0, "kg/m^3", "tissue density rho")
    relaxations: int = _p(2, 0, 20, "iterations",
                          "distance-constraint relaxations per step on this tissue's edges "
                          "(CDM eqs. 45-46, or XPBD); for the CDM more is stiffer "
                          "(thesis Table 2: 0-20)")
    constraint_modulus: float = _p(60.0, 0.0, 1e6, "kPa", lo_open=True,
                                   doc="solver.constraints 'xpbd' only: the modulus E_c of "
                                       "the compliant distance constraints, whose "
                                       "compliance is alpha_e = 1 / k_e(E_c) (k_e as "
                                       "for the springs); the stiffness they add does "
                                       "not depend on dt or on the relaxation count "
                                       "once the relaxations converge")

    @property
    def membrane_stiffness(self) -> float:
        """E t in N/m (kPa x mm)."""
        return self.modulus * self.thickness

    @property
    def constraint_stiffness(self) -> float:
        """E_c t in N/m (kPa x mm)."""
        return self.constraint_modulus * self.thickness


@dataclass
class SolverParams:
    """Numerics of the MSM -> CDM step."""

    dt: float = _p(0.005, 1e-6, 0.1, "s", "time step", lo_open=True)
    integrator: str = _p("verlet", unit="", choices=INTEGRATORS,
                         doc="position Verlet (eq. 42, with the velocity (x_n - x_{n-1}) "
                             "/ dt rather than eq. 43's central difference), symplectic "
                             "Euler (eq. 41) or explicit Euler (for comparison only)")
    viscosity: float = _p(0.1, 0.0, 1.0, "fraction of critical",
                          "viscous damping gamma_ij (eq. 25) as a fraction of each "
                          "spring's critical damping 2 sqrt(m_ij k_ij) (thesis Table 2: 0-1)")
    spring_damping: float = _p(0.1, 0.0, 1.0, "fraction of critical",
                               "damping along the spring delta_ij (eq. 26), as a fraction "
                               "of critical")
    drag: float = _p(10.0, 0.0, 1e3, "1/s",
                     "damping of absolute velocity by the surrounding viscera, "
                     "F = -drag m v (not in the thesis; 0 turns it off)")
    relaxation_factor: float = _p(1.5, 0.0, 2.0, "",
                                  "over-relaxation omega of the constraint passes: the CDM "
                                  "moves a vertex by omega times the average of its "
                                  "corrections, Jacobi XPBD scales each edge's step by "
                                  "omega / max(deg_i, deg_j), Gauss-Seidel XPBD by omega",
                                  lo_open=True)
    spring_model: str = _p("hooke", choices=SPRING_MODELS,
                           doc="linear Hooke springs (eq. 24) or the Basafa nonlinear "
                               "spring (eq. 32)")
    basafa_k2_ratio: float = _p(50.0, 0.0, 1e4, "", "Basafa k2/k1 (cubic term)")
    basafa_limit_strain: float = _p(0.15, 0.01, 1.0, "", "Basafa strain Lc where the "
                                    "cubic law turns linear")
    max_strain: float = _p(4.0, 0.05, 10.0, "",
                           "runaway detection: stop when any edge strain |L - L0| / L0 "
                           "exceeds this (4 = an edge five times its rest length); edges "
                           "between two attachments do not count")
    sweep: str = _p("jacobi", choices=SWEEPS,
                    doc="order of the constraint relaxations: 'jacobi' (all vertices at "
                        "once from the previous iterate, one kernel launch) or "
                        "'gauss_seidel' (graph-coloured, by vertex for the CDM and by "
                        "edge for XPBD: one parallel loop per colour, each colour reading "
                        "the updates of the ones before; slower per step on 2 CPU "
                        "threads; use relaxation_factor 1)")
    constraints: str = _p("xpbd", choices=CONSTRAINT_SOLVERS,
                          doc="'cdm': the thesis's rigid distance constraints, whose "
                              "stiffness grows with the relaxation count and with 1/dt; "
                              "'xpbd': compliant constraints (Macklin et al. 2016) with "
                              "the stiffness of tissues.*.constraint_modulus")
    through_thickness: bool = _p(True, doc="solve the links between the sheets and a "
                                 "signed volume per link column, which keeps at least "
                                 "0.2 of its rest value (model.COLUMN_VOLUME_FLOOR), in "
                                 "one Gauss-Seidel sweep after each Jacobi pass (serial "
                                 "on the CPU, colour by colour on a GPU), so that the "
                                 "wall does "
                                 "not turn inside out (XPBD with Jacobi sweeps only; "
                                 "otherwise the links are relaxed with the rest). Off, "
                                 "1.7% of the columns of the 6k mesh turned inside out "
                                 "in quiet breathing")
    pressures: str = _p("wall", choices=PRESSURES,
                        doc="where the pleural and abdominal pressures act: 'wall' on the "
                            "wall as a whole, half on each sheet (a thin wall, rigid "
                            "through its thickness); 'faces' the pleural pressure on the "
                            "superior sheet and the abdominal one on the inferior sheet, "
                            "carried through the thickness by the links and a volume "
                            "constraint per link column (needs constraints: xpbd, "
                            "sweep: jacobi, and dt <= 0.0025 s; README 'Pressures on "
                            "the faces')")

    schedule: str = _p("auto", choices=SCHEDULES,
                       doc="how a step's work is laid out on the device (the same "
                           "equations either way): 'serial' loops over the edges on one "
                           "thread, each edge once, with no thread wake-ups (Jacobi sweeps "
                           "only); 'split' runs each half of those loops on a CPU thread "
                           "of its own, the two meeting after each loop (Jacobi sweeps, "
                           "CPU only); 'parallel' gathers per vertex on every thread; "
                           "'auto' takes serial on the CPU backend for meshes of up to "
                           "sim.SERIAL_MAX_VERTICES vertices or on one thread, split "
                           "above, where they were measured faster, and parallel on "
                           "other backends (docs/benchmarks.md)")

    def __post_init__(self):
        if self.schedule in ("serial", "split") and self.sweep != "jacobi":
            raise PresetError(f"solver.schedule: {self.schedule} runs Jacobi sweeps only "
                              f"(got solver.sweep: {self.sweep}); use solver.schedule: auto "
                              "or parallel, or solver.sweep: jacobi")
        if self.pressures == "faces" and (self.constraints, self.sweep,
                                          self.through_thickness) != ("xpbd", "jacobi", True):
            raise PresetError(f"solver.pressures: faces needs solver.constraints: xpbd, "
                              f"solver.sweep: jacobi and solver.through_thickness: true (got "
                              f"{self.constraints}, {self.sweep}, "
                              f"{str(self.through_thickness).lower()}); change those or use "
                              "solver.pressures: wall")


@dataclass
class TissuesParams:
    muscle: TissueParams = field(default_factory=lambda: TissueParams(
        modulus=0.6, relaxations=2, constraint_modulus=60.0))
    tendon: TissueParams = field(default_factory=lambda: TissueParams(
        modulus=0.9, relaxations=5, constraint_modulus=600.0))


@dataclass
class AbdomenParams:
    """What lies under the diaphragm (not in the thesis; both may be set to 0)."""

    added_mass: float = _p(3.0, 0.0, 50.0, "kg",
                           "abdominal contents moved with the diaphragm, shared equally "
                           "by the free vertices (model.Model.masses); it dominates the "
                           "inertia")
    support_stiffness: float = _p(40.0, 0.0, 1e4, "Pa/mm",
                                  "elastic support of the abdominal contents and wall "
                                  "under the domes: each loaded vertex (top, and bottom "
                                  "linked to it) is pulled back to rest with "
                                  "k (A_i / 2) (1 + (d / d0)^2) d, d = x_i - x_i^rest, "
                                  "A_i its area faded in from the attachments (all of it "
                                  "on the bottom sheet with solver.pressures: faces, the "
                                  "top sheet's whole A_i on a one-sheet mesh), d0 "
                                  "abdomen.support_stiffening")
    support_stiffening: float = _p(120.0, 0.0, 1e4, "mm",
                                   "the support stiffens with displacement d as "
                                   "k (1 + (d / d0)^2), d0 this length (0: linear): the "
                                   "abdomen resists a deep descent more than a quiet one")

    @property
    def stiffening_coefficient(self) -> float:
        """1 / d0^2 (1/mm^2) of the support's stiffening k (1 + |d|^2 / d0^2), d0 =
        :attr:`support_stiffening`; 0 when linear (d0 = 0)."""
        d0 = self.support_stiffening
        return 1.0 / (d0 * d0) if d0 > 0 else 0.0


@dataclass
class BreathingParams:
    """The breathing driver: one periodic drive that all components follow in phase."""

    mode: str = _p("physiological", choices=MODES,
                   doc="physiological (active), cmv (passive, ventilator) or assisted "
                       "(a mix set by patient_fraction)")
    patient_fraction: float = _p(0.5, 0.0, 1.0, "",
                                 "assisted mode: share of the work done by the patient "
                                 "(1 = physiological, 0 = CMV)")
    period: float = _p(4.0, 0.2, 60.0, "s", "ventilation period T: one inhale plus exhale")
    waveform: str = _p("physiological", choices=WAVEFORMS,
                       doc="'sine': the thesis's half-sine F sin(pi t/T); 'physiological': "
                           "cosine rise over the inspiratory time, exponential passive "
                           "exhalation")
    ie_ratio: float = _p(2.0, 0.25, 4.0, "E/I",
                         "expiratory to inspiratory time (2.0 means I:E = 1:2); "
                         "physiological waveform only")
    breath_force: float = _p(20.0, 0.0, 600.0, "N",
                             "peak total load on the loaded top-surface area "
                             "(thesis Table 2: 0-600)")
    bucket: float = _p(6.0, 0.0, 20.0, "deg",
                       "peak bucket-handle (beta) rotation, at rib 9; other ribs scaled "
                       "by thesis Table 1")
    pump: float = _p(6.0, 0.0, 20.0, "deg",
                     "peak pump-handle (alpha) rotation, at rib 9; other ribs scaled by "
                     "thesis Table 1")
    cmv_max_rib_angle: float = _p(2.0, 0.0, 20.0, "deg",
                                  "cap on the ventilator's share of rib rotation "
                                  "(thesis 8.2: at most 2 degrees in CMV)")
    sternal_forward: float = _p(3.0, 0.0, 30.0, "mm",
                                "peak anterior translation of the sternal attachment")
    sternal_up: float = _p(1.5, 0.0, 30.0, "mm",
                           "peak cranial translation of the sternal attachment")
    instant_change: bool = _p(True, doc="apply parameter changes at once; if false, at "
                                        "the next period boundary (thesis Table 2)")


@dataclass
class VentilationParams:
    """Clinical drivers through a single-compartment lung (``taichi_diaphragm.lung``).

    With ``mode`` other than ``none``, the breath load comes from the lung model
    instead of ``breathing.breath_force``: the patient's muscle pressure pulls the
    diaphragm caudally, and the ventilator's inflation pushes it through the pleural
    side. The period, waveform and I:E ratio stay those of ``breathing``.
    """

    mode: str = _p("none", choices=VENTILATION_MODES,
                   doc="none (the thesis's force drivers), spontaneous, volume_control, "
                       "pressure_control, pressure_support or cpap")
    compliance: float = _p(0.1, 0.005, 0.5, "L/cmH2O",
                           "respiratory-system compliance C (normal adult about 0.1; sources in "
                           "taichi_diaphragm.lung)")
    resistance: float = _p(2.5, 0.5, 50.0, "cmH2O s/L",
                           "airway resistance R (intubated with normal lungs 1-8)")
    chest_wall_compliance: float = _p(0.2, 0.01, 1.0, "L/cmH2O",
                                      "chest-wall compliance C_cw (normal adult about "
                                      "0.2), above compliance: the pleural side sees C/C_cw "
                                      "of an inflation pressure")
    muscle_pressure: float = _p(0.0, 0.0, 40.0, "cmH2O",
                                "peak patient effort Pmus, following the breathing drive")
    peep: float = _p(0.0, 0.0, 25.0, "cmH2O", "positive end-expiratory pressure")
    tidal_volume_ml_per_kg: float = _p(6.0, 1.0, 15.0, "mL/kg",
                                       "volume control: tidal volume per kg of predicted "
                                       "body weight")
    height: float = _p(175.0, 120.0, 220.0, "cm", "patient height, for the predicted "
                       "body weight (ARDSNet: 50 or 45.5 + 0.91 (height - 152.4) kg)")
    sex: str = _p("male", choices=SEXES, doc="for the predicted body weight")
    flow_waveform: str = _p("square", choices=FLOW_WAVEFORMS,
                            doc="volume control: square, ramp (rising) or decelerating flow")
    inspiratory_pressure: float = _p(15.0, 0.0, 50.0, "cmH2O",
                                     "pressure control: inspiratory pressure above PEEP")
    support_pressure: float = _p(10.0, 0.0, 40.0, "cmH2O",
                                 "pressure support: support above PEEP while the patient "
                                 "breathes in")
    trigger_flow: float = _p(2.0, 0.1, 20.0, "L/min",
                             "pressure support: flow trigger sensitivity, the inspiratory "
                             "flow the patient's own effort must draw (at PEEP, before any "
                             "support) to trigger the support; an effort that never "
                             "reaches it is ineffective (no support that breath)")
    cycle_off_fraction: float = _p(0.25, 0.05, 0.9, "",
                                   "pressure support ends when inspiratory flow falls to "
                                   "this fraction of its peak")

    def __post_init__(self):
        # the lung and the chest wall in series, 1/C = 1/C_lung + 1/C_cw: C < C_cw
        if self.mode != "none" and self.compliance >= self.chest_wall_compliance:
            raise PresetError(
                f"ventilation.compliance: {self.compliance:g} L/cmH2O is not below "
                f"ventilation.chest_wall_compliance ({self.chest_wall_compliance:g} "
                "L/cmH2O), which no patient has: the respiratory system is the lung and "
                "the chest wall in series (1/C = 1/C_lung + 1/C_cw), so its compliance "
                "is below the chest wall's; lower ventilation.compliance or raise "
                "ventilation.chest_wall_compliance (a normal adult: 0.1 and 0.2)")


@dataclass
class Params:
    """Everything a run needs besides the mesh."""

    name: str = _p("custom", doc="preset name")
    description: str = _p("", doc="one line shown by `taichi-diaphragm presets`")
    solver: SolverParams = field(default_factory=SolverParams)
    tissues: TissuesParams = field(default_factory=TissuesParams)
    abdomen: AbdomenParams = field(default_factory=AbdomenParams)
    breathing: BreathingParams = field(default_factory=BreathingParams)
    ventilation: VentilationParams = field(default_factory=VentilationParams)

    @property
    def steps_per_breath(self) -> float:
        """The thesis's 'ventilation period' in steps (Table 2): T / dt."""
        return self.breathing.period / self.solver.dt

    def steps_for_breaths(self, breaths: float) -> int:
        """The steps that end ``breaths`` breaths (at least 1). A breath ends on the
        step that reaches its period, within 1e-9 of it
        (:func:`~taichi_diaphragm.drivers.advance_phase`), so a period that is no whole
        number of steps ends on the step after it: 858 steps for 857.14 a breath, where
        rounding to 857 left the run a breath short."""
        return max(1, math.ceil(breaths * self.steps_per_breath * (1.0 - 1e-9)))


# ---------------------------------------------------------------------- loading
#: keys of older presets, and what replaced them
_REPLACED = {
    (TissueParams, "stiffness"): "'stiffness' (N/m per spring) was replaced by 'modulus' "
                                 "(kPa) and 'thickness' (mm): an old k becomes "
                                 "modulus = k / (0.866 x thickness)",
    (SolverParams, "density"): "'solver.density' moved to tissues.muscle.density and "
                               "tissues.tendon.density",
}

def _meant(given, allowed) -> str:
    """' (did you mean X?)' for the one of ``allowed`` closest to a misspelt ``given``,
    '' where none is close."""
    close = difflib.get_close_matches(str(given), [str(a) for a in allowed], n=1)
    return f" (did you mean {close[0]}?)" if close else ""


def _type_name(tp) -> str:
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}.get(
        tp, getattr(tp, "__name__", str(tp)))


def _float_hint(value) -> str:
    """For text that Python reads as a number but YAML does not (PyYAML, YAML 1.1, needs
    a dot and a signed exponent: 1e-3 is text, 1.0e-3 a number): how to write it."""
    if not isinstance(value, str) or "e" not in value.lower():
        return ""  # only an exponent is what YAML 1.1 leaves as text ("40" is a number)
    try:
        number = float(value)
    except ValueError:
        return ""
    if not math.isfinite(number):
        return ""
    mantissa, exponent = f"{number:.15e}".split("e")
    mantissa = mantissa.rstrip("0")
    mantissa += "0" if mantissa.endswith(".") else ""
    written = f"{mantissa}e{int(exponent):+d}"
    return (f" (YAML reads {value} as text, not a number: write {written}, with a dot and "
            "a signed exponent)")


def convert_value(path: str, tp, value, meta):
    """``value`` as the type ``tp`` of the field at dotted ``path`` with metadata ``meta``
    (range, choices), strictly, as a preset file gives it; PresetError otherwise."""
    if tp is bool:
        if not isinstance(value, bool):
            raise PresetError(f"{path}: expected true or false, got {value!r}")
        return value
    if not isinstance(value, bool) and isinstance(value, numbers.Real) and not isinstance(
            value, (int, float)):
        # a NumPy scalar (np.float32, np.int64), as a script holds them: its Python value
        value = int(value) if isinstance(value, numbers.Integral) else float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise PresetError(f"{path}: expected an integer, got {value!r}")
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise PresetError(f"{path}: expected a number, got {value!r}{_float_hint(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise PresetError(f"{path}: expected a finite number, got {value!r}")
    elif tp is str:
        if not isinstance(value, str):
            key = path.rpartition(".")[2]
            text = ("yes" if value else "no") if isinstance(value, bool) else value
            quote = (f" (YAML reads yes, no, on, off, true, false and numbers as such: put "
                     f"the text in quotes, {key}: \"{text}\" in a file, --set "
                     f"'{path}=\"{text}\"')" if isinstance(value, (bool, int, float)) else "")
            raise PresetError(f"{path}: expected a string, got {value!r}{quote}")
    choices = meta.get("choices")
    if choices and value not in choices:
        raise PresetError(f"{path}: {value!r}{_meant(value, choices)} is not one of "
                          f"{', '.join(choices)}")
    lo, hi = meta.get("lo"), meta.get("hi")
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    if lo is not None and (value < lo or (meta.get("lo_open") and value <= lo)) or (
            hi is not None and value > hi):
        lo_s = f"> {lo}" if meta.get("lo_open") else f">= {lo}"
        raise PresetError(f"{path}: {value!r} is out of range; allowed {lo_s} and <= {hi}{unit}")
    return value


def from_dict(cls, data, path: str = ""):
    """Build dataclass ``cls`` from a nested mapping, strictly (see module docstring)."""
    if not isinstance(data, dict):
        shown = repr(data)
        shown = shown if len(shown) <= 80 else f"{shown[:77]}..."
        raise PresetError(f"{path or 'preset'}: expected a mapping of keys, got {shown}")
    hints = _type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        where = path or "top level"
        hints_ = "".join(f"; {_REPLACED[(cls, k)]}" for k in unknown if (cls, k) in _REPLACED)
        named = ", ".join(f"{k}{_meant(k, fields)}" for k in unknown)
        raise PresetError(f"{where}: unknown key(s) {named}; "
                          f"allowed: {', '.join(fields)}{hints_}")
    kwargs = {}
    for name, value in data.items():
        sub = f"{path}.{name}" if path else name
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            kwargs[name] = from_dict(tp, value, sub)
        else:
            kwargs[name] = convert_value(sub, tp, value, fields[name].metadata)
    return cls(**kwargs)


def check(obj, path: str = ""):
    """Validate an already built dataclass (one changed by the GUI or a script) as a
    preset file is (:func:`from_dict`), and first what a round trip through a dict
    would not see: an attribute set on it that is no parameter, which would otherwise
    be ignored (``params.solver.dtt = 1e-3``), or a section replaced by something else
    than its dataclass (``params.solver = {...}``). Returns the checked copy, whose
    values have their fields' Python types (a script's np.float32(40.0) is 40.0)."""
    check_names(obj, path)
    return from_dict(type(obj), to_dict(obj), path)


@functools.lru_cache(maxsize=None)
def _type_hints(cls) -> dict:
    """``typing.get_type_hints`` of a parameters dataclass, once per class: it costs
    about 0.1 ms a class, and :func:`check_names` runs before every step."""
    return typing.get_type_hints(cls)


def check_names(obj, path: str = "") -> None:
    """:class:`PresetError` for an attribute of the dataclass ``obj`` (at dotted
    ``path``) that is none of its fields, or a section that is not its dataclass."""
    hints = _type_hints(type(obj))
    names = [f.name for f in dataclasses.fields(obj)]
    for key in vars(obj):
        if key not in hints:
            raise PresetError(f"{path}{'.' if path else ''}{key}: no such parameter"
                              f"{_meant(key, names)}; {path or type(obj).__name__} has "
                              f"{', '.join(names)}")
    for name in names:
        tp, value = hints[name], getattr(obj, name)
        if dataclasses.is_dataclass(tp):
            sub = f"{path}.{name}" if path else name
            if not isinstance(value, tp):
                raise PresetError(f"{sub}: expected a {tp.__name__}, got "
                                  f"{type(value).__name__}; set its fields instead")
            check_names(value, sub)


def to_dict(obj) -> dict:
    return dataclasses.asdict(obj)


def resolve_preset(name_or_file: str | os.PathLike) -> Path:
    """A preset name from ``presets/`` or a path to a YAML file. A folder of the same
    name as a preset (a run's output, ``--out quiet_breathing``) does not hide it."""
    p = Path(name_or_file)
    if p.suffix in (".yaml", ".yml") or p.is_file():
        if not p.is_file():
            hint = ""
            if not p.exists() and len(p.parts) == 1 and (PRESET_DIR / f"{p.stem}.yaml").is_file():
                hint = f"; for the preset, give its name without {p.suffix}: {p.stem}"
            raise PresetError(f"preset file {p} "
                              f"{'is not a file' if p.exists() else 'does not exist'}{hint}")
        return p
    candidate = PRESET_DIR / f"{name_or_file}.yaml"
    if candidate.is_file():
        return candidate
    if (p / "params.yaml").is_file():
        raise PresetError(f"no preset named {str(name_or_file)!r} ({p} is a run folder: "
                          f"give its parameters, {p / 'params.yaml'})")
    names = list_presets()
    folder = f" ({p} is a folder)" if p.is_dir() else _meant(name_or_file, names)
    raise PresetError(f"no preset named {str(name_or_file)!r}{folder}; available: "
                      f"{', '.join(names) or '(none)'}; or pass a path to a .yaml file")


#: a run folder's files that are not its parameters (runner.RUN_FILES), refused by name
#: beside a params.yaml when given as a preset
RUN_FILES_NOT_PRESETS = ("status.yaml", "metrics.csv", "breaths.csv", "lung.csv")


def _read_text(path: Path) -> str:
    """The preset file as text: UTF-8 (a UTF-8 byte-order mark is allowed), else a
    :class:`PresetError` that says to save it as UTF-8; one for a mesh file or a run's
    status.yaml, which are no presets, that says what to give instead."""
    suffix = path.suffix.lower()
    if suffix not in (".yaml", ".yml"):
        from .mesh.io import SURFACE_FORMATS

        if suffix in (".npz", *SURFACE_FORMATS):
            raise PresetError(f"{path}: a mesh file, not a preset: give it to --mesh, and "
                              "a preset (a name, or a .yaml file) to --preset")
    if path.name in RUN_FILES_NOT_PRESETS and (path.parent / "params.yaml").is_file():
        raise PresetError(f"{path}: a file of a run folder, not a preset: give the run's "
                          f"parameters, {path.parent / 'params.yaml'}")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise PresetError(f"{path}: cannot be read ({exc.strerror})") from None
    fix = "save it as UTF-8"
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise PresetError(f"{path}: not UTF-8 text (it is UTF-16, which Windows Notepad "
                          f"calls 'Unicode'); {fix}")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise PresetError(f"{path}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                          f"{exc.start}; is it a binary file?); {fix}") from None
    if "\x00" in text:
        raise PresetError(f"{path}: not UTF-8 text (it holds NUL bytes: UTF-16 without a "
                          f"byte-order mark, or a binary file); {fix}")
    return text


_NUMBER_TAGS = ("tag:yaml.org,2002:int", "tag:yaml.org,2002:float")


def _yaml11_number_form(text: str, value) -> str:
    """Why the plain scalar ``text``, which YAML 1.1 (PyYAML) read as the number
    ``value``, is not the number it looks like, and what to write; '' where it reads
    as it looks: 010 is octal 8 and 1:00 base-60 60, where 05 is 5 either way (and a
    hexadecimal 0x10, a grouped 1_000, .inf or a long integer is what it looks like)."""
    digits = text.strip().lstrip("+-").replace("_", "")
    quoted = "; or, for text, put it in quotes"
    if ":" in digits:
        return (f"YAML reads {text} as a base-60 number (h:m:s), {value!r}: write "
                f"{value!r} if that is meant{quoted}")
    if len(digits) > 1 and digits[0] == "0" and digits.isdigit():
        decimal = int(text.strip().replace("_", ""), 10)
        if decimal != value:
            return (f"YAML reads {text} as an octal number (a leading 0), {value!r}: to "
                    f"mean {decimal}, write it without the leading 0{quoted}")
    return ""


def _check_duplicate_keys(node, path: str = "", seen: set | None = None) -> None:
    """:class:`PresetError` for a key given twice in one mapping of the composed YAML
    (PyYAML keeps the last one, silently), or a number in a YAML 1.1 form that reads as
    another one (:func:`_yaml11_number_form`: ``relaxations: 010`` was 8, ``period:
    1:00`` 60)."""
    seen = set() if seen is None else seen
    if id(node) in seen:  # an alias to a node already walked
        return
    seen.add(id(node))
    if isinstance(node, yaml.MappingNode):
        lines: dict = {}
        for key, value in node.value:
            if key.tag == "tag:yaml.org,2002:merge":
                continue
            name = key.value if isinstance(key, yaml.ScalarNode) else None
            sub = f"{path}.{name}" if path and name is not None else (name or path)
            if name is not None and name in lines:
                raise PresetError(f"{sub}: the key is given twice, at lines {lines[name]} and "
                                  f"{key.start_mark.line + 1}; keep one")
            if name is not None:
                lines[name] = key.start_mark.line + 1
            _check_duplicate_keys(value, sub, seen)
    elif isinstance(node, yaml.SequenceNode):
        for item in node.value:
            _check_duplicate_keys(item, path, seen)
    elif isinstance(node, yaml.ScalarNode) and node.style is None and node.tag in _NUMBER_TAGS:
        said = _yaml11_number_form(node.value, yaml.safe_load(node.value))
        if said:
            raise PresetError(f"{path}: {said} (line {node.start_mark.line + 1})")


def load_preset(name_or_file: str | os.PathLike) -> Params:
    """The :class:`Params` of a preset: a name from ``presets/`` or a YAML file's path
    (:func:`resolve_preset`), checked key by key; :class:`PresetError` naming the file,
    the key and what to change otherwise."""
    path = resolve_preset(name_or_file)
    text = _read_text(path)
    try:
        _check_duplicate_keys(yaml.compose(text, Loader=yaml.SafeLoader))
        data = yaml.safe_load(text)
    except PresetError as exc:
        raise PresetError(f"{path}: {exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise PresetError(f"{path}: not valid YAML{where}: "
                          f"{getattr(exc, 'problem', exc)}") from None
    if data is None:
        raise PresetError(f"{path}: the file is empty")
    try:
        return from_dict(Params, data)
    except PresetError as exc:
        raise PresetError(f"{path}: {exc}") from None


def dump_preset(params: Params) -> str:
    return yaml.safe_dump(to_dict(params), sort_keys=False)


def save_preset(params: Params, path: str | os.PathLike) -> Path:
    """Write ``params`` as YAML atomically; :func:`load_preset` reads it back equal."""
    path = Path(path)
    with atomic_write(path, "w") as fh:
        fh.write(dump_preset(params))
    return path


def list_presets() -> list[str]:
    """The names of the shipped presets (``presets/*.yaml``), sorted."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def _read_as_number_by_yaml(text: str) -> bool:
    """Whether YAML itself reads ``text`` as a number (not a bool)."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return False
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _override_value(text: str):
    """The value of a ``--set KEY=VALUE`` as a preset file would give it (a YAML
    scalar: 40, 0.5, true, verlet), except that a number YAML 1.1 reads as text (1e-3,
    :func:`_float_hint`) is the number a shell user means."""
    try:
        value = yaml.safe_load(text) if text.strip() else text
    except yaml.YAMLError:
        return text  # the field's check says what it expected
    if isinstance(value, str):
        for number in (int, float):
            try:
                return number(value)
            except ValueError:
                pass
    return value


def apply_overrides(params: Params, overrides) -> tuple[Params, list[tuple[str, object, object]]]:
    """``params`` with each ``KEY=VALUE`` of ``overrides`` set (``--set
    breathing.breath_force=40``: the dotted key of a preset file, the value as in it,
    :func:`_override_value`), checked as a preset is (:func:`from_dict`). Returns the
    new parameters and, for each key, (key, the preset's value, the new one).
    :class:`PresetError` names the ``--set`` at fault: not KEY=VALUE, a key given twice,
    an unknown key (with those allowed there), a section instead of a value, or a value
    of the wrong type or out of range."""
    data = to_dict(params)
    changes, seen = [], set()
    for item in overrides:
        key, eq, text = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise PresetError(f"--set {item}: expected KEY=VALUE, e.g. "
                              "--set breathing.breath_force=40")
        if key in seen:
            raise PresetError(f"--set {key}: the key is given twice; keep one")
        seen.add(key)
        node, parts = data, key.split(".")
        for depth, part in enumerate(parts):
            where = ".".join(parts[:depth]) or "top level"
            if not isinstance(node, dict):
                raise PresetError(f"--set {item}: {where} is a value, not a section")
            if part not in node:
                raise PresetError(f"--set {item}: unknown key {part!r}{_meant(part, node)} "
                                  f"in {where}; "
                                  f"allowed: {', '.join(node)}")
            if depth < len(parts) - 1:
                node = node[part]
        if isinstance(node[parts[-1]], dict):
            raise PresetError(f"--set {item}: {key} is a section; set one of its keys: "
                              + ", ".join(f"{key}.{k}" for k in node[parts[-1]]))
        old = node[parts[-1]]
        value = _override_value(text)
        if _read_as_number_by_yaml(text):   # not _override_value's own reading
            said = _yaml11_number_form(text, value)
            if said:
                raise PresetError(f"--set {item}: {said}")
        node[parts[-1]] = value
        changes.append((key, old, node[parts[-1]]))
    try:
        new = from_dict(Params, data)
    except PresetError as exc:
        raise PresetError(f"--set: {exc}") from None
    return new, [(key, old, _get(new, key)) for key, old, _ in changes]


def _get(obj, key: str):
    """The value at dotted ``key`` of a parameters dataclass."""
    for part in key.split("."):
        obj = getattr(obj, part)
    return obj


def flat_params(params: Params) -> dict:
    """``params`` as {dotted key: value}, in the order of a preset file: the keys that a
    preset file and ``--set`` take."""
    def flat(d, prefix=""):
        for k, v in d.items():
            if isinstance(v, dict):
                yield from flat(v, f"{prefix}{k}.")
            else:
                yield f"{prefix}{k}", v

    return dict(flat(to_dict(params)))


def differences(params: Params, reference: Params) -> list[tuple[str, object, object]]:
    """(dotted key, value in ``params``, value in ``reference``) of every parameter in
    which the two differ, in the order of the preset file; the name and description
    are not parameters and are left out."""
    theirs = flat_params(reference)
    return [(k, v, theirs[k]) for k, v in flat_params(params).items()
            if k not in ("name", "description") and v != theirs[k]]


def ignored_ventilation(params: Params) -> list[str]:
    """The ``ventilation.*`` keys of ``params`` away from their defaults that do nothing
    because ``ventilation.mode`` is none (the breath force drives the run, and the lung
    model is off), in the order of a preset file; [] under a lung mode."""
    if params.ventilation.mode != "none":
        return []
    return [key for key, _, _ in differences(params, Params())
            if key.startswith("ventilation.")]


def parameter_rows(params: Params) -> list[tuple[str, str, str, str]]:
    """(dotted key, value with its unit, what is allowed, what it is) of every
    parameter of ``params``, in the order of a preset file: the keys ``--set`` and a
    preset file take, from the fields' metadata."""
    def rows(obj, prefix):
        hints = _type_hints(type(obj))
        for f in dataclasses.fields(obj):
            value, meta, key = getattr(obj, f.name), f.metadata, f"{prefix}{f.name}"
            if dataclasses.is_dataclass(value):
                yield from rows(value, f"{key}.")
                continue
            unit = f" {meta['unit']}" if meta.get("unit") else ""
            if meta.get("choices"):
                allowed = " | ".join(meta["choices"])
            elif meta.get("lo") is not None:
                allowed = (f"{'>' if meta.get('lo_open') else '>='} {meta['lo']:g}, "
                           f"<= {meta['hi']:g}{unit}")
            else:
                allowed = _type_name(hints[f.name])
            shown = str(value).lower() if isinstance(value, bool) else str(value)
            yield key, f"{shown}{unit}", allowed, meta.get("doc", "")

    return list(rows(params, ""))
