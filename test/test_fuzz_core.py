"""
Fuzzing the core's contract with hypothesis (issue 9, item 5).

Generated meshes (convex hulls of random points, boxes, jittered bundled
meshes, degenerate and self-intersecting ones, edges near the merge
tolerance) at random scales (1e-60 .. 1e60), rotations and offsets (1e4 ..
1e8 sizes from the origin), with requests at vertices, near vertices, on
faces, far away and NaN. The contract: either a :class:`CagePlannerError`
with a non-empty message, or a result whose every point is finite and that
agrees with the same request on the unmoved mesh (``caged`` and the
features unchanged, ``sigma_0`` and ``sigma_max`` scaled by the scale). The
unmoved mesh is the moved one mapped back, so the comparison tests the
planner, not the rounding of the moved coordinates (``check_case``).

The CI budget is ``FUZZ_EXAMPLES`` examples per test (environment variable
``CAGE_FUZZ_EXAMPLES`` raises it); ``bench/fuzz_core.py`` is the long run
with figures (cases per second, outcomes by kind, slowest case).
"""

import json
import os
from pathlib import Path

from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
import trimesh

from cage_planner.core import CagePlannerError, plan_cage, Polyhedron
from cage_planner.objects import bundled

# examples per test in CI (the whole file stays well under 30 s on 2 cores)
FUZZ_EXAMPLES = int(os.environ.get('CAGE_FUZZ_EXAMPLES', '40'))
# search pops per plan: the generated meshes are small, this only bounds a bad case
MAX_STEPS = 20_000
# the bundled meshes small enough to fuzz quickly (faces: 36, 24, 32, 144)
SMALL_BUNDLED = ('crossed_grooves', 'convex_generic', 'pocket_block', 'ring')
# log10 ranges of the issue: object scale, offset from the origin in sizes
LOG_SCALE = (-60.0, 60.0)
LOG_OFFSET = (4.0, 8.0)
# log10 of a near-vertex request's distance, in sizes (below tol.surface = 1e-6)
LOG_NEAR = (-12.0, -7.0)
# log10 of a far request's distance, in sizes (the NaN began at 1e15)
LOG_FAR = (1.0, 300.0)
# jitter of a bundled mesh's vertices, as a fraction of its size (0.05 folds it)
MAX_JITTER = 0.05
# log10 of a short edge's length, in sizes (the 1e-10 is tol.merge)
LOG_SHORT = (-11.0, -8.0)
# agreement of lengths: relative 1e-9 (tol.plateau) plus the rounding of the
# moved coordinates, ULPS ulps of the offset per unit of size
REL_TOL = 1e-9
ULPS = 64
# cases the long run (bench/fuzz_core.py --dump) found breaching the contract, fixed since
REGRESSIONS = Path(__file__).parent / 'support' / 'fuzz_regressions.json'


# ------------------------------------------------------------------ meshes
def _hull(points):
    hull = trimesh.convex.convex_hull(np.asarray(points))
    return np.array(hull.vertices), np.array(hull.faces)


coordinates = st.floats(-1.0, 1.0, allow_nan=False, width=64)
point3 = st.tuples(coordinates, coordinates, coordinates)


@st.composite
def meshes(draw):
    """Return ``(kind, vertices, faces)``, unit-sized, valid or not."""
    kind = draw(st.sampled_from(('hull', 'box', 'bundled', 'short_edge', 'collapsed',
                                 'inside_out', 'open')))
    if kind == 'box':
        extents = draw(st.tuples(*[st.floats(0.05, 1.0)] * 3))
        box = trimesh.creation.box(extents)
        return kind, np.array(box.vertices), np.array(box.faces)
    if kind == 'bundled':
        mesh = bundled.load(draw(st.sampled_from(SMALL_BUNDLED)))
        vertices = np.array(mesh.vertices)
        size = np.ptp(vertices, axis=0).max()
        jitter = draw(st.floats(0.0, MAX_JITTER))
        seed = draw(st.integers(0, 2 ** 16))
        noise = np.random.default_rng(seed).normal(size=vertices.shape)
        return kind, (vertices + jitter * size * noise) / size, np.array(mesh.faces)
    points = draw(st.lists(point3, min_size=5, max_size=12, unique=True))
    try:
        vertices, faces = _hull(points)
    except Exception:   # qhull refuses flat point sets: make a box instead
        vertices, faces = _hull(trimesh.creation.box((1, 1, 1)).vertices)
    if kind == 'short_edge' and len(vertices) > 3:
        a, b = faces[0][:2]
        length = 10.0 ** draw(st.floats(*LOG_SHORT))
        step = vertices[b] - vertices[a]
        vertices[b] = vertices[a] + length * step / np.linalg.norm(step)
    elif kind == 'collapsed':
        vertices[faces[0][1]] = vertices[faces[0][0]]
    elif kind == 'inside_out':
        faces = faces[:, ::-1]
    elif kind == 'open':
        faces = faces[1:]
    return kind, vertices, faces


@st.composite
def motions(draw):
    """Return ``(scale, rotation (3, 3), offset (3,))``: a similarity without mirroring."""
    scale = 10.0 ** draw(st.floats(*LOG_SCALE))
    angles = draw(st.tuples(*[st.floats(-np.pi, np.pi)] * 3))
    rotation = Rotation.from_euler('xyz', angles).as_matrix()
    far = draw(st.booleans())
    direction = np.array(draw(point3)) + 1e-3
    direction /= np.linalg.norm(direction)
    offset = (10.0 ** draw(st.floats(*LOG_OFFSET)) * scale * direction if far
              else np.zeros(3))
    return scale, rotation, offset


@st.composite
def requests(draw, n_vertices, n_faces):
    """Return one finger request as ``(kind, parameters)``, resolved by :func:`_resolve`."""
    kind = draw(st.sampled_from(('vertex', 'near_vertex', 'face', 'far', 'nan')))
    vertex = draw(st.integers(0, max(0, n_vertices - 1)))
    face = draw(st.integers(0, max(0, n_faces - 1)))
    weights = np.array(draw(st.tuples(*[st.floats(0.01, 1.0)] * 3)))
    direction = np.array(draw(point3)) + 1e-3
    log_far = draw(st.floats(*LOG_FAR))
    log_near = draw(st.floats(*LOG_NEAR))
    return kind, (vertex, face, weights / weights.sum(), direction / np.linalg.norm(direction),
                  log_far, log_near)


def _resolve(request, vertices, faces):
    """Request point on the unit mesh (before the motion)."""
    kind, (vertex, face, weights, direction, log_far, log_near) = request
    vertex, face = vertex % len(vertices), face % len(faces)
    if kind == 'vertex':
        return vertices[vertex]
    if kind == 'near_vertex':
        return vertices[vertex] + 10.0 ** log_near * direction
    if kind == 'face':
        return weights @ vertices[faces[face]]
    if kind == 'far':
        return vertices[vertex] + 10.0 ** log_far * direction
    return np.array([np.nan, 0.0, 0.0])


# ------------------------------------------------------------------ contract
def outcome_of(vertices, faces, p1, p2):
    """
    Plan and classify: ``('result', result)`` or ``('error', exception)``.

    Anything but a :class:`CagePlannerError` propagates (a contract breach).
    """
    try:
        poly = Polyhedron.from_arrays(vertices, faces)
        return 'result', plan_cage(poly, p1, p2, max_steps=MAX_STEPS)
    except CagePlannerError as exc:
        assert str(exc).strip(), f'{type(exc).__name__} with an empty message'
        return 'error', exc


def _points(result):
    points = [result.requested['p1'], result.requested['p2']]
    for grasp in [result.immobilizing, result.escape] + result.squeeze_path:
        if grasp is not None:
            points += [grasp.p1, grasp.p2]
    for cage in [result.initial, result.maximal] + result.intermediate:
        if cage is not None:
            points += [cage.puncture.p1, cage.puncture.p2]
    return np.array(points, dtype=np.float64)


def _summary(result, scale):
    if not result.caged:
        return False, None, None, None
    return (True, result.immobilizing.features, result.immobilizing.distance / scale,
            result.maximal.sigma / scale)


def check_case(mesh, motion, request1, request2):
    """
    Check the contract on one generated case; return its outcome label.

    The label is ``'result caged'``, ``'result free'`` or ``'<ErrorClass>:
    <message prefix>'`` (for the long run's tally).
    """
    _, vertices, faces = mesh
    scale, rotation, offset = motion
    p1, p2 = (_resolve(r, vertices, faces) for r in (request1, request2))
    with np.errstate(all='ignore'):    # the motion of a far or NaN request may overflow
        moved = [scale * (v @ rotation.T) + offset for v in (vertices, p1, p2)]
    kind, answer = outcome_of(moved[0], faces, moved[1], moved[2])
    # the unmoved case is the moved one mapped back: the motion's rounding of
    # the input (up to 1e-8 of the size at 1e8 sizes away) changes the mesh
    # itself, and a mesh within that of a tolerance may rightly flip
    with np.errstate(all='ignore'):
        vertices, p1, p2 = (((v - offset) @ rotation) / scale for v in moved)
    base_kind, base = outcome_of(vertices, faces, p1, p2)
    assert kind == base_kind, (f'frame-dependent outcome: {kind} moved, {base_kind} unmoved',
                               answer if kind == 'error' else base)
    if kind == 'error':
        assert type(answer) is type(base), (answer, base)
        return f'{type(answer).__name__}: {answer}'
    assert np.isfinite(_points(answer)).all()
    got, want = _summary(answer, scale), _summary(base, 1.0)
    assert got[:2] == want[:2], (got, want)
    if want[0]:
        atol = ULPS * np.spacing(np.abs(offset).max() / scale + 1.0)
        assert got[2:] == pytest.approx(want[2:], rel=REL_TOL, abs=atol)
    return 'result caged' if want[0] else 'result free'


def encode_case(case, note='') -> dict:
    """Return a generated case as JSON-ready data, floats bit-exact (``float.hex``)."""
    (kind, vertices, faces), (scale, rotation, offset), *asked = case

    def floats(values):
        return [float(v).hex() for v in np.ravel(values)]

    return {'note': note, 'mesh': kind, 'vertices': floats(vertices),
            'faces': np.asarray(faces).ravel().tolist(), 'scale': float(scale).hex(),
            'rotation': floats(rotation), 'offset': floats(offset),
            'requests': [[r_kind, int(vertex), int(face), floats(weights), floats(direction),
                          float(log_far).hex(), float(log_near).hex()]
                         for r_kind, (vertex, face, weights, direction, log_far, log_near)
                         in asked]}


def decode_case(data) -> tuple:
    """Return the case :func:`encode_case` encoded, for :func:`check_case`."""
    def floats(values, shape):
        return np.array([float.fromhex(v) for v in values]).reshape(shape)

    asked = [(r_kind, (vertex, face, floats(weights, 3), floats(direction, 3),
                       float.fromhex(log_far), float.fromhex(log_near)))
             for r_kind, vertex, face, weights, direction, log_far, log_near
             in data['requests']]
    return ((data['mesh'], floats(data['vertices'], (-1, 3)),
             np.array(data['faces'], dtype=np.int64).reshape(-1, 3)),
            (float.fromhex(data['scale']), floats(data['rotation'], (3, 3)),
             floats(data['offset'], 3)), *asked)


@st.composite
def cases(draw):
    mesh = draw(meshes())
    n_vertices, n_faces = len(mesh[1]), len(mesh[2])
    return (mesh, draw(motions()), draw(requests(n_vertices, n_faces)),
            draw(requests(n_vertices, n_faces)))


FUZZ = settings(max_examples=FUZZ_EXAMPLES, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@FUZZ
@given(cases())
def test_contract(case):
    check_case(*case)


@FUZZ
@given(st.sampled_from(SMALL_BUNDLED), motions(), st.integers(0, 2 ** 16))
def test_on_surface_grasps_of_bundled_meshes(name, motion, seed):
    # two vertices or face points of a valid mesh: always a finite result
    mesh = bundled.load(name)
    vertices = np.array(mesh.vertices) / np.ptp(mesh.vertices, axis=0).max()
    rng = np.random.default_rng(seed)
    picks = []
    for _ in range(2):
        if rng.random() < 0.5:
            picks.append(('vertex', (int(rng.integers(len(vertices))), 0, np.ones(3) / 3,
                                     np.ones(3), 0.0, 0.0)))
        else:
            weights = rng.random(3) + 0.01
            picks.append(('face', (0, int(rng.integers(len(mesh.faces))), weights / weights.sum(),
                                   np.ones(3), 0.0, 0.0)))
    label = check_case(('bundled', vertices, np.array(mesh.faces)), motion, *picks)
    assert label.startswith('result')


def _regressions():
    return json.loads(REGRESSIONS.read_text())


@pytest.mark.parametrize('data', _regressions(), ids=lambda data: data['note'])
def test_long_run_regressions(data):
    # each case breached the contract once (the note says how and why), and
    # is a plain check_case of the fuzz's own strategies, replayed bit-exact
    check_case(*decode_case(data))
