"""
The compiled engine of the best-first search (paper Section V), with numba.

One ``@njit`` loop (:func:`run`) does what :func:`search.best_first_search`
and :class:`search.PolychoronBatcher` do in Python: pop the lowest open node,
append it to the closed list X, stop at an escape, push the unseen nodes of
the polychora at the node that were not pushed before, and record the
lowest neighbour's opening. Its answers are those of the Python engine, bit
for bit and in the same order (test/test_engines.py, bench/parity.py), so
the Python engine stays the reference and either may be used:

* the closed forms (:func:`polychoron_nodes` for triangle faces,
  :func:`polygon_nodes` for convex polygon faces, :mod:`polygons`) are those
  of :mod:`critical_points` written per pair, the same IEEE operations in
  the same order as the numpy kernels (no fastmath: numba's default keeps
  LLVM from contracting a multiply and an add into an FMA);
* the open list is an array port of CPython's ``heapq`` (the same sift
  steps on ``(d, counter)``), so its array layout, and with it the
  look-ahead window, is the Python engine's; a search without a look-ahead
  (the compiled default), whose layout nothing reads, splits it into a
  small heap below a bound and an unordered rest (:func:`_refill`): the
  pops come in the same ``(d, counter)`` order, from a heap that stays in
  the caches;
* the polychora at a node are listed in ``CagingGraph.polychora``'s order
  (:func:`polychora`: face pairs in incidence order, each id where it first
  comes), which fixes the push order;
* ``pairs_evaluated`` is the reference schedule's count: 42 candidate
  pairs (4 p q + p + q for faces of p and q corners) for every polychoron
  the batcher would evaluate (those at the popped node and, with a
  look-ahead, at the look-ahead nodes, once each), and for each
  neighbourhood query the pairs of the product of stars. The compiled loop
  itself evaluates a polychoron when it pushes it (and again for a
  neighbourhood minimum): in compiled code a batch saves nothing, so a
  search compiled from its start runs without a look-ahead
  (``search.COMPILED_LOOKAHEAD``) and its count is that of its own work;
  the look-ahead is kept for a search handed over from Python and for an
  explicit ``lookahead`` (both engines then count the same).

The loop returns to Python (a status code) when a popped node has tunnel
edges, when a contact-space minimum needs the ``at_minimum`` hook
(Section IX.E: rare; not at the nodes the hook names ``quiet``), at
``max_steps`` and every ``yield_every`` pops (the time limit). Its state
lives in numpy arrays (:class:`LoopState`), grown by doubling inside the
loop: the heap, the seen set and the polychoron
states (bit-group tables: open addressing on ``value >> shift``, a tag and
a 64-bit word per slot, at most half full: the keys of one node's
polychora, and the nodes of one polychoron, share few slots and cache
lines), the closed list; no per-node Python objects.

The tables are tens of MB at 20k faces and more (the seen set, the
polychoron states, the face rows, the heap), so most of a step's time was
cache misses, taken one after another. The loop asks for what a step will
read before it reads it (:func:`_prefetch`: LLVM's prefetch hint, which
changes no value and cannot fault): the slots of the popped node's
polychora, the look-ahead's and a polychoron's new nodes, the rows of the
faces at the node, the parent's opening. The misses then overlap
(worst_case(20000): 21.7 -> 16.2 s; README, performance). A table of fewer
than :data:`PREFETCH_FROM` entries is not prefetched: it stays in the
caches, and the pass would hash every tag twice for nothing (an
enumeration's searches, on tables of 2,048 slots, ran 10% faster).

The helpers called once per push, pop or polychoron are compiled without
numba's reference counting (``_nrt=False``: they allocate nothing; the
closed forms, the polychoron list, the memos; a few keys are sorted by
insertion, in place, :func:`_insertion_unique`), and the seen test is
made before the call to :func:`push`: a call passes every array as about
seven machine words, and a counted one adds two atomic operations per
array (measured: a third of the loop's time before).

numba compiles each function once per install into its cache directory
(``cache=True``): lazily, on the first compiled search, or ahead by
``scripts/setup.sh`` (``search.warm_up``). Importing this module imports numba
(about 0.3 s): :mod:`search` imports it only when the compiled engine runs.
Unless the entry points are prebuilt (:mod:`prebuilt`: numba's AOT build
of this source, by ``scripts/setup.sh``): then :data:`PREBUILT` is True,
numba is not imported, the entry points are the prebuilt ones and every
other function here loads the JIT module on its first call.
"""

from __future__ import annotations

import math

import numpy as np

from . import prebuilt as _prebuilt

#: Whether this module's entry points are the prebuilt ones (:mod:`prebuilt`: then
#: numba is not imported here, and any other function's first call loads the JIT's).
PREBUILT = _prebuilt.use_prebuilt(globals())
if PREBUILT:
    ir = types = cgutils = None
    njit = intrinsic = _prebuilt.stand_in('kernels')
else:
    from llvmlite import ir
    from numba import njit, types
    from numba.core import cgutils
    from numba.extending import intrinsic

# run()'s status codes: why the loop returned to Python
DONE, ESCAPED, EXTRA, MINIMUM, LIMIT, YIELD = range(6)

# st[] slots: the loop's scalar state
(S_HEAP, S_COUNTER, S_NX, S_SEEN, S_POLY, S_PAIRS, S_STATUS_NODE, S_PGROUPS,
 S_SGROUPS, S_SPLIT, S_COLD) = range(11)
N_SCALARS = 11

EMPTY = -1
#: Polychoron states of :func:`insert_polychora`: evaluated, or evaluated and pushed.
EVALUATED, PUSHED = 1, 3
#: The seen set and the polychoron table are bit-group tables: a slot holds a tag
#: ``value >> shift`` and a 64-bit word of the ``1 << shift`` values sharing it, one
#: bit each for a node key ``x n + y`` (shift 6: the same x, 64 consecutive y) and two
#: bits for a polychoron ``i nf + j`` (shift 5). The values of one node's polychora,
#: and of one polychoron's nodes, share few slots.
SEEN_SHIFT, POLY_SHIFT = 6, 5
#: The loop asks for a table's slots ahead (:func:`_prefetch_tag`) only from this
#: many entries (two per slot, 8 bytes each: 64 KB, twice a core's L1 cache). A
#: smaller table stays cached and the prefetch pass's hashes only cost: an
#: enumeration's short searches (tables of 2,048 slots) ran 10% faster without them.
PREFETCH_FROM = 1 << 13


# ------------------------------------------------------------ closed forms
@njit(cache=True)
def _dot(ax, ay, az, bx, by, bz):
    """``(ax bx + ay by) + az bz``: the order of ``critical_points.dot``."""
    return ax * bx + ay * by + az * bz


@njit(cache=True)
def _key(x, y, n):
    """Pair key of two global feature ids, either order."""
    if x <= y:
        return x * n + y
    return y * n + x


@njit(cache=True)
def _edge_edge(ax, ay, az, ux, uy, uz, big_a, a0, a1, cx, cy, cz, vx, vy, vz, big_c, b0, b1,
               interior, parallel2):
    """
    ``(ok, opening)`` of two edges' closest points (``critical_points.edge_parameters``).

    Edge 1 starts at a with vector u, ``|u|^2 = big_a``, ends a0, a1 (vertex
    ids); edge 2 likewise with c, v, big_c, b0, b1.
    """
    upper = 1.0 - interior
    wx, wy, wz = ax - cx, ay - cy, az - cz
    big_b = _dot(ux, uy, uz, vx, vy, vz)
    big_d = _dot(ux, uy, uz, wx, wy, wz)
    big_e = _dot(vx, vy, vz, wx, wy, wz)
    den = big_a * big_c - big_b * big_b
    shared = a0 == b0 or a0 == b1 or a1 == b0 or a1 == b1
    not_parallel = den > parallel2 * big_a * big_c
    safe = den if not_parallel else 1.0
    s = (big_b * big_e - big_c * big_d) / safe
    t = (big_a * big_e - big_b * big_d) / safe
    if (not shared and not_parallel and s > interior and s < upper
            and t > interior and t < upper):
        dx = (ax + s * ux) - (cx + t * vx)
        dy = (ay + s * uy) - (cy + t * vy)
        dz = (az + s * uz) - (cz + t * vz)
        return True, math.sqrt(_dot(dx, dy, dz, dx, dy, dz))
    return False, 0.0


@njit(cache=True)
def _vertex_edge(px, py, pz, u, sx, sy, sz, vx, vy, vz, inv_length2, e0, e1, interior):
    """``(ok, opening)`` of vertex u at p and its foot on an edge (``edge_parameter``)."""
    t = _dot(px - sx, py - sy, pz - sz, vx, vy, vz) * inv_length2
    if u != e0 and u != e1 and t > interior and t < 1.0 - interior:
        dx = px - (sx + t * vx)
        dy = py - (sy + t * vy)
        dz = pz - (sz + t * vz)
        return True, math.sqrt(_dot(dx, dy, dz, dx, dy, dz))
    return False, 0.0


@njit(cache=True)
def _in_triangle(rx, ry, rz, e0x, e0y, e0z, e1x, e1y, e1z, g00, g01, g11, inv_det, interior):
    """Whether the foot of ``origin + r`` lies strictly inside a triangle (``face_height``)."""
    d20 = _dot(rx, ry, rz, e0x, e0y, e0z)
    d21 = _dot(rx, ry, rz, e1x, e1y, e1z)
    beta = (g11 * d20 - g01 * d21) * inv_det
    gamma = (g00 * d21 - g01 * d20) * inv_det
    return beta > interior and gamma > interior and 1.0 - beta - gamma > interior


@njit(cache=True)
def _foot_opening(px, py, pz, height, nx, ny, nz):
    """Return the opening of a point and its foot ``p - height n`` on a face plane."""
    dx = px - (px - height * nx)
    dy = py - (py - height * ny)
    dz = pz - (pz - height * nz)
    return math.sqrt(_dot(dx, dy, dz, dx, dy, dz))


@njit(cache=True, _nrt=False)
def polychoron_nodes(pid, nf, n, floats, ints, interior, parallel2, keys, d):
    """
    Write the nodes on polychoron ``pid``'s boundary into ``keys``, ``d``; return their number.

    :func:`_triangle_candidates`, sorted by key and unique (as
    ``CagingGraph._polychoron_nodes`` gives them); the arguments are theirs.
    """
    c = _triangle_candidates(pid, nf, n, floats, ints, interior, parallel2, keys, d)
    return _insertion_unique(keys, d, 0, c)


@njit(cache=True, _nrt=False)
def _triangle_candidates(pid, nf, n, floats, ints, interior, parallel2, keys, d):
    """
    Write the node candidates of polychoron ``pid`` of triangle faces, unsorted; return c.

    The 42 candidate pairs of ``CagingGraph._polychoron_nodes`` (9 VV, 9 EE,
    18 VE, 6 VF), each computed as its numpy kernel computes it, the valid
    ones in the order of the loops (:func:`polychoron_nodes` sorts them and
    drops repeats; a pair met twice has the same value both times).

    Parameters
    ----------
    pid : int
        Polychoron id ``i * nf + j``, ``i <= j``.
    nf, n : int
        Numbers of faces and of features.
    floats, ints : (nf, 49) float, (nf, 13) int
        ``_FaceTables`` rows.
    interior, parallel2 : float
        ``tol.interior`` and ``tol.parallel ** 2``.
    keys : (>= 42,) int64
        Output node keys.
    d : (>= 42,) float
        Output openings (metres).

    """
    i = pid // nf
    j = pid - i * nf
    c = 0
    # VV: the corners of face i against those of face j
    for p in range(3):
        for q in range(3):
            dx = floats[i, 3 * p] - floats[j, 3 * q]
            dy = floats[i, 3 * p + 1] - floats[j, 3 * q + 1]
            dz = floats[i, 3 * p + 2] - floats[j, 3 * q + 2]
            keys[c] = _key(ints[i, p], ints[j, q], n)
            d[c] = math.sqrt(_dot(dx, dy, dz, dx, dy, dz))
            c += 1
    # EE: an edge of face i (first) against one of face j (critical_points.edge_parameters)
    for p in range(3):
        ax, ay, az = floats[i, 9 + 3 * p], floats[i, 10 + 3 * p], floats[i, 11 + 3 * p]
        ux, uy, uz = floats[i, 18 + 3 * p], floats[i, 19 + 3 * p], floats[i, 20 + 3 * p]
        big_a = floats[i, 27 + p]
        a0, a1 = ints[i, 7 + p], ints[i, 10 + p]
        for q in range(3):
            ok, value = _edge_edge(
                ax, ay, az, ux, uy, uz, big_a, a0, a1,
                floats[j, 9 + 3 * q], floats[j, 10 + 3 * q], floats[j, 11 + 3 * q],
                floats[j, 18 + 3 * q], floats[j, 19 + 3 * q], floats[j, 20 + 3 * q],
                floats[j, 27 + q], ints[j, 7 + q], ints[j, 10 + q], interior, parallel2)
            if ok:
                keys[c] = _key(ints[i, 3 + p], ints[j, 3 + q], n)
                d[c] = value
                c += 1
    for side in range(2):
        fa, fb = (i, j) if side == 0 else (j, i)
        # VE: a corner of face fa against an edge of face fb (critical_points.edge_parameter)
        for p in range(3):
            px, py, pz = floats[fa, 3 * p], floats[fa, 3 * p + 1], floats[fa, 3 * p + 2]
            u = ints[fa, p]
            for q in range(3):
                ok, value = _vertex_edge(
                    px, py, pz, u,
                    floats[fb, 9 + 3 * q], floats[fb, 10 + 3 * q], floats[fb, 11 + 3 * q],
                    floats[fb, 18 + 3 * q], floats[fb, 19 + 3 * q], floats[fb, 20 + 3 * q],
                    floats[fb, 30 + q], ints[fb, 7 + q], ints[fb, 10 + q], interior)
                if ok:
                    keys[c] = u * n + ints[fb, 3 + q]
                    d[c] = value
                    c += 1
        # VF: a corner of face fa against face fb (critical_points.face_height)
        ox, oy, oz = floats[fb, 33], floats[fb, 34], floats[fb, 35]
        nx, ny, nz = floats[fb, 36], floats[fb, 37], floats[fb, 38]
        g00, g01, g11, inv_det = floats[fb, 45], floats[fb, 46], floats[fb, 47], floats[fb, 48]
        for p in range(3):
            px, py, pz = floats[fa, 3 * p], floats[fa, 3 * p + 1], floats[fa, 3 * p + 2]
            u = ints[fa, p]
            rx, ry, rz = px - ox, py - oy, pz - oz
            height = _dot(rx, ry, rz, nx, ny, nz)
            if (_in_triangle(rx, ry, rz, floats[fb, 39], floats[fb, 40], floats[fb, 41],
                             floats[fb, 42], floats[fb, 43], floats[fb, 44], g00, g01, g11,
                             inv_det, interior)
                    and ints[fb, 0] != u and ints[fb, 1] != u and ints[fb, 2] != u):
                keys[c] = u * n + ints[fb, 6]
                d[c] = _foot_opening(px, py, pz, height, nx, ny, nz)
                c += 1
    return c


@njit(cache=True)
def polygon_nodes(pid, nf, n, nv, ne, tf, ti, fptr, pf, pi, ef, ei, ff, interior, parallel2,
                  keys, d):
    """
    :func:`polychoron_nodes` for polygon faces (``CagingGraph._polygon_polychoron_nodes``).

    :func:`_polygon_candidates`, then sorted by key and unique; the
    arguments are theirs.
    """
    c = _polygon_candidates(pid, nf, n, nv, ne, tf, ti, fptr, pf, pi, ef, ei, ff, interior,
                            parallel2, keys, d)
    return _sorted_unique(keys, d, 0, c)


@njit(cache=True, _nrt=False)
def _polygon_candidates(pid, nf, n, nv, ne, tf, ti, fptr, pf, pi, ef, ei, ff, interior,
                        parallel2, keys, d):
    """
    Write the node candidates of polychoron ``pid`` of polygon faces, unsorted; return c.

    The candidate pairs of ``closure(i) x closure(j)`` (p q VV, p q EE,
    2 p q VE, p + q VF for faces of p and q corners), each computed as the
    numpy closed forms compute it (``critical_points``; VF on a face of more
    than three corners as ``polygon_height``), in the order of the loops
    (:func:`polygon_nodes` sorts them and drops repeats). A pair met twice
    has the same value both times (the closed forms are symmetric bit for
    bit), so either copy will do.

    Parameters
    ----------
    pid : int
        Polychoron id ``i * nf + j``, ``i <= j``.
    nf, n, nv, ne : int
        Numbers of faces, features, vertices and edges.
    tf, ti : (nf, 49) float, (nf, 13) int64
        The triangle faces' numbers of these tables in ``_FaceTables`` rows
        (:func:`packed_triangles`).
    fptr : (nf + 1,) int64
        Face f's corner slots are ``fptr[f]:fptr[f + 1]``.
    pf : (s, 7) float
        Per corner slot: the corner's coordinates, the inward normal of the
        face's side from it and the face's width across that side.
    pi : (s, 2) int64
        Per corner slot: the corner's vertex id and the side's edge index.
    ef : (ne, 8) float
        Per edge: start, vector, ``|b - a|^2`` and its inverse.
    ei : (ne, 2) int64
        Per edge: its end vertex ids.
    ff : (nf, 16) float
        Per face: origin, normal, e0, e1, g00, g01, g11, inv_det (first three corners).
    interior, parallel2 : float
        ``tol.interior`` and ``tol.parallel ** 2``.
    keys, d : arrays
        Output node keys and openings (room for every candidate).

    """
    i = pid // nf
    j = pid - i * nf
    ki, kj = fptr[i + 1] - fptr[i], fptr[j + 1] - fptr[j]
    if ki == 3 and kj == 3:  # two triangles (every pair but a few of a scan): the triangle
        # model's closed forms on rows that keep a face's numbers together, the same
        # operations on the same numbers (packed_triangles)
        return _triangle_candidates(pid, nf, n, tf, ti, interior, parallel2, keys, d)
    c = 0
    for a in range(fptr[i], fptr[i] + ki):       # VV: corners of face i against those of j
        for b in range(fptr[j], fptr[j] + kj):
            dx = pf[a, 0] - pf[b, 0]
            dy = pf[a, 1] - pf[b, 1]
            dz = pf[a, 2] - pf[b, 2]
            keys[c] = _key(pi[a, 0], pi[b, 0], n)
            d[c] = math.sqrt(_dot(dx, dy, dz, dx, dy, dz))
            c += 1
    for a in range(fptr[i], fptr[i] + ki):       # EE: a side of face i (first) against one of j
        e1 = pi[a, 1]
        ax, ay, az = ef[e1, 0], ef[e1, 1], ef[e1, 2]
        ux, uy, uz = ef[e1, 3], ef[e1, 4], ef[e1, 5]
        big_a = ef[e1, 6]
        a0, a1 = ei[e1, 0], ei[e1, 1]
        for b in range(fptr[j], fptr[j] + kj):
            e2 = pi[b, 1]
            ok, value = _edge_edge(ax, ay, az, ux, uy, uz, big_a, a0, a1,
                                   ef[e2, 0], ef[e2, 1], ef[e2, 2], ef[e2, 3], ef[e2, 4],
                                   ef[e2, 5], ef[e2, 6], ei[e2, 0], ei[e2, 1], interior,
                                   parallel2)
            if ok:
                keys[c] = _key(nv + e1, nv + e2, n)
                d[c] = value
                c += 1
    for side in range(2):
        fa, fb = (i, j) if side == 0 else (j, i)
        ka, kb = (ki, kj) if side == 0 else (kj, ki)
        for a in range(fptr[fa], fptr[fa] + ka):  # VE: a corner of fa against a side of fb
            u = pi[a, 0]
            px, py, pz = pf[a, 0], pf[a, 1], pf[a, 2]
            for b in range(fptr[fb], fptr[fb] + kb):
                e = pi[b, 1]
                ok, value = _vertex_edge(px, py, pz, u, ef[e, 0], ef[e, 1], ef[e, 2], ef[e, 3],
                                         ef[e, 4], ef[e, 5], ef[e, 7], ei[e, 0], ei[e, 1],
                                         interior)
                if ok:
                    keys[c] = u * n + nv + e
                    d[c] = value
                    c += 1
        ox, oy, oz = ff[fb, 0], ff[fb, 1], ff[fb, 2]   # VF: a corner of fa against fb
        nx, ny, nz = ff[fb, 3], ff[fb, 4], ff[fb, 5]
        first, last = fptr[fb], fptr[fb] + kb
        for a in range(fptr[fa], fptr[fa] + ka):
            u = pi[a, 0]
            px, py, pz = pf[a, 0], pf[a, 1], pf[a, 2]
            if _inside(px, py, pz, u, fb, first, last, ox, oy, oz, pf, pi, ff, interior):
                height = _dot(px - ox, py - oy, pz - oz, nx, ny, nz)
                keys[c] = u * n + nv + ne + fb
                d[c] = _foot_opening(px, py, pz, height, nx, ny, nz)
                c += 1
    return c


# ------------------------------------------- neighbourhoods (CagingGraph)
# CagingGraph._nodes_in_products evaluates, for each owner k, the candidate
# pairs of first[k] x second[k] (kind-split vertex, edge and face sets: VV,
# EE, VE both ways, VF both ways; edge-face and face-face pairs are never
# nodes) with the numpy closed forms, then keeps each owner's valid nodes
# sorted by key and unique. product_nodes does the same per pair with the
# closed forms above (the polygon model's tables cover triangle faces too),
# so keys and openings are the numpy path's bit for bit
# (test/test_caging_graph.py). It lives in this module because numba's
# cache keys a function on its own file only: beside the closed forms it
# calls, an edit to them recompiles it too.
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
        :func:`polygon_tables` of the polyhedron.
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


@njit(cache=True, _nrt=False)
def _inside_triangle(px, py, pz, u, fb, first, ox, oy, oz, pi, ff, interior):
    """:func:`_inside` of a triangle face: barycentric (``critical_points.face_height``)."""
    return (_in_triangle(px - ox, py - oy, pz - oz, ff[fb, 6], ff[fb, 7], ff[fb, 8],
                         ff[fb, 9], ff[fb, 10], ff[fb, 11], ff[fb, 12], ff[fb, 13],
                         ff[fb, 14], ff[fb, 15], interior)
            and pi[first, 0] != u and pi[first + 1, 0] != u and pi[first + 2, 0] != u)


@njit(cache=True, _nrt=False)
def _inside(px, py, pz, u, fb, first, last, ox, oy, oz, pf, pi, ff, interior):
    """Whether vertex u's foot lies strictly inside face fb (``vertex_face``'s test)."""
    if last - first == 3:   # a triangle
        return _inside_triangle(px, py, pz, u, fb, first, ox, oy, oz, pi, ff, interior)
    for b in range(first, last):   # the edge lines (critical_points.polygon_height)
        if pi[b, 0] == u or not (_dot(px - pf[b, 0], py - pf[b, 1], pz - pf[b, 2],
                                      pf[b, 3], pf[b, 4], pf[b, 5]) > interior * pf[b, 6]):
            return False
    return True


#: :func:`_sorted_unique` sorts up to this many keys by insertion, in place (a
#: triangle pair's 42 candidates): np.argsort and its copies allocate three arrays.
INSERTION_SORT_MAX = 64


@njit(cache=True, _nrt=False)
def _insertion_unique(keys, d, start, stop):
    """:func:`_sorted_unique` by insertion, in place (for a few keys: allocates nothing)."""
    for a in range(start + 1, stop):
        key, value = keys[a], d[a]
        b = a - 1
        while b >= start and keys[b] > key:
            keys[b + 1], d[b + 1] = keys[b], d[b]
            b -= 1
        keys[b + 1], d[b + 1] = key, value
    m = 0
    for a in range(start, stop):
        if m == 0 or keys[a] != keys[start + m - 1]:
            keys[start + m], d[start + m] = keys[a], d[a]
            m += 1
    return m


@njit(cache=True)
def _sorted_unique(keys, d, start, stop):
    """
    Sort ``keys[start:stop]`` (with ``d``) in place and drop repeats; return how many stay.

    Repeated keys carry the same opening (the same closed form evaluated
    twice), so which copy stays does not matter.
    """
    if stop - start <= INSERTION_SORT_MAX:
        return _insertion_unique(keys, d, start, stop)
    order = np.argsort(keys[start:stop])
    sorted_keys = keys[start:stop][order]
    sorted_d = d[start:stop][order]
    m = 0
    for a in range(stop - start):
        if m == 0 or sorted_keys[a] != keys[start + m - 1]:
            keys[start + m], d[start + m] = sorted_keys[a], sorted_d[a]
            m += 1
    return m


# ----------------------------------------------------- the polychora at a node
@njit(cache=True, _nrt=False)
def polychora(key, n, nf, inc_ptr, inc_faces, out):
    """
    Write the polychora at node ``key``, in ``CagingGraph.polychora`` order, into ``out``.

    Returns their number. Ids ``i * nf + j`` (``i <= j``) for every face i at x and j at y
    (Definition 9), in the order ``for i in faces(x) for j in faces(y)``, each where it
    first comes: for faces i and j both at x and at y, the id comes as (i, j) and as
    (j, i), and (i, j) is the repeat when j comes before i in faces(x).
    """
    x = key // n
    y = key - x * n
    x0, x1, y0, y1 = inc_ptr[x], inc_ptr[x + 1], inc_ptr[y], inc_ptr[y + 1]
    # faces at both x and y: only with two or more can an id repeat. The faces at a
    # feature come in ascending order (Polyhedron.vertex_faces, edge_faces), so there
    # are none when the two lists' ranges are apart (nearly every node)
    shared = 0
    if (x1 > x0 and y1 > y0 and inc_faces[x0] <= inc_faces[y1 - 1]
            and inc_faces[y0] <= inc_faces[x1 - 1]):
        for a in range(x0, x1):
            for b in range(y0, y1):
                shared += inc_faces[a] == inc_faces[b]
    c = 0
    if shared < 2:
        for a in range(x0, x1):
            i = inc_faces[a]
            for b in range(y0, y1):
                j = inc_faces[b]
                out[c] = i * nf + j if i <= j else j * nf + i
                c += 1
        return c
    for a in range(x0, x1):
        i = inc_faces[a]
        at_y = False
        for b in range(y0, y1):
            at_y |= inc_faces[b] == i
        for b in range(y0, y1):
            j = inc_faces[b]
            if at_y and j != i:
                earlier = False  # (j, i) listed already: j at x before i
                for e in range(x0, a):
                    earlier |= inc_faces[e] == j
                if earlier:
                    continue
            out[c] = i * nf + j if i <= j else j * nf + i
            c += 1
    return c


@njit(cache=True)
def _star_counts(fid, nv, ne, inc_ptr, inc_faces, ints):
    """Numbers of (vertices, edges, faces) in ``Polyhedron.star_closure(fid)``."""
    k = inc_ptr[fid + 1] - inc_ptr[fid]
    ids = np.empty(7 * k, dtype=np.int64)
    for a in range(k):
        f = inc_faces[inc_ptr[fid] + a]
        for b in range(7):
            ids[7 * a + b] = ints[f, b]
    ids.sort()
    counts = np.zeros(3, dtype=np.int64)
    for a in range(len(ids)):
        if a == 0 or ids[a] != ids[a - 1]:
            kind = 0 if ids[a] < nv else (1 if ids[a] < nv + ne else 2)
            counts[kind] += 1
    return counts


@njit(cache=True)
def _polygon_star_counts(fid, nv, ne, inc_ptr, inc_faces, fptr, pi):
    """:func:`_star_counts` for polygon faces (closures from the corner slots)."""
    total = 0
    for a in range(inc_ptr[fid], inc_ptr[fid + 1]):
        f = inc_faces[a]
        total += 2 * (fptr[f + 1] - fptr[f]) + 1
    ids = np.empty(total, dtype=np.int64)
    c = 0
    for a in range(inc_ptr[fid], inc_ptr[fid + 1]):
        f = inc_faces[a]
        for b in range(fptr[f], fptr[f + 1]):
            ids[c] = pi[b, 0]
            ids[c + 1] = nv + pi[b, 1]
            c += 2
        ids[c] = nv + ne + f
        c += 1
    ids.sort()
    counts = np.zeros(3, dtype=np.int64)
    for a in range(len(ids)):
        if a == 0 or ids[a] != ids[a - 1]:
            kind = 0 if ids[a] < nv else (1 if ids[a] < nv + ne else 2)
            counts[kind] += 1
    return counts


# --------------------------------------------------- bit-group tables (int64)
@intrinsic
def _prefetch(typingctx, array, index):
    """
    Ask the CPU to bring element ``index`` of a C-contiguous array into cache (flat index).

    LLVM's prefetch: a hint, which cannot fault (an index past the end is
    harmless) and changes no value. The tables' probes are cache misses (a
    table of tens of MB, hashed): the loop first asks for every slot and row
    a step will read, then reads them, so the misses overlap instead of
    following one another.
    """
    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        pointer = builder.gep(ary.data, [args[1]])
        byte_pointer = ir.IntType(8).as_pointer()
        int32 = ir.IntType(32)
        function = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [byte_pointer, int32, int32, int32]),
            'llvm.prefetch.p0')
        # read (0), high locality (3), data (1)
        builder.call(function, [builder.bitcast(pointer, byte_pointer), int32(0), int32(3),
                                int32(1)])
        return context.get_dummy_value()
    return types.void(array, index), codegen


@njit(cache=True)
def _hashed(tag, mask):
    """Return ``tag``'s slot in a table of ``mask + 1`` slots (a power of two): Fibonacci hash."""
    h = np.uint64(tag) * np.uint64(0x9E3779B97F4A7C15)
    return np.int64((h ^ (h >> np.uint64(29))) & np.uint64(mask))


@njit(cache=True)
def _home(table, tag):
    """Return the first slot :func:`_gslot` probes for ``tag`` (its hash)."""
    return _hashed(tag, (len(table) >> 1) - 1)


@njit(cache=True)
def _gslot(table, tag):
    """
    Slot of ``tag`` in a bit-group table, or of the empty slot where it goes.

    ``table`` is ``2 S`` int64 (S a power of two): slot s has its tag at
    ``2 s`` (EMPTY if free) and its bits at ``2 s + 1``; linear probes.
    """
    mask = (len(table) >> 1) - 1
    i = _home(table, tag)
    while table[2 * i] != EMPTY and table[2 * i] != tag:
        i = (i + 1) & mask
    return i


@njit(cache=True)
def _prefetch_tag(table, tag):
    """Prefetch the home slot of ``tag`` in a bit-group table (:func:`_gslot`)."""
    _prefetch(table, 2 * _home(table, tag))


@njit(cache=True)
def _set_bits(table, tag, bits):
    """OR ``bits`` into the word of ``tag``; return 1 if its slot was new (else 0)."""
    s = _gslot(table, tag)
    if table[2 * s] == EMPTY:
        table[2 * s], table[2 * s + 1] = tag, bits
        return 1
    table[2 * s + 1] |= bits
    return 0


@njit(cache=True)
def regroup(table, slots):
    """Return the bit-group ``table`` moved into ``slots`` slots (a power of two)."""
    new = np.full(2 * slots, EMPTY, dtype=np.int64)
    for e in range(len(table) // 2):
        if table[2 * e] != EMPTY:
            s = _gslot(new, table[2 * e])
            new[2 * s], new[2 * s + 1] = table[2 * e], table[2 * e + 1]
    return new


@njit(cache=True)
def _seen(seen, key):
    """Whether node ``key`` is in the seen set."""
    s = _gslot(seen, key >> SEEN_SHIFT)
    return seen[2 * s] != EMPTY and (seen[2 * s + 1] >> (key & 63)) & 1 == 1


@njit(cache=True)
def insert_keys(table, keys):
    """Insert node ``keys`` into the seen set (it must have room); return the new slots."""
    slots = 0
    for a in range(len(keys)):
        slots += _set_bits(table, keys[a] >> SEEN_SHIFT, np.int64(1) << (keys[a] & 63))
    return slots


@njit(cache=True)
def insert_polychora(table, pids, state):
    """
    Give polychora ``pids`` the ``state`` (EVALUATED or PUSHED); return the new slots.

    The table must have room (:func:`regroup`).
    """
    slots = 0
    for a in range(len(pids)):
        slots += _set_bits(table, pids[a] >> POLY_SHIFT,
                           np.int64(state) << (2 * (pids[a] & 31)))
    return slots


@njit(cache=True)
def _grown(a, used):
    """Return ``a`` in twice the room, its first ``used`` entries kept."""
    out = np.empty(2 * len(a), dtype=a.dtype)
    out[:used] = a[:used]
    return out


@njit(cache=True)
def _line_offset(address):
    """Return the int64s to skip from ``address`` to a record 1 that starts a cache line."""
    return ((32 - address % 64) % 64) // 8


@njit(cache=True)
def _heap_grown(h, used, cold):
    """
    Return the open list ``h`` in twice the slots, its ``used`` heap entries kept.

    Its ``cold`` entries (:func:`_refill`) and the bound slot move with the
    end, as do the 2 scratch slots.
    """
    old = h[0]
    size = 2 * old.shape[0]
    flat = np.empty(4 * size + 8, dtype=np.int64)
    skip = _line_offset(flat.ctypes.data)
    rec = flat[skip:skip + 4 * size].reshape((size, 4))
    rec[:used] = old[:used]
    rec[size - 3 - cold:size - 2] = old[old.shape[0] - 3 - cold:old.shape[0] - 2]
    return rec, rec.view(np.float64)


# --------------------------------------------------------- heapq, on arrays
# The open list is one record per entry, ``(d, counter, key, parent + 1 | covered)``
# in 32 bytes (a cache line holds two; a sift step moves one): ``h = (rec, rd)``,
# ``rec`` (N, 4) int64 and ``rd`` its float64 view (column 0 is d, metres). Record 1
# starts a 64-byte cache line (_line_offset), so the two children 2k + 1 and 2k + 2 a
# sift step compares share one line: a step down a heap larger than the caches
# misses once, not twice.
#
# A search without a look-ahead (``st[S_SPLIT]``, ``search.COMPILED_LOOKAHEAD``),
# whose heap layout nothing reads, splits the open list: a heap of the entries with
# d <= a bound (``rd[N - 3, 0]``), records 0 to st[S_HEAP], and the others, unordered
# ("cold"), the st[S_COLD] records below slot N - 3. The heap's smallest is then the
# open list's, since every cold entry is above the bound; when the heap is empty a
# refill (:func:`_refill`) raises the bound and moves the cold entries below it into
# a new heap of about :attr:`LoopState.HOT` entries. The pops come in the order of
# ``(d, counter)``, unique, as from one heap; the heap stays small enough for the
# caches (a prim search's frontier holds many entries it pops much later or never:
# 290,000 open at the end of local_cage(100000)), and a push above the bound is a
# store, not a sift. Slots N - 2 and N - 1 are a sift's scratch.
#: The look-ahead's covered flag, in column 3 above parent + 1.
COVERED = np.int64(1 << 62)


@njit(cache=True)
def _less(h, a, b):
    """Heap entry a < entry b, as the tuples ``(d, counter, ...)`` compare."""
    rec, rd = h
    return rd[a, 0] < rd[b, 0] or (rd[a, 0] == rd[b, 0] and rec[a, 1] < rec[b, 1])


@njit(cache=True)
def _move(h, a, b):
    """Copy heap entry a into slot b (all fields, d by its bits)."""
    rec = h[0]
    rec[b, 0], rec[b, 1], rec[b, 2], rec[b, 3] = rec[a, 0], rec[a, 1], rec[a, 2], rec[a, 3]


@njit(cache=True, _nrt=False)
def _siftdown(h, start, pos, tmp):
    """``heapq._siftdown``: move the entry at pos up; slot ``tmp`` is scratch."""
    _move(h, pos, tmp)
    while pos > start:
        parent = (pos - 1) >> 1
        if _less(h, tmp, parent):
            _move(h, parent, pos)
            pos = parent
            continue
        break
    _move(h, tmp, pos)


@njit(cache=True, _nrt=False)
def _siftup(h, pos, end, tmp):
    """``heapq._siftup``: down to a leaf by the smaller child, then ``_siftdown``."""
    start = pos
    _move(h, pos, tmp + 1)
    child = 2 * pos + 1
    while child < end:
        right = child + 1
        if right < end and not _less(h, child, right):
            child = right
        _move(h, child, pos)
        pos = child
        child = 2 * pos + 1
    _move(h, tmp + 1, pos)
    _siftdown(h, start, pos, tmp)


@njit(cache=True, _nrt=False)
def push(h, st, seen, key, value, parent):
    """Push node ``key`` (opening ``value``) with ``parent`` unless seen; mark it seen."""
    s = _gslot(seen, key >> SEEN_SHIFT)
    bit = np.int64(1) << (key & 63)
    if seen[2 * s] == EMPTY:
        seen[2 * s], seen[2 * s + 1] = key >> SEEN_SHIFT, bit
        st[S_SGROUPS] += 1
    elif seen[2 * s + 1] & bit:
        return
    else:
        seen[2 * s + 1] |= bit
    st[S_SEEN] += 1
    rec, rd = h
    tmp = rec.shape[0] - 2
    cold = st[S_SPLIT] != 0 and value > rd[tmp - 1, 0]   # above the bound: unordered
    if cold:
        pos = tmp - 2 - st[S_COLD]
        st[S_COLD] += 1
    else:
        pos = st[S_HEAP]
        st[S_HEAP] = pos + 1
    rd[pos, 0] = value
    rec[pos, 1], rec[pos, 2], rec[pos, 3] = st[S_COUNTER], key, parent + 1
    st[S_COUNTER] += 1
    if not cold:
        _siftdown(h, 0, pos, tmp)


@njit(cache=True)
def push_many(h, st, seen, keys, values, parent):
    """:func:`push` each of ``keys`` in order (the Python hooks' pushes)."""
    for a in range(len(keys)):
        push(h, st, seen, keys[a], values[a], parent)


@njit(cache=True, _nrt=False)
def _pop(h, st):
    """``heapq.heappop``: return the slot-0 entry's (d, key, parent), the heap restored."""
    rec, rd = h
    tmp = rec.shape[0] - 2
    last = st[S_HEAP] - 1
    st[S_HEAP] = last
    d, key, parent = rd[0, 0], rec[0, 2], (rec[0, 3] & (COVERED - 1)) - 1
    if last == 0:
        return d, key, parent
    _move(h, last, 0)
    _siftup(h, 0, last, tmp)
    return d, key, parent


@njit(cache=True)
def _refill(h, st, hot):
    """
    Raise the bound of a split open list whose heap is empty, and heap the entries below it.

    The bound becomes the opening of about the ``hot``-th smallest cold
    entry (a quantile of 256 evenly spaced ones; all of them when there
    are ``hot`` or fewer), at least the smallest, so one moves at least.
    """
    rec, rd = h
    tmp = rec.shape[0] - 2
    cold = st[S_COLD]
    base = tmp - 1 - cold   # the cold records: base to tmp - 2
    if cold <= hot:
        bound = -np.inf
        for r in range(base, tmp - 1):
            bound = max(bound, rd[r, 0])
    else:
        samples = np.empty(256)
        step = cold // 256
        for k in range(256):
            samples[k] = rd[base + k * step, 0]
        samples.sort()
        bound = samples[(256 * hot) // cold]
    used = st[S_HEAP]
    low = base  # the cold records kept move up to low and on, the heap's entries out
    for r in range(base, tmp - 1):
        if rd[r, 0] <= bound:
            _move(h, r, used)
            used += 1
            _move(h, low, r)
            low += 1
    st[S_COLD] = tmp - 1 - low
    st[S_HEAP] = used
    rd[tmp - 1, 0] = bound
    for k in range(used // 2 - 1, -1, -1):   # heapq.heapify
        _siftup(h, k, used, tmp)


# ------------------------------------------------------------ the loop
@njit(cache=True, _nrt=False)
def _prefetch_faces(x, y, inc_ptr, inc_faces, floats, ints, fptr, pf, pi, ef, ff):
    """Prefetch the table rows of the faces at features x and y (those the closed forms read)."""
    for feature in (x, y):
        for a in range(inc_ptr[feature], inc_ptr[feature + 1]):
            f = inc_faces[a]
            if len(fptr) > 1 and fptr[f + 1] - fptr[f] > 3:  # a polygon: the face, its
                _prefetch(ff, f * 16)                          # corner slots and its sides
                _prefetch(ff, f * 16 + 8)
                for b in range(fptr[f], fptr[f + 1]):
                    _prefetch(pf, b * 7)
                    _prefetch(ef, pi[b, 1] * 8)
            else:  # a triangle (either model): a row of 49 floats (7 lines), one of 13 ints
                for k in range(0, 49, 8):
                    _prefetch(floats, f * 49 + k)
                _prefetch(ints, f * 13)


@njit(cache=True)
def _star_row(fid, stars, nv, ne, inc_ptr, inc_faces, ints, fptr, pi, polygons):
    """
    Fill row ``fid`` of the star-count table ``stars`` (n, 3), not yet filled (-1).

    The row is :func:`_star_counts` (or :func:`_polygon_star_counts`) of the
    feature: a pure function of the polyhedron, so a graph keeps the table
    for all its searches (:class:`LoopState`).
    """
    if stars[fid, 0] < 0:
        if polygons:
            counts = _polygon_star_counts(fid, nv, ne, inc_ptr, inc_faces, fptr, pi)
        else:
            counts = _star_counts(fid, nv, ne, inc_ptr, inc_faces, ints)
        stars[fid, 0], stars[fid, 1], stars[fid, 2] = counts[0], counts[1], counts[2]


@njit(cache=True, _nrt=False)
def _low_slot(lows_key, pid):
    """Slot of polychoron ``pid`` in the lowest-opening memo (direct-mapped: one place)."""
    return _hashed(pid, lows_key.shape[0] - 1)


@njit(cache=True, _nrt=False)
def _remember_lows(lows_key, lows_d, pid, keys, values, c):
    """
    Keep the two lowest openings of polychoron ``pid``'s nodes ``keys[:c]``.

    ``lows_key[s] = (pid, k1)``, ``lows_d[s] = (d1, d2)``: d1 the lowest
    opening, at node k1 (the first met), d2 the lowest among the other nodes;
    the lowest opening other than node v's is d2 when v is k1, else d1. The
    keys may come unsorted and repeated (a repeat has the same opening): a
    tie for the lowest makes d2 = d1, so which of the tied keys is k1 does
    not matter, and the answers are those of the sorted, unique keys.
    """
    d1, d2, k1 = np.inf, np.inf, EMPTY
    for b in range(c):
        if values[b] < d1:
            d2, d1, k1 = d1, values[b], keys[b]
        elif values[b] < d2 and keys[b] != k1:  # (a repeat of k1: the same value)
            d2 = values[b]
    s = _low_slot(lows_key, pid)
    lows_key[s, 0], lows_key[s, 1] = pid, k1
    lows_d[s, 0], lows_d[s, 1] = d1, d2


@njit(cache=True)
def _pstate(ptab, pid):
    """``(slot, shift)`` of polychoron ``pid``: its state, ``(ptab[2 slot + 1] >> shift) & 3``."""
    return _gslot(ptab, pid >> POLY_SHIFT), 2 * (pid & 31)


@njit(cache=True)
def _mark(pid, ptab, st):
    """Mark polychoron ``pid`` evaluated (the table must have room for a new slot)."""
    st[S_PGROUPS] += _set_bits(ptab, pid >> POLY_SHIFT, np.int64(1) << (2 * (pid & 31)))


@njit(cache=True)
def _count(pid, st, nf, fptr):
    """Count polychoron ``pid`` as evaluated: 42 candidate pairs, or 4 p q + p + q."""
    st[S_POLY] += 1
    if len(fptr) <= 1:
        st[S_PAIRS] += 42
    else:
        i = pid // nf
        j = pid - i * nf
        p, q = fptr[i + 1] - fptr[i], fptr[j + 1] - fptr[j]
        st[S_PAIRS] += 4 * p * q + p + q


@njit(cache=True)
def run(floats, ints, fptr, pf, pi, ef, ei, ff, inc_ptr, inc_faces, extra_keys, geo, cfg, h,
        st, seen, ptab, x_nodes, x_d, x_parent, x_min, stars, lows_key, lows_d, quiet):
    """
    Run Section V's loop until an escape or an event Python must handle; return the status.

    Parameters
    ----------
    floats, ints : (nf, 49) float, (nf, 13) int64
        ``_FaceTables`` rows (triangle faces); for polygon faces, its
        triangles' rows in that layout (:func:`packed_triangles`).
    fptr, pf, pi, ef, ei, ff : arrays
        The polygon faces' tables (:func:`polygon_nodes`; ``fptr`` of length
        1 or less and the others empty for triangle faces).
    inc_ptr, inc_faces : (n + 1,) int64, (k,) int64
        Faces at each feature (``Polyhedron.incident_faces`` order), CSR.
    extra_keys : (e,) int64
        Sorted keys of the nodes with tunnel edges (EXTRA returns there).
    geo : (5,) float
        ``tol.interior``, ``tol.parallel ** 2``, plateau eps, escape level,
        the start's opening (metres).
    cfg : (14,) int64
        n_features, n_faces, n_vertices, n_edges, look-ahead (0: the Python
        engine's default schedule; 1: none), max_steps (-1: none),
        yield_every (0: never), whether an
        ``at_minimum`` hook is set (0 or 1), the most polychora at a node,
        the most candidate pairs on one polychoron; the start node (-1:
        none), whether to empty the tables first (0 or 1); the steps after
        which a step with a lower parent keeps only a polychoron's unseen
        candidates, before sorting them, and fills no memo
        (:attr:`LoopState.LOWS_UNTIL`); the entries a refill of a split open
        list moves to its heap (:attr:`LoopState.HOT`). With a start,
        the call first empties the state if asked (``st``, the seen set, the
        polychoron table: a state taken back from an earlier search) and
        pushes it, as the Python loop pushes v0 (counter 0, no parent), then
        sets ``cfg[10]`` to -1, so the search's later calls resume.
    h : tuple of arrays
        The open list: d, counter, key, parent, covered; without a look-ahead
        split, its cold entries at the end, below the bound slot and 2 scratch
        slots (:func:`_refill`).
    st : (N_SCALARS,) int64
        Scalar state (S_* slots).
    seen, ptab : (2 S,) int64
        The seen set (one bit per node key) and the polychoron table (two
        per polychoron: evaluated, pushed), bit-group tables (:func:`_gslot`).
    x_nodes, x_d, x_parent, x_min : arrays
        The closed list and what the trace keeps of it.
    stars : (n, 3) int64
        Star counts per feature, -1 where not yet known (:func:`_star_row`).
    lows_key, lows_d : (L, 2) int64, (L, 2) float
        The lowest-opening memo of polychora (:func:`_remember_lows`; L a
        power of two, a tag of -1 is empty).
    quiet : (q,) int64
        Sorted nodes where the ``at_minimum`` hook is known to return no
        tunnel: the loop does not return MINIMUM there.

    Returns
    -------
    status : int
        DONE (open list empty), ESCAPED, EXTRA or MINIMUM (the node at
        ``st[S_STATUS_NODE]`` in X needs Python), LIMIT (max_steps reached)
        or YIELD.
    h, seen, ptab, x_nodes, x_d, x_parent, x_min : arrays
        The tables, grown (doubled or more) where they were full.

    """
    n, nf, nv, ne = cfg[0], cfg[1], cfg[2], cfg[3]
    lookahead, max_steps, yield_every = cfg[4], cfg[5], cfg[6]
    interior, parallel2, eps, escape_below = geo[0], geo[1], geo[2], geo[3]
    per_node = cfg[8]
    plist = np.empty(per_node, dtype=np.int64)
    pstate = np.empty(per_node, dtype=np.int64)
    polygons = len(fptr) > 1
    keys = np.empty(max(48, cfg[9]), dtype=np.int64)
    ahead_at = np.empty(max(lookahead, 128), dtype=np.int64)  # the look-ahead's open nodes
    ahead_x = np.empty(max(lookahead, 128), dtype=np.int64)
    ahead_y = np.empty(max(lookahead, 128), dtype=np.int64)
    values = np.empty(max(48, cfg[9]))
    if cfg[10] >= 0:   # a search's first call, from its start (search._compiled_search)
        if cfg[11]:
            st[:] = 0
            seen[:] = EMPTY
            ptab[:] = EMPTY
        st[S_SPLIT] = 1 if lookahead == 1 else 0   # no look-ahead reads heapq's layout
        h[1][h[0].shape[0] - 3, 0] = -np.inf       # (the bound: v0 is cold until the pop)
        push(h, st, seen, cfg[10], geo[4], -1)
        cfg[10] = -1
    pops = 0
    status = DONE
    while True:
        if st[S_HEAP] == 0:
            if st[S_COLD] == 0:
                break
            _refill(h, st, cfg[13])
        window = lookahead if lookahead > 0 else (128 if st[S_NX] >= 1024 else 16)
        if st[S_NX] + 1 > len(x_nodes):  # the tables grow here, by doubling
            x_nodes, x_d = _grown(x_nodes, st[S_NX]), _grown(x_d, st[S_NX])
            x_parent, x_min = _grown(x_parent, st[S_NX]), _grown(x_min, st[S_NX])
        d, node, parent = _pop(h, st)
        position = st[S_NX]
        st[S_NX] = position + 1
        x_nodes[position], x_d[position], x_parent[position] = node, d, parent
        if d <= escape_below:  # the fingers coincide: an escape (Definition 7)
            x_min[position] = np.inf
            status = ESCAPED
            break
        # the polychora at the node not pushed before; evaluate (count) those not
        # evaluated, with the look-ahead's (PolychoronBatcher.fresh_nodes)
        if parent >= 0:  # read at the end of the step
            _prefetch(x_d, parent)
        m = polychora(node, n, nf, inc_ptr, inc_faces, plist)
        last = EMPTY
        for a in range(m if len(ptab) >= PREFETCH_FROM else 0):  # their tags' slots asked
            if plist[a] >> POLY_SHIFT != last:  # for first: the misses overlap
                last = plist[a] >> POLY_SHIFT
                _prefetch_tag(ptab, last)
        missing = False  # their states, read once (the tag of the last read kept)
        unpushed = False
        last = EMPTY
        for a in range(m):
            if plist[a] >> POLY_SHIFT != last:
                last = plist[a] >> POLY_SHIFT
                s = _gslot(ptab, last)
                word = ptab[2 * s + 1] if ptab[2 * s] != EMPTY else 0
            pstate[a] = (word >> (2 * (plist[a] & 31))) & 3
            missing |= pstate[a] == 0
            unpushed |= not pstate[a] & 2
        if unpushed:  # polychora to evaluate below: their faces' rows asked for now
            x = node // n
            _prefetch_faces(x, node - x * n, inc_ptr, inc_faces, floats, ints, fptr, pf, pi,
                            ef, ff)
        if missing:
            while 2 * (st[S_PGROUPS] + m) > len(ptab) >> 1:
                ptab = regroup(ptab, len(ptab))
            for a in range(m):
                if pstate[a] == 0:
                    _mark(plist[a], ptab, st)
                    _count(plist[a], st, nf, fptr)
            rec = h[0]
            more = 0  # the look-ahead's nodes not covered before (one scan of the window),
            ahead = 0  # their polychora: room for all, their slots asked for, then marked
            for e in range(min(window - 1, st[S_HEAP])):
                if rec[e, 3] & COVERED:
                    continue
                x = rec[e, 2] // n
                y = rec[e, 2] - x * n
                ahead_at[ahead], ahead_x[ahead], ahead_y[ahead] = e, x, y
                ahead += 1
                more += (inc_ptr[x + 1] - inc_ptr[x]) * (inc_ptr[y + 1] - inc_ptr[y])
            while 2 * (st[S_PGROUPS] + more) > len(ptab) >> 1:
                ptab = regroup(ptab, len(ptab))
            for k in range(ahead if len(ptab) >= PREFETCH_FROM else 0):
                x, y = ahead_x[k], ahead_y[k]
                last = EMPTY
                for ia in range(inc_ptr[x], inc_ptr[x + 1]):
                    i = inc_faces[ia]
                    for ja in range(inc_ptr[y], inc_ptr[y + 1]):
                        j = inc_faces[ja]
                        pid = i * nf + j if i <= j else j * nf + i
                        if pid >> POLY_SHIFT != last:
                            last = pid >> POLY_SHIFT
                            _prefetch_tag(ptab, last)
            for k in range(ahead):
                rec[ahead_at[k], 3] |= COVERED
                x, y = ahead_x[k], ahead_y[k]
                last = EMPTY
                for ia in range(inc_ptr[x], inc_ptr[x + 1]):
                    i = inc_faces[ia]
                    for ja in range(inc_ptr[y], inc_ptr[y + 1]):
                        j = inc_faces[ja]
                        pid = i * nf + j if i <= j else j * nf + i
                        if pid >> POLY_SHIFT != last:  # _mark, its slot kept for the tag
                            last = pid >> POLY_SHIFT
                            s = _gslot(ptab, last)
                            if ptab[2 * s] == EMPTY:
                                ptab[2 * s], ptab[2 * s + 1] = last, 0
                                st[S_PGROUPS] += 1
                        bit = np.int64(1) << (2 * (pid & 31))
                        if not ptab[2 * s + 1] & bit:
                            ptab[2 * s + 1] |= bit
                            _count(pid, st, nf, fptr)
        # a lower neighbour (the parent) settles the step's minimum test. In a long
        # search's later steps (LoopState.LOWS_UNTIL) the nodes seen before are then
        # not needed: only the unseen candidates are sorted, pushed, and no lowest
        # opening is kept (37 of local_cage(100000)'s 1,020,050 steps have no lower
        # parent; a short search's steps read the memo often, and keep to the full path)
        lower_parent = parent >= 0 and x_d[parent] < d - eps
        unseen_only = lower_parent and position >= cfg[12]
        fresh_lowest = np.inf  # the lowest neighbour on the polychora pushed now
        for a in range(m):  # Definition 9 edges, in the Python engine's order
            if pstate[a] & 2:
                continue
            s, shift = _pstate(ptab, plist[a])  # evaluated by now
            ptab[2 * s + 1] |= np.int64(2) << shift
            if polygons:
                c = _polygon_candidates(plist[a], nf, n, nv, ne, floats, ints, fptr, pf, pi,
                                        ef, ei, ff, interior, parallel2, keys, values)
            else:
                c = _triangle_candidates(plist[a], nf, n, floats, ints, interior, parallel2,
                                         keys, values)
            if 2 * (st[S_SGROUPS] + c) > len(seen) >> 1:
                seen = regroup(seen, len(seen))
            last = EMPTY
            for b in range(c if len(seen) >= PREFETCH_FROM else 0):
                if keys[b] >> SEEN_SHIFT != last:
                    last = keys[b] >> SEEN_SHIFT
                    _prefetch_tag(seen, last)
            if unseen_only:  # push's own seen test, before the sort
                fresh = 0
                for b in range(c):
                    if not _seen(seen, keys[b]):
                        keys[fresh], values[fresh] = keys[b], values[b]
                        fresh += 1
                c = fresh
            if c <= INSERTION_SORT_MAX:  # (a call of _sorted_unique counts its references)
                c = _insertion_unique(keys, values, 0, c)
            else:
                c = _sorted_unique(keys, values, 0, c)
            if st[S_HEAP] + st[S_COLD] + c + 2 > h[0].shape[0] - 3:
                h = _heap_grown(h, st[S_HEAP], st[S_COLD])
            if unseen_only:  # in key order, once each
                for b in range(c):
                    push(h, st, seen, keys[b], values[b], position)
                continue
            for b in range(c):
                if not _seen(seen, keys[b]):  # push's own test, without its call
                    push(h, st, seen, keys[b], values[b], position)
                if keys[b] != node and values[b] < fresh_lowest:
                    fresh_lowest = values[b]
            _remember_lows(lows_key, lows_d, plist[a], keys, values, c)
        if len(extra_keys):  # tunnel edges known up front (Section IX.E): Python's
            at = np.searchsorted(extra_keys, node)
            if at < len(extra_keys) and extra_keys[at] == node:
                st[S_STATUS_NODE] = position
                status = EXTRA
                break
        if lower_parent:  # a lower neighbour: no minimum
            x_min[position] = x_d[parent]
        else:  # the lowest neighbour, over the polychora at the node: those pushed
            lowest = fresh_lowest  # now gave theirs above, the others from the memo of their
            for a in range(m):  # two lowest, or re-evaluated (a minimum: the same in any order)
                if not pstate[a] & 2:
                    continue
                s = _low_slot(lows_key, plist[a])
                if lows_key[s, 0] != plist[a]:  # (the candidates: no need to sort them)
                    if polygons:
                        c = _polygon_candidates(plist[a], nf, n, nv, ne, floats, ints, fptr,
                                                pf, pi, ef, ei, ff, interior, parallel2, keys,
                                                values)
                    else:
                        c = _triangle_candidates(plist[a], nf, n, floats, ints, interior,
                                                 parallel2, keys, values)
                    _remember_lows(lows_key, lows_d, plist[a], keys, values, c)
                other = lows_d[s, 1] if lows_key[s, 1] == node else lows_d[s, 0]
                if other < lowest:
                    lowest = other
            x = node // n
            y = node - x * n
            if stars[x, 0] < 0:  # (a call passes its arrays counted: only to fill a row)
                _star_row(x, stars, nv, ne, inc_ptr, inc_faces, ints, fptr, pi, polygons)
            if stars[y, 0] < 0:
                _star_row(y, stars, nv, ne, inc_ptr, inc_faces, ints, fptr, pi, polygons)
            st[S_PAIRS] += (stars[x, 0] * stars[y, 0] + stars[x, 1] * stars[y, 1]
                            + stars[x, 0] * stars[y, 1] + stars[y, 0] * stars[x, 1]
                            + stars[x, 0] * stars[y, 2] + stars[y, 0] * stars[x, 2])
            x_min[position] = lowest
            if cfg[7] and lowest >= d - eps:
                at = np.searchsorted(quiet, node)   # the hook's known no-tunnel nodes
                if at == len(quiet) or quiet[at] != node:
                    st[S_STATUS_NODE] = position
                    status = MINIMUM
                    break
        if max_steps >= 0 and st[S_NX] >= max_steps:
            status = LIMIT
            break
        pops += 1
        if yield_every > 0 and pops >= yield_every:
            status = YIELD
            break
    return status, h, seen, ptab, x_nodes, x_d, x_parent, x_min


class LoopState:
    """
    The compiled loop's state: the open list, the seen set, the polychoron table, X.

    Two memos outlive a search (each a pure function of the polyhedron, so
    a graph's later searches, :meth:`take`, read what earlier ones found):
    ``stars``, the star counts per feature the loop counts a neighbourhood
    query's pairs by (``(n, 3)`` int64, -1 until asked for: 24 bytes a
    feature, held by the graph), and ``lows``, the two lowest openings of
    the :data:`LOWS` most recently pushed polychora (direct-mapped by
    polychoron id), from which the loop reads a node's lowest neighbour on
    the polychora pushed before it instead of evaluating them again
    (:func:`_remember_lows`).

    Parameters
    ----------
    graph : CagingGraph
        The graph searched (its ``face_tables()`` and ``incidence()``).

    """

    #: The largest tables (slots, entries) a graph keeps for its next search (:meth:`give_back`).
    KEEP_SLOTS = 1 << 14

    #: Slots of the lowest-opening memo, a power of two: 32 bytes each, 128 KB in all
    #: (in a core's L2 cache). Bounded, as it must be: a 5k-face scan's enumeration
    #: pushes 690k distinct polychora. Of its 1.49M polychoron evaluations, 208k
    #: were such re-evaluations, nearly all of polychora pushed a few pops before.
    LOWS = 1 << 12

    #: After this many steps of a search, a step with a lower parent (which reads no
    #: lowest openings) sorts and pushes only a polychoron's unseen nodes, and keeps no
    #: openings in the memo: 37 of local_cage(100000)'s 1,020,050 steps read it, an
    #: enumeration's short searches (about 25 steps each) often, and they keep to the
    #: full path. The answers are the same for any value (test_engines).
    LOWS_UNTIL = 1 << 10

    #: The entries a refill of a split open list (a search without a look-ahead) heaps,
    #: about: 512 KB of records, in a core's L2 cache (:func:`_refill`). The answers are
    #: the same for any value (test_engines).
    HOT = 1 << 14

    def __init__(self, graph):
        poly = graph.poly
        if poly.is_triangulated:
            tables = graph.face_tables()
            self.floats = np.ascontiguousarray(tables.floats, dtype=np.float64)
            self.ints = np.ascontiguousarray(tables.ints, dtype=np.int64)
            self.polygon = (np.zeros(1, dtype=np.int64), np.empty((0, 7)),
                            np.empty((0, 2), dtype=np.int64), np.empty((0, 8)),
                            np.empty((0, 2), dtype=np.int64), np.empty((0, 16)))
            self.max_pairs = 42
        else:
            self.polygon = poly.derived('_kernel_polygon_tables', polygon_tables)
            self.floats, self.ints = poly.derived('_kernel_packed_triangles', packed_triangles)
            k = int(poly.face_sizes.max())
            self.max_pairs = 4 * k * k + 2 * k
        self.inc_ptr, self.inc_faces = graph.incidence()
        self.per_node = int(np.diff(self.inc_ptr).max()) ** 2
        self.stars = vars(graph).get('_kernel_star_counts')
        if self.stars is None:
            self.stars = vars(graph).setdefault(
                '_kernel_star_counts', np.full((graph.n_features, 3), -1, dtype=np.int64))
        self.lows = (np.full((self.LOWS, 2), EMPTY, dtype=np.int64), np.empty((self.LOWS, 2)))
        self.st = np.zeros(N_SCALARS, dtype=np.int64)
        self.h = _heap(1024)
        self.seen = np.full(2 * 2048, EMPTY, dtype=np.int64)  # bit-group tables of 2048 slots
        self.ptab = np.full(2 * 2048, EMPTY, dtype=np.int64)
        self.x = (np.empty(1024, dtype=np.int64), np.empty(1024), np.empty(1024, dtype=np.int64),
                  np.empty(1024))

    @classmethod
    def take(cls, graph, clear: bool = True) -> 'LoopState':
        """
        Return a state for one search of ``graph``: its spare one, emptied, or a new one.

        An enumeration runs thousands of short searches on one graph (about
        25 pops each on a 5k-face scan); building the state's tables for each
        cost more than some of the searches. A state is handed back with
        :meth:`give_back`; two searches of one graph at a time each get their
        own (the take is one atomic ``dict.pop``). ``clear=False``: the
        spare is not emptied here (the loop's first call empties it, :func:`run`).
        """
        state = vars(graph).pop('_spare_loop_state', None)
        if state is None:
            return cls(graph)
        if clear:
            state.clear()
        return state

    def give_back(self, graph) -> None:
        """
        Keep this state as ``graph``'s spare, for its next search (:meth:`take`).

        Only a small one (tables of at most :data:`KEEP_SLOTS`): a long
        search's tables (hundreds of MB at 20k faces) are freed with it.
        """
        if max(len(self.seen) // 2, len(self.ptab) // 2, len(self.h[0]),
               len(self.x[0])) <= self.KEEP_SLOTS:
            vars(graph)['_spare_loop_state'] = self

    def clear(self) -> None:
        """Empty the open list, the seen set, the polychoron table and X (a new search)."""
        self.st[:] = 0
        self.seen.fill(EMPTY)
        self.ptab.fill(EMPTY)

    def load(self, open_list, seen, counter, pushed, evaluated, closed) -> None:
        """
        Take over the Python engine's state at a pop boundary.

        Parameters
        ----------
        open_list : list of (float, int, int, int)
            Its heap (``(d, counter, key, parent)``), in heap order.
        seen : set of int
            Nodes in X or O.
        counter : int
            The next tie counter.
        pushed, evaluated : set of int
            The batcher's polychoron sets.
        closed : tuple of 4 lists
            X: keys, openings, parents, lowest-neighbour openings.

        """
        st = self.st
        self.ensure_room(len(open_list) + len(seen))
        if open_list:
            d, c, k, p = (np.array(col) for col in zip(*open_list))
            rec, rd = self.h
            count = len(open_list)
            rd[:count, 0] = d
            rec[:count, 1], rec[:count, 2], rec[:count, 3] = c, k, p + 1
        st[S_HEAP] = len(open_list)
        st[S_SGROUPS] += insert_keys(self.seen, np.fromiter(seen, dtype=np.int64))
        st[S_SEEN] = len(seen)
        st[S_COUNTER] = counter
        if evaluated:  # (a search handed over at its first pop has none)
            slots = len(self.ptab) // 2
            while 2 * (st[S_PGROUPS] + len(evaluated)) + 2 > slots:  # groups <= polychora
                slots *= 2
            self.ptab = regroup(self.ptab, slots)
            unpushed = np.fromiter(evaluated - pushed, dtype=np.int64)
            st[S_PGROUPS] += insert_polychora(self.ptab, unpushed, EVALUATED)
            st[S_PGROUPS] += insert_polychora(self.ptab, np.fromiter(pushed, dtype=np.int64),
                                              PUSHED)
        st[S_POLY] = len(evaluated)
        count = len(closed[0])
        size = len(self.x[0])
        if size < count + 1:
            while size < count + 1:
                size *= 2
            self.x = (np.empty(size, dtype=np.int64), np.empty(size),
                      np.empty(size, dtype=np.int64), np.empty(size))
        for array, column in zip(self.x, closed):
            array[:count] = column
        st[S_NX] = count

    def ensure_room(self, more: int) -> None:
        """Make room for ``more`` pushes in the heap and the seen set."""
        st = self.st
        if st[S_HEAP] + st[S_COLD] + more + 2 > len(self.h[0]) - 3:
            self.h = _heap(2 * (len(self.h[0]) + more), self.h, st[S_HEAP], st[S_COLD])
        slots = len(self.seen) // 2
        if 2 * (st[S_SGROUPS] + more) > slots:  # each push adds at most one slot
            while 2 * (st[S_SGROUPS] + more) > slots:
                slots *= 2
            self.seen = regroup(self.seen, slots)

    def push(self, keys, values, parent: int) -> None:
        """Push ``keys`` (openings ``values``) in order, unless seen (the Python hooks' pushes)."""
        if len(keys):
            self.ensure_room(len(keys))
            push_many(self.h, self.st, self.seen, np.asarray(keys, dtype=np.int64),
                      np.asarray(values, dtype=np.float64), parent)


def polygon_tables(poly):
    """
    Return the tables ``(fptr, pf, pi, ef, ei, ff)`` of polygon_nodes and product_nodes.

    Built from ``Polyhedron``'s corner CSR and ``GeometryTables`` (the same
    numbers the numpy closed forms use). In the triangle model, whose faces
    all take the barycentric test, the corners' inward normals and widths
    are never read and are zeros.
    """
    geo = poly.geometry
    corners = poly.face_corners
    if poly.is_triangulated:
        inward, width = np.zeros((len(corners), 3)), np.zeros(len(corners))
    else:
        inward, width = geo.corner_inward, geo.corner_width
    pf = np.ascontiguousarray(np.column_stack([poly.vertices[corners], inward, width]),
                              dtype=np.float64)
    pi = np.ascontiguousarray(np.column_stack([corners, poly.face_edge_ids]), dtype=np.int64)
    ef = np.ascontiguousarray(np.column_stack([geo.edge_start, geo.edge_vector, geo.edge_length2,
                                               geo.edge_inv_length2]), dtype=np.float64)
    ei = np.ascontiguousarray(poly.edges, dtype=np.int64)
    ff = np.ascontiguousarray(np.column_stack([
        geo.face_origin, poly.face_normals, geo.face_e0, geo.face_e1,
        geo.face_g00, geo.face_g01, geo.face_g11, geo.face_inv_det]), dtype=np.float64)
    return np.ascontiguousarray(poly.face_ptr, dtype=np.int64), pf, pi, ef, ei, ff


def packed_triangles(poly):
    """
    Return ``_FaceTables`` rows ``(tf (nf, 49) float, ti (nf, 13) int64)`` of the triangles.

    For each triangle face of a polygon-face polyhedron, the numbers the
    polygon tables (:func:`polygon_tables`) hold for it, laid out as the
    triangle model's rows (``caging_graph._FaceTables``): corners, its
    sides' edge starts, vectors, ``|b - a|^2`` and inverses, its face row;
    corner vertex ids, the sides' and the face's feature ids, the sides'
    end vertices. :func:`_triangle_candidates` then evaluates a pair of
    them with the polygon model's numbers, in one row a face instead of
    lines of the corner, edge and face tables (a face's edge rows lie
    apart): the same operations as :func:`_polygon_candidates` on the
    same numbers. Rows of faces with more corners are zeros (never read);
    none without triangles. 49 + 13 words a face (about 50 MB for 100k).
    """
    fptr, pf, pi, ef, ei, ff = poly.derived('_kernel_polygon_tables', polygon_tables)
    nf, nv, ne = len(fptr) - 1, poly.n_vertices, poly.n_edges
    if not np.any(np.diff(fptr) == 3):  # no triangles: no rows (none is read)
        return np.empty((0, 49)), np.empty((0, 13), dtype=np.int64)
    slots = fptr[:-1, None] + np.arange(3)     # (nf, 3): every face has 3 corners or more
    edges = pi[slots, 1]
    sides = ef[edges]                          # (nf, 3, 8)
    tf = np.concatenate([pf[slots, :3].reshape(nf, 9), sides[:, :, 0:3].reshape(nf, 9),
                         sides[:, :, 3:6].reshape(nf, 9), sides[:, :, 6], sides[:, :, 7], ff],
                        axis=1)
    ends = ei[edges]                           # (nf, 3, 2)
    ti = np.concatenate([pi[slots, 0], nv + edges, (nv + ne + np.arange(nf))[:, None],
                         ends[:, :, 0], ends[:, :, 1]], axis=1)
    other = np.diff(fptr) != 3
    tf[other], ti[other] = 0.0, 0
    return np.ascontiguousarray(tf), np.ascontiguousarray(ti, dtype=np.int64)


def _heap(size, old=None, used=0, cold=0):
    """
    Return an open list ``(rec, rd)`` of ``size`` slots (+3: the bound, 2 scratch).

    ``old``'s ``used`` heap entries are kept, and its ``cold`` entries with
    its bound at the end (:func:`_refill`).
    """
    flat = np.zeros(4 * (size + 3) + 8, dtype=np.int64)
    skip = ((32 - flat.ctypes.data % 64) % 64) // 8   # _line_offset's (a Python call of
    # it would load the JIT module where the kernels are prebuilt)
    rec = flat[skip:skip + 4 * (size + 3)].reshape(size + 3, 4)
    if old is not None:
        old_rec = old[0]
        rec[:used] = old_rec[:used]
        end = len(old_rec) - 2
        rec[len(rec) - 3 - cold:len(rec) - 2] = old_rec[end - 1 - cold:end]
    return rec, rec.view(np.float64)


def dummy_push():
    """Arguments of a no-op :func:`push_many` call (to compile it)."""
    return (_heap(8), np.zeros(N_SCALARS, dtype=np.int64), np.full(8, EMPTY, dtype=np.int64),
            np.empty(0, dtype=np.int64), np.empty(0), -1)


if PREBUILT:   # last: the Python code above calls them through these names
    _prebuilt.bind('kernels', globals())
