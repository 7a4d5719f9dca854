"""init_backend: the CPU thread cap (used by scripts/bench.py --threads), and what it prints."""
from __future__ import annotations

import pytest

from taichi_diaphragm.backend import BackendError, current_threads, init_backend


@pytest.mark.parametrize("bad", [0, -2, 1.5, "2"])
def test_threads_must_be_a_positive_integer(bad):
    with pytest.raises(BackendError, match="threads"):
        init_backend("cpu", "f32", quiet=True, threads=bad)


def test_threads_of_the_running_backend_and_no_restart():
    import taichi as ti

    init_backend("cpu", "f32", quiet=True)
    n = current_threads()
    assert n == ti.lang.impl.current_cfg().cpu_max_num_threads >= 1
    f = ti.field(ti.f32, shape=3)
    f.fill(2.0)
    # the same arch, precision and thread count: Taichi is not restarted, fields live on
    assert init_backend("cpu", "f32", quiet=True, threads=n) == init_backend("cpu", "f32", quiet=True)
    assert float(f.to_numpy().sum()) == 6.0


def test_the_backend_is_named_once():
    """`auto` tries CUDA and Metal before the CPU, and each try that fell back printed
    Taichi's "[Taichi] Starting on arch=x64": three such lines, then ours. Only ours
    is left."""
    import subprocess
    import sys

    from conftest import ROOT

    import taichi as ti

    r = subprocess.run([sys.executable, "-c", "from taichi_diaphragm.backend import "
                        "init_backend; print(init_backend('auto', 'f32'))"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert "Starting on arch" not in r.stdout, r.stdout
    version = ".".join(map(str, ti.__version__))
    assert [line for line in lines if "backend" in line] == \
        [f"taichi-diaphragm: backend {lines[-1]} (f32), Taichi {version}"], r.stdout
