"""Diaphragm meshes: the procedural default, file loading and surface linking (NumPy only)."""
from .bundle import DiaphragmMesh, MeshError

__all__ = ["DiaphragmMesh", "MeshError"]
