#!/usr/bin/env python
"""What a step of the thesis's 7k mesh spends its time on: physics steps per second of
``quiet_breathing`` against the same step without parts of it, on the serial and split
schedules (CPU, f32).

The performance issue asks for 2,000 steps/s at about 7k vertices, 0.5 ms a step. The
variants take away one part at a time, so each one's cost is the difference:

- ``full``: the preset as it is (XPBD, 2 muscle + 5 tendon relaxations, each Jacobi
  pass followed by the through-thickness sweep);
- ``no element``: ``solver.through_thickness: false`` (the links relaxed as Jacobi
  edges, no column volumes);
- ``thesis CDM``: ``thesis_sine``'s CDM constraints, without the element either;
- ``prediction only``: no relaxation at all (forces, Verlet, attachments).

One simulation per variant and schedule, in one process, their timed blocks alternating
over the rounds so that all see the same machine noise; the median of the rounds is
shown, with its spread. A benchmark, not a test.

    python scripts/bench_parts.py [--size 7000] [--rounds 5] [--markdown]
"""
from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SCHEDULES = ("serial", "split")


def variants(load_preset) -> dict:
    """name -> the parameters of that variant of ``quiet_breathing``'s step."""
    full = load_preset("quiet_breathing")
    no_element = copy.deepcopy(full)
    no_element.solver.through_thickness = False
    thesis = load_preset("thesis_sine")
    thesis.solver.through_thickness = False
    bare = copy.deepcopy(full)
    bare.tissues.muscle.relaxations = bare.tissues.tendon.relaxations = 0
    return {"full": full, "no element": no_element, "thesis CDM": thesis,
            "prediction only": bare}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=7000, help="vertices of the linked mesh")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=200, help="steps per timed block")
    ap.add_argument("--markdown", action="store_true", help="print a markdown table")
    args = ap.parse_args()
    from bench import machine, provenance

    print(provenance(machine(), "scripts/bench_parts.py", " ".join(sys.argv[1:])), flush=True)
    import taichi as ti

    from taichi_diaphragm.backend import init_backend
    from taichi_diaphragm.config import load_preset
    from taichi_diaphragm.mesh.procedural import generate_diaphragm
    from taichi_diaphragm.model import build_model
    from taichi_diaphragm.sim import Simulation
    from taichi_diaphragm.stability import time_step_report

    init_backend("cpu", "f32")
    model = build_model(generate_diaphragm(args.size, link=True))
    sims = {}
    for name, params in variants(load_preset).items():
        params.solver.dt = min(params.solver.dt, time_step_report(model, params).stable_dt())
        for sched in SCHEDULES:
            p = copy.deepcopy(params)
            p.solver.schedule = sched
            sim = Simulation(model, p, arch="cpu", warn=lambda *_: None)
            sim.step(20)  # compiles the block kernel and the health check
            sims[name, sched] = sim
    ti.sync()
    rates = {key: [] for key in sims}
    for rnd in range(args.rounds):
        for key in (list(sims) if rnd % 2 == 0 else list(sims)[::-1]):
            t0 = time.perf_counter()
            sims[key].step(args.steps)
            ti.sync()
            rates[key].append(args.steps / (time.perf_counter() - t0))
        print(f"round {rnd + 1} of {args.rounds}", file=sys.stderr, flush=True)
    print(f"{model.n_vertices:,} vertices, {model.n_edges:,} edges, CPU f32, "
          f"{args.rounds} rounds of {args.steps} steps")
    if args.markdown:
        print("\n| step | " + " | ".join(f"{s} steps/s (spread)" for s in SCHEDULES)
              + " | " + " | ".join(f"{s} ms/step" for s in SCHEDULES) + " |")
        print("| --- " * (1 + 2 * len(SCHEDULES)) + "|")
    for name in variants(load_preset):
        med = {s: float(np.median(rates[name, s])) for s in SCHEDULES}
        spread = {s: (min(rates[name, s]), max(rates[name, s])) for s in SCHEDULES}
        if args.markdown:
            print(f"| {name} | " + " | ".join(
                f"{med[s]:,.0f} ({spread[s][0]:,.0f}-{spread[s][1]:,.0f})" for s in SCHEDULES)
                + " | " + " | ".join(f"{1e3 / med[s]:.3f}" for s in SCHEDULES) + " |")
        else:
            print(f"{name:16s} " + ", ".join(
                f"{s} {med[s]:,.0f} steps/s ({1e3 / med[s]:.3f} ms)" for s in SCHEDULES))
    return 0


if __name__ == "__main__":
    sys.exit(main())
