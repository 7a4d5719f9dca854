"""The interactive ``ti.ui`` window: 3-D view, Table 2 sliders, developer panel, charts.

Mouse: left-drag orbits, right-drag pans, middle-drag (or shift + left-drag) zooms,
begun over the 3-D view (off the panels). Keys: space pauses, ``s`` single-steps, Escape
closes (GGUI reports letters, space and a few named keys, not punctuation such as ``.``).
"""
from __future__ import annotations

import functools
import os
import sys
import textwrap
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import yaml

from .. import regions as R
from ..atomic import atomic_write
from ..config import Params, PresetError, list_presets, load_preset, save_preset
from ..fields import vector_field
from ..metrics import dome_dz
from ..stability import SimulationDiverged, UnstableTimeStep, edge_strains
from ..text import plural
from . import controls as C
from .camera import OrbitCamera
from .chart import VENTILATOR_TRACES, StripChart, ventilator_charts
from .paint import PaintSession, brush, camera_ray, pick
from .script import COLOUR_MODES, ScriptStep

LAYOUT_RES = (1280, 800)  #: the smallest window whose panels show their text whole
PANEL_W = 0.30            #: width of the left panels, as a fraction of the window
RIGHT_W = 0.19            #: width of the right column (legend, run controls)
MESSAGE_CHARS = 50        #: a line of the Readouts (its width, 0.30, beside a scroll bar)
#: the scalar colour modes' scale: (default top, slider range, unit). The top is the same
#: in every frame, and the Legend panel's slider (or a script's ``colour_top``) moves it:
#: a deep breath moves the dome 50-100 mm
COLOUR_SCALES = {"displacement": (20.0, (1.0, 150.0), " mm"),
                 "strain": (0.3, (0.02, 10.0), "")}
#: the panels' rectangles, (x, y from the top, width, height) in window fractions
USER_PANEL = (0.0, 0.0, PANEL_W, 0.45)
DEVELOPER_PANEL = (0.0, 0.45, PANEL_W, 0.55)
READOUTS_PANEL = (PANEL_W + 0.005, 0.0, 0.30, 0.40)
LEGEND_PANEL = (1.0 - RIGHT_W, 0.0, RIGHT_W, 0.40)
RUN_PANEL = (1.0 - RIGHT_W, 0.40, RIGHT_W, 0.60)
_GAP = (READOUTS_PANEL[0] + READOUTS_PANEL[2] + 0.005, 1.0 - RIGHT_W - 0.005)  #: x0, x1
#: with the lung model, in the gap between the Readouts and the Legend: the ventilator
#: charts' scales (a line each), and the charts under it, as a ventilator screen
#: stacks them
VENTILATOR_PANEL = (_GAP[0], 0.0, _GAP[1] - _GAP[0], 0.11)
#: the ventilator charts' rectangle in canvas units (y up): under VENTILATOR_PANEL, in
#: the gap less a margin, above the mesh's right side
VENTILATOR_CHARTS = (_GAP[0] + 0.005, 0.585, _GAP[1] - _GAP[0] - 0.01,
                     1.0 - VENTILATOR_PANEL[3] - 0.015 - 0.585)
#: where a preset view frames the rest shape, (x0, y0, x1, y1) from the window's top
#: left: between the left panels and the right column, under the Readouts (and the
#: ventilator charts) and over the strip chart, with a margin for the breath's descent
MESH_RECT = (PANEL_W + 0.02, READOUTS_PANEL[3] + 0.03, 1.0 - RIGHT_W - 0.02, 0.78)
READOUT_EVERY = 10        #: frames between full measurements for the readouts
UNTIMED_FRAMES = 10       #: first frames --dump's timing leaves out (start-up, compilation)
STEP_KEY = "s"            #: the single-step key (GGUI names a letter key by its letter)
#: the strip chart's traces, right and left dome; the Readouts' dome lines are in them
CHART_COLOURS = ((0.9, 0.35, 0.3), (0.35, 0.6, 0.95))
#: the ventilator charts' traces, in VENTILATOR_TRACES' order: airway pressure in
#: yellow, flow in pink, volume in cyan, as many ventilator screens draw them
VENTILATOR_COLOURS = ((1.0, 0.85, 0.3), (0.95, 0.45, 0.75), (0.4, 0.85, 0.95))
#: the Readouts' message: a refusal, a failure or a divergence; anything else (a file
#: saved, a preset loaded, when an edit applies), in a green unlike the domes' lines
ERROR_COLOUR, NOTE_COLOUR = (1.0, 0.55, 0.4), (0.55, 0.85, 0.55)


class NoDisplay(RuntimeError):
    """There is no display to open a window on."""


HEADLESS_HINT = ("For headless runs use 'taichi-diaphragm run --preset NAME --out DIR' "
                 "(frames, metrics, positions), or start the GUI under a virtual display: "
                 "xvfb-run -s '-screen 0 1280x800x24' taichi-diaphragm gui")


def x_server_listens(display: str, timeout_s: float = 2.0) -> bool | None:
    """Whether an X server accepts connections for ``display``: a local one such as
    ``:77`` or ``:0.0`` by its socket (abstract, or in /tmp/.X11-unix), a TCP one such
    as ``localhost:10.0`` (what ssh -X sets) on port 6000 + its number. None where that
    cannot be told: a name of another form, or no answer within ``timeout_s``."""
    import re
    import socket

    match = re.fullmatch(r"(?:unix)?:(\d+)(?:\.\d+)?", display)
    if match:
        name = f"/tmp/.X11-unix/X{match[1]}"
        for address in ("\0" + name, name):
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
                try:
                    s.connect(address)
                    return True
                except OSError:
                    continue
        return False
    match = re.fullmatch(r"([\w.-]+):(\d+)(?:\.\d+)?", display)
    if not match:
        return None
    try:
        with socket.create_connection((match[1], 6000 + int(match[2])), timeout=timeout_s):
            return True
    except socket.timeout:
        return None
    except OSError:  # refused, or a host that does not resolve
        return False


def x_screen_count(display: str) -> int | None:
    """How many screens the X server of ``display`` (``HOST:N``, no screen part) has,
    asked through Xlib (libX11, which GLFW loads too; it reads the authorization as
    any X client does). None where libX11 is not found or the server refuses."""
    import ctypes
    import ctypes.util

    try:
        xlib = ctypes.CDLL(ctypes.util.find_library("X11") or "libX11.so.6")
    except OSError:
        return None
    xlib.XOpenDisplay.restype = ctypes.c_void_p
    xlib.XOpenDisplay.argtypes = [ctypes.c_char_p]
    xlib.XScreenCount.argtypes = xlib.XCloseDisplay.argtypes = [ctypes.c_void_p]
    connection = xlib.XOpenDisplay(display.encode())
    if not connection:
        return None
    try:
        return int(xlib.XScreenCount(connection))
    finally:
        xlib.XCloseDisplay(connection)


def check_display() -> None:
    """Raise :class:`NoDisplay` with what to do instead when no display is reachable."""
    import re

    if not sys.platform.startswith("linux"):
        return
    display = os.environ.get("DISPLAY", "")
    if not display:   # Taichi's GLFW opens X11 windows only ('cannot initialize GLFW')
        why = ("WAYLAND_DISPLAY is set, but Taichi's window needs X11: a Wayland desktop "
               "runs X programs through XWayland, which sets DISPLAY; start the GUI from "
               "a terminal of that desktop, or set DISPLAY"
               if os.environ.get("WAYLAND_DISPLAY") else "DISPLAY is not set")
        raise NoDisplay(f"no display ({why}): the GUI needs a screen. {HEADLESS_HINT}")
    name = re.fullmatch(r"(.*:\d+)(?:\.(\d+))?", display)
    if name is None:
        raise NoDisplay(f"DISPLAY={display} is not an X display name: it is HOST:NUMBER "
                        f"with an optional .SCREEN, as :0, :0.0 or localhost:10.0. "
                        f"{HEADLESS_HINT}")
    listens = x_server_listens(display)
    if listens is False:
        raise NoDisplay(f"DISPLAY={display} is set, but no X server listens on it (is Xvfb, "
                        f"the desktop session or the ssh -X tunnel still there?). "
                        f"{HEADLESS_HINT}")
    server, screen = name[1], int(name[2] or 0)
    screens = x_screen_count(server) if listens and screen > 0 else None
    if screens is not None and screen >= screens:
        raise NoDisplay(f"DISPLAY={display} names screen {screen}, but the X server on "
                        f"{server} has {plural(screens, 'screen')} "
                        f"(0{f'-{screens - 1}' if screens > 1 else ''}): set DISPLAY to "
                        f"{server}.0 or {server}")


#: the panels every frame shows (VENTILATOR_PANEL only with the lung model)
PANELS = (USER_PANEL, DEVELOPER_PANEL, READOUTS_PANEL, LEGEND_PANEL, RUN_PANEL)


def over_panel(x: float, y: float, panels=PANELS) -> bool:
    """Whether window point (x, y) (GGUI's cursor: 0..1, y up) lies on one of
    ``panels``."""
    return any(x0 <= x <= x0 + w and y0 <= 1.0 - y <= y0 + h for x0, y0, w, h in panels)


def changed(new, old) -> bool:
    """Whether a widget's value differs from the parameter, at the widget's float32
    precision (ImGui hands 0.005 back as 0.004999999888, which is no edit)."""
    if isinstance(old, bool) or isinstance(old, int):
        return new != old
    return bool(np.float32(new) != np.float32(old))


def ventilator_scalars(sim) -> tuple[float, ...]:
    """The lung model's scalars now, in VENTILATOR_TRACES' order, as
    :meth:`Simulation.metrics` gives them under those keys (airway pressure in cmH2O,
    PEEP included; flow in L/s; volume above end-expiration in mL), read from the lung
    model's state without measuring the mesh."""
    lung = sim.lung.state
    return sim.params.ventilation.peep + lung.p_vent, lung.flow, 1000.0 * lung.volume


@functools.lru_cache(maxsize=None)
def shipped_preset(name: str) -> Params | None:
    """The shipped preset called ``name`` (read once), or None where none is."""
    return load_preset(name) if name in list_presets() else None


def strain_per_vertex(model, x: np.ndarray) -> np.ndarray:
    """Largest |strain| of the edges at each vertex (:func:`edge_strains`: 0 for an edge
    between two attachments, whose length their transforms set)."""
    e = model.edges
    s = edge_strains(model, x)
    out = np.zeros(model.n_vertices)
    np.maximum.at(out, e[:, 0], s)
    np.maximum.at(out, e[:, 1], s)
    return out


class App:
    """One window over one :class:`~taichi_diaphragm.sim.Simulation`."""

    def __init__(self, sim, params: Params, res=(1280, 800), save_dir: Path = Path("."),
                 steps_per_frame: int = 8, script: list[ScriptStep] | None = None,
                 show_window: bool = True, mesh_path: str | os.PathLike | None = None,
                 context_meshes=None, max_fps: int | None = None):
        import taichi as ti

        from ..render import Renderer

        if res[0] < LAYOUT_RES[0] or res[1] < LAYOUT_RES[1]:  # the panels scale, the font not
            print(f"taichi-diaphragm: warning: at {res[0]}x{res[1]} the panels cut their "
                  f"labels and lines (units too); they are laid out for "
                  f"{LAYOUT_RES[0]}x{LAYOUT_RES[1]} or more", file=sys.stderr)
        self.ti = ti
        self.sim = sim
        self.params = params            # what the panel shows (may be pending)
        self.steps_per_frame = steps_per_frame
        self.save_dir = Path(save_dir)
        self.script = list(script or [])
        self.res = res
        self.renderer = Renderer(sim.model.faces, sim.model.n_vertices, res=res,
                                 show_window=show_window, attachment_mask=sim.model.kinematic,
                                 edges=sim.model.edges, fill=0.8, max_fps=max_fps)
        if context_meshes:
            self.renderer.set_context_meshes(context_meshes)
        self.window = self.renderer.window
        self.canvas = self.renderer.canvas
        self.renderer.normalise(sim.model.rest_positions)
        self.camera = OrbitCamera()
        self.chart = StripChart(2, window_s=3 * params.breathing.period)
        self._chart_fields = [vector_field(2, ti.f32, shape=2 * (self.chart.capacity - 1))
                              for _ in range(2)]
        self._frame_field = vector_field(2, ti.f32, shape=10)
        self.ventilator_charts = ventilator_charts(VENTILATOR_CHARTS, self.chart.window_s)
        self._ventilator_fields = [vector_field(2, ti.f32, shape=2 * (c.capacity - 1))
                                   for c in self.ventilator_charts]
        self._ventilator_frame_fields = [vector_field(2, ti.f32, shape=10)
                                         for _ in self.ventilator_charts]
        self.ventilator_shown = False   # whether the last frame drew the ventilator charts
        self.shown_readouts: list[tuple[str, tuple | None]] = []  # the last frame's lines
        self.running = True
        self.colour_mode = "region"
        self.colour_top = {mode: top for mode, (top, _, _) in COLOUR_SCALES.items()}
        self.frame = 0
        self.message, self.message_is_error = "", False
        #: why the simulation paused itself (a divergence), said above the message until
        #: it runs again or is reset: a later note (a screenshot saved) does not hide it
        self.divergence = ""
        self.recording: Path | None = None
        self.record_count = 0
        self.preset_names = self.available_presets()
        self.loaded = params            # the preset as loaded, to drop edits by reloading
        #: the "load preset" button starts at the running preset (reloading drops edits)
        self.preset_index = (self.preset_names.index(params.name)
                             if params.name in self.preset_names else 0)
        self._last_cursor = None
        self._drag_in_view = None       # while a button is held: did the press begin there
        self._fps = 0.0
        self._sps = 0.0
        self._t_last = time.perf_counter()
        self._quit = False
        self.region_colours = None
        # painting (thesis 10.1: the in-simulator selection tool)
        self.mesh_path = Path(mesh_path) if mesh_path else None
        self.painting = False
        self.paint = PaintSession(sim.regions)
        self.paint_region = R.CENTRAL_TENDON
        self.brush_mm = 12.0
        self._stroke = False
        #: wall-clock totals for the benchmark: physics steps, everything else per frame
        self.timing = {"frames": 0, "physics_s": 0.0, "frame_s": 0.0, "steps": 0}
        self._frame_physics_s, self._frame_steps = 0.0, 0
        self._positions = None

    # ---------------------------------------------------------------- parameters
    def apply(self, params: Params) -> bool:
        """Send edited parameters to the simulation; refuse an unstable dt with a message."""
        try:
            now = self.sim.set_params(params)
        except UnstableTimeStep as exc:
            self.say(f"refused: {exc}", error=True)
            return False
        except PresetError as exc:
            self.say(f"refused: {exc}", error=True)
            return False
        self.params = params
        if now:  # the readouts of the new parameters: the loads, and a ventilator mode's
            self.metrics = self.sim.metrics()  # lung figures, at the step shown
        self.say("" if now else "changes apply at the next breath")
        for chart in (self.chart, *self.ventilator_charts):
            chart.window_s = 3 * params.breathing.period
        return True

    def say(self, text: str, error: bool = False) -> None:
        """Show ``text`` at the top of the Readouts, in ``ERROR_COLOUR`` if ``error`` (a
        refusal, a failure, a divergence), else in ``NOTE_COLOUR``."""
        self.message, self.message_is_error = text, error

    def edit(self, path: str, value) -> bool:
        try:
            new = C.with_value(self.params, path, value)
        except PresetError as exc:
            self.say(f"refused: {exc}", error=True)
            return False
        return self.apply(new)

    @contextmanager
    def saving(self, what: str):
        """Around a write: a failure (a full disk, a folder that is not writable) is said
        in the window and on the terminal, and the session goes on."""
        try:
            yield
        except (OSError, RuntimeError) as exc:  # GGUI's save_image raises RuntimeError
            self.say(f"could not save {what}: {exc}", error=True)
            print(f"taichi-diaphragm: {self.message}", file=sys.stderr)

    def save_current_preset(self) -> Path | None:
        path = self.save_dir / f"gui_preset_{time.strftime('%Y%m%d_%H%M%S')}_{self.frame}.yaml"
        with self.saving(f"the preset {path}"):
            self.save_dir.mkdir(parents=True, exist_ok=True)
            save_preset(self.params, path)
            self.say(f"saved {path}")
            return path

    def available_presets(self) -> list[str]:
        """The shipped presets, then those saved from this GUI in ``save_dir``."""
        saved = sorted(str(p) for p in self.save_dir.glob("gui_preset_*.yaml"))
        return list_presets() + saved

    def load_named_preset(self, name_or_file) -> None:
        try:
            p = load_preset(name_or_file)
        except PresetError as exc:
            self.say(str(exc), error=True)
            return
        p.breathing.instant_change = True  # a loaded preset applies at once
        if self.apply(p):
            self.loaded = p
            self.say(f"loaded {name_or_file}")

    # ---------------------------------------------------------------- input
    def handle_mouse(self) -> None:
        ti, w = self.ti, self.window
        x, y = w.get_cursor_pos()
        last, self._last_cursor = self._last_cursor, (x, y)
        # a drag is the 3-D view's only if it began there: one on a slider of a panel
        # (the Legend's, the brush's) moved the camera or painted as well
        if not w.is_pressed(ti.ui.LMB, ti.ui.RMB, ti.ui.MMB):
            self._drag_in_view = None
        elif self._drag_in_view is None:
            shown = (*PANELS, VENTILATOR_PANEL) if self.lung_model_runs else PANELS
            self._drag_in_view = not over_panel(x, y, shown)
        if self.painting:
            self.handle_paint(x, y, bool(self._drag_in_view) and w.is_pressed(ti.ui.LMB))
            if w.is_pressed(ti.ui.LMB):
                return
        if last is None or not self._drag_in_view:
            return
        dx, dy = x - last[0], y - last[1]
        if dx == 0 and dy == 0:
            return
        if w.is_pressed(ti.ui.MMB) or (w.is_pressed(ti.ui.LMB) and w.is_pressed(ti.ui.SHIFT)):
            self.camera.zoom(4.0 * dy)
        elif w.is_pressed(ti.ui.LMB):
            self.camera.orbit(-dx, -dy)
        elif w.is_pressed(ti.ui.RMB):
            self.camera.pan(-dx, -dy)

    def handle_paint(self, x: float, y: float, pressed: bool) -> None:
        """While the button is down, paint under the cursor; on release, apply the stroke."""
        if pressed:
            self.paint_at(x, y)
            self._stroke = True
        elif self._stroke:
            self._stroke = False
            self.apply_regions()

    def paint_at(self, x: float, y: float) -> int:
        """Paint the brush at window point (x, y); returns how many labels changed."""
        from ..views import FOV_DEG

        centre, scale = self.renderer.transform
        o, d = camera_ray((x, y), self.camera.pose(), FOV_DEG, self.res[0] / self.res[1])
        positions = self.sim.positions()
        hit = pick(positions, self.sim.model.faces, o * scale + centre, d)
        if hit is None:
            return 0
        n = self.paint.paint(brush(positions, hit, self.brush_mm), self.paint_region)
        if n:
            self.region_colours = None
        return n

    def apply_regions(self) -> None:
        """Send the painted labels to the running simulation (no restart)."""
        try:
            self.sim.set_regions(self.paint.region)
        except (UnstableTimeStep, ValueError) as exc:
            self.say(f"regions refused: {exc}", error=True)
            return
        self.region_colours = None
        self.say("regions applied")

    def save_regions(self) -> Path | None:
        """Write the painted labels back to the bundle it came from (or a new one)."""
        if self.mesh_path is not None and self.mesh_path.suffix == ".npz":
            path = self.mesh_path
        else:
            path = self.save_dir / f"painted_{time.strftime('%Y%m%d_%H%M%S')}.npz"
        with self.saving(f"the regions to {path}"):
            path.parent.mkdir(parents=True, exist_ok=True)
            self.paint.save(self.sim.mesh, path)
            self.say(f"regions saved to {path}")
            return path

    def paint_widgets(self, w) -> None:
        """Paint controls, at the end of the Run panel (it scrolls); the region's name in
        its colour, made legible on the panel as the Legend's are (muscle's red was
        under the contrast the Legend keeps)."""
        from ..colours import legible_on_panel

        w.text("paint regions:")
        self.painting = w.checkbox("paint mode (left-drag)", self.painting)
        self.paint_region = w.slider_int("region", self.paint_region, 0, R.N_REGIONS - 1)
        w.text(f"  = {R.REGION_NAMES[self.paint_region]}",
               color=legible_on_panel(R.REGION_COLOURS[self.paint_region]))
        self.brush_mm = w.slider_float("brush (mm)", self.brush_mm, 2.0, 40.0)
        if w.button("undo stroke"):
            self.undo_stroke()
        if w.button("save regions to bundle"):
            self.save_regions()

    def undo_stroke(self) -> None:
        """Take the last stroke back and send the labels to the simulation; with none
        left, say so (the button did nothing that could be seen)."""
        if not self.paint.undo():
            self.say("no stroke to undo")
            return
        self.region_colours = None
        self.apply_regions()

    def handle_keys(self) -> None:
        for e in self.window.get_events(self.ti.ui.PRESS):
            if e.key == self.ti.ui.SPACE:
                self.set_running(not self.running)
            elif e.key == STEP_KEY:
                self.step_once()
            elif e.key == self.ti.ui.ESCAPE:
                self._quit = True

    # ---------------------------------------------------------------- physics
    def step_once(self, n: int | None = None) -> None:
        n = self.steps_per_frame if n is None else n
        t0 = time.perf_counter()
        try:
            self.sim.step(n)
        except SimulationDiverged as exc:
            self.running = False
            self.divergence = f"paused: {exc}"
        dt = time.perf_counter() - t0
        self._frame_physics_s += dt
        self._frame_steps += n
        if dt > 0:
            self._sps = 0.9 * self._sps + 0.1 * (n / dt) if self._sps else n / dt
        self._positions = self.sim.positions()
        self.chart.push(self.sim.time, dome_dz(self.sim.model, self.sim.probes, self._positions))
        self.push_ventilator()
        # the full measurements (strains over every edge) only feed the readouts
        if not self.running or self.frame % READOUT_EVERY == 0:
            self.measure()

    @property
    def lung_model_runs(self) -> bool:
        """Whether the simulation runs the lung model (a ventilation mode other than
        none applies; a pending one does not yet)."""
        return self.sim.params.ventilation.mode != "none"

    def push_ventilator(self) -> None:
        """The lung model's scalars onto the ventilator charts, at the simulation's
        time; without the lung model they are emptied, so that a ventilator switched on
        again starts new traces rather than one joined across the gap."""
        if not self.lung_model_runs:
            for chart in self.ventilator_charts:
                chart.clear()
            return
        for chart, value in zip(self.ventilator_charts, ventilator_scalars(self.sim)):
            chart.push(self.sim.time, value)

    def measure(self) -> None:
        """Measure the state shown for the Readouts (``metrics``), unless they are of it
        already. Every READOUT_EVERY frames while it runs, and in a frame that is saved
        (a screenshot, a recorded frame), so that its numbers are of its picture."""
        if self.metrics["step"] != self.sim.step_count:
            self.metrics = self.sim.metrics()

    def reset_view(self, view: str) -> None:
        """A preset view, the rest shape framed in :data:`MESH_RECT`, clear of the
        panels (it lay under the Readouts)."""
        from ..views import FOV_DEG

        self.camera.reset(view)
        self.camera.fit(self.renderer.normalise(self.sim.model.rest_positions), MESH_RECT,
                        self.res[0] / self.res[1], FOV_DEG)

    def set_running(self, running: bool) -> None:
        """Resume (True) or pause the simulation; once it runs again, the divergence
        that paused it is past and no longer said."""
        self.running = running
        if running:
            self.divergence = ""

    def reset(self) -> None:
        """Back to rest at t = 0 (the parameters kept), the charts emptied; a
        divergence said before is of a state no longer there."""
        self.sim.reset()
        self.divergence = ""
        self.say("reset to rest at t = 0 s")
        for chart in (self.chart, *self.ventilator_charts):
            chart.clear()
        self.metrics = self.sim.metrics()

    # ---------------------------------------------------------------- drawing
    def colours(self, x: np.ndarray) -> np.ndarray:
        from ..colours import colour_by_region, colour_by_scalar

        if self.colour_mode == "displacement":
            return colour_by_scalar(np.linalg.norm(x - self.sim.model.rest_positions, axis=1),
                                    0.0, self.colour_top["displacement"])
        if self.colour_mode == "strain":
            return colour_by_scalar(strain_per_vertex(self.sim.model, x), 0.0,
                                    self.colour_top["strain"])
        if self.region_colours is None:
            self.region_colours = colour_by_region(self.paint.region)
        return self.region_colours

    def draw_chart(self) -> None:
        for f, seg in zip(self._chart_fields, self.chart.segments()):
            f.from_numpy(seg)
        self._frame_field.from_numpy(self.chart.frame_segments())
        self.canvas.lines(self._frame_field, width=0.002, color=(0.6, 0.6, 0.6))
        for f, colour in zip(self._chart_fields, CHART_COLOURS):
            self.canvas.lines(f, width=0.003, color=colour)
        self.ventilator_shown = self.lung_model_runs
        if self.ventilator_shown:
            self.draw_ventilator_charts()

    def draw_ventilator_charts(self) -> None:
        """The ventilator charts, each in its outline and with its zero line."""
        for chart, f, frame, colour in zip(self.ventilator_charts, self._ventilator_fields,
                                           self._ventilator_frame_fields,
                                           VENTILATOR_COLOURS):
            f.from_numpy(chart.segments()[0])
            frame.from_numpy(chart.frame_segments())
            self.canvas.lines(frame, width=0.002, color=(0.6, 0.6, 0.6))
            self.canvas.lines(f, width=0.003, color=colour)

    def panel_user(self, gui) -> None:
        p = self.params
        with gui.sub_window("Breathing (thesis Table 2)", *USER_PANEL) as w:
            for s in filter(lambda s: C.acts(p, s.path), C.USER_SLIDERS):
                old = C.get_value(p, s.path)
                new = (w.slider_int(s.label, old, int(s.lo), int(s.hi)) if s.kind == "int"
                       else w.slider_float(s.label, old, s.lo, s.hi))
                if changed(new, old):
                    self.edit(s.path, new)
                    p = self.params
            ps = C.PeriodSlider()
            frames = ps.frames(p, self.steps_per_frame)
            new = w.slider_int(ps.label, frames, *ps.bounds(frames, p, self.steps_per_frame))
            if new != frames:
                try:
                    self.apply(C.with_period_frames(p, new, self.steps_per_frame))
                except PresetError as exc:
                    self.say(f"refused: {exc}", error=True)
                p = self.params
            w.text(f"  T = {p.breathing.period:.2f} s ({60.0 / p.breathing.period:.1f} /min) = "
                   f"{p.steps_per_breath:.0f} physics steps")
            ic = w.checkbox(C.INSTANT_CHANGE.label, p.breathing.instant_change)
            if ic != p.breathing.instant_change:
                self.edit(C.INSTANT_CHANGE.path, ic)
                p = self.params
            label, path, options = C.CHOICES[0]
            if not C.acts(p, path):
                w.text(f"force and {label}: from the lung model of")
                w.text(f"  ventilator {p.ventilation.mode} (Developer panel)")
                return  # the rest of the panel (mode, patient fraction) does not act
            w.text(f"{label}: {p.breathing.mode}")
            for mode in options:
                if w.button(mode):
                    self.edit(path, mode)
            if self.params.breathing.mode == "assisted":
                s = C.PATIENT_FRACTION
                old = C.get_value(self.params, s.path)
                new = w.slider_float(s.label, old, s.lo, s.hi)
                if changed(new, old):
                    self.edit(s.path, new)

    def panel_developer(self, gui) -> None:
        p = self.params
        with gui.sub_window("Developer", *DEVELOPER_PANEL) as w:
            for s in filter(lambda s: C.acts(p, s.path), C.DEVELOPER_SLIDERS):
                old = C.get_value(p, s.path)
                new = w.slider_float(s.label, old, s.lo, s.hi)
                if changed(new, old):
                    self.edit(s.path, new)
                    p = self.params
            if p.ventilation.mode == "none":
                w.text("lung model: choose a ventilator below")
            for label, path, options in C.CHOICES[1:]:
                if not C.acts(p, path):
                    continue
                w.text(f"{label}: {C.get_value(p, path)}")
                for opt in options:
                    if w.button(f"{opt}##{label}"):
                        self.edit(path, opt)
            spf = w.slider_int(C.STEPS_PER_FRAME_LABEL, self.steps_per_frame, 1, 64)
            if spf != self.steps_per_frame:
                self.steps_per_frame = spf

    def panel_controls(self, gui) -> None:
        with gui.sub_window("Run", *RUN_PANEL) as w:
            if w.button("resume (space)###pause" if not self.running
                        else "pause (space)###pause"):
                self.set_running(not self.running)
            if w.button(f"single step ({STEP_KEY})"):
                self.step_once()
            if w.button("reset"):
                self.reset()
            if w.button("save preset"):
                self.save_current_preset()
            name = self.preset_names[self.preset_index] if self.preset_names else "-"
            name = Path(name).name if name.endswith(".yaml") else name
            if w.button(f"load preset: {name}###load") and self.preset_names:
                self.load_named_preset(self.preset_names[self.preset_index])
            if w.button("next preset"):
                self.preset_names = self.available_presets()
                self.preset_index = (self.preset_index + 1) % max(1, len(self.preset_names))
            if w.button("screenshot"):  # saved once the panels are drawn (screenshot())
                self._pending_screenshot = f"screenshot_{self.frame:06d}.png"
            if w.button("stop recording" if self.recording else "record frames"):
                self.toggle_recording()
            for v in ("anterior", "left", "superior", "oblique"):
                if w.button(f"view {v}"):
                    self.reset_view(v)
            w.text("drag: L turn, R pan, M zoom")  # the one hint to the mouse on screen
            self.paint_widgets(w)
        if self._pending_screenshot or self.recording:  # set by a script or a click above
            self.measure()
        self.shown_readouts = self.readout_lines()
        with gui.sub_window("Readouts", *READOUTS_PANEL) as w:
            for text, colour in self.shown_readouts:
                w.text(text, color=colour)
        self.panel_legend(gui)
        self.panel_ventilator(gui)

    def panel_ventilator(self, gui) -> None:
        """With the lung model, the ventilator charts' scales in words, each in its
        trace's colour: the charts have no axes."""
        from ..colours import legible_on_panel

        if not self.lung_model_runs:
            return
        window_s = self.ventilator_charts[0].window_s
        with gui.sub_window(f"Ventilator, last {window_s:.0f} s###Ventilator",
                            *VENTILATOR_PANEL) as w:
            for trace, chart, colour in zip(VENTILATOR_TRACES, self.ventilator_charts,
                                            VENTILATOR_COLOURS):
                w.text(f"{trace.label}: {chart.range_text()}", color=legible_on_panel(colour))

    @property
    def edited(self) -> bool:
        """Whether the panel's parameters differ from the preset they are named after:
        the shipped one of that name (as a run's report compares, ``changed_from_preset``),
        else the one loaded. A preset saved from the GUI keeps its preset's name: loaded
        again, its edits were no edits, and its readout said the shipped preset's name
        alone over other values."""
        return self.params != (shipped_preset(self.params.name) or self.loaded)

    def readout_lines(self) -> list[tuple[str, tuple | None]]:
        """The Readouts' lines, as (text, colour; None for the default): the divergence
        and the message first, so that a refusal's fix is seen however many lines it
        takes, then the state (:meth:`state_lines`), each within the panel's
        MESSAGE_CHARS: a longer one goes on in lines of its own, indented, rather than
        being cut at the panel's edge."""
        lines = [(line, ERROR_COLOUR) for line in textwrap.wrap(self.divergence, MESSAGE_CHARS)]
        lines += [(line, ERROR_COLOUR if self.message_is_error else NOTE_COLOUR)
                  for line in textwrap.wrap(self.message, MESSAGE_CHARS)]
        for text, colour in self.state_lines():
            lines += [(line, colour)
                      for line in textwrap.wrap(text, MESSAGE_CHARS, subsequent_indent="    ")]
        return lines

    def state_lines(self) -> list[tuple[str, tuple | None]]:
        """The Readouts' lines of the state measured last, as (text, colour), unwrapped."""
        from ..views import orientation_lines

        m, sim = self.metrics, self.sim
        said = [(f"{self._fps:6.1f} frames/s   " + (f"{self._sps:7.0f} physics steps/s"
                                                   if self.running else "   paused"), None),
                (f"preset {self.params.name}"
                 + (", edited" if self.edited else ""), None),
                (f"t = {m['time_s']:.2f} s   phase {m['phase']:.2f}   drive {m['drive']:.2f}",
                 None),
                (f"right dome {m['dome_right_dz_mm']:+6.1f} mm", CHART_COLOURS[0]),
                (f"left dome  {m['dome_left_dz_mm']:+6.1f} mm", CHART_COLOURS[1])]
        if "zoa_thickness_mm" in m:   # where ultrasound measures the thickening fraction:
            # the mesh's sheet spacing, not the "muscle t" slider's thickness
            said.append((f"right zone of apposition {m['zoa_thickness_mm']:.2f} mm "
                         "(mesh sheets)", None))
        if "lung_volume_mL" not in m:  # measured without the lung model
            said.append((f"pressure {sim.equivalent_pressure_cmH2O * m['drive']:.1f} of "
                         f"{sim.equivalent_pressure_cmH2O:.1f} cmH2O", None))
        else:
            said += [(f"{sim.params.ventilation.mode}: V {m['lung_volume_mL']:.0f} mL", None),
                     (f"  Paw {m['airway_pressure_cmH2O']:.1f}, Pmus "
                      f"{m['muscle_pressure_cmH2O']:.1f} cmH2O", None)]
        sweep = sim.through_thickness_sweep
        looks, lies = orientation_lines(*self.camera.basis())  # as a saved frame says
        said += [(f"backend {sim.backend}, {sim.schedule} schedule"
                  + (f" ({sweep} wall sweep)" if sweep else ""), None),
                 (f"  {sim.model.n_vertices} vertices", None),
                 (f"chart: domes, {self.chart.scale_text()}", None),
                 (f"view {looks}", None), (f"  {lies}", None)]
        return said

    def panel_legend(self, gui) -> None:
        """The colours' legend, then what the 3-D view draws: the colour mode, the
        springs, the bones and lungs (here, not under the Readouts, where a message of a
        line or two pushed them out of sight)."""
        from ..colours import legend_for_regions, legible_on_panel, scale_legend

        with gui.sub_window("Legend", *LEGEND_PANEL) as w:
            w.text(f"colour by {self.colour_mode}")
            if self.colour_mode == "region":  # the labels drawn, painted ones included;
                # a side's ribs in a line, light to dark, so that the widgets fit below
                for name, colour in legend_for_regions(self.paint.region, join_ribs=True):
                    w.text(f"# {name}", color=legible_on_panel(colour))
            else:
                _, (lo, hi), unit = COLOUR_SCALES[self.colour_mode]
                top = w.slider_float(f"top{unit}", self.colour_top[self.colour_mode], lo, hi)
                if changed(top, self.colour_top[self.colour_mode]):
                    self.colour_top[self.colour_mode] = top
                top = self.colour_top[self.colour_mode]
                for label, colour in scale_legend(top, unit):
                    w.text(f"# {label}", color=legible_on_panel(colour))
            for mode in COLOUR_MODES:
                if w.button(f"by {mode}"):
                    self.colour_mode = mode
            self.renderer.show_edges = w.checkbox("show springs", self.renderer.show_edges)
            if self.renderer.has_context_meshes:
                self.renderer.show_context = w.checkbox("show bones and lungs",
                                                        self.renderer.show_context)

    # ---------------------------------------------------------------- output
    def screenshot(self, path: str | os.PathLike) -> Path | None:
        """Save the window as a PNG at ``path`` (relative to ``save_dir``). Only once the
        frame's panels are drawn: GGUI draws the frame to save it, and with a panel
        still open (a button's click) the process died of a segmentation fault."""
        path = self.save_dir / path
        with self.saving(f"the screenshot {path}"):
            path.parent.mkdir(parents=True, exist_ok=True)
            self.window.save_image(str(path))
            self.say(f"screenshot saved to {path}")
            return path

    def toggle_recording(self) -> None:
        if self.recording:
            self.say(f"recorded {self.record_count} frames to {self.recording}")
            self.recording = None
            return
        folder = self.save_dir / f"recording_{time.strftime('%Y%m%d_%H%M%S')}"
        with self.saving(f"a recording into {folder}"):
            folder.mkdir(parents=True, exist_ok=True)
            self.recording, self.record_count = folder, 0

    def run_script(self) -> None:
        while self.script and self.script[0].frame <= self.frame:
            s = self.script.pop(0)
            for path, value in (s.set or {}).items():
                if not self.edit(path, value):  # shown in the window, and said here
                    print(f"taichi-diaphragm: script, frame {s.frame}: {self.message}",
                          file=sys.stderr)
            if s.colour:
                self.colour_mode = s.colour
            if s.colour_top is not None:
                self.colour_top[self.colour_mode] = s.colour_top
            if s.pause is not None:
                self.set_running(not s.pause)
            if s.paint:
                self.paint_region = R.REGION_IDS[s.paint["region"]]
                self.brush_mm = float(s.paint.get("radius_mm", self.brush_mm))
                self.paint_at(float(s.paint["x"]), float(s.paint["y"]))
                self.apply_regions()
            if s.save_regions:
                self.save_regions()
            if s.screenshot:
                self._pending_screenshot = s.screenshot
            if s.quit:
                self._quit = True

    # ---------------------------------------------------------------- loop
    def run(self, max_frames: int | None = None, dump: str | os.PathLike | None = None) -> int:
        """The frame loop; returns the number of frames shown."""
        self.reset_view("oblique")
        self.metrics = self.sim.metrics()
        gui = self.window.get_gui()
        try:
            self._loop(gui, max_frames)
        finally:  # also when Ctrl-C or SIGTERM ends the session
            if dump:
                self.dump_state(dump)
        return self.frame

    def _loop(self, gui, max_frames: int | None) -> None:
        """Frames until the window closes, a script quits or ``max_frames``."""
        from ..ggui import imgui_settings_aside

        while self.window.running and not self._quit:
            self._pending_screenshot = None
            self.run_script()
            self.handle_keys()
            self.handle_mouse()
            if self.running:
                self.step_once()
            else:  # paused since a frame whose readouts were not measured
                self.measure()
            x = self._positions if self._positions is not None else self.sim.positions()
            self._positions = None
            self.renderer.draw(x, self.colours(x), camera=self.camera.pose())
            self.draw_chart()
            self.panel_user(gui)
            self.panel_developer(gui)
            self.panel_controls(gui)
            if self._pending_screenshot:
                self.screenshot(self._pending_screenshot)
            if self.recording:
                frame = self.recording / f"frame_{self.record_count:05d}.png"
                self.recording = None  # stays off if this frame cannot be written
                with self.saving(f"the recorded frame {frame}"):
                    self.window.save_image(str(frame))
                    self.recording, self.record_count = frame.parent, self.record_count + 1
            with imgui_settings_aside():
                self.window.show()
            self.frame += 1
            now = time.perf_counter()
            if self.frame > UNTIMED_FRAMES:
                self.timing["frames"] += 1
                self.timing["frame_s"] += now - self._t_last
                self.timing["physics_s"] += self._frame_physics_s
                self.timing["steps"] += self._frame_steps
            self._frame_physics_s, self._frame_steps = 0.0, 0
            fps = 1.0 / max(now - self._t_last, 1e-6)
            self._fps = 0.9 * self._fps + 0.1 * fps if self._fps else fps
            self._t_last = now
            if max_frames is not None and self.frame >= max_frames:
                break

    def dump_state(self, path: str | os.PathLike) -> None:
        """Write what a test or a script wants to check: parameters and last metrics."""
        from ..config import to_dict
        from ..views import orientation_lines

        shown = {k: float(v) for k, v in self.metrics.items()}
        self.metrics = self.sim.metrics()
        state = {"frames": self.frame, "params": to_dict(self.sim.params),
                 "schedule": self.sim.schedule,
                 "through_thickness_sweep": self.sim.through_thickness_sweep,
                 "panel_params": to_dict(self.params),
                 "divergence": self.divergence, "message": self.message,
                 "colour_mode": self.colour_mode, "colour_top": dict(self.colour_top),
                 "camera": {"yaw": float(self.camera.yaw), "pitch": float(self.camera.pitch),
                            "distance": float(self.camera.distance)},
                 "view": list(orientation_lines(*self.camera.basis())),  # as the Readouts
                 "metrics": {k: float(v) for k, v in self.metrics.items()},
                 "readouts": shown,  # what the Readouts panel showed last
                 "readout_lines": [text for text, _ in self.shown_readouts],
                 "region_counts": {R.REGION_NAMES[i]: int(c) for i, c in enumerate(
                     np.bincount(self.sim.regions, minlength=R.N_REGIONS))},
                 "chart_min_right_mm": float(min((y[0] for y in self.chart.y), default=0.0)),
                 "ventilator_chart": {"shown": self.ventilator_shown, "traces": {
                     trace.key: chart.state() for trace, chart in zip(
                         VENTILATOR_TRACES, self.ventilator_charts)}},
                 "fps": self._fps, "physics_steps_per_s": self._sps, "timing": self.timing}
        with atomic_write(path, "w") as fh:
            fh.write(yaml.safe_dump(state, sort_keys=False))
