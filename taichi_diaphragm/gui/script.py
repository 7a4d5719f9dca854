"""``gui --script``: a YAML list of timed actions, checked whole before the window opens.

Each step is ``{frame: N, set: {dotted.path: value}, screenshot: FILE, colour:
region|displacement|strain, colour_top: number (mm, or strain), pause: bool, paint: {x,
y, region, radius_mm}, save_regions: bool, quit: bool}``. A step that could not run when
its frame comes (an unknown key or parameter, a wrong type, a region that does not
exist, a value of the wrong type or out of its range, as a preset file would be) is
refused here with its index, so a demo or a test never stops half way; only a value the
parameters refuse at that moment (a ``dt`` above the stability bound, or a combination
with what was set before) is left to the window, which says so.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .. import regions as R
from ..config import PresetError
from . import controls as C

COLOUR_MODES = ("region", "displacement", "strain")


@dataclass
class ScriptStep:
    """One timed action of a ``--script`` file (see :func:`load_script`)."""

    frame: int
    set: dict = field(default_factory=dict)
    screenshot: str | None = None
    colour: str | None = None
    colour_top: float | None = None  # the top of the current scalar colour mode's scale
    pause: bool | None = None
    paint: dict | None = None     # {x, y (window 0..1, y up), region, radius_mm}
    save_regions: bool = False
    quit: bool = False


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_frame(value):
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        return f"frame must be a whole number >= 0, got {value!r}"


def _check_set(value):
    if not isinstance(value, dict):
        return f"set must map parameter paths to values, got {value!r}"
    for name, setting in value.items():
        try:
            C.check_value(str(name), setting)
        except PresetError as exc:
            return str(exc)


def _check_screenshot(value):
    if not isinstance(value, str) or not value.strip():
        return f"screenshot must be a file name, got {value!r}"
    if Path(value).suffix.lower() != ".png":
        return f"screenshot must be a .png file, got {value!r}"


def _check_colour(value):
    if value not in COLOUR_MODES:
        return f"colour must be one of {', '.join(COLOUR_MODES)}, got {value!r}"


def _check_colour_top(value):
    if not _is_number(value) or value <= 0:
        return f"colour_top must be a number above 0, got {value!r}"


def _check_flag(key):
    def check(value):
        if not isinstance(value, bool):
            return f"{key} must be true or false, got {value!r}"
    return check


def _check_paint(value):
    if not isinstance(value, dict):
        return f"paint must be a mapping {{x, y, region, radius_mm}}, got {value!r}"
    unknown = sorted(set(value) - {"x", "y", "region", "radius_mm"})
    if unknown:
        return f"paint: unknown key(s) {unknown}; allowed: x, y, region, radius_mm"
    for key in ("x", "y"):
        if key not in value or not _is_number(value[key]) or not 0.0 <= value[key] <= 1.0:
            return (f"paint needs {key} in the window, 0-1 ({'0 left' if key == 'x' else '0 bottom'}),"
                    f" got {value.get(key)!r}")
    if value.get("region") not in R.REGION_IDS:
        return (f"paint needs a region, one of {', '.join(R.REGION_NAMES)}; got "
                f"{value.get('region')!r}")
    radius = value.get("radius_mm", 1.0)
    if not _is_number(radius) or radius <= 0:
        return f"paint: radius_mm must be a number above 0, got {radius!r}"


_CHECKS = {"frame": _check_frame, "set": _check_set, "screenshot": _check_screenshot,
           "colour": _check_colour, "colour_top": _check_colour_top,
           "pause": _check_flag("pause"), "paint": _check_paint,
           "save_regions": _check_flag("save_regions"), "quit": _check_flag("quit")}


def load_script(path: str | os.PathLike) -> list[ScriptStep]:
    """The steps of the script at ``path``, in frame order (module doc); raises
    PresetError, naming the step, for anything that could not run."""
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise PresetError(f"script {path}: cannot read it: {exc}") from None
    if not isinstance(data, list):
        raise PresetError(f"script {path}: expected a list of steps")
    steps = []
    for i, item in enumerate(data):
        if not isinstance(item, dict) or "frame" not in item:
            raise PresetError(f"script {path}: step {i} needs a 'frame'")
        unknown = set(item) - set(_CHECKS)
        if unknown:
            raise PresetError(f"script {path}: step {i}: unknown key(s) {sorted(unknown)}; "
                              f"allowed: {', '.join(_CHECKS)}")
        for key, value in item.items():
            if value is None and key != "frame":
                continue
            problem = _CHECKS[key](value)
            if problem:
                raise PresetError(f"script {path}: step {i}: {problem}")
        steps.append(ScriptStep(**{k: v for k, v in item.items() if v is not None}))
    return sorted(steps, key=lambda s: s.frame)
