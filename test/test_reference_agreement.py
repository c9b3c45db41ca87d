"""The search against the independent brute-force reference (DESIGN.md section 8).

``reference_bruteforce`` samples contact space densely (a subdivided mesh,
pairs of its vertices, bottleneck to the diagonal) and knows nothing of the
caging graph. Its value is a real path's maximum, so it bounds the true
contact-space sigma_max from above, and it is within its stated resolution
(2 h / sqrt(3)) of it. The search must land in ``[lower_bound, sigma_max]``.

Starts: for caged objects, the immobilizing grasp the planner squeezed to
(so the check covers squeeze, search and analysis); for the others, a node
of the graph chosen by hand (the search's bottleneck from any node is the
same minimax quantity).
"""

import numpy as np
import pytest

from cage_planner.core import CagingGraph, Polyhedron, best_first_search, plan_cage
from cage_planner.objects import bundled as bundled_meshes
from support.reference_bruteforce import reference_sigma_max

# (mesh, max edge of the reference sampling in metres): fine enough for a
# few thousand sampled vertices at most
CAGED = [("crossed_grooves", 0.005), ("pocket_block", 0.005), ("dimpled_dumbbell", 0.0065)]


def check_within(search_sigma, ref):
    slack = 1e-9
    assert ref.lower_bound - slack <= search_sigma <= ref.sigma_max + slack, (
        f"search {search_sigma:.6g} outside reference [{ref.lower_bound:.6g}, "
        f"{ref.sigma_max:.6g}] (h = {ref.edge_length:.3g})")


@pytest.mark.parametrize("name, h", CAGED)
def test_caged_objects_agree_with_reference(name, h):
    mesh = bundled_meshes.load(name)
    poly = Polyhedron.from_trimesh(mesh)
    result = plan_cage(poly, *bundled_meshes.BUNDLED[name].demo_grasp)
    assert result.caged
    q0 = result.immobilizing
    ref = reference_sigma_max(mesh.vertices, mesh.faces, q0.p1, q0.p2, max_edge=h)
    check_within(result.maximal.sigma, ref)


def far_vertex_pair(poly):
    """Start node: the two vertices farthest apart along the longest axis."""
    axis = np.argmax(np.ptp(poly.vertices, axis=0))
    return int(np.argmin(poly.vertices[:, axis])), int(np.argmax(poly.vertices[:, axis]))


@pytest.mark.parametrize("name, h", [("convex_generic", 0.008), ("ring", 0.008)])
def test_search_from_a_vertex_pair_agrees_with_reference(name, h):
    mesh = bundled_meshes.load(name)
    poly = Polyhedron.from_trimesh(mesh)
    graph = CagingGraph(poly)
    u, v = far_vertex_pair(poly)
    key = graph.key(u, v)
    trace = best_first_search(graph, key, graph.record(key).d)
    ref = reference_sigma_max(mesh.vertices, mesh.faces, poly.vertices[u], poly.vertices[v],
                              max_edge=h)
    check_within(trace.d.max(), ref)


@pytest.mark.parametrize("seed", [0, 1])
def test_perturbed_pocket_block_agrees_with_reference(seed):
    # seeded random perturbation of every vertex by up to 1 mm: breaks the
    # block's parallel faces and symmetric ties, keeps the topology
    mesh = bundled_meshes.load("pocket_block")
    rng = np.random.default_rng(seed)
    vertices = mesh.vertices + rng.uniform(-1e-3, 1e-3, size=mesh.vertices.shape)
    poly = Polyhedron.from_arrays(vertices, mesh.faces)
    apex_top = int(np.argmin(np.linalg.norm(mesh.vertices - [0, 0, 0.010], axis=1)))
    apex_bottom = int(np.argmin(np.linalg.norm(mesh.vertices - [0, 0, -0.014], axis=1)))
    result = plan_cage(poly, poly.vertices[apex_top], poly.vertices[apex_bottom])
    assert result.caged
    q0 = result.immobilizing
    ref = reference_sigma_max(vertices, mesh.faces, q0.p1, q0.p2, max_edge=0.005)
    check_within(result.maximal.sigma, ref)
