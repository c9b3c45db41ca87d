"""MarkerArray builder, from core results (no rclpy.init)."""

from cage_planner.core import plan_cage, Polyhedron
from cage_planner.core.planner import CagingResult, CagingSet, Grasp
from cage_planner.objects import bundled as bundled_meshes
from cage_planner.ros import markers
import numpy as np
import pytest
from std_msgs.msg import Header
from visualization_msgs.msg import Marker

SCALE = 0.004


def _header(frame='table'):
    header = Header(frame_id=frame)
    header.stamp.sec, header.stamp.nanosec = 7, 8
    return header


def _solve(name):
    poly = Polyhedron.from_trimesh(bundled_meshes.load(name))
    return poly, plan_cage(poly, *bundled_meshes.BUNDLED[name].demo_grasp)


@pytest.fixture(scope='module')
def caged():
    return _solve('crossed_grooves')


@pytest.fixture(scope='module')
def not_caged():
    return _solve('convex_generic')


def _by_key(marker_list):
    return {(m.ns, m.id): m for m in marker_list}


def _xyz(point):
    return [point.x, point.y, point.z]


def _fingers(built, ns, k):
    """Finger positions of grasp ``k`` of namespace ``ns``: its two spheres, then its line."""
    by_key = _by_key(built)
    spheres = [_xyz(by_key[ns, 3 * k + f].pose.position) for f in (0, 1)]
    line = [_xyz(p) for p in by_key[ns, 3 * k + 2].points]
    assert spheres == line
    return spheres


def test_caged_result_shows_its_grasps_where_the_core_put_them(caged):
    poly, result = caged
    built = markers.result_markers(result, _header(), poly.vertices, poly.faces, SCALE)
    counts = {ns: sum(m.ns == ns for m in built) for ns in markers.NAMESPACES}
    assert counts == {'object': 1, 'immobilizing': 3, 'puncture': 3, 'escape': 3}
    assert len(_by_key(built)) == len(built)  # (ns, id) unique
    for ns, grasp in (('immobilizing', result.immobilizing),
                      ('puncture', result.maximal.puncture), ('escape', result.escape)):
        assert _fingers(built, ns, 0) == [grasp.p1.tolist(), grasp.p2.tolist()]
    for marker in built:
        assert marker.header == _header()
        assert marker.action == Marker.ADD
        assert marker.pose.orientation.w == 1.0


def test_object_marker_is_the_mesh(caged):
    poly, _ = caged
    marker = markers.object_marker(_header(), poly.vertices, poly.faces)
    assert marker.type == Marker.TRIANGLE_LIST and (marker.ns, marker.id) == ('object', 0)
    assert len(marker.points) == 3 * poly.n_faces
    points = np.array([[p.x, p.y, p.z] for p in marker.points])
    np.testing.assert_array_equal(points, poly.vertices[poly.faces].reshape(-1, 3))
    assert (marker.scale.x, marker.scale.y, marker.scale.z) == (1.0, 1.0, 1.0)
    assert 0.0 < marker.color.a < 1.0


def test_grasp_markers_spheres_and_line(caged):
    _, result = caged
    grasp = result.immobilizing
    built = markers.grasp_markers(_header(), 'immobilizing', [grasp], SCALE)
    sphere1, sphere2, line = built
    assert [m.id for m in built] == [0, 1, 2]
    assert sphere1.type == sphere2.type == Marker.SPHERE and line.type == Marker.LINE_LIST
    for sphere, finger in ((sphere1, grasp.p1), (sphere2, grasp.p2)):
        assert _xyz(sphere.pose.position) == finger.tolist()
        assert sphere.scale.x == sphere.scale.y == sphere.scale.z == SCALE  # diameter, metres
    assert [_xyz(p) for p in line.points] == [grasp.p1.tolist(), grasp.p2.tolist()]
    assert line.scale.x == pytest.approx(SCALE * markers.LINE_WIDTH_FRACTION)
    # finger 2 is a darker shade of the same colour
    assert sphere2.color.g < sphere1.color.g and sphere2.color.a == sphere1.color.a


def test_each_namespace_is_drawn_in_a_colour_of_its_own(caged):
    poly, result = caged
    built = markers.result_markers(result, _header(), poly.vertices, poly.faces, SCALE)
    colours = {}
    for marker in built:
        finger2 = marker.type == Marker.SPHERE and marker.id % 3 == 1
        if not finger2:
            colours.setdefault(marker.ns, set()).add(
                (marker.color.r, marker.color.g, marker.color.b))
    assert all(len(c) == 1 for c in colours.values()), colours  # sphere 1 and line agree
    assert len({c.pop() for c in colours.values()}) == len(markers.NAMESPACES)


def test_several_grasps_get_consecutive_ids(caged):
    _, result = caged
    grasps = [result.immobilizing, result.escape, result.immobilizing]
    built = markers.grasp_markers(_header(), 'puncture', grasps, SCALE)
    assert [m.id for m in built] == list(range(9))
    assert _fingers(built, 'puncture', 1) == [result.escape.p1.tolist(),
                                              result.escape.p2.tolist()]


def test_not_caged_result_has_object_and_escape_only(not_caged):
    poly, result = not_caged
    built = markers.result_markers(result, _header(), poly.vertices, poly.faces, SCALE)
    assert sorted({m.ns for m in built}) == ['escape', 'object']
    assert _fingers(built, 'escape', 0) == [result.escape.p1.tolist(), result.escape.p2.tolist()]


def _grasp(d):
    return Grasp(np.array([0.0, 0.0, d / 2]), np.array([0.0, 0.0, -d / 2]), d, (0, 1),
                 ('vertex 0', 'vertex 1'), 'vertex-vertex', 0)


def test_every_distinct_caging_set_shows_its_puncture_once():
    q0 = _grasp(0.01)
    sets = [CagingSet(kind, 0.01, sigma, _grasp(sigma), [q0])
            for kind, sigma in [('initial', 0.02), ('intermediate', 0.03), ('maximal', 0.05)]]
    result = CagingResult(
        caged=True, requested={'p1': [0, 0, 0.006], 'p2': [0, 0, -0.006], 'distance': 0.012},
        immobilizing=q0, initial=sets[0], intermediate=sets[1:2], maximal=sets[2],
        escape=None, request_in='initial', steps=3, nodes_evaluated=3, pairs_evaluated=3,
        nodes_total=None, seconds=0.1, closed_list_openings=np.array([0.01, 0.02, 0.05]))
    grasps = markers.result_grasps(result)
    assert [g.distance for g in grasps['puncture']] == [0.02, 0.03, 0.05]
    assert grasps['immobilizing'] == [q0] and grasps['escape'] == []


def test_replacing_deletes_stale_ids(caged, not_caged):
    poly, first = caged
    built = markers.result_markers(first, _header(), poly.vertices, poly.faces, SCALE)
    array, keys = markers.replace_markers(built, set(), _header())
    assert array.markers == built  # nothing to delete the first time
    assert keys == set(_by_key(built))

    poly2, second = not_caged
    header2 = _header('bench')
    built2 = markers.result_markers(second, header2, poly2.vertices, poly2.faces, SCALE)
    array2, keys2 = markers.replace_markers(built2, keys, header2)
    deleted = [m for m in array2.markers if m.action == Marker.DELETE]
    assert {(m.ns, m.id) for m in deleted} == keys - keys2 == {
        ('immobilizing', 0), ('immobilizing', 1), ('immobilizing', 2),
        ('puncture', 0), ('puncture', 1), ('puncture', 2)}
    assert array2.markers[len(deleted):] == built2  # deletions first, then the new markers
    for marker in deleted:
        assert marker.header == header2
    assert markers.count_by_namespace(array2) == {
        'immobilizing': (0, 3), 'puncture': (0, 3), 'object': (1, 0), 'escape': (3, 0)}
