"""Triangle geometry (taichi_diaphragm.mesh.geometry) against shapes worked by hand."""
import numpy as np

from taichi_diaphragm.mesh.geometry import face_normals, vertex_areas, vertex_normals


def _square_pyramid():
    """Four faces round an apex above a 2 x 2 square: the apex's normal is +z by
    symmetry, each face's area is sqrt(2) (base 2, slant height sqrt(2))."""
    v = np.array([[1, 1, 0], [-1, 1, 0], [-1, -1, 0], [1, -1, 0], [0, 0, 1]], float)
    f = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
    return v, f


def test_face_normals_and_areas_of_a_pyramid():
    v, f = _square_pyramid()
    n, area = face_normals(v, f)
    np.testing.assert_allclose(area, np.sqrt(2.0))
    # the face over the edge y = 1 leans outwards by 45 degrees
    np.testing.assert_allclose(n[0], [0.0, np.sqrt(0.5), np.sqrt(0.5)])
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)


def test_vertex_areas_share_each_face_in_thirds():
    v, f = _square_pyramid()
    a = vertex_areas(v, f)
    np.testing.assert_allclose(a[4], 4 * np.sqrt(2.0) / 3)   # the apex is in every face
    np.testing.assert_allclose(a[:4], 2 * np.sqrt(2.0) / 3)
    np.testing.assert_allclose(a.sum(), 4 * np.sqrt(2.0))


def test_vertex_normals_weighted_by_area_or_not():
    # a large face in z = 0 and a small one, tilted, share the edge 0-1
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 10, 0], [0, 0, -0.1]], float)
    f = np.array([[0, 1, 2], [1, 0, 3]])
    n_face, _ = face_normals(v, f)
    weighted = vertex_normals(v, f)
    mean = vertex_normals(v, f, weighted=False)
    # the weighted normal of a shared vertex leans to the large face
    assert np.dot(weighted[0], n_face[0]) > np.dot(mean[0], n_face[0])
    np.testing.assert_allclose(mean[0], (n_face[0] + n_face[1]) / np.linalg.norm(
        n_face[0] + n_face[1]))
    np.testing.assert_allclose(weighted[2], n_face[0])      # in one face only


def test_degenerate_and_unused_vertices_get_zero_normals():
    v = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [5, 5, 5]], float)
    f = np.array([[0, 1, 2]])                                 # collinear: no area
    n, area = face_normals(v, f)
    assert area[0] == 0.0 and np.all(n == 0.0)
    assert np.all(vertex_normals(v, f) == 0.0)
    assert vertex_areas(v, f)[3] == 0.0
