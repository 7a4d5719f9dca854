#!/usr/bin/env python
"""Do the answers hinge on the numerics? Dome excursion and muscle strain against mesh
size, dt and the relaxation counts, for one preset on the procedural mesh, with XPBD and
with the thesis's CDM constraints, and with the pressures on the faces (prints a
markdown table).

    python scripts/numerics_check.py --preset quiet_breathing
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from taichi_diaphragm import Simulation, load_preset  # noqa: E402
from taichi_diaphragm.mesh.procedural import generate_diaphragm  # noqa: E402
from taichi_diaphragm.breaths import per_breath  # noqa: E402
from taichi_diaphragm.runner import record  # noqa: E402


def excursion(mesh, params, breaths: int = 2) -> tuple[float, float, float, float]:
    """(right, left, displaced volume, peak mean muscle strain) over the last breath."""
    sim = Simulation(mesh, params, arch="cpu", warn=lambda *_: None)
    rows = record(sim, breaths)
    b = per_breath(rows, params.breathing.period)[-1]
    start = b["start_s"] - 1e-9
    strain = max(r["mean_strain_muscle"] for r in rows if r["time_s"] >= start)
    return (b["dome_right_dz_mm_range"], b["dome_left_dz_mm_range"],
            b["displaced_volume_mL_range"], strain)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="quiet_breathing")
    ap.add_argument("--sizes", type=int, nargs="+", default=[2000, 6000, 25000])
    ap.add_argument("--dt", type=float, default=0.0025, help="dt for the size series")
    args = ap.parse_args()
    print("| case | constraints | sweep | pressures | vertices | dt (s) | relaxations "
          "(muscle/tendon) | right (mm) | left (mm) | displaced (mL) | muscle strain "
          "(mean, peak) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")

    def row(case, mesh, p):
        r, l, v, e = excursion(mesh, p)
        print(f"| {case} | {p.solver.constraints} | {p.solver.sweep} | {p.solver.pressures} | "
              f"{mesh.n_vertices} | "
              f"{p.solver.dt:g} | "
              f"{p.tissues.muscle.relaxations}/{p.tissues.tendon.relaxations} | {r:.2f} | "
              f"{l:.2f} | {v:.0f} | {e:.4f} |", flush=True)

    meshes = {n: generate_diaphragm(n) for n in args.sizes}
    for n, mesh in meshes.items():
        p = load_preset(args.preset)
        p.solver.dt = args.dt
        row("size", mesh, p)
    mesh = meshes[sorted(meshes)[len(meshes) // 2]]
    for constraints, sweep in (("xpbd", "jacobi"), ("cdm", "jacobi"),
                               ("xpbd", "gauss_seidel")):
        def preset():
            p = load_preset(args.preset)
            p.solver.constraints, p.solver.sweep = constraints, sweep
            if sweep == "gauss_seidel":
                p.solver.relaxation_factor = 1.0   # over-relaxing Gauss-Seidel overshoots
            return p

        for dt in (0.005, 0.0025):
            p = preset()
            p.solver.dt = dt
            row("dt", mesh, p)
        for nm, nt in ((1, 1), (10, 20), (20, 20)):
            p = preset()
            p.tissues.muscle.relaxations, p.tissues.tendon.relaxations = nm, nt
            row("relaxations", mesh, p)
    # the pressures on their faces (dt <= 2.5 ms), against the wall split
    for dt, nm in ((0.0025, 2), (0.00125, 2), (0.0025, 5), (0.00125, 5)):
        p = load_preset(args.preset)
        p.solver.pressures, p.solver.dt, p.tissues.muscle.relaxations = "faces", dt, nm
        row("faces", mesh, p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
