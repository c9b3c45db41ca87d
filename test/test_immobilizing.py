"""Enumeration of immobilizing grasps: hand cases and a brute-force check of the screen."""

import numpy as np
import pytest

from cage_planner.core import (CagingGraph, Polyhedron, SearchLimitError,
                               find_immobilizing_grasps, plan_cage_at_node)
from cage_planner.objects import bundled as bundled_meshes


def poly_of(name):
    return Polyhedron.from_trimesh(bundled_meshes.load(name))


def test_crossed_grooves_has_exactly_the_valley_grasp():
    # by hand (bundled_meshes notes): the valley-line EE node is the only
    # minimum of the groove x groove region; elsewhere a finger on a flat face
    # or a convex edge can slide towards the other
    ranked = find_immobilizing_grasps(poly_of("crossed_grooves"))
    assert len(ranked) == 1
    best = ranked[0]
    assert best.grasp.contact_type == "edge-edge"
    assert best.grasp.distance == pytest.approx(0.022)
    assert best.result.maximal.sigma == pytest.approx(0.030)
    assert best.robustness == pytest.approx(0.008)
    assert best.relative_robustness == pytest.approx(0.008 / 0.022)


def test_pocket_block_has_the_apex_grasp():
    ranked = find_immobilizing_grasps(poly_of("pocket_block"))
    apexes = {(0.0, 0.0, 0.010), (0.0, 0.0, -0.014)}
    assert any({tuple(np.round(r.grasp.p1, 9)), tuple(np.round(r.grasp.p2, 9))} == apexes
               for r in ranked)


def test_convex_object_has_none():
    # a convex body: p2 - p1 lies in the tangent cone at p1, so some surface
    # motion brings the fingers closer; no minimum with d > 0 exists
    assert find_immobilizing_grasps(poly_of("convex_generic")) == []


def brute_force_minima(poly):
    """Every node of G whose plateau has no lower neighbour (no screen)."""
    graph = CagingGraph(poly)
    keys, d = graph.all_nodes()
    eps = poly.plateau_eps
    neighbourhoods = graph.neighbourhoods(keys.tolist())
    lowest = np.array([nd.min() if len(nd) else np.inf for _, nd in neighbourhoods])
    value = dict(zip(keys.tolist(), d.tolist()))
    minima, seen = set(), set()
    for key in keys[(lowest >= d - eps) & (d > 0)].tolist():
        if key in seen:
            continue
        plateau, stack, is_min = {key}, [key], True
        while stack:
            nb_keys, nb_d = graph.neighbours(stack.pop())
            is_min &= bool((nb_d >= value[key] - eps).all())
            for nb in nb_keys[np.abs(nb_d - value[key]) <= eps].tolist():
                if nb not in plateau:
                    plateau.add(nb)
                    stack.append(nb)
        seen |= plateau
        if is_min:
            minima.add(frozenset(plateau))
    return minima


@pytest.mark.parametrize("name, seed", [("pocket_block", 0), ("pocket_block", 1),
                                        ("crossed_grooves", 2), ("ring", None)])
def test_screen_misses_no_minimum(name, seed):
    mesh = bundled_meshes.load(name)
    vertices = np.array(mesh.vertices)
    if seed is not None:  # perturb to create many small dents and minima
        vertices += np.random.default_rng(seed).uniform(-2e-3, 2e-3, size=vertices.shape)
    poly = Polyhedron.from_arrays(vertices, mesh.faces)
    expected = brute_force_minima(poly)
    found = find_immobilizing_grasps(poly)
    # each cage found is one plateau minimum of the brute force, and every
    # brute-force minimum with a non-empty cage is found
    found_nodes = [r.grasp.node for r in found]
    assert all(sum(node in plateau for plateau in expected) == 1 for node in found_nodes)
    caged_plateaus = {p for p in expected if any(node in p for node in found_nodes)}
    assert len(caged_plateaus) == len(found_nodes)
    # a brute-force minimum left out must be one whose cage is empty (a
    # degenerate equilibrium the fingers leave without opening)
    graph = CagingGraph(poly)
    for plateau in expected - caged_plateaus:
        assert not plan_cage_at_node(graph, next(iter(plateau))).caged
    assert len(expected) >= 1


def test_ranking_and_max_results():
    mesh = bundled_meshes.load("ring")
    ranked = find_immobilizing_grasps(Polyhedron.from_trimesh(mesh))
    robustness = [r.robustness for r in ranked]
    assert robustness == sorted(robustness, reverse=True)
    assert all(r.robustness > 0 for r in ranked)
    top = find_immobilizing_grasps(Polyhedron.from_trimesh(mesh), max_results=2)
    assert [r.grasp.node for r in top] == [r.grasp.node for r in ranked[:2]]


def test_time_limit():
    with pytest.raises(SearchLimitError, match="time limit"):
        find_immobilizing_grasps(poly_of("dimpled_dumbbell"), time_limit=0.0)
