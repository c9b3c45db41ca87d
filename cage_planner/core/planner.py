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

import numpy as np

from .caging_graph import CagingGraph
from .caging_sets import (assemble_result, CagingResult, CagingSet, Grasp, INITIAL,
                          INTERMEDIATE, MAXIMAL, plan_cage_at_node)
from .critical_points import count_nodes
from .immobilizing import screen_minima
from .polyhedron import Polyhedron
from .search import best_first_search
from .squeeze import locate_on_surface, squeeze
from .tunnels import TunnelSet

# the result types are part of the planner's interface (re-exported)
__all__ = ['CagingResult', 'CagingSet', 'Grasp', 'INITIAL', 'INTERMEDIATE', 'MAXIMAL',
           'plan_cage', 'plan_cage_at_node']


def plan_cage(poly: Polyhedron, p1, p2, *, time_limit: float | None = None,
              max_steps: int | None = None, count_total: bool = False,
              tunnels: bool = True, all_tunnels: bool = False) -> CagingResult:
    """
    Caging sets for the grasp requested at finger points ``p1``, ``p2``.

    Parameters
    ----------
    poly : Polyhedron
        The object.
    p1, p2 : (3,) float
        Requested finger points on (within ``tol.surface`` of) the surface.
    time_limit : float, optional
        Seconds for the search; :class:`SearchLimitError` beyond.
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

    Raises
    ------
    GraspRequestError
        Bad finger points.
    SearchLimitError
        A limit was exceeded.

    """
    t0 = time.perf_counter()
    s1 = locate_on_surface(poly, p1)
    s2 = locate_on_surface(poly, p2)
    requested = {'p1': s1.point.tolist(), 'p2': s2.point.tolist(),
                 'distance': float(np.linalg.norm(s1.point - s2.point))}
    graph = CagingGraph(poly)
    curves = TunnelSet(graph) if tunnels else None
    if curves is not None and all_tunnels:
        curves.add_false_minima(*screen_minima(poly, graph))
    squeezed = squeeze(graph, s1.face, s2.face, s1.point, at_minimum=curves)
    start = squeezed.node
    remaining = None if time_limit is None else max(0.0, time_limit - (time.perf_counter() - t0))
    if graph.is_escape(squeezed.d):
        trace = None
    else:
        trace = best_first_search(graph, start, squeezed.d, time_limit=remaining,
                                  max_steps=max_steps, at_minimum=curves)
    seconds = time.perf_counter() - t0  # planning time; the optional count is extra
    nodes_total = count_nodes(poly)['total'] if count_total else None
    return assemble_result(graph, squeezed, trace, requested, nodes_total, seconds,
                           () if curves is None else curves.found)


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
