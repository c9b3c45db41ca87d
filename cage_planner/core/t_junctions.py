"""
T-junctions: close the cracks where an edge passes through a neighbour's vertex.

A CAD export often triangulates two adjacent faces independently: one
face's long edge runs from a to b while the neighbouring face has a vertex
m on that segment, with edges a-m and m-b. The mesh is then open along a
crack of zero width (boundary edges a-b on one side, a-m-b on the other),
which no hole filling can close. :func:`split_t_junctions` splits each open
(boundary) edge at every boundary vertex lying on it, within ``tolerance``
of the segment and strictly between its ends, and re-triangulates the
face that had the edge: the face becomes a polygon (its corners and the
points on its edges, all in its plane within the tolerance), ear-clipped in
its plane (:func:`flat_vertices.ear_clip`). Vertices are not moved: the
surface moves by at most the distance of a junction vertex from the edge.

Candidates come from a KD-tree of the boundary vertices queried once per
boundary edge (O(b log b) for b boundary edges); a mesh without boundary
edges is returned unchanged at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .flat_vertices import ear_clip


@dataclass(frozen=True)
class JunctionResult:
    """
    What :func:`split_t_junctions` returns.

    Attributes
    ----------
    faces : (nf', 3) int
        The faces, those split replaced by their pieces (appended last).
    face_index : (nf',) int
        Input face of each output face (a piece keeps its face's number).
    junctions : (k,) int
        The vertices that split an edge (each once).
    split_faces : (s,) int
        The input faces split.
    refused_faces : (r,) int
        Faces with junction vertices on their edges that could not be
        re-triangulated (left as they are: the crack stays open).

    """

    faces: np.ndarray
    face_index: np.ndarray
    junctions: np.ndarray
    split_faces: np.ndarray
    refused_faces: np.ndarray


def _boundary_edges(faces):
    """(e,) face, slot (0, 1, 2: edge from corner slot to the next) of each boundary edge."""
    a, b = faces.ravel(), faces[:, [1, 2, 0]].ravel()
    n = int(faces.max()) + 1
    key = np.minimum(a, b) * n + np.maximum(a, b)
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    use = np.flatnonzero(counts[inverse.ravel()] == 1)
    return use // 3, use % 3


def split_t_junctions(vertices, faces, tolerance: float) -> JunctionResult:
    """
    Split the boundary edges of a mesh at the boundary vertices lying on them.

    Parameters
    ----------
    vertices : (nv, 3) float
        Vertex positions (welded: distinct vertices are farther apart than
        ``tolerance``).
    faces : (nf, 3) int
        Triangles.
    tolerance : float
        A vertex within this distance of an edge's segment, and farther than
        it from both ends, lies on the edge (a length).

    Returns
    -------
    JunctionResult
        The new faces and what was split.

    """
    from scipy.spatial import cKDTree
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    empty = np.zeros(0, dtype=np.int64)
    unchanged = JunctionResult(faces, np.arange(len(faces)), empty, empty, empty)
    if len(faces) == 0:
        return unchanged
    face, slot = _boundary_edges(faces)
    if len(face) == 0:
        return unchanged
    a = faces[face, slot]
    b = faces[face, (slot + 1) % 3]
    ends = np.unique(np.concatenate([a, b]))
    tree = cKDTree(vertices[ends])
    pa, pb = vertices[a], vertices[b]
    half = 0.5 * np.linalg.norm(pb - pa, axis=1)
    near = tree.query_ball_point(0.5 * (pa + pb), half + tolerance)
    counts = np.array([len(n) for n in near])
    edge = np.repeat(np.arange(len(face)), counts)
    if len(edge) == 0:
        return unchanged
    m = ends[np.concatenate([np.asarray(n, dtype=np.int64) for n in near if len(n)])]
    ab = pb[edge] - pa[edge]
    length2 = np.einsum('ij,ij->i', ab, ab)
    am = vertices[m] - pa[edge]
    t = np.einsum('ij,ij->i', am, ab) / length2
    off = np.linalg.norm(am - t[:, None] * ab, axis=1)
    length = np.sqrt(length2)
    on = ((m != a[edge]) & (m != b[edge]) & (off <= tolerance)
          & (t * length > tolerance) & ((1 - t) * length > tolerance))
    edge, m, t = edge[on], m[on], t[on]
    if len(edge) == 0:
        return unchanged
    # per face: its corners with the junction vertices of each edge, in order along it
    order = np.lexsort((t, slot[edge], face[edge]))
    edge, m, t = edge[order], m[order], t[order]
    split, refused, pieces, piece_face = [], [], [], []
    for f in np.unique(face[edge]).tolist():
        on_f = face[edge] == f
        polygon = []
        for s in range(3):
            polygon.append(int(faces[f, s]))
            polygon += m[on_f & (slot[edge] == s)].tolist()
        if len(set(polygon)) != len(polygon):
            refused.append(f)
            continue
        p = vertices[polygon]
        corner = vertices[faces[f]]
        normal = np.cross(corner[1] - corner[0], corner[2] - corner[0])
        normal /= np.linalg.norm(normal)
        u = corner[1] - corner[0]
        u /= np.linalg.norm(u)
        w = np.cross(normal, u)
        centred = p - p.mean(axis=0)
        # the points on an edge are collinear within the tolerance: never ear tips
        triangles = ear_clip(np.column_stack([centred @ u, centred @ w]), height=tolerance)
        if triangles is None:
            refused.append(f)
            continue
        split.append(f)
        pieces += [[polygon[i], polygon[j], polygon[k]] for i, j, k in triangles]
        piece_face += [f] * len(triangles)
    if not split:
        return JunctionResult(faces, np.arange(len(faces)), empty, empty,
                              np.array(refused, dtype=np.int64))
    keep = np.ones(len(faces), dtype=bool)
    keep[split] = False
    used = np.isin(face[edge], split)
    return JunctionResult(
        np.vstack([faces[keep], np.array(pieces, dtype=np.int64)]),
        np.concatenate([np.flatnonzero(keep), np.array(piece_face, dtype=np.int64)]),
        np.unique(m[used]), np.array(split, dtype=np.int64), np.array(refused, dtype=np.int64))
