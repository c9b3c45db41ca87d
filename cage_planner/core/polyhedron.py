"""
The polyhedron model: a validated closed triangle mesh and its feature tables.

The paper (Section II) takes a polyhedron B with convex faces, no interior
cavities, through-holes allowed. Here B is given as a closed, 2-manifold,
consistently outward-wound triangle mesh, and its *faces* are convex
polygons: edge-adjacent coplanar triangles are grouped into strictly convex
polygons (:mod:`polygons`), so the edges inside a flat face and the face's
triangulation are not features. A mesh without coplanar neighbours keeps
the triangle model (each triangle a face; ``is_triangulated``). ``faces``
always holds the triangles (geometry: validation, proximity, ray casts,
markers); the feature tables (``n_faces``, ``edges``, ``face_corners``,
``edge_faces``, ...) are the polygons'.

Features get one global integer id each, so a pair of features is a pair of
ints (see :mod:`cage_planner.core.critical_points`):

* vertex ``i``  -> id ``i``                         for ``0 <= i < n_vertices``
* edge   ``j``  -> id ``n_vertices + j``            for ``0 <= j < n_edges``
* face   ``k``  -> id ``n_vertices + n_edges + k``  for ``0 <= k < n_faces``

Magnitude and frame (issue 9). :meth:`Polyhedron.from_arrays` is the core's
one input boundary: it refuses what is not a real mesh (complex, bool,
object or string arrays, ragged lists, NaN, an extent float64 cannot hold)
and validates on a *unit copy*: centred on the bounding-box centre and
scaled by a power of two to a half-extent in [0.5, 1). Areas, volumes and
the merge grid therefore never overflow, underflow or cancel, and the
answer of every check is the same in every frame and at every scale a
float64 holds.

Planning runs in the *working frame* (:attr:`Polyhedron.frame`,
:attr:`Polyhedron.working`): the user's own coordinates while the
magnitude allows (size within ``2**+-WORKING_BAND`` and the centre within
``WORKING_OFFSET`` half-extents of the origin), else the unit copy;
:func:`~cage_planner.core.planner.plan_cage` maps points and lengths back.
Why not always the unit copy: near-unit, near-origin meshes (every bundled
and bench case) then keep bit-identical answers. Within the band the
closed forms are safe (their largest products are ``size**4``) and the
rounding of absolute coordinates costs at most ``WORKING_OFFSET`` ulps of
the size, far below every tolerance; scaling by a power of two is exact, so
outside the band only the centring rounds (half an ulp of the user's own
coordinates). Frame independence is tested (test/test_fuzz_core.py,
test/test_robust_input.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .exceptions import MeshValidationError
from .limits import never
from .polygons import INPUT_ULPS, merge_coplanar as merge_coplanar_faces, PolygonTable
from .tolerances import TOL, Tolerances

if TYPE_CHECKING:  # trimesh and scipy load lazily (start-up: README, performance)
    from trimesh import Trimesh

#: Largest mesh accepted by default (faces); bigger meshes are refused with
#: a clear error instead of exhausting memory. Callers may raise it.
MAX_FACES = 2_000_000

#: The working frame is the user's own while the size lies within
#: ``2**-WORKING_BAND .. 2**WORKING_BAND`` (module doc).
WORKING_BAND = 30
#: ... and the bounding-box centre within this many half-extents of the origin.
WORKING_OFFSET = 16

VERTEX, EDGE, FACE = 0, 1, 2
KIND_NAMES = ('vertex', 'edge', 'face')


@dataclass(frozen=True)
class Polyhedron:
    """
    A validated polyhedron with its feature tables.

    Build it with :meth:`from_arrays`, :meth:`from_trimesh` or :meth:`load`;
    the constructor trusts its input.

    Attributes
    ----------
    vertices : (nv, 3) float
        Vertex positions (the mesh's length unit, metres for ROS users).
    faces : (nt, 3) int
        Vertex indices of each triangle, counter-clockwise seen from outside.
    tol : Tolerances
        Relative tolerances used with :attr:`scale`.
    polygon_table : PolygonTable or None
        The polygon faces (:mod:`polygons`); None: each triangle is a face.

    """

    vertices: np.ndarray
    faces: np.ndarray
    tol: Tolerances = TOL
    polygon_table: PolygonTable | None = None

    # ------------------------------------------------------------------ build
    @classmethod
    def from_arrays(cls, vertices, faces, tol: Tolerances = TOL,
                    max_faces: int = MAX_FACES, merge_coplanar: bool = True,
                    check=None) -> 'Polyhedron':
        """
        Validate ``(vertices, faces)`` and build the polyhedron.

        Exactly coincident vertices (within ``tol.merge`` of the size) are
        merged, as every STL needs, and unreferenced vertices are dropped;
        everything else that is wrong raises :class:`MeshValidationError`
        naming the problem and where it is. Coplanar triangles become
        convex polygon faces (:mod:`polygons`) unless ``merge_coplanar`` is
        False (the triangle model, e.g. to compare the two).

        Parameters
        ----------
        vertices : (nv, 3) float
            Vertex positions.
        faces : (nf, 3) int
            Vertex indices per triangle.
        tol : Tolerances
            Tolerances of the model (default :data:`TOL`).
        max_faces : int
            Largest mesh accepted (default :data:`MAX_FACES`); more faces
            raise :class:`MeshValidationError`.
        merge_coplanar : bool
            Group coplanar triangles into polygon faces (default True).
        check : callable, optional
            Called as ``check('validate')`` between the checks and every few
            milliseconds of the self-intersection test; what it raises
            propagates (a time limit or a cancel: :mod:`limits`).

        """
        check = never if check is None else check
        vertices, faces = _as_arrays(vertices, faces, max_faces)
        vertices, faces = _merge_and_compact(vertices, faces, tol)
        check('validate')
        unit_frame = Frame.unit(vertices)
        unit = unit_frame.to_working(vertices)   # module doc
        _validate_faces(unit, faces, tol)
        check('validate')
        _validate_closed_manifold(faces, len(vertices))
        check('validate')
        _validate_no_self_intersection(unit, faces, tol, unit_frame, check)
        _validate_volume(unit, faces, tol)
        return cls.prevalidated(vertices, faces, tol, merge_coplanar=merge_coplanar)

    @classmethod
    def prevalidated(cls, vertices, faces, tol: Tolerances = TOL,
                     merge_coplanar: bool = True) -> 'Polyhedron':
        """
        Build from arrays that :meth:`from_arrays` accepted before, without validating again.

        The polygon faces are found again (the same ones: the grouping is a
        function of the arrays). ``vertices`` and ``faces`` are made read-only.
        """
        vertices = np.asarray(vertices, dtype=np.float64)
        faces = np.asarray(faces, dtype=np.int64)
        table = None
        if merge_coplanar:
            frame = Frame.unit(vertices)
            unit = frame.to_working(vertices)
            ulp = np.spacing(np.abs(vertices).max())
            noise = INPUT_ULPS * float(np.ldexp(ulp, frame.exponent))
            edges, _, edge_faces = _triangle_edges(faces)
            table = merge_coplanar_faces(unit, faces, edges, edge_faces, tol, noise)
        vertices.setflags(write=False)
        faces.setflags(write=False)
        return cls(vertices, faces, tol, table)

    @classmethod
    def from_trimesh(cls, mesh: Trimesh, tol: Tolerances = TOL,
                     max_faces: int = MAX_FACES) -> 'Polyhedron':
        """Build from a :class:`trimesh.Trimesh` (its arrays are copied)."""
        return cls.from_arrays(np.array(mesh.vertices), np.array(mesh.faces),
                               tol=tol, max_faces=max_faces)

    @classmethod
    def load(cls, path, tol: Tolerances = TOL,
             max_faces: int = MAX_FACES) -> 'Polyhedron':
        """Load any mesh file trimesh reads (STL, OBJ, PLY, OFF, GLB, ...)."""
        path = Path(path)
        if not path.is_file():
            raise MeshValidationError(f'mesh file not found: {path}')
        import trimesh
        try:
            mesh = trimesh.load_mesh(path, process=False)
        except Exception as exc:  # trimesh raises many types for bad files
            raise MeshValidationError(f'cannot read mesh {path}: {exc}') from exc
        if isinstance(mesh, trimesh.Scene):
            mesh = mesh.to_mesh()
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise MeshValidationError(f'{path} holds no triangle mesh')
        return cls.from_trimesh(mesh, tol=tol, max_faces=max_faces)

    # ------------------------------------------------------------ sizes, ids
    @cached_property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @cached_property
    def n_faces(self) -> int:
        """Return the number of (polygon) faces; ``len(faces)`` counts the triangles."""
        return self.polygons.n_faces

    @property
    def is_triangulated(self) -> bool:
        """Tell whether every face is a triangle of ``faces`` (the triangle model)."""
        return self.polygon_table is None

    @cached_property
    def n_edges(self) -> int:
        return len(self.edges)

    @cached_property
    def n_features(self) -> int:
        return self.n_vertices + self.n_edges + self.n_faces

    @cached_property
    def scale(self) -> float:
        """
        Return the object's size, the unit of every tolerance (:func:`object_size`).

        Twice the largest distance of a vertex from the vertex centroid: the
        same in every frame (the bounding-box diagonal, used before, changes
        by up to sqrt(3) under rotation, and with it every tolerance).
        """
        return object_size(self.vertices)

    @cached_property
    def frame(self) -> 'Frame':
        """Return the working frame, the identity when the magnitude allows (module doc)."""
        return Frame.working(self.vertices)

    @cached_property
    def working(self) -> 'Polyhedron':
        """Return this polyhedron in its working frame (``self`` when that is the identity)."""
        if self.frame.is_identity:
            return self
        vertices = self.frame.to_working(self.vertices)
        vertices.setflags(write=False)
        return Polyhedron(vertices, self.faces, self.tol, self.polygon_table)

    @cached_property
    def plateau_eps(self) -> float:
        """
        Return the opening tolerance ``tol.plateau * scale`` (metres).

        Two openings closer than this are equal: ties and plateaus in the
        squeeze, the search, the closed-list analysis and the enumeration.
        """
        return self.tol.plateau * self.scale

    def feature_kind(self, ids) -> np.ndarray:
        """Kind (VERTEX, EDGE, FACE) of global feature ids, shape of ``ids``."""
        if isinstance(ids, (int, np.integer)):   # one id: no array arithmetic
            return np.int8(self.kind_of(ids))
        ids = np.asarray(ids)
        return (np.asarray(ids >= self.n_vertices, dtype=np.int8)
                + np.asarray(ids >= self.n_vertices + self.n_edges, dtype=np.int8))

    def kind_of(self, fid: int) -> int:
        """Kind (VERTEX, EDGE, FACE) of one global feature id, as an int."""
        fid = int(fid)
        return VERTEX if fid < self.n_vertices else (
            EDGE if fid < self.n_vertices + self.n_edges else FACE)

    def feature_label(self, fid: int) -> str:
        """Human-readable name of one global feature id, e.g. ``"edge 12"``."""
        return f'{KIND_NAMES[self.kind_of(fid)]} {self.local_index(fid)}'

    def local_index(self, fid: int) -> int:
        """Index of a global feature id within its own kind's table."""
        fid = int(fid)
        if fid < self.n_vertices:
            return fid
        if fid < self.n_vertices + self.n_edges:
            return fid - self.n_vertices
        return fid - self.n_vertices - self.n_edges

    # ---------------------------------------------------------- feature tables
    @cached_property
    def polygons(self) -> PolygonTable:
        """Return the faces as CSR corner lists (the triangles themselves when triangulated)."""
        if self.polygon_table is None:
            return PolygonTable.of_triangles(self.faces)
        return self.polygon_table

    @property
    def face_ptr(self) -> np.ndarray:
        """(nf + 1,) int: face f's corners are ``face_corners[face_ptr[f]:face_ptr[f + 1]]``."""
        return self.polygons.ptr

    @property
    def face_corners(self) -> np.ndarray:
        """(s,) int: corner vertex ids of every face, counter-clockwise seen from outside."""
        return self.polygons.corners

    @cached_property
    def face_sizes(self) -> np.ndarray:
        """(nf,) int: number of corners (and of edges) of each face."""
        return self.polygons.sizes

    @property
    def triangle_face(self) -> np.ndarray:
        """(nt,) int: the face each triangle of ``faces`` belongs to."""
        return self.polygons.triangle_face

    def corners_of(self, f: int) -> np.ndarray:
        """Corner vertex ids of face ``f``, counter-clockwise seen from outside."""
        ptr = self.face_ptr
        return self.face_corners[ptr[f]:ptr[f + 1]]

    @cached_property
    def face_corners_padded(self) -> np.ndarray:
        """(nf, k) int: corners per face, short faces padded with their first corner."""
        sizes, ptr = self.face_sizes, self.face_ptr
        width = int(sizes.max())
        slot = np.minimum(np.arange(width)[None, :], sizes[:, None] - 1)
        return self.face_corners[ptr[:-1, None] + slot]

    @cached_property
    def _edge_table(self):
        edges, face_edges, edge_faces = _triangle_edges(self.faces)
        if self.polygon_table is None:
            return edges, face_edges.ravel(), edge_faces
        # the polygon model's edges: the triangle edges between two faces
        side = self.triangle_face[edge_faces]
        real = side[:, 0] != side[:, 1]
        edges = edges[real]
        edge_faces = np.sort(side[real], axis=1)
        nv = self.n_vertices
        key = edges[:, 0] * nv + edges[:, 1]      # ascending (edges are sorted)
        a = self.face_corners
        b = np.roll(a, -1)
        ptr = self.face_ptr
        b[ptr[1:] - 1] = a[ptr[:-1]]              # each face's last corner closes to its first
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        face_edges = np.searchsorted(key, lo * nv + hi)
        return edges, face_edges, edge_faces

    @property
    def edges(self) -> np.ndarray:
        """(ne, 2) int: unique edges, vertex indices sorted ascending."""
        return self._edge_table[0]

    @property
    def face_edge_ids(self) -> np.ndarray:
        """(s,) int: edge index of each face's side from corner k to k + 1 (CSR, as corners)."""
        return self._edge_table[1]

    @property
    def face_edges(self) -> np.ndarray:
        """(nf, 3) int: edge index of face edges (v0v1, v1v2, v2v0); triangle model only."""
        self._require_triangles('face_edges')
        return self._edge_table[1].reshape(-1, 3)

    @property
    def edge_faces(self) -> np.ndarray:
        """(ne, 2) int: the two faces sharing each edge, lower index first."""
        return self._edge_table[2]

    @cached_property
    def vertex_faces(self) -> tuple[np.ndarray, np.ndarray]:
        """CSR incidence vertex -> faces (ascending): ``(indptr (nv+1,), indices)``."""
        corner_vertex = self.face_corners
        order = np.argsort(corner_vertex, kind='stable')
        indptr = np.zeros(self.n_vertices + 1, dtype=np.int64)
        np.cumsum(np.bincount(corner_vertex, minlength=self.n_vertices), out=indptr[1:])
        if self.polygon_table is None:
            return indptr, order // 3
        owner = np.repeat(np.arange(self.n_faces), self.face_sizes)
        return indptr, owner[order]

    @cached_property
    def face_normals(self) -> np.ndarray:
        """(nf, 3) float: outward unit normals (of a polygon: its fan's area-weighted normal)."""
        if self.polygon_table is None:
            tri = self.vertices[self.faces]
            normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            return normal / np.linalg.norm(normal, axis=1, keepdims=True)
        # the fan from corner 0: one cross product per corner k = 1 .. size - 2
        ptr, corners, x = self.face_ptr, self.face_corners, self.vertices
        owner = np.repeat(np.arange(self.n_faces), self.face_sizes)
        slot = np.arange(len(corners))
        inner = (slot > ptr[owner]) & (slot < ptr[owner + 1] - 1)
        first = x[corners[ptr[owner[inner]]]]
        fan = np.cross(x[corners[slot[inner]]] - first, x[corners[slot[inner] + 1]] - first)
        normal = np.add.reduceat(fan, ptr[:-1] - 2 * np.arange(self.n_faces), axis=0)
        return normal / np.linalg.norm(normal, axis=1, keepdims=True)

    @cached_property
    def face_closure(self) -> np.ndarray:
        """
        (nf, 7) int: global ids of each face's closure (triangle model only).

        Its three vertices, its three edges and the face itself: the features
        whose products make up the boundary cells of a polychoron P_ij
        (Definition 3; DESIGN.md section 2). :meth:`closure` serves any model.
        """
        self._require_triangles('face_closure')
        nv, ne = self.n_vertices, self.n_edges
        return np.hstack([
            self.faces,
            self.face_edges + nv,
            (np.arange(self.n_faces) + nv + ne)[:, None],
        ]).astype(np.int64)

    def closure(self, faces) -> np.ndarray:
        """
        Sorted global ids of every feature in the closure of ``faces``.

        A face's closure is its corners, its edges and itself: the features
        whose products make up the boundary cells of a polychoron P_ij
        (Definition 3; DESIGN.md section 2).
        """
        faces = np.atleast_1d(np.asarray(faces, dtype=np.int64))
        if self.polygon_table is None:
            return np.unique(self.face_closure[faces])
        ptr, nv = self.face_ptr, self.n_vertices
        slots = np.concatenate([np.arange(ptr[f], ptr[f + 1]) for f in faces.tolist()])
        return np.unique(np.concatenate([self.face_corners[slots], self.face_edge_ids[slots] + nv,
                                         faces + nv + self.n_edges]))

    def derived(self, name: str, build):
        """
        Return ``build(self)``, computed once per polyhedron and kept under ``name``.

        For tables other modules derive from the (immutable) polyhedron, e.g.
        the caging graph's packed face constants: every graph of one object
        (one per request) then shares them.
        """
        value = self.__dict__.get(name)
        if value is None:
            value = self.__dict__[name] = build(self)
        return value

    def _require_triangles(self, name: str) -> None:
        if self.polygon_table is not None:
            raise ValueError(f'{name} is a table of the triangle model; this polyhedron has '
                             'polygon faces (use face_corners / face_edge_ids / closure)')

    def incident_faces(self, fid: int) -> np.ndarray:
        """Face indices whose closure contains global feature ``fid``."""
        fid = int(fid)
        nv, ne = self.n_vertices, self.n_edges
        if fid < nv:
            indptr, indices = self.vertex_faces
            return indices[indptr[fid]:indptr[fid + 1]]
        if fid < nv + ne:
            return self.edge_faces[fid - nv]
        return np.array([fid - nv - ne])

    def star_closure(self, fid: int) -> np.ndarray:
        """
        Sorted global ids of every feature in the closure of the faces at ``fid``.

        Node (a, b) lies on polychoron P_ij for every face i at a and j at b,
        so its neighbours are the nodes built from ``star_closure(a) x
        star_closure(b)`` (Definition 9, EDGES).
        """
        return self.closure(self.incident_faces(fid))

    @cached_property
    def geometry(self) -> 'GeometryTables':
        """Per-edge and per-face constants of the closed forms (computed once)."""
        return GeometryTables.of(self)

    @cached_property
    def trimesh(self) -> Trimesh:
        """Return a trimesh view for proximity queries and ray casts (not processed)."""
        import trimesh
        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    def transformed(self, matrix) -> 'Polyhedron':
        """Return this polyhedron moved by a 4x4 similarity transform (no mirroring)."""
        matrix = np.asarray(matrix, dtype=np.float64)
        points = self.vertices @ matrix[:3, :3].T + matrix[:3, 3]
        return Polyhedron.from_arrays(points, self.faces, tol=self.tol,
                                      merge_coplanar=self.polygon_table is not None)


@dataclass(frozen=True)
class Frame:
    """
    A similarity to the working frame: ``working = (user - offset) * 2**exponent``.

    Attributes
    ----------
    offset : (3,) float
        The user-frame point that maps to the origin.
    exponent : int
        Power of two applied after the shift (exact in floating point).

    """

    offset: np.ndarray
    exponent: int

    @classmethod
    def unit(cls, vertices) -> 'Frame':
        """Centre on the bounding box and scale its half-extent into [0.5, 1)."""
        low, high = vertices.min(axis=0), vertices.max(axis=0)
        half = float((0.5 * high - 0.5 * low).max())   # halves: never overflows
        return cls(0.5 * low + 0.5 * high, -int(np.frexp(half)[1]))

    @classmethod
    def working(cls, vertices) -> 'Frame':
        """Identity when the magnitude allows, else :meth:`unit` (module doc)."""
        unit = cls.unit(vertices)
        if (abs(unit.exponent) <= WORKING_BAND
                and np.abs(unit.offset).max() <= np.ldexp(WORKING_OFFSET, -unit.exponent)):
            return cls(np.zeros(3), 0)
        return unit

    @property
    def is_identity(self) -> bool:
        return self.exponent == 0 and not self.offset.any()

    def to_working(self, points) -> np.ndarray:
        """Map user-frame points (..., 3) to the working frame."""
        if self.is_identity:
            return np.asarray(points, dtype=np.float64)
        return np.ldexp(np.asarray(points, dtype=np.float64) - self.offset, self.exponent)

    def to_user(self, points) -> np.ndarray:
        """Map working-frame points (..., 3) back to the user's frame."""
        if self.is_identity:
            return np.asarray(points, dtype=np.float64)
        return np.ldexp(np.asarray(points, dtype=np.float64), -self.exponent) + self.offset

    def length_to_user(self, length):
        """Map working-frame lengths (openings, sigmas) back (exact)."""
        return np.ldexp(length, -self.exponent)


@dataclass(frozen=True)
class GeometryTables:
    """
    Constants the closed forms of :mod:`critical_points` reuse.

    Attributes
    ----------
    edge_start, edge_vector : (ne, 3) float
        ``a`` and ``b - a`` of each edge (a = lower vertex index).
    edge_length2, edge_inv_length2 : (ne,) float
        ``|b - a|^2`` and its inverse.
    face_origin, face_e0, face_e1 : (nf, 3) float
        ``v0``, ``v1 - v0``, ``v2 - v0`` of each face.
    face_g00, face_g01, face_g11, face_inv_det : (nf,) float
        Gram matrix entries of (e0, e1) and ``1 / (g00 g11 - g01^2)``
        (v0, v1, v2: a face's first three corners).
    corner_inward : (s,) float or None
        Polygon faces only (None for the triangle model): per face edge k
        (corner k to k + 1, CSR as ``Polyhedron.face_corners``), the unit
        in-plane normal pointing into the face, shape (s, 3).
    corner_width : (s,) float or None
        ... and the face's width across that edge (its farthest corner's
        distance from the edge line): a point is strictly inside the face
        when its distance from every edge line exceeds ``tol.interior``
        times the width there (for a triangle: every barycentric coordinate).

    """

    edge_start: np.ndarray
    edge_vector: np.ndarray
    edge_length2: np.ndarray
    edge_inv_length2: np.ndarray
    face_origin: np.ndarray
    face_e0: np.ndarray
    face_e1: np.ndarray
    face_g00: np.ndarray
    face_g01: np.ndarray
    face_g11: np.ndarray
    face_inv_det: np.ndarray
    corner_inward: np.ndarray | None = None
    corner_width: np.ndarray | None = None

    @classmethod
    def of(cls, poly: 'Polyhedron') -> 'GeometryTables':
        start = poly.vertices[poly.edges[:, 0]]
        vector = poly.vertices[poly.edges[:, 1]] - start
        length2 = (vector * vector).sum(axis=1)
        corners = poly.faces if poly.is_triangulated else poly.face_corners_padded[:, :3]
        tri = poly.vertices[corners]
        e0 = tri[:, 1] - tri[:, 0]
        e1 = tri[:, 2] - tri[:, 0]
        g00 = (e0 * e0).sum(axis=1)
        g01 = (e0 * e1).sum(axis=1)
        g11 = (e1 * e1).sum(axis=1)
        inward = width = None
        if not poly.is_triangulated:
            inward, width = _inward_normals(poly)
        # faces are validated non-degenerate, so the determinant is positive
        return cls(start, vector, length2, 1.0 / length2, tri[:, 0].copy(), e0, e1,
                   g00, g01, g11, 1.0 / (g00 * g11 - g01 * g01), inward, width)


def _inward_normals(poly: 'Polyhedron') -> tuple[np.ndarray, np.ndarray]:
    """Per face edge: unit in-plane normal into the face, and the face's width across it."""
    ptr, corners, sizes = poly.face_ptr, poly.face_corners, poly.face_sizes
    owner = np.repeat(np.arange(poly.n_faces), sizes)
    a = poly.vertices[corners]
    following = np.arange(len(corners)) + 1
    following[ptr[1:] - 1] = ptr[:-1]
    along = poly.vertices[corners[following]] - a
    inward = np.cross(poly.face_normals[owner], along)
    inward /= np.linalg.norm(inward, axis=1, keepdims=True)
    width = np.zeros(len(corners))
    first, size = ptr[owner], sizes[owner]
    for j in range(3):       # O(s) memory: one corner of every face at a time
        other = poly.vertices[corners[first + j]]
        np.maximum(width, ((other - a) * inward).sum(axis=1), out=width)
    for j in range(3, int(sizes.max())):    # the further corners, of the faces that have them
        more = np.flatnonzero(size > j)
        other = poly.vertices[corners[first[more] + j]]
        width[more] = np.maximum(width[more], ((other - a[more]) * inward[more]).sum(axis=1))
    return inward, width


def _triangle_edges(faces):
    """
    Edge table of a triangle mesh: ``(edges (ne, 2), face_edges (nt, 3), edge_faces (ne, 2))``.

    Edges are sorted vertex pairs in sorted order; face edges are (v0v1,
    v1v2, v2v0); the two triangles of an edge come in ascending order.
    """
    sorted_edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, first, inverse = _unique_rows(sorted_edges, return_index=True, return_inverse=True)
    edges = sorted_edges[first]   # np.unique(sorted_edges, axis=0), its rows' order
    inverse = inverse.ravel()
    face_edges = inverse.reshape(-1, 3)
    order = np.argsort(inverse, kind='stable')
    edge_faces = (order // 3).reshape(-1, 2)
    return edges, face_edges, edge_faces


# ---------------------------------------------------------------- validation
def _as_arrays(vertices, faces, max_faces):
    vertices = _numeric_array(vertices, 'vertices', 'fiu')
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise MeshValidationError(f'vertices must be (n, 3), got shape {vertices.shape}')
    vertices = vertices.astype(np.float64)
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise MeshValidationError(
            f'{int(bad.sum())} vertices have NaN or infinite coordinates '
            f'(first: vertex {int(np.flatnonzero(bad)[0])})')
    faces_in = _numeric_array(faces, 'faces', 'fiu')
    if faces_in.ndim != 2 or faces_in.shape[1] != 3:
        raise MeshValidationError(f'faces must be (m, 3) triangles, got shape {faces_in.shape}')
    if faces_in.size and not np.issubdtype(faces_in.dtype, np.integer):
        if not np.all(np.isfinite(faces_in)) or np.any(faces_in != np.round(faces_in)):
            raise MeshValidationError('face indices must be integers')
        if np.abs(faces_in).max() >= 2.0 ** 62:
            raise MeshValidationError('face indices are too large for int64')
    faces = faces_in.astype(np.int64)
    if len(faces) < 4:
        raise MeshValidationError(f'a closed polyhedron needs at least 4 faces, got {len(faces)}')
    if len(faces) > max_faces:
        raise MeshValidationError(
            f'mesh has {len(faces)} faces, more than the limit of {max_faces}; '
            'decimate it or raise max_faces')
    out = (faces < 0) | (faces >= len(vertices))
    if out.any():
        row = int(np.flatnonzero(out.any(axis=1))[0])
        raise MeshValidationError(
            f'face {row} indexes a vertex outside 0..{len(vertices) - 1}: {faces[row].tolist()}')
    return vertices, faces


def _numeric_array(values, name, kinds):
    """
    Return ``values`` as an array of a real numeric dtype kind in ``kinds``.

    Refuses ragged nesting, and complex, bool, object (e.g. Fraction, None),
    string and other dtypes, with a :class:`MeshValidationError` naming the
    dtype: a silent cast would drop imaginary parts or turn True into 1.
    """
    try:
        array = np.asarray(values)
    except (TypeError, ValueError) as exc:   # ragged nesting, unconvertible objects
        raise MeshValidationError(f'{name} are not a regular numeric array: {exc}') from exc
    if array.dtype.kind not in kinds:
        raise MeshValidationError(
            f'{name} must be real numbers (float or int), got dtype {array.dtype} '
            f'(kind {array.dtype.kind!r})')
    return array


def object_size(vertices) -> float:
    """
    Return the size of an object: twice the largest distance of a vertex from the vertex centroid.

    The unit of every tolerance (:attr:`Polyhedron.scale`). Rigid-motion
    invariant, unlike the bounding-box diagonal (up to sqrt(3) larger in
    some rotations); between the diameter and twice it, and equal to the
    bounding-box diagonal for a box whose corners are its vertices' extreme
    points and whose vertices are centred. Measured on the unit copy
    (module doc), so it neither overflows nor underflows.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    frame = Frame.unit(vertices)
    return float(frame.length_to_user(_size(frame.to_working(vertices))))


def _size(unit) -> float:
    """
    Size of a unit copy (:func:`object_size` before the scaling back).

    It does not change under rotation, so a mesh is accepted or refused the
    same way in every frame.
    """
    return 2.0 * float(np.linalg.norm(unit - unit.mean(axis=0), axis=1).max())


def _merge_and_compact(vertices, faces, tol):
    """
    Drop unreferenced vertices and merge coincident ones (STL-style input).

    Unreferenced vertices go first, so a stray vertex far away changes
    neither the size nor the merges. Vertices closer than ``tol.merge`` of
    the size (:func:`_size`, rotation-invariant; on the unit copy, module
    doc) are merged, chains of such pairs into one vertex.
    """
    used = np.zeros(len(vertices), dtype=bool)
    used[faces.ravel()] = True
    remap = np.cumsum(used) - 1
    vertices, faces = vertices[used], remap[faces]
    if not (vertices.max(axis=0) > vertices.min(axis=0)).any():
        raise MeshValidationError('all vertices coincide: the mesh has no extent')
    from scipy.sparse import coo_matrix  # scipy loads lazily (README, performance)
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree
    unit = Frame.unit(vertices).to_working(vertices)
    scale = _size(unit)
    # pairs within the merge distance, joined transitively; a distance test
    # (unlike a rounding grid) gives the same merges in every frame
    pairs = cKDTree(unit).query_pairs(tol.merge * scale, output_type='ndarray')
    if not len(pairs):
        return vertices, faces
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])),
                       shape=(len(unit), len(unit)))
    label = connected_components(graph, directed=False)[1]
    _, first, inverse = np.unique(label, return_index=True, return_inverse=True)
    # number merged vertices in order of first occurrence, so a mesh without
    # duplicates keeps its own vertex numbering
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    faces = rank[inverse.ravel()][faces]
    return vertices[first[order]].copy(), faces


def _unique_rows(rows, **options):
    """
    ``np.unique(rows, axis=0, **options)`` for rows of non-negative ints, faster.

    Each row becomes one int64 key in the same (lexicographic) order when
    they fit, and ``np.unique`` of 1-D keys is several times quicker than
    its row mode (0.05 s against 0.3 s for a million edges): the first
    indices, inverse and counts are the same. Keys are not returned.
    """
    base = int(rows.max()) + 1 if rows.size else 1
    if base ** rows.shape[1] >= 2 ** 62:
        return (None,) + tuple(np.unique(rows, axis=0, **options)[1:])
    key = np.zeros(len(rows), dtype=np.int64)
    for column in rows.T:
        key = key * base + column
    return (None,) + tuple(np.unique(key, **options)[1:])


def _validate_faces(vertices, faces, tol):
    repeated = ((faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2])
                | (faces[:, 2] == faces[:, 0]))
    if repeated.any():
        raise MeshValidationError(
            f'{int(repeated.sum())} degenerate faces repeat a vertex '
            f'(first: face {int(np.flatnonzero(repeated)[0])})')
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    scale = _size(vertices)
    thin = area <= tol.area * scale ** 2
    if thin.any():
        raise MeshValidationError(
            f'{int(thin.sum())} faces have (near-)zero area '
            f'(first: face {int(np.flatnonzero(thin)[0])}, area {area[thin][0] / scale ** 2:.3g} '
            'of the size squared)')
    _, index, counts = _unique_rows(np.sort(faces, axis=1), return_index=True,
                                    return_counts=True)
    if (counts > 1).any():
        raise MeshValidationError(
            f'{int((counts > 1).sum())} faces are duplicated '
            f'(first: face {int(index[counts > 1][0])})')


def _validate_closed_manifold(faces, n_vertices):
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    _, d_index, d_counts = _unique_rows(directed, return_index=True, return_counts=True)
    undirected = np.sort(directed, axis=1)
    _, u_index, u_counts = _unique_rows(undirected, return_index=True, return_counts=True)
    if (u_counts != 2).any():
        bad = u_counts != 2
        edge = undirected[u_index[bad][0]]
        raise MeshValidationError(
            f'mesh is not a closed 2-manifold: {int(bad.sum())} edges are shared by '
            f'a number of faces other than 2 (first: edge {edge.tolist()} in '
            f'{int(u_counts[bad][0])} faces, near face {int(u_index[bad][0] // 3)})')
    if (d_counts > 1).any():
        edge = directed[d_index[d_counts > 1][0]]
        raise MeshValidationError(
            f'inconsistent winding: {int((d_counts > 1).sum())} edges are traversed '
            f'twice in the same direction (first: {edge.tolist()}, near face '
            f'{int(d_index[d_counts > 1][0] // 3)})')
    # Vertex manifoldness: the corners (face, vertex) around a vertex must form
    # one fan. Two corners of the same vertex are joined when their faces share
    # an edge through that vertex; a bow-tie vertex leaves two fans.
    n_faces = len(faces)
    corner = np.arange(3 * n_faces).reshape(-1, 3)
    # directed edge (a -> b) of face f at corner slots (i, i+1); its twin (b -> a)
    # lies in the neighbouring face. Join corner(f, a) with the twin's corner at a.
    slot_a = corner.ravel()
    slot_b = corner[:, [1, 2, 0]].ravel()
    key = directed[:, 0] * n_vertices + directed[:, 1]
    twin_key = directed[:, 1] * n_vertices + directed[:, 0]
    order = np.argsort(key)
    twin = order[np.searchsorted(key[order], twin_key)]
    # corner of vertex a in this face joins the corner of a in the twin face (slot_b of twin)
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    rows = np.concatenate([slot_a, slot_b])
    cols = np.concatenate([slot_b[twin], slot_a[twin]])
    graph = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)),
                       shape=(3 * n_faces, 3 * n_faces))
    n_fans, _ = connected_components(graph, directed=False)
    if n_fans != n_vertices:
        raise MeshValidationError(
            f'mesh is not a 2-manifold: {n_fans - n_vertices} vertices join '
            'separate fans of faces (bow-tie vertices)')


def _validate_volume(vertices, faces, tol):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    n_faces = len(faces)
    edge_faces = np.argsort(
        _unique_rows(np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1),
                     return_inverse=True)[1].ravel(), kind='stable').reshape(-1, 2) // 3
    adjacency = coo_matrix((np.ones(len(edge_faces)), (edge_faces[:, 0], edge_faces[:, 1])),
                           shape=(n_faces, n_faces))
    n_parts, label = connected_components(adjacency, directed=False)
    if n_parts != 1:
        raise MeshValidationError(
            f'mesh has {n_parts} separate shells; the caging model takes one '
            'polyhedron (split the mesh and plan for each body)')
    tri = vertices[faces]
    signed = np.einsum('ij,ij->i', tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
    volume = np.bincount(label, weights=signed, minlength=n_parts)
    scale = _size(vertices)
    if volume[0] <= tol.volume * scale ** 3:
        raise MeshValidationError(
            f'mesh has non-positive volume ({volume[0] / scale ** 3:.3g} of the size cubed): '
            'its faces are wound inward (an inside-out mesh); flip the winding')


#: Face pairs tested per block by the self-intersection test (bounds its
#: memory; about 20 ms of work, so a check runs every few milliseconds).
_PAIR_BLOCK = 20_000
#: Faces whose R-tree queries run in one block (about 40 ms of work).
_QUERY_BLOCK = 4_000


def _validate_no_self_intersection(vertices, faces, tol, frame, check=never):
    """
    Refuse a mesh two of whose faces cross (a self-intersecting surface).

    Broad phase: an R-tree of the faces' bounding boxes. Narrow phase, for
    pairs sharing no edge: the interval test of Moller (1997), "A fast
    triangle-triangle intersection test": each face's chord on the line
    where the two planes meet; the faces cross when the chords overlap by
    more than ``tol.intersect * scale`` and each has vertices strictly on
    both sides of the other's plane. Vertices that close to the other plane
    are on it, so faces that merely touch pass. Coplanar pairs are not
    tested (duplicate faces are refused earlier; an overlap of coplanar faces
    that share no edge goes undetected).

    Frame independence: every quantity decided on is rigid-motion invariant
    (heights over planes, chord overlaps along the common line, ``scale``
    the rotation-invariant :func:`_size`), with the one tolerance
    ``tol.intersect``. A vertex the two faces share lies on both planes by
    topology and gets height exactly 0: computed, its height over a sliver's
    plane (a face with a 1e-9 edge, whose plane a rounding of the input by
    1e-16 tilts by 1e-7) would be rounding noise of the tolerance's order,
    and the verdict would flip under a rotation (bench/fuzz_core.py).
    """
    import rtree.index  # loads lazily (README, performance)
    eps = tol.intersect * _size(vertices)
    tri = vertices[faces]
    low, high = tri.min(axis=1), tri.max(axis=1)
    properties = rtree.index.Property()
    properties.dimension = 3
    tree = rtree.index.Index((np.arange(len(tri), dtype=np.int64), low, high),
                             properties=properties, interleaved=True)   # bulk load
    check('validate')
    # faces block by block, in order: the first crossing named is the same
    # pair as with one query of all faces
    for row in range(0, len(tri), _QUERY_BLOCK):
        rows = slice(row, row + _QUERY_BLOCK)
        hits, counts = tree.intersection_v(low[rows], high[rows])
        hits = hits.astype(np.int64)
        first = np.repeat(np.arange(row, min(row + _QUERY_BLOCK, len(tri))),
                          counts.astype(np.int64))
        keep = first < hits
        first, second = first[keep], hits[keep]
        shared = (faces[first][:, :, None] == faces[second][:, None, :]).sum(axis=(1, 2))
        first, second = first[shared < 2], second[shared < 2]
        check('validate')
        for start in range(0, len(first), _PAIR_BLOCK):
            i = first[start:start + _PAIR_BLOCK]
            j = second[start:start + _PAIR_BLOCK]
            same = faces[i][:, :, None] == faces[j][:, None, :]   # (m, 3, 3): shared vertex
            crossing, where = _faces_cross(tri[i], tri[j], eps, same.any(axis=2),
                                           same.any(axis=1))
            if crossing.any():
                k = int(np.flatnonzero(crossing)[0])
                total = int(crossing.sum())
                more = start + _PAIR_BLOCK < len(first) or row + _QUERY_BLOCK < len(tri)
                point = frame.to_user(where[k])
                raise MeshValidationError(   # "+": pairs after this block are untested
                    f'mesh intersects itself: {total}{"+" if more else ""} pairs '
                    f'of faces cross (first: faces {int(i[k])} and {int(j[k])}, near '
                    f'{point.tolist()}); the caging model needs a surface without '
                    'self-intersections')
            check('validate')


def _faces_cross(a, b, eps, a_shared=None, b_shared=None):
    """
    Whether triangles ``a[k]`` and ``b[k]`` cross, and a point of the crossing.

    Parameters
    ----------
    a, b : (m, 3, 3) float
        The two triangles of each pair.
    eps : float
        Distance to a plane below which a vertex is on it; chord overlap
        needed to cross.
    a_shared, b_shared : (m, 3) bool, optional
        Vertices of ``a`` (of ``b``) that are also vertices of the other
        triangle: on its plane exactly (height 0, not computed).

    Returns
    -------
    crossing : (m,) bool
    where : (m, 3) float
        Midpoint of the chords' overlap (meaningful where ``crossing``).

    """
    def unit_normal(t):
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    def heights(t, origin, normal, shared):
        h = np.einsum('mvk,mk->mv', t - origin[:, None], normal)
        h[np.abs(h) <= eps] = 0.0
        if shared is not None:
            h[shared] = 0.0
        return h

    na, nb = unit_normal(a), unit_normal(b)
    origin = a[:, 0]
    hb = heights(b, origin, na, b_shared)   # b's vertices over a's plane
    ha = heights(a, b[:, 0], nb, a_shared)  # a's vertices over b's plane
    line = np.cross(na, nb)
    length = np.linalg.norm(line, axis=1)
    # each face must have vertices strictly on both sides of the other's plane:
    # a face resting on another along an edge or at a vertex touches it only
    # (where a closed surface does pass through, a neighbouring pair straddles)
    straddle = (((hb > 0).any(axis=1) & (hb < 0).any(axis=1))
                & ((ha > 0).any(axis=1) & (ha < 0).any(axis=1)))
    candidate = straddle & (length > eps)
    line = line / np.where(length > 0, length, 1.0)[:, None]

    def chord(t, h):
        s = np.einsum('mvk,mk->mv', t - origin[:, None], line)   # along the line
        lo = np.where(h == 0, s, np.inf).min(axis=1)
        hi = np.where(h == 0, s, -np.inf).max(axis=1)
        for u, v in ((0, 1), (1, 2), (2, 0)):
            across = h[:, u] * h[:, v] < 0
            with np.errstate(invalid='ignore', divide='ignore'):
                cut = s[:, u] + (s[:, v] - s[:, u]) * h[:, u] / (h[:, u] - h[:, v])
            lo = np.where(across, np.minimum(lo, cut), lo)
            hi = np.where(across, np.maximum(hi, cut), hi)
        return lo, hi

    lo_a, hi_a = chord(a, ha)
    lo_b, hi_b = chord(b, hb)
    lo, hi = np.maximum(lo_a, lo_b), np.minimum(hi_a, hi_b)
    crossing = candidate & (hi - lo > eps)
    # a point of both planes on the line: origin + offset within a's plane
    with np.errstate(invalid='ignore'):
        middle = 0.5 * (lo + hi)
    base = _plane_line_point(origin, na, b[:, 0], nb, line)
    where = base + np.where(crossing, middle, 0.0)[:, None] * line
    return crossing, where


def _plane_line_point(pa, na, pb, nb, line):
    """Return a point of the line where planes (pa, na) and (pb, nb) meet, nearest ``pa``."""
    # solve for x = pa + alpha na' where na' in a's plane, perpendicular to the line
    across = np.cross(line, na)               # in a's plane, perpendicular to the line
    with np.errstate(invalid='ignore', divide='ignore'):
        alpha = np.einsum('mk,mk->m', pb - pa, nb) / np.einsum('mk,mk->m', across, nb)
    base = pa + np.nan_to_num(alpha)[:, None] * across
    # project so the line parameter is measured from pa, as in _faces_cross
    return base - np.einsum('mk,mk->m', base - pa, line)[:, None] * line
