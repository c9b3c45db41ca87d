"""The polygon face model: coplanar triangles are one convex face (paper Section II).

Hand-derived: a box has 8 vertices, 12 edges, 6 faces, and its only critical
points are the 36 vertex pairs (8 of them escapes): the foot of a box vertex
on any edge line or face plane is a corner, and the closest points of two
perpendicular edge lines are edge ends. Whatever the triangulation, the
polygon model must find exactly that, and search alike; against the
triangle model (``merge_coplanar=False``) every answer (caged, sigma_0,
sigma_max) is the same, with fewer nodes.
"""

import itertools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cage_planner.core import CagingGraph, count_nodes, plan_cage, Polyhedron
from cage_planner.core.critical_points import evaluate_pairs, VE, VF
from cage_planner.objects import bundled, test_solids

# corners of [-1, 1] x [-0.5, 0.5] x [-0.25, 0.25], and its faces counter-clockwise from outside
BOX = np.array([[x, y, z] for x in (-1.0, 1.0) for y in (-0.5, 0.5) for z in (-0.25, 0.25)])
QUADS = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]


def box_triangles(diagonals):
    """The box with face k split along diagonal ``diagonals[k]`` (0: corners 0-2, 1: 1-3)."""
    faces = []
    for quad, choice in zip(QUADS, diagonals):
        a, b, c, d = quad if choice == 0 else quad[1:] + quad[:1]
        faces += [[a, b, c], [a, c, d]]
    return BOX.copy(), np.array(faces)


TRIANGULATIONS = [(0,) * 6, (1,) * 6, (0, 1, 0, 1, 0, 1), (1, 1, 0, 0, 1, 0)]


@pytest.mark.parametrize('diagonals', TRIANGULATIONS)
def test_any_triangulated_box_is_the_six_face_box(diagonals):
    poly = Polyhedron.from_arrays(*box_triangles(diagonals))
    assert (poly.n_vertices, poly.n_edges, poly.n_faces) == (8, 12, 6)
    assert sorted(map(sorted, poly.edges.tolist())) == sorted(
        sorted(e) for e in itertools.combinations(range(8), 2)
        if np.count_nonzero(BOX[e[0]] != BOX[e[1]]) == 1)   # the 12 axis-parallel sides
    assert count_nodes(poly) == {'vertex-vertex': 36, 'vertex-edge': 0, 'vertex-face': 0,
                                 'edge-edge': 0, 'total': 36}
    # the triangle model has nodes on the flat diagonals on top of these
    triangles = Polyhedron.from_arrays(*box_triangles(diagonals), merge_coplanar=False)
    assert count_nodes(triangles)['total'] > 36


def test_every_triangulation_searches_alike():
    grasp = ([0.3, 0.1, 0.25], [-0.2, 0.0, -0.25])      # on the top and bottom faces
    answers = set()
    for diagonals in itertools.product((0, 1), repeat=6):
        result = plan_cage(Polyhedron.from_arrays(*box_triangles(diagonals)), *grasp)
        answers.add((result.caged, result.steps, result.nodes_evaluated,
                     result.pairs_evaluated, result.escape.p1.tobytes()))
    assert len(answers) == 1
    caged, *_ = answers.pop()
    assert not caged                                     # a convex object never cages


def test_grouping_is_frame_invariant():
    mesh = bundled.load('crossed_grooves')
    vertices, faces = mesh.vertices, mesh.faces
    base = Polyhedron.from_arrays(vertices, faces)
    assert base.n_faces == 16 and len(base.faces) == 36
    rng = np.random.default_rng(3)
    for scale, offset in ((1.0, 0.0), (1e-3, 5.0), (1e4, -3e4), (2.0 ** -40, 1e-9), (1.0, 1e8)):
        rotation = Rotation.random(random_state=rng).as_matrix()
        moved = Polyhedron.from_arrays(scale * vertices @ rotation.T + offset, faces)
        np.testing.assert_array_equal(moved.face_ptr, base.face_ptr)
        np.testing.assert_array_equal(moved.face_corners, base.face_corners)
        np.testing.assert_array_equal(moved.triangle_face, base.triangle_face)


def _strictly_convex_and_planar(poly, f):
    x = poly.vertices[poly.corners_of(f)]
    n = poly.face_normals[f]
    turns = np.cross(np.roll(x, -1, 0) - x, np.roll(x, -2, 0) - np.roll(x, -1, 0)) @ n
    return (turns > 0).all() and np.abs((x - x[0]) @ n).max() < 1e-12


def test_a_non_convex_face_is_divided_into_convex_faces():
    # an L-shaped prism: its top and bottom faces are L-shaped (not convex)
    outline = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)
    n = len(outline)
    vertices = np.vstack([np.column_stack([outline, np.zeros(n)]),
                          np.column_stack([outline, np.full(n, 0.5)])])
    fan = [[0, k, k + 1] for k in range(1, n - 1)]        # the L is star-shaped from (0, 0)
    faces = [[n + a, n + b, n + c] for a, b, c in fan] + [[a, c, b] for a, b, c in fan]
    for i in range(n):
        j = (i + 1) % n
        faces += [[i, j, n + j], [i, n + j, n + i]]
    poly = Polyhedron.from_arrays(vertices, np.array(faces))
    areas = np.zeros(poly.n_faces)
    tri = poly.vertices[poly.faces]
    np.add.at(areas, poly.triangle_face,
              0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1))
    for f in range(poly.n_faces):
        assert _strictly_convex_and_planar(poly, f)
    up = np.flatnonzero(poly.face_normals[:, 2] > 0.5)
    # the L (area 3) needs two convex pieces at least; the greedy merge gives two here
    assert areas[up].sum() == pytest.approx(3.0) and len(up) == 2
    assert poly.n_faces == 6 + 2 + 2                     # six walls, top and bottom in two


def test_a_flat_vertex_stops_the_merge():
    # one face of the box fanned about its centre: the centre is no corner of
    # any convex piece, so its four triangles stay four faces (the object
    # pipeline's flat-vertex step removes such centres first)
    vertices, faces = box_triangles((0,) * 6)
    centre = len(vertices)
    vertices = np.vstack([vertices, [[-1.0, 0.0, 0.0]]])
    quad = QUADS[0]
    fan = [[quad[k], quad[(k + 1) % 4], centre] for k in range(4)]
    faces = np.vstack([faces[2:], fan])
    poly = Polyhedron.from_arrays(vertices, faces)
    assert poly.n_faces == 5 + 4
    assert all(_strictly_convex_and_planar(poly, f) for f in range(poly.n_faces))


def test_a_foot_on_a_flat_diagonal_is_a_vertex_face_node():
    # a square pyramid of height 1 over the box's bottom face: the apex's foot
    # on the base plane is the base's centre, on the base's diagonal
    base = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], dtype=float)
    vertices = np.vstack([base, [[0.0, 0.0, 1.0]]])
    faces = np.array([[0, 2, 1], [0, 3, 2], [0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
    poly = Polyhedron.from_arrays(vertices, faces)
    assert (poly.n_faces, poly.n_edges) == (5, 8)
    bottom = int(np.flatnonzero(poly.face_normals[:, 2] < -0.5)[0])
    fid = poly.n_vertices + poly.n_edges + bottom
    batch = evaluate_pairs(poly, [4], [fid])
    assert batch.valid[0] and batch.node_type[0] == VF and batch.d[0] == 1.0
    np.testing.assert_array_equal(batch.p2[0], [0.0, 0.0, 0.0])
    # in the triangle model the same critical point is a vertex-edge node on the diagonal
    triangles = Polyhedron.from_arrays(vertices, faces, merge_coplanar=False)
    diagonal = int(np.flatnonzero((triangles.edges == [0, 2]).all(axis=1))[0])
    batch = evaluate_pairs(triangles, [4], [triangles.n_vertices + diagonal])
    assert batch.valid[0] and batch.node_type[0] == VE and batch.d[0] == 1.0
    # corners are not inside: no vertex-face node of a base corner with the base
    corner = evaluate_pairs(poly, [0], [fid])
    assert not corner.valid[0]


CASES = [(name, bundled.load(name).vertices, bundled.load(name).faces,
          bundled.BUNDLED[name].demo_grasp) for name in bundled.names()]
CASES += [('c_bracket', *test_solids.c_bracket(), ([0, 0, -0.015], [0, 0, 0.015])),
          ('pit_bracket', *test_solids.pit_bracket(0.03, 0.01, 0.012, 0.008, 0.004, 0.006),
           ([0.004, 0.001, -0.008], [-0.004, -0.001, 0.019]))]


@pytest.mark.parametrize('name, vertices, faces, grasp', CASES, ids=[c[0] for c in CASES])
def test_polygon_and_triangle_models_give_the_same_answers(name, vertices, faces, grasp):
    polygons = Polyhedron.from_arrays(vertices, faces)
    triangles = Polyhedron.from_arrays(vertices, faces, merge_coplanar=False)
    eps = polygons.plateau_eps
    for tunnels in (True, False):
        a = plan_cage(polygons, *grasp, tunnels=tunnels)
        b = plan_cage(triangles, *grasp, tunnels=tunnels)
        assert a.caged == b.caged
        if a.caged:
            assert a.immobilizing.distance == pytest.approx(b.immobilizing.distance, abs=eps)
            assert a.maximal.sigma == pytest.approx(b.maximal.sigma, abs=eps)
            assert a.initial.sigma == pytest.approx(b.initial.sigma, abs=eps)
            assert len(a.intermediate) == len(b.intermediate)
            assert a.steps <= b.steps
    if not polygons.is_triangulated:
        assert polygons.n_faces < triangles.n_faces
        assert len(CagingGraph(polygons).all_nodes()[0]) < len(CagingGraph(triangles).all_nodes()[0])
    else:
        assert polygons.n_faces == triangles.n_faces


def test_a_5120_triangle_box_through_the_pipeline_is_the_box():
    # issue 8 item 4: a 2 x 2 x 4 block of cells, every cell side split 8 x 8 (40 sides x
    # 128 = 5,120 triangles), flattened (object pipeline) and grouped, against the same box
    # as 12 triangles: the same 36 critical points (vertex pairs, hand count above) and the
    # same search, step for step
    from cage_planner.core import prepare_object
    from cage_planner.objects.test_solids import voxel_block
    breaks = ([0.0, 0.01, 0.02], [0.0, 0.015, 0.03], [0.0, 0.01, 0.02, 0.03, 0.04])
    cells = {(i, j, k) for i in range(2) for j in range(2) for k in range(4)}
    vertices, faces = voxel_block(cells, breaks, k=8)
    assert len(faces) == 5120
    fine = prepare_object(vertices, faces).bodies[0]
    corners, quads = box_triangles((0,) * 6)
    unit = (corners - corners.min(axis=0)) / np.ptp(corners, axis=0)
    box = Polyhedron.from_arrays(unit * [0.02, 0.03, 0.04], quads)
    assert (fine.n_vertices, fine.n_edges, fine.n_faces) == (8, 12, 6)
    assert count_nodes(fine) == count_nodes(box) == {
        'vertex-vertex': 36, 'vertex-edge': 0, 'vertex-face': 0, 'edge-edge': 0, 'total': 36}
    grasp = ([0.012, 0.01, 0.04], [0.005, 0.02, 0.0])   # top and bottom faces
    a, b = plan_cage(fine, *grasp), plan_cage(box, *grasp)
    assert not a.caged and not b.caged
    assert a.closed_list_openings == b.closed_list_openings
    assert (a.steps, a.nodes_evaluated, a.pairs_evaluated) == (
        b.steps, b.nodes_evaluated, b.pairs_evaluated)


def test_a_fan_triangulated_box_through_the_pipeline_is_the_box():
    from cage_planner.core import prepare_object
    corners, quads = box_triangles((0,) * 6)
    vertices, faces = list(corners), []
    for quad in QUADS:                       # every face a fan of 4 about its centre
        vertices.append(corners[quad].mean(axis=0))
        faces += [[quad[k], quad[(k + 1) % 4], len(vertices) - 1] for k in range(4)]
    fan = prepare_object(np.array(vertices), np.array(faces)).bodies[0]
    box = Polyhedron.from_arrays(corners, quads)
    assert (fan.n_vertices, len(fan.faces), fan.n_faces) == (8, 12, 6)
    assert count_nodes(fan)['total'] == 36
    grasp = ([0.3, 0.1, 0.25], [-0.2, 0.0, -0.25])
    a, b = plan_cage(fan, *grasp), plan_cage(box, *grasp)
    assert (a.steps, a.nodes_evaluated, a.closed_list_openings) == (
        b.steps, b.nodes_evaluated, b.closed_list_openings)
