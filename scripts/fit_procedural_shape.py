"""Offline fit of the procedural diaphragm shape against BodyParts3D FJ3131.

Fits, for the star-shaped parametrisation of ``taichi_diaphragm.mesh.procedural``:
  1. ``RIM_PHI_COEF``: Fourier series of the rim elevation phi_rim(theta) seen from
     ``CENTRE``, least squares over the real rim vertices (where the superior and
     inferior sheets meet), crura excluded;
  2. ``LOGR_COEF``: log r(theta, s) over the real superior-sheet vertices (crura
     excluded), ridge-regularised least squares.
and rewrites the ``# BEGIN FITTED`` ... ``# END FITTED`` block of procedural.py.

Run:  python scripts/fit_procedural_shape.py [--dry-run]
"""
from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "meshes" / "bodyparts3d"
MODULE = ROOT / "taichi_diaphragm" / "mesh" / "procedural.py"

CENTRE = np.array([0.0, -135.0, 1040.0])
RIM_ORDER = 12
LOGR_J, LOGR_K = 10, 8
RIDGE = 1e-4


def crura_mask(V: np.ndarray) -> np.ndarray:
    """Real vertices on the crura (hanging below the posterior notch)."""
    return (V[:, 2] < 1096) & (np.abs(V[:, 0]) < 32) & (V[:, 1] < -84) & (V[:, 1] > -130)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dry-run", action="store_true")
    args = ap.parse_args()
    from taichi_diaphragm.mesh.procedural import fourier_basis, logr_basis

    m = trimesh.load(DATA / "diaphragm_FJ3131_6k.ply", process=False)
    sup = np.load(DATA / "diaphragm_FJ3131_6k_face_is_superior.npy")
    V, F = np.asarray(m.vertices), np.asarray(m.faces)
    vs = np.zeros(len(V), bool)
    vs[F[sup].ravel()] = True
    vi = np.zeros(len(V), bool)
    vi[F[~sup].ravel()] = True
    crura = crura_mask(V)
    rim = vs & vi & ~crura
    d = V - CENTRE
    theta = np.arctan2(d[:, 1], d[:, 0])
    phi = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))
    r = np.linalg.norm(d, axis=1)

    # 1. rim elevation: lower envelope-ish least squares (rim vertices, weighted evenly in theta)
    A = fourier_basis(theta[rim], RIM_ORDER)
    rim_coef = np.linalg.lstsq(A, phi[rim], rcond=None)[0]
    res = A @ rim_coef - phi[rim]
    print(f"rim fit: {rim.sum()} vertices, rms {np.degrees(np.sqrt(np.mean(res**2))):.2f} deg")

    # 2. log r over superior vertices
    phr = fourier_basis(theta, RIM_ORDER) @ rim_coef
    s = (0.5 * np.pi - phi) / (0.5 * np.pi - phr)
    use = vs & ~crura & (s <= 1.0)
    s_use = np.clip(s[use], 0, 1)
    B = logr_basis(theta[use], s_use, LOGR_J, LOGR_K)
    lam = RIDGE * len(B)
    coef = np.linalg.solve(B.T @ B + lam * np.eye(B.shape[1]), B.T @ np.log(r[use]))
    res = np.exp(B @ coef) - r[use]
    print(f"log r fit: {use.sum()} vertices, rms radial {np.sqrt(np.mean(res**2)):.2f} mm, "
          f"mean |res| {np.mean(np.abs(res)):.2f} mm")

    def arr(a):
        return "np.array([\n    " + ",\n    ".join(
            ", ".join(f"{x:.8g}" for x in a[i:i + 6]) for i in range(0, len(a), 6)) + ",\n])"

    block = (
        "# BEGIN FITTED\n"
        f"CENTRE = np.array([{CENTRE[0]:.1f}, {CENTRE[1]:.1f}, {CENTRE[2]:.1f}])\n"
        f"RIM_ORDER = {RIM_ORDER}\n"
        f"RIM_PHI_COEF = {arr(rim_coef)}\n"
        f"LOGR_J = {LOGR_J}\n"
        f"LOGR_K = {LOGR_K}\n"
        f"LOGR_COEF = {arr(coef)}\n"
        "# END FITTED"
    )
    if args.dry_run:
        print(block)
        return
    src = MODULE.read_text()
    new = re.sub(r"# BEGIN FITTED.*?# END FITTED", lambda _: block, src, flags=re.S)
    MODULE.write_text(new)
    print(f"rewrote the FITTED block of {MODULE}")


if __name__ == "__main__":
    main()
