"""
Throughput of ``cage-planner batch`` against the number of workers.

Writes a generated set of objects to a temporary folder (the bundled
objects and the benchmark families ``local_cage`` and ``worst_case`` at a
few resolutions, about 20 in all), then for each worker count runs
:func:`cage_planner.app.batch.run_batch` on a fresh embedded-style cluster
(:func:`~cage_planner.app.batch.local_cluster`) into a fresh output file and
prints objects per second and per hour. The cluster is started, and each
worker has imported the core, before the clock starts (that start is
printed apart): the figures are the steady rate of a long run. The load
average is printed too: the machine may be shared, and then the task CPU
seconds (thread time in the workers) tell how many cores the run really
had.

Usage::

    .venv/bin/python bench/bench_batch.py                  # workers 1 and 2
    .venv/bin/python bench/bench_batch.py --workers 1 2 --repeat 2

Wall-clock seconds of one run on this machine: run it on an idle machine.
"""

import argparse
import importlib
import os
from pathlib import Path
import sys
import tempfile
import time

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cage_planner.app import batch  # noqa: E402
from distributed import Client  # noqa: E402
from cage_planner.objects import bundled as bundled_meshes  # noqa: E402
from cage_planner.objects import families  # noqa: E402

#: Face counts of the two families in the set (with the 5 bundled objects
#: other than the 672-face dumbbell: 5 + 8 + 7 = 20 objects).
LOCAL_CAGE_FACES = (100, 150, 200, 250, 300, 350, 400, 450)
WORST_CASE_FACES = (100, 150, 200, 250, 300, 350, 400)
BUNDLED = ('crossed_grooves', 'pocket_block', 'convex_generic', 'ring', 'grooved_pieces')


def write_objects(folder: Path) -> list:
    """Write the benchmark's objects as PLY/OBJ files; return their paths."""
    paths = []
    for name in BUNDLED:
        path = folder / f'{name}.obj'
        bundled_meshes.load(name).export(path)
        paths.append(path)
    for family, sizes in ((families.local_cage, LOCAL_CAGE_FACES),
                          (families.worst_case, WORST_CASE_FACES)):
        for n in sizes:
            path = folder / f'{family.__name__}_{n}.obj'
            family(n)[0].export(path)
            paths.append(path)
    return paths


def run(folder: Path, workers: int, out: Path) -> dict:
    """Run the batch on ``workers`` workers; return its figures."""
    t0 = time.perf_counter()
    with batch.local_cluster(workers) as cluster:
        with Client(cluster) as client:  # each worker imports the core before the clock
            client.run(importlib.import_module, 'cage_planner.app.batch')
        started = time.perf_counter() - t0
        summary = batch.run_batch([str(folder)], out, scheduler=cluster.scheduler_address,
                                  progress=False)
    objects = summary['computed']
    cpu = sum(r['cpu_seconds'] for r in summary['records'])
    return {'cpu': cpu, 'workers': workers, 'objects': objects, 'cluster_start': started,
            'wall': summary['wall'], 'per_second': objects / summary['wall'],
            'per_hour': 3600 * objects / summary['wall'], 'summary': summary}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--workers', type=int, nargs='+', default=[1, 2])
    parser.add_argument('--repeat', type=int, default=1, help='runs per worker count')
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix='bench_batch_') as tmp:
        folder = Path(tmp) / 'objects'
        folder.mkdir()
        paths = write_objects(folder)
        print(f'{len(paths)} objects; load average {os.getloadavg()[0]:.2f} at the start')
        rows = []
        for workers in args.workers:
            for k in range(args.repeat):
                row = run(folder, workers, Path(tmp) / f'out_{workers}_{k}.jsonl')
                rows.append(row)
                s = row['summary']['seconds']
                print(f"workers {workers}: {row['objects']} objects in {row['wall']:.2f} s "
                      f"= {row['per_second']:.2f} objects/s = {row['per_hour']:.0f} objects/h "
                      f"(cluster start {row['cluster_start']:.1f} s apart; per object p50 "
                      f"{s['p50']:.2f} s, p90 {s['p90']:.2f} s, max {s['max']:.2f} s; "
                      f"caged {row['summary']['caged']}; load {os.getloadavg()[0]:.2f}); "
                      f"task CPU {row['cpu']:.2f} s = {row['cpu'] / row['wall']:.2f} busy cores, "
                      f"{3600 * row['objects'] / row['cpu']:.0f} objects per CPU-hour")
        best = {w: max(r['per_second'] for r in rows if r['workers'] == w) for w in args.workers}
        if 1 in best:
            for w in args.workers:
                print(f'speed-up with {w} worker(s): {best[w] / best[1]:.2f}x')
    return 0


if __name__ == '__main__':
    sys.exit(main())
