"""Offscreen rendering of the diaphragm with Taichi GGUI (Vulkan; lavapipe on CPUs).

The renderer never calls ``ti.init``: the caller initialises Taichi (any arch) before
constructing :class:`Renderer`.  Positions are passed as NumPy arrays in
millimetres (BodyParts3D frame: +X patient left, +Y posterior, +Z superior) every
frame and copied into Taichi fields that are allocated once.

Colour helpers (:func:`colour_by_region`, :func:`colour_by_scalar`,
:func:`legend_for_regions`) are pure NumPy and need no Taichi and no matplotlib.

``python -m taichi_diaphragm.render`` checks whether GGUI can render here.
"""
from __future__ import annotations

import atexit
import contextlib
import ctypes
import glob
import os
import platform
import shutil
import struct
import sys
import tempfile
import textwrap
import zlib
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from . import regions as R
from .atomic import atomic_write
from .fields import field, vector_field

__all__ = [
    "BlankFrame",
    "VulkanUnavailable",
    "check_vulkan",
    "Renderer",
    "VIEWS",
    "colour_by_region",
    "colour_by_scalar",
    "context_colour",
    "legend_for_regions",
    "orientation_lines",
    "scale_legend",
    "view_caption",
    "write_png",
]

# --------------------------------------------------------------------------------------
# Vulkan availability
# --------------------------------------------------------------------------------------

_INSTALL_HINT = (
    "Frames are rendered with Taichi GGUI, which needs Vulkan. On Debian/Ubuntu install "
    "a Vulkan driver and loader with\n"
    "    sudo apt-get install mesa-vulkan-drivers libvulkan1\n"
    "(mesa's lavapipe renders on the CPU, no GPU needed). `taichi-diaphragm run` can "
    "also go without frames (--no-frames); the GUI and `mesh show` cannot."
)


class VulkanUnavailable(RuntimeError):
    """GGUI cannot render here; the message says why and how to fix it."""

    def __init__(self, reason: str):
        self.reason = reason
        super().__init__(f"Vulkan is not available: {reason}\n{_INSTALL_HINT}")


class BlankFrame(RuntimeError):
    """A rendered frame shows nothing but the background (and its caption): GGUI handed
    back an empty image twice, or the locked camera no longer sees the mesh. Raised
    rather than saving a picture of nothing; the message says which and what to do."""


#: a pixel this many levels (of 255) from the background, in any channel, is drawn
_DRAWN_LEVELS = 3
#: the blank-frame check looks at every this-many-th pixel and row first
_SCENE_STRIDE = 4

_VULKAN_OK = False  # set once a probe window was created successfully

# ImGui, inside GGUI, reads and writes its window layout as "imgui.ini" in the working
# directory when a window draws, and when it is destroyed; Taichi 1.7.4 has no way to
# move or turn it off. Every panel here is placed anew each session, so the file is
# kept in a folder of the process's own (:func:`imgui_settings_aside`) instead of being
# left in the user's folder by every run that renders frames.
_IMGUI_DIR: str | None = None


@contextlib.contextmanager
def imgui_settings_aside():
    """Run the GGUI calls inside with the working directory in this process's own
    folder, so that ImGui's imgui.ini goes there; the working directory is back after
    them, however they end. The folder is removed at exit (:func:`_drop_imgui_dir`)."""
    global _IMGUI_DIR
    if _IMGUI_DIR is None:
        _IMGUI_DIR = tempfile.mkdtemp(prefix="taichi_diaphragm_imgui_")
        atexit.register(_drop_imgui_dir)
    here = os.getcwd()
    os.chdir(_IMGUI_DIR)
    try:
        yield
    finally:
        os.chdir(here)


def _drop_imgui_dir() -> None:
    """At exit: remove the folder of :func:`imgui_settings_aside` and stay in it, so
    that the windows destroyed later, as the interpreter ends (``_PARKED_WINDOWS``),
    find no folder to write imgui.ini into rather than the user's."""
    if _IMGUI_DIR is not None:
        with contextlib.suppress(OSError):
            os.chdir(_IMGUI_DIR)
        shutil.rmtree(_IMGUI_DIR, ignore_errors=True)

# GGUI windows are kept referenced here: destroying (or garbage-collecting) a GGUI
# window after two windows have coexisted in the process segfaults in Taichi 1.7.4,
# so from then on closed windows are parked until the interpreter exits.
_OPEN_WINDOWS: list = []
_PARKED_WINDOWS: list = []
_WINDOWS_COEXISTED = False


def _icd_search_dirs() -> list[str]:
    dirs: list[str] = []
    xdg_config = os.environ.get("XDG_CONFIG_DIRS", "/etc/xdg")
    xdg_data = os.environ.get("XDG_DATA_DIRS", "/usr/local/share:/usr/share")
    home = os.path.expanduser("~")
    for base in [
        os.environ.get("XDG_CONFIG_HOME", os.path.join(home, ".config")),
        *xdg_config.split(":"),
        "/etc",
        os.environ.get("XDG_DATA_HOME", os.path.join(home, ".local", "share")),
        *xdg_data.split(":"),
        "/usr/local/share",
        "/usr/share",
    ]:
        if base:
            dirs.append(os.path.join(base, "vulkan", "icd.d"))
    return dirs


def _quick_vulkan_problem() -> str | None:
    """A reason Vulkan certainly cannot work (Linux only), or None if it may work."""
    if platform.system() != "Linux":
        return None  # macOS (MoltenVK bundled with Taichi) / Windows: just try
    try:
        ctypes.CDLL("libvulkan.so.1")
    except OSError:
        return "the Vulkan loader libvulkan.so.1 was not found"
    for var in ("VK_DRIVER_FILES", "VK_ICD_FILENAMES"):
        value = os.environ.get(var)
        if value:
            paths = [p for p in value.split(os.pathsep) if p]
            if not any(os.path.exists(p) for p in paths):
                return f"{var}={value!r} names no existing Vulkan driver manifest"
            return None
    for d in _icd_search_dirs():
        if glob.glob(os.path.join(d, "*.json")):
            return None
    return "no Vulkan driver (ICD manifest in /usr/share/vulkan/icd.d) is installed"


def check_vulkan() -> None:
    """Raise :class:`VulkanUnavailable` if GGUI cannot create an offscreen window.

    Quick checks first (loader library, driver manifests), then a tiny offscreen
    window is created and destroyed.  Success is remembered for the process.  Taichi
    does not need to be initialised yet.
    """
    global _VULKAN_OK
    if _VULKAN_OK:
        return
    problem = _quick_vulkan_problem()
    if problem is not None:
        raise VulkanUnavailable(problem)
    reason = None
    try:
        import taichi as ti

        with imgui_settings_aside():
            window = ti.ui.Window("taichi_diaphragm vulkan probe", (16, 16),
                                  show_window=False)
            try:
                window.destroy()
            except Exception:  # noqa: BLE001 - destroying a probe may fail harmlessly
                pass
    except Exception as exc:  # noqa: BLE001 - any failure here means "no GGUI"
        reason = f"GGUI could not create a window ({type(exc).__name__}: {exc})"
        chosen = [var for var in ("VK_DRIVER_FILES", "VK_ICD_FILENAMES") if os.environ.get(var)]
        if chosen:  # the installed drivers are not even tried: the likeliest cause
            reason += (f"; {', '.join(f'{v}={os.environ[v]!r}' for v in chosen)} chose the "
                       f"driver, and it did not load: unset {' and '.join(chosen)} to use "
                       f"the installed drivers, or name a working manifest")
    if reason is not None:
        raise VulkanUnavailable(reason)
    _VULKAN_OK = True


# --------------------------------------------------------------------------------------
# Colour helpers (pure NumPy)
# --------------------------------------------------------------------------------------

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


#: ImGui's default style, which GGUI keeps (ProggyClean, 13 px): the caption box is sized
#: from it. A character's advance; a text line and the spacing under it; the window's
#: padding; the title bar (the font and a frame padding of 3 above and below it)
_CHAR_PX, _LINE_PX, _SPACING_PX, _PAD_PX, _TITLE_PX = 7, 13 + 4, 4, 8, 13 + 2 * 3
_SLACK_PX = 2  #: beyond the content, so that rounding never brings a scroll bar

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


# --------------------------------------------------------------------------------------
# PNG writing (no PIL needed)
# --------------------------------------------------------------------------------------


def _png_bytes(image: np.ndarray) -> bytes:
    img = np.ascontiguousarray(image, dtype=np.uint8)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f"image must be (H, W, 3|4) uint8, got {img.shape}")
    h, w, c = img.shape
    raw = np.empty((h, 1 + w * c), dtype=np.uint8)
    raw[:, 0] = 0  # filter type "None" per row
    raw[:, 1:] = img.reshape(h, w * c)

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    colour_type = 2 if c == 3 else 6
    ihdr = struct.pack(">IIBBBBB", w, h, 8, colour_type, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(raw.tobytes(), 6))
        + chunk(b"IEND", b"")
    )


def write_png(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Write an (H, W, 3|4) uint8 image as PNG atomically (temp file + os.replace)."""
    path = Path(path)
    data = _png_bytes(image)
    with atomic_write(path) as fh:
        fh.write(data)
    return path


# --------------------------------------------------------------------------------------
# Cameras
# --------------------------------------------------------------------------------------

#: view name -> (direction from the target towards the camera, image-up vector)
VIEWS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "anterior": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    "posterior": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "left": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "right": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "superior": ((0.0, 0.0, 1.0), (0.0, -1.0, 0.0)),  # anterior at the top of the image
    "inferior": ((0.0, 0.0, -1.0), (0.0, -1.0, 0.0)),
    "oblique": ((0.55, -0.75, 0.45), (0.0, 0.0, 1.0)),  # anterior-left-superior
}

FOV_DEG = 35.0  #: vertical field of view of every camera here


def _view_basis(view) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(dir towards camera, right, up) unit vectors for a view name or direction."""
    if isinstance(view, str):
        try:
            d, up = VIEWS[view]
        except KeyError:
            raise ValueError(f"unknown view {view!r}; choose from {sorted(VIEWS)}") from None
    else:
        d, up = tuple(np.asarray(view, dtype=float).reshape(3)), (0.0, 0.0, 1.0)
    d = np.asarray(d, dtype=np.float64)
    d = d / np.linalg.norm(d)
    up = np.asarray(up, dtype=np.float64)
    if abs(np.dot(d, up)) > 0.99:
        up = np.array([0.0, -1.0, 0.0])
    forward = -d
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    up2 = np.cross(right, forward)
    return d, right, up2


#: the patient's sides along the axes of the frame, (+, -): X, Y, Z
_SIDES = (("left", "right"), ("back", "front"), ("head", "feet"))
#: along each axis, the side an image's orientation is told by: right, front, head
_TOLD_BY = (-1, -1, 1)
#: a component of the view direction at least this large is named (about 17 degrees)
_NAMED_COMPONENT = 0.3


def _side(axis: int, sign: int) -> str:
    """The patient's side along ``axis`` that way ("patient's right" for -X)."""
    word = _SIDES[axis][0 if sign > 0 else 1]
    return f"patient's {word}" if axis == 0 else word


def _mostly_along(v) -> tuple[int, int]:
    """(axis, sign) of the frame's axis that ``v`` lies mostly along."""
    v = np.asarray(v, dtype=float)
    axis = int(np.argmax(np.abs(v)))
    return axis, (1 if v[axis] > 0 else -1)


def orientation_lines(d, right, up) -> tuple[str, str]:
    """Where a camera looks from and how its image lies, in the patient's words, from
    the camera's basis (unit vectors in the BodyParts3D frame: ``d`` from the target
    towards the camera, ``right`` and ``up`` along the image): ("from the patient's
    front-left and above", "patient's right on the left of the image"). The second
    line names the side that the image's horizontal lies mostly along (the patient's
    right, or the front in a side view), and adds what is at the top where that is not
    the head ("front at the top" seen from above)."""
    d = np.asarray(d, dtype=float)
    around = [_SIDES[axis][0 if d[axis] > 0 else 1] for axis in (1, 0)
              if abs(d[axis]) >= _NAMED_COMPONENT]
    above = ("above" if d[2] > 0 else "below") if abs(d[2]) >= _NAMED_COMPONENT else ""
    looks = (f"from the patient's {'-'.join(around)}{' and ' + above if above else ''}"
             if around else f"from {above}")
    axis, sign = _mostly_along(right)
    told = _TOLD_BY[axis]
    lies = (f"{_side(axis, told)} on the {'right' if sign == told else 'left'} "
            f"of the image")
    axis, sign = _mostly_along(up)
    if (axis, sign) != (2, 1):
        lies += f", {_side(axis, sign)} at the top"
    return looks, lies


def view_caption(view) -> str:
    """Two lines that say what a frame of ``view`` (a name from :data:`VIEWS`, or a
    direction) shows: "oblique view, from the patient's front-left and above" and where
    the patient's right lies (:func:`orientation_lines` of the view's camera basis)."""
    looks, lies = orientation_lines(*_view_basis(view))
    name = f"{view} view" if isinstance(view, str) else "view"
    return f"{name}, {looks}\n{lies}"


#: a mesh kept clear of the caption box may be drawn down to this fraction of the size
#: it has over the whole image; where the box leaves too little room for that (a small
#: image, a long caption), it is framed over the whole image, under the box
MIN_CLEAR_SCALE = 0.5
#: the camera shifts tried across their feasible range, framing round a box
_SHIFT_STEPS = 65


def _fit_camera(points: np.ndarray, view, aspect: float, fill: float,
                box: tuple[float, float] | None = None):
    """Camera (position, target, up, right, distance) so that ``points`` fill ``fill``
    of the image, as large as they can be, and none of them lies under ``box``, the
    (width, height) fraction of the image that the caption covers in its top-left
    corner, grown by half the margin the fill leaves (None: no box; see also
    :data:`MIN_CLEAR_SCALE`).

    A point q (from the points' centre c) of depth D = dist - z, z = q.d, before a
    pinhole camera at c + s + dist d (s = s_r right + s_u up) lies at
    X = (x - s_r) / (t_x D), x = q.right, t_x = tan(fov / 2) aspect, in the image's
    normalised coordinates (-1 to 1, y up; so too Y with t_y = tan(fov / 2)).

    - In the image (|X| <= f, the fill): max(x + f t_x z) - f t_x dist <= s_r <=
      min(x - f t_x z) + f t_x dist, so the least distance that leaves a shift is
      (max(x + f t_x z) - min(x - f t_x z)) / (2 f t_x), and the larger of it in x and
      y frames the points; the shift is the middle of the interval.
    - Under the box (X < b_x and Y > b_y) iff s_r > a_i - b_x t_x dist and
      s_u < e_i - b_y t_y dist, a_i = x_i + b_x t_x z_i, e_i = y_i + b_y t_y z_i: so a
      shift clears every point iff s_u >= max{e_j : a_j < s_r + b_x t_x dist} -
      b_y t_y dist, a maximum over the points sorted by a once, whatever the distance.
      A larger distance only makes both easier, so the least distance is found by
      bisection, and of the shifts that then clear the box, the one nearest the middle
      of the image's interval is taken."""
    d, right, up = _view_basis(view)
    c = 0.5 * (points.min(axis=0) + points.max(axis=0))
    q = points - c
    x, y, z = q @ right, q @ up, q @ d
    ty = np.tan(np.radians(FOV_DEG) / 2.0)
    tx = ty * aspect
    # the image's bounds on the shift: lo(dist) = hi_x - f t dist, hi(dist) = lo_x + f t dist
    kx, ky = fill * tx, fill * ty
    top_r, bot_r = float((x + kx * z).max()), float((x - kx * z).min())
    top_u, bot_u = float((y + ky * z).max()), float((y - ky * z).min())
    near = float(z.max()) + 1e-3
    whole = max((top_r - bot_r) / (2.0 * kx), (top_u - bot_u) / (2.0 * ky), near)

    def interval(dist):
        return top_r - kx * dist, bot_r + kx * dist, top_u - ky * dist, bot_u + ky * dist

    def camera(dist, s_r, s_u):
        target = c + s_r * right + s_u * up
        return target + d * dist, target, up, right, dist

    lo_r, hi_r, lo_u, hi_u = interval(whole)
    framed = camera(whole, 0.5 * (lo_r + hi_r), 0.5 * (lo_u + hi_u))
    if box is None:
        return framed
    margin = 0.5 * (1.0 - fill)
    bx, by = -1.0 + 2.0 * box[0] + margin, 1.0 - 2.0 * box[1] - margin
    a, e = x + bx * tx * z, y + by * ty * z
    order = np.argsort(a)
    a_sorted, e_max = a[order], np.maximum.accumulate(e[order])

    def clear_shift(dist):
        """The shift nearest the middle that frames the points clear of the box at
        ``dist``, or None."""
        lo_r, hi_r, lo_u, hi_u = interval(dist)
        if lo_r > hi_r or lo_u > hi_u:
            return None
        s_r = np.linspace(lo_r, hi_r, _SHIFT_STEPS)
        k = np.searchsorted(a_sorted, s_r + bx * tx * dist)   # points with a_j below it
        need = np.where(k > 0, e_max[np.maximum(k - 1, 0)], -np.inf) - by * ty * dist
        floor = np.maximum(need, lo_u)
        ok = floor <= hi_u
        if not ok.any():
            return None
        mid_r, mid_u = 0.5 * (lo_r + hi_r), 0.5 * (lo_u + hi_u)
        s_u = np.clip(mid_u, floor, hi_u)
        off = ((s_r - mid_r) / max(hi_r - lo_r, 1e-12)) ** 2 + \
            ((s_u - mid_u) / max(hi_u - lo_u, 1e-12)) ** 2
        best = np.flatnonzero(ok)[np.argmin(off[ok])]
        return s_r[best], s_u[best]

    farthest = whole / MIN_CLEAR_SCALE
    if clear_shift(farthest) is None:
        return framed     # no room beside the box: framed over the whole image
    lo, hi = whole, farthest
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if clear_shift(mid) is not None else (mid, hi)
    return camera(hi, *clear_shift(hi))


# --------------------------------------------------------------------------------------
# Renderer
# --------------------------------------------------------------------------------------


def _vertex_normals(p: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (zero-area safe)."""
    a, b, c = p[faces[:, 0]], p[faces[:, 1]], p[faces[:, 2]]
    fn = np.cross(b - a, c - a)
    n = np.zeros_like(p)
    for k in range(3):
        for j in range(3):
            n[:, j] += np.bincount(faces[:, k], weights=fn[:, j], minlength=len(p))
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    n /= np.where(ln > 0, ln, 1.0)
    return n.astype(np.float32)


class Renderer:
    """Renders one deforming triangle mesh (plus optional attachment markers and
    static context meshes) with Taichi GGUI: offscreen to an image (:meth:`render`), or
    into a shown window's canvas (:meth:`draw`, for the interactive GUI).

    Args:
        faces: (F, 3) int triangles of the rendered mesh.
        n_vertices: number of mesh vertices (positions passed to :meth:`render`).
        res: (width, height) in pixels.
        show_window: show an on-screen window as well (needs a display).
        attachment_mask: optional (N,) bool; these vertices are also drawn as small
            spheres (see ``show_attachments``).
        context_meshes: optional list of (vertices_mm (M, 3), faces (K, 3), rgb) static
            meshes (bones, lungs) drawn in a muted version of ``rgb``
            (:func:`context_colour`).
        background: RGB background colour.
        attachment_colour: RGB of the attachment spheres; None uses the vertex colours.
        attachment_radius: sphere radius as a fraction of the mesh's bounding radius.
        fill: fraction of the image (the tighter axis) the mesh spans when auto-framed.
        frame_context: include the context meshes when framing the camera (default:
            frame the rendered mesh only).
        edges: optional (E, 2) vertex pairs (the springs), drawn as lines when
            ``show_edges`` is set.

    Taichi must be initialised by the caller first.  The camera frames the mesh from
    its current positions on every :meth:`render` unless :meth:`lock_camera` was called
    (use that for videos so the camera does not drift with the motion).

    GGUI quirks (Taichi 1.7.4 on lavapipe): the image must be read with
    ``get_image_buffer_as_numpy`` once per frame (``window.save_image`` after it would
    draw an empty second frame); a caption (imgui) makes GGUI write ``imgui.ini`` into
    the current directory; and every drawn mesh/particle set leaks roughly
    0.2-0.3 MB of host memory per frame inside GGUI (about 45 MB per 100 frames with
    the mesh and attachment spheres); hide attachments/context to reduce it.
    """

    def __init__(
        self,
        faces: np.ndarray,
        n_vertices: int,
        res: tuple[int, int] = (960, 720),
        show_window: bool = False,
        attachment_mask: np.ndarray | None = None,
        context_meshes: Sequence[tuple[np.ndarray, np.ndarray, Sequence[float]]] | None = None,
        background: Sequence[float] = (0.13, 0.14, 0.17),
        attachment_colour: Sequence[float] | None = (0.97, 0.97, 0.97),
        attachment_radius: float = 0.006,
        fill: float = 0.9,
        frame_context: bool = False,
        edges: np.ndarray | None = None,
    ):
        import taichi as ti

        self._ti = ti
        faces = np.ascontiguousarray(faces, dtype=np.int32)
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            raise ValueError(f"faces must be a non-empty (F, 3) int array, got {faces.shape}")
        n_vertices = int(n_vertices)
        if faces.min() < 0 or faces.max() >= n_vertices:
            raise ValueError("faces index vertices outside 0..n_vertices-1")
        self.faces = faces
        self.n_vertices = n_vertices
        self.res = (int(res[0]), int(res[1]))
        self.background = tuple(float(c) for c in background)
        self.attachment_colour = None if attachment_colour is None else tuple(float(c) for c in attachment_colour)
        self.attachment_radius = float(attachment_radius)
        self.fill = float(fill)
        self.frame_context = bool(frame_context)
        self.show_attachments = True
        self.show_edges = False
        self.show_context = True
        self.image: np.ndarray | None = None
        self._gui_warm = False
        self._warm = False
        self._locked: tuple | None = None  # (position, target, up) in mm when locked
        self._transform: tuple[np.ndarray, float] | None = None  # (centre mm, scale mm)
        self._caption_px: tuple[int, int] | None = None  # the caption box, (w, h) px
        self._camera_used: tuple | None = None  # (position, target, up) drawn last

        check_vulkan()
        try:
            with imgui_settings_aside():
                self.window = ti.ui.Window("taichi_diaphragm", self.res,
                                           show_window=show_window)
        except Exception as exc:  # noqa: BLE001
            raise VulkanUnavailable(f"GGUI could not create a window ({type(exc).__name__}: {exc})") from None
        global _WINDOWS_COEXISTED
        if _OPEN_WINDOWS:
            _WINDOWS_COEXISTED = True
        _OPEN_WINDOWS.append(self.window)
        self.canvas = self.window.get_canvas()
        self.scene = self.window.get_scene()
        self.camera = ti.ui.Camera()
        self.camera.fov(FOV_DEG)

        f32 = ti.f32
        self._x = vector_field(3, f32, shape=n_vertices)
        self._n = vector_field(3, f32, shape=n_vertices)
        self._c = vector_field(3, f32, shape=n_vertices)
        self._idx = field(ti.i32, shape=faces.size)
        self._idx.from_numpy(faces.reshape(-1))
        self._edge_idx = None
        if edges is not None and len(edges):
            edges = np.ascontiguousarray(edges, dtype=np.int32).reshape(-1)
            self._edge_idx = field(ti.i32, shape=edges.size)
            self._edge_idx.from_numpy(edges)

        self._att_index = np.zeros(0, dtype=np.int64)
        self._att_x = self._att_c = None
        if attachment_mask is not None:
            mask = np.asarray(attachment_mask, dtype=bool).reshape(-1)
            if mask.shape != (n_vertices,):
                raise ValueError(f"attachment_mask must have {n_vertices} entries, got {mask.shape}")
            self._att_index = np.flatnonzero(mask)
            if len(self._att_index):
                self._att_x = vector_field(3, f32, shape=len(self._att_index))
                self._att_c = vector_field(3, f32, shape=len(self._att_index))

        self._context: list = []  # (vertices mm, x field, idx field, n field, rgb)
        self.set_context_meshes(context_meshes)

    @property
    def has_context_meshes(self) -> bool:
        """Whether any static context mesh (bones, lungs) is set."""
        return bool(self._context)

    def set_context_meshes(
        self, context_meshes: Sequence[tuple[np.ndarray, np.ndarray, Sequence[float]]] | None
    ) -> None:
        """Replace the static context meshes: a list of (vertices_mm, faces, rgb)."""
        ti = self._ti
        context = []
        for verts, cfaces, rgb in context_meshes or ():
            verts = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
            cfaces = np.ascontiguousarray(cfaces, dtype=np.int32).reshape(-1, 3)
            if len(cfaces) == 0 or cfaces.min() < 0 or cfaces.max() >= len(verts):
                raise ValueError("context mesh faces must index its vertices")
            rgb = np.asarray(rgb, dtype=np.float64).reshape(3)
            muted = context_colour(rgb)
            xf = vector_field(3, ti.f32, shape=len(verts))
            nf = vector_field(3, ti.f32, shape=len(verts))
            nf.from_numpy(_vertex_normals(verts, cfaces))
            idf = field(ti.i32, shape=cfaces.size)
            idf.from_numpy(cfaces.reshape(-1))
            if self._transform is not None:
                xf.from_numpy(self._normalise(verts).astype(np.float32))
            context.append((verts, xf, idf, nf, muted))
        self._context = context

    # ---------------------------------------------------------------- camera helpers
    def lock_camera(self, positions_mm: np.ndarray, view: str = "oblique",
                    reserve_px: tuple[int, int] | None = None) -> None:
        """Fix the camera (and world transform) to frame ``positions_mm`` from ``view``,
        clear of a ``reserve_px`` (width, height) box in the image's top-left corner
        where the caption goes (:meth:`caption_size`; None: the whole image)."""
        p = self._check_positions(positions_mm)
        self._set_transform(p)
        pn = self._framing_points(self._normalise(p))
        pos, tgt, up, _, _ = _fit_camera(pn, view, self.res[0] / self.res[1], self.fill,
                                         self._box_fraction(reserve_px))
        self._locked = (pos, tgt, up, view)

    def unlock_camera(self) -> None:
        self._locked = None

    def _box_fraction(self, box_px) -> tuple[float, float] | None:
        """A (width, height) box in pixels as fractions of the image (None: no box)."""
        if not box_px or box_px[0] <= 0 or box_px[1] <= 0:
            return None
        return box_px[0] / self.res[0], box_px[1] / self.res[1]

    def _check_positions(self, positions_mm) -> np.ndarray:
        p = np.asarray(positions_mm, dtype=np.float64)
        if p.shape != (self.n_vertices, 3):
            raise ValueError(f"positions must be ({self.n_vertices}, 3), got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError("positions contain NaN or Inf")
        return p

    def _set_transform(self, p: np.ndarray) -> None:
        lo, hi = p.min(axis=0), p.max(axis=0)
        centre = 0.5 * (lo + hi)
        scale = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-6)
        self._transform = (centre, scale)
        for verts, xf, _, _, _ in self._context:
            xf.from_numpy(self._normalise(verts).astype(np.float32))

    def _framing_points(self, pn: np.ndarray) -> np.ndarray:
        if not (self.frame_context and self.show_context and self._context):
            return pn
        extra = []
        for verts, _, _, _, _ in self._context:
            step = max(1, len(verts) // 5000)
            extra.append(self._normalise(verts[::step]))
        return np.concatenate([pn, *extra])

    def _normalise(self, p: np.ndarray) -> np.ndarray:
        centre, scale = self._transform
        return (p - centre) / scale

    @property
    def transform(self) -> tuple[np.ndarray, float]:
        """(centre mm, scale mm): normalised = (mm - centre) / scale."""
        if self._transform is None:
            raise RuntimeError("nothing drawn yet: call normalise() or draw() first")
        return self._transform

    def normalise(self, positions_mm: np.ndarray) -> np.ndarray:
        """Positions in the frame the camera works in: centred on the first drawn (or
        locked) shape and scaled to about unit size."""
        p = np.asarray(positions_mm, dtype=np.float64)
        if self._transform is None:
            self._set_transform(p)
        return self._normalise(p)

    # ---------------------------------------------------------------- rendering
    def render(
        self,
        positions_mm: np.ndarray,
        colours: np.ndarray | None = None,
        view: str | Sequence[float] = "anterior",
        caption: str | None = None,
        legend: Sequence[tuple[str, Sequence[float]]] = (),
    ) -> np.ndarray:
        """Render and return an (H, W, 3) uint8 image (also kept as ``self.image``).

        Args:
            positions_mm: (N, 3) vertex positions in mm.
            colours: (N, 3) RGB in 0..1 (e.g. :func:`colour_by_region`); None: muscle colour.
            view: a name from :data:`VIEWS` or a direction (3,) from the mesh towards the
                camera.  Ignored while the camera is locked.
            caption: text drawn in the top-left corner, after two lines that say
                the view and where the patient's right is (:func:`view_caption`);
                "" for those two alone, None for no caption.
            legend: (label, rgb) lines drawn under the caption, each in its colour
                after a swatch (:func:`legend_for_regions`, :func:`scale_legend`);
                a legend alone gets the view's lines too.
        """
        if not self._warm:
            # a fresh GGUI window can hand back an incomplete first image: draw one
            # frame and throw it away
            self._warm = True
            self.draw(positions_mm, colours, view)
            with imgui_settings_aside():
                self.window.get_image_buffer_as_numpy()
        # the caption box's size, which an auto-framed mesh is kept clear of
        box = self.caption_size(caption, legend, view) if (caption is not None or legend) \
            else None
        if box and not self._gui_warm:
            # imgui lays windows out on their first frame and draws them from the second
            self._gui_warm = True
            self._frame(positions_mm, colours, view, caption, legend, box)
        self.image = None   # until this frame is whole
        if self._locked is not None:
            # whatever else is drawn (bones, lungs): is the mesh itself in the frame?
            seen = self._in_view(positions_mm)
            if not seen.any() or (box and self._in_view(positions_mm, box)[seen].all()):
                self._caption_px = box
                raise BlankFrame(self._blank_reason(positions_mm))
        img = self._frame(positions_mm, colours, view, caption, legend, box)
        if not self._shows_scene(img):
            # GGUI on lavapipe has been seen to hand back a frame of background only
            # (once in seven test-suite runs): draw it once more before giving up
            img = self._frame(positions_mm, colours, view, caption, legend, box)
            if not self._shows_scene(img):
                raise BlankFrame(self._blank_reason(positions_mm))
        self.image = img
        return self.image

    def _frame(self, positions_mm, colours, view, caption, legend, box) -> np.ndarray:
        """Draw one frame, its caption box of ``box`` (w, h) px too if there is one (an
        auto-framed mesh kept clear of it), and read it back."""
        self.draw(positions_mm, colours, view, reserve_px=box)
        self._caption_px = None
        if box:
            self._draw_caption(self._caption_text(caption, view), legend)
        with imgui_settings_aside():
            return _to_rgb8(self.window.get_image_buffer_as_numpy())

    def _shows_scene(self, img: np.ndarray) -> bool:
        """Whether any pixel outside the caption box differs from the background: first
        among every _SCENE_STRIDE-th pixel of every _SCENE_STRIDE-th row, which finds a
        framed mesh in 1/16 of the time (1.4 ms against 20 at 960x720), then, where
        those are all background, among all of them."""
        bg = np.round(np.array(self.background) * 255.0).astype(np.int16)
        for k in (_SCENE_STRIDE, 1):
            drawn = np.abs(img[::k, ::k].astype(np.int16) - bg).max(axis=2) >= _DRAWN_LEVELS
            if self._caption_px is not None:
                w, h = self._caption_px
                drawn[:-(-h // k), :-(-w // k)] = False
            if drawn.any():
                return True
        return False

    def _blank_reason(self, positions_mm) -> str:
        seen = self._in_view(positions_mm)
        if not seen.any():
            return ("the frame shows none of the mesh: it has left the view of the "
                    "locked camera; lock the camera (lock_camera) on positions that "
                    "frame the motion, or unlock it")
        if self._caption_px is not None and self._in_view(positions_mm,
                                                          self._caption_px)[seen].all():
            return ("the frame shows none of the mesh: it lies under the caption box; "
                    "lock the camera with reserve_px=caption_size(...) to frame it clear "
                    "of the box")
        return ("the frame shows none of the mesh, twice in a row: GGUI handed back an "
                "empty image (check the renderer with `python -m taichi_diaphragm.render`)")

    def _in_view(self, positions_mm, box_px: tuple[int, int] | None = None) -> np.ndarray:
        """(N,) bool: which vertices the camera last drawn (or locked) sees, a pinhole
        camera of vertical field of view FOV_DEG: z > 0, |y| <= z tan(fov / 2) and
        |x| <= aspect z tan(fov / 2), (x, y, z) a vertex in the camera's frame, z along
        its view; with ``box_px`` (w, h), which of them lie under that box in the
        image's top-left corner instead."""
        if self._locked is not None:
            pos, tgt, up, _ = self._locked
        elif self._camera_used is not None:
            pos, tgt, up = self._camera_used
        else:
            return np.ones(self.n_vertices, dtype=bool)   # nothing drawn: no camera yet
        forward = _unit(tgt - pos)
        right = _unit(np.cross(forward, up))
        q = self.normalise(positions_mm) - pos
        z, x, y = q @ forward, q @ right, q @ np.cross(right, forward)
        t = np.tan(np.radians(FOV_DEG) / 2.0) * z
        aspect = self.res[0] / self.res[1]
        seen = (z > 0) & (np.abs(y) <= t) & (np.abs(x) <= t * aspect)
        if box_px is None:
            return seen
        w, h = self._box_fraction(box_px) or (0.0, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            return seen & (x / (t * aspect) < -1.0 + 2.0 * w) & (y / t > 1.0 - 2.0 * h)

    def draw(self, positions_mm: np.ndarray, colours: np.ndarray | None = None,
             view: str | Sequence[float] = "anterior", camera=None,
             reserve_px: tuple[int, int] | None = None) -> None:
        """Draw the mesh into the window's canvas, without reading the image back.

        ``camera``: optional (position, target, up) in the renderer's normalised frame
        (see :meth:`normalise`), used instead of the fitted or locked camera; the
        interactive window drives it with the mouse. ``reserve_px``: a (width, height)
        box in the image's top-left corner that a fitted camera frames the mesh clear
        of (:meth:`caption_size`).
        """
        if self.window is None:
            raise RuntimeError("this renderer was closed")
        p = self._check_positions(positions_mm)
        if colours is None:
            col = np.broadcast_to(R.REGION_COLOURS[R.MUSCLE], (self.n_vertices, 3))
        else:
            col = np.asarray(colours, dtype=np.float32)
            if col.shape != (self.n_vertices, 3):
                raise ValueError(f"colours must be ({self.n_vertices}, 3), got {col.shape}")
        col = np.ascontiguousarray(np.clip(col, 0.0, 1.0), dtype=np.float32)

        if self._transform is None:
            self._set_transform(p)
        pn = self._normalise(p)
        aspect = self.res[0] / self.res[1]
        if camera is not None:
            pos, tgt, up = (np.asarray(c, dtype=np.float64) for c in camera)
            dist = float(np.linalg.norm(pos - tgt))
            d = (pos - tgt) / dist
            right = np.cross(-d, up)
            right /= np.linalg.norm(right)
        elif self._locked is not None:
            pos, tgt, up, _ = self._locked
            d = (pos - tgt) / np.linalg.norm(pos - tgt)
            right = np.cross(-d, up)
            right /= np.linalg.norm(right)
            dist = float(np.linalg.norm(pos - tgt))
        else:
            pos, tgt, up, right, dist = _fit_camera(self._framing_points(pn), view, aspect,
                                                    self.fill,
                                                    self._box_fraction(reserve_px))
            d = (pos - tgt) / dist
        self._camera_used = (pos, tgt, up)

        self._x.from_numpy(pn.astype(np.float32))
        self._n.from_numpy(_vertex_normals(pn, self.faces))
        self._c.from_numpy(col)

        cam = self.camera
        cam.position(*pos.tolist())
        cam.lookat(*tgt.tolist())
        cam.up(*up.tolist())
        cam.z_near(max(dist * 0.01, 1e-3))
        cam.z_far(dist * 10.0 + 10.0)

        scene = self.scene
        scene.set_camera(cam)
        scene.ambient_light((0.2, 0.2, 0.2))
        # key light: above-left of the camera; fill: below-right, weaker
        key = tgt + 8.0 * dist * _unit(0.7 * d + 0.9 * up - 0.8 * right)
        fill = tgt + 8.0 * dist * _unit(d - 0.5 * up + 0.8 * right)
        scene.point_light(tuple(key.tolist()), (0.78, 0.78, 0.76))
        scene.point_light(tuple(fill.tolist()), (0.16, 0.16, 0.18))

        scene.mesh(self._x, indices=self._idx, normals=self._n, per_vertex_color=self._c, two_sided=True)
        if self.show_context:
            for _, xf, idf, nf, rgb in self._context:
                scene.mesh(xf, indices=idf, normals=nf, color=rgb, two_sided=True)
        if self.show_edges and self._edge_idx is not None:
            scene.lines(self._x, width=1.0, indices=self._edge_idx, color=(0.12, 0.12, 0.14))
        if self.show_attachments and self._att_x is not None:
            self._att_x.from_numpy(pn[self._att_index].astype(np.float32))
            radius = self.attachment_radius
            if self.attachment_colour is None:
                self._att_c.from_numpy(col[self._att_index])
                scene.particles(self._att_x, radius=radius, per_vertex_color=self._att_c)
            else:
                scene.particles(self._att_x, radius=radius, color=self.attachment_colour)

        self.canvas.set_background_color(self.background)
        self.canvas.scene(scene)

    def _caption_text(self, caption: str | None, view) -> str:
        """The caption box's text: the view's two lines (:func:`view_caption`), then
        ``caption``'s, each wrapped (indented) at the image's width, which a line would
        otherwise be cut at."""
        shown = self._locked[3] if self._locked is not None else view
        chars = max(8, (self.res[0] - 2 * _PAD_PX - _SLACK_PX) // _CHAR_PX)
        text = "\n".join(filter(None, (view_caption(shown), caption)))
        return "\n".join(part for line in text.split("\n")
                         for part in (textwrap.wrap(line, chars, subsequent_indent="  ")
                                      or [line]))

    def _box_px(self, lines) -> tuple[int, int]:
        """(width, height) in pixels of the ImGui window that holds ``lines``, its title
        bar (above the image) included."""
        width = max(len(s) for s, _ in lines) * _CHAR_PX + 2 * _PAD_PX + _SLACK_PX
        height = _TITLE_PX + len(lines) * _LINE_PX - _SPACING_PX + 2 * _PAD_PX + _SLACK_PX
        return min(width, self.res[0]), min(height, self.res[1] + _TITLE_PX)

    def caption_size(self, caption: str | None = "", legend=(), view="oblique",
                     slack_chars: int = 0) -> tuple[int, int]:
        """(width, height) in pixels of the part of the image that :meth:`render`'s
        caption box covers for ``caption``, ``legend`` and ``view``, ``slack_chars``
        characters wider (for numbers in it that grow from frame to frame): what to
        keep clear of the mesh (:meth:`lock_camera`'s ``reserve_px``)."""
        lines = _caption_lines(self._caption_text(caption, view), legend)
        width, height = self._box_px(lines)
        return min(width + slack_chars * _CHAR_PX, self.res[0]), max(0, height - _TITLE_PX)

    def _draw_caption(self, text: str, legend=()) -> None:
        """The caption box: ``text``'s lines, then the legend's, each in its colour, in a
        box that fits them in this frame, in the top-left corner.

        Taichi 1.7.4's ``gui.sub_window`` places and sizes an ImGui window only the
        first time its id is drawn, and always with a title bar (a "collapse" triangle
        on a blue bar): so the id here carries the box's size, which makes a box of
        another size another window, and the box is placed with its title bar just
        above the image's top edge, out of the frame."""
        gui = self.window.get_gui()
        lines = _caption_lines(text, legend)
        width, height = self._box_px(lines)
        self._caption_px = (width, max(0, height - _TITLE_PX))  # in the image
        with gui.sub_window(f"###caption {width}x{height}", 0.0, -_TITLE_PX / self.res[1],
                            width / self.res[0], height / self.res[1]) as w:
            for line, colour in lines:
                w.text(line, color=colour)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the last rendered image as PNG, atomically. Returns the path."""
        if self.image is None:
            raise RuntimeError("nothing rendered yet; call render() first")
        return write_png(path, self.image)

    def close(self) -> None:
        """Release the GGUI window (the renderer cannot be used afterwards).

        The window is destroyed only if no other GGUI window ever coexisted with a
        renderer in this process (see ``_OPEN_WINDOWS``); otherwise it is kept alive,
        unused, until exit.
        """
        win = getattr(self, "window", None)
        if win is None:
            return
        self.window = None
        if win in _OPEN_WINDOWS:
            _OPEN_WINDOWS.remove(win)
        if _WINDOWS_COEXISTED:
            _PARKED_WINDOWS.append(win)
            return
        try:
            with imgui_settings_aside():
                win.destroy()
        except Exception:  # noqa: BLE001
            _PARKED_WINDOWS.append(win)

    def __enter__(self) -> "Renderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _caption_lines(text: str, legend=()) -> list[tuple[str, tuple | None]]:
    """The caption box's lines, (text, colour or None): ``text``'s, then the legend's,
    each after a swatch in its colour."""
    lines = [(line, None) for line in text.split("\n")] if text else []
    return lines + [(f"# {label}", legible_on_panel(colour)) for label, colour in legend]


def _to_rgb8(buf: np.ndarray) -> np.ndarray:
    """GGUI's (W, H, 4) float image, row 0 at the bottom, as (H, W, 3) uint8, row 0 on top."""
    img = np.flipud(np.transpose(buf[:, :, :3], (1, 0, 2)))
    return np.ascontiguousarray(np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def main(argv: Iterable[str] | None = None) -> int:
    """``python -m taichi_diaphragm.render``: say whether frames can be rendered here."""
    try:
        check_vulkan()
    except VulkanUnavailable as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print("Vulkan/GGUI offscreen rendering is available.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
