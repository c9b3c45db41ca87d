"""
Requests at the core's boundary (issue 9): far points, and ties at vertices and edges.

``locate_on_surface`` refuses a point farther than the limit from the
object's bounding box before any closest-point arithmetic (which gives NaN
far away), treats a non-finite distance as off the surface, and breaks the
tie among the faces at a vertex or an edge by the lowest face index; the
squeeze breaks ties among equal lowest openings by the lowest node key. So
the same grasp gives the same answer in every frame.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
import trimesh

from cage_planner.core import GraspRequestError, plan_cage, Polyhedron
from cage_planner.core.squeeze import locate_on_surface
from cage_planner.objects import bundled

# distances of the report (NaN from 1e15 on) and up to the float64 limit
FAR = (1e3, 1e15, 1e16, 1e100, 1e300)
# object sizes: unit, and tiny enough that a far point overflows the working frame
SIZES = (1.0, 1e-300)
# random rigid motions per bundled mesh: half near the origin (user frame kept),
# half 1e4 m away (working frame centred)
MOTIONS = 6
NEAR_SHIFT, FAR_SHIFT = 0.2, 1e4
# openings agree to this many ulps of the shift per unit length
ULPS = 64
SEED = 11


def _box(size):
    return Polyhedron.from_trimesh(trimesh.creation.box((size, size / 2, size / 4)))


@pytest.mark.parametrize('size', SIZES)
@pytest.mark.parametrize('far', FAR)
def test_far_points_are_off_the_surface(size, far):
    poly = _box(size)
    corner = poly.vertices[0]
    for direction in np.eye(3):
        with pytest.raises(GraspRequestError, match='off the surface'):
            locate_on_surface(poly, corner + far * size * direction)
        with pytest.raises(GraspRequestError, match='off the surface'):
            plan_cage(poly, corner + far * size * direction, poly.vertices[1])


@pytest.mark.parametrize('bad', ([np.nan, 0, 0], [np.inf, 0, 0], [1 + 2j, 0, 0],
                                 [True, False, True], 'abc', [0, 0]))
def test_malformed_points(bad):
    with pytest.raises(GraspRequestError):
        locate_on_surface(_box(1.0), bad)


def test_far_point_far_from_origin():
    # the object 1e8 away, the point 1e15 beyond it: no precision is lost
    poly = Polyhedron.from_arrays(_box(1.0).vertices + 1e8, _box(1.0).faces)
    with pytest.raises(GraspRequestError, match='off the surface'):
        locate_on_surface(poly, poly.vertices[0] + 1e15)
    located = locate_on_surface(poly, poly.vertices[0])
    assert np.array_equal(located.point, poly.vertices[0])


def test_vertex_and_edge_pick_the_lowest_incident_face():
    poly = Polyhedron.from_trimesh(bundled.load('pocket_block'))
    for v in range(poly.n_vertices):
        assert locate_on_surface(poly, poly.vertices[v]).face == poly.incident_faces(v).min()
    for e, (a, b) in enumerate(poly.edges):
        mid = 0.5 * (poly.vertices[a] + poly.vertices[b])
        assert locate_on_surface(poly, mid).face == poly.edge_faces[e].min()


def _grasps(poly, name):
    """The demo grasp, a vertex-vertex grasp and an edge-midpoint grasp."""
    v, e = poly.vertices, poly.edges
    far = int(np.argmax(np.linalg.norm(v - v[0], axis=1)))
    yield tuple(np.asarray(p) for p in bundled.BUNDLED[name].demo_grasp)
    yield v[0], v[far]
    yield v[e[0]].mean(axis=0), v[e[len(e) // 2]].mean(axis=0)


def _summary(poly, result):
    faces = tuple(locate_on_surface(poly, p).face for p in (result.requested['p1'],
                                                              result.requested['p2']))
    if not result.caged:
        return False, faces, None, None, None
    return (True, faces, result.immobilizing.features, result.immobilizing.distance,
            result.maximal.sigma)


@pytest.mark.parametrize('name', bundled.names())
def test_same_grasp_in_every_frame(name):
    rng = np.random.default_rng(SEED)
    mesh = bundled.load(name)
    base_poly = Polyhedron.from_trimesh(mesh)
    for p1, p2 in _grasps(base_poly, name):
        base = _summary(base_poly, plan_cage(base_poly, p1, p2))
        for k in range(MOTIONS):
            rotation = Rotation.random(random_state=rng).as_matrix()
            shift = rng.normal(size=3) * (NEAR_SHIFT if k % 2 else FAR_SHIFT)
            poly = Polyhedron.from_arrays(mesh.vertices @ rotation.T + shift, mesh.faces)
            result = plan_cage(poly, rotation @ p1 + shift, rotation @ p2 + shift)
            got = _summary(poly, result)
            assert got[:3] == base[:3], (name, k)
            if base[0]:
                atol = ULPS * np.spacing(np.abs(shift).max())
                assert got[3:] == pytest.approx(base[3:], abs=atol)
