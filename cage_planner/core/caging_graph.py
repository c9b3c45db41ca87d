"""
The caging graph G (Definition 9), implicit and lazily evaluated.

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
points again whenever a report needs them.

``CagingGraph`` implements the protocols of :mod:`graph_protocol` (what the
search, the analysis and the squeeze use). Two ways of gathering candidate
pairs share one arithmetic (the closed-form kernels of critical_points and
:func:`_distance`):

* per polychoron (:meth:`CagingGraph.polychoron_node_lists`, the search's
  hot path): fixed 3 x 3 blocks of per-face tables, one kernel call per kind
  pair for a whole batch of polychora (triangle faces; polygon faces,
  :mod:`polygons`, go through the product of the two faces' closures);
* per product of stars (:meth:`CagingGraph.neighbours`,
  :meth:`CagingGraph.nodes_among`): a whole neighbourhood in a handful of
  numpy calls, or, where the compiled engine runs, in one compiled call
  (``kernels.product_nodes``: the same closed forms per pair, in their
  order, so the same keys, openings and order bit for bit).

A neighbourhood *is* the union of the nodes on the polychora holding the
node (test_caging_graph checks it, bit for bit, values and order), but it is
not derived from them: the union evaluates each candidate pair once per
polychoron it lies on, about 3x the pairs of the star product, which would
change the ``pairs_evaluated`` the planner reports (its JSON contract and
bench/parity.py) and cost more in the squeeze and the analysis.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
import sys
from typing import NamedTuple

import numpy as np

from . import prebuilt
from .critical_points import (CLOSED_FORMS, dot, edge_parameter, edge_parameters, EdgeData,
                              EE, evaluate_pairs, face_height, FaceData, NODE_TYPE_NAMES, VE,
                              VF, VV)
from .polyhedron import Polyhedron


@dataclass(frozen=True)
class NodeRecord:
    """
    One node of G in full (for reports; the search only needs keys and d).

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
    """
    Lazy caging graph of one polyhedron (a :class:`graph_protocol.SqueezeGraph`).

    Holds only caches derived from the (immutable) polyhedron (stars,
    incident faces, per-face tables), plus any tunnel edges added with
    :meth:`add_edge`.

    Parameters
    ----------
    poly : Polyhedron

    """

    def __init__(self, poly: Polyhedron):
        self.poly = poly
        self.n_features = poly.n_features
        self._stars: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._closures: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._incident: dict[int, tuple[tuple[int, ...], tuple[int, ...], int, int]] = {}
        self._face_tables: _FaceTables | None = None
        self._incidence: tuple[np.ndarray, np.ndarray] | None = None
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
        """Return the node in full; raises ValueError if the key is not a node."""
        x, y = self.features(key)
        batch = evaluate_pairs(self.poly, [x], [y])
        if not batch.valid[0]:
            raise ValueError(f'pair {self.poly.feature_label(x)} / '
                             f'{self.poly.feature_label(y)} is not a node of G')
        return NodeRecord(int(key), x, y, NODE_TYPE_NAMES[int(batch.node_type[0])],
                          float(batch.d[0]), batch.p1[0], batch.p2[0])

    def records(self, keys) -> list[NodeRecord]:
        """
        :meth:`record` of each of ``keys`` (m,), from one vectorised batch of closed forms.

        The closed forms are elementwise (critical_points), so every record
        holds the bits :meth:`record` gives it alone, for a fraction of the
        cost per node (some 60 us alone: an enumeration's 2k minima). Raises
        ValueError, as :meth:`record` does, if a key is not a node.
        """
        x, y = np.divmod(np.asarray(keys, dtype=np.int64).reshape(-1), self.n_features)
        batch = evaluate_pairs(self.poly, x, y)
        if not batch.valid.all():
            bad = int(np.argmin(batch.valid))
            raise ValueError(f'pair {self.poly.feature_label(int(x[bad]))} / '
                             f'{self.poly.feature_label(int(y[bad]))} is not a node of G')
        names = [NODE_TYPE_NAMES[t] for t in batch.node_type.tolist()]
        return [NodeRecord(k, a, b, name, d, p, q) for k, a, b, name, d, p, q in zip(
            (x * self.n_features + y).tolist(), x.tolist(), y.tolist(), names,
            batch.d.tolist(), batch.p1, batch.p2)]

    def is_escape(self, d: float) -> bool:
        """Return True for an opening that counts as the fingers coinciding (Definition 7)."""
        return d <= self._escape_below

    # ------------------------------------------------------------- adjacency
    def neighbours(self, key: int) -> tuple[np.ndarray, np.ndarray]:
        """
        Keys and openings of the nodes adjacent to ``key`` (tunnels included).

        Returns
        -------
        keys : (m,) int64
        d : (m,) float

        """
        return self.neighbourhoods([key])[0]

    def neighbourhoods(self, keys) -> list[tuple[np.ndarray, np.ndarray]]:
        """:meth:`neighbours` of several nodes, evaluated in one vectorised batch."""
        pairs = [self.features(k) for k in keys]
        self._build_stars([f for pair in pairs for f in pair])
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
        """
        Keys and openings of all nodes built from ``first_ids x second_ids``.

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

    def _build_stars(self, fids) -> None:
        """
        Build the :meth:`_star` of the features ``fids`` not built yet, in one batch.

        The closures of each feature's faces (``Polyhedron.closure``: corners,
        sides and the face, per corner slot), made unique per feature by one
        sort of ``owner * n + id``: the same sorted ids as ``star_closure``,
        split by kind as :meth:`_split` splits them. An enumeration's plateau
        tests read a few thousand stars.
        """
        missing = [f for f in fids if f not in self._stars]
        if len(missing) < 2:   # (a single node's query: its stars are usually known)
            return
        todo = np.unique(np.asarray(missing, dtype=np.int64))
        poly, n = self.poly, self.n_features
        nv, nve = poly.n_vertices, poly.n_vertices + poly.n_edges
        ptr, faces = self.incidence()
        owner, at = _csr_rows(ptr, todo, faces)        # each feature's faces
        if poly.polygon_table is None:
            owner = np.repeat(owner, 7)
            ids = poly.face_closure[at].ravel()
        else:
            face_owner, slots = _csr_rows(poly.face_ptr, at)
            owner = np.concatenate([owner[face_owner], owner[face_owner], owner])
            ids = np.concatenate([poly.face_corners[slots], poly.face_edge_ids[slots] + nv,
                                  at + nve])
        packed = np.unique(owner * n + ids)
        ids = packed % n
        base = np.arange(len(todo)) * n
        bounds = np.searchsorted(packed, np.concatenate([base, [len(todo) * n]]))
        cuts = np.searchsorted(packed, np.stack([base + nv, base + nve], axis=1))
        for k, fid in enumerate(todo.tolist()):
            lo, c0, c1, hi = bounds[k], cuts[k, 0], cuts[k, 1], bounds[k + 1]
            self._stars[fid] = (ids[lo:c0], ids[c0:c1] - nv, ids[c1:hi] - nve)

    def _split(self, ids) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Global ids split into LOCAL (vertex, edge, face) indices."""
        ids = np.unique(np.asarray(ids, dtype=np.int64))
        nv, nve = self.poly.n_vertices, self.poly.n_vertices + self.poly.n_edges
        cut = np.searchsorted(ids, [nv, nve])
        return ids[:cut[0]], ids[cut[0]:cut[1]] - nv, ids[cut[1]:] - nve

    def _nodes_in_products(self, first, second) -> list[tuple[np.ndarray, np.ndarray]]:
        """
        For each k, the nodes among ``first[k] x second[k]`` (kind-split triples).

        Only vertex-anything and edge-edge pairs can be nodes (critical_points
        module doc), so edge-face and face-face blocks are never formed. Each
        kind pair is evaluated for all k in one closed-form call.
        """
        compiled = _compiled_products()
        if compiled is not None:
            return self._compiled_nodes_in_products(compiled, first, second)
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

    def _compiled_nodes_in_products(self, kernels, first, second):
        """:meth:`_nodes_in_products` in one compiled call (``kernels.product_nodes``)."""
        poly = self.poly
        if len(first) == 1:   # one neighbourhood (the squeeze, a plateau step): no joins
            arrays = [np.asarray(part, dtype=np.int64) for part in first[0] + second[0]]
            a_v, a_e, a_f, b_v, b_e, b_f = counts = [len(part) for part in arrays]
            ptr = np.array([[0] * 6, counts], dtype=np.int64)
        else:
            sides = list(zip(*first)) + list(zip(*second))   # v1, e1, f1, v2, e2, f2
            counts = np.array([[len(part) for part in parts] for parts in sides],
                              dtype=np.int64).reshape(6, -1)
            ptr = np.zeros((len(first) + 1, 6), dtype=np.int64)
            np.cumsum(counts.T, axis=0, out=ptr[1:])
            arrays = [np.concatenate(parts).astype(np.int64, copy=False) for parts in sides]
            a_v, a_e, a_f, b_v, b_e, b_f = counts
        self.pairs_evaluated += int(np.sum(a_v * b_v + a_e * b_e + a_v * b_e + b_v * a_e
                                           + a_v * b_f + b_v * a_f))
        tables = poly.derived('_kernel_polygon_tables', kernels.polygon_tables)
        keys, d, bounds = kernels.product_nodes(
            ptr, *arrays, poly.derived('_contiguous_vertices', _contiguous_vertices), *tables,
            poly.n_vertices, poly.n_edges, self.n_features, poly.tol.interior,
            poly.tol.parallel ** 2)
        return [(keys[bounds[k]:bounds[k + 1]], d[bounds[k]:bounds[k + 1]])
                for k in range(len(first))]

    # ------------------------------------------------------------ polychora
    def polychora(self, key: int) -> list[int]:
        """
        Ids ``i * n_faces + j`` (``i <= j``) of the polychora P_ij holding node ``key``.

        Node (x, y) lies on P_ij for every face i at x and j at y (Definition 9).
        The list is in the order ``for i in faces(x) for j in faces(y)``
        (``Polyhedron.incident_faces`` order), each id where it first comes
        (a pair of faces both at x and at y comes twice). The search's push
        order, and so the tie-break among equal openings, follows it; the
        compiled loop lists them the same way (``kernels.polychora``).
        """
        x, y = divmod(int(key), self.n_features)
        fi, si, lo_i, hi_i = self._faces_at(x)
        fj, sj, lo_j, hi_j = self._faces_at(y)
        # when one side's faces all come first, every pair has i <= j: the ids are
        # distinct, and need neither the per-pair min/max nor the dedupe
        if hi_i <= lo_j:
            return [a + j for a in si for j in fj]
        if hi_j <= lo_i:
            return [i + b for i in fi for b in sj]
        nf = self.poly.n_faces
        return list(dict.fromkeys([(i * nf + j) if i <= j else (j * nf + i)
                                   for i in fi for j in fj]))

    def _faces_at(self, fid: int) -> tuple[tuple[int, ...], tuple[int, ...], int, int]:
        """Faces at feature ``fid``: ``(faces, faces * n_faces, min, max)``."""
        entry = self._incident.get(fid)
        if entry is None:
            faces = tuple(self.poly.incident_faces(fid).tolist())
            nf = self.poly.n_faces
            entry = (faces, tuple(f * nf for f in faces), min(faces), max(faces))
            self._incident[fid] = entry
        return entry

    def face_tables(self) -> '_FaceTables':
        """Return the packed per-face constants of the closed forms (built once)."""
        if self._face_tables is None:
            self._face_tables = self.poly.derived('_caging_face_tables', _FaceTables)
        return self._face_tables

    def incidence(self) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the faces at every feature as CSR (built once; the compiled search's table).

        Returns
        -------
        ptr : (n_features + 1,) int64
            Feature ``f``'s faces are ``faces[ptr[f]:ptr[f + 1]]``.
        faces : (k,) int64
            Face indices, per feature in ``Polyhedron.incident_faces`` order
            (the order :meth:`polychora` inserts them in).

        """
        if self._incidence is None:
            self._incidence = self.poly.derived('_caging_incidence', _incidence)
        return self._incidence

    def tunnel_nodes(self) -> np.ndarray:
        """Return the sorted keys (int64) of the nodes with edges added by :meth:`add_edge`."""
        return np.array(sorted(self._extra_edges), dtype=np.int64)

    def polychoron_node_lists(self, ids) -> list[tuple[list[int], list[float]]]:
        """
        Return the nodes on each polychoron's boundary, as Python lists (the search's push loop).

        Parameters
        ----------
        ids : sequence of int
            Polychoron ids ``i * n_faces + j``, ``i <= j`` (:meth:`polychora`).

        Returns
        -------
        list of (list of int, list of float)
            For each id: node keys (sorted ascending) and openings (metres).

        """
        keys, d, bounds = self._polychoron_nodes(ids)
        keys, d, bounds = keys.tolist(), d.tolist(), bounds.tolist()
        return [(keys[lo:hi], d[lo:hi]) for lo, hi in zip(bounds[:-1], bounds[1:])]

    def _polychoron_nodes(self, ids) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Return the valid nodes of m polychora, concatenated.

        The result is ``keys (t,), d (t,), bounds (m + 1,)``.
        Polychoron r owns ``keys[bounds[r]:bounds[r + 1]]`` (sorted, unique).
        The boundary cells of P_ij are the products of closure(i) and
        closure(j) (3 vertices, 3 edges, the face each), so every kind pair
        is a fixed 3 x 3 (or 3 x 1) block per polychoron: the closed-form
        kernels run once per kind on broadcast (rows, 3, 3) blocks of per-face
        constants (:class:`_FaceTables`), 42 candidate pairs per polychoron.
        Vertex-edge and vertex-face pairs come from both sides: the face rows
        are stacked as ``[i; j]`` against ``[j; i]`` (2m rows), one call each.
        Finger points and openings are computed for the valid pairs only.
        """
        ids = np.asarray(ids, dtype=np.int64)
        if not self.poly.is_triangulated:
            return self._polygon_polychoron_nodes(ids)
        self.face_tables()
        tol, n, m = self.poly.tol, self.n_features, len(ids)
        first, second = np.divmod(ids, self.poly.n_faces)
        a = self._face_tables.gather(np.concatenate([first, second]))  # rows [i; j]
        b = self._face_tables.gather(np.concatenate([second, first]))  # rows [j; i]
        owners, keys, openings = [], [], []
        # VV, all valid: face i (rows < m) against face j
        openings.append(_distance(a.points[:m, :, None] - b.points[:m, None]).ravel())
        keys.append(_pair_key(a.vertex[:m, :, None], b.vertex[:m, None], n).ravel())
        owners.append(np.repeat(np.arange(m, dtype=np.int64), 9))
        # EE: an edge of face i (first, as in edge_edge) against one of face j
        ee_a, ee_b = a.edges, b.edges
        ok, s, t = edge_parameters(tol, EdgeData._make(x[:m, :, None] for x in ee_a),
                                   EdgeData._make(x[:m, None] for x in ee_b))
        r, i, j = np.nonzero(ok)  # the valid cells (row, i, j) of the (rows, 3, 3) block
        p1 = ee_a.start[r, i] + s[r, i, j][:, None] * ee_a.vector[r, i]
        p2 = ee_b.start[r, j] + t[r, i, j][:, None] * ee_b.vector[r, j]
        openings.append(_distance(p1 - p2))
        keys.append(_pair_key(a.edge_id[r, i], b.edge_id[r, j], n))
        owners.append(r)
        # VE: a vertex of one face against an edge of the other (2m rows; vertex
        # ids are below edge and face ids, so the key needs no min/max)
        ok, t = edge_parameter(tol.interior, a.points[:, :, None], a.vertex[:, :, None],
                               EdgeData._make(x[:, None] for x in ee_b))
        r, i, j = np.nonzero(ok)
        foot = ee_b.start[r, j] + t[r, i, j][:, None] * ee_b.vector[r, j]
        openings.append(_distance(a.points[r, i] - foot))
        keys.append(a.vertex[r, i] * n + b.edge_id[r, j])
        owners.append(r % m)
        # VF: a vertex of one face against the other face (2m rows)
        ok, height = face_height(tol.interior, a.points, a.vertex,
                                 FaceData._make(x[:, None] for x in b.face))
        r, i = np.nonzero(ok)
        point = a.points[r, i]
        openings.append(_distance(point - (point - height[r, i][:, None] * b.face.normal[r])))
        keys.append(a.vertex[r, i] * n + b.face_id[r])
        owners.append(r % m)
        self.pairs_evaluated += 42 * m   # 9 VV + 9 EE + 18 VE + 6 VF candidates each

        key = np.concatenate(keys)
        d = np.concatenate(openings)
        # one sort groups by polychoron and drops a pair met twice in one (both
        # orders of a pair shared by faces i and j: the same value, so any
        # copy will do and the sort need not be stable)
        span = np.int64(n) * n
        combined = np.concatenate(owners) * span + key
        order = combined.argsort()
        combined = combined[order]
        first_copy = np.empty(len(combined), dtype=bool)
        first_copy[:1] = True
        np.not_equal(combined[1:], combined[:-1], out=first_copy[1:])
        order = order[first_copy]
        bounds = np.searchsorted(combined[first_copy], np.arange(m + 1) * span)
        return key[order], d[order], bounds

    def _polygon_polychoron_nodes(self, ids) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        :meth:`_polychoron_nodes` for polygon faces: the products of the two closures.

        A polychoron of faces with p and q corners has p q VV, p q EE, 2 p q
        VE and p + q VF candidate pairs (42 for two triangles); they are the
        pairs of ``closure(i) x closure(j)``, evaluated by the star-product
        path, whose arithmetic is the same (module doc).
        """
        first, second = np.divmod(ids, self.poly.n_faces)
        result = self._nodes_in_products([self._face_closure(int(i)) for i in first],
                                         [self._face_closure(int(j)) for j in second])
        bounds = np.zeros(len(ids) + 1, dtype=np.int64)
        np.cumsum([len(k) for k, _ in result], out=bounds[1:])
        if not len(result):
            return np.empty(0, dtype=np.int64), np.empty(0), bounds
        return (np.concatenate([k for k, _ in result]), np.concatenate([d for _, d in result]),
                bounds)

    def _face_closure(self, face: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Kind-split closure of one face (cached with the stars, by its face feature id)."""
        fid = self.poly.n_vertices + self.poly.n_edges + face
        closure = self._closures.get(fid)
        if closure is None:
            closure = self._split(self.poly.closure([face]))
            self._closures[fid] = closure
        return closure

    def _evaluate_blocks(self, blocks, n_owners) -> list[tuple[np.ndarray, np.ndarray]]:
        """
        Return the closed forms of ``blocks[kind] = (a, b, owner)``, grouped by owner.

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
            d = _distance(p1[ok] - p2[ok])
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
        """
        Keys and openings of every node of G (the naive baseline of bench/).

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


def _compiled_products():
    """
    Return the :mod:`kernels` module where the compiled engine runs, else None.

    As the search chooses its engine (``search._handoff``):
    ``CAGE_PLANNER_ENGINE=python`` never, ``compiled`` always, and ``auto``
    (the default) once the compiled search's kernels are loaded (a worker
    that preloaded them, an enumeration, a long search) or prebuilt (they
    load in a millisecond, :mod:`prebuilt`), so a plain request never waits
    for numba's import here.
    """
    engine = os.environ.get('CAGE_PLANNER_ENGINE', 'auto')
    loaded = f'{__package__}.kernels' in sys.modules or prebuilt.load() is not None
    if engine == 'python' or (engine != 'compiled' and not loaded):
        return None
    from . import kernels
    return kernels


def _contiguous_vertices(poly: Polyhedron) -> np.ndarray:
    """Return the vertex coordinates as one C-contiguous (nv, 3) float64 array."""
    return np.ascontiguousarray(poly.vertices, dtype=np.float64)


def _incidence(poly: Polyhedron) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`CagingGraph.incidence` of a polyhedron (built once per polyhedron)."""
    indptr, indices = poly.vertex_faces
    counts = np.concatenate([np.diff(indptr), np.full(poly.n_edges, 2),
                             np.ones(poly.n_faces, dtype=np.int64)])
    ptr = np.zeros(poly.n_features + 1, dtype=np.int64)
    np.cumsum(counts, out=ptr[1:])
    faces = np.concatenate([np.asarray(indices, dtype=np.int64)[indptr[0]:indptr[-1]],
                            np.asarray(poly.edge_faces, dtype=np.int64).ravel(),
                            np.arange(poly.n_faces, dtype=np.int64)])
    return ptr, faces


def _products(first: list[np.ndarray], second: list[np.ndarray], period: int):
    """
    All pairs of ``first[i] x second[i]`` for every i, in a few numpy calls.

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


def _distance(diff: np.ndarray) -> np.ndarray:
    """Lengths of vectors ``diff`` (..., 3): shape (...), as ``sqrt(((diff ** 2).sum(-1))``."""
    return np.sqrt(dot(diff, diff))


def _pair_key(x: np.ndarray, y: np.ndarray, n: int) -> np.ndarray:
    """Pair keys of broadcastable global id arrays x, y (either order)."""
    return np.minimum(x, y) * n + np.maximum(x, y)


class _Side(NamedTuple):
    """
    Constants of k faces, for the closed forms on polychoron blocks.

    points : (k, 3, 3) corner coordinates; vertex : (k, 3) corner ids;
    edges : EdgeData of the face edges, fields (k, 3, 3) and (k, 3);
    edge_id : (k, 3) global edge ids; face : FaceData of the face, fields
    (k, 3) and (k,); face_id : (k,) global face id.
    """

    points: np.ndarray
    vertex: np.ndarray
    edges: EdgeData
    edge_id: np.ndarray
    face: FaceData
    face_id: np.ndarray


class _FaceTables:
    """
    Per-face constants packed in one float and one int table (nf rows).

    One fancy index per table fetches everything the closed forms need for
    k faces; :meth:`gather` hands out named views of the rows.
    Float columns: corners (9), edge starts (9), edge vectors (9), edge
    |b - a|^2 (3) and inverse (3), face origin, normal, e0, e1 (3 each),
    g00, g01, g11, inv_det. Int columns: corner ids (3), global edge ids
    (3), global face id, edge end a (3), edge end b (3).
    """

    def __init__(self, poly: Polyhedron):
        geo = poly.geometry
        nf, fe = poly.n_faces, poly.face_edges
        ends = poly.edges[fe]                                   # (nf, 3, 2)
        self.floats = np.hstack([
            poly.vertices[poly.faces].reshape(nf, 9), geo.edge_start[fe].reshape(nf, 9),
            geo.edge_vector[fe].reshape(nf, 9), geo.edge_length2[fe], geo.edge_inv_length2[fe],
            geo.face_origin, poly.face_normals, geo.face_e0, geo.face_e1,
            np.stack([geo.face_g00, geo.face_g01, geo.face_g11, geo.face_inv_det], axis=1),
        ])
        self.ints = np.hstack([poly.face_closure, ends[:, :, 0], ends[:, :, 1]])

    def gather(self, faces: np.ndarray) -> _Side:
        """Return views of the rows of ``faces`` (k,)."""
        f, i = self.floats[faces], self.ints[faces]
        k = len(faces)
        edges = EdgeData(f[:, 9:18].reshape(k, 3, 3), f[:, 18:27].reshape(k, 3, 3),
                         f[:, 27:30], f[:, 30:33], i[:, 7:10], i[:, 10:13])
        face = FaceData(f[:, 33:36], f[:, 36:39], f[:, 39:42], f[:, 42:45],
                        f[:, 45], f[:, 46], f[:, 47], f[:, 48], i[:, 0], i[:, 1], i[:, 2])
        return _Side(f[:, :9].reshape(k, 3, 3), i[:, :3], edges, i[:, 3:6], face, i[:, 6])


def _csr_rows(ptr: np.ndarray, rows: np.ndarray, values: np.ndarray | None = None):
    """
    Return ``(owner, entries)`` of the CSR rows ``rows``: row k's entries, owner k, in order.

    ``entries`` are ``values[ptr[r]:ptr[r + 1]]`` concatenated over the rows,
    or the slot indices themselves when ``values`` is None.
    """
    counts = ptr[rows + 1] - ptr[rows]
    owner = np.repeat(np.arange(len(rows)), counts)
    slots = np.repeat(ptr[rows] - (np.cumsum(counts) - counts), counts) + np.arange(len(owner))
    return owner, slots if values is None else values[slots]
