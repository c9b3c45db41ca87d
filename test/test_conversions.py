"""Message <-> core conversions, on plain message objects (no rclpy.init)."""

import subprocess
import sys
from types import SimpleNamespace

from cage_planner.core import plan_cage, Polyhedron
from cage_planner.core.planner import CagingResult, CagingSet, Grasp
from cage_planner.objects import bundled as bundled_meshes
from cage_planner.objects.test_solids import c_bracket, pit_bracket
from cage_planner.ros import conversions
from cage_planner_interfaces.msg import CagingResult as CagingResultMsg
from cage_planner_interfaces.msg import CagingSet as CagingSetMsg
from cage_planner_interfaces.msg import FingerPair, ObjectMesh
from geometry_msgs.msg import Point
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from shape_msgs.msg import Mesh, MeshTriangle
from std_msgs.msg import Header


def _solve(name, count_total=False):
    poly = Polyhedron.from_trimesh(bundled_meshes.load(name))
    p1, p2 = bundled_meshes.BUNDLED[name].demo_grasp
    return poly, plan_cage(poly, p1, p2, count_total=count_total)


def _xyz(point):
    return [point.x, point.y, point.z]


def _header():
    header = Header(frame_id='table')
    header.stamp.sec, header.stamp.nanosec = 12, 345
    return header


@pytest.fixture(scope='module')
def grooves():
    return _solve('crossed_grooves', count_total=True)


@pytest.fixture(scope='module')
def convex():
    return _solve('convex_generic')


@pytest.fixture(scope='module')
def pit():
    """Solve the pit bracket of test_tunnels: a tunnel that hits the plate; request above it."""
    poly = Polyhedron.from_arrays(*pit_bracket(0.03, 0.01, 0.012, 0.008, 0.004, 0.006))
    return poly, plan_cage(poly, [0.004, 0.001, -0.008], [-0.004, -0.001, 0.019])


@pytest.fixture(scope='module')
def bump():
    """Solve the C bracket of test_tunnels: two tunnels where the fingers meet; not caged."""
    poly = Polyhedron.from_arrays(*c_bracket(0.03, 0.02, 0.006, 0.008, 0.005))
    return poly, plan_cage(poly, [0.0, 0.0, -0.015], [0.0, 0.0, 0.015])


def test_conversions_do_not_import_rclpy():
    code = ('import sys, cage_planner.ros.conversions, cage_planner.ros.markers, '
            'cage_planner.ros.parameters, cage_planner.app.compute_pool; '
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy'))")
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == '[]'


# ------------------------------------------------------------------ meshes
def test_mesh_round_trip():
    mesh = bundled_meshes.load('crossed_grooves')
    msg = conversions.arrays_to_mesh_msg(mesh.vertices, mesh.faces, _header(), 'grooves')
    assert msg.id == 'grooves' and msg.header.frame_id == 'table'
    vertices, faces = conversions.mesh_msg_to_arrays(msg)
    assert vertices.dtype == np.float64 and vertices.shape == mesh.vertices.shape
    assert faces.dtype == np.int64 and faces.shape == mesh.faces.shape
    np.testing.assert_array_equal(vertices, mesh.vertices)
    np.testing.assert_array_equal(faces, mesh.faces)
    # a bare shape_msgs/Mesh converts the same way
    bare_vertices, bare_faces = conversions.mesh_msg_to_arrays(msg.mesh)
    np.testing.assert_array_equal(bare_vertices, vertices)
    np.testing.assert_array_equal(bare_faces, faces)


def test_mesh_message_without_header_or_id_has_the_defaults():
    # a single triangle: no id (''), a default header (no frame, stamp 0)
    msg = conversions.arrays_to_mesh_msg([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    assert msg.id == '' and msg.header == Header()
    assert [_xyz(p) for p in msg.mesh.vertices] == [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0],
                                                    [0.0, 1.0, 0.0]]
    assert [list(t.vertex_indices) for t in msg.mesh.triangles] == [[0, 1, 2]]


def test_mesh_from_hand_built_message():
    mesh = Mesh(vertices=[Point(x=0.0), Point(x=1.0), Point(y=1.0), Point(z=1.0)],
                triangles=[MeshTriangle(vertex_indices=idx)
                           for idx in ([0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3])])
    vertices, faces = conversions.mesh_msg_to_arrays(ObjectMesh(id='tetra', mesh=mesh))
    assert vertices.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]
    assert faces.tolist() == [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]
    Polyhedron.from_arrays(vertices, faces)  # a valid closed mesh


def test_empty_mesh_gives_empty_arrays_of_the_right_shape():
    vertices, faces = conversions.mesh_msg_to_arrays(ObjectMesh())
    assert vertices.shape == (0, 3) and faces.shape == (0, 3)


def test_point_conversions():
    p = conversions.array_to_point(np.array([1.0, -2.5, 3e-5]))
    assert isinstance(p, Point) and _xyz(p) == [1.0, -2.5, 3e-5]
    np.testing.assert_array_equal(conversions.point_to_array(p), [1.0, -2.5, 3e-5])
    assert np.isnan(conversions.point_to_array(Point(x=float('nan')))[0])


# ------------------------------------------------------------------ grasps
def test_grasp_to_finger_pair_maps_every_field(grooves):
    poly, result = grooves
    grasp = result.immobilizing
    pair = conversions.grasp_to_finger_pair(grasp, poly)
    assert _xyz(pair.finger1) == grasp.p1.tolist()
    assert _xyz(pair.finger2) == grasp.p2.tolist()
    assert pair.opening == grasp.distance
    assert pair.contact_type == grasp.contact_type == f'{pair.feature1_kind}-{pair.feature2_kind}'
    kinds = ('vertex', 'edge', 'face')
    for fid, kind, index in zip(grasp.feature_ids, (pair.feature1_kind, pair.feature2_kind),
                                (pair.feature1_index, pair.feature2_index)):
        assert kind == kinds[int(poly.feature_kind(fid))]
        assert index == poly.local_index(fid)


def test_finger_pair_without_polyhedron_reads_the_labels(grooves):
    poly, result = grooves
    for grasp in [result.immobilizing, result.escape, result.maximal.puncture]:
        assert (conversions.grasp_to_finger_pair(grasp)
                == conversions.grasp_to_finger_pair(grasp, poly))


# ------------------------------------------------------------------ results
def test_caged_result_to_msg(grooves):
    poly, result = grooves
    msg = conversions.result_to_msg(result, _header(), 'grooves', poly)
    assert msg.header == _header() and msg.object_id == 'grooves'
    assert msg.caged is True
    assert msg.grasp == conversions.grasp_to_finger_pair(result.immobilizing, poly)
    assert msg.grasp.opening == pytest.approx(0.022)
    # requested: free fingers at the requested points
    assert _xyz(msg.requested.finger1) == result.requested['p1']
    assert _xyz(msg.requested.finger2) == result.requested['p2']
    assert msg.requested.opening == result.requested['distance']
    assert msg.requested.contact_type == '' and msg.requested.feature1_kind == ''
    # one puncture: initial and maximal hold the same set, with their own kind
    assert result.initial is result.maximal and msg.intermediate == []
    assert msg.initial.kind == CagingSetMsg.INITIAL
    assert msg.maximal.kind == CagingSetMsg.MAXIMAL
    for caging_set in (msg.initial, msg.maximal):
        assert caging_set.min_opening == result.initial.sigma_0 == result.immobilizing.distance
        assert caging_set.max_opening == result.maximal.sigma == pytest.approx(0.030)
        assert caging_set.puncture == conversions.grasp_to_finger_pair(
            result.maximal.puncture, poly)
        assert len(caging_set.immobilizing_grasps) == len(result.maximal.immobilizing)
    assert msg.escape == conversions.grasp_to_finger_pair(result.escape, poly)
    assert msg.steps == result.steps and msg.nodes_evaluated == result.nodes_evaluated
    assert msg.nodes_total == result.nodes_total > 0
    np.testing.assert_array_equal(msg.closed_list_openings, result.closed_list_openings)
    assert msg.planning_time == result.seconds
    # what the core knows, carried as it is
    assert result.request_in == 'initial' and msg.request_in == CagingResultMsg.REQUEST_IN_INITIAL
    assert msg.pairs_evaluated == result.pairs_evaluated > 0
    assert list(msg.immobilizing_steps) == result.minima_steps == [0]
    # the puncture is popped at step 3 (12 in the triangle model: its flat diagonals are gone)
    assert list(msg.puncture_steps) == result.puncture_steps == [3]
    assert msg.tunnels == [] and result.tunnels == []
    # the message goes through the C type support unchanged
    again = deserialize_message(serialize_message(msg), type(msg))
    assert again == msg


def test_not_caged_result_to_msg(convex):
    poly, result = convex
    assert not result.caged
    msg = conversions.result_to_msg(result, _header(), 'convex')
    assert msg.caged is False
    default = type(msg)()
    assert msg.grasp == default.grasp
    assert msg.initial == default.initial and msg.maximal == default.maximal
    assert msg.intermediate == []
    assert msg.escape.contact_type != '' and msg.escape == conversions.grasp_to_finger_pair(
        result.escape, poly)
    assert msg.nodes_total == 0  # not counted
    assert msg.request_in == '' and msg.steps == 0
    assert list(msg.immobilizing_steps) == [] and list(msg.puncture_steps) == []


def test_tunnel_that_hits_the_object(pit):
    poly, result = pit
    msg = conversions.result_to_msg(result, _header(), 'pit', poly)
    assert msg.caged and msg.request_in == ''  # caged, but the request is above sigma_max
    tunnel, = msg.tunnels
    report, = result.tunnels
    assert tunnel.start == conversions.grasp_dict_to_finger_pair(report['start'])
    assert (_xyz(tunnel.start.finger1), _xyz(tunnel.start.finger2)) == (
        [0.0, 0.0, -0.006], [0.0, 0.0, 0.016])
    assert (tunnel.start.feature1_kind, tunnel.start.feature1_index) == ('vertex', 80)
    assert tunnel.end.opening == 0.006 and tunnel.end.contact_type == 'edge-vertex'
    assert (tunnel.end.feature1_kind, tunnel.end.feature1_index) == ('edge', 63)  # polygon model
    assert tunnel.moved_finger == 1 and tunnel.fingers_meet is False
    assert [_xyz(p) for p in tunnel.hit] == [[0.0, 0.0, 0.01]]
    again = deserialize_message(serialize_message(msg), type(msg))
    assert again == msg


def test_tunnels_where_the_fingers_meet_have_no_hit(bump):
    poly, result = bump
    msg = conversions.result_to_msg(result, _header(), 'bump', poly)
    assert not msg.caged
    assert [(t.moved_finger, t.fingers_meet, list(t.hit)) for t in msg.tunnels] == [
        (1, True, []), (2, True, [])]
    assert [t.end.opening for t in msg.tunnels] == [0.0, 0.0]
    assert msg.tunnels[1].end.feature2_index == 80


def _synthetic():
    """Build a core result with two intermediate sets (no bundled object has one)."""
    q0 = _grasp(0.01)
    sets = [CagingSet(kind, 0.01, sigma, _grasp(sigma, (2, 3), ('vertex 2', 'vertex 3')),
                      [q0] + [_grasp(0.01 + k / 1000, (4, 5 + k), ('vertex 4', f'edge {5 + k}'))
                              for k in range(k)])
            for k, (kind, sigma) in enumerate([('initial', 0.02), ('intermediate', 0.03),
                                               ('intermediate', 0.04), ('maximal', 0.05)])]
    return CagingResult(
        caged=True, requested={'p1': [0, 0, 0.0175], 'p2': [0, 0, -0.0175], 'distance': 0.035},
        immobilizing=q0, initial=sets[0], intermediate=sets[1:3], maximal=sets[3],
        escape=_grasp(0.0), request_in='intermediate', steps=9, nodes_evaluated=20,
        pairs_evaluated=30, nodes_total=None, seconds=0.5,
        closed_list_openings=np.array([0.01, 0.02, 0.015, 0.03, 0.025, 0.04, 0.05, 0.03, 0.0]),
        puncture_steps=[1, 3, 5, 6], minima_steps=[0, 2, 4, 7],
        tunnels=[{'start': _grasp(0.012).to_dict(), 'end': _grasp(0.0).to_dict(),
                  'moved_finger': 2, 'fingers_meet': True, 'hit': None}])


def _grasp(d, fids=(0, 1), label=('vertex 0', 'vertex 1')):
    return Grasp(np.array([0.0, 0.0, d / 2]), np.array([0.0, 0.0, -d / 2]), d, fids, label,
                 'vertex-vertex', 0)


def test_result_with_intermediate_sets_keeps_their_order_and_kinds():
    q0 = _grasp(0.01)
    sets = [CagingSet(kind, 0.01, sigma, _grasp(sigma, (2, 3), ('vertex 2', 'vertex 3')),
                      [q0] * (k + 1))
            for k, (kind, sigma) in enumerate([('initial', 0.02), ('intermediate', 0.03),
                                               ('intermediate', 0.04), ('maximal', 0.05)])]
    result = CagingResult(
        caged=True, requested={'p1': [0, 0, 0.006], 'p2': [0, 0, -0.006], 'distance': 0.012},
        immobilizing=q0, initial=sets[0], intermediate=sets[1:3], maximal=sets[3],
        escape=None, request_in='intermediate', steps=9, nodes_evaluated=20,
        pairs_evaluated=30, nodes_total=None, seconds=0.5,
        closed_list_openings=np.array([0.01, 0.02, 0.05]), puncture_steps=[1, 2],
        minima_steps=[0])
    msg = conversions.result_to_msg(result, _header(), 'synthetic')
    assert msg.request_in == 'intermediate' and msg.pairs_evaluated == 30
    assert list(msg.puncture_steps) == [1, 2] and list(msg.immobilizing_steps) == [0]
    assert [s.kind for s in msg.intermediate] == [CagingSetMsg.INTERMEDIATE] * 2
    assert [s.max_opening for s in msg.intermediate] == [0.03, 0.04]
    assert msg.initial.max_opening == 0.02 and msg.maximal.max_opening == 0.05
    assert [len(s.immobilizing_grasps) for s in (msg.initial, *msg.intermediate, msg.maximal)
            ] == [1, 2, 3, 4]
    assert msg.escape == FingerPair()  # no escape: a default message
    assert conversions.result_msg_to_dict(msg)['escape'] is None


def test_result_to_msg_fills_every_field_of_the_message(grooves, pit):
    # A field added to CagingResult.msg and not filled by result_to_msg stays at
    # its default in all of these results (together they have every part).
    filled = set()
    for poly, result in (grooves, pit, (None, _synthetic())):
        msg = conversions.result_to_msg(result, _header(), 'x', poly)
        default = CagingResultMsg()
        filled |= {name for name in CagingResultMsg.get_fields_and_field_types()
                   if getattr(msg, name) != getattr(default, name)}
    assert filled == set(CagingResultMsg.get_fields_and_field_types())


@pytest.mark.parametrize('name', bundled_meshes.names())
def test_message_round_trips_to_the_json_form_on_bundled_meshes(name):
    poly, result = _solve(name, count_total=True)
    msg = conversions.result_to_msg(result, _header(), name, poly)
    again = deserialize_message(serialize_message(msg), type(msg))  # as a client receives it
    assert conversions.result_msg_to_dict(again) == result.to_dict()


@pytest.mark.parametrize('solved', ['pit', 'bump', 'synthetic'])
def test_message_round_trips_with_tunnels_and_intermediate_sets(request, solved):
    poly, result = (None, _synthetic()) if solved == 'synthetic' else request.getfixturevalue(
        solved)
    assert result.tunnels
    data = conversions.result_msg_to_dict(conversions.result_to_msg(result, _header(), '', poly))
    assert data == result.to_dict()
    assert data['nodes_total'] is None  # not counted: 0 in the message


def test_ranked_cages_to_msgs():
    ranked = [SimpleNamespace(grasp=_grasp(0.02), robustness=0.01,
                              result=SimpleNamespace(maximal=SimpleNamespace(sigma=0.03))),
              SimpleNamespace(grasp=_grasp(0.01), robustness=0.004,
                              result=SimpleNamespace(maximal=SimpleNamespace(sigma=0.014)))]
    grasps, max_openings = conversions.ranked_cages_to_msgs(ranked)
    assert [g.opening for g in grasps] == [0.02, 0.01]
    assert max_openings == [0.03, 0.014]
    assert grasps[0].feature1_kind == 'vertex' and grasps[0].feature2_index == 1
