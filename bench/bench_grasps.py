"""Time and peak memory of ``grasps`` (find_immobilizing_grasps), and ``solve`` start-up.

Each case runs in a fresh process (peak RSS from ``resource.getrusage``, CPU
time from ``time.process_time``: the machine is shared, so CPU time is the
figure to compare; ``--repeat N`` keeps the best of N), in up to four modes:

* ``new``: the defaults (pruned, bounded screen; min depth; dedupe; the
  enumeration's fast path: results assembled for listed cages only, minima
  classified once, the compiled engine for many searches, records kept);
* ``base``: the same with ``fast=False``: every minimum searched and
  assembled through ``plan_cage_at_node`` as on main before the fast path
  (the same answers; the baseline of the same run);
* ``npscr``: the defaults, but the first-order screen always in numpy (as
  before the compiled screen: ``SCREEN_COMPILED_*FROM`` out of reach), the
  baseline of ``new``'s compiled screen (``--numpy-screen``);
* ``plain``: without pruning, min depth or dedupe
  (``prune=False, min_depth=0, dedupe_copies=False``): the answers before
  issue 8, with the bounded blocks (``--plain``);
* ``old``: another checkout's code (``--old-tree PATH``, e.g. main before
  issue 8), memory capped by ``--old-memory-mb`` so that a case that needed
  gigabytes fails with MemoryError instead of swamping a shared machine.

``--screen`` times the screen alone (``screen_minima``, pruned, after one
warm-up call of each engine, which loads the kernels): numpy and compiled
alternately in one process, best CPU time of ``--repeat`` (at least 3) each,
and checks that both give the same keys and openings, bit for bit.

Then ``solve`` as a whole process (``cage-planner solve`` on a 1k-face
object, this tree first on PYTHONPATH) and where its start-up goes
(``python -X importtime``).

Usage::

    .venv/bin/python bench/bench_grasps.py [--old-tree /path/to/old/checkout] [--quick]
        [--repeat N] [--only bumpy_5120 ...] [--plain] [--numpy-screen] [--no-base]
        [--screen] [--no-solve]

Columns: wall and CPU seconds of ``find_immobilizing_grasps`` (after the mesh
is built), peak RSS of the process, faces, then the enumeration's stats:
nodes passing the screen, minima (plateau minima among them), searches run
(one full search per true minimum), results assembled (the listed cages'
``CagingResult``), cages kept.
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

#: (name, build expression, time limit, run base, run old)
CASES = [
    ('icosphere_1280', 'ico(3)', 60.0, True, True),
    ('bumpy_1280', 'bumpy(3, seed=3)', 60.0, True, False),
    ('uv_sphere_1792', 'uv(16, 32)', 60.0, True, True),
    ('bumpy_5120', 'bumpy(4, seed=3)', 180.0, True, False),
    # noise 0.005 of the radius, about half of bumpy_5120's relative to the
    # edge length (at 0.02 a 20k-face blob is far rougher: 110,939 minima,
    # 52x the 5k one's, about 15 minutes of searches)
    ('bumpy_20480', 'bumpy(5, seed=3, amplitude=0.005)', 300.0, False, False),
    ('dimpled_dumbbell', "bundled('dimpled_dumbbell')", 60.0, True, True),
]

#: The mesh builders of the CASES' expressions (after ``sys.path`` is set in a worker).
BUILDERS = r'''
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
'''

WORKER = r'''
import json, resource, sys, time
sys.path.insert(0, sys.argv[1])
''' + BUILDERS + r'''
mode, expression, limit, cap_mb = sys.argv[2], sys.argv[3], float(sys.argv[4]), int(sys.argv[5])
if cap_mb:
    resource.setrlimit(resource.RLIMIT_AS, (cap_mb << 20, cap_mb << 20))
poly = eval(expression)
if mode == 'npscr':   # the numpy screen, as before the compiled one
    from cage_planner.core import immobilizing
    immobilizing.SCREEN_COMPILED_FROM = immobilizing.SCREEN_COMPILED_LOADED_FROM = float('inf')
options = {'new': {}, 'base': dict(fast=False), 'npscr': {},
           'plain': dict(prune=False, min_depth=0.0, dedupe_copies=False), 'old': {}}[mode]
t0, c0 = time.perf_counter(), time.process_time()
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
out['cpu'] = time.process_time() - c0
out['peak_mb'] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(out))
'''


SCREEN_WORKER = r'''
import json, sys, time
sys.path.insert(0, sys.argv[1])
''' + BUILDERS + r'''
from cage_planner.core.immobilizing import screen_minima
poly, repeat = eval(sys.argv[2]), int(sys.argv[3])
best, found, first = {}, {}, {}
for engine in ('python', 'compiled', 'python', 'compiled'):   # warm-up: load the kernels
    c0 = time.process_time()
    found[engine] = screen_minima(poly, engine=engine)
    first.setdefault(engine, time.process_time() - c0)
for _ in range(repeat):
    for engine in ('python', 'compiled'):
        c0 = time.process_time()
        screen_minima(poly, engine=engine)
        best[engine] = min(best.get(engine, float('inf')), time.process_time() - c0)
(k0, d0), (k1, d1) = found['python'], found['compiled']
same = k0.tolist() == k1.tolist() and d0.tobytes() == d1.tobytes()
print(json.dumps({'faces': poly.n_faces, 'screened': len(k0), 'same': same,
                  'first': first['compiled'], **best}))
'''


def bench_screen(only, repeat) -> None:
    """Print the screen's CPU time per case, numpy and compiled interleaved in one process."""
    print('case               faces  screened   numpy s  compiled s  ratio  first compiled s '
          '(numba import, kernels loaded)  identical')
    for name, expression, _, _, _ in CASES:
        if only and not any(o in name for o in only):
            continue
        done = subprocess.run([sys.executable, '-c', SCREEN_WORKER, str(HERE), expression,
                               str(max(3, repeat))], capture_output=True, text=True)
        if done.returncode:
            print(f'{name:18s} failed: {(done.stderr.strip().splitlines() or ["?"])[-1]}')
            continue
        out = json.loads(done.stdout.strip().splitlines()[-1])
        print(f'{name:18s} {out["faces"]:6d} {out["screened"]:9d} {out["python"]:9.3f} '
              f'{out["compiled"]:11.3f} {out["python"] / out["compiled"]:6.1f} '
              f'{out["first"]:17.3f} {"":30s} {out["same"]}', flush=True)


def run_case(tree, mode, expression, limit, cap_mb=0, repeat=1) -> dict:
    """Run one case in a fresh interpreter (``repeat`` times); return the best CPU time's line."""
    best = None
    for _ in range(repeat):
        done = subprocess.run([sys.executable, '-c', WORKER, str(tree), mode, expression,
                               str(limit), str(cap_mb)], capture_output=True, text=True)
        lines = done.stdout.strip().splitlines()
        if done.returncode or not lines:
            return {'error': (done.stderr.strip().splitlines() or ['?'])[-1]}
        out = json.loads(lines[-1])
        if best is None or out.get('cpu', 0) < best.get('cpu', 0):
            best = out
    return best


def _row(name, mode, out) -> str:
    if 'error' in out and 'seconds' not in out:
        return f'{name:18s} {mode:6s} failed: {out["error"]}'
    stats = out.get('stats') or {}
    what = (f'{stats.get("screened", "?"):>6} {stats.get("minima", "?"):>6} '
            f'{stats.get("searched", "?"):>6} {stats.get("assembled", "-"):>6} '
            f'{out.get("kept", "-"):>5}' + (' PARTIAL' if out.get('partial') else ''))
    if 'error' in out:
        what = out['error'][:60]
    cpu = f'{out["cpu"]:8.2f}' if 'cpu' in out else '       -'
    return (f'{name:18s} {mode:5s} {out["faces"]:6d} {out["seconds"]:8.2f} {cpu} '
            f'{out["peak_mb"]:7.0f}  {what}')


def bench_grasps(old_tree, old_memory_mb, quick, plain=False, repeat=1, only=None,
                 numpy_screen=False, no_base=False) -> None:
    """Print one line per case and mode."""
    print('case               mode   faces  wall s   cpu s  peak MB  screened minima searched '
          'assembled kept')
    for name, expression, limit, base, old in CASES:
        if (quick and '20480' in name) or (only and not any(o in name for o in only)):
            continue
        modes = ('new', 'npscr') if numpy_screen else ('new',)
        best = {}
        for _ in range(repeat):   # the modes alternately (the machine drifts), best CPU each
            for mode in modes:
                out = run_case(HERE, mode, expression, limit)
                if mode not in best or out.get('cpu', 0) < best[mode].get('cpu', 0):
                    best[mode] = out
        for mode in modes:
            print(_row(name, mode, best[mode]), flush=True)
        if base and not no_base:
            print(_row(name, 'base', run_case(HERE, 'base', expression, limit, repeat=repeat)),
                  flush=True)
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
    parser.add_argument('--plain', action='store_true', help='also the plain (pre-issue-8) mode')
    parser.add_argument('--repeat', type=int, default=1, help='best CPU time of N runs')
    parser.add_argument('--only', nargs='*', help='cases whose name contains one of these')
    parser.add_argument('--numpy-screen', action='store_true',
                        help='also the defaults with the numpy screen (npscr)')
    parser.add_argument('--no-base', action='store_true', help='skip the base mode (minutes)')
    parser.add_argument('--screen', action='store_true',
                        help='only the screen: numpy against compiled, in one process')
    args = parser.parse_args(argv)
    if args.screen:
        bench_screen(args.only, args.repeat)
        return 0
    bench_grasps(args.old_tree, args.old_memory_mb, args.quick, args.plain, args.repeat,
                 args.only, args.numpy_screen, args.no_base)
    if not args.no_solve:
        bench_solve()
    return 0


if __name__ == '__main__':
    sys.exit(main())
