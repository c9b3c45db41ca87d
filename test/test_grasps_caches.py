"""
The enumeration's caches give the answers of no cache (issue 10).

``find_immobilizing_grasps`` remembers neighbourhoods on its graph (and
evaluates the plateau tests' in batches), link loops and feature names are
kept per polyhedron, dedupe groups are found with one numpy test per cage,
and a result's escape path reads its records off the closed list's batch:
each is checked here against the plain computation, bit for bit, counts
included.
"""

import numpy as np
import pytest
import trimesh

from cage_planner.core import CagingGraph, find_immobilizing_grasps, Polyhedron
from cage_planner.core import caging_sets, classification, immobilizing
from cage_planner.core.search import best_first_search


def bumpy(subdivisions=3, seed=3, amplitude=0.02):
    """A scan-like blob (bench/bench_grasps.py): an icosphere with radial noise."""
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    radius = 1 + np.random.default_rng(seed).uniform(-amplitude, amplitude, len(mesh.vertices))
    return Polyhedron.from_arrays(mesh.vertices * radius[:, None], mesh.faces)


def _some_nodes(graph, count=40):
    """Node keys of G: the screened nodes and their neighbours."""
    keys, _ = immobilizing.screen_minima(graph.poly)
    out = list(keys.tolist())
    for key in keys.tolist()[:5]:
        out += graph.neighbours(key)[0].tolist()
    return list(dict.fromkeys(out))[:count]


def _counted(graph, call, *args):
    before = graph.pairs_evaluated
    out = call(*args)
    return out, graph.pairs_evaluated - before


def test_remembered_neighbourhoods_are_the_evaluated_ones():
    poly = bumpy()
    plain, memo = CagingGraph(poly), CagingGraph(poly)
    prefetch = immobilizing._memoise_neighbours(memo)
    nodes = _some_nodes(plain)
    prefetch(nodes[0], lambda: nodes[: len(nodes) // 2])   # half of them in one batch
    assert memo.pairs_evaluated == 0   # a prefetch counts nothing by itself
    for _ in range(2):   # the first time half are evaluated, then all are remembered
        for key in nodes:
            (want, want_d), want_pairs = _counted(plain, plain.neighbours, key)
            (got, got_d), got_pairs = _counted(memo, memo.neighbours, key)
            assert got.tolist() == want.tolist()
            assert got_d.tobytes() == want_d.tobytes()
            assert got_pairs == want_pairs == immobilizing._star_pairs(plain, key)
            assert not got.flags.writeable and not got_d.flags.writeable


def test_a_tunnel_edge_added_later_is_seen():
    poly = bumpy()
    plain, memo = CagingGraph(poly), CagingGraph(poly)
    immobilizing._memoise_neighbours(memo)
    a, b = _some_nodes(plain)[:2]
    memo.neighbours(a)   # remembered before the edge
    for graph in (plain, memo):
        graph.add_edge(a, b)
    want, want_d = plain.neighbours(a)
    got, got_d = memo.neighbours(a)
    assert b in got.tolist()
    assert got.tolist() == want.tolist() and got_d.tobytes() == want_d.tobytes()


def _groups_by_loop(sigmas, eps):
    kept, groups = [], []
    for index, (s0, smax) in enumerate(sigmas):
        for k, (o0, omax) in enumerate(kept):
            if abs(o0 - s0) <= eps and abs(omax - smax) <= eps:
                groups[k].append(index)
                break
        else:
            kept.append((s0, smax))
            groups.append([index])
    return groups


@pytest.mark.parametrize('seed', range(5))
def test_dedupe_groups_are_the_loops(seed):
    rng = np.random.default_rng(seed)
    base = rng.uniform(0, 1, (30, 2))
    # copies within eps, just outside it, and chains of near ties
    sigmas = [tuple(base[rng.integers(30)] + rng.choice([0.0, 0.5e-3, 1e-3, 2e-3], 2))
              for _ in range(300)]
    sigmas += [(float('nan'), 0.5), (0.5, float('inf')), (0.5, float('inf'))]
    assert immobilizing._groups(sigmas, 1e-3) == _groups_by_loop(sigmas, 1e-3)
    assert immobilizing._groups([], 1e-3) == []


def test_link_loops_are_built_once_per_feature():
    poly = bumpy()
    fresh = bumpy()   # the same mesh, nothing cached
    graph = CagingGraph(poly)
    for key in _some_nodes(graph, 60):
        record = graph.record(key)
        for fid, point in ((record.x, record.p1), (record.y, record.p2)):
            first = classification.local_link(poly, fid, point)
            again = classification.local_link(poly, fid, point)
            assert again.directions is first.directions
            kind = poly.kind_of(fid)
            build = (classification._vertex_link, classification._edge_link,
                     classification._face_link)[kind]
            directions, faces = build(fresh, poly.local_index(fid))
            assert first.directions.tobytes() == directions.tobytes()
            assert first.faces.tolist() == faces.tolist()
            assert not first.directions.flags.writeable
        assert classification.classify_node(graph, key) == \
            classification.classify_node(CagingGraph(fresh), key)


def test_escape_path_from_the_closed_list_batch():
    poly = bumpy()
    graph = CagingGraph(poly)
    ranked = find_immobilizing_grasps(poly, min_depth=0.0)
    assert ranked
    for cage in ranked[:5]:
        key = cage.grasp.node
        trace = best_first_search(graph, key, graph.record(key).d)
        q0 = caging_sets._grasp(graph, key, False)
        batch = caging_sets._trace_batch(graph, trace)
        with_batch = caging_sets._escape_path(graph, trace, q0, batch)
        without = caging_sets._escape_path(graph, trace, q0)
        assert [g.to_dict() for g in with_batch] == [g.to_dict() for g in without]
        assert [g.node for g in with_batch] == [g.node for g in without]
        assert caging_sets._closed_list_points(graph, trace, q0, batch).tobytes() == \
            caging_sets._closed_list_points(graph, trace, q0).tobytes()


@pytest.mark.parametrize('name', ['dimpled_dumbbell', 'crossed_grooves', 'pocket_block'])
def test_closed_list_points_block_by_block_are_the_whole_batchs(name, monkeypatch):
    # a long closed list (over POINTS_BLOCK nodes) is turned into points in blocks,
    # and its escape path from its own records: the same bytes as one batch
    from cage_planner.core import plan_cage
    from cage_planner.objects import bundled
    poly = Polyhedron.from_trimesh(bundled.load(name))
    p1, p2 = (np.asarray(p) for p in bundled.BUNDLED[name].demo_grasp)
    whole = plan_cage(poly, p1, p2)
    assert whole.steps > 4
    monkeypatch.setattr(caging_sets, 'POINTS_BLOCK', 2)
    blocks = plan_cage(poly, p1, p2)
    assert blocks.closed_list_points.tobytes() == whole.closed_list_points.tobytes()
    assert [g.to_dict() for g in blocks.escape_path] == [g.to_dict() for g in whole.escape_path]
    assert blocks.to_dict() | {'seconds': 0} == whole.to_dict() | {'seconds': 0}


def test_norm_is_numpys():
    rng = np.random.default_rng(1)
    for v in rng.normal(size=(2000, 3)) * rng.uniform(1e-3, 1e3, (2000, 1)):
        assert caging_sets._norm(v) == np.linalg.norm(v)
    v32 = np.array([0.1, 0.2, 0.3], dtype=np.float32)
    assert caging_sets._norm(v32) == np.linalg.norm(v32)


def test_remembered_records_are_the_evaluated_ones():
    poly = bumpy()
    plain, memo = CagingGraph(poly), CagingGraph(poly)
    remember = immobilizing._memoise_records(memo)
    nodes = _some_nodes(plain)
    remember(nodes[::2])   # half of them in one batch, the others one by one
    for key in nodes + nodes[:3]:
        want, got = plain.record(key), memo.record(key)
        assert got is memo.record(key)   # remembered
        assert (got.key, got.x, got.y, got.node_type, got.d) == \
            (want.key, want.x, want.y, want.node_type, want.d)
        assert got.p1.tobytes() == want.p1.tobytes() and got.p2.tobytes() == want.p2.tobytes()
        assert not got.p1.flags.writeable and not got.p2.flags.writeable
