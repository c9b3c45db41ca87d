"""Enumeration of immobilizing grasps: hand cases and a brute-force check of the screen."""

import importlib.util
import pickle
import time

import numpy as np
import pytest
import trimesh

from cage_planner.core import (CagingGraph, Polyhedron, find_immobilizing_grasps,
                               plan_cage_at_node)
from cage_planner.objects import bundled as bundled_meshes
from cage_planner.objects.test_solids import pit_bracket, pyramid, RectMesh


def poly_of(name):
    return Polyhedron.from_trimesh(bundled_meshes.load(name))


def test_crossed_grooves_has_exactly_the_valley_grasp():
    # by hand (bundled_meshes notes): the valley-line EE node is the only
    # minimum of the groove x groove region; elsewhere a finger on a flat face
    # or a convex edge can slide towards the other
    poly = poly_of("crossed_grooves")
    ranked = find_immobilizing_grasps(poly)
    assert len(ranked) == 1
    best = ranked[0]
    assert best.grasp.contact_type == "edge-edge"
    assert best.grasp.distance == pytest.approx(0.022)
    assert best.result.maximal.sigma == pytest.approx(0.030)
    assert best.robustness == pytest.approx(0.008)
    # relative to the object's size (Polyhedron.scale: twice the largest vertex
    # distance from the vertex centroid; the grooves put it 0.2% above the
    # 6 x 6 x 4 cm block's diagonal)
    assert best.relative_robustness == pytest.approx(0.008 / poly.scale)
    assert poly.scale == pytest.approx(np.sqrt(0.06**2 + 0.06**2 + 0.04**2), rel=3e-3)


def test_pocket_block_has_the_apex_grasp():
    # the two pit apexes (bundled POCKET_BLOCK) form its only immobilizing grasp
    ranked = find_immobilizing_grasps(poly_of("pocket_block"))
    apexes = {(0.0, 0.0, 0.010), (0.0, 0.0, -0.014)}
    assert [{tuple(np.round(r.grasp.p1, 9)), tuple(np.round(r.grasp.p2, 9))}
            for r in ranked] == [apexes]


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
    found = find_immobilizing_grasps(poly, min_depth=0.0)  # the screen, not the depth filter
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


def test_time_limit_returns_a_partial_list():
    ranked = find_immobilizing_grasps(poly_of("dimpled_dumbbell"), time_limit=0.0)
    assert ranked.partial and list(ranked) == []
    whole = find_immobilizing_grasps(poly_of("dimpled_dumbbell"), time_limit=600.0)
    assert not whole.partial and len(whole) == 1  # the dimple cage (parity baseline)
    assert whole.stats["searched"] >= 1 and whole.stats["screened"] >= whole.stats["minima"]


def bumpy_sphere(subdivisions, seed, amplitude=0.02):
    """An icosphere of radius 1 with seeded radial noise: a scan-like blob, many minima."""
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    radius = 1.0 + np.random.default_rng(seed).uniform(-amplitude, amplitude, len(mesh.vertices))
    return Polyhedron.from_arrays(mesh.vertices * radius[:, None], mesh.faces)


def test_time_limit_is_checked_often():
    # 5,120 faces: the screen alone takes seconds; a 50 ms limit must stop it within
    # a few blocks (each a few ms), here allowed 0.5 s on a loaded 2-core machine
    poly = bumpy_sphere(4, seed=1)
    t0 = time.perf_counter()
    ranked = find_immobilizing_grasps(poly, time_limit=0.05)
    assert ranked.partial
    assert time.perf_counter() - t0 < 0.05 + 0.5


def test_partial_list_pickles():
    # the compute pool sends results between processes
    ranked = find_immobilizing_grasps(poly_of("crossed_grooves"))
    back = pickle.loads(pickle.dumps(ranked))
    assert back.partial is False and back.stats == ranked.stats
    assert [r.grasp.node for r in back] == [r.grasp.node for r in ranked]


# A groove block whose cage depth is known by hand (CrossedGrooves.sigma_max:
# sigma_0 + min(h1, h2)): the bundled block is 8 mm deep, this one 0.3 mm
# (h1 = 0.4 mm, h2 = 0.3 mm, different so that no twin saddles appear). Both
# have the bundled block's outline, so one size (scale) and one threshold.
SHALLOW_GROOVES = bundled_meshes.CrossedGrooves(top_depth=0.0004, bottom_depth=0.0003)
DEEP_GROOVES = bundled_meshes.CROSSED_GROOVES


def grooves(shape):
    return Polyhedron.from_trimesh(shape.build())


@pytest.mark.parametrize("shape", [SHALLOW_GROOVES, DEEP_GROOVES])
def test_groove_cage_depth_is_the_hand_value(shape):
    ranked = find_immobilizing_grasps(grooves(shape), min_depth=0.0)
    assert len(ranked) == 1
    assert ranked[0].robustness == pytest.approx(shape.sigma_max - shape.sigma_0)


def test_min_depth_drops_the_shallow_cage_only():
    shallow, deep = grooves(SHALLOW_GROOVES), grooves(DEEP_GROOVES)
    # one block, two groove depths: sizes within the grooves' shift of the vertex centroid
    assert shallow.scale == pytest.approx(deep.scale, rel=3e-3)
    shallow_depth = SHALLOW_GROOVES.sigma_max - SHALLOW_GROOVES.sigma_0
    deep_depth = DEEP_GROOVES.sigma_max - DEEP_GROOVES.sigma_0
    between = 0.5 * (shallow_depth + deep_depth)
    assert find_immobilizing_grasps(shallow, min_depth=between) == []
    assert len(find_immobilizing_grasps(deep, min_depth=between)) == 1
    # the default (1e-4 of the size: 9.4 um here) keeps both real cages
    assert shallow_depth > shallow.tol.min_depth * shallow.scale
    assert len(find_immobilizing_grasps(shallow)) == 1
    # a cage exactly at the minimum is kept (shallower than the minimum is dropped)
    assert len(find_immobilizing_grasps(deep, min_depth=deep_depth * (1 - 1e-9))) == 1
    assert find_immobilizing_grasps(deep, min_depth=deep_depth * (1 + 1e-9)) == []


def pit_slab(n_pits, spacing=0.03, a=0.012, c=0.01, b=0.006, hp=0.003):
    """
    A slab |y| <= a, |z| <= c with ``n_pits`` identical pit pairs along x.

    Pit k is a square pyramidal pit (half-width b, depth hp) on top at
    x = (k - (n - 1) / 2) spacing, with its mirror image underneath. By hand:
    each pair of pit bottoms is an immobilizing grasp with sigma_0 =
    2 c - 2 hp, and each cage breaks when a finger climbs over its pit's rim
    onto the flat faces, sigma_max = 2 c. A finger in pit k against one in
    pit j != k is no minimum (the slant of the grasp line, 2 spacing over
    2 c - 2 hp, exceeds the pit walls' slope hp / b), so the n grasps are
    translated copies of one cage: n - 1 duplicates.
    """
    centres = [(k - (n_pits - 1) / 2) * spacing for k in range(n_pits)]
    half = centres[-1] + spacing / 2
    xs = [-half] + [v for x in centres for v in (x - b, x + b)] + [half]
    ys = [-a, -b, b, a]
    mesh = RectMesh()
    for i in range(len(xs) - 1):
        x0, x1 = xs[i], xs[i + 1]
        for j in range(3):
            y0, y1 = ys[j], ys[j + 1]
            if not (i % 2 == 1 and j == 1):  # the pit cells stay open
                for z, normal in ((c, (0, 0, 1)), (-c, (0, 0, -1))):
                    mesh.polygon([(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)], normal)
        for y, normal in ((-a, (0, -1, 0)), (a, (0, 1, 0))):
            mesh.polygon([(x0, y, -c), (x1, y, -c), (x1, y, c), (x0, y, c)], normal)
    for j in range(3):
        y0, y1 = ys[j], ys[j + 1]
        for x, normal in ((-half, (-1, 0, 0)), (half, (1, 0, 0))):
            mesh.polygon([(x, y0, -c), (x, y1, -c), (x, y1, c), (x, y0, c)], normal)
    for x in centres:
        for z, normal in ((c, (0, 0, 1)), (-c, (0, 0, -1))):
            square = [(x - b, -b, z), (x + b, -b, z), (x + b, b, z), (x - b, b, z)]
            pyramid(mesh, square, (x, 0, z - np.sign(z) * hp), normal, bump=False)
    return Polyhedron.from_arrays(*mesh.arrays())


@pytest.mark.parametrize("n_pits", [2, 3])
def test_symmetric_copies_are_one_cage(n_pits):
    poly = pit_slab(n_pits)
    every = find_immobilizing_grasps(poly, dedupe_copies=False)
    assert len(every) == n_pits  # hand count (pit_slab doc)
    assert all(r.grasp.distance == pytest.approx(0.014) for r in every)  # 2 c - 2 hp
    assert all(r.result.maximal.sigma == pytest.approx(0.020) for r in every)  # 2 c
    ranked = find_immobilizing_grasps(poly)
    assert len(ranked) == 1
    assert len(ranked[0].duplicates) == n_pits - 1
    # the duplicates are the other pits' grasps, far from the kept one
    bottoms = {round(r.grasp.p1[0], 9) for r in every}
    listed = {round(g.p1[0], 9) for g in (ranked[0].grasp, *ranked[0].duplicates)}
    assert listed == bottoms and len(bottoms) == n_pits


def test_different_cages_are_not_merged():
    # pit_bracket's defaults: two cages of equal depth hp = 3 mm (each breaks
    # when a finger leaves its pit) at different sigma_0: equal robustness
    # alone does not make a duplicate
    ranked = find_immobilizing_grasps(Polyhedron.from_arrays(*pit_bracket()))
    assert len(ranked) == 2 and not any(r.duplicates for r in ranked)
    assert ranked[0].robustness == pytest.approx(ranked[1].robustness) == pytest.approx(0.003)
    assert abs(ranked[0].grasp.distance - ranked[1].grasp.distance) > 0.01


def perturbed(name, seed, amplitude):
    mesh = bundled_meshes.load(name)
    jitter = np.random.default_rng(seed).uniform(-amplitude, amplitude, mesh.vertices.shape)
    return Polyhedron.from_arrays(np.array(mesh.vertices) + jitter, mesh.faces)


# the bundled meshes, and perturbed copies: 2 mm dents (many minima: see
# test_screen_misses_no_minimum) and 20 um jitter (near-degenerate ties)
PRUNE_CASES = ([poly_of(name) for name in bundled_meshes.names()]
               + [perturbed(name, seed, amplitude)
                  for name, seed, amplitude in [("pocket_block", 0, 2e-3), ("ring", 3, 2e-3),
                                                ("crossed_grooves", 4, 2e-3),
                                                ("dimpled_dumbbell", 5, 2e-5)]]
               + [Polyhedron.from_arrays(*pit_bracket()), pit_slab(2)])


@pytest.mark.parametrize("poly", PRUNE_CASES)
def test_pruning_never_drops_a_screened_node(poly):
    from cage_planner.core.immobilizing import screen_minima
    pruned = screen_minima(poly, prune=True)
    plain = screen_minima(poly, prune=False)
    # identical keys in identical order, identical openings: the prune only
    # removes pairs the exact screen rejects
    assert np.array_equal(pruned[0], plain[0]) and np.array_equal(pruned[1], plain[1])
    # small blocks (down to one row at a time) give the same stream
    tiny = screen_minima(poly, chunk=64)
    assert np.array_equal(tiny[0], plain[0])
    # and so does the compiled screen, pruned or not, in any blocks (bit for bit:
    # test_screen_kernels.py)
    if importlib.util.find_spec('numba') is not None:
        for prune, chunk in ((True, 64), (True, 1 << 19), (False, 1 << 19)):
            keys, d = screen_minima(poly, chunk=chunk, prune=prune, engine='compiled')
            assert np.array_equal(keys, plain[0]) and d.tobytes() == plain[1].tobytes()


def test_pruning_is_not_vacuous():
    # the prune must reject pairs before their closed forms, or it saves nothing:
    # on the dumbbell (680 faces) at most 1% of the candidate pairs reach them
    from cage_planner.core import immobilizing
    poly = poly_of("dimpled_dumbbell")
    calls = []
    original = dict(immobilizing.CLOSED_FORMS)
    try:
        for kind, form in original.items():
            immobilizing.CLOSED_FORMS[kind] = (
                lambda form: lambda p, a, b: calls.append(len(a)) or form(p, a, b))(form)
        immobilizing.screen_minima(poly)
    finally:
        immobilizing.CLOSED_FORMS.update(original)
    nv, ne, nf = poly.n_vertices, poly.n_edges, poly.n_faces
    candidates = nv * (nv - 1) // 2 + nv * ne + nv * nf + ne * (ne - 1) // 2
    assert 0 < sum(calls) < 0.01 * candidates
