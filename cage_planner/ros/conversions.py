"""
Conversions between cage_planner_interfaces messages and the caging core.

Messages in, numpy arrays out (:func:`mesh_msg_to_arrays`,
:func:`point_to_array`); core results in, messages out, once
(:func:`result_to_msg`, :func:`caging_set_to_msg`,
:func:`grasp_to_finger_pair`, :func:`tunnel_to_msg`,
:func:`ranked_cages_to_msgs`, :func:`progress_to_feedback`). The node never
reads its messages back; a client that holds only a CagingResult message
turns it into the core's JSON form with :func:`result_msg_to_dict`. Nothing
here needs ``rclpy.init``: the functions take and return plain message objects,
so they are tested without a ROS context.

Conventions: lengths in metres, points in the ``header.frame_id`` of the
enclosing message; feature indices are local to their kind (vertex ``i``,
edge ``j`` of ``Polyhedron.edges``, triangle ``k``), as ``Polyhedron``
numbers them after validation.
"""

from cage_planner_interfaces.action import PlanCage
from cage_planner_interfaces.msg import CagingResult, CagingSet, FingerPair, ObjectMesh, Tunnel
from geometry_msgs.msg import Point
import numpy as np
from shape_msgs.msg import Mesh, MeshTriangle

from ..core.polyhedron import KIND_NAMES

#: CagingSet.kind constant of each core caging-set kind.
SET_KINDS = {
    'initial': CagingSet.INITIAL,
    'intermediate': CagingSet.INTERMEDIATE,
    'maximal': CagingSet.MAXIMAL,
}


# --------------------------------------------------------------- messages in
def mesh_msg_to_arrays(msg):
    """
    Convert an ObjectMesh (or a bare shape_msgs/Mesh) to vertex and face arrays.

    Parameters
    ----------
    msg : cage_planner_interfaces.msg.ObjectMesh or shape_msgs.msg.Mesh
        The mesh message; nothing is validated here.

    Returns
    -------
    vertices : (n, 3) float
        Metres, in the message's frame.
    faces : (m, 3) int
        Vertex indices per triangle, as sent (validation is the core's job).

    """
    mesh = msg.mesh if isinstance(msg, ObjectMesh) else msg
    vertices = np.array([(p.x, p.y, p.z) for p in mesh.vertices],
                        dtype=np.float64).reshape(-1, 3)
    faces = np.array([t.vertex_indices for t in mesh.triangles],
                     dtype=np.int64).reshape(-1, 3)
    return vertices, faces


def point_to_array(point):
    """Convert a geometry_msgs/Point to a (3,) float array."""
    return np.array([point.x, point.y, point.z], dtype=np.float64)


# -------------------------------------------------------------- messages out
def array_to_point(xyz):
    """Convert a (3,) sequence of floats to a geometry_msgs/Point."""
    x, y, z = (float(v) for v in xyz)
    return Point(x=x, y=y, z=z)


def arrays_to_mesh_msg(vertices, faces, header=None, object_id=''):
    """Build an ObjectMesh from ``vertices (n, 3) float`` and ``faces (m, 3) int``."""
    msg = ObjectMesh(id=object_id)
    if header is not None:
        msg.header = header
    msg.mesh = Mesh(
        vertices=[array_to_point(v) for v in np.asarray(vertices, dtype=np.float64)],
        triangles=[MeshTriangle(vertex_indices=[int(i) for i in f])
                   for f in np.asarray(faces)])
    return msg


def grasp_to_finger_pair(grasp, poly=None):
    """
    Convert a core Grasp to a FingerPair.

    Parameters
    ----------
    grasp : cage_planner.core.Grasp
        Finger points, opening, contact type and global feature ids.
    poly : cage_planner.core.Polyhedron, optional
        The grasp's polyhedron: kinds and local indices come from
        ``poly.feature_kind`` and ``poly.local_index`` of the global feature
        ids. Without it they are read from the grasp's labels
        (``"edge 12"``), which the core writes from the same two functions.

    """
    pair = FingerPair(
        finger1=array_to_point(grasp.p1), finger2=array_to_point(grasp.p2),
        opening=float(grasp.distance), contact_type=grasp.contact_type)
    if poly is not None:
        kinds = [KIND_NAMES[int(poly.feature_kind(fid))] for fid in grasp.feature_ids]
        indices = [poly.local_index(fid) for fid in grasp.feature_ids]
        _set_features(pair, kinds, indices)
    else:
        _set_labels(pair, grasp.features)
    return pair


def grasp_dict_to_finger_pair(grasp):
    """Convert a grasp in the JSON form (``Grasp.to_dict()``) to a FingerPair."""
    pair = FingerPair(
        finger1=array_to_point(grasp['p1']), finger2=array_to_point(grasp['p2']),
        opening=float(grasp['distance']), contact_type=grasp['contact_type'])
    _set_labels(pair, grasp['features'])
    return pair


def _set_labels(pair, labels):
    """Set the feature kinds and indices of ``pair`` from labels like ``"edge 12"``."""
    kinds, indices = zip(*(label.split() for label in labels))
    _set_features(pair, kinds, [int(index) for index in indices])


def _set_features(pair, kinds, indices):
    pair.feature1_kind, pair.feature2_kind = kinds
    pair.feature1_index, pair.feature2_index = indices


def requested_finger_pair(requested):
    """
    Convert the requested placement (``CagingResult.requested``) to a FingerPair.

    Free fingers: ``contact_type`` and the feature kinds are empty.
    """
    return FingerPair(finger1=array_to_point(requested['p1']),
                      finger2=array_to_point(requested['p2']),
                      opening=float(requested['distance']))


def caging_set_to_msg(caging_set, poly=None):
    """
    Convert a core CagingSet to a CagingSet message.

    ``min_opening`` is sigma_0, ``max_opening`` sigma (the exclusive upper
    bound, the opening of the puncture grasp).
    """
    return CagingSet(
        kind=SET_KINDS[caging_set.kind],
        min_opening=float(caging_set.sigma_0),
        max_opening=float(caging_set.sigma),
        puncture=grasp_to_finger_pair(caging_set.puncture, poly),
        immobilizing_grasps=[grasp_to_finger_pair(g, poly) for g in caging_set.immobilizing])


def tunnel_to_msg(tunnel):
    """
    Convert a tunnel report of a core CagingResult (``result.tunnels[k]``) to a Tunnel.

    ``hit`` is a sequence of at most one point: empty when the fingers met.
    """
    msg = Tunnel(start=grasp_dict_to_finger_pair(tunnel['start']),
                 end=grasp_dict_to_finger_pair(tunnel['end']),
                 moved_finger=int(tunnel['moved_finger']),
                 fingers_meet=bool(tunnel['fingers_meet']))
    if tunnel['hit'] is not None:
        msg.hit = [array_to_point(tunnel['hit'])]
    return msg


def result_to_msg(result, header, object_id, poly=None):
    """
    Convert a core CagingResult to a CagingResult message.

    Parameters
    ----------
    result : cage_planner.core.CagingResult
        What :func:`cage_planner.core.plan_cage` returned.
    header : std_msgs.msg.Header
        Frame of the object's mesh and the stamp of the answer.
    object_id : str
        Id of the object (``ObjectMesh.id``).
    poly : cage_planner.core.Polyhedron, optional
        See :func:`grasp_to_finger_pair`.

    Notes
    -----
    When the object is not caged, ``grasp``, ``initial`` and ``maximal`` are
    default (all-zero) messages and ``intermediate`` is empty; ``escape`` is
    a default message when the result has none (its ``contact_type`` is
    then ""). With a single puncture ``initial`` and ``maximal`` hold the
    same set (kinds INITIAL and MAXIMAL). ``nodes_total`` is 0 when the core
    did not count the graph; ``request_in`` is "" when the core's is None.

    """
    msg = CagingResult(header=header, object_id=object_id, caged=bool(result.caged))
    msg.requested = requested_finger_pair(result.requested)
    if result.immobilizing is not None:
        msg.grasp = grasp_to_finger_pair(result.immobilizing, poly)
    if result.initial is not None:
        msg.initial = caging_set_to_msg(result.initial, poly)
    msg.intermediate = [caging_set_to_msg(s, poly) for s in result.intermediate]
    if result.maximal is not None:
        msg.maximal = caging_set_to_msg(result.maximal, poly)
        msg.maximal.kind = CagingSet.MAXIMAL
    if result.escape is not None:
        msg.escape = grasp_to_finger_pair(result.escape, poly)
    msg.steps = int(result.steps)
    msg.nodes_evaluated = int(result.nodes_evaluated)
    msg.nodes_total = 0 if result.nodes_total is None else int(result.nodes_total)
    msg.closed_list_openings = np.asarray(result.closed_list_openings, dtype=np.float64).tolist()
    msg.planning_time = float(result.seconds)
    msg.request_in = result.request_in or ''
    msg.pairs_evaluated = int(result.pairs_evaluated)
    msg.immobilizing_steps = [int(p) for p in result.minima_steps]
    msg.puncture_steps = [int(p) for p in result.puncture_steps]
    msg.tunnels = [tunnel_to_msg(t) for t in result.tunnels]
    msg.escape_path = [grasp_to_finger_pair(g, poly) for g in result.escape_path]
    return msg


def progress_to_feedback(info, elapsed):
    """
    Convert a progress dict of ``plan_cage(progress=)`` to PlanCage feedback.

    Parameters
    ----------
    info : dict
        ``{"steps", "nodes_evaluated", "level", "best_sigma", ...}``.
    elapsed : float
        Seconds since the goal was accepted (the node's clock, not the
        worker's: the wait for a worker counts).

    """
    return PlanCage.Feedback(steps=int(info['steps']),
                             nodes_evaluated=int(info['nodes_evaluated']),
                             level=float(info['level']), best_sigma=float(info['best_sigma']),
                             elapsed=float(elapsed))


def ranked_cages_to_msgs(ranked, poly=None):
    """
    Convert ranked cages to the fields of a FindImmobilizingGrasps response.

    Parameters
    ----------
    ranked : list of cage_planner.core.RankedCage
        Best first, as :func:`cage_planner.core.find_immobilizing_grasps`
        returns them.
    poly : cage_planner.core.Polyhedron, optional
        See :func:`grasp_to_finger_pair`.

    Returns
    -------
    grasps : list of FingerPair
    max_openings : list of float
        sigma_max of each grasp: the ``max_opening`` of its maximal caging set
        (metres; ``opening + robustness`` up to rounding).

    """
    grasps = [grasp_to_finger_pair(r.grasp, poly) for r in ranked]
    max_openings = [float(r.result.maximal.sigma) for r in ranked]
    return grasps, max_openings


# ------------------------------------------------ the client side: to JSON form
def result_msg_to_dict(msg):
    """
    Convert a CagingResult message to the JSON form of the core's result.

    The inverse of :func:`result_to_msg` for a client that holds only the
    message: ``result_msg_to_dict(result_to_msg(r, ...)) == r.to_dict()``
    (README, "Output format"), so :func:`cage_planner.app.report.format_result`
    formats it as the CLI formats ``r``. ``nodes_total`` 0 (not counted)
    becomes None, ``request_in`` "" None, a default ``escape`` None; ``header``
    and ``object_id`` have no place in that form.
    """
    caged = bool(msg.caged)
    return {
        'caged': caged,
        'requested': {'p1': _xyz(msg.requested.finger1), 'p2': _xyz(msg.requested.finger2),
                      'distance': msg.requested.opening},
        'immobilizing': _grasp_dict(msg.grasp) if caged else None,
        'initial': _caging_set_dict(msg.initial) if caged else None,
        'intermediate': [_caging_set_dict(s) for s in msg.intermediate],
        'maximal': _caging_set_dict(msg.maximal) if caged else None,
        'escape': _grasp_dict(msg.escape) if msg.escape.contact_type else None,
        'request_in': msg.request_in or None,
        'steps': msg.steps,
        'nodes_evaluated': msg.nodes_evaluated,
        'pairs_evaluated': msg.pairs_evaluated,
        'nodes_total': msg.nodes_total or None,
        'seconds': msg.planning_time,
        'closed_list_openings': list(msg.closed_list_openings),
        'puncture_steps': list(msg.puncture_steps),
        'immobilizing_steps': list(msg.immobilizing_steps),
        'tunnels': [{'start': _grasp_dict(t.start), 'end': _grasp_dict(t.end),
                     'moved_finger': t.moved_finger, 'fingers_meet': t.fingers_meet,
                     'hit': _xyz(t.hit[0]) if len(t.hit) else None} for t in msg.tunnels],
        'escape_path': [_grasp_dict(g) for g in msg.escape_path],
    }


def _xyz(point):
    return [point.x, point.y, point.z]


def _grasp_dict(pair):
    return {'p1': _xyz(pair.finger1), 'p2': _xyz(pair.finger2), 'distance': pair.opening,
            'features': [f'{pair.feature1_kind} {pair.feature1_index}',
                         f'{pair.feature2_kind} {pair.feature2_index}'],
            'contact_type': pair.contact_type}


def _caging_set_dict(caging_set):
    return {'sigma': caging_set.max_opening, 'sigma_0': caging_set.min_opening,
            'puncture': _grasp_dict(caging_set.puncture),
            'immobilizing': [_grasp_dict(g) for g in caging_set.immobilizing_grasps]}
