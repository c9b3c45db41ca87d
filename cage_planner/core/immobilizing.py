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

*Filter.* A cage shallower than ``min_depth`` (default
``Tolerances.min_depth`` of the object's size) is not a usable cage (float
or tessellation noise, DESIGN.md section 6b): it is dropped. Near-duplicate
cages are then merged (:func:`dedupe`): one is kept, the others are listed
in its ``duplicates``.

Cost: the screen considers O(nv^2 + nv ne + nv nf + ne^2) pairs (as
``count_nodes``) in bounded blocks (:func:`iter_screened`: memory O(n)
tables plus ``BLOCK_ELEMENTS``), and a bound per block drops almost all of
them before any closed form is evaluated; then one search per minimum.
Where the memory went before (1,792-face UV sphere, 4.8 GB peak, measured
with getrusage on the screen alone, the searches added nothing): the
screen gathered each pair's edge directions, padded to the largest vertex
degree (32 at a UV sphere's poles), for 1M-pair chunks, and kept several
such (1M, 32, 3) arrays alive at once.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import time

import numpy as np

from .caging_graph import CagingGraph
from .caging_sets import CagingResult, Grasp, plan_cage_at_node
from .classification import classify_node
from .critical_points import CLOSED_FORMS, dot, EE, VE, VF, VV
from .exceptions import SearchLimitError
from .polyhedron import Polyhedron
from .squeeze import plateau_exit


#: Elements (candidate pairs x extreme directions x corners) per vectorised
#: block of the screen. It bounds the screen's working memory (a few float64
#: arrays of this many elements, ~50 MB in all) whatever the mesh size: a
#: block holds fewer pairs where vertices have more edges (a UV sphere's poles).
BLOCK_ELEMENTS = 1 << 19


#: Relative float allowance of the pruning bounds (see :func:`iter_screened`).
FLOAT_SLACK = 1e-12

#: Edge directions per vertex the pruning uses (a subset: see :func:`iter_screened`).
PRUNE_DIRECTIONS = 6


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
        ``robustness / poly.scale``: the depth relative to the object's size
        (bounding-box diagonal), dimensionless, comparable across objects
        and with ``Tolerances.min_depth``.
    duplicates : tuple of Grasp
        Near-duplicates dropped in favour of this grasp (the same cage by
        symmetry or through adjacent features: see :func:`dedupe`).
    body : int
        Index of the body the grasp holds, for an object of several separate
        bodies (:func:`find_grasps_on_bodies`); 0 for one polyhedron.

    """

    grasp: Grasp
    result: CagingResult
    robustness: float
    relative_robustness: float
    duplicates: tuple[Grasp, ...] = ()
    body: int = 0


def find_immobilizing_grasps(poly: Polyhedron, max_results: int | None = None, *,
                             time_limit: float | None = None, tunnels: bool = True,
                             min_depth: float | None = None, dedupe_copies: bool = True,
                             prune: bool = True,
                             chunk: int = BLOCK_ELEMENTS) -> 'RankedCages':
    """
    All immobilizing grasps of ``poly``, ranked by robustness.

    Parameters
    ----------
    poly : Polyhedron
        The object.
    max_results : int, optional
        Keep the best this many.
    time_limit : float, optional
        Seconds for the whole enumeration. When it runs out the cages found
        so far are returned, with ``partial`` set (checked before every
        screening block, plateau, classification and search pop: a few
        milliseconds apart).
    tunnels : bool
        True (default): only true immobilizing grasps (Theorem 1; false ones,
        Section IX.C, are dropped) and caging sets with tunnel curves. False:
        every contact-space minimum and plain contact-space cages.
    min_depth : float, optional
        Smallest cage depth ``sigma_max - sigma_0`` kept (a length, the
        mesh's unit); shallower cages are dropped. None (default):
        ``poly.tol.min_depth * poly.scale`` (:class:`Tolerances`); 0 keeps
        every cage.
    dedupe_copies : bool
        Merge near-duplicate cages (:func:`dedupe`; default). False lists
        every symmetric copy.
    prune : bool
        Drop pairs that cannot pass the screen before their closed forms
        (:func:`iter_screened`; changes no answer, only the work). False: the
        plain screen, kept as a reference.
    chunk : int
        Elements (pairs x directions x corners) per screening block: the
        screen's memory is O(n) tables plus a few arrays of this size.

    Returns
    -------
    RankedCages
        A list of :class:`RankedCage`, best first, with ``partial`` and
        ``stats``.

    """
    t0 = time.perf_counter()
    deadline = None if time_limit is None else t0 + time_limit
    if min_depth is None:
        min_depth = poly.tol.min_depth * poly.scale
    graph = CagingGraph(poly)
    eps = poly.plateau_eps
    stats = dict.fromkeys(('screened', 'minima', 'false', 'searched', 'not_caged', 'shallow',
                           'duplicates'), 0)
    ranked: list[RankedCage] = []
    partial = False
    try:
        keys, openings = screen_minima(poly, graph, chunk, deadline, prune)
        stats['screened'] = len(keys)
        minima, covered = [], set()
        for key, level in sorted(zip(keys.tolist(), openings.tolist()), key=lambda kv: kv[1]):
            if key in covered:
                continue
            _check_deadline(deadline, time_limit)
            way_down, plateau = plateau_exit(graph, key, level, eps)
            if way_down is None:
                minima.append(key)
                covered |= plateau
        stats['minima'] = len(minima)
        if tunnels:
            true_minima = []
            for key in minima:
                _check_deadline(deadline, time_limit)
                if not classify_node(graph, key).false_immobilizing:
                    true_minima.append(key)
            stats['false'] = len(minima) - len(true_minima)
            minima = true_minima
        for key in minima:
            remaining = None if deadline is None else max(0.0, deadline - time.perf_counter())
            result = plan_cage_at_node(graph, key, time_limit=remaining, tunnels=tunnels)
            stats['searched'] += 1
            if not result.caged:
                stats['not_caged'] += 1
                continue  # a degenerate minimum whose cage is empty
            robustness = result.maximal.sigma - result.immobilizing.distance
            if robustness < min_depth:
                stats['shallow'] += 1
                continue  # too shallow to be a usable cage (Tolerances.min_depth)
            ranked.append(RankedCage(result.immobilizing, result, robustness,
                                     robustness / poly.scale))
    except SearchLimitError:
        if deadline is None:
            raise  # not our time limit: a search bound of its own
        partial = True  # out of time: what was found so far, marked partial
    ranked.sort(key=lambda r: (-r.robustness, r.grasp.distance))
    if dedupe_copies:
        ranked = dedupe(ranked, eps)
    stats['duplicates'] = sum(len(r.duplicates) for r in ranked)
    stats['seconds'] = time.perf_counter() - t0
    return RankedCages(ranked if max_results is None else ranked[:max_results], partial, stats)


class RankedCages(list):
    """
    The ranked cages of :func:`find_immobilizing_grasps`: a list, plus how it was found.

    Attributes
    ----------
    partial : bool
        The time limit ran out: these are the cages found so far (every
        listed cage is complete; others may be missing).
    stats : dict
        ``screened`` (nodes passing the first-order screen), ``minima``
        (plateau minima among them), ``false`` (false immobilizing grasps
        dropped), ``searched``, ``not_caged`` (empty cages), ``shallow``
        (below the minimum depth), ``duplicates`` (merged copies) and
        ``seconds``.

    """

    def __init__(self, cages=(), partial: bool = False, stats: dict | None = None):
        super().__init__(cages)
        self.partial = partial
        self.stats = dict(stats or {})


def dedupe(ranked: list[RankedCage], eps: float) -> list[RankedCage]:
    """
    Merge near-duplicate cages of a ranked list, keeping the first of each.

    Rule: two cages are the same when their sigma_0 agree within ``eps``
    and so do their sigma_max (``eps = tol.plateau * scale``, the tolerance
    under which two openings are equal everywhere else). A symmetric copy
    of a cage (a rotated or mirrored placement on a symmetric object) has
    exactly these two numbers, up to float rounding; so has the same cage
    reached at two minima through adjacent features. Finger positions are
    deliberately not compared: copies by symmetry lie far apart. Two
    unrelated cages agreeing in both openings to 1e-9 of the object's size
    is a coincidence the rule accepts: it only lists the second as a
    duplicate of the first (its grasp stays available in ``duplicates``),
    never loses it. The list keeps its order (rank); the kept cage is the
    first of its group in that order.
    """
    kept: list[RankedCage] = []
    copies: list[list[Grasp]] = []
    for cage in ranked:
        sigma_0, sigma_max = cage.grasp.distance, cage.result.maximal.sigma
        for k, other in enumerate(kept):
            if (abs(other.grasp.distance - sigma_0) <= eps
                    and abs(other.result.maximal.sigma - sigma_max) <= eps):
                copies[k].append(cage.grasp)
                break
        else:
            kept.append(cage)
            copies.append([])
    return [replace(cage, duplicates=cage.duplicates + tuple(more))
            for cage, more in zip(kept, copies)]


def screen_minima(poly: Polyhedron, graph: CagingGraph | None = None,
                  chunk: int = BLOCK_ELEMENTS, deadline: float | None = None,
                  prune: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """
    Keys and openings of the nodes of G that pass the first-order screen.

    The order is that of :func:`iter_screened` (kind, then key), and only
    passing nodes are kept: O(n) of them on the meshes measured, never the
    O(n^2) candidate pairs. ``graph`` is accepted for old callers and unused.
    """
    keys, openings = [np.zeros(0, dtype=np.int64)], [np.zeros(0)]
    for block_keys, block_d in iter_screened(poly, chunk, deadline, prune):
        keys.append(block_keys)
        openings.append(block_d)
    return np.concatenate(keys), np.concatenate(openings)


def iter_screened(poly: Polyhedron, chunk: int = BLOCK_ELEMENTS,
                  deadline: float | None = None, prune: bool = True):
    """
    Yield ``(keys, openings)`` of screened nodes, block by block.

    Blocks are rows of features against a range of columns, each at most
    ``chunk`` elements (pairs x directions x corners), so memory is O(n)
    tables plus O(chunk). Within a kind (VV, VE, VF, EE) the keys come in
    increasing order. The deadline is checked before every block (a block is
    a few milliseconds of work).

    *Pruning* (``prune``, exact as a necessary condition). The screen asks,
    for every extreme surface direction t at finger 1 (module doc), that
    ``t.g >= -tol |t| |g|``, g = p - q, and the same at finger 2 with -g. A
    vertex's and an edge's extreme directions do not depend on where in the
    feature the finger is, and ``t.(p - q)`` over p in feature a and q in
    feature b is largest at ``h_a(t) - min_{q in b} t.q``, with ``h_a`` the
    support function of a: a linear function over a vertex, segment or
    triangle is extreme at a corner, so both terms are maxima / minima over
    corners (for an edge, t is perpendicular to it and t.p is the same at
    both ends). If that largest value is below ``-tol |t| g_max`` (g_max =
    ``poly.scale``, the bounding-box diagonal, bounds every opening), no
    placement in the cell passes, so the closed form need not be evaluated:
    the pair is dropped before it. The normal-cone picture: at a minimum g
    lies in the cone {g : t.g >= 0 for every extreme t}, the negative of the
    feature's normal cone, and the test asks whether the directions from
    cell b to cell a can meet that cone at all. For VF the direction of g is
    known (the face normal n, g = h n with h the vertex height over the face
    plane) and the test is exact: ``h (t.n) >= -tol |t| |h|``. Any subset
    of a feature's directions gives a valid (weaker) test, so a vertex of
    high degree (a UV sphere's pole) prunes with :data:`PRUNE_DIRECTIONS` of
    its edges, spread over its edge list, and the work per pair stays
    bounded. A float
    allowance ``FLOAT_SLACK * R |t|`` (R the largest coordinate magnitude)
    covers the rounding between these products and the closed forms.
    Pruned pairs are a subset of those the screen rejects, so the screened
    set is the same with and without pruning (tested).
    """
    rates = _RateTables.of(poly)
    tol = poly.tol.interior
    nv, ne, n = poly.n_vertices, poly.n_edges, poly.n_features
    reach = float(np.abs(poly.vertices).max())
    slack = tol * poly.scale + FLOAT_SLACK * (reach + poly.scale)
    tables = {'vertex': (rates.pruning_directions(), np.arange(nv)[:, None]),
              'edge': (rates.edge_directions, poly.edges),
              'face': (None, poly.face_corners_padded)}
    offsets = {'vertex': 0, 'edge': nv, 'face': nv + ne}
    exact_width = 2 * max(rates.vertex_directions.shape[1], 2) + 8  # floats held per pair
    jobs = ((VV, 'vertex', 'vertex'), (VE, 'vertex', 'edge'), (VF, 'vertex', 'face'),
            (EE, 'edge', 'edge'))
    for kind, row_kind, col_kind in jobs:
        upper = row_kind == col_kind
        t_rows, corners_rows = tables[row_kind]
        t_cols, corners_cols = tables[col_kind]
        n_rows, n_cols = len(corners_rows), len(corners_cols)
        width = max(t_rows.shape[1] * corners_cols.shape[1],
                    0 if t_cols is None else t_cols.shape[1] * corners_rows.shape[1], 3)
        start = 0
        while start < n_rows:
            _check_deadline(deadline, None)
            c0 = start + 1 if upper else 0
            n_c = n_cols - c0
            rows = max(1, chunk // max(1, n_c * width))
            stop = min(n_rows, start + rows)
            if n_c <= 0:
                start = stop
                continue
            a_ids, b_ids = np.arange(start, stop), np.arange(c0, n_cols)
            if prune and kind == VF:
                keep = _face_side_test(poly, t_rows[a_ids], a_ids, b_ids, slack)
            elif prune:
                keep = _support_test(poly, t_rows[a_ids], corners_rows[a_ids],
                                     corners_cols[b_ids], slack)
                keep &= _support_test(poly, t_cols[b_ids], corners_cols[b_ids],
                                      corners_rows[a_ids], slack).T
            else:
                keep = np.ones((len(a_ids), n_c), dtype=bool)
            if upper:
                keep &= b_ids[None, :] > a_ids[:, None]
            ia, ib = np.nonzero(keep)
            start = stop
            if not len(ia):
                continue
            # the exact screen, in pieces sized by the full vertex degree
            for lo in range(0, len(ia), max(1, chunk // exact_width)):
                a = a_ids[ia[lo:lo + chunk // exact_width]]
                b = b_ids[ib[lo:lo + chunk // exact_width]]
                ok, p1, p2 = CLOSED_FORMS[kind](poly, a, b)
                g = p1 - p2
                d = np.sqrt((g * g).sum(axis=1))
                ok &= d > poly.tol.zero * poly.scale
                ok &= rates.passes(row_kind, a, g, tol)
                ok &= rates.passes(col_kind, b, -g, tol)
                yield (a[ok] + offsets[row_kind]) * n + b[ok] + offsets[col_kind], d[ok]


def _support_test(poly, t, own, other, slack) -> np.ndarray:
    """
    ``(len(own), len(other))`` bool: no extreme direction rules the pair out.

    ``t`` (r, k, 3): extreme directions of the r features whose corners are
    ``own`` (r, m); ``other`` (c, m'): the corners of the other features.
    Pair (i, j) survives when for every t of feature i,
    ``max_own t.x - min_other t.x >= -slack |t|``.
    """
    x = poly.vertices
    r, k = t.shape[:2]
    norms = np.sqrt(dot(t, t))                                                  # (r, k)
    own_top = dot(t, x[own[:, 0]][:, None, :])
    for corner in range(1, own.shape[1]):
        np.maximum(own_top, dot(t, x[own[:, corner]][:, None, :]), out=own_top)
    if len(other) * other.shape[1] > len(x):   # many others: project every vertex once
        proj = (t.reshape(-1, 3) @ x.T).reshape(r, k, len(x))
        low = proj[:, :, other[:, 0]]
        for corner in range(1, other.shape[1]):
            np.minimum(low, proj[:, :, other[:, corner]], out=low)
    else:                                      # few others: project just their corners
        proj = (t.reshape(-1, 3) @ x[other.T.ravel()].T).reshape(r, k, other.shape[1], -1)
        low = proj[:, :, 0, :]
        for corner in range(1, other.shape[1]):
            np.minimum(low, proj[:, :, corner, :], out=low)
    low -= (own_top + slack * norms)[:, :, None]
    keep = low[:, 0, :] <= 0.0
    for direction in range(1, k):   # a loop over the few directions beats a strided reduce
        keep &= low[:, direction, :] <= 0.0
    return keep


def _face_side_test(poly, t, u, f, slack) -> np.ndarray:
    """VF pruning, exact direction: ``h (t.n) >= -(tol |h| + slack) |t|`` for every t at u."""
    x, normal = poly.vertices[u], poly.face_normals[f]
    origin = poly.geometry.face_origin[f]
    height = x @ normal.T - (origin * normal).sum(axis=1)[None, :]            # (r, c)
    norms = np.sqrt(np.einsum('rkj,rkj->rk', t, t))
    rate = (t.reshape(-1, 3) @ normal.T).reshape(len(t), -1, len(f)) * height[:, None, :]
    allowance = (poly.tol.interior * np.abs(height)[:, None, :] + slack) * norms[:, :, None]
    rate += allowance
    keep = rate[:, 0, :] >= 0.0
    for direction in range(1, rate.shape[1]):
        keep &= rate[:, direction, :] >= 0.0
    return keep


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
            corners = poly.face_corners_padded[poly.edge_faces[:, side]]
            is_end = (corners == poly.edges[:, :1]) | (corners == poly.edges[:, 1:])
            # any other corner of the (convex) face lies on its inner side
            third[:, side] = corners[np.arange(len(corners)), np.argmax(~is_end, axis=1)]
        towards = poly.vertices[third] - geo.edge_start[:, None, :]
        towards -= (towards * unit[:, None, :]).sum(axis=2)[..., None] * unit[:, None, :]
        return cls(directions, towards)

    def pruning_directions(self) -> np.ndarray:
        """(nv, min(k, PRUNE_DIRECTIONS), 3): up to that many edge directions per vertex."""
        degree = (np.abs(self.vertex_directions).sum(axis=2) > 0).sum(axis=1)
        k = min(self.vertex_directions.shape[1], PRUNE_DIRECTIONS)
        j = np.arange(k)[None, :]
        slot = np.where(degree[:, None] > k, (j * degree[:, None]) // k,  # spread out
                        np.minimum(j, np.maximum(degree[:, None] - 1, 0)))
        subset = np.take_along_axis(self.vertex_directions, slot[:, :, None], axis=1)
        subset[j >= degree[:, None]] = 0.0  # fewer edges than k: pad (neutral)
        return subset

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


def find_grasps_on_bodies(bodies, max_results: int | None = None, *,
                          time_limit: float | None = None, min_depth=None,
                          **options) -> RankedCages:
    """
    Immobilizing grasps of an object of separate bodies, ranked together.

    A user's object may be several solids farther apart than the weld
    tolerance (:mod:`object_pipeline`): each is planned on alone
    (:func:`find_immobilizing_grasps`), and the cages are ranked together,
    each naming its body (:attr:`RankedCage.body`).

    Parameters
    ----------
    bodies : sequence of Polyhedron
        The bodies, e.g. ``PreparedObject.bodies``.
    max_results : int, optional
        Keep the best this many over all bodies.
    time_limit : float, optional
        Seconds for all bodies together; past it the result is partial.
    min_depth : float or callable, optional
        A length, or ``min_depth(poly)`` giving each body's (default: each
        body's ``Tolerances.min_depth`` of its size).
    **options
        Passed to :func:`find_immobilizing_grasps` (``tunnels``, ...).

    Returns
    -------
    RankedCages
        Partial when any body's enumeration was; ``stats`` summed.

    """
    t0 = time.perf_counter()
    found, partial, stats = [], False, {}
    for index, poly in enumerate(bodies):
        left = None if time_limit is None else max(0.0, time_limit - (time.perf_counter() - t0))
        depth = min_depth(poly) if callable(min_depth) else min_depth
        ranked = find_immobilizing_grasps(poly, max_results, time_limit=left, min_depth=depth,
                                          **options)
        partial |= ranked.partial
        for key, value in ranked.stats.items():
            stats[key] = stats.get(key, 0) + value
        found += [replace(cage, body=index) for cage in ranked]
    found.sort(key=lambda r: (-r.robustness, r.grasp.distance))
    stats['seconds'] = time.perf_counter() - t0
    return RankedCages(found if max_results is None else found[:max_results], partial, stats)
