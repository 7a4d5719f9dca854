"""Loading bundles (.npz) that are damaged, hand-made or from elsewhere: each is refused
with a MeshError that names the file and the key, never a traceback from numpy, json or
scipy, and never loaded into a silently wrong simulation."""
from __future__ import annotations

import json

import numpy as np
import pytest

from taichi_diaphragm import regions as R
from taichi_diaphragm.mesh.bundle import FORMAT_VERSION, TOP, MeshError
from taichi_diaphragm.mesh.io import load_mesh

from conftest import small_dome


@pytest.fixture(scope="module")
def arrays(tmp_path_factory):
    """The arrays of a good bundle (the small dome, 200 mm across), as saved."""
    path = small_dome().save(tmp_path_factory.mktemp("good") / "dome.npz")
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def write(tmp_path, arrays, **changes):
    """A bundle of ``arrays`` with ``changes`` (None removes a key)."""
    a = {k: v for k, v in {**arrays, **changes}.items() if v is not None}
    path = tmp_path / "bundle.npz"
    np.savez(path, **a)
    return path


def meta_with(arrays, **changes):
    return np.array(json.dumps({**json.loads(str(arrays["meta"])), **changes}))


def refused(path, *parts):
    with pytest.raises(MeshError) as info:
        load_mesh(path)
    msg = str(info.value)
    assert str(path) in msg, msg
    for part in parts:
        assert part in msg, f"{part!r} not in {msg!r}"
    return msg


def test_the_good_bundle_loads(tmp_path, arrays):
    m = load_mesh(write(tmp_path, arrays))
    assert m.n_vertices == len(arrays["vertices"]) and m.meta["thickness_mm"] == 3.0


def test_an_object_array_names_the_key(tmp_path, arrays):
    obj = np.array([{"a": 1}], dtype=object)
    msg = refused(write(tmp_path, arrays, region=obj), "'region'", "Python objects")
    assert "allow_pickle" not in msg


def test_a_text_file_named_npz(tmp_path):
    p = tmp_path / "notes.npz"
    p.write_text("vertices: 1 2 3\n")
    msg = refused(p, "not a mesh bundle", "zip archive", "text")
    assert "allow_pickle" not in msg and "pickle" not in msg


def test_a_single_npy_array_named_npz(tmp_path):
    p = tmp_path / "array.npz"
    with open(p, "wb") as fh:
        np.save(fh, np.zeros((10, 3)))
    refused(p, "single NumPy array")


@pytest.mark.parametrize("meta, parts", [
    ("{bad json", ["'meta'", "not valid JSON", "line 1, column 2"]),
    ("[1, 2]", ["'meta'", "JSON object"]),
])
def test_malformed_meta(tmp_path, arrays, meta, parts):
    refused(write(tmp_path, arrays, meta=np.array(meta)), *parts)


@pytest.mark.parametrize("value", [0, -1, "abc", True, 1e9, None])
def test_meta_thickness_must_be_a_positive_number(tmp_path, arrays, value):
    meta = meta_with(arrays, thickness_mm=value)
    refused(write(tmp_path, arrays, meta=meta), "'thickness_mm'", repr(value), "above 0")


def test_meta_linked_fraction_must_be_a_fraction(tmp_path, arrays):
    meta = meta_with(arrays, linked_fraction="most")
    refused(write(tmp_path, arrays, meta=meta), "'linked_fraction'", "'most'", "0 to 1")


def test_a_newer_format_version_is_refused(tmp_path, arrays):
    newer = np.int32(FORMAT_VERSION + 1)
    refused(write(tmp_path, arrays, format_version=newer), "'format_version'",
            str(FORMAT_VERSION + 1), "newer", "upgrade")
    refused(write(tmp_path, arrays, format_version=np.int32(0)), "'format_version'", "0")


def test_wrong_kinds_of_arrays(tmp_path, arrays):
    refused(write(tmp_path, arrays, vertices=arrays["vertices"].astype(str)), "'vertices'",
            "numbers")
    refused(write(tmp_path, arrays, faces=arrays["faces"].astype(float)), "'faces'", "integer")
    refused(write(tmp_path, arrays, links=arrays["links"][:192].reshape(-1, 4)), "'links'",
            "(M, 2)")
    refused(write(tmp_path, arrays, sheet=None), "lacks", "sheet")


def test_all_vertices_on_one_sheet_with_links(tmp_path, arrays):
    one = np.full_like(arrays["sheet"], TOP)
    refused(write(tmp_path, arrays, sheet=one), "'sheet'", "all", "top sheet", "'links'")


def test_links_outside_the_vertices(tmp_path, arrays):
    links = arrays["links"].copy()
    n = len(arrays["vertices"])
    links[3, 1] = n + 7
    refused(write(tmp_path, arrays, links=links), "'links'", "row 3", str(n + 7),
            f"{n} vertices")
    links[3, 1] = -1
    refused(write(tmp_path, arrays, links=links), "'links'", "row 3")


def test_links_within_one_sheet(tmp_path, arrays):
    links = arrays["links"].copy()
    top = np.flatnonzero(arrays["sheet"] == TOP)
    links[5] = top[:2]
    refused(write(tmp_path, arrays, links=links), "'links'", "same sheet", "row 5",
            f"vertices {top[0]} and {top[1]}")


def test_links_from_the_top_sheet_are_refused(tmp_path, arrays):
    """A link is (bottom vertex, top vertex), and the model finds the bottom vertices
    under the load from the second column: links the other way round were accepted, and
    the load and the abdominal support all fell on the top sheet, as on a mesh of one
    sheet, instead of half on each."""
    links = arrays["links"].copy()
    links[4] = links[4, ::-1]
    refused(write(tmp_path, arrays, links=links), "'links'", "1 of", "row 4",
            "(bottom vertex, top vertex)")
    msg = refused(write(tmp_path, arrays, links=arrays["links"][:, ::-1].copy()),
                  "'links'", "row 0", "swap the columns")
    assert f"all {len(links)} of" in msg, msg
    assert "'sheet' has 0 and 1 the wrong way round" in msg, msg


def test_regions_out_of_range_are_not_wrapped(tmp_path, arrays):
    """An int64 region of 65536 would become 0 (muscle) in int16; it is refused."""
    region = arrays["region"].astype(np.int64)
    region[7] = 65536
    refused(write(tmp_path, arrays, region=region), "'region'", "65536", "vertex 7")


def test_a_bundle_without_attachments_is_refused(tmp_path, arrays):
    """Every vertex muscle or tendon: the diaphragm would hang from nothing."""
    region = np.where(R.is_attachment(arrays["region"]), R.MUSCLE, arrays["region"])
    refused(write(tmp_path, arrays, region=region), "no attachment vertices",
            "mesh prepare", "--bones", "paint")
    refused(write(tmp_path, arrays, region=np.full_like(region, R.STERNAL)),
            "every vertex is an attachment")
    # it can still be looked at (mesh show), just not simulated
    assert load_mesh(write(tmp_path, arrays, region=region), simulate=False).n_vertices == \
        len(arrays["vertices"])


@pytest.mark.parametrize("scale, hint", [
    (0.001, "scale it by 1000 if it is in metres (200 mm)"),
    (0.1, "scale it by 10 if it is in centimetres (200 mm)"),
    (1 / 25.4, "scale it by 25.4 if it is in inches (200 mm)"),
    (100.0, "scale it by 0.01 (to about 200 mm)"),
])
def test_a_bundle_not_in_millimetres_is_refused(tmp_path, arrays, scale, hint):
    """As surface files are: a bundle in metres ran as '30 N = 2e11 cmH2O on 0 cm^2'."""
    refused(write(tmp_path, arrays, vertices=arrays["vertices"] * scale),
            "not millimetre-scale", hint)


def test_the_linked_fraction_comes_from_the_links_not_the_meta(tmp_path, arrays):
    """run's banner said '99.8% of bottom vertices linked' for a bundle whose links were
    removed, because it read the meta."""
    full = load_mesh(write(tmp_path, arrays))
    assert full.linked_fraction() > 0.9
    bare = load_mesh(write(tmp_path, arrays, links=np.zeros((0, 2), np.int32),
                           meta=meta_with(arrays, linked_fraction=0.998)))
    assert bare.linked_fraction() == 0.0


def test_a_bundle_on_one_sheet_is_refused_for_a_run(tmp_path, arrays):
    """All vertices on the superior sheet and no links ran, with a displaced volume of
    the whole closed surface (439 mL in the audit)."""
    path = write(tmp_path, arrays, sheet=np.full_like(arrays["sheet"], TOP),
                 links=np.zeros((0, 2), np.int32))
    refused(path, "every vertex is on the superior sheet", "mesh prepare")
    assert load_mesh(path, simulate=False).n_vertices == len(arrays["vertices"])


def test_a_bundle_loaded_nowhere_says_how_to_load_it():
    """A bundle whose 'loaded' marks no free vertex of the superior sheet leaves the
    breath load nowhere to act: building its model says which flags to set, or how to
    prepare the mesh again."""
    from taichi_diaphragm.model import build_model

    mesh = small_dome()
    mesh.loaded[:] = False
    with pytest.raises(MeshError) as err:
        build_model(mesh)
    text = str(err.value)
    assert "no loaded top-sheet vertices" in text
    assert "mesh prepare" in text and "--lungs" in text and "'loaded'" in text, text
