"""
Theorem 1 classification of a double contact, in free space and in contact space.

For a double contact q0 = (p1, p2) (Definition 14: the grasp line p1 p2) let
z_i be the unit vector from p_i towards the other finger. Near p_i the solid
B is a cone with apex p_i (Section VII, "geometric insight": no other
feature is near), so every region of Definitions 18-19 is a cone too, and
its topology is that of a set of *directions* on the unit sphere:

* M_i  (Definition 18): directions v with ``v . z_i > 0`` (the open
  hemisphere H_i: the medial region, Definitions 15-16, seen from p_i) that
  are not in the interior of B's tangent cone at p_i (free physical space,
  boundary included: a finger may touch B);
* M_i' (Section IX.B): the same restricted to the boundary of B, i.e. the
  surface directions at p_i (the *link*) that lie in H_i.

Theorem 1 maps (M1, M2) to a class: both empty -> immobilizing, one empty
and the other disconnected -> puncture, otherwise neither. The same rule on
(M1', M2') gives the class in contact space U. A contact-space immobilizing
grasp that is not one in free space is a *false immobilizing grasp*
(Section IX.C), which needs a tunnel curve (IX.E); a false puncture (IX.D)
needs nothing but is reported.

Method (exact, no sampling)
---------------------------
*The link loop* (:func:`local_link`). The surface directions at p_i form a
simple closed spherical polygon L, oriented so that the free side is on
its LEFT (left of a directed arc a -> b is the side of the pole a x b):

* vertex: the directions of the incident edges in face order; face
  (v, a, b), counter-clockwise from outside, contributes the arc a -> b,
  whose left pole (a - v) x (b - v) is the outward normal;
* edge point: two half great circles in the two face planes, from +e to -e
  through the in-face direction m_k perpendicular to e (vertices +e, m1,
  -e, m2, order chosen so that the left pole of +e -> m1 is face 1's normal);
* face point: the great circle of the face plane (four vertices).

Every arc is split at its midpoint (computed from the face normal, so it
is robust up to a straight angle) until it spans at most 90 degrees. Arcs
shorter than 180 degrees are what the argument below needs: the height
``h(v) = v . z`` along such an arc is a piece of a sinusoid with zeros 180
degrees apart, so it changes sign at most once, and an arc whose two ends
are not in H never enters H.

*Chords.* The vertices of L in H (``h > tau``) form cyclic runs; each run is
one arc of L inside H, entering and leaving it across the equator. These
k arcs are disjoint chords of the disk H, so M_i' has exactly k components
(k = 0: empty, unless L lies wholly inside H: then one component). The k
chords split H into k + 1 regions, solid and free alternating across each
chord. Sorting the 2k crossing points P_0 .. P_2k-1 by azimuth, the equator
arc (P_j, P_j+1) and the arc starting at the partner of P_j+1 bound the
same region (walk the region's boundary keeping it on the left: along the
equator, then along the chord from P_j+1 to its partner), so the regions
are the cycles of ``j -> partner(j + 1)``. A region is free exactly when
P_j+1 is an *entry* point: the walk then follows the loop's own direction,
and the free side is the loop's left. M_i counts the free regions; no
point-in-polygon test is needed. If L lies wholly inside H, both regions
are one free, one solid: M_i = M_i' = 1. If no vertex is in H, H is one
region and its side is read off at a highest vertex u* of L: the meridian
from u* up to z_i meets L nowhere else (heights along arcs below the
equator are largest at their ends), so H is free iff the upward tangent
at u* lies in L's left angular sector at u*.

Closed versus open free space does not change any count: a point of L
inside H bounds exactly one free region there (L is simple), so adding L to
the free regions joins nothing.

Degenerate cases (the common case for nodes of G)
---------------------------------------------------
All decided by one tolerance, ``tau = poly.tol.parallel`` (``|sin|`` of the
angle between a direction and the boundary plane E_i):

1. *On the equator.* A direction with ``|h| <= tau`` is ON E_i and therefore
   NOT in M_i or M_i' (the medial region is open, Definition 16). This is
   also the physically right answer at first order: with p_i = p_i0 + r v,
   ``d^2 = d0^2 - 2 d0 r h + r^2``, so a direction with h = 0 *raises* d (at
   second order) and belongs to no sublevel set below d0. Within tau, the
   sign of h is the rounding of the node's closed forms (EE, VE and VF feet
   are perpendicular by construction), and a region that exists only for
   ``h < tau`` has radius below ``2 d0 tau`` -- no finger can use it.
   Such vertices are *snapped*: moved onto the equator (``u - h z``,
   normalised), and everything below is exact for the snapped loop.
2. *Symbolic perturbation.* The open hemisphere is the union of the caps
   H_eps = {h > eps}, eps -> 0+; the components of the open set free ∩ H
   are exhausted by those of free ∩ H_eps for small eps, so counting for
   H_eps with an infinitesimal eps is exact. A snapped vertex is then just
   below the cap boundary.
3. *Edge contact of an EE or VE node* (+e and -e exactly on the equator).
   Snapped. Two chords may then meet the equator at the same point (+e or
   -e): the exit of one run and the entry of the next. Their order on the
   boundary of H_eps is that of ``kappa = (t . e_phi) / (t . z)``, t the
   arc's upward tangent there and e_phi the azimuthal direction (the cap at
   height eps is met ``eps kappa`` further along in azimuth); the sort key
   is (azimuth, kappa). Result: a convex ridge facing the other finger (its
   wedge contains z) has M = M' = 2, the two flanks (a saddle of d, the
   ridge case of Fig. 7); a concave valley has M = M' = 0 (Fig. 6).
4. *Face contact of a VF node* (the whole loop on the equator): every vertex
   snapped, no chord; H's side is the local side test at any vertex, i.e.
   the side of the face normal: M = M' = 0 when z points into the solid.
5. *Arcs lying on the equator* (a face parallel to the opposite face at a
   vertex contact, a flat vertex or flat edge in E_i): both ends snapped,
   the arc is in E_i, not in H (case 1); chords end at its ends.
6. *Loop vertex touching the equator from above* (an incident edge exactly
   perpendicular to the grasp line, both neighbours in H): snapped, so it
   splits the run into two (the direction itself raises d, case 1), and the
   two chords meeting there are ordered as in 3.
7. *Coplanar adjacent faces* (a straight angle at a loop vertex) and flat
   vertices (the loop is a great circle): nothing uses turning angles, so
   a straight angle is an ordinary vertex; the midpoint split keeps every
   arc below 90 degrees.
8. *Grasp line along an incident edge* (a loop vertex at the pole z): an
   ordinary vertex inside H; the grasp is not regular (9).
9. *Regular* (Definition 20: every short segment parallel to the grasp line
   from a surface point near p_i lies in B). Decided as: every face
   incident to the contact feature has ``z_i . n_f < -tau``. Sufficient: the
   star is then a graph over E_i with the material on the z_i side (its
   projected face angles are positive and the loop avoids +-z_i, so they
   wind exactly once), so each such segment starts into B. Necessary: a
   point inside a face f with ``z_i . n_f > 0`` starts its segment outside
   B, even when z_i itself is inside the vertex's cone (then the segment
   exits and re-enters: material above and below, Section IX.C). A face
   parallel to the grasp line within tau counts as not regular
   (conservative: regular is the guarantee that U and F agree, IX.B). For
   regular contacts M_i and M_i' have equal counts (the loop is a graph
   over the equator and the free part of H lies below it), which the tests
   check.
10. *Coincident fingers* (d = 0, an escape, Definition 7): no grasp line;
    :func:`classify` raises.
11. *Parallel opposing features* (flat faces or flat diagonal edges on
    parallel faces, an edge parallel to the opposite face). Theorem 1's
    case 2 (q0 is an isolated point) assumes they do not occur. With both
    M_i' empty, ``d^2 >= d0^2 + |r1 v1 - r2 v2|^2`` for surface directions
    v_i, with equality only for v1 = v2 = w in both E_i and r1 = r2: the
    node is isolated in U iff no direction w of E lies on both surfaces.
    This is reported as ``NodeClass.plateau``; the class itself is left as
    Theorem 1 gives it (no direction lowers d at first order), and the
    plateau is the search's business (DESIGN.md sections 4 and 6).

Results are invariant under rotation, translation and uniform scaling (every
test is on unit directions and a dimensionless tolerance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .critical_points import dot, evaluate_pairs
from .exceptions import CagePlannerError, DegenerateMeshError
from .polyhedron import EDGE, FACE, Polyhedron, VERTEX

__all__ = ['LinkLoop', 'NodeClass', 'Topology', 'classify', 'classify_node',
           'false_immobilizing_nodes', 'local_link', 'theorem1']

EMPTY, CONNECTED, DISCONNECTED = 'empty', 'connected', 'disconnected'
IMMOBILIZING, PUNCTURE, NEITHER = 'immobilizing', 'puncture', 'neither'

#: Arcs of the link are split until they span at most this angle (rad).
_MAX_ARC = 0.5 * np.pi


# ------------------------------------------------------------------ results
@dataclass(frozen=True)
class Topology:
    """
    Topology of one region M_i or M_i' (a cone, so a set of directions).

    Attributes
    ----------
    components : int
        Number of path components; 0 means empty.

    """

    components: int

    @property
    def kind(self) -> str:
        """``"empty"``, ``"connected"`` or ``"disconnected"`` (Theorem 1's three cases)."""
        if self.components == 0:
            return EMPTY
        return CONNECTED if self.components == 1 else DISCONNECTED


@dataclass(frozen=True)
class NodeClass:
    """
    Theorem 1 applied to a double contact, in free space and in contact space.

    Attributes
    ----------
    free : str
        Class from (M1, M2): ``"immobilizing"``, ``"puncture"`` or ``"neither"``.
    contact : str
        The same rule on (M1', M2') (Section IX.B).
    m1, m2 : Topology
        M_1, M_2 (Definition 18).
    m1_surface, m2_surface : Topology
        M_1', M_2'.
    regular : bool
        Definition 20 (material between the fingers), decided as in the
        module doc, item 9.
    plateau : bool
        Both fingers can translate together along a direction w
        perpendicular to the grasp line and stay on B (w is a surface
        direction in E_1 and in E_2): d is then constant along that motion.
        This needs parallel opposing features, which the paper excludes
        (module doc, item 11). An ``"immobilizing"`` class with ``plateau``
        is a non-strict minimum of d, not an isolated point of U.

    """

    free: str
    contact: str
    m1: Topology
    m2: Topology
    m1_surface: Topology
    m2_surface: Topology
    regular: bool
    plateau: bool = False

    @property
    def false_immobilizing(self) -> bool:
        """Isolated in U but not in F (Section IX.C): needs a tunnel curve."""
        return self.contact == IMMOBILIZING and self.free != IMMOBILIZING

    @property
    def false_puncture(self) -> bool:
        """Return True for a join in U that is no topology change in F (Section IX.D)."""
        return self.contact == PUNCTURE and self.free != PUNCTURE


@dataclass(frozen=True)
class LinkLoop:
    """
    The surface directions at a contact point: a spherical polygon.

    Attributes
    ----------
    point : (3,) float
        The contact point.
    kind : int
        Kind of the contact feature (``VERTEX``, ``EDGE`` or ``FACE``).
    directions : (n, 3) float
        Unit directions, the vertices of the loop in order; consecutive ones
        (cyclically) are joined by the shorter great-circle arc, each at
        most 90 degrees. The free side (outside B) is on the LEFT of every
        arc: the side of the pole ``directions[i] x directions[i + 1]``.
    faces : (n,) int
        Face index holding the arc from ``directions[i]`` to
        ``directions[i + 1]``.

    """

    point: np.ndarray
    kind: int
    directions: np.ndarray
    faces: np.ndarray


# --------------------------------------------------------------- public API
def theorem1(first: Topology, second: Topology) -> str:
    """Theorem 1: the class of a double contact from the topology of its two regions."""
    if first.components == 0 and second.components == 0:
        return IMMOBILIZING
    if (first.components == 0 and second.components > 1) or \
            (second.components == 0 and first.components > 1):
        return PUNCTURE
    return NEITHER


def classify(poly: Polyhedron, x: int, y: int, p1, p2) -> NodeClass:
    """
    Classify the double contact (p1 on feature x, p2 on feature y).

    Parameters
    ----------
    poly : Polyhedron
        The object.
    x, y : int
        Global feature ids of finger 1's and finger 2's contact (any order
        of kinds; finger 1 is on x).
    p1, p2 : (3,) float
        The contact points, on their features (within ``tol.surface``).

    Returns
    -------
    NodeClass

    Raises
    ------
    CagePlannerError
        If a point is malformed or off its feature, or the fingers coincide
        (an escape has no grasp line).

    """
    p1 = _as_point(p1, 'p1')
    p2 = _as_point(p2, 'p2')
    grasp = p2 - p1
    d = float(np.linalg.norm(grasp))
    if not d > poly.tol.zero * poly.scale:
        raise CagePlannerError('the fingers coincide (an escape, Definition 7): no grasp line')
    z1 = grasp / d                       # from p1 towards p2 (Definition 14)
    tau = poly.tol.parallel
    loop1 = local_link(poly, x, p1)
    loop2 = local_link(poly, y, p2)
    # M_i (Definition 18) and M_i' (Section IX.B), each on its side's hemisphere
    try:
        m1, s1 = _hemisphere_counts(loop1.directions, z1, tau)
        m2, s2 = _hemisphere_counts(loop2.directions, -z1, tau)
    except DegenerateMeshError as exc:
        raise DegenerateMeshError(
            f'{exc}, at the grasp of finger 1 on {poly.feature_label(x)} {p1.tolist()} and '
            f'finger 2 on {poly.feature_label(y)} {p2.tolist()}: the mesh is numerically '
            'degenerate there (a sliver face or an edge near the merge tolerance); '
            'remesh it') from exc
    regular = _is_regular(poly, x, z1, tau) and _is_regular(poly, y, -z1, tau)  # Def. 20
    # Theorem 1's case 2 (isolated point) assumes no parallel features (item 11)
    plateau = _common_translation(loop1.directions, loop2.directions, z1, tau)
    m1, m2, s1, s2 = Topology(m1), Topology(m2), Topology(s1), Topology(s2)
    # Theorem 1 in F, and the same test restricted to U (Section IX.B)
    return NodeClass(free=theorem1(m1, m2), contact=theorem1(s1, s2), m1=m1, m2=m2,
                     m1_surface=s1, m2_surface=s2, regular=regular, plateau=plateau)


def classify_node(graph, key: int) -> NodeClass:
    """
    Classify node ``key`` of a :class:`~cage_planner.core.caging_graph.CagingGraph`.

    Finger 1 is on the node's first (lower-id) feature.
    """
    record = graph.record(key)
    return classify(graph.poly, record.x, record.y, record.p1, record.p2)


def false_immobilizing_nodes(graph, keys) -> np.ndarray:
    """
    Return ``classify_node(graph, k).false_immobilizing`` of nodes ``keys`` (k,): (k,) bool.

    Section IX.C's question, for many nodes in one vectorised batch (an
    enumeration asks it of thousands of minima). A false immobilizing grasp
    has both M_i' empty, i.e. no loop vertex inside H_i: then M_i is one
    component or none, as the side test at a highest vertex says
    (:func:`_above_is_free`), and the grasp is false when some M_i is not
    empty. Every value is the same IEEE operation on the same operands as
    :func:`classify`'s (the same closed forms, ``u @ z`` per loop as
    :func:`_snapped` calls it, elementwise arithmetic and row dots summed
    as the 1-D dot sums), so every answer is the same bit for bit. A node
    the batch does not decide goes through :func:`classify_node` itself,
    for its answer or its error: not a node of G, coincident fingers, a
    point off its feature, a polygon face's point, or a loop vertex in some
    H_i (not false, unless the chord diagram raises).
    """
    poly = graph.poly
    keys = np.asarray(keys, dtype=np.int64).reshape(-1)
    x, y = np.divmod(keys, graph.n_features)
    batch = evaluate_pairs(poly, x, y)
    grasp = batch.p2 - batch.p1
    d = np.sqrt(dot(grasp, grasp))     # np.linalg.norm of each row (1-D: sqrt(x.dot(x)))
    with np.errstate(invalid='ignore', divide='ignore'):
        z1 = grasp / d[:, None]        # from p1 towards p2 (Definition 14)
        decided = batch.valid & (d > poly.tol.zero * poly.scale)
        decided &= _on_features(poly, x, batch.p1) & _on_features(poly, y, batch.p2)
    loops = _batch_loops(poly, x, y, z1, decided)
    decided &= ~loops.any_inside & loops.finite
    free = _above_is_free_rows(loops)
    out = decided & (free[0::2] | free[1::2])    # Theorem 1: some M_i is not empty
    for k in np.flatnonzero(~decided).tolist():
        out[k] = classify_node(graph, int(keys[k])).false_immobilizing
    return out


@dataclass(frozen=True)
class _LoopRows:
    """
    The two link loops of each of k nodes, as 2k loops in rows (finger 1's loop first).

    Attributes
    ----------
    pos : (r, 3) float
        Loop vertices, snapped onto the equator where ``|h| <= tau``
        (:func:`_snapped`).
    height : (r,) float
        ``h = u . z``, with snapped vertices at 0.0 (:func:`_above_is_free`'s ``h``).
    z : (2k, 3) float
        The unit vector towards the other finger, per loop.
    starts, sizes : (2k,) int
        Each loop's first row and its number of vertices.
    any_inside : (k,) bool
        Some vertex of a loop of the node is in H (``h > tau``).
    finite : (k,) bool
        Every height of the node's loops is finite.

    """

    pos: np.ndarray
    height: np.ndarray
    z: np.ndarray
    starts: np.ndarray
    sizes: np.ndarray
    any_inside: np.ndarray
    finite: np.ndarray


def _batch_loops(poly: Polyhedron, x: np.ndarray, y: np.ndarray, z1: np.ndarray,
                 use: np.ndarray) -> _LoopRows:
    """
    Return the :class:`_LoopRows` of nodes on features ``x``, ``y`` (k,), unit ``z1`` (k, 3).

    Nodes not in ``use`` (k,) bool get stand-in loops (vertex 0's, z = +-e_x).
    """
    k = len(x)
    z = np.empty((2 * k, 3))
    z[0::2] = np.where(use[:, None], z1, [1.0, 0.0, 0.0])
    z[1::2] = -z[0::2]
    fids = np.empty(2 * k, dtype=np.int64)
    fids[0::2] = np.where(use, x, 0)
    fids[1::2] = np.where(use, y, 0)
    links = [_link(poly, f)[0] for f in fids.tolist()]
    # per loop, the very call _snapped makes (a BLAS gemv: not a row dot's bits)
    heights = [u @ w for u, w in zip(links, z)]
    sizes = np.array([len(u) for u in links], dtype=np.int64)
    u = np.concatenate(links) if links else np.zeros((0, 3))
    h = np.concatenate(heights) if heights else np.zeros(0)
    z_rows = np.repeat(z, sizes, axis=0)
    tau = poly.tol.parallel
    snapped = np.abs(h) <= tau
    pos = u.copy()
    flat = u[snapped] - h[snapped, None] * z_rows[snapped]
    pos[snapped] = flat / np.linalg.norm(flat, axis=1, keepdims=True)
    starts = np.cumsum(sizes) - sizes
    owner = np.repeat(np.arange(k), sizes[0::2] + sizes[1::2])
    any_inside = np.bincount(owner, weights=h > tau, minlength=k) > 0
    finite = np.bincount(owner, weights=~np.isfinite(h), minlength=k) == 0
    return _LoopRows(pos, np.where(snapped, 0.0, h), z, starts, sizes, any_inside, finite)


def _above_is_free_rows(loops: _LoopRows) -> np.ndarray:
    """
    Return :func:`_above_is_free` of every loop of ``loops``: (2k,) bool.

    The same steps on rows: a highest vertex (the first, as ``np.argmax``),
    its neighbours, the tangents and the two turning angles.
    """
    h, pos, starts, sizes = loops.height, loops.pos, loops.starts, loops.sizes
    if not len(starts):
        return np.zeros(0, dtype=bool)
    rows = np.arange(len(h))
    with np.errstate(invalid='ignore'):
        top = np.maximum.reduceat(np.where(np.isfinite(h), h, -np.inf), starts)
        is_top = h == np.repeat(top, sizes)
    i = np.minimum.reduceat(np.where(is_top, rows, len(h)), starts)
    i = np.minimum(i, len(h) - 1)      # a loop with no finite height: not decided here
    local = i - starts
    u = pos[i]
    after, before = pos[starts + (local + 1) % sizes], pos[starts + (local - 1) % sizes]
    t_out = after - dot(after, u)[:, None] * u
    t_back = before - dot(before, u)[:, None] * u
    upward = loops.z - dot(loops.z, u)[:, None] * u
    with np.errstate(invalid='ignore'):
        up = _turns(u, t_out, upward)
        return (0.0 < up) & (up < _turns(u, t_out, t_back))


def _turns(u: np.ndarray, t_out: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Return the angles (rad, [0, 2 pi)) from ``t_out`` to ``v`` about ``u``, rows (m, 3) each."""
    return np.arctan2(dot(u, _cross(t_out, v)), dot(t_out, v)) % (2.0 * np.pi)


def _on_features(poly: Polyhedron, fids: np.ndarray, points: np.ndarray) -> np.ndarray:
    """
    Return :func:`_check_on_feature`'s test of each point (k, 3) on its feature (k,): (k,) bool.

    False also for a polygon face's point (its own test decides) and where
    a point is not finite.
    """
    kind = poly.feature_kind(fids)
    index = fids - np.array([0, poly.n_vertices, poly.n_vertices + poly.n_edges])[kind]
    gap = np.full(len(fids), np.inf)
    with np.errstate(invalid='ignore', divide='ignore'):
        for feature_kind, gaps in ((VERTEX, _vertex_gaps), (EDGE, _edge_gaps),
                                   (FACE, _triangle_gaps)):
            rows = np.flatnonzero(kind == feature_kind)
            if len(rows) and (feature_kind != FACE or poly.is_triangulated):
                gap[rows] = gaps(poly, index[rows], points[rows])
        return gap <= poly.tol.surface * poly.scale


def _vertex_gaps(poly: Polyhedron, v: np.ndarray, points: np.ndarray) -> np.ndarray:
    """:func:`_feature_gap` of points (m, 3) at vertices ``v`` (m,)."""
    offset = points - poly.vertices[v]
    return np.sqrt(dot(offset, offset))


def _edge_gaps(poly: Polyhedron, e: np.ndarray, points: np.ndarray) -> np.ndarray:
    """:func:`_feature_gap` of points (m, 3) on edges ``e`` (m,)."""
    a, b = poly.vertices[poly.edges[e, 0]], poly.vertices[poly.edges[e, 1]]
    t = np.clip(dot(points - a, b - a) / dot(b - a, b - a), 0.0, 1.0)
    offset = points - (a + t[:, None] * (b - a))
    return np.sqrt(dot(offset, offset))


def _triangle_gaps(poly: Polyhedron, f: np.ndarray, points: np.ndarray) -> np.ndarray:
    """:func:`_feature_gap` of points (m, 3) on triangle faces ``f`` (m,)."""
    tri = poly.vertices[poly.faces[f]]
    normal = poly.face_normals[f]
    gap = np.abs(dot(points - tri[:, 0], normal))
    for i in range(3):
        edge = tri[:, (i + 1) % 3] - tri[:, i]
        side = dot(points - tri[:, i], _cross(edge, normal)) / np.sqrt(dot(edge, edge))
        gap = np.where(side > gap, side, gap)     # Python's max(gap, side)
    return gap


def local_link(poly: Polyhedron, fid: int, point) -> LinkLoop:
    """
    Return the link loop of the surface at ``point`` on feature ``fid``.

    Parameters
    ----------
    poly : Polyhedron
        The object.
    fid : int
        Global feature id (vertex, edge or face).
    point : (3,) float
        A point of the feature (the vertex itself, or interior to the edge
        or face; within ``tol.surface`` of it).

    Returns
    -------
    LinkLoop
        Free side on the left (module doc).

    """
    point = _as_point(point, 'point')
    fid = int(fid)
    if not 0 <= fid < poly.n_features:
        raise CagePlannerError(f'feature id {fid} is outside 0..{poly.n_features - 1}')
    kind = int(poly.feature_kind(fid))
    _check_on_feature(poly, kind, poly.local_index(fid), point)
    return LinkLoop(point, kind, *_link(poly, fid))


def _link(poly: Polyhedron, fid: int) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the link loop of feature ``fid``: ``directions (n, 3)``, ``faces (n,)``, read-only.

    The loop depends on the feature only: built once per polyhedron and
    feature (an enumeration classifies thousands of minima, many sharing a
    feature).
    """
    links = poly.derived('_link_loops', _no_links)
    loop = links.get(fid)
    if loop is None:
        kind, index = poly.kind_of(fid), poly.local_index(fid)
        if kind == VERTEX:
            directions, faces = _vertex_link(poly, index)
        elif kind == EDGE:
            directions, faces = _edge_link(poly, index)
        else:
            directions, faces = _face_link(poly, index)
        directions.setflags(write=False)
        faces.setflags(write=False)
        loop = links[fid] = (directions, faces)
    return loop


def _no_links(poly: Polyhedron) -> dict:
    """Return an empty per-polyhedron table of link loops (:func:`local_link` fills it)."""
    return {}


# ------------------------------------------------------------- link loops
def _vertex_link(poly: Polyhedron, v: int) -> tuple[np.ndarray, np.ndarray]:
    """Loop of incident edge directions, faces chained around the vertex."""
    incident = poly.incident_faces(v)
    after, before = _neighbour_corners(poly, incident, v)   # face (v, a, ..., b): arc a -> b
    by_start = {int(a): i for i, a in enumerate(after)}
    order = [0]
    for _ in range(len(incident) - 1):
        order.append(by_start[int(before[order[-1]])])
    order = np.asarray(order)
    origin = poly.vertices[v]
    start = poly.vertices[after[order]] - origin
    end = poly.vertices[before[order]] - origin
    start /= np.linalg.norm(start, axis=1, keepdims=True)
    end /= np.linalg.norm(end, axis=1, keepdims=True)
    face = incident[order]
    return _split_arcs(start, end, poly.face_normals[face], face)


def _neighbour_corners(poly: Polyhedron, faces: np.ndarray, v: int):
    """Return the corners after and before vertex ``v`` in each of ``faces`` (CCW)."""
    if poly.is_triangulated:
        tri = poly.faces[faces]
        corner = np.argmax(tri == v, axis=1)
        rows = np.arange(len(faces))
        return tri[rows, (corner + 1) % 3], tri[rows, (corner + 2) % 3]
    after, before = [], []
    for f in faces.tolist():
        corners = poly.corners_of(f)
        k = int(np.flatnonzero(corners == v)[0])
        after.append(corners[(k + 1) % len(corners)])
        before.append(corners[k - 1])
    return np.array(after, dtype=np.int64), np.array(before, dtype=np.int64)


def _edge_link(poly: Polyhedron, e: int) -> tuple[np.ndarray, np.ndarray]:
    """+e, m1, -e, m2: two half great circles through the face planes."""
    a, b = poly.edges[e]
    along = poly.vertices[b] - poly.vertices[a]
    along /= np.linalg.norm(along)
    f1, f2 = (int(f) for f in poly.edge_faces[e])
    m = []
    for f in (f1, f2):
        third = next(int(w) for w in poly.corners_of(f) if w != a and w != b)
        offset = poly.vertices[third] - poly.vertices[a]
        offset -= (offset @ along) * along
        m.append(offset / np.linalg.norm(offset))
    if _cross(along, m[0]) @ poly.face_normals[f1] < 0.0:
        f1, f2 = f2, f1
        m.reverse()
    directions = np.array([along, m[0], -along, m[1]])
    return directions, np.array([f1, f1, f2, f2])


def _face_link(poly: Polyhedron, f: int) -> tuple[np.ndarray, np.ndarray]:
    """Return the great circle of the face plane, counter-clockwise about the normal."""
    normal = poly.face_normals[f]
    tri = poly.vertices[poly.corners_of(f)]
    t1 = tri[1] - tri[0]
    t1 -= (t1 @ normal) * normal
    t1 /= np.linalg.norm(t1)
    t2 = _cross(normal, t1)
    return np.array([t1, t2, -t1, -t2]), np.full(4, f)


def _split_arcs(start: np.ndarray, end: np.ndarray, normals: np.ndarray,
                face: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Loop vertices from per-face arcs ``start[i] -> end[i]`` (end[i] = start[i+1]).

    An arc wider than ``_MAX_ARC`` is cut into equal pieces; the rotation
    uses the face normal (the arc turns counter-clockwise about it), so the
    cut points are well defined up to a straight angle.

    Parameters
    ----------
    start, end : (k, 3) float
        Unit directions of each face's two edges at the vertex.
    normals : (k, 3) float
        Outward unit face normals.
    face : (k,) int
        Index of each arc's face.

    Returns
    -------
    directions : (n, 3) float
    faces : (n,) int

    """
    in_plane = _cross(normals, start)
    in_plane /= np.linalg.norm(in_plane, axis=1, keepdims=True)
    angle = np.arctan2(np.einsum('ij,ij->i', _cross(start, end), normals),
                       np.einsum('ij,ij->i', start, end))
    pieces = np.maximum(1, np.ceil(angle / _MAX_ARC - 1e-12).astype(np.int64))
    owner = np.repeat(np.arange(len(start)), pieces)
    step = np.arange(len(owner)) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    turn = (angle[owner] * step / pieces[owner])[:, None]
    directions = np.cos(turn) * start[owner] + np.sin(turn) * in_plane[owner]
    first = step == 0
    directions[first] = start[owner[first]]          # exact edge directions
    return directions, face[owner]


# ------------------------------------------------------------- topology
def _hemisphere_counts(u: np.ndarray, z: np.ndarray, tau: float) -> tuple[int, int]:
    """
    Components of M (free directions in H) and M' (loop in H), H = {v . z > 0}.

    Parameters
    ----------
    u : (n, 3) float
        Link loop vertices, free side on the left, arcs <= 90 degrees.
    z : (3,) float
        Unit vector towards the other finger.
    tau : float
        Heights ``|u . z| <= tau`` are on the equator (module doc, item 1).

    Returns
    -------
    m, m_surface : int

    """
    n = len(u)
    h, snapped, pos = _snapped(u, z, tau)
    inside = h > tau
    if not inside.any():
        return (1 if _above_is_free(pos, np.where(snapped, 0.0, h), z) else 0), 0
    if inside.all():
        return 1, 1                      # loop inside H: one free, one solid region

    # chords (the runs of vertices inside H), Section VII's M_i seen on S^2
    following = np.roll(inside, -1)
    entry = np.flatnonzero(~inside & following)       # arc i -> i+1 enters H
    leave = np.flatnonzero(inside & ~following)       # arc i -> i+1 leaves H
    k = len(entry)
    if leave[0] < entry[0]:                           # the last run wraps around
        leave = np.roll(leave, -1)
    low = np.concatenate([entry, (leave + 1) % n])    # end outside H
    high = np.concatenate([(entry + 1) % n, leave])   # end inside H
    # crossing with E_i: the low end itself if snapped, else where h = 0
    cross = np.where(snapped[low, None], pos[low],
                     h[high, None] * u[low] - h[low, None] * u[high])
    cross /= np.linalg.norm(cross, axis=1, keepdims=True)
    up = u[high] - np.einsum('ij,ij->i', u[high], cross)[:, None] * cross
    ex = _perpendicular(z)
    ey = _cross(z, ex)
    phi = np.arctan2(cross @ ey, cross @ ex)
    azimuthal = _cross(z, cross)
    kappa = np.einsum('ij,ij->i', up, azimuthal) / (up @ z)   # item 3 tie-break
    rank = np.empty(2 * k, dtype=np.int64)
    rank[np.lexsort((kappa, phi))] = np.arange(2 * k)
    partner = np.empty(2 * k, dtype=np.int64)                # by rank
    partner[rank[:k]] = rank[k:]
    partner[rank[k:]] = rank[:k]
    is_entry = np.zeros(2 * k, dtype=bool)
    is_entry[rank[:k]] = True
    # regions = cycles of j -> partner(j + 1) over the equator arcs (P_j, P_j+1)
    step = partner[(np.arange(2 * k) + 1) % (2 * k)]
    free_flag = is_entry[(np.arange(2 * k) + 1) % (2 * k)]
    seen = np.zeros(2 * k, dtype=bool)
    regions = free = 0
    for first in range(2 * k):
        if seen[first]:
            continue
        regions += 1
        flag = bool(free_flag[first])
        free += flag
        j = first
        while not seen[j]:
            if free_flag[j] != flag:
                raise DegenerateMeshError('inconsistent chord diagram: the link loop is '
                                          'not simple within tolerance')
            seen[j] = True
            j = step[j]
    if regions != k + 1:
        raise DegenerateMeshError(f'{k} chords gave {regions} regions, not {k + 1}: the '
                                  'link loop is not simple within tolerance')
    return free, k


def _snapped(u: np.ndarray, z: np.ndarray, tau: float):
    """
    Heights, the snapped mask and the snapped loop (module doc, item 1).

    Returns
    -------
    h : (n,) float
        ``u . z``.
    snapped : (n,) bool
        ``|h| <= tau``: on the equator.
    pos : (n, 3) float
        ``u``, with snapped vertices moved onto the equator.

    """
    h = u @ z
    snapped = np.abs(h) <= tau
    pos = u.copy()
    flat = u[snapped] - h[snapped, None] * z
    pos[snapped] = flat / np.linalg.norm(flat, axis=1, keepdims=True)
    return h, snapped, pos


def _equator_part(u: np.ndarray, z: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the loop's directions lying in E_i, as arcs of the equator.

    Returns
    -------
    centre : (m, 3) float
        Mid-direction of each piece (snapped vertices and arcs between two).
    half_width : (m,) float
        Half its angular length (0 for a single direction), rad.

    """
    _, snapped, pos = _snapped(u, z, tau)
    both = snapped & np.roll(snapped, -1)
    a, b = pos[both], np.roll(pos, -1, axis=0)[both]
    mid = a + b
    mid /= np.linalg.norm(mid, axis=1, keepdims=True)
    half = 0.5 * np.arctan2(np.linalg.norm(_cross(a, b), axis=1), np.einsum('ij,ij->i', a, b))
    return (np.concatenate([pos[snapped], mid]),
            np.concatenate([np.zeros(int(snapped.sum())), half]))


def _common_translation(loop1: np.ndarray, loop2: np.ndarray, z: np.ndarray, tau: float) -> bool:
    """
    Return True if a direction w in E is a surface direction at both contacts.

    E is the plane perpendicular to z.
    """
    c1, w1 = _equator_part(loop1, z, tau)
    c2, w2 = _equator_part(loop2, -z, tau)
    if not len(c1) or not len(c2):
        return False
    gap = np.arctan2(np.linalg.norm(_cross(c1[:, None], c2[None]), axis=2), c1 @ c2.T)
    return bool(np.any(gap <= w1[:, None] + w2[None, :] + tau))


def _above_is_free(pos: np.ndarray, h: np.ndarray, z: np.ndarray) -> bool:
    """
    Side of H when the (snapped) loop lies in the closed lower hemisphere.

    At a highest vertex u*, H is on the side the upward tangent points to;
    the loop's left angular sector at u* runs counter-clockwise (about u*)
    from the outgoing tangent to the incoming one (module doc, Method).
    """
    n = len(pos)
    i = int(np.argmax(h))
    u = pos[i]
    t_out = pos[(i + 1) % n] - (pos[(i + 1) % n] @ u) * u
    t_back = pos[i - 1] - (pos[i - 1] @ u) * u
    upward = z - (z @ u) * u

    def turn(v):
        angle = np.arctan2(u @ _cross(t_out, v), t_out @ v)
        return angle % (2.0 * np.pi)

    return 0.0 < turn(upward) < turn(t_back)


def _is_regular(poly: Polyhedron, fid: int, z: np.ndarray, tau: float) -> bool:
    """Definition 20 at one contact: every incident face faces away from z (item 9)."""
    normals = poly.face_normals[poly.incident_faces(fid)]
    return bool(np.all(normals @ z < -tau))


# ----------------------------------------------------------------- helpers
def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (broadcasting); np.cross is slow on tiny arrays."""
    a = np.asarray(a)
    b = np.asarray(b)
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _perpendicular(z: np.ndarray) -> np.ndarray:
    """Return a unit vector perpendicular to the unit vector z."""
    axis = np.zeros(3)
    axis[int(np.argmin(np.abs(z)))] = 1.0
    out = _cross(z, axis)
    return out / np.linalg.norm(out)


def _as_point(point, name: str) -> np.ndarray:
    try:
        out = np.array(point, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise CagePlannerError(f'{name} is not numeric: {exc}') from exc
    if out.shape != (3,) or not np.all(np.isfinite(out)):
        raise CagePlannerError(f'{name} must be 3 finite numbers, got {point!r}')
    return out


def _check_on_feature(poly: Polyhedron, kind: int, index: int, point: np.ndarray) -> None:
    """Raise unless ``point`` lies on the feature (within ``tol.surface``)."""
    limit = poly.tol.surface * poly.scale
    gap = _feature_gap(poly, kind, index, point)
    if not gap <= limit:
        kind_name = ('vertex', 'edge', 'face')[kind]
        raise CagePlannerError(f'point {point.tolist()} is {gap:.3g} from {kind_name} {index}, '
                               f'more than tol.surface * scale = {limit:.3g}')


def _feature_gap(poly: Polyhedron, kind: int, index: int, point: np.ndarray) -> float:
    """Return the distance (metres) of ``point`` (3,) from a feature (the check's)."""
    if kind == VERTEX:
        gap = np.linalg.norm(point - poly.vertices[index])
    elif kind == EDGE:
        a, b = poly.vertices[poly.edges[index]]
        t = np.clip((point - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        gap = np.linalg.norm(point - (a + t * (b - a)))
    else:
        tri = poly.vertices[poly.corners_of(index)]
        normal = poly.face_normals[index]
        gap = abs((point - tri[0]) @ normal)
        for i in range(len(tri)):       # outside an edge's line, within the plane
            edge = tri[(i + 1) % len(tri)] - tri[i]
            gap = max(gap, (point - tri[i]) @ _cross(edge, normal) / np.linalg.norm(edge))
    return gap
