"""
Closest points on triangles, in numpy alone (no trimesh import).

:func:`closest_points` is the point-to-triangle closest point of Ericson,
"Real-Time Collision Detection" (2005), section 5.1.5
(``ClosestPtPointTriangle``), vectorised over (triangle, point) pairs. It
performs the same floating-point operations, in the same order, as
``trimesh.triangles.closest_point`` of trimesh 5.2.5 (MIT licence), region
tests and degenerate-edge branch included, so its results are bit for bit
the ones trimesh gives (test/test_closest_point.py checks that): the
request's surface point, hence every answer, is unchanged, while a
``solve`` need not import trimesh (0.5 to 1 s; README, performance).

:func:`closest_point` is the mesh query on top of it: for each query point
the nearest point over all triangles, its distance, and the face, ties
within ``tie`` going to the lowest face index (what
:func:`squeeze.locate_on_surface` needs; trimesh's proximity query breaks
such ties by face normals instead).
"""

from __future__ import annotations

import numpy as np

#: ``np.dot(x, _ONES)`` sums the rows of an (n, 3) array as trimesh does
#: (the same call, hence the same rounding, as a sum over axis 1 need not).
_ONES = [1.0, 1.0, 1.0]


def closest_points(triangles, points) -> np.ndarray:
    """
    Return the closest point on each triangle to its corresponding point.

    Parameters
    ----------
    triangles : (n, 3, 3) float
        Triangle corners.
    points : (n, 3) float
        One point per triangle (a broadcast view of one point is fine).

    Returns
    -------
    (n, 3) float
        Point of triangle i nearest to point i. A degenerate triangle whose
        first two corners coincide is treated as the segment to the third.
        Invalid arithmetic (NaN, overflow) is not trapped here.

    Raises
    ------
    ValueError
        Wrong shapes.

    """
    triangles = np.asanyarray(triangles, dtype=np.float64)
    points = np.asanyarray(points, dtype=np.float64)
    if triangles.ndim != 3 or triangles.shape[1:] != (3, 3):
        raise ValueError(f'triangles must have shape (n, 3, 3), got {triangles.shape}')
    if points.shape != (len(triangles), 3):
        raise ValueError(f'points must have shape ({len(triangles)}, 3), got {points.shape}')
    result = np.zeros_like(points)
    remain = np.ones(len(points), dtype=bool)
    a, b, c = triangles[:, 0, :], triangles[:, 1, :], triangles[:, 2, :]

    # vertex region outside A
    ab = b - a
    ac = c - a
    ap = points - a
    d1 = np.dot(ab * ap, _ONES)
    d2 = np.dot(ac * ap, _ONES)
    is_a = np.logical_and(d1 <= 0.0, d2 <= 0.0)
    if is_a.any():
        result[is_a] = a[is_a]
        remain[is_a] = False

    # A and B coincide: the segment AC (or a point), before the AB projection
    collapsed_ab = np.all(ab == 0.0, axis=1)
    if collapsed_ab.any():
        segment = ac[collapsed_ab]
        length_squared = np.sum(segment ** 2, axis=1)
        factor = np.zeros(len(segment), dtype=np.float64)
        np.divide(np.sum(ap[collapsed_ab] * segment, axis=1), length_squared,
                  out=factor, where=length_squared > 0)
        result[collapsed_ab] = a[collapsed_ab] + np.clip(factor, 0, 1)[:, None] * segment
        remain[collapsed_ab] = False

    # vertex region outside B
    bp = points - b
    d3 = np.dot(ab * bp, _ONES)
    d4 = np.dot(ac * bp, _ONES)
    is_b = (d3 >= 0.0) & (d4 <= d3) & remain
    if is_b.any():
        result[is_b] = b[is_b]
        remain[is_b] = False

    # edge region of AB
    vc = (d1 * d4) - (d3 * d2)
    is_ab = (vc <= 0.0) & (d1 >= 0.0) & (d3 <= 0.0) & remain
    if is_ab.any():
        v = (d1[is_ab] / (d1[is_ab] - d3[is_ab])).reshape((-1, 1))
        result[is_ab] = a[is_ab] + (v * ab[is_ab])
        remain[is_ab] = False

    # vertex region outside C
    cp = points - c
    d5 = np.dot(ab * cp, _ONES)
    d6 = np.dot(ac * cp, _ONES)
    is_c = (d6 >= 0.0) & (d5 <= d6) & remain
    if is_c.any():
        result[is_c] = c[is_c]
        remain[is_c] = False

    # edge region of AC
    vb = (d5 * d2) - (d1 * d6)
    is_ac = (vb <= 0.0) & (d2 >= 0.0) & (d6 <= 0.0) & remain
    if is_ac.any():
        w = (d2[is_ac] / (d2[is_ac] - d6[is_ac])).reshape((-1, 1))
        result[is_ac] = a[is_ac] + w * ac[is_ac]
        remain[is_ac] = False

    # edge region of BC
    va = (d3 * d6) - (d5 * d4)
    is_bc = (va <= 0.0) & ((d4 - d3) >= 0.0) & ((d5 - d6) >= 0.0) & remain
    if is_bc.any():
        d43 = d4[is_bc] - d3[is_bc]
        w = (d43 / (d43 + (d5[is_bc] - d6[is_bc]))).reshape((-1, 1))
        result[is_bc] = b[is_bc] + w * (c[is_bc] - b[is_bc])
        remain[is_bc] = False

    # face region: barycentric coordinates
    if remain.any():
        denom = 1.0 / (va[remain] + vb[remain] + vc[remain])
        v = (vb[remain] * denom).reshape((-1, 1))
        w = (vc[remain] * denom).reshape((-1, 1))
        result[remain] = a[remain] + (ab[remain] * v) + (ac[remain] * w)
    return result


def closest_point(triangles, points, tie: float = 0.0) -> tuple:
    """
    Return the nearest surface point of a triangle set to each query point.

    Parameters
    ----------
    triangles : (n, 3, 3) float
        The surface's triangles (n >= 1).
    points : (3,) or (m, 3) float
        Query points.
    tie : float
        Faces whose distance is within ``tie`` of the nearest are equally
        near: the lowest-indexed of them is returned (a point at a vertex or
        an edge is equally near all its faces; this keeps the choice out of
        floating-point races).

    Returns
    -------
    closest : (3,) or (m, 3) float
        The nearest point, on the returned face.
    distance : float or (m,) float
        Its distance to the query point; ``inf`` where the arithmetic
        overflowed or was invalid (never NaN).
    face : int or (m,) int
        The face (index into ``triangles``); 0 when every distance is inf.

    """
    triangles = np.asanyarray(triangles, dtype=np.float64)
    queries = np.asanyarray(points, dtype=np.float64)
    single = queries.ndim == 1
    queries = queries.reshape(-1, 3)
    closest = np.zeros((len(queries), 3))
    distance = np.zeros(len(queries))
    face = np.zeros(len(queries), dtype=np.int64)
    for i, p in enumerate(queries):
        closest[i], distance[i], face[i] = _nearest(triangles, p, tie)
    if single:
        return closest[0], float(distance[0]), int(face[0])
    return closest, distance, face


def _nearest(triangles, p, tie):
    """Nearest point, distance and lowest tied face of one query point ``p`` (3,)."""
    with np.errstate(invalid='ignore', divide='ignore', over='ignore'):
        nearest = closest_points(triangles, np.broadcast_to(p, (len(triangles), 3)))
        distance = np.linalg.norm(nearest - p, axis=1)
    distance[~np.isfinite(distance)] = np.inf
    lowest = float(distance.min())
    face = int(np.flatnonzero(distance <= lowest + tie)[0]) if np.isfinite(lowest) else 0
    return nearest[face], distance[face], face
