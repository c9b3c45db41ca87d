r"""Brute-force reference for sigma_max on a densely sampled contact space.

This module is deliberately independent of ``cage_planner`` (it imports only
numpy, scipy and trimesh) so the test suite can check the planner against it.

Problem
-------
Two point fingers lie on the boundary of a triangle mesh B.  Contact space U
is the set of pairs ``(p1, p2)`` of surface points, ``d = |p1 - p2|``, and an
escape is a pair with ``p1 == p2``.  For a start pair ``q = (p1, p2)``

    sigma*(q) = inf { c : a path in U from q to an escape has d <= c }

(the minimax, or bottleneck, value).  This is the *contact-space* value: it
has no tunnel curves (paper Section IX.E), so at a false immobilizing grasp
the free-space answer of the planner may be lower; for regular grasps they
agree.

Construction
------------
1. ``p1`` and ``p2`` are projected onto the mesh and *inserted as vertices*
   (the containing triangle is split 1 -> 3, or every triangle on the
   containing edge 1 -> 2), so the start of the graph is the exact start, not
   a snapped one.  Only a point within ``snap_tol`` (1e-9 of the bounding-box
   diagonal) of an existing vertex or edge is moved onto it; the moves
   ``s1, s2 <= snap_tol`` enter the bounds below.
2. The mesh is subdivided until every edge is at most ``max_edge`` long:
   adaptively with ``trimesh.remesh.subdivide_to_size`` (the default; it bisects
   each long edge at one shared midpoint, so a conforming mesh stays
   conforming), or, with ``nested=True``, by whole rounds of 1 -> 4 midpoint
   splits of every face, so a finer mesh refines a coarser one.
   ``h`` = the longest edge after subdivision (``edge_length``).
3. Graph G: nodes are pairs ``(u, v)`` of subdivided vertices, edges
   ``(u, v) - (u', v)`` and ``(u, v) - (u, v')`` for mesh edges ``u ~ u'``,
   ``v ~ v'`` (the Kronecker sum of the vertex adjacency with itself), node
   weight ``d(u, v) = |x_u - x_v|``.  Escapes: the diagonal nodes ``(u, u)``.
4. ``sigma_G`` = min over G-paths from the start node to the diagonal of the
   largest node weight on the path, computed exactly (see "Algorithm").

Bounds (derivation)
-------------------
Write ``q' = (p1', p2')`` for the inserted start, ``s = s1 + s2`` for the
snap moves (0 unless a point was within ``snap_tol`` of an edge or vertex).

*Upper bound, sigma*(q') <= sigma_G.*  A G-edge moves one finger along a mesh
edge (a straight segment on the surface) with the other fixed; ``|x - p|`` is
convex in ``x`` along the segment, so d on it never exceeds the larger end
value.  A G-path is therefore a real path in U with the same maximum, from
``q'`` to a real escape.

*Lower bound, sigma_G <= sigma*(q') + 2 r, with r = h / sqrt(3).*

Lemma: every point x of a triangle with sides <= h is within h/sqrt(3) of one
of its corners.  (The three angles the sides subtend at x sum to 2 pi, or one
of them is pi when x is on a side, so one is >= 2 pi / 3; if that side is AB,
``|AB|^2 >= |xA|^2 + |xB|^2 + |xA||xB| >= 3 min(|xA|, |xB|)^2``.)

Take a path in U from ``q'`` to an escape with ``max d <= sigma*(q') + eps``.
The sublevel set is compact and semi-algebraic, so the path can be taken
semi-algebraic: each finger then changes the (closed) face it is in, and the
nearest corner of that face, finitely often.  Shadow each finger by a vertex:
the nearest corner of its current face.  The shadow changes only
  * inside one face, when another corner becomes nearest: at that instant both
    corners are at the same, minimal, distance (<= r), and they are adjacent;
  * when the finger crosses from face F to face F' at a point x: the mesh is
    conforming, so x lies on a common edge [w1, w2] (or is a common vertex,
    then the shadow is x itself); the shadow goes nearest corner of F ->
    nearer of w1, w2 (distance <= h/2 < r) -> nearest corner of F', each a
    single mesh edge and each vertex within r of x.
Move the two shadows one at a time (in any order at a common instant).  Every
visited node ``(a, b)`` has ``|a - p1(t)| <= r`` and ``|b - p2(t)| <= r`` at
one common time t, so its weight is ``<= d(t) + 2 r``.  The shadows start at
``(p1', p2')`` themselves (they are vertices, at distance 0).  At the end the
fingers coincide at y; both shadows are corners of faces containing y, and the
first is walked to the second through the faces around y (all within r of y),
giving a diagonal node.  So a G-path with max weight <= sigma* + eps + 2 r
exists, for every eps > 0, and G is finite.

*Snap moves.*  ``p_i`` and ``p_i'`` lie on one closed face, so by convexity of
d on a polychoron (paper Lemma 9.1) the straight move between q and q' keeps d
<= max of its ends; with ``sigma* >= d`` at the start this gives
``|sigma*(q) - sigma*(q')| <= s``.

Together::

    sigma_G - 2 h / sqrt(3) - s  <=  sigma*(q)  <=  sigma_G + s

and the result reports ``sigma_max = sigma_G + s`` (a rigorous upper bound)
and ``resolution = 2 h / sqrt(3) + 2 s``, so that
``sigma*(q) in [sigma_max - resolution, sigma_max]``.  With no snapping
(the usual case) ``sigma_max = sigma_G`` and ``resolution = 1.155 h``, tighter
than the naive ``2 h + snap`` because the start is exact and a shadow is
never farther than h / sqrt(3) from its finger.  The lower-bound argument
needs a conforming, embedded input mesh (two triangles meet only in a common
edge or vertex; duplicate vertex positions are merged here); on a mesh with
T-junctions or self-intersections the upper bound still holds but the lower
one may not.  The mesh need not be closed.  A point given within
``surface_tol`` of the surface is replaced by its closest surface point; the
bounds are for that point.

*Refinement.*  With ``nested=True`` every edge of a coarser mesh is the union
of two collinear edges of the next round, so a G-path of the coarser graph is
a G-path of the finer one through the midpoints (whose weights are bounded by
convexity) from the same start: ``sigma_max`` is non-increasing (up to
rounding) as ``max_edge`` decreases.  The adaptive scheme converges at the same O(h) rate
(the bounds above), but its face templates depend on h, so its values need not
be monotone.

Symmetry
--------
``d(u, v) = d(v, u)`` and the swap maps the diagonal to itself and G-edges to
G-edges, so the bottleneck is computed on the quotient graph of *unordered*
pairs ``{u, v}`` (``n (n + 1) / 2`` nodes instead of ``n^2``); see
``_pair_index``.

Algorithm
---------
Edge weight ``max(w_a, w_b)`` turns the node-weighted bottleneck into an
edge-weighted one (a path from s uses an edge at s, whose weight is
``>= w_s``).  Distinct node weights are replaced by their integer ranks
(exact, and half the memory of float64).  The bottleneck from s to the set of
diagonal nodes is then found by the median-split method of Camerini (1978):
split the edges at the median rank; if s reaches the diagonal through the
lower half, drop the upper half, otherwise contract the lower-half components
and keep the upper half.  Each round is one
``scipy.sparse.csgraph.connected_components`` call on a graph of half the
previous size, so the total work is a small multiple of one pass over the
``~3 n^2`` pair edges (no Python loop over nodes); nodes are renumbered
compactly once the edge list is small.  Measured (2-core machine, CPU time):
n = 1000 vertices (0.5 M pair nodes, 3 M edges) 0.5 s and 190 MB peak;
n = 2000 (2.1 M nodes, 12.6 M edges) 2.3 s and 510 MB; n = 3600 8 s and
1.4 GB (hence the default ``max_vertices = 3000``).  When only one rank is left,
the components of that last round are exactly those of the sublevel set at
``sigma_G``, which gives the escape vertex.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import trimesh
from scipy.sparse.csgraph import connected_components
from scipy.spatial.distance import cdist

#: shadow radius factor of the Lemma: a point of a triangle with sides <= h is
#: within h / sqrt(3) of a corner.
SHADOW_FACTOR = 1.0 / np.sqrt(3.0)

#: relative tolerances (times the bounding-box diagonal)
DEFAULT_SURFACE_TOL = 1e-6
SNAP_TOL = 1e-9

#: default bound on subdivided vertices (memory grows like 3 n^2 edges)
DEFAULT_MAX_VERTICES = 3000


@dataclass(frozen=True)
class ReferenceResult:
    """Bottleneck value of the sampled contact space.

    Attributes
    ----------
    sigma_max : float
        Upper bound (metres) of the true sigma_max of the requested start
        (its closest surface points): the graph bottleneck plus the snap
        moves ``snap_distance``.
    resolution : float
        Width (metres) of the certified interval: the true sigma_max lies in
        ``[sigma_max - resolution, sigma_max]``; equals
        ``2 * edge_length / sqrt(3) + 2 * snap_distance``.
    edge_length : float
        Longest edge (metres) of the subdivided mesh.
    n_vertices : int
        Vertices of the subdivided mesh in the component of the fingers.
    n_pairs : int
        Unordered pair nodes of the graph, ``n_vertices * (n_vertices + 1) / 2``.
    start : tuple of int
        Start vertices (the inserted finger points), indices into the vertices
        returned by :func:`build_reference_mesh`.
    escape_vertex : int
        A vertex ``u`` whose diagonal node ``(u, u)`` is reached at level
        the graph bottleneck: among all reached ones, the nearest to the
        midpoint of the two start points (same indexing as ``start``).
    escape_point : tuple of float
        Position (metres) of ``escape_vertex``.
    snap_distance : float
        ``s1 + s2`` (metres), how far the two surface points were moved onto
        an existing vertex or edge when inserted (0 unless within 1e-9 of the
        bounding-box diagonal of one).
    """

    sigma_max: float
    resolution: float
    edge_length: float
    n_vertices: int
    n_pairs: int
    start: tuple[int, int]
    escape_vertex: int
    escape_point: tuple[float, float, float] = (np.nan, np.nan, np.nan)
    snap_distance: float = 0.0

    @property
    def lower_bound(self) -> float:
        """Certified lower bound ``sigma_max - resolution`` (metres)."""
        return self.sigma_max - self.resolution


@dataclass(frozen=True)
class ReferenceMesh:
    """Subdivided mesh with the two finger points inserted as vertices.

    Attributes
    ----------
    vertices : (n, 3) float ndarray
        Vertex positions (metres), without duplicates.
    faces : (m, 3) int ndarray
        Triangles, indices into ``vertices``.
    start : tuple of int
        Vertex indices of the inserted points ``p1`` and ``p2``.
    snap_distance : float
        ``s1 + s2`` (metres), see :class:`ReferenceResult`.
    """

    vertices: np.ndarray
    faces: np.ndarray
    start: tuple[int, int]
    snap_distance: float


# ---------------------------------------------------------------- validation
def _validate_mesh(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """Check and convert a triangle mesh.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
        Vertex positions (metres).
    faces : (m, 3) array_like of int
        Vertex indices of each triangle.

    Returns
    -------
    vertices : (n, 3) float64 ndarray
    faces : (m, 3) int64 ndarray

    Raises
    ------
    ValueError
        Wrong shape, non-finite coordinates, non-integer or out-of-range
        indices, or a face repeating an index.
    """
    try:
        v = np.array(vertices, dtype=np.float64)
        f_raw = np.array(faces)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"mesh arrays are not numeric: {exc}") from exc
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3:
        raise ValueError(f"vertices must be (n >= 3, 3), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("vertices contain NaN or inf")
    if f_raw.ndim != 2 or f_raw.shape[1] != 3 or len(f_raw) == 0:
        raise ValueError(f"faces must be (m >= 1, 3), got {f_raw.shape}")
    if f_raw.dtype.kind not in "iu":
        if f_raw.dtype.kind != "f" or not np.all(np.isfinite(f_raw)) or np.any(
            f_raw != np.round(f_raw)
        ):
            raise ValueError("faces must hold integer vertex indices")
    f = f_raw.astype(np.int64)
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError("face index out of range")
    if np.any((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])):
        raise ValueError("a face repeats a vertex index")
    return v, f


def _validate_point(p, name: str) -> np.ndarray:
    """Return ``p`` as a finite (3,) float64 array or raise ValueError."""
    try:
        q = np.array(p, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} is not numeric: {exc}") from exc
    if q.shape != (3,) or not np.all(np.isfinite(q)):
        raise ValueError(f"{name} must be a finite (3,) point, got {q!r}")
    return q


def _merge_duplicates(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices with identical coordinates; drop collapsed faces.

    Parameters
    ----------
    v : (n, 3) float ndarray
    f : (m, 3) int ndarray

    Returns
    -------
    v : (k, 3) float ndarray
        Unique vertices.
    f : (m', 3) int ndarray
        Faces re-indexed; faces with a repeated index after merging removed.
    """
    uniq, inverse = np.unique(v, axis=0, return_inverse=True)
    f = inverse.reshape(-1)[f]
    ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])
    return uniq, f[ok]


# ------------------------------------------------------- inserting the start
def _closest_face(v: np.ndarray, f: np.ndarray, p: np.ndarray) -> tuple[int, np.ndarray, float]:
    """Closest point of the mesh to ``p``.

    Returns
    -------
    face : int
        Index of a closest face.
    foot : (3,) float ndarray
        The closest surface point (metres).
    dist : float
        ``|p - foot|`` (metres).
    """
    tris = v[f]
    feet = trimesh.triangles.closest_point(tris, np.tile(p, (len(f), 1)))
    dist = np.linalg.norm(feet - p, axis=1)
    k = int(np.argmin(dist))
    return k, feet[k], float(dist[k])


def _segment_foot(a: np.ndarray, b: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Closest point to ``x`` on the segment ``[a, b]`` (all (3,) arrays)."""
    ab = b - a
    den = float(ab @ ab)
    t = 0.0 if den == 0.0 else float(np.clip((x - a) @ ab / den, 0.0, 1.0))
    return a + t * ab


def _split_edge(f: np.ndarray, a: int, b: int, new: int) -> np.ndarray:
    """Split every face holding edge ``{a, b}`` into two at vertex ``new``.

    Winding is kept: face ``(x, y, z)`` with edge ``(x, y)`` becomes
    ``(x, new, z), (new, y, z)``.
    """
    out = [f[~(np.any(f == a, axis=1) & np.any(f == b, axis=1))]]
    for face in f[np.any(f == a, axis=1) & np.any(f == b, axis=1)]:
        for r in range(3):
            x, y, z = np.roll(face, -r)
            if {x, y} == {a, b}:
                out.append(np.array([[x, new, z], [new, y, z]]))
                break
    return np.vstack(out)


def _insert_point(
    v: np.ndarray, f: np.ndarray, p: np.ndarray, surface_tol: float, snap_tol: float
) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Make the surface point nearest to ``p`` a vertex of the mesh.

    Parameters
    ----------
    v : (n, 3) float ndarray
    f : (m, 3) int ndarray
    p : (3,) float ndarray
        A point within ``surface_tol`` (metres) of the surface.
    surface_tol, snap_tol : float
        Metres.  A foot within ``snap_tol`` of a corner or an edge is moved
        onto it.

    Returns
    -------
    v, f : ndarray
        The updated mesh (conforming if the input was).
    index : int
        Vertex index of the inserted point.
    snap : float
        Distance (metres) the foot was moved.

    Raises
    ------
    ValueError
        If ``p`` is farther than ``surface_tol`` from the surface.
    """
    k, foot, dist = _closest_face(v, f, p)
    if dist > surface_tol:
        raise ValueError(
            f"point {p} is {dist:.3g} m off the surface (tolerance {surface_tol:.3g})"
        )
    face = f[k]
    corner_d = np.linalg.norm(v[face] - foot, axis=1)
    if corner_d.min() <= snap_tol:
        j = int(np.argmin(corner_d))
        return v, f, int(face[j]), float(corner_d[j])
    edges = [(face[r], face[(r + 1) % 3]) for r in range(3)]
    feet = [_segment_foot(v[a], v[b], foot) for a, b in edges]
    edge_d = np.array([np.linalg.norm(x - foot) for x in feet])
    new = len(v)
    if edge_d.min() <= snap_tol:
        j = int(np.argmin(edge_d))
        a, b = edges[j]
        v = np.vstack([v, feet[j]])
        return v, _split_edge(f, int(a), int(b), new), new, float(edge_d[j])
    a, b, c = face
    v = np.vstack([v, foot])
    f = np.vstack([np.delete(f, k, axis=0), [[a, b, new], [b, c, new], [c, a, new]]])
    return v, f, new, 0.0


# --------------------------------------------------------------- subdivision
def _unique_edges(f: np.ndarray) -> np.ndarray:
    """(E, 2) sorted unique vertex pairs of the triangle edges of ``f``."""
    e = np.sort(np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0)


def _edge_lengths(v: np.ndarray, e: np.ndarray) -> np.ndarray:
    """(E,) lengths (metres) of the edges ``e`` (E, 2)."""
    return np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)


def _nested_rounds(v: np.ndarray, f: np.ndarray, max_edge: float) -> int:
    """Number of 1 -> 4 rounds after which every edge is <= ``max_edge``."""
    longest = float(_edge_lengths(v, _unique_edges(f)).max())
    rounds = 0
    while longest > max_edge:
        longest *= 0.5
        rounds += 1
    return rounds


def _vertex_estimate(v: np.ndarray, f: np.ndarray, max_edge: float, nested: bool) -> float:
    """Vertex count after subdivision: exact for ``nested``, a lower bound else.

    Adaptive: each edge of length L gets at least ``ceil(L / h) - 1`` new
    points inside it.  Nested: ``V' = V + E, E' = 2 E + 3 F, F' = 4 F``.
    """
    e = _unique_edges(f)
    if not nested:
        extra = np.ceil(_edge_lengths(v, e) / max_edge) - 1.0
        return float(len(v) + np.maximum(extra, 0.0).sum())
    nv, ne, nf = float(len(v)), float(len(e)), float(len(f))
    for _ in range(_nested_rounds(v, f, max_edge)):
        nv, ne, nf = nv + ne, 2 * ne + 3 * nf, 4 * nf
    return nv


def _subdivide(v: np.ndarray, f: np.ndarray, max_edge: float, nested: bool):
    """Subdivide until every edge is <= ``max_edge`` (metres).

    Vertex indices of the input are preserved (new vertices are appended).
    """
    if not nested:
        rounds = _nested_rounds(v, f, max_edge)
        return trimesh.remesh.subdivide_to_size(v, f, max_edge, max_iter=4 * rounds + 16)
    for _ in range(_nested_rounds(v, f, max_edge)):
        v, f = trimesh.remesh.subdivide(v, f)
    return v, f


def build_reference_mesh(
    vertices,
    faces,
    p1,
    p2,
    max_edge: float,
    *,
    nested: bool = False,
    surface_tol: float | None = None,
    max_vertices: int = DEFAULT_MAX_VERTICES,
) -> ReferenceMesh:
    """Insert the finger points as vertices and subdivide the mesh.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
        Vertex positions (metres).
    faces : (m, 3) array_like of int
        Triangles (a conforming mesh; duplicate positions are merged).
    p1, p2 : (3,) array_like of float
        Finger points on the surface (metres).
    max_edge : float
        Longest allowed edge after subdivision (metres), > 0.
    nested : bool
        Whole 1 -> 4 rounds (finer meshes refine coarser ones) instead of
        ``trimesh.remesh.subdivide_to_size``.
    surface_tol : float, optional
        Largest allowed distance (metres) of ``p1``, ``p2`` from the surface;
        default 1e-6 of the bounding-box diagonal.
    max_vertices : int
        Refuse (ValueError) a subdivision with more vertices than this.

    Returns
    -------
    ReferenceMesh

    Raises
    ------
    ValueError
        Malformed input, a point off the surface, a non-positive or
        non-finite ``max_edge``, or too many vertices.
    """
    v, f = _validate_mesh(vertices, faces)
    q1, q2 = _validate_point(p1, "p1"), _validate_point(p2, "p2")
    if not (np.isfinite(max_edge) and max_edge > 0):
        raise ValueError(f"max_edge must be a positive finite length, got {max_edge!r}")
    v, f = _merge_duplicates(v, f)
    if len(f) == 0:
        raise ValueError("mesh has no non-degenerate face")
    scale = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    if scale == 0.0:
        raise ValueError("mesh has zero extent")
    tol = DEFAULT_SURFACE_TOL * scale if surface_tol is None else float(surface_tol)
    snap_tol = SNAP_TOL * scale

    v, f, i1, s1 = _insert_point(v, f, q1, tol, snap_tol)
    v, f, i2, s2 = _insert_point(v, f, q2, tol, snap_tol)

    estimate = _vertex_estimate(v, f, max_edge, nested)
    if estimate > max_vertices:
        raise ValueError(
            f"max_edge={max_edge:.3g} needs >= {estimate:.0f} vertices "
            f"(max_vertices={max_vertices})"
        )
    v, f = _subdivide(v, f, max_edge, nested)
    # inputs were duplicate-free and midpoints are unique per edge, but merge
    # anyway (cheap) and follow the start vertices through the merge
    uniq, inverse = np.unique(v, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    f = inverse[f]
    if len(uniq) > max_vertices:
        raise ValueError(
            f"subdivision has {len(uniq)} vertices (max_vertices={max_vertices})"
        )
    return ReferenceMesh(uniq, f, (int(inverse[i1]), int(inverse[i2])), s1 + s2)


# ---------------------------------------------------------------- pair graph
def _pair_index(n: int) -> np.ndarray:
    """Offsets for unordered pair ids.

    The pair ``{i, j}`` (either order) is canonicalised to ``i <= j`` and gets
    id ``T[j] + i`` with ``T[j] = j (j + 1) / 2``, a bijection onto
    ``0 .. n (n + 1) / 2 - 1``.  Working on unordered pairs is sound: d is
    symmetric and the swap fixes the diagonal (see the module docstring).

    Returns
    -------
    (n,) int64 ndarray
        ``T``.
    """
    j = np.arange(n, dtype=np.int64)
    return j * (j + 1) // 2


def _pair_id_matrix(tri: np.ndarray) -> np.ndarray:
    """(n, n) int32 matrix of unordered pair ids, ``P[i, j] = P[j, i]``."""
    n = len(tri)
    j = np.arange(n, dtype=np.int32)
    lo, hi = np.minimum(j[:, None], j[None, :]), np.maximum(j[:, None], j[None, :])
    return tri.astype(np.int32)[hi] + lo


def _component(n: int, edges: np.ndarray, seed: int) -> np.ndarray:
    """Vertices in the same connected component of the mesh graph as ``seed``."""
    g = sp.coo_matrix(
        (np.ones(len(edges), dtype=np.int8), (edges[:, 0], edges[:, 1])), shape=(n, n)
    )
    _, lab = connected_components(g, directed=False)
    return np.flatnonzero(lab == lab[seed])


def _labels(n_nodes: int, e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
    """Connected-component label of every node of an undirected edge list."""
    g = sp.csr_matrix((np.ones(len(e1), dtype=np.int8), (e1, e2)), shape=(n_nodes, n_nodes))
    _, lab = connected_components(g, directed=False)
    return lab


def _build_pair_graph(x: np.ndarray, edges: np.ndarray):
    """Edge list of the unordered pair graph with integer weight ranks.

    Parameters
    ----------
    x : (n, 3) float ndarray
        Vertex positions (metres).
    edges : (E, 2) int ndarray
        Mesh edges.

    Returns
    -------
    e1, e2 : (E * n,) int32 ndarray
        Pair-node ids of the two ends of every G-edge: for mesh edge (a, b)
        and every vertex v, the finger-1 move ``{a, v} - {b, v}``.  In the
        unordered graph these are all G-edges, each once (the finger-2 moves
        are the same edges with the pair written the other way round).
    rank : (E * n,) int32 ndarray
        Rank of the edge weight ``max(d(a, v), d(b, v))`` among the distinct
        node weights.
    values : (k,) float ndarray
        Distinct node weights (metres), ``values[rank]`` is the weight.
    tri : (n,) int64 ndarray
        Pair-id offsets, see :func:`_pair_index`.
    """
    n = len(x)
    if n * (n + 1) // 2 >= np.iinfo(np.int32).max:
        raise ValueError(f"{n} vertices: pair ids would overflow int32")
    tri = _pair_index(n)
    dist = cdist(x, x)
    iu = np.triu_indices(n)
    values, inv = np.unique(dist[iu], return_inverse=True)
    rank_mat = np.empty((n, n), dtype=np.int32)
    rank_mat[iu] = inv.reshape(-1)
    rank_mat.T[iu] = inv.reshape(-1)
    del dist, inv, iu

    pair_id = _pair_id_matrix(tri)
    e1 = pair_id[edges[:, 0]].reshape(-1)
    e2 = pair_id[edges[:, 1]].reshape(-1)
    del pair_id
    rank = np.maximum(rank_mat[edges[:, 0]], rank_mat[edges[:, 1]]).reshape(-1)
    return e1, e2, rank, values, tri


def _compact(n_nodes, e1, e2, s, diag):
    """Renumber the nodes touched by an edge, ``s`` or ``diag`` to 0..k-1.

    Keeps the later, small rounds of :func:`_bottleneck` from paying O(n_nodes).
    """
    used = np.zeros(n_nodes, dtype=bool)
    used[e1] = True
    used[e2] = True
    used[s] = True
    used[diag] = True
    new = np.cumsum(used, dtype=np.int64) - 1
    return int(new[-1]) + 1, new[e1], new[e2], int(new[s]), new[diag]


def _bottleneck(
    n_nodes: int, e1: np.ndarray, e2: np.ndarray, rank: np.ndarray, s: int, diag: np.ndarray
) -> tuple[int, np.ndarray]:
    """Exact edge-weighted bottleneck from node ``s`` to the node set ``diag``.

    Median-split method (Camerini 1978): each round halves the edge list.

    Parameters
    ----------
    n_nodes : int
        Number of nodes.
    e1, e2 : (m,) int ndarray
        Undirected edges.
    rank : (m,) int ndarray
        Edge weights (integers).
    s : int
        Source node, not in ``diag``.
    diag : (k,) int ndarray
        Target nodes.

    Returns
    -------
    best : int
        Smallest weight c such that s reaches ``diag`` using edges <= c.
    reached : (k,) bool ndarray
        Which entries of ``diag`` s reaches at level ``best``.

    Raises
    ------
    ValueError
        If ``diag`` is unreachable from ``s``.
    """
    while True:
        if len(rank) == 0:
            raise ValueError("no escape reachable from the start")
        lo, hi = int(rank.min()), int(rank.max())
        if lo == hi:
            lab = _labels(n_nodes, e1, e2)
            reached = lab[diag] == lab[s]
            if not reached.any():
                raise ValueError("no escape reachable from the start")
            return hi, reached
        k = len(rank) // 2
        med = int(np.partition(rank, k)[k])
        if med == hi:
            med = hi - 1  # lo < hi, so both halves stay non-empty
        low = rank <= med
        lab = _labels(n_nodes, e1[low], e2[low])
        if np.any(lab[diag] == lab[s]):
            # the answer is <= med: the upper half is never needed
            e1, e2, rank = e1[low], e2[low], rank[low]
        else:
            # the answer is > med: contract the lower-half components
            high = ~low
            e1, e2, rank = lab[e1[high]], lab[e2[high]], rank[high]
            keep = e1 != e2
            e1, e2, rank = e1[keep], e2[keep], rank[keep]
            s, diag, n_nodes = int(lab[s]), lab[diag], int(lab.max()) + 1
        if 4 * len(rank) < n_nodes:
            n_nodes, e1, e2, s, diag = _compact(n_nodes, e1, e2, s, diag)


# ------------------------------------------------------------------- driver
def reference_sigma_max(
    vertices,
    faces,
    p1,
    p2,
    max_edge: float,
    *,
    nested: bool = False,
    surface_tol: float | None = None,
    max_vertices: int = DEFAULT_MAX_VERTICES,
) -> ReferenceResult:
    """Brute-force sigma_max of the start ``(p1, p2)`` in contact space.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
        Vertex positions of a conforming triangle mesh (metres).
    faces : (m, 3) array_like of int
        Triangles, indices into ``vertices``.
    p1, p2 : (3,) array_like of float
        Finger points on the surface (metres), within ``surface_tol``.
    max_edge : float
        Sampling size h (metres): every edge is subdivided to <= h.
    nested : bool
        Use whole rounds of midpoint subdivision; then ``sigma_max`` is
        non-increasing as ``max_edge`` decreases.  Default: adaptive
        ``trimesh.remesh.subdivide_to_size``.
    surface_tol : float, optional
        Allowed distance (metres) of the points from the surface; default
        1e-6 of the bounding-box diagonal.
    max_vertices : int
        Refuse larger subdivisions (memory ~ 3 n^2 pair edges).

    Returns
    -------
    ReferenceResult
        ``sigma_max`` (upper bound) and ``resolution`` such that the true
        value lies in ``[sigma_max - resolution, sigma_max]``.

    Raises
    ------
    ValueError
        Malformed mesh or points, a point off the surface, a bad
        ``max_edge``, too many vertices, or the fingers on different
        connected components of the surface (no escape in contact space).
    """
    mesh = build_reference_mesh(
        vertices, faces, p1, p2, max_edge,
        nested=nested, surface_tol=surface_tol, max_vertices=max_vertices,
    )
    x, u0, v0 = mesh.vertices, mesh.start[0], mesh.start[1]
    edges = _unique_edges(mesh.faces)
    h = float(_edge_lengths(x, edges).max())

    # restrict to the surface component of the fingers (renumbered 0..n-1)
    keep = _component(len(x), edges, u0)
    local = np.full(len(x), -1, dtype=np.int64)
    local[keep] = np.arange(len(keep))
    if local[v0] < 0:
        raise ValueError("p1 and p2 lie on different connected components of the surface")
    xs = x[keep]
    es = local[edges]
    es = es[es[:, 0] >= 0]
    n = len(xs)
    su, sv = int(local[u0]), int(local[v0])

    if su == sv:
        sigma_g, escape = 0.0, su
    else:
        e1, e2, rank, values, tri = _build_pair_graph(xs, es)
        verts = np.arange(n)
        diag = (tri[verts] + verts).astype(np.int64)
        s = int(tri[max(su, sv)] + min(su, sv))
        best, reached = _bottleneck(n * (n + 1) // 2, e1, e2, rank, s, diag)
        sigma_g = float(values[best])
        candidates = np.flatnonzero(reached)
        mid = 0.5 * (xs[su] + xs[sv])
        escape = int(candidates[np.argmin(np.linalg.norm(xs[candidates] - mid, axis=1))])

    snap = mesh.snap_distance
    return ReferenceResult(
        sigma_max=sigma_g + snap,
        resolution=2.0 * SHADOW_FACTOR * h + 2.0 * snap,
        edge_length=h,
        n_vertices=n,
        n_pairs=n * (n + 1) // 2,
        start=(u0, v0),
        escape_vertex=int(keep[escape]),
        escape_point=tuple(float(c) for c in xs[escape]),
        snap_distance=snap,
    )
