"""
Convex polygon faces from coplanar triangles (paper Section II; issue 8, item 4).

The paper's polyhedron has convex faces ("non-convex faces must be divided
into convex faces"); a triangle mesh of it splits each face into triangles,
and the splitting edges (*flat* edges: both sides in one plane) become
features of a triangle model, with critical points of their own that the
polyhedron does not have. This module groups the triangles back into convex
polygons, so a fan-triangulated box searches like the 6-face box.

Rule (Hertel and Mehlhorn's greedy merge, run on the given triangulation):
visit the interior edges in edge order (sorted vertex pairs, so the order
depends on the numbering only, never on coordinates) and remove an edge
when the two polygons it separates

* are coplanar: every corner of each lies within ``tol.coplanar * size`` of
  the other's reference plane (the plane of its lowest-numbered triangle),
  with normals on the same side;
* merge into a *strictly* convex polygon: at both ends of the edge the
  merged polygon turns left by more than ``tol.coplanar`` (the sine of the
  turn), so every corner of a merged polygon is a real corner;
* have at most :data:`MAX_CORNERS` corners together (bounds the per-face work).

A convex face triangulated on its own corners always merges back to one
polygon, whatever the triangulation and the visiting order: two adjacent
pieces of a convex polygon whose corners are the polygon's own corners
merge into another such piece. A vertex that is not a corner of its face
(a fan's centre, a point in the middle of a straight crease) stops the
merge at it, so it stays a feature: the object pipeline removes such flat
vertices first (``object_pipeline``). A non-convex planar face is split
into convex pieces, as the paper asks, and the splitting edges stay flat
edges of the model.

Corners of a merged polygon run counter-clockwise seen from outside (the
triangles' winding), starting at its lowest vertex number; a triangle that
merges with nothing keeps its own corner order, so a mesh without coplanar
neighbours has exactly the triangle model (``merge_coplanar`` returns None).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

#: Largest number of corners of one merged polygon face.
MAX_CORNERS = 64


@dataclass(frozen=True)
class PolygonTable:
    """
    Polygon faces of a triangle mesh, as CSR arrays.

    Attributes
    ----------
    ptr : (nf + 1,) int64
        Face ``f``'s corners are ``corners[ptr[f]:ptr[f + 1]]``.
    corners : (s,) int64
        Vertex indices, counter-clockwise seen from outside.
    triangle_face : (nt,) int64
        The polygon face each triangle belongs to.

    """

    ptr: np.ndarray
    corners: np.ndarray
    triangle_face: np.ndarray

    @property
    def n_faces(self) -> int:
        return len(self.ptr) - 1

    @property
    def sizes(self) -> np.ndarray:
        """(nf,) int64: corners per face."""
        return np.diff(self.ptr)

    @classmethod
    def of_triangles(cls, faces: np.ndarray) -> 'PolygonTable':
        """Each triangle its own face (the triangle model)."""
        n = len(faces)
        return cls(np.arange(0, 3 * n + 1, 3, dtype=np.int64),
                   np.asarray(faces, dtype=np.int64).ravel().copy(),
                   np.arange(n, dtype=np.int64))


#: Rounding of the input coordinates allowed for, in units in the last place of
#: the largest coordinate (a mesh far from its origin is only that planar).
INPUT_ULPS = 64


def merge_coplanar(unit, faces, edges, edge_faces, tol, noise=0.0) -> PolygonTable | None:
    """
    Group coplanar triangles into strictly convex polygons (module doc).

    Parameters
    ----------
    unit : (nv, 3) float
        Vertex positions of the validated mesh in its unit frame (size about 1,
        ``Frame.unit``): every test is then the same in every frame.
    faces : (nt, 3) int
        Triangles, counter-clockwise seen from outside.
    edges, edge_faces : (ne, 2) int
        The triangle mesh's edges (sorted vertex pairs, in sorted order) and
        the two triangles at each.
    tol : Tolerances
        ``tol.coplanar`` is used, relative to the mesh's size.
    noise : float
        The input coordinates' own rounding in the unit frame
        (:data:`INPUT_ULPS` ulps of the largest user coordinate, scaled as
        ``unit`` is): added to the plane distance and to the turn test, so
        a mesh far from its origin groups as it does near it.

    Returns
    -------
    PolygonTable or None
        None when no two triangles merge (the triangle model as it is).

    """
    eps = tol.coplanar
    size = 2.0 * float(np.linalg.norm(unit - unit.mean(axis=0), axis=1).max())
    near = eps * size + noise          # a point this close to a plane is on it
    tri = unit[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    offset = np.einsum('ij,ij->i', normal, tri[:, 0])
    # vectorised first cut: the two triangles' opposite corners lie on each
    # other's planes and the normals agree (the exact test is on polygons below)
    t1, t2 = edge_faces[:, 0], edge_faces[:, 1]
    far1 = faces[t1].sum(axis=1) - edges.sum(axis=1)   # the corner of t1 off the edge
    far2 = faces[t2].sum(axis=1) - edges.sum(axis=1)
    gap1 = np.abs(np.einsum('ij,ij->i', unit[far2], normal[t1]) - offset[t1])
    gap2 = np.abs(np.einsum('ij,ij->i', unit[far1], normal[t2]) - offset[t2])
    flat = ((gap1 <= near) & (gap2 <= near)
            & (np.einsum('ij,ij->i', normal[t1], normal[t2]) > 0.0))
    candidates = np.flatnonzero(flat)
    if not len(candidates):
        return None
    # polygon state: triangle -> root (union-find), root -> corner cycle and
    # reference triangle (the lowest-numbered one: its plane is the polygon's)
    parent = np.arange(len(faces))
    cycles: dict[int, list[int]] = {}
    reference: dict[int, int] = {}

    def root(t: int) -> int:
        r = t
        while parent[r] != r:
            r = parent[r]
        while parent[t] != r:
            parent[t], t = r, parent[t]
        return r

    def cycle(r: int) -> list[int]:
        c = cycles.get(r)
        return c if c is not None else faces[r].tolist()

    def on_plane(corners: list[int], t: int) -> bool:
        heights = unit[corners] @ normal[t] - offset[t]
        return bool(np.abs(heights).max() <= near)

    points = unit.tolist()     # scalar arithmetic: np.cross on single vectors is slow

    def turns_left(a: int, b: int, c: int, n) -> bool:
        (ax, ay, az), (bx, by, bz), (cx, cy, cz) = points[a], points[b], points[c]
        ux, uy, uz = bx - ax, by - ay, bz - az
        vx, vy, vz = cx - bx, cy - by, cz - bz
        lu = math.sqrt(ux * ux + uy * uy + uz * uz)
        lv = math.sqrt(vx * vx + vy * vy + vz * vz)
        turn = ((uy * vz - uz * vy) * n[0] + (uz * vx - ux * vz) * n[1]
                + (ux * vy - uy * vx) * n[2])
        return turn > eps * lu * lv + noise * (lu + lv)

    normal_list = normal.tolist()
    merged_any = False
    for e in candidates.tolist():
        p, q = root(int(t1[e])), root(int(t2[e]))
        if p == q:
            continue
        cp, cq = cycle(p), cycle(q)
        if len(cp) + len(cq) - 2 > MAX_CORNERS:
            continue
        a, b = int(edges[e, 0]), int(edges[e, 1])
        # in p the shared edge runs x -> y, in q y -> x (consistent winding)
        i = cp.index(a)
        x, y = (a, b) if cp[(i + 1) % len(cp)] == b else (b, a)
        ip, iq = cp.index(y), cq.index(x)
        from_p = cp[ip:] + cp[:ip]            # y ... x
        from_q = cq[iq:] + cq[:iq]            # x ... y
        if set(from_p[1:-1]) & set(from_q):   # more than the edge in common
            continue
        merged = from_p + from_q[1:-1]        # y ... x, then q's corners back to y
        ref_p, ref_q = reference.get(p, p), reference.get(q, q)
        if not (on_plane(cq, ref_p) and on_plane(cp, ref_q)):
            continue
        n = normal_list[min(ref_p, ref_q)]
        k = len(merged)
        ix = len(from_p) - 1                  # x's place in merged; y is at 0
        if not (turns_left(merged[ix - 1], x, merged[(ix + 1) % k], n)
                and turns_left(merged[-1], y, merged[1], n)):
            continue
        low, high = min(p, q), max(p, q)
        parent[high] = low
        cycles[low] = merged
        cycles.pop(high, None)
        reference[low] = min(ref_p, ref_q)
        merged_any = True
    if not merged_any:
        return None
    roots = np.array([root(t) for t in range(len(faces))])
    # faces numbered by their lowest triangle (roots are the lowest triangle)
    keys, triangle_face = np.unique(roots, return_inverse=True)
    ptr = [0]
    corners: list[int] = []
    for r in keys.tolist():
        c = cycles.get(r)
        if c is None:
            c = faces[r].tolist()
        else:
            start = c.index(min(c))
            c = c[start:] + c[:start]
        corners.extend(c)
        ptr.append(len(corners))
    return PolygonTable(np.asarray(ptr, dtype=np.int64), np.asarray(corners, dtype=np.int64),
                        triangle_face.astype(np.int64))
