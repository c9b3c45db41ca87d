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

:class:`TriangleIndex` answers the same query from per-triangle boxes,
built once per surface: only the triangles a box bound cannot rule out go
through the closed form, and the answer is :func:`closest_point`'s, bits
included (the closed form is elementwise, so a row's arithmetic does not
depend on the rows beside it).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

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


#: A triangle whose squared sine at its first corner is below this is always
#: evaluated: the face region's barycentric division loses about
#: ``eps / sin^2`` of its relative precision there (see :class:`TriangleIndex`).
WELL_SHAPED_SIN2 = 1e-6

#: The box bound's allowance, relative to the largest coordinate magnitude.
BOUND_SLACK = 1e-8


@dataclass(frozen=True, eq=False)
class TriangleIndex:
    """
    A triangle set with per-triangle boxes, for nearest-point queries (:meth:`nearest`).

    Attributes
    ----------
    triangles : (n, 3, 3) float
        The corners (metres, or any unit).
    low, high : (n, 3) float
        Each triangle's axis-aligned box.
    first : (n, 3) float
        Each triangle's first corner (a point on it: an upper bound).
    always : (n,) bool
        Triangles no bound may skip: badly shaped ones (squared sine at the
        first corner below :data:`WELL_SHAPED_SIN2`, or not finite).
    reach : float
        The largest coordinate magnitude.

    """

    triangles: np.ndarray
    low: np.ndarray
    high: np.ndarray
    first: np.ndarray
    always: np.ndarray
    reach: float

    @classmethod
    def of(cls, triangles) -> 'TriangleIndex':
        """Index ``triangles`` (n, 3, 3), n >= 1."""
        triangles = np.ascontiguousarray(triangles, dtype=np.float64)
        ab = triangles[:, 1] - triangles[:, 0]
        ac = triangles[:, 2] - triangles[:, 0]
        with np.errstate(invalid='ignore', divide='ignore', over='ignore'):
            cross = np.cross(ab, ac)
            sin2 = (cross * cross).sum(axis=1) / ((ab * ab).sum(axis=1) * (ac * ac).sum(axis=1))
        return cls(triangles, triangles.min(axis=1), triangles.max(axis=1),
                   np.ascontiguousarray(triangles[:, 0]), ~(sin2 >= WELL_SHAPED_SIN2),
                   float(np.abs(triangles).max()))

    def candidates(self, p: np.ndarray, tie: float) -> np.ndarray | None:
        """
        Sorted triangles that may be within ``tie`` of the nearest to ``p``; None: all of them.

        A triangle whose box is farther from ``p`` than the nearest first
        corner plus ``tie`` (plus :data:`BOUND_SLACK` of the coordinates'
        magnitude, far more than the closed form's rounding on a
        well-shaped triangle) cannot be, nor can its computed distance.
        """
        with np.errstate(invalid='ignore', over='ignore'):
            gap = np.maximum(self.low - p, 0.0)
            np.maximum(gap, p - self.high, out=gap)
            lower = np.dot(gap * gap, _ONES)
            corner = self.first - p
            upper = float(np.sqrt(np.dot(corner * corner, _ONES).min()))
            reach = self.reach + float(np.abs(p).max())
            bound = upper + tie + BOUND_SLACK * reach
            if not np.isfinite(bound):
                return None
            keep = ~(lower > bound * bound) | self.always
        return np.flatnonzero(keep)

    def nearest(self, p, tie: float = 0.0) -> tuple:
        """
        Return ``closest_point(self.triangles, p, tie)`` for one point ``p`` (3,).

        The same point, distance and face, bit for bit, with the closed form
        evaluated only at :meth:`candidates`.
        """
        p = np.asarray(p, dtype=np.float64).reshape(3)
        rows = self.candidates(p, tie)
        if rows is None or not len(rows):
            return closest_point(self.triangles, p, tie)
        found = _nearest_few(self.triangles, rows, p, tie) if len(rows) <= FEW else None
        if found is None:
            found = _nearest(self.triangles[rows], p, tie)
        point, distance, face = found
        if not np.isfinite(distance):   # closest_point's answer is triangle 0's then
            return closest_point(self.triangles, p, tie)
        return point, float(distance), int(rows[face])


#: Candidates up to this many are evaluated one by one in Python floats
#: (:func:`_closest_one`): numpy's per-call cost exceeds the arithmetic there.
FEW = 24


def _nearest_few(triangles, rows, p, tie):
    """
    :func:`_nearest` of ``triangles[rows]``, triangle by triangle; None where it cannot say.

    Python floats are IEEE doubles and each operation is the vectorised
    one's, in its order (:func:`_closest_one`); the norm sums its squares
    left to right, as numpy's reduction over an axis of 3 does. None (the
    caller evaluates vectorised) for a triangle with coinciding first
    corners or a division by zero, whose numpy results are special values.
    """
    px, py, pz = p.tolist()
    points, distances = [], []
    for corners in triangles[rows].tolist():
        try:
            q = _closest_one(corners, px, py, pz)
        except ZeroDivisionError:
            return None
        if q is None:
            return None
        gx, gy, gz = q[0] - px, q[1] - py, q[2] - pz
        distance = math.sqrt((gx * gx + gy * gy) + gz * gz)
        points.append(q)
        distances.append(distance if math.isfinite(distance) else math.inf)
    lowest = min(distances)
    if not math.isfinite(lowest):
        return None
    face = next(i for i, distance in enumerate(distances) if distance <= lowest + tie)
    return np.array(points[face]), distances[face], face


def _closest_one(corners, px, py, pz):
    """:func:`closest_points` for one triangle (3 lists of 3 floats); None if A == B."""
    (ax, ay, az), (bx, by, bz), (cx, cy, cz) = corners
    abx, aby, abz = bx - ax, by - ay, bz - az
    if abx == 0.0 and aby == 0.0 and abz == 0.0:
        return None   # the segment branch: left to numpy
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = (abx * apx + aby * apy) + abz * apz
    d2 = (acx * apx + acy * apy) + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = (abx * bpx + aby * bpy) + abz * bpz
    d4 = (acx * bpx + acy * bpy) + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz
    vc = (d1 * d4) - (d3 * d2)
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = (abx * cpx + aby * cpy) + abz * cpz
    d6 = (acx * cpx + acy * cpy) + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz
    vb = (d5 * d2) - (d1 * d6)
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz
    va = (d3 * d6) - (d5 * d4)
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        d43 = d4 - d3
        w = d43 / (d43 + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
    denom = 1.0 / (va + vb + vc)
    v, w = vb * denom, vc * denom
    return ((ax + abx * v) + acx * w, (ay + aby * v) + acy * w, (az + abz * v) + acz * w)


def _nearest(triangles, p, tie):
    """Nearest point, distance and lowest tied face of one query point ``p`` (3,)."""
    with np.errstate(invalid='ignore', divide='ignore', over='ignore'):
        nearest = closest_points(triangles, np.broadcast_to(p, (len(triangles), 3)))
        distance = np.linalg.norm(nearest - p, axis=1)
    distance[~np.isfinite(distance)] = np.inf
    lowest = float(distance.min())
    face = int(np.flatnonzero(distance <= lowest + tie)[0]) if np.isfinite(lowest) else 0
    return nearest[face], distance[face], face
