"""Theorem 1 classification of double contacts (Sections VII-IX).

* the catalog of Figs. 6 and 7 on tiny hand-built blocks, each class derived
  by hand in the table's comments (heights below are along the outward side
  of the surface: a direction that goes *outward* from a finger goes away
  from the other finger, so it is not in H);
* false immobilizing grasps and a false puncture (Sections IX.C, IX.D) on
  C-shaped blocks whose jaws face each other across free space;
* an independent sampling reference: directions around each contact are
  sampled, inside/outside is decided by the generalised winding number of
  the faces incident to the contact (solid angles only, no link loop), and
  the free samples' neighbourhood graph is compared with the exact counts;
* invariance under similarity transforms.
"""

from collections import Counter

import numpy as np
import pytest
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from cage_planner.core import CagePlannerError, CagingGraph, Polyhedron, find_immobilizing_grasps
from cage_planner.objects import bundled as bundled_meshes
from cage_planner.core.classification import (LinkLoop, NodeClass, Topology, classify,
                                              classify_node, local_link, theorem1)
from cage_planner.core.polyhedron import EDGE, FACE, VERTEX

C = 1.0    # half height of the catalog blocks
H = 0.3    # depth / height of their surface features

# square rim of the catalog blocks, counter-clockwise: corners and side midpoints
RIM = np.array([(-1, -1), (0, -1), (1, -1), (1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0)], float)
SW, S, SE, E, NE, N, NW, W = range(8)
CENTRE = 8          # index of the first extra (interior) point of a surface
FAN = [(CENTRE, k, (k + 1) % 8) for k in range(8)]


# ------------------------------------------------------------ mesh builders
def surface(offsets, tris, centre=None, centre_xy=(0.0, 0.0)):
    """One cap of a block: rim heights (outward offsets from the cap plane),
    triangles over the rim (+ an optional interior point), outward offsets."""
    extra = [] if centre is None else [(centre_xy[0], centre_xy[1], centre)]
    return np.asarray(offsets, float), extra, tris


def pit():
    return surface(np.zeros(8), FAN, centre=-H)


def bump():
    return surface(np.zeros(8), FAN, centre=+H)


def flat(xy=(0.3, 0.2)):
    return surface(np.zeros(8), FAN, centre=0.0, centre_xy=xy)


def fan_vertex(offsets):
    """A fan around a centre vertex at offset 0 with the given rim offsets."""
    return surface(np.asarray(offsets, float) * H, FAN, centre=0.0)


def groove(along, sign):
    """Valley (sign -1) or ridge (sign +1) along x (midpoints E, W) or y (N, S)."""
    offsets = np.zeros(8)
    if along == "x":
        offsets[[E, W]] = sign * H
        tris = [(W, SW, S), (W, S, SE), (W, SE, E), (E, NE, N), (E, N, NW), (E, NW, W)]
    else:
        offsets[[N, S]] = sign * H
        tris = [(S, N, NW), (S, NW, W), (S, W, SW), (N, S, SE), (N, SE, E), (N, E, NE)]
    return offsets, [], tris


def block(top, bottom):
    """A block over the square rim: ``top`` at z = C, ``bottom`` at z = -C
    (each from :func:`surface`), vertical walls between their rims."""
    vertices, faces = [], []
    rims = []
    for side, (offsets, extra, tris) in ((1.0, top), (-1.0, bottom)):
        base = len(vertices)
        rims.append(base)
        vertices += [(x, y, side * (C + o)) for (x, y), o in zip(RIM, offsets)]
        vertices += [(x, y, side * (C + o)) for x, y, o in extra]
        for tri in tris:
            a, b, c = (np.array(vertices[base + i][:2]) for i in tri)
            ccw = (b - a)[0] * (c - a)[1] - (b - a)[1] * (c - a)[0] > 0
            faces.append(tuple(base + i for i in (tri if ccw == (side > 0) else tri[::-1])))
    top0, bottom0 = rims
    for k in range(8):
        k1 = (k + 1) % 8
        faces += [(bottom0 + k, bottom0 + k1, top0 + k1), (bottom0 + k, top0 + k1, top0 + k)]
    return Polyhedron.from_arrays(np.array(vertices), np.array(faces))


def extruded(polygon, half_y=1.0, bumps=()):
    """A prism over a counter-clockwise polygon in the (x, z) plane, y in
    [-half_y, half_y], with pyramid bumps on some side rectangles.

    bumps : (edge index, t along the edge, base half size, height) tuples;
    the bump points outward from its side, centred at y = 0.
    """
    polygon = np.asarray(polygon, float)
    n = len(polygon)
    index, vertices, faces = {}, [], []

    def vid(p):
        key = tuple(float(c) for c in p)
        if key not in index:
            index[key] = len(vertices)
            vertices.append(key)
        return index[key]

    def add(points, outward):
        a, b, c = (np.asarray(p, float) for p in points)
        tri = [vid(a), vid(b), vid(c)]
        faces.append(tri if np.cross(b - a, c - a) @ outward > 0 else tri[::-1])

    def lift(q, y):
        return np.array([q[0], y, q[1]])

    bump_of = {b[0]: b[1:] for b in bumps}
    for i in range(n):
        p, q = polygon[i], polygon[(i + 1) % n]
        along = (q - p) / np.linalg.norm(q - p)
        outward = np.array([along[1], 0.0, -along[0]])     # right of a CCW (x, z) edge
        rect = [lift(p, -half_y), lift(q, -half_y), lift(q, half_y), lift(p, half_y)]
        if i not in bump_of:
            add(rect[:3], outward)
            add([rect[0], rect[2], rect[3]], outward)
            continue
        t, size, height = bump_of[i]
        centre = lift(p + t * (q - p), 0.0)
        d3, y3 = lift(along, 0.0), np.array([0.0, 1.0, 0.0])
        square = [centre - size * d3 - size * y3, centre + size * d3 - size * y3,
                  centre + size * d3 + size * y3, centre - size * d3 + size * y3]
        apex = centre + height * outward
        for k in range(4):
            k1 = (k + 1) % 4
            add([rect[k], rect[k1], square[k1]], outward)
            add([rect[k], square[k1], square[k]], outward)
            add([square[k], square[k1], apex], outward)
    for y, sign in ((half_y, 1.0), (-half_y, -1.0)):
        for tri in _ear_clip(polygon):
            add([lift(polygon[j], y) for j in tri], np.array([0.0, sign, 0.0]))
    return Polyhedron.from_arrays(np.array(vertices), np.array(faces))


def _ear_clip(polygon):
    """Triangles of a simple counter-clockwise polygon (ear clipping)."""
    left = list(range(len(polygon)))
    out = []

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    while len(left) > 3:
        for k in range(len(left)):
            i, j, m = left[k - 1], left[k], left[(k + 1) % len(left)]
            a, b, c = polygon[i], polygon[j], polygon[m]
            if cross(a, b, c) <= 1e-12:
                continue
            others = [polygon[o] for o in left if o not in (i, j, m)]
            if any(cross(a, b, p) >= 0 and cross(b, c, p) >= 0 and cross(c, a, p) >= 0
                   for p in others):
                continue
            out.append((i, j, m))
            left.pop(k)
            break
        else:
            raise RuntimeError("polygon is not simple")
    out.append(tuple(left))
    return out


# --------------------------------------------------------- feature lookups
def vertex_at(poly, point):
    hits = np.flatnonzero(np.all(np.abs(poly.vertices - np.asarray(point)) < 1e-9, axis=1))
    assert hits.size == 1, point
    return int(hits[0])


def edge_between(poly, a, b):
    va, vb = sorted((vertex_at(poly, a), vertex_at(poly, b)))
    j = np.flatnonzero((poly.edges[:, 0] == va) & (poly.edges[:, 1] == vb))
    assert j.size == 1
    return poly.n_vertices + int(j[0])


def face_at(poly, point):
    """Global id of the face holding ``point`` strictly inside (it may lie on a flat diagonal)."""
    tri = poly.vertices[poly.faces]
    bary = trimesh.triangles.points_to_barycentric(tri, np.repeat([point], len(tri), axis=0))
    normal = poly.face_normals[poly.triangle_face]
    off = np.abs(np.einsum("ij,ij->i", np.asarray(point) - tri[:, 0], normal))
    hit = np.unique(poly.triangle_face[(bary > -1e-9).all(axis=1) & (off < 1e-12)])
    assert hit.size == 1, point
    return poly.n_vertices + poly.n_edges + int(hit[0])


def triangles_at(poly, fid, p):
    """The triangles of ``poly.faces`` holding contact point p of feature fid (geometry only)."""
    kind = int(poly.feature_kind(fid))
    if kind == VERTEX:
        return np.flatnonzero((poly.faces == fid).any(axis=1))
    if kind == EDGE:
        a, b = poly.edges[poly.local_index(fid)]
        return np.flatnonzero((poly.faces == a).any(axis=1) & (poly.faces == b).any(axis=1))
    mine = np.flatnonzero(poly.triangle_face == poly.local_index(fid))
    tri = poly.vertices[poly.faces[mine]]
    bary = trimesh.triangles.points_to_barycentric(tri, np.repeat([p], len(tri), axis=0))
    return mine[(bary > -1e-9).all(axis=1)]


def node_points(poly, x, y):
    """Finger points of node (x, y) of G, finger 1 on x (asserts it is a node)."""
    graph = CagingGraph(poly)
    record = graph.record(graph.key(x, y))
    return (record.p1, record.p2) if record.x == x else (record.p2, record.p1)


# ---------------------------------------------------------------- catalog
APEX_TOP = (0.0, 0.0, C - H)
APEX_BOTTOM = (0.0, 0.0, -C + H)
BUMP_TOP = (0.0, 0.0, C + H)
CENTRE_BOTTOM = (0.0, 0.0, -C)
SADDLE = [0, -1, 0, 1, 0, -1, 0, 1]          # S, N inward (in H), E, W outward; corners on E
MONKEY = [1, -1, 1, -1, 1, -1, 1, 1]         # three inward runs (S, E, N), no corner on E
DOG = [1, -1, 1, -1, 1, -1, 1, -1]           # four inward runs


def v(point):
    return ("v", point)


def e(a, b):
    return ("e", a, b)


def f(point):
    return ("f", point)


def top_valley_x():
    return e((-1, 0, C - H), (1, 0, C - H))


def bottom_groove_y(sign):
    z = -(C + sign * H)
    return e((0, -1, z), (0, 1, z))


def bottom_groove_x(sign):
    z = -(C + sign * H)
    return e((-1, 0, z), (1, 0, z))


# name, top, bottom, finger 1, finger 2, node of G?,
# (free, contact, |M1|, |M2|, |M1'|, |M2'|, regular, plateau)
CATALOG = [
    # Fig. 6 (regular immobilizing): pits, valleys, flat faces, material between
    ("VV pit / pit", pit(), pit(), v(APEX_TOP), v(APEX_BOTTOM), True,
     ("immobilizing", "immobilizing", 0, 0, 0, 0, True, False)),
    ("EE valley / crossed valley", groove("x", -1), groove("y", -1), top_valley_x(),
     bottom_groove_y(-1), True, ("immobilizing", "immobilizing", 0, 0, 0, 0, True, False)),
    ("VF pit / flat face", pit(), flat(), v(APEX_TOP), f(CENTRE_BOTTOM), True,
     ("immobilizing", "immobilizing", 0, 0, 0, 0, True, False)),
    ("VE pit / valley", pit(), groove("x", -1), v(APEX_TOP), bottom_groove_x(-1), True,
     ("immobilizing", "immobilizing", 0, 0, 0, 0, True, False)),
    # degenerate immobilizing: loop on the equator, arcs on the equator
    ("VV pit / flat vertex (its loop is E)", pit(), flat((0.0, 0.0)), v(APEX_TOP),
     v(CENTRE_BOTTOM), True, ("immobilizing", "immobilizing", 0, 0, 0, 0, True, False)),
    ("VV half-flat vertex / pit (arc on E)", fan_vertex([0, 0, 0, 1, 1, 1, 1, 1]), pit(),
     v((0, 0, C)), v(APEX_BOTTOM), True,
     ("immobilizing", "immobilizing", 0, 0, 0, 0, True, False)),
    # parallel opposing features: Theorem 1 says immobilizing, but not isolated
    ("EF valley / parallel flat face (no node)", groove("x", -1), flat((-0.25, 0.35)),
     top_valley_x(), f(CENTRE_BOTTOM), False,
     ("immobilizing", "immobilizing", 0, 0, 0, 0, True, True)),
    ("VF flat vertex / parallel face", flat(), flat((-0.25, 0.35)), v((0.3, 0.2, C)),
     f((0.3, 0.2, -C)), True, ("immobilizing", "immobilizing", 0, 0, 0, 0, True, True)),
    # Fig. 7 (regular puncture): a pit against a saddle
    ("VE pit / convex ridge (keel)", pit(), groove("x", +1), v(APEX_TOP),
     bottom_groove_x(+1), True, ("puncture", "puncture", 0, 2, 0, 2, True, False)),
    ("VV pit / saddle vertex (edges on E)", pit(), fan_vertex(SADDLE), v(APEX_TOP),
     v(CENTRE_BOTTOM), True, ("puncture", "puncture", 0, 2, 0, 2, True, False)),
    ("VV pit / monkey saddle", pit(), fan_vertex(MONKEY), v(APEX_TOP), v(CENTRE_BOTTOM),
     True, ("puncture", "puncture", 0, 3, 0, 3, True, False)),
    ("VV pit / four-fold saddle", pit(), fan_vertex(DOG), v(APEX_TOP), v(CENTRE_BOTTOM),
     True, ("puncture", "puncture", 0, 4, 0, 4, True, False)),
    # an incident edge on E between two inward ones (the loop touches E from
    # inside H): the direction itself raises d, so it splits the run in two
    ("VV pit / vertex touching E from inside", pit(), fan_vertex([-1, 0, -1, 1, 1, 1, 1, 1]),
     v(APEX_TOP), v(CENTRE_BOTTOM), True, ("puncture", "puncture", 0, 2, 0, 2, True, False)),
    ("EE valley / crossed ridge", groove("x", -1), groove("y", +1), top_valley_x(),
     bottom_groove_y(+1), True, ("puncture", "puncture", 0, 2, 0, 2, True, False)),
    # neither: a convex vertex (connected) or two saddles
    ("VV convex vertex / pit", bump(), pit(), v(BUMP_TOP), v(APEX_BOTTOM), True,
     ("neither", "neither", 1, 0, 1, 0, True, False)),
    ("VE convex vertex / valley", bump(), groove("x", -1), v(BUMP_TOP),
     bottom_groove_x(-1), True, ("neither", "neither", 1, 0, 1, 0, True, False)),
    ("EE ridge / crossed ridge", groove("x", +1), groove("y", +1),
     e((-1, 0, C + H), (1, 0, C + H)), bottom_groove_y(+1), True,
     ("neither", "neither", 2, 2, 2, 2, True, False)),
    ("VV saddle / monkey saddle", fan_vertex(SADDLE), fan_vertex(MONKEY), v((0, 0, C)),
     v(CENTRE_BOTTOM), True, ("neither", "neither", 2, 3, 2, 3, True, False)),
]


def feature_id(poly, spec):
    if spec[0] == "v":
        return vertex_at(poly, spec[1])
    if spec[0] == "e":
        return edge_between(poly, spec[1], spec[2])
    return face_at(poly, spec[1])


def spec_point(poly, spec, other):
    """Contact point of a spec: the vertex, or the foot of ``other`` on the edge/face."""
    if spec[0] == "v":
        return np.asarray(spec[1], float)
    if spec[0] == "f":
        return np.asarray(spec[1], float)
    a, b = (np.asarray(p, float) for p in spec[1:])
    t = (other - a) @ (b - a) / ((b - a) @ (b - a))
    return a + t * (b - a)


@pytest.mark.parametrize("entry", CATALOG, ids=[c[0] for c in CATALOG])
def test_catalog(entry):
    name, top, bottom, spec1, spec2, is_node, expected = entry
    poly = block(top, bottom)
    x, y = feature_id(poly, spec1), feature_id(poly, spec2)
    if is_node:
        p1, p2 = node_points(poly, x, y)
    else:
        p1 = spec_point(poly, spec1, np.zeros(3))
        p2 = spec_point(poly, spec2, p1)
    # every catalog grasp line is the z axis or parallel to it
    assert np.allclose((p2 - p1)[:2], 0.0, atol=1e-12)
    got = classify(poly, x, y, p1, p2)
    assert (got.free, got.contact, got.m1.components, got.m2.components,
            got.m1_surface.components, got.m2_surface.components,
            got.regular, got.plateau) == expected
    # the fingers are identical: swapping them swaps the regions
    swapped = classify(poly, y, x, p2, p1)
    assert (swapped.m1, swapped.m2, swapped.m1_surface, swapped.m2_surface) == \
        (got.m2, got.m1, got.m2_surface, got.m1_surface)
    assert (swapped.free, swapped.contact, swapped.regular) == (got.free, got.contact, got.regular)


def test_catalog_minima_are_local_minima_of_g():
    # the contact-space class agrees with the graph: a Fig. 6 node without
    # parallel features is a strict local minimum of d on G, a Fig. 7 node
    # is not (it has lower neighbours)
    for name, top, bottom, spec1, spec2, is_node, expected in CATALOG:
        if not is_node or expected[7]:
            continue
        poly = block(top, bottom)
        graph = CagingGraph(poly)
        key = graph.key(feature_id(poly, spec1), feature_id(poly, spec2))
        d0 = graph.record(key).d
        _, d = graph.neighbours(key)
        assert (d.min() > d0) == (expected[1] == "immobilizing"), name


def test_topology_and_theorem1():
    assert [Topology(k).kind for k in (0, 1, 2, 5)] == ["empty", "connected", "disconnected",
                                                        "disconnected"]
    empty, one, two = Topology(0), Topology(1), Topology(2)
    assert theorem1(empty, empty) == "immobilizing"
    assert theorem1(empty, two) == theorem1(two, empty) == "puncture"
    assert theorem1(empty, one) == theorem1(one, two) == theorem1(two, two) == "neither"


# ------------------------------------------------------------- link loops
def test_local_link_shapes_and_orientation():
    poly = block(pit(), groove("x", +1))
    apex = vertex_at(poly, APEX_TOP)
    loop = local_link(poly, apex, APEX_TOP)
    assert isinstance(loop, LinkLoop) and loop.kind == VERTEX
    # 8 fan faces, each spanning at most 90 degrees at the apex: one arc each
    assert loop.directions.shape == (8, 3)
    assert np.allclose(np.linalg.norm(loop.directions, axis=1), 1.0)
    # free side on the left: the pole of each arc is the outward normal of its face
    poles = np.cross(loop.directions, np.roll(loop.directions, -1, axis=0))
    assert (np.einsum("ij,ij->i", poles, poly.face_normals[loop.faces]) > 0).all()
    # the apex directions all rise (outward) at the same slope
    assert np.allclose(loop.directions[:, 2] > 0, True)

    keel = bottom_groove_x(+1)
    eid = feature_id(poly, keel)
    edge_loop = local_link(poly, eid, (0.2, 0.0, -C - H))
    assert edge_loop.kind == EDGE and edge_loop.directions.shape == (4, 3)
    assert np.allclose(np.abs(edge_loop.directions[[0, 2], 0]), 1.0)       # +-e
    assert np.allclose(edge_loop.directions[0], -edge_loop.directions[2])
    poles = np.cross(edge_loop.directions, np.roll(edge_loop.directions, -1, axis=0))
    assert (np.einsum("ij,ij->i", poles, poly.face_normals[edge_loop.faces]) > 0).all()

    fid = poly.n_vertices + poly.n_edges
    centroid = poly.vertices[poly.faces[0]].mean(axis=0)
    face_loop = local_link(poly, fid, centroid)
    assert face_loop.kind == FACE
    assert np.allclose(face_loop.directions @ poly.face_normals[0], 0.0)

    # face angles above 90 degrees are split: the apex of a flat tetrahedron
    # has three faces of ~120 degrees, so six loop vertices
    base = [(1, 0, 0), (-0.5, 0.8660254, 0), (-0.5, -0.8660254, 0)]
    tetra = Polyhedron.from_trimesh(trimesh.convex.convex_hull(base + [(0, 0, 0.05)]))
    top = vertex_at(tetra, (0, 0, 0.05))
    wide = local_link(tetra, top, (0, 0, 0.05))
    assert len(wide.directions) == 6
    poles = np.cross(wide.directions, np.roll(wide.directions, -1, axis=0))
    assert (np.einsum("ij,ij->i", poles, tetra.face_normals[wide.faces]) > 0).all()


def test_errors():
    poly = block(pit(), pit())
    apex = vertex_at(poly, APEX_TOP)
    with pytest.raises(CagePlannerError, match="coincide"):
        classify(poly, apex, apex, APEX_TOP, APEX_TOP)
    with pytest.raises(CagePlannerError, match="from vertex"):
        local_link(poly, apex, (0.0, 0.0, 0.0))
    with pytest.raises(CagePlannerError, match="finite"):
        classify(poly, apex, 0, (np.nan, 0, 0), poly.vertices[0])
    with pytest.raises(CagePlannerError, match="outside"):
        local_link(poly, poly.n_features, APEX_TOP)
    graph = CagingGraph(poly)
    with pytest.raises(CagePlannerError):
        classify_node(graph, graph.key(apex, apex))


# ------------------------------------------------------------ bundled meshes
def bundled(name):
    return Polyhedron.from_trimesh(bundled_meshes.load(name))


def test_bundled_immobilizing_grasps_are_true():
    # crossed_grooves: the valley-line EE node; pocket_block: the apex VV node
    for name, expected_type in (("crossed_grooves", "edge-edge"),
                                ("pocket_block", "vertex-vertex")):
        poly = bundled(name)
        graph = CagingGraph(poly)
        ranked = find_immobilizing_grasps(poly)
        best = min(ranked, key=lambda r: r.grasp.distance)
        assert best.grasp.contact_type == expected_type
        got = classify_node(graph, best.grasp.node)
        assert (got.free, got.contact, got.regular, got.plateau) == \
            ("immobilizing", "immobilizing", True, False)
        assert not got.false_immobilizing


def test_convex_generic_has_no_immobilizing_vv_node():
    poly = bundled("convex_generic")
    graph = CagingGraph(poly)
    classes = Counter()
    for u in range(poly.n_vertices):
        for w in range(u + 1, poly.n_vertices):
            got = classify_node(graph, graph.key(u, w))
            classes[got.contact] += 1
            # convex: the free space at a vertex is the complement of a convex
            # cone, so M_i and M_i' have the same topology
            assert got.m1.components == got.m1_surface.components
    assert classes["immobilizing"] == 0
    assert set(classes) <= {"neither", "puncture"}


def test_ring_has_a_false_immobilizing_grasp():
    # The ring's contact-space minimum across the hole (d ~= 9.6 cm): finger 1
    # on an edge of the inner equator, the grasp line leaving it through the
    # hole (free), finger 2 on the far outer side. Locally on the surface the
    # inner edge is a minimum (the major circle is a 12-gon, so moving along
    # the edge raises d), but in free space finger 1 can move towards finger 2.
    poly = bundled("ring")
    graph = CagingGraph(poly)
    ranked = find_immobilizing_grasps(poly, tunnels=False, min_depth=0.0)  # every minimum
    across = [r for r in ranked if r.grasp.distance > 0.08]
    assert len(across) == 1
    got = classify_node(graph, across[0].grasp.node)
    assert got.contact == "immobilizing" and got.free == "neither"
    assert got.false_immobilizing and not got.regular
    inside = [r for r in ranked if r.grasp.distance < 0.08]
    assert inside and all(classify_node(graph, r.grasp.node).free == "immobilizing"
                          for r in inside)
    # with classification on, the enumeration keeps exactly the true ones
    true_ones = find_immobilizing_grasps(poly, min_depth=0.0)
    assert {r.grasp.node for r in true_ones} == {r.grasp.node for r in inside}


def test_paper_implications_on_all_nodes():
    # Section IX.B: M_i empty => M_i' empty; M_i disconnected => M_i'
    # disconnected; regular contacts have equal counts; false classes only
    # take the two forms of IX.C and IX.D
    # (all nodes of the two blocks, a random part of the others)
    rng = np.random.default_rng(5)
    for name in ("crossed_grooves", "pocket_block", "convex_generic", "ring"):
        poly = bundled(name)
        graph = CagingGraph(poly)
        keys, d = graph.all_nodes()
        keys = keys[d > 0]
        if name in ("convex_generic", "ring"):
            keys = rng.choice(keys, size=250, replace=False)
        strict_minima = []
        for key in keys.tolist():
            got = classify_node(graph, key)
            if got.free == "immobilizing" and not got.plateau:
                strict_minima.append(graph.record(key))
            for m, s in ((got.m1, got.m1_surface), (got.m2, got.m2_surface)):
                assert m.kind != "empty" or s.kind == "empty"
                assert m.kind != "disconnected" or s.kind == "disconnected"
                assert s.components >= m.components or s.components == 0
            if got.regular:
                assert (got.m1, got.m2) == (got.m1_surface, got.m2_surface)
                assert got.free == got.contact
            if got.free != got.contact:
                assert got.false_immobilizing or got.false_puncture
        if name in ("crossed_grooves", "pocket_block"):
            # Theorem 1 without parallel features finds exactly the grasp derived
            # by hand (bundled_meshes notes); the other "immobilizing" nodes are
            # plateaus of flat edges on parallel opposite faces
            assert len(strict_minima) == 1
            a, b = strict_minima[0].p1, strict_minima[0].p2
            expected = ({(0.0, 0.0, 0.010), (0.0, 0.0, -0.012)} if name == "crossed_grooves"
                        else {(0.0, 0.0, 0.010), (0.0, 0.0, -0.014)})
            assert {tuple(np.round(a, 9) + 0.0), tuple(np.round(b, 9) + 0.0)} == expected


# ----------------------------------------------- false grasps (Section IX.C-D)
#: a C-shaped prism: two jaws (z in [1, 2] and [-2, -1]) joined at x in [-2, -1]
C_SHAPE = [(-2, -2), (2, -2), (2, -1), (-1, -1), (-1, 1), (2, 1), (2, 2), (-2, 2)]
LOWER_INNER, UPPER_INNER = 2, 4          # polygon edges of the jaws' inner faces
LOWER_T, UPPER_T = 0.4, 0.6              # bumps centred at x = 0.8 on either inner face


NOTCHED = [(-2, -2), (2, -2), (2, -1), (1.1, -1), (0.8, -1.25), (0.5, -1), (-1, -1),
           (-1, 1), (2, 1), (2, 2), (-2, 2)]      # a V-groove along y at x = 0.8 below


def two_bumps():
    return extruded(C_SHAPE, bumps=[(LOWER_INNER, LOWER_T, 0.3, 0.25),
                                    (UPPER_INNER, UPPER_T, 0.3, 0.25)])


def bump_over_flat():
    return extruded(C_SHAPE, bumps=[(UPPER_INNER, UPPER_T, 0.3, 0.25)])


def bump_over_groove():
    return extruded(NOTCHED, bumps=[(7, UPPER_T, 0.3, 0.25)])


def test_false_immobilizing_bumps_facing_across_a_gap():
    # Two pyramids on the jaws' inner faces point at each other across the
    # gap: material above finger 1 and below finger 2, not between them. On
    # the surface each apex is a minimum of the distance to the other (the
    # pyramid walls lead away), so contact space has an isolated minimum; in
    # free space each finger can move straight towards the other.
    poly = two_bumps()
    x = vertex_at(poly, (0.8, 0.0, 1.0 - 0.25))
    y = vertex_at(poly, (0.8, 0.0, -1.0 + 0.25))
    p1, p2 = node_points(poly, x, y)
    got = classify(poly, x, y, p1, p2)
    assert (got.contact, got.free, got.regular) == ("immobilizing", "neither", False)
    assert (got.m1.kind, got.m2.kind) == ("connected", "connected")
    assert (got.m1_surface.kind, got.m2_surface.kind) == ("empty", "empty")
    assert got.false_immobilizing and not got.false_puncture
    graph = CagingGraph(poly)
    key = graph.key(x, y)
    assert graph.neighbours(key)[1].min() > graph.record(key).d   # a minimum of G


def test_false_immobilizing_bump_over_flat_face():
    # the VF variant: a bump apex over the lower jaw's flat inner face
    poly = bump_over_flat()
    x = vertex_at(poly, (0.8, 0.0, 0.75))
    y = face_at(poly, (0.8, 0.0, -1.0))
    p1, p2 = node_points(poly, x, y)
    got = classify(poly, x, y, p1, p2)
    assert (got.contact, got.free, got.regular) == ("immobilizing", "neither", False)
    # the flat face's loop is the equator and the free side is towards finger 1
    assert (got.m2.components, got.m2_surface.components) == (1, 0)


def test_false_puncture_bump_over_a_valley():
    # The lower jaw's inner face has a V-groove along y under the bump. On the
    # surface the valley edge is a saddle of the distance to the apex (the
    # walls lead both ways towards it: M2' = 2), so contact space sees a
    # puncture; in free space the groove between its walls is one connected
    # region (M2 = 1): a false puncture (Section IX.D).
    poly = bump_over_groove()
    x = vertex_at(poly, (0.8, 0.0, 0.75))
    y = edge_between(poly, (0.8, -1.0, -1.25), (0.8, 1.0, -1.25))
    p1, p2 = node_points(poly, x, y)
    got = classify(poly, x, y, p1, p2)
    assert (got.contact, got.free, got.regular) == ("puncture", "neither", False)
    assert (got.m2.components, got.m2_surface.components) == (1, 2)
    assert got.false_puncture and not got.false_immobilizing


# --------------------------------------------------- sampling cross-check
def _fibonacci(n):
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    r = np.sqrt(1.0 - z * z)
    phi = k * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _winding(tri, q):
    """Generalised winding number of triangles (k, 3, 3) at points q (n, 3).

    Van Oosterom-Strackee solid angles, summed over the triangles / 4 pi
    (written out per coordinate: this is the test's hot loop).
    """
    a, b, c = ([tri[None, :, i, j] - q[:, j, None] for j in range(3)] for i in range(3))
    la, lb, lc = (np.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]) for x in (a, b, c))
    bc = (b[1] * c[2] - b[2] * c[1], b[2] * c[0] - b[0] * c[2], b[0] * c[1] - b[1] * c[0])
    num = a[0] * bc[0] + a[1] * bc[1] + a[2] * bc[2]

    def dot(x, y):
        return x[0] * y[0] + x[1] * y[1] + x[2] * y[2]

    den = la * lb * lc + dot(a, b) * lc + dot(a, c) * lb + dot(b, c) * la
    return (2.0 * np.arctan2(num, den)).sum(axis=1) / (4.0 * np.pi)


class LocalSolid:
    """Inside/outside of B near a contact, from the incident faces only.

    Near p (at distance delta, far below the size of the star), the star of
    the contact feature separates a small ball into B and free space; the
    winding number of the star's triangles jumps by exactly 1 across it
    (larger on the inner side of the outward faces) and is nearly constant
    on each side. A reference point just outside the middle of one incident
    face fixes the free value. Nothing here uses the link loop.
    """

    def __init__(self, poly, fid, p):
        self.p = np.asarray(p, float)
        self.faces = triangles_at(poly, fid, self.p)       # triangles: geometry only
        self.tri = poly.vertices[poly.faces[self.faces]]
        # delta: far below the distance from p to every feature not containing p
        others = np.flatnonzero(~np.isin(np.arange(len(poly.faces)), self.faces))
        far = trimesh.triangles.closest_point(
            poly.vertices[poly.faces[others]], np.repeat([self.p], len(others), axis=0))
        gaps = [np.linalg.norm(far - self.p, axis=1).min()]
        for t in self.tri:
            for i in range(3):
                a, b = t[i], t[(i + 1) % 3]
                s = np.clip((self.p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
                gap = np.linalg.norm(self.p - (a + s * (b - a)))
                if gap > 1e-9 * poly.scale:
                    gaps.append(gap)
        self.delta = 1e-3 * min(gaps)
        self.degenerate = min(gaps) < 1e-4 * poly.scale
        target = self.tri[0].mean(axis=0)
        if np.linalg.norm(target - self.p) < 1e-3 * poly.scale:      # a foot at the centroid
            target = 0.5 * (target + self.tri[0][0])
        towards = (target - self.p) / np.linalg.norm(target - self.p)
        t = self.tri[0]
        normal = np.cross(t[1] - t[0], t[2] - t[0])
        normal /= np.linalg.norm(normal)
        reference = self.p + self.delta * (towards + 1e-3 * normal)
        self.free_value = _winding(self.tri, reference[None])[0]

    def solid(self, directions):
        w = _winding(self.tri, self.p + self.delta * directions)
        return w > self.free_value + 0.5


MIN_COMPONENT = 10   # samples; smaller pieces are below the resolution (see below)


def sampled_components(solid, z, n, cap):
    """Components of the free directions with ``v . z > cap`` (kNN graph).

    Free samples are linked when within 1.5 sample spacings and their
    midpoint is free too. Pieces of fewer than MIN_COMPONENT samples are
    dropped: they are the tips of a region pinched by the cap boundary
    (a crescent between E_i and a face tilted by a few degrees ends in
    single samples narrower than the spacing), not components; a real
    component that small is thinner than the sampling.
    """
    v = _fibonacci(n)
    v = v[v @ z > cap]
    free = ~solid.solid(v)
    v = v[free]
    if not len(v):
        return 0
    spacing = np.sqrt(4.0 * np.pi / n)
    pairs = cKDTree(v).query_pairs(1.5 * spacing, output_type="ndarray")
    if len(pairs):
        mid = v[pairs[:, 0]] + v[pairs[:, 1]]
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        pairs = pairs[~solid.solid(mid)]
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])) if len(pairs)
                       else ([], ([], [])), shape=(len(v), len(v)))
    _, label = connected_components(graph, directed=False)
    return int((np.bincount(label) >= MIN_COMPONENT).sum())


def sampled_surface_components(poly, fid, p, z, cap, per_face=400):
    """Components of the surface directions with ``v . z > cap``.

    Directions inside each incident face's angular sector at p (from the
    triangle's corners alone), linked when within a small angle.
    """
    dirs = []
    kind = int(poly.feature_kind(fid))
    for face in triangles_at(poly, fid, p):
        tri = poly.vertices[poly.faces[face]]
        if kind == VERTEX:
            corner = np.flatnonzero(poly.faces[face] == fid)[0]
            a, b = tri[(corner + 1) % 3] - p, tri[(corner + 2) % 3] - p
            a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
            theta = np.arccos(np.clip(a @ b, -1.0, 1.0))      # < pi: a triangle's angle
            s = np.linspace(0.0, 1.0, per_face)[:, None]
            d = (np.sin((1 - s) * theta) * a + np.sin(s * theta) * b) / np.sin(theta)  # slerp
        else:
            # every direction in the face plane from p, kept if p + eps d is in the face
            normal = np.cross(tri[1] - tri[0], tri[2] - tri[0])
            normal /= np.linalg.norm(normal)
            t1 = tri[1] - tri[0]
            t1 /= np.linalg.norm(t1)
            t2 = np.cross(normal, t1)
            ang = np.linspace(0.0, 2.0 * np.pi, 4 * per_face, endpoint=False)[:, None]
            d = np.cos(ang) * t1 + np.sin(ang) * t2
            eps = 1e-6 * poly.scale
            bary = trimesh.triangles.points_to_barycentric(
                np.repeat([tri], len(d), axis=0), p + eps * d)
            d = d[(bary > -1e-9).all(axis=1)]
        dirs.append(d / np.linalg.norm(d, axis=1, keepdims=True))
    dirs = np.concatenate(dirs)
    dirs = dirs[dirs @ z > cap]
    if not len(dirs):
        return 0
    pairs = cKDTree(dirs).query_pairs(0.05, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])) if len(pairs)
                       else ([], ([], [])), shape=(len(dirs), len(dirs)))
    return connected_components(graph, directed=False)[0]


def structural_heights(poly, fid, p, z):
    """Heights of the directions that shape the link: incident edges (vertex),
    +-e and the in-face perpendiculars (edge), the plane's steepest (face)."""
    kind = int(poly.feature_kind(fid))
    if kind == FACE:
        n = poly.face_normals[poly.local_index(fid)]
        return np.array([np.linalg.norm(np.cross(n, z))])
    if kind == VERTEX:
        nbr = {int(w) for edge in poly.edges if fid in edge for w in edge} - {fid}
        d = poly.vertices[sorted(nbr)] - p
        return d @ z / np.linalg.norm(d, axis=1)
    a, b = poly.vertices[poly.edges[poly.local_index(fid)]]
    along = (b - a) / np.linalg.norm(b - a)
    out = [along @ z, -along @ z]
    for face in poly.incident_faces(fid):
        tri = poly.vertices[poly.faces[face]]
        third = tri[np.argmax(np.linalg.norm(np.cross(tri - a, along), axis=1))] - a
        third -= (third @ along) * along
        out.append(third @ z / np.linalg.norm(third))
    return np.array(out)


def jittered(name, amount, seed):
    mesh = bundled_meshes.load(name)
    rng = np.random.default_rng(seed)
    vertices = mesh.vertices + amount * mesh.scale * rng.uniform(-1, 1, mesh.vertices.shape)
    return Polyhedron.from_arrays(vertices, mesh.faces)


def bumpy_sphere(seed):
    sphere = trimesh.creation.icosphere(1)
    rng = np.random.default_rng(seed)
    radius = 1.0 + 0.25 * rng.uniform(-1, 1, len(sphere.vertices))
    return Polyhedron.from_arrays(sphere.vertices * radius[:, None], sphere.faces)


def _keys(*pairs):
    """Extra nodes to check on a mesh: feature specs -> keys."""
    def pick(poly):
        graph = CagingGraph(poly)
        return [graph.key(a(poly), b(poly)) for a, b in pairs]
    return pick


def _vertex(point):
    return lambda poly: vertex_at(poly, point)


SAMPLED_MESHES = {
    # name: (mesh, extra nodes beyond the random ones: the catalog's special
    # contacts -- monkey saddle, false immobilizing and false puncture)
    "pocket_block": (lambda: bundled("pocket_block"), None),
    "crossed_grooves": (lambda: bundled("crossed_grooves"), None),
    "convex_generic": (lambda: bundled("convex_generic"), None),
    "ring": (lambda: bundled("ring"), None),
    "pocket_block_jittered": (lambda: jittered("pocket_block", 0.01, 1), None),
    "bumpy_sphere": (lambda: bumpy_sphere(2), None),
    "monkey_block": (lambda: block(pit(), fan_vertex(MONKEY)),
                     _keys((_vertex(APEX_TOP), _vertex(CENTRE_BOTTOM)))),
    "two_bumps": (two_bumps, _keys((_vertex((0.8, 0.0, 0.75)), _vertex((0.8, 0.0, -0.75))))),
    "bump_over_groove": (bump_over_groove, _keys(
        (_vertex((0.8, 0.0, 0.75)),
         lambda poly: edge_between(poly, (0.8, -1.0, -1.25), (0.8, 1.0, -1.25))))),
}

CAP = 0.05        # sampled cap: v . z > CAP (the exact count is for v . z > 0)
BAND = 0.2        # skip contacts with a shaping direction at height in (tau, BAND)


def test_sampling_reference_agrees(record_property):
    rng = np.random.default_rng(7)
    checked = agreed = skipped_band = skipped_unresolved = skipped_degenerate = 0
    mismatches = []
    seen = Counter()               # exact (|M|, |M'|) of the contacts checked
    for name, (make, extra) in SAMPLED_MESHES.items():
        poly = make()
        graph = CagingGraph(poly)
        keys, d = graph.all_nodes()
        keys = keys[d > 1e-3 * poly.scale]
        # a few nodes of each type (VV, VE, VF, EE) per mesh
        x, y = np.divmod(keys, poly.n_features)
        types = 3 * poly.feature_kind(x) + poly.feature_kind(y)
        pick = []
        for t in np.unique(types):
            pool = keys[types == t]
            pick += rng.choice(pool, size=min(2, len(pool)), replace=False).tolist()
        if extra is not None:
            pick += extra(poly)
        for key in pick:
            rec = graph.record(key)
            got = classify_node(graph, key)
            z1 = (rec.p2 - rec.p1) / rec.d
            for fid, p, z, m, s in ((rec.x, rec.p1, z1, got.m1, got.m1_surface),
                                    (rec.y, rec.p2, -z1, got.m2, got.m2_surface)):
                heights = structural_heights(poly, fid, p, z)
                if np.any((heights > poly.tol.parallel) & (heights < BAND)):
                    skipped_band += 1
                    continue
                solid = LocalSolid(poly, fid, p)
                if solid.degenerate:
                    skipped_degenerate += 1
                    continue
                coarse = sampled_components(solid, z, 5000, CAP)
                fine = sampled_components(solid, z, 14000, CAP)
                if coarse != fine:
                    skipped_unresolved += 1
                    continue
                surface_count = sampled_surface_components(poly, fid, p, z, CAP)
                checked += 1
                seen[(m.components, s.components)] += 1
                if (fine, surface_count) == (m.components, s.components):
                    agreed += 1
                else:
                    mismatches.append((name, rec.node_type, poly.feature_label(fid),
                                       (fine, surface_count), (m.components, s.components)))
    summary = (f"checked {checked}, agreed {agreed}, skipped: band {skipped_band}, "
               f"unresolved {skipped_unresolved}, degenerate {skipped_degenerate}; "
               f"(|M|, |M'|) checked: {dict(sorted(seen.items()))}")
    record_property("sampling", summary)
    print(summary)
    assert not mismatches, (summary, mismatches)
    assert checked >= 40
    # the check covers every topology: empty, connected, disconnected, and
    # contacts whose M and M' differ (irregular ones)
    assert {0, 1, 2, 3} <= {m for m, _ in seen}
    assert {(1, 0), (1, 2)} <= set(seen)


# ------------------------------------------------------------- invariance
def test_invariant_under_similarity_transforms():
    rng = np.random.default_rng(11)
    for name in ("pocket_block", "crossed_grooves", "ring"):
        poly = bundled(name)
        graph = CagingGraph(poly)
        keys, d = graph.all_nodes()
        keys = rng.choice(keys[d > 0], size=60, replace=False)
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        if np.linalg.det(q) < 0:
            q[:, 0] = -q[:, 0]               # a rotation: no mirroring
        for scale in (1e-3, 250.0):
            matrix = np.eye(4)
            matrix[:3, :3] = scale * q
            matrix[:3, 3] = rng.normal(size=3) * 10.0 * scale
            moved = poly.transformed(matrix)
            moved_graph = CagingGraph(moved)
            for key in keys.tolist():
                try:
                    moved_graph.record(key)
                except ValueError:
                    continue                 # a foot at the interior tolerance
                assert classify_node(moved_graph, key) == classify_node(graph, key), (name, key)


def test_node_class_properties():
    zero, one, two = Topology(0), Topology(1), Topology(2)
    fake = NodeClass("neither", "immobilizing", one, zero, zero, zero, False)
    assert fake.false_immobilizing and not fake.false_puncture
    fake = NodeClass("neither", "puncture", one, zero, two, zero, False)
    assert fake.false_puncture and not fake.false_immobilizing
    true = NodeClass("puncture", "puncture", two, zero, two, zero, True)
    assert not true.false_puncture and not true.false_immobilizing
