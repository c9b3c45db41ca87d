"""Caging graph membership (Definition 9) and the search's Prim property."""

import numpy as np
import pytest
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from cage_planner.core import CagingGraph, Polyhedron, best_first_search, count_nodes


def small_meshes():
    yield "tetra", trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.3, 0.2, 1.0]],
                                   [[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]])
    yield "box", trimesh.creation.box((1.0, 0.7, 0.4))
    yield "icosphere", trimesh.creation.icosphere(1)
    rng = np.random.default_rng(3)
    yield "hull", trimesh.convex.convex_hull(rng.normal(size=(12, 3)))


class FullGraph:
    """A small mesh's caging graph with every node listed (keys, openings)."""

    def __init__(self, mesh):
        self.poly = Polyhedron.from_trimesh(mesh)
        self.graph = CagingGraph(self.poly)
        self.keys, self.d = self.graph.all_nodes(chunk=500)
        self.index = {k: i for i, k in enumerate(self.keys.tolist())}


@pytest.fixture(params=list(small_meshes()), ids=lambda p: p[0])
def full(request):
    return FullGraph(request.param[1])


def reference_adjacency(full):
    """Definition 9 read literally: nodes on the boundary of the same P_ij are adjacent.

    Node (x, y) lies on P_ij iff x is in closure(i) and y in closure(j) (or
    swapped, pairs being unordered).
    """
    poly = full.poly
    members = {}  # (i, j) -> nodes on P_ij
    faces_holding = {}  # feature -> faces whose closure holds it
    for i, closure in enumerate(poly.closure([f]).tolist() for f in range(poly.n_faces)):
        for feature in closure:
            faces_holding.setdefault(feature, []).append(i)
    for key in full.keys.tolist():
        x, y = full.graph.features(key)
        for i in faces_holding[x]:
            for j in faces_holding[y]:
                members.setdefault((min(i, j), max(i, j)), set()).add(key)
    adjacent = {key: set() for key in full.keys.tolist()}
    for nodes in members.values():
        for a in nodes:
            adjacent[a] |= nodes - {a}
    return adjacent


def test_all_nodes_counted(full):
    assert len(full.keys) == count_nodes(full.poly)["total"]
    for k, d in zip(full.keys[::7].tolist(), full.d[::7].tolist()):
        assert full.graph.record(k).d == pytest.approx(d)


def test_neighbours_follow_definition_9(full):
    expected = reference_adjacency(full)
    for key in full.keys.tolist():
        keys, d = full.graph.neighbours(key)
        assert set(keys.tolist()) == expected[key]
        assert np.allclose(d, full.d[[full.index[k] for k in keys.tolist()]])


def test_batched_neighbourhoods_equal_single(full):
    batch = full.keys[::3].tolist()[:20]
    together = full.graph.neighbourhoods(batch)
    for key, (keys, d) in zip(batch, together):
        alone_keys, alone_d = full.graph.neighbours(key)
        assert np.array_equal(keys, alone_keys) and np.array_equal(d, alone_d)


@pytest.mark.parametrize('mesh', [m for _, m in small_meshes()]
                         + [trimesh.creation.icosphere(3), trimesh.creation.uv_sphere(count=[8, 16])])
def test_stars_in_one_batch_are_the_single_ones(mesh):
    # CagingGraph._build_stars (the plateau tests' batch) against each feature's
    # own star: Polyhedron.star_closure split by kind, as _star builds it alone
    poly = Polyhedron.from_trimesh(mesh)
    graph = CagingGraph(poly)
    fids = np.random.default_rng(0).permutation(graph.n_features).tolist()
    graph._build_stars(fids + fids[:5])   # repeats are built once
    assert set(graph._stars) == set(fids)
    for fid in fids:
        expected = graph._split(poly.star_closure(fid))
        got = graph._stars[fid]
        assert all(a.dtype == b.dtype and np.array_equal(a, b) for a, b in zip(got, expected))


def test_neighbourhood_is_the_union_of_its_polychora(full):
    # the two ways of gathering candidates (caging_graph module doc) give the
    # same neighbours with the same bits, in the same (sorted) order
    graph = full.graph
    for key in full.keys.tolist():
        ids = graph.polychora(key)
        keys = np.concatenate([np.asarray(k, dtype=np.int64)
                               for k, _ in graph.polychoron_node_lists(ids)])
        d = np.concatenate([np.asarray(v, dtype=float)
                            for _, v in graph.polychoron_node_lists(ids)])
        union, first = np.unique(keys, return_index=True)
        keep = union != key
        nb_keys, nb_d = graph.neighbours(key)
        assert np.array_equal(union[keep], nb_keys)
        assert d[first][keep].tobytes() == nb_d.tobytes()


def bottleneck_to_escape(full, start):
    """Exact minimax opening from start to any escape: binary search on a threshold c
    with connected components of {d <= c} (no heap, no search order)."""
    if not hasattr(full, "edges"):
        rows, cols = [], []
        for key, (keys, _) in zip(full.keys.tolist(), full.graph.neighbourhoods(full.keys.tolist())):
            rows += [full.index[key]] * len(keys)
            cols += [full.index[k] for k in keys.tolist()]
        full.edges = np.array(rows), np.array(cols)
    rows, cols = full.edges
    n, d = len(full.keys), full.d
    escapes = np.flatnonzero(d <= 1e-15)
    s = full.index[start]

    def reaches(c):
        keep = (d[rows] <= c) & (d[cols] <= c)
        g = coo_matrix((np.ones(keep.sum()), (rows[keep], cols[keep])), shape=(n, n))
        _, label = connected_components(g, directed=False)
        return bool((label[escapes] == label[s]).any())

    levels = np.unique(d[d >= d[s]])
    lo, hi = 0, len(levels) - 1  # reaches(levels[-1]) holds: G is connected
    while lo < hi:
        mid = (lo + hi) // 2
        if reaches(levels[mid]):
            hi = mid
        else:
            lo = mid + 1
    return levels[lo]


@pytest.mark.parametrize("lookahead", [1, 16])
def test_search_maximum_is_the_bottleneck(full, lookahead):
    # Prim's order: max d over the closed list equals the minimax value (Section V)
    rng = np.random.default_rng(1)
    starts = rng.choice(np.flatnonzero(full.d > 0), size=4, replace=False)
    for s in starts:
        key, d0 = int(full.keys[s]), float(full.d[s])
        trace = best_first_search(full.graph, key, d0, lookahead=lookahead)
        assert trace.escaped and trace.d[-1] == 0.0
        assert trace.d.max() == pytest.approx(bottleneck_to_escape(full, key))
        assert len(set(trace.nodes.tolist())) == trace.steps
        # pop order of a best-first search: each pop is the lowest open node,
        # so the running maximum is reached again only through a puncture
        assert trace.nodes_evaluated >= trace.steps


def _product_cases():
    from cage_planner.objects import bundled, test_solids
    for name in bundled.names():
        mesh = bundled.load(name)
        for merge in (True, False):  # polygon faces (VF by edge lines) and triangles
            yield f'{name}-{"polygons" if merge else "triangles"}', \
                Polyhedron.from_arrays(mesh.vertices, mesh.faces, merge_coplanar=merge)
    yield 'c_bracket', Polyhedron.from_arrays(*test_solids.c_bracket())
    for name, mesh in small_meshes():
        yield name, Polyhedron.from_trimesh(mesh)


@pytest.mark.parametrize('case', list(_product_cases()), ids=lambda c: c[0])
def test_compiled_products_are_the_numpy_ones(case, monkeypatch):
    # kernels.product_nodes (used where the compiled engine runs) must
    # give the numpy closed forms' nodes bit for bit: keys, openings and
    # their order, batched neighbourhoods, single ones, tunnel edges added,
    # the squeeze's nodes_among, and the same pairs_evaluated
    pytest.importorskip('numba', reason='numba is not installed')
    _, poly = case
    rng = np.random.default_rng(poly.n_faces)
    n = poly.n_features
    pairs = rng.integers(0, n, size=(120, 2))
    keys = [int(min(x, y) * n + max(x, y)) for x, y in pairs]
    keys += [int(x * n + x) for x in range(min(n, 10))]   # the diagonal, escape nodes
    faces = rng.integers(0, poly.n_faces, size=(12, 2))
    answers = {}
    for engine in ('python', 'compiled'):
        monkeypatch.setenv('CAGE_PLANNER_ENGINE', engine)
        graph = CagingGraph(poly)
        among = graph.nodes_among(poly.closure([0]), poly.closure([poly.n_faces - 1]))[0]
        tunnel = (int(among[0]), int(among[-1]))   # an edge outside Definition 9
        graph.add_edge(*tunnel)
        keys[:2] = tunnel
        out = graph.neighbourhoods(keys) + [graph.neighbours(k) for k in keys[:15]]
        out += [graph.nodes_among(poly.closure([i]), poly.closure([j])) for i, j in faces]
        answers[engine] = ([(k.tolist(), d.tobytes()) for k, d in out], graph.pairs_evaluated)
    assert answers['python'] == answers['compiled']


def test_products_run_compiled_only_where_the_engine_does(monkeypatch):
    import sys
    from cage_planner.core import caging_graph
    monkeypatch.setenv('CAGE_PLANNER_ENGINE', 'python')
    assert caging_graph._compiled_products() is None
    monkeypatch.setenv('CAGE_PLANNER_ENGINE', 'auto')
    monkeypatch.delitem(sys.modules, 'cage_planner.core.kernels', raising=False)
    prebuilt = caging_graph.prebuilt.load() is not None   # then no numba import either
    assert (caging_graph._compiled_products() is not None) == prebuilt   # a plain request
    monkeypatch.setattr(caging_graph.prebuilt, 'load', lambda: None)
    assert caging_graph._compiled_products() is None   # numba's JIT: not imported for it
    pytest.importorskip('numba', reason='numba is not installed')
    monkeypatch.setenv('CAGE_PLANNER_ENGINE', 'compiled')
    assert caging_graph._compiled_products().__name__ == 'cage_planner.core.kernels'


def test_records_in_one_batch_are_the_single_ones(full):
    keys = full.keys[::5].tolist()[:60]
    together = full.graph.records(keys)
    assert len(together) == len(keys)
    for key, got in zip(keys, together):
        want = full.graph.record(key)
        assert (got.key, got.x, got.y, got.node_type) == (want.key, want.x, want.y,
                                                          want.node_type)
        assert type(got.key) is int and type(got.d) is float
        assert np.float64(got.d).tobytes() == np.float64(want.d).tobytes()
        assert got.p1.tobytes() == want.p1.tobytes() and got.p2.tobytes() == want.p2.tobytes()
    assert full.graph.records([]) == []


def test_records_raise_for_a_pair_that_is_no_node(full):
    graph, n = full.graph, full.graph.n_features
    faces = full.poly.n_vertices + full.poly.n_edges   # the first face's id
    not_a_node = faces * n + faces + 1   # face-face: never a node
    with pytest.raises(ValueError, match='not a node'):
        graph.record(not_a_node)
    with pytest.raises(ValueError, match='not a node'):
        graph.records([int(full.keys[0]), not_a_node])
