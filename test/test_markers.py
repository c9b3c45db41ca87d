"""MarkerArray builder, on plain message objects (no rclpy.init)."""

from cage_planner.core import plan_cage, Polyhedron
from cage_planner.objects import bundled as bundled_meshes
from cage_planner.ros import conversions, markers
import numpy as np
import pytest
from std_msgs.msg import Header
from visualization_msgs.msg import Marker

SCALE = 0.004


def _result_msg(name, frame='table'):
    poly = Polyhedron.from_trimesh(bundled_meshes.load(name))
    result = plan_cage(poly, *bundled_meshes.BUNDLED[name].demo_grasp)
    header = Header(frame_id=frame)
    header.stamp.sec, header.stamp.nanosec = 7, 8
    return poly, conversions.result_to_msg(result, header, name, poly)


@pytest.fixture(scope='module')
def caged():
    return _result_msg('crossed_grooves')


@pytest.fixture(scope='module')
def not_caged():
    return _result_msg('convex_generic')


def _by_key(marker_list):
    return {(m.ns, m.id): m for m in marker_list}


def test_caged_result_has_every_namespace(caged):
    poly, msg = caged
    built = markers.result_markers(msg, poly.vertices, poly.faces, SCALE)
    counts = {ns: sum(m.ns == ns for m in built) for ns in markers.NAMESPACES}
    assert counts == {'object': 1, 'immobilizing': 3, 'puncture': 3, 'escape': 3}
    assert len(_by_key(built)) == len(built)  # (ns, id) unique
    for marker in built:
        assert marker.header.frame_id == 'table'
        assert (marker.header.stamp.sec, marker.header.stamp.nanosec) == (7, 8)
        assert marker.action == Marker.ADD
        assert marker.pose.orientation.w == 1.0


def test_object_marker_is_the_mesh(caged):
    poly, msg = caged
    marker = markers.object_marker(msg.header, poly.vertices, poly.faces)
    assert marker.type == Marker.TRIANGLE_LIST and (marker.ns, marker.id) == ('object', 0)
    assert len(marker.points) == 3 * poly.n_faces
    points = np.array([[p.x, p.y, p.z] for p in marker.points])
    np.testing.assert_array_equal(points, poly.vertices[poly.faces].reshape(-1, 3))
    assert (marker.scale.x, marker.scale.y, marker.scale.z) == (1.0, 1.0, 1.0)
    assert 0.0 < marker.color.a < 1.0


def test_grasp_markers_spheres_and_line(caged):
    _, msg = caged
    built = markers.grasp_markers(msg.header, 'immobilizing', [msg.grasp], SCALE)
    sphere1, sphere2, line = built
    assert [m.id for m in built] == [0, 1, 2]
    assert sphere1.type == sphere2.type == Marker.SPHERE and line.type == Marker.LINE_LIST
    for sphere, finger in ((sphere1, msg.grasp.finger1), (sphere2, msg.grasp.finger2)):
        position = sphere.pose.position
        assert (position.x, position.y, position.z) == (finger.x, finger.y, finger.z)
        assert sphere.scale.x == sphere.scale.y == sphere.scale.z == SCALE  # diameter, metres
    assert line.points == [msg.grasp.finger1, msg.grasp.finger2]
    assert line.scale.x == pytest.approx(SCALE * markers.LINE_WIDTH_FRACTION)
    # finger 2 is a darker shade of the same colour
    assert sphere2.color.g < sphere1.color.g and sphere2.color.a == sphere1.color.a


def test_namespaces_have_distinct_colours():
    rgb = {ns: markers.COLORS[ns][:3] for ns in markers.NAMESPACES}
    assert len(set(rgb.values())) == len(markers.NAMESPACES)


def test_several_grasps_get_consecutive_ids(caged):
    _, msg = caged
    built = markers.grasp_markers(msg.header, 'puncture', [msg.grasp, msg.escape, msg.grasp],
                                  SCALE)
    assert [m.id for m in built] == list(range(9))


def test_not_caged_result_has_object_and_escape_only(not_caged):
    poly, msg = not_caged
    built = markers.result_markers(msg, poly.vertices, poly.faces, SCALE)
    assert sorted({m.ns for m in built}) == ['escape', 'object']


def test_replacing_deletes_stale_ids(caged, not_caged):
    poly, first = caged
    built = markers.result_markers(first, poly.vertices, poly.faces, SCALE)
    array, keys = markers.replace_markers(built, set(), first.header)
    assert array.markers == built  # nothing to delete the first time
    assert keys == set(_by_key(built))

    poly2, second = not_caged
    built2 = markers.result_markers(second, poly2.vertices, poly2.faces, SCALE)
    array2, keys2 = markers.replace_markers(built2, keys, second.header)
    deleted = [m for m in array2.markers if m.action == Marker.DELETE]
    assert {(m.ns, m.id) for m in deleted} == keys - keys2 == {
        ('immobilizing', 0), ('immobilizing', 1), ('immobilizing', 2),
        ('puncture', 0), ('puncture', 1), ('puncture', 2)}
    assert array2.markers[len(deleted):] == built2  # deletions first, then the new markers
    for marker in deleted:
        assert marker.header == second.header
    assert markers.count_by_namespace(array2) == {
        'immobilizing': (0, 3), 'puncture': (0, 3), 'object': (1, 0), 'escape': (3, 0)}
