"""False immobilizing grasps and tunnel curves (paper Section IX.C and IX.E).

The test object is a C-shaped bracket (``mesh_builders.c_bracket``): two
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
from mesh_builders import c_bracket
from reference_bruteforce import reference_sigma_max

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
    from cage_planner.core import bundled_meshes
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
    assert any(as_pair(r) == apexes for r in contact)
    assert not any(as_pair(r) == apexes for r in free)


def test_all_tunnels_up_front_give_the_same_answers(bracket):
    # every false minimum found first (tunnel edges usable from both ends):
    # on these objects the lazy tunnels already give the exact answer
    from cage_planner.core import bundled_meshes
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
