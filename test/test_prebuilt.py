"""
The kernels built ahead of time (core/prebuilt.py): used only when they match, the JIT's answers.

``scripts/setup.sh`` builds the modules, and the test command runs it
first, so these tests fail where the build is missing or stale (they skip
only with ``CAGE_PLANNER_PREBUILT=0``).
Their answers must be the JIT kernels' bit for bit: a search, an
enumeration (the screen and thousands of short searches) and a polygon-face
request are run with the prebuilt kernels in this process and with numba's
JIT in a fresh one (``CAGE_PLANNER_PREBUILT=0``).
"""

import json
import os
from pathlib import Path
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from cage_planner.core import prebuilt

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(os.environ.get('CAGE_PLANNER_PREBUILT') == '0',
                                reason='the prebuilt kernels are turned off')


@pytest.fixture(autouse=True)
def built():
    # scripts/test.sh runs scripts/setup.sh first, which builds them or fails: a
    # missing or stale build here is a failure, not a skip
    assert prebuilt.load() is not None, \
        'no prebuilt kernels for these sources: run scripts/setup.sh (it builds them)'

#: Run in a fresh interpreter: a request, an enumeration, a polygon-face request, as JSON.
ANSWERS = textwrap.dedent("""
    import json, sys
    import numpy as np
    import trimesh
    from cage_planner.core import find_immobilizing_grasps, plan_cage, Polyhedron
    from cage_planner.core import kernels
    from cage_planner.objects import bundled
    out = {'prebuilt': kernels.PREBUILT, 'numba': 'numba' in sys.modules}
    poly = Polyhedron.from_trimesh(bundled.load('dimpled_dumbbell'))
    result = plan_cage(poly, *map(np.asarray, bundled.BUNDLED['dimpled_dumbbell'].demo_grasp))
    out['dumbbell'] = {k: v for k, v in result.to_dict().items() if k != 'seconds'}
    poly = Polyhedron.from_trimesh(bundled.load('pocket_block'))   # polygon faces
    result = plan_cage(poly, *map(np.asarray, bundled.BUNDLED['pocket_block'].demo_grasp))
    out['pocket'] = {k: v for k, v in result.to_dict().items() if k != 'seconds'}
    mesh = trimesh.creation.icosphere(subdivisions=3)
    radius = 1 + np.random.default_rng(3).uniform(-0.02, 0.02, len(mesh.vertices))
    blob = Polyhedron.from_arrays(mesh.vertices * radius[:, None], mesh.faces)
    ranked = find_immobilizing_grasps(blob)
    out['grasps'] = [[c.grasp.node, repr(c.grasp.distance), repr(c.robustness),
                      c.result.steps, c.result.pairs_evaluated, c.result.nodes_evaluated]
                     for c in ranked]
    out['stats'] = {k: v for k, v in ranked.stats.items() if k != 'seconds'}
    from cage_planner.core import prebuilt
    out['fallbacks'] = prebuilt.FALLBACKS   # calls the built signatures did not fit
    print(json.dumps(out, default=repr))
    """)


def answers(**env_changes):
    env = {k: v for k, v in os.environ.items()
           if k not in ('CAGE_PLANNER_ENGINE', 'CAGE_PLANNER_PREBUILT')}
    env['CAGE_PLANNER_ENGINE'] = 'compiled'
    env.update(env_changes)
    proc = subprocess.run([sys.executable, '-c', ANSWERS], capture_output=True, text=True,
                          cwd=ROOT, env=env, timeout=900)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_prebuilt_kernels_give_the_jit_answers_without_numba():
    fast, jit = answers(), answers(CAGE_PLANNER_PREBUILT='0')
    assert (fast.pop('prebuilt'), fast.pop('numba'), fast.pop('fallbacks')) == (True, False, {})
    jit.pop('fallbacks')
    assert (jit.pop('prebuilt'), jit.pop('numba')) == (False, True)
    # the blob's enumeration runs 26 short searches (its stats): more than a handful
    assert fast['stats']['searched'] > 20 and fast['grasps']
    assert fast == jit


def test_a_changed_source_is_not_served_by_an_old_build(tmp_path, monkeypatch):
    record = json.loads(prebuilt.STAMP.read_text())
    stamp = tmp_path / 'stamp'
    monkeypatch.setattr(prebuilt, 'STAMP', stamp)

    def loads(value):
        stamp.write_text(json.dumps({**record, 'stamp': value}))
        prebuilt.load.cache_clear()
        prebuilt._stamp.cache_clear()
        return prebuilt.load() is not None
    try:
        assert loads(prebuilt.source_stamp())
        assert not loads('0' * 64)   # what an edit of kernels.py does to the hash
        monkeypatch.setenv('CAGE_PLANNER_PREBUILT', '0')
        assert not loads(prebuilt.source_stamp())    # and it can be turned off
    finally:
        prebuilt.load.cache_clear()
        prebuilt._stamp.cache_clear()


def test_an_argument_of_another_type_goes_to_the_jit():
    # the prebuilt regroup takes one signature (a writable C int64 table, an int):
    # numba's AOT wrapper would read anything else as that (an int32 table as int64,
    # past its end), so every other argument goes to numba's JIT, which compiles for it
    from cage_planner.core import kernels
    if not kernels.PREBUILT:
        pytest.skip('the kernels module runs on the JIT here')
    assert kernels.regroup.prebuilt is not None
    table = np.full(2 * 8, kernels.EMPTY, dtype=np.int64)
    kernels.insert_keys(table, np.array([3, 70, 150], dtype=np.int64))   # words fit int32
    wide = kernels.regroup(table, 16)
    strided = np.repeat(table, 2)[::2]
    frozen = table.copy()
    frozen.setflags(write=False)
    fits = prebuilt._checker(['tuple', json.loads(prebuilt.STAMP.read_text())
                              ['signatures']['kernels__regroup']])
    for other in (table.astype(np.int32), strided, frozen, table.reshape(2, 8)):
        assert not fits((other, 16))
    assert fits((table, 16)) and fits((table, np.int64(16))) and not fits((table, 16.0))
    assert kernels.regroup(table.astype(np.int32), 16).tolist() == wide.tolist()
    assert kernels.regroup(strided, 16).tolist() == wide.tolist()


def test_other_functions_of_a_prebuilt_module_run_on_the_jit():
    from cage_planner.core import kernels
    # features 0 and 1 both at faces 1 and 2 of 10: ids 11, 12, 22 (12 once)
    inc_ptr, inc_faces = np.array([0, 2, 4]), np.array([1, 2, 1, 2])
    out = np.empty(4, dtype=np.int64)
    m = kernels.polychora(1, 2, 10, inc_ptr, inc_faces, out)
    assert out[:m].tolist() == [11, 12, 22]
    if kernels.PREBUILT:
        assert isinstance(kernels.polychora, prebuilt.LazyJit)
        assert prebuilt.jit_twin('kernels').PREBUILT is False
