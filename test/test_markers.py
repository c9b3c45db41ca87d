"""MarkerArray builder, from core results (no rclpy.init)."""

from cage_planner.core import plan_cage, Polyhedron
from cage_planner.core.planner import CagingResult, CagingSet, Grasp
from cage_planner.objects import bundled as bundled_meshes
from cage_planner.ros import markers
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header
from visualization_msgs.msg import Marker, MarkerArray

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
    assert counts == {'object': 1, 'immobilizing': 3, 'puncture': 3, 'escape': 3,
                      'escape_path': 3, 'explored': 1}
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
    assert len(marker.points) == 3 * len(poly.faces)   # the triangles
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
        finger2 = marker.id % 3 == 1 and marker.type in (Marker.SPHERE, Marker.LINE_STRIP)
        per_point = marker.type in (Marker.POINTS, Marker.SPHERE_LIST)  # colours of their own
        if not finger2 and not per_point:
            colours.setdefault(marker.ns, set()).add(
                (marker.color.r, marker.color.g, marker.color.b))
    assert all(len(c) == 1 for c in colours.values()), colours  # sphere 1 and line agree
    # every namespace but explored (coloured by opening) has a colour of its own
    assert len({c.pop() for c in colours.values()}) == len(markers.NAMESPACES) - 1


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


def test_replacing_clears_every_namespace_first(caged, not_caged):
    poly, first = caged
    built = markers.result_markers(first, _header(), poly.vertices, poly.faces, SCALE)
    array = markers.replace_markers(built, _header())
    n_ns = len(markers.NAMESPACES)
    assert array.markers[n_ns:] == built
    assert [(m.ns, m.action) for m in array.markers[:n_ns]] == [
        (ns, Marker.DELETEALL) for ns in markers.NAMESPACES]

    poly2, second = not_caged
    header2 = _header('bench')
    built2 = markers.result_markers(second, header2, poly2.vertices, poly2.faces, SCALE)
    array2 = markers.replace_markers(built2, header2)
    cleared = array2.markers[:n_ns]
    assert {m.action for m in cleared} == {Marker.DELETEALL}
    assert array2.markers[n_ns:] == built2  # the clearing first, then the new markers
    for marker in cleared:
        assert marker.header == header2
    assert markers.count_by_namespace(array2) == {
        'immobilizing': (0, 1), 'puncture': (0, 1), 'object': (1, 1), 'escape': (3, 1),
        'escape_path': (0, 1), 'explored': (0, 1)}


def test_escape_path_markers_follow_the_path(caged):
    poly, result = caged
    built = _by_key(markers.result_markers(result, _header(), poly.vertices, poly.faces, SCALE))
    strip1, strip2, spheres = (built['escape_path', k] for k in range(3))
    assert (strip1.type, strip2.type, spheres.type) == (
        Marker.LINE_STRIP, Marker.LINE_STRIP, Marker.SPHERE_LIST)
    assert [_xyz(p) for p in strip1.points] == [g.p1.tolist() for g in result.escape_path]
    assert [_xyz(p) for p in strip2.points] == [g.p2.tolist() for g in result.escape_path]
    assert spheres.points == strip1.points + strip2.points
    assert len(spheres.colors) == len(spheres.points)
    assert spheres.scale.x == pytest.approx(SCALE * markers.PATH_SPHERE_FRACTION)


def test_explored_points_are_the_closed_list_coloured_by_opening(caged):
    poly, result = caged
    built = _by_key(markers.result_markers(result, _header(), poly.vertices, poly.faces, SCALE))
    explored = built['explored', 0]
    k = result.steps
    assert explored.type == Marker.POINTS and len(explored.points) == 2 * k
    assert [_xyz(p) for p in explored.points[:k]] == result.closed_list_points[:, 0].tolist()
    assert [_xyz(p) for p in explored.points[k:]] == result.closed_list_points[:, 1].tolist()
    colors = [(c.r, c.g, c.b) for c in explored.colors[:k]]
    assert colors == [(c.r, c.g, c.b) for c in explored.colors[k:]]  # one colour per node
    d = result.closed_list_openings
    top, bottom = int(np.argmax(d)), int(np.argmin(np.abs(d - result.immobilizing.distance)))
    assert colors[top] == pytest.approx(markers.RAMP[-1], abs=1e-6)  # the highest: red
    assert colors[bottom] == pytest.approx(markers.RAMP[0], abs=1e-6)  # sigma_0: blue


def test_explored_is_strided_beyond_its_cap():
    n = markers.MAX_EXPLORED + 7  # any count above the cap
    points = np.zeros((n, 2, 3))
    built = markers.explored_markers(_header(), points, np.linspace(0.0, 1.0, n), None, SCALE)
    assert len(built[0].points) == 2 * markers.MAX_EXPLORED


def test_not_caged_result_has_no_path_or_explored_markers(not_caged):
    poly, result = not_caged
    built = markers.result_markers(result, _header(), poly.vertices, poly.faces, SCALE)
    assert not {m.ns for m in built} & {markers.NS_ESCAPE_PATH, markers.NS_EXPLORED}


@pytest.mark.parametrize('frame', ['', 'a', 'ab', 'abc', 'abcd', 'world', 'base_link_12'])
def test_serialized_array_is_the_array_with_the_objects_corners(caged, not_caged, frame):
    """serialize_replacing: the message serialize_message gives, corners spliced from a cache."""
    for poly, result in (caged, not_caged):
        header = _header(frame)
        corners = markers.ObjectPoints(poly.vertices, poly.faces)
        assert corners.points == markers.object_points(poly.vertices, poly.faces)
        full = markers.result_markers(result, header, poly.vertices, poly.faces, SCALE,
                                      corners.points)
        expected = deserialize_message(serialize_message(markers.replace_markers(full, header)),
                                       MarkerArray)
        standin = markers.result_markers(result, header, poly.vertices, poly.faces, SCALE,
                                         markers.standin_points())
        data = markers.serialize_replacing(standin, header, corners)
        assert standin[0].points == markers.standin_points()  # spliced, not the fallback
        assert deserialize_message(data, MarkerArray) == expected
        assert len(expected.markers[len(markers.NAMESPACES)].points) == 3 * len(poly.faces)


def test_serialized_array_without_the_standin_is_serialized_whole(caged):
    poly, result = caged
    header = _header()
    corners = markers.ObjectPoints(poly.vertices, poly.faces)
    full = markers.result_markers(result, header, poly.vertices, poly.faces, SCALE, corners)
    data = markers.serialize_replacing(full, header, corners)
    assert deserialize_message(data, MarkerArray) == deserialize_message(
        serialize_message(markers.replace_markers(full, header)), MarkerArray)
