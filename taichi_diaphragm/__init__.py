"""taichi_diaphragm: a mass-spring + constrained-distance diaphragm simulator.

Importing this package never calls ``ti.init`` (nor imports Taichi): a
:class:`Simulation` starts the backend it is asked for. The names below load their
modules on first use (PEP 562), so that the command line starts at once, and a
Ctrl-C while it loads NumPy, SciPy or Taichi reaches its own handler.

    >>> from taichi_diaphragm import Simulation, default_mesh, load_preset
    >>> sim = Simulation(default_mesh(), load_preset("quiet_breathing"), arch="cpu")
    >>> sim.step(200); x = sim.positions(); m = sim.metrics()
"""
from importlib import import_module

__version__ = "0.1.0"

#: each public name, and the module that defines it
_HOMES = {
    "Params": ".config", "PresetError": ".config", "list_presets": ".config",
    "load_preset": ".config", "save_preset": ".config",
    "DiaphragmMesh": ".mesh.bundle", "MeshError": ".mesh.bundle",
    "load_mesh": ".mesh.io", "generate_diaphragm": ".mesh.procedural",
    "REGION_NAMES": ".regions", "default_mesh": ".runner", "Simulation": ".sim",
    "SimulationDiverged": ".stability", "UnstableTimeStep": ".stability",
}
__all__ = list(_HOMES)


def __getattr__(name: str):
    """A public name, imported from its module the first time it is asked for."""
    if name not in _HOMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(_HOMES[name], __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted([*globals(), *_HOMES])
