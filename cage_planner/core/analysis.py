"""
Closed-list analysis: immobilizing grasps, punctures, caging sets (Section V.A).

Definitions 11-13 read the closed list X as a sequence of openings d(v_i).
Two refinements make them exact and tie-safe (DESIGN.md section 3):

*Punctures.* Definition 13's puncture-related local maxima are, in Prim's
order, exactly the running-maximum records after which the sequence drops:
a node popped below the running maximum M was not reachable below M, so the
search has just crossed a saddle at level M into a new basin. We therefore
detect a *descent event* at position i when ``d_i < M_{i-1} - eps`` and a
*new puncture* when that event's level M_{i-1} exceeds the previous
puncture's level by more than eps. This equals Definition 13 when all values
are distinct and stays correct on plateaus, where the strict inequalities of
Definitions 11-12 see no maximum at all. The puncture grasp itself is the
highest node on the search-tree path from v0 to the first node of the new
basin (the saddle the tree crossed); ties go to the node nearest that basin.

*Immobilizing grasps.* A local minimum of the sequence (Definition 11) is a
local minimum of d on G, but not conversely: two basins entered through the
same saddle show one sequence minimum. We report every popped node whose
neighbours are all at least as high (within eps), grouping adjacent
equal-valued nodes into one plateau and keeping one representative per
plateau (the first popped), which contains every Definition-11 minimum.

The tolerance is ``eps = poly.plateau_eps`` (``tol.plateau * scale``, a length).

The caging set bounded by puncture k is the component of v0 in
``{d < sigma_k}``: in Prim's order exactly the nodes popped before the
puncture node, so its immobilizing grasps are the minima popped before it.
The first puncture bounds the initial set, the last (the maximum of X,
sigma_max) the maximal set, the others the intermediate sets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .graph_protocol import SearchGraph
from .search import SearchTrace


@dataclass(frozen=True)
class Puncture:
    """
    One puncture found in the closed list.

    Attributes
    ----------
    position : int
        Index in X of the puncture (saddle) node.
    node : int
        Node key of the puncture grasp.
    sigma : float
        Its opening: the caging set it bounds is ``[sigma_0, sigma)``.

    """

    position: int
    node: int
    sigma: float


@dataclass(frozen=True)
class ClosedListAnalysis:
    """
    Punctures and immobilizing grasps read off a search trace.

    Attributes
    ----------
    punctures : list of Puncture
        In increasing sigma; the last one has sigma = max(d over X).
    minima_positions : (m,) int
        Positions in X of immobilizing grasps (graph-local minima), v0 first.

    """

    punctures: list[Puncture]
    minima_positions: np.ndarray

    def minima_before(self, position: int) -> np.ndarray:
        """Positions of the immobilizing grasps popped before X[position]."""
        return self.minima_positions[self.minima_positions < position]


#: Traces of at most this many pops are read by :func:`_punctures` as Python lists
#: (an enumeration's searches, a few dozen pops each: a third of the numpy path's
#: time there); longer ones with numpy. The same comparisons of the same floats.
SHORT_TRACE = 256


def analyse_closed_list(graph: SearchGraph, trace: SearchTrace,
                        punctures: list[Puncture] | None = None) -> ClosedListAnalysis:
    """
    Punctures and minima of a search trace (module doc for the rules).

    ``punctures``: ``_punctures(trace, eps)`` if already read (an enumeration's).
    """
    eps = graph.poly.plateau_eps
    return ClosedListAnalysis(
        punctures=_punctures(trace, eps) if punctures is None else punctures,
        minima_positions=_minima(graph, trace, eps),
    )


def _punctures(trace: SearchTrace, eps: float) -> list[Puncture]:
    d = trace.d
    if len(d) < 2:
        return []
    if len(d) <= SHORT_TRACE:
        return _short_punctures(trace, eps)
    running_max = np.maximum.accumulate(d)
    events = np.flatnonzero(d[1:] < running_max[:-1] - eps) + 1
    punctures: list[Puncture] = []
    last_level = -np.inf
    for event in events.tolist():
        level = float(running_max[event - 1])
        if level <= last_level + eps:
            continue
        position = _saddle_on_tree_path(trace, event, level - eps)
        punctures.append(Puncture(position, int(trace.nodes[position]), float(d[position])))
        last_level = level
    return punctures


def _short_punctures(trace: SearchTrace, eps: float) -> list[Puncture]:
    """:func:`_punctures` of a short trace, on Python floats (the same IEEE operations)."""
    d = trace.d.tolist()
    punctures: list[Puncture] = []
    last_level = -np.inf
    level = d[0]   # the running maximum of d[:i]
    for i in range(1, len(d)):
        if d[i] < level - eps and level > last_level + eps:
            position = _saddle_on_tree_path(trace, i, level - eps)
            punctures.append(Puncture(position, int(trace.nodes[position]), d[position]))
            last_level = level
        if d[i] > level:
            level = d[i]
    return punctures


def _saddle_on_tree_path(trace: SearchTrace, event: int, floor: float) -> int:
    """First ancestor of X[event] (walking up the search tree) with d >= floor."""
    position = int(trace.parent[event])
    while position >= 0:
        if trace.d[position] >= floor:
            return position
        position = int(trace.parent[position])
    raise AssertionError('search tree path to a new basin must cross its saddle')


def _minima(graph: SearchGraph, trace: SearchTrace, eps: float) -> np.ndarray:
    d = trace.d
    is_candidate = trace.min_neighbour_d >= d - eps
    is_candidate[0] = True  # v0 is an immobilizing grasp by construction
    if trace.escaped:
        is_candidate[-1] = False  # the escape ends the search; it is not a grasp
    candidates = np.flatnonzero(is_candidate)
    position_of = _positions_near_levels(trace.nodes, d, d[candidates], eps)
    visited: set[int] = set()
    keep = []
    for p in candidates.tolist():
        node = int(trace.nodes[p])
        if node in visited:
            continue
        # Flood the plateau of popped nodes at this opening; it is a minimum
        # only if none of its members has a lower neighbour.
        visited.add(node)
        stack, all_candidates = [node], True
        while stack:
            current = stack.pop()
            for nb in graph.neighbours(current)[0].tolist():
                q = position_of.get(nb)
                if q is None or nb in visited or abs(d[q] - d[p]) > eps:
                    continue
                visited.add(nb)
                all_candidates &= bool(is_candidate[q])
                stack.append(nb)
        if all_candidates:
            keep.append(p)
    return np.asarray(keep, dtype=np.int64)


def _positions_near_levels(nodes: np.ndarray, d: np.ndarray, levels: np.ndarray,
                           eps: float) -> dict[int, int]:
    """
    ``{node: position}`` of the closed-list nodes whose opening is within ``eps`` of a level.

    The plateau flood of :func:`_minima` only steps to nodes within ``eps``
    of the candidate's opening, so the others need no entry: on a search of
    10^6 pops this indexes a handful of nodes instead of all of them. The
    test is the flood's own (``not abs(d[q] - d[p]) > eps``), against the
    nearest level below and above each opening (the rounded difference is
    monotonic in the level, so no other level can be nearer).
    """
    if len(levels) == 0:
        return {}
    if len(d) * len(levels) <= SHORT_TRACE:   # a short trace: the flood's test on every pair
        values = levels.tolist()
        return {node: q for q, (node, dq) in enumerate(zip(nodes.tolist(), d.tolist()))
                if any(not abs(dq - level) > eps for level in values)}
    sorted_levels = np.sort(levels)
    right = np.minimum(np.searchsorted(sorted_levels, d), len(sorted_levels) - 1)
    left = np.maximum(right - 1, 0)
    near = ~(np.abs(d - sorted_levels[right]) > eps) | ~(np.abs(d - sorted_levels[left]) > eps)
    positions = np.flatnonzero(near)
    return dict(zip(nodes[positions].tolist(), positions.tolist()))
