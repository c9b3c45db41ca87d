"""A hand-written graph implementing the search's protocol (graph_protocol.SearchGraph)."""

from types import SimpleNamespace

import numpy as np

from cage_planner.core import TOL


class GraphStub:
    """
    A small graph given by an explicit adjacency and openings.

    Each node is its own "polychoron" holding its whole neighbourhood (as the
    bench's eager baseline does), so ``best_first_search`` runs on it.
    Openings default to NaN for the analysis tests, which read them from the
    trace; a node of opening 0 is an escape. The plateau tolerance is
    ``TOL.plateau`` (scale 1) unless ``eps`` is given (a power of two makes
    openings such as ``3 - eps`` exact, for ties at exactly eps).
    """

    def __init__(self, adjacency, d=None, eps=TOL.plateau * 1.0):
        self.poly = SimpleNamespace(plateau_eps=float(eps))
        self.pairs_evaluated = 0
        self._adjacency = adjacency
        self._d = d

    def _opening(self, node):
        return np.nan if self._d is None else float(self._d[node])

    def is_escape(self, d):
        return d <= 0.0

    def neighbours(self, node):
        keys = sorted(self._adjacency.get(node, ()))
        return (np.array(keys, dtype=np.int64),
                np.array([self._opening(k) for k in keys], dtype=float))

    def extra_neighbours(self, node):
        return []

    def polychora(self, node):
        return [int(node)]

    def polychoron_node_lists(self, ids):
        self.pairs_evaluated += len(ids)
        out = []
        for node in ids:
            keys = sorted(self._adjacency.get(node, ()) | {node})
            out.append((keys, [self._opening(k) for k in keys]))
        return out


class RecordGraphStub(GraphStub):
    """
    A GraphStub whose nodes are grasps, for the result assembly (caging_sets).

    Node k is the vertex pair (2k, 2k + 1) (``features``) with the fingers at
    ``centre +- (0, 0, d_k / 2)``: finger x above for even k, below for odd k
    (the stored order of odd nodes is the reverse of the even ones', so
    orienting them near another grasp swaps them). Labels are ``"vertex i"``.
    """

    CENTRE = np.array([10.0, 0.0, 0.0])

    def __init__(self, adjacency, d, eps=TOL.plateau * 1.0):
        super().__init__(adjacency, d=d, eps=eps)
        self.poly.feature_kind = lambda feature: 0
        self.poly.feature_label = lambda feature: f'vertex {int(feature)}'

    def features(self, node):
        return 2 * int(node), 2 * int(node) + 1

    def record(self, node):
        d = self._opening(node)
        up = self.CENTRE + [0.0, 0.0, d / 2]
        down = self.CENTRE - [0.0, 0.0, d / 2]
        x, y = self.features(node)
        p1, p2 = (up, down) if int(node) % 2 == 0 else (down, up)
        return SimpleNamespace(key=int(node), x=x, y=y, p1=p1, p2=p2, d=d)
