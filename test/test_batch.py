"""
``cage-planner batch``: many objects on a dask cluster, one JSON line each.

A folder of generated objects (bundled meshes written as PLY, OBJ and STL
files, the multi-piece soup ``grooved_pieces``, a URDF, a broken file and a
file that is no mesh) runs once on an embedded cluster through the CLI; the
reference for every grasp is :func:`find_immobilizing_grasps` called in this
process on the same prepared body (same code, same file: equal numbers, not
close ones). The resume runs and the worker crash use a second small
cluster through ``--scheduler`` / ``scheduler=``, so that path is run too.
"""

import contextlib
import io
import json
import os
from pathlib import Path
import shutil
import sys

from cage_planner.app import batch
from cage_planner.app.cli import main
from cage_planner.core import CagePlannerError, find_immobilizing_grasps, prepare_mesh_file
from cage_planner.objects import bundled as bundled_meshes
import cloudpickle
import pytest

#: Bundled objects written as files: (name, file under the folder).
MESHES = [
    ('crossed_grooves', 'crossed_grooves.ply'),
    ('pocket_block', 'sub/pocket_block.obj'),
    ('convex_generic', 'sub/deeper/convex_generic.stl'),  # convex: no immobilizing grasp
    ('grooved_pieces', 'grooved_pieces.obj'),  # four pieces the pipeline unions
]
#: The URDF's collision mesh (also an object of the folder by itself).
URDF_MESH = 'robot/meshes/ring.ply'
URDF_FILE = 'robot/ring.urdf'
#: A file no reader takes: refused by the pipeline's first step.
BROKEN = 'broken.stl'
BROKEN_STEP = 'load'
#: Not a mesh suffix: a folder search must skip it.
NOT_A_MESH = 'notes.txt'
#: Every object the folder holds.
OBJECTS = [f for _, f in MESHES] + [URDF_MESH, URDF_FILE, BROKEN]

URDF = """<?xml version="1.0"?>
<robot name="ring">
  <link name="body">
    <collision><geometry><mesh filename="meshes/ring.ply"/></geometry></collision>
  </link>
</robot>
"""

#: Best grasps kept per body (--top): fewer than ring's grasps, so the cut shows.
TOP = 3


@pytest.fixture(scope='module')
def folder(tmp_path_factory):
    root = tmp_path_factory.mktemp('objects')
    for name, file in MESHES + [('ring', URDF_MESH)]:
        (root / file).parent.mkdir(parents=True, exist_ok=True)
        bundled_meshes.load(name).export(root / file)
    (root / URDF_FILE).write_text(URDF)
    (root / BROKEN).write_text('solid broken\nthis is not a facet\nendsolid\n')
    (root / NOT_A_MESH).write_text('not an object\n')
    return root


@pytest.fixture(scope='module')
def first_run(folder, tmp_path_factory):
    """Run the CLI on the folder, embedded cluster of one worker: (output, stdout)."""
    out = tmp_path_factory.mktemp('run') / 'results.jsonl'
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        rc = main(['batch', str(folder), '--out', str(out), '--workers', '1',
                   '--top', str(TOP), '--time-limit', '60',
                   '--summary-plot', str(out.with_suffix('.png'))])
    assert rc == 0
    return out, stdout.getvalue()


@pytest.fixture(scope='module')
def cluster():
    """Start a second cluster, reached by its address as a remote one would be."""
    with batch.local_cluster(workers=1) as running:
        yield running


def lines(out):
    return [json.loads(line) for line in Path(out).read_text().splitlines()]


def by_file(out):
    return {record['file']: record for record in lines(out)}


def test_every_object_gets_exactly_one_line(folder, first_run):
    out, _ = first_run
    files = [record['file'] for record in lines(out)]
    assert sorted(files) == sorted(str((folder / f).resolve()) for f in OBJECTS)


def test_grasps_equal_the_in_process_enumeration(folder, first_run):
    records = by_file(first_run[0])
    caged = 0
    for file in OBJECTS:
        if file == BROKEN:
            continue
        record = records[str((folder / file).resolve())]
        assert record['error'] is None
        bodies = prepare_mesh_file(folder / file).bodies
        assert len(record['bodies']) == len(bodies)
        for entry, body in zip(record['bodies'], bodies):
            expected = find_immobilizing_grasps(body, TOP, time_limit=60)
            assert [g['sigma_0'] for g in entry['grasps']] == [
                r.grasp.distance for r in expected]
            assert [g['sigma_max'] for g in entry['grasps']] == [
                r.result.maximal.sigma for r in expected]
            assert [g['grasp'] for g in entry['grasps']] == [
                json.loads(json.dumps(r.grasp.to_dict())) for r in expected]
        assert record['caged'] == any(entry['grasps'] for entry in record['bodies'])
        caged += record['caged']
    assert not records[str((folder / 'sub/deeper/convex_generic.stl').resolve())]['caged']
    # every other object but the broken one has a cage
    assert caged == len(OBJECTS) - 2


def test_the_soup_is_unioned_and_the_urdf_is_its_mesh(folder, first_run):
    records = by_file(first_run[0])
    soup = records[str((folder / 'grooved_pieces.obj').resolve())]
    steps = [step['name'] for step in soup['report']['steps']]
    assert 'union' in steps
    assert len(soup['bodies']) == 1
    # the union is the crossed_grooves block: its hand-derived best cage (the OBJ
    # keeps the block's coordinates; the PLY file of the block itself is float32)
    best = soup['bodies'][0]['grasps'][0]
    assert best['sigma_0'] == pytest.approx(bundled_meshes.CROSSED_GROOVES.sigma_0, abs=1e-12)
    assert best['sigma_max'] == pytest.approx(bundled_meshes.CROSSED_GROOVES.sigma_max,
                                              abs=1e-12)
    urdf = records[str((folder / URDF_FILE).resolve())]
    mesh = records[str((folder / URDF_MESH).resolve())]
    assert urdf['bodies'][0]['grasps'] == mesh['bodies'][0]['grasps']
    assert len(mesh['bodies'][0]['grasps']) == TOP  # ring has more: --top cut them


def test_the_broken_file_has_an_error_line_naming_the_step(folder, first_run):
    record = by_file(first_run[0])[str((folder / BROKEN).resolve())]
    assert record['error']['step'] == BROKEN_STEP
    assert record['error']['type'] == 'MeshValidationError'
    assert record['error']['message'].startswith(f'{BROKEN_STEP}: ')
    assert record['bodies'] == [] and not record['caged']


def test_the_summary_counts_the_outcomes(first_run):
    out, stdout = first_run
    n = len(OBJECTS)
    assert f'objects: {n} ({n} computed now, 0 already in the output)' in stdout
    # one convex object has no cage, the broken file is refused, the rest are caged
    assert f'with a cage: {n - 2}, no cage: 1, refused: 1' in stdout
    assert f'refused at {BROKEN_STEP}: MeshValidationError: 1' in stdout
    assert 'time per object: p50 ' in stdout
    assert out.with_suffix('.png').read_bytes().startswith(b'\x89PNG')


def never(path, **options):
    raise AssertionError(f'{path} was computed again')


def test_a_second_run_computes_nothing(folder, first_run, tmp_path):
    out = tmp_path / 'results.jsonl'
    shutil.copy(first_run[0], out)
    before = out.read_bytes()
    summary = batch.run_batch([str(folder)], out, scheduler='tcp://127.0.0.1:1', task=never)
    assert (summary['computed'], summary['resumed']) == (0, len(OBJECTS))
    assert out.read_bytes() == before


def test_a_truncated_last_line_is_redone(folder, first_run, cluster, tmp_path):
    out = tmp_path / 'results.jsonl'
    text = first_run[0].read_text()
    kept, last = text.splitlines(keepends=True)[:-1], text.splitlines()[-1]
    out.write_text(''.join(kept) + last[:len(last) // 2])  # a run killed mid-line
    summary = batch.run_batch([str(folder)], out, scheduler=cluster.scheduler_address,
                              top=TOP, time_limit=60)
    assert (summary['computed'], summary['resumed']) == (1, len(OBJECTS) - 1)
    redone = lines(out)
    assert len(redone) == len(OBJECTS)
    assert [json.loads(line) for line in kept] == redone[:-1]
    again, before = redone[-1], json.loads(last)
    for key in ('seconds', 'cpu_seconds', 'worker'):  # the measurements differ per run
        again.pop(key), before.pop(key)
    assert again == before


def test_folders_and_globs_expand_as_documented(folder):
    def rel(paths):
        return sorted(str(p.relative_to(folder.resolve())) for p in paths)

    assert rel(batch.expand_inputs([str(folder)])) == sorted(OBJECTS)  # recursive, no .txt
    assert rel(batch.expand_inputs([str(folder / '*.ply')])) == ['crossed_grooves.ply']
    assert rel(batch.expand_inputs([str(folder / '**' / '*.ply')])) == sorted(
        ['crossed_grooves.ply', URDF_MESH])
    # a glob that matches a folder searches it; a file given twice counts once
    assert rel(batch.expand_inputs([str(folder / 'su?'), str(folder / MESHES[1][1])])) == sorted(
        [MESHES[1][1], MESHES[2][1]])
    # a file named explicitly is taken whatever its suffix
    assert rel(batch.expand_inputs([str(folder / NOT_A_MESH)])) == [NOT_A_MESH]
    with pytest.raises(CagePlannerError, match='names no file'):
        batch.expand_inputs([str(folder / '*.off')])


#: The object whose task kills its worker process in the crash test.
CRASHING = 'crossed_grooves.ply'


def crash_on_one(path, **options):
    if path.endswith(CRASHING):
        os._exit(3)  # the worker process dies mid-task
    return batch.solve_object(path, **options)


def test_a_task_that_kills_its_worker_is_an_error_line(folder, cluster, tmp_path):
    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers lack this module
    try:
        out = tmp_path / 'results.jsonl'
        inputs = [str(folder / CRASHING), str(folder / MESHES[1][1])]
        summary = batch.run_batch(inputs, out, scheduler=cluster.scheduler_address,
                                  task=crash_on_one)
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    records = by_file(out)
    crashed = records[str((folder / CRASHING).resolve())]
    assert crashed['error']['step'] == 'worker'
    assert crashed['error']['type'] == 'KilledWorker'
    assert records[str((folder / MESHES[1][1]).resolve())]['caged']
    assert summary['refused'] == {'worker: KilledWorker': 1}


def test_workers_and_scheduler_exclude_each_other(folder, tmp_path):
    with pytest.raises(CagePlannerError, match='--workers'):
        batch.run_batch([str(folder)], tmp_path / 'r.jsonl', scheduler='tcp://127.0.0.1:1',
                        workers=1)


def test_the_time_limit_reaches_the_enumeration(folder):
    # in-process: a limit of 0 s stops the enumeration at its first check; the core
    # returns what it found by then (nothing), flagged partial, instead of raising
    record = batch.solve_object(str(folder / URDF_MESH), time_limit=0.0)
    assert record['report'] is not None and not record['caged']
    body = record['bodies'][0]
    assert body['error'] is None and body['partial'] is True and body['grasps'] == []
    assert batch.outcome(record) == 'no cage found by the time limit (partial)'


class Partial(list):
    partial = True


def test_a_partial_enumeration_is_flagged(folder, monkeypatch):
    # the core may return what it found by its time limit, flagged, instead of raising
    found = find_immobilizing_grasps(prepare_mesh_file(folder / URDF_MESH).bodies[0], TOP)
    monkeypatch.setattr(batch, 'find_immobilizing_grasps',
                        lambda body, top, time_limit: Partial(found[:1]))
    entry = batch.solve_object(str(folder / URDF_MESH), time_limit=1.0)['bodies'][0]
    assert entry['partial'] and len(entry['grasps']) == 1
