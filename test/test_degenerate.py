"""Degenerate geometry: parallel faces and edges, coplanar triangles, slivers,
duplicate vertices, symmetric plateaus (DESIGN.md section 6).

The main object is a CAD-like *terraced block*: a block [-a, a]^2 x [-c, c]
with a flat-bottomed rectangular channel across its top (along x, width 2 w1,
depth h1) and another across its bottom (along y, width 2 w2, depth h2). Its
boundary is all axis-aligned rectangles: opposite parallel faces, parallel
edges, vertical walls, and coplanar triangles where the flat regions are
split on a grid.

Derivation by hand (the numbers asserted below):

* With finger 1 on the top channel floor (z = c - h1) and finger 2 on the
  bottom channel floor (z = -c + h2), wherever they are on the floors the
  opening is at least the vertical gap sigma_0 = 2 c - h1 - h2, attained
  when one is directly above the other: a *plateau* of immobilizing grasps
  (the floors are parallel), so sigma_0 = 0.024 m for the dimensions below.
* To escape, one finger must first leave its channel. Finger 2 over its wall
  top (z = -c) while finger 1 is still in its channel (z1 >= c - h1) gives
  d >= 2 c - h1 = sigma_0 + h2; finger 1 over its wall gives sigma_0 + h1;
  finger 1 out of its channel's end (|x1| = a) while finger 2 is in its
  channel (|x2| <= w2) gives d >= sqrt((a - w2)^2 + sigma_0^2), and the
  mirror case sqrt((a - w1)^2 + sigma_0^2). With a = 0.03, c = 0.02,
  w1 = w2 = 0.01, h1 = 0.01, h2 = 0.006 the smallest is sigma_0 + h2 = 0.030.
* It is attained: finger 1 moves along its channel to x = w2 and stays there,
  finger 2 climbs its wall at x = w2 straight below it (d rises to
  sigma_0 + h2 = 0.030), then both slide to x = a at constant d, and finger 2
  climbs the side face x = a towards finger 1 (d falls to 0). So
  sigma_max = 0.030 m exactly, and sigma_1 = sigma_max.
"""

import json

import numpy as np
import pytest
import trimesh

from cage_planner.core import Polyhedron, find_immobilizing_grasps, plan_cage
from cage_planner.objects.test_solids import RectMesh
from support.reference_bruteforce import reference_sigma_max

A, C, W1, H1, W2, H2 = 0.03, 0.02, 0.01, 0.01, 0.01, 0.006
SIGMA_0 = 2 * C - H1 - H2            # 0.024
SIGMA_MAX = SIGMA_0 + H2             # 0.030 (see the module docstring)


def terraced_block(a=A, c=C, w1=W1, h1=H1, w2=W2, h2=H2):
    """The terraced block as (vertices, faces): axis-aligned rectangles, 2 triangles each.

    Every face is split on the common grid x in {-a, -w2, w2, a},
    y in {-a, -w1, w1, a}, z in {-c, -c + h2, c - h1, c}, so the mesh is
    conforming (no T-junctions) and has coplanar neighbours.
    """
    xs, ys, zs = [-a, -w2, w2, a], [-a, -w1, w1, a], [-c, -c + h2, c - h1, c]
    top = lambda j: c - h1 if j == 1 else c          # noqa: E731  top height over y-cell j
    bottom = lambda i: -c + h2 if i == 1 else -c     # noqa: E731  bottom height over x-cell i
    mesh = RectMesh()
    quad = mesh.polygon
    for i in range(3):
        for j in range(3):
            x0, x1, y0, y1 = xs[i], xs[i + 1], ys[j], ys[j + 1]
            quad([(x0, y0, top(j)), (x1, y0, top(j)), (x1, y1, top(j)), (x0, y1, top(j))], (0, 0, 1))
            quad([(x0, y0, bottom(i)), (x1, y0, bottom(i)), (x1, y1, bottom(i)),
                  (x0, y1, bottom(i))], (0, 0, -1))
    for i in range(3):  # top channel walls, facing into the channel
        x0, x1 = xs[i], xs[i + 1]
        for y, n in ((-w1, (0, 1, 0)), (w1, (0, -1, 0))):
            quad([(x0, y, c - h1), (x1, y, c - h1), (x1, y, c), (x0, y, c)], n)
    for j in range(3):  # bottom channel walls
        y0, y1 = ys[j], ys[j + 1]
        for x, n in ((-w2, (1, 0, 0)), (w2, (-1, 0, 0))):
            quad([(x, y0, -c), (x, y1, -c), (x, y1, -c + h2), (x, y0, -c + h2)], n)
    for k in range(3):
        z0, z1 = zs[k], zs[k + 1]
        for j in range(3):  # side faces x = +-a (outer x-cells: bottom at -c)
            if z1 <= top(j) + 1e-15:
                for x, n in ((-a, (-1, 0, 0)), (a, (1, 0, 0))):
                    quad([(x, ys[j], z0), (x, ys[j + 1], z0), (x, ys[j + 1], z1), (x, ys[j], z1)], n)
        for i in range(3):  # side faces y = +-a (top at c there)
            if z0 >= bottom(i) - 1e-15:
                for y, n in ((-a, (0, -1, 0)), (a, (0, 1, 0))):
                    quad([(xs[i], y, z0), (xs[i + 1], y, z0), (xs[i + 1], y, z1), (xs[i], y, z1)], n)
    return mesh.arrays()


FLOOR_GRASP = ([0.004, 0.002, C - H1], [0.001, -0.003, -C + H2])


@pytest.fixture(scope="module")
def block():
    return Polyhedron.from_arrays(*terraced_block())


def assert_finite(result):
    text = json.dumps(result.to_dict())
    assert "NaN" not in text and "Infinity" not in text


def test_terraced_block_is_a_valid_cad_like_polyhedron(block):
    mesh = trimesh.Trimesh(block.vertices, block.faces)
    assert mesh.is_watertight and mesh.is_winding_consistent
    # volume by hand: block minus the two channels
    assert mesh.volume == pytest.approx((2 * A) ** 2 * 2 * C - 2 * W1 * H1 * 2 * A - 2 * W2 * H2 * 2 * A)
    normals = block.face_normals
    assert (np.abs(normals @ normals.T) > 1 - 1e-12).sum() > block.n_faces  # parallel/coplanar faces


def test_plateau_of_parallel_floors_is_one_cage(block):
    result = plan_cage(block, *FLOOR_GRASP)
    assert_finite(result)
    assert result.caged
    assert result.immobilizing.distance == pytest.approx(SIGMA_0, abs=1e-12)
    assert result.maximal.sigma == pytest.approx(SIGMA_MAX, abs=1e-12)
    assert result.initial.sigma == pytest.approx(SIGMA_MAX, abs=1e-12)
    assert result.request_in == "initial"


def test_plateau_yields_one_enumerated_grasp(block):
    ranked = find_immobilizing_grasps(block)
    floors = [r for r in ranked if abs(r.grasp.distance - SIGMA_0) < 1e-12]
    assert len(floors) == 1  # the whole plateau of equal VF/EE/VV nodes counts once
    assert floors[0].robustness == pytest.approx(SIGMA_MAX - SIGMA_0, abs=1e-12)
    for r in ranked:
        assert np.isfinite([r.grasp.distance, r.result.maximal.sigma]).all()


def test_terraced_block_agrees_with_reference(block):
    result = plan_cage(block, *FLOOR_GRASP)
    q0 = result.immobilizing
    ref = reference_sigma_max(block.vertices, block.faces, q0.p1, q0.p2, max_edge=0.005)
    assert ref.lower_bound - 1e-9 <= result.maximal.sigma <= ref.sigma_max + 1e-9


def test_duplicate_vertices_and_soup_give_the_same_answer(block):
    soup = block.vertices[block.faces].reshape(-1, 3)
    again = Polyhedron.from_arrays(soup, np.arange(len(soup)).reshape(-1, 3))
    assert again.n_vertices == block.n_vertices
    assert plan_cage(again, *FLOOR_GRASP).maximal.sigma == pytest.approx(SIGMA_MAX, abs=1e-12)


def test_sliver_triangles_change_nothing():
    vertices, faces = terraced_block()
    # split a top-floor triangle (a, b, c) at a point q 1e-7 m inside its edge
    # ab: the triangle (a, b, q) is a sliver of height 1e-7 m, coplanar with
    # its neighbours; every value must stay finite and unchanged
    floor = np.flatnonzero(np.isclose(vertices[faces].mean(axis=1)[:, 2], C - H1))[0]
    a, b, c = faces[floor]
    q = 0.5 * (vertices[a] + vertices[b])
    inward = vertices[c] - q
    q = q + 1e-7 * inward / np.linalg.norm(inward)
    vertices = np.vstack([vertices, q])
    new = len(vertices) - 1
    faces = np.vstack([np.delete(faces, floor, axis=0), [[a, b, new], [b, c, new], [c, a, new]]])
    poly = Polyhedron.from_arrays(vertices, faces)
    heights = 2 * trimesh.triangles.area(poly.vertices[poly.faces]) / np.linalg.norm(
        np.diff(poly.vertices[poly.faces][:, :2], axis=1)[:, 0], axis=1)
    assert heights.min() < 1e-6  # a true sliver is in the mesh
    result = plan_cage(poly, *FLOOR_GRASP)
    assert_finite(result)
    assert result.caged
    assert result.immobilizing.distance == pytest.approx(SIGMA_0, abs=1e-12)
    assert result.maximal.sigma == pytest.approx(SIGMA_MAX, abs=1e-12)


def test_box_slips_out_without_nan():
    # opposite parallel faces, squeezed: the fingers slide to an edge at
    # constant d and then together down a side face: no cage
    box = Polyhedron.from_trimesh(trimesh.creation.box((0.05, 0.04, 0.03)))
    result = plan_cage(box, [0.001, 0.002, 0.015], [-0.003, 0.001, -0.015])
    assert_finite(result)
    assert not result.caged and result.escape.distance == 0.0
    assert find_immobilizing_grasps(box) == []


def test_prism_slips_out_without_nan():
    # a hexagonal prism (cylinder-like: parallel side faces, parallel edges)
    prism = trimesh.creation.cylinder(radius=0.02, height=0.08, sections=6)
    poly = Polyhedron.from_trimesh(prism)
    # fingers on two opposite side faces, mid-height
    normals = poly.face_normals
    side = np.flatnonzero(np.abs(normals[:, 2]) < 1e-9)
    f1 = side[0]
    f2 = side[np.argmin(normals[side] @ normals[f1])]
    p1 = poly.vertices[poly.faces[f1]].mean(axis=0)
    p2 = poly.vertices[poly.faces[f2]].mean(axis=0)
    result = plan_cage(poly, p1, p2)
    assert_finite(result)
    assert not result.caged


def test_random_requests_never_crash_or_give_nan():
    # seeded random finger pairs on every bundled mesh and the hand-made
    # CAD-like parts: each request is answered (caged or not), never NaN
    from cage_planner.objects import bundled as bundled_meshes
    from cage_planner.objects.test_solids import c_bracket
    meshes = [bundled_meshes.load(n) for n in bundled_meshes.names()]
    meshes += [trimesh.Trimesh(*c_bracket(), process=False),
               trimesh.Trimesh(*terraced_block(), process=False),
               trimesh.creation.annulus(0.02, 0.04, 0.02, sections=12)]
    answered = 0
    for mesh in meshes:
        poly = Polyhedron.from_trimesh(mesh)
        points, _ = trimesh.sample.sample_surface(trimesh.Trimesh(poly.vertices, poly.faces),
                                                  16, seed=7)
        for p1, p2 in zip(points[::2], points[1::2]):
            result = plan_cage(poly, p1, p2)
            assert_finite(result)
            assert result.caged == (result.maximal is not None)
            answered += 1
    assert answered == 8 * len(meshes)
