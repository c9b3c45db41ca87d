"""Every graph the search runs on implements the declared protocol (graph_protocol)."""

import importlib.util
from pathlib import Path
import sys

import numpy as np
import pytest

from cage_planner.core import best_first_search, CagingGraph, plan_cage, Polyhedron
from cage_planner.core.graph_protocol import SearchGraph, SqueezeGraph
from cage_planner.objects import bundled
from support.graph_stub import GraphStub

BENCH = Path(__file__).resolve().parents[1] / 'bench' / 'bench_search.py'


@pytest.fixture(scope='module')
def bench_search():
    spec = importlib.util.spec_from_file_location('bench_search', BENCH)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    yield module
    del sys.modules[spec.name]


@pytest.fixture(scope='module')
def grooves():
    name = 'crossed_grooves'
    return Polyhedron.from_trimesh(bundled.load(name)), bundled.BUNDLED[name].demo_grasp


def test_caging_graph_implements_both_protocols(grooves):
    graph = CagingGraph(grooves[0])
    assert isinstance(graph, SearchGraph) and isinstance(graph, SqueezeGraph)


def test_a_graph_missing_a_member_does_not_conform():
    # the check is not vacuous: drop one method and isinstance fails
    class Partial:
        poly = None
        pairs_evaluated = 0

        def is_escape(self, d):
            return d <= 0

        def neighbours(self, key):
            return np.empty(0, dtype=np.int64), np.empty(0)

    assert not isinstance(Partial(), SearchGraph)


def test_the_stub_conforms_and_is_searched_best_first():
    # d:   0 -> 1.0, 1 -> 3.0, 2 -> 2.0, 3 -> 4.0, 4 -> 0.0 (an escape)
    # edges 0-1, 0-2, 2-3, 1-4: pop 0 (open 1, 2), pop 2 (open 3), pop 1
    # (d 3 < 4, open 4), pop the escape 4; sigma_max = 3
    adjacency = {0: {1, 2}, 1: {0, 4}, 2: {0, 3}, 3: {2}, 4: {1}}
    stub = GraphStub(adjacency, d=[1.0, 3.0, 2.0, 4.0, 0.0])
    assert isinstance(stub, SearchGraph) and not isinstance(stub, SqueezeGraph)
    trace = best_first_search(stub, 0, 1.0)
    assert trace.nodes.tolist() == [0, 2, 1, 4]
    assert trace.parent.tolist() == [-1, 0, 0, 2]
    assert trace.min_neighbour_d.tolist() == [2.0, 1.0, 1.0, np.inf]
    assert trace.escaped and trace.d.max() == 3.0
    assert trace.nodes_evaluated == 5 and trace.pairs_evaluated == 3


def test_the_bench_eager_graph_conforms_and_gives_the_same_search(bench_search, grooves):
    poly, grasp = grooves
    result = plan_cage(poly, *grasp)
    eager = bench_search.EagerGraph(poly)
    assert isinstance(eager, SearchGraph)
    start, d0 = result.immobilizing.node, result.immobilizing.distance
    lazy = best_first_search(CagingGraph(poly), start, d0)
    trace = best_first_search(eager, start, d0)
    # the same openings popped in the same order; among equal openings the
    # push order decides which node is popped, and the eager graph pushes a
    # whole neighbourhood in key order where the lazy one goes polychoron by
    # polychoron (on the grooves, three nodes tie at sigma_max = 0.03)
    assert trace.d.tolist() == lazy.d.tolist()
    assert trace.nodes[0] == lazy.nodes[0] and trace.escaped and lazy.escaped
    assert trace.steps == result.steps
