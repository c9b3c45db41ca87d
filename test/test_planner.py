"""The planner end to end: hand-derived cages, invariances, nesting, errors.

Hand-derived values come from the bundled meshes' construction parameters
(``cage_planner.objects.bundled``, whose notes carry the derivations):

* crossed_grooves: valley lines z = c - h1 (along x) and z = -c + h2 (along
  y), skew and perpendicular, so sigma_0 = 2c - h1 - h2 = 0.022 m; one finger
  must climb a groove wall first, the cheaper being the bottom groove's
  (depth h2): sigma_max = sigma_0 + h2 = 0.030 m.
* pocket_block: apex-apex VV grasp, sigma_0 = 2c - h1 - h2 = 0.024 m; the top
  and bottom parts meet only through the side band, so a finger reaching it
  leaves the other on its own part: sigma_max = 2c = 0.040 m, attained by
  both fingers sliding together to a side (a plateau on the parallel flats).
* dimpled_dumbbell: dimple bottoms, sigma_0 = 2 (rho_w - depth) = 0.032 m, and
  sigma_max >= 0.03243 m (the dimple rim loop against the other dimple ball).
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cage_planner.core import GraspRequestError, Polyhedron, SearchLimitError, plan_cage
from cage_planner.objects import bundled as bundled_meshes

CAGED = ["crossed_grooves", "pocket_block", "dimpled_dumbbell"]
NOT_CAGED = ["convex_generic", "ring"]


def bundled(name):
    mesh = bundled_meshes.load(name)
    p1, p2 = (np.array(p) for p in bundled_meshes.BUNDLED[name].demo_grasp)
    return Polyhedron.from_trimesh(mesh), p1, p2


@pytest.fixture(scope="module")
def results():
    return {name: plan_cage(*bundled(name)) for name in CAGED + NOT_CAGED}


def test_crossed_grooves_by_hand(results):
    r = results["crossed_grooves"]
    assert r.caged
    assert r.immobilizing.contact_type == "edge-edge"
    assert r.immobilizing.distance == pytest.approx(0.022, abs=1e-12)
    # the EE node is the closest pair of the valley lines: both at x = y = 0
    assert np.allclose(r.immobilizing.p1[:2], 0, atol=1e-12)
    assert np.allclose(r.immobilizing.p2[:2], 0, atol=1e-12)
    assert r.maximal.sigma == pytest.approx(0.030, abs=1e-12)
    assert r.request_in == "initial"


def test_pocket_block_by_hand(results):
    r = results["pocket_block"]
    assert r.caged and r.immobilizing.contact_type == "vertex-vertex"
    assert r.immobilizing.distance == pytest.approx(0.024, abs=1e-12)
    assert np.allclose(r.immobilizing.p1, [0, 0, 0.010]) or np.allclose(r.immobilizing.p2, [0, 0, 0.010])
    assert r.maximal.sigma == pytest.approx(0.040, abs=1e-12)


def test_dimpled_dumbbell_by_hand(results):
    r = results["dimpled_dumbbell"]
    assert r.caged and r.immobilizing.contact_type == "vertex-vertex"
    assert r.immobilizing.distance == pytest.approx(0.032, abs=1e-12)
    assert sorted([r.immobilizing.p1[0], r.immobilizing.p2[0]]) == pytest.approx([-0.016, 0.016])
    assert r.maximal.sigma >= 0.03243 - 1e-5  # proved bound (bundled_meshes notes), 4 digits


@pytest.mark.parametrize("name", NOT_CAGED)
def test_convex_parts_slip_out(results, name):
    r = results[name]
    assert not r.caged
    assert r.immobilizing is None and r.initial is None and r.maximal is None
    assert r.intermediate == []
    assert r.escape is not None and r.escape.distance == 0.0


@pytest.mark.parametrize("name", CAGED)
def test_sets_are_nested_and_consistent(results, name):
    r = results[name]
    sets = [r.initial, *r.intermediate, r.maximal]
    sigmas = [s.sigma for s in sets]
    assert all(a <= b for a, b in zip(sigmas, sigmas[1:]))
    assert r.immobilizing.distance < r.initial.sigma
    # the maximal set's bound is the largest opening on the closed list (Prim order)
    assert r.maximal.sigma == pytest.approx(r.closed_list_openings.max())
    counts = [len(s.immobilizing) for s in sets]
    assert counts[0] == 1 and all(a <= b for a, b in zip(counts, counts[1:]))
    for s in sets:
        assert s.sigma_0 == r.immobilizing.distance
        assert all(s.sigma_0 - 1e-12 <= g.distance < s.sigma for g in s.immobilizing)
        assert s.puncture.distance == pytest.approx(s.sigma)
    # finger 1 of the grasp reached is the finger that was requested first
    p1 = np.array(r.requested["p1"])
    assert np.linalg.norm(r.immobilizing.p1 - p1) < np.linalg.norm(r.immobilizing.p2 - p1)
    assert r.steps == len(r.closed_list_openings) and r.nodes_evaluated >= r.steps


def random_similarity(seed):
    rng = np.random.default_rng(seed)
    matrix = np.eye(4)
    scale = rng.uniform(0.2, 5.0)
    matrix[:3, :3] = scale * Rotation.random(random_state=seed).as_matrix()
    matrix[:3, 3] = rng.normal(scale=0.5, size=3)
    return matrix, scale


def apply(matrix, point):
    return matrix[:3, :3] @ point + matrix[:3, 3]


@pytest.mark.parametrize("name", CAGED + NOT_CAGED)
@pytest.mark.parametrize("seed", [0, 1])
def test_invariance_under_rigid_motion_and_scale(results, name, seed):
    matrix, scale = random_similarity(seed)
    poly, p1, p2 = bundled(name)
    moved = plan_cage(poly.transformed(matrix), apply(matrix, p1), apply(matrix, p2))
    base = results[name]
    assert moved.caged == base.caged
    if base.caged:
        assert moved.immobilizing.distance == pytest.approx(scale * base.immobilizing.distance, rel=1e-9)
        assert moved.immobilizing.features == base.immobilizing.features
        base_sigmas = [s.sigma for s in [base.initial, *base.intermediate, base.maximal]]
        moved_sigmas = [s.sigma for s in [moved.initial, *moved.intermediate, moved.maximal]]
        assert moved_sigmas == pytest.approx([scale * s for s in base_sigmas], rel=1e-9)
        assert np.allclose(moved.immobilizing.p1, apply(matrix, base.immobilizing.p1), atol=1e-9 * scale)


@pytest.mark.parametrize("name", CAGED)
@pytest.mark.parametrize("scale", [1e-3, 1e3])
def test_the_plateau_tolerance_scales_with_the_mesh(results, name, scale):
    # A mesh in millimetres read as metres (1e3) or the reverse (1e-3): every
    # tie and plateau of the closed list is the same relative to the object's
    # size, so the search pops the same sequence and the analysis finds the
    # same punctures and minima at the same steps; sigmas scale exactly (to
    # rounding). eps must be proportional: plateau / scale would be 1e-9 /
    # 9.4e-5 m = 1.1e-5 m on the 1e-3 crossed grooves (scale: the bounding
    # box diagonal), half its opening sigma_0 = 2.2e-5 m.
    base_poly, p1, p2 = bundled(name)
    mesh = bundled_meshes.load(name)
    poly = Polyhedron.from_arrays(mesh.vertices * scale, mesh.faces)
    assert poly.plateau_eps == pytest.approx(scale * base_poly.plateau_eps, rel=1e-12)
    moved = plan_cage(poly, p1 * scale, p2 * scale)
    base = results[name]
    assert moved.caged
    assert (moved.steps, moved.puncture_steps, moved.minima_steps) == (
        base.steps, base.puncture_steps, base.minima_steps)
    sigmas = [s.sigma for s in [moved.initial, *moved.intermediate, moved.maximal]]
    base_sigmas = [s.sigma for s in [base.initial, *base.intermediate, base.maximal]]
    assert sigmas == pytest.approx([scale * s for s in base_sigmas], rel=1e-9)


def test_swapping_the_fingers_changes_no_sigma(results):
    poly, p1, p2 = bundled("dimpled_dumbbell")
    swapped = plan_cage(poly, p2, p1)
    base = results["dimpled_dumbbell"]
    assert swapped.maximal.sigma == base.maximal.sigma
    assert swapped.immobilizing.distance == base.immobilizing.distance
    assert np.allclose(swapped.immobilizing.p1, base.immobilizing.p2)


def test_request_at_the_immobilizing_grasp_is_accepted(results):
    base = results["crossed_grooves"]
    poly, _, _ = bundled("crossed_grooves")
    again = plan_cage(poly, base.immobilizing.p1, base.immobilizing.p2)
    assert again.immobilizing.distance == base.immobilizing.distance
    assert again.squeeze_path[-1].distance == base.immobilizing.distance
    assert again.maximal.sigma == base.maximal.sigma


def test_request_above_sigma_max_is_not_in_a_set():
    poly, _, _ = bundled("pocket_block")
    # fingers on the pit walls near opposite rim corners (top pit half-side
    # b1 = 0.012 and depth h1 = 0.010 below z = c = 0.02, bottom b2 = 0.015 and
    # h2 = 0.006: a wall point at m = max(|x|, |y|) has z = c - h1 + m h1 / b1,
    # resp. -c + h2 - m h2 / b2): the opening, sqrt(0.025^2 + 0.024^2 +
    # 0.0387667^2) = 0.0520 m, is above the block's sigma_max = 2c = 0.040 m.
    # Squeezing on the two walls still ends in the apex grasp, but the
    # requested grasp itself lies in no caging set. (Not at the rim corners
    # themselves: a vertex lies on several faces, and from the flat top and
    # bottom faces, parallel at 2c, the squeeze may slide out to the side.)
    k1, k2 = 0.010 / 0.012, 0.006 / 0.015
    p1 = [0.011, 0.0105, 0.01 + k1 * 0.011]
    p2 = [-0.014, -0.0135, -0.014 - k2 * 0.014]
    r = plan_cage(poly, p1, p2)
    assert r.requested["distance"] == pytest.approx(
        np.sqrt(0.025 ** 2 + 0.024 ** 2 + (p1[2] - p2[2]) ** 2))
    assert r.requested["distance"] > 0.040
    assert r.caged and r.immobilizing.distance == pytest.approx(0.024)
    assert r.maximal.sigma == pytest.approx(0.040, abs=1e-12)
    assert r.request_in is None


@pytest.mark.parametrize("p1, message", [
    ([0.0, 0.0, 1.0], "from the surface"),
    ([np.nan, 0.0, 0.0], "NaN"),
    ([0.0, 0.0], "3 numbers"),
    ("abc", "3 numbers"),
])
def test_bad_requests_raise_clear_errors(p1, message):
    poly, _, p2 = bundled("crossed_grooves")
    with pytest.raises(GraspRequestError, match=message):
        plan_cage(poly, p1, p2)


def test_search_limits():
    poly, p1, p2 = bundled("dimpled_dumbbell")
    with pytest.raises(SearchLimitError, match="steps"):
        plan_cage(poly, p1, p2, max_steps=3)
    with pytest.raises(SearchLimitError, match="time limit"):
        plan_cage(poly, p1, p2, time_limit=0.0)


def test_nodes_total_counts_the_whole_graph():
    poly, p1, p2 = bundled("crossed_grooves")
    r = plan_cage(poly, p1, p2, count_total=True)
    from cage_planner.core import count_nodes
    assert r.nodes_total == count_nodes(poly)["total"] > r.nodes_evaluated


def test_two_basins_nest_and_agree_from_both_sides():
    # crossed grooves with every vertex moved by up to 2 mm (seed 2): two
    # immobilizing grasps A, B whose basins join below the escape. Properties
    # that must hold (no number is taken from the planner itself):
    # * each one's initial set is bounded by the same saddle (the lowest
    #   connection between the two basins is symmetric),
    # * both see the same sigma_max (they are one component below it),
    # * the maximal set holds both grasps, the initial one only its own,
    # * sigma_max lies within the brute-force reference's bounds.
    from support.reference_bruteforce import reference_sigma_max
    from cage_planner.core import find_immobilizing_grasps
    mesh = bundled_meshes.load("crossed_grooves")
    vertices = mesh.vertices + np.random.default_rng(2).uniform(-2e-3, 2e-3, mesh.vertices.shape)
    poly = Polyhedron.from_arrays(vertices, mesh.faces)
    joined = [r for r in find_immobilizing_grasps(poly)
              if r.result.initial is not r.result.maximal]
    assert len(joined) == 2
    a, b = (r.result for r in joined)
    assert a.initial.sigma == pytest.approx(b.initial.sigma, abs=1e-12)
    assert a.maximal.sigma == pytest.approx(b.maximal.sigma, abs=1e-12)
    assert a.initial.sigma < a.maximal.sigma
    for r in (a, b):
        assert len(r.initial.immobilizing) == 1 and len(r.maximal.immobilizing) == 2
        assert {g.node for g in r.maximal.immobilizing} == {a.immobilizing.node, b.immobilizing.node}
    ref = reference_sigma_max(vertices, mesh.faces, a.immobilizing.p1, a.immobilizing.p2,
                              max_edge=0.005)
    assert ref.lower_bound - 1e-9 <= a.maximal.sigma <= ref.sigma_max + 1e-9
