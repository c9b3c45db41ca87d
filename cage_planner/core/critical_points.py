"""
Critical points of the inter-finger distance: the nodes of the caging graph.

Section IV.A of the paper: frictionless equilibrium grasps of a polyhedron,
which are exactly the critical points of d(s) in contact space, are

* VV: any vertex pair (u, v); u = v gives d = 0, the escapes (Definition 7);
* VE: a vertex u and the foot of its perpendicular on an edge e, if the foot
  is strictly inside e (u not an end of e);
* VF: a vertex u and the foot of its perpendicular on the plane of a face f,
  if strictly inside f (u not a vertex of f);
* EE: the unique closest points of two non-parallel edge lines, if strictly
  inside both edges (edges sharing no vertex).

Each is the minimum of d on one boundary cell (feature x feature) of a
polychoron P_ij, when that minimum is unique and interior to the cell. The
degenerate cells (DESIGN.md section 6) have no node of their own and need
none, because the minimum of d on them is also attained on their boundary:

* parallel edges (EE with |sin| below ``tol.parallel``): d is constant along
  the common direction, so its minimum over the cell is reached on a VE or
  VV sub-cell;
* edge x face and face x face: an interior minimum would need the edge (or
  face) parallel to the other face, and then d is again constant along a
  direction and the minimum reaches the cell boundary. A non-degenerate
  interior minimum would need d = 0 there, i.e. a self-intersecting mesh.

Pairs are **unordered**: d is symmetric and the swap of the fingers maps
the escape set to itself, so every sigma is the same on the quotient by
the swap (DESIGN.md section 2). A pair of global feature ids is canonical
when ``x <= y``; since ids are grouped by kind (vertices, then edges, then
faces) the lower id is also the lower-dimensional feature.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .polyhedron import EDGE, FACE, Polyhedron, VERTEX

VV, VE, VF, EE = 0, 1, 2, 3
NODE_TYPE_NAMES = ('vertex-vertex', 'vertex-edge', 'vertex-face', 'edge-edge')


@dataclass(frozen=True)
class PairBatch:
    """
    Evaluated candidate pairs.

    Attributes
    ----------
    valid : (n,) bool
        The pair is a node of the caging graph.
    node_type : (n,) int8
        VV, VE, VF or EE (meaningless where not valid).
    d : (n,) float
        Opening at the node (NaN where not valid).
    p1 : (n, 3) float
        Finger point on feature ``x`` (NaN where not valid).
    p2 : (n, 3) float
        Finger point on feature ``y`` (NaN where not valid).

    """

    valid: np.ndarray
    node_type: np.ndarray
    d: np.ndarray
    p1: np.ndarray
    p2: np.ndarray


def evaluate_pairs(poly: Polyhedron, x, y) -> PairBatch:
    """
    Evaluate canonical feature pairs ``(x[k], y[k])``, ``x <= y``.

    Parameters
    ----------
    poly : Polyhedron
        The object.
    x, y : (n,) int
        Global feature ids with ``x <= y``.

    Returns
    -------
    PairBatch

    """
    x = np.asarray(x, dtype=np.int64)
    y = np.asarray(y, dtype=np.int64)
    n = len(x)
    kx = poly.feature_kind(x)
    ky = poly.feature_kind(y)
    valid = np.zeros(n, dtype=bool)
    node_type = np.full(n, -1, dtype=np.int8)
    p1 = np.full((n, 3), np.nan)
    p2 = np.full((n, 3), np.nan)
    nv, nve = poly.n_vertices, poly.n_vertices + poly.n_edges
    cases = (
        (VV, (kx == VERTEX) & (ky == VERTEX), 0, 0),
        (VE, (kx == VERTEX) & (ky == EDGE), 0, nv),
        (VF, (kx == VERTEX) & (ky == FACE), 0, nve),
        (EE, (kx == EDGE) & (ky == EDGE), nv, nv),
    )
    for kind, mask, offset_x, offset_y in cases:
        if not mask.any():
            continue
        index = np.flatnonzero(mask)
        ok, q1, q2 = CLOSED_FORMS[kind](poly, x[index] - offset_x, y[index] - offset_y)
        index = index[ok]
        valid[index] = True
        node_type[index] = kind
        p1[index] = q1[ok]
        p2[index] = q2[ok]
    d = np.linalg.norm(p1 - p2, axis=1)
    return PairBatch(valid, node_type, d, p1, p2)


# ------------------------------------------------------------- closed forms
# Each takes LOCAL indices of one kind pair (vertex index, edge index, face
# index) and returns (ok (k,) bool, p1 (k, 3), p2 (k, 3)). The arithmetic
# lives in the shape-generic kernels below (``edge_parameter`` etc.), shared with
# ``CagingGraph.polychoron_node_lists``: they broadcast over any leading axes (points
# (..., 3), scalars (...)), and every value is the same IEEE operation on the
# same operands whatever the shapes, so both paths give bit-identical results.

def dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """
    Row-wise dot product of broadcastable (..., 3) arrays: shape (...).

    Summed left to right, ``(x0 y0 + x1 y1) + x2 y2``: the order numpy's
    ``(x * y).sum(axis=-1)`` uses for 3 terms (so the same bits), without its
    slow per-row reduction loop (one product, two adds: few calls on small arrays).
    """
    product = x * y
    return product[..., 0] + product[..., 1] + product[..., 2]


class EdgeData(NamedTuple):
    """
    Constants of edges, gathered or broadcast (``...`` any leading shape).

    start, vector : (..., 3) float (``a``, ``b - a``); length2, inv_length2 :
    (...) float; end0, end1 : (...) int, the vertex indices a and b.
    """

    start: np.ndarray
    vector: np.ndarray
    length2: np.ndarray
    inv_length2: np.ndarray
    end0: np.ndarray
    end1: np.ndarray


class FaceData(NamedTuple):
    """
    Constants of faces (``...`` any leading shape; see ``GeometryTables``).

    origin, normal, e0, e1 : (..., 3) float; g00, g01, g11, inv_det : (...)
    float; corner0, corner1, corner2 : (...) int vertex indices.
    """

    origin: np.ndarray
    normal: np.ndarray
    e0: np.ndarray
    e1: np.ndarray
    g00: np.ndarray
    g01: np.ndarray
    g11: np.ndarray
    inv_det: np.ndarray
    corner0: np.ndarray
    corner1: np.ndarray
    corner2: np.ndarray


def edge_data(poly, e) -> EdgeData:
    """:class:`EdgeData` of local edge indices ``e`` (k,)."""
    geo = poly.geometry
    ends = poly.edges[e]
    return EdgeData(geo.edge_start[e], geo.edge_vector[e], geo.edge_length2[e],
                    geo.edge_inv_length2[e], ends[:, 0], ends[:, 1])


def face_data(poly, f) -> FaceData:
    """:class:`FaceData` of local face indices ``f`` (k,) (a polygon's first three corners)."""
    geo = poly.geometry
    corners = poly.faces[f] if poly.is_triangulated else poly.face_corners_padded[f, :3]
    return FaceData(geo.face_origin[f], poly.face_normals[f], geo.face_e0[f], geo.face_e1[f],
                    geo.face_g00[f], geo.face_g01[f], geo.face_g11[f], geo.face_inv_det[f],
                    corners[:, 0], corners[:, 1], corners[:, 2])


def vertex_vertex(poly, u, v):
    """Any vertex pair is a node; u = v is an escape."""
    return np.ones(len(u), dtype=bool), poly.vertices[u], poly.vertices[v]


def vertex_edge(poly, u, e):
    """Foot of vertex u on edge e = (a, b): t = (u - a).(b - a) / |b - a|^2."""
    point = poly.vertices[u]
    edge = edge_data(poly, e)
    ok, t = edge_parameter(poly.tol.interior, point, u, edge)
    return ok, point, edge.start + t[:, None] * edge.vector


def edge_parameter(tol, point, u, edge: EdgeData):
    """
    Kernel of :func:`vertex_edge`: ``(ok, t)`` of points (..., 3) with vertex ids u.

    The foot is ``edge.start + t[..., None] * edge.vector``.
    """
    t = dot(point - edge.start, edge.vector) * edge.inv_length2
    ok = (u != edge.end0) & (u != edge.end1) & (t > tol) & (t < 1.0 - tol)
    return ok, t


def vertex_face(poly, u, f):
    """
    Foot of vertex u on the plane of face f, kept if strictly inside f.

    Barycentric coordinates of the foot from the face's precomputed Gram
    matrix (``Polyhedron.geometry``); the normal component drops out.
    """
    point = poly.vertices[u]
    if not poly.is_triangulated:
        ok, height = polygon_height(poly, point, u, f)
        return ok, point, point - height[:, None] * poly.face_normals[f]
    face = face_data(poly, f)
    ok, height = face_height(poly.tol.interior, point, u, face)
    return ok, point, point - height[:, None] * face.normal


def polygon_height(poly, point, u, f):
    """
    :func:`face_height` for polygon faces: ``(ok, h)`` of points (k, 3), vertex ids u, faces f.

    A triangle face is tested as the triangle model tests it (barycentric
    coordinates, :func:`face_height`); a larger convex polygon by its edge
    lines: the foot is strictly inside when its distance from the line of
    every edge k, ``(point - corner_k) . inward_k`` (the normal component
    drops out), exceeds ``tol.interior`` times the face's width across edge
    k (``GeometryTables.corner_width``), the barycentric test's meaning.
    """
    geo, tol = poly.geometry, poly.tol.interior
    sizes = poly.face_sizes[f]
    ok = np.zeros(len(f), dtype=bool)
    height = np.zeros(len(f))
    small = np.flatnonzero(sizes == 3)
    if len(small):
        ok[small], height[small] = face_height(tol, point[small], u[small],
                                               face_data(poly, f[small]))
    big = np.flatnonzero(sizes > 3)
    if len(big):
        fb = f[big]
        height[big] = dot(point[big] - geo.face_origin[fb], poly.face_normals[fb])
        first, size, p, v = poly.face_ptr[fb], sizes[big], point[big], u[big]
        inside = np.ones(len(big), dtype=bool)
        for k in range(int(size.max())):   # faces with fewer corners repeat their last edge
            slot = first + np.minimum(k, size - 1)
            corner = poly.face_corners[slot]
            inside &= corner != v
            inside &= (dot(p - poly.vertices[corner], geo.corner_inward[slot])
                       > tol * geo.corner_width[slot])
        ok[big] = inside
    return ok, height


def face_height(tol, point, u, face: FaceData):
    """
    Kernel of :func:`vertex_face`: ``(ok, h)`` of points (..., 3) with vertex ids u.

    h is the height over the face plane: the foot is ``point - h[..., None] * face.normal``.
    """
    rel = point - face.origin
    height = dot(rel, face.normal)
    d20 = dot(rel, face.e0)
    d21 = dot(rel, face.e1)
    beta = (face.g11 * d20 - face.g01 * d21) * face.inv_det
    gamma = (face.g00 * d21 - face.g01 * d20) * face.inv_det
    ok = ((beta > tol) & (gamma > tol) & (1.0 - beta - gamma > tol)
          & (face.corner0 != u) & (face.corner1 != u) & (face.corner2 != u))
    return ok, height


def edge_edge(poly, e1, e2):
    """
    Closest points of two edge lines (a + s u, c + t v), kept if unique and interior.

    With w = a - c: s = (B E - C D) / den, t = (A E - B D) / den, where
    A = u.u, B = u.v, C = v.v, D = u.w, E = v.w and den = A C - B^2 =
    A C sin^2(angle). Parallel edges (sin below ``tol.parallel``) have no
    unique closest pair; their minimum lies on a VE or VV cell (module doc).
    """
    first, second = edge_data(poly, e1), edge_data(poly, e2)
    ok, s, t = edge_parameters(poly.tol, first, second)
    return (ok, first.start + s[:, None] * first.vector,
            second.start + t[:, None] * second.vector)


def edge_parameters(tol, first: EdgeData, second: EdgeData):
    """
    Kernel of :func:`edge_edge`: ``(ok, s, t)`` of two broadcastable edge sets.

    The closest points are ``start + s[..., None] * vector`` on each.
    """
    a, u, A = first.start, first.vector, first.length2
    c, v, C = second.start, second.vector, second.length2
    w = a - c
    B = dot(u, v)
    D = dot(u, w)
    E = dot(v, w)
    den = A * C - B * B
    shared = ((first.end0 == second.end0) | (first.end0 == second.end1)
              | (first.end1 == second.end0) | (first.end1 == second.end1))
    not_parallel = den > (tol.parallel ** 2) * A * C
    safe = np.where(not_parallel, den, 1.0)
    s = (B * E - C * D) / safe
    t = (A * E - B * D) / safe
    ok = (~shared & not_parallel & (s > tol.interior) & (s < 1.0 - tol.interior)
          & (t > tol.interior) & (t < 1.0 - tol.interior))
    return ok, s, t


CLOSED_FORMS = {VV: vertex_vertex, VE: vertex_edge, VF: vertex_face, EE: edge_edge}


# --------------------------------------------------------- whole-mesh counts
def count_nodes(poly: Polyhedron, chunk: int = 1 << 17) -> dict[str, int]:
    """
    Count every node of the caging graph by type, without storing them.

    Unordered pairs (module doc); VV includes the nv diagonal escapes. Work
    is O(nv ne + nv nf + ne^2) closed-form evaluations in chunks of about
    ``chunk`` pairs, memory O(chunk).

    Returns
    -------
    dict
        ``{"vertex-vertex": n, "vertex-edge": n, "vertex-face": n,
        "edge-edge": n, "total": n}``.

    """
    counts = {NODE_TYPE_NAMES[VV]: poly.n_vertices * (poly.n_vertices + 1) // 2}
    nv, ne, nf = poly.n_vertices, poly.n_edges, poly.n_faces
    vertex_ids = np.arange(nv)
    edge_ids = np.arange(ne)
    face_ids = np.arange(nf)
    jobs = ((VE, vertex_ids, edge_ids, vertex_edge),
            (VF, vertex_ids, face_ids, vertex_face),
            (EE, edge_ids, edge_ids, edge_edge))
    for kind, first, second, closed_form in jobs:
        total = 0
        for x, y in pair_chunks(first, second, chunk, upper=kind == EE):
            total += int(np.count_nonzero(closed_form(poly, x, y)[0]))
        counts[NODE_TYPE_NAMES[kind]] = total
    counts['total'] = sum(counts.values())
    return counts


def pair_chunks(first, second, chunk, upper):
    """Yield (x, y) id arrays covering first x second (x < y only if ``upper``)."""
    rows = max(1, chunk // max(1, len(second)))
    for start in range(0, len(first), rows):
        x = first[start:start + rows]
        xx = np.repeat(x, len(second))
        yy = np.tile(second, len(x))
        if upper:
            keep = xx < yy
            xx, yy = xx[keep], yy[keep]
        yield xx, yy
