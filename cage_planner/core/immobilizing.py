"""
Enumerate the immobilizing grasps of an object and rank their cages.

An immobilizing grasp (in contact space) is a local minimum of d on the
caging graph with d > 0 (Section V.A: the minima of the closed list). To find
them all without expanding every node's neighbourhood, a first-order test
screens every node of G in vectorised chunks, then the graph decides:

*Screen (necessary).* With finger points p, q and g = p - q, moving finger 1
in a surface direction t changes d at the rate ``t.g / d``; at a minimum no
direction may decrease it, for either finger. The surface directions at p
form a cone whose extreme rays are known per kind of feature, and a linear
function is smallest on an extreme ray, so it suffices to check

* p at a vertex: every incident edge direction ``x_w - x_u``;
* p inside an edge: the two in-face directions perpendicular to the edge
  (along the edge the rate is 0: p is a foot of a perpendicular);
* p inside a face: nothing (g is along the face normal, every rate is 0).

Rates within ``tol.interior * |t| |g|`` of 0 pass, so ties and plateaus go
to the graph.

*Decide (exact on G).* A screened node is a minimum when the plateau of
equal openings holding it has no neighbour below (``squeeze.plateau_exit``);
a plateau yields one grasp.

*Classify.* A contact-space minimum whose free space M_i is not empty is a
false immobilizing grasp (Theorem 1, Section IX.C,
:mod:`classification`): dropped, unless ``tunnels=False`` asks for the
plain contact-space answer.

Each grasp then gets its caging sets by the same search as a request
(:func:`caging_sets.plan_cage_at_node`, with tunnel curves) and the list is
ranked by robustness ``sigma_max - sigma_0``, largest first.

*Filter.* A cage shallower than ``min_depth`` (default
``Tolerances.min_depth`` of the object's size) is not a usable cage (float
or tessellation noise, DESIGN.md section 6b): it is dropped. Near-duplicate
cages are then merged (:func:`dedupe`): one is kept, the others are listed
in its ``duplicates``.

Cost: the screen considers O(nv^2 + nv ne + nv nf + ne^2) pairs (as
``count_nodes``) in bounded blocks (:func:`iter_screened`: memory O(n)
tables plus ``BLOCK_ELEMENTS``), and a bound per block drops almost all of
them before any closed form is evaluated; on a big mesh it runs compiled
(:mod:`screen_kernels`, the same answers bit for bit: a 5k-face scan's
2.2-2.5 s of numpy become about 0.2 s); then one search per minimum.
A noisy scan has thousands of minima (2,116 on a 5k-face blob), each
searched in full (one search = a few dozen pops there), so what is around
the searches counts: the search's JSON result (its escape path, the closed
list's points, its minima; about 1 ms one by one) is assembled only for a cage that
is listed: caged and depth come from the trace's punctures, and with
``max_results`` only the best are assembled (:class:`_Searches`); listed
results are assembled in blocks (their traces' closed forms evaluated at
once, each result's rows oriented at once, grasps shared between results:
1.5 s of CPU one by one on that blob, 0.56 s in blocks); each true
minimum is classified once, not again by its own search's tunnel hook, and
all of them in vectorised blocks (:func:`_false_minima`: 1.6 s of CPU one
by one on that blob, 0.17 s in blocks, most of it building the link
loops); many searches run on the compiled engine (:func:`_load_compiled_engine`);
node records are remembered (:func:`_memoise_records`). Every search still
runs in full and in the same order, on the same graph, so tunnel edges a
search adds serve the later ones as before and every answer is the same
(``fast=False`` is the reference loop, test_grasps_fast.py). An early stop
of the searches whose cage is shallow (below ``min_depth``), sharing known
escape levels between searches, is not done: a search adds tunnel edges
and its trace's exact puncture (not a bound) decides the depth filter, and
a shallow search is as short as a few dozen pops, so little would be saved.
Where the memory went before (1,792-face UV sphere, 4.8 GB peak, measured
with getrusage on the screen alone, the searches added nothing): the
screen gathered each pair's edge directions, padded to the largest vertex
degree (32 at a UV sphere's poles), for 1M-pair chunks, and kept several
such (1M, 32, 3) arrays alive at once.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import importlib.util
import os
import sys
import time

import numpy as np

from . import prebuilt
from .analysis import _punctures
from .caging_graph import CagingGraph
from .caging_sets import (_grasp, assemble_result, CagingResult, Grasp, grasp_to_user,
                          plan_cage_at_node, to_user_frame, trace_batches)
from .classification import classify_node, false_immobilizing_nodes
from .collector import paused_during
from .critical_points import CLOSED_FORMS, dot, EE, VE, VF, VV
from .exceptions import SearchLimitError
from .polyhedron import Polyhedron
from .search import best_first_search, ENGINES
from .squeeze import plateau_exit, SqueezeResult
from .tunnels import TunnelSet


#: Elements (candidate pairs x extreme directions x corners) per vectorised
#: block of the screen. It bounds the screen's working memory (a few float64
#: arrays of this many elements, ~50 MB in all) whatever the mesh size: a
#: block holds fewer pairs where vertices have more edges (a UV sphere's poles).
BLOCK_ELEMENTS = 1 << 19


#: Relative float allowance of the pruning bounds (see :func:`iter_screened`).
FLOAT_SLACK = 1e-12

#: Edge directions per vertex the pruning uses (a subset: see :func:`iter_screened`).
PRUNE_DIRECTIONS = 6

#: Screened nodes whose neighbourhoods the plateau tests evaluate in one batch
#: (:func:`_memoise_neighbours`).
PREFETCH = 256

#: Minima classified in one vectorised batch between two time checks
#: (:func:`_false_minima`).
CLASSIFY_BLOCK = 256

#: Kept cages whose results are assembled together (:class:`_Searches`).
ASSEMBLE_BLOCK = 64

#: Searches from which an enumeration loads the compiled engine up front
#: (:func:`_load_compiled_engine`).
COMPILED_FROM = 64


@dataclass(frozen=True)
class RankedCage:
    """
    One immobilizing grasp with its caging sets.

    Attributes
    ----------
    grasp : Grasp
        The immobilizing grasp (sigma_0 = ``grasp.distance``).
    result : CagingResult
        Its caging sets, searched from the grasp.
    robustness : float
        ``sigma_max - sigma_0`` (metres): how far the fingers may open and
        still hold the object caged.
    relative_robustness : float
        ``robustness / poly.scale``: the depth relative to the object's size
        (bounding-box diagonal), dimensionless, comparable across objects
        and with ``Tolerances.min_depth``.
    duplicates : tuple of Grasp
        Near-duplicates dropped in favour of this grasp (the same cage by
        symmetry or through adjacent features: see :func:`dedupe`).
    body : int
        Index of the body the grasp holds, for an object of several separate
        bodies (:func:`find_grasps_on_bodies`); 0 for one polyhedron.

    """

    grasp: Grasp
    result: CagingResult
    robustness: float
    relative_robustness: float
    duplicates: tuple[Grasp, ...] = ()
    body: int = 0


@paused_during   # it keeps the objects it makes until it returns (collector module doc)
def find_immobilizing_grasps(poly: Polyhedron, max_results: int | None = None, *,
                             time_limit: float | None = None, tunnels: bool = True,
                             min_depth: float | None = None, dedupe_copies: bool = True,
                             prune: bool = True, fast: bool = True,
                             chunk: int = BLOCK_ELEMENTS, check=None) -> 'RankedCages':
    """
    All immobilizing grasps of ``poly``, ranked by robustness.

    Parameters
    ----------
    poly : Polyhedron
        The object.
    max_results : int, optional
        Keep the best this many.
    time_limit : float, optional
        Seconds for the whole enumeration. When it runs out the cages found
        so far are returned, with ``partial`` set (checked before every
        screening block, plateau, block of classifications and search pop:
        a few milliseconds apart).
    tunnels : bool
        True (default): only true immobilizing grasps (Theorem 1; false ones,
        Section IX.C, are dropped) and caging sets with tunnel curves. False:
        every contact-space minimum and plain contact-space cages.
    min_depth : float, optional
        Smallest cage depth ``sigma_max - sigma_0`` kept (a length, the
        mesh's unit); shallower cages are dropped. None (default):
        ``poly.tol.min_depth * poly.scale`` (:class:`Tolerances`); 0 keeps
        every cage.
    dedupe_copies : bool
        Merge near-duplicate cages (:func:`dedupe`; default). False lists
        every symmetric copy.
    prune : bool
        Drop pairs that cannot pass the screen before their closed forms
        (:func:`iter_screened`; changes no answer, only the work). False: the
        plain screen, kept as a reference.
    fast : bool
        The enumeration's shortcuts (default; module doc, *Cost*): a result
        is assembled only for a listed cage, minima are classified once (in
        vectorised blocks), the compiled engine runs the searches when there
        are many, node records are remembered. They change no answer, only the work. False: every
        minimum through ``plan_cage_at_node`` as before, kept as the
        reference (tested equal, bench/bench_grasps.py's baseline).
    chunk : int
        Elements (pairs x directions x corners) per screening block: the
        screen's memory is O(n) tables plus a few arrays of this size.
    check : callable, optional
        Called with no argument where the time limit is checked (every
        screening block, plateau, block of classifications and search); what it
        raises propagates: a caller's cooperative cancel (the worker pool's).

    Returns
    -------
    RankedCages
        A list of :class:`RankedCage`, best first, with ``partial`` and
        ``stats``.

    """
    if poly.working is not poly:   # an extreme size or a far frame (polyhedron module doc)
        return _in_working_frame(poly, max_results, time_limit=time_limit, tunnels=tunnels,
                                 min_depth=min_depth, dedupe_copies=dedupe_copies, prune=prune,
                                 fast=fast, chunk=chunk, check=check)
    t0 = time.perf_counter()
    deadline = None if time_limit is None else t0 + time_limit
    if min_depth is None:
        min_depth = poly.tol.min_depth * poly.scale
    graph = CagingGraph(poly)
    prefetch = remember = None
    if fast:
        remember = _memoise_records(graph)
        prefetch = _memoise_neighbours(graph)
    eps = poly.plateau_eps
    stats = dict.fromkeys(('screened', 'minima', 'false', 'searched', 'not_caged', 'shallow',
                           'duplicates', 'assembled', 'flushes'), 0)
    clear: set[int] = set()   # nodes classified as no false immobilizing grasp (no tunnel)
    partial = False
    found: list[_Found] = []
    try:
        keys, openings = screen_minima(poly, graph, chunk, deadline, prune, check=check)
        stats['screened'] = len(keys)
        if fast and ('numba' in sys.modules or prebuilt.load()):   # cheap now: the plateau
            _load_compiled_engine(len(keys))   # tests' and classification's products compiled
        minima, covered = [], set()
        ordered = sorted(zip(keys.tolist(), openings.tolist()), key=lambda kv: kv[1])
        for index, (key, level) in enumerate(ordered):
            if key in covered:
                continue
            _check_deadline(deadline, time_limit, check)
            if prefetch is not None:   # the next screened nodes' neighbourhoods, in one batch
                prefetch(key, lambda: [k for k, _ in ordered[index:index + PREFETCH]
                                       if k not in covered])
            way_down, plateau = plateau_exit(graph, key, level, eps)
            if way_down is None:
                minima.append(key)
                covered |= plateau
        stats['minima'] = len(minima)
        if remember is not None:   # every later step reads the minima's records
            remember(minima)
        if tunnels:
            false = _false_minima(graph, minima, fast, deadline, time_limit, check)
            true_minima = [key for key, is_false in zip(minima, false) if not is_false]
            stats['false'] = len(minima) - len(true_minima)
            minima = true_minima
            clear.update(minima)
        if fast:
            _load_compiled_engine(len(minima))
        search = _Searches(graph, tunnels, clear if fast else None,
                           defer=fast and max_results is not None, stats=stats)
        for key in minima:
            if check is not None:
                check()
            remaining = None if deadline is None else max(0.0, deadline - time.perf_counter())
            if fast:
                entry = search(key, remaining)
            else:  # the reference: every cage searched and assembled in full
                entry = search.reference(key, remaining)
            stats['searched'] += 1
            if entry is None:
                stats['not_caged'] += 1
                continue  # a degenerate minimum whose cage is empty
            if entry.robustness < min_depth:
                stats['shallow'] += 1
                continue  # too shallow to be a usable cage (Tolerances.min_depth)
            search.keep(entry)
            found.append(entry)
    except SearchLimitError:
        if deadline is None:
            raise  # not our time limit: a search bound of its own
        partial = True  # out of time: what was found so far, marked partial
    if found:
        search.drain()   # every kept cage not deferred is assembled, as it was kept
    found.sort(key=lambda f: (-f.robustness, f.sigma_0))
    if dedupe_copies:
        groups = _groups([(f.sigma_0, f.sigma_max) for f in found], eps)
    else:
        groups = [[k] for k in range(len(found))]
    stats['duplicates'] = len(found) - len(groups)
    if found:
        search.assemble([found[group[0]] for group in groups[:max_results]])
    ranked = []
    for group in groups[:max_results]:
        first = found[group[0]]
        result = search.result(first)
        copies = tuple(search.grasp(found[k]) for k in group[1:])
        ranked.append(RankedCage(result.immobilizing, result, first.robustness,
                                 first.robustness / poly.scale, copies))
    stats['seconds'] = time.perf_counter() - t0
    return RankedCages(ranked, partial, stats)


def _false_minima(graph: CagingGraph, minima: list[int], fast: bool, deadline, time_limit,
                  check) -> list[bool]:
    """
    Return whether each minimum is a false immobilizing grasp (Theorem 1, Section IX.C).

    Fast: :data:`CLASSIFY_BLOCK` minima at a time
    (:func:`classification.false_immobilizing_nodes`, the same answers),
    the time checked before each block; else one by one
    (``classify_node``, the reference), the time checked before each.
    """
    if not fast:
        false = []
        for key in minima:
            _check_deadline(deadline, time_limit, check)
            false.append(classify_node(graph, key).false_immobilizing)
        return false
    false = []
    for start in range(0, len(minima), CLASSIFY_BLOCK):
        _check_deadline(deadline, time_limit, check)
        false += false_immobilizing_nodes(graph, minima[start:start + CLASSIFY_BLOCK]).tolist()
    return false


def _in_working_frame(poly: Polyhedron, max_results, *, min_depth, **options) -> 'RankedCages':
    """Enumerate on ``poly.working`` and map every grasp, result and length back."""
    frame = poly.frame
    if min_depth is not None:   # a length in the user's unit; a power of two: exact
        min_depth = float(np.ldexp(min_depth, frame.exponent))
    found = find_immobilizing_grasps(poly.working, max_results, min_depth=min_depth, **options)
    ranked = []
    for cage in found:
        robustness = float(frame.length_to_user(cage.robustness))
        ranked.append(replace(
            cage, grasp=grasp_to_user(cage.grasp, frame),
            result=to_user_frame(cage.result, frame), robustness=robustness,
            relative_robustness=cage.relative_robustness,
            duplicates=tuple(grasp_to_user(g, frame) for g in cage.duplicates)))
    return RankedCages(ranked, found.partial, found.stats)


@dataclass(eq=False)
class _Found:
    """A searched minimum whose cage is deep enough: its search, assembled on demand."""

    key: int
    sigma_0: float
    sigma_max: float
    robustness: float
    trace: object
    tunnels: list
    seconds: float
    result: CagingResult | None = None
    punctures: list | None = None   # of the trace (analysis._punctures), for its assembly


class _Searches:
    """
    The searches of one enumeration (Section V from each minimum), and their results.

    Each search is :func:`caging_sets.plan_cage_at_node`'s, step for step
    (the same start, hook and engine, so the same trace), but its
    :class:`CagingResult` is assembled only for a cage that is listed:
    whether a cage is caged and deep enough is read off the trace's
    punctures (:func:`analysis._punctures`, the rule ``assemble_result``
    applies), a few microseconds against milliseconds for the whole result.

    ``clear`` (the fast path; None: the reference path) holds nodes known
    not to be false immobilizing grasps: every true minimum is classified
    once up front, and the search's ``at_minimum`` hook returns no tunnel
    for them without classifying them again. A ``TunnelSet`` of its own
    still serves each search (tunnel curves are found and added to the
    graph exactly as before; they cost ``pairs_evaluated``, a negative
    classification does not, so skipping one changes no count). The hook
    names ``clear`` as its ``quiet`` nodes (sorted, rebuilt when ``clear``
    grew), so the compiled loop does not return to Python to ask it there:
    every search starts at such a minimum, and most pass one or two more.

    ``defer``: results are assembled only when asked for (:meth:`result`);
    an assembly reads the graph's neighbourhoods, which a tunnel edge
    added later could change, so pending assemblies are done first
    whenever a search is about to add one. Not deferred, a kept cage's
    result is assembled with the next :data:`ASSEMBLE_BLOCK` kept ones (or
    before a tunnel edge, or at the end: :meth:`drain`), their traces'
    closed forms evaluated together (:func:`caging_sets.trace_batches`).
    """

    def __init__(self, graph, tunnels, clear, defer, stats):
        self.graph, self.tunnels, self.clear = graph, tunnels, clear
        self.defer, self.stats = defer, stats
        self.pending: list[_Found] = []
        self.queued: list[_Found] = []
        self.grasps: dict[int, Grasp] = {}   # shared by the results (assemble_result)
        self._quiet = np.zeros(0, dtype=np.int64)   # clear, sorted (for the compiled loop)

    def __call__(self, key: int, time_limit: float | None) -> _Found | None:
        t0 = time.perf_counter()
        graph = self.graph
        d0 = graph.record(key).d
        curves = TunnelSet(graph) if self.tunnels else None
        hook = curves if curves is None or self.clear is None else self._hook(curves)
        trace = None if graph.is_escape(d0) else best_first_search(
            graph, int(key), d0, time_limit=time_limit, at_minimum=hook)
        if trace is None:
            return None
        eps = graph.poly.plateau_eps
        punctures = _punctures(trace, eps)
        bounding = [p for p in punctures if p.sigma > d0 + eps]  # _caging_sets
        if not bounding:
            return None
        sigma_max = bounding[-1].sigma
        return _Found(int(key), d0, sigma_max, sigma_max - d0, trace,
                      [] if curves is None else curves.found, time.perf_counter() - t0,
                      punctures=punctures)

    def reference(self, key: int, time_limit: float | None) -> _Found | None:
        """Search and assemble as before this class did: ``plan_cage_at_node``."""
        result = plan_cage_at_node(self.graph, key, time_limit=time_limit,
                                   tunnels=self.tunnels)
        self.stats['assembled'] += 1
        if not result.caged:
            return None
        sigma_0, sigma_max = result.immobilizing.distance, result.maximal.sigma
        return _Found(int(key), sigma_0, sigma_max, sigma_max - sigma_0, None, [], 0.0,
                      result)

    def _hook(self, curves):
        clear, graph = self.clear, self.graph

        def at_minimum(key, d):
            key = int(key)
            if key in clear:
                return []  # no tunnel from it, in this search's set or any other
            if not classify_node(graph, key).false_immobilizing:
                clear.add(key)
                return []
            self._flush()  # a tunnel edge is coming: assemble what read the graph before
            return curves(key, d)
        if len(self._quiet) != len(clear):   # clear only grows
            self._quiet = np.array(sorted(clear), dtype=np.int64)
        at_minimum.quiet = self._quiet   # where it returns [] (best_first_search)
        return at_minimum

    def keep(self, entry: _Found) -> None:
        """Assemble ``entry`` with the next block of kept ones, or when asked for (``defer``)."""
        if self.defer:
            self.pending.append(entry)
            return
        self.queued.append(entry)
        if len(self.queued) >= ASSEMBLE_BLOCK:
            self.drain()

    def drain(self) -> None:
        """Assemble the kept entries not yet assembled (not deferred ones)."""
        queued, self.queued = self.queued, []
        self.assemble(queued)

    def assemble(self, entries: list[_Found]) -> None:
        """Assemble the results of ``entries``, their traces' closed forms evaluated together."""
        todo = [entry for entry in entries if entry.result is None]
        batches = trace_batches(self.graph, [entry.trace for entry in todo])
        for entry, batch in zip(todo, batches):
            self.result(entry, batch)

    def _flush(self) -> None:
        if not self.pending and not self.queued:
            return
        graph = self.graph
        pairs = graph.pairs_evaluated  # mid-search: keep the search's own count
        self.drain()
        if self.pending:
            self.assemble(list(self.pending))
            self.stats['flushes'] += 1
        graph.pairs_evaluated = pairs

    def result(self, entry: _Found, batch=None) -> CagingResult:
        """
        Return the entry's :class:`CagingResult`, as ``plan_cage_at_node`` returns it.

        ``batch``: the closed forms of its trace (:func:`caging_sets.trace_batches`), if known.
        """
        if entry.result is None:
            t0 = time.perf_counter()
            graph = self.graph
            record = graph.record(entry.key)
            requested = {'p1': record.p1.tolist(), 'p2': record.p2.tolist(),
                         'distance': record.d}
            squeezed = SqueezeResult(entry.key, record.d, False, [entry.key])
            entry.result = assemble_result(graph, squeezed, entry.trace, requested, None,
                                           entry.seconds + time.perf_counter() - t0,
                                           entry.tunnels, batch, self.grasps,
                                           entry.punctures)
            entry.trace = entry.punctures = None  # the result holds what is needed of them
            self.stats['assembled'] += 1
        if any(entry is other for other in self.pending):
            self.pending.remove(entry)   # eq=False: by identity
        return entry.result

    def grasp(self, entry: _Found) -> Grasp:
        """Return the entry's immobilizing grasp, its result's, without assembling it."""
        if entry.result is not None:
            return entry.result.immobilizing
        return _grasp(self.graph, entry.key, False)


def _memoise_records(graph: CagingGraph) -> None:
    """
    Make ``graph.record`` remember the nodes it returned (this enumeration's graph only).

    A record is a pure function of its key (the closed forms of the two
    features), read one node at a time by the classification, the tunnel
    curves and above all the result assembly (every node of an escape path,
    twice: ``caging_sets._grasp_near``), about 60-90 us a call; the minima's
    searches and escape paths overlap. The finger points are made read-only,
    so no caller can change a remembered one. (This belongs in
    :class:`CagingGraph` itself; it is kept here, on the enumeration's own
    graph, while that module is being rewritten.)

    Returns ``remember(keys)``: evaluate the records of ``keys`` not
    remembered yet in one batch (:meth:`CagingGraph.records`, the same
    bits) and remember them: every minimum's record is read by its
    classification, its search and its result.
    """
    plain, batch = graph.record, graph.records
    memo: dict[int, object] = {}

    def keep(found):
        found.p1.setflags(write=False)
        found.p2.setflags(write=False)
        memo[found.key] = found
        return found

    def record(key: int):
        found = memo.get(key)
        return keep(plain(key)) if found is None else found

    def remember(keys) -> None:
        wanted = [k for k in dict.fromkeys(map(int, keys)) if k not in memo]
        if wanted:
            for found in batch(wanted):
                keep(found)
    graph.record = record
    return remember


def _memoise_neighbours(graph: CagingGraph):
    """
    Make ``graph.neighbours`` remember a node's Definition 9 neighbourhood (this graph only).

    The plateau test of every screened node asks for its neighbourhood, and
    so does the closed-list analysis of every search from it (v0 is a
    minimum candidate; :func:`analysis._minima`): the same star product
    evaluated twice, about 0.45 ms each on a 5k-face scan. A neighbourhood
    is a pure function of the key until a tunnel edge is added at the node,
    so a node with tunnel edges goes the plain way (its answer includes
    them) and the memo holds only neighbourhoods without. A remembered call
    adds the pairs the evaluation counted to ``pairs_evaluated``, as the
    evaluation would: every count is the same. The arrays are read-only.

    Returns ``prefetch(key, more)``: unless ``key`` is remembered, evaluate
    the neighbourhoods of ``more()`` (nodes about to be asked for, ``key``
    among them) in one batch (:meth:`CagingGraph.neighbourhoods`: the
    closed forms are elementwise, so the same values as one at a time) and
    remember them, counting nothing until each is asked for.
    """
    plain, extra_edges = graph.neighbours, graph._extra_edges
    memo: dict[int, tuple[np.ndarray, np.ndarray, int]] = {}

    def prefetch(key: int, more) -> None:
        if int(key) in memo:
            return
        wanted = list(dict.fromkeys(k for k in map(int, more())
                                    if k not in memo and not extra_edges.get(k)))
        if not wanted:
            return
        before = graph.pairs_evaluated
        found = graph.neighbourhoods(wanted)
        graph.pairs_evaluated = before
        for k, (keys, d) in zip(wanted, found):
            keys.setflags(write=False)
            d.setflags(write=False)
            memo[k] = (keys, d, _star_pairs(graph, k))

    def neighbours(key: int) -> tuple[np.ndarray, np.ndarray]:
        key = int(key)
        if extra_edges.get(key):
            return plain(key)
        found = memo.get(key)
        if found is None:
            before = graph.pairs_evaluated
            keys, d = plain(key)
            keys.setflags(write=False)
            d.setflags(write=False)
            found = memo[key] = (keys, d, graph.pairs_evaluated - before)
        else:
            graph.pairs_evaluated += found[2]
        return found[0], found[1]
    graph.neighbours = neighbours
    return prefetch


def _star_pairs(graph: CagingGraph, key: int) -> int:
    """Candidate pairs ``graph.neighbours(key)`` evaluates (``_nodes_in_products``' blocks)."""
    x, y = graph.features(key)
    v1, e1, f1 = map(len, graph._star(x))
    v2, e2, f2 = map(len, graph._star(y))
    return v1 * v2 + e1 * e2 + v1 * e2 + v2 * e1 + v1 * f2 + v2 * f1


def _load_compiled_engine(searches: int) -> None:
    """
    Load the compiled search engine up front when many searches will run.

    ``engine='auto'`` (the default) runs a search in Python until
    ``search.HANDOFF`` pops unless the kernels are loaded: right for one
    request, but an enumeration runs one short search per minimum (about
    25 pops each on a 5k-face scan), each 10-30x dearer in Python. Loading
    costs about 0.7 s of CPU, so it is done from :data:`COMPILED_FROM`
    searches on. Answers are the same on both engines (test_engines).
    Where numba is imported already (the compiled screen ran), loading the
    kernels costs some 0.05 s, and it is done as soon as the screen passed
    that many nodes (they bound the minima from above): the neighbourhoods
    of the plateau tests and the classification are then evaluated by the
    compiled product kernel too (the same values, test_caging_graph).
    """
    if os.environ.get('CAGE_PLANNER_ENGINE', 'auto') != 'auto':
        return
    if searches < COMPILED_FROM and not prebuilt.load():   # prebuilt: no loading cost
        return
    if importlib.util.find_spec('numba') is None:
        return
    from . import kernels  # noqa: F401  (search._handoff sees it loaded)


def _groups(sigmas: list[tuple[float, float]], eps: float) -> list[list[int]]:
    """Group the indices of near-duplicate cages, the first of each first (:func:`dedupe`)."""
    # each cage against every kept one at once: the first kept match (in kept
    # order) takes it, as a loop over the kept list would (the same float tests)
    kept_0, kept_max = np.empty(len(sigmas)), np.empty(len(sigmas))
    groups: list[list[int]] = []
    for index, (sigma_0, sigma_max) in enumerate(sigmas):
        k = len(groups)
        with np.errstate(invalid='ignore'):   # inf - inf: NaN, no match, as in the loop
            match = np.flatnonzero((np.abs(kept_0[:k] - sigma_0) <= eps)
                                   & (np.abs(kept_max[:k] - sigma_max) <= eps))
        if len(match):
            groups[int(match[0])].append(index)
        else:
            kept_0[k], kept_max[k] = sigma_0, sigma_max
            groups.append([index])
    return groups


class RankedCages(list):
    """
    The ranked cages of :func:`find_immobilizing_grasps`: a list, plus how it was found.

    Attributes
    ----------
    partial : bool
        The time limit ran out: these are the cages found so far (every
        listed cage is complete; others may be missing).
    stats : dict
        ``screened`` (nodes passing the first-order screen), ``minima``
        (plateau minima among them), ``false`` (false immobilizing grasps
        dropped), ``searched``, ``not_caged`` (empty cages), ``shallow``
        (below the minimum depth), ``duplicates`` (merged copies),
        ``assembled`` (results built: the listed cages, or every caged one
        on the reference path), ``flushes`` (deferred results built early
        because a search was about to add a tunnel edge) and ``seconds``.

    """

    def __init__(self, cages=(), partial: bool = False, stats: dict | None = None):
        super().__init__(cages)
        self.partial = partial
        self.stats = dict(stats or {})


def dedupe(ranked: list[RankedCage], eps: float) -> list[RankedCage]:
    """
    Merge near-duplicate cages of a ranked list, keeping the first of each.

    Rule: two cages are the same when their sigma_0 agree within ``eps``
    and so do their sigma_max (``eps = tol.plateau * scale``, the tolerance
    under which two openings are equal everywhere else). A symmetric copy
    of a cage (a rotated or mirrored placement on a symmetric object) has
    exactly these two numbers, up to float rounding; so has the same cage
    reached at two minima through adjacent features. Finger positions are
    deliberately not compared: copies by symmetry lie far apart. Two
    unrelated cages agreeing in both openings to 1e-9 of the object's size
    is a coincidence the rule accepts: it only lists the second as a
    duplicate of the first (its grasp stays available in ``duplicates``),
    never loses it. The list keeps its order (rank); the kept cage is the
    first of its group in that order.
    """
    kept: list[RankedCage] = []
    copies: list[list[Grasp]] = []
    for cage in ranked:
        sigma_0, sigma_max = cage.grasp.distance, cage.result.maximal.sigma
        for k, other in enumerate(kept):
            if (abs(other.grasp.distance - sigma_0) <= eps
                    and abs(other.result.maximal.sigma - sigma_max) <= eps):
                copies[k].append(cage.grasp)
                break
        else:
            kept.append(cage)
            copies.append([])
    return [replace(cage, duplicates=cage.duplicates + tuple(more))
            for cage, more in zip(kept, copies)]


def screen_minima(poly: Polyhedron, graph: CagingGraph | None = None,
                  chunk: int = BLOCK_ELEMENTS, deadline: float | None = None,
                  prune: bool = True, check=None, *,
                  engine: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """
    Keys and openings of the nodes of G that pass the first-order screen.

    The order is that of :func:`iter_screened` (kind, then key), and only
    passing nodes are kept: O(n) of them on the meshes measured, never the
    O(n^2) candidate pairs. ``graph`` is accepted for old callers and unused;
    ``check`` and ``engine`` as in :func:`iter_screened`.
    """
    keys, openings = [np.zeros(0, dtype=np.int64)], [np.zeros(0)]
    for block_keys, block_d in iter_screened(poly, chunk, deadline, prune, check,
                                             engine=engine):
        keys.append(block_keys)
        openings.append(block_d)
    return np.concatenate(keys), np.concatenate(openings)


def iter_screened(poly: Polyhedron, chunk: int = BLOCK_ELEMENTS,
                  deadline: float | None = None, prune: bool = True, check=None, *,
                  engine: str | None = None):
    """
    Yield ``(keys, openings)`` of screened nodes, block by block.

    Memory is O(n) tables plus O(chunk) elements (pairs x directions x
    corners). Within a kind (VV, VE, VF, EE) the keys come in increasing
    order. With ``prune`` each kind is screened tile by tile
    (:func:`_tiled_job`: rows against Morton-ordered tiles of columns, its
    few survivors yielded at the end of the kind); without, as rows against
    ranges of columns. The deadline is checked, and ``check()`` called (a
    caller's cancel: what it raises propagates), before every block of rows
    (a few milliseconds of work).

    *Pruning* (``prune``, exact as a necessary condition). The screen asks,
    for every extreme surface direction t at finger 1 (module doc), that
    ``t.g >= -tol |t| |g|``, g = p - q, and the same at finger 2 with -g. A
    vertex's and an edge's extreme directions do not depend on where in the
    feature the finger is, and ``t.(p - q)`` over p in feature a and q in
    feature b is largest at ``h_a(t) - min_{q in b} t.q``, with ``h_a`` the
    support function of a: a linear function over a vertex, segment or
    triangle is extreme at a corner, so both terms are maxima / minima over
    corners (for an edge, t is perpendicular to it and t.p is the same at
    both ends). If that largest value is below ``-tol |t| g_max`` (g_max =
    ``poly.scale``, the bounding-box diagonal, bounds every opening), no
    placement in the cell passes, so the closed form need not be evaluated:
    the pair is dropped before it. The normal-cone picture: at a minimum g
    lies in the cone {g : t.g >= 0 for every extreme t}, the negative of the
    feature's normal cone, and the test asks whether the directions from
    cell b to cell a can meet that cone at all. For VF the direction of g is
    known (the face normal n, g = h n with h the vertex height over the face
    plane) and the test is exact: ``h (t.n) >= -tol |t| |h|``. Any subset
    of a feature's directions gives a valid (weaker) test, so a vertex of
    high degree (a UV sphere's pole) prunes with :data:`PRUNE_DIRECTIONS` of
    its edges, spread over its edge list, and the work per pair stays
    bounded. A float
    allowance ``FLOAT_SLACK * R |t|`` (R the largest coordinate magnitude)
    covers the rounding between these products and the closed forms.
    Pruned pairs are a subset of those the screen rejects, so the screened
    set is the same with and without pruning (tested).

    *Tiles* (a spatial hierarchy, :func:`_tiled_job`). The same bound holds
    for a whole tile of nearby features through its bounding box, so each
    row first drops whole tiles of columns and the per-pair bounds see a
    few percent of the O(n^2) pairs (a 5k-face scan: 2.6x faster screen).

    *Engines* (``engine``, default ``CAGE_PLANNER_ENGINE``, else ``'auto'``;
    :func:`_screen_kernels`): this numpy code is the reference
    (``'python'``); ``'compiled'`` runs the same screen in numba loops
    (:mod:`screen_kernels`, :func:`_compiled_job`: the same blocks of rows
    between deadline checks, bit-identical keys, openings and order);
    ``'auto'`` runs compiled on meshes big enough to pay for loading the
    kernels (:data:`SCREEN_COMPILED_FROM`), or when they are loaded
    already. Without numba, numpy.
    """
    kernels = _screen_kernels(poly, engine, deadline)
    rates = _RateTables.of(poly)
    tol = poly.tol.interior
    nv, ne = poly.n_vertices, poly.n_edges
    reach = float(np.abs(poly.vertices).max())
    slack = tol * poly.scale + FLOAT_SLACK * (reach + poly.scale)
    tables = {'vertex': (rates.pruning_directions(), np.arange(nv)[:, None]),
              'edge': (rates.edge_directions, poly.edges),
              'face': (None, poly.face_corners_padded)}
    offsets = {'vertex': 0, 'edge': nv, 'face': nv + ne}
    exact_width = 2 * max(rates.vertex_directions.shape[1], 2) + 8  # floats held per pair
    jobs = ((VV, 'vertex', 'vertex'), (VE, 'vertex', 'edge'), (VF, 'vertex', 'face'),
            (EE, 'edge', 'edge'))
    for kind, row_kind, col_kind in jobs:
        if kernels is not None:
            yield from _compiled_job(kernels, poly, rates, kind, tables[row_kind],
                                     tables[col_kind], (offsets[row_kind], offsets[col_kind]),
                                     row_kind == col_kind, prune, slack, chunk, deadline, check)
            continue
        if prune:
            yield from _tiled_job(poly, kind, tables[row_kind], tables[col_kind],
                                  row_kind == col_kind, slack, chunk, deadline,
                                  _Exact(poly, rates, kind, row_kind, col_kind, offsets, chunk,
                                         exact_width), check)
            continue
        upper = row_kind == col_kind
        t_rows, corners_rows = tables[row_kind]
        t_cols, corners_cols = tables[col_kind]
        n_rows, n_cols = len(corners_rows), len(corners_cols)
        width = max(t_rows.shape[1] * corners_cols.shape[1],
                    0 if t_cols is None else t_cols.shape[1] * corners_rows.shape[1], 3)
        exact = _Exact(poly, rates, kind, row_kind, col_kind, offsets, chunk, exact_width)
        start = 0
        while start < n_rows:
            _check_deadline(deadline, None, check)
            c0 = start + 1 if upper else 0
            n_c = n_cols - c0
            rows = max(1, chunk // max(1, n_c * width))
            stop = min(n_rows, start + rows)
            if n_c <= 0:
                start = stop
                continue
            a_ids, b_ids = np.arange(start, stop), np.arange(c0, n_cols)
            keep = np.ones((len(a_ids), n_c), dtype=bool)
            if upper:
                keep &= b_ids[None, :] > a_ids[:, None]
            ia, ib = np.nonzero(keep)
            start = stop
            yield from exact(a_ids[ia], b_ids[ib])


#: Features per tile of the pruning's spatial hierarchy (:func:`_tiled_job`).
TILE = 8


class _Exact:
    """The exact screen of candidate pairs (closed forms and rates), in bounded pieces."""

    def __init__(self, poly, rates, kind, row_kind, col_kind, offsets, chunk, exact_width):
        self.poly, self.rates, self.kind = poly, rates, kind
        self.row_kind, self.col_kind = row_kind, col_kind
        self.offsets, self.piece = offsets, max(1, chunk // exact_width)

    def __call__(self, a_all: np.ndarray, b_all: np.ndarray):
        """Yield ``(keys, openings)`` of the pairs ``(a_all[i], b_all[i])`` that pass."""
        poly, rates, tol, n = self.poly, self.rates, self.poly.tol.interior, self.poly.n_features
        for lo in range(0, len(a_all), self.piece):
            a, b = a_all[lo:lo + self.piece], b_all[lo:lo + self.piece]
            ok, p1, p2 = CLOSED_FORMS[self.kind](poly, a, b)
            g = p1 - p2
            d = np.sqrt((g * g).sum(axis=1))
            ok &= d > poly.tol.zero * poly.scale
            ok &= rates.passes(self.row_kind, a, g, tol)
            ok &= rates.passes(self.col_kind, b, -g, tol)
            yield ((a[ok] + self.offsets[self.row_kind]) * n + b[ok]
                   + self.offsets[self.col_kind], d[ok])


def _tiled_job(poly, kind, row_table, col_table, upper, slack, chunk, deadline, exact,
               check=None):
    """
    Screen one kind pair (VV, VE, VF or EE) with the pruning bound, tile by tile.

    The support-function bound of :func:`iter_screened` holds for whole
    groups at once: over a *tile* of features (:data:`TILE` of them, near
    each other in a Morton order of their centroids) whose corners lie in a
    box of centre c and half-extent h, ``min t.q >= t.c - |t|.h`` for every
    corner q. So each row (a feature, with its extreme directions t) first
    drops the column tiles its directions rule out, O(rows x tiles) work;
    only the pairs in the tiles left (a few percent on a scan-like mesh) go
    through the per-pair bounds, both sides (:func:`_support_pairs`,
    :func:`_face_side_pairs`, the same tests as :func:`_support_test` and
    :func:`_face_side_test` pair by pair), then the exact screen. The tile
    bound is the per-pair bound relaxed, with twice the slack, so it drops
    nothing the per-pair bound keeps: the screened set is the same (tested
    against ``prune=False``). Memory: O(n) tables plus O(chunk); the kind's
    few survivors are sorted by key, the order of the untiled screen,
    before they are yielded.
    """
    x = poly.vertices
    t_rows, corners_rows = row_table
    t_cols, corners_cols = col_table
    own_rows, norm_rows = _own_tops(x, t_rows, corners_rows)
    if t_cols is not None:
        own_cols, norm_cols = _own_tops(x, t_cols, corners_cols)
    order, _, centre, half = _tiles(x, corners_cols)
    n_tiles, n_cols = len(centre), len(order)
    padded = np.full(n_tiles * TILE, -1, dtype=np.int64)
    padded[:n_cols] = order
    padded = padded.reshape(n_tiles, TILE)
    k_rows = t_rows.shape[1]
    k_cols = 0 if t_cols is None else t_cols.shape[1]
    rows = max(1, min(8 * TILE, chunk // max(1, k_rows * n_tiles), 4 * chunk // max(1, n_cols)))
    piece = max(1, chunk // (3 * (k_rows + k_cols) + 3 * corners_cols.shape[1] + 16))
    found_keys, found_d = [np.zeros(0, dtype=np.int64)], [np.zeros(0)]
    for start in range(0, len(corners_rows), rows):
        _check_deadline(deadline, None, check)
        a_ids = np.arange(start, min(len(corners_rows), start + rows))
        t = t_rows[a_ids].reshape(-1, 3)
        bound = np.einsum('rj,tj->rt', t, centre)   # (einsum: BLAS is slow at inner size 3)
        bound -= np.einsum('rj,tj->rt', np.abs(t), half)
        bound -= (own_rows[a_ids] + 2 * slack * norm_rows[a_ids]).reshape(-1, 1)
        bound = bound.reshape(len(a_ids), k_rows, n_tiles)
        near = bound[:, 0, :] <= 0.0
        for direction in range(1, k_rows):
            near &= bound[:, direction, :] <= 0.0
        ri, ti = np.nonzero(near)
        a = np.repeat(a_ids[ri], TILE)
        b = padded[ti].ravel()
        use = b > a if upper else b >= 0
        a, b = a[use], b[use]
        for lo in range(0, len(a), piece):
            pa, pb = a[lo:lo + piece], b[lo:lo + piece]
            if kind == VF:
                keep = _face_side_pairs(poly, t_rows[pa], norm_rows[pa], pa, pb, slack)
            else:
                keep = _support_pairs(x, t_rows[pa], own_rows[pa], norm_rows[pa],
                                      corners_cols[pb], slack)
                pa, pb = pa[keep], pb[keep]
                keep = _support_pairs(x, t_cols[pb], own_cols[pb], norm_cols[pb],
                                      corners_rows[pa], slack)
            for keys, d in exact(pa[keep], pb[keep]):
                found_keys.append(keys)
                found_d.append(d)
    keys, d = np.concatenate(found_keys), np.concatenate(found_d)
    order = np.argsort(keys, kind='stable')
    yield keys[order], d[order]


def _support_pairs(x, t, own_top, norms, other, slack) -> np.ndarray:
    """
    :func:`_support_test` pair by pair: ``(p,)`` bool, pair i kept.

    ``t`` (p, k, 3), ``own_top`` and ``norms`` (p, k): each pair's first
    feature's directions, ``max t.x`` over its corners and ``|t|``;
    ``other`` (p, m): the second feature's corners.
    """
    low = np.einsum('pkj,pj->pk', t, x[other[:, 0]])
    for corner in range(1, other.shape[1]):
        np.minimum(low, np.einsum('pkj,pj->pk', t, x[other[:, corner]]), out=low)
    low -= own_top + slack * norms
    return (low <= 0.0).all(axis=1)


def _face_side_pairs(poly, t, norms, u, f, slack) -> np.ndarray:
    """:func:`_face_side_test` pair by pair (vertex ``u[i]``, face ``f[i]``): ``(p,)`` bool."""
    normal = poly.face_normals[f]
    height = (poly.vertices[u] * normal).sum(axis=1) \
        - (poly.geometry.face_origin[f] * normal).sum(axis=1)
    rate = np.einsum('pkj,pj->pk', t, normal) * height[:, None]
    rate += (poly.tol.interior * np.abs(height)[:, None] + slack) * norms
    return (rate >= 0.0).all(axis=1)


def _own_tops(x, t, corners):
    """``max over the feature's corners of t.x`` and ``|t|``, (r, k) each."""
    top = np.einsum('rkj,rj->rk', t, x[corners[:, 0]])
    for corner in range(1, corners.shape[1]):
        np.maximum(top, np.einsum('rkj,rj->rk', t, x[corners[:, corner]]), out=top)
    return top, np.sqrt(np.einsum('rkj,rkj->rk', t, t))


def _tiles(x, corners):
    """
    Features in Morton order of their centroids, and :data:`TILE`-sized tiles of that order.

    Returns ``(order, starts, centre, half)``: tile k holds
    ``order[starts[k]:starts[k + 1]]`` (the last runs to the end), its
    corners lie in the box ``centre[k] +- half[k]``.
    """
    points = x[corners]                                   # (m, c, 3)
    centroid = points.mean(axis=1)
    low, high = centroid.min(axis=0), centroid.max(axis=0)
    span = np.where(high > low, high - low, 1.0)
    q = np.clip(((centroid - low) / span * 1024).astype(np.int64), 0, 1023)
    code = np.zeros(len(q), dtype=np.int64)
    for bit in range(10):
        for axis in range(3):
            code |= ((q[:, axis] >> bit) & 1) << (3 * bit + axis)
    order = np.argsort(code, kind='stable')
    starts = np.arange(0, len(order), TILE)
    lo = np.minimum.reduceat(points[order].min(axis=1), starts, axis=0)
    hi = np.maximum.reduceat(points[order].max(axis=1), starts, axis=0)
    return order, starts, 0.5 * (lo + hi), 0.5 * (hi - lo)


def _columns_near(x, t, own_top, norms, tiles, slack) -> np.ndarray:
    """Sorted columns of the tiles some row can pair with (the tile bound, module doc)."""
    order, starts, centre, half = tiles
    bound = (np.einsum('rkj,tj->rkt', t, centre) - np.einsum('rkj,tj->rkt', np.abs(t), half)
             - (own_top + slack * norms)[:, :, None])
    ok = (bound <= 0.0).all(axis=1).any(axis=0)            # (tiles,)
    if not ok.any():
        return np.zeros(0, dtype=np.int64)
    stops = np.append(starts[1:], len(order))
    return np.sort(np.concatenate([order[starts[k]:stops[k]] for k in np.flatnonzero(ok)]))


def _support_test(poly, t, own, other, slack) -> np.ndarray:
    """
    ``(len(own), len(other))`` bool: no extreme direction rules the pair out.

    ``t`` (r, k, 3): extreme directions of the r features whose corners are
    ``own`` (r, m); ``other`` (c, m'): the corners of the other features.
    Pair (i, j) survives when for every t of feature i,
    ``max_own t.x - min_other t.x >= -slack |t|``.
    """
    x = poly.vertices
    r, k = t.shape[:2]
    norms = np.sqrt(dot(t, t))                                                  # (r, k)
    own_top = dot(t, x[own[:, 0]][:, None, :])
    for corner in range(1, own.shape[1]):
        np.maximum(own_top, dot(t, x[own[:, corner]][:, None, :]), out=own_top)
    if len(other) * other.shape[1] > len(x):   # many others: project every vertex once
        proj = (t.reshape(-1, 3) @ x.T).reshape(r, k, len(x))
        low = proj[:, :, other[:, 0]]
        for corner in range(1, other.shape[1]):
            np.minimum(low, proj[:, :, other[:, corner]], out=low)
    else:                                      # few others: project just their corners
        proj = (t.reshape(-1, 3) @ x[other.T.ravel()].T).reshape(r, k, other.shape[1], -1)
        low = proj[:, :, 0, :]
        for corner in range(1, other.shape[1]):
            np.minimum(low, proj[:, :, corner, :], out=low)
    low -= (own_top + slack * norms)[:, :, None]
    keep = low[:, 0, :] <= 0.0
    for direction in range(1, k):   # a loop over the few directions beats a strided reduce
        keep &= low[:, direction, :] <= 0.0
    return keep


def _face_side_test(poly, t, u, f, slack) -> np.ndarray:
    """VF pruning, exact direction: ``h (t.n) >= -(tol |h| + slack) |t|`` for every t at u."""
    x, normal = poly.vertices[u], poly.face_normals[f]
    origin = poly.geometry.face_origin[f]
    height = x @ normal.T - (origin * normal).sum(axis=1)[None, :]            # (r, c)
    norms = np.sqrt(np.einsum('rkj,rkj->rk', t, t))
    rate = (t.reshape(-1, 3) @ normal.T).reshape(len(t), -1, len(f)) * height[:, None, :]
    allowance = (poly.tol.interior * np.abs(height)[:, None, :] + slack) * norms[:, :, None]
    rate += allowance
    keep = rate[:, 0, :] >= 0.0
    for direction in range(1, rate.shape[1]):
        keep &= rate[:, direction, :] >= 0.0
    return keep


@dataclass(frozen=True)
class _RateTables:
    """Extreme surface directions per vertex and per edge (see module doc)."""

    vertex_directions: np.ndarray  # (nv, k, 3): edge vectors, zero-padded
    edge_directions: np.ndarray    # (ne, 2, 3): in-face, perpendicular to the edge

    @classmethod
    def of(cls, poly: Polyhedron) -> '_RateTables':
        nv = poly.n_vertices
        ends = np.vstack([poly.edges, poly.edges[:, ::-1]])
        order = np.argsort(ends[:, 0], kind='stable')
        ends = ends[order]
        degree = np.bincount(ends[:, 0], minlength=nv)
        slot = np.arange(len(ends)) - np.repeat(np.cumsum(degree) - degree, degree)
        directions = np.zeros((nv, int(degree.max()), 3))
        directions[ends[:, 0], slot] = poly.vertices[ends[:, 1]] - poly.vertices[ends[:, 0]]
        # in-face direction of each edge's two faces: from the edge towards
        # the face's third vertex, with the along-edge part removed
        geo = poly.geometry
        unit = geo.edge_vector / np.sqrt(geo.edge_length2)[:, None]
        third = np.empty((poly.n_edges, 2), dtype=np.int64)
        for side in range(2):
            corners = poly.face_corners_padded[poly.edge_faces[:, side]]
            is_end = (corners == poly.edges[:, :1]) | (corners == poly.edges[:, 1:])
            # any other corner of the (convex) face lies on its inner side
            third[:, side] = corners[np.arange(len(corners)), np.argmax(~is_end, axis=1)]
        towards = poly.vertices[third] - geo.edge_start[:, None, :]
        towards -= (towards * unit[:, None, :]).sum(axis=2)[..., None] * unit[:, None, :]
        return cls(directions, towards)

    def pruning_directions(self) -> np.ndarray:
        """(nv, min(k, PRUNE_DIRECTIONS), 3): up to that many edge directions per vertex."""
        degree = (np.abs(self.vertex_directions).sum(axis=2) > 0).sum(axis=1)
        k = min(self.vertex_directions.shape[1], PRUNE_DIRECTIONS)
        j = np.arange(k)[None, :]
        slot = np.where(degree[:, None] > k, (j * degree[:, None]) // k,  # spread out
                        np.minimum(j, np.maximum(degree[:, None] - 1, 0)))
        subset = np.take_along_axis(self.vertex_directions, slot[:, :, None], axis=1)
        subset[j >= degree[:, None]] = 0.0  # fewer edges than k: pad (neutral)
        return subset

    def passes(self, kind: str, index: np.ndarray, g: np.ndarray, tol: float) -> np.ndarray:
        """No extreme direction at the finger decreases d: ``t.g >= -tol |t||g|``."""
        if kind == 'face':
            return np.ones(len(index), dtype=bool)
        t = self.vertex_directions[index] if kind == 'vertex' else self.edge_directions[index]
        rate = np.einsum('kij,kj->ki', t, g)
        bound = tol * np.linalg.norm(t, axis=2) * np.linalg.norm(g, axis=1)[:, None]
        return (rate >= -bound).all(axis=1)


#: Candidate pairs (as ``count_nodes`` counts them) from which ``engine='auto'``
#: screens compiled (:func:`_screen_kernels`) in a process that has not imported
#: numba yet, and (``..._LOADED``) in one that has.
SCREEN_COMPILED_FROM = 12_000_000
SCREEN_COMPILED_LOADED_FROM = 2_000_000

#: Seconds a deadline must leave for ``engine='auto'`` to load the screen's kernels:
#: the loading (numba's import, the cached kernels) is one uninterruptible step.
SCREEN_LOAD_SECONDS = 1.0


def _screen_kernels(poly: Polyhedron, engine: str | None, deadline: float | None = None):
    """
    Return :mod:`screen_kernels` when the compiled screen runs, else None (numpy).

    ``engine`` as ``best_first_search``'s (``CAGE_PLANNER_ENGINE``, else
    ``'auto'``). ``'compiled'`` runs it whenever numba imports. ``'auto'``
    runs it when it is loaded already, or when numba's cache holds it and
    the mesh has enough candidate pairs to pay the loading: numba's import
    and first kernel load cost about 0.5-0.75 s of CPU (measured; a 2.2k-face
    object's numpy screen, :data:`SCREEN_COMPILED_FROM` pairs), the screen's
    kernels alone about 0.05 s once numba is imported (the search kernels
    loaded, :data:`SCREEN_COMPILED_LOADED_FROM`); compiling them, some 8 s,
    is for ``scripts/setup.sh``. But not when the ``deadline``
    (``perf_counter`` seconds) leaves less than :data:`SCREEN_LOAD_SECONDS`:
    the screen checks its deadline between blocks of milliseconds, the
    loading is one step. Either way numpy screens when numba is missing or its ``einsum``
    sums in an order the kernels do not reproduce
    (:func:`screen_kernels.einsum_order`).
    """
    if engine is None:
        engine = os.environ.get('CAGE_PLANNER_ENGINE', 'auto')
    if engine not in ENGINES:
        raise ValueError(f'engine must be one of {ENGINES}, got {engine!r}')
    if engine == 'python' or importlib.util.find_spec('numba') is None:
        return None
    if (engine == 'auto' and f'{__package__}.screen_kernels' not in sys.modules
            and not prebuilt.load()):   # prebuilt: they load in a millisecond
        nv, ne, nf = poly.n_vertices, poly.n_edges, poly.n_faces
        pairs = nv * nv // 2 + nv * ne + nv * nf + ne * ne // 2
        if pairs < (SCREEN_COMPILED_LOADED_FROM if 'numba' in sys.modules
                    else SCREEN_COMPILED_FROM):
            return None
        if deadline is not None and deadline - time.perf_counter() < SCREEN_LOAD_SECONDS:
            return None
        from . import screen_kernels
        if not screen_kernels.is_cached():   # unloaded again: later calls ask again
            sys.modules.pop(f'{__package__}.screen_kernels', None)
            vars(sys.modules[__package__]).pop('screen_kernels', None)
            return None
    from . import screen_kernels
    return screen_kernels if screen_kernels.einsum_order() >= 0 else None


def _kernel_tables(poly: Polyhedron, rates: '_RateTables') -> tuple:
    """
    Return the arrays :func:`screen_kernels.exact_pair` reads, after its ``kind, a, b``.

    ``(x, vdir, vnorm, edir, enorm, ef, ei, ff, fi, fptr, pc, pf, fsize,
    geo)``: fresh C-contiguous copies (one numba specialisation for every
    mesh) of the numbers the numpy closed forms and rates use
    (``GeometryTables``, ``_RateTables`` and its directions' lengths as
    ``passes`` computes them).
    """
    geo = poly.geometry
    corners = poly.faces if poly.is_triangulated else poly.face_corners_padded[:, :3]
    polygons = not poly.is_triangulated

    def floats(*columns):
        return np.array(np.column_stack(columns), dtype=np.float64, order='C')

    def ints(array):
        return np.array(array, dtype=np.int64, order='C')
    directions = []
    for t in (rates.vertex_directions, rates.edge_directions):
        directions += [np.array(t, dtype=np.float64), np.linalg.norm(t, axis=2)]
    return (floats(poly.vertices), *directions,
            floats(geo.edge_start, geo.edge_vector, geo.edge_length2, geo.edge_inv_length2),
            ints(poly.edges),
            floats(geo.face_origin, poly.face_normals, geo.face_e0, geo.face_e1, geo.face_g00,
                   geo.face_g01, geo.face_g11, geo.face_inv_det),
            ints(corners), ints(poly.face_ptr), ints(poly.face_corners),
            floats(geo.corner_inward, geo.corner_width) if polygons else np.zeros((1, 4)),
            ints(poly.face_sizes),
            np.array([poly.tol.interior, poly.tol.parallel ** 2, poly.tol.zero * poly.scale,
                      float(poly.is_triangulated)]))


def _compiled_job(kernels, poly, rates, kind, row_table, col_table, key_base, upper, prune,
                  slack, chunk, deadline, check=None):
    """
    Screen one kind pair in the compiled loops: the blocks of :func:`iter_screened`'s numpy code.

    ``prune``: the tiles of :func:`_tiled_job` (the same ``_tiles`` and
    ``_own_tops``), ``chunk // (directions x tiles)`` rows per kernel call,
    the kind's survivors sorted by key and yielded at its end; else the
    unpruned screen's blocks of rows, yielded one by one. The deadline is
    checked, and ``check()`` called, before every block of rows.
    """
    x = poly.vertices
    exact = poly.derived('_screen_kernel_tables', lambda p: _kernel_tables(p, rates))
    t_rows, corners_rows = row_table
    t_cols, corners_cols = col_table
    n_rows, n_cols, n = len(corners_rows), len(corners_cols), poly.n_features
    order = kernels.einsum_order()
    base = np.array(key_base, dtype=np.int64)
    if not prune:
        width = max(t_rows.shape[1] * corners_cols.shape[1],
                    0 if t_cols is None else t_cols.shape[1] * corners_rows.shape[1], 3)
        room = max(chunk, 4 * n_cols)
        keys, d = np.empty(room, dtype=np.int64), np.empty(room)
        start = 0
        while start < n_rows:
            _check_deadline(deadline, None, check)
            rows = max(1, chunk // max(1, (n_cols - (start + 1 if upper else 0)) * width))
            stop = min(n_rows, start + rows)
            while start < stop:   # the block of rows, in as many calls as room requires
                m, start = kernels.screen_all(kind, start, stop, n_cols, upper, base, n, keys, d,
                                              *exact, order)
                yield keys[:m].copy(), d[:m].copy()
        return
    own_rows, norm_rows = _own_tops(x, t_rows, corners_rows)
    tile_order, _, centre, half = _tiles(x, corners_cols)
    n_tiles = len(centre)
    members = np.full(n_tiles * TILE, -1, dtype=np.int64)
    members[:n_cols] = tile_order
    lanes = np.maximum(members, 0)   # the columns by tile and lane (-1 pads: column 0)

    def by_lane(table):   # (c, ...) -> (T, ..., lanes), contiguous
        table = table[lanes].reshape(n_tiles, TILE, *table.shape[1:])
        return np.ascontiguousarray(np.moveaxis(table, 1, -1), dtype=np.float64)
    if t_cols is None:   # VF: the faces have no directions; their planes instead
        normal = poly.face_normals
        planes = by_lane(np.column_stack([normal, (poly.geometry.face_origin * normal).sum(1)]))
        t_lanes, reach_lanes = np.zeros((n_tiles, 0, 3, TILE)), np.zeros((n_tiles, 0, TILE))
    else:
        own_cols, norm_cols = _own_tops(x, t_cols, corners_cols)
        planes = np.zeros((1, 4, TILE))
        t_lanes, reach_lanes = by_lane(t_cols), by_lane(own_cols + slack * norm_cols)
    members = members.reshape(n_tiles, TILE)
    pruning = (np.ascontiguousarray(t_rows, dtype=np.float64), norm_rows,
               own_rows + 2 * slack * norm_rows, own_rows + slack * norm_rows,
               np.ascontiguousarray(x[corners_rows], dtype=np.float64),
               np.ascontiguousarray(np.vstack([centre.T, half.T])), members,
               members.max(axis=1), by_lane(x[corners_cols]), t_lanes, reach_lanes, planes)
    rows = max(1, chunk // max(1, t_rows.shape[1] * n_tiles))
    room = max(4096, 4 * members.size)
    keys, d = np.empty(room, dtype=np.int64), np.empty(room)
    ok, low = np.empty(TILE, dtype=bool), np.empty(TILE)
    near, todo = np.empty(n_tiles, dtype=bool), np.empty(n_tiles, dtype=np.int64)
    found_keys, found_d = [np.zeros(0, dtype=np.int64)], [np.zeros(0)]
    for start in range(0, n_rows, rows):
        _check_deadline(deadline, None, check)
        stop = min(n_rows, start + rows)
        while start < stop:   # the block of rows, in as many calls as room requires
            m, start = kernels.screen_tiles(kind, start, stop, upper, base, n, keys, d, ok, low,
                                            near, todo, slack, *pruning, *exact, order)
            found_keys.append(keys[:m].copy())
            found_d.append(d[:m].copy())
    keys, d = np.concatenate(found_keys), np.concatenate(found_d)
    by_key = np.argsort(keys, kind='stable')
    yield keys[by_key], d[by_key]


def warm_up_screen() -> None:
    """Compile (or load from numba's cache) the compiled screen: a tetrahedron, pruned and not."""
    poly = Polyhedron.from_arrays(
        np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
        np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
    for prune in (True, False):
        screen_minima(poly, prune=prune, engine='compiled')


def _check_deadline(deadline, time_limit, check=None):
    if check is not None:
        check()   # the caller's cancel first: what it raises propagates
    if deadline is not None and time.perf_counter() > deadline:
        raise SearchLimitError(
            'enumerating immobilizing grasps exceeded the time limit'
            + (f' of {time_limit:g} s' if time_limit is not None else ''))


def find_grasps_on_bodies(bodies, max_results: int | None = None, *,
                          time_limit: float | None = None, min_depth=None,
                          **options) -> RankedCages:
    """
    Immobilizing grasps of an object of separate bodies, ranked together.

    A user's object may be several solids farther apart than the weld
    tolerance (:mod:`object_pipeline`): each is planned on alone
    (:func:`find_immobilizing_grasps`), and the cages are ranked together,
    each naming its body (:attr:`RankedCage.body`).

    Parameters
    ----------
    bodies : sequence of Polyhedron
        The bodies, e.g. ``PreparedObject.bodies``.
    max_results : int, optional
        Keep the best this many over all bodies.
    time_limit : float, optional
        Seconds for all bodies together; past it the result is partial.
    min_depth : float or callable, optional
        A length, or ``min_depth(poly)`` giving each body's (default: each
        body's ``Tolerances.min_depth`` of its size).
    **options
        Passed to :func:`find_immobilizing_grasps` (``tunnels``, ...).

    Returns
    -------
    RankedCages
        Partial when any body's enumeration was; ``stats`` summed.

    """
    t0 = time.perf_counter()
    found, partial, stats = [], False, {}
    for index, poly in enumerate(bodies):
        left = None if time_limit is None else max(0.0, time_limit - (time.perf_counter() - t0))
        depth = min_depth(poly) if callable(min_depth) else min_depth
        ranked = find_immobilizing_grasps(poly, max_results, time_limit=left, min_depth=depth,
                                          **options)
        partial |= ranked.partial
        for key, value in ranked.stats.items():
            stats[key] = stats.get(key, 0) + value
        found += [replace(cage, body=index) for cage in ranked]
    found.sort(key=lambda r: (-r.robustness, r.grasp.distance))
    stats['seconds'] = time.perf_counter() - t0
    return RankedCages(found if max_results is None else found[:max_results], partial, stats)
