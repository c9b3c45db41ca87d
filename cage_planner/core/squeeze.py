"""
From a requested grasp to the immobilizing grasp v0 that squeezing reaches.

DESIGN.md section 4. The request names two points on the surface. Each is
located on a face (f1, f2). d is convex on P_{f1 f2} (Lemma 9.1), so the
straight move from the request to the lowest node on that polychoron's
boundary never raises d: the first, exact squeeze. From there the squeeze
descends through G: moving between two nodes of one polychoron along the
straight segment keeps d <= the larger end (Corollary 9.2), so stepping to a
strictly lower neighbour is a monotone squeeze. It stops at a local minimum
of d on G, deciding plateaus (equal openings, common on symmetric or
CAD-like objects) by flooding the plateau: a plateau is a minimum only if no
member has a strictly lower neighbour.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .closest_point import TriangleIndex
from .exceptions import GraspRequestError
from .graph_protocol import SearchGraph, SqueezeGraph
from .polyhedron import Polyhedron


@dataclass(frozen=True)
class SurfacePoint:
    """
    A requested finger point located on the surface.

    Attributes
    ----------
    point : (3,) float
        The closest surface point (metres).
    face : int
        Index of a face containing it.

    """

    point: np.ndarray
    face: int


@dataclass(frozen=True)
class SqueezeResult:
    """
    The squeeze from a request to a local minimum of d.

    Attributes
    ----------
    node : int
        Key of the graph node reached (an immobilizing grasp, or an escape).
    d : float
        Its opening.
    swapped : bool
        True when the node's feature y carries finger 1 (node features are
        stored unordered, x <= y).
    path : list of int
        Node keys visited, first the lowest node of P_{f1 f2}, last ``node``.

    """

    node: int
    d: float
    swapped: bool
    path: list[int]


def locate_on_surface(poly: Polyhedron, point) -> SurfacePoint:
    """
    Closest surface point and face of a requested finger point.

    Computed relative to the object: a point farther than the limit from
    the bounding box is refused before any closest-point arithmetic (which
    cancels, even to NaN, far away), and the search runs in the working
    frame (:attr:`Polyhedron.working`). A non-finite distance counts as off
    the surface.

    Ties are broken the same way in every frame: a point at (within
    ``tol.plateau * scale`` of) a vertex or an edge is equally near all its
    faces, and the lowest-indexed face among those within that tolerance of
    the nearest distance is taken, never a floating-point race.

    Raises
    ------
    GraspRequestError
        NaN or wrong shape, or farther than ``tol.surface * scale`` from
        the surface.

    """
    p = finger_point(point)
    limit = poly.tol.surface * poly.scale
    below = np.maximum(poly.vertices.min(axis=0) - p, 0.0)
    above = np.maximum(p - poly.vertices.max(axis=0), 0.0)
    gap = float(np.max(below + above))   # a lower bound of the distance; cannot overflow
    if not gap <= limit:
        raise GraspRequestError(
            f'finger point {p.tolist()} is off the surface: at least {gap:.6g} from the '
            f"surface (outside the object's bounding box); the limit is {limit:.3g}")
    work, frame = poly.working, poly.frame
    p_work = frame.to_working(p)
    index = work.derived('_triangle_index', lambda w: TriangleIndex.of(w.vertices[w.faces]))
    nearest, distance, face = index.nearest(p_work, tie=work.plateau_eps)
    offset = float(frame.length_to_user(distance))
    if not offset <= limit:
        raise GraspRequestError(
            f'finger point {p.tolist()} is off the surface: {offset:.6g} from the surface '
            f'(nearest face {face}); the limit is {limit:.3g}')
    return SurfacePoint(frame.to_user(nearest), int(poly.triangle_face[face]))


def finger_point(point) -> np.ndarray:
    """
    Return a requested finger point as a finite (3,) float array.

    Raises
    ------
    GraspRequestError
        Not 3 real numbers (complex and bool are refused), or NaN / infinite.

    """
    try:
        array = np.asarray(point)
        if array.dtype.kind not in 'fiu':
            raise TypeError(f'dtype {array.dtype} is not real')
        p = array.astype(np.float64).reshape(3)
    except (TypeError, ValueError) as exc:
        raise GraspRequestError(f'a finger point must be 3 numbers (real), got {point!r}') from exc
    if not np.isfinite(p).all():
        raise GraspRequestError(f'finger point has NaN or infinite coordinates: {p.tolist()}')
    return p


def squeeze(graph: SqueezeGraph, f1: int, f2: int, p1=None, at_minimum=None) -> SqueezeResult:
    """
    Squeeze from a grasp on faces (f1, f2) down to a local minimum of d on G.

    Parameters
    ----------
    graph : SqueezeGraph
        The caging graph G of the object (a ``CagingGraph``).
    f1, f2 : int
        Face indices of finger 1 and finger 2.
    p1 : (3,) float, optional
        Finger 1's point; breaks orientation ties when the stars overlap.
    at_minimum : callable, optional
        As in :func:`search.best_first_search`: extra ways down from a
        contact-space minimum (tunnel curves), so the squeeze goes on through
        a false immobilizing grasp as the fingers would in free space.

    """
    poly = graph.poly
    eps = poly.plateau_eps
    closure1 = poly.closure([f1])
    closure2 = poly.closure([f2])
    keys, d = graph.nodes_among(closure1, closure2)
    lowest = _first_lowest(keys, d, eps)
    current, level = int(keys[lowest]), float(d[lowest])
    swapped = _orientation(graph, current, closure1, closure2, p1)
    path = [current]
    while not graph.is_escape(level):
        step = plateau_exit(graph, current, level, eps)[0]
        if step is None and at_minimum is not None:
            below = [(k, v) for k, v in at_minimum(current, level) if v < level - eps]
            if below:   # the lowest tunnel end, ties as in plateau_exit
                ends = np.array([k for k, _ in below], dtype=np.int64)
                k = _first_lowest(ends, np.array([v for _, v in below]), eps)
                step = int(ends[k]), float(below[k][1])
        if step is None:
            break
        x, y = graph.features(current)
        star1 = poly.star_closure(y if swapped else x)
        star2 = poly.star_closure(x if swapped else y)
        record = graph.record(current)
        finger1 = record.p2 if swapped else record.p1
        current, level = step
        swapped = _orientation(graph, current, star1, star2, finger1)
        path.append(current)
    return SqueezeResult(current, level, swapped, path)


def plateau_exit(graph: SearchGraph, key: int, level: float,
                 eps: float) -> tuple[tuple[int, float] | None, set[int]]:
    """
    Return the way down from the plateau containing ``key``, and the plateau seen.

    The plateau is the set of nodes connected to ``key`` through nodes whose
    opening is within eps of ``level``. It is flooded until a member with a
    neighbour below ``level - eps`` turns up; that member's lowest neighbour
    (a steepest step) is returned with the plateau flooded so far. ``(None,
    plateau)`` with the whole plateau means the plateau is a local minimum.

    Among that member's neighbours within eps of the lowest, the smallest
    node key is the step (:func:`_first_lowest`): on a symmetric object two
    ways down are often equally steep, and ``argmin`` would let a rotation's
    rounding choose, and with it the minimum the squeeze reaches.
    """
    plateau, stack = {key}, [key]
    while stack:
        keys, d = graph.neighbours(stack.pop())
        if len(d):
            k = _first_lowest(keys, d, eps)
            if d[k] < level - eps:
                return (int(keys[k]), float(d[k])), plateau
        for nb in keys[np.abs(d - level) <= eps].tolist():
            if nb not in plateau:
                plateau.add(nb)
                stack.append(nb)
    return None, plateau


def _first_lowest(keys: np.ndarray, d: np.ndarray, eps: float) -> int:
    """
    Index of the lowest opening, ties within eps going to the smallest node key.

    Node keys name feature pairs, so the choice is the same in every frame;
    ``argmin`` alone would let rounding pick among equal openings
    (symmetric objects, vertex requests) and a rotation change the answer.
    """
    tied = np.flatnonzero(d <= d.min() + eps)
    return int(tied[np.argmin(keys[tied])])


def _orientation(graph: SqueezeGraph, key: int, side1, side2, p1) -> bool:
    """
    Whether finger 1 sits on the node's feature y (True) or x (False).

    The stars decide when only one orientation fits them; else finger 1 goes
    to the node's point nearer ``p1``. Distances within the opening
    tolerance (``plateau_eps``) of each other are a tie, which goes to x
    (finger 1 on the lower feature id): the same in every frame, where a
    bare ``<`` would let the rounding of a rotation pick (both points equally
    near ``p1``, e.g. fingers meeting at one vertex of a symmetric grasp).
    """
    x, y = graph.features(key)
    direct = bool(np.isin(x, side1)) and bool(np.isin(y, side2))
    swapped = bool(np.isin(y, side1)) and bool(np.isin(x, side2))
    if direct != swapped:
        return swapped
    if p1 is None:
        return False
    record = graph.record(key)
    to_x, to_y = np.linalg.norm(record.p1 - p1), np.linalg.norm(record.p2 - p1)
    return bool(to_y < to_x - graph.poly.plateau_eps)
