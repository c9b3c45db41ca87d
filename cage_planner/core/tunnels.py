"""
Tunnel curves at false immobilizing grasps (paper Section IX.C and IX.E).

At a false immobilizing grasp q0 = (p1, p2), contact space shows an
isolated local minimum (M1', M2' empty) while free space does not (some
M_i is non-empty): finger i can leave the surface straight towards the other
finger. The tunnel curve retracts that finger along the grasp line, the
other held fixed, until it hits B again (a ray cast, trimesh's ray
machinery), then squeezes both fingers on the new polychoron to its lowest
node; if the fingers meet first, the curve ends at an escape. d decreases
along the whole curve, so the tunnel is an edge of G from q0 to a lower node
and the sublevel equivalence of F, U and G is restored (IX.E).

When tunnels are known. :class:`TunnelSet` is the one owner of the tunnels
found on a graph. As the search's (and the squeeze's) ``at_minimum`` hook it
adds a tunnel when they meet its false minimum (lazily, at no cost
elsewhere); ``plan_cage(..., all_tunnels=True)`` first pre-fills it with
every false minimum of the object (:meth:`TunnelSet.add_false_minima` on the
O(n^2) screen ``immobilizing.screen_minima``) so each tunnel is usable from
its lower end too, as G with all tunnel edges of Section IX.E.

Which finger moves. With M_i' empty the surface near p_i lies outside the
open medial hemisphere H_i, so H_i is all free or all solid; M_i non-empty
means it is all free and the straight move towards the other finger is
free (the ray leaves p_i into free space). Every finger with M_i non-empty
gets its own tunnel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .caging_graph import CagingGraph
from .classification import classify_node
from .squeeze import plateau_exit


@dataclass(frozen=True)
class Tunnel:
    """
    One tunnel-curve edge added to the caging graph.

    Attributes
    ----------
    start, end : int
        Node keys: the false immobilizing grasp and the curve's end (an
        escape when ``meets``).
    end_d : float
        Opening at the end (metres); below the start's opening.
    moved_finger : int
        0 when the node's finger on feature x moved, 1 for feature y.
    hit : (3,) float or None
        Where the retracted finger hit B (None when the fingers met).
    meets : bool
        The fingers met during the retraction.

    """

    start: int
    end: int
    end_d: float
    moved_finger: int
    hit: np.ndarray | None
    meets: bool


class TunnelSet:
    """
    The tunnel curves found on one caging graph; the ``at_minimum`` hook.

    Each node is classified once. A tunnel found is added to the graph as
    an edge (:meth:`CagingGraph.add_edge`) and kept in :attr:`found`, in the
    order found.

    Parameters
    ----------
    graph : CagingGraph
        The graph the tunnels are added to.

    """

    def __init__(self, graph: CagingGraph):
        self.graph = graph
        #: The tunnels added so far, in the order found.
        self.found: list[Tunnel] = []
        self._tried: set[int] = set()

    def __call__(self, key: int, d: float) -> list[tuple[int, float]]:
        """
        Return the tunnel ends from node ``key``: the search's ``at_minimum`` hook.

        Parameters
        ----------
        key : int
            A popped node none of whose neighbours is lower.
        d : float
            Its opening (metres; unused: the classification decides).

        Returns
        -------
        list of (int, float)
            Key and opening of each tunnel's end (empty unless ``key`` is a
            false immobilizing grasp).

        """
        self._try(int(key))
        return [(t.end, t.end_d) for t in self.found if t.start == key]

    def add_false_minima(self, keys: np.ndarray, openings: np.ndarray) -> None:
        """
        Add the tunnels of every screened node that is a contact-space minimum.

        Parameters
        ----------
        keys : (m,) int64
            Candidate nodes (the first-order screen of
            ``immobilizing.screen_minima``).
        openings : (m,) float
            Their openings (metres).

        """
        eps = self.graph.poly.plateau_eps
        for key, level in zip(keys.tolist(), openings.tolist()):
            if plateau_exit(self.graph, key, level, eps)[0] is None:
                self._try(key)

    def _try(self, key: int) -> None:
        if key in self._tried:
            return
        self._tried.add(key)
        for tunnel in tunnels_at(self.graph, key):
            self.graph.add_edge(key, tunnel.end)
            self.found.append(tunnel)


def tunnels_at(graph: CagingGraph, key: int) -> list[Tunnel]:
    """Tunnel curves of node ``key``: none unless it is a false immobilizing grasp."""
    node_class = classify_node(graph, key)
    if not node_class.false_immobilizing:
        return []
    free = (node_class.m1.components > 0, node_class.m2.components > 0)
    return [tunnel_from(graph, key, finger) for finger in (0, 1) if free[finger]]


def tunnel_from(graph: CagingGraph, key: int, finger: int) -> Tunnel:
    """
    Retract ``finger`` (0: feature x, 1: feature y) of node ``key`` towards the other.

    Raises ValueError if the retraction does not start into free space (the
    caller classifies first).
    """
    poly = graph.poly
    record = graph.record(key)
    moving, fixed = (record.p1, record.p2) if finger == 0 else (record.p2, record.p1)
    fixed_feature = record.y if finger == 0 else record.x
    d0 = record.d
    direction = (fixed - moving) / d0
    reach = _first_hit(poly, moving, direction)
    fixed_faces = poly.incident_faces(fixed_feature)
    near_fixed = poly.tol.ray * poly.scale
    if reach is None or reach[0] >= d0 - near_fixed:
        # the fingers meet at the fixed finger's point: an escape of P_{f, f}
        # for a face f at the fixed feature; its node is (u, u), u a vertex of f
        corners = np.unique(np.concatenate([poly.corners_of(f) for f in fixed_faces.tolist()]))
        u = int(corners[np.argmin(np.linalg.norm(poly.vertices[corners] - fixed, axis=1))])
        return Tunnel(int(key), graph.key(u, u), 0.0, finger, None, True)
    t, face = reach
    hit = moving + t * direction
    # squeeze on every polychoron P_{face, f}, f at the fixed feature: (hit,
    # fixed) lies in each, so the straight move to its lowest node never
    # raises d (Lemma 9.1); take the lowest of them
    fixed_closure = poly.closure(fixed_faces)
    keys, d = graph.nodes_among(poly.closure([face]), fixed_closure)
    lowest = int(np.argmin(d))
    return Tunnel(int(key), int(keys[lowest]), float(d[lowest]), finger, hit, False)


def _first_hit(poly, origin, direction):
    """(distance, face) of the first surface hit strictly beyond ``origin``, or None."""
    locations, _, faces = poly.trimesh.ray.intersects_location(
        origin[None, :], direction[None, :], multiple_hits=True)
    if not len(locations):
        return None
    t = (locations - origin) @ direction
    beyond = t > poly.tol.ray * poly.scale  # the contact itself is at t = 0
    if not beyond.any():
        return None
    k = np.flatnonzero(beyond)[np.argmin(t[beyond])]
    return float(t[k]), int(poly.triangle_face[faces[k]])
