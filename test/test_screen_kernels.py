"""The compiled first-order screen gives the numpy screen's answers, bit for bit.

``immobilizing.iter_screened`` runs in numpy (the reference) or in the numba
loops of ``core/screen_kernels.py``: the screened keys, their openings (float
bits) and their order must be equal, pruned and not, in blocks of any size,
on the bundled meshes in both face models (polygon faces merged, and the
triangle model), seeded perturbations of them, tunnel brackets, random hulls,
near-degenerate meshes (slivers, near-parallel edges, sub-ulp jitter) and at
tiny and huge sizes. The deadline and the caller's ``check()`` are honoured
between blocks of rows, and ``engine='auto'`` picks as documented.
"""

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from cage_planner.core import find_immobilizing_grasps, immobilizing, Polyhedron
from cage_planner.core import SearchLimitError
from cage_planner.objects import bundled
from cage_planner.objects.test_solids import c_bracket, pit_bracket

kernels = pytest.importorskip('cage_planner.core.screen_kernels',
                              reason='numba is not installed')

ROOT = Path(__file__).resolve().parents[1]


def _bumpy(subdivisions, seed, amplitude=0.02):
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    radius = 1 + np.random.default_rng(seed).uniform(-amplitude, amplitude, len(mesh.vertices))
    return mesh.vertices * radius[:, None], mesh.faces


def _hull(seed, count=40):
    points = np.random.default_rng(seed).normal(size=(count, 3))
    hull = trimesh.convex.convex_hull(points)
    return hull.vertices, hull.faces


def _sliver_box():
    """A box with near-coplanar, near-parallel dents: slivers and near-ties everywhere."""
    mesh = trimesh.creation.box(extents=(0.04, 0.03, 0.02))
    mesh = mesh.subdivide().subdivide()
    vertices = np.array(mesh.vertices)
    rng = np.random.default_rng(7)
    vertices += rng.uniform(-1e-9, 1e-9, vertices.shape)   # 1e-9 of a 4 cm box
    return vertices, mesh.faces


def _pit_box(rotation_seed=None):
    """
    A box whose top has a pyramidal pit: the pit's bottom vertex over the bottom face.

    The bottom face is one quad in the polygon model, so the pit vertex and its
    foot inside that quad are a VF node on a face of four corners that the
    screen keeps (a minimum: every edge at the vertex climbs). Optionally in a
    seeded random orientation (no exact coordinates).
    """
    vertices = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                         [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1], [0.45, 0.55, 0.8]])
    faces = np.array([[0, 2, 1], [0, 3, 2],                       # bottom
                      [0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5],  # sides
                      [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7],
                      [4, 5, 8], [5, 6, 8], [6, 7, 8], [7, 4, 8]])  # the pit
    if rotation_seed is not None:
        rotation, _ = np.linalg.qr(np.random.default_rng(rotation_seed).normal(size=(3, 3)))
        vertices = vertices @ rotation.T * 0.03 + 0.1
    return vertices * 1.0, faces


def _cases():
    for name in bundled.names():
        mesh = bundled.load(name)
        yield name, mesh.vertices, mesh.faces
    rng = np.random.default_rng(11)
    for name in bundled.names():
        mesh = bundled.load(name)
        for amplitude in (2e-3, 2e-5, 1e-13):   # dents; jitter; below the closed forms' ulps
            jitter = rng.uniform(-amplitude, amplitude, mesh.vertices.shape)
            yield f'{name}_jitter_{amplitude:g}', mesh.vertices + jitter, mesh.faces
    yield ('c_bracket', *c_bracket())
    yield ('pit_bracket', *pit_bracket())
    yield ('bumpy_320', *_bumpy(2, 3))
    yield ('bumpy_1280', *_bumpy(3, 3))
    yield ('sliver_box', *_sliver_box())
    yield ('pit_box', *_pit_box())
    for seed in range(2):
        yield (f'pit_box_turned_{seed}', *_pit_box(seed))
    for seed in range(3):
        yield (f'hull_{seed}', *_hull(seed))


CASES = {name: (vertices, faces) for name, vertices, faces in _cases()}


def _same(a, b):
    """Equal keys in equal order and equal openings, bit for bit."""
    assert a[0].dtype == b[0].dtype and a[1].dtype == b[1].dtype
    assert np.array_equal(a[0], b[0])
    assert a[1].tobytes() == b[1].tobytes()


#: Faces up to which the numpy screen without pruning (O(n^2) numpy, seconds) is
#: compared too; above, numpy's pruned screen is the reference (equal to the
#: unpruned one: test_immobilizing.py::test_pruning_never_drops_a_screened_node).
PLAIN_UP_TO = 300


def _screens_agree(poly, chunks=(immobilizing.BLOCK_ELEMENTS,)):
    reference = immobilizing.screen_minima(poly, prune=True, engine='python')
    if poly.n_faces <= PLAIN_UP_TO:
        _same(reference, immobilizing.screen_minima(poly, prune=False, engine='python'))
    for prune in (True, False):
        for chunk in chunks:
            _same(reference, immobilizing.screen_minima(poly, chunk=chunk, prune=prune,
                                                        engine='compiled'))
    return reference


@pytest.mark.parametrize('merge', [True, False], ids=['polygons', 'triangles'])
@pytest.mark.parametrize('name', sorted(CASES))
def test_compiled_screen_is_the_numpy_screen(name, merge):
    vertices, faces = CASES[name]
    poly = Polyhedron.from_arrays(vertices, faces, merge_coplanar=merge)
    _screens_agree(poly)


@pytest.mark.parametrize('name', ['dimpled_dumbbell', 'crossed_grooves', 'pit_bracket'])
def test_blocks_of_any_size_give_the_same_screen(name):
    # chunk 64: one row per kernel call, and the output's room refilled often
    vertices, faces = CASES[name]
    _screens_agree(Polyhedron.from_arrays(vertices, faces), chunks=(64, 5000, 1 << 22))


@pytest.mark.parametrize('factor', [1e-150, 1e-6, 1e6, 1e150])
def test_tiny_and_huge_sizes(factor):
    # the screen itself at extreme sizes (subnormal products at 1e-150), not only
    # the working frame the enumeration plans in
    for name in ('ring_jitter_2e-05', 'pit_bracket'):
        vertices, faces = CASES[name]
        poly = Polyhedron.from_arrays(vertices * factor, faces)
        with np.errstate(all='ignore'):   # 1e150: products overflow (to inf, NaN: no node)
            _screens_agree(poly)
        _screens_agree(poly.working)


def test_the_screen_is_not_empty_where_it_is_compared():
    # the comparisons above are not vacuous: minima of every kind pass somewhere,
    # and a VF minimum on a polygon face of more than three corners
    kinds, polygon_feet = set(), 0
    for name in ('bumpy_1280', 'dimpled_dumbbell', 'pit_bracket', 'crossed_grooves_jitter_0.002',
                 'pit_box_turned_0', 'pit_box_turned_1'):
        poly = Polyhedron.from_arrays(*CASES[name])
        keys, d = immobilizing.screen_minima(poly, engine='compiled')
        x, y = keys // poly.n_features, keys % poly.n_features
        kinds |= set(zip(poly.feature_kind(x).tolist(), poly.feature_kind(y).tolist()))
        assert len(keys) and np.all(d > 0)
        faces = y[poly.feature_kind(y) == 2] - poly.n_vertices - poly.n_edges
        polygon_feet += int((poly.face_sizes[faces] > 3).sum())
    assert kinds == {(0, 0), (0, 1), (0, 2), (1, 1)}
    assert polygon_feet >= 2


def test_rates_are_summed_in_einsums_order():
    # the order einsum_order() finds reproduces _RateTables.passes' einsum bit for bit,
    # and the other orders do not (so the probe can tell them apart)
    order = kernels.einsum_order()
    assert order in (0, 1, 2)
    rng = np.random.default_rng(5)
    t, g = rng.normal(size=(2000, 3, 3)), rng.normal(size=(2000, 3))
    rate = np.einsum('kij,kj->ki', t, g)
    for candidate in range(3):
        mine = np.array([[kernels._sum3(*(t[k, i] * g[k]), candidate) for i in range(3)]
                         for k in range(len(t))])
        assert np.array_equal(mine, rate) == (candidate == order)


def test_rate_tests_decide_as_numpys_at_their_thresholds():
    # _RateTables.passes against the kernels' _rates_pass with the tolerance put
    # between the sums of two orders (where they differ by more than rounding
    # of the bound): the screen's meshes rarely meet such a tie, this meets many
    rng = np.random.default_rng(8)
    order = kernels.einsum_order()
    t = rng.normal(size=(400, 1, 3))
    g = rng.normal(size=(400, 3))   # nearly perpendicular to t: a rate near 0, a near-tie
    g -= ((g * t[:, 0]).sum(axis=1) / (t[:, 0] * t[:, 0]).sum(axis=1) + 1e-8)[:, None] * t[:, 0]
    product = t[:, 0, :] * g
    mine = np.array([kernels._sum3(*p, order) for p in product])
    other = np.array([kernels._sum3(*p, (order + 1) % 3) for p in product])
    size = np.linalg.norm(t[:, 0], axis=1) * np.linalg.norm(g, axis=1)
    split = (np.abs(mine - other) > 16 * np.spacing(np.abs(mine))) & (mine < 0) & (other < 0)
    assert split.sum() > 20
    decided = 0
    for k in np.flatnonzero(split):
        tol = -0.5 * (mine[k] + other[k]) / size[k]   # -tol |t||g| between the two sums
        rates = immobilizing._RateTables(t[k:k + 1], np.zeros((1, 2, 3)))
        expected = bool(rates.passes('vertex', np.array([0]), g[k:k + 1], tol)[0])
        norms = np.linalg.norm(t[k:k + 1], axis=2)
        got = kernels._rates_pass(t[k:k + 1], norms, 0, *g[k], np.linalg.norm(g[k]), tol, order)
        assert got == expected
        decided += got != kernels._rates_pass(t[k:k + 1], norms, 0, *g[k],
                                              np.linalg.norm(g[k]), tol, (order + 1) % 3)
    assert decided == split.sum()   # every case tells the two orders apart


def test_an_unknown_einsum_order_falls_back_to_numpy(monkeypatch):
    poly = Polyhedron.from_arrays(*CASES['pit_bracket'])
    assert immobilizing._screen_kernels(poly, 'compiled') is kernels
    monkeypatch.setattr(kernels, '_ORDER', [-1])
    assert immobilizing._screen_kernels(poly, 'compiled') is None
    assert immobilizing._screen_kernels(poly, 'python') is None
    with pytest.raises(ValueError, match='engine must be one of'):
        immobilizing._screen_kernels(poly, 'fast')


def test_deadline_and_check_between_blocks():
    poly = Polyhedron.from_arrays(*CASES['bumpy_1280'])
    for prune in (True, False):
        calls = []
        immobilizing.screen_minima(poly, chunk=1 << 14, prune=prune, engine='compiled',
                                   check=lambda: calls.append(1))
        assert len(calls) > 8   # several blocks of rows per kind, checked before each

        class Cancelled(Exception):
            pass

        def cancel():
            if len(calls) > 3:
                raise Cancelled
            calls.append(1)
        calls.clear()
        with pytest.raises(Cancelled):
            immobilizing.screen_minima(poly, chunk=1 << 14, prune=prune, engine='compiled',
                                       check=cancel)
        with pytest.raises(SearchLimitError):
            immobilizing.screen_minima(poly, prune=prune, engine='compiled',
                                       deadline=time.perf_counter() - 1.0)


@pytest.mark.parametrize('name', ['pit_bracket', 'c_bracket', 'bumpy_320',
                                  'crossed_grooves_jitter_0.002'])
def test_enumerations_agree_on_both_screens(name, monkeypatch):
    poly = Polyhedron.from_arrays(*CASES[name])
    found = {}
    for engine in ('python', 'compiled'):
        monkeypatch.setenv('CAGE_PLANNER_ENGINE', engine)
        ranked = find_immobilizing_grasps(poly, min_depth=0.0)
        found[engine] = ([(r.grasp.node, r.grasp.distance, r.robustness) for r in ranked],
                         {k: v for k, v in ranked.stats.items() if k != 'seconds'})
    assert found['python'] == found['compiled']


def test_auto_screens_compiled_on_big_meshes_only():
    # a fresh process: auto keeps numba out for a small mesh, loads the kernels for a
    # big one (the threshold lowered to a 1,280-face blob), and they screen alike
    immobilizing.warm_up_screen()   # numba's cache holds the kernels (setup.sh does it)
    code = textwrap.dedent("""
        import sys
        import numpy as np
        import trimesh
        from cage_planner.core import immobilizing, Polyhedron
        small = Polyhedron.from_trimesh(trimesh.creation.icosphere(subdivisions=1))
        immobilizing.screen_minima(small)
        print('numba' in sys.modules, end=' ')
        mesh = trimesh.creation.icosphere(subdivisions=3)
        radius = 1 + np.random.default_rng(3).uniform(-0.02, 0.02, len(mesh.vertices))
        big = Polyhedron.from_arrays(mesh.vertices * radius[:, None], mesh.faces)
        immobilizing.SCREEN_COMPILED_FROM = 4_000_000
        keys, d = immobilizing.screen_minima(big)
        print('cage_planner.core.screen_kernels' in sys.modules, end=' ')
        ref = immobilizing.screen_minima(big, engine='python')
        print(np.array_equal(keys, ref[0]) and d.tobytes() == ref[1].tobytes(), end=' ')
        # loaded now: auto uses them below the threshold, and whatever the deadline
        print(immobilizing._screen_kernels(small, 'auto', deadline=0.0) is not None)
        """)
    env = {k: v for k, v in os.environ.items() if k != 'CAGE_PLANNER_ENGINE'}
    env['CAGE_PLANNER_PREBUILT'] = '0'   # numba's JIT: what loading it costs decides
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          cwd=ROOT, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == 'False True True True'


def test_auto_without_the_kernels_cached_screens_in_numpy_and_compiles_nothing(tmp_path):
    # numba's cache empty (another cache directory): auto declines, and unloads the
    # module again, so a later call asks again instead of compiling in a request
    code = textwrap.dedent("""
        import sys
        import numpy as np
        import trimesh
        from cage_planner.core import immobilizing, Polyhedron
        mesh = trimesh.creation.icosphere(subdivisions=3)
        radius = 1 + np.random.default_rng(3).uniform(-0.02, 0.02, len(mesh.vertices))
        big = Polyhedron.from_arrays(mesh.vertices * radius[:, None], mesh.faces)
        immobilizing.SCREEN_COMPILED_FROM = 4_000_000
        name = 'cage_planner.core.screen_kernels'
        first = immobilizing._screen_kernels(big, 'auto')
        second = immobilizing._screen_kernels(big, 'auto')
        print(first is None, second is None, name in sys.modules)
        """)
    env = {k: v for k, v in os.environ.items() if k != 'CAGE_PLANNER_ENGINE'}
    env['NUMBA_CACHE_DIR'] = str(tmp_path)
    env['CAGE_PLANNER_PREBUILT'] = '0'
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          cwd=ROOT, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == 'True True False'


def test_auto_does_not_load_the_kernels_into_a_short_deadline():
    # loading is one uninterruptible step: a deadline closer than SCREEN_LOAD_SECONDS
    # keeps auto on numpy, whose blocks check it (test_time_limit_is_checked_often)
    immobilizing.warm_up_screen()
    code = textwrap.dedent("""
        import sys, time
        import numpy as np
        import trimesh
        from cage_planner.core import immobilizing, Polyhedron
        mesh = trimesh.creation.icosphere(subdivisions=3)
        radius = 1 + np.random.default_rng(3).uniform(-0.02, 0.02, len(mesh.vertices))
        big = Polyhedron.from_arrays(mesh.vertices * radius[:, None], mesh.faces)
        immobilizing.SCREEN_COMPILED_FROM = 4_000_000
        print(immobilizing._screen_kernels(big, 'auto', time.perf_counter() + 0.05) is None,
              'numba' in sys.modules,
              immobilizing._screen_kernels(big, 'auto', time.perf_counter() + 60) is not None)
        """)
    env = {k: v for k, v in os.environ.items() if k != 'CAGE_PLANNER_ENGINE'}
    env['CAGE_PLANNER_PREBUILT'] = '0'
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          cwd=ROOT, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == 'True False True'
