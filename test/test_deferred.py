"""
Fields computed on first read (core/deferred.py), and the closed list's points of a long search.

A long search's ``closed_list_points`` (over ``caging_sets.POINTS_BLOCK``
pops) are computed when first read: the JSON form does not read them, and
pickling (a worker's result) and copying compute them. What is read must be
the bytes the eager computation gives, in the user's frame too.
"""

import copy
from dataclasses import dataclass, field, FrozenInstanceError, replace
import pickle
import threading

import numpy as np
import pytest

from cage_planner.core import caging_sets, find_immobilizing_grasps, plan_cage, Polyhedron
from cage_planner.core.caging_graph import CagingGraph
from cage_planner.core.caging_sets import CagingResult
from cage_planner.core.deferred import Deferred, DeferredFields, EvaluatedOnRead
from cage_planner.objects import bundled


@dataclass(frozen=True)
class Box(DeferredFields):
    name: str
    points: np.ndarray = field(default=EvaluatedOnRead(lambda: np.zeros((0, 3))), repr=False)


class Counted:
    """A function that counts its calls."""

    def __init__(self, value):
        self.value, self.calls = value, 0

    def __call__(self, scale=1.0):
        self.calls += 1
        return self.value * scale


def test_a_deferred_value_is_computed_once_on_first_read():
    make = Counted(np.arange(6.0).reshape(2, 3))
    box = Box('a', Deferred(make, 2.0))
    assert make.calls == 0
    assert repr(box) == "Box(name='a')" and make.calls == 0
    assert box.points.tolist() == [[0, 2, 4], [6, 8, 10]]
    assert box.points is box.points and make.calls == 1
    assert isinstance(Box.points.raw(box), np.ndarray)   # the value replaced the Deferred


def test_the_default_is_a_fresh_empty_value_per_instance():
    first, second = Box('a'), Box('b')
    assert first.points.shape == (0, 3)
    assert first.points is not second.points


def test_the_dataclass_stays_frozen():
    box = Box('a', Deferred(np.ones, (1, 3)))
    with pytest.raises(FrozenInstanceError):
        box.points = np.zeros((1, 3))
    with pytest.raises(FrozenInstanceError):
        box.name = 'b'


def test_threads_reading_at_once_compute_it_once():
    started = threading.Barrier(4)

    def slow():
        slow.calls += 1
        threading.Event().wait(0.05)
        return np.ones(3)
    slow.calls = 0
    box = Box('a', Deferred(slow))
    seen = []

    def read():
        started.wait()
        seen.append(box.points.tolist())
    threads = [threading.Thread(target=read) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert slow.calls == 1 and seen == [[1.0, 1.0, 1.0]] * 4


@pytest.mark.parametrize('how', ['pickle', 'copy', 'deepcopy'])
def test_pickling_and_copying_carry_the_value_not_the_function(how):
    make = Counted(np.ones((2, 3)))
    box = Box('a', Deferred(make))
    out = {'pickle': lambda b: pickle.loads(pickle.dumps(b)), 'copy': copy.copy,
           'deepcopy': copy.deepcopy}[how](box)
    assert make.calls == 1
    assert isinstance(Box.points.raw(out), np.ndarray)
    assert out.points.tolist() == box.points.tolist() and make.calls == 1


def test_then_maps_without_reading_and_drops_its_arguments():
    make = Counted(np.ones(3))
    deferred = Deferred(make)
    doubled = deferred.then(lambda v: 2 * v)
    assert make.calls == 0
    assert doubled.value().tolist() == [2.0, 2.0, 2.0] and make.calls == 1
    assert deferred._call is None and doubled._call is None


def _demo(name):
    poly = Polyhedron.from_trimesh(bundled.load(name))
    return poly, [np.asarray(p) for p in bundled.BUNDLED[name].demo_grasp]


@pytest.mark.parametrize('name', ['dimpled_dumbbell', 'pocket_block'])
def test_a_long_searchs_points_wait_for_their_first_read(name, monkeypatch):
    poly, (p1, p2) = _demo(name)
    eager = plan_cage(poly, p1, p2)
    assert isinstance(CagingResult.closed_list_points.raw(eager), np.ndarray)
    monkeypatch.setattr(caging_sets, 'POINTS_BLOCK', 2)   # every search is a long one
    lazy = plan_cage(poly, p1, p2)
    pending = CagingResult.closed_list_points.raw(lazy)
    assert isinstance(pending, Deferred)
    function, args = pending._call
    assert not any(isinstance(a, CagingGraph) for a in args)   # no search caches held
    assert lazy.to_dict() | {'seconds': 0} == eager.to_dict() | {'seconds': 0}
    assert CagingResult.closed_list_points.raw(lazy) is pending   # the JSON form did not read
    sent = pickle.loads(pickle.dumps(lazy))   # a worker's result: the points travel evaluated
    assert isinstance(CagingResult.closed_list_points.raw(sent), np.ndarray)
    assert sent.closed_list_points.tobytes() == eager.closed_list_points.tobytes()
    assert lazy.closed_list_points.tobytes() == eager.closed_list_points.tobytes()
    moved = replace(lazy, steps=lazy.steps)
    assert moved.closed_list_points.tobytes() == eager.closed_list_points.tobytes()


def test_a_long_searchs_points_in_the_users_frame_stay_deferred(monkeypatch):
    # at an extreme size the search runs in a working frame and every point is
    # mapped back (to_user_frame): the mapping waits for the read too
    mesh = bundled.load('dimpled_dumbbell')
    p1, p2 = (np.asarray(p) for p in bundled.BUNDLED['dimpled_dumbbell'].demo_grasp)
    scale = 1e-100
    poly = Polyhedron.from_arrays(np.asarray(mesh.vertices) * scale, mesh.faces)
    assert poly.working is not poly
    eager = plan_cage(poly, p1 * scale, p2 * scale)
    monkeypatch.setattr(caging_sets, 'POINTS_BLOCK', 2)
    lazy = plan_cage(poly, p1 * scale, p2 * scale)
    assert isinstance(CagingResult.closed_list_points.raw(lazy), Deferred)
    assert lazy.closed_list_points.tobytes() == eager.closed_list_points.tobytes()
    assert np.abs(lazy.closed_list_points).max() < 10 * scale


def _blob(scale=1.0):
    """bench/bench_grasps.py's bumpy_1280 (1,280 faces): 16 listed cages, all escaped."""
    import trimesh
    mesh = trimesh.creation.icosphere(subdivisions=3)
    radius = 1 + np.random.default_rng(3).uniform(-0.02, 0.02, len(mesh.vertices))
    return Polyhedron.from_arrays(mesh.vertices * radius[:, None] * scale, mesh.faces)


def _path(result):
    return [g.to_dict() for g in result.escape_path]


def test_an_enumerations_escape_paths_wait_for_their_first_read():
    # the enumeration's outputs (CLI grasps, FindImmobilizingGrasps) never read a
    # cage's escape path: it is built when first read, the eager one bit for bit
    poly = _blob()
    lazy = find_immobilizing_grasps(poly)
    eager = find_immobilizing_grasps(poly, fast=False)   # the reference loop: eager
    assert len(lazy) == len(eager) > 3
    pending = [CagingResult.escape_path.raw(r.result) for r in lazy]
    assert all(isinstance(p, Deferred) for p in pending)
    assert all(isinstance(CagingResult.escape_path.raw(r.result), list) for r in eager)
    for p in pending:
        assert not any(isinstance(a, CagingGraph) for a in p._call[1])   # no search caches
    # read in reverse (not the assembly order): the shared grasp memo is order-free
    for a, b in reversed(list(zip(lazy, eager))):
        assert _path(a.result) == _path(b.result) and len(a.result.escape_path) > 1
    assert [r.result.to_dict() | {'seconds': 0} for r in lazy] == \
        [r.result.to_dict() | {'seconds': 0} for r in eager]


def test_an_enumerations_escape_paths_travel_evaluated_and_map_to_the_users_frame():
    scale = 1e-100   # a working frame: every point is mapped back (to_user_frame)
    poly = _blob(scale)
    assert poly.working is not poly
    lazy = find_immobilizing_grasps(poly)
    eager = find_immobilizing_grasps(poly, fast=False)
    first = lazy[0].result
    assert isinstance(CagingResult.escape_path.raw(first), Deferred)
    sent = pickle.loads(pickle.dumps(first))   # a node worker's answer: plain data
    assert isinstance(CagingResult.escape_path.raw(sent), list)
    assert _path(sent) == _path(eager[0].result) == _path(first)
    assert max(abs(v) for g in first.escape_path for v in (*g.p1, *g.p2)) < 10 * scale
