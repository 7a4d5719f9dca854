"""Choosing and starting a Taichi backend. ``ti.init`` is called only from here."""
from __future__ import annotations

import contextlib
import glob
import io
import sys

ARCHES = ("auto", "cpu", "cuda", "vulkan", "metal", "opengl")
PRECISIONS = ("f32", "f64")

_current: dict | None = None  # {"request", "name", "precision", "threads"}
_starts = 0  # how many times init_backend has started Taichi in this process


class BackendError(RuntimeError):
    """The requested backend cannot be used; the message says what to do instead."""


def _has_gpu_device() -> bool:
    """True when the machine shows a GPU to Vulkan: a DRM render node or an NVIDIA device.

    Without one, the only Vulkan device can be a CPU one (lavapipe), however many
    hardware drivers mesa-vulkan-drivers installed; ``auto`` then prefers the CPU backend.
    Off Linux, assume a GPU may be there.
    """
    if not sys.platform.startswith("linux"):
        return True
    return bool(glob.glob("/dev/dri/renderD*") or glob.glob("/dev/nvidia[0-9]*"))


#: backends whose start can kill the process outright (Taichi 1.7.4's OpenGL back end
#: segfaults on a machine without a GL context), so they are tried in a child first
CRASH_PRONE_ARCHES = ("opengl",)


def _probe_in_child(arch: str, timeout_s: float = 120.0) -> str:
    """Start ``arch`` in a child Python; raise :class:`BackendError` if it dies there.
    Returns the arch Taichi ran on there ('Arch.x64' where it fell back to the CPU), or
    '' where the start raised."""
    import signal
    import subprocess

    code = (f"import taichi as ti; ti.init(arch=ti.{arch}, log_level=ti.ERROR); "
            "print(ti.lang.impl.current_cfg().arch)")
    try:
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise BackendError(f"backend {arch!r} did not start within {timeout_s:.0f} s; use "
                           "--arch cpu or --arch auto") from None
    if r.returncode < 0:
        try:
            how = signal.Signals(-r.returncode).name
        except ValueError:
            how = f"signal {-r.returncode}"
        raise BackendError(f"backend {arch!r} crashed on start on this machine ({how}; "
                           "OpenGL needs a display or EGL driver); use --arch cpu, vulkan "
                           "or auto")
    lines = r.stdout.strip().splitlines()
    return lines[-1] if r.returncode == 0 and lines else ""


def _start(ti, **config) -> None:
    """``ti.init(**config)`` at log level ERROR, seeded, without its "[Taichi] Starting
    on arch=..." line: ``auto`` tries CUDA and Metal first, which fall back to the CPU,
    so a start printed that line up to three times; :func:`init_backend` says once
    which backend runs."""
    with contextlib.redirect_stdout(io.StringIO()):
        ti.init(log_level=ti.ERROR, random_seed=0, **config)


def init_backend(arch: str = "auto", precision: str = "f32", quiet: bool = False,
                 threads: int | None = None) -> str:
    """Start Taichi on ``arch`` and return the name of the backend in use.

    ``auto`` takes a GPU backend that works (CUDA, then Metal, then Vulkan on a real
    GPU; a CPU-only Vulkan such as lavapipe does not count), else the CPU. An explicit
    GPU arch that does not work raises :class:`BackendError`.

    ``threads`` caps the CPU backend's threads (``ti.init(cpu_max_num_threads=...)``;
    default: Taichi's, every core). It is for measurements (``scripts/bench.py
    --threads``): one thread was measured no faster than two at any mesh size
    (docs/benchmarks.md, "CPU threads by mesh size"), so nothing picks it by size.
    Calling it again with the same arch and precision (and no other ``threads``) does
    nothing; with others it restarts Taichi (old fields are lost).
    """
    global _current, _starts
    if arch not in ARCHES:
        raise BackendError(f"unknown arch {arch!r}; choose one of {', '.join(ARCHES)}")
    if precision not in PRECISIONS:
        raise BackendError(f"unknown precision {precision!r}; choose f32 or f64")
    if threads is not None and (not isinstance(threads, int) or threads < 1):
        raise BackendError(f"threads must be a positive integer, not {threads!r}")
    if _current is not None and _current["precision"] == precision and (
            _current["request"] == arch or _current["name"] == arch) and (
            threads is None or _current["threads"] in (None, threads)):
        return _current["name"]
    import taichi as ti

    fp = ti.f32 if precision == "f32" else ti.f64
    cpu_kw = {} if threads is None else {"cpu_max_num_threads": threads}
    chosen = None
    if arch == "auto":
        candidates = [ti.cuda, ti.metal] + ([ti.vulkan] if _has_gpu_device() else [])
        for a in candidates:
            try:
                _start(ti, arch=a, default_fp=fp)
            except Exception:  # noqa: BLE001
                continue
            if ti.lang.impl.current_cfg().arch == a:
                chosen = a
                break
        if chosen is None:
            _start(ti, arch=ti.cpu, default_fp=fp, **cpu_kw)
            chosen = ti.cpu
    else:
        want = getattr(ti, arch)
        running = _current is not None and arch != "cpu"   # the CPU always starts
        if arch in CRASH_PRONE_ARCHES or running:
            # with a backend running, a start that fails or falls back would still
            # restart Taichi and free the simulations made on it: try it in a child
            started = _probe_in_child(arch)
            if running and started != str(want):
                how = "Taichi fell back to the CPU" if started else "its start failed"
                raise BackendError(f"backend {arch!r} is not available on this machine "
                                   f"({how}, tried in a child process); use --arch cpu or "
                                   f"--arch auto {_IN_PYTHON}. The backend running "
                                   f"({_current['name']}, {_current['precision']}) is "
                                   "kept, and the simulations on it")
        try:
            _start(ti, arch=want, default_fp=fp, **(cpu_kw if arch == "cpu" else {}))
        except Exception as exc:  # noqa: BLE001
            _lost_backend()
            raise BackendError(f"backend {arch!r} failed to start ({exc}); "
                               f"use --arch cpu or --arch auto {_IN_PYTHON}") from None
        if ti.lang.impl.current_cfg().arch != want:
            _lost_backend()
            raise BackendError(f"backend {arch!r} is not available on this machine "
                               "(Taichi fell back to the CPU); use --arch cpu or --arch "
                               f"auto {_IN_PYTHON}")
        chosen = want
    _starts += 1
    name = str(chosen).split(".")[-1]
    on_cpu = chosen == ti.cpu
    _current = {"request": arch, "name": name, "precision": precision,
                "threads": ti.lang.impl.current_cfg().cpu_max_num_threads if on_cpu else None}
    if not quiet:
        version = ".".join(str(v) for v in ti.__version__)
        print(f"taichi-diaphragm: backend {name} ({precision}), Taichi {version}", flush=True)
    return name


#: how the CLI's advice reads for a Python caller
_IN_PYTHON = "(arch='cpu' or 'auto' in Python)"


def _lost_backend() -> None:
    """After a start that failed or fell back: ``ti.init`` ran, so the fields of the
    backend before it are gone; count it as a start, so that the simulations made
    before it refuse to run (:func:`starts`), and forget the backend, so that the next
    :func:`init_backend` starts one instead of trusting the old one's precision."""
    global _current, _starts
    _starts += 1
    _current = None


def starts() -> int:
    """How many times :func:`init_backend` has started Taichi in this process (0 before
    the first). A start after the first frees every field made before it, so whatever
    holds fields (a :class:`~taichi_diaphragm.sim.Simulation`) notes this count and is
    unusable once it has changed."""
    return _starts


def current_threads() -> int | None:
    """CPU threads of the running backend; None off the CPU or before a backend starts."""
    return None if _current is None else _current["threads"]


def on_gpu_hardware(backend: str) -> bool:
    """Whether ``backend`` (a running backend's name) runs on a GPU: CUDA and Metal
    always; Vulkan and OpenGL when the machine shows a GPU (:func:`_has_gpu_device`),
    since without one their device is the CPU (lavapipe), where every launch costs
    about 2 ms (docs/benchmarks.md)."""
    if backend in ("cuda", "metal"):
        return True
    return backend in ("vulkan", "opengl") and _has_gpu_device()
