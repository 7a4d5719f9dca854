"""Named views of the BodyParts3D frame (+X patient left, +Y posterior, +Z superior),
the cameras that frame a mesh in them, and the words that say what a view shows (pure
NumPy)."""
from __future__ import annotations

import numpy as np

__all__ = ["FOV_DEG", "VIEWS", "camera_basis", "orientation_lines", "view_basis",
           "view_caption", "fit_camera"]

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


#: ``up`` this close to the view direction (degrees) is taken as parallel to it: under
#: the orbit camera's 1 degree from the pole, so that the view does not turn over as it
#: pitches towards the pole (at 8 degrees it flipped past a pitch of 82)
PARALLEL_DEG = 0.5


def camera_basis(d, up=(0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(d, right, up) unit vectors of a camera that looks along -``d`` (``d`` from the
    target towards the camera) with ``up`` towards the image's top: right = -d x up,
    normalised, and the image's up = right x -d. Where ``up`` is within
    :data:`PARALLEL_DEG` of ``d`` (no right to speak of), anterior (-Y) is the image's
    top instead."""
    d = np.asarray(d, dtype=np.float64)
    d = d / np.linalg.norm(d)
    up = np.asarray(up, dtype=np.float64)
    if abs(np.dot(d, up)) > np.cos(np.radians(PARALLEL_DEG)) * np.linalg.norm(up):
        up = np.array([0.0, -1.0, 0.0])
    right = np.cross(-d, up)
    right /= np.linalg.norm(right)
    return d, right, np.cross(right, -d)


def view_basis(view) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`camera_basis` of a name from :data:`VIEWS`, or of a direction (towards
    the camera) with +Z up."""
    if isinstance(view, str):
        try:
            d, up = VIEWS[view]
        except KeyError:
            raise ValueError(f"unknown view {view!r}; choose from {sorted(VIEWS)}") from None
        return camera_basis(d, up)
    return camera_basis(np.asarray(view, dtype=float).reshape(3))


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
    looks, lies = orientation_lines(*view_basis(view))
    name = f"{view} view" if isinstance(view, str) else "view"
    return f"{name}, {looks}\n{lies}"


#: a mesh kept clear of the caption box may be drawn down to this fraction of the size
#: it has over the whole image; where the box leaves too little room for that (a small
#: image, a long caption), it is framed over the whole image, under the box
MIN_CLEAR_SCALE = 0.5
#: the camera shifts tried across their feasible range, framing round a box
_SHIFT_STEPS = 65


def fit_camera(points: np.ndarray, view, aspect: float, fill: float,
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
    d, right, up = view_basis(view)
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
