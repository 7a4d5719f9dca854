"""Atomic writes (taichi_diaphragm.atomic): all or nothing, with ordinary permissions."""
import os
import stat

import pytest

from taichi_diaphragm.atomic import atomic_write


def _mode(path):
    return stat.S_IMODE(path.stat().st_mode)


def test_a_new_file_gets_the_mode_open_would_give_it(tmp_path):
    old = os.umask(0o022)
    try:
        with atomic_write(tmp_path / "a.csv", "w") as fh:
            fh.write("x\n")
        with open(tmp_path / "b.csv", "w") as fh:
            fh.write("x\n")
    finally:
        os.umask(old)
    assert _mode(tmp_path / "a.csv") == _mode(tmp_path / "b.csv") == 0o644


def test_a_replaced_file_keeps_its_mode_and_a_failed_write_keeps_its_content(tmp_path):
    path = tmp_path / "params.yaml"
    path.write_text("old\n")
    path.chmod(0o640)
    with atomic_write(path, "w") as fh:
        fh.write("new\n")
    assert path.read_text() == "new\n" and _mode(path) == 0o640
    with pytest.raises(RuntimeError):
        with atomic_write(path, "w") as fh:
            fh.write("half")
            raise RuntimeError("cut off")
    assert path.read_text() == "new\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.yaml"]  # no temp left
