"""
The caging planner: request -> squeeze -> search -> caging sets.

:func:`plan_cage` is the one entry point that the CLI and the ROS node call.
It returns a :class:`CagingResult`, plain data with a JSON form
(:meth:`CagingResult.to_dict`) that is the CLI's stable output contract.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import time

import numpy as np

from .analysis import analyse_closed_list, ClosedListAnalysis
from .caging_graph import CagingGraph
from .critical_points import count_nodes
from .exceptions import GraspRequestError
from .polyhedron import KIND_NAMES, Polyhedron
from .search import best_first_search, SearchTrace
from .squeeze import finger_point, locate_on_surface, squeeze, SqueezeResult
from .tunnels import Tunnel, tunnels_at

INITIAL, INTERMEDIATE, MAXIMAL = 'initial', 'intermediate', 'maximal'


@dataclass(frozen=True)
class Grasp:
    """
    A pair of finger placements at a node of G, oriented finger 1 first.

    Attributes
    ----------
    p1, p2 : (3,) float
        Finger points (metres, the mesh frame).
    distance : float
        Opening |p1 - p2|.
    feature_ids : (int, int)
        Global feature ids touched by finger 1 and finger 2.
    features : (str, str)
        Their labels, e.g. ``("edge 12", "vertex 40")``.
    contact_type : str
        ``"<kind of finger 1>-<kind of finger 2>"``, e.g. ``"edge-vertex"``.
    node : int
        Node key in the caging graph.

    """

    p1: np.ndarray
    p2: np.ndarray
    distance: float
    feature_ids: tuple[int, int]
    features: tuple[str, str]
    contact_type: str
    node: int

    def to_dict(self) -> dict:
        return {'p1': self.p1.tolist(), 'p2': self.p2.tolist(), 'distance': self.distance,
                'features': list(self.features), 'contact_type': self.contact_type}


@dataclass(frozen=True)
class CagingSet:
    """
    A squeezing caging set: openings ``[sigma_0, sigma)`` around v0.

    Attributes
    ----------
    kind : str
        ``"initial"``, ``"intermediate"`` or ``"maximal"``.
    sigma_0 : float
        Opening of the initial immobilizing grasp (lower bound).
    sigma : float
        Opening of the puncture grasp that bounds the set (exclusive).
    puncture : Grasp
    immobilizing : list of Grasp
        Immobilizing grasps inside the set (a squeeze from it ends in one).

    """

    kind: str
    sigma_0: float
    sigma: float
    puncture: Grasp
    immobilizing: list[Grasp]

    def to_dict(self) -> dict:
        return {'sigma': self.sigma, 'sigma_0': self.sigma_0,
                'puncture': self.puncture.to_dict(),
                'immobilizing': [g.to_dict() for g in self.immobilizing]}


@dataclass(frozen=True)
class CagingResult:
    """
    Everything the planner found for one request.

    ``caged`` is False when squeezing from the request reaches an escape
    (the object slips out between the fingers): then ``immobilizing``,
    ``initial`` and ``maximal`` are None and ``intermediate`` is empty.
    ``request_in`` names the tightest caging set holding the requested
    opening (the squeeze from the request to v0 never exceeds it), or None.
    ``tunnels`` lists the tunnel curves added at false immobilizing grasps
    (start and end grasps, the finger that moved, whether the fingers met).
    """

    caged: bool
    requested: dict
    immobilizing: Grasp | None
    initial: CagingSet | None
    intermediate: list[CagingSet]
    maximal: CagingSet | None
    escape: Grasp | None
    request_in: str | None
    steps: int
    nodes_evaluated: int
    pairs_evaluated: int
    nodes_total: int | None
    seconds: float
    closed_list_openings: np.ndarray = field(repr=False)
    puncture_steps: list[int] = field(default_factory=list, repr=False)
    minima_steps: list[int] = field(default_factory=list, repr=False)
    squeeze_path: list[Grasp] = field(default_factory=list, repr=False)
    tunnels: list[dict] = field(default_factory=list)

    def to_dict(self) -> dict:
        """Return the CLI's JSON contract (README, "Output format")."""
        def opt(item):
            return None if item is None else item.to_dict()
        return {
            'caged': self.caged,
            'requested': self.requested,
            'immobilizing': opt(self.immobilizing),
            'initial': opt(self.initial),
            'intermediate': [s.to_dict() for s in self.intermediate],
            'maximal': opt(self.maximal),
            'escape': opt(self.escape),
            'request_in': self.request_in,
            'steps': self.steps,
            'nodes_evaluated': self.nodes_evaluated,
            'pairs_evaluated': self.pairs_evaluated,
            'nodes_total': self.nodes_total,
            'seconds': self.seconds,
            'closed_list_openings': self.closed_list_openings.tolist(),
            'puncture_steps': list(self.puncture_steps),
            'immobilizing_steps': list(self.minima_steps),
            'tunnels': list(self.tunnels),
        }


def plan_cage(poly: Polyhedron, p1, p2, *, time_limit: float | None = None,
              max_steps: int | None = None, count_total: bool = False,
              tunnels: bool = True, all_tunnels: bool = False) -> CagingResult:
    """
    Caging sets for the grasp requested at finger points ``p1``, ``p2``.

    Parameters
    ----------
    poly : Polyhedron
        The object.
    p1, p2 : (3,) float
        Requested finger points on (within ``tol.surface`` of) the surface.
    time_limit : float, optional
        Seconds for the search; :class:`SearchLimitError` beyond.
    max_steps : int, optional
        Pops for the search; :class:`SearchLimitError` beyond.
    count_total : bool
        Also count every node of G (O(n^2) work; see ``count_nodes``).
    tunnels : bool
        Classify contact-space minima (Theorem 1) and add tunnel curves at
        false immobilizing grasps (Section IX.E), so the answer holds in free
        space. False gives the plain contact-space search.
    all_tunnels : bool
        With ``tunnels``: first find every false immobilizing grasp of the
        object (an O(n^2) screen) so each tunnel is an edge from both ends.
        By default a tunnel is added when the squeeze or the search meets its
        false minimum, which could miss only a tunnel whose lower end the
        search reaches first and whose upper end it would otherwise reach
        later, at a higher level (then sigma_max would come out too high).
        No object where that happens is known: constructions aimed at one
        (plates with bumps, pits, hooks, chambers, holes) all failed, since
        what traps a finger at the lower end also gave an escape no higher.

    Raises
    ------
    GraspRequestError
        Bad finger points.
    SearchLimitError
        A limit was exceeded.

    """
    if poly.working is not poly:   # an extreme size or a far frame (polyhedron module doc)
        return _in_working_frame(poly, p1, p2, time_limit=time_limit, max_steps=max_steps,
                                 count_total=count_total, tunnels=tunnels,
                                 all_tunnels=all_tunnels)
    t0 = time.perf_counter()
    s1 = locate_on_surface(poly, p1)
    s2 = locate_on_surface(poly, p2)
    requested = {'p1': s1.point.tolist(), 'p2': s2.point.tolist(),
                 'distance': float(np.linalg.norm(s1.point - s2.point))}
    graph = CagingGraph(poly)
    found: list[Tunnel] = []
    if tunnels and all_tunnels:
        from .immobilizing import add_all_tunnels  # imports the planner itself
        found.extend(add_all_tunnels(graph))
    at_minimum = _tunnel_hook(graph, found) if tunnels else None
    squeezed = squeeze(graph, s1.face, s2.face, s1.point, at_minimum=at_minimum)
    start = squeezed.node
    remaining = None if time_limit is None else max(0.0, time_limit - (time.perf_counter() - t0))
    if graph.is_escape(squeezed.d):
        trace = None
    else:
        trace = best_first_search(graph, start, squeezed.d, time_limit=remaining,
                                  max_steps=max_steps, at_minimum=at_minimum)
    seconds = time.perf_counter() - t0  # planning time; the optional count is extra
    nodes_total = count_nodes(poly)['total'] if count_total else None
    return _assemble(graph, squeezed, trace, requested, nodes_total, seconds, found)


def _in_working_frame(poly: Polyhedron, p1, p2, **options) -> CagingResult:
    """Plan on ``poly.working`` and map every point and length back to the user's frame."""
    frame = poly.frame
    request = []
    for point in (p1, p2):
        mapped = frame.to_working(finger_point(point))
        if not np.isfinite(mapped).all():
            raise GraspRequestError(
                f'finger point {np.asarray(point).tolist()} is off the surface: farther from '
                'the object than float64 can express in object sizes')
        request.append(mapped)
    result = plan_cage(poly.working, *request, **options)
    length = frame.length_to_user

    def grasp(g):
        return None if g is None else replace(
            g, p1=frame.to_user(g.p1), p2=frame.to_user(g.p2), distance=float(length(g.distance)))

    def caging_set(s):
        return None if s is None else replace(
            s, sigma_0=float(length(s.sigma_0)), sigma=float(length(s.sigma)),
            puncture=grasp(s.puncture), immobilizing=[grasp(g) for g in s.immobilizing])

    def grasp_dict(d):
        return dict(d, p1=frame.to_user(d['p1']).tolist(), p2=frame.to_user(d['p2']).tolist(),
                    distance=float(length(d['distance'])))

    tunnels = [dict(t, start=grasp_dict(t['start']), end=grasp_dict(t['end']),
                    hit=None if t['hit'] is None else frame.to_user(t['hit']).tolist())
               for t in result.tunnels]
    return replace(
        result, requested=grasp_dict(result.requested), immobilizing=grasp(result.immobilizing),
        initial=caging_set(result.initial),
        intermediate=[caging_set(s) for s in result.intermediate],
        maximal=caging_set(result.maximal), escape=grasp(result.escape),
        closed_list_openings=length(result.closed_list_openings),
        squeeze_path=[grasp(g) for g in result.squeeze_path], tunnels=tunnels)


def _tunnel_hook(graph: CagingGraph, found: list):
    """``at_minimum`` for the search: tunnel curves of false immobilizing grasps."""
    done: set[int] = {t.start for t in found}

    def at_minimum(key: int, d: float) -> list[tuple[int, float]]:
        if key not in done:
            done.add(key)
            for tunnel in tunnels_at(graph, key):
                graph.add_edge(key, tunnel.end)
                found.append(tunnel)
        return [(t.end, t.end_d) for t in found if t.start == key]

    return at_minimum


def plan_cage_at_node(graph: CagingGraph, key: int, *, time_limit: float | None = None,
                      max_steps: int | None = None, tunnels: bool = True) -> CagingResult:
    """
    Caging sets of the grasp at graph node ``key`` taken as v0 (no squeeze).

    For callers that already hold an immobilizing grasp (the enumeration of
    :mod:`immobilizing`). Finger 1 is the node's feature x.
    """
    t0 = time.perf_counter()
    record = graph.record(key)
    requested = {'p1': record.p1.tolist(), 'p2': record.p2.tolist(), 'distance': record.d}
    squeezed = SqueezeResult(int(key), record.d, False, [int(key)])
    found: list[Tunnel] = []
    trace = None if graph.is_escape(record.d) else best_first_search(
        graph, int(key), record.d, time_limit=time_limit, max_steps=max_steps,
        at_minimum=_tunnel_hook(graph, found) if tunnels else None)
    return _assemble(graph, squeezed, trace, requested, None, time.perf_counter() - t0, found)


def _assemble(graph, squeezed, trace: SearchTrace | None, requested, nodes_total, seconds,
              tunnels=()):
    swapped = squeezed.swapped
    q0 = _grasp(graph, squeezed.node, swapped)
    path = [_grasp_near(graph, n, q0) for n in squeezed.path]
    tunnel_reports = [_tunnel_report(graph, t, q0) for t in tunnels]
    if trace is None:
        return CagingResult(
            caged=False, requested=requested, immobilizing=None, initial=None,
            intermediate=[], maximal=None, escape=q0, request_in=None, steps=0,
            nodes_evaluated=len(set(squeezed.path)), pairs_evaluated=graph.pairs_evaluated,
            nodes_total=nodes_total, seconds=seconds,
            closed_list_openings=np.array([q0.distance]), squeeze_path=path,
            tunnels=tunnel_reports)
    analysis = analyse_closed_list(graph, trace)
    sets = _caging_sets(graph, trace, analysis, q0)
    escape = _grasp_near(graph, int(trace.nodes[-1]), q0) if trace.escaped else None
    request_in = next((s.kind for s in sets if requested['distance'] < s.sigma), None)
    return CagingResult(
        caged=bool(sets), requested=requested,
        immobilizing=q0 if sets else None,
        initial=sets[0] if sets else None,
        intermediate=sets[1:-1],
        maximal=sets[-1] if sets else None,
        escape=escape, request_in=request_in, steps=trace.steps,
        nodes_evaluated=trace.nodes_evaluated, pairs_evaluated=trace.pairs_evaluated,
        nodes_total=nodes_total, seconds=seconds, closed_list_openings=trace.d,
        puncture_steps=[p.position for p in analysis.punctures],
        minima_steps=analysis.minima_positions.tolist(), squeeze_path=path,
        tunnels=tunnel_reports)


def _caging_sets(graph, trace, analysis: ClosedListAnalysis, q0: Grasp) -> list[CagingSet]:
    # A puncture at v0's own opening bounds an empty set: v0 is then a
    # degenerate (plateau) equilibrium the fingers can leave without opening.
    eps = graph.poly.tol.plateau * graph.poly.scale
    punctures = [p for p in analysis.punctures if p.sigma > q0.distance + eps]
    sets = []
    last = len(punctures) - 1
    for k, puncture in enumerate(punctures):
        kind = INITIAL if k == 0 else MAXIMAL if k == last else INTERMEDIATE
        minima = [q0] + [_grasp_near(graph, int(trace.nodes[p]), q0)
                         for p in analysis.minima_before(puncture.position) if p != 0]
        sets.append(CagingSet(kind, q0.distance, puncture.sigma,
                              _grasp_near(graph, puncture.node, q0), minima))
    return sets


def _tunnel_report(graph: CagingGraph, tunnel: Tunnel, reference: Grasp) -> dict:
    start = _grasp_near(graph, tunnel.start, reference)
    x_is_finger1 = start.feature_ids[0] == graph.features(tunnel.start)[0]
    moved_finger = 1 if (tunnel.moved_finger == 0) == x_is_finger1 else 2
    return {'start': start.to_dict(), 'end': _grasp_near(graph, tunnel.end, start).to_dict(),
            'moved_finger': moved_finger, 'fingers_meet': tunnel.meets,
            'hit': None if tunnel.hit is None else tunnel.hit.tolist()}


def _grasp(graph: CagingGraph, node: int, swapped: bool) -> Grasp:
    poly = graph.poly
    record = graph.record(node)
    x, y, a, b = record.x, record.y, record.p1, record.p2
    if swapped:
        x, y, a, b = y, x, b, a
    kinds = (KIND_NAMES[int(poly.feature_kind(x))], KIND_NAMES[int(poly.feature_kind(y))])
    return Grasp(a, b, record.d, (x, y),
                 (poly.feature_label(x), poly.feature_label(y)), f'{kinds[0]}-{kinds[1]}', node)


def _grasp_near(graph: CagingGraph, node: int, reference: Grasp) -> Grasp:
    """Orient a node so its fingers lie nearest the reference grasp's fingers."""
    record = graph.record(node)
    a, b = record.p1, record.p2
    direct = np.linalg.norm(a - reference.p1) + np.linalg.norm(b - reference.p2)
    swapped = np.linalg.norm(b - reference.p1) + np.linalg.norm(a - reference.p2)
    return _grasp(graph, node, bool(swapped < direct))
