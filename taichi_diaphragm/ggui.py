"""GGUI's surroundings: whether Vulkan can render here (:func:`check_vulkan`), and a
folder of the process's own for ImGui's settings file (:func:`imgui_settings_aside`).

``python -m taichi_diaphragm.ggui`` says whether frames can be rendered here.
"""
from __future__ import annotations

import atexit
import contextlib
import ctypes
import glob
import os
import platform
import shutil
import sys
import tempfile
from typing import Iterable

__all__ = ["VulkanUnavailable", "check_vulkan", "imgui_settings_aside"]

_INSTALL_HINT = (
    "Frames are rendered with Taichi GGUI, which needs Vulkan. On Debian/Ubuntu install "
    "a Vulkan driver and loader with\n"
    "    sudo apt-get install mesa-vulkan-drivers libvulkan1\n"
    "(mesa's lavapipe renders on the CPU, no GPU needed). `taichi-diaphragm run` can "
    "also go without frames (--no-frames); the GUI and `mesh show` cannot."
)


class VulkanUnavailable(RuntimeError):
    """GGUI cannot render here; the message says why and how to fix it."""

    def __init__(self, reason: str):
        self.reason = reason
        super().__init__(f"Vulkan is not available: {reason}\n{_INSTALL_HINT}")


_VULKAN_OK = False  # set once a probe window was created successfully

# ImGui, inside GGUI, reads and writes its window layout as "imgui.ini" in the working
# directory when a window draws, and when it is destroyed; Taichi 1.7.4 has no way to
# move or turn it off. Every panel here is placed anew each session, so the file is
# kept in a folder of the process's own (:func:`imgui_settings_aside`) instead of being
# left in the user's folder by every run that renders frames.
_IMGUI_DIR: str | None = None


@contextlib.contextmanager
def imgui_settings_aside():
    """Run the GGUI calls inside with the working directory in this process's own
    folder, so that ImGui's imgui.ini goes there; the working directory is back after
    them, however they end. The folder is removed at exit (:func:`_drop_imgui_dir`)."""
    global _IMGUI_DIR
    if _IMGUI_DIR is None:
        _IMGUI_DIR = tempfile.mkdtemp(prefix="taichi_diaphragm_imgui_")
        atexit.register(_drop_imgui_dir)
    here = os.getcwd()
    os.chdir(_IMGUI_DIR)
    try:
        yield
    finally:
        os.chdir(here)


def _drop_imgui_dir() -> None:
    """At exit: remove the folder of :func:`imgui_settings_aside` and stay in it, so
    that the windows destroyed later, as the interpreter ends (the renderer's parked windows, ``render._PARKED_WINDOWS``),
    find no folder to write imgui.ini into rather than the user's."""
    if _IMGUI_DIR is not None:
        with contextlib.suppress(OSError):
            os.chdir(_IMGUI_DIR)
        shutil.rmtree(_IMGUI_DIR, ignore_errors=True)

def _icd_search_dirs() -> list[str]:
    dirs: list[str] = []
    xdg_config = os.environ.get("XDG_CONFIG_DIRS", "/etc/xdg")
    xdg_data = os.environ.get("XDG_DATA_DIRS", "/usr/local/share:/usr/share")
    home = os.path.expanduser("~")
    for base in [
        os.environ.get("XDG_CONFIG_HOME", os.path.join(home, ".config")),
        *xdg_config.split(":"),
        "/etc",
        os.environ.get("XDG_DATA_HOME", os.path.join(home, ".local", "share")),
        *xdg_data.split(":"),
        "/usr/local/share",
        "/usr/share",
    ]:
        if base:
            dirs.append(os.path.join(base, "vulkan", "icd.d"))
    return dirs


def _quick_vulkan_problem() -> str | None:
    """A reason Vulkan certainly cannot work (Linux only), or None if it may work."""
    if platform.system() != "Linux":
        return None  # macOS (MoltenVK bundled with Taichi) / Windows: just try
    try:
        ctypes.CDLL("libvulkan.so.1")
    except OSError:
        return "the Vulkan loader libvulkan.so.1 was not found"
    for var in ("VK_DRIVER_FILES", "VK_ICD_FILENAMES"):
        value = os.environ.get(var)
        if value:
            paths = [p for p in value.split(os.pathsep) if p]
            if not any(os.path.exists(p) for p in paths):
                return f"{var}={value!r} names no existing Vulkan driver manifest"
            return None
    for d in _icd_search_dirs():
        if glob.glob(os.path.join(d, "*.json")):
            return None
    return "no Vulkan driver (ICD manifest in /usr/share/vulkan/icd.d) is installed"


def check_vulkan() -> None:
    """Raise :class:`VulkanUnavailable` if GGUI cannot create an offscreen window.

    Quick checks first (loader library, driver manifests), then a tiny offscreen
    window is created and destroyed.  Success is remembered for the process.  Taichi
    does not need to be initialised yet.
    """
    global _VULKAN_OK
    if _VULKAN_OK:
        return
    problem = _quick_vulkan_problem()
    if problem is not None:
        raise VulkanUnavailable(problem)
    reason = None
    try:
        import taichi as ti

        with imgui_settings_aside():
            window = ti.ui.Window("taichi_diaphragm vulkan probe", (16, 16),
                                  show_window=False)
            try:
                window.destroy()
            except Exception:  # noqa: BLE001 - destroying a probe may fail harmlessly
                pass
    except Exception as exc:  # noqa: BLE001 - any failure here means "no GGUI"
        reason = f"GGUI could not create a window ({type(exc).__name__}: {exc})"
        chosen = [var for var in ("VK_DRIVER_FILES", "VK_ICD_FILENAMES") if os.environ.get(var)]
        if chosen:  # the installed drivers are not even tried: the likeliest cause
            reason += (f"; {', '.join(f'{v}={os.environ[v]!r}' for v in chosen)} chose the "
                       f"driver, and it did not load: unset {' and '.join(chosen)} to use "
                       f"the installed drivers, or name a working manifest")
    if reason is not None:
        raise VulkanUnavailable(reason)
    _VULKAN_OK = True


def main(argv: Iterable[str] | None = None) -> int:
    """``python -m taichi_diaphragm.ggui``: say whether frames can be rendered here."""
    try:
        check_vulkan()
    except VulkanUnavailable as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print("Vulkan/GGUI offscreen rendering is available.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
