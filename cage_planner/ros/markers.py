"""
RViz markers of a core caging result (visualization_msgs/MarkerArray).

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

Markers are built from what the core returned (:class:`cage_planner.core.Grasp`
finger points ``p1``, ``p2``), not read back from the CagingResult message.
Pure functions building message objects: no ``rclpy.init`` needed.
"""

from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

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


def _point(xyz):
    x, y, z = (float(v) for v in xyz)
    return Point(x=x, y=y, z=z)


def grasp_markers(header, ns, grasps, scale):
    """
    Build finger spheres and grasp lines of grasps in one namespace.

    Parameters
    ----------
    header : std_msgs.msg.Header
        Frame and stamp of the markers.
    ns : str
        One of :data:`NAMESPACES` other than ``object``.
    grasps : list of cage_planner.core.Grasp
        The grasps (anything with finger points ``p1``, ``p2``: (3,) float,
        metres, in ``header.frame_id``).
    scale : float
        Sphere diameter, metres.

    """
    markers = []
    for k, grasp in enumerate(grasps):
        fingers = (_point(grasp.p1), _point(grasp.p2))
        for finger, (point, shade) in enumerate(zip(fingers, (1.0, FINGER2_SHADE))):
            sphere = _marker(header, ns, MARKERS_PER_GRASP * k + finger, Marker.SPHERE)
            sphere.pose.position = point
            sphere.scale.x = sphere.scale.y = sphere.scale.z = float(scale)
            sphere.color = _color(ns, shade)
            markers.append(sphere)
        line = _marker(header, ns, MARKERS_PER_GRASP * k + 2, Marker.LINE_LIST)
        line.scale.x = float(scale) * LINE_WIDTH_FRACTION
        line.color = _color(ns)
        line.points = list(fingers)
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
        ``{namespace: [Grasp, ...]}`` for the grasp namespaces.
    scale : float
        Sphere diameter, metres (see :func:`grasp_markers`).

    """
    markers = [object_marker(header, vertices, faces)]
    for ns in NAMESPACES[1:]:
        markers.extend(grasp_markers(header, ns, grasps.get(ns, ()), scale))
    return markers


def result_grasps(result):
    """
    Return the grasps a core CagingResult shows, by marker namespace.

    Returns
    -------
    dict
        ``{"immobilizing": [Grasp], "puncture": [Grasp, ...], "escape":
        [Grasp]}``: the puncture grasp of each caging set (initial,
        intermediate, maximal; the initial set is the maximal one when there
        is one puncture, and counts once). Empty lists when absent.

    """
    sets = [result.initial, *result.intermediate]
    if result.maximal is not result.initial:
        sets.append(result.maximal)
    return {
        NS_IMMOBILIZING: [] if result.immobilizing is None else [result.immobilizing],
        NS_PUNCTURE: [s.puncture for s in sets if s is not None],
        NS_ESCAPE: [] if result.escape is None else [result.escape],
    }


def result_markers(result, header, vertices, faces, scale):
    """
    Build the markers of a core CagingResult on its object.

    Immobilizing grasp, the puncture grasp of every caging set (each once)
    and the escape, when present (:func:`result_grasps`); ``header`` is the
    result message's.
    """
    return caging_markers(header, vertices, faces, result_grasps(result), scale)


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
