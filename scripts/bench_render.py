#!/usr/bin/env python
"""Offscreen frame export against physics: what one saved frame of ``taichi-diaphragm run``
costs, part by part, at the thesis's mesh sizes.

For each procedural mesh size, in one process (CPU backend for physics, GGUI offscreen on
Vulkan for the frames), it times, after a warm-up:

- physics: ``Simulation.step`` per step (quiet_breathing, ended by ``ti.sync()``);
- metrics: ``Simulation.metrics()`` (positions read back, NumPy measurements);
- render: ``Renderer.render`` at the run's default 960x720 with the run's camera,
  colours, attachment markers, caption and legend (GGUI draw plus reading the image
  back);
- PNG: writing that image (``Renderer.save``, zlib in Python).

Medians of the repeats. It needs a Vulkan driver (lavapipe is enough):

    python scripts/bench_render.py                 # 2k, 7k, 15k
    python scripts/bench_render.py --update-docs   # also rewrite the section in docs/benchmarks.md

A benchmark, not a test: nothing here asserts a speed.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

SECTION = "## Offscreen frames against physics (`scripts/bench_render.py`)"


def median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[2000, 7000, 15000])
    ap.add_argument("--frames", type=int, default=20, help="timed frames per size")
    ap.add_argument("--steps", type=int, default=200, help="timed physics steps per size")
    ap.add_argument("--res", type=int, nargs=2, default=[960, 720])
    ap.add_argument("--update-docs", action="store_true")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs" / "benchmarks.md")
    args = ap.parse_args()

    from bench import machine, provenance, update_docs

    from taichi_diaphragm import Simulation, load_preset
    from taichi_diaphragm.backend import init_backend
    from taichi_diaphragm.mesh.procedural import generate_diaphragm
    from taichi_diaphragm.colours import colour_by_region, legend_for_regions
    from taichi_diaphragm.ggui import VulkanUnavailable
    from taichi_diaphragm.render import Renderer
    from taichi_diaphragm.runner import frame_caption

    init_backend("cpu", "f32", quiet=True)
    import taichi as ti

    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="bench_render_"))
    for n in args.sizes:
        mesh = generate_diaphragm(n)
        params = load_preset("quiet_breathing")
        sim = Simulation(mesh, params, arch="cpu", warn=lambda *a: None)
        m = sim.model
        try:
            r = Renderer(m.faces, m.n_vertices, res=tuple(args.res), attachment_mask=m.kinematic)
        except VulkanUnavailable as exc:
            print(f"bench_render: {exc}", file=sys.stderr)
            return 2
        r.lock_camera(m.rest_positions, view="oblique")
        colours = colour_by_region(m.region)
        sim.step(20)
        ti.sync()
        x = sim.positions()
        # as run draws a frame: its caption and legend
        caption = frame_caption(params, sim.metrics(), "region")
        legend = legend_for_regions(m.region, join_ribs=True)
        r.render(x, colours, caption=caption, legend=legend)

        def physics():
            sim.step(args.steps)
            ti.sync()

        step_ms = median_ms(physics, 3) / args.steps
        metrics_ms = median_ms(sim.metrics, args.frames)
        render_ms = median_ms(lambda: r.render(x, colours, caption=caption, legend=legend),
                              args.frames)
        png_ms = median_ms(lambda: r.save(tmp / "frame.png"), max(3, args.frames // 4))
        r.close()
        rows.append(dict(vertices=m.n_vertices, faces=len(m.faces), step_ms=step_ms,
                         metrics_ms=metrics_ms, render_ms=render_ms, png_ms=png_ms))
        print(f"{m.n_vertices} vertices: physics {step_ms:.2f} ms/step, metrics "
              f"{metrics_ms:.1f} ms, render {render_ms:.1f} ms, PNG {png_ms:.1f} ms",
              flush=True)

    argv = " ".join(sys.argv[1:])
    lines = [provenance(machine(), "scripts/bench_render.py", argv)
             + f" Physics on the CPU backend, frames by GGUI offscreen on Vulkan "
               f"({args.res[0]}x{args.res[1]}).", "",
             "| vertices | faces | physics ms/step | metrics ms/frame | render ms/frame "
             "| PNG ms/frame | frame / step |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for row in rows:
        frame = row["metrics_ms"] + row["render_ms"] + row["png_ms"]
        lines.append(f"| {row['vertices']:,} | {row['faces']:,} | {row['step_ms']:.2f} | "
                     f"{row['metrics_ms']:.1f} | {row['render_ms']:.1f} | {row['png_ms']:.1f} | "
                     f"{frame / row['step_ms']:.0f}x |")
    lines += ["", "A saved frame costs as much as the physics steps in the last column, so "
              "`run --frame-every` well above that keeps a run physics-bound; `--no-frames` "
              "skips rendering altogether."]
    md = "\n".join(lines)
    print(md)
    if args.update_docs:
        update_docs(md, args.docs, SECTION, "python scripts/bench_render.py --update-docs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
