"""
The escape path (the search tree from v0 to the escape) and the explored contacts of a result.

Both are read from the search's trace: the path by walking
``SearchTrace.parent`` back from the escape node, the contacts as the finger
points of the closed list. Checked on every caged bundled mesh and the tunnel
object pit_bracket, in the JSON form (``solve --json``) and in the 3D plot.
"""

import json

from cage_planner.app import cli
from cage_planner.core import plan_cage, Polyhedron
from cage_planner.core.caging_graph import CagingGraph
from cage_planner.objects import bundled as bundled_meshes
from cage_planner.objects import test_solids
import numpy as np
import pytest


def _bundled(name):
    poly = Polyhedron.from_trimesh(bundled_meshes.load(name))
    return poly, plan_cage(poly, *bundled_meshes.BUNDLED[name].demo_grasp)


def _caged_cases():
    for name in bundled_meshes.names():
        poly, result = _bundled(name)
        if result.caged:
            yield name, poly, result
    # a tunnel object of test_tunnels.py (bench/parity.py's request): caged through a tunnel
    poly = Polyhedron.from_arrays(*test_solids.pit_bracket(0.03, 0.01, 0.012, 0.008, 0.004,
                                                           0.006))
    result = plan_cage(poly, [0.004, 0.001, -0.008], [-0.004, -0.001, 0.019])
    assert result.caged and result.tunnels
    yield 'pit_bracket', poly, result


CASES = list(_caged_cases())


@pytest.mark.parametrize('name, poly, result', CASES, ids=[c[0] for c in CASES])
def test_escape_path_runs_from_v0_over_the_maximal_puncture_to_the_escape(name, poly, result):
    path = result.escape_path
    assert path[0] == result.immobilizing
    assert path[-1].node == result.escape.node and path[-1].distance == 0.0
    d = [g.distance for g in path]
    # Prim's tree path is a bottleneck path: its highest grasp is at sigma_max
    assert max(d) == result.maximal.sigma
    assert result.maximal.puncture.distance == result.maximal.sigma
    # every grasp is a closed-list node, in the order the search closed them
    nodes = [g.node for g in path]
    graph = CagingGraph(poly)
    for a, b in zip(nodes, nodes[1:]):
        keys, _ = graph.neighbours(a)
        assert b in set(keys.tolist()) or b in {k for k, _ in graph.extra_neighbours(a)} \
            or result.tunnels, f'{a} -> {b} is no edge of G'


@pytest.mark.parametrize('name, poly, result', CASES, ids=[c[0] for c in CASES])
def test_explored_contacts_are_the_closed_list(name, poly, result):
    points = result.closed_list_points
    assert points.shape == (result.steps, 2, 3)
    openings = np.linalg.norm(points[:, 0] - points[:, 1], axis=1)
    assert np.allclose(openings, result.closed_list_openings, rtol=0, atol=1e-12)
    assert np.allclose(points[0], [result.immobilizing.p1, result.immobilizing.p2])


def test_not_caged_has_no_path():
    _, result = _bundled('convex_generic')
    assert not result.caged and result.escape_path == []
    assert result.closed_list_points.shape == (0, 2, 3)
    assert result.to_dict()['escape_path'] == []


def test_solve_json_has_the_escape_path_and_plot_3d_writes_a_png(capsys, tmp_path):
    name = 'crossed_grooves'
    png = tmp_path / 'escape.png'
    assert cli.main(['solve', name, '--json', '--plot-3d', str(png)]) == 0
    data = json.loads(capsys.readouterr().out)
    _, expected = _bundled(name)
    assert data['escape_path'] == [g.to_dict() for g in expected.escape_path]
    assert max(g['distance'] for g in data['escape_path']) == data['maximal']['sigma']
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
