#!/usr/bin/env python
"""Vertex order for memory locality: the procedural mesh's own ring-by-ring order
against reverse Cuthill-McKee (scipy), physics steps per second on one schedule.

The same mesh is renumbered by RCM (vertices, faces, links), both models run the
``quiet_breathing`` step in one process, and their timed blocks alternate, so both
see the same machine noise. A benchmark, not a test.

    python scripts/bench_order.py --size 1000000 --schedule parallel
    python scripts/bench_order.py --size 60000 --schedule serial
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

LINK_MAX = 60000  #: as scripts/bench.py: larger meshes are generated without links


def renumbered(mesh, perm: np.ndarray):
    """``mesh`` with vertex ``perm[k]`` renamed k."""
    from taichi_diaphragm.mesh.bundle import DiaphragmMesh

    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(perm))
    links = inv[mesh.links] if len(mesh.links) else mesh.links
    return DiaphragmMesh(mesh.vertices[perm], inv[mesh.faces], mesh.sheet[perm],
                         mesh.region[perm], mesh.loaded[perm], links=links,
                         name=mesh.name, meta=mesh.meta)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=1_000_000)
    ap.add_argument("--schedule", choices=["serial", "parallel"], default="parallel")
    ap.add_argument("--rounds", type=int, default=4)
    args = ap.parse_args()
    from bench import machine, provenance

    print(provenance(machine(), "scripts/bench_order.py", " ".join(sys.argv[1:])), flush=True)
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    import taichi_diaphragm.sim as simmod
    from taichi_diaphragm.config import load_preset
    from taichi_diaphragm.mesh.procedural import generate_diaphragm
    from taichi_diaphragm.model import build_model
    from taichi_diaphragm.stability import time_step_report

    mesh = generate_diaphragm(args.size, link=args.size <= LINK_MAX)
    ring = build_model(mesh)
    n = ring.n_vertices
    graph = coo_matrix((np.ones(ring.n_edges), (ring.edges[:, 0], ring.edges[:, 1])),
                       shape=(n, n))
    perm = np.asarray(reverse_cuthill_mckee((graph + graph.T).tocsr(), symmetric_mode=True),
                      np.int64)
    models = {"ring (as generated)": ring, "reverse Cuthill-McKee": build_model(
        renumbered(mesh, perm))}
    params = load_preset("quiet_breathing")
    rep = time_step_report(ring, params)
    dt = rep.stable_dt()
    simmod.check_time_step = lambda *a, **k: rep   # the bound is the same for both orders
    import taichi as ti

    sims = {}
    for name, model in models.items():
        p = load_preset("quiet_breathing")
        p.solver.dt, p.solver.schedule = dt, args.schedule
        sims[name] = simmod.Simulation(model, p, arch="cpu", warn=lambda *_: None)
        sims[name].step(10)
        ti.sync()
    steps = 20 if n < 100_000 else 3
    times = {name: [] for name in sims}
    for _ in range(args.rounds):
        for name, sim in sims.items():
            t0 = time.perf_counter()
            sim.step(steps)
            ti.sync()
            times[name].append((time.perf_counter() - t0) / steps)
    print(f"{n:,} vertices, {args.schedule} schedule, CPU f32, {args.rounds} alternating "
          f"rounds of {steps} steps:")
    for name, model in models.items():
        gap = int(np.median(np.abs(model.edges[:, 0] - model.edges[:, 1])))
        print(f"  {name}: {1 / np.median(times[name]):.3g} steps/s, median |i - j| over "
              f"the edges {gap}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
