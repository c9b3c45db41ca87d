"""The two search engines side by side: plan_cage CPU time, nodes, peak memory, mesh size.

Runs ``plan_cage`` with the compiled engine (core/kernels.py) and with the
plain-Python reference (``CAGE_PLANNER_ENGINE=python``) in the same process,
interleaved (compiled, python, compiled, ...), and prints the best CPU time
(``time.process_time``: the machine is shared) of each, their ratio, and
whether the two answers are identical (``CagingResult.to_dict()`` less its
wall time and ``pairs_evaluated``, the work each engine's look-ahead schedule
did: ``search.COMPILED_LOOKAHEAD``). The kernels are loaded before the first
timing (numba's cached compile: see README, performance), as in a long-lived
worker.

Usage::

    .venv/bin/python bench/bench_engines.py                       # default cases
    .venv/bin/python bench/bench_engines.py --only 'local_cage(20000)' --python-max-faces 0
    .venv/bin/python bench/bench_engines.py --json out/engines.json
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_search import PeakRSS  # noqa: E402
import numpy as np  # noqa: E402

from cage_planner.core import plan_cage, Polyhedron  # noqa: E402
from cage_planner.core.search import warm_up  # noqa: E402
from cage_planner.objects import bundled, families  # noqa: E402

CASES = ['bundled:dimpled_dumbbell', 'bundled:pocket_block', 'local_cage(3000)',
         'local_cage(20000)', 'worst_case(3000)', 'worst_case(10000)', 'local_cage(100000)',
         'worst_case(20000)']


def build(case: str):
    """Return ``(Polyhedron, p1, p2)`` of a case name."""
    if case.startswith('bundled:'):
        name = case.split(':', 1)[1]
        return (Polyhedron.from_trimesh(bundled.load(name)),
                *map(np.asarray, bundled.BUNDLED[name].demo_grasp))
    family, size = case.rstrip(')').split('(')
    mesh, (p1, p2) = families.FAMILIES[family](int(size))
    return Polyhedron.from_trimesh(mesh, max_faces=10_000_000), np.asarray(p1), np.asarray(p2)


def timed(engine: str, poly, p1, p2):
    """Return ``(cpu seconds, peak RSS increase MB, result dict)`` of one plan_cage."""
    os.environ['CAGE_PLANNER_ENGINE'] = engine
    with PeakRSS() as peak:
        t0 = time.process_time()
        result = plan_cage(poly, p1, p2)
        seconds = time.process_time() - t0
    out = result.to_dict()
    out.pop('seconds', None)
    out.pop('pairs_evaluated', None)   # the work of each engine's schedule (search.py)
    return seconds, peak.increase_mb, out, result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--only', nargs='+', metavar='CASE', help='run only these cases')
    parser.add_argument('--repeat', type=int, default=0,
                        help='runs per engine (default: 20 below 1k steps, 3 below 50k, else 1)')
    parser.add_argument('--python-max-faces', type=int, default=20_000,
                        help='skip the Python engine above this size (it is slow)')
    parser.add_argument('--json', help='also write the rows as JSON')
    args = parser.parse_args(argv)
    warm_up()
    rows = []
    header = (f"{'case':26s} {'faces':>7s} {'steps':>8s} {'evaluated':>9s} {'compiled_s':>10s} "
              f"{'python_s':>9s} {'ratio':>6s} {'c_MB':>7s} {'py_MB':>7s} same")
    print(header)
    print('-' * len(header))
    for case in args.only or CASES:
        poly, p1, p2 = build(case)
        first = timed('compiled', poly, p1, p2)
        steps = first[3].steps
        repeat = args.repeat or (20 if steps < 1000 else 3 if steps < 50_000 else 1)
        python = poly.n_faces <= args.python_max_faces
        best = {'compiled': [first[0], first[1]], 'python': [None, None]}
        answers = {'compiled': first[2]}
        for k in range(repeat):
            for engine in (('python', 'compiled') if python else ('compiled',)):
                if engine == 'compiled' and k == 0:
                    continue
                seconds, mb, out, _ = timed(engine, poly, p1, p2)
                answers[engine] = out
                old = best[engine]
                old[0] = seconds if old[0] is None else min(old[0], seconds)
                old[1] = mb if old[1] is None else max(old[1], mb)
        c, py = best['compiled'], best['python']
        same = '-' if 'python' not in answers else str(answers['python'] == answers['compiled'])
        ratio = None if py[0] is None else py[0] / c[0]
        row = dict(case=case, faces=poly.n_faces, steps=steps,
                   nodes_evaluated=first[3].nodes_evaluated, compiled_seconds=c[0],
                   python_seconds=py[0], ratio=ratio, compiled_peak_mb=c[1],
                   python_peak_mb=py[1], identical=same)
        rows.append(row)

        def fmt(value, spec):
            return '-' if value is None else format(value, spec)
        print(f'{case:26s} {poly.n_faces:7d} {steps:8d} {row["nodes_evaluated"]:9d} '
              f'{c[0]:10.4f} {fmt(py[0], "9.4f")} {fmt(ratio, "6.1f")} {c[1]:7.1f} '
              f'{fmt(py[1], "7.1f")} {same}', flush=True)
    os.environ.pop('CAGE_PLANNER_ENGINE', None)
    print('seconds: best CPU time of plan_cage (squeeze + search + analysis); MB: peak RSS '
          'increase during the call (5 ms sampler); same: identical answers (less '
          "pairs_evaluated, which counts each schedule's work)")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
