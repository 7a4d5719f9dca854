"""Colours of the frames and of their legends (pure NumPy): colour maps, the regions'
colours, and text colours that read on the caption's dark panel."""
from __future__ import annotations

import numpy as np

from . import regions as R

__all__ = ["COLOURMAPS", "colour_by_region", "colour_by_scalar", "context_colour",
           "legend_for_regions", "legible_on_panel", "relative_luminance", "scale_legend"]

# Viridis sampled at 11 evenly spaced points; interpolated linearly.
_VIRIDIS = np.array(
    [
        (0.267004, 0.004874, 0.329415),
        (0.282623, 0.140926, 0.457517),
        (0.253935, 0.265254, 0.529983),
        (0.206756, 0.371758, 0.553117),
        (0.163625, 0.471133, 0.558148),
        (0.127568, 0.566949, 0.550556),
        (0.134692, 0.658636, 0.517649),
        (0.266941, 0.748751, 0.440573),
        (0.477504, 0.821444, 0.318195),
        (0.741388, 0.873449, 0.149561),
        (0.993248, 0.906157, 0.143936),
    ],
    dtype=np.float64,
)
# Diverging blue-white-red, for signed quantities (e.g. displacement).
_COOLWARM = np.array(
    [
        (0.230, 0.299, 0.754),
        (0.552, 0.690, 0.996),
        (0.865, 0.865, 0.865),
        (0.958, 0.604, 0.483),
        (0.706, 0.016, 0.150),
    ],
    dtype=np.float64,
)
_GREYS = np.array([(0.05, 0.05, 0.05), (0.95, 0.95, 0.95)], dtype=np.float64)
COLOURMAPS = {"viridis": _VIRIDIS, "coolwarm": _COOLWARM, "greys": _GREYS}


def colour_by_region(region_ids: np.ndarray) -> np.ndarray:
    """(N, 3) float32 RGB in 0..1 from region ids, using ``regions.REGION_COLOURS``.

    Unknown ids (outside 0..N_REGIONS-1) are drawn mid-grey.
    """
    ids = np.asarray(region_ids).astype(np.int64).reshape(-1)
    out = np.full((len(ids), 3), 0.5, dtype=np.float32)
    ok = (ids >= 0) & (ids < len(R.REGION_COLOURS))
    out[ok] = R.REGION_COLOURS[ids[ok]]
    return out


def colour_by_scalar(
    values: np.ndarray,
    vmin: float | None = None,
    vmax: float | None = None,
    cmap: str = "viridis",
) -> np.ndarray:
    """(N, 3) float32 RGB from scalars with a built-in colour map.

    ``vmin``/``vmax`` default to the finite min/max of ``values``; values outside are
    clipped, NaN/Inf are drawn mid-grey.  ``cmap``: "viridis", "coolwarm" or "greys".
    """
    try:
        table = COLOURMAPS[cmap]
    except KeyError:
        raise ValueError(f"unknown colour map {cmap!r}; choose from {sorted(COLOURMAPS)}") from None
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    finite = np.isfinite(v)
    if vmin is None:
        vmin = float(v[finite].min()) if finite.any() else 0.0
    if vmax is None:
        vmax = float(v[finite].max()) if finite.any() else 1.0
    span = float(vmax) - float(vmin)
    if span > 0:
        t = (np.where(finite, v, vmin) - vmin) / span
    else:
        t = np.full_like(v, 0.5)
    t = np.clip(t, 0.0, 1.0) * (len(table) - 1)
    i0 = np.minimum(np.floor(t).astype(np.int64), len(table) - 2)
    f = (t - i0)[:, None]
    out = table[i0] * (1.0 - f) + table[i0 + 1] * f
    out[~finite] = 0.5
    return out.astype(np.float32)


def scale_legend(top: float, unit: str = "", steps: int = 6,
                 cmap: str = "viridis") -> list[tuple[str, tuple[float, float, float]]]:
    """(label, rgb) of ``steps`` values from ``top`` down to 0 on the scale that
    :func:`colour_by_scalar` draws from 0 to ``top``; the top one is ">=" (values
    above are drawn in its colour)."""
    values = np.linspace(top, 0.0, steps)
    colours = colour_by_scalar(values, 0.0, top, cmap)
    return [(f"{'>= ' if k == 0 else ''}{v:.3g}{unit}", tuple(float(x) for x in c))
            for k, (v, c) in enumerate(zip(values, colours))]


#: relative luminance of the caption panel, ImGui's window background (0.06 grey) over
#: the frame; and the least that legend text is given on it, which is a contrast of
#: (0.2 + 0.05) / (0.005 + 0.05) = 4.55, over WCAG's minimum of 4.5 for text
PANEL_LUMINANCE = 0.005
MIN_TEXT_LUMINANCE = 0.2


def relative_luminance(rgb) -> float:
    """WCAG 2 relative luminance of an sRGB colour (components 0-1):
    L = 0.2126 R + 0.7152 G + 0.0722 B of the linearised components."""
    c = np.asarray(rgb, float)
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return float(lin @ np.array([0.2126, 0.7152, 0.0722]))


def legible_on_panel(rgb, min_luminance: float = MIN_TEXT_LUMINANCE):
    """``rgb`` mixed with white, c + t (1 - c) with the least t in [0, 1] that gives it
    a relative luminance of ``min_luminance`` (:func:`relative_luminance`), so that text
    in it reads on the caption's dark panel; an ``rgb`` light enough is kept as is. The
    mix keeps the hue: viridis's dark purple for 0 mm becomes a lighter purple."""
    c = np.asarray(rgb, float)
    if relative_luminance(c) >= min_luminance:
        return tuple(float(v) for v in c)
    lo, hi = 0.0, 1.0
    for _ in range(30):  # the luminance grows with t
        t = 0.5 * (lo + hi)
        lo, hi = (lo, t) if relative_luminance(c + t * (1.0 - c)) >= min_luminance else (t, hi)
    return tuple(float(v) for v in c + hi * (1.0 - c))


#: the slate that context meshes' colours are mixed with, half and half: bone
#: (0.92, 0.90, 0.80) is drawn a mid grey, unlike the off-white central tendon
_CONTEXT_MIX = np.array([0.27, 0.30, 0.37])


def context_colour(rgb) -> tuple[float, float, float]:
    """The colour a context mesh (bones, lungs) of colour ``rgb`` is drawn in: darker
    and greyer, so that the diaphragm's regions stand out from it."""
    return tuple(float(c) for c in 0.5 * np.asarray(rgb, float) + 0.5 * _CONTEXT_MIX)


def legend_for_regions(region_ids: np.ndarray | None = None, join_ribs: bool = False
                       ) -> list[tuple[str, tuple[float, float, float]]]:
    """(label, rgb) for every region, or only those present in ``region_ids``; a label
    is the region's name in words ("central tendon" for ``central_tendon``);
    ``join_ribs``: one line a side for its costal regions ("costal R7-R12, light to
    dark", in the middle rib's colour), for a legend that must be short."""
    present = None if region_ids is None else set(np.unique(np.asarray(region_ids)).tolist())
    shown = [i for i in range(len(R.REGION_NAMES)) if present is None or i in present]
    out, joined = [], set()
    for i in shown:
        name = R.REGION_NAMES[i].replace("_", " ")
        colour = tuple(float(c) for c in R.REGION_COLOURS[i])
        if join_ribs and i in R.COSTAL_IDS:
            side = R.costal_side_rib(i)[0]
            if side in joined:
                continue
            ribs = [i2 for i2 in shown if i2 in R.COSTAL_IDS and R.costal_side_rib(i2)[0] == side]
            joined.add(side)
            if len(ribs) > 1:
                first, last = (R.costal_side_rib(r)[1] for r in (ribs[0], ribs[-1]))
                name = f"costal {side}{first}-{side}{last}, light to dark"
                colour = tuple(float(c) for c in R.REGION_COLOURS[ribs[len(ribs) // 2]])
        out.append((name, colour))
    return out
