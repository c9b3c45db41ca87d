"""
RViz markers of a core caging result (visualization_msgs/MarkerArray).

One namespace per kind of marker (:data:`NAMESPACES`):

* ``object``: the mesh as one TRIANGLE_LIST (id 0), translucent grey;
* ``immobilizing``: the immobilizing grasp(s), green;
* ``puncture``: the puncture grasp of each caging set, orange;
* ``escape``: the grasp where the object escapes, magenta;
* ``escape_path``: the way out the search found (``result.escape_path``:
  the search tree from the immobilizing grasp over the maximal set's
  puncture to the escape): id 0 a LINE_STRIP through finger 1's points,
  id 1 one through finger 2's (darker), id 2 a SPHERE_LIST of both (half
  the finger sphere diameter), cyan;
* ``explored``: the contacts the search explored (the paper's Figs. 1-2):
  id 0, POINTS at both fingers of every closed-list node, each coloured by
  its node's opening (blue at sigma_0 through green and yellow to red at
  the largest), at most :data:`MAX_EXPLORED` nodes (evenly strided).

A grasp ``k`` of a namespace is three markers: ids ``3k`` and ``3k + 1`` are
SPHEREs at finger 1 and finger 2 (finger 2 a darker shade), id ``3k + 2`` a
LINE_LIST joining them. ``scale`` is absolute, in metres: the sphere
diameter; lines are ``scale / 4`` wide. Every marker carries the result's
frame_id and stamp.

A new result replaces the previous one: :func:`replace_markers` prefixes
the new markers with a DELETEALL for every namespace of :data:`NAMESPACES`
(rviz2 scopes a DELETEALL with an ``ns`` to that namespace; a consumer that
clears everything on any DELETEALL still ends with the new markers, which
all come after), so no stale marker lingers when an array shrinks (e.g. a
caged result followed by a non-caged one, a shorter escape path).

Markers are built from what the core returned (:class:`cage_planner.core.Grasp`
finger points ``p1``, ``p2``), not read back from the CagingResult message.
Pure functions building message objects: no ``rclpy.init`` needed (rclpy
itself is imported only to serialise, by :func:`serialize_replacing`).

Serialising the object's TRIANGLE_LIST is most of a MarkerArray's cost (every
Point goes through Python property getters: 2,016 corners of a 672-face
mesh took 1.6 ms of a 2.2 ms array). :class:`ObjectPoints` keeps an object's
corners once as CDR doubles too, and :func:`serialize_replacing` serialises
the array with a one-point :data:`STANDIN` in the object marker and splices
the cached doubles in: the same bytes as ``serialize_message`` of the array
with the corners, for a fraction of the cost (test_markers checks them).
"""

import functools
import struct
import threading

from geometry_msgs.msg import Point
import numpy as np
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

NS_OBJECT = 'object'
NS_IMMOBILIZING = 'immobilizing'
NS_PUNCTURE = 'puncture'
NS_ESCAPE = 'escape'
NS_ESCAPE_PATH = 'escape_path'
NS_EXPLORED = 'explored'
#: The grasp namespaces (three markers per grasp), after ``object``.
GRASP_NAMESPACES = (NS_IMMOBILIZING, NS_PUNCTURE, NS_ESCAPE)
NAMESPACES = (NS_OBJECT, *GRASP_NAMESPACES, NS_ESCAPE_PATH, NS_EXPLORED)

#: Closed-list nodes drawn in ``explored`` at most (a larger closed list is
#: strided evenly: 20,000 nodes are 40,000 points, about 1.3 MB of marker).
MAX_EXPLORED = 20_000

#: Escape-path spheres are this fraction of ``scale``; explored points too.
PATH_SPHERE_FRACTION = 0.5
EXPLORED_POINT_FRACTION = 0.3

#: The opening colour ramp of ``explored``: RGB stops from low to high.
RAMP = ((0.1, 0.2, 0.9), (0.1, 0.8, 0.3), (0.95, 0.85, 0.1), (0.9, 0.1, 0.1))

#: RGBA of each namespace (finger 2 spheres are drawn at FINGER2_SHADE).
COLORS = {
    NS_OBJECT: (0.7, 0.7, 0.75, 0.5),
    NS_IMMOBILIZING: (0.1, 0.8, 0.2, 1.0),
    NS_PUNCTURE: (1.0, 0.55, 0.0, 1.0),
    NS_ESCAPE: (0.9, 0.1, 0.7, 1.0),
    NS_ESCAPE_PATH: (0.0, 0.8, 0.9, 1.0),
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


def object_points(vertices, faces) -> list:
    """Return the triangle corners of a mesh as Points (3 a triangle) for :func:`object_marker`."""
    return [Point(x=x, y=y, z=z) for x, y, z in _corners(vertices, faces).tolist()]


def _corners(vertices, faces):
    return np.asarray(vertices, dtype=float)[faces].reshape(-1, 3)


class ObjectPoints:
    """
    The object marker's triangle corners of one mesh, kept for every array that shows it.

    ``points`` (list of Point, built on first use) is what
    :func:`object_marker` takes; ``count`` and ``doubles`` (the corners as
    little-endian float64 bytes, x y z per corner: their CDR form) are what
    :func:`serialize_replacing` splices into a serialised MarkerArray.
    """

    def __init__(self, vertices, faces):
        corners = _corners(vertices, faces)
        self.count = len(corners)
        self.doubles = corners.astype('<f8').tobytes()
        self._corners = corners

    @functools.cached_property
    def points(self) -> list:
        """Return the corners as Points (:func:`object_points`)."""
        return [Point(x=x, y=y, z=z) for x, y, z in self._corners.tolist()]


def object_marker(header, vertices, faces, points=None):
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
    points : list of Point or ObjectPoints, optional
        ``object_points(vertices, faces)`` computed before (the node keeps
        them per stored object: building them is most of a marker's cost).

    """
    marker = _marker(header, NS_OBJECT, 0, Marker.TRIANGLE_LIST)
    marker.scale.x = marker.scale.y = marker.scale.z = 1.0
    marker.color = _color(NS_OBJECT)
    if isinstance(points, ObjectPoints):
        points = points.points
    marker.points = object_points(vertices, faces) if points is None else points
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


def caging_markers(header, vertices, faces, grasps, scale, points=None):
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
    points : list of Point, optional
        The object's triangle corners, built before (:func:`object_points`).

    """
    markers = [object_marker(header, vertices, faces, points)]
    for ns in GRASP_NAMESPACES:
        markers.extend(grasp_markers(header, ns, grasps.get(ns, ()), scale))
    return markers


def escape_path_markers(header, path, scale):
    """
    Build the ``escape_path`` markers: a LINE_STRIP per finger and a SPHERE_LIST of both.

    Parameters
    ----------
    header : std_msgs.msg.Header
        Frame and stamp of the markers.
    path : list of cage_planner.core.Grasp
        ``result.escape_path`` (finger points ``p1``, ``p2``, metres); no
        marker when it has fewer than two grasps.
    scale : float
        Finger sphere diameter, metres: lines are a quarter of it wide,
        the path's spheres half of it.

    """
    if len(path) < 2:
        return []
    strips = []
    for finger, shade in ((0, 1.0), (1, FINGER2_SHADE)):
        strip = _marker(header, NS_ESCAPE_PATH, finger, Marker.LINE_STRIP)
        strip.scale.x = float(scale) * LINE_WIDTH_FRACTION
        strip.color = _color(NS_ESCAPE_PATH, shade)
        strip.points = [_point(g.p2 if finger else g.p1) for g in path]
        strips.append(strip)
    spheres = _marker(header, NS_ESCAPE_PATH, 2, Marker.SPHERE_LIST)
    spheres.scale.x = spheres.scale.y = spheres.scale.z = float(scale) * PATH_SPHERE_FRACTION
    spheres.color = _color(NS_ESCAPE_PATH)
    spheres.points = strips[0].points + strips[1].points
    spheres.colors = ([_color(NS_ESCAPE_PATH)] * len(path)
                      + [_color(NS_ESCAPE_PATH, FINGER2_SHADE)] * len(path))
    return strips + [spheres]


def opening_colors(openings, low, high):
    """
    Colour openings on the :data:`RAMP` from ``low`` (blue) to ``high`` (red).

    Returns
    -------
    (k, 3) float
        RGB in [0, 1]; openings outside ``[low, high]`` are clipped.

    """
    openings = np.asarray(openings, dtype=float)
    span = high - low
    t = np.clip((openings - low) / span, 0.0, 1.0) if span > 0 else np.zeros(len(openings))
    stops = np.asarray(RAMP)
    position = t * (len(stops) - 1)
    index = np.minimum(position.astype(int), len(stops) - 2)
    frac = (position - index)[:, None]
    return stops[index] * (1.0 - frac) + stops[index + 1] * frac


def explored_markers(header, points, openings, sigma_0, scale):
    """
    Build the ``explored`` marker: POINTS at the closed list's fingers, coloured by opening.

    Parameters
    ----------
    header : std_msgs.msg.Header
        Frame and stamp of the marker.
    points : (k, 2, 3) float
        ``result.closed_list_points``: finger 1 and finger 2 of each node.
    openings : (k,) float
        ``result.closed_list_openings``.
    sigma_0 : float or None
        Bottom of the colour ramp (the immobilizing grasp's opening); None:
        the smallest opening. The top is the largest opening.
    scale : float
        Finger sphere diameter, metres: points are 0.3 of it.

    """
    points = np.asarray(points, dtype=float).reshape(-1, 2, 3)
    openings = np.asarray(openings, dtype=float)
    if len(points) == 0 or len(points) != len(openings):
        return []
    if len(points) > MAX_EXPLORED:
        keep = np.linspace(0, len(points) - 1, MAX_EXPLORED).astype(int)
        points, openings = points[keep], openings[keep]
    low = float(openings.min()) if sigma_0 is None else float(sigma_0)
    rgb = opening_colors(openings, low, float(openings.max()))
    marker = _marker(header, NS_EXPLORED, 0, Marker.POINTS)
    marker.scale.x = marker.scale.y = float(scale) * EXPLORED_POINT_FRACTION
    marker.color = ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)
    marker.points = [_point(p) for p in np.concatenate([points[:, 0], points[:, 1]])]
    colors = [ColorRGBA(r=float(r), g=float(g), b=float(b), a=1.0) for r, g, b in rgb]
    marker.colors = colors + colors
    return [marker]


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


def result_markers(result, header, vertices, faces, scale, points=None):
    """
    Build the markers of a core CagingResult on its object.

    Immobilizing grasp, the puncture grasp of every caging set (each once)
    and the escape, when present (:func:`result_grasps`), the escape path
    and the explored contacts; ``header`` gives the object's frame and stamp;
    ``points`` as in :func:`caging_markers`.
    """
    sigma_0 = None if result.immobilizing is None else result.immobilizing.distance
    return (caging_markers(header, vertices, faces, result_grasps(result), scale, points)
            + escape_path_markers(header, result.escape_path, scale)
            + explored_markers(header, result.closed_list_points, result.closed_list_openings,
                               sigma_0, scale))


def replace_markers(markers, header, namespaces=NAMESPACES):
    """
    Build a MarkerArray replacing every marker published before by ``markers``.

    Parameters
    ----------
    markers : list of Marker
        The new markers (all ADD).
    header : std_msgs.msg.Header
        Frame and stamp of the DELETEALL markers (the object's).
    namespaces : sequence of str
        The namespaces to clear: every one the node publishes.

    Returns
    -------
    MarkerArray
        A DELETEALL per namespace, then ``markers``.

    """
    clear = [Marker(header=header, ns=ns, id=0, action=Marker.DELETEALL) for ns in namespaces]
    return MarkerArray(markers=clear + list(markers))


#: Coordinates no mesh has (metres): the one point the object marker carries
#: in an array given to :func:`serialize_replacing`, found there by value.
STANDIN = (-1.2345678901234567e300, 8.765432109876543e-300, -3.0e299)
_STANDIN_CDR = struct.pack('<3d', *STANDIN)
#: Encapsulation of a little-endian CDR stream (what the splice handles).
_CDR_LE = b'\x00\x01'

_gaps = {}              # frame_id -> bytes from the points' count to the first point (4 or 8)
_gaps_lock = threading.Lock()
_MAX_GAPS = 256


def standin_points():
    """Return the object marker's points for :func:`serialize_replacing`: the STANDIN alone."""
    x, y, z = STANDIN
    return [Point(x=x, y=y, z=z)]


def serialize_replacing(markers, header, object_points):
    """
    Serialise ``replace_markers(markers, header)`` with the object's corners from a cache.

    Parameters
    ----------
    markers : list of Marker
        As for :func:`replace_markers`; ``markers[0]`` is the object marker
        built with ``points=standin_points()`` (:func:`object_marker`,
        ``header``'s frame).
    header : std_msgs.msg.Header
        Frame and stamp of the DELETEALL markers (the object's).
    object_points : ObjectPoints
        The object's corners.

    Returns
    -------
    bytes
        What ``rclpy.serialization.serialize_message`` gives for the same
        array with ``object_points.points`` as the object marker's points (a
        Publisher publishes these bytes as that message).

    Notes
    -----
    The array is serialised with the one stand-in point; the bytes from its
    sequence length to its first point depend only on what comes before
    (the DELETEALLs and the object marker, all in ``header``'s frame), so
    they are found once per frame (:func:`_gap`, verified by deserialising a
    probe). Anything unexpected (the stand-in not found exactly once, a
    big-endian stream, another count) serialises the full array instead.

    """
    from rclpy.serialization import serialize_message  # here: building markers needs no rclpy

    obj = markers[0]
    array = replace_markers(markers, header)
    data = serialize_message(array)
    at = data.find(_STANDIN_CDR)
    gap = _gap(header) if at > 0 else None
    if (gap is not None and data[:2] == _CDR_LE and data.find(_STANDIN_CDR, at + 1) < 0
            and data[at - gap:at - gap + 4] == b'\x01\x00\x00\x00'):
        return b''.join((data[:at - gap], struct.pack('<I', object_points.count),
                         data[at - gap + 4:at], object_points.doubles, data[at + 24:]))
    obj.points = object_points.points   # the stand-in is the caller's marker: the full one
    return serialize_message(array)


def _gap(header):
    """Return the bytes from the object points' count to the first point (None: unknown)."""
    from rclpy.serialization import deserialize_message, serialize_message

    frame = header.frame_id
    with _gaps_lock:
        if frame in _gaps:
            return _gaps[frame]
    probe_header = type(header)(frame_id=frame)
    gap = None
    arrays = []
    for n in (1, 2):
        obj = object_marker(probe_header, None, None, standin_points() * n)
        arrays.append(replace_markers([obj], probe_header))
    one, two = (serialize_message(a) for a in arrays)
    at = one.find(_STANDIN_CDR)
    for candidate in (4, 8):
        count = at - candidate
        if at <= 0 or one[count:count + 4] != struct.pack('<I', 1) or (
                two[count:count + 4] != struct.pack('<I', 2)):
            continue
        spliced = b''.join((one[:count], struct.pack('<I', 2), one[count + 4:at],
                            _STANDIN_CDR * 2, one[at + 24:]))
        try:  # decoded, the same message as the serialised two-point array
            kind = type(arrays[1])
            if deserialize_message(spliced, kind) == deserialize_message(two, kind):
                gap = candidate
                break
        except Exception:  # noqa: B902  not this candidate
            continue
    with _gaps_lock:
        if len(_gaps) >= _MAX_GAPS:
            _gaps.clear()
        _gaps[frame] = gap
    return gap


def count_by_namespace(array):
    """Count ``{ns: (added, deleted)}`` markers of a MarkerArray."""
    counts = {}
    for marker in array.markers:
        added, deleted = counts.get(marker.ns, (0, 0))
        if marker.action == Marker.ADD:
            added += 1
        elif marker.action in (Marker.DELETE, Marker.DELETEALL):
            deleted += 1
        counts[marker.ns] = (added, deleted)
    return counts
