"""Fields that keep the next field 8-byte aligned on the gfx back ends.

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
"""
from __future__ import annotations

import math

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
