#!/usr/bin/env python
"""Steps per launch: physics steps per second when ``Simulation.step`` is called with
1, 2, 5, 8 or 10 steps at a time, on the serial or the split schedule.

``Simulation.step(n)`` runs its steps in blocks that end at the health checks, every
10 steps, and the serial and split schedules run a block in one launch
(``advance_steps``). The GUI calls it with its steps per frame
(``--steps-per-frame``, 8 by default), a headless run with many. One ``quiet_breathing``
simulation per mesh size goes through the call sizes in turn, round after round, so
that all see the same machine noise; the median of the rounds is shown. A benchmark,
not a test.

    python scripts/bench_block.py --sizes 2000 7000 60000 [--schedule split]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

CALL_SIZES = (1, 2, 5, 8, 10)  #: 8: the GUI's default steps per frame


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[2000, 7000, 60000],
                    help="vertices of the linked procedural meshes")
    ap.add_argument("--precision", choices=["f32", "f64"], default="f32")
    ap.add_argument("--schedule", choices=["serial", "split"], default="serial")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--block-s", type=float, default=0.4,
                    help="seconds of stepping per call size and round")
    args = ap.parse_args()
    from bench import machine, provenance

    print(provenance(machine(), "scripts/bench_block.py", " ".join(sys.argv[1:])), flush=True)
    from taichi_diaphragm.config import load_preset
    from taichi_diaphragm.mesh.procedural import generate_diaphragm
    from taichi_diaphragm.model import build_model
    from taichi_diaphragm.sim import Simulation
    from taichi_diaphragm.stability import time_step_report

    rows = []
    for size in args.sizes:
        model = build_model(generate_diaphragm(size, link=True))
        params = load_preset("quiet_breathing")
        params.solver.dt = time_step_report(model, params).stable_dt()
        params.solver.schedule = args.schedule
        sim = Simulation(model, params, arch="cpu", precision=args.precision,
                         warn=lambda *_: None)
        import taichi as ti

        sim.step(20)  # compiles the block kernel and the health check
        ti.sync()
        t0 = time.perf_counter()
        sim.step(10)
        ti.sync()
        steps = max(10, int(args.block_s / ((time.perf_counter() - t0) / 10)))
        rates = {k: [] for k in CALL_SIZES}
        for _ in range(args.rounds):
            sim.reset()  # from rest each round: the 60k mesh runs away after about 1.4 s
            for k in CALL_SIZES:
                calls = max(1, steps // k)
                t0 = time.perf_counter()
                for _ in range(calls):
                    sim.step(k)
                ti.sync()
                rates[k].append(calls * k / (time.perf_counter() - t0))
        med = {k: float(np.median(v)) for k, v in rates.items()}
        rows.append((model.n_vertices, med))
        print(f"{model.n_vertices:,} vertices, {args.schedule}: " + ", ".join(
            f"step({k}) {med[k]:.4g} steps/s" for k in CALL_SIZES), flush=True)
    print("\n| vertices | " + " | ".join(f"step({k}) steps/s" for k in CALL_SIZES)
          + " | step(10) / step(1) |")
    print("| --- " * (len(CALL_SIZES) + 2) + "|")
    for n, med in rows:
        print(f"| {n:,} | " + " | ".join(f"{med[k]:.4g}" for k in CALL_SIZES)
              + f" | {med[10] / med[1]:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
