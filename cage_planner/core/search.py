"""
Best-first search of the caging graph (paper Section V).

Open list O ordered by d, closed list X in pop order. Pop the smallest node,
append it to X, stop if it is an escape (d = 0), otherwise push every
neighbour not yet in X or O. Node priorities are the nodes' own d, so this is
Prim's order on the node-weighted graph and max(d over X) is the bottleneck
value sigma_max exactly (DESIGN.md section 3).
"""

from __future__ import annotations

from dataclasses import dataclass
import heapq
import itertools
import time
from typing import Callable

import numpy as np

from .exceptions import SearchLimitError
from .graph_protocol import SearchGraph


#: Open nodes whose polychora are evaluated together with the popped node's
#: (look-ahead batching). It changes no result, only the work per call: the
#: nodes at the top of the heap are the next to be popped.
LOOKAHEAD = 16

#: A search still running after LONG_SEARCH pops is a big cage: it looks
#: further ahead (LOOKAHEAD_LONG), for fewer, larger numpy batches. Short
#: searches keep LOOKAHEAD, where a wide look-ahead evaluates polychora the
#: search never reaches (the 672-face demo: 2.3x the pairs at 128).
LONG_SEARCH = 1024
LOOKAHEAD_LONG = 128


@dataclass(frozen=True)
class SearchTrace:
    """
    What the search saw, in pop order.

    Attributes
    ----------
    nodes : (k,) int64
        Closed list X: node keys in the order they were popped.
    d : (k,) float
        Opening of each node of X (metres).
    parent : (k,) int
        Position in X of the node that first pushed each node (-1 for v0).
    min_neighbour_d : (k,) float
        The opening of a lower neighbour of each popped node when it has one
        (its parent, when that is lower), else the smallest opening among its
        neighbours (inf if none): tells graph-local minima apart (see
        :mod:`analysis`).
    escaped : bool
        The last node of X is an escape.
    nodes_evaluated : int
        Distinct nodes of G whose opening the search computed (closed and
        open lists): the paper's "nodes checked".
    pairs_evaluated : int
        Candidate feature pairs put through a closed form (with repeats).
    seconds : float
        Wall time of the search.

    """

    nodes: np.ndarray
    d: np.ndarray
    parent: np.ndarray
    min_neighbour_d: np.ndarray
    escaped: bool
    nodes_evaluated: int
    pairs_evaluated: int
    seconds: float

    @property
    def steps(self) -> int:
        """Return the number of pops (length of the closed list)."""
        return len(self.nodes)


def best_first_search(graph: SearchGraph, start: int, start_d: float, *,
                      time_limit: float | None = None, max_steps: int | None = None,
                      lookahead: int | None = None,
                      at_minimum: Callable[[int, float], list[tuple[int, float]]] | None = None
                      ) -> SearchTrace:
    """
    Search G from node ``start`` until the first escape.

    Parameters
    ----------
    graph : SearchGraph
        The caging graph G of the object (a ``CagingGraph``, or any graph
        implementing :class:`graph_protocol.SearchGraph`).
    start : int
        Node key of the initial immobilizing grasp v0.
    start_d : float
        Its opening.
    time_limit : float, optional
        Seconds; exceeding it raises :class:`SearchLimitError`.
    max_steps : int, optional
        Pops; exceeding it raises :class:`SearchLimitError`.
    lookahead : int, optional
        Open nodes whose polychora join each batch (>= 1, fixed); default:
        :data:`LOOKAHEAD`, then :data:`LOOKAHEAD_LONG` after
        :data:`LONG_SEARCH` pops. No value changes the result.
    at_minimum : callable, optional
        Called as ``at_minimum(key, d)`` for every popped node none of whose
        neighbours is lower (a contact-space local minimum); returns extra
        neighbours ``[(key, d), ...]`` (the tunnel curves of Section IX.E).

    Returns
    -------
    SearchTrace

    """
    t0 = time.perf_counter()
    pairs_before = graph.pairs_evaluated
    deadline = None if time_limit is None else t0 + time_limit
    counter = itertools.count()
    window = LOOKAHEAD if lookahead is None else lookahead
    eps = graph.poly.plateau_eps
    heappush, heappop = heapq.heappush, heapq.heappop
    # heap entries: (d, tie-breaking counter, node key, parent position in X)
    open_heap = [(float(start_d), next(counter), int(start), -1)]
    seen = {int(start)}
    # Each polychoron's boundary nodes are pushed once, when the first node on
    # it is popped: any later node on it finds them seen already, so the set
    # of pushed nodes (and Prim's order) is that of full neighbourhoods.
    pushed: set[int] = set()
    # polychoron id -> (node keys, openings) as lists, evaluated, not yet pushed
    cached: dict[int, tuple[list[int], list[float]]] = {}
    evaluated: set[int] = set()  # pushed | cached: never evaluated twice
    # open node -> graph.polychora(node), computed once (the look-ahead asks
    # for the same heap-top nodes again and again); dropped when it is popped
    polychora_of: dict[int, list[int]] = {}
    # open nodes whose polychora are all evaluated already (a look-ahead took
    # them): they add nothing to a later look-ahead, so it skips them
    covered: set[int] = set()
    order, openings, parents, min_nb = [], [], [], []
    escaped = False
    while open_heap:
        d, _, node, parent = heappop(open_heap)
        position = len(order)
        order.append(node)
        openings.append(d)
        parents.append(parent)
        if graph.is_escape(d):
            min_nb.append(np.inf)
            escaped = True
            break
        polychora = polychora_of.pop(node, None)
        if polychora is None:
            polychora = graph.polychora(node)
        covered.discard(node)
        fresh = [p for p in polychora if p not in pushed]
        missing = [p for p in fresh if p not in cached]
        if missing:
            # the polychora of the nodes next in line (heap order) join the batch
            ahead = set()
            if lookahead is None and position >= LONG_SEARCH:
                window = LOOKAHEAD_LONG
            for entry in open_heap[:window - 1]:
                key = entry[2]
                if key in covered:
                    continue
                polys = polychora_of.get(key)
                if polys is None:
                    polys = polychora_of[key] = graph.polychora(key)
                ahead.update(polys)
                covered.add(key)
            ahead = ahead - evaluated
            batch = missing + sorted(ahead.difference(missing))
            cached.update(zip(batch, graph.polychoron_node_lists(batch)))
            evaluated.update(batch)
        for p in fresh:
            pushed.add(p)
            keys, nd = cached.pop(p)
            if seen.issuperset(keys):  # the common case, checked at C speed
                continue
            for nb, value in zip(keys, nd):
                if nb not in seen:
                    seen.add(nb)
                    heappush(open_heap, (value, next(counter), nb, position))
        for nb, value in graph.extra_neighbours(node):  # tunnel edges known up front
            if nb not in seen:
                seen.add(nb)
                heappush(open_heap, (value, next(counter), nb, position))
        if parent >= 0 and openings[parent] < d - eps:  # the common case, inline
            min_nb.append(openings[parent])
        else:
            min_nb.append(_lowest_neighbour(graph, node, d, parent, openings, eps, at_minimum,
                                            open_heap, seen, counter, position))
        if max_steps is not None and len(order) >= max_steps:
            raise SearchLimitError(f'search exceeded {max_steps} steps without escaping')
        if deadline is not None and time.perf_counter() > deadline:
            raise SearchLimitError(
                f'search exceeded the time limit of {time_limit:g} s after {len(order)} steps')
    return SearchTrace(
        nodes=np.asarray(order, dtype=np.int64),
        d=np.asarray(openings),
        parent=np.asarray(parents, dtype=np.int64),
        min_neighbour_d=np.asarray(min_nb),
        escaped=escaped,
        nodes_evaluated=len(seen),
        pairs_evaluated=graph.pairs_evaluated - pairs_before,
        seconds=time.perf_counter() - t0,
    )


def _lowest_neighbour(graph, node, d, parent, openings, eps, at_minimum, open_heap, seen,
                      counter, position) -> float:
    """
    Return the opening of a lower neighbour of ``node``, or its lowest one (see SearchTrace).

    The parent is a neighbour: when it is lower, ``node`` is no minimum and its
    opening says so. Otherwise the full neighbourhood decides, and at a
    contact-space minimum ``at_minimum`` may add tunnel-curve neighbours,
    pushed here like any other.
    """
    if parent >= 0 and openings[parent] < d - eps:
        return openings[parent]
    keys, nd = graph.neighbours(node)
    lowest = float(nd.min()) if len(nd) else np.inf
    if at_minimum is not None and lowest >= d - eps:
        for nb, value in at_minimum(node, d):
            lowest = min(lowest, value)
            if nb not in seen:
                seen.add(nb)
                heapq.heappush(open_heap, (value, next(counter), nb, position))
    return lowest
