"""
Bundled test objects: deterministic, clean triangle meshes with known cages.

Every generator here returns a closed, 2-manifold, outward-wound
(positive volume) :class:`trimesh.Trimesh` in metres, without degenerate,
duplicate or unreferenced faces/vertices. Each object comes with a demo grasp
(two points exactly on its surface) and notes deriving, by hand where possible,
what a correct planner must report for it.

Only numpy and trimesh are used; all randomness (the ``convex_generic``
points, the ``ring`` and grid jitter) comes from fixed seeds. trimesh loads
on first use: :func:`arrays` gives a bundled mesh's vertex and face arrays,
and its registry entry the demo grasp, with numpy alone for every object
but the two built from convex hulls (``convex_generic``,
``grooved_pieces``), so ``cage-planner solve dimpled_dumbbell`` does not
import trimesh (README, performance). :func:`load` and the ``build_*``
functions return validated :class:`trimesh.Trimesh` meshes of the same
arrays, bit for bit.

Registry::

    from cage_planner.objects.bundled import load, names, BUNDLED
    mesh = load("crossed_grooves")          # cached build, returns a copy
    vertices, faces = arrays("crossed_grooves")   # the same arrays, no trimesh
    p1, p2 = BUNDLED["crossed_grooves"].demo_grasp

The bodies of revolution (``dimpled_dumbbell`` here, the benchmark families
in ``cage_planner/objects/families.py``) share one staggered, jittered UV-grid
construction usable at any resolution: :func:`build_dimpled_revolution`
(with carved spherical dimples) and :func:`build_revolution` (plain).
"""

from __future__ import annotations

from dataclasses import dataclass
import functools
import math
from typing import Callable, NamedTuple, Sequence, TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # trimesh loads on first use (module doc)
    import trimesh

__all__ = [
    'BUNDLED', 'BundledMesh', 'CrossedGrooves', 'Dimple', 'DimpledRevolution',
    'MeshArrays', 'PocketBlock', 'RevolutionProfile', 'arrays', 'build_convex_generic',
    'build_dimpled_dumbbell',
    'build_dimpled_revolution', 'build_revolution', 'build_ring', 'default_name',
    'load', 'names', 'CROSSED_GROOVES', 'POCKET_BLOCK', 'DIMPLED_DUMBBELL',
]

Point = tuple[float, float, float]
Grasp = tuple[Point, Point]


class MeshArrays(NamedTuple):
    """
    A mesh as plain arrays, as :class:`trimesh.Trimesh` stores them.

    Attributes
    ----------
    vertices : (n, 3) float64 array, metres
        C-contiguous vertex positions.
    faces : (m, 3) int64 array
        Vertex indices per triangle, outward.

    """

    vertices: np.ndarray
    faces: np.ndarray


def _mesh_arrays(vertices, faces) -> MeshArrays:
    """Return the arrays with trimesh's dtypes and layout (its setters' conversions)."""
    return MeshArrays(np.asanyarray(vertices, order='C', dtype=np.float64),
                      np.asanyarray(faces, dtype=np.int64))


# ---------------------------------------------------------------------------
# Small mesh-assembly helpers
# ---------------------------------------------------------------------------

class _MeshBuilder:
    """
    Indexed triangle soup with exact-coordinate vertex sharing.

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
        """
        Triangulate a planar polygon as a fan from one of its corners.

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

    def arrays(self) -> MeshArrays:
        """Return the vertex and face arrays, not validated (:meth:`mesh` validates)."""
        return _mesh_arrays(np.array(self._vertices), np.array(self._faces, dtype=np.int64))

    def mesh(self) -> trimesh.Trimesh:
        """Return the assembled mesh, validated by :func:`_validated`."""
        return _validated(*self.arrays())


def _validated(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    """
    Wrap arrays in a Trimesh without processing and check it is clean.

    Parameters
    ----------
    vertices : (n, 3) float array, metres
        Vertex positions.
    faces : (m, 3) int array, outward (counter-clockwise seen from outside)
        Vertex indices per triangle.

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
    import trimesh  # loads on first use (module doc)
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    # Relative area floor: far below any triangle a generator here produces.
    min_area = 1e-9 * float(np.sum(mesh.extents ** 2))
    problems = []
    if not mesh.is_watertight:
        problems.append('not watertight')
    if not mesh.is_winding_consistent:
        problems.append('inconsistent winding')
    if not mesh.volume > 0.0:
        problems.append(f'non-positive volume {mesh.volume}')
    if np.any(mesh.area_faces < min_area):
        problems.append('degenerate face')
    if len(np.unique(np.sort(faces, axis=1), axis=0)) != len(faces):
        problems.append('duplicate face')
    if len(np.unique(faces)) != len(vertices):
        problems.append('unreferenced vertex')
    if problems:
        raise RuntimeError('bundled mesh generator produced a bad mesh: ' + ', '.join(problems))
    return mesh


def _barycentric_point(mesh: trimesh.Trimesh | MeshArrays, face: int,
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
    """
    A block with a V-groove along x on top and one along y underneath.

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
        """Return the opening at the EE immobilizing grasp, ``2c - h1 - h2`` (m)."""
        return 2.0 * self.c - self.top_depth - self.bottom_depth

    @property
    def sigma_max(self) -> float:
        """
        Contact-space sigma_max, ``sigma_0 + min(h1, h2)`` (m).

        A finger climbing out over its groove's rim costs its groove depth on
        top of sigma_0; for these dimensions leaving through a groove end
        costs more (0.0349 m), see the notes.
        """
        return self.sigma_0 + min(self.top_depth, self.bottom_depth)

    def valley_edges(self) -> tuple[np.ndarray, np.ndarray]:
        """End points of the two valley edges, each of shape (2, 3), metres."""
        a = self.a
        top = np.array([[-a, 0.0, self.top_valley_z], [a, 0.0, self.top_valley_z]])
        bottom = np.array([[0.0, -a, self.bottom_valley_z], [0.0, a, self.bottom_valley_z]])
        return top, bottom

    def build(self) -> trimesh.Trimesh:
        """Build the mesh: 20 vertices, 36 faces."""
        return self._builder().mesh()

    def arrays(self) -> MeshArrays:
        """Return the arrays of :meth:`build` (numpy only, not validated)."""
        return self._builder().arrays()

    def _builder(self) -> _MeshBuilder:
        a, c = self.a, self.c
        w1, h1 = self.top_half_width, self.top_depth
        w2, h2 = self.bottom_half_width, self.bottom_depth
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
        return b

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
A dense contact-space sampling agrees (0.03006 at 3 mm).
demo_grasp: 5 mm along each valley from the closest points (on the valley
edges); squeezing must slide both to the EE node (d from 0.02311 to 0.022)."""


# ---------------------------------------------------------------------------
# pocket_block
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class PocketBlock:
    """
    A block with an inverted square pyramid pit in its top and bottom.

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

    @property
    def sigma_max(self) -> float:
        """
        Contact-space sigma_max, the block thickness ``2c`` (m).

        Derived in the module notes: one finger must cross the side band while
        the other is on its own (top or bottom) part, which costs d >= 2c, and
        an explicit escape path never exceeds 2c.
        """
        return 2.0 * self.c

    def build(self) -> trimesh.Trimesh:
        """Build the mesh: 18 vertices, 32 faces."""
        return self._builder().mesh()

    def arrays(self) -> MeshArrays:
        """Return the arrays of :meth:`build` (numpy only, not validated)."""
        return self._builder().arrays()

    def _builder(self) -> _MeshBuilder:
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
        return b

    def demo_grasp(self, mesh: trimesh.Trimesh | MeshArrays) -> Grasp:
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
Strict local minimum: with k_i = h_i/b_i (0.833, 0.4) and m_i = max(|x_i|, |y_i|),
d^2 >= |xy1 - xy2|^2 + (sigma_0 + k1 m1 + k2 m2)^2 > sigma_0^2 for fingers on
the pit walls away from the apexes (the walls rise away from the other
finger).
sigma_max (contact space) = 2c = {POCKET_BLOCK.sigma_max:.3f} m, derived. The top part
(top face + pit) and the bottom part touch only through the side band, so
at the first moment a finger reaches the side band (a top or bottom
perimeter edge) the other is still on its own part. Finger 1 at the top
edge: d >= 2c if finger 2 is on the bottom flat, and
d^2 >= min_m (a-m)^2 + (2c-h2+k2 m)^2 = 0.0427^2 if it is in the bottom pit;
finger 2 at the bottom edge: d >= 2c (finger 1 on the top flat) or
min_m (a-m)^2 + (2c-h1+k1 m)^2 = 0.0423^2 (in the top pit). So
sigma_max >= 2c. Attained: both fingers move in +x along y = 0 with
x1 = x2 = x: walls (d = sigma_0 + (k1+k2) x <= 0.0388 up to x = b1), finger
1 on the top flat (d = 2c - h2 + k2 x <= 0.040 up to x = b2), both flats
(d = 0.040) to x = a, then finger 2 climbs the side face to finger 1
(d -> 0). Climbing out of a pit alone costs less (finger 2 at its rim with
finger 1 at its apex: hypot(b2, 2c-h1) = 0.0335); escaping needs the block's
thickness. A dense contact-space sampling agrees (0.0401 at 4 mm).
Degenerate on purpose: the puncture lies on a plateau (top and bottom flats
are parallel, 2c apart, as are opposite side faces). No top pit wall is
parallel to a bottom pit wall (slopes differ).
demo_grasp: on one wall of each pit, 10% of the way from the apex
(d = 0.02747); the squeeze must end at the apex-apex VV node."""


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


def _max_abs_cos_offdiag(u: np.ndarray) -> float:
    """Largest |u_i . u_j| over i != j, for unit rows ``u`` (n, 3)."""
    g = np.abs(u @ u.T)
    np.fill_diagonal(g, 0.0)
    return float(g.max())


def _is_generic_convex(mesh: trimesh.Trimesh) -> bool:
    """
    Return True if the convex mesh is generic.

    No parallel faces, no parallel edges, no edge parallel to a face it is
    not on, and no sliver faces (thresholds at module level).
    """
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
    import trimesh  # loads on first use (module doc)
    hull = trimesh.convex.convex_hull(points)
    # Re-index so only hull vertices remain, in a deterministic order.
    used, inverse = np.unique(hull.faces, return_inverse=True)
    return _validated(hull.vertices[used], inverse.reshape(-1, 3))


def build_convex_generic() -> trimesh.Trimesh:
    """
    Convex hull of 14 seeded random points on an ellipsoid.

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
    raise RuntimeError('no generic convex hull found')  # not reached for the fixed inputs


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
demo_grasp: centroids of the two faces with the most anti-parallel normals
(d = 0.0847); a dense contact-space sampling finds a path from it to an
escape along which d never rises above its start value."""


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
    """
    Jittered grid angles: theta (n_around,) and phi (n_around, n_tube), rad.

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
    """
    Build a jittered 12 x 6 polyhedral torus around the z axis.

    Vertex (i, j) is at ``((R + r cos phi_ij) cos theta_i,
    (R + r cos phi_ij) sin theta_i, r sin phi_ij)``; each grid quad is split
    along its (i, j)-(i+1, j+1) diagonal.

    Returns
    -------
    trimesh.Trimesh
        72 vertices, 144 faces, genus 1; about 13 x 13 x 3 cm.

    """
    return _validated(*ring_arrays())


def ring_arrays() -> MeshArrays:
    """Return the arrays of :func:`build_ring` (numpy only, not validated)."""
    theta, phi = _ring_angles()
    n, m = _RING_N_AROUND, _RING_N_TUBE
    radial = _RING_MAJOR + _RING_MINOR * np.cos(phi)
    vertices = np.stack([radial * np.cos(theta)[:, None], radial * np.sin(theta)[:, None],
                         _RING_MINOR * np.sin(phi)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing='ij')
    v00 = i * m + j
    v10 = ((i + 1) % n) * m + j
    v01 = i * m + (j + 1) % m
    v11 = ((i + 1) % n) * m + (j + 1) % m
    # (theta, phi) increasing is (e_theta, e_phi); e_theta x e_phi points out
    # of the tube for phi measured from the outer equator towards +z.
    faces = np.concatenate([np.stack([v00, v10, v11], -1).reshape(-1, 3),
                            np.stack([v00, v11, v01], -1).reshape(-1, 3)])
    return _mesh_arrays(vertices, faces)


def _ring_demo(mesh: trimesh.Trimesh | MeshArrays) -> Grasp:
    """Centroids of the outermost and innermost triangles of the i = 0 band."""
    m = _RING_N_TUBE
    # Quad (0, j) has first triangle index j; phi_0j spans [(j+.5), (j+1.5)]
    # segments: j = m - 1 straddles phi = 0 (outer), j = m/2 - 1 phi = pi (inner).
    outer, inner = m - 1, m // 2 - 1
    third = (1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0)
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
the demo grasp squeezes out (a dense contact-space sampling finds a path to
an escape along which d never rises above the start); the ring mainly tests
genus-1 topology and parallel-free but near-symmetric geometry."""


# ---------------------------------------------------------------------------
# Dimpled bodies of revolution (dimpled_dumbbell, benchmark families)
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class RevolutionProfile:
    """
    Meridian of a body of revolution about the z axis.

    ``rho_z(t)`` maps the meridian parameter ``t`` in ``[0, pi]`` (array) to
    the radius rho(t) >= 0 and height z(t) (metres), with ``t = 0`` the bottom
    pole and ``t = pi`` the top pole (rho = 0 at both, rho > 0 between) along
    a simple meridian curve. For :func:`build_dimpled_revolution`, z must also
    increase strictly, with z(pi/2) = 0: the waist ring, where the dimples
    sit.
    """

    rho_z: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]

    def waist_radius(self) -> float:
        """rho(pi/2), metres."""
        rho, _ = self.rho_z(np.array([0.5 * np.pi]))
        return float(rho[0])

    def cell_aspect(self) -> float:
        """
        Return the longitudes per meridian segment that make grid cells about square.

        That is the arc-length mean of the circumference 2 pi rho over the
        meridian length (dimensionless).
        """
        halves = [_meridian_half(self, upper) for upper in (False, True)]
        length = sum(s[-1] for _, s in halves)
        area = sum(np.trapezoid(self.rho_z(t)[0], s) for t, s in halves)
        return 2.0 * math.pi * area / length ** 2


@dataclass(frozen=True)
class Dimple:
    """
    A spherical-cap dimple on the waist ring z = 0, centred on the x axis.

    The dimple is the body minus a ball of radius ``ball_radius`` whose point
    nearest the z axis (the dimple bottom) lies ``depth`` inside the waist
    surface, on the x axis.
    """

    depth: float          #: metres below the waist surface
    ball_radius: float    #: metres; larger = wider, flatter dimple


@dataclass(frozen=True)
class DimpledRevolution:
    """
    A body of revolution with two opposite dimples on its waist.

    ``dimples[0]`` sits at theta = 0 (bottom ``(rho_w - depth_0, 0, 0)``),
    ``dimples[1]`` at theta = pi (bottom ``(-(rho_w - depth_1), 0, 0)``).
    They may differ in size.

    The grasp with a finger at each dimple bottom is a strict local minimum of
    d with ``sigma_0 = (rho_w - depth_0) + (rho_w - depth_1)`` (exact).
    Proof: every mesh triangle whose corners lie on a dimple sphere lies in
    that dimple's closed ball B_i; both ball centres are on the x axis, so the
    unique closest pair of the disjoint balls B_0, B_1 is their pair of
    points on the x axis facing each other -- the two bottoms -- at distance
    ``|c_0 - c_1| - a_0 - a_1 = sigma_0``. Hence d > sigma_0 for every other
    pair with both fingers in the bottoms' stars (which
    :func:`build_dimpled_revolution` checks lie in the dimples).
    """

    profile: RevolutionProfile
    dimples: tuple[Dimple, Dimple]
    #: Segment-count weight of the grid intervals inside the dimples relative
    #: to the rest (>= 1: denser grid in the dimples).
    dimple_refinement: float = 2.0

    def bottoms(self) -> np.ndarray:
        """Return the two dimple bottoms, shape (2, 3), metres."""
        rho_w = self.profile.waist_radius()
        return np.array([[rho_w - self.dimples[0].depth, 0.0, 0.0],
                         [-(rho_w - self.dimples[1].depth), 0.0, 0.0]])

    @property
    def sigma_0(self) -> float:
        """Return the opening at the dimple-bottom grasp (m)."""
        bottoms = self.bottoms()
        return float(bottoms[0, 0] - bottoms[1, 0])

    def ball_radii(self) -> np.ndarray:
        """Radii of the two dimple balls, shape (2,), metres."""
        return np.array([d.ball_radius for d in self.dimples])

    def ball_centres(self) -> np.ndarray:
        """Centres of the two dimple balls, shape (2, 3), metres."""
        bottoms = self.bottoms()
        outward = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
        return bottoms + self.ball_radii()[:, None] * outward

    def waist_half_angles(self) -> tuple[float, float]:
        """
        Angular half-widths (rad) of the two dimples along the ring z = 0.

        Intersection of the waist circle (radius rho_w) with a ball's circle
        (radius a, centre at distance C on the x axis):
        ``x = (rho_w^2 - a^2 + C^2) / (2 C)``, half-angle ``arccos(x / rho_w)``.
        """
        rho_w = self.profile.waist_radius()
        angles = []
        for centre, a in zip(np.abs(self.ball_centres()[:, 0]), self.ball_radii()):
            x = (rho_w ** 2 - a ** 2 + centre ** 2) / (2.0 * centre)
            angles.append(math.acos(min(1.0, x / rho_w)))
        return angles[0], angles[1]


_DENSE_MERIDIAN = 4001   # samples per meridian half for arc length (rel. error ~1e-7)


def _meridian_half(profile: RevolutionProfile, upper: bool) -> tuple[np.ndarray, np.ndarray]:
    """
    Dense samples of one meridian half: parameter t and arc length s.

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
    """
    Return the arc length from the waist to the nearer dimple rim.

    Measured along the meridian through the dimple bottoms (the smaller of
    the two dimples' extents).

    Parameters
    ----------
    body : DimpledRevolution
        The body whose dimples are measured.
    t, s : (n,) arrays
        One meridian half, as returned by :func:`_meridian_half`.

    """
    rho, z = body.profile.rho_z(t)
    extents = []
    for centre, a in zip(np.abs(body.ball_centres()[:, 0]), body.ball_radii()):
        outside = np.flatnonzero((rho - centre) ** 2 + z ** 2 >= a ** 2)
        if outside.size == 0 or outside[0] == 0:
            raise ValueError('dimple does not fit on the body')
        extents.append(float(s[outside[0] - 1]))
    return min(extents)


def _allocate(lengths: Sequence[float], weights: Sequence[float], total: int,
              filler: int) -> list[int]:
    """
    Split ``total`` segments over intervals, at least one each.

    Interval k gets ``round(total * share_k)`` segments (at least 1), with
    ``share_k`` proportional to ``lengths[k] * weights[k]``; the ``filler``
    interval takes the rest. Rounding each share on its own keeps equal
    intervals equal (a largest-remainder split would break ties by position
    and make mirror-image dimples differ).

    Raises
    ------
    ValueError
        If ``total`` cannot give every interval a segment.

    """
    share = np.asarray(lengths, float) * np.asarray(weights, float)
    share = share / share.sum()
    counts = np.maximum(1, np.rint(total * share)).astype(int)
    counts[filler] = 0
    counts[filler] = total - counts.sum()
    while counts[filler] < 1 and counts.max() > 1:
        counts[int(np.argmax(counts))] -= 1      # coarse grids: shrink the busiest
        counts[filler] += 1
    if counts[filler] < 1:
        raise ValueError(f'need at least {len(counts)} segments, got {total}')
    return [int(c) for c in counts]


def _graded(breaks: Sequence[float], weights: Sequence[float], total: int,
            filler: int) -> np.ndarray:
    """
    Return points from ``breaks[0]`` to ``breaks[-1]`` (inclusive).

    They are uniform inside each interval, with segment counts from
    :func:`_allocate`; every breakpoint is one of the points, exactly.
    """
    lengths = np.diff(breaks)
    counts = _allocate(lengths, weights, total, filler)
    pieces = [np.linspace(lo, hi, n + 1)[:-1]
              for lo, hi, n in zip(breaks[:-1], breaks[1:], counts)]
    return np.concatenate(pieces + [np.array([breaks[-1]])])


def _graded_dimpled(full: tuple[list[float], list[float], int],
                    reduced: tuple[list[float], list[float], int], total: int) -> np.ndarray:
    """
    :func:`_graded` with rim breakpoints when the grid can afford them.

    Parameters
    ----------
    full, reduced : (breaks, weights, filler)
        Breakpoints at the dimple bottom(s), half-widths and rims (``full``)
        or without the rims (``reduced``), with the weights and filler index
        for :func:`_allocate`.
    total : int
        Segments.

    Returns
    -------
    (total + 1,) array
        ``full`` if it leaves the filler interval (the body away from the
        dimples) at least as many segments as the dimple intervals together,
        else ``reduced``: on a coarse grid the rim lines would otherwise take
        all the segments and the rest of the body would collapse into a few
        long faces. The half-width breakpoints are always kept: they put the
        bottoms' neighbours inside the dimples.

    """
    breaks, weights, filler = full
    if total >= len(weights):
        counts = _allocate(np.diff(breaks), weights, total, filler)
        if 2 * counts[filler] >= total:
            return _graded(breaks, weights, total, filler)
    breaks, weights, filler = reduced
    return _graded(breaks, weights, total, filler)


def _theta_grid(body: DimpledRevolution, n_theta: int) -> np.ndarray:
    """
    Return the base longitudes (n_theta,), rad, increasing in [0, 2 pi).

    0 and pi (the dimple axes) are grid values, with breakpoints at half of
    each dimple's width and (if affordable, :func:`_graded_dimpled`) at its
    rim on both sides; the half (pi, 2 pi) is the mirror image
    (theta -> -theta) of (0, pi).
    """
    if n_theta % 2 or n_theta < 6:
        raise ValueError('n_theta must be even and >= 6')
    rim0, rim1 = body.waist_half_angles()
    w = body.dimple_refinement
    full = ([0.0, rim0 / 2, rim0, np.pi - rim1, np.pi - rim1 / 2, np.pi], [w, w, 1.0, w, w], 2)
    reduced = ([0.0, rim0 / 2, np.pi - rim1 / 2, np.pi], [w, 1.0, w], 1)
    upper = _graded_dimpled(full, reduced, n_theta // 2)
    return np.concatenate([upper, (2.0 * np.pi - upper[::-1])[1:-1]])


def _ring_params(body: DimpledRevolution, n_rings: int) -> tuple[np.ndarray, int]:
    """
    Meridian parameters of the rings (bottom to top) and the waist index.

    The rings are spaced by arc length, with breakpoints at the waist, at half
    the dimple extent and (if affordable, :func:`_graded_dimpled`) at the
    dimple rim on both sides; returns
    ``(t (n_rings,), index of the waist ring)``.
    """
    if n_rings < 3:
        raise ValueError('n_rings must be >= 3')
    w = body.dimple_refinement
    halves = []
    for upper in (False, True):
        t, s = _meridian_half(body.profile, upper)
        rim = _dimple_extent_along_meridian(body, t, s)
        full = ([0.0, rim / 2, rim, s[-1]], [w, w, 1.0], 2)
        reduced = ([0.0, rim / 2, s[-1]], [w, 1.0], 1)
        halves.append((t, s, full, reduced))
    # Segments per half: the n_rings + 1 meridian segments split by arc length.
    total_len = [h[1][-1] for h in halves]
    n_lower = int(round((n_rings + 1) * total_len[0] / sum(total_len)))
    n_lower = max(2, min(n_rings - 1, n_lower))
    n_upper = n_rings + 1 - n_lower
    lower_t, lower_s, *lower_grid = halves[0]
    upper_t, upper_s, *upper_grid = halves[1]
    s_lo = _graded_dimpled(*lower_grid, n_lower)     # waist .. bottom pole
    s_hi = _graded_dimpled(*upper_grid, n_upper)     # waist .. top pole
    t_lo = np.interp(s_lo, lower_s, lower_t)[::-1]       # bottom pole .. waist
    t_hi = np.interp(s_hi, upper_s, upper_t)
    t_all = np.concatenate([t_lo[1:], t_hi[1:-1]])       # drop the poles, one waist
    t_all[n_lower - 1] = 0.5 * np.pi                     # exact waist parameter
    return t_all, n_lower - 1


def _carve(points: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """
    Move points inside the dimple balls onto the ball surfaces.

    Each point p = (rho u, z) with u horizontal is moved along its horizontal
    ray from the axis point (0, 0, z) to the first intersection with the ball
    (the body minus the balls is again a radial graph over (theta, z)).

    Parameters
    ----------
    points : (n, 3) array, metres
        The points to carve.
    centres : (k, 3) array, metres
        Centres of the dimple balls.
    radii : (k,) array, metres
        Radii of the dimple balls.

    Returns
    -------
    (n, 3) array, metres

    """
    out = points.copy()
    rho = np.hypot(points[:, 0], points[:, 1])
    u = np.zeros_like(points)
    u[:, :2] = points[:, :2] / np.maximum(rho, 1e-300)[:, None]   # poles: rho = 0, never carved
    for centre, radius in zip(centres, radii):
        w = centre[None, :] - points * np.array([0.0, 0.0, 1.0])   # centre - (0, 0, z)
        b = np.einsum('ij,ij->i', u, w)
        disc = b ** 2 - (np.einsum('ij,ij->i', w, w) - radius ** 2)
        root = np.sqrt(np.maximum(disc, 0.0))
        s_in, s_out = b - root, b + root
        carve = (disc > 0.0) & (s_in < rho) & (rho < s_out)
        out[carve, :2] = u[carve, :2] * s_in[carve, None]
    return out


def _staggered_strip(lower: np.ndarray, upper: np.ndarray, upper_shifted: bool) -> np.ndarray:
    """
    Triangles between two rings of ``n`` vertices each, staggered.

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
    """
    Faces of the staggered UV grid.

    Ring k, slot i is vertex ``1 + k n_theta + i``; vertex 0 is the bottom
    pole and the last vertex the top pole. Rings with ``k - waist`` even use
    the base longitudes, the others the midpoints between consecutive base
    longitudes (see :func:`_vertex_parameters`), so each vertex has six neighbours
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


_JITTER = 0.2    # largest parameter jitter, as a fraction of half the smallest step
_JITTER_SEED = 20240611   # fixed seed: the jitter is random-looking but reproducible


def _vertex_parameters(theta: np.ndarray, t: np.ndarray, waist: int,
                       fixed: Sequence[tuple[int, int]] = ()) -> tuple[np.ndarray, np.ndarray]:
    """
    Longitude and meridian parameter of every grid vertex.

    Parameters
    ----------
    theta : (n_theta,) array, rad
        Base longitudes, increasing in [0, 2 pi).
    t : (n_rings,) array, rad
        Ring meridian parameters, increasing in (0, pi).
    waist : int
        A ring on the base longitudes (fixes the stagger parity).
    fixed : sequence of (ring, slot)
        Vertices kept exactly at their grid parameters (no jitter).

    Returns
    -------
    theta_v, t_v : (n_rings, n_theta) arrays, rad
        Rings of the waist's parity use the base longitudes, the others the
        midpoints ``(theta_i + theta_{i+1}) / 2`` (the stagger). Every vertex
        but the ``fixed`` ones then gets its own small seeded jitter in
        both parameters (at most 20% of half the smallest step, so the grid
        order is kept and every vertex stays on the smooth surface). Without
        it the grid's symmetries (repeated longitudes, the theta -> -theta
        mirror, horizontal rings) make many edges exactly parallel. A
        low-discrepancy sequence (k * golden mod 1) is not enough: its
        additive coincidences keep some edges parallel.

    """
    n_rings, n_theta = t.size, theta.size
    step = np.diff(np.append(theta, theta[0] + 2.0 * np.pi))
    parity = (np.arange(n_rings) - waist) % 2
    theta_v = theta[None, :] + 0.5 * step[None, :] * parity[:, None]
    t_v = np.repeat(t[:, None], n_theta, axis=1)
    t_gap = np.diff(np.concatenate([[0.0], t, [np.pi]])).min()
    rng = np.random.default_rng(_JITTER_SEED)
    theta_v += _JITTER * 0.5 * step.min() * rng.uniform(-1.0, 1.0, theta_v.shape)
    t_v += _JITTER * 0.5 * t_gap * rng.uniform(-1.0, 1.0, t_v.shape)
    for k, i in fixed:
        theta_v[k, i], t_v[k, i] = theta[i], t[k]
    return theta_v, t_v


def _revolution_vertices(profile: RevolutionProfile, theta_v: np.ndarray,
                         t_v: np.ndarray) -> np.ndarray:
    """
    Vertices of the grid: bottom pole, rings in order, top pole.

    Parameters
    ----------
    profile : RevolutionProfile
        The meridian profile ``rho(t), z(t)``.
    theta_v, t_v : (n_rings, n_theta) arrays, rad
        Per-vertex parameters (:func:`_vertex_parameters`).

    Returns
    -------
    (n_rings * n_theta + 2, 3) array, metres
        The poles are exactly ``(0, 0, z(0))`` and ``(0, 0, z(pi))``.

    """
    rho, z = profile.rho_z(t_v.ravel())
    ring_pts = np.stack([rho * np.cos(theta_v.ravel()), rho * np.sin(theta_v.ravel()), z], -1)
    _, poles_z = profile.rho_z(np.array([0.0, np.pi]))
    return np.concatenate([[[0.0, 0.0, poles_z[0]]], ring_pts, [[0.0, 0.0, poles_z[1]]]])


def _uniform_ring_params(profile: RevolutionProfile, n_rings: int) -> np.ndarray:
    """Meridian parameters (n_rings,) of rings equally spaced in arc length."""
    lower_t, lower_s = _meridian_half(profile, upper=False)
    upper_t, upper_s = _meridian_half(profile, upper=True)
    t = np.concatenate([lower_t[::-1], upper_t[1:]])                  # 0 .. pi
    s = np.concatenate([lower_s[-1] - lower_s[::-1], lower_s[-1] + upper_s[1:]])
    targets = np.linspace(0.0, s[-1], n_rings + 2)[1:-1]
    return np.interp(targets, s, t)


def build_revolution(profile: RevolutionProfile, n_theta: int, n_rings: int) -> trimesh.Trimesh:
    """
    Mesh a plain body of revolution about z on a staggered, jittered grid.

    Parameters
    ----------
    profile : RevolutionProfile
        Its meridian must be a simple curve (z need not be monotone here).
    n_theta : int
        Longitudes (>= 3), equally spaced before the jitter.
    n_rings : int
        Rings (>= 1), equally spaced in arc length before the jitter.

    Returns
    -------
    trimesh.Trimesh
        ``n_theta * n_rings + 2`` vertices, ``2 n_theta n_rings`` faces;
        vertex 0 is the bottom pole and the last vertex the top pole, both
        exactly on the z axis.

    """
    theta = 2.0 * np.pi * np.arange(n_theta) / n_theta
    t = _uniform_ring_params(profile, n_rings)
    theta_v, t_v = _vertex_parameters(theta, t, waist=0)
    vertices = _revolution_vertices(profile, theta_v, t_v)
    return _validated(vertices, _revolution_faces(n_rings, n_theta, waist=0))


def build_dimpled_revolution(body: DimpledRevolution, n_theta: int,
                             n_rings: int) -> tuple[trimesh.Trimesh, tuple[int, int]]:
    """
    Mesh a dimpled body of revolution on a graded UV grid.

    Parameters
    ----------
    body : DimpledRevolution
        The body: profile, dimples and grid grading.
    n_theta : int
        Longitudes (even, >= 6); 0 and pi are among them.
    n_rings : int
        Latitude rings between the poles (>= 3); the waist z = 0 is one.

    Returns
    -------
    mesh : trimesh.Trimesh
        ``n_theta * n_rings + 2`` vertices, ``2 * n_theta * n_rings`` faces.
    bottoms : (int, int)
        Vertex indices of the +x and -x dimple bottoms, exactly at
        ``body.bottoms()``.

    Raises
    ------
    ValueError
        If the grid is too coarse for the breakpoints, or a dimple bottom's
        neighbours are not all inside its dimple (the local-minimum proof
        would not apply).

    """
    arrays, bottoms = dimpled_revolution_arrays(body, n_theta, n_rings)
    return _validated(*arrays), bottoms


def dimpled_revolution_arrays(body: DimpledRevolution, n_theta: int,
                              n_rings: int) -> tuple[MeshArrays, tuple[int, int]]:
    """
    Return the arrays of :func:`build_dimpled_revolution` and the bottoms (numpy only).

    Not validated as a mesh (the build does that); the dimple-star check
    runs here, raising ValueError as the build does.
    """
    theta = _theta_grid(body, n_theta)
    t, waist = _ring_params(body, n_rings)
    bottom_slots = [(waist, 0), (waist, n_theta // 2)]         # theta = 0 and pi
    theta_v, t_v = _vertex_parameters(theta, t, waist, fixed=bottom_slots)
    vertices = _revolution_vertices(body.profile, theta_v, t_v)
    carved = _carve(vertices, body.ball_centres(), body.ball_radii())
    bottoms = (1 + waist * n_theta, 1 + waist * n_theta + n_theta // 2)
    carved[list(bottoms)] = body.bottoms()      # exact, free of cos/sin rounding
    mesh = _mesh_arrays(carved, _revolution_faces(n_rings, n_theta, waist))
    _check_dimple_stars(mesh, vertices, bottoms)
    return mesh, bottoms


def _check_dimple_stars(mesh: MeshArrays, uncarved: np.ndarray,
                        bottoms: tuple[int, int]) -> None:
    """
    Check that every neighbour of a dimple bottom has been carved.

    Carved means moved onto the ball, so the bottom's star lies in the ball.
    A neighbour shares an edge, that is a face, with the bottom.
    """
    moved = np.linalg.norm(mesh.vertices - uncarved, axis=1) > 0.0
    for b in bottoms:
        neighbours = np.setdiff1d(mesh.faces[np.any(mesh.faces == b, axis=1)], [b])
        if not np.all(moved[neighbours]):
            raise ValueError('grid too coarse: a dimple bottom has a neighbour outside the dimple')


def _grasp_near(mesh: trimesh.Trimesh | MeshArrays, bottoms: tuple[int, int]) -> Grasp:
    """Demo grasp: on a dimple-wall triangle next to each bottom (10% out)."""
    return tuple(_near_vertex_point(mesh, v, pick) for v, pick in zip(bottoms, (0, -1)))


# Dumbbell: waist radius 2 cm (R_MID (1 - NECK) = 0.04 * 0.5), bulbs ~3.0 and
# ~3.3 cm (the TAPER makes it bottle-like: no z mirror symmetry), 16 cm long.
_DB_HALF_LENGTH = 0.080   # m, poles at z = +-8 cm
_DB_R_MID = 0.040         # m, ellipsoid radius at z = 0 before the neck
_DB_NECK = 0.5            # fractional radius reduction at the waist
_DB_NECK_WIDTH = 0.030    # m, Gaussian width of the neck
_DB_TAPER = 0.12          # radius change over one half-length (bottom bigger)
_DB_N_THETA = 24          # 24 x 14 grid: 338 vertices, 672 faces (paper: 326/648)
_DB_N_RINGS = 14


def _dumbbell_rho_z(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dumbbell meridian: t in [0, pi] -> (rho, z), metres."""
    z = -_DB_HALF_LENGTH * np.cos(t)
    envelope = _DB_R_MID * (1.0 - _DB_TAPER * z / _DB_HALF_LENGTH) * np.sin(t)
    rho = envelope * (1.0 - _DB_NECK * np.exp(-(z / _DB_NECK_WIDTH) ** 2))
    return rho, z


DIMPLED_DUMBBELL = DimpledRevolution(
    profile=RevolutionProfile(_dumbbell_rho_z),
    # Two equal dimples: depth 4 mm, ball radius 2 cm, rim half-angle ~25.8 deg.
    dimples=(Dimple(depth=0.004, ball_radius=0.020), Dimple(depth=0.004, ball_radius=0.020)),
)


def build_dimpled_dumbbell() -> trimesh.Trimesh:
    """Build the bundled dumbbell: 338 vertices, 672 faces."""
    return build_dimpled_revolution(DIMPLED_DUMBBELL, _DB_N_THETA, _DB_N_RINGS)[0]


def dimpled_dumbbell_arrays() -> MeshArrays:
    """Return the arrays of :func:`build_dimpled_dumbbell` (numpy only, not validated)."""
    return dimpled_revolution_arrays(DIMPLED_DUMBBELL, _DB_N_THETA, _DB_N_RINGS)[0]


def _dumbbell_demo(mesh: trimesh.Trimesh | MeshArrays) -> Grasp:
    """Demo grasp of the bundled dumbbell (near the two dimple bottoms)."""
    bottoms = tuple(_vertex_id(mesh, p) for p in DIMPLED_DUMBBELL.bottoms())
    return _grasp_near(mesh, bottoms)


_DUMBBELL_NOTES = f"""\
Dumbbell / bottle-like body of revolution about z, 16 cm long, waist radius
rho_w = 2 cm at z = 0, bulbs ~3.3 cm (lower) and ~3.0 cm (upper) radius.
Two opposite spherical-cap dimples on the waist, on the x axis (depth 4 mm,
ball radius 2 cm, rim half-angle 25.8 deg around the waist, ~1.6 cm up and
down the neck). 338 vertices, 672 faces (24 longitudes x 14 staggered rings
+ 2 poles, graded denser in the dimples, seeded jitter; the paper's
example: 326 / 648). Built as a carved UV grid, so trivially 2-manifold; no
two faces or edges are parallel (1 - |cos| > 1e-8).
Immobilizing grasp: VV node of the dimple-bottom vertices (+-0.016, 0, 0),
  sigma_0 = 2 (rho_w - depth) = 2 (0.020 - 0.004) = {DIMPLED_DUMBBELL.sigma_0:.3f} m (exact).
Strict local minimum (proof): every triangle at a bottom has its corners on
that dimple's sphere, so it lies in the dimple's ball; the unique closest
pair of the two balls (centres on the x axis) is the two bottoms, at
|c1 - c2| - a1 - a2 = sigma_0.
sigma_max: a finger must climb out of its dimple. The polyhedral dimple
(triangles with all corners on the sphere) is a disk around its bottom;
when a finger first leaves its disk the other is still inside its ball, so
d >= min over the disk boundary of the distance to the other ball =
0.03243 m (computed on this mesh): a proved lower bound, > sigma_0, so the
grasp is caged. A dense contact-space sampling gives sigma_max ~= 0.03435
(unchanged from 10 mm to 3 mm sampling: probably a node value): the fingers
leave the dimples sideways around the waist and slide together around the
neck. The neck is a saddle (concave along z, convex around), so without
the dimples the grasp would slip out.
demo_grasp: on a wall triangle of each dimple, 10% of the way from the
bottom vertex; the squeeze must end at the bottom-bottom VV node."""


# ---------------------------------------------------------------------------
# Shared helpers for demo grasps near a vertex
# ---------------------------------------------------------------------------

def _vertex_id(mesh: trimesh.Trimesh | MeshArrays, point: Sequence[float]) -> int:
    """Index of the mesh vertex exactly at ``point`` (3,), metres."""
    hits = np.flatnonzero(np.all(mesh.vertices == np.asarray(point, float), axis=1))
    if hits.size != 1:
        raise RuntimeError(f'expected one vertex at {tuple(point)}, found {hits.size}')
    return int(hits[0])


_NEAR_VERTEX_WEIGHT = 0.8   # barycentric weight of the vertex: 10% towards each other corner


def _near_vertex_point(mesh: trimesh.Trimesh | MeshArrays, vertex: int, pick: int) -> Point:
    """
    Return a point on a face incident to ``vertex``, close to it.

    Parameters
    ----------
    mesh : trimesh.Trimesh or MeshArrays
        The mesh ``vertex`` belongs to.
    vertex : int
        Index of the vertex.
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
    """
    One bundled object.

    Attributes
    ----------
    name : str
    description : str
    build : callable () -> trimesh.Trimesh
        Deterministic generator (a fresh mesh each call).
    demo : callable () -> ((3,), (3,))
        Computes :attr:`demo_grasp` (once, on first use).
    notes : str
        What is known about its caging (hand derivations, expected results).
    build_arrays : callable () -> MeshArrays, optional
        The arrays of ``build()`` with numpy alone; None when only trimesh
        builds the object (convex hulls).

    """

    name: str
    description: str
    build: Callable[[], trimesh.Trimesh]
    demo: Callable[[], Grasp]
    notes: str
    build_arrays: Callable[[], MeshArrays] | None = None

    @functools.cached_property
    def demo_grasp(self) -> Grasp:
        """Two points on the surface (within 1e-9 m), metres; derived on first use."""
        return self.demo()


def _registry() -> dict[str, BundledMesh]:
    """
    Build the registry.

    Demo grasps that depend on the mesh are derived from one build of its
    arrays on first use of :attr:`BundledMesh.demo_grasp` (a few
    milliseconds), not here: importing this module builds no mesh.
    """
    entries = [
        BundledMesh('crossed_grooves', 'block with perpendicular V-grooves on top and bottom '
                    '(edge-edge immobilizing grasp)', CROSSED_GROOVES.build,
                    CROSSED_GROOVES.demo_grasp, _CROSSED_GROOVES_NOTES, CROSSED_GROOVES.arrays),
        BundledMesh('convex_generic', 'generic convex polyhedron, no parallel faces or edges '
                    '(no cage)', build_convex_generic,
                    lambda: _convex_demo(_cached('convex_generic')), _CONVEX_NOTES),
        BundledMesh('pocket_block', 'block with opposite pyramidal pits '
                    '(vertex-vertex immobilizing grasp)', POCKET_BLOCK.build,
                    lambda: POCKET_BLOCK.demo_grasp(_cached_arrays('pocket_block')),
                    _POCKET_BLOCK_NOTES, POCKET_BLOCK.arrays),
        BundledMesh('ring', 'polyhedral torus, 12 x 6 segments (genus 1, no squeezing cage)',
                    build_ring, lambda: _ring_demo(_cached_arrays('ring')), _RING_NOTES,
                    ring_arrays),
        BundledMesh('dimpled_dumbbell', 'dumbbell with two opposite dimples on its neck '
                    '(paper-sized, ~340 vertices)', build_dimpled_dumbbell,
                    lambda: _dumbbell_demo(_cached_arrays('dimpled_dumbbell')), _DUMBBELL_NOTES,
                    dimpled_dumbbell_arrays),
    ]
    return {e.name: e for e in entries}


BUNDLED: dict[str, BundledMesh] = _registry()


# ---------------------------------------------------------------------------
# Multi-piece objects (what procedural generators and convex decompositions
# give): each build returns the pieces as one soup, every piece keeping its
# own vertices. The object pipeline (cage_planner.core.object_pipeline)
# unions them into the solid the planner plans on.
# ---------------------------------------------------------------------------

def build_grooved_pieces(shape: CrossedGrooves = CROSSED_GROOVES) -> trimesh.Trimesh:
    """
    Return the crossed-grooves block as four overlapping convex prisms (VHACD-style).

    Two prisms along x make the top (y <= 0 and y >= 0, sharing the face
    y = 0, each cut by half the top groove), z from -0.005 up; two prisms
    along y make the bottom likewise (sharing x = 0), z up to +0.005. Top and
    bottom overlap in the slab |z| <= 0.005, which no groove reaches (top
    valley at c - h1 = 0.010, bottom at -c + h2 = -0.012). Their union is
    the ``crossed_grooves`` solid.
    """
    a, c = shape.a, shape.c
    w1, w2 = shape.top_half_width, shape.bottom_half_width
    zt, zb, overlap = shape.top_valley_z, shape.bottom_valley_z, 0.005
    pieces = []
    for s in (-1.0, 1.0):
        section = [(s * a, -overlap), (0.0, -overlap), (0.0, zt), (s * w1, c), (s * a, c)]
        pieces.append([(x, y, z) for x in (-a, a) for y, z in section])
        section = [(s * a, overlap), (0.0, overlap), (0.0, zb), (s * w2, -c), (s * a, -c)]
        pieces.append([(x, y, z) for y in (-a, a) for x, z in section])
    import trimesh  # loads on first use (module doc)
    hulls = [trimesh.convex.convex_hull(np.array(p)) for p in pieces]
    return trimesh.util.concatenate(hulls)  # each piece keeps its own vertices


_GROOVED_PIECES_NOTES = f"""\
Four overlapping convex prisms (VHACD-style) whose union is the
crossed_grooves block: two top prisms share the face y = 0, two bottom
prisms share x = 0, and top and bottom overlap in the slab |z| <= 0.005.
Each piece alone is convex and never cages; their union is the block, so
its hand derivation holds: sigma_0 = {CROSSED_GROOVES.sigma_0:.3f} m (EE
grasp of the valley lines), sigma_max = {CROSSED_GROOVES.sigma_max:.3f} m
(a finger climbs over the shallower groove's rim).
"""

#: Multi-piece bundled objects, planned on after the object pipeline's union.
BUNDLED_PIECES: dict[str, BundledMesh] = {
    'grooved_pieces': BundledMesh(
        'grooved_pieces', 'crossed_grooves as four overlapping convex pieces (a convex '
        'decomposition; the pipeline unions them)', build_grooved_pieces,
        CROSSED_GROOVES.demo_grasp, _GROOVED_PIECES_NOTES),
}


def names() -> list[str]:
    """Names of the bundled single-solid meshes, in registry order."""
    return list(BUNDLED)


def piece_names() -> list[str]:
    """Names of the bundled multi-piece objects (:data:`BUNDLED_PIECES`)."""
    return list(BUNDLED_PIECES)


def entry(name: str) -> BundledMesh:
    """
    Return the registry entry of a single-solid or multi-piece bundled object.

    Raises
    ------
    ValueError
        For an unknown name.

    """
    found = BUNDLED.get(name) or BUNDLED_PIECES.get(name)
    if found is None:
        known = ', '.join([*BUNDLED, *BUNDLED_PIECES])
        raise ValueError(f'unknown bundled mesh {name!r}; known: {known}')
    return found


def default_name() -> str:
    """Return the name of the object the main job uses by default."""
    return 'dimpled_dumbbell'


@functools.lru_cache(maxsize=None)
def _cached(name: str) -> trimesh.Trimesh:
    return entry(name).build()


@functools.lru_cache(maxsize=None)
def _cached_arrays(name: str) -> MeshArrays:
    found = entry(name)
    if found.build_arrays is None:
        mesh = _cached(name)
        return _mesh_arrays(mesh.vertices.view(np.ndarray), mesh.faces.view(np.ndarray))
    return found.build_arrays()


def load(name: str) -> trimesh.Trimesh:
    """
    Return a copy of the (cached) bundled mesh ``name`` (a multi-piece soup for
    the names of :func:`piece_names`).

    Raises
    ------
    ValueError
        For an unknown name.

    """
    entry(name)  # raises for an unknown name
    return _cached(name).copy()


def arrays(name: str) -> MeshArrays:
    """
    Return copies of the vertex and face arrays of bundled mesh ``name``.

    Bit for bit ``load(name).vertices`` and ``.faces`` (test/test_bundled_meshes.py),
    built with numpy alone (no trimesh import) for every object with a
    ``build_arrays``; cached.

    Raises
    ------
    ValueError
        For an unknown name.

    """
    entry(name)  # raises for an unknown name
    cached = _cached_arrays(name)
    return MeshArrays(cached.vertices.copy(), cached.faces.copy())
