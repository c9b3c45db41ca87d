"""Tests of the brute-force sigma_max reference on hand-derived cases.

The reference (``reference_bruteforce``) certifies
``sigma* in [sigma_max - resolution, sigma_max]``; every hand value below must
lie in that interval.  Two general facts are used in the derivations:

* ``sigma* >= d(start)``: every path starts at the start.
* A path exhibited by hand with ``max d = c`` proves ``sigma* <= c``.
"""

import heapq

import numpy as np
import pytest
import trimesh

from support.reference_bruteforce import (
    _bottleneck,
    build_reference_mesh,
    reference_sigma_max,
)

EPS = 1e-12


def assert_brackets(result, exact):
    """The certified interval of ``result`` contains the hand value."""
    assert result.lower_bound - EPS <= exact <= result.sigma_max + EPS
    assert result.resolution == pytest.approx(
        2.0 * result.edge_length / np.sqrt(3.0) + 2.0 * result.snap_distance, abs=1e-15
    )


# ------------------------------------------------------------------- shapes
def regular_tetrahedron():
    """Edge 2 sqrt(2), centred at the origin."""
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
    f = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    return v, f


def pit_block(a=0.85, height=1.0, depth=0.3, rim=0.5):
    """Block [-a, a]^2 x [0, H] with an inverted square pyramid in its top.

    The pit's rim is the square of half-width ``rim`` in the top face z = H,
    its apex ``(0, 0, H - depth)``.  The bottom face z = 0 is flat.
    """
    sq = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float)  # CCW
    bottom = np.column_stack([a * sq, np.zeros(4)])
    top = np.column_stack([a * sq, np.full(4, height)])
    ring = np.column_stack([rim * sq, np.full(4, height)])
    apex = [[0.0, 0.0, height - depth]]
    v = np.vstack([bottom, top, ring, apex])  # 0-3, 4-7, 8-11, 12
    f = [[0, 2, 1], [0, 3, 2]]  # bottom, facing -z
    for i in range(4):
        j = (i + 1) % 4
        f += [[i, j, 4 + j], [i, 4 + j, 4 + i]]  # side
        f += [[4 + i, 4 + j, 8 + j], [4 + i, 8 + j, 8 + i]]  # top annulus
        f += [[8 + i, 8 + j, 12]]  # pit wall
    return v, np.array(f)


def rotated(v, seed=3):
    """A fixed random rigid motion of the points ``v`` (n, 3).

    Returns the moved points, the rotation (3, 3) and the shift (3,).
    """
    rot = trimesh.transformations.random_rotation_matrix(
        rand=np.random.default_rng(seed).random(3)
    )[:3, :3]
    shift = np.array([0.3, -1.7, 2.2])
    return v @ rot.T + shift, rot, shift


def test_shapes_are_closed_volumes():
    for v, f in (regular_tetrahedron(), pit_block()):
        mesh = trimesh.Trimesh(v, f, process=False)
        assert mesh.is_watertight and mesh.is_winding_consistent
        assert mesh.volume > 0


# ------------------------------------------------------------------ box
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_box_opposite_face_centres(axis):
    # Box with extents (1.0, 1.3, 0.7); fingers at the centres of the two faces
    # normal to `axis`, distance e = extent[axis].
    # Hand value: sigma* = e.  Lower: sigma* >= d(start) = e.  Upper: slide
    # both fingers together, same velocity, along a direction w normal to
    # `axis` until they reach the edges of their faces (d stays e: the
    # difference vector is constant), onto the common adjacent face; then
    # move finger 2 on that face straight to finger 1 (d decreases to 0).
    # The graph cannot move both fingers at once, so it gets e + O(h^2).
    extents = np.array([1.0, 1.3, 0.7])
    box = trimesh.creation.box(extents)
    p1 = np.zeros(3)
    p1[axis] = -extents[axis] / 2
    res = reference_sigma_max(box.vertices, box.faces, p1, -p1, 0.25)
    assert_brackets(res, extents[axis])
    assert res.sigma_max >= extents[axis] - EPS
    assert res.snap_distance < 1e-12  # the centres lie on the diagonal edges


# ----------------------------------------------------------- tetrahedron
@pytest.mark.parametrize("max_edge", [1.0, 0.5])
def test_tetrahedron_two_vertices(max_edge):
    # Fingers at vertices A, B: sigma* = |AB| = 2 sqrt(2) = d(start), reached
    # by sliding finger 1 along AB to B (d decreases monotonically).  The
    # subdivided edge AB is a chain of graph vertices on that segment, so the
    # reference is exact, not just within the resolution.
    v, f = regular_tetrahedron()
    res = reference_sigma_max(v, f, v[0], v[1], max_edge)
    assert res.sigma_max == pytest.approx(2 * np.sqrt(2), abs=EPS)
    assert res.snap_distance == 0.0
    assert_brackets(res, 2 * np.sqrt(2))


def test_tetrahedron_vertex_and_opposite_centroid():
    # Finger 1 at vertex A, finger 2 at the centroid G of face BCD.
    # d(start) = |AG| = height = L sqrt(2/3) = 4 / sqrt(3), L = 2 sqrt(2).
    # Path: finger 1 slides from A to B along AB; d to G is convex along the
    # segment, so <= max(|AG|, |BG|) with |BG| = L / sqrt(3) < |AG|; then
    # finger 2 slides from G to B (d decreases).  So sigma* = |AG|.  G is
    # inserted into face BCD with straight edges G-B, so the graph has this
    # path exactly: the reference equals |AG|.
    v, f = regular_tetrahedron()
    g = v[1:].mean(axis=0)
    height = np.linalg.norm(v[0] - g)
    assert height == pytest.approx(4 / np.sqrt(3))
    res = reference_sigma_max(v, f, v[0], g, 0.6)
    assert res.sigma_max == pytest.approx(height, abs=EPS)
    assert_brackets(res, height)


# ------------------------------------------------------------ pit block
PIT = dict(a=0.85, height=1.0, depth=0.3, rim=0.5)


def pit_hand_value(a, height, depth, rim):
    """sigma* for finger 1 at the pit apex, finger 2 at the bottom centre.

    Start: p1 = (0, 0, H - h), p2 = (0, 0, 0), d0 = H - h (h = depth,
    r = rim).  A strict local minimum: finger 1 can only climb the pit walls,
    finger 2 can only move sideways on the bottom face.

    Lower bound sigma* >= H.  The pit P (closed) and the bottom face Q
    (closed) are disjoint, so before the fingers meet one must leave its set;
    at the first such time tau the leaver is on the boundary of its set and
    the other is still in its set:
      (i)  p1 on the rim (z = H), p2 in Q (z = 0): d >= H;
      (ii) p2 on the bottom edge (Chebyshev radius a, z = 0), p1 in P at
           Chebyshev radius rho <= r and height H - h + h rho / r:
           d^2 >= g(rho) = (a - rho)^2 + (H - h + h rho / r)^2, so
           d >= H if min over [0, r] of g is >= H^2 (checked below).
    Upper bound sigma* <= H, a path with max d = H:
      1. finger 2 slides from (0,0,0) to (r,0,0): d^2 <= r^2 + (H - h)^2,
         which is <= H^2 if r^2 <= h (2 H - h) (checked below);
      2. finger 1 climbs the pit wall centre line from the apex to the rim
         midpoint (r, 0, H): d to (r,0,0) is convex along it, ends
         sqrt(r^2 + (H - h)^2) and H;
      3. both slide together in +x to the block edge: d = H constant;
      4. finger 2 climbs the side face x = a to finger 1: d decreases to 0.
    Hence sigma* = H, strictly above d0 = H - h.
    """
    k, c0 = depth / rim, height - depth
    assert rim**2 <= depth * (2 * height - depth)
    rho = np.clip((a - k * c0) / (1 + k**2), 0.0, rim)  # minimiser of g
    assert (a - rho) ** 2 + (c0 + k * rho) ** 2 >= height**2
    return height


def pit_start():
    return np.array([0.0, 0.0, PIT["height"] - PIT["depth"]]), np.zeros(3)


@pytest.mark.parametrize("nested,max_edge", [(False, 0.3), (False, 0.22), (True, 0.35)])
def test_pit_block_sigma_above_start(nested, max_edge):
    exact = pit_hand_value(**PIT)
    v, f = pit_block(**PIT)
    p1, p2 = pit_start()
    res = reference_sigma_max(v, f, p1, p2, max_edge, nested=nested)
    assert_brackets(res, exact)
    d0 = np.linalg.norm(p1 - p2)
    # the reference sees the barrier: its value is far above d(start)
    assert res.sigma_max >= exact - EPS > d0 + 0.29


def test_convergence_nested_refinement():
    # Nested rounds: each mesh refines the previous one, so the values can
    # only decrease; each certified interval contains the hand value, so any
    # two values are within the larger resolution of each other.
    exact = pit_hand_value(**PIT)
    v, f = pit_block(**PIT)
    p1, p2 = pit_start()
    results = [reference_sigma_max(v, f, p1, p2, h, nested=True) for h in (1.4, 0.7, 0.35)]
    for coarse, fine in zip(results, results[1:]):
        assert fine.edge_length == pytest.approx(coarse.edge_length / 2)
        assert fine.sigma_max <= coarse.sigma_max + EPS
        assert abs(fine.sigma_max - coarse.sigma_max) <= max(coarse.resolution, fine.resolution)
    for res in results:
        assert_brackets(res, exact)
    # the error actually shrinks (it is O(h^2) here: staircase steps)
    errors = [r.sigma_max - exact for r in results]
    assert errors[-1] < errors[0]


# ------------------------------------------------------------ invariance
def test_rigid_motion_invariance():
    # Nested subdivision is combinatorial, so a rigid motion gives the same
    # graph up to rounding (~1e-15); the bottleneck is 1-Lipschitz in the
    # weights.  (The adaptive scheme can break ties between equally long quad
    # diagonals differently after rounding, so it is only equal to within its
    # resolution.)
    v, f = pit_block(**PIT)
    p1, p2 = pit_start()
    base = reference_sigma_max(v, f, p1, p2, 0.7, nested=True)
    v2, rot, shift = rotated(v)
    moved = reference_sigma_max(v2, f, rot @ p1 + shift, rot @ p2 + shift, 0.7, nested=True)
    assert moved.sigma_max == pytest.approx(base.sigma_max, abs=1e-9)
    assert moved.n_vertices == base.n_vertices


@pytest.mark.parametrize("nested,scale", [(True, 3.0), (False, 2.0), (False, 0.5)])
def test_scaling(nested, scale):
    # Scaling mesh, points and max_edge by s scales sigma_max by s.  For the
    # adaptive scheme s is a power of two, which is exact in floating point,
    # so every comparison inside the subdivision is the same.
    v, f = pit_block(**PIT)
    p1, p2 = pit_start()
    h = 0.6 if nested else 0.3
    base = reference_sigma_max(v, f, p1, p2, h, nested=nested)
    big = reference_sigma_max(scale * v, f, scale * p1, scale * p2, scale * h, nested=nested)
    assert big.sigma_max == pytest.approx(scale * base.sigma_max, rel=1e-9)
    assert big.resolution == pytest.approx(scale * base.resolution, rel=1e-9)


def test_finger_swap_symmetry():
    v, f = pit_block(**PIT)
    p1, p2 = pit_start()
    a = reference_sigma_max(v, f, p1, p2, 0.3)
    b = reference_sigma_max(v, f, p2, p1, 0.3)
    assert a.sigma_max == pytest.approx(b.sigma_max, abs=1e-12)


def test_coincident_start_is_an_escape():
    v, f = regular_tetrahedron()
    p = v[1:].mean(axis=0)
    res = reference_sigma_max(v, f, p, p, 1.0)
    assert res.sigma_max == pytest.approx(0.0, abs=EPS)  # only the ~1e-16 snap
    assert res.start[0] == res.start[1] == res.escape_vertex


def test_reference_mesh_contains_the_points():
    v, f = pit_block(**PIT)
    p1, p2 = pit_start()
    mesh = build_reference_mesh(v, f, p1, p2, 0.3)
    assert np.array_equal(mesh.vertices[mesh.start[0]], p1)
    assert np.array_equal(mesh.vertices[mesh.start[1]], p2)
    lengths = np.linalg.norm(
        mesh.vertices[mesh.faces[:, [1, 2, 0]]] - mesh.vertices[mesh.faces], axis=2
    )
    assert lengths.max() <= 0.3
    assert trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).is_watertight


# ----------------------------------------------------- bottleneck solver
def heap_bottleneck(n_nodes, e1, e2, w, s, targets):
    """Plain best-first (Prim order) minimax search, for comparison."""
    adj = [[] for _ in range(n_nodes)]
    for a, b, c in zip(e1, e2, w):
        adj[a].append((b, c))
        adj[b].append((a, c))
    best = {s: -1}
    heap = [(-1, s)]
    while heap:
        c, u = heapq.heappop(heap)
        if u in targets:
            return c
        for x, cw in adj[u]:
            cand = max(c, cw)
            if cand < best.get(x, np.inf):
                best[x] = cand
                heapq.heappush(heap, (cand, x))
    return None


@pytest.mark.parametrize("seed", range(6))
def test_bottleneck_matches_best_first_search(seed):
    rng = np.random.default_rng(seed)
    n, m = 60, 150
    e1, e2 = rng.integers(0, n, m), rng.integers(0, n, m)
    w = rng.integers(0, 12, m)  # many ties
    diag = np.array([1, 2, 3])
    expected = heap_bottleneck(n, e1, e2, w, 0, set(diag.tolist()))
    if expected is None:
        with pytest.raises(ValueError):
            _bottleneck(n, e1, e2, w, 0, diag)
        return
    best, reached = _bottleneck(n, e1, e2, w, 0, diag)
    assert best == expected
    for t, hit in zip(diag, reached):  # reached = targets reachable at level best
        level = heap_bottleneck(n, e1, e2, w, 0, {int(t)})
        assert hit == (level is not None and level <= best)


# ---------------------------------------------------------------- errors
@pytest.mark.parametrize(
    "mutate",
    [
        lambda v, f, p1, p2, h: (v[:, :2], f, p1, p2, h),
        lambda v, f, p1, p2, h: (np.where(v == v[0, 0], np.nan, v), f, p1, p2, h),
        lambda v, f, p1, p2, h: (v, f + 100, p1, p2, h),
        lambda v, f, p1, p2, h: (v, np.array([[0, 0, 1]]), p1, p2, h),
        lambda v, f, p1, p2, h: (v, f + 0.5, p1, p2, h),
        lambda v, f, p1, p2, h: (v, f, p1 + [0, 0, 0.01], p2, h),
        lambda v, f, p1, p2, h: (v, f, p1, [np.nan, 0, 0], h),
        lambda v, f, p1, p2, h: (v, f, p1, p2[:2], h),
        lambda v, f, p1, p2, h: (v, f, p1, p2, 0.0),
        lambda v, f, p1, p2, h: (v, f, p1, p2, -1.0),
        lambda v, f, p1, p2, h: (v, f, p1, p2, float("nan")),
        lambda v, f, p1, p2, h: (v, f, p1, p2, 1e-4),  # far too many vertices
    ],
)
def test_bad_input_raises(mutate):
    v, f = regular_tetrahedron()
    args = mutate(v, f, v[0].copy(), v[1].copy(), 0.5)
    with pytest.raises(ValueError):
        reference_sigma_max(*args)


def test_fingers_on_separate_bodies_raise():
    v, f = regular_tetrahedron()
    v2 = np.vstack([v, v + [10.0, 0, 0]])
    f2 = np.vstack([f, f + 4])
    with pytest.raises(ValueError, match="different connected components"):
        reference_sigma_max(v2, f2, v[0], v[0] + [10.0, 0, 0], 1.0)
