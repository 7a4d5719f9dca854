"""The interactive window: live tuning of the parameters while the simulation runs.

The physics never imports this package; the GUI reads and writes
:class:`~taichi_diaphragm.config.Params` and draws the state.
"""
