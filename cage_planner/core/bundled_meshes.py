"""Bundled test objects: deterministic, clean triangle meshes with known cages.

Every generator here returns a closed, 2-manifold, outward-wound
(positive volume) :class:`trimesh.Trimesh` in metres, without degenerate,
duplicate or unreferenced faces/vertices. Each object comes with a demo grasp
(two points exactly on its surface) and notes deriving, by hand where possible,
what a correct planner must report for it.

Only numpy and trimesh are used; the one random construction
(``convex_generic``) is seeded.

Registry::

    from cage_planner.core.bundled_meshes import load, names, BUNDLED
    mesh = load("crossed_grooves")          # cached build, returns a copy
    p1, p2 = BUNDLED["crossed_grooves"].demo_grasp

The dimpled bodies of revolution (``dimpled_dumbbell`` here, the benchmark
families in ``bench/mesh_families.py``) share one parametric construction,
:func:`build_dimpled_revolution`, usable at any resolution.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import trimesh

__all__ = [
    "BUNDLED", "BundledMesh", "CrossedGrooves", "Dimple", "DimpledRevolution",
    "PocketBlock", "RevolutionProfile", "build_dimpled_revolution", "default_name",
    "load", "names", "CROSSED_GROOVES", "POCKET_BLOCK", "DIMPLED_DUMBBELL",
]

Point = tuple[float, float, float]
Grasp = tuple[Point, Point]


# ---------------------------------------------------------------------------
# Small mesh-assembly helpers
# ---------------------------------------------------------------------------

class _MeshBuilder:
    """Indexed triangle soup with exact-coordinate vertex sharing.

    Polygons are added as loops of 3D points; a vertex is shared whenever two
    polygons use bit-identical coordinates (every generator here computes
    shared corners from the same expressions), so no welding tolerance is
    needed and no duplicate vertices can arise.
    """

    def __init__(self) -> None:
        self._index: dict[Point, int] = {}
        self._vertices: list[Point] = []
        self._faces: list[tuple[int, int, int]] = []

    def vertex(self, p: Sequence[float]) -> int:
        """Index of point ``p`` (shape (3,), metres), adding it if new."""
        key = (float(p[0]), float(p[1]), float(p[2]))
        if key not in self._index:
            self._index[key] = len(self._vertices)
            self._vertices.append(key)
        return self._index[key]

    def fan(self, loop: Sequence[Sequence[float]], outward: Sequence[float],
            apex: int = 0) -> None:
        """Triangulate a planar polygon as a fan from one of its corners.

        Parameters
        ----------
        loop : sequence of (3,) points, metres
            Polygon corners in boundary order (either sense).
        outward : (3,) array_like
            Any vector with a positive component along the outward normal;
            triangles are flipped to agree with it.
        apex : int
            Index in ``loop`` of the fan centre. The polygon must be
            star-shaped with respect to it (true for every polygon used here:
            rectangles, and notched rectangles fanned from the notch tip).
        """
        pts = [np.asarray(p, dtype=float) for p in loop]
        order = [(apex + k) % len(pts) for k in range(len(pts))]
        outward = np.asarray(outward, dtype=float)
        centre = pts[order[0]]
        for a, b in zip(order[1:-1], order[2:]):
            normal = np.cross(pts[a] - centre, pts[b] - centre)
            tri = (order[0], a, b) if normal @ outward > 0.0 else (order[0], b, a)
            self._faces.append(tuple(self.vertex(pts[i]) for i in tri))

    def mesh(self) -> trimesh.Trimesh:
        """The assembled mesh, validated by :func:`_validated`."""
        return _validated(np.array(self._vertices), np.array(self._faces, dtype=np.int64))


def _validated(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    """Wrap arrays in a Trimesh without processing and check it is clean.

    Parameters
    ----------
    vertices : (n, 3) float array, metres
    faces : (m, 3) int array, outward (counter-clockwise seen from outside)

    Returns
    -------
    trimesh.Trimesh
        ``process=False``: the arrays are kept exactly as generated.

    Raises
    ------
    RuntimeError
        If a generator bug produced an open, inconsistently wound, inside-out,
        degenerate or duplicated mesh (never expected for the fixed inputs).
    """
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    # Relative area floor: far below any triangle a generator here produces.
    min_area = 1e-9 * float(np.sum(mesh.extents ** 2))
    problems = []
    if not mesh.is_watertight:
        problems.append("not watertight")
    if not mesh.is_winding_consistent:
        problems.append("inconsistent winding")
    if not mesh.volume > 0.0:
        problems.append(f"non-positive volume {mesh.volume}")
    if np.any(mesh.area_faces < min_area):
        problems.append("degenerate face")
    if len(np.unique(np.sort(faces, axis=1), axis=0)) != len(faces):
        problems.append("duplicate face")
    if len(np.unique(faces)) != len(vertices):
        problems.append("unreferenced vertex")
    if problems:
        raise RuntimeError("bundled mesh generator produced a bad mesh: " + ", ".join(problems))
    return mesh


def _barycentric_point(mesh: trimesh.Trimesh, face: int,
                       weights: Sequence[float]) -> Point:
    """Point of ``face`` with barycentric ``weights`` (sum 1), as floats (m)."""
    corners = mesh.vertices[mesh.faces[face]]
    p = np.asarray(weights, dtype=float) @ corners
    return (float(p[0]), float(p[1]), float(p[2]))


# ---------------------------------------------------------------------------
# crossed_grooves
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class CrossedGrooves:
    """A block with a V-groove along x on top and one along y underneath.

    The block is ``[-a, a] x [-a, a] x [-c, c]``. The top groove has its
    valley on the line ``y = 0, z = c - top_depth`` and its rims at
    ``y = +-top_half_width, z = c``; the bottom groove has its valley on
    ``x = 0, z = -c + bottom_depth`` and rims at ``x = +-bottom_half_width``.

    Derivation of sigma_0 (exact): the valley lines are
    ``L1(s) = (s, 0, c - h1)`` and ``L2(t) = (0, t, -c + h2)``, directions
    e_x and e_y (perpendicular, skew). Their common normal is e_z; the closest
    points are ``(0, 0, c - h1)`` and ``(0, 0, -c + h2)`` (both interiors of
    their valley edges, which run the full block length), so
    ``sigma_0 = 2 c - h1 - h2``. The groove walls rise away from the other
    finger (slopes h1/w1, h2/w2 > 0), so a finger moved off its valley gets
    farther from the other: with finger 1 at ``(x1, y1, c - h1 + k1 |y1|)``
    and finger 2 at ``(x2, y2, -c + h2 - k2 |x2|)``,
    ``d^2 = (x1-x2)^2 + (y1-y2)^2 + (sigma_0 + k1|y1| + k2|x2|)^2``,
    which is > sigma_0^2 everywhere except at the EE node: a strict local
    (and, within the grooves, unique) minimum.
    """

    a: float = 0.030                 #: half side in x and y (6 cm block)
    c: float = 0.020                 #: half height (4 cm block)
    top_depth: float = 0.010         #: h1
    top_half_width: float = 0.015    #: w1
    bottom_depth: float = 0.008      #: h2 (differs from h1: no twin saddles)
    bottom_half_width: float = 0.012  #: w2

    @property
    def top_valley_z(self) -> float:
        """Height of the top valley line (m)."""
        return self.c - self.top_depth

    @property
    def bottom_valley_z(self) -> float:
        """Height of the bottom valley line (m)."""
        return -self.c + self.bottom_depth

    @property
    def sigma_0(self) -> float:
        """Opening at the EE immobilizing grasp, ``2c - h1 - h2`` (m)."""
        return 2.0 * self.c - self.top_depth - self.bottom_depth

    @property
    def sigma_max(self) -> float:
        """Contact-space sigma_max, ``2c - h1`` (m); see the module notes."""
        return min(2.0 * self.c - self.top_depth, 2.0 * self.c - self.bottom_depth)

    def valley_edges(self) -> tuple[np.ndarray, np.ndarray]:
        """End points of the two valley edges, each of shape (2, 3), metres."""
        a = self.a
        top = np.array([[-a, 0.0, self.top_valley_z], [a, 0.0, self.top_valley_z]])
        bottom = np.array([[0.0, -a, self.bottom_valley_z], [0.0, a, self.bottom_valley_z]])
        return top, bottom

    def build(self) -> trimesh.Trimesh:
        """The mesh: 20 vertices, 36 faces."""
        a, c = self.a, self.c
        w1, h1, w2, h2 = self.top_half_width, self.top_depth, self.bottom_half_width, self.bottom_depth
        zt, zb = self.top_valley_z, self.bottom_valley_z
        b = _MeshBuilder()
        # Top: two flat strips and the two groove walls (the valley is the
        # single edge (-a, 0, zt)-(a, 0, zt) shared by the walls).
        for s in (1.0, -1.0):
            b.fan([(-a, s * w1, c), (a, s * w1, c), (a, s * a, c), (-a, s * a, c)], (0, 0, 1))
            b.fan([(-a, 0.0, zt), (a, 0.0, zt), (a, s * w1, c), (-a, s * w1, c)],
                  (0.0, -s * h1, w1))
        # Bottom: the same, rotated by 90 degrees and mirrored in z.
        for s in (1.0, -1.0):
            b.fan([(s * w2, -a, -c), (s * w2, a, -c), (s * a, a, -c), (s * a, -a, -c)], (0, 0, -1))
            b.fan([(0.0, -a, zb), (0.0, a, zb), (s * w2, a, -c), (s * w2, -a, -c)],
                  (-s * h2, 0.0, -w2))
        # Sides x = +-a show the top notch, sides y = +-a the bottom notch.
        # Each is a notched rectangle, fanned from the notch tip (loop index 0),
        # from which the whole heptagon is visible.
        for s in (1.0, -1.0):
            b.fan([(s * a, 0.0, zt), (s * a, -w1, c), (s * a, -a, c), (s * a, -a, -c),
                   (s * a, a, -c), (s * a, a, c), (s * a, w1, c)], (s, 0, 0))
            b.fan([(0.0, s * a, zb), (-w2, s * a, -c), (-a, s * a, -c), (-a, s * a, c),
                   (a, s * a, c), (a, s * a, -c), (w2, s * a, -c)], (0, s, 0))
        return b.mesh()

    def demo_grasp(self) -> Grasp:
        """Points on the two valley edges, 5 mm from the EE closest points."""
        offset = 0.005  # along each valley; the squeeze must slide to the EE node
        return ((offset, 0.0, self.top_valley_z), (0.0, -offset, self.bottom_valley_z))


CROSSED_GROOVES = CrossedGrooves()

_CROSSED_GROOVES_NOTES = f"""\
Block 6 x 6 x 4 cm; V-groove along x on top (depth h1 = 1.0 cm, half-width
w1 = 1.5 cm), V-groove along y underneath (depth h2 = 0.8 cm, half-width
w2 = 1.2 cm). Each valley is ONE mesh edge running the full block length.
Immobilizing grasp: EE node at (0, 0, 0.010) / (0, 0, -0.012), the closest
points of the perpendicular skew valley lines L1(s) = (s, 0, c-h1),
L2(t) = (0, t, -c+h2); common normal e_z, so
  sigma_0 = 2c - h1 - h2 = 0.04 - 0.010 - 0.008 = {CROSSED_GROOVES.sigma_0:.3f} m (exact).
Local minimum: with k1 = h1/w1, k2 = h2/w2 and the fingers in the grooves,
d^2 = (x1-x2)^2 + (y1-y2)^2 + (sigma_0 + k1|y1| + k2|x2|)^2 > sigma_0^2 away
from the node, so it is strict and the only minimum of the groove x groove
region.
sigma_max (contact space) = 0.030 m, derived: the groove regions T (top,
|y| < w1) and B (bottom, |x| < w2) have disjoint closures, so one finger
must leave its groove first. Finger 2 leaving by its rim (|x2| = w2) gives
d >= sigma_0 + h2 = 0.030; finger 1 by its rim gives d >= sigma_0 + h1 =
0.032; leaving through a groove end (x1 = +-a or y2 = +-a) gives
d >= min_u sqrt((a-u)^2 + (sigma_0 + (2/3)u)^2) = 0.0349. The bound 0.030
is attained: finger 2 climbs its wall along y = 0 while finger 1 tracks it
along the top valley (x1 = x2, d = sigma_0 + k2 x2 <= 0.030), both slide to
x = a at d = 0.030 (valley over the bottom flat; an EE node valley x rim edge
x = w2 has exactly d = 0.030), then finger 2 climbs the side face x = a up
to the valley end vertex (d -> 0). No other minimum lies below 0.030 in the
start component, so sigma_1 = sigma_max = 0.030. The top valley edge is
parallel to the bottom face (d = 0.030 along it): a degenerate plateau at
the puncture, deliberately kept (it is what a block with grooves is).
Other parallel pairs: top/bottom and opposite side faces (a block).
demo_grasp: 5 mm along each valley from the closest points (on the valley
edges); squeezing must slide both to the EE node (d from 0.02256 to 0.022)."""


# ---------------------------------------------------------------------------
# pocket_block
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class PocketBlock:
    """A block with an inverted square pyramid pit in its top and bottom.

    Block ``[-a, a]^2 x [-c, c]``; the top pit has base half-side ``b1`` at
    ``z = c`` and apex ``(0, 0, c - h1)``; the bottom pit has base half-side
    ``b2`` at ``z = -c`` and apex ``(0, 0, -c + h2)``. The apexes are
    vertically aligned, so their distance is ``sigma_0 = 2c - h1 - h2``.
    The wall slopes differ (h1/b1 != h2/b2), so no top wall is parallel to a
    bottom wall.

    Local minimum (exact): a top-wall point is
    ``(x, y, c - h1 + k1 m)`` with ``m = max(|x|, |y|)``, ``k1 = h1/b1``; its
    squared distance to the bottom apex is
    ``x^2 + y^2 + (sigma_0 + k1 m)^2 > sigma_0^2`` unless x = y = 0; the same
    for the bottom pit; jointly
    ``d^2 >= |dxy|^2 + (sigma_0 + k1 m1 + k2 m2)^2``. Hence the VV node of the
    two apexes is a strict local minimum, the only one with both fingers in
    the pits.
    """

    a: float = 0.030          #: half side in x and y (6 cm)
    c: float = 0.020          #: half height (4 cm)
    top_half_side: float = 0.012     #: b1
    top_depth: float = 0.010         #: h1
    bottom_half_side: float = 0.015  #: b2
    bottom_depth: float = 0.006      #: h2

    @property
    def top_apex(self) -> np.ndarray:
        """Apex of the top pit, shape (3,), metres."""
        return np.array([0.0, 0.0, self.c - self.top_depth])

    @property
    def bottom_apex(self) -> np.ndarray:
        """Apex of the bottom pit, shape (3,), metres."""
        return np.array([0.0, 0.0, -self.c + self.bottom_depth])

    @property
    def sigma_0(self) -> float:
        """Apex-to-apex opening, ``2c - h1 - h2`` (m)."""
        return 2.0 * self.c - self.top_depth - self.bottom_depth

    def sigma_max_lower_bound(self) -> float:
        """A proved lower bound of sigma_max (m), see the notes."""
        def exit_bound(rim_half_side: float, gap: float) -> float:
            return math.hypot(rim_half_side, gap)
        # Finger 2 leaves first: rim at z = -c, other finger at z >= c - h1.
        bound2 = exit_bound(self.bottom_half_side, 2.0 * self.c - self.top_depth)
        bound1 = exit_bound(self.top_half_side, 2.0 * self.c - self.bottom_depth)
        return min(bound1, bound2)

    def build(self) -> trimesh.Trimesh:
        """The mesh: 18 vertices, 32 faces."""
        b = _MeshBuilder()
        a, c = self.a, self.c
        # Square corners counter-clockwise seen from +z; (sx, sy) unit signs.
        signs = [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)]
        for zs, half, depth in ((1.0, self.top_half_side, self.top_depth),
                                (-1.0, self.bottom_half_side, self.bottom_depth)):
            z = zs * c
            apex = (0.0, 0.0, zs * (c - depth))
            outer = [(sx * a, sy * a, z) for sx, sy in signs]
            inner = [(sx * half, sy * half, z) for sx, sy in signs]
            slope = depth / half
            for k in range(4):
                o0, o1 = outer[k], outer[(k + 1) % 4]
                i0, i1 = inner[k], inner[(k + 1) % 4]
                # Flat trapezoid of the face with the hole, and the pit wall
                # below the inner edge i0-i1. The wall's outward normal points
                # into the pit (towards the axis) and out of the face (zs).
                b.fan([o0, o1, i1, i0], (0.0, 0.0, zs))
                edge_mid = 0.5 * (np.array(i0[:2]) + np.array(i1[:2]))
                n_h = edge_mid / np.linalg.norm(edge_mid)  # horizontal, away from axis
                b.fan([apex, i0, i1], (-slope * n_h[0], -slope * n_h[1], zs))
        for k in range(4):
            sx0, sy0 = signs[k]
            sx1, sy1 = signs[(k + 1) % 4]
            outward = (sx0 + sx1, sy0 + sy1, 0.0)
            b.fan([(sx0 * a, sy0 * a, -c), (sx1 * a, sy1 * a, -c),
                   (sx1 * a, sy1 * a, c), (sx0 * a, sy0 * a, c)], outward)
        return b.mesh()

    def demo_grasp(self, mesh: trimesh.Trimesh) -> Grasp:
        """Points on one wall of each pit, near the apexes (~10% of the way)."""
        apex_ids = [_vertex_id(mesh, self.top_apex), _vertex_id(mesh, self.bottom_apex)]
        return tuple(_near_vertex_point(mesh, v, pick) for v, pick in zip(apex_ids, (0, -1)))


POCKET_BLOCK = PocketBlock()

_POCKET_BLOCK_NOTES = f"""\
Block 6 x 6 x 4 cm with an inverted square pyramid pit in the middle of the
top (base half-side b1 = 1.2 cm, depth h1 = 1.0 cm) and of the bottom
(b2 = 1.5 cm, h2 = 0.6 cm); apexes (0, 0, 0.010) and (0, 0, -0.014).
Immobilizing grasp: VV node of the two apexes,
  sigma_0 = 2c - h1 - h2 = 0.04 - 0.010 - 0.006 = {POCKET_BLOCK.sigma_0:.3f} m (exact).
Strict local minimum: with k_i = h_i/b_i and m_i = max(|x_i|, |y_i|),
d^2 >= |xy1 - xy2|^2 + (sigma_0 + k1 m1 + k2 m2)^2 > sigma_0^2 for fingers on
the pit walls away from the apexes (walls rise away from the other finger).
sigma_max lower bound (proved): the pits are disjoint, so one finger leaves
first. Finger 2 at its rim (m2 = b2, z = -c) with finger 1 in its pit
(z1 >= c - h1, m1 <= b1): d^2 >= (b2 - m1)^2 + (2c - h1 + k1 m1)^2, minimal at
m1 = 0: d >= hypot(0.015, 0.030) = 0.03354; finger 1 first gives
hypot(0.012, 0.034) = 0.03606. So sigma_max >= {POCKET_BLOCK.sigma_max_lower_bound():.5f} m;
an escape must then also bring the fingers together over the block's
outside (a dense contact-space sampling gives sigma_max ~= 0.0424, the
bottom-rim-to-outer-corner route; treat it as an estimate).
No top pit wall is parallel to a bottom pit wall (slopes 0.833 vs 0.4);
top/bottom and opposite side faces are parallel (a block).
demo_grasp: on one wall of each pit, 10% of the way from the apex; the
squeeze must end at the apex-apex VV node."""


# ---------------------------------------------------------------------------
# convex_generic
# ---------------------------------------------------------------------------

_CONVEX_SEMI_AXES = (0.060, 0.045, 0.035)   # ellipsoid semi-axes (m): 12 x 9 x 7 cm
_CONVEX_N_POINTS = 14
_CONVEX_FIRST_SEED = 0
_PARALLEL_COS = 0.999          # |cos| above this counts as parallel (~2.6 degrees)
_EDGE_FACE_SIN = 1e-3          # |edge . normal| below this: edge parallel to face
_MIN_AREA_FRACTION = 0.05      # slivers: face area below 5% of the mean is rejected


def _unit_rows(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` (n, 3) scaled to unit length."""
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _max_abs_cos_offdiag(u: np.ndarray, w: np.ndarray | None = None) -> float:
    """Largest |u_i . u_j| over i != j (or |u_i . w_j| over all pairs)."""
    if w is None:
        g = np.abs(u @ u.T)
        np.fill_diagonal(g, 0.0)
    else:
        g = np.abs(u @ w.T)
    return float(g.max()) if g.size else 0.0


def _is_generic_convex(mesh: trimesh.Trimesh) -> bool:
    """No parallel faces, no parallel edges, no edge parallel to a face it is
    not on, and no sliver faces (thresholds at module level)."""
    normals = mesh.face_normals
    edges = mesh.edges_unique
    directions = _unit_rows(mesh.vertices[edges[:, 1]] - mesh.vertices[edges[:, 0]])
    if _max_abs_cos_offdiag(normals) >= _PARALLEL_COS:
        return False
    if _max_abs_cos_offdiag(directions) >= _PARALLEL_COS:
        return False
    # Edges lying on a face are orthogonal to its normal by construction:
    # mask those (edge-face incidences) out before testing the rest.
    edge_dot_normal = np.abs(directions @ normals.T)
    on_face = np.zeros_like(edge_dot_normal, dtype=bool)
    on_face[mesh.faces_unique_edges.ravel(), np.repeat(np.arange(len(mesh.faces)), 3)] = True
    if np.any(edge_dot_normal[~on_face] < _EDGE_FACE_SIN):
        return False
    return bool(mesh.area_faces.min() >= _MIN_AREA_FRACTION * mesh.area_faces.mean())


def _convex_hull_of(points: np.ndarray) -> trimesh.Trimesh:
    """Clean, outward-wound convex hull of ``points`` (n, 3), metres."""
    hull = trimesh.convex.convex_hull(points)
    # Re-index so only hull vertices remain, in a deterministic order.
    used, inverse = np.unique(hull.faces, return_inverse=True)
    return _validated(hull.vertices[used], inverse.reshape(-1, 3))


def build_convex_generic() -> trimesh.Trimesh:
    """Convex hull of 14 seeded random points on an ellipsoid.

    The seed is the first one from ``_CONVEX_FIRST_SEED`` whose hull is
    generic (:func:`_is_generic_convex`) and uses all 14 points; the search is
    deterministic and stops after a bounded number of tries.

    Returns
    -------
    trimesh.Trimesh
        14 vertices, 24 faces (every point of an ellipsoid is extreme).
    """
    for seed in range(_CONVEX_FIRST_SEED, _CONVEX_FIRST_SEED + 1000):
        rng = np.random.default_rng(seed)
        directions = _unit_rows(rng.normal(size=(_CONVEX_N_POINTS, 3)))
        mesh = _convex_hull_of(directions * np.array(_CONVEX_SEMI_AXES))
        if len(mesh.vertices) == _CONVEX_N_POINTS and _is_generic_convex(mesh):
            return mesh
    raise RuntimeError("no generic convex hull found")  # not reached for the fixed inputs


def _most_opposite_faces(mesh: trimesh.Trimesh) -> tuple[int, int]:
    """Pair of faces with the most anti-parallel normals (smallest n_i . n_j)."""
    g = mesh.face_normals @ mesh.face_normals.T
    i, j = np.unravel_index(np.argmin(g), g.shape)
    return int(min(i, j)), int(max(i, j))


def _convex_demo(mesh: trimesh.Trimesh) -> Grasp:
    """Centroids of the two most nearly opposite faces."""
    i, j = _most_opposite_faces(mesh)
    third = (1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0)
    return _barycentric_point(mesh, i, third), _barycentric_point(mesh, j, third)


_CONVEX_NOTES = """\
Convex hull of 14 seeded random points on the ellipsoid with semi-axes
6 x 4.5 x 3.5 cm (14 vertices, 24 faces, 36 edges). Checked generic: no two
face normals with |cos| >= 0.999, no two edge directions with |cos| >= 0.999,
no edge within |sin| < 1e-3 of parallel to a face it does not bound, no
sliver (area < 5% of the mean).
Expected: NO immobilizing grasp with d > 0. For a convex body and any
p1 != p2 on it, p2 - p1 lies in the tangent cone at p1, spanned by the
surface directions there (edges / face directions), so some surface motion
of p1 has a positive component towards p2 and decreases d (a convex ridge
facing the other finger cannot hold it). Every squeeze ends at an escape
(d = 0); a correct planner reports no cage (sigma_max = sigma_0 = 0 after the
squeeze, or an error/flag that the request is not cageable).
demo_grasp: centroids of the two faces with the most anti-parallel normals."""


# ---------------------------------------------------------------------------
# ring
# ---------------------------------------------------------------------------

_RING_MAJOR = 0.050    # major radius (m)
_RING_MINOR = 0.015    # tube radius (m)
_RING_N_AROUND = 12    # segments around the ring axis
_RING_N_TUBE = 6       # segments around the tube
_RING_SEED = 7
_RING_JITTER = 0.06    # angle jitter, in units of one segment: breaks the
#                        point symmetry that makes opposite faces parallel


def _ring_angles() -> tuple[np.ndarray, np.ndarray]:
    """Jittered grid angles: theta (n_around,) and phi (n_around, n_tube), rad.

    phi is offset by half a segment so the innermost and outermost parts of
    the tube are face strips (not ridges) and the demo grasp sits on faces.
    """
    rng = np.random.default_rng(_RING_SEED)
    i = np.arange(_RING_N_AROUND)
    j = np.arange(_RING_N_TUBE)
    theta = 2 * np.pi * (i + rng.uniform(-_RING_JITTER, _RING_JITTER, i.size)) / _RING_N_AROUND
    jitter = rng.uniform(-_RING_JITTER, _RING_JITTER, (i.size, j.size))
    phi = 2 * np.pi * (j[None, :] + 0.5 + jitter) / _RING_N_TUBE
    return theta, phi


def build_ring() -> trimesh.Trimesh:
    """A jittered 12 x 6 polyhedral torus around the z axis.

    Vertex (i, j) is at ``((R + r cos phi_ij) cos theta_i,
    (R + r cos phi_ij) sin theta_i, r sin phi_ij)``; each grid quad is split
    along its (i, j)-(i+1, j+1) diagonal.

    Returns
    -------
    trimesh.Trimesh
        72 vertices, 144 faces, genus 1; about 13 x 13 x 3 cm.
    """
    theta, phi = _ring_angles()
    n, m = _RING_N_AROUND, _RING_N_TUBE
    radial = _RING_MAJOR + _RING_MINOR * np.cos(phi)
    vertices = np.stack([radial * np.cos(theta)[:, None], radial * np.sin(theta)[:, None],
                         _RING_MINOR * np.sin(phi)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    v00 = i * m + j
    v10 = ((i + 1) % n) * m + j
    v01 = i * m + (j + 1) % m
    v11 = ((i + 1) % n) * m + (j + 1) % m
    # (theta, phi) increasing is (e_theta, e_phi); e_theta x e_phi points out
    # of the tube for phi measured from the outer equator towards +z.
    faces = np.concatenate([np.stack([v00, v10, v11], -1).reshape(-1, 3),
                            np.stack([v00, v11, v01], -1).reshape(-1, 3)])
    return _validated(vertices, faces)


def _ring_demo(mesh: trimesh.Trimesh) -> Grasp:
    """Centroids of the outermost and innermost triangles of the i = 0 band."""
    m = _RING_N_TUBE
    n_quads = _RING_N_AROUND * m
    # Quad (0, j) has first triangle index j; phi_0j spans [(j+.5), (j+1.5)]
    # segments: j = m - 1 straddles phi = 0 (outer), j = m/2 - 1 phi = pi (inner).
    outer, inner = m - 1, m // 2 - 1
    third = (1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0)
    del n_quads
    return _barycentric_point(mesh, outer, third), _barycentric_point(mesh, inner, third)


_RING_NOTES = """\
Polyhedral torus: major radius 5 cm, tube radius 1.5 cm, 12 x 6 segments
(72 vertices, 144 faces, genus 1, a through-hole), grid angles jittered by a
seeded +-6% of a segment so no two faces are exactly parallel (the regular
torus is point-symmetric: opposite faces would be). The tube's inner and
outer equators are face strips (tube angles offset by half a segment).
Expected: NO squeezing cage. Across the tube (the demo grasp: centroids of
the outermost and innermost triangles of one band, d ~= 2.6 cm) each tube
cross-section is a convex hexagon, so sliding a finger around the tube
brings the fingers together (a convex ridge cannot hold a finger); the
squeeze ends at an escape (d = 0). Across the hole (inner equator at theta
and theta + pi, d ~= 7 cm) the grasp is a saddle: sliding along the inner
equator is a chord of a circle and decreases d. A planner must report that
the demo grasp squeezes out; the ring mainly tests genus-1 topology and
parallel-free but near-symmetric geometry."""


# ---------------------------------------------------------------------------
# Dimpled bodies of revolution (dimpled_dumbbell, benchmark families)
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class RevolutionProfile:
    """Meridian of a body of revolution about the z axis.

    ``rho_z(t)`` maps the meridian parameter ``t`` in ``[0, pi]`` (array) to
    the radius rho(t) >= 0 and height z(t) (metres), with ``t = 0`` the bottom
    pole, ``t = pi`` the top pole (rho = 0 at both), z strictly increasing,
    and z(pi/2) = 0: the equator/waist ring, where the dimples sit.
    """

    rho_z: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]

    def waist_radius(self) -> float:
        """rho(pi/2), metres."""
        rho, _ = self.rho_z(np.array([0.5 * np.pi]))
        return float(rho[0])


@dataclass(frozen=True)
class Dimple:
    """Two opposite spherical-cap dimples on the waist ring z = 0.

    Each dimple is the body minus a ball of radius ``ball_radius`` whose
    nearest point to the z axis (the dimple bottom) lies ``depth`` inside the
    waist surface on the x axis: bottoms ``(+-(rho_w - depth), 0, 0)``, ball
    centres ``(+-(rho_w - depth + ball_radius), 0, 0)``.
    """

    depth: float          #: metres below the waist surface
    ball_radius: float    #: metres; larger = wider, flatter dimple


@dataclass(frozen=True)
class DimpledRevolution:
    """A body of revolution with two opposite dimples on its waist.

    The grasp with a finger at each dimple bottom is a strict local minimum of
    d with ``sigma_0 = 2 (rho_w - depth)`` (exact). Proof: the dimple surface
    near a bottom, and every mesh triangle whose corners lie in the dimple,
    lie in the closed ball B_i of that dimple; for two disjoint balls the
    closest pair of points is unique, it is the pair of points nearest the
    other ball's centre -- the two bottoms -- at distance
    ``|c1 - c2| - 2a = sigma_0``. Hence d > sigma_0 for every other pair with
    both fingers in the dimple stars, and the VV node of the bottoms is an
    immobilizing grasp.
    """

    profile: RevolutionProfile
    dimple: Dimple
    #: Segment-count weight of the grid intervals inside the dimples relative
    #: to the rest (>= 1: denser grid in the dimples).
    dimple_refinement: float = 2.0

    @property
    def bottom_x(self) -> float:
        """x of the +x dimple bottom, ``rho_w - depth`` (m)."""
        return self.profile.waist_radius() - self.dimple.depth

    @property
    def sigma_0(self) -> float:
        """Opening at the dimple-bottom grasp, ``2 (rho_w - depth)`` (m)."""
        return 2.0 * self.bottom_x

    def ball_centres(self) -> np.ndarray:
        """Centres of the two dimple balls, shape (2, 3), metres."""
        cx = self.bottom_x + self.dimple.ball_radius
        return np.array([[cx, 0.0, 0.0], [-cx, 0.0, 0.0]])

    def waist_half_angle(self) -> float:
        """Angular half-width (rad) of a dimple along the waist ring z = 0.

        Intersection of the circle of radius rho_w with the ball's circle of
        radius a centred at distance C on the x axis:
        ``x = (rho_w^2 - a^2 + C^2) / (2 C)``, half-angle ``arccos(x / rho_w)``.
        """
        rho_w, a = self.profile.waist_radius(), self.dimple.ball_radius
        centre = self.bottom_x + a
        x = (rho_w ** 2 - a ** 2 + centre ** 2) / (2.0 * centre)
        return math.acos(min(1.0, x / rho_w))


_DENSE_MERIDIAN = 4001   # samples per meridian half for arc length (rel. error ~1e-7)


def _meridian_half(profile: RevolutionProfile, upper: bool) -> tuple[np.ndarray, np.ndarray]:
    """Dense samples of one meridian half: parameter t and arc length s.

    Returns
    -------
    t : (n,) array, rad
        From pi/2 (waist) to 0 (lower half) or to pi (upper half).
    s : (n,) array, metres
        Arc length from the waist, increasing.
    """
    t = np.linspace(0.5 * np.pi, np.pi if upper else 0.0, _DENSE_MERIDIAN)
    rho, z = profile.rho_z(t)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(rho), np.diff(z)))])
    return t, s


def _dimple_extent_along_meridian(body: DimpledRevolution, t: np.ndarray,
                                  s: np.ndarray) -> float:
    """Arc length from the waist to the dimple rim along the meridian theta = 0.

    Parameters
    ----------
    t, s : (n,) arrays
        One meridian half, as returned by :func:`_meridian_half`.
    """
    rho, z = body.profile.rho_z(t)
    centre = body.ball_centres()[0, 0]
    inside = (rho - centre) ** 2 + z ** 2 < body.dimple.ball_radius ** 2
    outside = np.flatnonzero(~inside)
    if outside.size == 0 or outside[0] == 0:
        raise ValueError("dimple does not fit on the body")
    return float(s[outside[0] - 1])


def _allocate(lengths: Sequence[float], weights: Sequence[float], total: int) -> list[int]:
    """Split ``total`` segments over intervals, >= 1 each, by largest remainder.

    The share of interval k is proportional to ``lengths[k] * weights[k]``.
    """
    k = len(lengths)
    if total < k:
        raise ValueError(f"need at least {k} segments, got {total}")
    share = np.asarray(lengths, float) * np.asarray(weights, float)
    exact = (total - k) * share / share.sum()
    counts = np.floor(exact).astype(int)
    order = np.argsort(-(exact - counts), kind="stable")
    counts[order[: total - k - counts.sum()]] += 1
    return [int(c) + 1 for c in counts]


def _graded(breaks: Sequence[float], weights: Sequence[float], total: int) -> np.ndarray:
    """Points from ``breaks[0]`` to ``breaks[-1]`` (inclusive), uniform inside
    each interval, with segment counts from :func:`_allocate`; every
    breakpoint is one of the points, exactly."""
    lengths = np.diff(breaks)
    counts = _allocate(lengths, weights, total)
    pieces = [np.linspace(lo, hi, n + 1)[:-1] for lo, hi, n in zip(breaks[:-1], breaks[1:], counts)]
    return np.concatenate(pieces + [np.array([breaks[-1]])])


_THETA_WARP = 0.3   # strength of the symmetry-breaking warp, see _theta_grid


def _theta_grid(body: DimpledRevolution, n_theta: int) -> np.ndarray:
    """Longitudes (n_theta,), rad, increasing in [0, 2 pi).

    0 and pi (the dimple axes) are grid values, with breakpoints at half the
    dimple width and at its rim on both sides of each. The half
    ``(pi, 2 pi)`` repeats the spacing of ``(0, pi)`` except between the
    dimples, where the points are moved by the monotone, asymmetric warp
    ``u -> u + 0.3 u^2 (1 - u)``: without it the mesh would be symmetric
    under theta -> theta + pi, and every face whose normal is horizontal
    (n_z = 0, e.g. at a bulb's widest ring) would be exactly antiparallel to
    its image.
    """
    if n_theta % 2 or n_theta < 10:
        raise ValueError("n_theta must be even and >= 10")
    rim = body.waist_half_angle()
    w = body.dimple_refinement
    upper = _graded([0.0, rim / 2, rim, np.pi - rim, np.pi - rim / 2, np.pi],
                    [w, w, 1.0, w, w], n_theta // 2)[:-1]
    lower = upper.copy()
    between = (lower > rim) & (lower < np.pi - rim)
    u = (lower[between] - rim) / (np.pi - 2.0 * rim)
    lower[between] = rim + (np.pi - 2.0 * rim) * (u + _THETA_WARP * u ** 2 * (1.0 - u))
    return np.concatenate([upper, lower + np.pi])


def _ring_params(body: DimpledRevolution, n_rings: int) -> tuple[np.ndarray, int]:
    """Meridian parameters of the rings (bottom to top) and the waist index.

    The rings are spaced by arc length, with breakpoints at the waist, at half
    the dimple extent and at the dimple rim on both sides; returns
    ``(t (n_rings,), index of the waist ring)``.
    """
    if n_rings < 5:
        raise ValueError("n_rings must be >= 5")
    halves = []
    for upper in (False, True):
        t, s = _meridian_half(body.profile, upper)
        rim = _dimple_extent_along_meridian(body, t, s)
        halves.append((t, s, [0.0, rim / 2, rim, s[-1]]))
    w = body.dimple_refinement
    weights = [w, w, 1.0]
    # Segments per half: the n_rings + 1 meridian segments split by arc length.
    total_len = [h[1][-1] for h in halves]
    n_lower = _allocate(total_len, [1.0, 1.0], n_rings + 1)[0]
    n_lower = max(3, min(n_rings - 2, n_lower))
    n_upper = n_rings + 1 - n_lower
    lower_t, lower_s, lower_breaks = halves[0]
    upper_t, upper_s, upper_breaks = halves[1]
    s_lo = _graded(lower_breaks, weights, n_lower)       # waist .. bottom pole
    s_hi = _graded(upper_breaks, weights, n_upper)       # waist .. top pole
    t_lo = np.interp(s_lo, lower_s, lower_t)[::-1]       # bottom pole .. waist
    t_hi = np.interp(s_hi, upper_s, upper_t)
    t_all = np.concatenate([t_lo[1:], t_hi[1:-1]])       # drop the poles, one waist
    t_all[n_lower - 1] = 0.5 * np.pi                     # exact waist parameter
    return t_all, n_lower - 1


def _carve(points: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    """Move points inside the dimple balls onto the ball surfaces.

    Each point p = (rho u, z) with u horizontal is moved along its horizontal
    ray from the axis point (0, 0, z) to the first intersection with the ball
    (the body minus the ball is again a radial graph over (theta, z)).

    Parameters
    ----------
    points : (n, 3) array, metres
    centres : (k, 3) array, metres
    radius : float, metres

    Returns
    -------
    (n, 3) array, metres
    """
    out = points.copy()
    rho = np.hypot(points[:, 0], points[:, 1])
    u = np.zeros_like(points)
    u[:, :2] = points[:, :2] / np.maximum(rho, 1e-300)[:, None]   # poles: rho = 0, never carved
    for centre in centres:
        w = centre[None, :] - points * np.array([0.0, 0.0, 1.0])   # centre - (0, 0, z)
        b = np.einsum("ij,ij->i", u, w)
        disc = b ** 2 - (np.einsum("ij,ij->i", w, w) - radius ** 2)
        root = np.sqrt(np.maximum(disc, 0.0))
        s_in, s_out = b - root, b + root
        carve = (disc > 0.0) & (s_in < rho) & (rho < s_out)
        out[carve, :2] = u[carve, :2] * s_in[carve, None]
    return out


def _staggered_strip(lower: np.ndarray, upper: np.ndarray, upper_shifted: bool) -> np.ndarray:
    """Triangles between two rings of ``n`` vertices each, staggered.

    Parameters
    ----------
    lower, upper : (n,) int arrays
        Vertex indices of the lower and upper ring, in increasing theta.
    upper_shifted : bool
        True if upper vertex i sits between lower vertices i and i+1
        (lower on the base grid, upper on the midpoint grid); False if lower
        vertex i sits between upper vertices i and i+1.

    Returns
    -------
    (2n, 3) int array
        Outward triangles (theta and z increasing: e_theta x e_z is outward).
    """
    l0, l1 = lower, np.roll(lower, -1)
    u0, u1 = upper, np.roll(upper, -1)
    if upper_shifted:
        below = np.stack([l0, l1, u0], -1)   # lower edge, apex between its ends
        above = np.stack([l1, u1, u0], -1)   # upper edge, apex l1 between u0, u1
    else:
        below = np.stack([l0, l1, u1], -1)
        above = np.stack([l0, u1, u0], -1)
    return np.concatenate([below, above])


def _revolution_faces(n_rings: int, n_theta: int, waist: int) -> np.ndarray:
    """Faces of the staggered UV grid.

    Ring k, slot i is vertex ``1 + k n_theta + i``; vertex 0 is the bottom
    pole and the last vertex the top pole. Rings with ``k - waist`` even use
    the base longitudes, the others the midpoints between consecutive base
    longitudes (see :func:`_ring_thetas`), so each vertex has six neighbours
    and no two grid triangles are coplanar (an aligned UV grid would make
    each quad a planar trapezoid).
    """
    rings = [1 + k * n_theta + np.arange(n_theta) for k in range(n_rings)]
    strips = [_staggered_strip(rings[k], rings[k + 1], upper_shifted=(k - waist) % 2 == 0)
              for k in range(n_rings - 1)]
    ring0, ring_top = rings[0], rings[-1]
    top = 1 + n_rings * n_theta
    bottom_cap = np.stack([np.zeros(n_theta, int), np.roll(ring0, -1), ring0], -1)
    top_cap = np.stack([np.full(n_theta, top), ring_top, np.roll(ring_top, -1)], -1)
    return np.concatenate([bottom_cap, *strips, top_cap]).astype(np.int64)


def _ring_thetas(theta: np.ndarray, n_rings: int, waist: int) -> np.ndarray:
    """Longitudes of every ring, shape (n_rings, n_theta), rad.

    Base grid ``theta`` on rings of the waist's parity, midpoints
    ``(theta_i + theta_{i+1}) / 2`` (cyclically) on the others.
    """
    mid = 0.5 * (theta + np.append(theta[1:], theta[0] + 2.0 * np.pi))
    parity = (np.arange(n_rings) - waist) % 2
    return np.where(parity[:, None] == 0, theta[None, :], mid[None, :])


def build_dimpled_revolution(body: DimpledRevolution, n_theta: int,
                             n_rings: int) -> tuple[trimesh.Trimesh, tuple[int, int]]:
    """Mesh a dimpled body of revolution on a graded UV grid.

    Parameters
    ----------
    body : DimpledRevolution
    n_theta : int
        Longitudes (even, >= 10); 0 and pi are among them.
    n_rings : int
        Latitude rings between the poles (>= 5); the waist z = 0 is one.

    Returns
    -------
    mesh : trimesh.Trimesh
        ``n_theta * n_rings + 2`` vertices, ``2 * n_theta * n_rings`` faces.
    bottoms : (int, int)
        Vertex indices of the +x and -x dimple bottoms, at exactly
        ``(+-(rho_w - depth), 0, 0)``.

    Raises
    ------
    ValueError
        If the grid is too coarse for the breakpoints, or a dimple bottom's
        neighbours are not all inside its dimple (the local-minimum proof
        would not apply).
    """
    theta = _theta_grid(body, n_theta)
    t, waist = _ring_params(body, n_rings)
    rho, z = body.profile.rho_z(t)
    rho[waist], z[waist] = body.profile.waist_radius(), 0.0
    angles = _ring_thetas(theta, n_rings, waist)
    ring_pts = np.stack([rho[:, None] * np.cos(angles), rho[:, None] * np.sin(angles),
                         np.broadcast_to(z[:, None], angles.shape)], -1).reshape(-1, 3)
    poles_rho, poles_z = body.profile.rho_z(np.array([0.0, np.pi]))
    vertices = np.concatenate([[[0.0, 0.0, poles_z[0]]], ring_pts, [[0.0, 0.0, poles_z[1]]]])
    carved = _carve(vertices, body.ball_centres(), body.dimple.ball_radius)
    bottoms = (1 + waist * n_theta, 1 + waist * n_theta + n_theta // 2)
    carved[bottoms[0]] = (body.bottom_x, 0.0, 0.0)
    carved[bottoms[1]] = (-body.bottom_x, 0.0, 0.0)
    mesh = _validated(carved, _revolution_faces(n_rings, n_theta, waist))
    _check_dimple_stars(mesh, vertices, bottoms)
    return mesh, bottoms


def _check_dimple_stars(mesh: trimesh.Trimesh, uncarved: np.ndarray,
                        bottoms: tuple[int, int]) -> None:
    """Every neighbour of a dimple bottom must have been carved (moved onto
    the ball), so the bottom's star lies in the ball."""
    moved = np.linalg.norm(mesh.vertices - uncarved, axis=1) > 0.0
    for b in bottoms:
        if not np.all(moved[mesh.vertex_neighbors[b]]):
            raise ValueError("grid too coarse: a dimple bottom has a neighbour outside the dimple")


def _grasp_near(mesh: trimesh.Trimesh, bottoms: tuple[int, int]) -> Grasp:
    """Demo grasp: on a dimple-wall triangle next to each bottom (10% out)."""
    return tuple(_near_vertex_point(mesh, v, pick) for v, pick in zip(bottoms, (0, -1)))


# Dumbbell: waist radius 2 cm (R_MID (1 - NECK) = 0.04 * 0.5), bulbs ~3.0 and
# ~3.3 cm (the TAPER makes it bottle-like, so the mesh has no point symmetry
# and therefore no pairs of antiparallel faces), 16 cm long.
_DB_HALF_LENGTH = 0.080   # m, poles at z = +-8 cm
_DB_R_MID = 0.040         # m, ellipsoid radius at z = 0 before the neck
_DB_NECK = 0.5            # fractional radius reduction at the waist
_DB_NECK_WIDTH = 0.030    # m, Gaussian width of the neck
_DB_TAPER = 0.12          # radius change over one half-length (bottom bigger)
_DB_N_THETA = 20          # 20 x 17 grid: 342 vertices, 680 faces (paper: 326/648)
_DB_N_RINGS = 17


def _dumbbell_rho_z(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dumbbell meridian: t in [0, pi] -> (rho, z), metres."""
    z = -_DB_HALF_LENGTH * np.cos(t)
    envelope = _DB_R_MID * (1.0 - _DB_TAPER * z / _DB_HALF_LENGTH) * np.sin(t)
    rho = envelope * (1.0 - _DB_NECK * np.exp(-(z / _DB_NECK_WIDTH) ** 2))
    return rho, z


DIMPLED_DUMBBELL = DimpledRevolution(
    profile=RevolutionProfile(_dumbbell_rho_z),
    dimple=Dimple(depth=0.004, ball_radius=0.020),
)


def build_dimpled_dumbbell() -> trimesh.Trimesh:
    """The bundled dumbbell: 342 vertices, 680 faces."""
    return build_dimpled_revolution(DIMPLED_DUMBBELL, _DB_N_THETA, _DB_N_RINGS)[0]


def _dumbbell_demo(mesh: trimesh.Trimesh) -> Grasp:
    """Demo grasp of the bundled dumbbell (near the two dimple bottoms)."""
    bottoms = (_vertex_id(mesh, (DIMPLED_DUMBBELL.bottom_x, 0.0, 0.0)),
               _vertex_id(mesh, (-DIMPLED_DUMBBELL.bottom_x, 0.0, 0.0)))
    return _grasp_near(mesh, bottoms)


_DUMBBELL_NOTES = f"""\
Dumbbell / bottle-like body of revolution about z, 16 cm long, waist radius
2 cm at z = 0, bulbs ~3.3 cm (lower) and ~3.0 cm (upper) radius; two opposite
spherical-cap dimples on the waist (depth 4 mm, ball radius 2 cm, rim
half-angle ~25.8 deg around the waist), on the x axis. 342 vertices, 680
faces (20 longitudes x 17 rings + 2 poles, graded denser in the dimples;
the paper's example: 326 / 648). Built as a carved UV grid, so trivially
2-manifold; the taper removes the point symmetry (no antiparallel faces).
Immobilizing grasp: VV node of the dimple-bottom vertices (+-0.016, 0, 0),
  sigma_0 = 2 (rho_w - depth) = 2 (0.020 - 0.004) = {DIMPLED_DUMBBELL.sigma_0:.3f} m (exact).
Strict local minimum (proof): every triangle at a bottom has its corners on
the dimple sphere, so it lies in that dimple's ball; the two balls' unique
closest pair is the two bottoms, at |c1 - c2| - 2a = sigma_0.
sigma_max: a finger must climb out of its dimple; the polyhedral dimple
(triangles with all corners carved) has a boundary loop, and with the other
finger still inside its ball, d >= min over that loop of the distance to the
other ball = 0.03420 m (computed on this mesh) -- a proved lower bound of
sigma_max. A dense contact-space sampling gives sigma_max ~= 0.0347 (upper
estimate): the fingers leave the dimples sideways around the waist and
slide together around the neck. The neck is a saddle (concave along z,
convex around), so without the dimples the grasp would slip out.
demo_grasp: on a wall triangle of each dimple, 10% of the way from the
bottom vertex; the squeeze must end at the bottom-bottom VV node."""


# ---------------------------------------------------------------------------
# Shared helpers for demo grasps near a vertex
# ---------------------------------------------------------------------------

def _vertex_id(mesh: trimesh.Trimesh, point: Sequence[float]) -> int:
    """Index of the mesh vertex exactly at ``point`` (3,), metres."""
    hits = np.flatnonzero(np.all(mesh.vertices == np.asarray(point, float), axis=1))
    if hits.size != 1:
        raise RuntimeError(f"expected one vertex at {tuple(point)}, found {hits.size}")
    return int(hits[0])


_NEAR_VERTEX_WEIGHT = 0.8   # barycentric weight of the vertex: 10% towards each other corner


def _near_vertex_point(mesh: trimesh.Trimesh, vertex: int, pick: int) -> Point:
    """A point on a face incident to ``vertex``, close to it.

    Parameters
    ----------
    vertex : int
    pick : int
        Which incident face (index into the sorted incident-face list; 0 and
        -1 give two different faces for the two fingers).
    """
    incident = sorted(int(f) for f in np.flatnonzero(np.any(mesh.faces == vertex, axis=1)))
    face = incident[pick]
    corner = int(np.flatnonzero(mesh.faces[face] == vertex)[0])
    rest = (1.0 - _NEAR_VERTEX_WEIGHT) / 2.0
    weights = [rest, rest, rest]
    weights[corner] = _NEAR_VERTEX_WEIGHT
    return _barycentric_point(mesh, face, weights)


# ---------------------------------------------------------------------------
# Registry
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class BundledMesh:
    """One bundled object.

    Attributes
    ----------
    name : str
    description : str
    build : callable () -> trimesh.Trimesh
        Deterministic generator (a fresh mesh each call).
    demo_grasp : ((3,), (3,)) tuple of floats
        Two points on the surface (within 1e-9 m), metres.
    notes : str
        What is known about its caging (hand derivations, expected results).
    """

    name: str
    description: str
    build: Callable[[], trimesh.Trimesh]
    demo_grasp: Grasp
    notes: str


def _registry() -> dict[str, BundledMesh]:
    """Build the registry; demo grasps that depend on the mesh are derived
    from one build of it (a few milliseconds in all)."""
    grooves = CROSSED_GROOVES.build()
    pockets = POCKET_BLOCK.build()
    entries = [
        BundledMesh("crossed_grooves", "block with perpendicular V-grooves on top and bottom "
                    "(edge-edge immobilizing grasp)", CROSSED_GROOVES.build,
                    CROSSED_GROOVES.demo_grasp(), _CROSSED_GROOVES_NOTES),
        BundledMesh("convex_generic", "generic convex polyhedron, no parallel faces or edges "
                    "(no cage)", build_convex_generic,
                    _convex_demo(build_convex_generic()), _CONVEX_NOTES),
        BundledMesh("pocket_block", "block with opposite pyramidal pits "
                    "(vertex-vertex immobilizing grasp)", POCKET_BLOCK.build,
                    POCKET_BLOCK.demo_grasp(pockets), _POCKET_BLOCK_NOTES),
        BundledMesh("ring", "polyhedral torus, 12 x 6 segments (genus 1, no squeezing cage)",
                    build_ring, _ring_demo(build_ring()), _RING_NOTES),
        BundledMesh("dimpled_dumbbell", "dumbbell with two opposite dimples on its neck "
                    "(paper-sized, ~340 vertices)", build_dimpled_dumbbell,
                    _dumbbell_demo(build_dimpled_dumbbell()), _DUMBBELL_NOTES),
    ]
    del grooves
    return {e.name: e for e in entries}


BUNDLED: dict[str, BundledMesh] = _registry()


def names() -> list[str]:
    """Names of the bundled meshes, in registry order."""
    return list(BUNDLED)


def default_name() -> str:
    """The object the main job uses by default."""
    return "dimpled_dumbbell"


@functools.lru_cache(maxsize=None)
def _cached(name: str) -> trimesh.Trimesh:
    return BUNDLED[name].build()


def load(name: str) -> trimesh.Trimesh:
    """A copy of the (cached) bundled mesh ``name``.

    Raises
    ------
    ValueError
        For an unknown name.
    """
    if name not in BUNDLED:
        raise ValueError(f"unknown bundled mesh {name!r}; known: {', '.join(BUNDLED)}")
    return _cached(name).copy()
