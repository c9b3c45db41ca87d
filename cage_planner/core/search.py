"""
Best-first search of the caging graph (paper Section V).

Open list O ordered by d, closed list X in pop order. Pop the smallest node,
append it to X, stop if it is an escape (d = 0), otherwise push every
neighbour not yet in X or O. Node priorities are the nodes' own d, so this is
Prim's order on the node-weighted graph and max(d over X) is the bottleneck
value sigma_max exactly (DESIGN.md section 3).

:func:`best_first_search` is that loop and reads like the paper; the work
it does per pop (which polychora to evaluate, in look-ahead batches, and
which are pushed already) is :class:`PolychoronBatcher`'s, and no result
depends on it (only ``pairs_evaluated``, which counts that work).

Two engines run this loop with identical answers (the same closed list,
openings, parents, node counts, and pair counts on the same look-ahead;
test/test_engines.py): this module's Python
code, the reference, and the compiled loop of :mod:`kernels` (numba) on a
:class:`~caging_graph.CagingGraph`. ``engine`` (or the environment variable
``CAGE_PLANNER_ENGINE``) picks one: ``'python'``, ``'compiled'``, or
``'auto'`` (the default), which runs the compiled loop from the start when
the kernels are prebuilt (:mod:`prebuilt`: no numba import) or loaded in
the process, and otherwise starts in Python and hands its state over after
:data:`HANDOFF` pops, so a short search never pays numba's import (README,
performance).
"""

from __future__ import annotations

from dataclasses import dataclass
import heapq
import importlib.util
import itertools
import os
import sys
import time
from typing import Callable

import numpy as np

from . import prebuilt
from .caging_graph import CagingGraph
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

#: The compiled engine's look-ahead, for a search it runs from the start: none (1, the
#: popped node alone). Batching spares numpy calls; in compiled code it saves nothing and
#: only evaluates polychora the search may never reach, so the compiled loop evaluates a
#: polychoron when it pushes it and ``pairs_evaluated`` counts that work. A search
#: handed over from Python (``engine='auto'``) keeps the Python engine's schedule, and a
#: ``lookahead`` given explicitly is honoured by both: the same schedule, the same count.
COMPILED_LOOKAHEAD = 1

#: Engines of :func:`best_first_search` (module doc).
ENGINES = ('auto', 'compiled', 'python')

#: Pops after which ``engine='auto'`` loads the compiled loop and hands the search
#: over to it, when the kernels are not loaded in the process yet: numba's import and
#: loading the cached kernels take about 0.7 s of CPU (measured), the Python engine's
#: cost of some 10,000 pops; a search still running after HANDOFF pops is likely a
#: big one, and 4,000 pops bound what a search that ends just after it overpays.
HANDOFF = 4000

#: The compiled loop returns to Python every YIELD_EVERY pops when a time limit is set.
YIELD_EVERY = 1024

#: No nodes (an ``at_minimum`` hook's ``quiet`` when it names none).
_NO_NODES = np.zeros(0, dtype=np.int64)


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
        Candidate feature pairs put through a closed form (with repeats),
        on the search's look-ahead schedule: by default the Python engine's
        batches, none in the compiled engine (:data:`COMPILED_LOOKAHEAD`);
        the same ``lookahead`` gives both engines the same count.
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
                      at_minimum: Callable[[int, float], list[tuple[int, float]]] | None = None,
                      engine: str | None = None,
                      progress: Callable[[int, int, float], None] | None = None) -> SearchTrace:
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
        in Python :data:`LOOKAHEAD`, then :data:`LOOKAHEAD_LONG` after
        :data:`LONG_SEARCH` pops; in a search compiled from its start
        :data:`COMPILED_LOOKAHEAD` (none). No value changes the result,
        only the work, which ``pairs_evaluated`` counts.
    at_minimum : callable, optional
        Called as ``at_minimum(key, d)`` for every popped node none of whose
        neighbours is lower (a contact-space local minimum); returns extra
        neighbours ``[(key, d), ...]`` (the tunnel curves of Section IX.E).
        It may carry ``quiet``, a sorted int64 array of nodes where it is
        known to return ``[]``: the compiled loop does not leave its loop
        to call it there (the Python loop calls it: the same answer).
    engine : {'auto', 'compiled', 'python'}, optional
        Which loop runs (module doc); default: ``CAGE_PLANNER_ENGINE``, else
        ``'auto'``. No choice changes the result. A graph other than a
        ``CagingGraph`` is always searched in Python (``'compiled'`` raises
        TypeError for it).
    progress : callable, optional
        Called as ``progress(pops, nodes seen, d)`` after every pop of the
        Python loop, and as ``progress(pops, nodes seen, d, peak)`` every
        :data:`YIELD_EVERY` pops of the compiled one (``peak``: the largest
        opening popped since the previous call); what it raises ends the
        search (a caller's cancel).

    Returns
    -------
    SearchTrace

    """
    t0 = time.perf_counter()
    handoff = _handoff(engine, graph)
    pairs_before = graph.pairs_evaluated
    deadline = None if time_limit is None else t0 + time_limit
    if handoff == 0:   # compiled from the first pop: v0 alone in O, as pushed below
        closed = _compiled_search(graph, (int(start), float(start_d)), lookahead=lookahead,
                                  max_steps=max_steps, deadline=deadline,
                                  time_limit=time_limit, at_minimum=at_minimum,
                                  progress=progress)
        return _trace(graph, closed, pairs_before, t0)
    eps = graph.poly.plateau_eps
    batcher = PolychoronBatcher(graph, lookahead)
    open_list: list[tuple[float, int, int, int]] = []  # O: (d, tie counter, key, parent in X)
    seen: set[int] = set()  # nodes in X or O
    counter = itertools.count()
    heappush, heappop = heapq.heappush, heapq.heappop

    def push(groups, parent: int) -> None:
        """Add the nodes of ``groups`` ((keys, openings) lists) in neither X nor O to O."""
        for keys, openings in groups:
            if seen.issuperset(keys):  # the common case, checked at C speed
                continue
            for key, value in zip(keys, openings):
                if key not in seen:
                    seen.add(key)
                    heappush(open_list, (value, next(counter), key, parent))

    # Section V: O sorted by d, X in pop order; pop the lowest, stop at an escape,
    # else push the neighbours in neither list
    x_nodes, x_d, x_parent, x_min_nb = [], [], [], []  # X and what the trace keeps of it
    push([([int(start)], [float(start_d)])], -1)
    while open_list and handoff != len(x_nodes):
        d, _, node, parent = heappop(open_list)
        position = len(x_nodes)
        x_nodes.append(node)
        x_d.append(d)
        x_parent.append(parent)
        if graph.is_escape(d):  # the fingers coincide: an escape point (Definition 7)
            x_min_nb.append(np.inf)
            break
        push(batcher.fresh_nodes(node, open_list), position)  # Definition 9 edges
        extra = graph.extra_neighbours(node)  # tunnel edges known up front (Section IX.E)
        if extra:
            push([_unzip(extra)], position)
        if parent >= 0 and x_d[parent] < d - eps:  # a lower neighbour: no minimum
            x_min_nb.append(x_d[parent])
        else:
            x_min_nb.append(_lowest_neighbour(graph, node, d, eps, at_minimum,
                                              lambda groups: push(groups, position)))
        if max_steps is not None and len(x_nodes) >= max_steps:
            raise SearchLimitError(f'search exceeded {max_steps} steps without escaping')
        if deadline is not None and time.perf_counter() > deadline:
            raise SearchLimitError(
                f'search exceeded the time limit of {time_limit:g} s after {len(x_nodes)} steps')
        if progress is not None:
            progress(len(x_nodes), len(seen), d)
    if handoff == len(x_nodes) and open_list and not (x_nodes and graph.is_escape(x_d[-1])):
        closed = _compiled_search(graph, (open_list, seen, next(counter), batcher,
                                          (x_nodes, x_d, x_parent, x_min_nb)),
                                  lookahead=lookahead, max_steps=max_steps, deadline=deadline,
                                  time_limit=time_limit, at_minimum=at_minimum,
                                  progress=progress)
        return _trace(graph, closed, pairs_before, t0)
    return SearchTrace(
        nodes=np.asarray(x_nodes, dtype=np.int64),
        d=np.asarray(x_d),
        parent=np.asarray(x_parent, dtype=np.int64),
        min_neighbour_d=np.asarray(x_min_nb),
        escaped=bool(x_nodes) and bool(graph.is_escape(x_d[-1])),
        nodes_evaluated=len(seen),
        pairs_evaluated=graph.pairs_evaluated - pairs_before,
        seconds=time.perf_counter() - t0,
    )


def _handoff(engine: str | None, graph) -> int | None:
    """Pops after which the compiled loop takes over (None: never), for ``engine``."""
    if engine is None:
        engine = os.environ.get('CAGE_PLANNER_ENGINE', 'auto')
    if engine not in ENGINES:
        raise ValueError(f'engine must be one of {ENGINES}, got {engine!r}')
    compilable = type(graph) is CagingGraph
    if engine == 'python' or (engine == 'auto' and not compilable):
        return None
    if not compilable:
        raise TypeError(f'the compiled engine searches a CagingGraph, not {type(graph).__name__}')
    if engine == 'compiled' or f'{__package__}.kernels' in sys.modules or prebuilt.load():
        return 0   # (auto: prebuilt kernels load in a millisecond, core/prebuilt.py)
    if importlib.util.find_spec('numba') is None:  # auto: numba is optional; not imported here
        return None
    return HANDOFF


def _compiled_search(graph: CagingGraph, python_state, *, lookahead, max_steps, deadline,
                     time_limit, at_minimum, progress=None) -> tuple:
    """
    Run the rest of the search in the compiled loop (:func:`kernels.run`) from the Python state.

    ``python_state`` is ``(open_list, seen, next counter, batcher, X lists)``
    at a pop boundary, or ``(start, start_d)``: a search compiled from its
    start, v0 pushed first as the Python loop pushes it (counter 0, no
    parent), nothing evaluated. Returns ``(nodes, d, parent, min_nb,
    nodes_evaluated)``.
    """
    from . import kernels
    start, start_d = python_state if len(python_state) == 2 else (-1, 0.0)
    state = kernels.LoopState.take(graph, clear=start < 0)   # else emptied by run, which
    if start < 0:                                            # pushes v0 first (its cfg)
        open_list, seen, counter, batcher, closed = python_state
        state.load(open_list, seen, counter, batcher.pushed, batcher.evaluated, closed)
    poly, st = graph.poly, state.st
    eps = poly.plateau_eps
    if lookahead is None:  # the compiled schedule (COMPILED_LOOKAHEAD), or Python's
        lookahead = COMPILED_LOOKAHEAD if start >= 0 else 0   # carried on (0: its default)
    cfg = np.array([graph.n_features, poly.n_faces, poly.n_vertices, poly.n_edges, lookahead,
                    -1 if max_steps is None else max_steps,
                    0 if deadline is None and progress is None else YIELD_EVERY,
                    at_minimum is not None,
                    state.per_node, state.max_pairs, start, 1, state.LOWS_UNTIL, state.HOT],
                   dtype=np.int64)
    geo = np.array([poly.tol.interior, poly.tol.parallel ** 2, eps, graph._escape_below,
                    start_d])
    quiet = getattr(at_minimum, 'quiet', None)
    quiet = _NO_NODES if quiet is None else quiet
    reported, peak = 0, 0.0  # for progress: pops already scanned for their largest opening
    while True:
        status, state.h, state.seen, state.ptab, *x = kernels.run(
            state.floats, state.ints, *state.polygon, state.inc_ptr, state.inc_faces,
            graph.tunnel_nodes(), geo,
            cfg, state.h, st, state.seen, state.ptab, *state.x, state.stars, *state.lows,
            quiet)
        state.x = x_nodes, x_d, x_parent, x_min = tuple(x)
        if status in (kernels.DONE, kernels.ESCAPED):
            break
        if status in (kernels.EXTRA, kernels.MINIMUM):
            position = int(st[kernels.S_STATUS_NODE])
            node, d, parent = int(x_nodes[position]), float(x_d[position]), int(x_parent[position])

            def push(groups, position=position) -> None:
                for keys, openings in groups:
                    state.push(keys, openings, position)
            if status == kernels.EXTRA:  # as the Python loop does it
                push([_unzip(graph.extra_neighbours(node))])
                if parent >= 0 and x_d[parent] < d - eps:
                    x_min[position] = x_d[parent]
                else:
                    x_min[position] = _lowest_neighbour(graph, node, d, eps, at_minimum, push)
            else:  # a contact-space minimum: the hook (Section IX.E)
                ends = at_minimum(node, d)
                lowest = float(x_min[position])
                for _, value in ends:
                    lowest = min(lowest, value)
                push([_unzip(ends)])
                x_min[position] = lowest
            status = kernels.LIMIT if max_steps is not None and st[kernels.S_NX] >= max_steps \
                else kernels.YIELD
        if status == kernels.LIMIT:
            raise SearchLimitError(f'search exceeded {max_steps} steps without escaping')
        if progress is not None:  # every YIELD_EVERY pops at most: what it raises ends the search
            count = int(st[kernels.S_NX])
            if count > reported:  # the largest opening popped since the last call, too
                peak = max(peak, float(state.x[1][reported:count].max()))
                reported = count
            progress(count, int(st[kernels.S_SEEN]), float(state.x[1][count - 1]), peak)
        if deadline is not None and time.perf_counter() > deadline:
            raise SearchLimitError(
                f'search exceeded the time limit of {time_limit:g} s after '
                f'{int(st[kernels.S_NX])} steps')
    count = int(st[kernels.S_NX])
    graph.pairs_evaluated += int(st[kernels.S_PAIRS])
    closed = tuple(a[:count].copy() for a in state.x) + (int(st[kernels.S_SEEN]),)
    state.give_back(graph)  # (not after a raise: the next search builds its own)
    return closed


def _trace(graph, closed, pairs_before: int, t0: float) -> SearchTrace:
    """Return the :class:`SearchTrace` of a compiled search's closed list."""
    nodes, d, parent, min_nb, nodes_evaluated = closed
    return SearchTrace(
        nodes=nodes, d=d, parent=parent, min_neighbour_d=min_nb,
        escaped=bool(len(nodes)) and bool(graph.is_escape(d[-1])),
        nodes_evaluated=nodes_evaluated,
        pairs_evaluated=graph.pairs_evaluated - pairs_before,
        seconds=time.perf_counter() - t0,
    )


def warm_up() -> None:
    """Compile (or load from numba's cache) the compiled engine: one search on a tetrahedron."""
    from .polyhedron import Polyhedron
    poly = Polyhedron.from_arrays(
        np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
        np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
    graph = CagingGraph(poly)
    start = graph.key(1, 2)
    best_first_search(graph, start, graph.record(start).d, engine='compiled',
                      at_minimum=lambda key, d: [])
    from . import kernels  # and the neighbourhoods' closed forms, as the graph calls them
    graph._compiled_nodes_in_products(kernels, [graph._star(1)], [graph._star(2)])


def load_cached_kernels() -> bool:
    """
    Load the compiled engine when numba's cache holds it, without compiling; True if loaded.

    For processes that fork workers (``app/worker_preload.py``): with the
    kernels loaded, ``engine='auto'`` searches compiled from the first pop
    and no worker pays numba's import. When the cache lacks the main loop
    (or numba is missing) nothing is compiled (about 10 s) and the kernels
    module is unloaded again, so ``'auto'`` still hands over after
    :data:`HANDOFF` pops; numba itself may stay imported.
    """
    if importlib.util.find_spec('numba') is None:
        return False
    name = f'{__package__}.kernels'
    loaded = name in sys.modules
    from . import kernels
    try:  # prebuilt (core/prebuilt.py), or numba's own check: its index for this
        cached = kernels.PREBUILT or all(   # source (a stale one reads as empty)
            bool(kernel._cache._cache_file._load_index())
            for kernel in (kernels.run, kernels.product_nodes))
    except Exception:  # noqa: B902  numba internals of another version: do not guess
        cached = False
    if not cached:
        if not loaded:
            sys.modules.pop(name, None)
            vars(sys.modules[__package__]).pop('kernels', None)
        return False
    warm_up()
    return True


def _lowest_neighbour(graph: SearchGraph, node: int, d: float, eps: float, at_minimum,
                      push) -> float:
    """
    Return the lowest opening next to ``node``, which has no lower parent (see SearchTrace).

    Parameters
    ----------
    graph : SearchGraph
        The graph searched.
    node : int
        The node just popped.
    d : float
        Its opening (metres).
    eps : float
        Plateau tolerance (metres).
    at_minimum : callable or None
        The search's hook: at a contact-space minimum (no neighbour below
        ``d - eps``) it may name tunnel-curve neighbours ``[(key, d), ...]``.
    push : callable
        ``push(groups)`` adds the nodes of ``(keys, openings)`` groups to the
        open list as neighbours of ``node``.

    """
    keys, nd = graph.neighbours(node)
    lowest = float(nd.min()) if len(nd) else np.inf
    if at_minimum is not None and lowest >= d - eps:
        ends = at_minimum(node, d)
        for _, value in ends:
            lowest = min(lowest, value)
        push([_unzip(ends)])
    return lowest


def _unzip(pairs: list[tuple[int, float]]) -> tuple[list[int], list[float]]:
    """Split ``[(key, d), ...]`` into a keys list and an openings list."""
    return [k for k, _ in pairs], [v for _, v in pairs]


class PolychoronBatcher:
    """
    Hands the search the polychora to push at each pop, evaluated in look-ahead batches.

    Each polychoron's boundary nodes are pushed once, when the first node on
    it is popped: any later node on it finds them seen already, so the set
    of pushed nodes (and Prim's order) is that of full neighbourhoods. When
    the popped node's polychora are not all evaluated yet, the polychora of
    the nodes next in line (the top of the heap) join the batch. That
    changes only the work per call, never a result.

    Parameters
    ----------
    graph : SearchGraph
        The graph searched.
    lookahead : int or None
        Open nodes whose polychora join a batch (>= 1, fixed); None:
        :data:`LOOKAHEAD`, then :data:`LOOKAHEAD_LONG` after
        :data:`LONG_SEARCH` pops.

    """

    def __init__(self, graph: SearchGraph, lookahead: int | None):
        self.graph = graph
        self.lookahead = lookahead
        self.pops = 0
        self.pushed: set[int] = set()  # polychora whose nodes were pushed
        # polychoron id -> (node keys, openings) as lists, evaluated, not yet pushed
        self.cached: dict[int, tuple[list[int], list[float]]] = {}
        self.evaluated: set[int] = set()  # pushed | cached: never evaluated twice
        # open node -> graph.polychora(node), computed once (the look-ahead asks
        # for the same heap-top nodes again and again); dropped when it is popped
        self.polychora_of: dict[int, list[int]] = {}
        # open nodes whose polychora are all evaluated already (a look-ahead took
        # them): they add nothing to a later look-ahead, so it skips them
        self.covered: set[int] = set()

    def fresh_nodes(self, node: int, open_list: list) -> list[tuple[list[int], list[float]]]:
        """
        Return the nodes of the polychora at ``node`` not pushed before, and mark them pushed.

        Parameters
        ----------
        node : int
            The node just popped (once per pop, in pop order).
        open_list : list
            The search's heap O after the pop; its first entries are the
            look-ahead.

        Returns
        -------
        list of (list of int, list of float)
            Node keys and openings (metres) of each fresh polychoron, in
            the order of ``graph.polychora(node)``.

        """
        position, self.pops = self.pops, self.pops + 1
        pushed, cached = self.pushed, self.cached
        polychora = self.polychora_of.pop(node, None)
        if polychora is None:
            polychora = self.graph.polychora(node)
        self.covered.discard(node)
        fresh = [p for p in polychora if p not in pushed]
        missing = [p for p in fresh if p not in cached]
        if missing:
            self._evaluate(missing, open_list[:self._window(position) - 1])
        pushed.update(fresh)
        return [cached.pop(p) for p in fresh]

    def _window(self, position: int) -> int:
        if self.lookahead is not None:
            return self.lookahead
        return LOOKAHEAD_LONG if position >= LONG_SEARCH else LOOKAHEAD

    def _evaluate(self, missing: list[int], ahead_entries: list) -> None:
        """Evaluate ``missing`` and the unevaluated polychora of the look-ahead entries."""
        ahead: set[int] = set()
        covered, polychora_of = self.covered, self.polychora_of  # locals: a hot loop
        for entry in ahead_entries:
            key = entry[2]
            if key in covered:
                continue
            polys = polychora_of.get(key)
            if polys is None:
                polys = polychora_of[key] = self.graph.polychora(key)
            ahead.update(polys)
            covered.add(key)
        ahead -= self.evaluated
        batch = missing + sorted(ahead.difference(missing))
        self.cached.update(zip(batch, self.graph.polychoron_node_lists(batch)))
        self.evaluated.update(batch)
