"""
The compiled first-order screen of the grasp enumeration, with numba.

:func:`immobilizing.iter_screened` screens every feature pair (VV, VE, VF,
EE) for a first-order minimum of d (module doc there: the closed forms of
Section IV.A, then the rate of d along every extreme surface direction at
either finger). Its numpy code is the reference; the loops here compute the
same thing pair by pair, in blocks of rows the caller cuts (so it checks its
deadline between them), with bit-identical answers: the same pairs pass, in
the same order, with the same openings (test/test_screen_kernels.py,
bench/parity.py --grasps):

* the closed forms are those of :mod:`critical_points` written per pair, the
  same IEEE operations in the same order (``dot`` sums ``(x0 y0 + x1 y1) +
  x2 y2``, as ``(g * g).sum(axis=1)`` does; no fastmath, so LLVM does not
  contract a multiply and an add into an FMA), as :mod:`kernels` does for
  the search;
* a rate ``t.g`` is summed in the order numpy's ``einsum`` sums it in
  ``_RateTables.passes``: that order is a property of numpy's SIMD build
  (``(t0 g0 + t2 g2) + t1 g1`` with AVX2), so :func:`einsum_order` measures
  it once per process, and the compiled screen is not used (the caller falls
  back to numpy) when it is none of the three orders of three terms;
* the pruning bounds (support functions over tiles and pairs, the VF side
  test) are necessary conditions with a float allowance (``FLOAT_SLACK``),
  so they may round differently from numpy's: they only decide which pairs
  reach the exact test, never its answer.

Importing this module imports numba (unless the screens are prebuilt,
:mod:`prebuilt`); :mod:`immobilizing` imports it only when the compiled
screen runs. Each kernel is compiled once per install
into numba's cache (``cache=True``), ahead by ``scripts/setup.sh``
(``immobilizing.warm_up_screen``).
"""

from __future__ import annotations

import math

import numpy as np

from . import prebuilt as _prebuilt

#: Whether the screens are the prebuilt ones (:mod:`prebuilt`; numba not imported here).
PREBUILT = _prebuilt.use_prebuilt(globals())
if PREBUILT:
    njit = _prebuilt.stand_in('screen_kernels')
else:
    from numba import njit

# the kinds of critical_points (VV, VE, VF, EE), repeated: this module imports no core
# module but prebuilt (which imports none)
VV, VE, VF, EE = 0, 1, 2, 3

#: Summation orders of three products p0, p1, p2: ``(p0 + p1) + p2``,
#: ``(p0 + p2) + p1``, ``(p1 + p2) + p0`` (addition commutes: every order is one).
SUM_ORDERS = ((0, 1, 2), (0, 2, 1), (1, 2, 0))

_ORDER = []  # einsum_order()'s answer, measured once


def einsum_order() -> int:
    """
    Return the index in :data:`SUM_ORDERS` of numpy's ``einsum('kij,kj->ki')`` sum, or -1.

    Measured on seeded random operands of the shapes ``_RateTables.passes``
    uses ((p, k, 3) directions, (p, 3) vectors; k = 1 .. 32, p = 1 .. 4096):
    -1 when no one order reproduces every value (another SIMD build, or a
    fused multiply-add), and then the compiled screen is not used.
    """
    if not _ORDER:
        rng = np.random.default_rng(20261222)
        matches = [True] * len(SUM_ORDERS)
        for p, k in ((1, 1), (3, 2), (17, 6), (64, 7), (4096, 2), (256, 32)):
            t, g = rng.normal(size=(p, k, 3)), rng.normal(size=(p, 3))
            rate = np.einsum('kij,kj->ki', t, g)
            product = t * g[:, None, :]
            for index, (i, j, m) in enumerate(SUM_ORDERS):
                matches[index] &= np.array_equal(
                    rate, (product[..., i] + product[..., j]) + product[..., m])
        _ORDER.append(matches.index(True) if matches.count(True) == 1 else -1)
    return _ORDER[0]


# ------------------------------------------------------------ closed forms
@njit(cache=True, _nrt=False)
def _dot(ax, ay, az, bx, by, bz):
    """``(ax bx + ay by) + az bz``: the order of ``critical_points.dot``."""
    return ax * bx + ay * by + az * bz


@njit(cache=True, _nrt=False)
def _sum3(p0, p1, p2, order):
    """Sum three products in :data:`SUM_ORDERS` ``[order]``."""
    if order == 0:
        return (p0 + p1) + p2
    if order == 1:
        return (p0 + p2) + p1
    return (p1 + p2) + p0


@njit(cache=True, _nrt=False, inline='always')
def _rates_pass(t, norms, index, gx, gy, gz, g_norm, interior, order):
    """
    ``_RateTables.passes`` for one finger: ``t.g >= -tol |t| |g|`` for every t of ``t[index]``.

    ``t`` (m, k, 3): extreme surface directions (zero rows pad: they pass,
    as in numpy), ``norms`` (m, k) their lengths (numpy's ``norm``); g: the
    finger's ``p - q`` (metres), ``g_norm`` its length.
    """
    for j in range(t.shape[1]):
        rate = _sum3(t[index, j, 0] * gx, t[index, j, 1] * gy, t[index, j, 2] * gz, order)
        if not rate >= -(interior * norms[index, j] * g_norm):
            return False
    return True


@njit(cache=True, _nrt=False, inline='always')
def _triangle_foot(px, py, pz, u, f, ff, fi, interior):
    """
    ``critical_points.face_height`` of vertex u at p over face f: ``(ok, height)``.

    ``ff`` (nf, 16): origin, normal, e0, e1, g00, g01, g11, inv_det; ``fi``
    (nf, 3): the corners the Gram matrix is of.
    """
    rx, ry, rz = px - ff[f, 0], py - ff[f, 1], pz - ff[f, 2]
    height = _dot(rx, ry, rz, ff[f, 3], ff[f, 4], ff[f, 5])
    d20 = _dot(rx, ry, rz, ff[f, 6], ff[f, 7], ff[f, 8])
    d21 = _dot(rx, ry, rz, ff[f, 9], ff[f, 10], ff[f, 11])
    g00, g01, g11, inv_det = ff[f, 12], ff[f, 13], ff[f, 14], ff[f, 15]
    beta = (g11 * d20 - g01 * d21) * inv_det
    gamma = (g00 * d21 - g01 * d20) * inv_det
    ok = (beta > interior and gamma > interior and 1.0 - beta - gamma > interior
          and fi[f, 0] != u and fi[f, 1] != u and fi[f, 2] != u)
    return ok, height


@njit(cache=True, _nrt=False, inline='always')
def _polygon_foot(px, py, pz, u, f, x, ff, fptr, pc, pf, interior):
    """
    ``critical_points.polygon_height`` of vertex u at p over a face of more than 3 corners.

    ``fptr`` (nf + 1,), ``pc`` (s,): the face's corner slots and their vertex
    ids; ``pf`` (s, 4): each slot's inward side normal and the face's width
    across that side. Returns ``(ok, height)``.
    """
    height = _dot(px - ff[f, 0], py - ff[f, 1], pz - ff[f, 2], ff[f, 3], ff[f, 4], ff[f, 5])
    for slot in range(fptr[f], fptr[f + 1]):
        c = pc[slot]
        side = _dot(px - x[c, 0], py - x[c, 1], pz - x[c, 2], pf[slot, 0], pf[slot, 1],
                    pf[slot, 2])
        if c == u or not side > interior * pf[slot, 3]:
            return False, height
    return True, height


@njit(cache=True, _nrt=False, inline='always')
def exact_pair(kind, a, b, x, vdir, vnorm, edir, enorm, ef, ei, ff, fi, fptr, pc, pf, fsize,
               geo, order):
    """
    Screen one pair exactly (``immobilizing._Exact``): return ``(passes, opening)``.

    Parameters
    ----------
    kind : int
        VV, VE, VF or EE.
    a, b : int
        Local indices of the kind's first and second feature (vertex, edge
        or face).
    x : (nv, 3) float
        Vertices (metres).
    vdir, vnorm, edir, enorm : (nv, k, 3), (nv, k), (ne, 2, 3), (ne, 2) float
        ``_RateTables``' extreme directions at vertices and edges, and their
        lengths (``np.linalg.norm(t, axis=2)``, as ``passes`` has them).
    ef, ei : (ne, 8) float, (ne, 2) int64
        Per edge: start, vector, ``|b - a|^2``, its inverse; end vertex ids.
    ff, fi : (nf, 16) float, (nf, 3) int64
        Per face: see :func:`_triangle_foot`.
    fptr, pc, pf, fsize : arrays
        Polygon corner slots (:func:`_polygon_foot`) and corners per face.
    geo : (4,) float
        ``tol.interior``, ``tol.parallel ** 2``, ``tol.zero * scale`` (the
        smallest opening, metres) and whether every face is a triangle of
        the triangle model (1.0) or not (0.0).
    order : int
        The rates' summation order (:func:`einsum_order`).

    """
    interior, parallel2, zero = geo[0], geo[1], geo[2]
    if kind == VV:
        gx, gy, gz = x[a, 0] - x[b, 0], x[a, 1] - x[b, 1], x[a, 2] - x[b, 2]
    elif kind == VE:  # critical_points.edge_parameter
        px, py, pz = x[a, 0], x[a, 1], x[a, 2]
        t = _dot(px - ef[b, 0], py - ef[b, 1], pz - ef[b, 2], ef[b, 3], ef[b, 4], ef[b, 5]) \
            * ef[b, 7]
        if not (a != ei[b, 0] and a != ei[b, 1] and t > interior and t < 1.0 - interior):
            return False, 0.0
        gx = px - (ef[b, 0] + t * ef[b, 3])
        gy = py - (ef[b, 1] + t * ef[b, 4])
        gz = pz - (ef[b, 2] + t * ef[b, 5])
    elif kind == VF:  # critical_points.face_height, polygon_height
        px, py, pz = x[a, 0], x[a, 1], x[a, 2]
        if geo[3] != 0.0 or fsize[b] == 3:
            ok, height = _triangle_foot(px, py, pz, a, b, ff, fi, interior)
        else:
            ok, height = _polygon_foot(px, py, pz, a, b, x, ff, fptr, pc, pf, interior)
        if not ok:
            return False, 0.0
        gx = px - (px - height * ff[b, 3])
        gy = py - (py - height * ff[b, 4])
        gz = pz - (pz - height * ff[b, 5])
    else:  # EE: critical_points.edge_parameters
        ax, ay, az, ux, uy, uz, big_a = (ef[a, 0], ef[a, 1], ef[a, 2], ef[a, 3], ef[a, 4],
                                         ef[a, 5], ef[a, 6])
        cx, cy, cz, vx, vy, vz, big_c = (ef[b, 0], ef[b, 1], ef[b, 2], ef[b, 3], ef[b, 4],
                                         ef[b, 5], ef[b, 6])
        wx, wy, wz = ax - cx, ay - cy, az - cz
        big_b = _dot(ux, uy, uz, vx, vy, vz)
        big_d = _dot(ux, uy, uz, wx, wy, wz)
        big_e = _dot(vx, vy, vz, wx, wy, wz)
        den = big_a * big_c - big_b * big_b
        shared = (ei[a, 0] == ei[b, 0] or ei[a, 0] == ei[b, 1] or ei[a, 1] == ei[b, 0]
                  or ei[a, 1] == ei[b, 1])
        not_parallel = den > parallel2 * big_a * big_c
        safe = den if not_parallel else 1.0
        s = (big_b * big_e - big_c * big_d) / safe
        t = (big_a * big_e - big_b * big_d) / safe
        upper = 1.0 - interior
        if not (not shared and not_parallel and s > interior and s < upper
                and t > interior and t < upper):
            return False, 0.0
        gx = (ax + s * ux) - (cx + t * vx)
        gy = (ay + s * uy) - (cy + t * vy)
        gz = (az + s * uz) - (cz + t * vz)
    d = math.sqrt(_dot(gx, gy, gz, gx, gy, gz))   # also |g| (numpy's norm: the same sum)
    if not d > zero:
        return False, d
    if kind == EE:
        if not _rates_pass(edir, enorm, a, gx, gy, gz, d, interior, order):
            return False, d
    elif not _rates_pass(vdir, vnorm, a, gx, gy, gz, d, interior, order):
        return False, d
    if kind == VV:
        return _rates_pass(vdir, vnorm, b, -gx, -gy, -gz, d, interior, order), d
    if kind == VF:
        return True, d
    return _rates_pass(edir, enorm, b, -gx, -gy, -gz, d, interior, order), d


# ------------------------------------------------------------ blocks of rows
@njit(cache=True, _nrt=False)
def screen_all(kind, start, stop, n_cols, upper, key_base, n, keys, d, x, vdir, vnorm, edir,
               enorm, ef, ei, ff, fi, fptr, pc, pf, fsize, geo, order):
    """
    Screen rows ``start:stop`` against every column (``prune=False``); return ``(m, row)``.

    The caller allocates the output (a loop that allocates counts
    references around every call it makes, two atomic operations per array
    argument, more than the screen of a pair costs).

    Parameters
    ----------
    kind : int
        VV, VE, VF or EE.
    start, stop : int
        Rows (the kind's first features) to screen.
    n_cols : int
        Columns ``0:n_cols`` (``a + 1:n_cols`` when ``upper``: unordered
        pairs of one kind), in increasing order: keys come out increasing.
    upper : bool
        Whether rows and columns are the same features.
    key_base, n : (2,) int64, int
        A pair's key is ``(a + key_base[0]) n + b + key_base[1]`` (global
        feature ids).
    keys, d : (room,) int64, (room,) float
        Output: the passing pairs' keys and openings (metres) go to
        ``keys[:m]``, ``d[:m]``; ``row`` is the first row not screened:
        ``stop``, or earlier when the room left might not hold one more
        row's (at least ``n_cols`` is needed).
    x, vdir, vnorm, edir, enorm, ef, ei, ff, fi, fptr, pc, pf, fsize, geo, order
        :func:`exact_pair`'s tables.

    """
    m = 0
    for a in range(start, stop):
        if m + n_cols > len(keys):
            return m, a
        for b in range(a + 1 if upper else 0, n_cols):
            ok, value = exact_pair(kind, a, b, x, vdir, vnorm, edir, enorm, ef, ei, ff, fi, fptr,
                                   pc, pf, fsize, geo, order)
            if ok:
                keys[m] = (a + key_base[0]) * n + b + key_base[1]
                d[m] = value
                m += 1
    return m, stop


@njit(cache=True, _nrt=False, inline='always')
def _near_tiles(near, t, reach, a, boxes):
    """
    Apply the tile bound of row a: ``near[T]`` &= no direction t of a rules tile T out.

    ``boxes`` (6, T): the tiles' box centres c and half-extents h; ``min
    over a box of t.q`` is ``t.c - |t|.h``, and a direction rules the tile
    out when that exceeds ``reach[a]`` (``max t.x`` over a's corners plus
    twice the slack times ``|t|``). One pass over the tiles per direction:
    a loop LLVM vectorises.
    """
    for j in range(t.shape[1]):
        tx, ty, tz, limit = t[a, j, 0], t[a, j, 1], t[a, j, 2], reach[a, j]
        ax, ay, az = abs(tx), abs(ty), abs(tz)
        for tile in range(boxes.shape[1]):
            low = (tx * boxes[0, tile] + ty * boxes[1, tile] + tz * boxes[2, tile]) \
                - (ax * boxes[3, tile] + ay * boxes[4, tile] + az * boxes[5, tile])
            near[tile] &= low <= limit


@njit(cache=True, _nrt=False, inline='always')
def _support_lanes(ok, low, t, reach, a, points, tile):
    """
    Apply row a's support bound to a tile's columns, lane by lane (``_support_pairs``).

    ``ok[s]`` &= for every direction t of a, ``min over column s's corners
    of t.q <= reach[a]`` (``max t.x`` over a's corners plus the slack times
    ``|t|``); ``points`` (T, m, 3, lanes): the columns' corners, by tile;
    ``low`` (lanes,) float: scratch. The loops over lanes vectorise.
    """
    lanes = points.shape[3]
    for j in range(t.shape[1]):
        tx, ty, tz = t[a, j, 0], t[a, j, 1], t[a, j, 2]
        for s in range(lanes):
            low[s] = tx * points[tile, 0, 0, s] + ty * points[tile, 0, 1, s] \
                + tz * points[tile, 0, 2, s]
        for c in range(1, points.shape[1]):
            for s in range(lanes):
                low[s] = min(low[s], tx * points[tile, c, 0, s] + ty * points[tile, c, 1, s]
                             + tz * points[tile, c, 2, s])
        limit = reach[a, j]
        for s in range(lanes):
            ok[s] &= low[s] <= limit


@njit(cache=True, _nrt=False, inline='always')
def _reached_lanes(ok, low, t, reach, tile, row_points, a):
    """
    Apply the support bound of a tile's columns to row a, lane by lane (the other side).

    ``ok[s]`` &= for every direction t of column s (``t`` (T, k, 3, lanes),
    ``reach`` (T, k, lanes)), ``min over a's corners of t.p <= reach``;
    ``row_points`` (r, m, 3): the rows' corners; ``low``: scratch.
    """
    lanes = t.shape[3]
    for j in range(t.shape[1]):
        px, py, pz = row_points[a, 0, 0], row_points[a, 0, 1], row_points[a, 0, 2]
        for s in range(lanes):
            low[s] = t[tile, j, 0, s] * px + t[tile, j, 1, s] * py + t[tile, j, 2, s] * pz
        for c in range(1, row_points.shape[1]):
            px, py, pz = row_points[a, c, 0], row_points[a, c, 1], row_points[a, c, 2]
            for s in range(lanes):
                low[s] = min(low[s], t[tile, j, 0, s] * px + t[tile, j, 1, s] * py
                             + t[tile, j, 2, s] * pz)
        for s in range(lanes):
            ok[s] &= low[s] <= reach[tile, j, s]


@njit(cache=True, _nrt=False, inline='always')
def _face_side_lanes(ok, t, norms, a, row_points, planes, tile, interior, slack):
    """
    Apply the VF bound of vertex a to a tile of faces, lane by lane (``_face_side_pairs``).

    ``ok[s]`` &= ``h (t.n) + (tol |h| + slack) |t| >= 0`` for every
    direction t at a, n the normal of face s and h the height of a over its
    plane (``planes`` (T, 4, lanes): normal, ``origin . normal``).
    """
    px, py, pz = row_points[a, 0, 0], row_points[a, 0, 1], row_points[a, 0, 2]
    for s in range(planes.shape[2]):
        nx, ny, nz = planes[tile, 0, s], planes[tile, 1, s], planes[tile, 2, s]
        height = (px * nx + py * ny + pz * nz) - planes[tile, 3, s]
        allowance = interior * abs(height) + slack
        for j in range(t.shape[1]):
            rate = (t[a, j, 0] * nx + t[a, j, 1] * ny + t[a, j, 2] * nz) * height
            ok[s] &= rate + allowance * norms[a, j] >= 0.0


@njit(cache=True, _nrt=False)
def screen_tiles(kind, start, stop, upper, key_base, n, keys, d, ok, low, near, todo, slack,
                 t_rows, norms_rows, tile_reach, pair_reach, row_points, boxes, members, top,
                 col_points, t_cols, reach_cols, planes, x, vdir, vnorm, edir, enorm, ef, ei, ff,
                 fi, fptr, pc, pf, fsize, geo, order):
    """
    Screen rows ``start:stop`` with the pruning bounds, tile by tile; return ``(m, row)``.

    ``immobilizing._tiled_job``'s three steps per row a: the tile bound
    (:func:`_near_tiles`) drops the column tiles no direction of a can
    reach; the per-pair bounds drop the columns of the tiles left, both
    sides (:func:`_support_lanes`, :func:`_reached_lanes`; for VF
    :func:`_face_side_lanes`), the lanes of a tile at once; the exact
    screen (:func:`exact_pair`) decides the rest.

    Parameters
    ----------
    kind, start, stop, upper, key_base, n, keys, d
        As :func:`screen_all`'s, but the keys come in tile order (the
        caller sorts them) and the room checked before each row is
        ``members.size``.
    ok, low, near, todo : (lanes,) bool, (lanes,) float, (T,) bool, (T,) int64
        Scratch.
    slack : float
        The bounds' float allowance (metres, ``iter_screened``).
    t_rows, norms_rows : (r, k, 3), (r, k) float
        The rows' pruning directions and their lengths.
    tile_reach, pair_reach : (r, k) float
        ``max t.x`` over each row's corners plus twice (tiles), once
        (pairs) the slack times ``|t|`` (metres).
    row_points : (r, m, 3) float
        Each row's corners.
    boxes : (6, T) float
        Each column tile's box: centre, half-extent.
    members, top : (T, lanes), (T,) int64
        A tile's columns (-1 pads) and the largest (``upper``: a tile of
        columns ``<= a`` is skipped).
    col_points, t_cols, reach_cols : (T, m', 3, lanes), (T, k', 3, lanes), (T, k', lanes)
        The columns' corners, directions and reach, by tile and lane
        (``k' = 0`` for faces).
    planes : (T, 4, lanes) float
        VF: the faces' normals and ``origin . normal`` (else unused).
    x, vdir, vnorm, edir, enorm, ef, ei, ff, fi, fptr, pc, pf, fsize, geo, order
        :func:`exact_pair`'s tables.

    """
    m = 0
    lanes = members.shape[1]
    n_tiles = boxes.shape[1]
    for a in range(start, stop):
        if m + members.size > len(keys):
            return m, a
        for tile in range(n_tiles):
            near[tile] = not upper or top[tile] > a
        _near_tiles(near, t_rows, tile_reach, a, boxes)
        count = 0
        for tile in range(n_tiles):   # the tiles left, listed without a branch
            todo[count] = tile
            count += near[tile]
        for index in range(count):
            tile = todo[index]
            for s in range(lanes):
                ok[s] = members[tile, s] > a if upper else members[tile, s] >= 0
            if kind == VF:
                _face_side_lanes(ok, t_rows, norms_rows, a, row_points, planes, tile, geo[0],
                                 slack)
            else:
                _support_lanes(ok, low, t_rows, pair_reach, a, col_points, tile)
                left = False
                for s in range(lanes):
                    left |= ok[s]
                if not left:   # no lane left: the other side need not be tested
                    continue
                _reached_lanes(ok, low, t_cols, reach_cols, tile, row_points, a)
            for s in range(lanes):
                if not ok[s]:
                    continue
                b = members[tile, s]
                passed, value = exact_pair(kind, a, b, x, vdir, vnorm, edir, enorm, ef, ei, ff,
                                           fi, fptr, pc, pf, fsize, geo, order)
                if passed:
                    keys[m] = (a + key_base[0]) * n + b + key_base[1]
                    d[m] = value
                    m += 1
    return m, stop


def is_cached() -> bool:
    """Tell whether both screens load without compiling: prebuilt, or in numba's cache."""
    if PREBUILT:
        return True
    try:
        return all(bool(kernel._cache._cache_file._load_index())
                   for kernel in (screen_tiles, screen_all))
    except Exception:  # noqa: B902  numba internals of another version: do not guess
        return False


if PREBUILT:
    _prebuilt.bind('screen_kernels', globals())
