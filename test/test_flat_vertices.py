"""
The ``flatten`` step (cage_planner/core/flat_vertices.py): flat vertices out, corners kept.

Every mesh is built here. Blocks are unions of unit cells on a grid of
breakpoints per axis (``voxel_block``): each boundary side of a cell is a
grid of squares, two triangles each, so the faces of the block are
subdivided and so are its edges (their midpoints are crease vertices). The
tolerance is ``TOL.hole_plane`` times the bounding-box diagonal.
"""

from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
import trimesh

from cage_planner.core import Polyhedron, TOL
from cage_planner.core.flat_vertices import ear_clip, flatten, remove_flat_vertices
from cage_planner.core.object_pipeline import prepare_object
from cage_planner.objects.test_solids import voxel_block

VOLUME_RTOL = 1e-12


# ---------------------------------------------------------------- builders
BOX = {(0, 0, 0)}
L_BLOCK = {(i, j, l) for i in range(3) for j in range(2) for l in range(3)} - {
    (2, 1, l) for l in range(3)}                       # 3 x 2 cells minus a corner column
NOTCHED = {(i, j, 0) for i in range(3) for j in range(2)} - {(1, 1, 0)}   # a U: 16 corners
CORNERS = {'box': (BOX, 8), 'l_block': (L_BLOCK, 12), 'notched': (NOTCHED, 16)}


def fan_box(extents=(1.0, 2.0, 3.0)):
    """A box, each face a fan of 4 triangles about its centre (CAD style)."""
    box = trimesh.creation.box(extents=extents)
    vertices, faces = list(box.vertices), []
    for normal in np.vstack([np.eye(3), -np.eye(3)]):
        on = np.flatnonzero(np.isclose(box.vertices @ normal, 0.5 * np.abs(normal) @ extents))
        centre = box.vertices[on].mean(axis=0)
        u = np.cross(normal, [1, 0, 0] if abs(normal[0]) < 0.5 else [0, 1, 0])
        w = np.cross(normal, u)
        d = box.vertices[on] - centre
        ring = on[np.argsort(np.arctan2(d @ w, d @ u))]   # counter-clockwise about normal
        vertices.append(centre)
        faces += [[len(vertices) - 1, ring[i], ring[(i + 1) % 4]] for i in range(4)]
    return np.array(vertices), np.array(faces)


def volume(vertices, faces):
    return trimesh.Trimesh(vertices, faces, process=False).volume


def size(vertices):
    return float(np.linalg.norm(np.ptp(vertices, axis=0)))


def planar_regions(vertices, faces):
    """Edge-connected sets of coplanar triangles: (unit normal, offset, area, vertex set)."""
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    normal = mesh.face_normals
    adjacency = mesh.face_adjacency
    same = np.einsum('ij,ij->i', normal[adjacency[:, 0]], normal[adjacency[:, 1]]) > 1 - 1e-9
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    pairs = adjacency[same]
    _, label = connected_components(coo_matrix(
        (np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(faces),) * 2),
        directed=False)
    regions = []
    for r in range(label.max() + 1):
        chosen = label == r
        n = normal[chosen][0]
        regions.append((n, float(vertices[faces[chosen][0, 0]] @ n),
                        float(mesh.area_faces[chosen].sum()), set(faces[chosen].ravel())))
    return regions


def hausdorff(a, b, samples=20_000, seed=0):
    """Sampled symmetric distance between two surfaces (trimesh proximity)."""
    ma, mb = (trimesh.Trimesh(*m, process=False) for m in (a, b))
    pa, _ = trimesh.sample.sample_surface(ma, samples, seed=seed)
    pb, _ = trimesh.sample.sample_surface(mb, samples, seed=seed + 1)
    pa, pb = np.vstack([pa, ma.vertices]), np.vstack([pb, mb.vertices])
    return max(float(mb.nearest.on_surface(pa)[1].max()),
               float(ma.nearest.on_surface(pb)[1].max()))


# ------------------------------------------------------------------ blocks
def test_a_fan_triangulated_box_becomes_8_vertices_and_12_triangles():
    vertices, faces = fan_box()
    result = flatten(vertices, faces)
    assert (len(result.vertices), len(result.faces)) == (8, 12)
    assert len(result.removed_planar) == 6 and len(result.removed_crease) == 0
    assert sorted(result.removed_planar) == list(range(8, 14))   # the 6 fan centres
    assert volume(result.vertices, result.faces) == pytest.approx(6.0, rel=VOLUME_RTOL)
    # through the pipeline: valid as given, flattened, validated
    prepared = prepare_object(vertices, faces)
    assert [s.name for s in prepared.report.steps] == ['units', 'validate', 'flatten',
                                                        'validate']
    body = prepared.bodies[0]
    assert (body.n_vertices, len(body.faces)) == (8, 12)
    assert body.trimesh.volume == pytest.approx(6.0, rel=VOLUME_RTOL)


def test_a_box_subdivided_4x4_on_every_face_becomes_its_8_corners():
    vertices, faces = voxel_block(BOX, ([0, 1], [0, 2], [0, 3]), k=4)
    assert (len(vertices), len(faces)) == (6 * 16 + 2, 6 * 32)       # V = F / 2 + 2
    result = flatten(vertices, faces)
    # 6 x 9 face-interior points (planar), 12 x 3 edge points (crease)
    assert (len(result.removed_planar), len(result.removed_crease), result.n_kept) == (54, 36, 0)
    assert (len(result.vertices), len(result.faces)) == (8, 12)
    assert volume(result.vertices, result.faces) == pytest.approx(6.0, rel=VOLUME_RTOL)
    Polyhedron.from_arrays(result.vertices, result.faces)


def test_a_5120_triangle_l_block_becomes_the_block_itself():
    # 3 x 2 cells minus one corner column, 3 high, each cell side split 8 x 8: 40 cell
    # sides x 128 triangles = 5,120 triangles; the L-shaped top and bottom are not convex
    vertices, faces = voxel_block(L_BLOCK, ([0, 1, 2, 3], [0, 1, 2], [0, 1, 2, 3]), k=8)
    assert len(faces) == 5120
    result = flatten(vertices, faces)
    assert result.n_kept == 0
    corners = {(x, y, z) for x, y, z in result.vertices.tolist()}
    assert corners == {(x, y, z) for (x, y) in [(0, 0), (3, 0), (3, 1), (2, 1), (2, 2), (0, 2)]
                       for z in (0, 3)}
    assert len(result.faces) == 20      # two hexagons of 4 triangles, 6 rectangles of 2
    assert volume(result.vertices, result.faces) == pytest.approx(15.0, rel=VOLUME_RTOL)
    Polyhedron.from_arrays(result.vertices, result.faces)
    # the planar regions are exactly the block's 8 faces, each with its own corners only
    regions = planar_regions(result.vertices, result.faces)
    assert len(regions) == 8
    areas = sorted(round(area, 9) for _, _, area, _ in regions)
    assert areas == sorted([5.0, 5.0, 6.0, 9.0, 3.0, 3.0, 3.0, 6.0])   # top, bottom, sides
    for _, _, area, members in regions:
        assert len(members) == (6 if area == 5.0 else 4)


def test_flattening_is_idempotent_and_deterministic():
    vertices, faces = voxel_block(NOTCHED, ([0, 1, 2, 3], [0, 1, 2], [0, 1]), k=3)
    first = flatten(vertices, faces)
    again = flatten(vertices, faces)
    assert np.array_equal(first.faces, again.faces)
    assert len(first.vertices) == 16
    twice = flatten(first.vertices, first.faces)
    assert twice.n_removed == 0 and np.array_equal(twice.faces, first.faces)


# ------------------------------------------------------- curved: unchanged
def test_a_sphere_and_a_prism_without_flat_vertices_are_unchanged():
    for mesh in (trimesh.creation.icosphere(subdivisions=3), trimesh.creation.uv_sphere(),
                 trimesh.creation.annulus(r_min=0.1, r_max=0.3, height=0.2, sections=48)):
        result = flatten(mesh.vertices, mesh.faces)
        assert result.n_removed == result.n_kept == 0
        assert np.array_equal(result.faces, mesh.faces)
        assert np.array_equal(result.vertices, mesh.vertices)


@pytest.mark.parametrize('sections', [32, 2000])
def test_a_cylinder_loses_only_its_two_cap_centres(sections):
    # 2,000 sections: the rim bends by ~1e-6 per vertex, less than the sliver height, so its
    # ears are all slivers: unavoidable, the cap is clipped down to float noise instead
    cylinder = trimesh.creation.cylinder(radius=0.2, height=1.0, sections=sections)
    result = flatten(cylinder.vertices, cylinder.faces)
    centres = np.flatnonzero(np.linalg.norm(cylinder.vertices[:, :2], axis=1) < 1e-12)
    assert sorted(result.removed_planar) == sorted(centres) and len(centres) == 2
    assert len(result.removed_crease) == 0
    assert volume(result.vertices, result.faces) == pytest.approx(cylinder.volume,
                                                                  rel=VOLUME_RTOL)
    Polyhedron.from_arrays(result.vertices, result.faces)


def test_a_noisy_scan_like_sphere_is_unchanged():
    rng = np.random.default_rng(8)
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    sphere.vertices *= 1 + 0.002 * rng.standard_normal((len(sphere.vertices), 1))
    prepared = prepare_object(sphere.vertices, sphere.faces)
    assert [s.name for s in prepared.report.steps] == ['units', 'validate']   # pass-through
    assert np.array_equal(prepared.bodies[0].vertices, sphere.vertices)
    assert np.array_equal(prepared.bodies[0].faces, sphere.faces)


# ------------------------------------------------------------------ unsafe
def thin_tetrahedron(h):
    """Triangle a, b, c at z = 0 and an apex v at height h above its centroid."""
    vertices = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1 / 3, 1 / 3, h]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]])
    return vertices, faces


def test_a_flat_tetrahedron_apex_is_kept_and_counted():
    # the apex is within the tolerance of the base plane, but removing it would make the
    # face a, b, c a second time (a duplicate face, the solid gone): kept, named
    vertices, faces = thin_tetrahedron(1e-6)
    assert 1e-6 < TOL.hole_plane * size(vertices)
    result = flatten(vertices, faces)
    assert result.n_removed == 0
    assert result.kept['duplicate_face'].tolist() == [3]
    prepared = prepare_object(vertices, faces)
    assert np.array_equal(prepared.bodies[0].faces, faces)      # passed through unchanged
    step = prepared.report.step('flatten')
    assert step.counts['kept_unsafe'] == 1
    assert step.messages == ('kept 1 flat vertices of body 0 whose removal would make a '
                             'duplicate face: input vertices 3',)


def dart(h, bottom_diagonal):
    """
    A flat pyramid over a dart a, b, c, d (reflex at c) with apex v at height h.

    The bottom is the dart cut along ``bottom_diagonal`` ('ac' or 'bd').
    """
    vertices = np.array([[0.0, 1.0, 0.0], [-1.0, -1.0, 0.0], [0.0, -0.3, 0.0],
                         [1.0, -1.0, 0.0], [0.0, 0.0, h]])
    a, b, c, d, v = range(5)
    top = [[v, a, b], [v, b, c], [v, c, d], [v, d, a]]
    bottom = {'ac': [[a, c, b], [a, d, c]], 'bd': [[b, a, d], [b, d, c]]}[bottom_diagonal]
    return vertices, np.array(top + bottom)


def test_a_flat_vertex_whose_only_diagonal_exists_is_kept_and_counted():
    # the dart's hole can only be cut along a-c (from the reflex vertex c), and the bottom
    # already has the edge a-c: removing v would make a duplicate edge
    vertices, faces = dart(1e-5, 'ac')
    Polyhedron.from_arrays(vertices, faces)
    result = flatten(vertices, faces)
    assert result.n_removed == 0
    assert result.kept['duplicate_edge'].tolist() == [4]


def test_the_ear_clipper_avoids_an_existing_diagonal():
    # a convex quad hole: of its two diagonals the mesh already has a-c, so b-d is used
    vertices = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0],
                         [0.5, 0.5, 1e-5]])
    a, b, c, d, v = range(5)
    faces = np.array([[v, a, b], [v, b, c], [v, c, d], [v, d, a], [a, c, b], [a, d, c]])
    # the bottom is bent a little (c lowered) so the result is a thin tetrahedron, not flat
    vertices[c, 2] = -1e-5
    result = flatten(vertices, faces)
    assert result.removed_planar.tolist() == [4]
    top = {tuple(sorted(f)) for f in result.faces.tolist()} - {(0, 1, 2), (0, 2, 3)}
    assert top == {(0, 1, 3), (1, 2, 3)}                          # cut along b-d
    Polyhedron.from_arrays(result.vertices, result.faces)


def test_ear_clipping_takes_the_best_ear_and_refuses_degenerate_polygons():
    # a flat kite listed from a short-diagonal end: the first ear in index order (vertex 0)
    # cuts along the long diagonal 1-3 into two slivers; the best ear cuts along 0-2
    kite = [(1, -0.05), (2, 0), (1, 0.05), (0, 0)]
    assert sorted(sorted(t) for t in ear_clip(kite)) == [[0, 1, 2], [0, 2, 3]]
    assert len(ear_clip([(np.cos(a), np.sin(a)) for a in np.linspace(0, 6, 12)])) == 10
    assert ear_clip([(0, 0), (1, 0), (2, 0)]) is None                 # collinear
    assert ear_clip([(0, 0), (0, 1), (1, 0)]) is None                 # clockwise
    # a point on an edge of a triangle (a collinear vertex) is never an ear tip
    tri = ear_clip([(0, 0), (1, 0), (2, 0), (1, 1)])
    assert sorted(sorted(t) for t in tri) == [[0, 1, 3], [1, 2, 3]]


# ------------------------------------------------------- surface movement
def test_removals_on_a_gently_curved_face_move_the_surface_at_most_the_tolerance():
    # the top of a unit box, split 24 x 24, bulges by 3 tolerances at its centre: each
    # vertex alone is flat within the tolerance (its neighbours are 1/24 apart), but the
    # cumulative bound stops the removals before the bulge is flattened by more than it
    vertices, faces = voxel_block(BOX, ([0, 1], [0, 1], [0, 1]), k=24)
    tolerance = TOL.hole_plane * size(vertices)
    top = np.isclose(vertices[:, 2], 1.0)
    x, y = vertices[top, 0] - 0.5, vertices[top, 1] - 0.5
    vertices[top, 2] += 3 * tolerance * np.maximum(0.0, 1 - 4 * (x * x + y * y))
    result = flatten(vertices, faces)
    assert result.n_removed > 0
    assert 0 < result.deviation <= tolerance
    moved = hausdorff((vertices, faces), (result.vertices, result.faces))
    assert moved <= result.deviation * (1 + 1e-9)
    Polyhedron.from_arrays(result.vertices, result.faces)


def test_noise_below_the_tolerance_is_flattened_within_it():
    # noise of 1 % of the tolerance on the face-interior points: every removal adds the
    # height range of its hole to the bound (conservative), which stays below the tolerance
    rng = np.random.default_rng(3)
    vertices, faces = voxel_block(BOX, ([0, 1], [0, 1], [0, 1]), k=6)
    tolerance = TOL.hole_plane * size(vertices)
    inner = (np.abs(vertices - 0.5) < 0.5 - 1e-9).sum(axis=1) == 2     # inside a face
    normal = np.where(np.abs(vertices - 0.5) >= 0.5 - 1e-9, 1.0, 0.0)
    vertices = vertices + (inner * rng.uniform(-0.01, 0.01, len(vertices)) * tolerance)[:, None] \
        * normal
    result = flatten(vertices, faces)
    assert len(result.vertices) == 8 and result.deviation > 0
    moved = hausdorff((vertices, faces), (result.vertices, result.faces))
    assert moved <= result.deviation * (1 + 1e-9) <= tolerance


# ------------------------------------------------------------- properties
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shape=st.sampled_from(sorted(CORNERS)), seed=st.integers(0, 2 ** 32 - 1),
       k=st.integers(1, 4), float32=st.booleans())
def test_random_blocks_in_random_poses_flatten_to_their_corners(shape, seed, k, float32):
    cells, corners = CORNERS[shape]
    rng = np.random.default_rng(seed)
    extent = np.array([max(c[a] for c in cells) + 2 for a in range(3)])
    # random breakpoints per axis: cells of random (positive) widths
    breaks = [np.concatenate([[0.0], np.cumsum(rng.uniform(0.2, 2.0, n - 1))]) for n in extent]
    vertices, faces = voxel_block(cells, breaks, k=k)
    exact = volume(vertices, faces)
    motion = Rotation.random(random_state=rng.integers(2 ** 32)).as_matrix()
    vertices = vertices @ motion.T + rng.uniform(-10, 10, 3)
    if float32:   # as an STL file stores them
        vertices = vertices.astype(np.float32).astype(np.float64)
    result = flatten(vertices, faces)
    assert len(result.vertices) == corners
    assert result.n_kept == 0
    # the volume moves by at most the surface area times the surface's move (the bound)
    area = trimesh.Trimesh(vertices, faces, process=False).area
    moved = abs(volume(result.vertices, result.faces) - volume(vertices, faces))
    assert moved <= area * result.deviation + 1e-12 * abs(exact)
    assert volume(vertices, faces) == pytest.approx(exact, rel=1e-5 if float32 else 1e-9)
    Polyhedron.from_arrays(result.vertices, result.faces)


def test_remove_flat_vertices_honours_a_zero_tolerance_on_exact_input():
    vertices, faces = voxel_block(BOX, ([0, 1], [0, 1], [0, 1]), k=2)
    assert len(remove_flat_vertices(vertices, faces, 0.0).vertices) == 8   # exact planes


def test_a_flattened_body_that_would_not_validate_is_left_as_it_was(monkeypatch):
    # a stand-in for an unforeseen failure: the flattened mesh loses a face (not closed)
    import dataclasses
    from cage_planner.core import object_pipeline
    real = object_pipeline.flatten

    def broken(vertices, faces, tol, size, max_rounds=10_000):
        result = real(vertices, faces, tol, size, max_rounds)
        return dataclasses.replace(result, faces=result.faces[:-1])

    monkeypatch.setattr(object_pipeline, 'flatten', broken)
    vertices, faces = fan_box()
    prepared = prepare_object(vertices, faces)
    assert np.array_equal(prepared.bodies[0].faces, faces)      # the valid input, unchanged
    step = prepared.report.step('flatten')
    assert step.counts['bodies_left_as_they_were'] == 1
    assert step.messages[-1].startswith('body 0: without its 6 flat vertices it would not be')


def test_a_subdivided_crossed_grooves_block_searches_like_the_block(tmp_path, capsys):
    # subdivided twice (576 triangles): flattened back to the block's 20 corners, the same
    # hand-derived cage (sigma_0 = 0.022 m, sigma_max = 0.030 m), and about the block's 14
    # search steps (308 unflattened); the faces' diagonals may differ from the block's own
    from cage_planner.app import cli
    from cage_planner.core import plan_cage
    from cage_planner.objects import bundled
    block = bundled.load('crossed_grooves')
    grasp = bundled.BUNDLED['crossed_grooves'].demo_grasp
    fine = block.subdivide().subdivide()
    body = prepare_object(np.array(fine.vertices), np.array(fine.faces)).bodies[0]
    assert (body.n_vertices, len(body.faces)) == (20, 36)
    result = plan_cage(body, *grasp)
    assert result.immobilizing.distance == pytest.approx(bundled.CROSSED_GROOVES.sigma_0,
                                                         abs=1e-12)
    assert result.maximal.sigma == pytest.approx(bundled.CROSSED_GROOVES.sigma_max, abs=1e-12)
    assert result.steps <= 16
    # the command line shows the step (feature numbers are the flattened mesh's)
    path = tmp_path / 'fine.obj'
    fine.export(path)
    assert cli.main(['solve', str(path), '--grasp', *[str(c) for p in grasp for c in p]]) == 0
    out = capsys.readouterr().out
    assert 'pipeline: flatten: removed 270 flat vertices (180 inside a planar face' in out


def test_a_float32_stl_export_of_a_rotated_subdivided_block_flattens_to_its_corners(tmp_path):
    # STL stores float32: the points of a face or an edge are coplanar or collinear only to
    # ~1e-6 of the size here (a 3 cm part 30 cm from the origin); the ear clipper treats
    # points that close to a line as collinear, so no sliver is made along the creases
    from cage_planner.core.object_pipeline import prepare_mesh_file
    cells = {(0, 0, 0), (1, 0, 0), (0, 1, 0)}
    vertices, faces = voxel_block(cells, ([0, 0.01, 0.03], [0, 0.02, 0.03], [0, 0.015]), 12)
    motion = Rotation.from_euler('xyz', [0.3, 0.5, 0.7]).as_matrix()
    vertices = vertices @ motion.T + [0.1, 0.2, 0.3]
    path = tmp_path / 'block.stl'
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    prepared = prepare_mesh_file(path)
    body = prepared.bodies[0]
    assert (body.n_vertices, len(body.faces)) == (12, 20)
    assert prepared.report.step('flatten').counts['kept_unsafe'] == 0
    assert body.trimesh.volume == pytest.approx(0.03 * 0.03 * 0.015 - 0.02 * 0.01 * 0.015,
                                                rel=1e-5)


def test_with_polygon_faces_a_subdivided_block_searches_exactly_like_the_block():
    # issue 8 item 4: flattened, then grouped into convex polygon faces, the twice-subdivided
    # crossed_grooves block (576 triangles) has the block's 20 vertices and 16 faces and its
    # search takes the block's own steps and nodes (unflattened: 217 steps)
    from cage_planner.core import plan_cage
    from cage_planner.objects import bundled
    block = bundled.load('crossed_grooves')
    grasp = bundled.BUNDLED['crossed_grooves'].demo_grasp
    fine = block.subdivide().subdivide()
    body = prepare_object(np.array(fine.vertices), np.array(fine.faces)).bodies[0]
    own = Polyhedron.from_trimesh(block)
    assert (body.n_vertices, body.n_faces) == (own.n_vertices, own.n_faces) == (20, 16)
    result, expected = plan_cage(body, *grasp), plan_cage(own, *grasp)
    assert (result.steps, result.nodes_evaluated) == (expected.steps, expected.nodes_evaluated)
    assert result.maximal.sigma == pytest.approx(expected.maximal.sigma, abs=1e-15)
