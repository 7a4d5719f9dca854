"""Write the default procedural mesh bundle ``meshes/default_6k.npz`` (thesis size).

Prints vertex count, edge statistics, region counts, the linked fraction and the mean
surface distance to the real BodyParts3D diaphragm (if ../shared/meshes/bodyparts3d exists).

Run:  python scripts/generate_default_mesh.py
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from taichi_diaphragm.mesh.bundle import TOP
from taichi_diaphragm.mesh.procedural import generate_diaphragm

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "meshes" / "default_6k.npz"
REAL = ROOT.parent / "shared" / "meshes" / "bodyparts3d" / "diaphragm_FJ3131_6k.ply"


def mean_surface_distance(mesh, real_path=REAL):
    """(procedural top vertices -> real surface, real vertices -> procedural surface), mm."""
    import trimesh
    real = trimesh.load(real_path, process=False)
    top = mesh.sheet == TOP
    _, d1, _ = trimesh.proximity.closest_point(real, mesh.vertices[top])
    proc = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    _, d2, _ = trimesh.proximity.closest_point(proc, np.asarray(real.vertices))
    return float(d1.mean()), float(d2.mean())


def main() -> None:
    mesh = generate_diaphragm(6000)
    path = mesh.save(OUT)
    m = mesh.meta
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB)")
    print(f"vertices {mesh.n_vertices} (top {m['n_top']}, bottom {m['n_bottom']}), faces {len(mesh.faces)}")
    print(f"edge length mm: mean {m['mean_edge_mm']:.2f} min {m['min_edge_mm']:.2f} max {m['max_edge_mm']:.2f}")
    print(f"linked fraction {m['linked_fraction']:.4f} ({m['n_links']} links)")
    print("regions:", {k: v for k, v in mesh.region_counts().items()})
    if REAL.exists():
        d1, d2 = mean_surface_distance(mesh)
        print(f"mean surface distance: procedural->real {d1:.2f} mm, real->procedural {d2:.2f} mm, "
              f"symmetric {0.5 * (d1 + d2):.2f} mm")


if __name__ == "__main__":
    main()
