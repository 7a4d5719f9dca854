"""taichi_diaphragm: a mass-spring + constrained-distance diaphragm simulator.

Importing this package never calls ``ti.init`` (nor imports Taichi): a
:class:`Simulation` starts the backend it is asked for.

    >>> from taichi_diaphragm import Simulation, default_mesh, load_preset
    >>> sim = Simulation(default_mesh(), load_preset("quiet_breathing"), arch="cpu")
    >>> sim.step(200); x = sim.positions(); m = sim.metrics()
"""
from .config import Params, PresetError, list_presets, load_preset, save_preset
from .mesh.bundle import DiaphragmMesh, MeshError
from .mesh.io import load_mesh
from .mesh.procedural import generate_diaphragm
from .regions import REGION_NAMES
from .runner import default_mesh
from .sim import Simulation
from .stability import SimulationDiverged, UnstableTimeStep

__version__ = "0.1.0"
__all__ = ["Params", "PresetError", "list_presets", "load_preset", "save_preset",
           "DiaphragmMesh", "MeshError", "load_mesh", "generate_diaphragm", "REGION_NAMES",
           "default_mesh", "Simulation", "SimulationDiverged", "UnstableTimeStep"]
