"""Procedural two-sheet diaphragm in the BodyParts3D frame (pure NumPy).

Shape model
-----------
The thoracic (top) surface of the domes is a star-shaped parametric surface seen from
an interior point ``CENTRE`` (below the domes, in the middle of the costal ring)::

    P(theta, s) = CENTRE + r(theta, s) * (cos(phi) cos(theta), cos(phi) sin(theta), sin(phi))
    phi(theta, s) = pi/2 - s * (pi/2 - phi_rim(theta))

``theta`` is the azimuth around the vertical axis (0 = +X patient left, -90 deg =
anterior, +90 deg = posterior), ``s`` runs from 0 at the top (pole) to 1 at the costal
margin (the rim).  ``phi_rim(theta)`` (elevation of the rim as seen from ``CENTRE``) is a
Fourier series: it is low laterally (the skirt / zone of apposition reaches far down),
high anteriorly (xiphoid) and highest at the posterior notch where the spine is.
``log r(theta, s)`` is a Fourier (theta) x polynomial (s) series; the right dome being
higher and larger than the left, the anterior/posterior asymmetry and the central
depression under the heart all come out of these coefficients.  The two crura are
strips hanging from the rim of the posterior notch down to the lumbar spine (the right
crus longer); their top row *is* the rim of the sheet, so each sheet is one piece.

All numbers in the ``FITTED`` block were fitted offline (``scripts/fit_procedural_shape.py``)
against BodyParts3D FJ3131 (``diaphragm_FJ3131_6k.ply``); the real mesh is never read
here.

Meshing
-------
Concentric rings of constant ``s`` (spaced evenly in mean meridian arc length), each
with as many vertices as its 3D length divided by the target edge length ``h``, spaced
evenly in arc length; neighbouring rings are zipped into triangles (vectorised merge of
the two rings' angular order).  ``h`` follows from the requested vertex count.  The
bottom (abdominal) sheet is the top sheet offset by ``thickness_mm`` along the inward
vertex normal, with the same connectivity and reversed faces: two separate open
surfaces, no edge between them; the sheets are tied by :func:`linking.link_sheets`.

Regions (both sheets carry the labels of their (theta, s) position)
-------------------------------------------------------------------
* central tendon: a boomerang (trefoil-like band) around the posterior notch, slightly
  anterior of the dome centre: vertices within a half-width (tapering towards the
  tips) of a circular arc centred behind the centre, and on the upper dome.  The rule
  targets 25-35 % of the top-sheet area (about 30 % at the default size).
* costal R7..R12 / L7..L12: the outermost rim band (ring(s) within ``ATTACH_BAND_MM`` of
  the rim, at least one ring), split by arc length along the rim per side (sign of X),
  rib 7 next to the sternal part, rib 12 posterolateral, with gaps of free muscle.
* sternal: rim band within ``STERNAL_HALF_MM`` of the anterior midline.
* lumbar: the lowest ``LUMBAR_FRACTION`` of each crus strip (at least two rows).
* loaded (where the breath load acts): the top-sheet domes inside the rim band whose
  outward normal points cranially by at least ``LOAD_MIN_NORMAL_Z`` (within about 70
  degrees of horizontal): the part under the lungs, not the zone of apposition.
* muscle: everything else, including gaps of at least ``max(GAP_EDGES*h, GAP_MIN_MM)``
  along the rim between attachment groups, and the rings between the rim band and the
  tendon, which stops at ``TENDON_MAX_S`` (next to the sternum that leaves about 11 mm).
"""
from __future__ import annotations

import numbers
import time

import numpy as np

from .. import regions as R
from .bundle import BOTTOM, TOP, DiaphragmMesh
from .geometry import vertex_normals

#: the breath load acts where the top sheet faces the lungs: normal z >= this
LOAD_MIN_NORMAL_Z = 0.35

# ---------------------------------------------------------------------------------
# Shape constants (mm, radians, BodyParts3D frame).  The FITTED block is rewritten by
# scripts/fit_procedural_shape.py; do not edit it by hand.
# BEGIN FITTED
CENTRE = np.array([0.0, -135.0, 1040.0])
RIM_ORDER = 12
RIM_PHI_COEF = np.array([
    0.31538255, 0.032400343, -0.22093752, -0.65745317, 0.03246514, -0.028855384,
    -0.15927364, 0.16623261, -0.030368909, 0.038405051, 0.16177864, -0.042942844,
    0.042936933, -0.021841355, -0.017895894, 0.012474971, -0.00675796, 0.0026927679,
    0.0093285095, -0.00058876055, -0.006540438, 0.0075229514, 0.0082283035, -0.011447226,
    0.0064994457,
])
LOGR_J = 10
LOGR_K = 8
LOGR_COEF = np.array([
    4.9251316, 0.47679835, -0.61583717, -0.42313094, -0.04860747, 0.17562233,
    0.21132735, 0.10263529, -0.096732727, 0, -0.4021512, 0.4865681,
    0.29715796, -0.0021856672, -0.16024615, -0.17136574, -0.084298345, 0.055096481,
    0, -0.061615206, -0.093617264, 0.019791512, 0.078115757, 0.073837089,
    0.031883059, -0.026139497, -0.08628236, 0, 0.42666719, -0.34361489,
    -0.39674227, -0.18170121, 0.030190117, 0.15051595, 0.17189111, 0.11303447,
    0, -0.21031073, 0.22541061, 0.21389057, 0.039656919, -0.093722705,
    -0.13138215, -0.0821392, 0.028565059, 0, 0.099159067, 0.0072089299,
    -0.16235428, -0.13470977, -0.032051155, 0.054467166, 0.090152482, 0.071611471,
    0, 0.049896596, 0.22965484, 0.029338621, -0.065849331, -0.070524151,
    -0.038724921, -0.0034751922, 0.020690588, 0, 0.060152579, -0.26983283,
    -0.060158896, 0.11354605, 0.16573684, 0.12101547, 0.017106718, -0.11678453,
    0, 0.11757703, -0.026705167, -0.16928256, -0.15714498, -0.067111087,
    0.032271124, 0.10757609, 0.14841363, 0, -0.066232684, 0.005282796,
    0.0931787, 0.10673276, 0.06412906, -0.0020237825, -0.069781951, -0.1280311,
    0, 0.051598452, -0.039286733, -0.059550035, -0.003071513, 0.043558415,
    0.046566754, 0.0051228516, -0.069974731, 0, -0.13014945, 0.088378182,
    0.17035662, 0.081187101, -0.024567623, -0.078009981, -0.068433565, -0.0077961992,
    0, -0.020346763, -0.020124387, 0.04240304, 0.068013344, 0.054481888,
    0.016015441, -0.034864768, -0.089834637, 0, 0.0060184136, 0.015362206,
    -0.0025175919, -0.025669059, -0.035760334, -0.025333677, 0.0041130093, 0.047469196,
    0, -0.061363786, -0.03392627, 0.077832662, 0.069299702, 0.01754391,
    -0.022375926, -0.032080469, -0.01200147, 0, 0.047951601, 0.1083882,
    -0.047813066, -0.11626533, -0.098898914, -0.039099969, 0.032316823, 0.099502826,
    0, -0.069328649, 0.064806909, 0.080777267, 0.019504373, -0.038598711,
    -0.058763993, -0.037048216, 0.018235137, 0, 0.032597197, -0.019191961,
    -0.062839134, -0.025388869, 0.023530041, 0.046204581, 0.034165838, -0.008074044,
    0, -0.012425502, 0.087686001, 0.043395394, -0.025919173, -0.06118135,
    -0.055444766, -0.018329154, 0.03863401, 0, 0.060304955, -0.20375209,
    -0.10908896, 0.034388242, 0.11332413, 0.11227601, 0.047847523, -0.05842251,
    0, 0.062219474, 0.0032356934, -0.085386198, -0.075099097, -0.026456109,
    0.020044633, 0.049768623, 0.060932053,
])
# END FITTED

#: Crura: rim window (theta range, radians) where the strip hangs from the posterior
#: notch, tip position (mm) at the lumbar spine, and tip width relative to the top.
CRUS_RIGHT = dict(theta=(np.radians(100.0), np.radians(114.0)),
                  tip=np.array([-8.0, -111.0, 987.0]), taper=0.55)
CRUS_LEFT = dict(theta=(np.radians(66.0), np.radians(80.0)),
                 tip=np.array([15.0, -107.0, 1025.0]), taper=0.55)

#: Region rules.
ATTACH_BAND_MM = 4.0      #: depth of the rim attachment band
GAP_EDGES = 2.5           #: free-muscle gap between attachment groups, in edge lengths
GAP_MIN_MM = 6.0          #: ... and at least this many mm
STERNAL_HALF_MM = 14.0    #: sternal attachment half-width along the rim
LUMBAR_FRACTION = 0.18    #: lowest fraction of each crus that is lumbar attachment
#: Costal rim span per side: from the sternal part to this azimuth (posterolateral,
#: before the posterior arches over the kidneys/psoas and the notch).
COSTAL_END_THETA_L = np.radians(35.0)
COSTAL_END_THETA_R = np.radians(145.0)
#: Central tendon boomerang: arc centre (x, y), radius, angular half-span (around the
#: anterior direction), half-width at the middle and at the tips (mm).
TENDON_ARC_CENTRE = np.array([-3.0, -95.0])
TENDON_ARC_RADIUS = 58.0
TENDON_HALF_SPAN = np.radians(95.0)
TENDON_HALF_WIDTH = (56.0, 40.0)
TENDON_MAX_S = 0.85       #: the tendon stays on the upper dome (s below this)
SMOOTH_ITERATIONS = 12
#: the sizes generate_diaphragm makes: 1M vertices take about 30 s and 1 GB to generate,
#: 4M about four times that
MIN_VERTICES, MAX_VERTICES = 500, 4_000_000
#: Vertices obtained per vertex asked of the lattice estimate (rings round down; measured
#: 0.91-0.95 over 2k-200k); dividing by it brings the count within a few percent.
COUNT_CALIBRATION = 0.93


# ----------------------------------------------------------------------- shape model
def fourier_basis(theta: np.ndarray, order: int) -> np.ndarray:
    """(n, 2*order+1): 1, cos(theta), sin(theta), ..., cos(order theta), sin(order theta).

    The harmonics by angle addition from the first, cos((j+1) t) = cos(j t) cos t -
    sin(j t) sin t and sin((j+1) t) = sin(j t) cos t + cos(j t) sin t: two trigonometric
    calls instead of 2 x order (a 1M-vertex mesh spent most of its generation in them),
    within a few ulp of np.cos(j theta) at these orders."""
    theta = np.asarray(theta, dtype=np.float64)
    out = np.empty((2 * order + 1,) + theta.shape)  # rows, then one transposed view
    out[0] = 1.0
    if order >= 1:
        c1, s1 = np.cos(theta), np.sin(theta)
        out[1], out[2] = c1, s1
        for j in range(2, order + 1):
            c, s = out[2 * j - 3], out[2 * j - 2]
            out[2 * j - 1] = c * c1 - s * s1
            out[2 * j] = s * c1 + c * s1
    return np.moveaxis(out, 0, -1)


def logr_basis(theta: np.ndarray, s: np.ndarray, J: int = LOGR_J, K: int = LOGR_K) -> np.ndarray:
    """(n, (2J+1)(K+1)) basis of log r: Fourier(theta) x s**k; angular terms vanish at the pole."""
    f = fourier_basis(theta, J)                          # (n, 2J+1)
    sp = np.asarray(s, dtype=np.float64)[..., None] ** np.arange(K + 1)  # (n, K+1)
    b = f[..., :, None] * sp[..., None, :]               # (n, 2J+1, K+1)
    b[..., 1:, 0] = 0.0                                   # regular at s = 0
    return b.reshape(*b.shape[:-2], -1)


def _logr_eval(theta: np.ndarray, s: np.ndarray, coef: np.ndarray) -> np.ndarray:
    """log r = sum_k s**k (Fourier(theta) . C[:, k]), the same as logr_basis @ coef
    but without the (n, (2J+1)(K+1)) matrix (Horner in s)."""
    C = np.asarray(coef).reshape(2 * LOGR_J + 1, LOGR_K + 1)
    shape = np.shape(theta)
    th = np.ravel(theta)
    sv = np.ravel(s)
    out = np.empty(th.shape)
    for a in range(0, len(th), 200_000):
        f = fourier_basis(th[a:a + 200_000], LOGR_J)
        g = f @ C                                           # (n, K+1)
        g[:, 0] = C[0, 0]                                   # angular terms vanish at s=0
        acc = g[:, LOGR_K].copy()
        ss = sv[a:a + 200_000]
        for k in range(LOGR_K - 1, -1, -1):
            acc = acc * ss + g[:, k]
        out[a:a + 200_000] = acc
    return out.reshape(shape)


def rim_phi(theta: np.ndarray, coef: np.ndarray | None = None) -> np.ndarray:
    coef = RIM_PHI_COEF if coef is None else coef
    return fourier_basis(theta, (len(coef) - 1) // 2) @ coef


def surface_point(theta: np.ndarray, s: np.ndarray, rim_coef=None, logr_coef=None,
                  centre=None) -> np.ndarray:
    """Top-sheet dome point(s) at (theta, s); broadcasting over equal shapes."""
    theta = np.asarray(theta, dtype=np.float64)
    s = np.asarray(s, dtype=np.float64)
    centre = CENTRE if centre is None else centre
    logr_coef = LOGR_COEF if logr_coef is None else logr_coef
    phi = 0.5 * np.pi - s * (0.5 * np.pi - rim_phi(theta, rim_coef))
    r = np.exp(_logr_eval(theta, s, logr_coef))
    c = np.cos(phi)
    return centre + (r * np.stack([c * np.cos(theta), c * np.sin(theta), np.sin(phi)], -1).T).T


# --------------------------------------------------------------------------- meshing
def _ring_arclength(theta0: float, s: float, n_samples: int):
    """Sample the ring at s over [theta0, theta0 + 2 pi): thetas, cumulative length, total."""
    th = theta0 + np.linspace(0.0, 2 * np.pi, n_samples + 1)
    p = surface_point(th, np.full_like(th, s))
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    return th, cum, cum[-1]


def _zip_rings(ia: np.ndarray, ta: np.ndarray, ib: np.ndarray, tb: np.ndarray) -> np.ndarray:
    """Triangles between two closed rings (vertex ids ``ia``/``ib`` at increasing angles
    ``ta``/``tb`` within one turn). Orientation: (a_i, b_j, a_i+1) / (a_i, b_j, b_j+1)."""
    na, nb = len(ia), len(ib)
    two_pi = 2 * np.pi
    ea = 0.5 * (ta + np.concatenate([ta[1:], [ta[0] + two_pi]]))   # a_i -> a_i+1
    eb = 0.5 * (tb + np.concatenate([tb[1:], [tb[0] + two_pi]]))
    sigma = ea[-1] - two_pi                                        # current a is a_0
    ea_m = sigma + np.mod(ea - sigma, two_pi)
    eb_m = sigma + np.mod(eb - sigma, two_pi)
    d = np.abs(np.angle(np.exp(1j * (tb - sigma))))
    j0 = int(np.argmin(d))
    ang = np.concatenate([ea_m, eb_m])
    is_a = np.concatenate([np.ones(na, bool), np.zeros(nb, bool)])
    # order events; a's wrap event (ea_m[-1] == sigma + 2 pi mod) sorts last
    ea_m[-1] = sigma + two_pi
    ang[:na] = ea_m
    # b events: which b index advances at each b event, starting from j0
    b_events_order = np.argsort(eb_m, kind="stable")
    o = np.argsort(ang, kind="stable")
    isa = is_a[o]
    ci = np.cumsum(isa) - isa                    # a advances done before this event
    cj = np.cumsum(~isa) - (~isa)
    # the k-th b event (in angular order) advances from b_{j0+k}; check consistency
    i0 = ci % na
    i1 = (ci + 1) % na
    j = (j0 + cj) % nb
    j1 = (j0 + cj + 1) % nb
    del b_events_order
    tri_a = np.stack([ia[i0], ib[j], ia[i1]], 1)
    tri_b = np.stack([ia[i0], ib[j], ib[j1]], 1)
    return np.where(isa[:, None], tri_a, tri_b)


def _build_top(n_top: int):
    """Top-sheet vertices, faces, per-vertex (theta, s, ring, crus id, crus row fraction)."""
    # --- coarse survey: meridian lengths and area
    th = np.linspace(-np.pi, np.pi, 181)[:-1]
    ss = np.linspace(0.0, 1.0, 97)
    T, S = np.meshgrid(th, ss, indexing="ij")
    P = surface_point(T.ravel(), S.ravel()).reshape(len(th), len(ss), 3)
    mer = np.linalg.norm(np.diff(P, axis=1), axis=2)           # (nth, ns-1)
    mean_cum = np.concatenate([[0.0], np.cumsum(mer.mean(0))])
    circ = np.linalg.norm(P - np.roll(P, -1, axis=0), axis=2).sum(0)   # per s
    area_dome = np.trapezoid(circ, mean_cum)
    area_crura = 0.0
    for crus in (CRUS_RIGHT, CRUS_LEFT):
        a, b = crus["theta"]
        pa, pb = surface_point(np.array([a, b]), np.array([1.0, 1.0]))
        width = np.linalg.norm(pa - pb)
        length = np.linalg.norm(0.5 * (pa + pb) - crus["tip"])
        area_crura += width * length * 0.5 * (1 + crus["taper"])
    area = area_dome + area_crura
    h = np.sqrt(2.0 * area / (np.sqrt(3.0) * n_top))            # equilateral lattice
    n_rings = max(3, int(round(mean_cum[-1] / h)))
    # rings evenly spaced in mean meridian arc length
    s_rings = np.interp(np.linspace(0, mean_cum[-1], n_rings + 1), mean_cum, ss)[1:]
    verts = [surface_point(np.array([0.0]), np.array([0.0]))]
    vth, vs, vring = [np.zeros(1)], [np.zeros(1)], [np.zeros(1, np.int32)]
    faces = []
    prev_ids, prev_th = np.array([0]), None
    n_so_far = 1
    theta0 = -np.pi
    for k, s in enumerate(s_rings):
        ns = max(720, 4 * int(circ.max() / h))
        tt, cum, tot = _ring_arclength(theta0, s, ns)
        n = max(6, int(round(tot / h)))
        offset = 0.5 if k % 2 else 0.0
        targets = (np.arange(n) + offset) / n * tot
        thk = np.interp(targets, cum, tt)
        ids = n_so_far + np.arange(n)
        p = surface_point(thk, np.full(n, s))
        verts.append(p)
        vth.append(thk)
        vs.append(np.full(n, s))
        vring.append(np.full(n, k + 1, np.int32))
        if prev_th is None:
            faces.append(np.stack([np.zeros(n, int), ids, np.roll(ids, -1)], 1))
        else:
            faces.append(_zip_rings(prev_ids, prev_th - theta0, ids, thk - theta0))
        prev_ids, prev_th = ids, thk
        n_so_far += n
    rim_ids, rim_th = prev_ids, prev_th
    V = np.concatenate(verts)
    F = np.concatenate(faces)
    vth = np.concatenate(vth)
    vs = np.concatenate(vs)
    vring = np.concatenate(vring)
    crus_id = np.full(len(V), -1, np.int8)
    crus_t = np.zeros(len(V))
    # --- crura strips hanging from the rim
    extra_v, extra_f, extra_meta = [], [], []
    for ci, crus in enumerate((CRUS_RIGHT, CRUS_LEFT)):
        a, b = crus["theta"]
        sel = np.nonzero((rim_th >= a) & (rim_th <= b))[0]
        if len(sel) < 2:                                       # very coarse: take 2
            c = np.argmin(np.abs(rim_th - 0.5 * (a + b)))
            sel = np.array([c, (c + 1) % len(rim_ids)])
        top_ids = rim_ids[sel]
        top = V[top_ids]
        mid = top.mean(0)
        length = np.linalg.norm(crus["tip"] - mid)
        nrow = max(3, int(round(length / (h * np.sqrt(3) / 2))))
        t = np.arange(1, nrow + 1) / nrow
        tipc = crus["tip"] + (top - mid) * crus["taper"]        # (m, 3)
        # smooth (cubic Hermite-like) path: leave the rim going down, end vertical
        w = t[:, None, None]
        pts = (1 - w) * top[None] + w * tipc[None]
        sag = (np.sin(np.pi * t) * 0.0)[:, None, None]
        pts = pts + sag
        m = len(top_ids)
        ids = n_so_far + np.arange(nrow * m).reshape(nrow, m)
        grid = np.vstack([top_ids[None], ids])                  # (nrow+1, m)
        q00, q01 = grid[:-1, :-1], grid[:-1, 1:]
        q10, q11 = grid[1:, :-1], grid[1:, 1:]
        f1 = np.stack([q00, q01, q10], -1).reshape(-1, 3)
        f2 = np.stack([q01, q11, q10], -1).reshape(-1, 3)
        extra_v.append(pts.reshape(-1, 3))
        extra_f.append(np.concatenate([f1, f2]))
        extra_meta.append((ci, np.repeat(t, m)))
        n_so_far += nrow * m
    for (ci, tt_), pv in zip(extra_meta, extra_v):
        crus_id = np.concatenate([crus_id, np.full(len(pv), ci, np.int8)])
        crus_t = np.concatenate([crus_t, tt_])
    V = np.concatenate([V] + extra_v)
    vth = np.concatenate([vth] + [np.full(len(p), np.nan) for p in extra_v])
    vs = np.concatenate([vs] + [1.0 + tt for _, tt in extra_meta])
    vring = np.concatenate([vring] + [np.full(len(p), -1, np.int32) for p in extra_v])
    V, vth, vs = _relax_dome(V, F, vth, vs, movable=np.arange(len(V)) < rim_ids[0],
                             iterations=SMOOTH_ITERATIONS)
    dome_F = F
    # orientation: dome faces must point away from CENTRE (outward / cranial)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    out = V[F].mean(1) - CENTRE
    if np.sum(np.einsum("ij,ij->i", fn, out) > 0) < 0.5 * len(F):
        dome_F = F[:, ::-1]
    crus_F = []
    dome_edges = {(int(u), int(v)) for u, v in
                  dome_F[np.isin(dome_F, rim_ids).sum(1) >= 2][:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)}
    for f in extra_f:
        # the strip shares a rim edge with the dome; it must run the other way there
        e = f[0, :2]   # f1 of first quad: (rim_c, rim_c+1, ...)
        if (int(e[0]), int(e[1])) in dome_edges:
            f = f[:, ::-1]
        crus_F.append(f)
    F = np.concatenate([dome_F] + crus_F).astype(np.int32)
    info = dict(h=h, n_rings=n_rings, area=area, rim_ids=rim_ids, rim_th=rim_th,
                theta=vth, s=vs, ring=vring, crus_id=crus_id, crus_t=crus_t)
    return V, F, info


def _relax_dome(V, F, th, s, movable, iterations):
    """Tangential relaxation in parameter space: move each movable vertex towards the
    mean of its neighbours, mapped back through the 2x2 Jacobian of the surface so
    that vertices stay exactly on P(theta, s).  Pole and rim ring stay fixed."""
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    deg = np.bincount(e.ravel(), minlength=len(V)).astype(np.float64)
    mv = movable.copy()
    mv[0] = False
    idx = np.nonzero(mv)[0]
    eps = 1e-5
    th, s = th.copy(), s.copy()
    for _ in range(iterations):
        acc = np.stack([np.bincount(e[:, 0], V[e[:, 1], c], len(V))
                        + np.bincount(e[:, 1], V[e[:, 0], c], len(V)) for c in range(3)], 1)
        dx = (acc[idx] / deg[idx, None] - V[idx]) * 0.6
        t_, s_ = th[idx], s[idx]
        p0 = V[idx]
        jt = (surface_point(t_ + eps, s_) - p0) / eps
        js = (surface_point(t_, s_ + eps) - p0) / eps
        a11 = np.einsum("ij,ij->i", jt, jt)
        a12 = np.einsum("ij,ij->i", jt, js)
        a22 = np.einsum("ij,ij->i", js, js)
        b1 = np.einsum("ij,ij->i", jt, dx)
        b2 = np.einsum("ij,ij->i", js, dx)
        det = a11 * a22 - a12 ** 2
        ok = det > 1e-12
        dt = np.where(ok, (a22 * b1 - a12 * b2) / np.where(ok, det, 1), 0.0)
        ds = np.where(ok, (a11 * b2 - a12 * b1) / np.where(ok, det, 1), 0.0)
        # keep steps small (no fold-over) and s inside the domain
        ds = np.clip(ds, -0.02, 0.02)
        dt = np.clip(dt, -0.05, 0.05)
        th[idx] = t_ + dt
        s[idx] = np.clip(s_ + ds, 1e-4, 0.9999)
        V[idx] = surface_point(th[idx], s[idx])
    return V, th, s


def _rim_arclength(V, rim_ids):
    p = V[rim_ids]
    seg = np.linalg.norm(p - np.roll(p, 1, axis=0), axis=1)
    seg[0] = 0.0
    return np.cumsum(seg)   # increasing with rim_th, starting at theta = -pi


def _regions(V: np.ndarray, info: dict) -> tuple[np.ndarray, np.ndarray]:
    n = len(V)
    h = info["h"]
    region = np.full(n, R.MUSCLE, np.int16)
    s, ring, crus_id, crus_t = info["s"], info["ring"], info["crus_id"], info["crus_t"]
    n_rings = info["n_rings"]
    gap = max(GAP_EDGES * h, GAP_MIN_MM)
    # --- central tendon (dome vertices only)
    dome = crus_id < 0
    d = V[:, :2] - TENDON_ARC_CENTRE
    rho = np.hypot(d[:, 0], d[:, 1])
    ang = np.arctan2(d[:, 1], d[:, 0])
    rel = np.angle(np.exp(1j * (ang + 0.5 * np.pi)))     # 0 = anterior of the arc centre
    u = np.clip(np.abs(rel) / TENDON_HALF_SPAN, 0.0, 1.0)
    hw = TENDON_HALF_WIDTH[0] + (TENDON_HALF_WIDTH[1] - TENDON_HALF_WIDTH[0]) * u ** 2
    on_arc = np.abs(rel) <= TENDON_HALF_SPAN
    d_tip = np.hypot(rho - TENDON_ARC_RADIUS, 0.0)
    # rounded tips: distance to the arc end points beyond the span
    end_ang = -0.5 * np.pi + np.sign(rel) * TENDON_HALF_SPAN
    ends = TENDON_ARC_CENTRE + TENDON_ARC_RADIUS * np.stack([np.cos(end_ang), np.sin(end_ang)], 1)
    dist = np.where(on_arc, np.abs(rho - TENDON_ARC_RADIUS), np.linalg.norm(V[:, :2] - ends, axis=1))
    del d_tip
    tendon = dome & (dist <= hw) & (s <= TENDON_MAX_S)
    region[tendon] = R.CENTRAL_TENDON
    # --- rim band
    rim_ids, rim_th = info["rim_ids"], info["rim_th"]
    # rings whose s is within ATTACH_BAND_MM of the rim (mean meridian spacing = h)
    band_rings = max(1, int(round(ATTACH_BAND_MM / h)) + 1)
    band_rings = min(band_rings, max(1, n_rings // 6))
    in_band = dome & (ring > n_rings - band_rings)
    # every band vertex takes the label of the nearest rim vertex in theta
    order = np.argsort(rim_th)
    rim_th_s = rim_th[order]
    cum = _rim_arclength(V, rim_ids)[order]
    total = cum[-1] + np.linalg.norm(V[rim_ids[order[0]]] - V[rim_ids[order[-1]]])
    th_b = info["theta"][in_band]
    pos = np.interp(np.mod(th_b + np.pi, 2 * np.pi) - np.pi, rim_th_s, cum, period=None)
    lab = np.full(len(th_b), R.MUSCLE, np.int16)
    # anterior midline position along the rim (theta = -pi/2)
    s_ant = np.interp(-0.5 * np.pi, rim_th_s, cum)
    s_endL = np.interp(COSTAL_END_THETA_L, rim_th_s, cum)
    s_endR = np.interp(COSTAL_END_THETA_R, rim_th_s, cum)
    # signed arc distance from the anterior midline: + towards patient left (theta up)
    off = pos - s_ant
    lab[np.abs(off) <= STERNAL_HALF_MM] = R.STERNAL
    for side, start, stop, sign in (("L", s_ant, s_endL, 1.0), ("R", s_ant, s_endR - total, -1.0)):
        span0 = STERNAL_HALF_MM + gap                      # first rib starts after the gap
        span1 = abs(stop - start)
        if side == "R":
            span1 = s_ant - (s_endR - total)
        seg = (span1 - span0 - 5 * gap) / 6.0
        x = sign * off if side == "L" else -off
        if side == "R":
            x = np.where(off > 0, -(off - total), -off)    # wrap past theta = -pi
            x = np.where(x > total / 2, x - total, x)
        for k, rib in enumerate(R.COSTAL_RIBS):
            a = span0 + k * (seg + gap)
            m = (x >= a) & (x <= a + seg)
            m &= (V[in_band, 0] < 0) if side == "R" else (V[in_band, 0] >= 0)
            lab[m] = R.costal_region(side, rib)
    region[in_band] = lab
    # --- lumbar: lowest part of each crus
    for ci in (0, 1):
        t = crus_t[crus_id == ci]
        nrow = len(np.unique(t))
        thr = 1.0 - max(LUMBAR_FRACTION, 1.5 / nrow) + 1e-9
        region[(crus_id == ci) & (crus_t >= thr)] = R.LUMBAR
    loaded = dome & (ring <= n_rings - band_rings)
    return region, loaded


def generate_diaphragm(n_vertices: int = 6000, thickness_mm: float = 3.0,
                       link: bool = True) -> DiaphragmMesh:
    """Generate the procedural two-sheet diaphragm with about ``n_vertices`` vertices.

    Args:
        n_vertices: total vertex count (both sheets); the result is within a few percent
            from about 1,000 vertices up; 500 gives 550.
        thickness_mm: distance between the top and bottom sheets.
        link: compute the sheet links (thesis Algorithm 3, :func:`linking.link_sheets`).
    """
    if isinstance(n_vertices, bool) or not isinstance(n_vertices, numbers.Integral):
        raise TypeError(f"n_vertices must be a whole number of vertices, not {n_vertices!r}")
    if not MIN_VERTICES <= n_vertices <= MAX_VERTICES:
        raise ValueError(f"n_vertices={n_vertices} is out of range; use {MIN_VERTICES:,} to "
                         f"{MAX_VERTICES:,} (below about 2,000 the rings leave sliver "
                         "edges that diverge at the presets' dt)")
    if not thickness_mm > 0:
        raise ValueError("thickness_mm must be positive")
    t0 = time.perf_counter()
    Vt, Ft, info = _build_top(int(round(0.5 * n_vertices / COUNT_CALIBRATION)))
    nt = len(Vt)
    vn = vertex_normals(Vt, Ft, weighted=False)
    Vb = Vt - thickness_mm * vn
    V = np.concatenate([Vt, Vb])
    F = np.concatenate([Ft, Ft[:, ::-1] + nt]).astype(np.int32)
    sheet = np.concatenate([np.full(nt, TOP, np.int8), np.full(nt, BOTTOM, np.int8)])
    reg_t, loaded_t = _regions(Vt, info)
    # the lungs rest on the domes, not on the steep skirt apposed to the rib cage
    loaded_t &= vn[:, 2] >= LOAD_MIN_NORMAL_Z
    region = np.concatenate([reg_t, reg_t])
    loaded = np.concatenate([loaded_t, np.zeros(nt, bool)])
    e = np.concatenate([Ft[:, [0, 1]], Ft[:, [1, 2]], Ft[:, [2, 0]]])
    elen = np.linalg.norm(Vt[e[:, 0]] - Vt[e[:, 1]], axis=1)
    meta = dict(
        generator="taichi_diaphragm.mesh.procedural.generate_diaphragm",
        n_vertices_requested=int(n_vertices), thickness_mm=float(thickness_mm),
        n_top=int(nt), n_bottom=int(nt), n_faces=int(len(F)),
        target_edge_mm=float(info["h"]), mean_edge_mm=float(elen.mean()),
        min_edge_mm=float(elen.min()), max_edge_mm=float(elen.max()),
        n_rings=int(info["n_rings"]), top_area_mm2=float(info["area"]),
    )
    links = np.zeros((0, 2), np.int32)
    if link:
        from .linking import link_sheets
        links, frac = link_sheets(V, F, sheet, max_distance=4.0 * thickness_mm)
        meta["linked_fraction"] = float(frac)
        meta["n_links"] = int(len(links))
    meta["seconds"] = round(time.perf_counter() - t0, 3)
    return DiaphragmMesh(vertices=V, faces=F, sheet=sheet, region=region, loaded=loaded,
                         links=links, name="procedural diaphragm",
                         meta=meta)
