"""Offscreen rendering of the diaphragm with Taichi GGUI (Vulkan; lavapipe on CPUs).

The renderer never calls ``ti.init``: the caller initialises Taichi (any arch) before
constructing :class:`Renderer`.  Positions are passed as NumPy arrays in
millimetres (BodyParts3D frame: +X patient left, +Y posterior, +Z superior) every
frame and copied into Taichi fields that are allocated once. Whether GGUI can render
here is :func:`taichi_diaphragm.ggui.check_vulkan`; the colours are
:mod:`taichi_diaphragm.colours`, the views and their cameras :mod:`taichi_diaphragm.views`.
"""
from __future__ import annotations

import os
import textwrap
import time
import zlib
from pathlib import Path
from typing import Sequence

import numpy as np

from . import regions as R
from .colours import context_colour, legible_on_panel
from .fields import field, vector_field
from .ggui import VulkanUnavailable, check_vulkan, imgui_settings_aside
from .mesh.geometry import vertex_normals
from .png import write_png
from .views import FOV_DEG, camera_basis, fit_camera, view_caption

__all__ = ["BlankFrame", "Renderer"]


class BlankFrame(RuntimeError):
    """A rendered frame shows nothing but the background (and its caption): GGUI handed
    back an empty image twice, or the locked camera no longer sees the mesh. Raised
    rather than saving a picture of nothing; the message says which and what to do."""


#: a pixel this many levels (of 255) from the background, in any channel, is drawn
_DRAWN_LEVELS = 3
#: the blank-frame check looks at every this-many-th pixel and row first
_SCENE_STRIDE = 4
#: a frame of background only is drawn again this many times before it is refused
BLANK_RETRIES = 4

# GGUI windows are kept referenced here: destroying (or garbage-collecting) a GGUI
# window after two windows have coexisted in the process segfaults in Taichi 1.7.4,
# so from then on closed windows are parked until the interpreter exits.
_OPEN_WINDOWS: list = []
_PARKED_WINDOWS: list = []
_WINDOWS_COEXISTED = False

#: ImGui's default style, which GGUI keeps (ProggyClean, 13 px): the caption box is sized
#: from it. A character's advance; a text line and the spacing under it; the window's
#: padding; the title bar (the font and a frame padding of 3 above and below it)
_CHAR_PX, _LINE_PX, _SPACING_PX, _PAD_PX, _TITLE_PX = 7, 13 + 4, 4, 8, 13 + 2 * 3
_SLACK_PX = 2  #: beyond the content, so that rounding never brings a scroll bar


class Renderer:
    """Renders one deforming triangle mesh (plus optional attachment markers and
    static context meshes) with Taichi GGUI: offscreen to an image (:meth:`render`), or
    into a shown window's canvas (:meth:`draw`, for the interactive GUI).

    Args:
        faces: (F, 3) int triangles of the rendered mesh.
        n_vertices: number of mesh vertices (positions passed to :meth:`render`).
        res: (width, height) in pixels.
        show_window: show an on-screen window as well (needs a display).
        attachment_mask: optional (N,) bool; these vertices are also drawn as small
            spheres (see ``show_attachments``).
        context_meshes: optional list of (vertices_mm (M, 3), faces (K, 3), rgb) static
            meshes (bones, lungs) drawn in a muted version of ``rgb``
            (:func:`context_colour`).
        background: RGB background colour.
        attachment_colour: RGB of the attachment spheres; None uses the vertex colours.
        attachment_radius: sphere radius as a fraction of the mesh's bounding radius.
        fill: fraction of the image (the tighter axis) the mesh spans when auto-framed.
        frame_context: include the context meshes when framing the camera (default:
            frame the rendered mesh only).
        edges: optional (E, 2) vertex pairs (the springs), drawn as lines when
            ``show_edges`` is set.
        max_fps: at most this many frames a second in a shown window (GGUI's
            ``fps_limit``; None: GGUI's own limit, 1000).

    Taichi must be initialised by the caller first.  The camera frames the mesh from
    its current positions on every :meth:`render` unless :meth:`lock_camera` was called
    (use that for videos so the camera does not drift with the motion).

    GGUI quirks (Taichi 1.7.4 on lavapipe): the image must be read with
    ``get_image_buffer_as_numpy`` once per frame (``window.save_image`` after it would
    draw an empty second frame); a caption (imgui) makes GGUI write ``imgui.ini`` into
    the current directory; and every drawn mesh/particle set leaks roughly
    0.2-0.3 MB of host memory per frame inside GGUI (about 45 MB per 100 frames with
    the mesh and attachment spheres); hide attachments/context to reduce it.
    """

    def __init__(
        self,
        faces: np.ndarray,
        n_vertices: int,
        res: tuple[int, int] = (960, 720),
        show_window: bool = False,
        attachment_mask: np.ndarray | None = None,
        context_meshes: Sequence[tuple[np.ndarray, np.ndarray, Sequence[float]]] | None = None,
        background: Sequence[float] = (0.13, 0.14, 0.17),
        attachment_colour: Sequence[float] | None = (0.97, 0.97, 0.97),
        attachment_radius: float = 0.006,
        fill: float = 0.9,
        frame_context: bool = False,
        edges: np.ndarray | None = None,
        max_fps: int | None = None,
    ):
        import taichi as ti

        self._ti = ti
        faces = np.ascontiguousarray(faces, dtype=np.int32)
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            raise ValueError(f"faces must be a non-empty (F, 3) int array, got {faces.shape}")
        n_vertices = int(n_vertices)
        if faces.min() < 0 or faces.max() >= n_vertices:
            raise ValueError("faces index vertices outside 0..n_vertices-1")
        self.faces = faces
        self.n_vertices = n_vertices
        self.res = (int(res[0]), int(res[1]))
        self.background = tuple(float(c) for c in background)
        self.attachment_colour = None if attachment_colour is None else tuple(float(c) for c in attachment_colour)
        self.attachment_radius = float(attachment_radius)
        self.fill = float(fill)
        self.frame_context = bool(frame_context)
        self.show_attachments = True
        self.show_edges = False
        self.show_context = True
        self.image: np.ndarray | None = None
        self._gui_warm = False
        self._warm = False
        self._locked: tuple | None = None  # (position, target, up) in mm when locked
        self._transform: tuple[np.ndarray, float] | None = None  # (centre mm, scale mm)
        self._caption_px: tuple[int, int] | None = None  # the caption box, (w, h) px
        self._camera_used: tuple | None = None  # (position, target, up) drawn last
        self._last_read: tuple | None = None  # (scene key, image) of the last render

        check_vulkan()
        try:
            with imgui_settings_aside():
                self.window = ti.ui.Window("taichi_diaphragm", self.res,
                                           show_window=show_window,
                                           **({"fps_limit": int(max_fps)} if max_fps else {}))
        except Exception as exc:  # noqa: BLE001
            raise VulkanUnavailable(f"GGUI could not create a window ({type(exc).__name__}: {exc})") from None
        global _WINDOWS_COEXISTED
        if _OPEN_WINDOWS:
            _WINDOWS_COEXISTED = True
        _OPEN_WINDOWS.append(self.window)
        self.canvas = self.window.get_canvas()
        self.scene = self.window.get_scene()
        self.camera = ti.ui.Camera()
        self.camera.fov(FOV_DEG)

        f32 = ti.f32
        self._x = vector_field(3, f32, shape=n_vertices)
        self._n = vector_field(3, f32, shape=n_vertices)
        self._c = vector_field(3, f32, shape=n_vertices)
        self._idx = field(ti.i32, shape=faces.size)
        self._idx.from_numpy(faces.reshape(-1))
        self._edge_idx = None
        if edges is not None and len(edges):
            edges = np.ascontiguousarray(edges, dtype=np.int32).reshape(-1)
            self._edge_idx = field(ti.i32, shape=edges.size)
            self._edge_idx.from_numpy(edges)

        self._att_index = np.zeros(0, dtype=np.int64)
        self._att_x = self._att_c = None
        if attachment_mask is not None:
            mask = np.asarray(attachment_mask, dtype=bool).reshape(-1)
            if mask.shape != (n_vertices,):
                raise ValueError(f"attachment_mask must have {n_vertices} entries, got {mask.shape}")
            self._att_index = np.flatnonzero(mask)
            if len(self._att_index):
                self._att_x = vector_field(3, f32, shape=len(self._att_index))
                self._att_c = vector_field(3, f32, shape=len(self._att_index))

        self._context: list = []  # (vertices mm, x field, idx field, n field, rgb)
        self.set_context_meshes(context_meshes)

    @property
    def has_context_meshes(self) -> bool:
        """Whether any static context mesh (bones, lungs) is set."""
        return bool(self._context)

    def set_context_meshes(
        self, context_meshes: Sequence[tuple[np.ndarray, np.ndarray, Sequence[float]]] | None
    ) -> None:
        """Replace the static context meshes: a list of (vertices_mm, faces, rgb)."""
        ti = self._ti
        context = []
        for verts, cfaces, rgb in context_meshes or ():
            verts = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
            cfaces = np.ascontiguousarray(cfaces, dtype=np.int32).reshape(-1, 3)
            if len(cfaces) == 0 or cfaces.min() < 0 or cfaces.max() >= len(verts):
                raise ValueError("context mesh faces must index its vertices")
            rgb = np.asarray(rgb, dtype=np.float64).reshape(3)
            muted = context_colour(rgb)
            xf = vector_field(3, ti.f32, shape=len(verts))
            nf = vector_field(3, ti.f32, shape=len(verts))
            nf.from_numpy(vertex_normals(verts, cfaces).astype(np.float32))
            idf = field(ti.i32, shape=cfaces.size)
            idf.from_numpy(cfaces.reshape(-1))
            if self._transform is not None:
                xf.from_numpy(self._normalise(verts).astype(np.float32))
            context.append((verts, xf, idf, nf, muted))
        self._context = context

    # ---------------------------------------------------------------- camera helpers
    def lock_camera(self, positions_mm: np.ndarray, view: str = "oblique",
                    reserve_px: tuple[int, int] | None = None) -> None:
        """Fix the camera (and world transform) to frame ``positions_mm`` from ``view``,
        clear of a ``reserve_px`` (width, height) box in the image's top-left corner
        where the caption goes (:meth:`caption_size`; None: the whole image)."""
        p = self._check_positions(positions_mm)
        self._set_transform(p)
        pn = self._framing_points(self._normalise(p))
        pos, tgt, up, _, _ = fit_camera(pn, view, self.res[0] / self.res[1], self.fill,
                                         self._box_fraction(reserve_px))
        self._locked = (pos, tgt, up, view)

    def unlock_camera(self) -> None:
        self._locked = None

    def _box_fraction(self, box_px) -> tuple[float, float] | None:
        """A (width, height) box in pixels as fractions of the image (None: no box)."""
        if not box_px or box_px[0] <= 0 or box_px[1] <= 0:
            return None
        return box_px[0] / self.res[0], box_px[1] / self.res[1]

    def _check_positions(self, positions_mm) -> np.ndarray:
        p = np.asarray(positions_mm, dtype=np.float64)
        if p.shape != (self.n_vertices, 3):
            raise ValueError(f"positions must be ({self.n_vertices}, 3), got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError("positions contain NaN or Inf")
        return p

    def _set_transform(self, p: np.ndarray) -> None:
        lo, hi = p.min(axis=0), p.max(axis=0)
        centre = 0.5 * (lo + hi)
        scale = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-6)
        self._transform = (centre, scale)
        for verts, xf, _, _, _ in self._context:
            xf.from_numpy(self._normalise(verts).astype(np.float32))

    def _framing_points(self, pn: np.ndarray) -> np.ndarray:
        if not (self.frame_context and self.show_context and self._context):
            return pn
        extra = []
        for verts, _, _, _, _ in self._context:
            step = max(1, len(verts) // 5000)
            extra.append(self._normalise(verts[::step]))
        return np.concatenate([pn, *extra])

    def _normalise(self, p: np.ndarray) -> np.ndarray:
        centre, scale = self._transform
        return (p - centre) / scale

    @property
    def transform(self) -> tuple[np.ndarray, float]:
        """(centre mm, scale mm): normalised = (mm - centre) / scale."""
        if self._transform is None:
            raise RuntimeError("nothing drawn yet: call normalise() or draw() first")
        return self._transform

    def normalise(self, positions_mm: np.ndarray) -> np.ndarray:
        """Positions in the frame the camera works in: centred on the first drawn (or
        locked) shape and scaled to about unit size."""
        p = np.asarray(positions_mm, dtype=np.float64)
        if self._transform is None:
            self._set_transform(p)
        return self._normalise(p)

    # ---------------------------------------------------------------- rendering
    def render(
        self,
        positions_mm: np.ndarray,
        colours: np.ndarray | None = None,
        view: str | Sequence[float] = "anterior",
        caption: str | None = None,
        legend: Sequence[tuple[str, Sequence[float]]] = (),
    ) -> np.ndarray:
        """Render and return an (H, W, 3) uint8 image (also kept as ``self.image``).

        Args:
            positions_mm: (N, 3) vertex positions in mm.
            colours: (N, 3) RGB in 0..1 (e.g. :func:`colour_by_region`); None: muscle colour.
            view: a name from :data:`VIEWS` or a direction (3,) from the mesh towards the
                camera.  Ignored while the camera is locked.
            caption: text drawn in the top-left corner, after two lines that say
                the view and where the patient's right is (:func:`view_caption`);
                "" for those two alone, None for no caption.
            legend: (label, rgb) lines drawn under the caption, each in its colour
                after a swatch (:func:`legend_for_regions`, :func:`scale_legend`);
                a legend alone gets the view's lines too.
        """
        if not self._warm:
            # a fresh GGUI window can hand back an incomplete first image: draw one
            # frame and throw it away
            self._warm = True
            self.draw(positions_mm, colours, view)
            with imgui_settings_aside():
                self.window.get_image_buffer_as_numpy()
        # the caption box's size, which an auto-framed mesh is kept clear of
        box = self.caption_size(caption, legend, view) if (caption is not None or legend) \
            else None
        if box and not self._gui_warm:
            # imgui lays windows out on their first frame and draws them from the second
            self._gui_warm = True
            self._frame(positions_mm, colours, view, caption, legend, box)
        self.image = None   # until this frame is whole
        if self._locked is not None:
            # whatever else is drawn (bones, lungs): is the mesh itself in the frame?
            seen = self._in_view(positions_mm)
            if not seen.any() or (box and self._in_view(positions_mm, box)[seen].all()):
                self._caption_px = box
                raise BlankFrame(self._blank_reason(positions_mm))
        img = self._frame(positions_mm, colours, view, caption, legend, box)
        for _ in range(BLANK_RETRIES):
            if self._shows_scene(img):
                break
            # GGUI on lavapipe has been seen to hand back frames of background only, in
            # runs of several (seven renders of one test module in one suite run of
            # about ten): draw it again, a moment later, before giving up
            time.sleep(0.05)
            img = self._frame(positions_mm, colours, view, caption, legend, box)
        else:
            if not self._shows_scene(img):
                raise BlankFrame(self._blank_reason(positions_mm))
        key = _scene_key(positions_mm, colours, view, caption, legend, self._locked,
                         (self.show_attachments, self.show_edges, self.show_context))
        last = self._last_read
        if last is not None and last[0] != key and np.array_equal(last[1], img):
            # the last frame's pixels for another scene: a stale read (a CI run saw two
            # views come back alike), unless the scenes look alike; drawn again, and
            # kept as it is where it stays so
            for _ in range(BLANK_RETRIES):
                time.sleep(0.05)
                again = self._frame(positions_mm, colours, view, caption, legend, box)
                if self._shows_scene(again) and not np.array_equal(again, img):
                    img = again
                    break
        self._last_read = (key, img)
        self.image = img
        return self.image

    def _frame(self, positions_mm, colours, view, caption, legend, box) -> np.ndarray:
        """Draw one frame, its caption box of ``box`` (w, h) px too if there is one (an
        auto-framed mesh kept clear of it), and read it back."""
        self.draw(positions_mm, colours, view, reserve_px=box)
        self._caption_px = None
        if box:
            self._draw_caption(self._caption_text(caption, view), legend)
        with imgui_settings_aside():
            return _to_rgb8(self.window.get_image_buffer_as_numpy())

    def _shows_scene(self, img: np.ndarray) -> bool:
        """Whether any pixel outside the caption box differs from the background: first
        among every _SCENE_STRIDE-th pixel of every _SCENE_STRIDE-th row, which finds a
        framed mesh in 1/16 of the time (1.4 ms against 20 at 960x720), then, where
        those are all background, among all of them."""
        bg = np.round(np.array(self.background) * 255.0).astype(np.int16)
        for k in (_SCENE_STRIDE, 1):
            drawn = np.abs(img[::k, ::k].astype(np.int16) - bg).max(axis=2) >= _DRAWN_LEVELS
            if self._caption_px is not None:
                w, h = self._caption_px
                drawn[:-(-h // k), :-(-w // k)] = False
            if drawn.any():
                return True
        return False

    def _blank_reason(self, positions_mm) -> str:
        seen = self._in_view(positions_mm)
        if not seen.any():
            return ("the frame shows none of the mesh: it has left the view of the "
                    "locked camera; lock the camera (lock_camera) on positions that "
                    "frame the motion, or unlock it")
        if self._caption_px is not None and self._in_view(positions_mm,
                                                          self._caption_px)[seen].all():
            return ("the frame shows none of the mesh: it lies under the caption box; "
                    "lock the camera with reserve_px=caption_size(...) to frame it clear "
                    "of the box")
        return (f"the frame shows none of the mesh, {BLANK_RETRIES + 1} times in a row: GGUI "
                "handed back an empty image (check the renderer with `python -m "
                "taichi_diaphragm.ggui`)")

    def _in_view(self, positions_mm, box_px: tuple[int, int] | None = None) -> np.ndarray:
        """(N,) bool: which vertices the camera last drawn (or locked) sees, a pinhole
        camera of vertical field of view FOV_DEG: z > 0, |y| <= z tan(fov / 2) and
        |x| <= aspect z tan(fov / 2), (x, y, z) a vertex in the camera's frame, z along
        its view; with ``box_px`` (w, h), which of them lie under that box in the
        image's top-left corner instead."""
        if self._locked is not None:
            pos, tgt, up, _ = self._locked
        elif self._camera_used is not None:
            pos, tgt, up = self._camera_used
        else:
            return np.ones(self.n_vertices, dtype=bool)   # nothing drawn: no camera yet
        d, right, image_up = camera_basis(pos - tgt, up)
        q = self.normalise(positions_mm) - pos
        z, x, y = -(q @ d), q @ right, q @ image_up
        t = np.tan(np.radians(FOV_DEG) / 2.0) * z
        aspect = self.res[0] / self.res[1]
        seen = (z > 0) & (np.abs(y) <= t) & (np.abs(x) <= t * aspect)
        if box_px is None:
            return seen
        w, h = self._box_fraction(box_px) or (0.0, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            return seen & (x / (t * aspect) < -1.0 + 2.0 * w) & (y / t > 1.0 - 2.0 * h)

    def draw(self, positions_mm: np.ndarray, colours: np.ndarray | None = None,
             view: str | Sequence[float] = "anterior", camera=None,
             reserve_px: tuple[int, int] | None = None) -> None:
        """Draw the mesh into the window's canvas, without reading the image back.

        ``camera``: optional (position, target, up) in the renderer's normalised frame
        (see :meth:`normalise`), used instead of the fitted or locked camera; the
        interactive window drives it with the mouse. ``reserve_px``: a (width, height)
        box in the image's top-left corner that a fitted camera frames the mesh clear
        of (:meth:`caption_size`).
        """
        if self.window is None:
            raise RuntimeError("this renderer was closed")
        p = self._check_positions(positions_mm)
        if colours is None:
            col = np.broadcast_to(R.REGION_COLOURS[R.MUSCLE], (self.n_vertices, 3))
        else:
            col = np.asarray(colours, dtype=np.float32)
            if col.shape != (self.n_vertices, 3):
                raise ValueError(f"colours must be ({self.n_vertices}, 3), got {col.shape}")
        col = np.ascontiguousarray(np.clip(col, 0.0, 1.0), dtype=np.float32)

        if self._transform is None:
            self._set_transform(p)
        pn = self._normalise(p)
        aspect = self.res[0] / self.res[1]
        if camera is not None:
            pos, tgt, up = (np.asarray(c, dtype=np.float64) for c in camera)
            dist = float(np.linalg.norm(pos - tgt))
            d, right, _ = camera_basis(pos - tgt, up)
        elif self._locked is not None:
            pos, tgt, up, _ = self._locked
            dist = float(np.linalg.norm(pos - tgt))
            d, right, _ = camera_basis(pos - tgt, up)
        else:
            pos, tgt, up, right, dist = fit_camera(self._framing_points(pn), view, aspect,
                                                    self.fill,
                                                    self._box_fraction(reserve_px))
            d = (pos - tgt) / dist
        self._camera_used = (pos, tgt, up)

        self._x.from_numpy(pn.astype(np.float32))
        self._n.from_numpy(vertex_normals(pn, self.faces).astype(np.float32))
        self._c.from_numpy(col)

        cam = self.camera
        cam.position(*pos.tolist())
        cam.lookat(*tgt.tolist())
        cam.up(*up.tolist())
        cam.z_near(max(dist * 0.01, 1e-3))
        cam.z_far(dist * 10.0 + 10.0)

        scene = self.scene
        scene.set_camera(cam)
        scene.ambient_light((0.2, 0.2, 0.2))
        # key light: above-left of the camera; fill: below-right, weaker
        key = tgt + 8.0 * dist * _unit(0.7 * d + 0.9 * up - 0.8 * right)
        fill = tgt + 8.0 * dist * _unit(d - 0.5 * up + 0.8 * right)
        scene.point_light(tuple(key.tolist()), (0.78, 0.78, 0.76))
        scene.point_light(tuple(fill.tolist()), (0.16, 0.16, 0.18))

        scene.mesh(self._x, indices=self._idx, normals=self._n, per_vertex_color=self._c, two_sided=True)
        if self.show_context:
            for _, xf, idf, nf, rgb in self._context:
                scene.mesh(xf, indices=idf, normals=nf, color=rgb, two_sided=True)
        if self.show_edges and self._edge_idx is not None:
            scene.lines(self._x, width=1.0, indices=self._edge_idx, color=(0.12, 0.12, 0.14))
        if self.show_attachments and self._att_x is not None:
            self._att_x.from_numpy(pn[self._att_index].astype(np.float32))
            radius = self.attachment_radius
            if self.attachment_colour is None:
                self._att_c.from_numpy(col[self._att_index])
                scene.particles(self._att_x, radius=radius, per_vertex_color=self._att_c)
            else:
                scene.particles(self._att_x, radius=radius, color=self.attachment_colour)

        self.canvas.set_background_color(self.background)
        self.canvas.scene(scene)

    def _caption_text(self, caption: str | None, view) -> str:
        """The caption box's text: the view's two lines (:func:`view_caption`), then
        ``caption``'s, each wrapped (indented) at the image's width, which a line would
        otherwise be cut at."""
        shown = self._locked[3] if self._locked is not None else view
        chars = max(8, (self.res[0] - 2 * _PAD_PX - _SLACK_PX) // _CHAR_PX)
        text = "\n".join(filter(None, (view_caption(shown), caption)))
        return "\n".join(part for line in text.split("\n")
                         for part in (textwrap.wrap(line, chars, subsequent_indent="  ")
                                      or [line]))

    def _box_px(self, lines) -> tuple[int, int]:
        """(width, height) in pixels of the ImGui window that holds ``lines``, its title
        bar (above the image) included."""
        width = max(len(s) for s, _ in lines) * _CHAR_PX + 2 * _PAD_PX + _SLACK_PX
        height = _TITLE_PX + len(lines) * _LINE_PX - _SPACING_PX + 2 * _PAD_PX + _SLACK_PX
        return min(width, self.res[0]), min(height, self.res[1] + _TITLE_PX)

    def caption_size(self, caption: str | None = "", legend=(), view="oblique",
                     slack_chars: int = 0) -> tuple[int, int]:
        """(width, height) in pixels of the part of the image that :meth:`render`'s
        caption box covers for ``caption``, ``legend`` and ``view``, ``slack_chars``
        characters wider (for numbers in it that grow from frame to frame): what to
        keep clear of the mesh (:meth:`lock_camera`'s ``reserve_px``)."""
        lines = _caption_lines(self._caption_text(caption, view), legend)
        width, height = self._box_px(lines)
        return min(width + slack_chars * _CHAR_PX, self.res[0]), max(0, height - _TITLE_PX)

    def _draw_caption(self, text: str, legend=()) -> None:
        """The caption box: ``text``'s lines, then the legend's, each in its colour, in a
        box that fits them in this frame, in the top-left corner.

        Taichi 1.7.4's ``gui.sub_window`` places and sizes an ImGui window only the
        first time its id is drawn, and always with a title bar (a "collapse" triangle
        on a blue bar): so the id here carries the box's size, which makes a box of
        another size another window, and the box is placed with its title bar just
        above the image's top edge, out of the frame."""
        gui = self.window.get_gui()
        lines = _caption_lines(text, legend)
        width, height = self._box_px(lines)
        self._caption_px = (width, max(0, height - _TITLE_PX))  # in the image
        with gui.sub_window(f"###caption {width}x{height}", 0.0, -_TITLE_PX / self.res[1],
                            width / self.res[0], height / self.res[1]) as w:
            for line, colour in lines:
                w.text(line, color=colour)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the last rendered image as PNG, atomically. Returns the path."""
        if self.image is None:
            raise RuntimeError("nothing rendered yet; call render() first")
        return write_png(path, self.image)

    def close(self) -> None:
        """Release the GGUI window (the renderer cannot be used afterwards).

        The window is destroyed only if no other GGUI window ever coexisted with a
        renderer in this process (see ``_OPEN_WINDOWS``); otherwise it is kept alive,
        unused, until exit.
        """
        win = getattr(self, "window", None)
        if win is None:
            return
        self.window = None
        if win in _OPEN_WINDOWS:
            _OPEN_WINDOWS.remove(win)
        if _WINDOWS_COEXISTED:
            _PARKED_WINDOWS.append(win)
            return
        try:
            with imgui_settings_aside():
                win.destroy()
        except Exception:  # noqa: BLE001
            _PARKED_WINDOWS.append(win)

    def __enter__(self) -> "Renderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _scene_key(positions_mm, colours, view, caption, legend, locked, shown) -> int:
    """A checksum of what :meth:`Renderer.render` is asked to draw: two renders of one
    key may give the same pixels; two of different keys seldom do."""
    parts = [np.ascontiguousarray(positions_mm).tobytes(),
             b"" if colours is None else np.ascontiguousarray(colours).tobytes(),
             repr((view if isinstance(view, str) else tuple(np.asarray(view).ravel()),
                   caption, tuple(legend), shown,
                   None if locked is None else tuple(np.asarray(locked[0]).ravel()))).encode()]
    key = 0
    for part in parts:
        key = zlib.crc32(part, key)
    return key


def _caption_lines(text: str, legend=()) -> list[tuple[str, tuple | None]]:
    """The caption box's lines, (text, colour or None): ``text``'s, then the legend's,
    each after a swatch in its colour."""
    lines = [(line, None) for line in text.split("\n")] if text else []
    return lines + [(f"# {label}", legible_on_panel(colour)) for label, colour in legend]


def _to_rgb8(buf: np.ndarray) -> np.ndarray:
    """GGUI's (W, H, 4) float image, row 0 at the bottom, as (H, W, 3) uint8, row 0 on top."""
    img = np.flipud(np.transpose(buf[:, :, :3], (1, 0, 2)))
    return np.ascontiguousarray(np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)
