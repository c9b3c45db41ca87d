"""
Start-up: what ``cage-planner solve`` imports, and that its shortcuts change no answer.

Each case runs the CLI's ``main`` in a fresh interpreter and lists the heavy
third-party modules it left in ``sys.modules``: a bundled mesh's ``solve``
needs numpy only (README, performance); the convex-hull objects need trimesh
(and through it scipy) to be built, ``--plot`` needs matplotlib. The bundled
single solids skip the pipeline's validation (app/loading.py): checked here
to give exactly what the pipeline gives.
"""

import os
from pathlib import Path
import subprocess
import sys
import textwrap

from cage_planner.app import loading
from cage_planner.app.compute_pool import HEAVY_MODULES
from cage_planner.core import prebuilt, prepare_object
from cage_planner.objects import bundled
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Third-party modules that cost a tenth of a second or more to import.
HEAVY = HEAVY_MODULES


def heavy_imports(argv, engine=None, **env_changes):
    """Run ``cage-planner ARGV`` in a fresh interpreter; return the heavy modules it loaded."""
    code = textwrap.dedent(f"""
        import contextlib, io, sys
        from cage_planner.app import cli
        with contextlib.redirect_stdout(io.StringIO()):
            status = cli.main({list(argv)!r})
        loaded = sorted({{m.split('.')[0] for m in sys.modules}} & set({HEAVY!r}))
        print(status, ' '.join(loaded))
        """)
    env = {k: v for k, v in os.environ.items() if k != 'CAGE_PLANNER_ENGINE'}
    if engine is not None:
        env['CAGE_PLANNER_ENGINE'] = engine
    env.update(env_changes)
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          cwd=ROOT, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    status, _, loaded = proc.stdout.strip().splitlines()[-1].partition(' ')
    assert status == '0', proc.stdout
    return loaded.split()


@pytest.mark.parametrize('name', ['dimpled_dumbbell', 'crossed_grooves', 'pocket_block',
                                  'ring'])
def test_solve_of_a_bundled_mesh_imports_no_heavy_module(name):
    assert heavy_imports(['solve', name, '--json']) == []


def test_solve_loads_what_it_needs_only(tmp_path):
    # a convex hull needs trimesh (and scipy's qhull); a plot needs matplotlib
    hull = heavy_imports(['solve', 'convex_generic'])
    assert {'trimesh', 'scipy'} <= set(hull) and 'numba' not in hull
    assert 'matplotlib' in heavy_imports(
        ['solve', 'crossed_grooves', '--plot', str(tmp_path / 'plot.png')])
    # with the compiled engine asked for, numba is needed, unless the kernels are
    # prebuilt (core/prebuilt.py: then they load without it)
    assert 'numba' in heavy_imports(['solve', 'crossed_grooves'], engine='compiled',
                                    CAGE_PLANNER_PREBUILT='0')
    if prebuilt.load() is not None:
        assert heavy_imports(['solve', 'crossed_grooves'], engine='compiled') == []


@pytest.mark.parametrize('name', bundled.names())
def test_bundled_solid_is_exactly_the_pipeline_pass_through(name):
    trusted = loading.bundled_solid(name)
    piped = prepare_object(*bundled.arrays(name))
    assert trusted.report == piped.report
    assert (trusted.input_unit, trusted.factor, trusted.unit) == (
        piped.input_unit, piped.factor, piped.unit)
    assert len(trusted.bodies) == len(piped.bodies) == 1
    a, b = trusted.bodies[0], piped.bodies[0]
    for x, y in ((a.vertices, b.vertices), (a.faces, b.faces)):
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
        assert not x.flags.writeable and not y.flags.writeable
    assert a.tol == b.tol
    assert (a.polygon_table is None) == (b.polygon_table is None)
    if a.polygon_table is not None:   # the polygon faces (coplanar triangles) found alike
        for field in ('ptr', 'corners', 'triangle_face'):
            x, y = getattr(a.polygon_table, field), getattr(b.polygon_table, field)
            assert x.dtype == y.dtype and x.tobytes() == y.tobytes()
    assert a.n_faces == b.n_faces


def test_bundled_solid_answers_like_the_pipeline():
    from cage_planner.core import plan_cage
    name = 'dimpled_dumbbell'
    p1, p2 = map(np.array, bundled.entry(name).demo_grasp)
    trusted = plan_cage(loading.bundled_solid(name).bodies[0], p1, p2).to_dict()
    piped = plan_cage(prepare_object(*bundled.arrays(name)).bodies[0], p1, p2).to_dict()
    trusted.pop('seconds'), piped.pop('seconds')
    assert trusted == piped


def run_fresh(code, **env_changes):
    """Run ``code`` in a fresh interpreter (the default engine unless given); return stdout."""
    env = {k: v for k, v in os.environ.items() if k != 'CAGE_PLANNER_ENGINE'}
    env.update(env_changes)
    proc = subprocess.run([sys.executable, '-c', textwrap.dedent(code)], capture_output=True,
                          text=True, cwd=ROOT, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip().splitlines()[-1]


def test_importing_the_pool_loads_no_heavy_module():
    # the node imports it; the forkserver alone imports worker_preload
    assert run_fresh("""
        from cage_planner.app import compute_pool
        print(compute_pool.loaded_modules())
        """) == '[]'


def test_pool_workers_start_with_what_they_use():
    out = run_fresh("""
        from cage_planner.core import search
        search.warm_up()        # numba's cache holds the kernels now
        from cage_planner.app import compute_pool
        pool = compute_pool.ComputePool(1)
        try:
            print(pool.submit(compute_pool.loaded_modules).result(timeout=120))
        finally:
            pool.shutdown(terminate=True)
        """)
    for name in ('kernels', 'rtree', 'scipy', 'trimesh'):
        assert f"'{name}'" in out, out
    assert ("'numba'" in out) == (prebuilt.load() is None), out   # prebuilt: no numba


def test_uncached_kernels_are_not_compiled_and_auto_still_hands_over(tmp_path):
    out = run_fresh("""
        import sys
        from cage_planner.core import search
        from cage_planner.core.caging_graph import CagingGraph
        from cage_planner.core.polyhedron import Polyhedron
        from cage_planner.objects import bundled
        loaded = search.load_cached_kernels()
        poly = Polyhedron.from_arrays(*bundled.arrays('crossed_grooves'))
        print(loaded, 'cage_planner.core.kernels' in sys.modules,
              search._handoff('auto', CagingGraph(poly)) == search.HANDOFF)
        """, NUMBA_CACHE_DIR=str(tmp_path), CAGE_PLANNER_PREBUILT='0')
    assert out == 'False False True'


def test_cached_kernels_make_auto_compiled_from_the_start():
    out = run_fresh("""
        from cage_planner.core import search
        from cage_planner.core.caging_graph import CagingGraph
        from cage_planner.core.polyhedron import Polyhedron
        from cage_planner.objects import bundled
        search.warm_up()
        print(search.load_cached_kernels(), search._handoff(
            'auto', CagingGraph(Polyhedron.from_arrays(*bundled.arrays('crossed_grooves')))))
        """)
    assert out == 'True 0'
