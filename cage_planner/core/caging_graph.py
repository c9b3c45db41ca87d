"""The caging graph G (Definition 9), implicit and lazily evaluated.

Nodes are the critical points of :mod:`critical_points`. Two nodes are
adjacent when they lie on the boundary of the same polychoron P_ij. Node
(a, b) lies on P_ij for every face i whose closure holds feature a and every
face j whose closure holds b, so the neighbours of (a, b) are the nodes among

    star_closure(a) x star_closure(b)

(``Polyhedron.star_closure``), a product because i and j range independently.
Nothing is built up front: a node's neighbourhood is evaluated, vectorised,
when it is asked for, so a search touches only the part of G it explores (the
paper's example: 729 of 136,632 nodes).

A node is named by its *pair key* ``x * n_features + y`` (canonical feature
ids ``x <= y``, see critical_points), an int64. Keys need no table: a key
decodes to its features, and the closed forms give its opening and finger
points again whenever a report needs them. The hot path evaluates a whole
neighbourhood in a handful of numpy calls (one per kind pair), and can do so
for several nodes at once (:meth:`CagingGraph.neighbourhoods`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .critical_points import EE, NODE_TYPE_NAMES, VE, VF, VV, CLOSED_FORMS, evaluate_pairs
from .polyhedron import Polyhedron


@dataclass(frozen=True)
class NodeRecord:
    """One node of G in full (for reports; the search only needs keys and d).

    Attributes
    ----------
    key : int
    x, y : int
        Global feature ids, ``x <= y``.
    node_type : str
        ``"vertex-vertex"``, ``"vertex-edge"``, ``"vertex-face"`` or ``"edge-edge"``.
    d : float
        Opening (metres).
    p1, p2 : (3,) float
        Finger points on feature x and on feature y.
    """

    key: int
    x: int
    y: int
    node_type: str
    d: float
    p1: np.ndarray
    p2: np.ndarray


class CagingGraph:
    """Lazy caging graph of one polyhedron.

    Holds only caches derived from the (immutable) polyhedron, plus any
    tunnel edges added with :meth:`add_edge`.

    Parameters
    ----------
    poly : Polyhedron
    """

    def __init__(self, poly: Polyhedron):
        self.poly = poly
        self.n_features = poly.n_features
        self._stars: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._incident: dict[int, tuple[int, ...]] = {}
        self._extra_edges: dict[int, dict[int, float]] = {}
        self._escape_below = poly.tol.zero * poly.scale
        #: Candidate feature pairs whose closed form was evaluated (with repeats).
        self.pairs_evaluated = 0

    # ----------------------------------------------------------------- nodes
    def key(self, x: int, y: int) -> int:
        """Pair key of two feature ids, in either order."""
        lo, hi = (x, y) if x <= y else (y, x)
        return int(lo) * self.n_features + int(hi)

    def features(self, key: int) -> tuple[int, int]:
        """Global feature ids ``(x, y)``, ``x <= y``, of a node key."""
        x, y = divmod(int(key), self.n_features)
        return x, y

    def record(self, key: int) -> NodeRecord:
        """The node in full; raises ValueError if the key is not a node."""
        x, y = self.features(key)
        batch = evaluate_pairs(self.poly, [x], [y])
        if not batch.valid[0]:
            raise ValueError(f"pair {self.poly.feature_label(x)} / "
                             f"{self.poly.feature_label(y)} is not a node of G")
        return NodeRecord(int(key), x, y, NODE_TYPE_NAMES[int(batch.node_type[0])],
                          float(batch.d[0]), batch.p1[0], batch.p2[0])

    def is_escape(self, d: float) -> bool:
        """An opening that counts as the fingers coinciding (Definition 7)."""
        return d <= self._escape_below

    # ------------------------------------------------------------- adjacency
    def neighbours(self, key: int) -> tuple[np.ndarray, np.ndarray]:
        """Keys and openings of the nodes adjacent to ``key`` (tunnels included).

        Returns
        -------
        keys : (m,) int64
        d : (m,) float
        """
        return self.neighbourhoods([key])[0]

    def neighbourhoods(self, keys) -> list[tuple[np.ndarray, np.ndarray]]:
        """:meth:`neighbours` of several nodes, evaluated in one vectorised batch."""
        pairs = [self.features(k) for k in keys]
        first = [self._star(x) for x, _ in pairs]
        second = [self._star(y) for _, y in pairs]
        result = self._nodes_in_products(first, second)
        out = []
        for key, (nb_keys, nb_d) in zip(keys, result):
            keep = nb_keys != key
            nb_keys, nb_d = nb_keys[keep], nb_d[keep]
            extra = self._extra_edges.get(int(key))
            if extra:
                more = np.fromiter(extra.keys(), dtype=np.int64)
                new = ~np.isin(more, nb_keys)
                nb_keys = np.concatenate([nb_keys, more[new]])
                nb_d = np.concatenate([nb_d, np.fromiter(extra.values(), dtype=float)[new]])
            out.append((nb_keys, nb_d))
        return out

    def nodes_among(self, first_ids, second_ids) -> tuple[np.ndarray, np.ndarray]:
        """Keys and openings of all nodes built from ``first_ids x second_ids``.

        Used for the nodes on one polychoron's boundary (``face_closure`` of
        two faces) when squeezing a request.
        """
        return self._nodes_in_products([self._split(first_ids)], [self._split(second_ids)])[0]

    def extra_neighbours(self, key: int) -> list[tuple[int, float]]:
        """Neighbours of ``key`` through added (tunnel) edges, with their openings."""
        return list(self._extra_edges.get(int(key), {}).items())

    def add_edge(self, a: int, b: int) -> None:
        """Add an edge outside Definition 9 (a tunnel curve, Section IX.E)."""
        da, db = self.record(a).d, self.record(b).d
        self._extra_edges.setdefault(int(a), {})[int(b)] = db
        self._extra_edges.setdefault(int(b), {})[int(a)] = da

    # --------------------------------------------------------------- engine
    def _star(self, fid: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        star = self._stars.get(fid)
        if star is None:
            star = self._split(self.poly.star_closure(fid))
            self._stars[fid] = star
        return star

    def _split(self, ids) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Global ids split into LOCAL (vertex, edge, face) indices."""
        ids = np.unique(np.asarray(ids, dtype=np.int64))
        nv, nve = self.poly.n_vertices, self.poly.n_vertices + self.poly.n_edges
        cut = np.searchsorted(ids, [nv, nve])
        return ids[:cut[0]], ids[cut[0]:cut[1]] - nv, ids[cut[1]:] - nve

    def _nodes_in_products(self, first, second) -> list[tuple[np.ndarray, np.ndarray]]:
        """For each k, the nodes among ``first[k] x second[k]`` (kind-split triples).

        Only vertex-anything and edge-edge pairs can be nodes (critical_points
        module doc), so edge-face and face-face blocks are never formed. Each
        kind pair is evaluated for all k in one closed-form call.
        """
        v1, e1, f1 = (list(side) for side in zip(*first))
        v2, e2, f2 = (list(side) for side in zip(*second))
        k = len(first)
        # a vertex of either side against an edge (face) of the other: one
        # call each, the mirrored half owned by k + owner
        blocks = {
            VV: _products(v1, v2, k),
            EE: _products(e1, e2, k),
            VE: _products(v1 + v2, e2 + e1, k),
            VF: _products(v1 + v2, f2 + f1, k),
        }
        return self._evaluate_blocks(blocks, k)

    # ------------------------------------------------------------ polychora
    def polychora(self, key: int) -> list[int]:
        """Ids ``i * n_faces + j`` (``i <= j``) of the polychora P_ij holding node ``key``.

        Node (x, y) lies on P_ij for every face i at x and j at y (Definition 9).
        """
        x, y = self.features(key)
        nf = self.poly.n_faces
        fi, fj = self._faces_at(x), self._faces_at(y)
        return list({(i * nf + j) if i <= j else (j * nf + i) for i in fi for j in fj})

    def _faces_at(self, fid: int) -> tuple[int, ...]:
        faces = self._incident.get(fid)
        if faces is None:
            faces = tuple(self.poly.incident_faces(fid).tolist())
            self._incident[fid] = faces
        return faces

    def nodes_on_polychora(self, ids) -> list[tuple[np.ndarray, np.ndarray]]:
        """Keys and openings of the nodes on each polychoron's boundary.

        The boundary cells of P_ij are the products of closure(i) and
        closure(j) (``face_closure``, columns: 3 vertices, 3 edges, the face),
        so each kind pair is one fixed block of columns, sliced for all the
        polychora at once.
        """
        ids = np.asarray(ids, dtype=np.int64)
        poly = self.poly
        nv, nve = poly.n_vertices, poly.n_vertices + poly.n_edges
        first, second = np.divmod(ids, poly.n_faces)
        a, b = poly.face_closure[first], poly.face_closure[second]
        va, ea, fa = a[:, :3], a[:, 3:6] - nv, a[:, 6:] - nve
        vb, eb, fb = b[:, :3], b[:, 3:6] - nv, b[:, 6:] - nve
        m = len(ids)
        blocks = {
            VV: _column_products(va, vb),
            EE: _column_products(ea, eb),
            VE: _joined(_column_products(va, eb), _column_products(vb, ea)),
            VF: _joined(_column_products(va, fb), _column_products(vb, fa)),
        }
        return self._evaluate_blocks(blocks, m)

    def _evaluate_blocks(self, blocks, n_owners) -> list[tuple[np.ndarray, np.ndarray]]:
        """Closed forms of ``blocks[kind] = (a, b, owner)``, grouped by owner.

        a, b are LOCAL indices of the kind pair; returns, for each owner, the
        unique keys of the valid nodes and their openings.
        """
        poly = self.poly
        nv, nve, n = poly.n_vertices, poly.n_vertices + poly.n_edges, self.n_features
        offsets = {VV: (0, 0), VE: (0, nv), VF: (0, nve), EE: (nv, nv)}
        all_owner, all_key, all_d = [], [], []
        for kind in (VV, VE, VF, EE):
            a, b, owner = blocks[kind]
            if not len(a):
                continue
            self.pairs_evaluated += len(a)
            ok, p1, p2 = CLOSED_FORMS[kind](poly, a, b)
            a, b, owner = a[ok], b[ok], owner[ok]
            d = np.sqrt(((p1[ok] - p2[ok]) ** 2).sum(axis=1))
            x = a + offsets[kind][0]
            y = b + offsets[kind][1]
            all_key.append(np.minimum(x, y) * n + np.maximum(x, y))
            all_owner.append(owner)
            all_d.append(d)
        if not all_key:
            empty = np.empty(0, dtype=np.int64)
            return [(empty, np.empty(0)) for _ in range(n_owners)]
        key = np.concatenate(all_key)
        owner = np.concatenate(all_owner)
        d = np.concatenate(all_d)
        # one sort groups by owner and removes duplicate pairs within an owner
        span = np.int64(n) * n
        combined, index = np.unique(owner * span + key, return_index=True)
        key, d = key[index], d[index]
        bounds = np.searchsorted(combined, np.arange(n_owners + 1) * span)
        return [(key[bounds[k]:bounds[k + 1]], d[bounds[k]:bounds[k + 1]])
                for k in range(n_owners)]

    # ---------------------------------------------------------------- eager
    def all_nodes(self, chunk: int = 2_000_000) -> tuple[np.ndarray, np.ndarray]:
        """Keys and openings of every node of G (the naive baseline of bench/).

        Memory is O(number of nodes), about nv^2 / 2 for the VV nodes alone,
        so this is for small meshes only.
        """
        poly = self.poly
        everything = self._split(np.arange(poly.n_features))
        vertices = np.arange(poly.n_vertices)
        edges = np.arange(poly.n_edges) + poly.n_vertices
        empty = np.empty(0, dtype=np.int64)
        keys, ds = [], []
        for ids, full in ((vertices, everything), (edges, (empty, everything[1], empty))):
            rows = max(1, chunk // poly.n_features)
            for start in range(0, len(ids), rows):
                part = self._split(ids[start:start + rows])
                k, d = self._nodes_in_products([part], [full])[0]
                keys.append(k)
                ds.append(d)
        key, index = np.unique(np.concatenate(keys), return_index=True)
        return key, np.concatenate(ds)[index]


def _products(first: list[np.ndarray], second: list[np.ndarray], period: int):
    """All pairs of ``first[i] x second[i]`` for every i, in a few numpy calls.

    Returns
    -------
    a, b : (total,) int
        The pairs' elements.
    owner : (total,) int
        ``i % period``: the node each pair belongs to.
    """
    m = np.fromiter((len(x) for x in first), dtype=np.int64, count=len(first))
    n = np.fromiter((len(x) for x in second), dtype=np.int64, count=len(second))
    size = m * n
    owner = np.repeat(np.arange(len(first)), size)
    if not len(owner):
        empty = np.empty(0, dtype=np.int64)
        return empty, empty, empty
    rank = np.arange(len(owner)) - np.repeat(np.cumsum(size) - size, size)
    a_start = np.cumsum(m) - m
    b_start = np.cumsum(n) - n
    a = np.concatenate(first)[a_start[owner] + rank // n[owner]]
    b = np.concatenate(second)[b_start[owner] + rank % n[owner]]
    return a, b, owner % period


def _column_products(first: np.ndarray, second: np.ndarray):
    """Row-wise products: all pairs ``(first[r, i], second[r, j])``, owner r.

    first : (m, p) int, second : (m, q) int. Returns a, b, owner, each (m p q,).
    """
    m, p = first.shape
    q = second.shape[1]
    a = np.repeat(first, q, axis=1).ravel()
    b = np.tile(second, (1, p)).ravel()
    owner = np.repeat(np.arange(m), p * q)
    return a, b, owner


def _joined(*blocks):
    """Concatenate (a, b, owner) blocks."""
    return tuple(np.concatenate(parts) for parts in zip(*blocks))
