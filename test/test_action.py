"""
The plan_cage action (PlanCage) and /diagnostics, with a real ActionClient (no launch).

The node and the client share a private Context (:mod:`support.node_harness`).
The long goal searches ``families.worst_case(WORST_CASE_FACES)``: about
78,000 pops, 12 s alone on the 2-core machine, several seconds more under
load, so a cancel after a few feedback messages always lands mid-search.
"""

import math
import time

from action_msgs.msg import GoalStatus
from cage_planner.app.compute_pool import CANCEL_GRACE, PROGRESS_PERIOD
from cage_planner.core import plan_cage, Polyhedron
from cage_planner.objects import bundled as bundled_meshes
from cage_planner.objects import families
from cage_planner.ros import conversions
from cage_planner_interfaces.action import PlanCage
from geometry_msgs.msg import Point
import pytest
from support.node_harness import Harness, TIMEOUT_SEC

#: Faces of the long goal's object (see the module docstring).
WORST_CASE_FACES = 3000

#: Feedback messages the tests collect before they cancel: a second of search.
FEEDBACK_BEFORE_CANCEL = 8

#: A small caged bundled object: its goal takes well under a second.
SMALL = 'crossed_grooves'

#: Seconds within which a goal on SMALL must succeed right after a cancel: a
#: worker killed and replaced (a fresh fork, the mesh validated again) would
#: still make it, so the test also checks that no worker was terminated.
FAST_GOAL_SEC = 2.0

#: Seconds from the cancel request to the goal's result, generous for a shared
#: machine at load 8 (measured: see the report printed by the test).
CANCEL_RESULT_SEC = 1.0


def _mesh_msg(mesh, object_id):
    return conversions.arrays_to_mesh_msg(mesh.vertices, mesh.faces, object_id=object_id)


def _point(xyz):
    return Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


@pytest.fixture(scope='module')
def harness():
    harness = Harness()
    mesh, grasp = families.worst_case(WORST_CASE_FACES)
    harness.publish_and_wait(_mesh_msg(mesh, 'worst'))
    harness.worst_grasp = grasp
    harness.publish_and_wait(_mesh_msg(bundled_meshes.load(SMALL), SMALL))
    yield harness
    harness.close()


def _goal(object_id, p1, p2, **overrides):
    return PlanCage.Goal(object_id=object_id, finger1=_point(p1), finger2=_point(p2),
                         **overrides)


def _small_goal(**overrides):
    return _goal(SMALL, *bundled_meshes.BUNDLED[SMALL].demo_grasp, **overrides)


def _send(harness, goal, feedback=None):
    """Send a goal; return its accepted ClientGoalHandle."""
    handle = harness.wait(harness.plan_cage.send_goal_async(goal, feedback_callback=feedback))
    assert handle.accepted
    return handle


def _run(harness, goal, timeout_sec=TIMEOUT_SEC):
    """Send a goal and wait for its outcome: (status, result)."""
    answer = harness.wait(_send(harness, goal).get_result_async(), timeout_sec)
    return answer.status, answer.result


def test_feedback_is_monotone_and_cancel_frees_the_worker(harness):
    feedback = []  # (client's monotonic time, Feedback)
    handle = _send(harness, _goal('worst', *harness.worst_grasp),
                   lambda msg: feedback.append((time.monotonic(), msg.feedback)))
    assert harness.spin_until(lambda: len(feedback) >= FEEDBACK_BEFORE_CANCEL, 60.0)
    terminated = harness.node.pool.stats()['terminated']

    asked = time.monotonic()
    cancel = harness.wait(handle.cancel_goal_async())
    assert len(cancel.goals_canceling) == 1
    answer = harness.wait(handle.get_result_async())
    to_result = time.monotonic() - asked
    assert harness.spin_until(lambda: harness.node.pool.stats()['busy'] == 0)
    to_free = time.monotonic() - asked

    assert answer.status == GoalStatus.STATUS_CANCELED
    assert not answer.result.success and answer.result.message.startswith('canceled')
    assert to_result < CANCEL_RESULT_SEC
    # the search stopped by itself (the kill after CANCEL_GRACE is the fallback)
    assert harness.node.pool.stats()['terminated'] == terminated

    times = [t for t, _ in feedback]
    messages = [m for _, m in feedback]
    steps = [m.steps for m in messages]
    elapsed = [m.elapsed for m in messages]
    best = [m.best_sigma for m in messages]
    assert steps == sorted(steps) and steps[-1] > steps[0]
    assert all(b > a for a, b in zip(elapsed, elapsed[1:]))
    assert best == sorted(best)
    searched = [m for m in messages if m.steps > 0]
    assert searched and all(  # sigma_0 is the first pop: a lower bound of sigma_max
        m.best_sigma >= families.WORST_CASE_SIGMA_0 * (1 - 1e-9) for m in searched)
    assert all(m.level <= m.best_sigma for m in searched)
    # at most one message per PROGRESS_PERIOD from the worker (delivery may bunch them)
    rate = (len(times) - 1) / (times[-1] - times[0])
    assert rate <= 1.0 / PROGRESS_PERIOD * 1.2
    print(f'\nfeedback: {rate:.2f} messages/s over {len(times)} messages; cancel: '
          f'{1e3 * to_result:.0f} ms to the result, {1e3 * to_free:.0f} ms to a free worker '
          f'(kill fallback after {1e3 * CANCEL_GRACE:.0f} ms)')

    started = time.monotonic()
    status, result = _run(harness, _small_goal())
    assert status == GoalStatus.STATUS_SUCCEEDED and result.success, result.message
    assert time.monotonic() - started < FAST_GOAL_SEC


def test_a_goal_after_a_cancel_succeeds_with_the_cores_answer(harness):
    poly = Polyhedron.from_trimesh(bundled_meshes.load(SMALL))
    expected = plan_cage(poly, *bundled_meshes.BUNDLED[SMALL].demo_grasp)
    status, result = _run(harness, _small_goal())
    assert status == GoalStatus.STATUS_SUCCEEDED and result.success, result.message
    msg = result.result
    assert msg.caged and msg.maximal.max_opening == pytest.approx(expected.maximal.sigma)
    assert [[p.finger1.x, p.finger1.y, p.finger1.z] for p in msg.escape_path] == [
        g.p1.tolist() for g in expected.escape_path]
    assert result.cage_depth == pytest.approx(
        expected.maximal.sigma - expected.immobilizing.distance)
    # the parameter's default 0 is the relative default: Tolerances.min_depth of the size
    assert harness.node.config.min_cage_depth == 0.0
    assert result.min_cage_depth == pytest.approx(poly.tol.min_depth * poly.scale)
    assert not result.shallow


def test_a_queued_goal_is_cancelled_without_a_worker(harness):
    long_goals = [_send(harness, _goal('worst', *harness.worst_grasp))
                  for _ in range(harness.node.config.worker_processes)]
    assert harness.spin_until(
        lambda: harness.node.pool.stats()['busy'] == len(long_goals))
    queued = _send(harness, _small_goal())
    assert harness.spin_until(lambda: harness.node.pool.stats()['queued'] == 1)
    harness.wait(queued.cancel_goal_async())
    answer = harness.wait(queued.get_result_async())
    assert answer.status == GoalStatus.STATUS_CANCELED
    assert 'waiting for a worker' in answer.result.message
    assert harness.node.pool.stats()['busy'] == len(long_goals)  # the others run on
    for handle in long_goals:
        harness.wait(handle.cancel_goal_async())
        assert harness.wait(handle.get_result_async()).status == GoalStatus.STATUS_CANCELED


@pytest.mark.parametrize('overrides, contains', [
    ({'time_limit': math.inf}, 'invalid goal: time_limit must be in [0, 86400]'),
    ({'min_cage_depth': 200.0}, 'invalid goal: min_cage_depth must be in [0, 100]'),
    ({'all_tunnels': 2}, 'invalid goal: all_tunnels must be -1'),
])
def test_a_bad_override_aborts_the_goal_with_the_reason(harness, overrides, contains):
    status, result = _run(harness, _small_goal(**overrides))
    assert status == GoalStatus.STATUS_ABORTED
    assert not result.success and contains in result.message


def test_overrides_apply_to_their_goal_only(harness):
    # 0.5 s: far below the long search, far above a message round trip
    status, result = _run(harness, _goal('worst', *harness.worst_grasp, time_limit=0.5))
    assert status == GoalStatus.STATUS_ABORTED
    assert result.message.startswith('time limit exceeded (parameter time_limit = 0.5 s)')
    # 1 m as the minimum depth, far above any cage of a 10 cm object: every cage is shallow
    status, result = _run(harness, _small_goal(min_cage_depth=1.0, all_tunnels=1))
    assert status == GoalStatus.STATUS_SUCCEEDED and result.shallow
    assert 'SHALLOW' in result.message
    status, result = _run(harness, _small_goal(time_limit=float('nan')))  # NaN: the parameter
    assert result.success and not result.shallow
    assert harness.node.config.time_limit == 30.0  # the parameter itself is unchanged


def test_unknown_object_aborts(harness):
    status, result = _run(harness, _goal('nothing', (0, 0, 0), (0, 0, 1)))
    assert status == GoalStatus.STATUS_ABORTED
    assert result.message.startswith("unknown object_id 'nothing'")


def test_diagnostics_report_the_pool_the_objects_and_refusals(harness):
    request = PlanCage.Goal(object_id='absent')
    _run(harness, request)  # one refusal: unknown object
    name = harness.node.get_fully_qualified_name()

    def ours():
        statuses = [s for array in harness.diagnostics for s in array.status
                    if s.name.startswith(f'{name}:')]
        return statuses[-1] if statuses else None

    heard = len(harness.diagnostics)
    # a fresh array, published after the refusal (once a second)
    assert harness.spin_until(lambda: len(harness.diagnostics) > heard and ours(), 5.0)
    assert harness.spin_until(
        lambda: {v.key: v.value for v in ours().values}.get('last_request') == 'plan_cage',
        5.0)
    values = {v.key: v.value for v in ours().values}
    assert values['workers_alive'] == str(harness.node.config.worker_processes)
    assert values['workers_busy'] == '0' and values['queue_length'] == '0'
    assert values['objects_cached'] == '2'
    assert values['object worst faces'] == str(
        Polyhedron.from_trimesh(families.worst_case(WORST_CASE_FACES)[0]).n_faces)
    assert int(values['refused: unknown object']) >= 1
    assert values['last_request_success'] == 'false'
    assert float(values['last_request_seconds']) >= 0.0
