#!/usr/bin/env python
"""Do the answers hinge on the numerics? Dome excursion against mesh size, dt and the
relaxation counts, for one preset on the procedural mesh (prints a markdown table).

    python scripts/numerics_check.py --preset quiet_breathing
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from taichi_diaphragm import Simulation, load_preset  # noqa: E402
from taichi_diaphragm.mesh.procedural import generate_diaphragm  # noqa: E402
from taichi_diaphragm.runner import per_breath, record  # noqa: E402


def excursion(mesh, params, breaths: int = 2) -> tuple[float, float, float]:
    """(right, left, displaced volume) ranges over the last complete breath."""
    sim = Simulation(mesh, params, arch="cpu", warn=lambda *_: None)
    b = per_breath(record(sim, breaths), params.breathing.period)[-1]
    return (b["dome_right_dz_mm_range"], b["dome_left_dz_mm_range"],
            b["displaced_volume_mL_range"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="quiet_breathing")
    ap.add_argument("--sizes", type=int, nargs="+", default=[2000, 6000, 25000])
    ap.add_argument("--dt", type=float, default=0.0025, help="dt for the size series")
    args = ap.parse_args()
    print("| case | vertices | dt (s) | relaxations (muscle/tendon) | right (mm) | left (mm) "
          "| displaced (mL) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    meshes = {n: generate_diaphragm(n) for n in args.sizes}
    for n, mesh in meshes.items():
        p = load_preset(args.preset)
        p.solver.dt = args.dt
        r, l, v = excursion(mesh, p)
        print(f"| size | {mesh.n_vertices} | {args.dt:g} | 2/5 | {r:.2f} | {l:.2f} | {v:.0f} |")
    mesh = meshes[sorted(meshes)[len(meshes) // 2]]
    for dt in (0.005, 0.0025):
        p = load_preset(args.preset)
        p.solver.dt = dt
        r, l, v = excursion(mesh, p)
        print(f"| dt | {mesh.n_vertices} | {dt:g} | 2/5 | {r:.2f} | {l:.2f} | {v:.0f} |")
    for nm, nt in ((1, 1), (10, 20)):
        p = load_preset(args.preset)
        p.tissues.muscle.relaxations, p.tissues.tendon.relaxations = nm, nt
        r, l, v = excursion(mesh, p)
        print(f"| relaxations | {mesh.n_vertices} | {p.solver.dt:g} | {nm}/{nt} | {r:.2f} | "
              f"{l:.2f} | {v:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
