#!/usr/bin/env python
"""The through-thickness sweep, serial (one loop) against colour by colour (one
parallel loop per colour, as on a GPU), each one launch a sweep, physics steps per
second on one backend.

One ``quiet_breathing`` simulation on the parallel schedule switches
``ThroughThickness.coloured`` between timed blocks, so both see the same machine noise;
it also reports how far apart their positions end (the same arithmetic per constraint:
rounding only). A benchmark, not a test.

    python scripts/bench_sweep.py --arch vulkan --size 7000
    python scripts/bench_sweep.py --arch cpu --size 250000
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--arch", default="cpu", choices=["cpu", "cuda", "vulkan", "metal", "opengl"],
                    help="Taichi backend")
    ap.add_argument("--size", type=int, default=7000, help="vertices of the linked mesh")
    ap.add_argument("--precision", choices=["f32", "f64"], default="f32")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    from bench import machine, provenance

    print(provenance(machine(), "scripts/bench_sweep.py", " ".join(sys.argv[1:])), flush=True)
    import taichi_diaphragm.sim as simmod
    from taichi_diaphragm.backend import BackendError, init_backend
    try:  # before the mesh, which takes a while
        init_backend(args.arch, args.precision)
    except BackendError as exc:
        raise SystemExit(f"bench_sweep.py: {exc}") from None
    from taichi_diaphragm.config import load_preset
    from taichi_diaphragm.mesh.procedural import generate_diaphragm
    from taichi_diaphragm.model import build_model
    from taichi_diaphragm.stability import time_step_report

    model = build_model(generate_diaphragm(args.size, link=True))
    params = load_preset("quiet_breathing")
    params.solver.dt = time_step_report(model, params).stable_dt()
    params.solver.schedule = "parallel"
    sim = simmod.Simulation(model, params, arch=args.arch, precision=args.precision,
                            warn=lambda *_: None)
    through = sim.through_thickness_element()
    import taichi as ti

    ways = {"serial": False, "coloured": True}
    print(f"{model.n_vertices:,} vertices, {args.arch} {args.precision} (backend "
          f"{sim.backend}), parallel schedule, dt {params.solver.dt:g} s; colours: "
          f"{len(model.link_colour_ptr) - 1} of links, {len(model.column_colour_ptr) - 1} "
          f"of columns; by default the sweep is "
          f"{'coloured' if through.coloured else 'serial'} here", flush=True)
    # compile both, and the health check (every 10 steps: a warm-up that stopped at step
    # 4 compiled it inside the first timed block, the serial one's, which then read 251
    # steps/s against 565-736 after)
    for coloured in ways.values():
        through.coloured = coloured
        sim.step(10)
    ti.sync()
    steps = 50 if model.n_vertices < 100_000 else 5
    times = {name: [] for name in ways}
    for _ in range(args.rounds):
        for name, coloured in ways.items():
            through.coloured = coloured
            t0 = time.perf_counter()
            sim.step(steps)
            ti.sync()
            times[name].append((time.perf_counter() - t0) / steps)
    end = {}
    for name, coloured in ways.items():
        sim.reset()
        through.coloured = coloured
        sim.step(steps)
        end[name] = sim.positions()
    for name in ways:
        print(f"  {name} sweep: {1 / np.median(times[name]):.3g} steps/s "
              f"({args.rounds} alternating blocks of {steps} steps)")
    print(f"  positions after {steps} steps from rest differ by at most "
          f"{np.abs(end['serial'] - end['coloured']).max():.2g} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
