"""
RViz markers of a caging result (visualization_msgs/MarkerArray).

One namespace per kind of marker (:data:`NAMESPACES`):

* ``object``: the mesh as one TRIANGLE_LIST (id 0), translucent grey;
* ``immobilizing``: the immobilizing grasp(s), green;
* ``puncture``: the puncture grasp of each caging set, orange;
* ``escape``: the grasp where the object escapes, magenta.

A grasp ``k`` of a namespace is three markers: ids ``3k`` and ``3k + 1`` are
SPHEREs at finger 1 and finger 2 (finger 2 a darker shade), id ``3k + 2`` a
LINE_LIST joining them. ``scale`` is absolute, in metres: the sphere
diameter; lines are ``scale / 4`` wide. Every marker carries the result's
frame_id and stamp.

A new result replaces the previous one: :func:`replace_markers` prefixes
the new markers with a DELETE for every (namespace, id) published before
and not re-published now, so no stale marker lingers when an array shrinks
(e.g. a caged result followed by a non-caged one).

Pure functions on message objects: no ``rclpy.init`` needed.
"""

from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from .conversions import result_grasps

NS_OBJECT = 'object'
NS_IMMOBILIZING = 'immobilizing'
NS_PUNCTURE = 'puncture'
NS_ESCAPE = 'escape'
NAMESPACES = (NS_OBJECT, NS_IMMOBILIZING, NS_PUNCTURE, NS_ESCAPE)

#: RGBA of each namespace (finger 2 spheres are drawn at FINGER2_SHADE).
COLORS = {
    NS_OBJECT: (0.7, 0.7, 0.75, 0.5),
    NS_IMMOBILIZING: (0.1, 0.8, 0.2, 1.0),
    NS_PUNCTURE: (1.0, 0.55, 0.0, 1.0),
    NS_ESCAPE: (0.9, 0.1, 0.7, 1.0),
}
FINGER2_SHADE = 0.6
LINE_WIDTH_FRACTION = 0.25
MARKERS_PER_GRASP = 3


def _color(ns, shade=1.0):
    r, g, b, a = COLORS[ns]
    return ColorRGBA(r=r * shade, g=g * shade, b=b * shade, a=a)


def _marker(header, ns, marker_id, marker_type):
    marker = Marker(header=header, ns=ns, id=marker_id, type=marker_type, action=Marker.ADD)
    marker.pose.orientation.w = 1.0
    return marker


def object_marker(header, vertices, faces):
    """
    Build the object as one TRIANGLE_LIST marker (namespace ``object``, id 0).

    Parameters
    ----------
    header : std_msgs.msg.Header
        Frame and stamp of the marker.
    vertices : (n, 3) float
        Vertex positions, metres, in ``header.frame_id``.
    faces : (m, 3) int
        Vertex indices of each triangle.

    """
    marker = _marker(header, NS_OBJECT, 0, Marker.TRIANGLE_LIST)
    marker.scale.x = marker.scale.y = marker.scale.z = 1.0
    marker.color = _color(NS_OBJECT)
    marker.points = [Point(x=float(x), y=float(y), z=float(z))
                     for x, y, z in vertices[faces].reshape(-1, 3)]
    return marker


def grasp_markers(header, ns, pairs, scale):
    """
    Build finger spheres and grasp lines of FingerPairs in one namespace.

    Parameters
    ----------
    header : std_msgs.msg.Header
        Frame and stamp of the markers.
    ns : str
        One of :data:`NAMESPACES` other than ``object``.
    pairs : list of cage_planner_interfaces.msg.FingerPair
        The grasps, in ``header.frame_id``.
    scale : float
        Sphere diameter, metres.

    """
    markers = []
    for k, pair in enumerate(pairs):
        for finger, (point, shade) in enumerate(((pair.finger1, 1.0),
                                                 (pair.finger2, FINGER2_SHADE))):
            sphere = _marker(header, ns, MARKERS_PER_GRASP * k + finger, Marker.SPHERE)
            sphere.pose.position.x, sphere.pose.position.y, sphere.pose.position.z = (
                point.x, point.y, point.z)
            sphere.scale.x = sphere.scale.y = sphere.scale.z = float(scale)
            sphere.color = _color(ns, shade)
            markers.append(sphere)
        line = _marker(header, ns, MARKERS_PER_GRASP * k + 2, Marker.LINE_LIST)
        line.scale.x = float(scale) * LINE_WIDTH_FRACTION
        line.color = _color(ns)
        line.points = [pair.finger1, pair.finger2]
        markers.append(line)
    return markers


def caging_markers(header, vertices, faces, grasps, scale):
    """
    Build the markers of the object and of grasps.

    Parameters
    ----------
    header : std_msgs.msg.Header
        Frame and stamp of every marker.
    vertices, faces : (n, 3) float, (m, 3) int
        The object's mesh (see :func:`object_marker`).
    grasps : dict
        ``{namespace: [FingerPair, ...]}`` for the grasp namespaces.
    scale : float
        Sphere diameter, metres (see :func:`grasp_markers`).

    """
    markers = [object_marker(header, vertices, faces)]
    for ns in NAMESPACES[1:]:
        markers.extend(grasp_markers(header, ns, grasps.get(ns, ()), scale))
    return markers


def result_markers(result_msg, vertices, faces, scale):
    """
    Build the markers of a CagingResult message (its header, its grasps).

    Immobilizing grasp, the puncture grasp of every caging set (each once)
    and the escape, when present.
    """
    return caging_markers(result_msg.header, vertices, faces, result_grasps(result_msg), scale)


def replace_markers(markers, previous_keys, header):
    """
    Build a MarkerArray replacing previously published markers by ``markers``.

    Parameters
    ----------
    markers : list of Marker
        The new markers (all ADD).
    previous_keys : set of (str, int)
        ``(ns, id)`` of the markers the last array added.
    header : std_msgs.msg.Header
        Frame and stamp of the DELETE markers.

    Returns
    -------
    array : MarkerArray
        A DELETE for each stale key (sorted), then ``markers``.
    keys : set of (str, int)
        Keys ``array`` adds: the next call's ``previous_keys``.

    """
    keys = {(m.ns, m.id) for m in markers}
    deletions = [Marker(header=header, ns=ns, id=marker_id, action=Marker.DELETE)
                 for ns, marker_id in sorted(previous_keys - keys)]
    return MarkerArray(markers=deletions + list(markers)), keys


def count_by_namespace(array):
    """Count ``{ns: (added, deleted)}`` markers of a MarkerArray."""
    counts = {}
    for marker in array.markers:
        added, deleted = counts.get(marker.ns, (0, 0))
        if marker.action == Marker.ADD:
            added += 1
        elif marker.action == Marker.DELETE:
            deleted += 1
        counts[marker.ns] = (added, deleted)
    return counts
