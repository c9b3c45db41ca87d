"""
The result assembly (caging_sets): sets, kinds, orientation, JSON form.

Two kinds of input. Hand-derived searches on ``RecordGraphStub`` (a path
graph of grasps whose openings are chosen, support/graph_stub.py), where
every set, kind and grasp is read off by hand from the analysis rules
(analysis module doc; EPS = 2**-10 makes ties at exactly eps exact). And the
bundled meshes, with their hand-derived cages (test_planner's module doc:
crossed grooves sigma_0 = 0.022 m, sigma_max = 0.030 m) and the C bracket of
test_tunnels (a false immobilizing grasp whose tunnel lets the fingers meet).

Every test computes its own results (no module fixtures), so that a mutation
run associates each test with the functions it calls.
"""

import json
import time

from cage_planner.core import (CagingGraph, count_nodes, plan_cage, plan_cage_at_node,
                               Polyhedron, SearchLimitError)
from cage_planner.core.analysis import analyse_closed_list
from cage_planner.core.caging_sets import assemble_result
from cage_planner.core.search import best_first_search
from cage_planner.core.squeeze import SqueezeResult
from cage_planner.objects import bundled
from cage_planner.objects.test_solids import c_bracket
import numpy as np
import pytest
from support.graph_stub import RecordGraphStub

EPS = 2.0 ** -10
GRASP_KEYS = ['p1', 'p2', 'distance', 'features', 'contact_type']
RESULT_KEYS = ['caged', 'requested', 'immobilizing', 'initial', 'intermediate', 'maximal',
               'escape', 'request_in', 'steps', 'nodes_evaluated', 'pairs_evaluated',
               'nodes_total', 'seconds', 'closed_list_openings', 'puncture_steps',
               'immobilizing_steps', 'tunnels', 'escape_path']  # README, "Output format"
# (less the CLI's own keys: depth, min_depth, shallow, body, object)


def chain(d):
    return {i: {j for j in (i - 1, i + 1) if 0 <= j < len(d)} for i in range(len(d))}


def assemble_on_chain(d, requested_distance=0.0):
    """Search a path graph of grasps from node 0 and assemble the result."""
    graph = RecordGraphStub(chain(d), d, eps=EPS)
    trace = best_first_search(graph, 0, d[0])
    assert trace.nodes.tolist() == list(range(len(d)))  # a path is popped in order
    requested = {'p1': [0.0, 0.0, 0.0], 'p2': [0.0, 0.0, 0.0], 'distance': requested_distance}
    return assemble_result(graph, SqueezeResult(0, d[0], False, [0]), trace, requested,
                           None, 0.5)


def grooves():
    poly = Polyhedron.from_trimesh(bundled.load('crossed_grooves'))
    return poly, bundled.BUNDLED['crossed_grooves'].demo_grasp


def grasp_dict(grasp):
    return {'p1': grasp.p1.tolist(), 'p2': grasp.p2.tolist(), 'distance': grasp.distance,
            'features': list(grasp.features), 'contact_type': grasp.contact_type}


# ------------------------------------------------------ hand-derived searches
def test_three_punctures_give_initial_intermediate_and_maximal_sets():
    # 1 2 1.5 3 2.5 4 0: running-maximum records 2, 3, 4 each followed by a
    # drop, so punctures at positions 1, 3, 5; minima v0 (pos 0), 1.5 (pos 2,
    # neighbours 2 and 3), 2.5 (pos 4, neighbours 3 and 4).
    r = assemble_on_chain([1.0, 2.0, 1.5, 3.0, 2.5, 4.0, 0.0])
    sets = [r.initial, *r.intermediate, r.maximal]
    assert [s.kind for s in sets] == ['initial', 'intermediate', 'maximal']
    assert [s.sigma for s in sets] == [2.0, 3.0, 4.0]
    assert [s.puncture.node for s in sets] == [1, 3, 5]
    assert all(s.sigma_0 == 1.0 for s in sets)
    # each set holds the minima popped before its puncture, v0 first
    assert [[g.node for g in s.immobilizing] for s in sets] == [[0], [0, 2], [0, 2, 4]]
    assert r.caged and r.immobilizing.node == 0 and r.escape.node == 6
    assert (r.steps, r.puncture_steps, r.minima_steps) == (7, [1, 3, 5], [0, 2, 4])
    assert r.request_in == 'initial'  # requested distance 0 < 2


def test_two_punctures_give_an_initial_and_a_maximal_set():
    # 1 2 1.5 3 0: punctures at 2 (pos 1) and 3 (pos 3); no intermediate set
    r = assemble_on_chain([1.0, 2.0, 1.5, 3.0, 0.0])
    assert (r.initial.kind, r.maximal.kind, r.intermediate) == ('initial', 'maximal', [])
    assert (r.initial.sigma, r.maximal.sigma) == (2.0, 3.0)


def test_one_puncture_bounds_both_the_initial_and_the_maximal_set():
    r = assemble_on_chain([1.0, 2.0, 0.0])
    assert r.initial is r.maximal and r.initial.kind == 'initial' and r.intermediate == []


def test_a_puncture_within_eps_of_v0_bounds_no_set():
    # 1 1 0.5 3 0: v0's plateau (1, 1) has a way down (0.5) and a descent at
    # level 1 = sigma_0: an empty set, dropped; the puncture at 3 bounds the
    # only set. 0.5 (neighbours 1 and 3) is the immobilizing grasp it holds.
    level = assemble_on_chain([1.0, 1.0, 0.5, 3.0, 0.0])
    assert [s.sigma for s in [level.initial, *level.intermediate, level.maximal]] == [3.0, 3.0]
    assert [g.node for g in level.initial.immobilizing] == [0, 2]
    # the same at exactly sigma_0 + EPS (one opening, within the tolerance)
    tie = assemble_on_chain([1.0, 1.0 + EPS, 0.5, 3.0, 0.0])
    assert (tie.initial.sigma, tie.intermediate) == (3.0, [])
    # 2EPS above sigma_0 is a set of its own
    wider = assemble_on_chain([1.0, 1.0 + 2 * EPS, 0.5, 3.0, 0.0])
    assert (wider.initial.sigma, wider.maximal.sigma) == (1.0 + 2 * EPS, 3.0)


def test_v0_that_slides_to_the_escape_on_a_plateau_is_not_caged():
    # 1 1 0: the only puncture is at v0's own opening: no set
    r = assemble_on_chain([1.0, 1.0, 0.0])
    assert not r.caged
    assert (r.immobilizing, r.initial, r.maximal, r.intermediate) == (None, None, None, [])
    assert r.escape.node == 2 and r.request_in is None


def test_request_in_names_the_tightest_set_below_whose_sigma_it_lies():
    # sets [1, 2), [1, 3), [1, 4): sigma itself is outside (exclusive bound)
    d = [1.0, 2.0, 1.5, 3.0, 2.5, 4.0, 0.0]
    assert [assemble_on_chain(d, x).request_in for x in (1.5, 2.0, 3.0 - EPS, 3.0, 4.0)] == [
        'initial', 'intermediate', 'intermediate', 'maximal', None]


def test_grasps_are_oriented_with_finger_1_nearest_v0s_finger_1():
    # odd nodes store their fingers in the reverse order (graph_stub): the
    # punctures at nodes 1, 3, 5 and the minima 2, 4 all come out with
    # finger 1 above (+z) like v0's, their features swapped for odd nodes
    r = assemble_on_chain([1.0, 2.0, 1.5, 3.0, 2.5, 4.0, 0.0])
    centre = RecordGraphStub.CENTRE
    for s in [r.initial, *r.intermediate, r.maximal]:
        for g in [s.puncture, *s.immobilizing]:
            assert g.p1.tolist() == (centre + [0, 0, g.distance / 2]).tolist()
            assert g.p2.tolist() == (centre - [0, 0, g.distance / 2]).tolist()
            x, y = 2 * g.node, 2 * g.node + 1
            assert g.feature_ids == ((y, x) if g.node % 2 else (x, y))
            assert g.features == tuple(f'vertex {f}' for f in g.feature_ids)
            assert g.contact_type == 'vertex-vertex'
    # the escape (d = 0): both fingers at one point, a tie kept in the node's order
    assert r.escape.feature_ids == (12, 13)


def test_a_search_cut_short_reports_no_escape():
    # the closed list of 1 2 1.5 3 0 up to its puncture (not escaped): the
    # descent into 1.5 shows the puncture at 2, nothing shows the one at 3
    d = [1.0, 2.0, 1.5, 3.0, 0.0]
    graph = RecordGraphStub(chain(d), d, eps=EPS)
    with pytest.raises(SearchLimitError):
        best_first_search(graph, 0, d[0], max_steps=4)
    trace = best_first_search(graph, 0, d[0])
    cut = type(trace)(nodes=trace.nodes[:4], d=trace.d[:4], parent=trace.parent[:4],
                      min_neighbour_d=trace.min_neighbour_d[:4], escaped=False,
                      nodes_evaluated=5, pairs_evaluated=4, seconds=0.0)
    r = assemble_result(graph, SqueezeResult(0, 1.0, False, [0]), cut,
                        {'p1': [0, 0, 0], 'p2': [0, 0, 0], 'distance': 1.0}, None, 0.5)
    assert r.escape is None and r.maximal.sigma == 2.0


# ------------------------------------------------------------ bundled meshes
def test_plan_cage_at_node_searches_from_that_node_as_v0():
    poly, grasp = grooves()
    base = plan_cage(poly, *grasp)
    key = base.immobilizing.node
    graph = CagingGraph(poly)
    record = graph.record(key)
    t0 = time.perf_counter()
    r = plan_cage_at_node(graph, key)
    elapsed = time.perf_counter() - t0
    # the request is the node itself, finger 1 on its feature x; no squeeze
    assert r.requested == {'p1': record.p1.tolist(), 'p2': record.p2.tolist(),
                           'distance': record.d}
    assert r.immobilizing.feature_ids == (record.x, record.y)
    assert r.immobilizing.p1.tolist() == record.p1.tolist()
    assert [g.node for g in r.squeeze_path] == [key]
    # the closed list is the search's from that node, read as the analysis reads it
    trace = best_first_search(CagingGraph(poly), key, record.d)
    analysis = analyse_closed_list(graph, trace)
    assert r.closed_list_openings.tolist() == trace.d.tolist()
    assert (r.steps, r.nodes_evaluated, r.pairs_evaluated) == (
        trace.steps, trace.nodes_evaluated, trace.pairs_evaluated)
    assert r.puncture_steps == [p.position for p in analysis.punctures]
    assert r.minima_steps == analysis.minima_positions.tolist()
    assert r.maximal.sigma == pytest.approx(0.030, abs=1e-12)  # by hand (test_planner)
    assert r.nodes_total is None and r.tunnels == []  # a true minimum: no tunnel
    assert isinstance(r.seconds, float) and 0.0 <= r.seconds <= elapsed


def test_plan_cage_at_node_passes_its_limits_to_the_search():
    poly, grasp = grooves()
    key = plan_cage(poly, *grasp).immobilizing.node
    graph = CagingGraph(poly)
    # max_steps=3 is below the search's pops (its puncture alone is pop 12, test_conversions)
    with pytest.raises(SearchLimitError, match='3 steps'):
        plan_cage_at_node(graph, key, max_steps=3)
    with pytest.raises(SearchLimitError, match='time limit'):
        plan_cage_at_node(graph, key, time_limit=0.0)


def test_plan_cage_at_node_on_a_false_minimum_adds_its_tunnel_by_default():
    # the C bracket's apex grasp (test_tunnels): contact space alone calls it
    # caged, opening 2 (c - hb) = 0.030 m, sigma_max 2c = 0.040 m by hand; a
    # tunnel for each finger (retracted along the grasp line, it reaches the
    # other finger: they meet) says it is not
    poly = Polyhedron.from_arrays(*c_bracket(0.03, 0.02, 0.006, 0.008, 0.005))
    low, high = (int(np.argmin(np.linalg.norm(poly.vertices - p, axis=1)))
                 for p in ([0, 0, -0.015], [0, 0, 0.015]))
    graph = CagingGraph(poly)
    key = graph.key(low, high)
    free = plan_cage_at_node(graph, key)
    assert not free.caged and free.escape.distance == 0.0
    assert sorted(t['moved_finger'] for t in free.tunnels) == [1, 2]
    assert all(t['fingers_meet'] and t['end']['distance'] == 0.0 for t in free.tunnels)
    contact = plan_cage_at_node(CagingGraph(poly), key, tunnels=False)
    assert contact.caged and contact.tunnels == []
    assert contact.immobilizing.distance == pytest.approx(0.030)
    assert contact.maximal.sigma == pytest.approx(0.040)


def test_an_escape_node_is_not_searched():
    poly = Polyhedron.from_trimesh(bundled.load('convex_generic'))
    escape = plan_cage(poly, *bundled.BUNDLED['convex_generic'].demo_grasp).escape
    graph = CagingGraph(poly)
    r = plan_cage_at_node(graph, escape.node)
    assert not r.caged and r.escape.node == escape.node and r.escape.distance == 0.0
    assert (r.steps, r.nodes_evaluated, r.closed_list_openings.tolist()) == (0, 1, [0.0])
    assert [g.node for g in r.squeeze_path] == [escape.node]


def test_a_squeeze_to_an_escape_reports_the_squeeze():
    poly = Polyhedron.from_trimesh(bundled.load('convex_generic'))
    p1, p2 = bundled.BUNDLED['convex_generic'].demo_grasp
    t0 = time.perf_counter()
    r = plan_cage(poly, p1, p2, count_total=True)
    elapsed = time.perf_counter() - t0
    assert not r.caged and r.steps == 0 and r.intermediate == [] and r.request_in is None
    assert r.requested['distance'] == pytest.approx(np.linalg.norm(np.subtract(p1, p2)))
    assert r.squeeze_path[-1].node == r.escape.node and r.escape.distance == 0.0
    assert r.nodes_evaluated == len({g.node for g in r.squeeze_path})
    assert r.pairs_evaluated > 0 and r.nodes_total == count_nodes(poly)['total']
    assert 0.0 <= r.seconds <= elapsed
    assert r.closed_list_openings.tolist() == [0.0]


# ----------------------------------------------------------------- JSON form
def test_json_form_of_a_caged_result_is_the_readme_contract():
    poly, grasp = grooves()
    r = plan_cage(poly, *grasp)
    data = json.loads(json.dumps(r.to_dict()))  # plain JSON types throughout
    assert list(data) == RESULT_KEYS
    assert data['caged'] is True and data['requested'] == r.requested
    assert list(data['immobilizing']) == GRASP_KEYS
    assert data['immobilizing'] == grasp_dict(r.immobilizing)
    assert data['immobilizing']['distance'] == pytest.approx(0.022, abs=1e-12)
    for name in ('initial', 'maximal'):  # one puncture: both hold the one set
        assert data[name] == {
            'sigma': r.maximal.sigma, 'sigma_0': r.immobilizing.distance,
            'puncture': grasp_dict(r.maximal.puncture),
            'immobilizing': [grasp_dict(g) for g in r.maximal.immobilizing]}
    assert data['intermediate'] == [] and data['escape'] == grasp_dict(r.escape)
    assert data['request_in'] == 'initial'
    assert [data[k] for k in ('steps', 'nodes_evaluated', 'pairs_evaluated', 'nodes_total',
                              'seconds')] == [r.steps, r.nodes_evaluated, r.pairs_evaluated,
                                              None, r.seconds]
    assert data['closed_list_openings'] == r.closed_list_openings.tolist()
    assert data['puncture_steps'] == r.puncture_steps
    assert data['immobilizing_steps'] == r.minima_steps
    assert data['tunnels'] == []


def test_json_form_of_intermediate_sets_and_of_no_cage():
    r = assemble_on_chain([1.0, 2.0, 1.5, 3.0, 2.5, 4.0, 0.0])
    data = r.to_dict()
    assert [s['sigma'] for s in data['intermediate']] == [3.0]
    assert [len(s['immobilizing']) for s in data['intermediate']] == [2]
    none = assemble_on_chain([1.0, 1.0, 0.0]).to_dict()
    assert [none[k] for k in ('caged', 'immobilizing', 'initial', 'intermediate', 'maximal')] == [
        False, None, None, [], None]


def test_json_form_of_tunnels():
    poly = Polyhedron.from_arrays(*c_bracket(0.03, 0.02, 0.006, 0.008, 0.005))
    r = plan_cage(poly, [0.0, 0.0, -0.015], [0.0, 0.0, 0.015])
    data = json.loads(json.dumps(r.to_dict()))
    assert data['tunnels'] == r.tunnels
    assert sorted(t['moved_finger'] for t in r.tunnels) == [1, 2]  # test_tunnels
    for tunnel in data['tunnels']:
        assert list(tunnel) == ['start', 'end', 'moved_finger', 'fingers_meet', 'hit']
        assert list(tunnel['start']) == GRASP_KEYS and list(tunnel['end']) == GRASP_KEYS
        # the fingers meet (test_tunnels): the end is an escape, no material hit
        assert tunnel['fingers_meet'] is True and tunnel['hit'] is None
        assert tunnel['end']['distance'] == 0.0
