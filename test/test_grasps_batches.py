"""
The enumeration's vectorised batches give the per-item answers (issue 10).

``find_immobilizing_grasps`` classifies its minima in batches
(``classification.false_immobilizing_nodes``): each answer must be
``classify_node``'s, and the batch must decide every node isolated in
contact space itself (not hand it to ``classify_node``). Its results are
assembled in blocks, their traces' closed forms evaluated together
(``caging_sets.trace_batches``), each result's rows oriented all at once:
the same results as record by record. Float helpers are checked bit for
bit against the scalar code they stand for.
"""

import json

import numpy as np
import pytest
import trimesh

from cage_planner.core import CagePlannerError, CagingGraph, find_immobilizing_grasps, Polyhedron
from cage_planner.core import caging_sets, classification, immobilizing
from cage_planner.core.search import best_first_search
from cage_planner.core.squeeze import SqueezeResult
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


# ------------------------------------------------------------------ assembly
def _searches(graph, count=12):
    """Searches from the first ``count`` minima of the screen: (trace, q0) pairs."""
    keys, _ = immobilizing.screen_minima(graph.poly)
    out = []
    for key in keys.tolist()[:count]:
        d0 = graph.record(key).d
        if not graph.is_escape(d0):
            out.append((best_first_search(graph, key, d0), caging_sets._grasp(graph, key, False)))
    return out


def _no_batch(graph, trace):
    return None


@pytest.mark.parametrize('name', sorted(MESHES))
def test_results_from_batches_are_the_record_by_record_ones(name, monkeypatch):
    # a result read off one batch of the trace's closed forms (rows oriented
    # all at once) is the result assembled record by record, bit for bit
    poly = MESHES[name]()
    graph = CagingGraph(poly)
    searches = _searches(graph)
    assert searches
    batches = caging_sets.trace_batches(graph, [trace for trace, _ in searches])

    def assembled(trace, q0, batch, grasps=None):
        requested = {'p1': q0.p1.tolist(), 'p2': q0.p2.tolist(), 'distance': q0.distance}
        squeezed = SqueezeResult(q0.node, q0.distance, False, [q0.node])
        return caging_sets.assemble_result(graph, squeezed, trace, requested, None, 0.0, (),
                                           batch, grasps)
    shared = {}   # grasps shared by the results, as the enumeration shares them
    fast = [assembled(trace, q0, batch, shared)
            for (trace, q0), batch in zip(searches, batches)]
    assert shared and all(not g.p1.flags.writeable for g in shared.values())
    monkeypatch.setattr(caging_sets, '_trace_batch', _no_batch)
    for (trace, q0), got in zip(searches, fast):
        want = assembled(trace, q0, None)
        assert json.dumps(got.to_dict() | {'seconds': 0}) == \
            json.dumps(want.to_dict() | {'seconds': 0})
        assert [g.node for g in got.escape_path] == [g.node for g in want.escape_path]
        assert got.closed_list_points.tobytes() == want.closed_list_points.tobytes()
        for mine, theirs in zip(got.escape_path, want.escape_path):
            assert mine.p1.tobytes() == theirs.p1.tobytes()
            assert mine.p2.tobytes() == theirs.p2.tobytes()
    if name in ('bumpy', 'dimpled_dumbbell', 'ring'):   # paths with swapped grasps
        assert any(g.feature_ids[0] > g.feature_ids[1] for r in fast for g in r.escape_path)


def test_trace_batches_are_each_traces_own(monkeypatch):
    poly = MESHES['bumpy']()
    graph = CagingGraph(poly)
    traces = [trace for trace, _ in _searches(graph, 20)]
    sizes = sorted(len(t.nodes) for t in traces)
    monkeypatch.setattr(caging_sets, 'POINTS_BLOCK', sizes[len(sizes) // 2])  # groups, and skips
    for got, trace in zip(caging_sets.trace_batches(graph, traces), traces):
        want = caging_sets._trace_batch(graph, trace)
        if want is None:
            assert got is None and len(trace.nodes) > caging_sets.POINTS_BLOCK
            continue
        for field in ('valid', 'node_type', 'd', 'p1', 'p2'):
            assert getattr(got, field).tobytes() == getattr(want, field).tobytes()
    assert caging_sets.trace_batches(graph, []) == []


def test_chained_swaps_are_grasp_near_one_after_another():
    # random paths, many of them crossing (finger 2 nearer the finger 1 before)
    rng = np.random.default_rng(4)
    poly = MESHES['ring']()
    graph = CagingGraph(poly)
    q0 = caging_sets._grasp(graph, int(_nodes(graph, 0)[0]), False)
    for _ in range(200):
        points = q0.p1 + rng.normal(size=(12, 2, 3)) * rng.uniform(1e-3, 1.0)
        tied = rng.random(12) < 0.3
        points[tied, 1] = points[tied, 0]   # ties: both sums equal
        got = caging_sets._chained_swaps(points, q0)
        reference, want = q0, []
        for a, b in points:
            direct = caging_sets._norm(a - reference.p1) + caging_sets._norm(b - reference.p2)
            crossed = caging_sets._norm(b - reference.p1) + caging_sets._norm(a - reference.p2)
            want.append(bool(crossed < direct))
            reference = caging_sets.Grasp(*((b, a) if want[-1] else (a, b)), 0.0, (0, 0),
                                          ('', ''), '', 0)
        assert got == want


def test_row_norms_are_numpys():
    rng = np.random.default_rng(2)
    rows = rng.normal(size=(5000, 3)) * rng.uniform(1e-3, 1e3, (5000, 1))
    got = caging_sets._row_norms(rows)
    assert got.tobytes() == np.array([np.linalg.norm(r) for r in rows]).tobytes()
    assert got.tobytes() == np.linalg.norm(rows, axis=1).tobytes()
    assert got.tobytes() == np.array([caging_sets._norm(r) for r in rows]).tobytes()


@pytest.mark.parametrize('block', [1, 3])
def test_assembled_in_blocks_as_one_by_one(block, monkeypatch):
    poly = MESHES['bumpy']()
    want = find_immobilizing_grasps(poly, min_depth=0.0)
    monkeypatch.setattr(immobilizing, 'ASSEMBLE_BLOCK', block)
    got = find_immobilizing_grasps(poly, min_depth=0.0)
    assert len(got) == len(want) > 3
    assert got.stats | {'seconds': 0} == want.stats | {'seconds': 0}
    for mine, theirs in zip(got, want):
        assert json.dumps(mine.result.to_dict() | {'seconds': 0}) == \
            json.dumps(theirs.result.to_dict() | {'seconds': 0})
