"""What each widget edits: the mapping between GUI controls and parameters (no Taichi).

Sliders carry the thesis Table 2 ranges for the user panel; the developer panel holds
what the thesis compiled in. Every edit goes through :func:`with_value`, which returns a
new, validated :class:`~taichi_diaphragm.config.Params`, so a GUI edit, a scripted edit
and a preset file all pass the same checks.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import typing
from dataclasses import dataclass

from .. import config
from ..config import Params, PresetError


@dataclass(frozen=True)
class Slider:
    """A slider or checkbox bound to the dotted parameter ``path``."""

    label: str
    path: str
    kind: str   # "int" | "float" | "bool"
    lo: float = 0.0
    hi: float = 1.0


#: thesis Table 2, in its order (the ventilation period is :class:`PeriodSlider`)
USER_SLIDERS = (
    Slider("tendon relax.", "tissues.tendon.relaxations", "int", 0, 20),
    Slider("muscle relax.", "tissues.muscle.relaxations", "int", 0, 20),
    Slider("viscosity", "solver.viscosity", "float", 0.0, 1.0),
    Slider("bucket (deg)", "breathing.bucket", "float", 0.0, 20.0),
    Slider("pump (deg)", "breathing.pump", "float", 0.0, 20.0),
    Slider("force (N)", "breathing.breath_force", "float", 0.0, 600.0),
)
INSTANT_CHANGE = Slider("instant change", "breathing.instant_change", "bool")
PATIENT_FRACTION = Slider("patient fraction", "breathing.patient_fraction", "float", 0.0, 1.0)

#: the characters of a label that the Developer panel shows whole (the 13-px font, at
#: the default 1280 px window: its label column, beside the scroll bar, is 109 px)
DEVELOPER_LABEL_CHARS = 15
#: developer level (compiled in, in the thesis)
DEVELOPER_SLIDERS = (
    Slider("dt (s)", "solver.dt", "float", 0.0005, 0.02),
    Slider("E muscle (kPa)", "tissues.muscle.modulus", "float", 0.0, 10.0),
    Slider("E tendon (kPa)", "tissues.tendon.modulus", "float", 0.0, 20.0),
    Slider("Ec muscle (kPa)", "tissues.muscle.constraint_modulus", "float", 1.0, 1000.0),
    Slider("Ec tendon (kPa)", "tissues.tendon.constraint_modulus", "float", 1.0, 10000.0),
    Slider("spring damping", "solver.spring_damping", "float", 0.0, 1.0),
    Slider("omega (relax.)", "solver.relaxation_factor", "float", 0.05, 2.0),
    Slider("muscle t (mm)", "tissues.muscle.thickness", "float", 0.5, 6.0),
    Slider("muscle kg/m3", "tissues.muscle.density", "float", 500.0, 2000.0),
    Slider("abdomen mass kg", "abdomen.added_mass", "float", 0.0, 10.0),
    Slider("support Pa/mm", "abdomen.support_stiffness", "float", 0.0, 200.0),
    Slider("drag (1/s)", "solver.drag", "float", 0.0, 100.0),
    # the lung model (ventilation.mode other than none)
    Slider("Pmus cmH2O", "ventilation.muscle_pressure", "float", 0.0, 40.0),
    Slider("PEEP cmH2O", "ventilation.peep", "float", 0.0, 25.0),
    Slider("VT mL/kg PBW", "ventilation.tidal_volume_ml_per_kg", "float", 1.0, 15.0),
    Slider("Pinsp cmH2O", "ventilation.inspiratory_pressure", "float", 0.0, 50.0),
    Slider("support cmH2O", "ventilation.support_pressure", "float", 0.0, 40.0),
    Slider("trigger L/min", "ventilation.trigger_flow", "float", 0.1, 20.0),
    Slider("cycle-off/peak", "ventilation.cycle_off_fraction", "float", 0.05, 0.9),
    Slider("C L/cmH2O", "ventilation.compliance", "float", 0.005, 0.19),  # below C_cw 0.2
    Slider("R cmH2O s/L", "ventilation.resistance", "float", 0.5, 50.0),
)

#: choices shown as a row of buttons: (label, path, options)
CHOICES = (
    ("mode", "breathing.mode", config.MODES),
    ("waveform", "breathing.waveform", config.WAVEFORMS),
    ("integrator", "solver.integrator", config.INTEGRATORS),
    ("spring", "solver.spring_model", config.SPRING_MODELS),
    ("constraints", "solver.constraints", config.CONSTRAINT_SOLVERS),
    ("sweep", "solver.sweep", config.SWEEPS),
    ("through thickness", "solver.through_thickness", (True, False)),
    ("pressures", "solver.pressures", config.PRESSURES),
    ("schedule", "solver.schedule", config.SCHEDULES),
    ("ventilator", "ventilation.mode", config.VENTILATION_MODES),
    ("flow", "ventilation.flow_waveform", config.FLOW_WAVEFORMS),
)
STEPS_PER_FRAME_LABEL = "steps per frame"  #: the Developer panel's slider of them


#: the ventilation modes with the single-compartment lung model (all but none)
LUNG_MODES = tuple(m for m in config.VENTILATION_MODES if m != "none")
#: the parameters that act under some ventilation modes only, and those modes: with the
#: lung model the load, the patient share and the ribs come from the lung
#: (drivers.compute_control), whose equation uses each mode's own settings (lung.py).
#: The panels leave out the widgets of those that do not act, and say why.
ACTS_IN = {
    "breathing.breath_force": ("none",),
    "breathing.mode": ("none",),
    "breathing.patient_fraction": ("none",),
    "ventilation.muscle_pressure": LUNG_MODES,
    "ventilation.peep": LUNG_MODES,
    "ventilation.compliance": LUNG_MODES,
    "ventilation.resistance": LUNG_MODES,
    "ventilation.tidal_volume_ml_per_kg": ("volume_control",),
    "ventilation.flow_waveform": ("volume_control",),
    "ventilation.inspiratory_pressure": ("pressure_control",),
    "ventilation.support_pressure": ("pressure_support",),
    "ventilation.trigger_flow": ("pressure_support",),
    "ventilation.cycle_off_fraction": ("pressure_support",),
}


def acts(params: Params, path: str) -> bool:
    """Whether the parameter at ``path`` has an effect under ``params``' ventilation mode."""
    modes = ACTS_IN.get(path)
    return modes is None or params.ventilation.mode in modes


@dataclass(frozen=True)
class PeriodSlider:
    """The thesis's ventilation period, 1-200 'steps' a breath.

    The thesis advanced one physics step per displayed frame; here a frame advances
    ``steps_per_frame`` physics steps, so one slider unit is one frame and the period is
    frames x steps_per_frame x dt seconds (shown next to it).
    """

    label: str = "period (frames)"
    lo: int = 1
    hi: int = 200

    @staticmethod
    def frames(params: Params, steps_per_frame: int) -> int:
        return max(1, round(params.breathing.period / (params.solver.dt * steps_per_frame)))

    @staticmethod
    def period_for(frames: int, params: Params, steps_per_frame: int) -> float:
        return frames * steps_per_frame * params.solver.dt

    def bounds(self, frames: int, params: Params, steps_per_frame: int) -> tuple[int, int]:
        """The slider's range: the thesis's, cut to the periods ``breathing.period``
        accepts (at 8 steps of 5 ms a frame, 1-4 frames are under its 0.2 s and were
        only refused), then widened to hold ``frames``, the period now (a preset's 10 s
        breath at 8 steps of 5 ms a frame is 250 frames)."""
        meta = next(f.metadata for f in dataclasses.fields(config.BreathingParams)
                    if f.name == "period")
        lo, hi = math.floor(meta["lo"] / (params.solver.dt * steps_per_frame)), self.hi
        while self.period_for(lo, params, steps_per_frame) < meta["lo"]:
            lo += 1
        while self.period_for(hi, params, steps_per_frame) > meta["hi"]:
            hi -= 1
        return min(max(self.lo, lo), frames), max(hi, frames)


def get_value(params: Params, path: str):
    obj = params
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def parameter_owner(params: Params, path: str):
    """The dataclass in ``params`` that holds the dotted ``path``'s last part; raises
    PresetError, with the names allowed there, unless ``path`` names a parameter."""
    obj = params
    *parents, leaf = path.split(".")
    for i, part in enumerate([*parents, leaf]):
        if not dataclasses.is_dataclass(obj):
            raise PresetError(f"{path}: {'.'.join(parents[:i])} is one parameter, not a group")
        names = [f.name for f in dataclasses.fields(obj)]
        if part not in names:
            where = ".".join(parents[:i]) or "top level"
            raise PresetError(f"{path}: no such parameter ({where} has {', '.join(names)})")
        if i < len(parents):
            obj = getattr(obj, part)
    if dataclasses.is_dataclass(getattr(obj, leaf)):
        raise PresetError(f"{path}: a group of parameters, not one; name one of its keys")
    return obj


def check_value(path: str, value) -> None:
    """PresetError unless ``value`` is one a preset file could give the parameter at
    ``path``: its type, strictly (2.7 is no integer, "no" no boolean), and its range;
    for a ``--script`` step, checked before the window opens."""
    owner = parameter_owner(Params(), path)
    leaf = path.split(".")[-1]
    field_ = next(f for f in dataclasses.fields(owner) if f.name == leaf)
    config.convert_value(path, typing.get_type_hints(type(owner))[leaf], value,
                         field_.metadata)


def with_value(params: Params, path: str, value) -> Params:
    """A copy of ``params`` with ``path`` set to ``value``; raises PresetError if invalid.

    A number is converted to the parameter's type first, as a widget hands it over (a
    float slider's 7.6 is the integer 8, 0 is false); anything else must already be of
    the right type (a preset's rules, :func:`taichi_diaphragm.config.check`)."""
    new = copy.deepcopy(params)
    obj = parameter_owner(new, path)
    leaf = path.split(".")[-1]
    current = getattr(obj, leaf)
    if (isinstance(value, (int, float)) and not isinstance(current, str)
            and math.isfinite(value)):
        if isinstance(current, bool):
            value = bool(value)
        elif isinstance(current, int):
            value = int(round(float(value)))
        else:
            value = float(value)
    setattr(obj, leaf, value)
    config.check(new)
    return new


def with_period_frames(params: Params, frames: int, steps_per_frame: int) -> Params:
    period = PeriodSlider.period_for(frames, params, steps_per_frame)
    return with_value(params, "breathing.period", period)
