"""
Flat vertices: find them and remove them from a closed triangle mesh.

Paper Section II plans on polyhedra whose faces are convex polygons; a
triangle model of such a polyhedron often carries vertices that are no
corner of the solid. Two kinds are *flat*:

- **planar**: every incident triangle lies in one plane (a fan centre, a
  subdivision point inside a face);
- **crease**: the incident triangles lie in exactly two planes, each plane's
  triangles are one contiguous run around the vertex, and the vertex lies
  on the straight segment between the two neighbours where the runs meet
  (the midpoints of a subdivided box's edges).

In a triangle model each is a feature (a vertex, its edges) and makes
spurious critical points. :func:`remove_flat_vertices` removes them: the
hole a vertex leaves (its link polygon; for a crease vertex each of the two
planar half-links, closed by the straight crease edge between the two
ends) is projected to its plane and re-triangulated by ear clipping in 2D,
taking the best-shaped ear first (so no sliver ear where another ear is
possible; ties by position, deterministic).

Safety. A removal is skipped (the vertex stays, and is counted) when it
would make a duplicate edge or face, a non-manifold edge, a flipped
triangle (checked in 2D and in 3D against the plane normal) or a
zero-area one, or when the hole cannot be ear-clipped at all.

Tolerance. A vertex is removed only if the surface moves by at most
``tolerance`` (a length). The bound is kept per triangle and is cumulative:
each triangle carries a bound on its distance from the input surface; the
triangles that replace a fan get the fan's largest bound plus the height
range of the hole (its vertices' signed distances from the plane through
the vertex, the vertex's 0 included: the old and the new surface are both
graphs over the same projected polygon inside that range) plus, for a
crease, the vertex's distance from the crease segment. Removals stop where
the bound would exceed ``tolerance``, so repeated removals on a gently
curved surface cannot add up to more than the tolerance.

Order and cost. Removal runs in rounds: each round detects the flat
vertices of the current mesh with array operations (normals, fans, planes,
heights, all vectorised), then removes an independent set of them (no two
share a triangle), chosen greedily in order of (valence, vertex index), so
the holes stay small (as in Kirkpatrick's hierarchy) and a constant
fraction of a flat region goes per round. A vertex whose removal was
unsafe is not retried until a neighbour's removal changes its fan. The
rounds end when no candidate is left. The whole is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass
import heapq
import math

import numpy as np

from .tolerances import TOL, Tolerances

#: Default angle (radians, ``Tolerances.flat_angle``): two incident triangles
#: are candidates for one plane when their unit normals differ by less; the
#: plane test proper is the height test against ``tolerance``.
PLANE_ANGLE = TOL.flat_angle

#: Largest difference (radians) of a fan's total turn from 2 pi (planar) or of each
#: half-fan's from pi (crease).
SWEEP = 1e-3

#: A new triangle's smallest height must exceed this fraction of the tolerance
#: (no slivers: float32 and scan noise put "collinear" points on a crease up to
#: ~1e-6 of the size apart, and such points are never ear tips). Only a hole
#: that cannot be ear-clipped so (a convex polygon of many nearly collinear
#: sides, such as a finely divided circle) is clipped down to float noise.
SLIVER = 0.1

#: Ear clipping tests this many concave vertices one by one, more with arrays.
_VECTOR_TEST = 48

#: Relative 2D area below which three points are collinear (times the
#: squared diameter of the hole): float64 noise, not a shape.
COLLINEAR = 1e-12

PLANAR, CREASE = 1, 2
REASONS = ('duplicate_edge', 'duplicate_face', 'no_triangulation', 'flipped_triangle',
           'non_manifold_fan')


@dataclass(frozen=True)
class FlattenResult:
    """
    What :func:`remove_flat_vertices` returns.

    Attributes
    ----------
    vertices : (nv', 3) float
        The kept vertices, unmoved, in their input order.
    faces : (nf', 3) int
        Triangles indexing :attr:`vertices`.
    vertex_index : (nv',) int
        Input vertex of each output vertex.
    face_index : (nf',) int
        Input face of each output face, ``-1`` for a face made here.
    removed_planar, removed_crease : (k,) int
        Input vertices removed, by kind, in removal order.
    kept : dict
        Reason (one of :data:`REASONS`) -> input vertices that are flat
        within the tolerance but whose removal was unsafe (they stay).
    deviation : float
        Largest bound on the distance of an output face from the input
        surface (0 when nothing was removed).
    rounds : int
        Detection rounds run.

    """

    vertices: np.ndarray
    faces: np.ndarray
    vertex_index: np.ndarray
    face_index: np.ndarray
    removed_planar: np.ndarray
    removed_crease: np.ndarray
    kept: dict
    deviation: float
    rounds: int

    @property
    def n_removed(self) -> int:
        """Vertices removed, both kinds."""
        return len(self.removed_planar) + len(self.removed_crease)

    @property
    def n_kept(self) -> int:
        """Flat vertices kept because their removal was unsafe."""
        return sum(len(v) for v in self.kept.values())


# ---------------------------------------------------------------- detection
@dataclass
class _Fans:
    """Per-corner and per-vertex tables of one detection round (private)."""

    corner_vertex: np.ndarray   # (3m,) the corner's vertex v
    corner_x: np.ndarray        # (3m,) next vertex of the face after v
    corner_y: np.ndarray        # (3m,) the one after that
    corner_next: np.ndarray     # (3m,) corner of v in the next face around v, -1 if none
    corner_group: np.ndarray    # (3m,) 0: plane A, 1: plane B, -1: neither
    order: np.ndarray           # corners sorted by vertex
    start: np.ndarray           # (nv + 1,) CSR offsets into order
    kind: np.ndarray            # (nv,) 0, PLANAR or CREASE
    normal: np.ndarray          # (nv, 2, 3) plane normals (A, B)
    deviation: np.ndarray       # (nv,) bound on the surface move of a removal


def _unit(vectors):
    length = np.linalg.norm(vectors, axis=-1, keepdims=True)
    return vectors / np.where(length > 0, length, 1.0)


def _segment_first(keys, n):
    """(n,) index of the first element of each key's run in ``keys`` (sorted), -1 if none."""
    first = np.full(n, -1, dtype=np.int64)
    if len(keys):
        head = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
        first[keys[head]] = head
    return first


def _detect(vertices, faces, face_error, tolerance, angle=PLANE_ANGLE) -> _Fans:
    """Classify every vertex of the current mesh (vectorised; see the module doc)."""
    n_v, m = len(vertices), len(faces)
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(cross, axis=1)
    unit = _unit(cross)
    cv = faces.ravel()
    cx = faces[:, [1, 2, 0]].ravel()
    cy = faces[:, [2, 0, 1]].ravel()
    cf = np.repeat(np.arange(m), 3)
    # the next corner around v: the face holding the directed edge v -> y
    key = cv * n_v + cx
    sorted_key = np.argsort(key, kind='stable')
    ks = key[sorted_key]
    want = cv * n_v + cy
    pos = np.minimum(np.searchsorted(ks, want), len(ks) - 1)
    unique = np.ones(len(ks), dtype=bool)
    unique[1:] &= ks[1:] != ks[:-1]
    unique[:-1] &= ks[:-1] != ks[1:]
    found = (ks[pos] == want) & unique[pos]
    nxt = np.where(found, sorted_key[pos], -1)
    bad = np.zeros(n_v, dtype=bool)
    bad[cv[~found]] = True
    bad[cv[~unique[np.argsort(sorted_key)]]] = True   # an edge v -> x used twice
    # corners by vertex, largest face first: the plane-A reference
    order = np.lexsort((cf, -area2[cf], cv))
    start = np.zeros(n_v + 1, dtype=np.int64)
    np.cumsum(np.bincount(cv, minlength=n_v), out=start[1:])
    valence = np.diff(start)
    ref_a = np.full(n_v, -1, dtype=np.int64)
    has = valence > 0
    ref_a[has] = cf[order[start[:-1][has]]]
    in_a = np.einsum('ij,ij->i', unit[cf], unit[ref_a[cv]]) >= math.cos(angle)
    # plane B: the largest face not in A
    rest = order[~in_a[order]]
    first_b = _segment_first(cv[rest], n_v)
    ref_b = np.where(first_b >= 0, cf[rest[np.maximum(first_b, 0)]], -1)
    has_b = ref_b >= 0
    in_b = ~in_a & has_b[cv] & (np.einsum('ij,ij->i', unit[cf], unit[np.maximum(ref_b, 0)[cv]])
                                >= math.cos(angle))
    group = np.where(in_a, 0, np.where(in_b, 1, -1))
    loose = np.zeros(n_v, dtype=bool)
    loose[cv[group < 0]] = True
    ok = has & (valence >= 3) & ~bad & ~loose
    normal = np.zeros((n_v, 2, 3))
    deviation = np.full(n_v, np.inf)
    kind = np.zeros(n_v, dtype=np.int64)
    sel = np.flatnonzero(ok[cv])         # the rest only on the corners of possible ones
    if len(sel):
        _classify(vertices, cross, face_error, tolerance, cv[sel], cx[sel], cy[sel], cf[sel],
                  group[sel], (group != group[np.maximum(nxt, 0)])[sel] & (nxt[sel] >= 0),
                  ok & ~has_b, ok & has_b, normal, deviation, kind)
    return _Fans(cv, cx, cy, nxt, group, order, start, kind, normal, deviation)


def _classify(vertices, cross, face_error, tolerance, cv, cx, cy, cf, group, switch,
              one_plane, two_planes, normal, deviation, kind):
    """Planes, heights, turns and crease segments of the possible vertices (in place)."""
    n_v = len(vertices)
    in_a, in_b = group == 0, group == 1
    # plane normals: area-weighted means of each group's faces
    for g, chosen in ((0, in_a), (1, in_b)):
        for axis in range(3):
            normal[:, g, axis] = np.bincount(cv[chosen], weights=cross[cf[chosen], axis],
                                             minlength=n_v)
    normal[:] = _unit(normal)
    g = group
    n_c = normal[cv, g]
    origin = vertices[cv]
    ex, ey = vertices[cx] - origin, vertices[cy] - origin
    hx = np.einsum('ij,ij->i', ex, n_c)
    hy = np.einsum('ij,ij->i', ey, n_c)
    hi = np.zeros((n_v, 2))
    lo = np.zeros((n_v, 2))
    np.maximum.at(hi, (cv, g), np.maximum(hx, hy))
    np.minimum.at(lo, (cv, g), np.minimum(hx, hy))
    height = (hi - lo).max(axis=1)                       # 0 is in both ranges
    # each fan triangle turns positively about v in its plane; the angles add up
    px = ex - hx[:, None] * n_c
    py = ey - hy[:, None] * n_c
    turn = np.einsum('ij,ij->i', np.cross(px, py), n_c)
    scale2 = np.maximum(np.einsum('ij,ij->i', px, px), np.einsum('ij,ij->i', py, py))
    positive = turn > COLLINEAR * scale2
    sweep = np.arctan2(turn, np.einsum('ij,ij->i', px, py))
    swept = np.zeros((n_v, 2))
    for k in (0, 1):
        swept[:, k] = np.bincount(cv[g == k], weights=sweep[g == k], minlength=n_v)
    negative = np.zeros(n_v, dtype=bool)
    negative[cv[~positive]] = True
    # crease: exactly two switches between the groups around v
    n_switch = np.bincount(cv[switch], minlength=n_v)
    fan_error = np.zeros(n_v)
    np.maximum.at(fan_error, cv, face_error[cf])
    # a star-shaped fan turns once (2 pi); a crease's half-fans each turn about pi, less
    # or more by the angle under which the vertex's offset from the crease segment is seen
    # (measured exactly by the line test below; float32 noise makes ~1e-6 rad of it)
    planar = one_plane & ~negative & (np.abs(swept[:, 0] - 2 * np.pi) < SWEEP)
    crease = (two_planes & ~negative & (n_switch == 2)
              & (np.abs(swept - np.pi) < SWEEP).all(axis=1))
    # the crease segment: the two neighbours where the runs meet
    line = np.full(n_v, np.inf)
    sw = np.flatnonzero(switch & crease[cv])
    if len(sw):
        sw = sw[np.argsort(cv[sw], kind='stable')]
        a_end, b_end = cy[sw[0::2]], cy[sw[1::2]]
        v = cv[sw[0::2]]
        a, b = vertices[a_end], vertices[b_end]
        ab = b - a
        t = np.einsum('ij,ij->i', vertices[v] - a, ab) / np.einsum('ij,ij->i', ab, ab)
        off = np.linalg.norm(np.cross(vertices[v] - a, ab), axis=1) / np.linalg.norm(ab, axis=1)
        line[v] = np.where((t > 0) & (t < 1), off, np.inf)
    deviation[:] = np.where(planar, height, np.where(crease, height + line, np.inf))
    total = fan_error + deviation
    kind[:] = np.where(planar & (total <= tolerance), PLANAR,
                       np.where(crease & (total <= tolerance), CREASE, 0))


# ------------------------------------------------------------ ear clipping
def _cross(o, a, b):
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def ear_clip(points, forbidden=None, height=0.0):
    """
    Triangulate a simple counter-clockwise polygon by ear clipping, best ear first.

    Parameters
    ----------
    points : sequence of (x, y)
        The polygon, counter-clockwise, no repeated point.
    forbidden : callable (i, j) -> bool, optional
        A diagonal between polygon vertices ``i`` and ``j`` that must not be
        made (an edge the mesh already has).
    height : float
        Slivers: a triangle is made only if its smallest height (twice its
        area over its longest side) exceeds this (a length; 0: only float
        noise, :data:`COLLINEAR`, counts as degenerate); a vertex nearer
        than this to the line through its neighbours is no ear tip, and one
        nearer than this to an ear's triangle blocks it. Scanned and
        float32 data put "collinear" points that far apart.

    Returns
    -------
    list of (i, j, k) or None
        Counter-clockwise triangles by polygon index, ``len(points) - 2`` of
        them; None when no triangulation without a degenerate, flipped or
        forbidden triangle was found.

    Notes
    -----
    An ear is a strictly convex vertex whose triangle holds no other polygon
    vertex (inside or on it); of the ears the one whose triangle is best
    shaped (largest area over the sum of its squared sides) is clipped
    first, ties by the lowest index, so the result is deterministic and
    avoids slivers when it can.

    """
    n = len(points)
    pts = [(float(p[0]), float(p[1])) for p in points]
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    diam2 = (max(xs) - min(xs)) ** 2 + (max(ys) - min(ys)) ** 2
    eps = COLLINEAR * diam2

    def fat(pa, pb, pc):
        """Whether the triangle is counter-clockwise and no sliver."""
        longest = math.sqrt(max((pa[0] - pb[0]) ** 2 + (pa[1] - pb[1]) ** 2,
                                (pb[0] - pc[0]) ** 2 + (pb[1] - pc[1]) ** 2,
                                (pc[0] - pa[0]) ** 2 + (pc[1] - pa[1]) ** 2))
        return _cross(pa, pb, pc) > max(eps, height * longest)

    if n < 3:
        return None
    if n == 3:
        return [(0, 1, 2)] if fat(*pts) else None
    prev = [(i - 1) % n for i in range(n)]
    nxt = [(i + 1) % n for i in range(n)]
    alive = [True] * n

    def convex(i):
        pa, pb, pc = pts[prev[i]], pts[i], pts[nxt[i]]
        base = math.sqrt((pc[0] - pa[0]) ** 2 + (pc[1] - pa[1]) ** 2)
        return _cross(pa, pb, pc) > max(eps, height * base)

    concave = {i for i in range(n) if not convex(i)}
    # many concave vertices: test them with arrays, not one by one
    px, py = np.array(xs), np.array(ys)
    mask = np.zeros(n, dtype=bool)
    mask[list(concave)] = True

    def holds_concave(a, b, c, pa, pb, pc):
        """Whether a concave vertex other than a, b, c lies in, on or near triangle (a, b, c)."""
        # margins: the cross product of an edge with a point is its length times the distance
        mab = eps + height * math.sqrt((pb[0] - pa[0]) ** 2 + (pb[1] - pa[1]) ** 2)
        mbc = eps + height * math.sqrt((pc[0] - pb[0]) ** 2 + (pc[1] - pb[1]) ** 2)
        mca = eps + height * math.sqrt((pa[0] - pc[0]) ** 2 + (pa[1] - pc[1]) ** 2)
        if len(concave) <= _VECTOR_TEST:
            for j in concave:
                if j == a or j == c or j == b:
                    continue
                p = pts[j]
                if (_cross(pa, pb, p) >= -mab and _cross(pb, pc, p) >= -mbc
                        and _cross(pc, pa, p) >= -mca):
                    return True
            return False
        js = np.flatnonzero(mask)
        js = js[(js != a) & (js != b) & (js != c)]
        qx, qy = px[js], py[js]
        inside = (((pb[0] - pa[0]) * (qy - pa[1]) - (pb[1] - pa[1]) * (qx - pa[0]) >= -mab)
                  & ((pc[0] - pb[0]) * (qy - pb[1]) - (pc[1] - pb[1]) * (qx - pb[0]) >= -mbc)
                  & ((pa[0] - pc[0]) * (qy - pc[1]) - (pa[1] - pc[1]) * (qx - pc[0]) >= -mca))
        return bool(inside.any())

    def ear(i):
        a, c = prev[i], nxt[i]
        pa, pb, pc = pts[a], pts[i], pts[c]
        if not fat(pa, pb, pc):
            return None
        area = _cross(pa, pb, pc)
        if forbidden is not None and forbidden(a, c):
            return None
        if holds_concave(a, i, c, pa, pb, pc):
            return None
        sides = ((pa[0] - pb[0]) ** 2 + (pa[1] - pb[1]) ** 2 + (pb[0] - pc[0]) ** 2
                 + (pb[1] - pc[1]) ** 2 + (pc[0] - pa[0]) ** 2 + (pc[1] - pa[1]) ** 2)
        return area / sides

    version = [0] * n
    heap = []

    def push(i):
        version[i] += 1
        quality = ear(i)
        if quality is not None:
            heapq.heappush(heap, (-quality, i, version[i]))

    for i in range(n):
        push(i)
    triangles, left = [], n
    while left > 3:
        if not heap:   # ears only re-tested beside a clip: rescan once before giving up
            for i in range(n):
                if alive[i]:
                    push(i)
            if not heap:
                return None
        _, i, ver = heapq.heappop(heap)
        if not alive[i] or ver != version[i]:
            continue
        a, c = prev[i], nxt[i]
        triangles.append((a, i, c))
        alive[i] = False
        nxt[a], prev[c] = c, a
        left -= 1
        for j in (a, c):
            if j in concave and convex(j):
                concave.discard(j)
                mask[j] = False
            push(j)
    i = next(k for k in range(n) if alive[k])
    last = (prev[i], i, nxt[i])
    if not fat(pts[last[0]], pts[last[1]], pts[last[2]]):
        return None
    triangles.append(last)
    return triangles


def _plane_basis(normal):
    """Two unit vectors spanning the plane of the unit ``normal`` (3-tuples)."""
    nx, ny, nz = normal
    if abs(nx) < 0.9:            # u = normal x e_x
        u = (0.0, nz, -ny)
    else:                        # u = normal x e_y
        u = (-nz, 0.0, nx)
    length = math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
    u = (u[0] / length, u[1] / length, u[2] / length)
    w = (ny * u[2] - nz * u[1], nz * u[0] - nx * u[2], nx * u[1] - ny * u[0])
    return u, w


def _normal3(p, q, r):
    """Cross product (q - p) x (r - p) of 3-tuples."""
    ax, ay, az = q[0] - p[0], q[1] - p[1], q[2] - p[2]
    bx, by, bz = r[0] - p[0], r[1] - p[1], r[2] - p[2]
    return (ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx)


# ----------------------------------------------------------------- removal
class _Round:
    """One round's removals on the current mesh (private)."""

    def __init__(self, points, faces, fans, edges, area_eps, sliver):
        self.points, self.faces, self.fans = points, faces, fans
        self.edges, self.area_eps, self.sliver = edges, area_eps, sliver
        self.made = set()            # faces made this round, as sorted vertex triples
        self.n_v = len(points)
        self.cx = fans.corner_x.tolist()
        self.cy = fans.corner_y.tolist()
        self.nxt = fans.corner_next.tolist()
        self.group = fans.corner_group.tolist()
        self.order = fans.order
        self.start = fans.start

    def link(self, v):
        """Corners of v in order around it (counter-clockwise seen from outside), or None."""
        corners = self.order[self.start[v]:self.start[v + 1]]
        first = int(corners[0])
        ring, c = [first], self.nxt[first]
        while c != first and c >= 0 and len(ring) <= len(corners):
            ring.append(c)
            c = self.nxt[c]
        return ring if c == first and len(ring) == len(corners) else None

    def _key(self, a, b):
        return a * self.n_v + b if a < b else b * self.n_v + a

    def _triangulate(self, polygon, normal):
        """Ear-clip a hole (vertex ids) in the plane of ``normal``; (triangles, reason)."""
        normal = tuple(float(c) for c in normal)
        u, w = _plane_basis(normal)
        p = [self.points[i] for i in polygon]
        cx = sum(q[0] for q in p) / len(p)
        cy = sum(q[1] for q in p) / len(p)
        cz = sum(q[2] for q in p) / len(p)
        points = [((q[0] - cx) * u[0] + (q[1] - cy) * u[1] + (q[2] - cz) * u[2],
                   (q[0] - cx) * w[0] + (q[1] - cy) * w[1] + (q[2] - cz) * w[2]) for q in p]
        forbidden = (lambda i, j: self._key(polygon[i], polygon[j]) in self.edges)
        tris = ear_clip(points, forbidden, self.sliver)
        if tris is None:  # slivers where unavoidable (a finely divided convex hole)
            tris = ear_clip(points, forbidden)
        if tris is None:
            # tell a forbidden diagonal from a hole that cannot be clipped at all
            return None, ('duplicate_edge' if ear_clip(points) is not None
                          else 'no_triangulation')
        # the ears must tile the polygon: their areas add up to its own (no overlap)
        area = 0.5 * sum(points[i - 1][0] * points[i][1] - points[i][0] * points[i - 1][1]
                         for i in range(len(points)))
        ears = 0.5 * sum(_cross(points[a], points[b], points[c]) for a, b, c in tris)
        if not abs(ears - area) <= 1e-9 * abs(area):
            return None, 'no_triangulation'
        out = []
        for a, b, c in tris:
            n = _normal3(p[a], p[b], p[c])
            if (n[0] * normal[0] + n[1] * normal[1] + n[2] * normal[2] <= 0
                    or 0.5 * math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
                    <= self.area_eps):
                return None, 'flipped_triangle'
            out.append((polygon[a], polygon[b], polygon[c]))
        return out, None

    def _has_face(self, a, b, c, v):
        """Whether a face other than v's holds a, b and c."""
        faces_of = [set((self.order[self.start[x]:self.start[x + 1]] // 3).tolist())
                    for x in (a, b, c)]
        common = faces_of[0] & faces_of[1] & faces_of[2]
        return (tuple(sorted((a, b, c))) in self.made
                or any(v not in self.faces[f] for f in common))

    def remove(self, v):
        """Return (new triangles, fan faces) for removing v, or (None, reason)."""
        ring = self.link(v)
        if ring is None:
            return None, 'non_manifold_fan'
        kind = int(self.fans.kind[v])
        xs = [self.cx[c] for c in ring]
        fan = [c // 3 for c in ring]
        if kind == PLANAR:
            if len(xs) == 3 and self._has_face(*xs, v):
                return None, 'duplicate_face'
            tris, reason = self._triangulate(xs, self.fans.normal[v, 0])
            return (tris, fan) if tris is not None else (None, reason)
        groups = [self.group[c] for c in ring]
        k0 = next(i for i in range(len(ring)) if groups[i] != groups[i - 1])
        ring, xs, groups = ring[k0:] + ring[:k0], xs[k0:] + xs[:k0], groups[k0:] + groups[:k0]
        k = next(i for i in range(len(ring)) if groups[i] != groups[0])
        ends = (xs[0], xs[k])
        if self._key(*ends) in self.edges:
            return None, 'duplicate_edge'
        new = []
        for half, g in ((xs[:k + 1], groups[0]), (xs[k:] + xs[:1], groups[k])):
            tris, reason = self._triangulate(half, self.fans.normal[v, g])
            if tris is None:
                return None, reason
            new += tris
        return new, fan

    def commit(self, v, new):
        """Record the new edges of a removal (diagonals and the crease edge)."""
        for tri in new:
            self.made.add(tuple(sorted(tri)))
            for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
                self.edges.add(self._key(a, b))


def _edge_keys(faces, n_v):
    a, b = faces.ravel(), faces[:, [1, 2, 0]].ravel()
    return set(np.unique(np.minimum(a, b) * n_v + np.maximum(a, b)).tolist())


def _independent(candidates, fans, skip):
    """Greedy independent set of candidates in (valence, index) order, ``skip`` excluded."""
    valence = np.diff(fans.start)[candidates]
    ranked = candidates[np.lexsort((candidates, valence))].tolist()
    order, start, cx = fans.order, fans.start, fans.corner_x
    blocked, chosen = set(), []
    for v in ranked:
        if v in blocked or v in skip:
            continue
        chosen.append(v)
        blocked.update(cx[order[start[v]:start[v + 1]]].tolist())
    return chosen


def remove_flat_vertices(vertices, faces, tolerance: float, area_eps: float = 0.0,
                         angle: float = PLANE_ANGLE, max_rounds: int = 10_000) -> FlattenResult:
    """
    Remove the flat vertices of a closed, consistently wound triangle mesh.

    Parameters
    ----------
    vertices : (nv, 3) float
        Vertex positions (never moved).
    faces : (nf, 3) int
        Triangles, wound outward (counter-clockwise seen from outside).
    tolerance : float
        Largest move of the surface, a length (module doc: the bound is
        cumulative over repeated removals).
    area_eps : float
        A new triangle must have more area than this.
    angle : float
        Normals within this angle (radians) are candidates for one plane.
    max_rounds : int
        Safety stop on the number of rounds.

    Returns
    -------
    FlattenResult
        The mesh without its removable flat vertices and what was done.

    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    n_v = len(vertices)
    points = vertices.tolist()
    face_index = np.arange(len(faces))
    face_error = np.zeros(len(faces))
    removed = {PLANAR: [], CREASE: []}
    unsafe = {}                      # vertex -> reason, until its fan changes
    rounds = 0
    while rounds < max_rounds:
        rounds += 1
        fans = _detect(vertices, faces, face_error, tolerance, angle)
        candidates = np.flatnonzero(fans.kind > 0)
        chosen = _independent(candidates, fans, unsafe)
        if not chosen:
            break
        work = _Round(points, faces, fans, _edge_keys(faces, n_v), area_eps, SLIVER * tolerance)
        dead = np.zeros(len(faces), dtype=bool)
        new_faces, new_error = [], []
        for v in chosen:
            new, fan = work.remove(v)
            if new is None:
                unsafe[v] = fan
                continue
            work.commit(v, new)
            dead[fan] = True
            error = float(face_error[fan].max() + fans.deviation[v])
            new_faces += new
            new_error += [error] * len(new)
            removed[int(fans.kind[v])].append(v)
            for c in fans.order[fans.start[v]:fans.start[v + 1]]:
                unsafe.pop(int(fans.corner_x[c]), None)
        if not new_faces:
            continue
        faces = np.vstack([faces[~dead], np.array(new_faces, dtype=np.int64)])
        face_index = np.concatenate([face_index[~dead], np.full(len(new_faces), -1)])
        face_error = np.concatenate([face_error[~dead], new_error])
    # the unsafe ones still flat in the final mesh are the kept ones
    kept = {reason: [] for reason in REASONS}
    if unsafe:
        final = _detect(vertices, faces, face_error, tolerance, angle)
        for v, reason in sorted(unsafe.items()):
            if final.kind[v] > 0:
                kept[reason].append(v)
    used = np.zeros(n_v, dtype=bool)
    used[faces.ravel()] = True
    remap = np.cumsum(used) - 1
    vertex_index = np.flatnonzero(used)
    return FlattenResult(
        vertices[used], remap[faces], vertex_index, face_index,
        np.array(removed[PLANAR], dtype=np.int64), np.array(removed[CREASE], dtype=np.int64),
        {reason: np.array(v, dtype=np.int64) for reason, v in kept.items()},
        float(face_error.max()) if len(face_error) else 0.0, rounds)


# ------------------------------------------------------------ pipeline use
def flatten(vertices, faces, tol: Tolerances = TOL, size: float | None = None,
            max_rounds: int = 10_000) -> FlattenResult:
    """
    Remove flat vertices with the pipeline's tolerances (``flatten`` step).

    The largest move of the surface is ``tol.hole_plane * size`` (the
    holes step's plane tolerance), new triangles need more area than
    ``tol.area * size**2``, and normals within ``tol.flat_angle`` are
    candidates for one plane.

    Parameters
    ----------
    vertices, faces
        A closed mesh wound outward.
    tol : Tolerances
        Tolerances.
    size : float, optional
        Length the tolerances are relative to (the object's bounding-box
        diagonal); default this mesh's own.
    max_rounds : int
        As :func:`remove_flat_vertices` (0: remove nothing).

    """
    vertices = np.asarray(vertices, dtype=np.float64)
    if size is None:
        size = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    return remove_flat_vertices(vertices, faces, tol.hole_plane * size,
                                area_eps=tol.area * size ** 2, angle=tol.flat_angle,
                                max_rounds=max_rounds)


def describe(results, tolerance: float, shown: int = 5) -> tuple:
    """
    Return the counts and messages of the ``flatten`` step over several bodies.

    Parameters
    ----------
    results : sequence of (FlattenResult, vertex_origin)
        Per body, its result and the input vertex number of each of its
        vertices (``-1``: a vertex made by an earlier step).
    tolerance : float
        The largest move allowed, m (for the message).
    shown : int
        How many vertex numbers a message lists.

    Returns
    -------
    counts : dict
        ``removed_planar``, ``removed_crease``, ``kept_unsafe``, ``vertices``,
        ``faces`` (after the step, all bodies), ``max_move`` (m, the bound).
    messages : tuple of str

    """
    def names(indices, origin):
        named = [int(origin[i]) for i in indices[:shown]]
        text = ', '.join(str(i) if i >= 0 else 'new' for i in named)
        return text + (', ...' if len(indices) > shown else '')

    planar = sum(len(r.removed_planar) for r, _ in results)
    crease = sum(len(r.removed_crease) for r, _ in results)
    kept = sum(r.n_kept for r, _ in results)
    move = max((r.deviation for r, _ in results), default=0.0)
    messages = []
    if planar or crease:
        messages.append(
            f'removed {planar + crease} flat vertices ({planar} inside a planar face: fan '
            f'centres, subdivision points; {crease} on a straight crease) and re-triangulated '
            f'their holes; the surface moved at most {move:.3g} m (tolerance '
            f'{tolerance:.3g} m)')
    for index, (result, origin) in enumerate(results):
        for reason, vertices in result.kept.items():
            if len(vertices):
                what = {'duplicate_edge': 'would make a duplicate edge',
                        'duplicate_face': 'would make a duplicate face',
                        'no_triangulation': 'leaves a hole ear clipping cannot fill',
                        'flipped_triangle': 'would make a flipped or zero-area triangle',
                        'non_manifold_fan': 'has faces that are not one fan'}[reason]
                messages.append(
                    f'kept {len(vertices)} flat vertices of body {index} whose removal '
                    f'{what}: input vertices {names(vertices, origin)}')
    counts = {'removed_planar': planar, 'removed_crease': crease, 'kept_unsafe': kept,
              'vertices': int(sum(len(r.vertices) for r, _ in results)),
              'faces': int(sum(len(r.faces) for r, _ in results)), 'max_move': move}
    return counts, tuple(messages)
