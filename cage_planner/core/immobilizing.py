"""
Enumerate the immobilizing grasps of an object and rank their cages.

An immobilizing grasp (in contact space) is a local minimum of d on the
caging graph with d > 0 (Section V.A: the minima of the closed list). To find
them all without expanding every node's neighbourhood, a first-order test
screens every node of G in vectorised chunks, then the graph decides:

*Screen (necessary).* With finger points p, q and g = p - q, moving finger 1
in a surface direction t changes d at the rate ``t.g / d``; at a minimum no
direction may decrease it, for either finger. The surface directions at p
form a cone whose extreme rays are known per kind of feature, and a linear
function is smallest on an extreme ray, so it suffices to check

* p at a vertex: every incident edge direction ``x_w - x_u``;
* p inside an edge: the two in-face directions perpendicular to the edge
  (along the edge the rate is 0: p is a foot of a perpendicular);
* p inside a face: nothing (g is along the face normal, every rate is 0).

Rates within ``tol.interior * |t| |g|`` of 0 pass, so ties and plateaus go
to the graph.

*Decide (exact on G).* A screened node is a minimum when the plateau of
equal openings holding it has no neighbour below (``squeeze.plateau_exit``);
a plateau yields one grasp.

*Classify.* A contact-space minimum whose free space M_i is not empty is a
false immobilizing grasp (Theorem 1, Section IX.C,
:mod:`classification`): dropped, unless ``tunnels=False`` asks for the
plain contact-space answer.

Each grasp then gets its caging sets by the same search as a request
(:func:`caging_sets.plan_cage_at_node`, with tunnel curves) and the list is
ranked by robustness ``sigma_max - sigma_0``, largest first.

Cost: the screen is O(nv^2 + nv ne + nv nf + ne^2) closed-form evaluations
(as ``count_nodes``), plus one search per grasp found.
"""

from __future__ import annotations

from dataclasses import dataclass
import time

import numpy as np

from .caging_graph import CagingGraph
from .caging_sets import CagingResult, Grasp, plan_cage_at_node
from .classification import classify_node
from .critical_points import CLOSED_FORMS, EE, pair_chunks, VE, VF, VV
from .exceptions import SearchLimitError
from .polyhedron import Polyhedron
from .squeeze import plateau_exit


@dataclass(frozen=True)
class RankedCage:
    """
    One immobilizing grasp with its caging sets.

    Attributes
    ----------
    grasp : Grasp
        The immobilizing grasp (sigma_0 = ``grasp.distance``).
    result : CagingResult
        Its caging sets, searched from the grasp.
    robustness : float
        ``sigma_max - sigma_0`` (metres): how far the fingers may open and
        still hold the object caged.
    relative_robustness : float
        ``robustness / sigma_0`` (dimensionless).

    """

    grasp: Grasp
    result: CagingResult
    robustness: float
    relative_robustness: float


def find_immobilizing_grasps(poly: Polyhedron, max_results: int | None = None, *,
                             time_limit: float | None = None, tunnels: bool = True,
                             chunk: int = 1_000_000) -> list[RankedCage]:
    """
    All immobilizing grasps of ``poly``, ranked by robustness.

    Parameters
    ----------
    poly : Polyhedron
        The object.
    max_results : int, optional
        Keep the best this many.
    time_limit : float, optional
        Seconds for the whole enumeration; :class:`SearchLimitError` beyond.
    tunnels : bool
        True (default): only true immobilizing grasps (Theorem 1; false ones,
        Section IX.C, are dropped) and caging sets with tunnel curves. False:
        every contact-space minimum and plain contact-space cages.
    chunk : int
        Pairs screened per vectorised batch (memory ~ 200 bytes each).

    """
    t0 = time.perf_counter()
    deadline = None if time_limit is None else t0 + time_limit
    graph = CagingGraph(poly)
    keys, openings = screen_minima(poly, graph, chunk, deadline)
    eps = poly.plateau_eps
    minima, covered = [], set()
    for key, level in sorted(zip(keys.tolist(), openings.tolist()), key=lambda kv: kv[1]):
        if key in covered:
            continue
        _check_deadline(deadline, time_limit)
        way_down, plateau = plateau_exit(graph, key, level, eps)
        if way_down is None:
            minima.append(key)
            covered |= plateau
    if tunnels:
        minima = [key for key in minima if not classify_node(graph, key).false_immobilizing]
    ranked = []
    for key in minima:
        remaining = None if deadline is None else max(0.0, deadline - time.perf_counter())
        result = plan_cage_at_node(graph, key, time_limit=remaining, tunnels=tunnels)
        if not result.caged:
            continue  # a degenerate minimum whose cage is empty
        robustness = result.maximal.sigma - result.immobilizing.distance
        ranked.append(RankedCage(result.immobilizing, result, robustness,
                                 robustness / result.immobilizing.distance))
    ranked.sort(key=lambda r: (-r.robustness, r.grasp.distance))
    return ranked if max_results is None else ranked[:max_results]


def screen_minima(poly: Polyhedron, graph: CagingGraph, chunk: int = 1_000_000,
                  deadline: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Keys and openings of the nodes of G that pass the first-order screen."""
    nv, ne, nf = poly.n_vertices, poly.n_edges, poly.n_faces
    vertices, edges, faces = np.arange(nv), np.arange(ne), np.arange(nf)
    offsets = {VV: (0, 0), VE: (0, nv), VF: (0, nv + ne), EE: (nv, nv)}
    kinds = {VV: ('vertex', 'vertex'), VE: ('vertex', 'edge'),
             VF: ('vertex', 'face'), EE: ('edge', 'edge')}
    rates = _RateTables.of(poly)
    jobs = ((VV, vertices, vertices), (VE, vertices, edges), (VF, vertices, faces),
            (EE, edges, edges))
    keys, openings = [], []
    n = poly.n_features
    for kind, first, second in jobs:
        for a, b in pair_chunks(first, second, chunk, upper=kind in (VV, EE)):
            _check_deadline(deadline, None)
            ok, p1, p2 = CLOSED_FORMS[kind](poly, a, b)
            g = p1 - p2
            d = np.sqrt((g * g).sum(axis=1))
            ok &= d > poly.tol.zero * poly.scale
            kind1, kind2 = kinds[kind]
            ok &= rates.passes(kind1, a, g, poly.tol.interior)
            ok &= rates.passes(kind2, b, -g, poly.tol.interior)
            x = a[ok] + offsets[kind][0]
            y = b[ok] + offsets[kind][1]
            keys.append(x * n + y)
            openings.append(d[ok])
    return np.concatenate(keys), np.concatenate(openings)


@dataclass(frozen=True)
class _RateTables:
    """Extreme surface directions per vertex and per edge (see module doc)."""

    vertex_directions: np.ndarray  # (nv, k, 3): edge vectors, zero-padded
    edge_directions: np.ndarray    # (ne, 2, 3): in-face, perpendicular to the edge

    @classmethod
    def of(cls, poly: Polyhedron) -> '_RateTables':
        nv = poly.n_vertices
        ends = np.vstack([poly.edges, poly.edges[:, ::-1]])
        order = np.argsort(ends[:, 0], kind='stable')
        ends = ends[order]
        degree = np.bincount(ends[:, 0], minlength=nv)
        slot = np.arange(len(ends)) - np.repeat(np.cumsum(degree) - degree, degree)
        directions = np.zeros((nv, int(degree.max()), 3))
        directions[ends[:, 0], slot] = poly.vertices[ends[:, 1]] - poly.vertices[ends[:, 0]]
        # in-face direction of each edge's two faces: from the edge towards
        # the face's third vertex, with the along-edge part removed
        geo = poly.geometry
        unit = geo.edge_vector / np.sqrt(geo.edge_length2)[:, None]
        third = np.empty((poly.n_edges, 2), dtype=np.int64)
        for side in range(2):
            corners = poly.faces[poly.edge_faces[:, side]]
            is_end = (corners == poly.edges[:, :1]) | (corners == poly.edges[:, 1:])
            third[:, side] = corners[~is_end]
        towards = poly.vertices[third] - geo.edge_start[:, None, :]
        towards -= (towards * unit[:, None, :]).sum(axis=2)[..., None] * unit[:, None, :]
        return cls(directions, towards)

    def passes(self, kind: str, index: np.ndarray, g: np.ndarray, tol: float) -> np.ndarray:
        """No extreme direction at the finger decreases d: ``t.g >= -tol |t||g|``."""
        if kind == 'face':
            return np.ones(len(index), dtype=bool)
        t = self.vertex_directions[index] if kind == 'vertex' else self.edge_directions[index]
        rate = np.einsum('kij,kj->ki', t, g)
        bound = tol * np.linalg.norm(t, axis=2) * np.linalg.norm(g, axis=1)[:, None]
        return (rate >= -bound).all(axis=1)


def _check_deadline(deadline, time_limit):
    if deadline is not None and time.perf_counter() > deadline:
        raise SearchLimitError(
            'enumerating immobilizing grasps exceeded the time limit'
            + (f' of {time_limit:g} s' if time_limit is not None else ''))
