"""
The object pipeline (cage_planner/core/object_pipeline.py) on real-style meshes built here.

Every object is made the way real files are: pieces concatenated with their
own vertices (procedural objects, convex decompositions), seams with
duplicated vertices (scans), fans of triangles (CAD), open rims, inward
cavities, unit-odd coordinates. Each test checks what the report counts and
the geometry (the union's volume against a hand-computed volume, the number
of bodies, the bounding box). The weld tolerance is ``TOL.weld`` times the
input's bounding-box diagonal; gaps below are given as multiples of it.
"""

import time

import numpy as np
import pytest
import trimesh

from cage_planner.core import MeshValidationError, plan_cage, Polyhedron, SearchLimitError, TOL
from cage_planner.objects import bundled as bundled_meshes
from cage_planner.objects.bundled import CROSSED_GROOVES
from cage_planner.core.object_pipeline import prepare_mesh_file, prepare_object

#: Relative accuracy asked of every union volume (float64 booleans).
VOLUME_RTOL = 1e-9


def soup(*meshes):
    """Concatenate pieces, each keeping its own vertices (as multi-piece files do)."""
    mesh = trimesh.util.concatenate(list(meshes))
    return np.array(mesh.vertices), np.array(mesh.faces)


def box(centre, extents=(1.0, 1.0, 1.0)):
    """Axis-aligned box, a trimesh primitive, centred at ``centre``."""
    mesh = trimesh.creation.box(extents=extents)
    mesh.apply_translation(centre)
    return mesh


def weld_length(vertices):
    """The weld tolerance of an input, in its own length unit."""
    return TOL.weld * float(np.linalg.norm(np.ptp(vertices, axis=0)))


def volumes(prepared):
    return [p.trimesh.volume for p in prepared.bodies]


def counts(prepared, step):
    return prepared.report.step(step).counts


# -- pass-through: valid meshes come out bit-identical ------------------------------------------
@pytest.mark.parametrize('name', bundled_meshes.names())
def test_a_valid_polyhedron_passes_through_bit_identical(name):
    mesh = bundled_meshes.load(name)
    today = Polyhedron.from_arrays(mesh.vertices, mesh.faces)
    prepared = prepare_object(mesh.vertices, mesh.faces)
    assert len(prepared.bodies) == 1
    body = prepared.bodies[0]
    assert body.vertices.dtype == today.vertices.dtype == np.float64
    assert np.array_equal(body.vertices, today.vertices)
    assert np.array_equal(body.faces, today.faces)
    assert counts(prepared, 'validate')['valid_as_given'] == 1


# -- procedural objects: overlapping primitives -------------------------------------------------
def test_overlapping_boxes_become_one_solid():
    # unit box at the origin and a unit box moved by (0.5, 0.3, 0.2): they overlap in a
    # 0.5 x 0.7 x 0.8 block, so the union is 2 - 0.28 = 1.72
    prepared = prepare_object(*soup(box((0, 0, 0)), box((0.5, 0.3, 0.2))))
    assert counts(prepared, 'pieces')['shells'] == 2
    assert counts(prepared, 'union')['unioned_shells'] == 2
    assert volumes(prepared) == pytest.approx([2 - 0.5 * 0.7 * 0.8], rel=VOLUME_RTOL)


def test_box_pierced_by_a_cylinder():
    # unit box and a 32-sided prism (radius 0.2, height 2) through it along z: the union is the
    # box plus the prism's two 0.5-long ends, 1 + A with A = n r^2 sin(2 pi / n) / 2
    n, r = 32, 0.2
    cylinder = trimesh.creation.cylinder(radius=r, height=2.0, sections=n)
    prepared = prepare_object(*soup(box((0, 0, 0)), cylinder))
    area = 0.5 * n * r ** 2 * np.sin(2 * np.pi / n)
    assert len(prepared.bodies) == 1
    assert volumes(prepared) == pytest.approx([1 + area], rel=VOLUME_RTOL)


# -- contacts between pieces -------------------------------------------------------------------
def test_boxes_touching_face_to_face_are_one_solid():
    # second box moved by (1, 0.3, 0): its -x face lies on the first's +x face
    prepared = prepare_object(*soup(box((0, 0, 0)), box((1, 0.3, 0))))
    assert len(prepared.bodies) == 1
    assert volumes(prepared) == pytest.approx([2.0], rel=VOLUME_RTOL)
    assert counts(prepared, 'union')['snapped_vertices'] == 0


def test_boxes_touching_along_an_edge_stay_two_bodies():
    # moved by (1, 1, 0): the boxes share the edge x = y = 0.5; their union is not a 2-manifold
    prepared = prepare_object(*soup(box((0, 0, 0)), box((1, 1, 0))))
    assert counts(prepared, 'pieces') == {'shells': 2, 'nonmanifold_edges': 1,
                                         'split_vertices': 2}
    assert volumes(prepared) == pytest.approx([1.0, 1.0], rel=VOLUME_RTOL)


def test_bow_tie_boxes_sharing_a_vertex_stay_two_bodies():
    # moved by (1, 1, 1): one shared vertex (0.5, 0.5, 0.5), copied once per box
    prepared = prepare_object(*soup(box((0, 0, 0)), box((1, 1, 1))))
    assert counts(prepared, 'pieces') == {'shells': 2, 'nonmanifold_edges': 0,
                                         'split_vertices': 1}
    assert len(prepared.bodies) == 2
    assert volumes(prepared) == pytest.approx([1.0, 1.0], rel=VOLUME_RTOL)


def stacked(gap_in_welds):
    """A 0.5 x 0.5 x 1 post standing ``gap`` above a unit box (post off-centre by 0.1 in x)."""
    base, post = box((0, 0, 0)), box((0, 0, 0), (0.5, 0.5, 1.0))
    # the soup's diagonal is that of its bounding box, 1 x 1 x 2 plus the gap; the gap is
    # tiny, so the weld length of the box-and-post is TOL.weld * sqrt(6) to 1e-4 relative
    gap = gap_in_welds * TOL.weld * np.sqrt(6.0)
    post.apply_translation((0.1, 0.0, 1.0 + gap))
    return soup(base, post), gap


def test_nearly_touching_pieces_are_snapped_and_unioned():
    (vertices, faces), gap = stacked(0.3)
    assert gap < weld_length(vertices)
    prepared = prepare_object(vertices, faces)
    # the post's four bottom corners lie over the box's top face, 0.3 welds above it: they
    # are snapped down onto it, so the post grows by its footprint times the gap
    assert counts(prepared, 'union')['snapped_vertices'] == 4
    assert len(prepared.bodies) == 1
    assert volumes(prepared) == pytest.approx([1 + 0.25 * (1 + gap)], rel=VOLUME_RTOL)


def test_pieces_farther_apart_than_the_tolerance_are_separate_bodies():
    (vertices, faces), gap = stacked(10.0)
    assert gap > weld_length(vertices)
    prepared = prepare_object(vertices, faces)
    assert counts(prepared, 'union')['snapped_vertices'] == 0
    assert counts(prepared, 'union')['bodies'] == 2
    assert volumes(prepared) == pytest.approx([1.0, 0.25], rel=VOLUME_RTOL)  # largest first


# -- a convex decomposition (VHACD-like) and a cage on it ---------------------------------------
def crossed_groove_pieces():
    """Return the four convex prisms of the bundled ``grooved_pieces`` object, one by one."""
    return bundled_meshes.load('grooved_pieces').split(only_watertight=False)


def test_convex_pieces_sharing_faces_give_the_crossed_grooves_block():
    shape = CROSSED_GROOVES
    prepared = prepare_object(*soup(*crossed_groove_pieces()))
    # each pair of prisms shares a rectangle (4 corners, 2 triangles on either side): welded
    # at its corners and cancelled, which glues the pair into one shell; the two glued shells
    # (top, bottom) overlap and are unioned
    assert counts(prepared, 'normalise')['welded_vertices'] == 2 * 4
    assert counts(prepared, 'normalise')['glued_faces'] == 2 * 4
    assert counts(prepared, 'pieces')['shells'] == 2
    assert counts(prepared, 'union')['unioned_shells'] == 2
    # block 2a x 2a x 2c minus the two grooves, triangles w h long 2a
    a, c = shape.a, shape.c
    exact = (8 * a * a * c - 2 * a * (shape.top_half_width * shape.top_depth
                                      + shape.bottom_half_width * shape.bottom_depth))
    assert volumes(prepared) == pytest.approx([exact], rel=VOLUME_RTOL)
    bundled = trimesh.Trimesh(*_arrays(bundled_meshes.load('crossed_grooves')))
    assert bundled.volume == pytest.approx(exact, rel=VOLUME_RTOL)


def _arrays(mesh):
    return np.array(mesh.vertices), np.array(mesh.faces)


def test_a_cage_on_the_unioned_convex_pieces():
    # The union is the crossed-grooves block (previous test), so the hand derivation of
    # bundled_meshes.CrossedGrooves holds: the valley lines (s, 0, c - h1) and (0, t, -c + h2)
    # are perpendicular and skew, their common normal is e_z, so the immobilizing grasp is
    # the edge-edge node at (0, 0, c - h1), (0, 0, -c + h2): sigma_0 = 2c - h1 - h2 =
    # 0.040 - 0.010 - 0.008 = 0.022 m, a strict minimum since both groove walls rise away
    # from the other finger. Escaping costs the shallower groove's depth: a finger climbs
    # over its rim, sigma_max = sigma_0 + min(h1, h2) = 0.030 m.
    shape = CROSSED_GROOVES
    body = prepare_object(*soup(*crossed_groove_pieces())).bodies[0]
    p1, p2 = shape.demo_grasp()  # on the valleys, 5 mm from the EE closest points
    result = plan_cage(body, p1, p2)
    assert result.caged
    sigma_0 = 2 * shape.c - shape.top_depth - shape.bottom_depth
    assert result.immobilizing.distance == pytest.approx(sigma_0, abs=1e-12)
    assert np.allclose(result.immobilizing.p1, (0, 0, shape.top_valley_z), atol=1e-12)
    assert np.allclose(result.immobilizing.p2, (0, 0, shape.bottom_valley_z), atol=1e-12)
    assert result.maximal.sigma == pytest.approx(
        sigma_0 + min(shape.top_depth, shape.bottom_depth), abs=1e-12)


# -- scans: noise and texture seams --------------------------------------------------------------
def test_noisy_sphere_with_texture_seams_is_welded():
    rng = np.random.default_rng(8)  # issue 8
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    sphere.vertices *= 1 + 0.02 * rng.standard_normal((len(sphere.vertices), 1))  # 2 % noise
    # a UV seam: faces with centroid x > 0 use their own copy of each vertex they share with
    # faces x <= 0, offset by float noise (1e-3 of the weld tolerance)
    side = sphere.triangles_center[:, 0] > 0
    seam = np.intersect1d(sphere.faces[side], sphere.faces[~side])
    copy = np.arange(len(sphere.vertices))
    copy[seam] = len(sphere.vertices) + np.arange(len(seam))
    noise = 1e-3 * weld_length(sphere.vertices)
    vertices = np.vstack([sphere.vertices, sphere.vertices[seam] + noise])
    faces = np.where(side[:, None], copy[sphere.faces], sphere.faces)
    prepared = prepare_object(vertices, faces)
    report = counts(prepared, 'normalise')
    assert report['welded_vertices'] == len(seam)
    assert report['unreferenced_vertices'] == 0
    assert counts(prepared, 'pieces')['shells'] == 1
    assert prepared.bodies[0].n_vertices == len(sphere.vertices)
    assert volumes(prepared) == pytest.approx([sphere.volume], rel=1e-6)  # moved by noise


# -- holes --------------------------------------------------------------------------------------
def open_cup(sections=48, radius=0.04, height=0.1):
    """A cylinder with its top cap removed: an open rim, a planar 48-gon."""
    cylinder = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    top = cylinder.face_normals[:, 2] > 0.5
    return cylinder, np.array(cylinder.vertices), np.array(cylinder.faces[~top])


def test_an_open_cup_rim_is_filled():
    closed, vertices, faces = open_cup()
    prepared = prepare_object(vertices, faces)
    report = counts(prepared, 'holes')
    assert report['holes'] == report['filled'] == 1
    assert report['cap_faces'] == 48  # a fan from the rim's centroid, one face per rim edge
    assert volumes(prepared) == pytest.approx([closed.volume], rel=VOLUME_RTOL)
    (message,) = prepared.report.step('holes').messages  # the one hole, named
    assert message.startswith('filled a planar hole in shell 0: boundary of 48 edges')


def test_a_ragged_non_planar_hole_is_refused_naming_it():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    centre = sphere.triangles_center
    cut = centre[:, 2] > 0.3 + 0.4 * centre[:, 0]  # a tilted cut: a jagged boundary
    with pytest.raises(MeshValidationError, match=r'^holes: 1 of 1 open boundary .*centroid'):
        prepare_object(sphere.vertices, sphere.faces[~cut])


# -- cavities and winding ---------------------------------------------------------------------
def test_an_interior_cavity_is_dropped():
    outer = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    inner = trimesh.creation.icosphere(subdivisions=2, radius=0.5)
    inner.faces = inner.faces[:, ::-1]  # wound inward: a cavity
    prepared = prepare_object(*soup(outer, inner))
    assert counts(prepared, 'orient')['cavities_dropped'] == 1
    assert len(prepared.bodies) == 1
    assert volumes(prepared) == pytest.approx([outer.volume], rel=VOLUME_RTOL)


def fan_block(n=5):
    """
    A unit cube exported as a triangle soup, each face a fan of 4n triangles.

    Each face's boundary is cut into n segments per side, and the face is fanned from its
    centre (CAD style). Every triangle has its own three vertices (STL style), and the
    first triangle is wound the wrong way.
    """
    t = np.linspace(0, 1, n + 1)[:-1]
    square = np.vstack([np.column_stack([t, 0 * t]), np.column_stack([1 + 0 * t, t]),
                        np.column_stack([1 - t, 1 + 0 * t]), np.column_stack([0 * t, 1 - t])])
    triangles = []
    for axis in range(3):
        for level, outward in ((0.0, -1.0), (1.0, 1.0)):
            loop = np.insert(square, axis, level, axis=1)
            centre = np.insert([0.5, 0.5], axis, level)
            normal = np.cross(loop[0] - centre, loop[1] - centre)
            if normal[axis] * outward < 0:
                loop = loop[::-1]
            triangles += [[centre, loop[k], loop[(k + 1) % len(loop)]] for k in range(len(loop))]
    triangles = np.array(triangles)
    triangles[0] = triangles[0][::-1]
    return triangles.reshape(-1, 3), np.arange(3 * len(triangles)).reshape(-1, 3)


def test_a_fan_triangulated_cad_block_is_welded_and_rewound():
    vertices, faces = fan_block()
    prepared = prepare_object(vertices, faces)
    assert counts(prepared, 'orient')['rewound_faces'] == 1
    assert counts(prepared, 'pieces')['shells'] == 1
    assert volumes(prepared) == pytest.approx([1.0], rel=VOLUME_RTOL)
    # 6 faces x 20 triangles x 3 corners welded into 8 corners, 12 edges x 4 inner points
    # and 6 face centres
    assert counts(prepared, 'normalise')['welded_vertices'] == 6 * 20 * 3 - (8 + 12 * 4 + 6)
    # the 6 face centres are planar flat vertices, the 48 edge points crease ones: removed,
    # the block's own 8 corners and 12 triangles are left
    flat = counts(prepared, 'flatten')
    assert (flat['removed_planar'], flat['removed_crease'], flat['kept_unsafe']) == (6, 48, 0)
    assert (prepared.bodies[0].n_vertices, len(prepared.bodies[0].faces)) == (8, 12)


# -- units, files, URDF -----------------------------------------------------------------------
def test_millimetres_become_metres():
    # a 20 x 30 x 40 mm box and a second one overlapping it (a procedural two-piece part)
    prepared = prepare_object(*soup(box((0, 0, 0), (20, 30, 40)), box((10, 0, 0), (20, 30, 40))),
                              units='mm')
    assert counts(prepared, 'units')['factor'] == 0.001
    body = prepared.bodies[0]
    assert np.ptp(body.vertices, axis=0) == pytest.approx([0.030, 0.030, 0.040], rel=1e-12)
    assert volumes(prepared) == pytest.approx([0.030 * 0.030 * 0.040], rel=VOLUME_RTOL)
    assert prepared.unit == 'm'


def test_unknown_units_are_refused():
    with pytest.raises(MeshValidationError, match=r'^units: unknown unit'):
        prepare_object(*soup(box((0, 0, 0))), units='furlong')


URDF = """<?xml version="1.0"?>
<robot name="part">
  <link name="body">
    <visual><geometry><sphere radius="1"/></geometry></visual>
    <collision>
      <origin xyz="0 0 0.5" rpy="0 0 0"/>
      <geometry><mesh filename="{filename}" scale="0.001 0.002 0.001"/></geometry>
    </collision>
  </link>
</robot>
"""


def test_urdf_with_a_scaled_relative_mesh(tmp_path):
    (tmp_path / 'meshes').mkdir()
    box((0, 0, 0), (20, 20, 20)).export(tmp_path / 'meshes' / 'part.obj')  # millimetres
    (tmp_path / 'part.urdf').write_text(URDF.format(filename='meshes/part.obj'))
    prepared = prepare_mesh_file(tmp_path / 'part.urdf')
    body = prepared.bodies[0]  # the collision mesh, not the visual sphere
    assert np.ptp(body.vertices, axis=0) == pytest.approx([0.020, 0.040, 0.020], rel=1e-12)
    assert body.vertices.min(axis=0) == pytest.approx([-0.010, -0.020, 0.490], rel=1e-12)


def test_urdf_package_path_and_primitives(tmp_path):
    package = tmp_path / 'my_parts'
    (package / 'meshes').mkdir(parents=True)
    (package / 'urdf').mkdir()
    box((0, 0, 0), (1, 1, 1)).export(package / 'meshes' / 'part.stl')
    (package / 'urdf' / 'part.urdf').write_text(
        URDF.format(filename='package://my_parts/meshes/part.stl'))
    body = prepare_mesh_file(package / 'urdf' / 'part.urdf').bodies[0]
    assert np.ptp(body.vertices, axis=0) == pytest.approx([0.001, 0.002, 0.001], rel=1e-6)
    (tmp_path / 'box.urdf').write_text(
        '<robot name="b"><link name="l"><collision><geometry><box size="0.1 0.2 0.3"/>'
        '</geometry></collision></link></robot>')
    body = prepare_mesh_file(tmp_path / 'box.urdf').bodies[0]
    assert np.ptp(body.vertices, axis=0) == pytest.approx([0.1, 0.2, 0.3], rel=1e-12)


def test_urdf_without_a_mesh_is_refused(tmp_path):
    (tmp_path / 'empty.urdf').write_text('<robot name="e"><link name="l"/></robot>')
    with pytest.raises(MeshValidationError, match=r"^urdf: link 'l' .* no collision or visual"):
        prepare_mesh_file(tmp_path / 'empty.urdf')


@pytest.mark.parametrize('suffix', ['.ply', '.obj', '.off'])
def test_write_keeps_every_body_in_float64(tmp_path, suffix):
    prepared = prepare_object(*soup(box((0, 0, 0)), box((0.5, 0.3, 0.2)), box((5, 0, 0))))
    path = prepared.write(tmp_path / f'out{suffix}')
    again = prepare_mesh_file(path)
    assert len(again.bodies) == 2
    for a, b in zip(prepared.bodies, again.bodies):
        assert volumes(again) == pytest.approx(volumes(prepared), rel=1e-15)
        assert np.ptp(a.vertices) == np.ptp(b.vertices)


def test_report_is_json_and_text():
    import json
    prepared = prepare_object(*soup(box((0, 0, 0)), box((0.5, 0.3, 0.2))))
    data = json.loads(json.dumps(prepared.report.to_dict()))
    assert [s['name'] for s in data['steps']] == ['units', 'validate', 'normalise',
                                                    'tjunctions', 'pieces', 'holes', 'orient',
                                                    'union', 'clean', 'flatten', 'validate']
    assert str(prepared.report).splitlines()[0].startswith('units: ')


def test_prepare_time_on_a_5k_face_multi_piece_object():
    # four overlapping 1280-face spheres in a row (5,120 faces): the time is printed
    spheres = []
    for k in range(4):
        s = trimesh.creation.icosphere(subdivisions=3, radius=0.6)
        s.apply_translation((k, 0, 0))
        spheres.append(s)
    vertices, faces = soup(*spheres)
    t0 = time.perf_counter()
    prepared = prepare_object(vertices, faces)
    elapsed = time.perf_counter() - t0
    print(f'prepare_object on {len(faces)} faces, 4 pieces: {elapsed:.3f} s')
    assert len(prepared.bodies) == 1
    assert elapsed < 30.0  # shared 2-core machine: a loose bound, the figure is printed


#: Pieces and sphere subdivision of the deadline tests' object: 300 separate
#: 320-face spheres (96,000 faces), whose pipeline runs for seconds.
MANY_PIECES, PIECE_SUBDIVISIONS = 300, 2
#: Time limits tried (seconds): all far below the pipeline's own time.
TINY_LIMITS = (0.0, 0.01, 0.05, 0.2)


def _many_pieces():
    spheres = []
    for k in range(MANY_PIECES):
        s = trimesh.creation.icosphere(subdivisions=PIECE_SUBDIVISIONS, radius=0.4)
        s.apply_translation((k % 20, k // 20, 0))
        spheres.append(s)
    return soup(*spheres)


@pytest.mark.parametrize('limit', TINY_LIMITS)
def test_a_tiny_time_limit_stops_the_pipeline(limit):
    # issue 9: the pipeline checks its time limit every few milliseconds of
    # work (loops over pieces, validation blocks); how late it stops is printed
    vertices, faces = _many_pieces()
    t0 = time.perf_counter()
    with pytest.raises(SearchLimitError, match='exceeded the time limit') as info:
        prepare_object(vertices, faces, time_limit=limit)
    late = time.perf_counter() - t0 - limit
    print(f'{len(faces)} faces, limit {limit:g} s: stopped {1000 * late:.0f} ms late '
          f'({info.value})')
    step = str(info.value).split(':')[0]
    assert step in ('normalise', 'tjunctions', 'pieces', 'holes', 'orient', 'union', 'clean',
                    'flatten', 'validate')


def test_a_check_that_raises_stops_the_pipeline_where_it_is():
    # the cooperative cancel: the caller's check raises, and that propagates
    vertices, faces = _many_pieces()
    steps = []

    class Stop(Exception):
        pass

    def check(step):
        steps.append(step)
        if step == 'orient':
            raise Stop

    with pytest.raises(Stop):
        prepare_object(vertices, faces, check=check)
    assert steps[-1] == 'orient'
    assert {'validate', 'normalise', 'pieces', 'holes'} <= set(steps)
    assert steps.count('pieces') > MANY_PIECES   # once per shell at least


def test_time_limit_and_check_leave_the_answer_unchanged():
    vertices, faces = soup(*[trimesh.creation.box((1, 1, 1)).apply_translation((k * 0.5, 0, 0))
                             for k in range(3)])
    calls = []
    checked = prepare_object(vertices, faces, time_limit=60.0, check=calls.append)
    plain = prepare_object(vertices, faces)
    assert calls and len(checked.bodies) == len(plain.bodies) == 1
    assert np.array_equal(checked.bodies[0].vertices, plain.bodies[0].vertices)
    assert np.array_equal(checked.bodies[0].faces, plain.bodies[0].faces)


# -- T-junctions ------------------------------------------------------------------------------
def t_junction_box():
    """
    A unit box whose +x face has a vertex m in the middle of its edge shared with the +z face.

    The +z face is the box's two triangles (one of them has the whole edge); the +x face is
    cut into three triangles through m: the mesh is open along a crack from one end of the
    edge through m to the other, as when a CAD exporter triangulates faces independently.
    """
    box = trimesh.creation.box()
    vertices, faces = np.array(box.vertices), [f for f in box.faces.tolist()]
    on_x = [f for f in faces if all(vertices[i, 0] > 0.4 for i in f)]
    ring = sorted({i for f in on_x for i in f})
    top = [i for i in ring if vertices[i, 2] > 0]                 # the shared edge's ends
    m = len(vertices)
    vertices = np.vstack([vertices, vertices[top].mean(axis=0)])
    bottom = [i for i in ring if vertices[i, 2] < 0]
    # the +x face as a fan about its lower corner b0 through m, wound outward (+x)
    b0, b1 = sorted(bottom, key=lambda i: vertices[i, 1])
    t0, t1 = sorted(top, key=lambda i: vertices[i, 1])
    # counter-clockwise seen from +x: b0 (y-, z-) -> b1 (y+, z-) -> t1 (y+, z+) -> t0 (y-, z+)
    fan = [[b0, b1, t1], [b0, t1, m], [b0, m, t0]]
    faces = [f for f in faces if f not in on_x] + fan
    return vertices, np.array(faces), m


def test_a_t_junction_crack_is_closed_and_its_vertex_flattened():
    vertices, faces, m = t_junction_box()
    with pytest.raises(MeshValidationError):
        Polyhedron.from_arrays(vertices, faces)          # open along the crack
    prepared = prepare_object(vertices, faces)
    assert counts(prepared, 'tjunctions') == {'junction_vertices': 1, 'split_faces': 1,
                                             'refused_faces': 0}
    message, = prepared.report.step('tjunctions').messages
    assert f'input vertices {m};' in message
    assert counts(prepared, 'holes')['holes'] == 0
    # m is then the midpoint of a straight box edge: a crease vertex, removed
    assert counts(prepared, 'flatten')['removed_crease'] == 1
    body = prepared.bodies[0]
    assert (body.n_vertices, len(body.faces)) == (8, 12)
    assert body.trimesh.volume == pytest.approx(1.0, rel=VOLUME_RTOL)


def test_a_crack_with_vertices_on_both_sides_is_closed():
    # both sides of the crack carry a vertex the other lacks (at 1/3 and 2/3 of the edge)
    vertices, faces, m = t_junction_box()
    t0, t1 = (i for i in range(8) if vertices[i, 0] > 0 and vertices[i, 2] > 0)
    vertices[m] = vertices[t0] + (vertices[t1] - vertices[t0]) / 3
    n = len(vertices)
    vertices = np.vstack([vertices, vertices[t0] + 2 * (vertices[t1] - vertices[t0]) / 3])
    # split the +z triangle holding edge t0-t1 at the new vertex n
    for k, f in enumerate(faces.tolist()):
        if t0 in f and t1 in f and all(vertices[i, 2] > 0.4 for i in f):
            apex = next(i for i in f if i not in (t0, t1))
            first, second = (t0, t1) if f[(f.index(t0) + 1) % 3] == t1 else (t1, t0)
            faces[k] = [first, n, apex]
            faces = np.vstack([faces, [n, second, apex]])
            break
    prepared = prepare_object(vertices, faces)
    assert counts(prepared, 'tjunctions')['junction_vertices'] == 2
    body = prepared.bodies[0]
    assert (body.n_vertices, len(body.faces)) == (8, 12)
    assert body.trimesh.volume == pytest.approx(1.0, rel=VOLUME_RTOL)


def test_a_vertex_off_the_edge_is_no_junction_the_gap_is_a_hole():
    # m moved out by 10 weld tolerances: no T-junction, the gap is a small planar triangle,
    # which the holes step caps (with a fan about its centroid, which flatten then removes)
    vertices, faces, m = t_junction_box()
    vertices[m, 0] += 10 * weld_length(vertices)
    prepared = prepare_object(vertices, faces)
    assert counts(prepared, 'tjunctions')['junction_vertices'] == 0
    assert counts(prepared, 'holes')['filled'] == 1
    assert counts(prepared, 'flatten')['removed_planar'] == 1
    assert prepared.bodies[0].n_vertices == 9


def test_the_unions_faces_and_kept_vertices_name_the_input_ones():
    # issue 8: messages after the union name the user's faces and vertices; manifold3d
    # carries each triangle's id through the boolean (face_id), and a vertex the union
    # kept where an input vertex was names it
    from cage_planner.core import object_pipeline as pipeline
    vertices, faces = soup(box((0.0, 0.0, 0.0)), box((0.5, 0.3, 0.2)))
    mesh, _ = pipeline.normalise(vertices, faces, TOL, 2.0)
    shells, _ = pipeline.split_pieces(mesh)
    bodies, _ = pipeline.union_pieces(shells, TOL, 2.0)
    body, = bodies
    assert body.unioned and (body.face_origin >= 0).all()
    # each output triangle lies in the plane of the input face it names
    tri = body.vertices[body.faces]
    source = vertices[faces[body.face_origin]]
    normal = np.cross(source[:, 1] - source[:, 0], source[:, 2] - source[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    heights = np.einsum('tvk,tk->tv', tri - source[:, :1], normal)
    assert np.abs(heights).max() < 1e-12
    # each box has exactly one corner inside the other: the other 7 of each keep their
    # input numbers; the vertices the boolean made (where the surfaces cross) are new
    kept = body.vertex_origin >= 0
    np.testing.assert_array_equal(body.vertices[kept], vertices[body.vertex_origin[kept]])
    assert kept.sum() == 14
    gaps = np.linalg.norm(body.vertices[~kept][:, None] - vertices[None], axis=2).min(axis=1)
    assert (gaps > 0).all()
