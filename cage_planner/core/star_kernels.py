"""
The nodes among products of feature sets, compiled with numba (Definition 9 neighbourhoods).

:meth:`CagingGraph._nodes_in_products` evaluates, for each owner k, the
candidate pairs of ``first[k] x second[k]`` (kind-split vertex, edge and
face sets: VV, EE, VE both ways, VF both ways; edge-face and face-face
pairs are never nodes) with the numpy closed forms of
:mod:`critical_points`, then keeps each owner's valid nodes, sorted by key
and unique. :func:`product_nodes` does the same per pair, with the closed
forms of :mod:`kernels` (each the numpy one's IEEE operations in its
order; the polygon face model's tables, :func:`kernels.polygon_tables`,
cover triangle faces as well), so keys and openings are the numpy path's
bit for bit (test/test_caging_graph.py). A squeeze or a neighbourhood
query on a mesh of a few hundred faces is some 30 numpy calls on arrays of
a few dozen pairs; here it is one call.

Importing this module imports numba and :mod:`kernels`; the graph uses it
only where the compiled engine runs (``CagingGraph._compiled_products``).
"""

from __future__ import annotations

import math

from numba import njit
import numpy as np

from .kernels import _dot, _edge_edge, _foot_opening, _in_triangle, _key, _vertex_edge
from .kernels import polygon_tables


def product_tables(poly) -> tuple:
    """
    Return the tables :func:`product_nodes` reads: ``(fptr, pf, pi, ef, ei, ff)``.

    Those of the compiled polygon model (:func:`kernels.polygon_tables`);
    in the triangle model, whose faces all take the barycentric test, the
    corners' inward normals and widths are not read and are zeros.
    """
    if not poly.is_triangulated:
        return poly.derived('_kernel_polygon_tables', polygon_tables)
    geo = poly.geometry
    corners = poly.face_corners
    pi = np.ascontiguousarray(np.column_stack([corners, poly.face_edge_ids]), dtype=np.int64)
    ef = np.ascontiguousarray(np.column_stack([geo.edge_start, geo.edge_vector, geo.edge_length2,
                                               geo.edge_inv_length2]), dtype=np.float64)
    ff = np.ascontiguousarray(np.column_stack([
        geo.face_origin, poly.face_normals, geo.face_e0, geo.face_e1,
        geo.face_g00, geo.face_g01, geo.face_g11, geo.face_inv_det]), dtype=np.float64)
    return (np.ascontiguousarray(poly.face_ptr, dtype=np.int64), np.zeros((len(corners), 7)),
            pi, ef, np.ascontiguousarray(poly.edges, dtype=np.int64), ff)


@njit(cache=True)
def product_nodes(ptr, v1, e1, f1, v2, e2, f2, vertices, fptr, pf, pi, ef, ei, ff,
                  nv, ne, n, interior, parallel2):
    """
    Return ``(keys, d, bounds)``: each owner's nodes, sorted by key, unique.

    Parameters
    ----------
    ptr : (k + 1, 6) int64
        Owner k's LOCAL vertex, edge and face ids of the first side are
        ``v1[ptr[k, 0]:ptr[k + 1, 0]]``, ``e1[ptr[k, 1]:...]``,
        ``f1[ptr[k, 2]:...]``; of the second ``v2``, ``e2``, ``f2`` with
        columns 3, 4, 5.
    v1, e1, f1, v2, e2, f2 : int64 arrays
        The sets, concatenated over owners.
    vertices : (nv, 3) float
        Vertex coordinates (metres).
    fptr, pf, pi, ef, ei, ff : arrays
        :func:`kernels.polygon_tables` of the polyhedron.
    nv, ne, n : int
        Numbers of vertices, edges and features.
    interior, parallel2 : float
        ``tol.interior`` and ``tol.parallel ** 2``.

    Returns
    -------
    keys : (m,) int64
    d : (m,) float
        Openings (metres).
    bounds : (k + 1,) int64
        Owner k's nodes are ``keys[bounds[k]:bounds[k + 1]]``.

    """
    k = ptr.shape[0] - 1
    room = 0
    for o in range(k):
        a_v, a_e, a_f, b_v, b_e, b_f = ptr[o + 1] - ptr[o]
        room += a_v * b_v + a_e * b_e + a_v * b_e + b_v * a_e + a_v * b_f + b_v * a_f
    keys = np.empty(room, dtype=np.int64)
    d = np.empty(room)
    bounds = np.zeros(k + 1, dtype=np.int64)
    c = 0
    for o in range(k):
        start = c
        for a in range(ptr[o, 0], ptr[o + 1, 0]):            # VV
            x = v1[a]
            for b in range(ptr[o, 3], ptr[o + 1, 3]):
                y = v2[b]
                dx = vertices[x, 0] - vertices[y, 0]
                dy = vertices[x, 1] - vertices[y, 1]
                dz = vertices[x, 2] - vertices[y, 2]
                keys[c] = _key(x, y, n)
                d[c] = math.sqrt(_dot(dx, dy, dz, dx, dy, dz))
                c += 1
        for side in range(2):                               # VE, both ways
            va, vb = (0, 4) if side == 0 else (3, 1)
            verts = v1 if side == 0 else v2
            edges = e2 if side == 0 else e1
            for a in range(ptr[o, va], ptr[o + 1, va]):
                u = verts[a]
                px, py, pz = vertices[u, 0], vertices[u, 1], vertices[u, 2]
                for b in range(ptr[o, vb], ptr[o + 1, vb]):
                    e = edges[b]
                    ok, value = _vertex_edge(px, py, pz, u, ef[e, 0], ef[e, 1], ef[e, 2],
                                             ef[e, 3], ef[e, 4], ef[e, 5], ef[e, 7], ei[e, 0],
                                             ei[e, 1], interior)
                    if ok:
                        keys[c] = u * n + nv + e
                        d[c] = value
                        c += 1
        for side in range(2):                               # VF, both ways
            va, vb = (0, 5) if side == 0 else (3, 2)
            verts = v1 if side == 0 else v2
            faces = f2 if side == 0 else f1
            for b in range(ptr[o, vb], ptr[o + 1, vb]):
                fb = faces[b]
                ox, oy, oz = ff[fb, 0], ff[fb, 1], ff[fb, 2]
                nx, ny, nz = ff[fb, 3], ff[fb, 4], ff[fb, 5]
                first, last = fptr[fb], fptr[fb + 1]
                for a in range(ptr[o, va], ptr[o + 1, va]):
                    u = verts[a]
                    px, py, pz = vertices[u, 0], vertices[u, 1], vertices[u, 2]
                    ok = _inside(px, py, pz, u, fb, first, last, ox, oy, oz, pf, pi, ff,
                                 interior)
                    if ok:
                        rx, ry, rz = px - ox, py - oy, pz - oz
                        height = _dot(rx, ry, rz, nx, ny, nz)
                        keys[c] = u * n + nv + ne + fb
                        d[c] = _foot_opening(px, py, pz, height, nx, ny, nz)
                        c += 1
        for a in range(ptr[o, 1], ptr[o + 1, 1]):            # EE
            g = e1[a]
            for b in range(ptr[o, 4], ptr[o + 1, 4]):
                h = e2[b]
                ok, value = _edge_edge(ef[g, 0], ef[g, 1], ef[g, 2], ef[g, 3], ef[g, 4],
                                       ef[g, 5], ef[g, 6], ei[g, 0], ei[g, 1],
                                       ef[h, 0], ef[h, 1], ef[h, 2], ef[h, 3], ef[h, 4],
                                       ef[h, 5], ef[h, 6], ei[h, 0], ei[h, 1], interior,
                                       parallel2)
                if ok:
                    keys[c] = _key(nv + g, nv + h, n)
                    d[c] = value
                    c += 1
        c = start + _sorted_unique(keys, d, start, c)
        bounds[o + 1] = c
    return keys[:c], d[:c], bounds


@njit(cache=True)
def _inside(px, py, pz, u, fb, first, last, ox, oy, oz, pf, pi, ff, interior):
    """Whether vertex u's foot lies strictly inside face fb (``vertex_face``'s test)."""
    if last - first == 3:   # a triangle: barycentric (critical_points.face_height)
        return (_in_triangle(px - ox, py - oy, pz - oz, ff[fb, 6], ff[fb, 7], ff[fb, 8],
                             ff[fb, 9], ff[fb, 10], ff[fb, 11], ff[fb, 12], ff[fb, 13],
                             ff[fb, 14], ff[fb, 15], interior)
                and pi[first, 0] != u and pi[first + 1, 0] != u and pi[first + 2, 0] != u)
    for b in range(first, last):   # the edge lines (critical_points.polygon_height)
        if pi[b, 0] == u or not (_dot(px - pf[b, 0], py - pf[b, 1], pz - pf[b, 2],
                                      pf[b, 3], pf[b, 4], pf[b, 5]) > interior * pf[b, 6]):
            return False
    return True


@njit(cache=True)
def _sorted_unique(keys, d, start, stop):
    """Sort ``keys[start:stop]`` (with ``d``) in place and drop repeats; return how many stay."""
    order = np.argsort(keys[start:stop])
    sorted_keys = keys[start:stop][order]
    sorted_d = d[start:stop][order]
    m = 0
    for a in range(stop - start):
        if m == 0 or sorted_keys[a] != keys[start + m - 1]:
            keys[start + m], d[start + m] = sorted_keys[a], sorted_d[a]
            m += 1
    return m
