"""Tests of the offscreen GGUI renderer (lavapipe on CPU) and the colour helpers."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from taichi_diaphragm import regions as R
from taichi_diaphragm import colours as CL
from taichi_diaphragm import ggui as GG
from taichi_diaphragm import render as RD
from taichi_diaphragm import views as VW
from taichi_diaphragm.backend import init_backend

CENTRE = np.array([0.0, -106.0, 1108.0])
BG = (0.13, 0.14, 0.17)


def dome_surface(n_rings: int = 14, n_seg: int = 48):
    """Two-sheet elliptical dome ~240 mm wide (X), 170 mm deep (Y), 60 mm high,
    centred far from the origin; returns vertices, faces, region ids."""
    pts, reg = [], []
    for sheet, dz in ((0, 0.0), (1, -6.0)):
        pts.append((0.0, 0.0, 60.0 + dz))
        reg.append(R.CENTRAL_TENDON)
        for i in range(1, n_rings + 1):
            r = i / n_rings
            for j in range(n_seg):
                t = 2 * np.pi * j / n_seg
                x, y = 120.0 * r * np.cos(t), 85.0 * r * np.sin(t)
                pts.append((x, y, 60.0 * (1 - r * r) + dz))
                reg.append(R.STERNAL if i == n_rings else (R.CENTRAL_TENDON if r < 0.35 else R.MUSCLE))
    per_sheet = 1 + n_rings * n_seg
    faces = []
    for s in range(2):
        o = s * per_sheet

        def vid(i, j):
            return o if i == 0 else o + 1 + (i - 1) * n_seg + j % n_seg

        for j in range(n_seg):
            tri = (vid(0, 0), vid(1, j), vid(1, j + 1))
            faces.append(tri if s == 0 else tri[::-1])
        for i in range(1, n_rings):
            for j in range(n_seg):
                a, b, c, d = vid(i, j), vid(i, j + 1), vid(i + 1, j), vid(i + 1, j + 1)
                q = [(a, c, d), (a, d, b)]
                faces += q if s == 0 else [t[::-1] for t in q]
    v = np.array(pts) + CENTRE
    return v, np.array(faces, np.int32), np.array(reg, np.int16)


@pytest.fixture(scope="module")
def renderer():
    GG.check_vulkan()  # CI installs lavapipe: a missing driver fails here, never skips
    init_backend("cpu", "f32", quiet=True)
    v, f, reg = dome_surface()
    r = RD.Renderer(f, len(v), res=(320, 240), attachment_mask=R.is_attachment(reg), background=BG)
    try:
        yield r, v, f, reg
    finally:
        r.close()


def _mesh_mask(img: np.ndarray) -> np.ndarray:
    bg = np.round(np.array(BG) * 255)
    return np.abs(img.astype(float) - bg).max(axis=2) > 6


def test_render_not_blank_and_framed(renderer):
    r, v, f, reg = renderer
    r.show_attachments = False
    try:
        img = r.render(v, np.tile(R.REGION_COLOURS[R.MUSCLE], (len(v), 1)), view="anterior")
    finally:
        r.show_attachments = True
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    mask = _mesh_mask(img)
    assert mask.mean() > 0.10, "mesh covers too little of the frame"
    # auto-framing: the mesh spans most of the width and does not touch the borders
    cols = np.flatnonzero(mask.any(axis=0))
    assert cols[-1] - cols[0] > 0.75 * img.shape[1]
    assert not mask[:, 0].any() and not mask[:, -1].any()
    # hue of mesh pixels: red-brown muscle colour (red channel dominates)
    px = img[mask].astype(float)
    assert np.median(px[:, 0]) > np.median(px[:, 1]) + 30
    assert np.median(px[:, 0]) > np.median(px[:, 2]) + 30
    # lighting: brightness varies across the surface
    assert px.sum(axis=1).std() > 15


def test_views_differ_and_orientation(renderer):
    r, v, f, reg = renderer
    left = v[:, 0] > v[:, 0].mean()  # +X is patient left
    col = np.where(left[:, None], [[0.1, 0.3, 1.0]], [[1.0, 0.2, 0.1]]).astype(np.float32)
    imgs = {view: r.render(v, col, view=view).astype(float) for view in ("anterior", "posterior", "superior", "oblique", "left")}
    names = list(imgs)
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            assert np.abs(imgs[names[i]] - imgs[names[j]]).mean() > 3, (names[i], names[j])
    # anterior view: patient left on the image right (blue there), posterior: mirrored
    w = imgs["anterior"].shape[1]
    a, p = imgs["anterior"], imgs["posterior"]
    assert a[:, w // 2 :, 2].mean() > a[:, w // 2 :, 0].mean()
    assert a[:, : w // 2, 0].mean() > a[:, : w // 2, 2].mean()
    assert p[:, : w // 2, 2].mean() > p[:, : w // 2, 0].mean()


def test_region_colours_and_attachments(renderer):
    r, v, f, reg = renderer
    col = CL.colour_by_region(reg)
    with_att = r.render(v, col, view="oblique").astype(float)
    r.show_attachments = False
    try:
        without = r.render(v, col, view="oblique").astype(float)
    finally:
        r.show_attachments = True
    assert (np.abs(with_att - without).max(axis=2) > 40).sum() > 50


def test_save_png_roundtrip(renderer, tmp_path):
    r, v, f, reg = renderer
    img = r.render(v, CL.colour_by_region(reg), view="oblique", caption="t = 0.00 s")
    path = r.save(tmp_path / "sub" / "frame.png")
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert int.from_bytes(data[16:20], "big") == 320 and int.from_bytes(data[20:24], "big") == 240
    assert not [p for p in path.parent.iterdir() if p.name != "frame.png"], "temp file left behind"
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover
        return
    back = np.asarray(Image.open(path).convert("RGB"))
    np.testing.assert_array_equal(back, img)


def test_repeated_renders_reuse_fields(renderer):
    """The fields are allocated once, in the constructor: ten renders of a moving mesh
    draw into the same ones (the test timed them before, which a renderer allocating
    its fields every frame passed as well)."""
    r, v, f, reg = renderer
    col = CL.colour_by_region(reg)
    r.render(v, col)
    fields = [r._x, r._n, r._c, r._idx]
    for k in range(10):
        img = r.render(v + [0.0, 0.0, 2.0 * k], col, view="oblique")
    assert all(a is b for a, b in zip([r._x, r._n, r._c, r._idx], fields))
    assert img.shape == (240, 320, 3)


def test_render_rejects_bad_input(renderer):
    r, v, f, reg = renderer
    with pytest.raises(ValueError):
        r.render(v[:-1], None)
    with pytest.raises(ValueError):
        r.render(v, None, view="sideways")


def test_a_mesh_out_of_the_locked_cameras_view_is_refused_not_saved_blank(renderer):
    """A frame of background only is never handed back as a picture: a mesh that left
    the locked camera's view raises BlankFrame saying so (a caption alone, in its box,
    does not count as drawn)."""
    r, v, f, reg = renderer
    col = CL.colour_by_region(reg)
    r.lock_camera(v, view="anterior")
    try:
        assert _mesh_mask(r.render(v, col, caption="in view")).mean() > 0.10
        gone = v + np.array([0.0, 0.0, 5000.0])   # 5 m above: behind the frame's top
        with pytest.raises(RD.BlankFrame, match="left the view of the locked camera"):
            r.render(gone, col, caption="t = 1.00 s")
        with pytest.raises(RD.BlankFrame, match="left the view"):
            r.render(gone, col)
        assert r.image is None, "a refused frame left the one before it to be saved"
        with pytest.raises(RuntimeError, match="nothing rendered yet"):
            r.save("never.png")
        # bones still in the frame do not hide that the mesh has left it
        r.set_context_meshes([(v, f, (0.92, 0.90, 0.80))])
        try:
            with pytest.raises(RD.BlankFrame, match="left the view"):
                r.render(gone, col)
        finally:
            r.set_context_meshes(None)
        assert _mesh_mask(r.render(v, col)).mean() > 0.10   # the renderer still works
    finally:
        r.unlock_camera()


def test_a_mesh_wholly_under_the_caption_box_is_said_to_be_so(renderer):
    """A mesh that the locked camera sees only under the caption box draws nothing
    outside it: the refusal says it lies under the box, not that GGUI failed."""
    r, v, f, reg = renderer
    col = CL.colour_by_region(reg)
    caption = "\n".join(["a line long enough to cover the corner of the image"] * 6)
    r.lock_camera(v, view="anterior")
    try:
        w, h = r.caption_size(caption, (), "anterior")
        small = (v - v.mean(axis=0)) * 0.15 + v.mean(axis=0)    # a small copy, moved
        for shift in np.linspace(0.0, 150.0, 31):               # to the top-left corner
            moved = small + [-shift, 0.0, 0.6 * shift]      # anterior: -X is image left
            under = r._in_view(moved, (w, h))
            if under.any() and under.sum() == r._in_view(moved).sum():
                break
        else:
            pytest.fail("no place wholly under the caption box found")
        with pytest.raises(RD.BlankFrame, match="lies under the caption box"):
            r.render(moved, col, caption=caption)
        # so too where bones drawn beside it fill the rest of the frame
        r.set_context_meshes([(v, f, (0.92, 0.90, 0.80))])
        try:
            with pytest.raises(RD.BlankFrame, match="lies under the caption box"):
                r.render(moved, col, caption=caption)
        finally:
            r.set_context_meshes(None)
    finally:
        r.unlock_camera()


def test_a_caption_line_wider_than_the_image_is_wrapped_not_cut(renderer):
    """mesh show at --size 120 cut the views' lines ("anterior view, f"), so they no
    longer said which side is which. A line too wide for the image goes on in the next,
    indented: the box is as wide as the image at most, and taller."""
    r, v, f, reg = renderer
    one = r.caption_size("short", (), "anterior")
    long = r.caption_size("word " * 30, (), "anterior")   # 150 characters
    assert long[0] <= 320 and long[1] >= one[1] + 3 * 17, (one, long)
    text = r._caption_text("word " * 30, "anterior")
    chars = (320 - 2 * 8 - 2) // 7
    assert max(map(len, text.split("\n"))) <= chars
    assert text.replace("\n  ", " ").split("\n")[-1].split() == ["word"] * 30


class _BlankReads:
    """The renderer's window, except that its first ``blank`` image reads come back as
    the background alone: what GGUI on lavapipe has handed back in some suite runs."""

    def __init__(self, window, blank):
        self._window, self.blank = window, blank

    def get_image_buffer_as_numpy(self):
        buf = self._window.get_image_buffer_as_numpy()
        if self.blank > 0:
            self.blank -= 1
            buf[:, :, :3] = BG
        return buf

    def __getattr__(self, name):
        return getattr(self._window, name)


@pytest.mark.parametrize("blank", [1, RD.BLANK_RETRIES, RD.BLANK_RETRIES + 1])
def test_an_empty_image_from_ggui_is_drawn_again_then_refused(renderer, blank):
    """Empty reads are drawn again, up to BLANK_RETRIES times, and the frame comes back
    whole; one more in a row raises BlankFrame, which says that GGUI handed back an
    empty image. (A CI run once saw seven renders of this module fail with two tries.)"""
    r, v, f, reg = renderer
    col = CL.colour_by_region(reg)
    want = r.render(v, col, view="oblique")
    window = r.window
    r.window = _BlankReads(window, blank)
    try:
        if blank <= RD.BLANK_RETRIES:
            np.testing.assert_array_equal(r.render(v, col, view="oblique"), want)
        else:
            with pytest.raises(RD.BlankFrame, match="GGUI handed back an empty image"):
                r.render(v, col, view="oblique")
    finally:
        r.window = window


class _StaleReads:
    """The renderer's window, except that its next ``stale`` image reads hand back the
    image read before them, as GGUI did in a CI run (two views came back alike)."""

    def __init__(self, window, stale):
        self._window, self.stale, self._last = window, stale, None

    def get_image_buffer_as_numpy(self):
        buf = self._window.get_image_buffer_as_numpy()
        if self.stale > 0 and self._last is not None:
            self.stale -= 1
            return self._last.copy()
        self._last = buf.copy()
        return buf

    def __getattr__(self, name):
        return getattr(self._window, name)


def test_a_stale_image_from_ggui_is_drawn_again(renderer):
    """A read that hands back the last frame's pixels for another scene (another view)
    is drawn again until it changes; two scenes that do look alike are kept as they
    are, after the retries."""
    r, v, f, reg = renderer
    col = CL.colour_by_region(reg)
    want = r.render(v, col, view="left")
    window = r.window
    reads = _StaleReads(window, 0)
    r.window = reads
    try:
        before = r.render(v, col, view="oblique")
        reads.stale = 2
        np.testing.assert_array_equal(r.render(v, col, view="left"), want)
        assert np.abs(before.astype(int) - want).mean() > 3
        same = r.render(v + 1e-9, col, view="left")   # another key, the same pixels
        np.testing.assert_array_equal(same, want)
    finally:
        r.window = window


def test_colour_by_scalar():
    vals = np.linspace(-1.0, 3.0, 50)
    c = CL.colour_by_scalar(vals, 0.0, 2.0)
    assert c.shape == (50, 3) and c.dtype == np.float32
    assert np.all((c >= 0) & (c <= 1))
    np.testing.assert_allclose(c[0], CL.colour_by_scalar([0.0], 0.0, 2.0)[0])  # clipped low
    np.testing.assert_allclose(c[-1], CL.colour_by_scalar([2.0], 0.0, 2.0)[0])  # clipped high
    lo, hi = CL.colour_by_scalar([0.0, 2.0], 0.0, 2.0)
    np.testing.assert_allclose(lo, [0.267, 0.005, 0.329], atol=0.01)  # viridis purple
    np.testing.assert_allclose(hi, [0.993, 0.906, 0.144], atol=0.01)  # viridis yellow
    lum = c @ np.array([0.299, 0.587, 0.114])
    assert np.all(np.diff(lum) >= -1e-6), "viridis luminance must increase"
    assert CL.colour_by_scalar([np.nan])[0].tolist() == [0.5, 0.5, 0.5]
    with pytest.raises(ValueError):
        CL.colour_by_scalar(vals, cmap="jet")


def test_colour_by_region_and_legend():
    ids = np.array([R.MUSCLE, R.CENTRAL_TENDON, R.costal_region("L", 9), 999])
    c = CL.colour_by_region(ids)
    np.testing.assert_allclose(c[:3], R.REGION_COLOURS[ids[:3]])
    assert c[3].tolist() == [0.5, 0.5, 0.5]
    legend = CL.legend_for_regions()  # the names in words: a space for each "_"
    assert [n for n, _ in legend] == [n.replace("_", " ") for n in R.REGION_NAMES]
    assert [n for n, _ in CL.legend_for_regions(ids[:2])] == ["muscle", "central tendon"]
    assert legend[R.costal_region("R", 7)][0] == "costal R7"


def test_short_legends_for_frames():
    """A frame's legend: one line a side for the costal ribs present, in the middle
    rib's colour, and a scale from its top (">=", the colour of everything above) to 0
    in the colours colour_by_scalar draws."""
    ids = np.array([R.MUSCLE, R.STERNAL] + [R.costal_region("R", r) for r in (7, 8, 9)]
                   + [R.costal_region("L", 11)])
    joined = CL.legend_for_regions(ids, join_ribs=True)
    assert [n for n, _ in joined] == ["muscle", "sternal", "costal R7-R9, light to dark",
                                      "costal L11"]
    np.testing.assert_allclose(joined[2][1], R.REGION_COLOURS[R.costal_region("R", 8)])
    assert len(CL.legend_for_regions(ids)) == len(ids)
    scale = CL.scale_legend(20.0, " mm", steps=5)
    assert [n for n, _ in scale] == [">= 20 mm", "15 mm", "10 mm", "5 mm", "0 mm"]
    for (label, colour), v in zip(scale, (20.0, 15.0, 10.0, 5.0, 0.0)):
        np.testing.assert_allclose(colour, CL.colour_by_scalar([v], 0.0, 20.0)[0])


def test_legend_text_reads_on_the_caption_panel():
    """The scale's "0 mm" was viridis's dark purple on the nearly black panel, a
    contrast of 1.3 : 1; every legend line now gets at least WCAG's 4.5 : 1, and keeps
    its hue, and a colour already light enough is not touched."""
    def contrast(rgb):
        return (CL.relative_luminance(rgb) + 0.05) / (CL.PANEL_LUMINANCE + 0.05)

    zero = CL.scale_legend(20.0, " mm")[-1][1]
    assert contrast(zero) < 1.5, "the case that needs lifting"
    lifted = CL.legible_on_panel(zero)
    assert CL.relative_luminance(lifted) == pytest.approx(CL.MIN_TEXT_LUMINANCE, abs=1e-6)
    assert contrast(lifted) >= 4.5
    assert np.argmax(lifted) == np.argmax(zero) and np.argmin(lifted) == np.argmin(zero)
    for _, colour in CL.legend_for_regions() + CL.scale_legend(20.0, " mm"):
        shown = CL.legible_on_panel(colour)
        assert contrast(shown) >= 4.5 - 1e-6
        if contrast(colour) >= 4.5:
            assert shown == tuple(colour)


def test_frame_caption_says_time_domes_and_colour():
    from taichi_diaphragm.config import load_preset
    from taichi_diaphragm.runner import frame_caption

    m = {"time_s": 1.25, "phase": 0.3125, "dome_right_dz_mm": -12.34,
         "dome_left_dz_mm": -11.06}
    text = frame_caption(load_preset("quiet_breathing"), m, "displacement")
    assert text.splitlines() == [
        "quiet_breathing   t = 1.25 s, phase 0.31 of 4 s",
        "domes up/down from rest: right -12.3 mm, left -11.1 mm",
        "colour: distance from the rest position"]
    assert frame_caption(load_preset("quiet_breathing"), m, "region").endswith("regions")


def test_check_vulkan_passes_here():
    GG.check_vulkan()


def _run_check(env_update):
    env = dict(os.environ, **env_update)
    return subprocess.run(
        [sys.executable, "-m", "taichi_diaphragm.ggui"],
        env=env, capture_output=True, text=True, timeout=120,
    )


@pytest.mark.parametrize("how", ["missing_manifest", "broken_driver"])
def test_missing_vulkan_gives_clean_error(tmp_path, how):
    if how == "missing_manifest":
        icd = "/nonexistent.json"  # caught by the quick check
    else:
        # manifest exists but names a library that does not: the window probe fails
        icd = str(tmp_path / "broken_icd.json")
        with open(icd, "w") as fh:
            fh.write('{"file_format_version": "1.0.0", "ICD": {"library_path": "/nonexistent/libvk.so", '
                     '"api_version": "1.3.0"}}')
    proc = _run_check({"VK_ICD_FILENAMES": icd, "VK_DRIVER_FILES": icd})
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    assert "mesa-vulkan-drivers libvulkan1" in proc.stderr
    assert "--no-frames" in proc.stderr


def test_vulkan_unavailable_message():
    exc = GG.VulkanUnavailable("testing")
    assert isinstance(exc, RuntimeError)
    assert "testing" in str(exc) and "apt-get install mesa-vulkan-drivers libvulkan1" in str(exc)


def test_context_mesh_drawn(renderer):
    r, v, f, reg = renderer
    # a static bar behind the dome, framed together with it
    bar = np.array([[x, y, z] for x in (-10, 10) for y in (60, 80) for z in (0, 200)], float) + CENTRE
    bar_faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                          [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], np.int32)
    without = r.render(v, None, view="anterior").astype(float)
    r.set_context_meshes([(bar, bar_faces, (0.2, 0.9, 0.2))])
    r.frame_context = True
    try:
        with_ctx = r.render(v, None, view="anterior").astype(float)
    finally:
        r.set_context_meshes(None)
        r.frame_context = False
    assert (np.abs(with_ctx - without).max(axis=2) > 30).sum() > 100


def _caption_box(img: np.ndarray):
    """(bottom row, right column, text line bands, text's right column) of the caption
    box in the top-left corner, from the pixels: the box is ImGui's nearly black panel
    (over the frame: every channel <= 32), read down column 3 (left of the text), and
    from there along row 3 (in its top padding; its bottom-right corner may hold a
    resize grip); a band is a run of rows with white text pixels in them."""
    panel = img.astype(int).max(axis=2) <= 32
    bottom = int(np.argmin(panel[:, 3])) if not panel[:, 3].all() else img.shape[0]
    row = panel[3, 3:]
    right = 3 + int(np.argmin(row)) if not row.all() else img.shape[1]
    text = img[:bottom, 4:right].min(axis=2) >= 200
    text_rows = text.any(axis=1)
    starts = np.flatnonzero(text_rows & ~np.r_[False, text_rows[:-1]])
    ends = np.flatnonzero(text_rows & ~np.r_[text_rows[1:], False])
    text_right = 4 + int(np.flatnonzero(text.any(axis=0)).max()) if text.any() else 0
    return bottom, right, list(zip(starts.tolist(), ends.tolist())), text_right


def test_caption_box_fits_its_lines_every_frame_and_has_no_title_bar(renderer):
    """Taichi's sub_window sizes an ImGui window only the first time its id is drawn,
    so a caption that grew was clipped behind a scroll bar in the first one's box; and
    the box's title bar (a blue bar with a collapse triangle) was in every frame. Now
    the box grows and shrinks with its lines, from the image's top edge."""
    r, v, f, reg = renderer
    col = CL.colour_by_region(reg)
    short = "\n".join(f"line {k}" for k in range(2))
    long = "\n".join(f"line {k} of the longer caption" for k in range(8))
    boxes = [_caption_box(r.render(v, col, view="anterior", caption=c))
             for c in (short, long, short)]
    img = r.image
    for (bottom, right, bands, text_right), n in zip(boxes, (2, 8, 2)):
        assert len(bands) == 2 + n, (n, bands)  # the view's two lines, then the caption
        assert bands[0][0] < 19, "the box does not begin at the image's top edge"
        assert bottom - bands[-1][1] >= 6 and right - text_right >= 6, boxes
    (b2, r2, _, _), (b8, _, _, _), (b2_again, r2_again, _, _) = boxes
    assert b8 > b2 + 6 * 17 - 2 and (b2_again, r2_again) == (b2, r2)
    blue = (img[..., 2].astype(int) - img[..., 0] > 50) & (img[..., 2] > 90)
    assert not blue[:b2, :r2].any(), "the title bar is in the frame"


def test_each_view_caption_says_where_the_patients_right_lies_as_the_pixels_do(renderer):
    """A frame says its view and which side of the image the patient's right (in a side
    view: the front; seen from above or below, also what is at the top) is on; the
    words are worked out from the camera, and here checked against the image, the
    side they name drawn red and the other blue."""
    import re

    r, v, f, reg = renderer
    assert VW.view_caption("oblique").splitlines() == [
        "oblique view, from the patient's front-left and above",  # VIEWS: (+X, -Y, +Z)
        "patient's right on the left of the image"]
    r.show_attachments = False
    try:
        for view in VW.VIEWS:
            first, second = VW.view_caption(view).splitlines()
            assert first.startswith(f"{view} view, from "), first
            said = re.fullmatch(r"(patient's right|front) on the (left|right) of the image"
                                r"(?:, (front) at the top)?", second)
            assert said, second
            checks = [(0 if said[1] == "patient's right" else 1, 1, said[2] == "left")]
            if said[3]:
                checks.append((1, 0, True))  # (axis: -X or -Y, image axis, first half)
            for axis, image_axis, first_half in checks:
                named = v[:, axis] < v[:, axis].mean()  # the patient's right is -X, front -Y
                col = np.where(named[:, None], [[1.0, 0.2, 0.1]], [[0.1, 0.3, 1.0]])
                img = r.render(v, col.astype(np.float32), view=view).astype(float)
                # where the red (named) and the blue pixels lie along that image axis
                red = img[..., 0] > img[..., 2] + 40
                blue = img[..., 2] > img[..., 0] + 40
                at = [np.nonzero(m)[0 if image_axis == 0 else 1].mean() for m in (red, blue)]
                assert (at[0] < at[1]) == first_half, (view, second, at)
    finally:
        r.show_attachments = True


def test_bones_are_drawn_unlike_the_central_tendon(renderer):
    """Bones (load_context_meshes' colour) were drawn in nearly the central tendon's
    off-white. The same dome drawn twice, side by side, in the tendon's colour and as
    a bone: the bone is at most 0.7 times as bright, and greyer."""
    from conftest import SHARED_MESHES
    from taichi_diaphragm.mesh.io import load_context_meshes

    r, v, f, reg = renderer
    bone = load_context_meshes(SHARED_MESHES / "bones", None)[0][2]
    tendon = np.tile(R.REGION_COLOURS[R.CENTRAL_TENDON], (len(v), 1))
    r.set_context_meshes([(v + [300.0, 0.0, 0.0], f, bone)])  # +X: on the image's right
    r.frame_context, r.show_attachments = True, False
    try:
        img = r.render(v, tendon, view="anterior").astype(float)
    finally:
        r.set_context_meshes(None)
        r.frame_context, r.show_attachments = False, True
    mesh = _mesh_mask(img)
    half = img.shape[1] // 2
    drawn_tendon, drawn_bone = img[:, :half][mesh[:, :half]], img[:, half:][mesh[:, half:]]
    assert len(drawn_tendon) > 500 and len(drawn_bone) > 500
    brightness = np.median(drawn_bone.sum(axis=1)) / np.median(drawn_tendon.sum(axis=1))
    assert brightness <= 0.7, brightness
    assert np.median(np.ptp(drawn_bone, axis=1)) < np.median(np.ptp(drawn_tendon, axis=1))


@pytest.mark.parametrize("view", ["oblique", "superior", "anterior"])
def test_a_camera_locked_round_the_caption_keeps_the_mesh_out_of_its_box(renderer, view):
    """Framed over the whole image, the mesh lies partly under the caption box in the
    top-left corner; locked with that box reserved (as run does for its frames), none
    of it does, and it still fills most of the room beside or below the box. A box
    that leaves too little room (at most MIN_CLEAR_SCALE of the mesh's size) is
    ignored: the mesh is framed over the whole image, as without it."""
    r, v, f, reg = renderer
    col = CL.colour_by_region(reg)
    w, h = r.caption_size("quiet_breathing   t = 0.05 s\ncolour: regions", (), view)
    assert 150 < w <= 320 and 60 < h < 120
    try:
        r.lock_camera(v, view=view)
        whole_img = r.render(v, col)
        whole = _mesh_mask(whole_img)
        r.lock_camera(v, view=view, reserve_px=(w, h))
        clear = _mesh_mask(r.render(v, col))
        r.lock_camera(v, view=view, reserve_px=(320, 200))   # 17% of the image left
        assert np.array_equal(r.render(v, col), whole_img)
    finally:
        r.unlock_camera()
    assert whole[:h, :w].any(), "the test's box would not have covered the mesh anyway"
    assert not clear[:h, :w].any(), "the mesh lies under the caption box"
    rows, cols = np.flatnonzero(clear.any(axis=1)), np.flatnonzero(clear.any(axis=0))
    room = max((320 - w) / 320, (240 - h) / 240)   # the larger part the box leaves
    spans = max((cols[-1] - cols[0]) / 320, (rows[-1] - rows[0]) / 240)
    assert spans > 0.75 * room, (spans, room)
    assert not clear[:, [0, -1]].any() and not clear[[0, -1], :].any()


def test_the_blank_check_finds_a_single_drawn_pixel_and_ignores_the_caption_box(renderer):
    """The check looks at a quarter of the rows and columns first (20 ms a frame at
    960x720 was a third of a frame's render): a mesh drawn between those pixels, here
    one pixel, is still found by the full look, and the caption box's pixels do not
    count as drawn."""
    r, v, f, reg = renderer
    bg = np.round(np.array(BG) * 255).astype(np.uint8)
    img = np.broadcast_to(bg, (240, 320, 3)).copy()
    caption = r._caption_px
    try:
        r._caption_px = None
        assert not r._shows_scene(img)
        img[1, 1] = [200, 60, 50]                      # between the first look's pixels
        assert r._shows_scene(img)
        r._caption_px = (10, 10)                       # the pixel under the caption box
        assert not r._shows_scene(img)
        img[100, 201] = [200, 60, 50]
        assert r._shows_scene(img)
    finally:
        r._caption_px = caption
