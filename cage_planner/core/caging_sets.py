"""
Caging sets of an immobilizing grasp v0, and the planner's answer as plain data.

:func:`plan_cage_at_node` searches G from a node taken as v0 (Section V),
reads the closed list (:mod:`analysis`, Definitions 11-13) and assembles a
:class:`CagingResult`; :func:`assemble_result` does the last step for
:func:`planner.plan_cage` too. The result has a JSON form
(:meth:`CagingResult.to_dict`), the CLI's stable output contract.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
import time
from typing import NamedTuple

import numpy as np

from .analysis import analyse_closed_list, ClosedListAnalysis
from .caging_graph import CagingGraph
from .critical_points import dot, evaluate_pairs, PairBatch
from .deferred import Deferred, DeferredFields, EvaluatedOnRead
from .polyhedron import KIND_NAMES
from .search import best_first_search, SearchTrace
from .squeeze import SqueezeResult
from .tunnels import Tunnel, TunnelSet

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
class CagingResult(DeferredFields):
    """
    Everything the planner found for one request.

    ``caged`` is False when squeezing from the request reaches an escape
    (the object slips out between the fingers): then ``immobilizing``,
    ``initial`` and ``maximal`` are None and ``intermediate`` is empty.
    ``request_in`` names the tightest caging set holding the requested
    opening (the squeeze from the request to v0 never exceeds it), or None.
    ``tunnels`` lists the tunnel curves added at false immobilizing grasps
    (start and end grasps, the finger that moved, whether the fingers met).
    ``escape_path`` is the way out the search found: the grasps of the search
    tree (each closed node's parent, :attr:`SearchTrace.parent`) from v0 to
    the escape, each oriented to follow the one before; its largest opening
    is sigma_max (the puncture of the maximal set: the search is Prim's, so
    the tree path is a bottleneck path). Empty when the search did not escape
    or there was no search (not caged); in a grasp enumeration's results
    (:func:`immobilizing.find_immobilizing_grasps`) it is computed when first
    read, like a long search's closed-list points below: the enumeration's
    own outputs (the CLI's ``grasps``, the node's FindImmobilizingGrasps)
    never read it. ``closed_list_points`` holds the
    finger points of the closed list in pop order, ``(k, 2, 3)`` (the paper's
    Figs. 1-2: the contacts explored), oriented as ``immobilizing``; it is
    not part of the JSON form, and after a long search (more than
    ``POINTS_BLOCK`` pops) it is computed when first read (:mod:`deferred`;
    the result holds the polyhedron and the closed list's keys until then;
    pickling and copying compute it).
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
    escape_path: list[Grasp] = field(default=EvaluatedOnRead(list), repr=False)
    closed_list_points: np.ndarray = field(
        default=EvaluatedOnRead(lambda: np.zeros((0, 2, 3))), repr=False)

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
            'escape_path': [g.to_dict() for g in self.escape_path],
        }


def plan_cage_at_node(graph: CagingGraph, key: int, *, time_limit: float | None = None,
                      max_steps: int | None = None, tunnels: bool = True) -> CagingResult:
    """
    Caging sets of the grasp at graph node ``key`` taken as v0 (no squeeze).

    For callers that already hold an immobilizing grasp (the enumeration of
    :mod:`immobilizing`). Finger 1 is the node's feature x. At an extreme
    size or far from the origin (``graph.poly.working`` is not
    ``graph.poly``) the search runs on a graph of the working polyhedron
    (the same features, so the same key) and every point and length is
    mapped back (:func:`to_user_frame`); tunnel edges are then added to that
    graph, not to ``graph``.
    """
    poly = graph.poly
    if isinstance(graph, CagingGraph) and poly.working is not poly:
        result = plan_cage_at_node(CagingGraph(poly.working), key, time_limit=time_limit,
                                   max_steps=max_steps, tunnels=tunnels)
        return to_user_frame(result, poly.frame)
    t0 = time.perf_counter()
    record = graph.record(key)
    requested = {'p1': record.p1.tolist(), 'p2': record.p2.tolist(), 'distance': record.d}
    squeezed = SqueezeResult(int(key), record.d, False, [int(key)])
    curves = TunnelSet(graph) if tunnels else None
    trace = None if graph.is_escape(record.d) else best_first_search(
        graph, int(key), record.d, time_limit=time_limit, max_steps=max_steps,
        at_minimum=curves)
    return assemble_result(graph, squeezed, trace, requested, None, time.perf_counter() - t0,
                           () if curves is None else curves.found)


def to_user_frame(result: CagingResult, frame) -> CagingResult:
    """
    Map a result planned in a working frame (:class:`polyhedron.Frame`) back to the user's.

    Every point (grasps, sets, tunnels, the escape path, the closed list's
    finger points) goes through ``frame.to_user`` and every length
    (openings, sigmas) through ``frame.length_to_user`` (exact: a power of
    two); counts, steps and node keys are frame-free.
    """
    length = frame.length_to_user
    return replace(
        result, requested=grasp_dict_to_user(result.requested, frame),
        immobilizing=grasp_to_user(result.immobilizing, frame),
        initial=_set_to_user(result.initial, frame),
        intermediate=[_set_to_user(s, frame) for s in result.intermediate],
        maximal=_set_to_user(result.maximal, frame),
        escape=grasp_to_user(result.escape, frame),
        closed_list_openings=length(result.closed_list_openings),
        squeeze_path=[grasp_to_user(g, frame) for g in result.squeeze_path],
        tunnels=[dict(t, start=grasp_dict_to_user(t['start'], frame),
                      end=grasp_dict_to_user(t['end'], frame),
                      hit=None if t['hit'] is None else frame.to_user(t['hit']).tolist())
                 for t in result.tunnels],
        escape_path=_mapped_path(result, frame),
        closed_list_points=_mapped_points(result, frame.to_user))


def _mapped_points(result: CagingResult, function):
    """Return ``function`` of a result's closed-list points: deferred while they are."""
    points = CagingResult.closed_list_points.raw(result)
    return points.then(function) if isinstance(points, Deferred) else function(points)


def _mapped_path(result: CagingResult, frame):
    """Return a result's escape path in the user's frame: deferred while it is."""
    path = CagingResult.escape_path.raw(result)
    if isinstance(path, Deferred):
        return path.then(lambda grasps: _path_to_user(grasps, frame))
    return _path_to_user(path, frame)


def _path_to_user(path: list[Grasp], frame) -> list[Grasp]:
    return [grasp_to_user(g, frame) for g in path]


def grasp_to_user(grasp: Grasp | None, frame) -> Grasp | None:
    """Return a working-frame grasp in the user's frame (None stays None)."""
    return None if grasp is None else replace(
        grasp, p1=frame.to_user(grasp.p1), p2=frame.to_user(grasp.p2),
        distance=float(frame.length_to_user(grasp.distance)))


def grasp_dict_to_user(grasp: dict, frame) -> dict:
    """Return a grasp's JSON form (``p1``, ``p2``, ``distance``, ...) in the user's frame."""
    return dict(grasp, p1=frame.to_user(grasp['p1']).tolist(),
                p2=frame.to_user(grasp['p2']).tolist(),
                distance=float(frame.length_to_user(grasp['distance'])))


def _set_to_user(caging_set: CagingSet | None, frame) -> CagingSet | None:
    length = frame.length_to_user
    return None if caging_set is None else replace(
        caging_set, sigma_0=float(length(caging_set.sigma_0)),
        sigma=float(length(caging_set.sigma)),
        puncture=grasp_to_user(caging_set.puncture, frame),
        immobilizing=[grasp_to_user(g, frame) for g in caging_set.immobilizing])


def assemble_result(graph: CagingGraph, squeezed: SqueezeResult, trace: SearchTrace | None,
                    requested: dict, nodes_total: int | None, seconds: float,
                    tunnels=(), batch=None, grasps=None, punctures=None) -> CagingResult:
    """
    Read a search's closed list and return the planner's answer.

    Parameters
    ----------
    graph : CagingGraph
        The graph searched (its tunnel edges included).
    squeezed : SqueezeResult
        The squeeze that reached v0 (``squeezed.node``); its path is reported.
    trace : SearchTrace or None
        The search from v0; None when v0 is an escape (not caged).
    requested : dict
        The requested placement, ``{'p1', 'p2', 'distance'}``.
    nodes_total : int or None
        Every node of G, when counted.
    seconds : float
        Planning time.
    tunnels : sequence of Tunnel
        Tunnel curves added while planning.
    batch : PairBatch, optional
        :func:`trace_batches`' batch of ``trace``, if evaluated already.
    grasps : dict, optional
        Grasps of G's nodes made for earlier results (an enumeration's), to
        share: their finger points are then read-only.
    punctures : list of Puncture, optional
        The trace's punctures, if read already (``analysis._punctures``).

    """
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
    analysis = analyse_closed_list(graph, trace, punctures)
    if batch is None:
        batch = _trace_batch(graph, trace)
    near = _NearQ0(graph, trace, q0, batch, grasps)
    sets = _caging_sets(graph, trace, analysis, q0, near)
    escape = near(len(trace.nodes) - 1) if trace.escaped else None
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
        tunnels=tunnel_reports,
        escape_path=_escape_path(graph, trace, q0, batch, near.points, grasps)
        if grasps is None or batch is None else
        # an enumeration's (its grasp memo given): when first read (its outputs do not)
        Deferred(_escape_path, _Features(graph.poly, graph.n_features), trace, q0, batch,
                 near.points, grasps),
        closed_list_points=_closed_list_points(graph, trace, q0, batch, near.swap,
                                               near.points)
        if batch is not None or not isinstance(graph, CagingGraph) else
        # a long search's (over POINTS_BLOCK pops): when first read (not in the JSON form)
        Deferred(_points_by_blocks, graph.poly, graph.n_features, trace.nodes, q0))


#: Closed lists longer than this get their finger points block by block, and no
#: shared batch (the closed forms are elementwise: the same values; a block of
#: temporaries stays in cache: worst_case(10000)'s 820k nodes in 0.32 s, not 0.42,
#: and worst_case(20000)'s peak RSS +403 MB, not +685).
POINTS_BLOCK = 1 << 16


def _closed_forms(graph: CagingGraph, keys: np.ndarray):
    """Return ``evaluate_pairs`` of nodes ``keys`` (elementwise: as one at a time)."""
    return _pair_forms(graph.poly, graph.n_features, keys)


def _pair_forms(poly, n_features: int, keys: np.ndarray):
    """:func:`_closed_forms` from the polyhedron and the graph's feature count."""
    x, y = np.divmod(np.asarray(keys, dtype=np.int64), n_features)
    return evaluate_pairs(poly, x, y)


def _trace_batch(graph, trace: SearchTrace):
    """Return the trace's closed forms as one batch (short CagingGraph traces), else None."""
    if not isinstance(graph, CagingGraph) or len(trace.nodes) > POINTS_BLOCK:
        return None
    return _closed_forms(graph, trace.nodes)


def trace_batches(graph, traces) -> list:
    """
    Return :func:`_trace_batch` of each trace, evaluated together (``POINTS_BLOCK`` nodes at most).

    The closed forms are elementwise, so each batch holds the values of its
    own evaluation; one evaluation for many short traces (an enumeration's
    searches) saves the per-call cost.
    """
    out = [None] * len(traces)
    if not isinstance(graph, CagingGraph):
        return out
    group, size = [], 0
    for k, trace in enumerate(traces):
        if len(trace.nodes) > POINTS_BLOCK:
            continue
        if size + len(trace.nodes) > POINTS_BLOCK:
            _split_batch(graph, traces, group, out)
            group, size = [], 0
        group.append(k)
        size += len(trace.nodes)
    _split_batch(graph, traces, group, out)
    return out


def _split_batch(graph, traces, group: list[int], out: list) -> None:
    """Evaluate the nodes of the traces ``group`` (indices) at once; ``out[k]``: trace k's rows."""
    if not group:
        return
    whole = _closed_forms(graph, np.concatenate([traces[k].nodes for k in group]))
    start = 0
    for k in group:
        rows = slice(start, start + len(traces[k].nodes))
        out[k] = PairBatch(whole.valid[rows], whole.node_type[rows], whole.d[rows],
                           whole.p1[rows], whole.p2[rows])
        start = rows.stop


class _Features(NamedTuple):
    """What :func:`_row_grasps` reads of a graph: a deferred escape path holds no search caches."""

    poly: object
    n_features: int


def _escape_path(graph: CagingGraph, trace: SearchTrace, q0: Grasp, batch=None,
                 points=None, grasps=None) -> list[Grasp]:
    """
    Return the search tree's path from v0 to the escape (parents walked back), as grasps.

    Each grasp is oriented as :func:`_grasp_near` orients it against the one
    before. ``batch``: :func:`_trace_batch` of the trace, if evaluated
    already (the path's rows are read off it and oriented all at once,
    :func:`_chained_swaps`); ``points``: its :func:`_finger_points`, if
    known; ``grasps``: :func:`_row_grasps`' memo. With ``batch`` only the
    graph's ``poly`` and ``n_features`` are read (a :class:`_Features` will do).
    """
    if not trace.escaped:
        return []
    positions = []
    position = trace.steps - 1
    while position >= 0:
        positions.append(position)
        position = int(trace.parent[position])
    positions = positions[-2::-1]   # v0 to the escape, not v0
    nodes = [int(trace.nodes[position]) for position in positions]
    if batch is not None:
        rows = np.asarray(positions, dtype=np.int64)
        swapped = _chained_swaps(_finger_points(batch)[rows] if points is None else points[rows],
                                 q0)
        return [q0] + _row_grasps(graph, batch, rows, nodes, swapped, grasps)
    path = [q0]
    for node, record in zip(nodes, _records(graph, nodes)):
        path.append(_grasp_near(graph, node, path[-1], record))
    return path


def _chained_swaps(points: np.ndarray, q0: Grasp) -> list[bool]:
    """
    Return :func:`_grasp_near`'s choices along a path, each against the grasp before it.

    ``points`` (m, 2, 3): the path's finger points as recorded (x, y); q0
    comes first. Against a swapped grasp before it, the two sums
    ``_grasp_near`` compares are the unswapped ones exchanged (the same
    norms, added in the other order: the same floats), so each choice is
    read off two vectorised sums and the choice before.
    """
    before = np.concatenate([_pair(q0)[None], points[:-1]])
    kept, crossed = _pair_sums(points, before)
    swap_if_kept, swap_if_swapped = (crossed < kept).tolist(), (kept < crossed).tolist()
    out, swapped = [], False
    for if_kept, if_swapped in zip(swap_if_kept, swap_if_swapped):
        swapped = if_swapped if swapped else if_kept
        out.append(swapped)
    return out


def _pair(grasp: Grasp) -> np.ndarray:
    """Return a grasp's finger points, ``(2, 3)``."""
    return np.concatenate([grasp.p1, grasp.p2]).reshape(2, 3)


def _finger_points(batch) -> np.ndarray:
    """Return a batch's finger points ``(k, 2, 3)``: row i is ``(p1[i], p2[i])``."""
    return np.concatenate([batch.p1, batch.p2], axis=1).reshape(-1, 2, 3)


def _pair_sums(points: np.ndarray, refs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the two sums :func:`_grasp_near` compares, for finger points against references.

    ``points`` (m, 2, 3) (a, b) and ``refs`` (m, 2, 3) or (2, 3) (r1, r2):
    ``kept = |a - r1| + |b - r2|`` and ``crossed = |b - r1| + |a - r2|``,
    (m,) each, lengths in metres.
    """
    gaps = _row_norms(points[:, :, None, :] - refs[..., None, :, :])   # |P_i - R_j|
    return gaps[:, 0, 0] + gaps[:, 1, 1], gaps[:, 1, 0] + gaps[:, 0, 1]


def _row_norms(v: np.ndarray) -> np.ndarray:
    """
    Return ``|v|`` of each row of ``v`` (m, 3): (m,).

    The bits of :func:`_norm` and of ``np.linalg.norm(v, axis=1)`` (the same
    three products summed left to right; tested), without their overhead.
    """
    return np.sqrt(dot(v, v))


def _check_nodes(batch, rows, nodes: list[int]) -> None:
    """Raise ValueError unless rows ``rows`` of a batch of closed forms are nodes of G."""
    valid = batch.valid[rows]
    if not valid.all():
        raise ValueError(f'node {nodes[int(np.argmin(valid))]} is not a node of G')


def _row_grasps(graph: CagingGraph, batch, rows: np.ndarray, nodes: list[int], swapped,
                memo: dict | None = None) -> list[Grasp]:
    """
    Return the grasps of nodes ``nodes``, rows ``rows`` (m,) of a batch: :func:`_grasp`'s.

    ``swapped`` (m,) bool: finger 1 on the node's feature y. ``memo``:
    grasps made before, by ``2 node + swapped`` (a grasp is a function of
    the two: the closed forms are elementwise), shared across results, so
    with read-only finger points; None: every grasp new.
    """
    _check_nodes(batch, rows, nodes)
    poly = graph.poly
    names = poly.derived('_feature_names', _no_names)   # fid -> (kind name, label)
    x, y = np.divmod(np.asarray(nodes, dtype=np.int64), graph.n_features)
    return [_made_grasp(poly, names, node, a, b, d, p, q, swap, memo)
            for node, a, b, d, p, q, swap in zip(nodes, x.tolist(), y.tolist(),
                                                 batch.d[rows].tolist(), batch.p1[rows],
                                                 batch.p2[rows], swapped)]


def _row_grasp(graph: CagingGraph, batch, row: int, node: int, swapped: bool,
               memo: dict | None = None) -> Grasp:
    """Return :func:`_row_grasps` of one row ``row`` (no fancy indexing)."""
    if not batch.valid[row]:
        raise ValueError(f'node {node} is not a node of G')
    names = graph.poly.derived('_feature_names', _no_names)
    x, y = divmod(node, graph.n_features)
    return _made_grasp(graph.poly, names, node, x, y, float(batch.d[row]), batch.p1[row],
                       batch.p2[row], swapped, memo)


def _made_grasp(poly, names: dict, node: int, a: int, b: int, d: float, p: np.ndarray,
                q: np.ndarray, swap: bool, memo: dict | None) -> Grasp:
    """
    Return the grasp of node ``node``: features a, b, points p, q (3,); finger 1 on b if ``swap``.

    ``names``: the polyhedron's feature names (:func:`_feature_name`);
    ``memo``: :func:`_row_grasps`'.
    """
    grasp = None if memo is None else memo.get(2 * node + swap)
    if grasp is None:
        if swap:
            a, b, p, q = b, a, q, p
        first = names.get(a) or _feature_name(poly, names, a)
        second = names.get(b) or _feature_name(poly, names, b)
        grasp = Grasp(p, q, d, (a, b), (first[1], second[1]), f'{first[0]}-{second[0]}', node)
        if memo is not None:
            p.setflags(write=False)
            q.setflags(write=False)
            memo[2 * node + swap] = grasp
    return grasp


class _NearQ0:
    """
    The grasps at positions of a trace, oriented near q0 (:func:`_grasp_near`), each made once.

    ``batch``: the trace's :func:`_trace_batch` (its rows are oriented all
    at once: :attr:`points` (k, 2, 3) as recorded, :attr:`swap` (k,) bool)
    or None (record by record). ``grasps``: :func:`_row_grasps`' memo.
    """

    def __init__(self, graph: CagingGraph, trace: SearchTrace, q0: Grasp, batch, grasps=None):
        self.graph, self.trace, self.q0, self.batch = graph, trace, q0, batch
        self.grasps = grasps
        self.points = None if batch is None else _finger_points(batch)
        self.swap = None if batch is None else _swaps_towards(self.points, q0)
        self.made: dict[int, Grasp] = {}

    def __call__(self, position: int) -> Grasp:
        """Return the grasp at closed-list position ``position``."""
        grasp = self.made.get(position)
        if grasp is None:
            node = int(self.trace.nodes[position])
            if self.batch is None:
                grasp = _grasp_near(self.graph, node, self.q0)
            else:
                grasp = _row_grasp(self.graph, self.batch, position, node,
                                   bool(self.swap[position]), self.grasps)
            self.made[position] = grasp
        return grasp


def _records(graph, nodes: list[int]) -> list:
    """Return ``graph.record`` of each node: on a CagingGraph from one batch of closed forms."""
    if not isinstance(graph, CagingGraph) or not nodes:
        return [graph.record(k) for k in nodes]
    return graph.records(nodes)


def _closed_list_points(graph: CagingGraph, trace: SearchTrace, q0: Grasp,
                        batch=None, swap=None, points=None) -> np.ndarray:
    """
    Return the closed list's finger points ``(k, 2, 3)``, finger 1 nearer q0's finger 1.

    ``batch``: :func:`_trace_batch` of the trace, if evaluated already;
    ``swap``: its rows' :func:`_swaps_towards` q0, and ``points`` its
    :func:`_finger_points` (left as they are), if known.
    """
    if batch is not None:  # one vectorised batch of closed forms (a CagingGraph)
        return _oriented(_finger_points(batch) if points is None else points, q0, swap)
    if isinstance(graph, CagingGraph):  # block by block
        return _points_by_blocks(graph.poly, graph.n_features, trace.nodes, q0)
    # any graph of the protocol (graph_protocol.SqueezeGraph): node by node
    records = [graph.record(int(k)) for k in trace.nodes]
    points = np.array([[r.p1, r.p2] for r in records], dtype=float).reshape(-1, 2, 3)
    return _oriented(points, q0)


def _points_by_blocks(poly, n_features: int, nodes: np.ndarray, q0: Grasp) -> np.ndarray:
    """
    Return the finger points ``(k, 2, 3)`` of nodes ``nodes`` (k,), oriented towards q0.

    ``POINTS_BLOCK`` nodes at a time (the closed forms are elementwise: the
    values of one batch). Takes the polyhedron, not its graph, so that a
    result waiting to compute them holds no search caches.
    """
    blocks = []
    for start in range(0, len(nodes), POINTS_BLOCK):
        block = _pair_forms(poly, n_features, nodes[start:start + POINTS_BLOCK])
        blocks.append(_oriented(_finger_points(block), q0))
    return np.concatenate(blocks) if blocks else np.zeros((0, 2, 3))


def _oriented(points: np.ndarray, q0: Grasp, swap=None) -> np.ndarray:
    """
    Return a copy of ``points`` ``(k, 2, 3)``, fingers swapped where finger 2 is nearer q0's 1.

    ``swap`` (k,) bool: :func:`_swaps_towards` of the points, if known.
    """
    if swap is None:
        swap = _swaps_towards(points, q0)
    return np.where(swap[:, None, None], points[:, ::-1], points)


def _swaps_towards(points: np.ndarray, q0: Grasp) -> np.ndarray:
    """Return ``(k,)`` bool: :func:`_grasp_near`'s choice for finger points ``(k, 2, 3)``."""
    kept, crossed = _pair_sums(points, _pair(q0))
    return crossed < kept


def _caging_sets(graph, trace, analysis: ClosedListAnalysis, q0: Grasp,
                 near=None) -> list[CagingSet]:
    """
    Return the caging sets of the punctures above v0 (Section V.A), in increasing sigma.

    ``near``: the trace's :class:`_NearQ0` (the grasps at its positions), if made.
    """
    near = _NearQ0(graph, trace, q0, None) if near is None else near
    # A puncture at v0's own opening bounds an empty set: v0 is then a
    # degenerate (plateau) equilibrium the fingers can leave without opening.
    eps = graph.poly.plateau_eps
    punctures = [p for p in analysis.punctures if p.sigma > q0.distance + eps]
    sets = []
    last = len(punctures) - 1
    for k, puncture in enumerate(punctures):
        kind = INITIAL if k == 0 else MAXIMAL if k == last else INTERMEDIATE
        minima = [q0] + [near(p) for p in analysis.minima_before(puncture.position).tolist()
                         if p != 0]
        sets.append(CagingSet(kind, q0.distance, puncture.sigma, near(puncture.position),
                              minima))
    return sets


def _tunnel_report(graph: CagingGraph, tunnel: Tunnel, reference: Grasp) -> dict:
    start = _grasp_near(graph, tunnel.start, reference)
    x_is_finger1 = start.feature_ids[0] == graph.features(tunnel.start)[0]
    moved_finger = 1 if (tunnel.moved_finger == 0) == x_is_finger1 else 2
    return {'start': start.to_dict(), 'end': _grasp_near(graph, tunnel.end, start).to_dict(),
            'moved_finger': moved_finger, 'fingers_meet': tunnel.meets,
            'hit': None if tunnel.hit is None else tunnel.hit.tolist()}


def _grasp(graph: CagingGraph, node: int, swapped: bool, record=None) -> Grasp:
    poly = graph.poly
    record = graph.record(node) if record is None else record
    x, y, a, b = record.x, record.y, record.p1, record.p2
    if swapped:
        x, y, a, b = y, x, b, a
    if not hasattr(poly, 'derived'):   # a stand-in object (graph_protocol): no tables
        kinds = (KIND_NAMES[int(poly.feature_kind(x))], KIND_NAMES[int(poly.feature_kind(y))])
        return Grasp(a, b, record.d, (x, y), (poly.feature_label(x), poly.feature_label(y)),
                     f'{kinds[0]}-{kinds[1]}', node)
    names = poly.derived('_feature_names', _no_names)   # fid -> (kind name, label)
    first = names.get(x) or _feature_name(poly, names, x)
    second = names.get(y) or _feature_name(poly, names, y)
    return Grasp(a, b, record.d, (x, y), (first[1], second[1]), f'{first[0]}-{second[0]}',
                 node)


def _no_names(poly) -> dict:
    """Return an empty per-polyhedron table of feature names (:func:`_grasp` fills it)."""
    return {}


def _feature_name(poly, names: dict, fid: int) -> tuple[str, str]:
    """Return ``(kind name, label)`` of feature ``fid``, kept in ``names``."""
    name = names[fid] = (KIND_NAMES[poly.kind_of(fid)], poly.feature_label(fid))
    return name


def _grasp_near(graph: CagingGraph, node: int, reference: Grasp, record=None) -> Grasp:
    """Orient a node so its fingers lie nearest the reference grasp's (``record``: if known)."""
    record = graph.record(node) if record is None else record
    a, b = record.p1, record.p2
    if reference.p1 is a and reference.p2 is b:   # the reference's own record (an
        return _grasp(graph, node, False, record)  # enumeration's v0): direct is 0, kept
    direct = _norm(a - reference.p1) + _norm(b - reference.p2)
    swapped = _norm(b - reference.p1) + _norm(a - reference.p2)
    return _grasp(graph, node, swapped < direct, record)


def _norm(v: np.ndarray) -> float:
    """Return ``np.linalg.norm(v)`` bit for bit (its own ``sqrt(v.dot(v))``), cheaper."""
    if v.dtype != np.float64:
        return float(np.linalg.norm(v))
    return math.sqrt(v.dot(v))
