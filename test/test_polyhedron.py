"""Polyhedron model: feature tables and validation errors."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
import trimesh

from cage_planner.core import MeshValidationError, Polyhedron
from cage_planner.core.polyhedron import EDGE, FACE, VERTEX
from cage_planner.objects import bundled

# rotations per mesh, and the agreement of the size across them (rounding only)
ROTATIONS = 20
SIZE_RTOL = 1e-13


@pytest.fixture
def box():
    return trimesh.creation.box((2.0, 1.0, 0.5))


def test_box_feature_tables_triangle_model(box):
    poly = Polyhedron.from_arrays(box.vertices, box.faces, merge_coplanar=False)
    assert poly.is_triangulated
    # Euler: a triangulated box has 8 vertices, 12 faces, 18 edges (8 - 18 + 12 = 2).
    assert (poly.n_vertices, poly.n_edges, poly.n_faces) == (8, 18, 12)
    assert poly.n_features == 38
    # every edge in exactly two faces, and those faces really contain it
    for e, (a, b) in enumerate(poly.edges):
        for f in poly.edge_faces[e]:
            assert {a, b} <= set(poly.faces[f])
    indptr, indices = poly.vertex_faces
    assert indptr[-1] == 36  # 12 triangles x 3 corners
    for v in range(poly.n_vertices):
        assert all(v in poly.faces[f] for f in indices[indptr[v]:indptr[v + 1]])
    # closure of face 0: its 3 vertices, 3 edges, itself
    closure = poly.face_closure[0]
    kinds = poly.feature_kind(closure)
    assert kinds.tolist() == [VERTEX] * 3 + [EDGE] * 3 + [FACE]
    assert poly.local_index(closure[-1]) == 0
    assert np.allclose(np.linalg.norm(poly.face_normals, axis=1), 1.0)
    centroid = poly.vertices[poly.faces].mean(axis=1)
    assert (np.einsum("ij,ij->i", poly.face_normals, centroid) > 0).all()  # outward
    assert poly.scale == pytest.approx(np.sqrt(4 + 1 + 0.25))
    assert poly.feature_label(8) == "edge 0"


def test_box_feature_tables_polygon_model(box):
    # the 12 triangles are 6 square faces: 8 - 12 + 6 = 2, the box's own Euler count
    poly = Polyhedron.from_trimesh(box)
    assert not poly.is_triangulated
    assert (poly.n_vertices, poly.n_edges, poly.n_faces) == (8, 12, 6)
    assert len(poly.faces) == 12                       # the triangles stay for geometry
    assert poly.face_sizes.tolist() == [4] * 6
    for f in range(6):
        corners = poly.corners_of(f)
        assert corners[0] == corners.min()              # each face starts at its lowest corner
        x = poly.vertices[corners]
        # counter-clockwise seen from outside: every turn is to the left of the outward normal
        turns = np.cross(np.roll(x, -1, 0) - x, np.roll(x, -2, 0) - np.roll(x, -1, 0))
        assert (turns @ poly.face_normals[f] > 0).all()
        assert np.abs((x - x[0]) @ poly.face_normals[f]).max() == 0.0   # planar
        # its edges are the sides from corner k to corner k + 1
        ends = poly.edges[poly.face_edge_ids[poly.face_ptr[f]:poly.face_ptr[f + 1]]]
        assert [set(e) for e in ends.tolist()] == [
            {int(corners[k]), int(corners[(k + 1) % 4])} for k in range(4)]
    # every triangle belongs to the face of its plane
    for t, f in enumerate(poly.triangle_face):
        assert set(poly.faces[t]) <= set(poly.corners_of(int(f)).tolist())
    for e, (a, b) in enumerate(poly.edges):
        assert poly.edge_faces[e, 0] < poly.edge_faces[e, 1]
        for f in poly.edge_faces[e]:
            assert {a, b} <= set(poly.corners_of(int(f)).tolist())
    indptr, indices = poly.vertex_faces
    assert np.diff(indptr).tolist() == [3] * 8          # a box corner is on 3 faces
    closure = poly.closure([0])
    assert np.bincount(poly.feature_kind(closure)).tolist() == [4, 4, 1]
    assert np.allclose(np.linalg.norm(poly.face_normals, axis=1), 1.0)
    centroid = np.array([poly.vertices[poly.corners_of(f)].mean(axis=0) for f in range(6)])
    assert np.allclose(np.abs(poly.face_normals @ np.ones(3)), 1.0)
    assert (np.einsum("ij,ij->i", poly.face_normals, centroid) > 0).all()  # outward
    with pytest.raises(ValueError, match='triangle model'):
        poly.face_closure


def test_star_closure_of_vertex_contains_its_faces_closures(box):
    for merge in (False, True):
        poly = Polyhedron.from_arrays(box.vertices, box.faces, merge_coplanar=merge)
        star = poly.star_closure(0)
        for f in poly.incident_faces(0):
            assert set(poly.closure([f]).tolist()) <= set(star.tolist())
        k = len(poly.incident_faces(0))
        # triangle fan of k faces: k + 1 vertices, 2k edges, k faces; three squares
        # at a cube corner: 7 vertices, 9 edges (3 shared), 3 faces
        assert len(star) == (4 * k + 1 if not merge else 7 + 9 + 3)


def test_triangle_soup_vertices_are_merged(box):
    soup = box.vertices[box.faces].reshape(-1, 3)  # STL-like: 36 vertices, no sharing
    faces = np.arange(36).reshape(-1, 3)
    poly = Polyhedron.from_arrays(soup, faces)
    assert poly.n_vertices == 8


@pytest.mark.parametrize("ext", ["stl", "obj", "ply", "off", "glb"])
def test_load_every_format(box, tmp_path, ext):
    path = tmp_path / f"box.{ext}"
    box.export(path)
    poly = Polyhedron.load(path)
    assert (poly.n_vertices, len(poly.faces), poly.n_faces) == (8, 12, 6)


def test_load_errors(tmp_path):
    with pytest.raises(MeshValidationError, match="not found"):
        Polyhedron.load(tmp_path / "missing.stl")
    junk = tmp_path / "junk.stl"
    junk.write_bytes(b"\x00\x01 definitely not a mesh")
    with pytest.raises(MeshValidationError):
        Polyhedron.load(junk)


def _with(box, vertices=None, faces=None):
    return (np.array(box.vertices if vertices is None else vertices),
            np.array(box.faces if faces is None else faces))


@pytest.mark.parametrize("mutate, message", [
    (lambda v, f: (np.where(np.arange(8)[:, None] == 3, np.nan, v), f), "NaN"),
    (lambda v, f: (v, np.vstack([f[:-1], [[0, 1, 99]]])), "outside"),
    (lambda v, f: (v, f[:-1]), "not a closed 2-manifold"),
    (lambda v, f: (v, np.vstack([f[:-1], f[-1][::-1]])), "winding"),
    (lambda v, f: (v, f[:, ::-1]), "inside-out"),
    (lambda v, f: (v, np.vstack([f, f[:1]])), "duplicated"),
    (lambda v, f: (v, np.vstack([f, [[0, 0, 1]]])), "repeat a vertex"),
    (lambda v, f: (v[:, :2], f), "must be \\(n, 3\\)"),
    (lambda v, f: (v, f[:, :2]), "triangles"),
    (lambda v, f: (v, f[:3]), "at least 4 faces"),
])
def test_validation_errors_name_the_problem(box, mutate, message):
    vertices, faces = mutate(*_with(box))
    with pytest.raises(MeshValidationError, match=message):
        Polyhedron.from_arrays(vertices, faces)


def test_zero_area_face_is_rejected():
    # a tetrahedron whose apex lies in the base plane: every face is fine but
    # volume is zero, and a squashed sliver face has zero area
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.5, 0.0, 0.0]], float)
    faces = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]])
    with pytest.raises(MeshValidationError, match="zero area"):
        Polyhedron.from_arrays(vertices, faces)


def test_two_shells_and_bowtie_are_rejected(box):
    other = box.copy()
    other.apply_translation([5, 0, 0])
    both = trimesh.util.concatenate([box, other])
    with pytest.raises(MeshValidationError, match="separate shells"):
        Polyhedron.from_trimesh(both)
    # two boxes touching at one corner: a bow-tie vertex
    touching = trimesh.creation.box((2.0, 1.0, 0.5))
    touching.apply_translation(np.array([2.0, 1.0, 0.5]))  # shares the corner (1, .5, .25)
    both = trimesh.util.concatenate([box, touching])
    with pytest.raises(MeshValidationError, match="bow-tie"):
        Polyhedron.from_trimesh(both)


def test_size_limit(box):
    with pytest.raises(MeshValidationError, match="limit"):
        Polyhedron.from_trimesh(box, max_faces=10)


def test_input_arrays_are_not_modified(box):
    vertices, faces = _with(box)
    before = vertices.copy(), faces.copy()
    Polyhedron.from_arrays(vertices, faces)
    assert np.array_equal(vertices, before[0]) and np.array_equal(faces, before[1])


@pytest.mark.parametrize('name', bundled.names())
def test_scale_is_rotation_invariant(name):
    # the size every tolerance is relative to: twice the largest vertex distance
    # from the vertex centroid, the same after any rigid motion (the
    # bounding-box diagonal, used before, changed by up to sqrt(3))
    mesh = bundled.load(name)
    vertices = np.array(mesh.vertices)
    poly = Polyhedron.from_arrays(vertices, mesh.faces)
    centred = vertices - vertices.mean(axis=0)
    assert poly.scale == pytest.approx(2 * np.linalg.norm(centred, axis=1).max(), rel=SIZE_RTOL)
    rng = np.random.default_rng(4)
    diagonals = []
    for rotation in Rotation.random(ROTATIONS, random_state=rng).as_matrix():
        moved = vertices @ rotation.T + rng.normal(size=3)
        assert Polyhedron.from_arrays(moved, mesh.faces).scale == pytest.approx(
            poly.scale, rel=SIZE_RTOL)
        diagonals.append(np.linalg.norm(np.ptp(moved, axis=0)))
    assert np.ptp(diagonals) > 1e3 * SIZE_RTOL * poly.scale   # what the old size did


def test_scale_of_a_box_is_its_diagonal(box):
    poly = Polyhedron.from_trimesh(box)
    assert poly.scale == pytest.approx(np.linalg.norm([2.0, 1.0, 0.5]), rel=SIZE_RTOL)


@pytest.mark.parametrize('high', [50, 2 ** 40])   # one int64 key per row; the row-mode fallback
def test_unique_rows_is_numpy_unique_by_rows(high):
    from cage_planner.core.polyhedron import _unique_rows
    rows = np.random.default_rng(1).integers(0, 50, size=(2000, 3)) * (high // 50)
    got = _unique_rows(rows, return_index=True, return_inverse=True, return_counts=True)
    want = np.unique(rows, axis=0, return_index=True, return_inverse=True, return_counts=True)
    for a, b in zip(got[1:], want[1:]):
        assert np.array_equal(np.ravel(a), np.ravel(b))


@pytest.mark.parametrize('subdivisions', [0, 3])
def test_triangle_edges_are_numpys_unique_rows(subdivisions):
    # _triangle_edges keys its edges as one int64 each (_unique_rows): the edge
    # table, face edges and edge faces of np.unique by rows, in the same order,
    # on an icosphere and on one whose vertices were renumbered at random
    from cage_planner.core.polyhedron import _triangle_edges
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    rng = np.random.default_rng(subdivisions)
    for faces in (np.asarray(mesh.faces, dtype=np.int64),
                  rng.permutation(len(mesh.vertices))[mesh.faces]):
        sorted_edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        edges, inverse = np.unique(sorted_edges, axis=0, return_inverse=True)
        inverse = inverse.ravel()
        want = (edges, inverse.reshape(-1, 3),
                (np.argsort(inverse, kind='stable') // 3).reshape(-1, 2))
        for got, expected in zip(_triangle_edges(faces), want):
            assert got.dtype == expected.dtype and np.array_equal(got, expected)
