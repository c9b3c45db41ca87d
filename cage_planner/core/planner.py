"""
The caging planner: request -> squeeze -> search -> caging sets.

:func:`plan_cage` is the one entry point that the CLI and the ROS node call.
It returns a :class:`~caging_sets.CagingResult`, plain data with a JSON form
(:meth:`~caging_sets.CagingResult.to_dict`) that is the CLI's stable output
contract. The result types and the search from a known v0
(:func:`~caging_sets.plan_cage_at_node`) live in :mod:`caging_sets`, below
:mod:`immobilizing`, whose minima screen this module uses for
``all_tunnels``: the imports run one way (planner -> immobilizing ->
caging_sets -> tunnels).
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from .caging_graph import CagingGraph
from .caging_sets import (assemble_result, CagingResult, CagingSet, Grasp, INITIAL,
                          INTERMEDIATE, MAXIMAL, plan_cage_at_node, to_user_frame)
from .critical_points import count_nodes
from .exceptions import GraspRequestError, SearchLimitError
from .immobilizing import iter_screened
from .polyhedron import Polyhedron
from .search import best_first_search
from .squeeze import finger_point, locate_on_surface, squeeze
from .tunnels import TunnelSet

#: Default seconds between two calls of plan_cage's ``progress`` hook.
PROGRESS_INTERVAL = 0.05

#: Screened minima classified (and their tunnels traced) between two checks
#: of the time limit and the progress hook in the all-tunnels screen.
TUNNEL_BATCH = 16

# the result types are part of the planner's interface (re-exported)
__all__ = ['CagingResult', 'CagingSet', 'Grasp', 'INITIAL', 'INTERMEDIATE', 'MAXIMAL',
           'plan_cage', 'plan_cage_at_node']


def plan_cage(poly: Polyhedron, p1, p2, *, time_limit: float | None = None,
              max_steps: int | None = None, count_total: bool = False,
              tunnels: bool = True, all_tunnels: bool = False,
              progress: Callable[[dict], None] | None = None,
              progress_interval: float = PROGRESS_INTERVAL) -> CagingResult:
    """
    Caging sets for the grasp requested at finger points ``p1``, ``p2``.

    Parameters
    ----------
    poly : Polyhedron
        The object.
    p1, p2 : (3,) float
        Requested finger points on (within ``tol.surface`` of) the surface.
    time_limit : float, optional
        Seconds for the planning (the all-tunnels screen included; the
        optional count is extra); :class:`SearchLimitError` beyond.
    max_steps : int, optional
        Pops for the search; :class:`SearchLimitError` beyond.
    count_total : bool
        Also count every node of G (O(n^2) work; see ``count_nodes``).
    tunnels : bool
        Classify contact-space minima (Theorem 1) and add tunnel curves at
        false immobilizing grasps (Section IX.E), so the answer holds in free
        space. False gives the plain contact-space search.
    all_tunnels : bool
        With ``tunnels``: first find every false immobilizing grasp of the
        object (an O(n^2) screen) so each tunnel is an edge from both ends.
        By default a tunnel is added when the squeeze or the search meets its
        false minimum, which could miss only a tunnel whose lower end the
        search reaches first and whose upper end it would otherwise reach
        later, at a higher level (then sigma_max would come out too high).
        No object where that happens is known: constructions aimed at one
        (plates with bumps, pits, hooks, chambers, holes) all failed, since
        what traps a finger at the lower end also gave an escape no higher.
    progress : callable, optional
        Called as ``progress(info)`` after each phase (graph, squeeze) and
        during the search at most once every ``progress_interval`` seconds,
        with ``info = {"steps", "nodes_evaluated", "level", "best_sigma",
        "elapsed"}``: pops so far, nodes evaluated, the opening of the last
        pop (before the search: 0, then the squeeze's end), the largest
        opening popped so far (a lower bound of sigma_max; 0 before)
        and seconds since the call; also between the blocks of the
        all-tunnels screen. What it raises ends the planning and
        propagates (how a caller cancels).
    progress_interval : float
        Seconds (see ``progress``).

    Raises
    ------
    GraspRequestError
        Bad finger points.
    SearchLimitError
        A limit was exceeded.

    """
    if poly.working is not poly:   # an extreme size or a far frame (polyhedron module doc)
        return _in_working_frame(poly, p1, p2, time_limit=time_limit, max_steps=max_steps,
                                 count_total=count_total, tunnels=tunnels,
                                 all_tunnels=all_tunnels, progress=progress,
                                 progress_interval=progress_interval)
    t0 = time.perf_counter()
    hook = None if progress is None else _Progress(progress, progress_interval, t0)
    s1 = locate_on_surface(poly, p1)
    s2 = locate_on_surface(poly, p2)
    requested = {'p1': s1.point.tolist(), 'p2': s2.point.tolist(),
                 'distance': float(np.linalg.norm(s1.point - s2.point))}
    graph = CagingGraph(poly)
    curves = TunnelSet(graph) if tunnels else None
    deadline = None if time_limit is None else t0 + time_limit
    if curves is not None and all_tunnels:
        _all_tunnels(poly, curves, deadline, time_limit, hook)
    if hook is not None:
        hook.phase(0.0)
    squeezed = squeeze(graph, s1.face, s2.face, s1.point, at_minimum=curves)
    start = squeezed.node
    if hook is not None:
        hook.phase(squeezed.d)
    remaining = None if time_limit is None else max(0.0, time_limit - (time.perf_counter() - t0))
    if graph.is_escape(squeezed.d):
        trace = None
    else:
        trace = best_first_search(graph, start, squeezed.d, time_limit=remaining,
                                  max_steps=max_steps, at_minimum=curves, progress=hook)
    seconds = time.perf_counter() - t0  # planning time; the optional count is extra
    nodes_total = count_nodes(poly)['total'] if count_total else None
    return assemble_result(graph, squeezed, trace, requested, nodes_total, seconds,
                           () if curves is None else curves.found)


def _all_tunnels(poly, curves, deadline, time_limit, hook) -> None:
    """
    Add the tunnels of every false immobilizing grasp (``all_tunnels``), checking as it goes.

    The screen (``immobilizing.iter_screened``) checks the deadline before
    each block of a few milliseconds, and the hook (a caller's cancel) is
    called between blocks; the screened minima are then classified
    :data:`TUNNEL_BATCH` at a time with the same checks between batches.
    The tunnels are those of ``curves.add_false_minima`` on the whole
    screen: the same nodes in the same order.
    """
    keys, openings = [np.zeros(0, dtype=np.int64)], [np.zeros(0)]
    for block_keys, block_d in iter_screened(poly, deadline=deadline):
        keys.append(block_keys)
        openings.append(block_d)
        if hook is not None:
            hook.phase(0.0)
    keys, openings = np.concatenate(keys), np.concatenate(openings)
    for start in range(0, len(keys), TUNNEL_BATCH):
        if deadline is not None and time.perf_counter() > deadline:
            raise SearchLimitError(f'the all-tunnels screen exceeded the time limit of '
                                   f'{time_limit:g} s')
        if hook is not None:
            hook.phase(0.0)
        curves.add_false_minima(keys[start:start + TUNNEL_BATCH],
                                openings[start:start + TUNNEL_BATCH])


def _in_working_frame(poly: Polyhedron, p1, p2, **options) -> CagingResult:
    """Plan on ``poly.working`` and map every point and length back to the user's frame."""
    frame = poly.frame
    request = []
    for point in (p1, p2):
        mapped = frame.to_working(finger_point(point))
        if not np.isfinite(mapped).all():
            raise GraspRequestError(
                f'finger point {np.asarray(point).tolist()} is off the surface: farther from '
                'the object than float64 can express in object sizes')
        request.append(mapped)
    return to_user_frame(plan_cage(poly.working, *request, **options), frame)


def cage_depth(result: CagingResult, poly: Polyhedron, min_depth: float | None = None) -> dict:
    """
    Depth of a result's cage and whether it is too shallow to be usable.

    ``{"depth": sigma_max - sigma_0, "min_depth": m, "shallow": depth < m}``
    (lengths; ``m`` defaults to ``poly.tol.min_depth * poly.scale``), or
    depth None and shallow False when the request is not caged. ``caged``
    itself is not changed: a shallow cage is still a cage of contact space,
    one a user should not rely on (``Tolerances.min_depth``).
    """
    if min_depth is None:
        min_depth = poly.tol.min_depth * poly.scale
    if not result.caged:
        return {'depth': None, 'min_depth': min_depth, 'shallow': False}
    depth = result.maximal.sigma - result.immobilizing.distance
    return {'depth': depth, 'min_depth': min_depth, 'shallow': bool(depth < min_depth)}


class _Progress:
    """
    The search's per-pop hook (``best_first_search(progress=)``) behind ``plan_cage(progress=)``.

    Keeps the largest opening popped so far and calls ``report(info)`` at
    most once every ``interval`` seconds (one clock read per pop).
    """

    __slots__ = ('report', 'interval', 't0', 'best', 'due', 'steps', 'nodes')

    def __init__(self, report: Callable[[dict], None], interval: float, t0: float):
        self.report, self.interval, self.t0 = report, interval, t0
        self.best = 0.0
        self.due = t0
        self.steps = self.nodes = 0

    def phase(self, level: float) -> None:
        """Report between phases (``level``: the opening reached), throttled the same way."""
        self._maybe(level)

    def __call__(self, steps: int, nodes: int, level: float, peak: float | None = None) -> None:
        # peak: the largest opening since the last call, when calls skip pops (compiled loop)
        top = level if peak is None else max(level, peak)
        if top > self.best:
            self.best = top
        self.steps, self.nodes = steps, nodes
        self._maybe(level)

    def _maybe(self, level: float) -> None:
        now = time.perf_counter()
        if now >= self.due:
            self.due = now + self.interval
            self.report({'steps': self.steps, 'nodes_evaluated': self.nodes,
                         'level': float(level),
                         'best_sigma': float(self.best), 'elapsed': now - self.t0})
