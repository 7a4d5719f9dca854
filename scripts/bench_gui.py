#!/usr/bin/env python
"""GUI frames per second with physics running, on the procedural mesh at the thesis sizes.

Each size runs `taichi-diaphragm gui` in its own process (GGUI allows one window per
process safely) under the current DISPLAY (start Xvfb first, e.g.
`Xvfb :99 -screen 0 1280x800x24 & export DISPLAY=:99`), with 7 relaxations (2 muscle +
5 tendon, the thesis's) and one physics step per frame as in the thesis. Start-up and
compilation (the first 10 frames) are left out. Writes JSON and, with --markdown, the
table for docs/benchmarks.md.

    python scripts/bench_gui.py --frames 300 --json out/bench_gui.json --markdown
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

THESIS = {1895: 38.9, 3516: 27.7, 6993: 17.6, 14937: 8.5}   # thesis Table 3, FPS


def machine() -> str:
    """The machine in one line (the physics benchmark's description of it)."""
    from bench import machine as describe

    m = describe()
    return (f"{m['cpu']}, {m['logical_cpus']} logical CPUs, {m['mem_gib']} GiB, {m['os']}; "
            f"Taichi {m['taichi']}, commit {m['git'].get('head', '?')}")


def _mesh_size(text: str) -> int:
    n = int(text)
    if n < 500:
        raise argparse.ArgumentTypeError(f"{n}: the procedural mesh needs at least 500 vertices")
    return n


def _timed_frames(text: str) -> int:
    from taichi_diaphragm.gui.app import UNTIMED_FRAMES

    n = int(text)
    if n <= UNTIMED_FRAMES:
        raise argparse.ArgumentTypeError(
            f"{n}: the first {UNTIMED_FRAMES} frames are warm-up and not timed; give more")
    return n


def run_size(n: int, frames: int, steps_per_frame: int, res: str, tmp: Path,
             schedule: str = "auto") -> dict:
    from taichi_diaphragm.config import load_preset, to_dict
    from taichi_diaphragm.mesh.procedural import generate_diaphragm

    mesh = generate_diaphragm(n)
    path = tmp / f"mesh_{n}.npz"
    mesh.save(path)
    dump = tmp / f"dump_{n}.yaml"
    params = load_preset("quiet_breathing")
    params.solver.schedule = schedule
    preset = tmp / f"preset_{schedule}.yaml"
    preset.write_text(yaml.safe_dump(to_dict(params)))
    cmd = [sys.executable, "-m", "taichi_diaphragm.cli", "gui", "--arch", "cpu", "--mesh",
           str(path), "--preset", str(preset), "--frames", str(frames),
           "--steps-per-frame", str(steps_per_frame), "--res", res, "--dump", str(dump)]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp)
    if r.returncode != 0:
        raise SystemExit(f"gui failed for {n} vertices:\n{r.stderr[-2000:]}")
    t = yaml.safe_load(dump.read_text())["timing"]
    frame_ms = 1e3 * t["frame_s"] / t["frames"]
    physics_ms = 1e3 * t["physics_s"] / t["frames"]
    return {"vertices": mesh.n_vertices, "faces": len(mesh.faces), "frames": t["frames"],
            "fps": 1e3 / frame_ms, "frame_ms": frame_ms, "physics_ms": physics_ms,
            "render_and_ui_ms": frame_ms - physics_ms,
            "physics_steps_per_s": t["steps"] / t["physics_s"] if t["physics_s"] else None}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=_mesh_size, nargs="+", default=[1895, 3516, 6993, 14937],
                    help="vertices of the procedural meshes (at least 500)")
    ap.add_argument("--frames", type=_timed_frames, default=300,
                    help="frames a size, more than the first ones the GUI leaves out "
                    "(start-up and compilation)")
    ap.add_argument("--steps-per-frame", type=int, default=1)
    ap.add_argument("--res", default="1280x800")
    ap.add_argument("--schedule", choices=["auto", "serial", "split", "parallel"],
                    default="auto", help="solver.schedule of the physics")
    ap.add_argument("--json", type=Path, default=ROOT / "out" / "bench_gui.json")
    ap.add_argument("--markdown", action="store_true", help="print the markdown table")
    args = ap.parse_args()
    if not os.environ.get("DISPLAY"):
        raise SystemExit("no DISPLAY: start Xvfb first (Xvfb :99 -screen 0 1280x800x24 &; "
                         "export DISPLAY=:99)")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            row = run_size(n, args.frames, args.steps_per_frame, args.res, Path(tmp),
                           args.schedule)
            thesis = THESIS.get(n)
            row["thesis_fps"] = thesis
            row["ratio_to_thesis"] = row["fps"] / thesis if thesis else None
            rows.append(row)
            print(f"{row['vertices']:7d} vertices: {row['fps']:6.1f} FPS "
                  f"(physics {row['physics_ms']:.1f} ms, render+UI {row['render_and_ui_ms']:.1f} ms"
                  f" per frame){'' if not thesis else f'; thesis {thesis} FPS'}", flush=True)
    result = {"machine": machine(), "res": args.res, "steps_per_frame": args.steps_per_frame,
              "schedule": args.schedule,
              "relaxations": "2 muscle + 5 tendon", "renderer": "GGUI on Vulkan (lavapipe "
              "when there is no GPU)", "rows": rows}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2))
    if args.markdown:
        print(f"\nMachine: {result['machine']}; window {args.res}; {args.steps_per_frame} "
              f"physics step(s) per frame; 7 relaxations; solver.schedule: {args.schedule}.\n")
        print("| vertices | faces | GUI FPS | thesis FPS | ratio | physics ms/frame | "
              "render + UI ms/frame |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        for r in rows:
            ratio = f"{r['ratio_to_thesis']:.1f}x" if r["ratio_to_thesis"] else "-"
            print(f"| {r['vertices']} | {r['faces']} | {r['fps']:.1f} | {r['thesis_fps'] or '-'} | "
                  f"{ratio} | {r['physics_ms']:.2f} | {r['render_and_ui_ms']:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
