"""The GUI's logic without a window: widget-to-parameter mapping, camera, chart, script."""
import re

import numpy as np
import pytest

from taichi_diaphragm.config import Params, PresetError, load_preset, save_preset
from taichi_diaphragm.gui import controls as C
from taichi_diaphragm.gui.app import (NoDisplay, changed, check_display, strain_per_vertex,
                                      x_server_listens)
from taichi_diaphragm.gui.camera import OrbitCamera
from taichi_diaphragm.views import VIEWS, view_basis
from taichi_diaphragm.gui.chart import StripChart
from taichi_diaphragm.gui.script import load_script
from taichi_diaphragm.model import model_from_springs

TABLE2 = {  # thesis Table 2: parameter -> (min, max)
    "tissues.tendon.relaxations": (0, 20), "tissues.muscle.relaxations": (0, 20),
    "solver.viscosity": (0, 1), "breathing.bucket": (0, 20), "breathing.pump": (0, 20),
    "breathing.breath_force": (0, 600),
}


def test_user_panel_has_every_table2_slider_at_its_range():
    got = {s.path: (s.lo, s.hi) for s in C.USER_SLIDERS}
    assert got == TABLE2
    assert (C.PeriodSlider.lo, C.PeriodSlider.hi) == (1, 200)
    assert C.INSTANT_CHANGE.kind == "bool"


def test_every_slider_range_is_accepted_by_the_parameters():
    """Each end of each slider is a valid value (the GUI cannot offer what a preset refuses)."""
    p = Params()
    for s in (*C.USER_SLIDERS, *C.DEVELOPER_SLIDERS, C.PATIENT_FRACTION):
        for v in (s.lo, s.hi):
            if s.path == "solver.dt":
                continue  # dt is checked for stability, not only range
            assert C.get_value(C.with_value(p, s.path, v), s.path) == pytest.approx(v)


def test_every_developer_label_shows_whole():
    """ "muscle rho kg/m3" showed as "muscle rho kg/m", a unit that is not the
    density's; "physics steps per frame" as "physics steps p"."""
    labels = [s.label for s in C.DEVELOPER_SLIDERS] + [C.STEPS_PER_FRAME_LABEL]
    too_long = [label for label in labels if len(label) > C.DEVELOPER_LABEL_CHARS]
    assert not too_long, too_long


def _one_breath(params: Params, axes) -> np.ndarray:
    """What a breath of ``params`` drives, as the simulation steps it: the lung model's
    state (with a ventilator) and the controls (loads, rib and sternal transforms)."""
    from taichi_diaphragm.drivers import compute_control
    from taichi_diaphragm.lung import LungModel

    b, lung_on, lung, out, dt = params.breathing, params.ventilation.mode != "none", \
        LungModel(), [], 0.01
    for k in range(int(b.period / dt)):
        phase = k * dt / b.period
        s = lung.step(params.ventilation, b, phase, dt, k == 0) if lung_on else None
        c = compute_control(b, phase, axes, lung=s, loaded_area_m2=0.05)
        out += [c.load_caudal, c.load_normal, *c.transforms.ravel()]
        out += [s.volume, s.p_vent, s.active, s.passive] if lung_on else []
    return np.array(out)


@pytest.mark.parametrize("mode", C.LUNG_MODES + ("none",))
def test_a_widget_is_shown_under_a_ventilation_mode_iff_it_acts_there(mode):
    """The panels leave out the widgets that do nothing under the ventilation mode (the
    breath force with a ventilator, the tidal volume out of volume control): checked
    against the lung model and the breathing driver themselves."""
    from taichi_diaphragm.drivers import AttachmentAxes

    from conftest import small_dome

    mesh = small_dome()
    axes = AttachmentAxes.from_rest(mesh.vertices, mesh.region)
    base = Params()
    for path, value in {"ventilation.mode": mode, "ventilation.muscle_pressure": 8.0,
                        "breathing.mode": "assisted"}.items():  # a patient who breathes
        base = C.with_value(base, path, value)
    sliders = {s.path: s for s in (*C.USER_SLIDERS, *C.DEVELOPER_SLIDERS, C.PATIENT_FRACTION)}
    choices = {path: options for _label, path, options in C.CHOICES}
    breath = _one_breath(base, axes)
    for path in C.ACTS_IN:
        if path in sliders:
            lo, hi = sliders[path].lo, sliders[path].hi
            value = lo + 0.6 * (hi - lo)
        else:
            value = next(o for o in choices[path] if o != C.get_value(base, path))
        edited = _one_breath(C.with_value(base, path, value), axes)
        assert C.acts(base, path) == (not np.array_equal(edited, breath)), (path, mode)


def test_every_choice_is_accepted_by_the_default_parameters():
    """Each button of each choice row (schedule included) gives valid parameters."""
    p = Params()
    for _label, path, options in C.CHOICES:
        for v in options:
            assert C.get_value(C.with_value(p, path, v), path) == v
    assert ("schedule", "solver.schedule", ("auto", "serial", "split", "parallel")) in C.CHOICES


def test_with_value_copies_converts_and_validates():
    p = Params()
    q = C.with_value(p, "tissues.tendon.relaxations", 7.6)
    assert q.tissues.tendon.relaxations == 8 and p.tissues.tendon.relaxations == 5
    assert C.with_value(p, "breathing.instant_change", 0).breathing.instant_change is False
    with pytest.raises(PresetError, match="breathing.breath_force"):
        C.with_value(p, "breathing.breath_force", 700)
    with pytest.raises(PresetError, match="no such parameter"):
        C.with_value(p, "breathing.nope", 1)
    with pytest.raises(PresetError, match="mode"):
        C.with_value(p, "breathing.mode", "hfov")
    # what a script may hand over: no traceback, the parameter named and what it takes
    for path, value, said in (("solver.dt", "abc", "solver.dt: expected a number"),
                              ("breathing.instant_change", "no", "expected true or false"),
                              ("tissues.tendon.relaxations", float("nan"), "an integer"),
                              ("tissues.muscle.membrane_stiffness", 1, "no such parameter"),
                              ("solver", 1, "a group of parameters"),
                              ("solver.dt.x", 1, "solver.dt is one parameter")):
        with pytest.raises(PresetError, match=re.escape(said)):
            C.with_value(p, path, value)


def test_period_slider_maps_frames_to_seconds():
    p = Params()                     # dt 0.005
    assert C.PeriodSlider.frames(p, 8) == round(p.breathing.period / 0.04)
    q = C.with_period_frames(p, 150, 8)
    assert q.breathing.period == pytest.approx(150 * 8 * 0.005)
    assert C.PeriodSlider.frames(q, 8) == 150
    # a period longer than the thesis's 200 frames widens the slider, not clamps it
    deep = load_preset("deep_breathing")
    frames = C.PeriodSlider.frames(deep, 8)
    assert frames > 200 and C.PeriodSlider().bounds(frames, deep, 8)[1] == frames
    assert C.PeriodSlider().bounds(150, p, 8)[1] == 200


@pytest.mark.parametrize("dt, steps_per_frame", [(0.005, 8), (0.0005, 1), (0.005, 64),
                                                 (0.02, 64), (0.003, 7)])
def test_period_slider_offers_only_periods_the_parameters_accept(dt, steps_per_frame):
    """At 8 steps of 5 ms a frame the slider's 1-4 frames are under breathing.period's
    0.2 s: dragged there, the period was refused. Both ends of the range are accepted,
    and the one past each end is not (where the thesis's 1-200 frames do not cut it)."""
    p = C.with_value(Params(), "solver.dt", dt)
    frames = C.PeriodSlider.frames(p, steps_per_frame)
    lo, hi = C.PeriodSlider().bounds(frames, p, steps_per_frame)
    for end in (lo, hi):
        C.with_period_frames(p, end, steps_per_frame)  # no PresetError
    for past, cut in ((lo - 1, lo > C.PeriodSlider.lo), (hi + 1, hi < C.PeriodSlider.hi)):
        if cut:
            with pytest.raises(PresetError, match="breathing.period"):
                C.with_period_frames(p, past, steps_per_frame)
    assert lo <= frames <= hi


def test_gui_edit_then_save_loads_back_identical(tmp_path):
    p = load_preset("quiet_breathing")
    for path, v in [("breathing.breath_force", 123.5), ("tissues.tendon.relaxations", 9),
                    ("breathing.mode", "assisted"), ("solver.integrator", "symplectic_euler")]:
        p = C.with_value(p, path, v)
    f = save_preset(p, tmp_path / "gui.yaml")
    assert load_preset(f) == p


def test_orbit_camera():
    cam = OrbitCamera()
    cam.reset("anterior")
    pos, tgt, up = cam.pose()
    np.testing.assert_allclose((pos - tgt) / np.linalg.norm(pos - tgt), [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(up, [0, 0, 1], atol=1e-12)
    cam.orbit(-0.5, 0.0)             # half a window to the left: 90 degrees about +Z
    d = cam.direction()
    np.testing.assert_allclose(d, [1, 0, 0], atol=1e-9)   # now from the patient's left
    before = cam.distance
    cam.zoom(1.0)
    assert cam.distance == pytest.approx(before * np.exp(-1.0))
    cam.orbit(0.0, -10.0)
    assert cam.pitch == pytest.approx(89.0)               # clamped short of the pole
    t0 = cam.target.copy()
    cam.pan(0.1, 0.0)
    _, right, _ = cam.basis()
    assert np.dot(cam.target - t0, right) < 0 and np.linalg.norm(cam.target - t0) > 0


@pytest.mark.parametrize("view", sorted(VIEWS))
def test_a_gui_view_looks_as_the_frames_of_that_view_do(view):
    """The window's view buttons and the run's frames share one table of views: the
    orbit camera reset to a view sees it as the renderer's camera does (within the
    pitch limit, 1 degree short of straight above or below), the image's top and
    right included (the GUI's superior view had the front at the bottom)."""
    cam = OrbitCamera()
    cam.reset(view)
    for got, want in zip(cam.basis(), view_basis(view)):
        assert np.dot(got, want) > np.cos(np.radians(1.01)), (view, got, want)


def test_strip_chart_segments_stay_in_rect_and_follow_data():
    ch = StripChart(2, capacity=50, window_s=2.0, rect=(0.5, 0.1, 0.4, 0.2))
    for k in range(100):
        t = 0.05 * k
        ch.push(t, (-10 * np.sin(t), -5 * np.sin(t)))
    segs = ch.segments()
    assert len(segs) == 2 and segs[0].shape == (2 * 49, 2)
    for s in segs:
        assert np.all(s[:, 0] >= 0.5 - 1e-6) and np.all(s[:, 0] <= 0.9 + 1e-6)
        assert np.all(s[:, 1] >= 0.1 - 1e-6) and np.all(s[:, 1] <= 0.3 + 1e-6)
    lo, hi = ch.y_range()
    _, data = ch.window()
    assert lo < data.min() and hi > data.max()
    assert not np.allclose(segs[0], segs[1])      # two different series
    ch.push(0.0, (0, 0))                          # time went back: reset clears
    assert len(ch.t) == 1


def test_strip_chart_keeps_the_trace_before_a_rollback_and_clears_on_reset():
    """A divergence rolls the simulation back a few steps: the chart kept nothing."""
    ch = StripChart(2)
    for k in range(20):
        ch.push(0.1 * k, (-k, -k))
    ch.push(1.45, (-3.0, -3.0))  # rolled back from 1.9 s to 1.45 s
    assert list(ch.t) == pytest.approx([0.1 * k for k in range(15)] + [1.45])
    assert len(ch.segments()[0]) and ch.y[-1][0] == -3.0
    ch.push(0.0, (0.0, 0.0))     # reset
    assert list(ch.t) == [0.0]


def test_strip_chart_holds_its_whole_window():
    """deep_breathing's chart said "last 30 s" and drew the last 16: 400 points of a
    frame each (0.04 s) do not hold 30 s. The points are thinned to fit the window,
    and the newest is always the last one pushed."""
    ch = StripChart(1, window_s=30.0, rect=(0.5, 0.1, 0.4, 0.2))
    for k in range(1, 1001):  # 40 s, a frame of 8 steps of 5 ms apart
        ch.push(0.04 * k, np.sin(0.04 * k))
    seg = ch.segments()[0]
    drawn = seg[~np.all(np.isclose(seg, (0.5, 0.1)), axis=1)]  # unused ones: the corner
    assert drawn[:, 0].min() == pytest.approx(0.5, abs=0.4 * 0.2 / 30)  # from 10.0-10.2 s
    assert drawn[:, 0].max() == pytest.approx(0.9) and ch.t[-1] == pytest.approx(40.0)


def test_strip_chart_scales_and_draws_only_its_window():
    """Points older than the window, still held, were drawn piled up on the chart's
    left edge, and a spike among them stretched the scale of what was shown."""
    ch = StripChart(1, window_s=12.0, rect=(0.5, 0.1, 0.4, 0.2))
    for k in range(1, 501):  # 20 s; a spike at 6 s, before the window's 8 s
        ch.push(0.04 * k, 50.0 if k == 150 else -5.0)
    assert ch.y_range()[1] < 5.0, ch.y_range()
    x = ch.segments()[0][:, 0]
    on_left_edge = np.isclose(x, 0.5) & ~np.isclose(ch.segments()[0][:, 1], 0.1)
    assert on_left_edge.sum() <= 1, on_left_edge.sum()  # the window's first point only


def test_strip_chart_scale_text_names_its_edges():
    """The chart has no axes: the Readouts say what its bottom and top edges are."""
    ch = StripChart(2, window_s=12.0, rect=(0.5, 0.1, 0.4, 0.2))
    for k in range(50):
        ch.push(0.1 * k, (-12.0 * k / 49, -6.0 * k / 49))
    lo, hi = ch.y_range()
    assert lo < -12.0 and hi > 1.0  # the data, at least +-1 mm, padded
    assert ch.scale_text() == f"{lo:+.1f} to {hi:+.1f} mm, last 12 s"
    edges = ch.to_canvas(np.array([4.9, 4.9]), np.array([lo, hi]))[:, 1]
    np.testing.assert_allclose(edges, [0.1, 0.3])  # the rectangle's bottom and top


def test_script_parsing(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("- frame: 20\n  set: {breathing.breath_force: 200}\n- frame: 5\n  colour: strain\n")
    steps = load_script(f)
    assert [s.frame for s in steps] == [5, 20] and steps[1].set == {"breathing.breath_force": 200}
    f.write_text("- frame: 3\n  bogus: 1\n")
    with pytest.raises(PresetError, match="bogus"):
        load_script(f)
    f.write_text("frame: 3\n")
    with pytest.raises(PresetError, match="list"):
        load_script(f)
    f.write_text("- frame: 3\n  colour: displacement\n  colour_top: 60\n")
    assert load_script(f)[0].colour_top == 60
    for bad, said in (("{solver.bogus: 1}", "solver.bogus: no such parameter"),
                      ("[1, 2]", "set must map parameter paths")):
        f.write_text(f"- frame: 3\n  set: {bad}\n")
        with pytest.raises(PresetError, match=re.escape(f"step 0: {said}")):
            load_script(f)
    for bad in ("0", "-5", "wide", "true", ".inf"):
        f.write_text(f"- frame: 3\n  colour_top: {bad}\n")
        with pytest.raises(PresetError, match="colour_top must be a number above 0"):
            load_script(f)
    # every step that could not run when its frame comes is refused before the window
    # opens, with its index (these crashed the window mid-session before)
    for step, said in (("frame: a", "frame must be a whole number >= 0"),
                       ("frame: -1", "frame must be a whole number >= 0"),
                       ("{frame: 3, colour: rainbow}", "colour must be one of region"),
                       ("{frame: 3, paint: {x: 0.5, y: 0.5}}", "paint needs a region"),
                       ("{frame: 3, paint: {x: 0.5, y: 2, region: muscle}}", "paint needs y"),
                       ("{frame: 3, paint: {x: 0.5, y: 0.5, region: spleen}}",
                        "paint needs a region"),
                       ("{frame: 3, paint: {x: 0.5, y: 0.5, region: muscle, size: 3}}",
                        "paint: unknown key(s) ['size']"),
                       ("{frame: 3, pause: 'no'}", "pause must be true or false"),
                       ("{frame: 3, screenshot: shot.jpg}", "screenshot must be a .png file"),
                       ("{frame: 3, quit: 1}", "quit must be true or false"),
                       # a value as strictly as a preset file takes it
                       ("{frame: 3, set: {solver.dt: x}}", "solver.dt: expected a number"),
                       ("{frame: 3, set: {tissues.muscle.relaxations: 2.7}}",
                        "tissues.muscle.relaxations: expected an integer, got 2.7"),
                       ("{frame: 3, set: {breathing.instant_change: 'false'}}",
                        "breathing.instant_change: expected true or false"),
                       ("{frame: 3, set: {solver.dt: 0.5}}", "solver.dt: 0.5 is out of range")):
        f.write_text(f"- {{frame: 1}}\n- {step}\n")
        with pytest.raises(PresetError, match=re.escape(f"step 1: {said}")):
            load_script(f)
    f.write_text("- {frame: 3, paint: {x: 0.5, y: 0.5, region: central_tendon}, quit: true}\n")
    assert load_script(f)[0].paint["region"] == "central_tendon"


def test_strain_per_vertex():
    """Each vertex's largest edge strain, as the health check counts them: the edge
    between the two attachments (3 and 0), stretched by their transforms, counts 0."""
    m = model_from_springs([[0, 0, 0], [10, 0, 0], [20, 0, 0], [0, 10, 0]],
                           [[0, 1], [1, 2], [3, 0]], [1, 1, 1, 1], [True, False, False, True])
    x = np.array([[0, 0, 0], [12, 0, 0], [21, 0, 0.0], [0, 15, 0]])
    np.testing.assert_allclose(strain_per_vertex(m, x), [0.2, 0.2, 0.1, 0.0])


def test_no_display_message(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(NoDisplay) as info:
        check_display()
    assert "taichi-diaphragm run" in str(info.value) and "xvfb-run" in str(info.value)
    # Wayland alone: Taichi's window needs X11, and GLFW only said "cannot initialize"
    monkeypatch.setenv("WAYLAND_DISPLAY", "wayland-0")
    with pytest.raises(NoDisplay, match=r"WAYLAND_DISPLAY is set, but Taichi's window needs "
                                        r"X11: .* XWayland, which sets DISPLAY"):
        check_display()
    # with DISPLAY set too, its server is checked as without Wayland (it was skipped)
    monkeypatch.setenv("DISPLAY", ":4093")
    with pytest.raises(NoDisplay, match="DISPLAY=:4093 is set, but no X server listens"):
        check_display()
    monkeypatch.delenv("WAYLAND_DISPLAY")
    # a DISPLAY that nothing listens on (a stopped Xvfb) is said as such, not as GLFW's
    # "cannot initialize"
    monkeypatch.setenv("DISPLAY", ":4093")
    assert x_server_listens(":4093") is False
    with pytest.raises(NoDisplay, match="DISPLAY=:4093 is set, but no X server listens"):
        check_display()
    # a dead ssh -X tunnel: nothing on localhost's port 6000 + 4093
    monkeypatch.setenv("DISPLAY", "localhost:4093.0")
    assert x_server_listens("localhost:4093.0") is False
    with pytest.raises(NoDisplay, match="ssh -X tunnel"):
        check_display()
    assert x_server_listens("not a display") is None
    monkeypatch.setenv("DISPLAY", "not a display")
    with pytest.raises(NoDisplay, match="not an X display name: it is HOST:NUMBER"):
        check_display()


def test_float32_round_trip_of_a_slider_is_no_edit():
    assert not changed(float(np.float32(0.005)), 0.005)
    assert changed(0.006, 0.005)
    assert changed(3, 2) and not changed(True, True)


@pytest.mark.parametrize("mode", C.LUNG_MODES)
def test_ventilator_scalars_are_the_metrics_of_the_lung_model(dome, mode):
    """The ventilator charts read the lung model's state each frame, not the full
    measurements: they are what Simulation.metrics() reports under the traces' keys."""
    from taichi_diaphragm.gui.app import ventilator_scalars
    from taichi_diaphragm.gui.chart import VENTILATOR_TRACES
    from taichi_diaphragm.sim import Simulation

    params = C.with_value(load_preset("lung_protective_vc"), "ventilation.mode", mode)
    params = C.with_value(params, "ventilation.muscle_pressure", 6.0)  # flow without VC
    sim = Simulation(dome, params, arch="cpu")
    for _ in range(3):
        sim.step(40)
        m = sim.metrics()
        assert ventilator_scalars(sim) == pytest.approx(
            [m[trace.key] for trace in VENTILATOR_TRACES], rel=1e-12)


def test_ventilator_charts_stack_in_their_rectangle_each_on_its_own_scale():
    """Airway pressure, flow and volume one above the other, top first, as a ventilator
    screen stacks them; each chart's edges cover its own trace and are said in its unit."""
    from taichi_diaphragm.gui.chart import VENTILATOR_TRACES, ventilator_charts

    charts = ventilator_charts((0.6, 0.5, 0.2, 0.4), window_s=3.0, gap=0.02)
    assert len(charts) == len(VENTILATOR_TRACES) == 3
    assert charts[0].rect[1] + charts[0].rect[3] == pytest.approx(0.9)
    assert charts[-1].rect[1] == pytest.approx(0.5)
    for upper, lower in zip(charts, charts[1:]):
        assert upper.rect[1] - (lower.rect[1] + lower.rect[3]) == pytest.approx(0.02)
    peaks = (20.0, 0.5, 400.0)  # cmH2O, L/s, mL
    for k in range(100):
        for chart, peak in zip(charts, peaks):
            chart.push(0.05 * k, peak * np.sin(0.05 * k))
    for chart, peak, trace in zip(charts, peaks, VENTILATOR_TRACES):
        lo, hi = chart.y_range()
        assert -1.2 * peak < lo < -peak and peak < hi < 1.2 * peak, (trace.key, lo, hi)
        assert chart.range_text() == f"{lo:+.{trace.digits}f} to {hi:+.{trace.digits}f} " \
                                     f"{trace.unit}"
    assert [c.unit for c in charts] == ["cmH2O", "L/s", "mL"]


@pytest.mark.parametrize("view", ["oblique", "anterior", "superior", "left", "posterior"])
@pytest.mark.parametrize("aspect", [1.6, 1.0, 2.2])
def test_a_preset_view_frames_the_rest_shape_in_the_room_the_panels_leave(view, aspect):
    """At 1280x800 the top of the dome lay under the Readouts panel: a preset view
    pointed the camera at a fixed place at a fixed distance. It now fits the rest shape
    into MESH_RECT, which lies under the Readouts and over the strip chart, between the
    left panels and the right column: every vertex inside it, as large as it goes (the
    shape touches two opposite sides)."""
    import math

    from taichi_diaphragm.gui.app import (MESH_RECT, PANEL_W, READOUTS_PANEL, RIGHT_W,
                                          VENTILATOR_CHARTS)
    from taichi_diaphragm.mesh.procedural import generate_diaphragm
    from taichi_diaphragm.views import FOV_DEG

    x0, y0, x1, y1 = MESH_RECT
    assert x0 >= PANEL_W and x1 <= 1.0 - RIGHT_W and y0 >= READOUTS_PANEL[3]
    assert y0 >= 1.0 - VENTILATOR_CHARTS[1]        # under the ventilator charts (y up)
    chart = StripChart(2, window_s=10.0).rect       # canvas units, y up
    assert y1 <= 1.0 - (chart[1] + chart[3])
    p = generate_diaphragm(2000, link=False).vertices
    p = (p - p.mean(axis=0)) / np.ptp(p, axis=0).max()
    cam = OrbitCamera()
    cam.reset(view)
    cam.fit(p, MESH_RECT, aspect, FOV_DEG)
    pos, target, up = cam.pose()
    forward = (target - pos) / np.linalg.norm(target - pos)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    v = p - pos
    depth = v @ forward
    th = math.tan(math.radians(FOV_DEG) / 2.0)
    u = 0.5 * (1.0 + (v @ right) / (depth * th * aspect))    # from the left
    w = 0.5 * (1.0 - (v @ true_up) / (depth * th))           # from the top
    assert depth.min() > 0.0
    eps = 1e-9
    assert u.min() >= x0 - eps and u.max() <= x1 + eps, (u.min(), u.max())
    assert w.min() >= y0 - eps and w.max() <= y1 + eps, (w.min(), w.max())
    tight_x = abs(u.min() - x0) < 1e-6 and abs(u.max() - x1) < 1e-6
    tight_y = abs(w.min() - y0) < 1e-6 and abs(w.max() - y1) < 1e-6
    assert tight_x or tight_y, "not as large as the room allows"


def test_the_orbit_camera_pitches_to_the_pole_without_turning_over():
    """The shared camera basis swapped its up to -Y within 8 degrees of the pole, so the
    orbit camera's image turned over between a pitch of 81.8 and 82 degrees (and a
    sideways drag no longer turned it): right and up change smoothly up to the limit."""
    from taichi_diaphragm.gui.camera import PITCH_LIMIT

    for yaw in (0.0, 90.0, -135.0):
        cam = OrbitCamera(yaw=yaw, pitch=70.0)
        _, right0, up0 = cam.basis()
        for pitch in np.linspace(70.0, PITCH_LIMIT, 77)[1:]:
            cam.pitch = float(pitch)
            _, right, up = cam.basis()
            assert right @ right0 > 0.999 and up @ up0 > 0.99, (yaw, pitch, right, up)
            right0, up0 = right, up
