"""Anatomical regions of the diaphragm, as per-vertex integer labels.

Regions are data: every mesh (procedural or prepared from BodyParts3D) carries one
label per vertex. The simulator derives from them which vertices are kinematic
(attachments, inverse mass 0) and which edges belong to the central tendon or to
muscle (and so which CDM relaxation count applies, thesis section 8.1).

Frame (BodyParts3D, millimetres): +X patient left, +Y posterior, +Z superior.
"""
from __future__ import annotations

import numpy as np

MUSCLE = 0
CENTRAL_TENDON = 1
STERNAL = 2
LUMBAR = 3
#: Ribs whose inner surfaces carry the costal attachment (SPEC section 1).
COSTAL_RIBS = (7, 8, 9, 10, 11, 12)
SIDES = ("R", "L")


def costal_region(side: str, rib: int) -> int:
    """Region id of the costal attachment of ``rib`` (7-12) on ``side`` ('R' or 'L')."""
    if side not in SIDES or rib not in COSTAL_RIBS:
        raise ValueError(f"no costal region for side={side!r} rib={rib!r}")
    return 4 + SIDES.index(side) * len(COSTAL_RIBS) + COSTAL_RIBS.index(rib)


REGION_NAMES: tuple[str, ...] = (
    "muscle",
    "central_tendon",
    "sternal",
    "lumbar",
    *(f"costal_{s}{r}" for s in SIDES for r in COSTAL_RIBS),
)
N_REGIONS = len(REGION_NAMES)
REGION_IDS = {name: i for i, name in enumerate(REGION_NAMES)}
COSTAL_IDS = tuple(costal_region(s, r) for s in SIDES for r in COSTAL_RIBS)


def costal_side_rib(region_id: int) -> tuple[str, int]:
    """Inverse of :func:`costal_region`."""
    k = int(region_id) - 4
    if not 0 <= k < len(SIDES) * len(COSTAL_RIBS):
        raise ValueError(f"region {region_id} is not a costal attachment")
    return SIDES[k // len(COSTAL_RIBS)], COSTAL_RIBS[k % len(COSTAL_RIBS)]


def is_attachment(region: np.ndarray) -> np.ndarray:
    """True where a vertex is moved kinematically (sternal, lumbar, costal)."""
    region = np.asarray(region)
    return (region == STERNAL) | (region == LUMBAR) | (region >= min(COSTAL_IDS))


#: Tissue of an edge, for stiffness and relaxation counts.
TISSUE_MUSCLE = 0
TISSUE_TENDON = 1
TISSUE_NAMES = ("muscle", "tendon")

#: Colours (RGB in 0..1) used when rendering by region.
REGION_COLOURS = np.array(
    [
        (0.78, 0.30, 0.28),  # muscle: red-brown
        (0.93, 0.92, 0.85),  # central tendon: off-white
        (0.20, 0.55, 0.95),  # sternal: blue
        (0.25, 0.80, 0.35),  # lumbar: green
        # costal R7..R12 then L7..L12: yellow to orange, lighter on the left
        *[(1.0, 0.85 - 0.08 * i, 0.10) for i in range(6)],
        *[(0.95, 0.55 - 0.05 * i, 0.85) for i in range(6)],
    ],
    dtype=np.float32,
)
assert len(REGION_COLOURS) == N_REGIONS
