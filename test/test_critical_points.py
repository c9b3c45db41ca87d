"""Closed forms of the caging-graph nodes, formula by formula.

The reference values come from a tetrahedron with hand-chosen coordinates
(worked out in the comments) and from an independent numerical minimisation
(a least-squares solve of the stationarity conditions).
"""

import numpy as np
import pytest
import trimesh

from cage_planner.core import Polyhedron, count_nodes, evaluate_pairs
from cage_planner.core.critical_points import EE, VE, VF, VV

# A = (0,0,0), B = (1,0,0), C = (0,1,0), D = (0.3, 0.2, 1): a tetrahedron whose
# apex D sits above the interior of the base triangle ABC (z = 0).
TETRA_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.3, 0.2, 1.0]])
TETRA_F = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]])  # outward


@pytest.fixture
def tetra():
    return Polyhedron.from_arrays(TETRA_V, TETRA_F)


def edge_id(poly, a, b):
    index = np.flatnonzero((poly.edges == sorted((a, b))).all(axis=1))[0]
    return poly.n_vertices + int(index)


def face_id(poly, *corners):
    index = np.flatnonzero([set(f) == set(corners) for f in poly.faces.tolist()])[0]
    return poly.n_vertices + poly.n_edges + int(index)


def one(poly, x, y):
    batch = evaluate_pairs(poly, [x], [y])
    return batch.valid[0], batch.node_type[0], batch.d[0], batch.p1[0], batch.p2[0]


def test_vertex_vertex_and_escape(tetra):
    ok, kind, d, p1, p2 = one(tetra, 0, 3)
    assert ok and kind == VV
    assert d == pytest.approx(np.sqrt(0.09 + 0.04 + 1.0))
    ok, kind, d, _, _ = one(tetra, 2, 2)
    assert ok and d == 0.0  # u = u: an escape


def test_vertex_edge_foot(tetra):
    # D onto AB (the x axis): t = 0.3, foot (0.3, 0, 0), d = sqrt(0.2^2 + 1^2)
    ok, kind, d, p1, p2 = one(tetra, 3, edge_id(tetra, 0, 1))
    assert ok and kind == VE
    assert np.allclose(p1, TETRA_V[3]) and np.allclose(p2, [0.3, 0, 0])
    assert d == pytest.approx(np.sqrt(1.04))
    # C onto AB: foot at A (t = 0), not strictly inside: no node
    assert not one(tetra, 2, edge_id(tetra, 0, 1))[0]
    # a vertex of the edge itself: no node
    assert not one(tetra, 0, edge_id(tetra, 0, 1))[0]


def test_vertex_face_foot(tetra):
    # D onto ABC (z = 0): foot (0.3, 0.2, 0) has barycentrics (0.5, 0.3, 0.2) > 0, d = 1
    ok, kind, d, p1, p2 = one(tetra, 3, face_id(tetra, 0, 1, 2))
    assert ok and kind == VF
    assert np.allclose(p2, [0.3, 0.2, 0.0]) and d == pytest.approx(1.0)
    # a vertex of the face: no node
    assert not one(tetra, 0, face_id(tetra, 0, 1, 2))[0]


def test_vertex_face_matches_least_squares(tetra):
    # independent: foot = argmin |u - (a + s (b - a) + t (c - a))|, by lstsq
    for u in range(4):
        for f in tetra.faces:
            if u in f:
                continue
            a, b, c = TETRA_V[f]
            st, *_ = np.linalg.lstsq(np.stack([b - a, c - a], 1), TETRA_V[u] - a, rcond=None)
            inside = st.min() > 1e-9 and st.sum() < 1 - 1e-9
            ok, _, d, _, p2 = one(tetra, u, face_id(tetra, *f))
            assert ok == inside
            if ok:
                assert np.allclose(p2, a + st[0] * (b - a) + st[1] * (c - a))


def test_edge_edge_closest_points(tetra):
    # AB (x axis, y = z = 0) and CD from (0,1,0) to (0.3,0.2,1): solve the 2x2
    # normal equations independently and compare.
    a, u = TETRA_V[0], TETRA_V[1] - TETRA_V[0]
    c, v = TETRA_V[2], TETRA_V[3] - TETRA_V[2]
    M = np.array([[u @ u, -u @ v], [u @ v, -v @ v]])
    s, t = np.linalg.solve(M, [(c - a) @ u, (c - a) @ v])
    ok, kind, d, p1, p2 = one(tetra, edge_id(tetra, 0, 1), edge_id(tetra, 2, 3))
    assert 0 < s < 1 and 0 < t < 1
    assert ok and kind == EE
    assert np.allclose(p1, a + s * u) and np.allclose(p2, c + t * v)
    assert abs((p2 - p1) @ u) < 1e-12 and abs((p2 - p1) @ v) < 1e-12  # perpendicular to both
    # edges sharing a vertex: no node
    assert not one(tetra, edge_id(tetra, 0, 1), edge_id(tetra, 1, 2))[0]


def test_parallel_edges_have_no_edge_edge_node():
    box = Polyhedron.from_trimesh(trimesh.creation.box((1, 1, 1)))
    # two opposite parallel edges of the box (no shared vertex)
    dirs = box.vertices[box.edges[:, 1]] - box.vertices[box.edges[:, 0]]
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    found = 0
    for i in range(box.n_edges):
        for j in range(i + 1, box.n_edges):
            if abs(abs(dirs[i] @ dirs[j]) - 1) < 1e-12 and not set(box.edges[i]) & set(box.edges[j]):
                ok = one(box, box.n_vertices + i, box.n_vertices + j)[0]
                assert not ok
                found += 1
    assert found > 0


def test_edge_face_and_face_face_are_never_nodes(tetra):
    e, f, g = edge_id(tetra, 0, 1), face_id(tetra, 0, 1, 2), face_id(tetra, 1, 2, 3)
    batch = evaluate_pairs(tetra, [e, f], [f, g])
    assert not batch.valid.any()
    assert np.isnan(batch.d).all()


def test_vectorised_equals_one_by_one():
    poly = Polyhedron.from_trimesh(trimesh.creation.icosphere(1))
    rng = np.random.default_rng(0)
    x = rng.integers(0, poly.n_features, 400)
    y = rng.integers(0, poly.n_features, 400)
    x, y = np.minimum(x, y), np.maximum(x, y)
    batch = evaluate_pairs(poly, x, y)
    for k in range(0, 400, 7):
        single = evaluate_pairs(poly, [x[k]], [y[k]])
        assert single.valid[0] == batch.valid[k]
        if single.valid[0]:
            assert single.d[0] == batch.d[k]


def test_count_nodes_matches_enumeration():
    poly = Polyhedron.from_arrays(TETRA_V, TETRA_F)
    ids = np.arange(poly.n_features)
    x, y = np.meshgrid(ids, ids, indexing="ij")
    keep = x <= y
    batch = evaluate_pairs(poly, x[keep], y[keep])
    counts = count_nodes(poly, chunk=7)  # tiny chunks exercise the chunking
    assert counts["total"] == int(batch.valid.sum())
    assert counts["vertex-vertex"] == 4 * 5 // 2  # unordered pairs incl. the 4 escapes
    for name, kind in [("vertex-edge", VE), ("vertex-face", VF), ("edge-edge", EE)]:
        assert counts[name] == int((batch.valid & (batch.node_type == kind)).sum())
