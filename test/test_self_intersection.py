"""
Meshes the paper does not cover get a clear domain error (issue 9, item 4).

Validation names self-intersecting faces and where they cross; the
classification's "inconsistent chord diagram" is a
:class:`DegenerateMeshError` naming the grasp, never a RuntimeError.
"""

import numpy as np
import pytest
import trimesh
from trimesh.triangles import closest_point

from cage_planner.core import CagePlannerError, classification, MeshValidationError, Polyhedron
from cage_planner.core.exceptions import DegenerateMeshError
from cage_planner.objects import bundled

# jitter, as a fraction of the largest extent, that folds the ring and the
# dumbbell through themselves (and a tenth of it that does not)
FOLDING_JITTER = 0.05
HARMLESS_JITTER = 0.005
SEED = 0
# a reported crossing point lies on both faces within this fraction of the size
ON_FACE = 1e-9
# the classification's parallel tolerance (TOL.parallel)
TAU = 1e-9


def _dented_box():
    """A unit box with one corner pushed through the opposite corner: faces cross."""
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    vertices = np.array(box.vertices)
    vertices[0] = -2.2 * vertices[0]   # corner (-0.5, -0.5, -0.5) -> (1.1, 1.1, 1.1)
    return vertices, np.array(box.faces)


def _crossing_faces(message):
    words = message.split('first: faces ')[1].split(',')[0].split(' and ')
    point = message.split('near [')[1].split(']')[0]
    return [int(w) for w in words], np.array([float(c) for c in point.split(',')])


def _assert_named_crossing(vertices, faces, message):
    (f, g), point = _crossing_faces(message)
    # measured on a unit copy: trimesh's closest point overflows at 1e90
    centre, size = vertices.mean(axis=0), np.linalg.norm(np.ptp(vertices, axis=0))
    unit, point = (vertices - centre) / size, (point - centre) / size
    for face in (f, g):
        nearest = closest_point(unit[faces[[face]]], point[None])
        assert np.linalg.norm(nearest - point) < ON_FACE


@pytest.mark.parametrize('scale, offset', [(1.0, 0.0), (1e-80, 0.0), (1e90, 0.0), (1.0, 1e7)])
def test_self_intersection_named(scale, offset):
    vertices, faces = _dented_box()
    vertices = vertices * scale + offset
    with pytest.raises(MeshValidationError, match='intersects itself') as info:
        Polyhedron.from_arrays(vertices, faces)
    _assert_named_crossing(vertices, faces, str(info.value))


@pytest.mark.parametrize('name', ['ring', 'dimpled_dumbbell'])
def test_jittered_meshes(name):
    mesh = bundled.load(name)
    rng = np.random.default_rng(SEED)
    size = np.ptp(mesh.vertices, axis=0).max()
    folded = mesh.vertices + rng.normal(scale=FOLDING_JITTER * size, size=mesh.vertices.shape)
    with pytest.raises(MeshValidationError, match='intersects itself') as info:
        Polyhedron.from_arrays(folded, mesh.faces)
    _assert_named_crossing(folded, np.array(mesh.faces), str(info.value))
    mild = mesh.vertices + rng.normal(scale=HARMLESS_JITTER * size, size=mesh.vertices.shape)
    Polyhedron.from_arrays(mild, mesh.faces)


def test_touching_is_not_crossing():
    # every bundled mesh has faces that share vertices and edges, and touching
    # pockets; none is refused
    for name in bundled.names():
        Polyhedron.from_trimesh(bundled.load(name))


def test_chord_diagram_is_a_domain_error():
    # a link loop whose two runs inside H cross each other (chords 0-180 and
    # 90-270 degrees of azimuth): not simple, so the regions cannot alternate
    azimuth_height = [(-5, -0.3), (5, 0.3), (60, 0.3), (120, 0.3), (175, 0.3), (185, -0.3),
                      (135, -0.3), (85, -0.3), (95, 0.3), (150, 0.3), (210, 0.3), (265, 0.3),
                      (275, -0.3), (320, -0.3)]
    azimuth = np.radians([a for a, _ in azimuth_height])
    height = np.array([h for _, h in azimuth_height])
    radius = np.sqrt(1.0 - height ** 2)
    loop = np.stack([radius * np.cos(azimuth), radius * np.sin(azimuth), height], axis=1)
    with pytest.raises(DegenerateMeshError, match='not simple'):
        classification._hemisphere_counts(loop, np.array([0.0, 0.0, 1.0]), TAU)


def test_classify_names_the_grasp(monkeypatch):
    poly = Polyhedron.from_trimesh(bundled.load('pocket_block'))

    def broken(*args):
        raise DegenerateMeshError('inconsistent chord diagram')

    monkeypatch.setattr(classification, '_hemisphere_counts', broken)
    with pytest.raises(CagePlannerError, match=r'vertex 0 .* vertex 1 ') as info:
        classification.classify(poly, 0, 1, poly.vertices[0], poly.vertices[1])
    assert isinstance(info.value, MeshValidationError)
    assert not isinstance(info.value, RuntimeError)
