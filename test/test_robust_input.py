"""
Input normalisation at the core's boundary (issue 9): dtypes, shapes, magnitudes, frames.

``Polyhedron.from_arrays`` refuses what is not a real mesh with a
:class:`MeshValidationError`, validates on a unit copy (polyhedron module
doc), and ``plan_cage`` plans in the working frame, so answers agree for
any rigid motion and any scale a float64 holds.
"""

from fractions import Fraction

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
import trimesh

from cage_planner.core import CagePlannerError, MeshValidationError, plan_cage, Polyhedron
from cage_planner.core.polyhedron import WORKING_BAND
from cage_planner.objects import bundled

# box edge lengths (arbitrary, not a cube so no symmetry ties)
BOX_EXTENTS = (2.0, 1.0, 0.5)
# scales a float64 holds with room for the closed forms' size**4 in the
# working frame (the range, and the overflow / underflow points it reported)
EXTREME_SCALES = (1e-100, 1e-77, 1e-60, 1e60, 1e80, 1e100, 1e155, 1e200)
# offsets of the frame-dependence report (18-100 km) and beyond
FAR_OFFSETS = (1.8e4, 1e5, 1e8)
# the requested grasp on the crossed_grooves demo (a cage with sigma_max 0.03)
NAME = 'crossed_grooves'
# agreement of lengths across frames: input coordinates are rounded to
# half an ulp of the offset, so allow this many ulps of the offset per size
ULPS = 64
# agreement of lengths across pure scalings (exact powers of two except for
# the scale factor's own rounding of each coordinate)
SCALE_RTOL = 1e-12


@pytest.fixture
def box():
    return trimesh.creation.box(BOX_EXTENTS)


@pytest.mark.parametrize('vertices, match', [
    (lambda v: v.astype(np.complex128), 'real numbers'),
    (lambda v: v > 0, 'real numbers'),
    (lambda v: v.astype(object), 'real numbers'),
    (lambda v: v.astype(str), 'real numbers'),
    (lambda v: [[Fraction(1, 3)] * 3] * len(v), 'real numbers'),
    (lambda v: [list(v[0]), list(v[1][:2])] + [list(r) for r in v[2:]], 'regular numeric'),
])
def test_vertex_dtypes_and_shapes_refused(box, vertices, match):
    with pytest.raises(MeshValidationError, match=match):
        Polyhedron.from_arrays(vertices(np.array(box.vertices)), box.faces)


@pytest.mark.parametrize('faces, match', [
    (lambda f: f.astype(object), 'real numbers'),
    (lambda f: f.astype(str), 'real numbers'),
    (lambda f: [[Fraction(int(i)) for i in row] for row in f], 'real numbers'),
    (lambda f: f.astype(np.complex128), 'real numbers'),
    (lambda f: [list(f[0][:2])] + [list(r) for r in f[1:]], 'regular numeric'),
    (lambda f: f.astype(np.float64) + 0.5, 'integers'),
])
def test_face_dtypes_and_shapes_refused(box, faces, match):
    with pytest.raises(MeshValidationError, match=match):
        Polyhedron.from_arrays(box.vertices, faces(np.array(box.faces)))


@pytest.mark.parametrize('dtype', [np.int32, np.int64, np.uint8, np.uint16])
def test_integer_coordinates_accepted_as_float64(dtype):
    box = trimesh.creation.box((2.0, 2.0, 2.0))   # integer corners 0..2 after the shift
    vertices = (np.array(box.vertices) + 1.0).astype(dtype)
    poly = Polyhedron.from_arrays(vertices, box.faces.astype(np.uint32))
    assert poly.vertices.dtype == np.float64
    assert np.array_equal(poly.vertices, np.array(box.vertices) + 1.0)


@pytest.mark.parametrize('scale', EXTREME_SCALES)
def test_extreme_scales_validate(box, scale):
    poly = Polyhedron.from_arrays(np.array(box.vertices) * scale, box.faces)
    assert poly.scale == pytest.approx(scale * np.linalg.norm(BOX_EXTENTS), rel=SCALE_RTOL)


@pytest.mark.parametrize('scale', EXTREME_SCALES)
def test_extreme_inside_out_named(box, scale):
    with pytest.raises(MeshValidationError, match='inside-out'):
        Polyhedron.from_arrays(np.array(box.vertices) * scale, box.faces[:, ::-1])


def test_extent_beyond_float64_refused_cleanly(box):
    # coordinates near the float64 limit: validation works on halves, no overflow
    vertices = np.array(box.vertices) * 8e307
    poly = Polyhedron.from_arrays(vertices, box.faces)
    assert np.isfinite(poly.working.vertices).all()


@pytest.mark.parametrize('offset', FAR_OFFSETS)
def test_far_frames_are_not_inside_out(offset):
    # the 18-100 km report: a small, correctly wound mesh far away
    mesh = bundled.load('ring')
    rng = np.random.default_rng(9)
    for _ in range(5):
        rotation = Rotation.random(random_state=rng).as_matrix()
        shift = rng.normal(size=3) * offset
        poly = Polyhedron.from_arrays(mesh.vertices @ rotation.T + shift, mesh.faces)
        assert poly.n_faces == len(mesh.faces)


def test_unused_far_vertex_is_ignored(box):
    # one unreferenced vertex 1e12 sizes away must change neither validity nor scale
    stray = np.vstack([box.vertices, [[1e12, 0.0, 0.0]]])
    poly = Polyhedron.from_arrays(stray, box.faces)
    assert poly.n_vertices == len(box.vertices)
    assert poly.scale == pytest.approx(np.linalg.norm(BOX_EXTENTS))


def test_near_unit_meshes_keep_their_frame():
    # bit-identity of the bench answers rests on this
    for name in bundled.names():
        poly = Polyhedron.from_trimesh(bundled.load(name))
        assert poly.frame.is_identity and poly.working is poly


def _summary(result, length=1.0):
    return (result.caged, result.immobilizing.features, result.immobilizing.distance / length,
            result.maximal.sigma / length)


@pytest.mark.parametrize('scale', (1e-100, 2.0 ** (-WORKING_BAND - 1), 1e-60, 1e60, 1e100))
def test_plan_scales_with_the_object(scale):
    mesh = bundled.load(NAME)
    p1, p2 = (np.asarray(p) for p in bundled.BUNDLED[NAME].demo_grasp)
    base = _summary(plan_cage(Polyhedron.from_trimesh(mesh), p1, p2))
    poly = Polyhedron.from_arrays(mesh.vertices * scale, mesh.faces)
    result = plan_cage(poly, p1 * scale, p2 * scale)
    got = _summary(result, scale)
    assert got[:2] == base[:2]
    assert got[2:] == pytest.approx(base[2:], rel=SCALE_RTOL)
    points = np.array([result.immobilizing.p1, result.immobilizing.p2, result.requested['p1']])
    assert np.isfinite(points).all()
    assert np.linalg.norm(points[0] - points[1]) == pytest.approx(
        result.immobilizing.distance, rel=SCALE_RTOL)


@pytest.mark.parametrize('offset', FAR_OFFSETS)
def test_plan_is_frame_independent_far_away(offset):
    mesh = bundled.load(NAME)
    p1, p2 = (np.asarray(p) for p in bundled.BUNDLED[NAME].demo_grasp)
    base_poly = Polyhedron.from_trimesh(mesh)
    base = _summary(plan_cage(base_poly, p1, p2))
    rotation = Rotation.random(random_state=5).as_matrix()
    shift = np.array([offset, -offset, 0.5 * offset])
    poly = Polyhedron.from_arrays(mesh.vertices @ rotation.T + shift, mesh.faces)
    result = plan_cage(poly, rotation @ p1 + shift, rotation @ p2 + shift)
    got = _summary(result)
    assert got[:2] == base[:2]
    atol = ULPS * np.spacing(offset)
    assert got[2:] == pytest.approx(base[2:], abs=atol)
    back = (np.asarray(result.immobilizing.p1) - shift) @ rotation
    assert np.abs(back - plan_cage(base_poly, p1, p2).immobilizing.p1).max() < atol


def test_every_error_is_a_domain_error(box):
    with pytest.raises(CagePlannerError):
        Polyhedron.from_arrays(np.array(box.vertices) * np.inf, box.faces)
