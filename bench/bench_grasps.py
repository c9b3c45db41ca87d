"""Time and peak memory of ``grasps`` (find_immobilizing_grasps), and ``solve`` start-up.

Each case runs in a fresh process (peak RSS from ``resource.getrusage``), in
up to three modes:

* ``new``: the defaults (pruned, bounded screen; min depth; dedupe);
* ``plain``: the same code without pruning, min depth or dedupe
  (``prune=False, min_depth=0, dedupe_copies=False``): the answers before
  issue 8, with the bounded blocks;
* ``old``: another checkout's code (``--old-tree PATH``, e.g. main before
  issue 8), memory capped by ``--old-memory-mb`` so that a case that needed
  gigabytes fails with MemoryError instead of swamping a shared machine.

Then ``solve`` as a whole process (``cage-planner solve`` on a 1k-face
object, this tree first on PYTHONPATH) and where its start-up goes
(``python -X importtime``).

Usage::

    .venv/bin/python bench/bench_grasps.py [--old-tree /path/to/old/checkout] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import time

HERE = Path(__file__).resolve().parents[1]

#: (name, build expression, time limit for new / plain / old, run plain, run old)
CASES = [
    ('icosphere_1280', 'ico(3)', 60.0, True, True),
    ('uv_sphere_1792', 'uv(16, 32)', 60.0, True, True),
    ('bumpy_5120', 'bumpy(4, seed=3)', 60.0, True, False),
    ('bumpy_20480', 'bumpy(5, seed=3)', 60.0, False, False),
    ('dimpled_dumbbell', "bundled('dimpled_dumbbell')", 60.0, True, True),
]

WORKER = r'''
import json, resource, sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
import trimesh
from cage_planner.core import Polyhedron, find_immobilizing_grasps

def ico(s):
    return Polyhedron.from_trimesh(trimesh.creation.icosphere(subdivisions=s))

def uv(a, b):
    return Polyhedron.from_trimesh(trimesh.creation.uv_sphere(count=[a, b]))

def bumpy(s, seed, amplitude=0.02):
    """A scan-like blob: an icosphere with seeded radial noise."""
    mesh = trimesh.creation.icosphere(subdivisions=s)
    radius = 1 + np.random.default_rng(seed).uniform(-amplitude, amplitude, len(mesh.vertices))
    return Polyhedron.from_arrays(mesh.vertices * radius[:, None], mesh.faces)

def bundled(name):
    from cage_planner.objects import bundled as b
    return Polyhedron.from_trimesh(b.load(name))

mode, expression, limit, cap_mb = sys.argv[2], sys.argv[3], float(sys.argv[4]), int(sys.argv[5])
if cap_mb:
    resource.setrlimit(resource.RLIMIT_AS, (cap_mb << 20, cap_mb << 20))
poly = eval(expression)
options = {'new': {}, 'plain': dict(prune=False, min_depth=0.0, dedupe_copies=False),
           'old': {}}[mode]
t0 = time.perf_counter()
out = {'faces': poly.n_faces}
try:
    ranked = find_immobilizing_grasps(poly, time_limit=limit, **options)
    out.update(kept=len(ranked), partial=getattr(ranked, 'partial', None),
               stats=getattr(ranked, 'stats', None))
except MemoryError:
    out['error'] = f'MemoryError (address space capped at {cap_mb} MB)'
except Exception as exc:  # the old code raises SearchLimitError at its time limit
    out['error'] = f'{type(exc).__name__}: {exc}'
out['seconds'] = time.perf_counter() - t0
out['peak_mb'] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(out))
'''


def run_case(tree, mode, expression, limit, cap_mb=0) -> dict:
    """Run one case in a fresh interpreter; return its JSON line."""
    done = subprocess.run([sys.executable, '-c', WORKER, str(tree), mode, expression,
                           str(limit), str(cap_mb)], capture_output=True, text=True)
    lines = done.stdout.strip().splitlines()
    if done.returncode or not lines:
        return {'error': (done.stderr.strip().splitlines() or ['?'])[-1]}
    return json.loads(lines[-1])


def _row(name, mode, out) -> str:
    if 'error' in out and 'seconds' not in out:
        return f'{name:18s} {mode:6s} failed: {out["error"]}'
    stats = out.get('stats') or {}
    what = (f'screened {stats.get("screened", "?"):>6} minima {stats.get("minima", "?"):>5} '
            f'kept {out.get("kept", "-"):>4}' + (' PARTIAL' if out.get('partial') else ''))
    if 'error' in out:
        what = out['error'][:60]
    return (f'{name:18s} {mode:6s} {out["faces"]:6d} faces {out["seconds"]:8.2f} s '
            f'{out["peak_mb"]:7.0f} MB  {what}')


def bench_grasps(old_tree, old_memory_mb, quick) -> None:
    """Print one line per case and mode."""
    print('case               mode    size          time     peak  screened / kept')
    for name, expression, limit, plain, old in CASES:
        if quick and '20480' in name:
            continue
        print(_row(name, 'new', run_case(HERE, 'new', expression, limit)), flush=True)
        if plain:
            print(_row(name, 'plain', run_case(HERE, 'plain', expression, limit)), flush=True)
        if old and old_tree:
            print(_row(name, 'old', run_case(old_tree, 'old', expression, limit, old_memory_mb)),
                  flush=True)


def bench_solve(repeats=3) -> None:
    """Whole-process wall time of ``cage-planner solve`` on a 1k-face object, and its imports."""
    sys.path.insert(0, str(HERE))
    from cage_planner.objects import families
    mesh, (p1, p2) = families.FAMILIES['local_cage'](1_000)
    path = Path('/tmp/bench_grasps_local_cage_1000.stl')
    mesh.export(path)
    exe = Path(sys.executable).with_name('cage-planner')
    env = {**os.environ, 'PYTHONPATH': str(HERE)}
    argv = [str(exe), 'solve', str(path), '--grasp', *map(repr, [*p1, *p2]), '--json']
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        done = subprocess.run(argv, capture_output=True, text=True, env=env)
        times.append(time.perf_counter() - t0)
        assert done.returncode == 0, done.stderr
    answer = json.loads(done.stdout)
    print(f'solve local_cage_1000 ({len(mesh.faces)} faces): whole process '
          f'{min(times):.2f} s best of {repeats} (search {answer["seconds"]:.3f} s, '
          f'nodes_total {answer["nodes_total"]})')
    done = subprocess.run([sys.executable, '-X', 'importtime', '-c',
                           'import cage_planner.app.cli'], capture_output=True, text=True,
                          env=env)
    cumulative = {}
    for line in done.stderr.splitlines():
        parts = line.split('|')
        if len(parts) == 3 and parts[1].strip().isdigit():
            cumulative.setdefault(parts[2].strip(), int(parts[1]) / 1e6)  # first import
    watched = ('cage_planner.app.cli', 'cage_planner.core.polyhedron', 'numpy', 'trimesh',
               'trimesh.bounds', 'scipy.sparse', 'scipy.sparse.csgraph', 'scipy.spatial',
               'scipy.optimize')
    print('start-up, cumulative import times (-X importtime; nested in each other): '
          + ', '.join(f'{k} {cumulative[k]:.2f} s' for k in watched if k in cumulative))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--old-tree', type=Path, default=None,
                        help='checkout whose cage_planner is the "old" mode')
    parser.add_argument('--old-memory-mb', type=int, default=3000)
    parser.add_argument('--quick', action='store_true', help='skip the 20k-face case')
    parser.add_argument('--no-solve', action='store_true')
    args = parser.parse_args(argv)
    bench_grasps(args.old_tree, args.old_memory_mb, args.quick)
    if not args.no_solve:
        bench_solve()
    return 0


if __name__ == '__main__':
    sys.exit(main())
