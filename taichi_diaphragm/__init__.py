"""taichi_diaphragm: a mass-spring + constrained-distance diaphragm simulator.

Importing this package never calls ``ti.init``; :func:`taichi_diaphragm.backend.init_backend`
does, when a simulation is built.
"""
__version__ = "0.1.0"
