"""
The polyhedron model: a validated closed triangle mesh and its feature tables.

The paper (Section II) takes a polyhedron B with convex faces, no interior
cavities, through-holes allowed. Here B is a closed, 2-manifold, consistently
outward-wound triangle mesh; triangles are convex, so they are the faces.

Features get one global integer id each, so a pair of features is a pair of
ints (see :mod:`cage_planner.core.critical_points`):

* vertex ``i``  -> id ``i``                         for ``0 <= i < n_vertices``
* edge   ``j``  -> id ``n_vertices + j``            for ``0 <= j < n_edges``
* face   ``k``  -> id ``n_vertices + n_edges + k``  for ``0 <= k < n_faces``
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .exceptions import MeshValidationError
from .tolerances import TOL, Tolerances

if TYPE_CHECKING:  # trimesh and scipy load lazily (start-up: README, performance)
    from trimesh import Trimesh

#: Largest mesh accepted by default (faces); bigger meshes are refused with
#: a clear error instead of exhausting memory. Callers may raise it.
MAX_FACES = 2_000_000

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
    faces : (nf, 3) int
        Vertex indices of each triangle, counter-clockwise seen from outside.
    tol : Tolerances
        Relative tolerances used with :attr:`scale`.

    """

    vertices: np.ndarray
    faces: np.ndarray
    tol: Tolerances = TOL

    # ------------------------------------------------------------------ build
    @classmethod
    def from_arrays(cls, vertices, faces, tol: Tolerances = TOL,
                    max_faces: int = MAX_FACES) -> 'Polyhedron':
        """
        Validate ``(vertices, faces)`` and build the polyhedron.

        Exactly coincident vertices (within ``tol.merge`` of the size) are
        merged, as every STL needs, and unreferenced vertices are dropped;
        everything else that is wrong raises :class:`MeshValidationError`
        naming the problem and where it is.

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

        """
        vertices, faces = _as_arrays(vertices, faces, max_faces)
        vertices, faces = _merge_and_compact(vertices, faces, tol)
        _validate_faces(vertices, faces, tol)
        _validate_closed_manifold(faces, len(vertices))
        _validate_volume(vertices, faces, tol)
        vertices.setflags(write=False)
        faces.setflags(write=False)
        return cls(vertices, faces, tol)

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
    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    @property
    def n_edges(self) -> int:
        return len(self.edges)

    @property
    def n_features(self) -> int:
        return self.n_vertices + self.n_edges + self.n_faces

    @cached_property
    def scale(self) -> float:
        """Length of the bounding-box diagonal (the unit of every tolerance)."""
        return float(np.linalg.norm(np.ptp(self.vertices, axis=0)))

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
        ids = np.asarray(ids)
        return (np.asarray(ids >= self.n_vertices, dtype=np.int8)
                + np.asarray(ids >= self.n_vertices + self.n_edges, dtype=np.int8))

    def feature_label(self, fid: int) -> str:
        """Human-readable name of one global feature id, e.g. ``"edge 12"``."""
        kind = int(self.feature_kind(fid))
        return f'{KIND_NAMES[kind]} {self.local_index(fid)}'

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
    def _edge_table(self):
        sorted_edges = np.sort(self.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        edges, inverse = np.unique(sorted_edges, axis=0, return_inverse=True)
        face_edges = inverse.reshape(-1, 3)
        order = np.argsort(inverse, kind='stable')
        edge_faces = (order // 3).reshape(-1, 2)
        return edges, face_edges, edge_faces

    @property
    def edges(self) -> np.ndarray:
        """(ne, 2) int: unique edges, vertex indices sorted ascending."""
        return self._edge_table[0]

    @property
    def face_edges(self) -> np.ndarray:
        """(nf, 3) int: edge index of face edges (v0v1, v1v2, v2v0)."""
        return self._edge_table[1]

    @property
    def edge_faces(self) -> np.ndarray:
        """(ne, 2) int: the two faces sharing each edge."""
        return self._edge_table[2]

    @cached_property
    def vertex_faces(self) -> tuple[np.ndarray, np.ndarray]:
        """CSR incidence vertex -> faces: ``(indptr (nv+1,), indices)``."""
        corner_vertex = self.faces.ravel()
        order = np.argsort(corner_vertex, kind='stable')
        indptr = np.zeros(self.n_vertices + 1, dtype=np.int64)
        np.cumsum(np.bincount(corner_vertex, minlength=self.n_vertices), out=indptr[1:])
        return indptr, order // 3

    @cached_property
    def face_normals(self) -> np.ndarray:
        """(nf, 3) float: outward unit normals."""
        tri = self.vertices[self.faces]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        return normal / np.linalg.norm(normal, axis=1, keepdims=True)

    @cached_property
    def face_closure(self) -> np.ndarray:
        """
        (nf, 7) int: global ids of each face's closure.

        Its three vertices, its three edges and the face itself: the features
        whose products make up the boundary cells of a polychoron P_ij
        (Definition 3; DESIGN.md section 2).
        """
        nv, ne = self.n_vertices, self.n_edges
        return np.hstack([
            self.faces,
            self.face_edges + nv,
            (np.arange(self.n_faces) + nv + ne)[:, None],
        ]).astype(np.int64)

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
        return np.unique(self.face_closure[self.incident_faces(fid)])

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
        return Polyhedron.from_arrays(points, self.faces, tol=self.tol)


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
        Gram matrix entries of (e0, e1) and ``1 / (g00 g11 - g01^2)``.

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

    @classmethod
    def of(cls, poly: 'Polyhedron') -> 'GeometryTables':
        start = poly.vertices[poly.edges[:, 0]]
        vector = poly.vertices[poly.edges[:, 1]] - start
        length2 = (vector * vector).sum(axis=1)
        tri = poly.vertices[poly.faces]
        e0 = tri[:, 1] - tri[:, 0]
        e1 = tri[:, 2] - tri[:, 0]
        g00 = (e0 * e0).sum(axis=1)
        g01 = (e0 * e1).sum(axis=1)
        g11 = (e1 * e1).sum(axis=1)
        # faces are validated non-degenerate, so the determinant is positive
        return cls(start, vector, length2, 1.0 / length2, tri[:, 0].copy(), e0, e1,
                   g00, g01, g11, 1.0 / (g00 * g11 - g01 * g01))


# ---------------------------------------------------------------- validation
def _as_arrays(vertices, faces, max_faces):
    try:
        vertices = np.array(vertices, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MeshValidationError(f'vertices are not numeric: {exc}') from exc
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise MeshValidationError(f'vertices must be (n, 3), got shape {vertices.shape}')
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise MeshValidationError(
            f'{int(bad.sum())} vertices have NaN or infinite coordinates '
            f'(first: vertex {int(np.flatnonzero(bad)[0])})')
    faces_in = np.asarray(faces)
    if faces_in.ndim != 2 or faces_in.shape[1] != 3:
        raise MeshValidationError(f'faces must be (m, 3) triangles, got shape {faces_in.shape}')
    if faces_in.size and not np.issubdtype(faces_in.dtype, np.integer):
        if not np.all(np.isfinite(faces_in)) or np.any(faces_in != np.round(faces_in)):
            raise MeshValidationError('face indices must be integers')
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


def _merge_and_compact(vertices, faces, tol):
    """Merge coincident vertices and drop unreferenced ones (STL-style input)."""
    scale = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    if not scale > 0:
        raise MeshValidationError('all vertices coincide: the mesh has no extent')
    key = np.round(vertices / (tol.merge * scale)).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    # number merged vertices in order of first occurrence, so a mesh without
    # duplicates keeps its own vertex numbering
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    faces = rank[inverse.ravel()][faces]
    vertices = vertices[first[order]]
    used = np.zeros(len(vertices), dtype=bool)
    used[faces.ravel()] = True
    remap = np.cumsum(used) - 1
    return vertices[used].copy(), remap[faces]


def _validate_faces(vertices, faces, tol):
    repeated = ((faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2])
                | (faces[:, 2] == faces[:, 0]))
    if repeated.any():
        raise MeshValidationError(
            f'{int(repeated.sum())} degenerate faces repeat a vertex '
            f'(first: face {int(np.flatnonzero(repeated)[0])})')
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    scale = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    thin = area <= tol.area * scale ** 2
    if thin.any():
        raise MeshValidationError(
            f'{int(thin.sum())} faces have (near-)zero area '
            f'(first: face {int(np.flatnonzero(thin)[0])}, area {area[thin][0]:.3g})')
    _, index, counts = np.unique(np.sort(faces, axis=1), axis=0, return_index=True,
                                 return_counts=True)
    if (counts > 1).any():
        raise MeshValidationError(
            f'{int((counts > 1).sum())} faces are duplicated '
            f'(first: face {int(index[counts > 1][0])})')


def _validate_closed_manifold(faces, n_vertices):
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    _, d_index, d_counts = np.unique(directed, axis=0, return_index=True, return_counts=True)
    undirected = np.sort(directed, axis=1)
    _, u_index, u_counts = np.unique(undirected, axis=0, return_index=True, return_counts=True)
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
        np.unique(np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1),
                  axis=0, return_inverse=True)[1].ravel(), kind='stable').reshape(-1, 2) // 3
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
    scale = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    if volume[0] <= tol.volume * scale ** 3:
        raise MeshValidationError(
            f'mesh has non-positive volume {volume[0]:.3g}: its faces are wound '
            'inward (an inside-out mesh); flip the winding')
