"""The real GUI window under Xvfb, driven like a user with xdotool (no mocks).

A module fixture starts ``Xvfb :N -screen 0 1280x800x24`` on a free display number and
every GUI runs as ``python -m taichi_diaphragm.cli gui`` in a subprocess with
``DISPLAY=:N`` and ``cwd=tmp_path``, so that nothing a session writes by a relative
path stays behind. Xvfb and xdotool are required: CI installs them (``scripts/test.sh``), so a
missing one fails these tests with a message, it never skips them.

xdotool works on this stack: ``mousemove --window`` warps the real pointer and
``mousedown``/``mouseup`` (no ``--window``) go through XTEST, so GLFW gets ordinary X
events and ImGui sees the press, the drag across frames and the release. ImGui's GLFW
backend reads the cursor position only while the window has the input focus; under
Xvfb without a window manager the GLFW window already has it once mapped, and the test
sets it anyway (``windowfocus``). There is no window manager, so the window stays where
GLFW put it (100, 100 here, partly off a 1280x800 screen): the test moves it to (0, 0).

Where to click is computed, not measured: the panel fractions come from
:mod:`taichi_diaphragm.gui.app` (``PANEL_W``, ``RIGHT_W``) and the ``sub_window`` calls
there (user panel 0.45 of the height, "Run" from 0.40), and the widget rows from
ImGui's default style (13 px font, frame padding (4, 3), item spacing (8, 4), window
padding 8, item width 65 % of the window, slider grab 10 px with 2 px padding). Before
touching anything the test checks that geometry against a screenshot the same window
took of itself at frame 3 (slider frame edges, the grab at the preset's 30 N, the
"save preset" button), so a layout change fails loudly instead of clicking the wrong
widget; the released slider value must then match the pixel it was released at.

The drag ends at 15 % of the "force (N)" track (about 89 N, three times the preset's
30 N), not at 80 %: with the quiet_breathing solver settings and the default mesh the
simulation diverges (runaway strain > solver.max_strain 4) within a few frames for any
breath force from about 150 N up when it is applied at once, and the GUI then pauses
the simulation, so a deeper dome would only show the rolled-back diverged state. The
tests assert the simulation ran every frame (``metrics.step == frames x 8``).
"""
from __future__ import annotations

import glob
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from taichi_diaphragm.config import load_preset
from taichi_diaphragm.gui import controls as C
from taichi_diaphragm.gui.app import PANEL_W, RIGHT_W
from taichi_diaphragm.mesh.procedural import generate_diaphragm
from taichi_diaphragm.regions import CENTRAL_TENDON, MUSCLE, REGION_COLOURS

W, H = 1280, 800
FRAMES = 300                   # 3 breaths of quiet_breathing at 8 steps a frame (T = 4 s)
STEPS_PER_FRAME = 8
PRESET = "quiet_breathing"
BG_3D = np.array([0.13, 0.14, 0.17]) * 255     # Renderer's default background

# layout of taichi_diaphragm/gui/app.py: sub_window(name, x, y, w, h) in window fractions
USER_PANEL = (0.0, 0.0, PANEL_W, 0.45)          # "Breathing (thesis Table 2)"
RUN_PANEL = (1.0 - RIGHT_W, 0.40, RIGHT_W, 0.60)
RUN_BUTTONS = ("pause", "single step", "reset", "save preset", "load preset", "next preset",
               "screenshot")
# ImGui default style (ProggyClean 13 px)
FONT, FRAME_PAD_Y, ITEM_SPACING_Y, WINDOW_PAD = 13, 3, 4, 8
FRAME_H = FONT + 2 * FRAME_PAD_Y                # 19: a slider or button row
TITLE_H = FONT + 2 * FRAME_PAD_Y                # 19: a window title bar
ROW_PITCH = FRAME_H + ITEM_SPACING_Y            # 23
GRAB, GRAB_PAD = 10, 2                          # style.GrabMinSize, slider grab padding
FORCE = next(s for s in C.USER_SLIDERS if s.path == "breathing.breath_force")
FORCE_ROW = C.USER_SLIDERS.index(FORCE)         # 5: sliders come first, in this order
DRAG_TO = 0.15                                  # fraction of the force slider's track


def row_centre_y(panel_y_frac: float, row: int) -> float:
    """Window y (px) of the centre of widget row ``row`` of a panel at ``panel_y_frac``."""
    return panel_y_frac * H + TITLE_H + WINDOW_PAD + row * ROW_PITCH + FRAME_H / 2


class Slider:
    """Pixel geometry of a slider in the user panel, from the panel fraction and style."""

    def __init__(self, row: int, lo: float, hi: float):
        self.lo, self.hi = lo, hi
        self.x0 = USER_PANEL[0] * W + WINDOW_PAD                 # frame left edge
        self.width = int(USER_PANEL[2] * W * 0.65)               # ImGui ItemWidthDefault
        self.x1 = self.x0 + self.width                           # frame right edge (excl.)
        self.y = row_centre_y(USER_PANEL[1], row)
        self.usable0 = self.x0 + GRAB_PAD + GRAB / 2
        self.usable = self.width - 2 * GRAB_PAD - GRAB

    def x_of(self, value: float) -> float:
        return self.usable0 + self.usable * (value - self.lo) / (self.hi - self.lo)

    def value_at(self, x: float) -> float:
        t = min(max((x - self.usable0) / self.usable, 0.0), 1.0)
        return self.lo + t * (self.hi - self.lo)

    @property
    def px(self) -> float:
        """Value per pixel."""
        return (self.hi - self.lo) / self.usable


FORCE_SLIDER = Slider(FORCE_ROW, FORCE.lo, FORCE.hi)
SAVE_BUTTON = (RUN_PANEL[0] * W + WINDOW_PAD + 24,
               row_centre_y(RUN_PANEL[1], RUN_BUTTONS.index("save preset")))


# ------------------------------------------------------------------------ helpers
def need(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        pytest.fail(f"{tool} is not installed: the GUI window tests need it "
                    f"(apt-get install {'xvfb' if tool == 'Xvfb' else tool}; "
                    "scripts/test.sh installs it)", pytrace=False)
    return path


def free_display(start: int = 90) -> int:
    for n in range(start, 400):
        if not (os.path.exists(f"/tmp/.X11-unix/X{n}") or os.path.exists(f"/tmp/.X{n}-lock")):
            return n
    raise RuntimeError("no free X display number in :90..:399")


@pytest.fixture(scope="module")
def display():
    xvfb, xdotool = need("Xvfb"), need("xdotool")
    last_err = ""
    n = 90
    for _attempt in range(5):
        n = free_display(n)
        proc = subprocess.Popen([xvfb, f":{n}", "-screen", "0", f"{W}x{H}x24", "-nolisten",
                                 "tcp", "-noreset"], stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
        env = {**os.environ, "DISPLAY": f":{n}"}
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and proc.poll() is None:
            ok = subprocess.run([xdotool, "getdisplaygeometry"], env=env,
                                capture_output=True, text=True)
            if ok.returncode == 0:
                assert ok.stdout.split() == [str(W), str(H)], ok.stdout
                break
            time.sleep(0.1)
        else:
            if proc.poll() is None:
                proc.kill()
            last_err = proc.communicate()[1][-2000:]
            n += 1          # taken meanwhile, or broken: try the next number
            continue
        try:
            yield f":{n}"
        finally:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return
    pytest.fail(f"Xvfb did not start on a free display: {last_err}", pytrace=False)


def gui_env(display: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "WAYLAND_DISPLAY"}
    env["DISPLAY"] = display
    return env


#: the frame rate the sessions are held to: about this machine's (2 vCPUs, lavapipe,
#: 15-20 frames/s), so that on a faster one the clicks and drags, which take seconds,
#: still land within FRAMES frames
MAX_FPS = 20


def gui_cmd(tmp: Path, *extra) -> list[str]:
    return [sys.executable, "-m", "taichi_diaphragm.cli", "gui", "--preset", PRESET,
            "--arch", "cpu", "--res", f"{W}x{H}", "--steps-per-frame", str(STEPS_PER_FRAME),
            "--save-dir", str(tmp), "--frames", str(FRAMES), "--dump", str(tmp / "dump.yaml"),
            "--max-fps", str(MAX_FPS), *map(str, extra)]


def write_script(path: Path, steps: list[dict]) -> Path:
    path.write_text(yaml.safe_dump(steps))
    return path


def read_png(path: Path) -> np.ndarray:
    import matplotlib.image as mpimg  # test-only reader
    return np.round(mpimg.imread(path)[..., :3] * 255).astype(int)


def wait_png(path: Path, proc: subprocess.Popen, timeout: float) -> np.ndarray:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists():
            try:
                img = read_png(path)
                if img.shape[:2] == (H, W):
                    return img
            except Exception:  # still being written
                pass
        if proc.poll() is not None:
            break
        time.sleep(0.1)
    pytest.fail(f"the GUI did not write {path.name} (exit {proc.poll()})", pytrace=False)


def finish(proc: subprocess.Popen, tmp: Path, timeout: float = 150):
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        pytest.fail(f"the GUI did not finish {FRAMES} frames in {timeout} s", pytrace=False)
    out, err = (tmp / "stdout.txt").read_text(), (tmp / "stderr.txt").read_text()
    return proc.returncode, out, err


def start_gui(tmp: Path, display: str, *extra) -> subprocess.Popen:
    with open(tmp / "stdout.txt", "w") as out, open(tmp / "stderr.txt", "w") as err:
        return subprocess.Popen(gui_cmd(tmp, *extra), cwd=tmp, env=gui_env(display),
                                stdout=out, stderr=err)


class X:
    """xdotool on one display."""

    def __init__(self, display: str):
        self.env = {**os.environ, "DISPLAY": display}

    def __call__(self, *args) -> str:
        r = subprocess.run(["xdotool", *map(str, args)], env=self.env, capture_output=True,
                           text=True, timeout=20)
        assert r.returncode == 0, f"xdotool {' '.join(map(str, args))}: {r.stderr}"
        return r.stdout

    def find_window(self, name: str, proc: subprocess.Popen, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            r = subprocess.run(["xdotool", "search", "--onlyvisible", "--name", f"^{name}$"],
                               env=self.env, capture_output=True, text=True, timeout=20)
            if r.returncode == 0 and r.stdout.split():
                return r.stdout.split()[0]
            if proc.poll() is not None:
                break
            time.sleep(0.1)
        pytest.fail(f"no window named {name!r} appeared (GUI exit {proc.poll()})",
                    pytrace=False)

    def ready_window(self, proc: subprocess.Popen, ready: Path) -> str:
        """The GUI's window, at the screen's corner (there is no window manager to keep
        it all on screen) and focused, once the GUI has written its screenshot
        ``ready``; its id."""
        wid = self.find_window("taichi_diaphragm", proc, timeout=90)
        self("windowmove", "--sync", wid, 0, 0)
        self("windowfocus", "--sync", wid)
        wait_png(ready, proc, timeout=60)
        return wid

    def geometry(self, wid: str) -> dict:
        out = self("getwindowgeometry", "--shell", wid)
        return {k: int(v) for k, v in (ln.split("=") for ln in out.split()) if k != "SCREEN"}


# ------------------------------------------------------------------------ colours
def is_3d_background(img):
    return np.abs(img - BG_3D).max(axis=-1) <= 4


def is_bluish(img):
    """ImGui's default dark theme: slider frames, grabs, buttons (blue over grey)."""
    return img[..., 2] - img[..., 0] >= 25


def mesh_masks(img):
    """Shaded muscle (red-brown, (0.78, 0.30, 0.28)) and tendon (off-white) pixels."""
    r, g, b = (img[..., i].astype(float) for i in range(3))
    muscle = (r >= 60) & (r >= 1.8 * g) & (r >= 1.8 * b)
    tendon = (r >= 150) & (g >= 150) & (b >= 140) & (img.max(-1) - img.min(-1) <= 45)
    return muscle, tendon


def test_mesh_colour_model_matches_region_colours():
    """The masks above are about the real region colours (guards the test itself)."""
    muscle = np.round(REGION_COLOURS[MUSCLE] * 255)[None, None]
    tendon = np.round(REGION_COLOURS[CENTRAL_TENDON] * 255)[None, None]
    for shade in (0.45, 0.7, 1.0):
        assert mesh_masks((muscle * shade).astype(int))[0].all(), shade
    assert mesh_masks(tendon.astype(int))[1].all()
    bg = BG_3D.round().astype(int)[None, None]
    assert not mesh_masks(bg)[0].any() and not mesh_masks(bg)[1].any()


# ------------------------------------------------------------------------ runs
@pytest.fixture(scope="module")
def baseline(display, tmp_path_factory):
    """The preset untouched for FRAMES frames, with a screenshot at frame 40."""
    tmp = tmp_path_factory.mktemp("gui_baseline")
    script = write_script(tmp / "script.yaml", [{"frame": 40, "screenshot": str(tmp / "shot.png")}])
    t0 = time.monotonic()
    proc = start_gui(tmp, display, "--script", script)
    rc, out, err = finish(proc, tmp)
    return {"tmp": tmp, "rc": rc, "out": out, "err": err, "wall": time.monotonic() - t0,
            "dump": yaml.safe_load((tmp / "dump.yaml").read_text())
            if (tmp / "dump.yaml").exists() else None}


@pytest.fixture(scope="module")
def dragged(display, tmp_path_factory):
    """A user drags "force (N)" to DRAG_TO of its track, then clicks "save preset"."""
    tmp = tmp_path_factory.mktemp("gui_dragged")
    before = tmp / "before.png"
    script = write_script(tmp / "script.yaml", [{"frame": 3, "screenshot": str(before)}])
    x = X(display)
    proc = start_gui(tmp, display, "--script", script)
    try:
        wid = x.find_window("taichi_diaphragm", proc, timeout=90)
        x("windowmove", "--sync", wid, 0, 0)   # no window manager: keep it all on screen
        geo = x.geometry(wid)
        assert (geo["WIDTH"], geo["HEIGHT"]) == (W, H), geo
        assert (geo["X"], geo["Y"]) == (0, 0), geo
        x("windowfocus", "--sync", wid)
        img = wait_png(before, proc, timeout=60)
        check_layout(img)
        s = FORCE_SLIDER
        x_press, x_release = round(s.x_of(load_preset(PRESET).breathing.breath_force)), \
            round(s.usable0 + DRAG_TO * s.usable)
        y = round(s.y)
        x("mousemove", "--window", wid, x_press, y)
        time.sleep(0.3)
        x("mousedown", 1)
        time.sleep(0.3)
        for xi in np.linspace(x_press, x_release, 8)[1:]:
            x("mousemove", "--window", wid, round(xi), y)
            time.sleep(0.08)
        time.sleep(0.3)
        x("mouseup", 1)
        time.sleep(0.3)
        x("mousemove", "--window", wid, round(SAVE_BUTTON[0]), round(SAVE_BUTTON[1]))
        time.sleep(0.3)
        x("mousedown", 1)
        time.sleep(0.3)
        x("mouseup", 1)
        deadline = time.monotonic() + 30
        while not glob.glob(str(tmp / "gui_preset_*.yaml")) and time.monotonic() < deadline \
                and proc.poll() is None:
            time.sleep(0.1)
        x("mousemove", "--window", wid, W // 2, H - 5)    # leave the widgets alone
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    rc, out, err = finish(proc, tmp)
    dump = tmp / "dump.yaml"
    return {"tmp": tmp, "rc": rc, "out": out, "err": err, "x_release": x_release,
            "saved": sorted(tmp.glob("gui_preset_*.yaml")),
            "dump": yaml.safe_load(dump.read_text()) if dump.exists() else None}


def check_layout(img: np.ndarray) -> None:
    """The window really has the force slider and save button where the test clicks."""
    s = FORCE_SLIDER
    y = round(s.y)
    row = is_bluish(img[y, : round(USER_PANEL[2] * W)])
    xs = np.flatnonzero(row)
    assert xs.size and abs(xs[0] - s.x0) <= 1 and abs(xs[-1] - (s.x1 - 1)) <= 1, (
        f"force slider frame not at x {s.x0:.0f}..{s.x1 - 1:.0f} on row y {y}: "
        f"bluish x {xs[:1]}..{xs[-1:]} - the panel layout changed")
    col = np.flatnonzero(is_bluish(img[:, round(s.x0) + 3]))
    top = round(s.y - FRAME_H / 2)
    assert set(range(top, top + FRAME_H)) <= set(col) and top - 2 not in col \
        and top + FRAME_H + 1 not in col, f"force slider row is not at y {top}..{top + FRAME_H}"
    grab = np.flatnonzero(np.abs(img[y, : round(s.x1)] - (61, 133, 224)).max(-1) <= 12)
    f0 = load_preset(PRESET).breathing.breath_force
    assert grab.size and abs(grab.mean() - s.x_of(f0)) <= 1.5, (
        f"force slider grab at x {grab.mean() if grab.size else None}, expected "
        f"{s.x_of(f0):.1f} for {f0} N")
    bx, by = (round(v) for v in SAVE_BUTTON)
    button = is_bluish(img[by - 8: by + 8, bx - 15: bx + 15])   # label text inside
    assert button[[0, 1, -2, -1]].all() and button.mean() > 0.6, \
        f"no button under the 'save preset' click point {(bx, by)}"
    assert not is_bluish(img[round(by - FRAME_H / 2) - 2, bx]), "button rows moved"


# ------------------------------------------------------------------------ tests
def test_window_shows_panels_and_mesh(baseline):
    assert baseline["rc"] == 0, baseline["err"][-3000:]
    assert "Traceback" not in baseline["err"], baseline["err"][-3000:]
    assert baseline["dump"]["schedule"] == "serial"
    assert baseline["dump"]["through_thickness_sweep"] == "serial", "the CPU sweeps serially"
    img = read_png(baseline["tmp"] / "shot.png")
    assert img.shape[:2] == (H, W)

    # the user panel: ImGui colours, text, widgets - not the 3-D view's background
    x0, y0, pw, ph = USER_PANEL
    panel = img[int(y0 * H) + TITLE_H: int(ph * H) - 2, 2: int(pw * W) - 2]
    assert is_3d_background(panel).mean() < 0.02, "the 3-D background shows through the panel"
    dark = (panel.max(-1) <= 30).mean()          # WindowBg (0.06, 0.06, 0.06, 0.94)
    assert dark > 0.35, f"panel background covers only {dark:.0%}"
    widgets = is_bluish(panel).mean()
    assert widgets > 0.10, f"slider frames cover only {widgets:.0%} of the panel"
    bright = panel.min(-1) >= 200                # white text
    assert bright.sum() > 800, f"only {bright.sum()} text pixels in the panel"
    # text-like: many short bright runs along the rows, not one bright block
    edges = np.abs(np.diff(bright.astype(int), axis=1)).sum()
    assert edges > 1500, f"panel has little text-like contrast ({edges} edges)"

    # the 3-D view between the panels, above the chart and below the readouts
    view = img[int(0.37 * H): int(0.80 * H), int((PANEL_W + 0.01) * W): int((0.99 - RIGHT_W) * W)]
    muscle, tendon = mesh_masks(view)
    assert muscle.mean() > 0.05, f"muscle colour on only {muscle.mean():.1%} of the view"
    assert tendon.mean() > 0.01, f"tendon colour on only {tendon.mean():.1%} of the view"
    assert is_3d_background(view).mean() > 0.2, "no background around the mesh"
    # the right panels are there too
    legend = img[TITLE_H: int(0.38 * H), int((1 - RIGHT_W) * W) + 2: W - 2]
    assert is_3d_background(legend).mean() < 0.02


def test_dragging_force_slider_changes_simulation(baseline, dragged):
    assert dragged["rc"] == 0, dragged["err"][-3000:]
    assert "Traceback" not in dragged["err"], dragged["err"][-3000:]
    d, b = dragged["dump"], baseline["dump"]
    assert d is not None and b is not None
    f0 = load_preset(PRESET).breathing.breath_force
    assert b["params"]["breathing"]["breath_force"] == pytest.approx(f0)
    want = FORCE_SLIDER.value_at(dragged["x_release"])
    for key in ("panel_params", "params"):          # shown and active in the simulation
        got = d[key]["breathing"]["breath_force"]
        assert abs(got - want) <= 1.5 * FORCE_SLIDER.px, (
            f"{key}: breath_force {got:.2f} N after dragging to x {dragged['x_release']}, "
            f"expected {want:.2f} N (preset {f0} N)")
    assert d["params"]["breathing"]["breath_force"] > 2.5 * f0
    # every frame stepped the physics: no divergence, no accidental pause
    for run in (b, d):
        assert run["frames"] == FRAMES
        assert run["metrics"]["step"] == FRAMES * STEPS_PER_FRAME, run["metrics"]
    # the save (after the drag) came early enough for a whole breath at the new force
    frame_saved = int(dragged["saved"][0].stem.rsplit("_", 1)[1]) if dragged["saved"] else None
    assert frame_saved is not None and frame_saved < FRAMES - 110, frame_saved
    base, new = b["chart_min_right_mm"], d["chart_min_right_mm"]
    assert base < -5.0, f"the untouched dome hardly moved ({base:.1f} mm)"
    assert new < 2.0 * base, (f"right dome went to {new:.1f} mm at {want:.0f} N, "
                              f"{base:.1f} mm at {f0} N: the mesh did not respond")
    # and about in proportion (the dome's response is close to linear in the force)
    ratio = (new / base) / (d["params"]["breathing"]["breath_force"] / f0)
    assert 0.6 < ratio < 1.5, f"dome {new:.1f} vs {base:.1f} mm is not in proportion"


def test_saved_preset_loads_and_runs(dragged, tmp_path):
    assert dragged["rc"] == 0, dragged["err"][-3000:]
    saved = dragged["saved"]
    assert len(saved) == 1, f"'save preset' click wrote {saved}"
    p = load_preset(saved[0])
    assert p.breathing.breath_force == dragged["dump"]["params"]["breathing"]["breath_force"]
    assert p.breathing.breath_force > 2.5 * load_preset(PRESET).breathing.breath_force
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "taichi_diaphragm.cli", "run", "--preset",
                        str(saved[0]), "--arch", "cpu", "--steps", "20", "--no-frames",
                        "--no-progress", "--out", str(out)], cwd=tmp_path,
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Traceback" not in r.stderr
    assert load_preset(out / "params.yaml") == p


def test_the_running_xvfb_is_found_listening(display):
    """check_display's probe (gui.app.x_server_listens) sees the real server."""
    from taichi_diaphragm.gui.app import x_server_listens

    assert x_server_listens(display) is True


def opened_a_window(run: subprocess.CompletedProcess) -> bool:
    """Whether a finished GUI command showed its window: the line it ends a session with.
    (An imgui.ini in the working directory told it once; none is written there now.)"""
    return "gui closed after" in run.stdout


def test_opened_a_window_tells_a_session_that_ran(display, tmp_path):
    """The check that the tests above use sees a window that did open."""
    r = subprocess.run([*gui_cmd(tmp_path), "--frames", "2"], cwd=tmp_path,
                       env=gui_env(display), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and opened_a_window(r), (r.stdout[-500:], r.stderr[-1500:])
    assert not list(tmp_path.glob("imgui.ini")), "ImGui's layout left in the working folder"


def test_max_fps_holds_the_frame_rate(display, tmp_path):
    """--max-fps 5 draws no more than 5 frames a second (GGUI's fps_limit): the rate the
    window measures, over 25 frames, stays at it, where without it this 2k session runs
    at 20 or more. (A bound from below on the time taken: a slow machine only meets it
    more easily.)"""
    mesh = tmp_path / "m.npz"
    generate_diaphragm(2000).save(mesh)
    r = subprocess.run([*gui_cmd(tmp_path, "--mesh", mesh, "--max-fps", "5"), "--frames", "25"],
                       cwd=tmp_path, env=gui_env(display), capture_output=True, text=True,
                       timeout=180)
    assert r.returncode == 0 and opened_a_window(r), (r.stdout[-500:], r.stderr[-1500:])
    dump = yaml.safe_load((tmp_path / "dump.yaml").read_text())
    assert 0 < dump["fps"] <= 5.5, dump["fps"]


def test_unusable_save_dir_or_dump_is_refused_before_the_window_opens(display, tmp_path):
    """Where the GUI would save (--save-dir) or dump (--dump) is checked up front, and a
    dump into a folder that does not exist yet (lost at exit, after the session, before)
    makes the folder."""
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for flag, value, said in (("--dump", a_file / "d.yaml", "--dump"),
                              ("--dump", tmp_path / "d.txt", "the file is written as YAML"),
                              ("--save-dir", a_file, "is a file, not a folder")):
        cmd = [sys.executable, "-m", "taichi_diaphragm.cli", "gui", "--arch", "cpu",
               "--frames", "2", flag, str(value)]
        r = subprocess.run(cmd, cwd=tmp_path, env=gui_env(display), capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 2 and said in r.stderr, (flag, r.returncode, r.stderr[-1500:])
        assert "Traceback" not in r.stderr
        assert not opened_a_window(r), "a window was opened anyway"
    dump = tmp_path / "new_dir" / "d.yaml"
    r = subprocess.run([sys.executable, "-m", "taichi_diaphragm.cli", "gui", "--arch", "cpu",
                        "--frames", "2", "--dump", str(dump)], cwd=tmp_path,
                       env=gui_env(display), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and yaml.safe_load(dump.read_text())["frames"] == 2, r.stderr


def test_sigterm_ends_the_session_with_its_dump_written(display, tmp_path):
    """SIGTERM (a logout, a timeout) used to kill the GUI silently, without --dump; it
    now ends the session with a line, exit 143, and the dump of where it was."""
    script = write_script(tmp_path / "ready.yaml", [{"frame": 5, "screenshot": "ready.png"}])
    proc = start_gui(tmp_path, display, "--script", script)
    deadline = time.monotonic() + 120
    while not (tmp_path / "ready.png").exists() and proc.poll() is None:
        assert time.monotonic() < deadline, "the window did not show 5 frames"
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    code, _, err = finish(proc, tmp_path)
    assert code == 143 and "Traceback" not in err, (code, err[-2000:])
    assert "gui stopped by SIGTERM after" in err, err[-2000:]
    dump = yaml.safe_load((tmp_path / "dump.yaml").read_text())
    assert 0 < dump["frames"] < FRAMES, dump["frames"]


def dump_after_click(display, tmp_path, script, ready: str, button: str, *gui_args) -> dict:
    """Open the GUI with ``script`` (and ``gui_args``), wait for its screenshot
    ``ready``, click the Run panel's ``button`` and close with Escape: the ``--dump``,
    once the window closed cleanly."""
    x = X(display)
    proc = start_gui(tmp_path, display, *gui_args, "--script", script)
    try:
        wid = x.ready_window(proc, tmp_path / ready)
        click_run_button(x, wid, button)
        x("key", "Escape")
    finally:
        code, _, err = finish(proc, tmp_path)
    assert code == 0 and "Traceback" not in err, err[-2000:]
    return yaml.safe_load((tmp_path / "dump.yaml").read_text())


def click_run_button(x: "X", wid: str, name: str) -> None:
    """A real click on the Run panel's button ``name``."""
    bx = RUN_PANEL[0] * W + WINDOW_PAD + 24
    x("mousemove", "--window", wid, round(bx), round(row_centre_y(RUN_PANEL[1],
                                                                  RUN_BUTTONS.index(name))))
    time.sleep(0.3)
    x("mousedown", 1)
    time.sleep(0.3)
    x("mouseup", 1)
    time.sleep(1.0)


def drag(x: "X", wid: str, start, end, button: int = 1) -> None:
    """A real press at ``start``, moves to ``end`` across frames, and the release."""
    x("mousemove", "--window", wid, *map(round, start))
    time.sleep(0.3)
    x("mousedown", button)
    time.sleep(0.2)
    for t in np.linspace(0.0, 1.0, 8)[1:]:
        x("mousemove", "--window", wid, *(round(a + t * (b - a)) for a, b in zip(start, end)))
        time.sleep(0.08)
    time.sleep(0.2)
    x("mouseup", button)
    time.sleep(0.5)


def test_a_drag_on_a_panel_slider_leaves_the_camera_and_one_in_the_view_orbits(
        display, tmp_path):
    """Dragging the Legend's "top" slider also orbited the 3-D view (only the left
    panels were kept out of the camera drags)."""
    from taichi_diaphragm.gui.app import LEGEND_PANEL
    from taichi_diaphragm.gui.camera import VIEW_ANGLES

    script = write_script(tmp_path / "legend.yaml", [
        {"frame": 1, "colour": "displacement", "pause": True},
        {"frame": 3, "screenshot": "ready.png"}])
    x = X(display)
    proc = start_gui(tmp_path, display, "--script", script)
    # the Legend's rows: "colour by displacement" (a text line), then the top slider
    slider_y = (LEGEND_PANEL[1] * H + TITLE_H + WINDOW_PAD + FONT + ITEM_SPACING_Y
                + FRAME_H / 2)
    slider_x = LEGEND_PANEL[0] * W + WINDOW_PAD + 20
    try:
        wid = x.ready_window(proc, tmp_path / "ready.png")
        drag(x, wid, (slider_x, slider_y), (slider_x + 100, slider_y))
        x("key", "Escape")
    finally:
        code, _, err = finish(proc, tmp_path)
    assert code == 0 and "Traceback" not in err, (code, err[-2000:])
    dump = yaml.safe_load((tmp_path / "dump.yaml").read_text())
    assert dump["colour_top"]["displacement"] > 40.0, dump["colour_top"]  # it was 20
    assert (dump["camera"]["yaw"], dump["camera"]["pitch"]) == VIEW_ANGLES["oblique"], \
        dump["camera"]
    # the same drag over the 3-D view turns it
    (tmp_path / "ready.png").unlink()
    proc = start_gui(tmp_path, display, "--script", script)
    try:
        wid = x.ready_window(proc, tmp_path / "ready.png")
        drag(x, wid, (0.5 * W, 0.55 * H), (0.5 * W + 100, 0.55 * H))
        x("key", "Escape")
    finally:
        code, _, err = finish(proc, tmp_path)
    assert code == 0 and "Traceback" not in err, (code, err[-2000:])
    dump = yaml.safe_load((tmp_path / "dump.yaml").read_text())
    assert abs(dump["camera"]["yaw"] - VIEW_ANGLES["oblique"][0]) > 5.0, dump["camera"]


def test_the_screenshot_button_saves_the_window_and_the_session_goes_on(display, tmp_path):
    """A click on "screenshot" killed the GUI (SIGSEGV, exit 139) just after it wrote
    the file: it saved the image with the Run panel still open."""
    script = write_script(tmp_path / "ready.yaml", [{"frame": 3, "screenshot": "ready.png"}])
    x = X(display)
    proc = start_gui(tmp_path, display, "--script", script)
    try:
        wid = x.ready_window(proc, tmp_path / "ready.png")
        for _ in range(2):
            click_run_button(x, wid, "screenshot")
        assert proc.poll() is None, f"the GUI ended (exit {proc.poll()})"
        x("key", "Escape")
    finally:
        code, _, err = finish(proc, tmp_path)
    assert code == 0 and "Traceback" not in err, (code, err[-2000:])
    shots = sorted(tmp_path.glob("screenshot_*.png"))
    assert len(shots) == 2, shots
    assert not (tmp_path / "imgui.ini").exists(), "ImGui's layout left in the user's folder"
    for shot in shots:
        img = read_png(shot)
        assert img.shape[:2] == (H, W) and is_bluish(img).mean() > 0.01  # the panels


def test_load_preset_reloads_the_running_preset_dropping_edits(display, tmp_path):
    """A click on "load preset: ..." as the window opens reloads the preset it runs
    (it offered the first of the list, assisted, and loaded that)."""
    script = write_script(tmp_path / "edit.yaml", [
        {"frame": 2, "set": {"breathing.breath_force": 45.0}},
        {"frame": 4, "screenshot": "edited.png"}])
    dump = dump_after_click(display, tmp_path, script, "edited.png", "load preset")
    assert dump["params"]["name"] == PRESET, dump["params"]["name"]
    f0 = load_preset(PRESET).breathing.breath_force
    assert dump["params"]["breathing"]["breath_force"] == f0 != 45.0


def test_keys_single_step_and_close(display, tmp_path):
    """Real key presses: paused at frame 15, two presses of the single-step key advance
    one frame's steps each, and Escape closes."""
    from taichi_diaphragm.gui.app import STEP_KEY

    script = write_script(tmp_path / "pause.yaml", [
        {"frame": 15, "pause": True}, {"frame": 16, "screenshot": "paused.png"}])
    x = X(display)
    proc = start_gui(tmp_path, display, "--script", script)
    try:
        wid = x.find_window("taichi_diaphragm", proc, timeout=90)
        x("windowfocus", "--sync", wid)
        wait_png(tmp_path / "paused.png", proc, timeout=60)
        for key in (STEP_KEY, STEP_KEY, "Escape"):
            x("key", key)
            time.sleep(0.5)
    finally:
        code, _, err = finish(proc, tmp_path)
    assert code == 0 and "Traceback" not in err, err[-2000:]
    dump = yaml.safe_load((tmp_path / "dump.yaml").read_text())
    assert FRAMES > dump["frames"] > 16, dump["frames"]
    assert dump["metrics"]["step"] == (15 + 2) * STEPS_PER_FRAME, dump["metrics"]["step"]


def test_paused_readouts_are_of_the_step_shown(display, tmp_path):
    """While it runs the Readouts are measured every READOUT_EVERY frames; paused at
    frame 15 they are measured again, so the numbers are those of the picture."""
    from taichi_diaphragm.gui.app import READOUT_EVERY

    assert 15 % READOUT_EVERY, "pause where the running readouts were not measured"
    script = write_script(tmp_path / "pause.yaml", [
        {"frame": 15, "pause": True}, {"frame": 18, "quit": True}])
    code, _, err = finish(start_gui(tmp_path, display, "--script", script), tmp_path)
    assert code == 0 and "Traceback" not in err, err[-2000:]
    dump = yaml.safe_load((tmp_path / "dump.yaml").read_text())
    assert dump["metrics"]["step"] == 15 * STEPS_PER_FRAME, dump["metrics"]["step"]
    assert dump["readouts"]["step"] == dump["metrics"]["step"], dump["readouts"]["step"]


def test_readouts_follow_a_change_of_parameters_while_paused(display, tmp_path):
    """Paused, a switch to a ventilator mode left the Readouts of the step before it
    ('pressure 0.0 of 0.0 cmH2O', no lung figures) until the simulation ran again:
    they were re-measured only when the step moved."""
    script = write_script(tmp_path / "mode.yaml", [
        {"frame": 3, "pause": True}, {"frame": 5, "set": {"ventilation.mode": "spontaneous"}},
        {"frame": 8, "quit": True}])
    code, _, err = finish(start_gui(tmp_path, display, "--script", script), tmp_path)
    assert code == 0 and "Traceback" not in err, err[-2000:]
    dump = yaml.safe_load((tmp_path / "dump.yaml").read_text())
    assert dump["params"]["ventilation"]["mode"] == "spontaneous"
    assert dump["readouts"]["step"] == dump["metrics"]["step"]
    assert "lung_volume_mL" in dump["readouts"], sorted(dump["readouts"])
    # the Readouts say where the camera looks from, as a saved frame's caption does
    assert dump["view"] == ["from the patient's front-left and above",
                            "patient's right on the left of the image"], dump["view"]


def test_a_screen_the_x_server_lacks_is_said_before_the_window_opens(display, tmp_path):
    """DISPLAY=:N.7 on a one-screen Xvfb: GLFW would only say "cannot initialize"."""
    env = {**gui_env(display), "DISPLAY": f"{display}.7"}
    r = subprocess.run(gui_cmd(tmp_path), cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert (f"DISPLAY={display}.7 names screen 7, but the X server on {display} has 1 "
            f"screen (0): set DISPLAY to {display}.0" in r.stderr), r.stderr
    assert "GLFW" not in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not opened_a_window(r), "a window was opened anyway"


def test_a_window_too_small_for_the_panels_text_is_warned_of(display, tmp_path):
    """At 1024x640 the labels lose their ends ("E muscle (k"): the panels scale with the
    window, the font does not."""
    cmd = [*gui_cmd(tmp_path), "--res", "1024x640", "--frames", "2"]
    r = subprocess.run(cmd, cwd=tmp_path, env=gui_env(display), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])
    assert ("warning: at 1024x640 the panels cut their labels and lines (units too); they "
            "are laid out for 1280x800 or more" in r.stderr), r.stderr[-2000:]
    r = subprocess.run([*gui_cmd(tmp_path), "--frames", "2"], cwd=tmp_path,
                       env=gui_env(display), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "panels cut" not in r.stderr, r.stderr[-2000:]


def test_a_vulkan_driver_chosen_by_vk_icd_filenames_that_does_not_load_is_named(
        display, tmp_path):
    """The manifest exists but its library does not: the message said to install a
    driver, when the installed ones were never tried."""
    manifest = tmp_path / "broken_icd.json"
    manifest.write_text('{"file_format_version": "1.0.0", "ICD": {"library_path": '
                        f'"{tmp_path}/libvulkan_missing.so", "api_version": "1.3.0"}}}}')
    env = {**gui_env(display), "VK_ICD_FILENAMES": str(manifest)}
    env.pop("VK_DRIVER_FILES", None)
    r = subprocess.run(gui_cmd(tmp_path), cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert (f"VK_ICD_FILENAMES='{manifest}' chose the driver, and it did not load: unset "
            "VK_ICD_FILENAMES to use the installed drivers" in r.stderr), r.stderr[-2000:]
    assert "Traceback" not in r.stderr, r.stderr[-2000:]


def test_gui_without_display_says_what_to_do(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = subprocess.run([sys.executable, "-m", "taichi_diaphragm.cli", "gui", "--arch", "cpu",
                        "--frames", "5"], cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "taichi-diaphragm run" in r.stderr and "xvfb" in r.stderr.lower(), r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    assert not opened_a_window(r), "a window was opened anyway"


def test_paint_mode_relabels_the_running_simulation(display, tmp_path):
    """Paint in the real window: the script paints at a window point through the real
    camera (ray pick on the displayed mesh), the regions go to the running simulation
    and back to the bundle, and the painted patch shows in the window."""
    from taichi_diaphragm import default_mesh, regions as R
    from taichi_diaphragm.gui.app import MESH_RECT
    from taichi_diaphragm.mesh.bundle import DiaphragmMesh

    bundle = tmp_path / "mesh.npz"
    default_mesh().save(bundle)
    before = DiaphragmMesh.load(bundle).region
    # the middle of the room the view frames the mesh in (a paint point has y up)
    x, y = 0.5 * (MESH_RECT[0] + MESH_RECT[2]), 1.0 - 0.5 * (MESH_RECT[1] + MESH_RECT[3])
    script = write_script(tmp_path / "paint.yaml", [
        {"frame": 3, "screenshot": str(tmp_path / "before.png")},
        {"frame": 5, "paint": {"x": x, "y": y, "region": "lumbar", "radius_mm": 25}},
        {"frame": 8, "save_regions": True},
        {"frame": 10, "screenshot": str(tmp_path / "after.png")},
        {"frame": 40, "quit": True}])
    proc = start_gui(tmp_path, display, "--mesh", bundle, "--script", script)
    code, _, err = finish(proc, tmp_path)
    assert code == 0 and "Traceback" not in err, err[-2000:]
    dump = yaml.safe_load((tmp_path / "dump.yaml").read_text())
    n_lumbar = int(np.sum(before == R.LUMBAR))
    assert dump["region_counts"]["lumbar"] > n_lumbar + 20, dump["region_counts"]
    after = DiaphragmMesh.load(bundle).region
    painted = np.flatnonzero(after != before)
    assert len(painted) > 20 and np.all(after[painted] == R.LUMBAR)
    # the painted vertices are pinned: lumbar is fixed, so they no longer descend
    assert dump["metrics"]["disp_lumbar_mm"] < 0.5
    green = (np.array(R.REGION_COLOURS[R.LUMBAR]) * 255).astype(int)

    def greenish(img):
        view = img[int(0.3 * H):int(0.75 * H), int(0.31 * W):int(0.8 * W)]
        g = view[..., 1] - np.maximum(view[..., 0], view[..., 2])
        return int(np.sum(g > 60))

    b, a = read_png(tmp_path / "before.png"), read_png(tmp_path / "after.png")
    assert greenish(a) > greenish(b) + 500, (greenish(b), greenish(a), green)


def test_switching_the_schedule_in_the_window_keeps_the_run_going(display, tmp_path):
    """The "schedule" and "sweep" choices of the Developer panel swap the solver of the
    running simulation: auto (serial on the CPU at 6k vertices) -> parallel, then
    Gauss-Seidel sweeps on auto, which run on the parallel schedule; the breath goes on."""
    script = write_script(tmp_path / "switch.yaml", [
        {"frame": 5, "set": {"solver.schedule": "parallel"}},
        {"frame": 15, "set": {"solver.schedule": "auto", "solver.sweep": "gauss_seidel"}},
        {"frame": 20, "set": {"solver.dt": 0.05}},  # above the stability bound
        {"frame": 40, "quit": True}])
    proc = start_gui(tmp_path, display, "--script", script)
    code, _, err = finish(proc, tmp_path)
    assert code == 0 and "Traceback" not in err, err[-2000:]
    # a refused change of a script is said on the terminal too, not only in the window
    said = [line for line in err.splitlines() if "script, frame 20: refused:" in line]
    assert said and "solver.dt" in said[0], err[-2000:]
    dump = yaml.safe_load((tmp_path / "dump.yaml").read_text())
    assert dump["params"]["solver"]["dt"] == load_preset(PRESET).solver.dt
    assert dump["params"]["solver"]["schedule"] == "auto"
    assert dump["params"]["solver"]["sweep"] == "gauss_seidel"
    assert dump["schedule"] == "parallel", "Gauss-Seidel sweeps run on the parallel schedule"
    assert dump["through_thickness_sweep"] is None, "Gauss-Seidel sweeps relax the links too"
    m = dump["metrics"]
    assert all(np.isfinite(v) for v in m.values()), m
    assert dump["chart_min_right_mm"] < -1.0, "the dome descended during the run"


def test_the_legend_sets_the_top_of_the_displacement_scale(display, tmp_path):
    """The displacement colours' scale in the real window, near peak inspiration: with
    its top at 1 mm (a script's ``colour_top``, as the Legend's slider sets it) the
    moving dome is the colour map's top (yellow), at 150 mm its bottom (dark)."""
    low, high = tmp_path / "top_1mm.png", tmp_path / "top_150mm.png"
    script = write_script(tmp_path / "scale.yaml", [
        {"frame": 2, "colour": "displacement", "colour_top": 1.0},
        {"frame": 30, "screenshot": str(low)},
        {"frame": 31, "colour_top": 150.0},
        {"frame": 33, "screenshot": str(high)},
        {"frame": 35, "quit": True}])
    proc = start_gui(tmp_path, display, "--script", script)
    code, _, err = finish(proc, tmp_path)
    assert code == 0 and "Traceback" not in err, err[-2000:]
    dump = yaml.safe_load((tmp_path / "dump.yaml").read_text())
    assert dump["colour_mode"] == "displacement" and dump["colour_top"]["displacement"] == 150.0

    def yellow(img):
        view = img[int(0.3 * H):int(0.75 * H), int(0.31 * W):int(0.8 * W)].astype(float)
        r, g, b = view[..., 0], view[..., 1], view[..., 2]
        return int(np.sum((r > 120) & (r > 1.5 * b) & (g > 1.5 * b)))

    a, b = yellow(read_png(low)), yellow(read_png(high))
    assert a > 20000 and b < a / 20, (a, b)


def test_a_saved_frame_shows_readouts_measured_on_it(display, tmp_path):
    """The Readouts are measured every READOUT_EVERY frames while the simulation runs;
    a screenshot between (as at frames 12 and 13 here) showed numbers up to that many
    frames old beside the current mesh and chart. A frame that is saved is measured."""
    from taichi_diaphragm.gui.app import READOUT_EVERY

    assert 12 % READOUT_EVERY and 13 % READOUT_EVERY, "frames the readouts skip"
    script = write_script(tmp_path / "shots.yaml", [
        {"frame": 12, "screenshot": "a.png"},
        {"frame": 13, "screenshot": "b.png", "quit": True}])
    code, _, err = finish(start_gui(tmp_path, display, "--script", script), tmp_path)
    assert code == 0 and "Traceback" not in err, err[-2000:]
    assert (tmp_path / "a.png").exists() and (tmp_path / "b.png").exists()
    dump = yaml.safe_load((tmp_path / "dump.yaml").read_text())
    assert dump["metrics"]["step"] == 14 * STEPS_PER_FRAME, dump["metrics"]["step"]
    assert dump["readouts"]["step"] == dump["metrics"]["step"], dump["readouts"]["step"]


def test_the_message_is_red_for_a_refusal_only(display, tmp_path):
    """The Readouts' message was always red, the colour README keeps for refusals and
    divergence (and the right dome's): "screenshot ... saved" looked like a failure.
    A refused dt is said in ERROR_COLOUR, the next screenshot's note in NOTE_COLOUR."""
    from taichi_diaphragm.gui.app import ERROR_COLOUR, NOTE_COLOUR, READOUTS_PANEL

    script = write_script(tmp_path / "say.yaml", [
        {"frame": 2, "set": {"solver.dt": 0.05}},  # above the stability bound: refused
        {"frame": 4, "screenshot": "refused.png"},
        {"frame": 6, "screenshot": "noted.png", "quit": True}])
    code, _, err = finish(start_gui(tmp_path, display, "--script", script), tmp_path)
    assert code == 0 and "Traceback" not in err, err[-2000:]
    x0 = int(READOUTS_PANEL[0] * W) + WINDOW_PAD
    first_line = slice(TITLE_H + WINDOW_PAD, TITLE_H + WINDOW_PAD + FONT)

    def pixels_of(img, rgb):
        row = img[first_line, x0: x0 + int(READOUTS_PANEL[2] * W) - 2 * WINDOW_PAD]
        return int((np.abs(row - np.array(rgb) * 255).max(axis=-1) <= 25).sum())

    refused, noted = read_png(tmp_path / "refused.png"), read_png(tmp_path / "noted.png")
    assert pixels_of(refused, ERROR_COLOUR) > 50 and pixels_of(refused, NOTE_COLOUR) == 0
    assert pixels_of(noted, NOTE_COLOUR) > 50 and pixels_of(noted, ERROR_COLOUR) == 0


# ------------------------------------------------------------------------ ventilator chart
LUNG_PRESET = "lung_protective_vc"


def lung_metrics_per_frame(preset: str, frames: int) -> dict:
    """What Simulation.metrics() gives for the lung model after each of ``frames``
    frames of STEPS_PER_FRAME steps, run here as the GUI runs it (default mesh, CPU)."""
    from taichi_diaphragm.gui.chart import VENTILATOR_TRACES
    from taichi_diaphragm.runner import default_mesh
    from taichi_diaphragm.sim import Simulation

    sim = Simulation(default_mesh(), load_preset(preset), arch="cpu")
    out = {trace.key: [] for trace in VENTILATOR_TRACES}
    for _ in range(frames):
        sim.step(STEPS_PER_FRAME)
        m = sim.metrics()
        for key, values in out.items():
            values.append(m[key])
    return {key: np.array(v) for key, v in out.items()} | {"time_s": sim.time}


def ventilator_pixels(img: np.ndarray, colour) -> int:
    """Pixels of a ventilator trace's ``colour`` where the ventilator charts are drawn."""
    from taichi_diaphragm.gui.app import VENTILATOR_CHARTS

    x0, y0, w, h = VENTILATOR_CHARTS  # canvas units, y up
    area = img[int((1 - y0 - h) * H):int((1 - y0) * H), int(x0 * W):int((x0 + w) * W)]
    return int((np.abs(area - np.array(colour) * 255).max(axis=-1) <= 40).sum())


def test_the_ventilator_chart_shows_the_runs_airway_pressure_flow_and_volume(
        display, tmp_path):
    """Volume control: the ventilator charts hold, frame by frame, the airway pressure
    (from PEEP up to the breath's peak), flow and volume that Simulation.metrics()
    gives for the same steps, each chart's edges bracket its trace, and the charts are
    drawn in their colours."""
    from taichi_diaphragm.gui.app import VENTILATOR_COLOURS
    from taichi_diaphragm.gui.chart import VENTILATOR_TRACES

    frames = 120  # one breath of 3.75 s and a third: inspiration's peak is in it
    script = write_script(tmp_path / "vc.yaml", [{"frame": frames - 1, "screenshot": "vc.png"}])
    proc = start_gui(tmp_path, display, "--preset", LUNG_PRESET, "--frames", frames,
                     "--script", script)
    code, _, err = finish(proc, tmp_path)
    assert code == 0 and "Traceback" not in err, err[-2000:]
    chart = yaml.safe_load((tmp_path / "dump.yaml").read_text())["ventilator_chart"]
    expected = lung_metrics_per_frame(LUNG_PRESET, frames)
    assert chart["shown"] is True
    for trace in VENTILATOR_TRACES:
        got, want = chart["traces"][trace.key], expected[trace.key]
        assert got["points"] == frames, (trace.key, got)
        assert got["t_last"] == pytest.approx(expected["time_s"])
        assert (got["min"], got["max"]) == pytest.approx((want.min(), want.max()),
                                                         rel=1e-9, abs=1e-9), trace.key
        assert got["bottom"] < got["min"] and got["top"] > got["max"], (trace.key, got)
    paw = chart["traces"]["airway_pressure_cmH2O"]
    assert paw["min"] == pytest.approx(load_preset(LUNG_PRESET).ventilation.peep)
    assert paw["max"] > paw["min"] + 3.0, "inspiration raises the airway pressure"
    img = read_png(tmp_path / "vc.png")
    for colour in VENTILATOR_COLOURS:
        assert ventilator_pixels(img, colour) > 50, colour


def test_the_ventilator_chart_is_shown_only_while_the_lung_model_runs(display, tmp_path):
    """quiet_breathing has no lung model: no ventilator chart. Switching the ventilator
    on (as the Developer panel's buttons do) shows it, with traces from the switch on;
    switching it off hides it and empties it, so that it does not join across the gap."""
    from taichi_diaphragm.gui.app import VENTILATOR_COLOURS

    script = write_script(tmp_path / "switch.yaml", [
        {"frame": 10, "screenshot": "none.png"},
        {"frame": 20, "set": {"ventilation.mode": "pressure_control"}},
        {"frame": 60, "screenshot": "pc.png"},
        {"frame": 61, "quit": True}])
    code, _, err = finish(start_gui(tmp_path, display, "--script", script), tmp_path)
    assert code == 0 and "Traceback" not in err, err[-2000:]
    dump = yaml.safe_load((tmp_path / "dump.yaml").read_text())
    chart = dump["ventilator_chart"]
    assert chart["shown"] is True
    paw = chart["traces"]["airway_pressure_cmH2O"]
    assert paw["points"] == 62 - 20, paw                 # frames 20-61
    assert paw["t_first"] == pytest.approx(21 * STEPS_PER_FRAME * dump["params"]["solver"]["dt"])
    assert paw["max"] == pytest.approx(dump["params"]["ventilation"]["peep"]
                                       + dump["params"]["ventilation"]["inspiratory_pressure"])
    none, pc = read_png(tmp_path / "none.png"), read_png(tmp_path / "pc.png")
    assert ventilator_pixels(none, VENTILATOR_COLOURS[0]) == 0
    assert ventilator_pixels(pc, VENTILATOR_COLOURS[0]) > 50
    # and off again
    script = write_script(tmp_path / "off.yaml", [
        {"frame": 2, "set": {"ventilation.mode": "spontaneous"}},
        {"frame": 20, "set": {"ventilation.mode": "none"}},
        {"frame": 22, "screenshot": "off.png", "quit": True}])
    code, _, err = finish(start_gui(tmp_path, display, "--script", script), tmp_path)
    assert code == 0 and "Traceback" not in err, err[-2000:]
    chart = yaml.safe_load((tmp_path / "dump.yaml").read_text())["ventilator_chart"]
    assert chart["shown"] is False
    assert all(t["points"] == 0 for t in chart["traces"].values()), chart
    assert ventilator_pixels(read_png(tmp_path / "off.png"), VENTILATOR_COLOURS[0]) == 0


def test_reset_while_paused_empties_the_ventilator_chart(display, tmp_path):
    """A click on "reset" takes the simulation back to t = 0: paused, the charts show
    nothing of the run before it (a trace would be of a state no longer there)."""
    script = write_script(tmp_path / "pause.yaml", [
        {"frame": 30, "pause": True}, {"frame": 31, "screenshot": "ready.png"}])
    dump = dump_after_click(display, tmp_path, script, "ready.png", "reset",
                            "--preset", LUNG_PRESET)
    assert dump["metrics"]["step"] == 0, dump["metrics"]["step"]
    chart = dump["ventilator_chart"]
    assert chart["shown"] is True
    assert all(t["points"] == 0 for t in chart["traces"].values()), chart


# ------------------------------------------------------------------------ messages, panels
def first_line_pixels(img: np.ndarray, rgb) -> int:
    """Pixels of colour ``rgb`` in the first text line of the Readouts."""
    from taichi_diaphragm.gui.app import READOUTS_PANEL

    x0 = int(READOUTS_PANEL[0] * W) + WINDOW_PAD
    row = img[TITLE_H + WINDOW_PAD: TITLE_H + WINDOW_PAD + FONT,
              x0: x0 + int(READOUTS_PANEL[2] * W) - 2 * WINDOW_PAD]
    return int((np.abs(row - np.array(rgb) * 255).max(axis=-1) <= 25).sum())


def has_scroll_bar(img: np.ndarray, panel) -> bool:
    """Whether the panel at ``panel`` (window fractions) shows ImGui's vertical scroll
    bar: its track (11, 11, 11) and grab (79, 79, 79) along the right edge."""
    x0, y0, w, h = panel
    right = int((x0 + w) * W)
    strip = img[int(y0 * H) + TITLE_H + 4: int((y0 + h) * H) - 4, right - 14: right - 3]
    track = (np.abs(strip - 11).max(axis=-1) <= 2) | (np.abs(strip - 79).max(axis=-1) <= 2)
    return bool(track.sum() > 200)


def test_a_divergence_is_said_until_the_run_goes_on_or_is_reset(display, tmp_path):
    """The divergence that paused the simulation was the Readouts' message: the next
    note (a screenshot saved) replaced it, though it stayed paused for it; and after a
    reset and resume it was still said, in red, over a run that went well."""
    from taichi_diaphragm.gui.app import ERROR_COLOUR, NOTE_COLOUR

    script = write_script(tmp_path / "diverge.yaml", [
        {"frame": 5, "set": {"breathing.breath_force": 600.0}},  # diverges at once
        {"frame": 30, "screenshot": "diverged.png"},
        {"frame": 32, "screenshot": "noted.png"},
        {"frame": 34, "set": {"breathing.breath_force": 30.0}},
        {"frame": 36, "screenshot": "ready.png"}])
    x = X(display)
    proc = start_gui(tmp_path, display, "--script", script)
    try:
        wid = x.ready_window(proc, tmp_path / "ready.png")
        click_run_button(x, wid, "reset")
        x("key", "space")
        time.sleep(2.0)
        click_run_button(x, wid, "screenshot")
        x("key", "Escape")
    finally:
        code, _, err = finish(proc, tmp_path)
    assert code == 0 and "Traceback" not in err, err[-2000:]
    noted = read_png(tmp_path / "noted.png")  # paused, after the note of diverged.png
    assert first_line_pixels(noted, ERROR_COLOUR) > 50, "the divergence is not said first"
    panel = noted[TITLE_H:int(0.40 * H), int(0.31 * W):int(0.6 * W)]
    assert (np.abs(panel - np.array(NOTE_COLOUR) * 255).max(axis=-1) <= 25).sum() > 50, \
        "the screenshot's note is not said under it"
    dump = yaml.safe_load((tmp_path / "dump.yaml").read_text())
    assert dump["metrics"]["step"] > 0 and dump["divergence"] == "", dump["divergence"]
    [shot] = tmp_path.glob("screenshot_*.png")  # running again, after the reset
    assert first_line_pixels(read_png(shot), ERROR_COLOUR) == 0


def test_a_message_leaves_the_view_widgets_in_sight(display, tmp_path):
    """The colour-mode buttons and the "show springs" and "show bones and lungs"
    checkboxes were the Readouts' last rows: a message of a line pushed them under a
    scroll bar (the bones' checkbox was out of sight with none). They are in the Legend,
    whose region list joins each side's ribs, and neither panel scrolls."""
    from taichi_diaphragm.gui.app import LEGEND_PANEL, READOUTS_PANEL

    from conftest import SHARED_MESHES

    long_name = "a_screenshot_with_a_name_long_enough_for_two_lines.png"
    script = write_script(tmp_path / "note.yaml", [
        {"frame": 3, "screenshot": long_name},
        {"frame": 5, "screenshot": "region.png"},
        {"frame": 6, "colour": "displacement"},
        {"frame": 8, "screenshot": "displacement.png", "quit": True}])
    code, _, err = finish(start_gui(tmp_path, display, "--script", script,
                                    "--bones", SHARED_MESHES / "bones",
                                    "--lungs", SHARED_MESHES / "lungs.ply"), tmp_path)
    assert code == 0 and "Traceback" not in err, err[-2000:]
    for name in ("region.png", "displacement.png"):
        img = read_png(tmp_path / name)
        assert not has_scroll_bar(img, READOUTS_PANEL), f"{name}: the Readouts scroll"
        assert not has_scroll_bar(img, LEGEND_PANEL), f"{name}: the Legend scrolls"
    # the check sees a scroll bar where there is one: the Developer panel's
    from taichi_diaphragm.gui.app import DEVELOPER_PANEL
    assert has_scroll_bar(read_png(tmp_path / "region.png"), DEVELOPER_PANEL)


def test_every_readout_line_fits_the_panel(display, tmp_path):
    """Pressure support of 40 cmH2O fills the lung with litres: the ventilator's
    line, "pressure_support: V 3969 mL, Paw 45.0, Pmus 0.0 cmH2O", ran past the
    Readouts' edge and lost its unit (as volume control did at Pmus 40). Every line
    of the panel is within its width, and one too long goes on in the next."""
    from taichi_diaphragm.gui.app import MESSAGE_CHARS

    script = write_script(tmp_path / "ps.yaml", [
        {"frame": 2, "set": {"ventilation.mode": "pressure_support",
                             "ventilation.support_pressure": 40.0,
                             "ventilation.muscle_pressure": 2.0}},  # an effort triggers it
        {"frame": 100, "quit": True}])  # 0.3 s into the second breath, which the support fills
    code, _, err = finish(start_gui(tmp_path, display, "--preset", LUNG_PRESET,
                                    "--script", script), tmp_path)
    assert code == 0 and "Traceback" not in err, err[-2000:]
    dump = yaml.safe_load((tmp_path / "dump.yaml").read_text())
    assert dump["readouts"]["lung_volume_mL"] > 1000.0, dump["readouts"]
    lines = dump["readout_lines"]
    assert max(map(len, lines)) <= MESSAGE_CHARS, [ln for ln in lines if len(ln) > MESSAGE_CHARS]
    text = " ".join(lines)
    volume, paw = dump["readouts"]["lung_volume_mL"], dump["readouts"]["airway_pressure_cmH2O"]
    assert f"V {volume:.0f} mL" in text and f"Paw {paw:.1f}," in text, lines
    assert any(ln.rstrip().endswith("cmH2O") and "Pmus" in ln for ln in lines), lines
    thickness = dump["readouts"]["zoa_thickness_mm"]
    assert f"right zone of apposition {thickness:.2f} mm (mesh sheets)" in lines, lines


def test_a_saved_preset_of_a_shipped_name_reads_as_edited(display, tmp_path):
    """A preset saved from the GUI keeps the name of the preset it came from; run from
    that file (or loaded from it), the Readouts said "preset quiet_breathing", no
    "edited", over another breath force. Edits are told from the shipped preset of the
    name, as a run's report tells them."""
    from taichi_diaphragm.config import save_preset
    from taichi_diaphragm.gui import controls as C

    saved = tmp_path / "gui_preset_saved.yaml"
    save_preset(C.with_value(load_preset(PRESET), "breathing.breath_force", 45.0), saved)
    script = write_script(tmp_path / "quit.yaml", [{"frame": 3, "quit": True}])
    for preset, said in ((saved, f"preset {PRESET}, edited"), (PRESET, f"preset {PRESET}")):
        code, _, err = finish(start_gui(tmp_path, display, "--preset", preset,
                                        "--script", script), tmp_path)
        assert code == 0 and "Traceback" not in err, err[-2000:]
        lines = yaml.safe_load((tmp_path / "dump.yaml").read_text())["readout_lines"]
        assert said in lines, lines


def test_the_paint_region_is_named_in_a_legible_colour(display, tmp_path):
    """The Run panel names the region the brush paints in the region's colour: in
    muscle's red, (0.78, 0.30, 0.28), under the least contrast legend text is given
    (colours.legible_on_panel); it is in the Legend's lighter red, as "# muscle" is."""
    from taichi_diaphragm.gui.app import RUN_PANEL
    from taichi_diaphragm.regions import REGION_COLOURS
    from taichi_diaphragm.colours import legible_on_panel

    script = write_script(tmp_path / "paint.yaml", [
        {"frame": 3, "paint": {"x": 0.56, "y": 0.55, "region": "muscle", "radius_mm": 5}},
        {"frame": 5, "screenshot": "muscle.png", "quit": True}])
    code, _, err = finish(start_gui(tmp_path, display, "--script", script), tmp_path)
    assert code == 0 and "Traceback" not in err, err[-2000:]
    img = read_png(tmp_path / "muscle.png")
    x0, y0, w, h = RUN_PANEL
    panel = img[int(y0 * H) + TITLE_H:int((y0 + h) * H), int(x0 * W):int((x0 + w) * W)]

    def pixels_of(rgb):
        return int((np.abs(panel - np.array(rgb) * 255).max(axis=-1) <= 6).sum())

    assert pixels_of(legible_on_panel(REGION_COLOURS[MUSCLE])) > 30
    assert pixels_of(REGION_COLOURS[MUSCLE]) == 0


def test_undo_with_no_stroke_says_so(display, tmp_path):
    """A real click on "undo stroke" with nothing painted changed nothing and said
    nothing, as if the button were broken."""
    script = write_script(tmp_path / "ready.yaml", [{"frame": 3, "screenshot": "ready.png"}])
    # the Run panel's buttons, then "drag: ..." and "paint regions:" (text), the paint
    # checkbox, the region slider, "= region" (text), the brush slider, "undo stroke"
    undo_y = row_centre_y(RUN_PANEL[1], 12 + 6) + 3 * (FONT + ITEM_SPACING_Y - ROW_PITCH)
    x = X(display)
    proc = start_gui(tmp_path, display, "--script", script)
    try:
        wid = x.ready_window(proc, tmp_path / "ready.png")
        x("mousemove", "--window", wid, round(RUN_PANEL[0] * W + WINDOW_PAD + 24), round(undo_y))
        time.sleep(0.3)
        x("mousedown", 1)
        time.sleep(0.3)
        x("mouseup", 1)
        time.sleep(1.0)
        x("key", "Escape")
    finally:
        code, _, err = finish(proc, tmp_path)
    assert code == 0 and "Traceback" not in err, err[-2000:]
    assert yaml.safe_load((tmp_path / "dump.yaml").read_text())["message"] == \
        "no stroke to undo"
