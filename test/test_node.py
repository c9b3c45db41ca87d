"""
The cage_planner node, driven from clients in the same process (no launch).

Each harness has its own rclpy Context: the node is spun by a
MultiThreadedExecutor in a background thread (as ``main`` does), the test's
client node by a SingleThreadedExecutor that the test drives with
``spin_until_future_complete``. Teardown destroys everything.
"""

import concurrent.futures
import functools
import importlib.util
import operator
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

from cage_planner.core import find_immobilizing_grasps, MeshValidationError, plan_cage
from cage_planner.core import Polyhedron
from cage_planner.objects import bundled as bundled_meshes, families
from cage_planner.objects.test_solids import pit_bracket, ragged_cup
from cage_planner.ros import conversions, markers
from cage_planner.ros.node import build_object, CagePlannerNode, check_max_results, DropMonitor
from cage_planner.ros.node import executor_threads, MeshCache, RequestRangeError
from cage_planner.ros.node import UnknownObjectError
from cage_planner.ros.parameters import config_path, load_defaults, NodeConfig
from cage_planner_interfaces.msg import ObjectMesh
from cage_planner_interfaces.srv import ComputeCagingSets, FindImmobilizingGrasps
import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.service import Service
from std_msgs.msg import Header
from support.node_harness import Harness, ROOT, TIMEOUT_SEC
import trimesh
from visualization_msgs.msg import Marker


@pytest.fixture
def make_harness():
    made = []

    def make(**parameters):
        harness = Harness([Parameter(k, value=v) for k, v in parameters.items()])
        made.append(harness)
        return harness

    yield make
    for harness in made:
        harness.close()


@pytest.fixture(scope='module')
def shared():
    """One node for the tests that only need it to answer (and stay alive)."""
    harness = Harness()
    yield harness
    harness.close()


# ------------------------------------------------------------------ helpers
def mesh_msg(name_or_mesh, object_id=None, frame='world'):
    mesh = (bundled_meshes.load(name_or_mesh) if isinstance(name_or_mesh, str)
            else name_or_mesh)
    object_id = object_id if object_id is not None else (
        name_or_mesh if isinstance(name_or_mesh, str) else 'mesh')
    return conversions.arrays_to_mesh_msg(mesh.vertices, mesh.faces, Header(frame_id=frame),
                                          object_id)


def compute_request(name, object_id=None, inline=None, grasp=None):
    p1, p2 = grasp if grasp is not None else bundled_meshes.BUNDLED[name].demo_grasp
    request = ComputeCagingSets.Request(
        object_id=name if object_id is None else object_id,
        finger1=conversions.array_to_point(p1), finger2=conversions.array_to_point(p2))
    if inline is not None:
        request.object = inline
    return request


def core_result(name):
    poly = Polyhedron.from_trimesh(bundled_meshes.load(name))
    return poly, plan_cage(poly, *bundled_meshes.BUNDLED[name].demo_grasp)


def unrepairable():
    """Return a mesh the object pipeline refuses at its holes step (test_solids.ragged_cup)."""
    return trimesh.Trimesh(*ragged_cup(), process=False)


LONG = 'pocket_block'  # deep pits: the caging set holds most pairs of pit features

# Long searches: families.worst_case (a subdivided pocket_block no longer is one: the
# pipeline's flatten step turns it back into the 32-face block)


@pytest.fixture(scope='module')
def big_search():
    """families.worst_case at 3,000 faces: a search of several seconds; (mesh, grasp)."""
    return families.worst_case(3000)


@pytest.fixture(scope='module')
def medium_search():
    """families.worst_case at 1,500 faces: a search of about a second; (mesh, grasp)."""
    return families.worst_case(1500)


# --------------------------------------------------- plain units (no rclpy)
def stored_object(object_id, name='crossed_grooves'):
    return build_object(mesh_msg(name, object_id))


def test_mesh_cache_is_lru_and_remembers_rejections():
    cache = MeshCache(2)
    a, b, c = (stored_object(i) for i in 'abc')
    assert cache.put(a) == (None, None)
    assert cache.put(b) == (None, None)
    cache.get('a')  # a is now the most recently used (and used)
    replaced, evicted = cache.put(c)
    assert replaced is None and evicted.stored is b and not evicted.used
    assert cache.ids() == ['a', 'c']
    with pytest.raises(UnknownObjectError, match="unknown object_id 'b'.*known ids: a, c"):
        cache.get('b')
    cache.reject('a', 'mesh is not closed')
    assert 'a' not in cache
    with pytest.raises(UnknownObjectError, match='was rejected: mesh is not closed'):
        cache.get('a')
    newer = stored_object('a')
    cache.put(newer)  # a good mesh replaces the rejection
    assert cache.get('a') is newer


def test_mesh_cache_validation_verdicts_apply_to_the_current_mesh_only():
    cache = MeshCache(4)
    old, new = stored_object('x'), stored_object('x', 'pocket_block')
    cache.put(old)
    replaced, _ = cache.put(new)
    assert replaced.stored is old and not replaced.used  # replaced before use
    assert not cache.mark_valid(old) and not cache.is_valid('x')
    assert not cache.reject('x', 'late verdict on the old mesh', old)
    assert cache.mark_valid(new) and cache.is_valid('x')
    assert cache.reject('x', 'open', new) and 'x' not in cache


def test_build_object_checks_cheap_things_and_digests():
    msg = mesh_msg('crossed_grooves', 'part')
    stored = build_object(msg)
    assert stored.digest == build_object(mesh_msg('crossed_grooves', 'other')).digest
    assert stored.digest != build_object(mesh_msg('pocket_block', 'part')).digest
    msg.mesh.triangles[3].vertex_indices[1] = len(msg.mesh.vertices)
    with pytest.raises(MeshValidationError, match='triangle 3 indexes a vertex outside'):
        build_object(msg)
    with pytest.raises(MeshValidationError, match='the mesh is empty'):
        build_object(ObjectMesh())


@pytest.mark.parametrize('value', [-1, 2**32, 1.5, True, None])
def test_max_results_out_of_range_is_refused(value):
    with pytest.raises(RequestRangeError, match=r'max_results must be an integer in 0\.\.'):
        check_max_results(value)


def test_max_results_in_range_goes_to_the_core():
    assert check_max_results(0) is None  # 0: all
    assert check_max_results(2**32 - 1) == 2**32 - 1
    assert check_max_results(3) == 3


def test_drop_monitor_counts_sequence_gaps_and_throttles():
    now = [0.0]
    monitor = DropMonitor(clock=lambda: now[0], period=1.0)
    monitor.received({'publication_sequence_number': 1})  # no publisher matched yet: ignored
    monitor.matched(1)
    for seq in (40, 41, 44, 45):  # 42 and 43 missed (40: the first seen, a baseline)
        monitor.received({'publication_sequence_number': seq})
    monitor.received({'publication_sequence_number': 3})  # a new publisher: a new baseline
    monitor.received({'publication_sequence_number': 4})
    monitor.matched(2)  # two publishers: their numbers interleave, gaps are not counted
    for seq in (5, 90, 6, 91):
        monitor.received({'publication_sequence_number': seq})
    monitor.received({'publication_sequence_number': None})  # middleware without numbers
    monitor.count('evicted unused', 3)
    line = monitor.report()
    assert '2 missed in the sequence' in line and '3 evicted unused' in line
    monitor.count('evicted unused')
    assert monitor.report() is None  # throttled: within the period
    now[0] = 1.5
    assert '1 evicted unused' in monitor.report()
    assert monitor.report() is None  # nothing new
    assert monitor.totals() == {'missed in the sequence': 2, 'evicted unused': 4}


# -------------------------------------------------------------- the services
def test_object_on_topic_then_service_call(shared):
    name = 'crossed_grooves'
    shared.publish_and_wait(mesh_msg(name, frame='table'))
    response = shared.call(shared.compute, compute_request(name))
    assert response.success, response.message
    _, expected = core_result(name)
    result = response.result
    assert result.object_id == name and result.header.frame_id == 'table'
    assert result.header.stamp.sec > 0
    assert result.caged and response.message.startswith('caged')
    # a worker gives the in-process answer bit for bit; only the timing differs
    answer = conversions.result_msg_to_dict(result)
    reference = expected.to_dict()
    assert 0.0 < answer.pop('seconds') < TIMEOUT_SEC
    reference.pop('seconds')
    assert answer == reference


def test_inline_mesh(shared):
    name = 'pocket_block'
    request = compute_request(name, object_id='', inline=mesh_msg(name, 'inline_pocket', ''))
    response = shared.call(shared.compute, request)
    assert response.success, response.message
    _, expected = core_result(name)
    assert response.result.object_id == 'inline_pocket'
    assert response.result.header.frame_id == 'world'  # default_frame: the mesh had none
    assert response.result.maximal.max_opening == pytest.approx(expected.maximal.sigma)
    assert not shared.node.has_object('inline_pocket')  # inline objects are not cached


def test_multi_piece_inline_mesh_is_unioned_by_the_pipeline(shared):
    # four convex pieces whose union is the crossed-grooves block (objects.bundled): its
    # hand-derived cage, sigma_0 = 0.022 m, sigma_max = 0.030 m (CROSSED_GROOVES)
    shape = bundled_meshes.CROSSED_GROOVES
    request = compute_request('crossed_grooves', object_id='',
                              inline=mesh_msg('grooved_pieces', 'pieces', ''))
    response = shared.call(shared.compute, request)
    assert response.success, response.message
    assert response.result.grasp.opening == pytest.approx(shape.sigma_0, abs=1e-12)
    assert response.result.maximal.max_opening == pytest.approx(shape.sigma_max, abs=1e-12)
    found = shared.call(shared.find, FindImmobilizingGrasps.Request(
        object=mesh_msg('grooved_pieces', 'pieces', '')))
    assert found.success, found.message
    assert list(found.max_openings) == pytest.approx([shape.sigma_max], abs=1e-12)


def test_not_caged_is_success_with_caged_false(shared):
    name = 'convex_generic'
    response = shared.call(shared.compute, compute_request(name, '', mesh_msg(name)))
    assert response.success
    assert response.result.caged is False
    assert 'not caged' in response.message and 'slip out' in response.message
    assert response.result.intermediate == []
    assert response.result.maximal.max_opening == 0.0


def test_summary_says_which_set_holds_the_requested_opening(shared):
    name = 'crossed_grooves'
    inside = shared.call(shared.compute, compute_request(name, '', mesh_msg(name)))
    assert inside.success and inside.result.request_in == 'initial'
    assert inside.message.startswith('caged: immobilizing grasp at opening 0.022 m (edge-edge); '
                                     '1 caging set(s), maximal up to opening 0.03 m; the '
                                     'requested opening is in the initial set; ')
    # the pit bracket of test_tunnels: caged (through a tunnel), the request above sigma_max
    pit = trimesh.Trimesh(*pit_bracket(0.03, 0.01, 0.012, 0.008, 0.004, 0.006), process=False)
    above = shared.call(shared.compute, compute_request(
        'pit', '', mesh_msg(pit, 'pit'), grasp=([0.004, 0.001, -0.008], [-0.004, -0.001, 0.019])))
    assert above.success, above.message
    assert above.result.caged and above.result.request_in == ''
    assert above.result.maximal.max_opening == pytest.approx(0.012)
    assert above.result.requested.opening > 0.012
    assert ('maximal up to opening 0.012 m; the requested opening is at or above it: not caged '
            'as requested; ') in above.message


def test_result_published_on_caging_results(shared):
    name = 'crossed_grooves'
    shared.publish_and_wait(mesh_msg(name))
    shared.results.clear()
    response = shared.call(shared.compute, compute_request(name))
    # published after the response: one of an earlier test may come after the clear
    assert shared.spin_until(lambda: response.result in shared.results)


@pytest.mark.parametrize('make_request, expected', [
    (lambda: compute_request('crossed_grooves', object_id='no_such_object'),
     "unknown object_id 'no_such_object'"),
    (lambda: compute_request('crossed_grooves', object_id='', inline=ObjectMesh()),
     'the mesh is empty (0 vertices, 0 triangles)'),
    (lambda: compute_request('crossed_grooves', object_id='',
                             inline=mesh_msg('crossed_grooves'),
                             grasp=((0.0, 0.0, 5.0), (0.0, 0.0, -5.0))),
     'from the surface'),
    (lambda: compute_request('crossed_grooves', object_id='',
                             inline=mesh_msg('crossed_grooves'),
                             grasp=((float('nan'), 0.0, 0.0), (0.0, 0.0, 0.0))),
     'NaN'),
    (lambda: compute_request('crossed_grooves', object_id='',
                             inline=mesh_msg(unrepairable(), 'ragged_cup'),
                             grasp=((0.04, 0.0, 0.0), (-0.04, 0.0, 0.0))),
     'inline object (object_id is empty): holes: 1 of 1 open boundary loops'),
], ids=['unknown_id', 'empty_mesh', 'off_surface', 'nan', 'unrepairable_mesh'])
def test_invalid_requests_fail_with_a_reason(shared, make_request, expected):
    response = shared.call(shared.compute, make_request())
    assert response.success is False
    assert expected in response.message, response.message


def test_invalid_find_request_fails_with_a_reason(shared):
    response = shared.call(shared.find, FindImmobilizingGrasps.Request(object_id='nope'))
    assert response.success is False and "unknown object_id 'nope'" in response.message
    response = shared.call(shared.find, FindImmobilizingGrasps.Request(object=ObjectMesh()))
    assert response.success is False and 'the mesh is empty' in response.message


def test_bad_mesh_on_topic_is_not_stored_and_a_good_one_replaces_it(shared):
    shared.publish(mesh_msg(unrepairable(), 'part'))
    shared.publish_and_wait(mesh_msg('crossed_grooves', 'probe_after_bad'))  # in order
    assert not shared.node.has_object('part')
    response = shared.call(shared.compute, compute_request('crossed_grooves', 'part'))
    assert not response.success
    assert 'was rejected' in response.message and 'holes:' in response.message
    shared.publish_and_wait(mesh_msg('crossed_grooves', 'part'))
    response = shared.call(shared.compute, compute_request('crossed_grooves', 'part'))
    assert response.success, response.message
    # a later good mesh with the same id replaces the earlier one
    shared.publish(mesh_msg('pocket_block', 'part'))
    shared.publish_and_wait(mesh_msg('crossed_grooves', 'probe_after_replace'))
    response = shared.call(shared.compute, compute_request('pocket_block', 'part'))
    assert response.success and response.result.grasp.contact_type == 'vertex-vertex'


def test_find_immobilizing_grasps_ordering_and_max_results(shared):
    name = 'ring'  # ten shallow immobilizing grasps, none of them reached from its demo grasp
    shared.publish_and_wait(mesh_msg(name))
    response = shared.call(shared.find, FindImmobilizingGrasps.Request(object_id=name),
                           timeout_sec=60.0)
    assert response.success, response.message
    assert len(response.grasps) == len(response.max_openings) >= 2
    robustness = [m - g.opening for g, m in zip(response.grasps, response.max_openings)]
    assert all(r >= 0.0 for r in robustness)
    assert all(a >= b for a, b in zip(robustness, robustness[1:])), robustness
    ranked = find_immobilizing_grasps(Polyhedron.from_trimesh(bundled_meshes.load(name)))
    assert [(g.opening, g.contact_type, g.feature1_index, g.feature2_index)
            for g in response.grasps] == [
        (r.grasp.distance, r.grasp.contact_type,
         *(int(label.split()[1]) for label in r.grasp.features)) for r in ranked]
    assert list(response.max_openings) == [r.result.maximal.sigma for r in ranked]
    assert shared.spin_until(lambda: shared.marker_arrays and sum(
        m.ns == 'immobilizing' and m.action == Marker.ADD
        for m in shared.marker_arrays[-1].markers) == 3 * len(response.grasps))
    spheres = {m.id: m.pose.position for m in shared.marker_arrays[-1].markers
               if m.ns == 'immobilizing' and m.type == Marker.SPHERE}
    assert [(spheres[3 * k].x, spheres[3 * k + 1].x) for k in range(len(response.grasps))] == [
        (g.finger1.x, g.finger2.x) for g in response.grasps]
    limited = shared.call(shared.find,
                          FindImmobilizingGrasps.Request(object_id=name, max_results=1),
                          timeout_sec=60.0)
    assert limited.success and len(limited.grasps) == 1
    assert limited.max_openings[0] - limited.grasps[0].opening == pytest.approx(robustness[0])


# ------------------------------------------------------------------ markers
def test_markers_published_and_replaced(make_harness):
    harness = make_harness(marker_scale=0.005, default_frame='bench')
    caged, escaped = 'crossed_grooves', 'convex_generic'
    harness.publish_and_wait(mesh_msg(caged, frame=''))
    assert harness.call(harness.compute, compute_request(caged)).success
    assert harness.spin_until(lambda: len(harness.marker_arrays) >= 1)
    first = harness.marker_arrays[-1]
    added_first = [m for m in first.markers if m.action == Marker.ADD]
    keys = {(m.ns, m.id) for m in added_first}
    assert {ns for ns, _ in keys} == {'object', 'immobilizing', 'puncture', 'escape',
                                      'escape_path', 'explored'}
    _, expected = core_result(caged)
    spheres = {(m.ns, m.id): [m.pose.position.x, m.pose.position.y, m.pose.position.z]
               for m in added_first if m.type == Marker.SPHERE}
    for ns, grasp in (('immobilizing', expected.immobilizing),
                      ('puncture', expected.maximal.puncture), ('escape', expected.escape)):
        assert [spheres[ns, 0], spheres[ns, 1]] == [grasp.p1.tolist(), grasp.p2.tolist()]
    strips = {m.id: m for m in added_first if m.ns == 'escape_path'}
    assert [[p.x, p.y, p.z] for p in strips[0].points] == [
        g.p1.tolist() for g in expected.escape_path]
    explored = next(m for m in added_first if m.ns == 'explored')
    assert len(explored.points) == len(explored.colors) == 2 * expected.steps
    for marker in first.markers:
        assert marker.header.frame_id == 'bench'  # default_frame: the mesh had none
        assert marker.header.stamp.sec > 0 or marker.header.stamp.nanosec > 0
        if marker.type == Marker.SPHERE:
            assert marker.scale.x == pytest.approx(0.005)

    harness.publish_and_wait(mesh_msg(escaped, frame='table'))
    assert harness.call(harness.compute, compute_request(escaped)).success
    assert harness.spin_until(lambda: len(harness.marker_arrays) >= 2)
    second = harness.marker_arrays[-1]
    cleared = [m.ns for m in second.markers if m.action == Marker.DELETEALL]
    added = {(m.ns, m.id) for m in second.markers if m.action == Marker.ADD}
    assert set(cleared) == {ns for ns, _ in keys}  # every namespace, first
    clearing = [m for m in second.markers if m.action == Marker.DELETEALL]
    assert second.markers[:len(cleared)] == clearing
    assert {ns for ns, _ in added} == {'object', 'escape'}
    assert all(m.header.frame_id == 'table' for m in second.markers)


def test_marker_stamp_is_the_objects(make_harness):
    harness = make_harness()
    msg = mesh_msg('crossed_grooves', frame='table')
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1234, 5678  # an arbitrary mesh time
    harness.publish_and_wait(msg)
    response = harness.call(harness.compute, compute_request('crossed_grooves'))
    assert response.success
    assert harness.spin_until(lambda: len(harness.marker_arrays) >= 1)
    stamps = {(m.header.stamp.sec, m.header.stamp.nanosec)
              for m in harness.marker_arrays[-1].markers}
    assert stamps == {(1234, 5678)}
    assert response.result.header.stamp.sec != 1234  # the result's is when it was computed


def test_markers_and_log_line_come_after_the_response_is_sent(make_harness, monkeypatch):
    """The services publish a request's markers (DELETEALLs first) once its response is out."""
    events = []
    send = Service.send_response

    def recording_send(self, response, header):
        events.append(('sent', type(response).__name__))
        return send(self, response, header)

    monkeypatch.setattr(Service, 'send_response', recording_send)  # before the node wraps it
    harness = make_harness()
    node = harness.node
    publish = node._marker_pub.publish
    monkeypatch.setattr(node._marker_pub, 'publish',
                        lambda data: (events.append(('markers', type(data).__name__)),
                                      publish(data)))
    log_answer = node._log_answer
    monkeypatch.setattr(node, '_log_answer', lambda line: (events.append(('log', line[:8])),
                                                           log_answer(line)))
    name = 'crossed_grooves'
    msg = mesh_msg(name)
    harness.publish_and_wait(msg)
    assert harness.call(harness.compute, compute_request(name)).success
    assert harness.spin_until(lambda: len(harness.marker_arrays) >= 1)
    request = FindImmobilizingGrasps.Request(object_id=name, max_results=2)
    assert harness.call(harness.find, request).success
    assert harness.spin_until(lambda: len(harness.marker_arrays) >= 2)
    assert events == [('sent', 'ComputeCagingSets_Response'), ('markers', 'bytes'),
                      ('log', 'compute_'),
                      ('sent', 'FindImmobilizingGrasps_Response'), ('markers', 'bytes'),
                      ('log', 'find_imm')]
    assert not node._after_send  # nothing left behind
    corners = markers.object_points(*conversions.mesh_msg_to_arrays(msg))
    for array in harness.marker_arrays:
        n_ns = len(markers.NAMESPACES)
        assert [(m.ns, m.action) for m in array.markers[:n_ns]] == [
            (ns, Marker.DELETEALL) for ns in markers.NAMESPACES]
        obj = array.markers[n_ns]
        assert (obj.ns, obj.type) == ('object', Marker.TRIANGLE_LIST)
        assert obj.points == corners  # the whole mesh, spliced from the object's cache


def test_work_left_for_after_a_response_runs_even_when_the_send_fails(shared):
    node = shared.node
    ran = []
    response = ComputeCagingSets.Response()
    node._defer(response, [lambda: ran.append('markers'), lambda: 1 / 0,
                           lambda: ran.append('log')])

    def failing_send(response, header):
        raise RuntimeError('the client went away')

    with pytest.raises(RuntimeError, match='went away'):
        node._then_after_send(failing_send)(response, None)
    assert id(response) not in node._after_send
    # an executor task runs it: in order; a failing one is logged, the rest run
    assert shared.spin_until(lambda: len(ran) == 2) and ran == ['markers', 'log']
    node._then_after_send(lambda response, header: None)(response, None)
    time.sleep(0.1)
    assert ran == ['markers', 'log']  # once


def test_work_left_for_after_responses_runs_in_the_order_they_were_sent(shared):
    node = shared.node
    ran = []
    responses = [ComputeCagingSets.Response() for _ in range(20)]
    for k, response in enumerate(responses):
        node._defer(response, [functools.partial(ran.append, k)])
    for response in responses:
        node._then_after_send(lambda response, header: None)(response, None)
    assert shared.spin_until(lambda: len(ran) == len(responses))
    assert ran == list(range(len(responses)))


# ------------------------------------------------------------- concurrency
def test_time_limit_exceeded(make_harness):
    harness = make_harness(time_limit=1e-6)
    name = LONG  # caged: the search runs (an object that slips out needs none)
    harness.publish_and_wait(mesh_msg(name))
    response = harness.call(harness.compute, compute_request(name))
    assert response.success is False
    assert 'time limit exceeded' in response.message and 'time_limit' in response.message
    # raised at run time, the limit lets the same request through
    harness.node.set_parameters([Parameter('time_limit', value=30.0)])
    assert harness.node.config.time_limit == 30.0
    assert harness.call(harness.compute, compute_request(name)).success


def test_two_concurrent_clients(shared, medium_search):
    mesh, grasp = medium_search
    shared.publish_and_wait(mesh_msg(mesh, 'medium_search'))
    shared.publish_and_wait(mesh_msg('crossed_grooves'))
    other = shared.new_client(ComputeCagingSets, 'compute_caging_sets')
    # A first call completes the matching of the new client's response reader,
    # so that the timing below measures the node, not DDS discovery.
    assert shared.call(other, compute_request('crossed_grooves')).success
    slow = shared.compute.call_async(compute_request('medium_search', grasp=grasp))
    fast = other.call_async(compute_request('crossed_grooves'))
    shared.executor.spin_until_future_complete(fast, timeout_sec=TIMEOUT_SEC)
    assert fast.done() and fast.result().success
    assert not slow.done(), 'the quick request waited for the slow one'
    shared.executor.spin_until_future_complete(slow, timeout_sec=60.0)
    assert slow.done() and slow.result().success, slow.result().message
    _, expected = core_result('crossed_grooves')
    assert fast.result().result.maximal.max_opening == pytest.approx(expected.maximal.sigma)
    assert slow.result().result.object_id == 'medium_search'
    expected = plan_cage(Polyhedron.from_trimesh(mesh), *grasp)
    assert slow.result().result.maximal.max_opening == pytest.approx(expected.maximal.sigma)
    shared.client_node.destroy_client(other)


def test_subscription_receives_during_a_long_request(shared, big_search):
    # The search needs several seconds: it runs into the 2 s limit.
    mesh, grasp = big_search
    shared.publish_and_wait(mesh_msg(mesh, 'big_search'))
    shared.node.set_parameters([Parameter('time_limit', value=2.0)])
    try:
        started = time.monotonic()
        future = shared.compute.call_async(compute_request('big_search', grasp=grasp))
        time.sleep(0.2)  # the request is sent by call_async; let the search start
        stored_while_running = 0
        while not future.done() and stored_while_running < 3:
            probe = mesh_msg('crossed_grooves', f'probe_{stored_while_running}')
            shared.publish(probe)
            assert shared.spin_until(lambda: future.done() or shared.node.has_object(probe.id))
            stored_while_running += not future.done()
        shared.executor.spin_until_future_complete(future, timeout_sec=60.0)
        assert future.done()
        assert stored_while_running == 3, 'objects were not stored while the request ran'
        response = future.result()
        assert time.monotonic() - started > 1.0
        assert response.success is False, response.message
        assert response.message.startswith('time limit exceeded (parameter time_limit = 2 s)')
    finally:
        shared.node.set_parameters([Parameter('time_limit', value=30.0)])


# ------------------------------------------------ held threads, after-send
@pytest.fixture
def bare_node():
    """Make nodes in threads mode (no worker process), not spun; destroy them after."""
    context = Context()
    rclpy.init(context=context)
    made = []

    def make(**kwargs):
        node = CagePlannerNode(context=context, namespace=f'/test_bare_{os.getpid()}',
                               parameter_overrides=[Parameter('worker_processes', value=0)],
                               **kwargs)
        made.append(node)
        return node

    yield make
    for node in made:
        node.destroy_node()
    context.try_shutdown()


def _first_step(coroutine):
    """Run a coroutine to its first suspension: ('suspended', None) or ('returned', value)."""
    try:
        coroutine.send(None)
    except StopIteration as stop:
        return 'returned', stop.value
    coroutine.close()
    return 'suspended', None


class _Query(concurrent.futures.Future):
    """A pool query's future that tells when a thread starts waiting for its result."""

    def __init__(self):
        super().__init__()
        self.waited = threading.Event()

    def result(self, timeout=None):
        self.waited.set()
        return super().result(timeout)


def _answered_later(value=None, exc=None, delay=0.2):
    """Return a pending query future completed from a timer thread."""
    future = _Query()
    timer = threading.Timer(delay, future.set_exception if exc else future.set_result,
                            (exc or value,))
    timer.start()
    return future


@pytest.mark.parametrize('executor_kind', [MultiThreadedExecutor, SingleThreadedExecutor])
def test_a_service_query_holds_its_thread_only_under_a_multithreaded_executor(
        bare_node, executor_kind):
    node = bare_node(hold_threads=True)
    assert node.held_threads == 1  # max(1, worker_processes)
    executor = executor_kind(context=node.context)
    executor.add_node(node)
    step = _first_step(node._run(_answered_later('answer'), hold=True))
    if executor_kind is MultiThreadedExecutor:
        assert step == ('returned', 'answer')   # waited in this thread: no second round
    else:
        assert step == ('suspended', None)      # the only thread is never held
    executor.remove_node(node)
    executor.shutdown()


def test_requests_beyond_the_held_threads_and_the_action_await_without_a_thread(bare_node):
    node = bare_node(hold_threads=True)
    executor = MultiThreadedExecutor(num_threads=executor_threads(node), context=node.context)
    executor.add_node(node)
    assert executor_threads(node) == executor_threads() + 1
    held = _answered_later(delay=1.0)
    holder = threading.Thread(target=_first_step, args=(node._run(held, hold=True),))
    holder.start()
    assert held.waited.wait(TIMEOUT_SEC)  # the one held thread is taken
    try:
        assert not held.done()
        assert _first_step(node._run(_answered_later(), hold=True)) == ('suspended', None)
        assert _first_step(node._run(_answered_later(), hold=False)) == ('suspended', None)
    finally:
        holder.join()
    # free again; a failed query raises in the holding thread as it would when awaited
    with pytest.raises(MeshValidationError, match='bad'):
        _first_step(node._run(_answered_later(exc=MeshValidationError('bad')), hold=True))
    executor.remove_node(node)
    executor.shutdown()


def test_a_node_without_hold_threads_never_holds_one(bare_node):
    node = bare_node()
    assert node.held_threads == 0
    executor = MultiThreadedExecutor(num_threads=executor_threads(node), context=node.context)
    executor.add_node(node)
    assert executor_threads(node) == executor_threads()
    assert _first_step(node._run(_answered_later(), hold=True)) == ('suspended', None)
    executor.remove_node(node)
    executor.shutdown()


def test_work_after_a_response_runs_in_the_after_send_thread_and_destroy_waits_for_it(
        bare_node):
    node = bare_node()
    ran = []
    response = ComputeCagingSets.Response()

    def slow_markers():
        time.sleep(0.3)
        ran.append(threading.current_thread().name)

    node._defer(response, [slow_markers])
    node._then_after_send(lambda response, header: None)(response, None)
    node.destroy_node()  # publishes what is queued first
    assert ran == ['cage_planner_after_send']
    node._run_later([lambda: ran.append('late')])  # once destroyed: dropped
    time.sleep(0.1)
    assert ran == ['cage_planner_after_send']


def test_destroying_the_node_under_a_held_request_logs_no_internal_error(
        make_harness, big_search, capfd):
    """As main does on Ctrl-C: the executor stops, then destroy_node stops the pool."""
    harness = make_harness(worker_processes=1)
    node = harness.node
    mesh, grasp = big_search
    harness.publish_and_wait(mesh_msg(mesh, 'big_search'))
    harness.compute.call_async(compute_request('big_search', grasp=grasp))
    assert harness.spin_until(lambda: node.pool.busy_pids())
    assert not node._holds.acquire(blocking=False)  # the request holds its thread
    harness.server.shutdown()
    node.destroy_node()
    assert node._holds.acquire(timeout=TIMEOUT_SEC)  # the held request woke and went on
    time.sleep(0.2)  # its answer, and the error it would log, come right after
    err = capfd.readouterr().err
    assert 'internal error' not in err, err


def test_more_requests_than_executor_threads_leave_the_node_responsive(
        make_harness, big_search):
    """With one worker (one held thread) the rest wait without threads: new work is served."""
    harness = make_harness(worker_processes=1, time_limit=3.0)
    node = harness.node
    harness.publish_and_wait(mesh_msg('crossed_grooves'))
    mesh, grasp = big_search
    harness.publish_and_wait(mesh_msg(mesh, 'big_search'))
    clients = [harness.new_client(ComputeCagingSets, 'compute_caging_sets')
               for _ in range(executor_threads(node) + 2)]
    for client in clients:  # match each client's response reader first
        assert harness.call(client, compute_request('crossed_grooves')).success
    # the first runs into the 3 s limit on the only worker; the others queue behind it
    slow = clients[0].call_async(compute_request('big_search', grasp=grasp))
    assert harness.spin_until(lambda: node.pool.busy_pids())
    node.set_parameters([Parameter('time_limit', value=30.0)])  # the queued ones' limit
    queued = [client.call_async(compute_request('crossed_grooves')) for client in clients[1:]]
    assert harness.spin_until(lambda: node.pool.stats()['queued'] == len(queued))
    # the executor still serves a request that needs no worker, and the subscription
    response = harness.call(harness.compute, compute_request('crossed_grooves',
                                                             object_id='no_such_object'))
    assert 'unknown object_id' in response.message
    probe = mesh_msg('crossed_grooves', 'probe')
    harness.publish(probe)
    assert harness.spin_until(lambda: 'probe' in node.object_ids())
    assert not slow.done(), 'the long request ended before the checks: they proved nothing'
    for future in [slow, *queued]:
        harness.executor.spin_until_future_complete(future, timeout_sec=60.0)
        assert future.done()
    assert slow.result().message.startswith('time limit exceeded')
    _, expected = core_result('crossed_grooves')
    for future in queued:
        assert future.result().success, future.result().message
        assert future.result().result.maximal.max_opening == pytest.approx(
            expected.maximal.sigma)


# --------------------------------------------------------------- parameters
def test_parameters_are_declared_with_descriptors(shared):
    node = shared.node
    descriptors = {d.name: d for d in node.describe_parameters(
        ['surface_tolerance', 'cache_size', 'time_limit', 'marker_scale', 'qos_depth',
         'default_frame', 'all_tunnels', 'worker_processes', 'min_cage_depth'])}
    assert descriptors['cache_size'].read_only and descriptors['qos_depth'].read_only
    assert descriptors['worker_processes'].read_only
    assert not descriptors['time_limit'].read_only
    assert descriptors['time_limit'].floating_point_range[0].from_value == 0.0
    assert descriptors['cache_size'].integer_range[0].from_value == 1
    assert all(d.description for d in descriptors.values())
    assert node.config.cache_size == 16 and node.config.default_frame == 'world'


@pytest.mark.parametrize('name, value', [
    ('time_limit', -1.0), ('marker_scale', 0.0), ('default_frame', ''),
    ('cache_size', 3), ('surface_tolerance', 'big'), ('all_tunnels', 'yes'),
    ('worker_processes', 4),
])
def test_invalid_parameter_changes_are_rejected(shared, name, value):
    before = shared.node.config
    result, = shared.node.set_parameters([Parameter(name, value=value)])
    assert not result.successful
    assert shared.node.config == before


def test_valid_parameter_change_updates_the_config(shared):
    result, = shared.node.set_parameters([Parameter('default_frame', value='base_link')])
    try:
        assert result.successful and shared.node.config.default_frame == 'base_link'
    finally:
        shared.node.set_parameters([Parameter('default_frame', value='world')])


def test_all_tunnels_parameter_reaches_the_planner(shared, monkeypatch):
    pool = shared.node._pool
    seen = []
    real = pool.plan

    def spy(*args, **kwargs):
        seen.append(kwargs.get('all_tunnels'))
        return real(*args, **kwargs)

    monkeypatch.setattr(pool, 'plan', spy)
    name = 'crossed_grooves'
    shared.publish_and_wait(mesh_msg(name, 'tunnels_probe'))
    result, = shared.node.set_parameters([Parameter('all_tunnels', value=True)])
    try:
        assert result.successful and shared.node.config.all_tunnels
        response = shared.call(shared.compute, compute_request(name, 'tunnels_probe'))
        assert response.success, response.message
        assert response.result.maximal.max_opening == pytest.approx(0.030)
        assert seen[-1] is True
    finally:
        shared.node.set_parameters([Parameter('all_tunnels', value=False)])


def test_surface_tolerance_change_applies_to_cached_objects(shared):
    name = 'crossed_grooves'
    shared.publish_and_wait(mesh_msg(name, 'tolerance_probe'))
    p1, p2 = (np.array(p) for p in bundled_meshes.BUNDLED[name].demo_grasp)
    lifted = (p1 + [0.0, 0.0, 2e-4], p2 - [0.0, 0.0, 2e-4])  # 0.2 mm off: ~2e-3 of the size
    request = compute_request(name, 'tolerance_probe', grasp=lifted)
    response = shared.call(shared.compute, request)
    assert not response.success and 'from the surface' in response.message
    shared.node.set_parameters([Parameter('surface_tolerance', value=1e-2)])
    try:
        response = shared.call(shared.compute, request)
        assert response.success, response.message
    finally:
        shared.node.set_parameters([Parameter('surface_tolerance', value=1e-6)])
    assert not shared.call(shared.compute, request).success


# ------------------------------------------------------------------- docs
def _load_example():
    path = ROOT / 'docs' / 'examples' / 'client_example.py'
    spec = importlib.util.spec_from_file_location('client_example', path)
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    return example


def test_docs_client_example_runs_against_the_node(shared, capsys):
    example = _load_example()
    sets, grasps = example.run(context=shared.context, object_name='crossed_grooves',
                               namespace=shared.namespace)
    out = capsys.readouterr().out
    assert sets.success and sets.result.caged, sets.message
    assert 'sigma_max = 0.0300 m' in out
    assert grasps is not None and grasps.success, grasps.message
    assert 'find_immobilizing_grasps: success=True' in out


def test_internal_error_is_reported_and_the_node_keeps_serving(shared, monkeypatch):
    # A bug inside the worker (here a ZeroDivisionError raised there) reaches
    # the node as an exception of the query and is reported, not raised.
    pool = shared.node._pool
    monkeypatch.setattr(pool, 'plan', lambda *args, **kwargs: pool.submit(operator.truediv, 1, 0))
    response = shared.call(shared.compute, compute_request('crossed_grooves'))
    assert response.success is False
    assert response.message.startswith('internal error')
    assert 'ZeroDivisionError' in response.message
    monkeypatch.undo()
    assert shared.call(shared.compute, compute_request('crossed_grooves')).success


def test_a_worker_that_dies_fails_its_request_and_the_pool_restarts(shared, monkeypatch):
    pool = shared.node._pool
    monkeypatch.setattr(pool, 'plan', lambda *args, **kwargs: pool.submit(os._exit, 3))
    response = shared.call(shared.compute, compute_request('crossed_grooves'))
    assert response.success is False
    assert 'worker process died' in response.message and 'replaces it' in response.message
    monkeypatch.undo()
    response = shared.call(shared.compute, compute_request('crossed_grooves'))
    assert response.success, response.message
    _, expected = core_result('crossed_grooves')
    assert response.result.maximal.max_opening == pytest.approx(expected.maximal.sigma)


def test_parameter_file_overrides_the_defaults(tmp_path):
    params = tmp_path / 'params.yaml'
    params.write_text('/**:\n  ros__parameters:\n    cache_size: 2\n    time_limit: 4.5\n')
    context = Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file', str(params)])
    try:
        node = CagePlannerNode(context=context, namespace=f'/test_params_{os.getpid()}')
        assert node.config.cache_size == 2 and node.config.time_limit == 4.5
        assert node.config.marker_scale == 0.01  # from config/cage_planner.yaml
        node.destroy_node()
    finally:
        context.try_shutdown()


def test_yaml_defaults_equal_the_config_dataclass():
    assert load_defaults() == NodeConfig()
    assert config_path() == ROOT / 'config' / 'cage_planner.yaml'


def test_load_defaults_rejects_unknown_and_out_of_range_values(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('cage_planner:\n  ros__parameters:\n    time_limt: 3.0\n')
    with pytest.raises(ValueError, match='unknown parameter.*time_limt'):
        load_defaults(bad)
    bad.write_text('cage_planner:\n  ros__parameters:\n    marker_scale: -1.0\n')
    with pytest.raises(ValueError, match='marker_scale must be in'):
        load_defaults(bad)
    ok = tmp_path / 'ok.yaml'
    ok.write_text('cage_planner:\n  ros__parameters:\n    time_limit: 5\n')
    assert load_defaults(ok).time_limit == 5.0  # an integer is taken as a double


def test_console_script_serves_another_process_and_stops_on_sigint():
    namespace = f'/test_proc_{os.getpid()}'
    script = Path(sys.executable).parent / 'cage_planner_node'
    process = subprocess.Popen([str(script), '--ros-args', '-r', f'__ns:={namespace}'],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    context = Context()
    rclpy.init(context=context)
    try:
        example = _load_example()
        sets, _ = example.run(context=context, object_name='pocket_block', namespace=namespace)
        assert sets is not None and sets.success and sets.result.caged, sets
    finally:
        context.try_shutdown()
        process.send_signal(signal.SIGINT)
        try:
            output, _ = process.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            process.kill()
            output, _ = process.communicate()
    assert process.returncode == 0, output
    # the answer's log line: written before the response, so always there (the
    # "stored object" line of the background validation may lose the race to SIGINT)
    assert 'ready' in output and "compute_caging_sets 'pocket_block': caged" in output


# --------------------------------------------------------------- the end
def test_node_alive_after_everything(shared):
    assert shared.context.ok() and shared.spinner.is_alive()
    assert shared.compute.service_is_ready() and shared.find.service_is_ready()
    response = shared.call(shared.compute, compute_request('crossed_grooves'))
    assert response.success, response.message
    _, expected = core_result('crossed_grooves')
    assert response.result.steps == expected.steps == 5   # 16 polygon faces (14 as 36 triangles)
    assert 0.0 < response.result.planning_time < TIMEOUT_SEC
    missing = compute_request('crossed_grooves', object_id='missing')
    assert not shared.call(shared.compute, missing).success
