"""Bundled meshes and benchmark families: clean, deterministic, as documented.

Checks every bundled mesh and every benchmark family member at three small
sizes for mesh hygiene (closed, consistently wound outward, no degenerate,
duplicate or unreferenced elements), determinism and demo-grasp placement;
and checks the hand-derived facts the notes state: the crossed-grooves
sigma_0 from the skew valley lines, the generic convex polyhedron's lack of
parallel faces/edges, and -- by sampling the surface around each finger --
that the documented grasps are local minima of the finger distance.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import trimesh

from cage_planner.objects import bundled as bm
from cage_planner.objects import families as mf

NAMES = ["crossed_grooves", "convex_generic", "pocket_block", "ring", "dimpled_dumbbell"]
FAMILY_SIZES = [100, 300, 1000]
ON_SURFACE = 1e-9        # m: demo grasps must lie this close to the surface
ROUNDING = 1e-12         # m: slack for float rounding in distance comparisons
SAMPLES = 1500           # random surface samples per kind, around each finger


def _family_cases():
    return [(family, n) for family in mf.FAMILIES for n in FAMILY_SIZES]


@pytest.fixture(scope="module", params=NAMES + [f"{f}:{n}" for f, n in _family_cases()])
def case(request):
    """(name, mesh, grasp) for a bundled name or a ``family:size`` member."""
    key = request.param
    if ":" in key:
        family, n = key.split(":")
        return (key, *mf.FAMILIES[family](int(n)))
    return key, bm.load(key), bm.BUNDLED[key].demo_grasp


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------

def surface_distance(mesh: trimesh.Trimesh, point) -> float:
    """Exact distance (m) from ``point`` (3,) to the surface, by brute force
    over all triangles (trimesh.proximity needs rtree, not installed)."""
    points = np.tile(np.asarray(point, float), (len(mesh.faces), 1))
    closest = trimesh.triangles.closest_point(mesh.triangles, points)
    return float(np.min(np.linalg.norm(closest - points, axis=1)))


def random_points_on_faces(mesh: trimesh.Trimesh, faces, per_face: int,
                           rng: np.random.Generator) -> np.ndarray:
    """Uniform random points on the given faces, shape (len(faces) * per_face, 3)."""
    u, v = rng.random((2, len(faces), per_face))
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    tri = mesh.triangles[np.asarray(faces)]
    a, b, c = tri[:, None, 0], tri[:, None, 1], tri[:, None, 2]
    return (a + u[..., None] * (b - a) + v[..., None] * (c - a)).reshape(-1, 3)


def faces_touching(mesh: trimesh.Trimesh, point, tol: float = 1e-12) -> np.ndarray:
    """Indices of the faces containing ``point`` (on their closure)."""
    points = np.tile(np.asarray(point, float), (len(mesh.faces), 1))
    closest = trimesh.triangles.closest_point(mesh.triangles, points)
    return np.flatnonzero(np.linalg.norm(closest - points, axis=1) <= tol)


def nearby_surface_samples(mesh: trimesh.Trimesh, point, radius: float,
                           rng: np.random.Generator) -> np.ndarray:
    """Surface points near ``point``: every vertex within ``radius``, random
    points on every face touching ``point``, and random points within
    ``radius`` on the faces with a vertex within ``radius``."""
    point = np.asarray(point, float)
    close_vertices = np.flatnonzero(np.linalg.norm(mesh.vertices - point, axis=1) <= radius)
    touching = faces_touching(mesh, point)
    near_faces = np.flatnonzero(np.isin(mesh.faces, close_vertices).any(axis=1))
    per_face = max(5, SAMPLES // max(1, len(near_faces)))
    near = random_points_on_faces(mesh, near_faces, per_face, rng)
    near = near[np.linalg.norm(near - point, axis=1) <= radius]
    on_touching = random_points_on_faces(mesh, touching, max(20, SAMPLES // len(touching)), rng)
    return np.concatenate([mesh.vertices[close_vertices], on_touching, near])


def assert_local_minimum(mesh: trimesh.Trimesh, p1, p2, sigma_0: float, radius: float,
                         seed: int = 0) -> None:
    """The grasp (p1, p2) is a local minimum of d = |p1 - p2| on the surface:
    moving either finger alone, or both at once, to sampled surface points
    near them never brings them closer than sigma_0."""
    rng = np.random.default_rng(seed)
    p1, p2 = np.asarray(p1, float), np.asarray(p2, float)
    assert np.linalg.norm(p1 - p2) == pytest.approx(sigma_0, abs=ROUNDING)
    near1 = nearby_surface_samples(mesh, p1, radius, rng)
    near2 = nearby_surface_samples(mesh, p2, radius, rng)
    assert len(near1) > 100 and len(near2) > 100
    assert np.linalg.norm(near1 - p2, axis=1).min() >= sigma_0 - ROUNDING
    assert np.linalg.norm(near2 - p1, axis=1).min() >= sigma_0 - ROUNDING
    joint = np.linalg.norm(near1[:, None, :] - near2[None, :, :], axis=2)
    assert joint.min() >= sigma_0 - ROUNDING


def max_parallel_cos(directions: np.ndarray) -> float:
    """Largest |cos| between two distinct unit rows of ``directions`` (n, 3)."""
    g = np.abs(directions @ directions.T)
    np.fill_diagonal(g, 0.0)
    return float(g.max())


def edge_directions(mesh: trimesh.Trimesh) -> np.ndarray:
    e = mesh.edges_unique
    d = mesh.vertices[e[:, 1]] - mesh.vertices[e[:, 0]]
    return d / np.linalg.norm(d, axis=1, keepdims=True)


# ---------------------------------------------------------------------------
# registry
# ---------------------------------------------------------------------------

def test_registry_names_and_default():
    assert bm.names() == NAMES
    assert set(bm.BUNDLED) == set(NAMES)
    assert bm.default_name() == "dimpled_dumbbell"
    for name, entry in bm.BUNDLED.items():
        assert entry.name == name and entry.description and entry.notes


def test_unknown_name_raises_value_error():
    with pytest.raises(ValueError, match="unknown bundled mesh 'teapot'; known: crossed_grooves"):
        bm.load("teapot")


def test_load_is_cached_but_returns_copies():
    a = bm.load("pocket_block")
    a.vertices[0] += 1.0
    b = bm.load("pocket_block")
    assert b is not a
    assert np.array_equal(b.vertices, bm.BUNDLED["pocket_block"].build().vertices)


# Each bundled mesh as built before the numpy-only arrays path existed (main at bf7f83e,
# trimesh.Trimesh(process=False) of the generators' arrays): the digest of its faces
# (dtype, shape, bytes), its vertex count, vertex moments (sums, sums of squares, and
# a sum weighted by k % 7 - 3 of vertex k, per axis, metres) and demo grasp. The
# vertices are pinned to 1e-12 relative, not bit for bit: numpy's sin and cos differ
# in the last bit between CPUs (x86-64-v4 with AVX-512 and -v3 without give meshes
# 1 ulp apart; the pins were taken on a -v4 machine, this tolerance on a -v3 one).
# Within one machine the numpy and trimesh builds are compared bit for bit below.
PINNED = {
    "crossed_grooves": (
        "4cdd9ef7102ee199a3ccd3a5f2c6a4ca", 20,
        [-3.469446951953614e-18, 0.0, -0.004000000000000024, 0.013175999999999998,
         0.013499999999999998, 0.006888000000000002, -0.07799999999999999, 0.03, -0.25],
        ((0.005, 0.0, 0.01),
         (0.0, -0.005, -0.012))),
    "convex_generic": (
        "698450713d71e0f99687960a8aab76c3", 14,
        [-0.03163990636255748, -0.1495758585473832, 0.02391956378361261,
         0.01494807588923081, 0.01222969386030963, 0.004665292088245728,
         0.08982559581797564, 0.4079667354686277, 0.04513759852350223],
        ((-0.0422449053332514, 0.012939451240832288, 0.006263774400581649),
         (0.04105183869423338, -0.0005695489024996161, -0.0015865807178078678))),
    "pocket_block": (
        "10d8b79eb95bcb1f9e8bc2d63255e2b8", 18,
        [0.0, 0.0, -0.0040000000000000105, 0.008676000000000001, 0.008676000000000001,
         0.006696000000000002, -0.16800000000000004, 0.005999999999999978, -0.072],
        ((-8.049116928532384e-20, 0.0023999999999999994, 0.012),
         (0.002999999999999999, -1.387778780781447e-20, -0.015200000000000002))),
    "ring": (
        "cd54f241d242a0d7c05131705503ee07", 72,
        [0.003113963577422399, 0.002009392070690348, -0.0008031773371876341,
         0.09275554258804719, 0.09560570718555635, 0.008098062035158808,
         -0.17237980932400757, 0.06777010925711041, 0.13269522904469871],
        ((0.056755908292634806, 0.021964882920502714, -0.0025168301636066693),
         (0.03337870383302344, 0.012957362520157754, 0.0028379184984861547))),
    "dimpled_dumbbell": (
        "2620470a799051d5f7b980ede1438ade", 338,
        [0.0012024570147910595, 0.009573651203432326, -1.5011072817040565,
         0.10866253152639671, 0.09854460441369309, 0.7129494400673765,
         -0.0315173206167595, -0.008981450151163112, 0.23653066735655778],
        ((0.016396324043806365, -1.8992138906996993e-05, -0.0016778874408451907),
         (-0.016379291314420445, -9.533786226601715e-06, 0.0016442108667487246))),
    "grooved_pieces": (
        "d94c2585c312303fec851d3a136f6f4d", 40,
        [-2.42861286636753e-17, -2.7755575615628914e-17, -0.007999999999999986,
         0.02577600000000001, 0.026100000000000012, 0.007776000000000002,
         0.30600000000000005, -0.32999999999999996, -0.44900000000000007],
        ((0.005, 0.0, 0.01),
         (0.0, -0.005, -0.012))),
}
#: Tolerances of the pinned vertex moments and grasps (metres, metres squared).
PIN_RTOL, PIN_ATOL = 1e-12, 1e-15


def _digest(vertices, faces):
    digest = hashlib.blake2b(digest_size=16)
    for array in (np.asarray(vertices), np.asarray(faces)):
        digest.update(str(array.dtype).encode() + str(array.shape).encode())
        digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


def _face_digest(faces):
    digest = hashlib.blake2b(digest_size=16)
    digest.update(str(faces.dtype).encode() + str(faces.shape).encode())
    digest.update(np.ascontiguousarray(faces).tobytes())
    return digest.hexdigest()


def _moments(vertices):
    weights = (np.arange(len(vertices)) % 7 - 3).astype(float)
    return np.concatenate([vertices.sum(axis=0), (vertices * vertices).sum(axis=0),
                           weights @ vertices])


@pytest.mark.parametrize("name", sorted(PINNED))
def test_arrays_are_bit_identical_to_the_trimesh_build_and_pinned(name):
    face_digest, count, moments, grasp = PINNED[name]
    vertices, faces = bm.arrays(name)
    mesh = bm.load(name)
    assert vertices.dtype == np.float64 and faces.dtype == np.int64
    assert vertices.flags.c_contiguous and faces.flags.c_contiguous
    assert np.array_equal(vertices.view(np.int64), np.asarray(mesh.vertices).view(np.int64))
    assert np.array_equal(faces, mesh.faces)
    assert _face_digest(faces) == face_digest and len(vertices) == count
    assert np.allclose(_moments(vertices), moments, rtol=PIN_RTOL, atol=PIN_ATOL)
    assert np.allclose(bm.entry(name).demo_grasp, grasp, rtol=PIN_RTOL, atol=PIN_ATOL)
    # the numpy-only builders give the generators' arrays, the trimesh build validates them
    entry = bm.entry(name)
    if entry.build_arrays is not None:
        fresh = entry.build_arrays()
        assert _digest(*fresh) == _digest(vertices, faces)


def test_arrays_returns_copies():
    a = bm.arrays("ring")
    a.vertices[0] += 1.0
    assert not np.array_equal(bm.arrays("ring").vertices, a.vertices)
    with pytest.raises(ValueError, match="unknown bundled mesh"):
        bm.arrays("teapot")


def test_numpy_only_objects_need_no_trimesh():
    # in a fresh process: the registry, the arrays and the demo grasps of every object
    # with a numpy builder, without importing trimesh or scipy
    code = textwrap.dedent("""
        import sys
        from cage_planner.objects import bundled
        names = [n for n in bundled.names() if bundled.entry(n).build_arrays is not None]
        for name in names:
            bundled.arrays(name), bundled.entry(name).demo_grasp
        print(sorted(names), sorted(m for m in ('trimesh', 'scipy') if m in sys.modules))
        """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=Path(__file__).resolve().parents[1]).stdout
    assert out.split("\n")[0] == ("['crossed_grooves', 'dimpled_dumbbell', 'pocket_block', "
                                   "'ring'] []")


@pytest.mark.parametrize("name", NAMES)
def test_build_is_deterministic(name):
    a, b = bm.BUNDLED[name].build(), bm.BUNDLED[name].build()
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)


@pytest.mark.parametrize("family, n", _family_cases())
def test_family_is_deterministic(family, n):
    (a, ga), (b, gb) = mf.FAMILIES[family](n), mf.FAMILIES[family](n)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    assert ga == gb


# ---------------------------------------------------------------------------
# hygiene, for every bundled mesh and family member
# ---------------------------------------------------------------------------

def euler_characteristic(mesh: trimesh.Trimesh) -> int:
    """V - E + F: 2 for a sphere-like closed surface, 0 for a torus."""
    return len(mesh.vertices) - len(mesh.edges_unique) + len(mesh.faces)


def link_is_one_cycle(mesh: trimesh.Trimesh, vertex: int) -> bool:
    """No pinched vertex: the edges opposite ``vertex`` in its faces form a
    single closed cycle (one fan of faces around it)."""
    incident = mesh.vertex_faces[vertex]
    faces = mesh.faces[incident[incident >= 0]]
    successor = {}
    for face in faces.tolist():
        k = face.index(vertex)
        successor[face[(k + 1) % 3]] = face[(k + 2) % 3]
    if len(successor) != len(faces):
        return False
    start = next(iter(successor))
    current, steps = successor[start], 1
    while current != start and current in successor and steps <= len(faces):
        current, steps = successor[current], steps + 1
    return current == start and steps == len(faces)


def test_closed_outward_manifold(case):
    name, mesh, _ = case
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.volume > 0.0
    # Each edge in exactly two faces, in opposite directions (2-manifold,
    # oriented): every directed edge appears exactly once.
    directed = np.concatenate([mesh.faces[:, [0, 1]], mesh.faces[:, [1, 2]],
                               mesh.faces[:, [2, 0]]])
    assert len(np.unique(directed, axis=0)) == len(directed) == 2 * len(mesh.edges_unique)
    assert all(link_is_one_cycle(mesh, v) for v in range(len(mesh.vertices)))
    assert euler_characteristic(mesh) == (0 if name == "ring" else 2)


def test_no_degenerate_duplicate_or_unreferenced(case):
    _, mesh, _ = case
    bbox_area = float(np.sum(mesh.extents ** 2))
    assert mesh.area_faces.min() >= 1e-12 * bbox_area
    assert len(np.unique(np.sort(mesh.faces, axis=1), axis=0)) == len(mesh.faces)
    assert len(np.unique(mesh.vertices, axis=0)) == len(mesh.vertices)
    assert np.array_equal(np.unique(mesh.faces), np.arange(len(mesh.vertices)))


def test_robot_graspable_size(case):
    _, mesh, _ = case
    assert 0.05 <= mesh.extents.max() <= 0.20


def test_grasp_points_on_surface(case):
    _, mesh, (p1, p2) = case
    assert len(p1) == len(p2) == 3
    assert all(isinstance(c, float) for c in (*p1, *p2))
    assert surface_distance(mesh, p1) < ON_SURFACE
    assert surface_distance(mesh, p2) < ON_SURFACE
    assert np.linalg.norm(np.subtract(p1, p2)) > 0.01


def test_bundled_sizes():
    sizes = {n: (len(bm.load(n).vertices), len(bm.load(n).faces)) for n in NAMES}
    assert sizes == {"crossed_grooves": (20, 36), "convex_generic": (14, 24),
                     "pocket_block": (18, 32), "ring": (72, 144),
                     "dimpled_dumbbell": (338, 672)}


@pytest.mark.parametrize("family", list(mf.FAMILIES))
@pytest.mark.parametrize("n", [100, 1000, 10_000, 100_000])
def test_family_face_count_close_to_target(family, n):
    n_theta, n_rings = mf.grid_for_faces(
        mf.LOCAL_CAGE.profile if family == "local_cage" else mf.WORST_CASE_PROFILE, n)
    assert abs(2 * n_theta * n_rings - n) <= 0.05 * n


def test_family_rejects_too_few_faces():
    with pytest.raises(ValueError):
        mf.local_cage(50)


# ---------------------------------------------------------------------------
# crossed_grooves: the edge-edge grasp
# ---------------------------------------------------------------------------

def skew_line_distance(a0, a1, b0, b1) -> tuple[float, np.ndarray, np.ndarray]:
    """Distance between the lines a0 a1 and b0 b1 (non-parallel) and their
    closest points: minimise |a0 + s u - b0 - t v|^2, a 2x2 linear system."""
    a0, a1, b0, b1 = (np.asarray(p, float) for p in (a0, a1, b0, b1))
    u, v, w = a1 - a0, b1 - b0, a0 - b0
    matrix = np.array([[u @ u, -(u @ v)], [u @ v, -(v @ v)]])
    s, t = np.linalg.solve(matrix, [-(u @ w), -(v @ w)])
    pa, pb = a0 + s * u, b0 + t * v
    return float(np.linalg.norm(pa - pb)), pa, pb


def test_crossed_grooves_valleys_are_single_edges_with_documented_sigma_0():
    mesh = bm.load("crossed_grooves")
    geometry = bm.CROSSED_GROOVES
    top, bottom = geometry.valley_edges()
    index = {tuple(v): i for i, v in enumerate(mesh.vertices)}
    edges = {tuple(sorted(e)) for e in mesh.edges_unique.tolist()}
    for ends in (top, bottom):
        i, j = index[tuple(ends[0])], index[tuple(ends[1])]
        assert tuple(sorted((i, j))) in edges
        # No vertex lies on the valley line other than its two ends.
        direction = (ends[1] - ends[0]) / np.linalg.norm(ends[1] - ends[0])
        offsets = mesh.vertices - ends[0]
        off_line = np.linalg.norm(offsets - np.outer(offsets @ direction, direction), axis=1)
        assert np.count_nonzero(off_line < 1e-12) == 2
    sigma, pa, pb = skew_line_distance(top[0], top[1], bottom[0], bottom[1])
    assert sigma == pytest.approx(0.022, abs=1e-15)
    assert sigma == pytest.approx(geometry.sigma_0, abs=1e-15)
    assert f"{geometry.sigma_0:.3f}" in bm.BUNDLED["crossed_grooves"].notes
    # The closest points are interior to both edges (an EE node) and are
    # not vertices; no vertex sits straight above or below them.
    assert np.allclose(pa, [0, 0, 0.010]) and np.allclose(pb, [0, 0, -0.012])
    assert np.linalg.norm(mesh.vertices[:, :2], axis=1).min() > 0.02
    # The demo grasp lies on the valleys, 5 mm from the closest points.
    p1, p2 = bm.BUNDLED["crossed_grooves"].demo_grasp
    assert np.linalg.norm(np.subtract(p1, pa)) == pytest.approx(0.005)
    assert np.linalg.norm(np.subtract(p2, pb)) == pytest.approx(0.005)


def test_crossed_grooves_ee_node_is_a_local_minimum():
    mesh = bm.load("crossed_grooves")
    assert_local_minimum(mesh, (0.0, 0.0, 0.010), (0.0, 0.0, -0.012),
                         bm.CROSSED_GROOVES.sigma_0, radius=0.01)


# ---------------------------------------------------------------------------
# convex_generic: nothing parallel
# ---------------------------------------------------------------------------

def test_convex_generic_is_convex_and_has_nothing_parallel():
    mesh = bm.load("convex_generic")
    assert mesh.is_convex
    assert len(mesh.vertices) == 14
    assert max_parallel_cos(mesh.face_normals) < 0.999
    assert max_parallel_cos(edge_directions(mesh)) < 0.999
    p1, p2 = bm.BUNDLED["convex_generic"].demo_grasp
    faces = [faces_touching(mesh, p) for p in (p1, p2)]
    assert all(len(f) == 1 for f in faces)              # face interiors
    n1, n2 = mesh.face_normals[faces[0][0]], mesh.face_normals[faces[1][0]]
    assert n1 @ n2 < -0.9                                # opposite faces


# ---------------------------------------------------------------------------
# ring and dumbbell: no exactly parallel elements
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["ring", "dimpled_dumbbell"])
def test_no_exactly_parallel_faces_or_edges(name):
    mesh = bm.load(name)
    assert max_parallel_cos(mesh.face_normals) < 1.0 - 1e-8
    assert max_parallel_cos(edge_directions(mesh)) < 1.0 - 1e-8


def test_ring_is_genus_one_and_demo_grasp_is_across_the_tube():
    mesh = bm.load("ring")
    assert euler_characteristic(mesh) == 0
    p1, p2 = (np.asarray(p) for p in bm.BUNDLED["ring"].demo_grasp)
    r1, r2 = np.hypot(*p1[:2]), np.hypot(*p2[:2])
    assert r1 > 0.05 > r2                                # outer and inner side
    assert np.linalg.norm(p1 - p2) < 2 * 0.015           # across the tube


# ---------------------------------------------------------------------------
# pocket_block, dimpled_dumbbell, families: immobilizing grasps
# ---------------------------------------------------------------------------

def test_pocket_block_apexes_are_a_local_minimum():
    mesh = bm.load("pocket_block")
    geometry = bm.POCKET_BLOCK
    assert geometry.sigma_0 == pytest.approx(0.024, abs=1e-15)
    assert f"{geometry.sigma_0:.3f}" in bm.BUNDLED["pocket_block"].notes
    assert_local_minimum(mesh, geometry.top_apex, geometry.bottom_apex, geometry.sigma_0,
                         radius=0.02)


def test_pocket_block_demo_grasp_is_on_the_pit_walls():
    mesh = bm.load("pocket_block")
    for point, apex in zip(bm.BUNDLED["pocket_block"].demo_grasp,
                           (bm.POCKET_BLOCK.top_apex, bm.POCKET_BLOCK.bottom_apex)):
        touching = faces_touching(mesh, point)
        assert len(touching) == 1                        # a wall's interior
        assert np.any(np.all(mesh.vertices[mesh.faces[touching[0]]] == apex, axis=1))


def dimple_bottoms(mesh: trimesh.Trimesh) -> np.ndarray:
    body = bm.DIMPLED_DUMBBELL
    ids = [int(np.flatnonzero(np.all(mesh.vertices == b, axis=1))[0]) for b in body.bottoms()]
    return np.array(ids)


def test_dumbbell_bottoms_are_vertices_with_stars_in_their_balls():
    mesh = bm.load("dimpled_dumbbell")
    body = bm.DIMPLED_DUMBBELL
    bottoms = dimple_bottoms(mesh)
    assert np.array_equal(mesh.vertices[bottoms], [[0.016, 0, 0], [-0.016, 0, 0]])
    assert body.sigma_0 == pytest.approx(0.032, abs=1e-15)
    assert f"{body.sigma_0:.3f}" in bm.BUNDLED["dimpled_dumbbell"].notes
    for bottom, centre, radius in zip(bottoms, body.ball_centres(), body.ball_radii()):
        star = mesh.faces[np.any(mesh.faces == bottom, axis=1)]
        assert np.all(np.linalg.norm(mesh.vertices[star] - centre, axis=2) <= radius + 1e-12)


def test_dumbbell_bottoms_are_a_local_minimum():
    mesh = bm.load("dimpled_dumbbell")
    p1, p2 = mesh.vertices[dimple_bottoms(mesh)]
    assert_local_minimum(mesh, p1, p2, bm.DIMPLED_DUMBBELL.sigma_0, radius=0.004)


def test_dumbbell_demo_grasp_is_next_to_the_bottoms():
    mesh = bm.load("dimpled_dumbbell")
    for point, bottom in zip(bm.BUNDLED["dimpled_dumbbell"].demo_grasp,
                             mesh.vertices[dimple_bottoms(mesh)]):
        assert 0.0 < np.linalg.norm(np.subtract(point, bottom)) < 0.003


def test_dumbbell_is_caged_proved_lower_bound():
    """The documented lower bound of sigma_max (finger leaving its polyhedral
    dimple while the other is in its ball) is above sigma_0: a cage."""
    mesh = bm.load("dimpled_dumbbell")
    body = bm.DIMPLED_DUMBBELL
    centres, radii = body.ball_centres(), body.ball_radii()
    bounds = []
    for i in (0, 1):
        inside = np.linalg.norm(mesh.vertices - centres[i], axis=1) <= radii[i] + 1e-12
        disk = mesh.faces[np.all(inside[mesh.faces], axis=1)]
        edges = np.sort(np.concatenate([disk[:, [0, 1]], disk[:, [1, 2]], disk[:, [2, 0]]]),
                        axis=1)
        unique, count = np.unique(edges, axis=0, return_counts=True)
        boundary = unique[count == 1]
        a, b = mesh.vertices[boundary[:, 0]], mesh.vertices[boundary[:, 1]]
        other = centres[1 - i]
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", other - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
        closest = a + t[:, None] * (b - a)
        bounds.append(np.linalg.norm(closest - other, axis=1).min() - radii[1 - i])
    bound = min(bounds)
    assert bound > body.sigma_0 + 1e-4
    assert f"{bound:.5f}" in bm.BUNDLED["dimpled_dumbbell"].notes


@pytest.mark.parametrize("family, n", _family_cases())
def test_family_grasp_is_a_local_minimum(family, n):
    mesh, (p1, p2) = mf.FAMILIES[family](n)
    sigma_0 = mf.LOCAL_CAGE.sigma_0 if family == "local_cage" else mf.WORST_CASE_SIGMA_0
    assert_local_minimum(mesh, p1, p2, sigma_0, radius=0.004, seed=n)


def test_too_coarse_dimpled_grid_is_refused():
    with pytest.raises(ValueError):
        bm.build_dimpled_revolution(bm.DIMPLED_DUMBBELL, 4, 14)
    with pytest.raises(ValueError):
        bm.build_dimpled_revolution(bm.DIMPLED_DUMBBELL, 24, 2)


@pytest.mark.parametrize("name", ["convex_generic", "ring"])
def test_local_minimum_check_detects_non_minima(name):
    """The sampling check is not vacuous: the demo grasps of the objects
    with no squeezing cage (their notes) are not local minima."""
    mesh = bm.load(name)
    p1, p2 = bm.BUNDLED[name].demo_grasp
    with pytest.raises(AssertionError):
        assert_local_minimum(mesh, p1, p2, float(np.linalg.norm(np.subtract(p1, p2))), radius=0.01)


# ---------------------------------------------------------------------------
# multi-piece objects (planned on after the object pipeline's union)
# ---------------------------------------------------------------------------

def test_multi_piece_registry():
    assert bm.piece_names() == ["grooved_pieces"]
    assert not set(bm.piece_names()) & set(bm.names())
    assert bm.entry("grooved_pieces") is bm.BUNDLED_PIECES["grooved_pieces"]
    with pytest.raises(ValueError, match="known: crossed_grooves.*grooved_pieces"):
        bm.entry("teapot")


def test_grooved_pieces_are_convex_pieces_whose_union_cages_like_the_block():
    from cage_planner.core import find_immobilizing_grasps, plan_cage, prepare_object
    soup = bm.load("grooved_pieces")
    pieces = soup.split(only_watertight=False)
    assert len(pieces) == 4 and all(p.is_convex and p.is_watertight for p in pieces)
    prepared = prepare_object(np.array(soup.vertices), np.array(soup.faces))
    assert len(prepared.bodies) == 1
    body = prepared.bodies[0]
    # the union is the crossed_grooves solid: the same volume (hand formula in its notes)
    block = bm.load("crossed_grooves")
    assert body.trimesh.volume == pytest.approx(block.volume, rel=1e-9)
    p1, p2 = map(np.array, bm.entry("grooved_pieces").demo_grasp)
    assert surface_distance(body.trimesh, p1) < ON_SURFACE
    assert surface_distance(body.trimesh, p2) < ON_SURFACE
    result = plan_cage(body, p1, p2)
    # CROSSED_GROOVES' hand derivation: sigma_0 = 2c - h1 - h2, sigma_max = sigma_0 + min(h1, h2)
    assert result.caged
    assert result.immobilizing.distance == pytest.approx(bm.CROSSED_GROOVES.sigma_0, abs=1e-12)
    assert result.maximal.sigma == pytest.approx(bm.CROSSED_GROOVES.sigma_max, abs=1e-12)
    # each piece alone is convex and never cages (DESIGN.md 6b): it has no immobilizing grasp
    for piece in pieces:
        poly = prepare_object(np.array(piece.vertices), np.array(piece.faces)).bodies[0]
        assert find_immobilizing_grasps(poly) == []
