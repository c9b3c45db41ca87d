"""
The numpy closest point (core/closest_point.py) gives trimesh's answers.

Per (triangle, point) pair it must be bit for bit
``trimesh.triangles.closest_point`` (the call squeeze used before, so the
request's surface point and every answer stay the same), on random
triangles and points, points exactly at corners and on edges, and
degenerate triangles; as a mesh query it must agree with
``trimesh.proximity.closest_point`` on the point and the distance, and pick
the lowest face index among ties. The indexed query (``TriangleIndex``,
what squeeze asks) must give the full query's answer bit for bit.
"""

from cage_planner.core import closest_point as closest_point_module
from cage_planner.core.closest_point import closest_point, closest_points, TriangleIndex
from cage_planner.objects import bundled
import numpy as np
import pytest
import trimesh


def _bits(array):
    return np.ascontiguousarray(array, dtype=np.float64).view(np.int64)


def _random_pairs(rng, n):
    triangles = rng.normal(size=(n, 3, 3)) * rng.uniform(1e-3, 10.0, size=(n, 1, 1))
    points = rng.normal(size=(n, 3)) * 3.0
    # points exactly at a corner, on an edge (midpoint and an odd fraction), in the face
    kind = rng.integers(0, 5, size=n)
    corner = triangles[np.arange(n), rng.integers(0, 3, size=n)]
    t = rng.uniform(size=(n, 1))
    edge = triangles[:, 0] + t * (triangles[:, 1] - triangles[:, 0])
    mid = 0.5 * (triangles[:, 1] + triangles[:, 2])
    w = rng.dirichlet([1.0, 1.0, 1.0], size=n)
    inside = np.einsum('ij,ijk->ik', w, triangles)
    for k, chosen in enumerate((corner, edge, mid, inside), start=1):
        points[kind == k] = chosen[kind == k]
    return triangles, points


@pytest.mark.parametrize('seed', range(4))
def test_bit_identical_to_trimesh_on_random_pairs(seed):
    rng = np.random.default_rng(seed)
    triangles, points = _random_pairs(rng, 5000)
    expected = trimesh.triangles.closest_point(triangles, points)
    assert np.array_equal(_bits(closest_points(triangles, points)), _bits(expected))


def test_bit_identical_on_degenerate_triangles():
    rng = np.random.default_rng(11)
    triangles, points = _random_pairs(rng, 600)
    triangles[:200, 1] = triangles[:200, 0]            # A = B: the segment AC
    triangles[200:300, 2] = triangles[200:300, 0]      # A = C
    triangles[300:400, 2] = triangles[300:400, 1]      # B = C
    triangles[400:450] = triangles[400:450, :1]        # a point
    line = rng.uniform(size=(150, 1, 1))               # three collinear corners
    triangles[450:] = triangles[450:, :1] + np.concatenate(
        [0.0 * line, line, 2.0 * line], axis=1) * rng.normal(size=(150, 1, 3))
    with np.errstate(invalid='ignore', divide='ignore'):
        expected = trimesh.triangles.closest_point(triangles, points)
        got = closest_points(triangles, points)
    assert np.array_equal(_bits(got), _bits(expected))   # NaN payloads included


def test_hand_case_unit_triangle():
    tri = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    cases = {  # query -> closest point (each Voronoi region of the triangle once)
        (0.25, 0.25, 2.0): (0.25, 0.25, 0.0),     # face
        (-1.0, -1.0, 0.5): (0.0, 0.0, 0.0),       # vertex A
        (3.0, -1.0, 0.0): (1.0, 0.0, 0.0),        # vertex B
        (-1.0, 3.0, 0.0): (0.0, 1.0, 0.0),        # vertex C
        (0.5, -2.0, 0.0): (0.5, 0.0, 0.0),        # edge AB
        (-2.0, 0.5, 1.0): (0.0, 0.5, 0.0),        # edge AC
        (1.0, 1.0, 0.0): (0.5, 0.5, 0.0),         # edge BC
        (0.0, 0.0, 0.0): (0.0, 0.0, 0.0),         # exactly at a corner
    }
    points = np.array(list(cases))
    got = closest_points(np.repeat(tri[None], len(points), axis=0), points)
    assert np.allclose(got, np.array(list(cases.values())), rtol=0, atol=1e-15)
    point, distance, face = closest_point(tri[None], (0.25, 0.25, 2.0))
    assert face == 0 and distance == 2.0 and np.array_equal(point, [0.25, 0.25, 0.0])


def test_shape_errors():
    with pytest.raises(ValueError, match='triangles'):
        closest_points(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match='points'):
        closest_points(np.zeros((2, 3, 3)), np.zeros((3, 3)))


def _mesh_queries(mesh, rng):
    """Points near and on a mesh: random, at vertices, on edges, inside faces."""
    v, f = mesh.vertices, mesh.faces
    lo, hi = v.min(axis=0), v.max(axis=0)
    free = rng.uniform(lo - 0.2 * (hi - lo), hi + 0.2 * (hi - lo), size=(40, 3))
    at_vertex = v[rng.choice(len(v), 10, replace=False)]
    faces = f[rng.choice(len(f), 10, replace=False)]
    on_edge = 0.5 * (v[faces[:, 0]] + v[faces[:, 1]])
    inside = v[faces].mean(axis=1)
    return np.vstack([free, at_vertex, on_edge, inside])


@pytest.mark.parametrize('name', ['crossed_grooves', 'ring', 'dimpled_dumbbell'])
def test_mesh_query_agrees_with_trimesh_proximity(name):
    mesh = bundled.load(name)
    rng = np.random.default_rng(len(name))
    triangles = mesh.vertices[mesh.faces]
    for perturbed in (False, True):
        if perturbed:  # a random mesh: the same faces, vertices moved
            moved = mesh.vertices + rng.normal(scale=1e-3, size=mesh.vertices.shape)
            mesh = trimesh.Trimesh(moved, mesh.faces, process=False)
            triangles = mesh.vertices[mesh.faces]
        queries = _mesh_queries(mesh, rng)
        tie = 1e-12
        point, distance, face = closest_point(triangles, queries, tie=tie)
        ref_point, ref_distance, ref_face = trimesh.proximity.closest_point(mesh, queries)
        assert np.allclose(distance, ref_distance, rtol=1e-12, atol=1e-15)
        # trimesh breaks ties by face normals; both faces are nearest, ours the lowest index
        assert np.all(face <= ref_face)
        per_face = np.linalg.norm(closest_points(triangles[ref_face], queries) - queries, axis=1)
        assert np.all(per_face <= distance + tie)
        same = face == ref_face
        assert np.allclose(point[same], ref_point[same], rtol=0, atol=1e-14)
        for i in range(len(queries)):  # the chosen face is the first within the tie
            all_d = np.linalg.norm(
                closest_points(triangles, np.broadcast_to(queries[i], triangles.shape[::2]))
                - queries[i], axis=1)
            assert face[i] == np.flatnonzero(all_d <= all_d.min() + tie)[0]
            assert distance[i] == all_d[face[i]]


def test_at_a_vertex_the_lowest_incident_face_wins():
    mesh = bundled.load('pocket_block')
    triangles = mesh.vertices[mesh.faces]
    for vertex in range(len(mesh.vertices)):
        incident = np.flatnonzero(np.any(mesh.faces == vertex, axis=1))
        point, distance, face = closest_point(triangles, mesh.vertices[vertex], tie=1e-12)
        assert distance == 0.0 and face == incident[0]
        assert np.array_equal(point, mesh.vertices[vertex])


def test_non_finite_distances_are_inf_and_face_zero():
    triangles = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])
    point, distance, face = closest_point(triangles, [1e308, 1e308, 1e308])
    assert distance == np.inf and face == 0


# ------------------------------------------- the indexed query (TriangleIndex)
def _same_answer(got, expected):
    assert got[2] == expected[2]
    assert _bits(got[0]).tolist() == _bits(expected[0]).tolist()
    assert _bits([got[1]]).tolist() == _bits([expected[1]]).tolist()


def _index_queries(rng, triangles):
    """Free points near and far, corners, edge points, face points, at the set's scale."""
    n = len(triangles)
    scale = float(np.ptp(triangles.reshape(-1, 3), axis=0).max())
    centre = triangles.reshape(-1, 3).mean(axis=0)
    picks = rng.integers(0, n, size=6)
    w = rng.dirichlet([1.0, 1.0, 1.0], size=6)
    yield from centre + rng.normal(size=(6, 3)) * scale * 0.6
    yield from centre + rng.normal(size=(3, 3)) * scale * 20.0
    yield from triangles[picks, rng.integers(0, 3, size=6)]
    yield from 0.5 * (triangles[picks, 0] + triangles[picks, 1])
    yield from np.einsum('ij,ijk->ik', w, triangles[picks])


@pytest.mark.parametrize('name', bundled.names())
@pytest.mark.parametrize('few', [24, 0], ids=['python-floats', 'numpy'])
def test_index_gives_the_full_querys_answer_bit_for_bit(name, few, monkeypatch):
    # TriangleIndex.nearest evaluates only the candidates of its box bound,
    # few of them one by one in Python floats: the answer must be the full
    # closest_point's, point and distance bits and face, on the bundled
    # meshes, moved and rescaled, at every tie tolerance squeeze uses
    monkeypatch.setattr(closest_point_module, 'FEW', few)
    mesh = bundled.load(name)
    rng = np.random.default_rng(len(name) + few)
    for scale, jitter in ((1.0, 0.0), (1e-5, 1e-3), (3e4, 1e-4)):
        vertices = (mesh.vertices + rng.normal(scale=jitter, size=mesh.vertices.shape)) * scale
        triangles = vertices[mesh.faces]
        index = TriangleIndex.of(triangles)
        for p in _index_queries(rng, triangles):
            for tie in (0.0, 1e-12 * scale, 1e-9 * scale):
                _same_answer(index.nearest(p, tie), closest_point(triangles, p, tie))


def test_index_skips_most_triangles_and_keeps_slivers():
    # the bound is what saves the work (a few candidates of 672 faces), and
    # a badly shaped triangle is always evaluated, wherever it lies
    mesh = bundled.load('dimpled_dumbbell')
    triangles = mesh.vertices[mesh.faces]
    index = TriangleIndex.of(triangles)
    p = bundled.BUNDLED['dimpled_dumbbell'].demo_grasp[0]
    assert 0 < len(index.candidates(np.asarray(p), 1e-12)) < len(triangles) // 20
    sliver = triangles.copy()
    far = sliver[0, 0] + np.array([1.0, 2.0, 3.0])
    sliver[7] = [far, far + [1.0, 0.0, 0.0], far + [0.5, 1e-9, 0.0]]
    index = TriangleIndex.of(sliver)
    assert index.always.tolist() == [i == 7 for i in range(len(sliver))]
    assert 7 in index.candidates(np.asarray(p), 1e-12)


@pytest.mark.parametrize('seed', range(3))
def test_index_on_random_soups_slivers_and_degenerate_triangles(seed):
    # random triangle soups with slivers, triangles whose first corners
    # coincide (numpy's segment branch) and points on them, at scales
    # from 1e-6 to 1e6: the indexed answer is the full one
    rng = np.random.default_rng(seed)
    for trial in range(150):
        scale = 10.0 ** rng.integers(-6, 7)
        n = int(rng.integers(1, 60))
        triangles = rng.normal(size=(n, 3, 3)) * scale
        thin = rng.uniform(size=n) < 0.2
        t = rng.uniform(size=(n, 1))
        along = triangles[thin, 1] - triangles[thin, 0]
        triangles[thin, 2] = (triangles[thin, 0] + t[thin] * along
                              + 1e-10 * scale * rng.normal(size=(int(thin.sum()), 3)))
        collapsed = rng.uniform(size=n) < 0.05
        triangles[collapsed, 1] = triangles[collapsed, 0]
        index = TriangleIndex.of(triangles)
        for p in _index_queries(rng, triangles):
            tie = (0.0, 1e-12 * scale)[trial % 2]
            _same_answer(index.nearest(p, tie), closest_point(triangles, p, tie))


def test_python_float_closed_form_is_numpys_per_triangle():
    # _closest_one repeats closest_points' operations in its order: the same
    # bits on every region (corner, edge, face) and the special values
    rng = np.random.default_rng(17)
    triangles, points = _random_pairs(rng, 4000)
    expected = closest_points(triangles, points)
    for tri, p, want in zip(triangles.tolist(), points.tolist(), expected):
        got = closest_point_module._closest_one(tri, *p)
        assert _bits(got).tolist() == _bits(want).tolist()
