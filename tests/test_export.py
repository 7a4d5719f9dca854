"""`taichi-diaphragm export RUN_DIR`: the saved frames as .vtu files and a .pvd time
series, read back with meshio and checked against positions.npz."""
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import test_cli

cli = test_cli.cli
small_mesh = test_cli.small_mesh   # the module-scoped 2k procedural mesh fixture


@pytest.fixture(scope="module")
def short_run(tmp_path_factory, small_mesh):
    out = tmp_path_factory.mktemp("run") / "quiet"
    r = cli("run", "--mesh", small_mesh, "--arch", "cpu", "--steps", 40, "--frame-every", 10,
            "--no-frames", "--no-progress", "--out", out)
    assert r.returncode == 0, r.stderr
    return out


def test_export_gives_every_kth_frame_with_its_time_and_displacement(short_run):
    import meshio

    r = cli("export", short_run, "--every", 2, "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "3 frames exported" in r.stdout and "diaphragm.pvd" in r.stdout
    z = np.load(short_run / "positions.npz")
    assert len(z["positions"]) == 5
    sets = ET.parse(short_run / "export" / "diaphragm.pvd").getroot().find("Collection")
    listed = [(d.get("file"), float(d.get("timestep"))) for d in sets]
    assert [f for f, _ in listed] == ["frame_00000.vtu", "frame_00002.vtu", "frame_00004.vtu"]
    np.testing.assert_allclose([t for _, t in listed], z["times"][[0, 2, 4]])
    for name, _ in listed:
        k = int(name[6:11])
        grid = meshio.read(short_run / "export" / name)
        np.testing.assert_array_equal(grid.points, z["positions"][k])
        np.testing.assert_array_equal(grid.cells_dict["triangle"], z["faces"])
        d = grid.point_data["displacement_mm"]
        np.testing.assert_allclose(d, z["positions"][k] - z["rest_positions"], atol=1e-4)
        np.testing.assert_allclose(grid.point_data["displacement_magnitude_mm"],
                                   np.linalg.norm(d, axis=1), rtol=1e-5)
        np.testing.assert_array_equal(grid.point_data["cranio_caudal_mm"], d[:, 2])
        np.testing.assert_array_equal(grid.point_data["region"], z["regions"])
        np.testing.assert_array_equal(grid.point_data["sheet"], z["sheet"])
    assert np.abs(d[:, 2]).max() > 0.1, "the last frame has not moved"


def test_a_new_export_replaces_the_old_whole(short_run):
    assert cli("export", short_run, "--every", 3, "--no-progress").returncode == 0
    r = cli("export", short_run, "--no-progress")
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in (short_run / "export").iterdir())
    assert names == ["diaphragm.pvd"] + [f"frame_{k:05d}.vtu" for k in range(5)]
    assert not [p for p in short_run.iterdir() if p.name.startswith(".export")]


def test_export_of_what_is_not_a_run_says_what_to_give(tmp_path, short_run):
    r = cli("export", tmp_path / "nope")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "taichi-diaphragm run" in r.stderr
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "positions.npz").write_bytes(b"not a zip")
    r = cli("export", tmp_path / "run")
    assert r.returncode == 2 and "damaged" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "run" / "export").exists()
