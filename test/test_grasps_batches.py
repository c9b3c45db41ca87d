"""
The enumeration's vectorised batches give the per-item answers (issue 10).

``find_immobilizing_grasps`` classifies its minima in batches
(``classification.false_immobilizing_nodes``): each answer must be
``classify_node``'s, and the batch must decide every node isolated in
contact space itself (not hand it to ``classify_node``). Float helpers are checked bit for bit
against the scalar code they stand for.
"""

import numpy as np
import pytest
import trimesh

from cage_planner.core import CagePlannerError, CagingGraph, Polyhedron
from cage_planner.core import classification, immobilizing
from cage_planner.objects import bundled
from cage_planner.objects.test_solids import c_bracket, pit_bracket


def bumpy(subdivisions=3, seed=3, amplitude=0.02):
    """A scan-like blob (bench/bench_grasps.py): an icosphere with radial noise."""
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    radius = 1 + np.random.default_rng(seed).uniform(-amplitude, amplitude, len(mesh.vertices))
    return Polyhedron.from_arrays(mesh.vertices * radius[:, None], mesh.faces)


MESHES = {
    'bumpy': bumpy,
    'ring': lambda: Polyhedron.from_trimesh(bundled.load('ring')),
    'dimpled_dumbbell': lambda: Polyhedron.from_trimesh(bundled.load('dimpled_dumbbell')),
    'crossed_grooves': lambda: Polyhedron.from_trimesh(bundled.load('crossed_grooves')),
    'pit_bracket': lambda: Polyhedron.from_arrays(*pit_bracket()),
    'c_bracket': lambda: Polyhedron.from_arrays(*c_bracket()),
}


def _nodes(graph, around=60):
    """Screened nodes (the minima's candidates) and the neighbours of some: (k,) keys."""
    keys, _ = immobilizing.screen_minima(graph.poly)
    out = keys.tolist()
    for key in keys.tolist()[:around]:
        out += graph.neighbours(key)[0].tolist()
    return np.array(list(dict.fromkeys(out)), dtype=np.int64)


@pytest.mark.parametrize('name', sorted(MESHES))
def test_false_immobilizing_nodes_are_classify_nodes(name, monkeypatch):
    poly = MESHES[name]()
    graph = CagingGraph(poly)
    keys = _nodes(graph)
    classes = [classification.classify_node(graph, k) for k in keys.tolist()]
    want = [c.false_immobilizing for c in classes]
    isolated = np.array([c.contact == classification.IMMOBILIZING for c in classes])
    plain = classification.classify_node
    asked = []

    def counted(graph, key):
        asked.append(key)
        return plain(graph, key)
    monkeypatch.setattr(classification, 'classify_node', counted)
    got = classification.false_immobilizing_nodes(graph, keys)
    assert got.dtype == bool and got.tolist() == want
    # the batch itself decides every node isolated in U (both M_i' empty: every
    # minimum), false ones included; the others (some M_i' not empty) go plain
    decided = ~np.isin(keys, asked)
    assert isolated.any() and decided[isolated].all()
    assert not decided[~isolated].any()
    assert got[~isolated].sum() == 0


def test_false_immobilizing_nodes_of_none_and_in_blocks():
    poly = MESHES['pit_bracket']()
    graph = CagingGraph(poly)
    keys = _nodes(graph, 20)
    assert classification.false_immobilizing_nodes(graph, []).tolist() == []
    whole = classification.false_immobilizing_nodes(graph, keys)
    parts = np.concatenate([classification.false_immobilizing_nodes(graph, keys[k:k + 7])
                            for k in range(0, len(keys), 7)])
    assert parts.tolist() == whole.tolist()


def test_false_immobilizing_nodes_raise_as_classify_node():
    poly = MESHES['pit_bracket']()
    graph = CagingGraph(poly)
    fine = int(_nodes(graph, 0)[0])
    ends = poly.edges[0]
    not_a_node = graph.key(int(ends[0]), poly.n_vertices)     # a vertex and its own edge
    for bad, error, match in ((graph.key(3, 3), CagePlannerError, 'coincide'),
                              (not_a_node, ValueError, 'not a node of G')):
        with pytest.raises(error, match=match):
            classification.classify_node(graph, bad)
        with pytest.raises(error, match=match):
            classification.false_immobilizing_nodes(graph, [fine, bad])


def _near_feature_points(poly, fids, rng):
    """Points on (and a little off) features ``fids``: (k, 3)."""
    points = []
    for fid in fids.tolist():
        kind, index = poly.kind_of(fid), poly.local_index(fid)
        if kind == 0:
            base = poly.vertices[index]
        elif kind == 1:
            a, b = poly.vertices[poly.edges[index]]
            base = a + rng.uniform(-0.2, 1.2) * (b - a)
        else:
            corners = poly.vertices[poly.corners_of(index)]
            weights = rng.dirichlet(np.ones(len(corners)))
            base = weights @ corners
        points.append(base + rng.normal(size=3) * 10.0 ** rng.integers(-16, -2) * poly.scale)
    return np.array(points)


@pytest.mark.parametrize('name', ['bumpy', 'ring', 'pit_bracket'])
def test_feature_gaps_are_the_scalar_gaps(name):
    poly = MESHES[name]()
    rng = np.random.default_rng(7)
    fids = rng.integers(0, poly.n_features, 600)
    points = _near_feature_points(poly, fids, rng)
    kind = poly.feature_kind(fids)
    index = np.array([poly.local_index(f) for f in fids.tolist()])
    want = np.array([classification._feature_gap(poly, int(k), int(i), p)
                     for k, i, p in zip(kind, index, points)], dtype=float)
    for feature_kind, gaps in ((0, classification._vertex_gaps),
                               (1, classification._edge_gaps),
                               (2, classification._triangle_gaps)):
        rows = np.flatnonzero(kind == feature_kind)
        if feature_kind == 2 and not poly.is_triangulated:
            continue
        assert gaps(poly, index[rows], points[rows]).tobytes() == want[rows].tobytes()
    ok = classification._on_features(poly, fids, points)
    limit = poly.tol.surface * poly.scale
    triangles = poly.is_triangulated | (kind != 2)
    assert ok.tolist() == ((want <= limit) & triangles).tolist()
    assert ok.any() and not ok.all()


def test_row_norm_is_numpys_1d_norm():
    rng = np.random.default_rng(2)
    rows = rng.normal(size=(5000, 3)) * rng.uniform(1e-3, 1e3, (5000, 1))
    from cage_planner.core.critical_points import dot
    got = np.sqrt(dot(rows, rows))
    assert got.tobytes() == np.array([np.linalg.norm(r) for r in rows]).tobytes()
