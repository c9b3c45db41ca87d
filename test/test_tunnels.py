"""False immobilizing grasps and tunnel curves (paper Section IX.C and IX.E).

The test object is a C-shaped bracket (``cage_planner.objects.test_solids.c_bracket``): two
plates joined by a wall, with a pyramidal bump on each inner face pointing at
the other. Fingers on the two bump apexes, (0, 0, -c + hb) and (0, 0, c - hb):

* In contact space this is an isolated minimum (each finger on a convex tip:
  every surface motion lowers the tip, away from the other finger), so the
  contact-space search reports a cage. By hand its sigma_max is 2c = 0.040 m:
  the cheapest way for the fingers to meet keeps them on the plates' inner
  faces, both leave their bumps (d reaches 2c on the flat faces) and one
  slides down the wall's inner face to the other. The brute-force reference
  (contact space, independent) confirms it within its resolution.
* In free space there is air between the fingers (Section IX.C: "material
  above and below the contact points rather than between them"): closing
  the hand moves the fingers straight together and they meet. The right
  answer is *no cage*; the tunnel curve (retract a finger along the grasp
  line: the ray reaches the other finger without hitting B) gives it.
"""

import numpy as np
import pytest

from cage_planner.core import (CagingGraph, Polyhedron, classify_node,
                               find_immobilizing_grasps, plan_cage)
from cage_planner.core.tunnels import tunnel_from, tunnels_at
from cage_planner.objects.test_solids import c_bracket, pit_bracket
from support.reference_bruteforce import reference_sigma_max

A, C, T, B, HB = 0.03, 0.02, 0.006, 0.008, 0.005
APEX_LOW, APEX_HIGH = np.array([0, 0, -C + HB]), np.array([0, 0, C - HB])


@pytest.fixture(scope="module")
def bracket():
    return Polyhedron.from_arrays(*c_bracket(A, C, T, B, HB))


def vertex_at(poly, point):
    return int(np.argmin(np.linalg.norm(poly.vertices - point, axis=1)))


def test_apex_grasp_is_a_false_immobilizing_grasp(bracket):
    graph = CagingGraph(bracket)
    key = graph.key(vertex_at(bracket, APEX_LOW), vertex_at(bracket, APEX_HIGH))
    node_class = classify_node(graph, key)
    assert node_class.contact == "immobilizing"
    assert node_class.free != "immobilizing"
    assert node_class.false_immobilizing and not node_class.regular


def test_contact_space_alone_reports_a_false_cage(bracket):
    result = plan_cage(bracket, APEX_LOW, APEX_HIGH, tunnels=False)
    assert result.caged
    assert result.immobilizing.distance == pytest.approx(2 * (C - HB))  # 0.030
    assert result.maximal.sigma == pytest.approx(2 * C)                 # 0.040, by hand
    ref = reference_sigma_max(bracket.vertices, bracket.faces, APEX_LOW, APEX_HIGH, max_edge=0.006)
    assert ref.lower_bound - 1e-9 <= result.maximal.sigma <= ref.sigma_max + 1e-9


def test_tunnel_corrects_it_the_fingers_meet(bracket):
    result = plan_cage(bracket, APEX_LOW, APEX_HIGH)
    assert not result.caged
    assert result.escape.distance == 0.0
    assert result.tunnels and all(t["fingers_meet"] for t in result.tunnels)
    assert {t["moved_finger"] for t in result.tunnels} == {1, 2}
    # the squeeze went through the tunnel: the fingers met on an apex
    met = np.array(result.escape.p1)
    assert min(np.linalg.norm(met - APEX_LOW), np.linalg.norm(met - APEX_HIGH)) < 1e-12


def test_tunnel_ray_hits_material_in_between(bracket):
    # finger 1 on the lower apex, finger 2 on the top plate's OUTER face right
    # above it: retracting finger 1 upwards the ray hits the upper bump's
    # apex first (distance 2 (c - hb) = 0.030 < d0 = c + t + c - hb = 0.041).
    # The squeeze on (hit face, outer face) ends at the lowest node of that
    # polychoron: the hit face (a bump side) reaches down to the bump's base
    # at z = c, right under the outer face z = c + t, so the end is t = 0.006.
    graph = CagingGraph(bracket)
    low = vertex_at(bracket, APEX_LOW)
    outer = np.array([0, 0, C + T])
    on_segment = []
    for e, (a, b) in enumerate(bracket.edges):
        pa, pb = bracket.vertices[a], bracket.vertices[b]
        s = np.dot(outer - pa, pb - pa) / np.dot(pb - pa, pb - pa)
        if 0 < s < 1 and np.linalg.norm(pa + s * (pb - pa) - outer) < 1e-12:
            on_segment.append(e)
    key = graph.key(low, bracket.n_vertices + on_segment[0])  # the VE node (apex, diagonal)
    assert graph.record(key).d == pytest.approx(2 * C + T - HB)
    tunnel = tunnel_from(graph, key, finger=0)
    assert not tunnel.meets
    assert np.allclose(tunnel.hit, APEX_HIGH, atol=1e-12)
    assert tunnel.end_d == pytest.approx(T)
    assert tunnel.end_d < graph.record(key).d


def test_true_immobilizing_grasps_get_no_tunnel():
    from cage_planner.objects import bundled as bundled_meshes
    poly = Polyhedron.from_trimesh(bundled_meshes.load("crossed_grooves"))
    graph = CagingGraph(poly)
    result = plan_cage(poly, *bundled_meshes.BUNDLED["crossed_grooves"].demo_grasp)
    assert tunnels_at(graph, result.immobilizing.node) == []
    assert result.tunnels == []


def test_enumeration_drops_false_immobilizing_grasps(bracket):
    contact = find_immobilizing_grasps(bracket, tunnels=False)
    free = find_immobilizing_grasps(bracket)
    apexes = {vertex_at(bracket, APEX_LOW), vertex_at(bracket, APEX_HIGH)}
    as_pair = lambda r: set(r.grasp.feature_ids)  # noqa: E731
    # contact space alone: the apex grasp once (a plateau or a node yields one grasp)
    assert sum(as_pair(r) == apexes for r in contact) == 1
    assert not any(as_pair(r) == apexes for r in free)


def test_all_tunnels_up_front_give_the_same_answers(bracket):
    # every false minimum found first (tunnel edges usable from both ends):
    # on these objects the lazy tunnels already give the exact answer
    from cage_planner.objects import bundled as bundled_meshes
    lazy = plan_cage(bracket, APEX_LOW, APEX_HIGH)
    eager = plan_cage(bracket, APEX_LOW, APEX_HIGH, all_tunnels=True)
    assert lazy.caged == eager.caged is False
    assert eager.tunnels
    for name in ("crossed_grooves", "ring"):
        poly = Polyhedron.from_trimesh(bundled_meshes.load(name))
        grasp = bundled_meshes.BUNDLED[name].demo_grasp
        a, b = plan_cage(poly, *grasp), plan_cage(poly, *grasp, all_tunnels=True)
        assert a.caged == b.caged
        if a.caged:
            assert a.maximal.sigma == b.maximal.sigma


# -- A tunnel into material: a different, TRUE cage (test_solids.pit_bracket) ------------------
#
# The bracket frame of c_bracket with new sizes, a = 0.03, c = 0.01, t = 0.012: bottom plate
# z in [-c - t, -c] = [-0.022, -0.010], top plate z in [c, c + t] = [0.010, 0.022], both over
# x in [-a, a + t] = [-0.030, 0.042], y in [-a, a]; wall x in [a, a + t]. A bump (half-width
# b = 0.008, height hb = 0.004) on the bottom plate's inner face, apex L = (0, 0, -c + hb) =
# (0, 0, -0.006); the top plate's inner face z = c is flat; its OUTER face z = c + t has a pit
# (half-width b, depth hp = 0.006), bottom P = (0, 0, c + t - hp) = (0, 0, 0.016). Between L
# and P: air, then the top plate.
#
# Request: finger 1 on the bump's +x side, finger 2 on the pit's -x side (off the tips).
#
# Contact space alone (tunnels=False).
# * Squeeze: on these two faces the vertical gap grows away from the axis on both, so the
#   lowest node is (L, P): sigma_0 = 2c + t - hp - hb = 0.022. It is an isolated minimum of U
#   (finger 1 leaving the tip goes down, finger 2 leaving the pit bottom goes up).
# * sigma_max = 2c + t = 0.032. Lower bound: while finger 1 is on the bottom inner face
#   (bump included) and finger 2 on the top outer face (pit included) they cannot meet, so
#   one must reach the edge of its face. Finger 1 on that edge (|x| or |y| = a, z = -c):
#   finger 2 outside the pit is >= 2c + t higher, in the pit it is >= 2c + t - hp = 0.026
#   higher and >= a - b = 0.022 aside, d >= 0.034. Finger 2 on its edge (x = -a, x = a + t
#   or |y| = a, z = c + t): finger 1 is >= 2c + t lower, or on the bump >= 2c + t - hb =
#   0.028 lower and >= 0.022 aside, d >= 0.035. So sigma_max >= 2c + t. Upper bound: leave
#   tip and pit together along y = 0 (d rises to 2c + t at the bases), slide together to the
#   open end x = -a at 2c + t, finger 2 goes down the end face onto the top inner face
#   (d falls to 2c), both slide at y = a / 2 to the wall at 2c, finger 1 climbs the wall to
#   finger 2: d falls to 0.
#
# With tunnels (the default). (L, P) is a false immobilizing grasp: above the tip is air
# (M_1 non-empty), below the pit bottom is the top plate (M_2 empty), so only finger 1
# retracts, along +z. Its ray hits the top plate's inner face at H = (0, 0, c) after
# 2c - hb = 0.016 < 0.022: material between the fingers. The squeeze on (that face, the pit)
# ends at the pit bottom over its foot H (on the central square's diagonal: an edge-vertex
# node), d = t - hp = 0.006, and no lower node follows: v0 = (H, P), a TRUE immobilizing
# grasp (both fingers press into the top plate), sigma_0 = t - hp = 0.006.
# * sigma_max = t = 0.012: the same argument on the top plate. While finger 1 is on its
#   inner face (flat) and finger 2 on its outer face, d >= t at either face's edge (finger 2
#   in the pit is >= t - hp higher but >= a - b aside: d >= 0.0228); and moving together to
#   x = -a at d = t, finger 2 slides down the end face onto finger 1. No false minimum lies
#   below t, so the contact-space search from (H, P) gives the same t.
PA, PC, PT, PB, PHB, PHP = 0.03, 0.01, 0.012, 0.008, 0.004, 0.006
PIT_APEX = np.array([0, 0, -PC + PHB])          # L
PIT_BOTTOM = np.array([0, 0, PC + PT - PHP])    # P
PIT_FOOT = np.array([0, 0, PC])                 # H
PIT_REQUEST = (np.array([0.004, 0.001, -PC + PHB / 2]),          # bump's +x side, halfway down
               np.array([-0.004, -0.001, PC + PT - PHP / 2]))    # pit's -x side, halfway up


@pytest.fixture(scope="module")
def pit_bracket_poly():
    return Polyhedron.from_arrays(*pit_bracket(PA, PC, PT, PB, PHB, PHP))


def test_pit_bracket_contact_space_alone_cages_at_the_false_grasp(pit_bracket_poly):
    poly = pit_bracket_poly
    result = plan_cage(poly, *PIT_REQUEST, tunnels=False)
    assert result.caged and result.tunnels == []
    q0 = result.immobilizing
    assert np.allclose(q0.p1, PIT_APEX, atol=1e-12) and np.allclose(q0.p2, PIT_BOTTOM, atol=1e-12)
    assert q0.contact_type == "vertex-vertex"
    assert q0.distance == pytest.approx(2 * PC + PT - PHP - PHB)       # 0.022
    assert result.maximal.sigma_0 == pytest.approx(2 * PC + PT - PHP - PHB)
    assert result.maximal.sigma == pytest.approx(2 * PC + PT)          # 0.032, by hand
    node_class = classify_node(CagingGraph(poly), q0.node)
    assert node_class.false_immobilizing and not node_class.regular
    assert node_class.m1.components > 0 and node_class.m2.components == 0


def test_pit_bracket_tunnel_hits_the_top_plate_and_finds_a_true_cage(pit_bracket_poly):
    poly = pit_bracket_poly
    result = plan_cage(poly, *PIT_REQUEST)
    assert result.caged
    assert result.escape.distance == 0.0  # the search went on to an escape above sigma_max
    # one tunnel, finger 1 retracted from the false grasp, stopped by the top plate at H
    assert len(result.tunnels) == 1
    tunnel = result.tunnels[0]
    assert tunnel["moved_finger"] == 1 and not tunnel["fingers_meet"]
    assert np.allclose(tunnel["start"]["p1"], PIT_APEX, atol=1e-12)
    assert np.allclose(tunnel["start"]["p2"], PIT_BOTTOM, atol=1e-12)
    assert np.allclose(tunnel["hit"], PIT_FOOT, atol=1e-12)
    # the squeeze went through it: false grasp (0.022), then the new polychoron's lowest node
    assert [g.distance for g in result.squeeze_path] == pytest.approx(
        [2 * PC + PT - PHP - PHB, PT - PHP])
    q0 = result.immobilizing
    assert np.allclose(q0.p1, PIT_FOOT, atol=1e-12) and np.allclose(q0.p2, PIT_BOTTOM, atol=1e-12)
    assert q0.contact_type == "edge-vertex"
    node_class = classify_node(CagingGraph(poly), q0.node)
    assert node_class.free == node_class.contact == "immobilizing"
    assert node_class.regular and not node_class.false_immobilizing
    assert result.maximal.sigma_0 == pytest.approx(PT - PHP)           # 0.006, by hand
    assert result.maximal.sigma == pytest.approx(PT)                   # 0.012, by hand
    # the contact-space search started at the true grasp's own fingers agrees: no tunnel there
    plain = plan_cage(poly, q0.p1, q0.p2, tunnels=False)
    assert plain.immobilizing.node == q0.node
    assert plain.maximal.sigma == pytest.approx(PT)


def test_pit_bracket_against_the_brute_force_reference(pit_bracket_poly):
    # contact space (the reference has no tunnels): from the false grasp it brackets 2c + t
    # and its lower bound already excludes the tunnel's answer t; from the true grasp it
    # brackets t (and excludes 0: the fingers do not slip out at once)
    v, f = pit_bracket_poly.vertices, pit_bracket_poly.faces
    false = reference_sigma_max(v, f, PIT_APEX, PIT_BOTTOM, max_edge=0.008)
    assert false.lower_bound - 1e-9 <= 2 * PC + PT <= false.sigma_max + 1e-9
    assert false.lower_bound > PT
    true = reference_sigma_max(v, f, PIT_FOOT, PIT_BOTTOM, max_edge=0.006)
    assert true.lower_bound - 1e-9 <= PT <= true.sigma_max + 1e-9
    assert true.lower_bound > 0 and true.sigma_max < 2 * PC + PT - PHP - PHB
