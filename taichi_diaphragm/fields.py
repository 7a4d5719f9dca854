"""How the fields are laid out: 8-byte aligned on the gfx back ends, positions in four
lanes, and 2-byte vertex indices on the CPU where they fit.

Taichi 1.7.4's gfx back ends (Vulkan, Metal, OpenGL) pack the fields of an SNode tree
one after the other with no padding, and address an f64 field that starts 4 bytes past
a multiple of 8 one slot too low, so that its writes land on the last element of the
field before it (taichi-dev/taichi#8803). In f64 any 4-byte field (i32, or f32) of odd
length shifts every f64 field after it so: adding one 0-d i32 field made the parallel
schedule diverge in 10 steps on the 7k mesh on lavapipe in f64, and nothing else noticed.
:func:`field` and :func:`vector_field` allocate as ``ti.field`` and ``ti.Vector.field``
do, then place a 4-byte pad after a field whose size is not a multiple of 8 bytes, so
that every field starts aligned. The CPU and CUDA back ends align fields themselves;
there the pad is 4 unused bytes.

The positions, and every per-vertex vector that the edge loops add to or subtract
from, are *points*: four lanes (x, y, z, 0), :func:`point_field`, so that one 4-wide
vector instruction does what took a 2-wide and a scalar one on a vec3. In a serial XPBD
pass over the 7k mesh's 20,560 sheet edges on one thread, f32, it ran 4.2 ns an edge
against 5.6 (docs/benchmarks.md). The fourth lane is 0 everywhere, so norms and dot
products are those of (x, y, z); :func:`point` lifts a 3-vector into one, and
:func:`points_to_numpy` and :func:`points_from_numpy` move them as (N, 3) arrays
(``from_numpy`` of an (N, 3) array into a 4-lane field fills it wrongly and says
nothing). :func:`vertex_index_type` gives the 2-byte indices that pay for the lane.
"""
from __future__ import annotations

import math

import numpy as np
import taichi as ti

_EIGHT_BYTES = (ti.f64, ti.i64, ti.u64)


def field(dtype, shape=()):
    """``ti.field(dtype, shape=shape)``, padded to a multiple of 8 bytes."""
    return _padded(ti.field(dtype, shape=shape), 1)


def vector_field(n: int, dtype, shape=()):
    """``ti.Vector.field(n, dtype, shape=shape)``, padded to a multiple of 8 bytes."""
    return _padded(ti.Vector.field(n, dtype, shape=shape), n)


def _padded(f, components: int):
    size = (8 if f.dtype in _EIGHT_BYTES else 4) * components * math.prod(f.shape)
    if size % 8:
        ti.field(ti.i32, shape=())  # the pad: never read or written
    return f


#: the lanes of a point: x, y, z and a 0
POINT_LANES = 4


def point_field(dtype, shape=()):
    """A field of points, (x, y, z, 0) (the module docstring), padded as
    :func:`vector_field`."""
    return vector_field(POINT_LANES, dtype, shape=shape)


@ti.func
def point(v):
    """(v_0, v_1, v_2, 0): the 3-vector v as a point."""
    return ti.Vector([v[0], v[1], v[2], 0.0])


@ti.func
def zero_point():
    """(0, 0, 0, 0)."""
    return ti.Vector([0.0, 0.0, 0.0, 0.0])


@ti.func
def cross_points(a, b):
    """The cross product of the points a and b, (a x b, 0)."""
    return point(ti.Vector([a[0], a[1], a[2]]).cross(ti.Vector([b[0], b[1], b[2]])))


def points_to_numpy(f) -> np.ndarray:
    """(N, 3): the x, y, z of a :func:`point_field`."""
    return np.ascontiguousarray(f.to_numpy()[:, :3])


def points_from_numpy(f, a: np.ndarray) -> None:
    """Set a :func:`point_field` of N points from an (N, 3) array, the fourth lanes 0."""
    a = np.asarray(a)
    if a.shape != (f.shape[0], 3):
        raise ValueError(f"expected ({f.shape[0]}, 3) positions, got {a.shape}")
    f.from_numpy(np.concatenate([a, np.zeros((len(a), 1), a.dtype)], axis=1))


def vertex_index_type(n_vertices: int):
    """u16 for the vertex indices of a mesh of under 65,536 vertices on the CPU, else
    i32: the serial and split schedules' edge list, 8 B an edge, takes 4, which pays
    for the points' fourth lane (4.4 edges a vertex on the linked meshes). The gfx back
    ends keep i32, which every device reads."""
    cpu = ti.lang.impl.current_cfg().arch in (ti.x64, ti.arm64)
    return ti.u16 if cpu and n_vertices < 1 << 16 else ti.i32
