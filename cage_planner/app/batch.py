"""
Immobilizing grasps of many objects on a Dask cluster: ``cage-planner batch``.

Each object (a mesh file or a URDF) is one task of a ``dask.distributed``
cluster: the task prepares the object (:func:`prepare_mesh_file`) and
enumerates the immobilizing grasps of each body. Without a scheduler
address an embedded :class:`~distributed.LocalCluster` is started on the
loopback interface only (worker processes, one thread each: the core holds
the GIL), with no dashboard; with one, the run connects a ``Client`` to it
and is otherwise the same (its workers must have cage_planner installed).

One JSON line per object is appended to the output as its task finishes
(``as_completed``), flushed per line::

    {"file": ABS_PATH, "caged": bool, "report": PIPELINE_REPORT | null,
     "bodies": [{"body": i, "vertices": n, "faces": n, "partial": bool,
                 "grasps": [{"grasp", "sigma_0", "sigma_max", "robustness",
                             "relative_robustness"}, ...],
                 "error": ERROR | null}, ...],
     "error": ERROR | null, "seconds": s, "cpu_seconds": s,
     "worker": ADDRESS | null}

with ``ERROR = {"type": class name, "message": str, "step": step}``: the
pipeline step that refused the object (``load``, ``urdf``, ``holes``, ...),
``grasps`` for the enumeration, ``worker`` for a task whose worker died,
``task`` for a task that failed otherwise outside the object's code.

Resume: objects already in the output (matched by absolute path) are
skipped; a line that does not parse (a run killed mid-write) is dropped
from the file and its object done again. Lines of objects not among the
inputs are kept as they are.
"""

from __future__ import annotations

import glob
import json
import os
from pathlib import Path
import sys
import time

import numpy as np
import trimesh

from ..core import CagePlannerError, find_immobilizing_grasps, prepare_mesh_file

#: File suffixes a folder is searched for: what trimesh reads, and URDF.
MESH_SUFFIXES = tuple(sorted({'.' + kind for kind in trimesh.available_formats()
                              if '_' not in kind} | {'.urdf'}))

#: Times the scheduler of the embedded cluster reruns a task whose worker
#: died before it reports the task as failed (dask's default is 3: an object
#: that kills its worker would cost four worker restarts).
ALLOWED_FAILURES = 1

#: Tasks the embedded scheduler sends a worker per thread. A dying worker
#: counts against every task it was sent, so with dask's default (1.1: two
#: tasks for one thread) an innocent object queued behind one that kills its
#: worker could be reported failed too; 1.0 sends only the one it runs.
WORKER_SATURATION = 1.0

#: Steps of the pipeline an error message may start with (``'step: ...'``).
PIPELINE_STEPS = ('load', 'urdf', 'units', 'normalise', 'pieces', 'holes', 'orient',
                  'union', 'clean', 'validate')


# ------------------------------------------------------------------ inputs
def expand_inputs(inputs) -> list:
    """
    Return the object files named by ``inputs``: absolute, unique, in order.

    Parameters
    ----------
    inputs : iterable of str
        Files (taken as given, whatever their suffix), folders (searched
        recursively for :data:`MESH_SUFFIXES`, case-insensitive, sorted) or
        glob patterns (``**`` recurses; a matched folder is searched as a
        folder).

    Raises
    ------
    CagePlannerError
        An input that names no file.

    """
    found, seen = [], set()

    def add(path):
        path = Path(path).resolve()
        if path not in seen:
            seen.add(path)
            found.append(path)

    for item in inputs:
        path = Path(item)
        if path.is_file():
            add(path)
        elif path.is_dir():
            for file in _folder_files(path):
                add(file)
        else:
            matches = sorted(glob.glob(item, recursive=True))
            files = [m for m in matches if Path(m).is_file()]
            for match in matches:
                if Path(match).is_dir():
                    files += _folder_files(Path(match))
            if not files:
                raise CagePlannerError(f'batch: {item!r} names no file, folder or match')
            for file in files:
                add(file)
    return found


def _folder_files(folder: Path) -> list:
    return sorted(p for p in folder.rglob('*')
                  if p.is_file() and p.name.lower().endswith(MESH_SUFFIXES))


# ------------------------------------------------------------------ output
def read_done(out) -> dict:
    """
    Return the records already in ``out`` by file, repairing the file.

    A line that is not a JSON record with a ``file`` (truncated by a killed
    run, or corrupt) is dropped: the file is rewritten without it, so the
    object is done again and appended. A missing file is an empty result.
    """
    out = Path(out)
    if not out.exists():
        return {}
    done, kept, dropped = {}, [], 0
    with open(out, encoding='utf-8', errors='replace') as stream:
        for line in stream:
            try:
                record = json.loads(line)
                file = record['file']
            except (ValueError, TypeError, KeyError):
                dropped += line.strip() != ''
                continue
            done[file] = record
            kept.append(line if line.endswith('\n') else line + '\n')
    if dropped or (kept and not _ends_with_newline(out)):
        partial = out.with_name(out.name + '.repair')
        partial.write_text(''.join(kept), encoding='utf-8')
        os.replace(partial, out)
    return done


def _ends_with_newline(path: Path) -> bool:
    with open(path, 'rb') as stream:
        stream.seek(-1, os.SEEK_END)
        return stream.read(1) == b'\n'


# -------------------------------------------------------------------- task
def enumerate_grasps(body, top, time_limit) -> tuple:
    """
    Return ``(ranked, partial)``: the one call of the core's enumeration.

    ``partial`` is True when the enumeration stopped at its time limit and
    returned what it had (a result with a true ``partial`` attribute); an
    enumeration that raises :class:`SearchLimitError` instead is reported by
    the caller as the body's error.
    """
    ranked = find_immobilizing_grasps(body, top, time_limit=time_limit)
    return list(ranked), bool(getattr(ranked, 'partial', False))


def solve_object(path, *, units=None, scale=1.0, time_limit=None, top=None) -> dict:
    """
    Prepare one object file and enumerate its grasps: the task run by a worker.

    Never raises for a bad object: an error of the pipeline, or of one
    body's enumeration, is recorded in the returned line (see the module
    doc); ``time_limit`` (seconds) bounds the enumeration of all bodies
    together.
    """
    t0, cpu0 = time.perf_counter(), time.thread_time()
    record = {'file': str(path), 'caged': False, 'report': None, 'bodies': [],
              'error': None, 'seconds': None, 'cpu_seconds': None,
              'worker': _worker_address()}
    try:
        prepared = prepare_mesh_file(path, units=units, scale=scale)
    except Exception as exc:  # a bad object is an answer, not the end of the run
        record['error'] = error_dict(exc, _step_of(exc))
        prepared = None
    if prepared is not None:
        record['report'] = prepared.report.to_dict()
        deadline = None if time_limit is None else time.perf_counter() + time_limit
        for i, body in enumerate(prepared.bodies):
            entry = {'body': i, 'vertices': body.n_vertices, 'triangles': len(body.faces),
                     'faces': body.n_faces,
                     'partial': False, 'grasps': [], 'error': None}
            remaining = None if deadline is None else max(0.0, deadline - time.perf_counter())
            try:
                ranked, entry['partial'] = enumerate_grasps(body, top, remaining)
            except Exception as exc:
                entry['error'] = error_dict(exc, 'grasps')
            else:
                entry['grasps'] = [grasp_dict(r) for r in ranked]
            record['bodies'].append(entry)
        record['caged'] = any(entry['grasps'] for entry in record['bodies'])
    record['seconds'] = time.perf_counter() - t0
    record['cpu_seconds'] = time.thread_time() - cpu0  # this task's thread: load-independent
    return record


def grasp_dict(ranked) -> dict:
    """Return one ranked cage (:class:`RankedCage`) as a line's grasp entry."""
    return {'grasp': ranked.grasp.to_dict(), 'sigma_0': ranked.grasp.distance,
            'sigma_max': ranked.result.maximal.sigma, 'robustness': ranked.robustness,
            'relative_robustness': ranked.relative_robustness}


def error_dict(exc: BaseException, step: str) -> dict:
    """Return an error as a line's ``error`` entry."""
    return {'type': type(exc).__name__, 'message': str(exc), 'step': step}


def crash_record(path, exc: BaseException) -> dict:
    """
    Return the line of an object whose task failed outside :func:`solve_object`.

    The step is ``worker`` when the worker process died running it (dask's
    ``KilledWorker``), ``task`` otherwise (e.g. a worker without cage_planner).
    """
    step = 'worker' if type(exc).__name__ == 'KilledWorker' else 'task'
    return {'file': str(path), 'caged': False, 'report': None, 'bodies': [],
            'error': error_dict(exc, step), 'seconds': None, 'cpu_seconds': None,
            'worker': None}


def _step_of(exc: BaseException) -> str:
    head = str(exc).split(':', 1)[0]
    return head if isinstance(exc, CagePlannerError) and head in PIPELINE_STEPS else 'pipeline'


def _worker_address():
    try:
        from distributed import get_worker
        return get_worker().address
    except (ImportError, ValueError):
        return None  # not in a dask worker (called in-process)


# ----------------------------------------------------------------- summary
def outcome(record: dict) -> str:
    """
    Return ``'caged'``, ``'no cage'``, the partial note or the refusal reason of one line.

    A reason is ``'step: ErrorType'``: of the object's error, or of its
    first body's when every body failed.
    """
    if record['caged']:
        return 'caged'
    errors = [record['error']] if record['error'] else []
    bodies = record['bodies']
    if not errors and bodies and all(b['error'] for b in bodies):
        errors = [bodies[0]['error']]
    if errors:
        return f"{errors[0]['step']}: {errors[0]['type']}"
    if any(b.get('partial') for b in bodies):
        return 'no cage found by the time limit (partial)'
    return 'no cage'


def summarise(records, computed: int) -> dict:
    """
    Return the closing summary of ``records`` (the lines of this run's inputs).

    Keys: ``objects``, ``computed`` (this run), ``resumed``, ``caged``,
    ``no_cage``, ``refused`` (count by reason), ``seconds`` (p50, p90, max
    per object over the lines that have a time, or None).
    """
    records = list(records)
    refused = {}
    caged = no_cage = 0
    for record in records:
        result = outcome(record)
        if result == 'caged':
            caged += 1
        elif result == 'no cage':
            no_cage += 1
        else:
            refused[result] = refused.get(result, 0) + 1
    times = [r['seconds'] for r in records if r.get('seconds') is not None]
    seconds = None
    if times:
        p50, p90 = np.percentile(times, [50, 90])
        seconds = {'p50': float(p50), 'p90': float(p90), 'max': float(max(times))}
    return {'objects': len(records), 'computed': computed, 'resumed': len(records) - computed,
            'caged': caged, 'no_cage': no_cage, 'refused': dict(sorted(refused.items())),
            'seconds': seconds}


def format_summary(summary: dict, wall: float | None = None) -> str:
    """Return the summary as text lines for people."""
    lines = [f"objects: {summary['objects']} ({summary['computed']} computed now, "
             f"{summary['resumed']} already in the output)",
             f"with a cage: {summary['caged']}, no cage: {summary['no_cage']}, "
             f"refused: {sum(summary['refused'].values())}"]
    lines += [f'  refused at {reason}: {count}' for reason, count in summary['refused'].items()]
    if summary['seconds']:
        s = summary['seconds']
        lines.append(f"time per object: p50 {s['p50']:.3g} s, p90 {s['p90']:.3g} s, "
                     f"max {s['max']:.3g} s")
    if wall is not None:
        lines.append(f'wall time: {wall:.3g} s')
    return '\n'.join(lines)


def plot_summary(records, path) -> Path:
    """
    Draw the distribution of cage depth and of time per object to a PNG.

    The depth of an object is its best cage's robustness (sigma_max -
    sigma_0, over its bodies), in millimetres.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator
    records = list(records)
    depths = [1e3 * max(g['robustness'] for b in r['bodies'] for g in b['grasps'])
              for r in records if r['caged']]
    times = [r['seconds'] for r in records if r.get('seconds') is not None]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    left.hist(depths, bins=max(1, min(30, len(depths))))
    left.set_xlabel('cage depth sigma_max - sigma_0 of the best cage (mm)')
    left.set_ylabel('objects')
    left.set_title(f'{len(depths)} caged object(s)')
    right.hist(times, bins=max(1, min(30, len(times))))
    right.set_xlabel('time per object (s)')
    right.set_ylabel('objects')
    right.set_title(f'{len(times)} object(s)')
    for axes in (left, right):
        axes.yaxis.set_major_locator(MaxNLocator(integer=True))
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# --------------------------------------------------------------------- run
def local_cluster(workers: int | None = None):
    """
    Start the embedded cluster: ``workers`` processes (default: the usable cores).

    Loopback only (``127.0.0.1``, random ports, the scheduler's HTTP routes
    too), no dashboard, one thread per worker, one task sent per worker
    (:data:`WORKER_SATURATION`), :data:`ALLOWED_FAILURES` reruns.
    """
    import dask
    from distributed import LocalCluster
    n = workers if workers is not None else len(os.sched_getaffinity(0))
    with dask.config.set({'distributed.scheduler.worker-saturation': WORKER_SATURATION}):
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                            host='127.0.0.1', scheduler_port=0, dashboard_address=None,
                            scheduler_kwargs={'dashboard_address': '127.0.0.1:0',
                                              'allowed_failures': ALLOWED_FAILURES})


def run_batch(inputs, out, *, scheduler=None, workers=None, time_limit=None, top=None,
              units=None, scale=1.0, progress=None, log=sys.stderr, task=solve_object) -> dict:
    """
    Run every object of ``inputs`` not yet in ``out`` and return the summary.

    Parameters
    ----------
    inputs : iterable of str
        As :func:`expand_inputs`.
    out : str or Path
        The JSON-lines output, appended to (resumed).
    scheduler : str, optional
        Address of a running scheduler; default: an embedded cluster.
    workers : int, optional
        Worker processes of the embedded cluster.
    time_limit, top, units, scale
        Per object: as :func:`solve_object`.
    progress : bool, optional
        Show a progress bar on ``log``; default: when ``log`` is a terminal.
    log : file
        Where the progress bar goes.
    task : callable
        The function run per object (:func:`solve_object`; tests swap it).

    Returns
    -------
    dict
        :func:`summarise` of the inputs' lines, plus ``wall`` (seconds) and
        ``records`` (those lines, in the inputs' order).

    """
    t0 = time.perf_counter()
    if scheduler is not None and workers is not None:
        raise CagePlannerError('batch: --workers sizes the embedded cluster; '
                               'it cannot be used with --scheduler')
    if workers is not None and workers < 1:
        raise CagePlannerError('batch: --workers must be at least 1')
    if top is not None and top < 1:
        raise CagePlannerError('batch: --top must be at least 1')
    paths = expand_inputs(inputs)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    done = read_done(out)
    pending = [p for p in paths if str(p) not in done]
    records = {str(p): done[str(p)] for p in paths if str(p) in done}
    if pending:
        records.update(_compute(pending, out, scheduler, workers, progress, log, task,
                                {'units': units, 'scale': scale, 'time_limit': time_limit,
                                 'top': top}))
    lines = [records[str(p)] for p in paths if str(p) in records]
    summary = summarise(lines, len(pending))
    summary['wall'] = time.perf_counter() - t0
    summary['records'] = lines
    return summary


def _compute(pending, out, scheduler, workers, progress, log, task, options) -> dict:
    from distributed import as_completed, Client
    from tqdm import tqdm
    cluster = None
    if scheduler is None:
        cluster = local_cluster(workers)
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler)
        except OSError as exc:  # refused, unreachable, timed out
            raise CagePlannerError(f'batch: cannot reach the scheduler {scheduler}: {exc}') \
                from exc
    records = {}
    try:
        futures = {client.submit(task, str(path), pure=False, **options): path
                   for path in pending}
        show = progress if progress is not None else log.isatty()
        with open(out, 'a', encoding='utf-8') as stream, \
                tqdm(total=len(pending), file=log, disable=not show, unit='object') as bar:
            for future in as_completed(futures):
                path = futures.pop(future)
                if future.status == 'finished':
                    record = future.result()
                else:
                    record = crash_record(path, future.exception())
                stream.write(json.dumps(record) + '\n')
                stream.flush()
                records[str(path)] = record
                bar.update(1)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return records


# --------------------------------------------------------------------- CLI
def add_arguments(parser) -> None:
    """Add the ``batch`` subcommand's arguments to its parser."""
    parser.add_argument('inputs', nargs='+', metavar='INPUT',
                        help='mesh files or URDFs, folders (searched recursively for '
                             f"{' '.join(MESH_SUFFIXES)}) or glob patterns")
    parser.add_argument('--out', required=True, metavar='RESULTS.jsonl',
                        help='one JSON line per object, appended; objects already in it '
                             'are skipped (resume)')
    parser.add_argument('--scheduler', metavar='ADDRESS',
                        help='a running dask scheduler (default: an embedded local cluster)')
    parser.add_argument('--workers', type=int, metavar='N',
                        help='worker processes of the embedded cluster (default: the cores)')
    parser.add_argument('--time-limit', type=float, metavar='S',
                        help='seconds for the grasp enumeration of each object')
    parser.add_argument('--top', type=int, metavar='K', help='best K grasps per body only')
    parser.add_argument('--units', choices=('m', 'cm', 'mm', 'in'),
                        help="unit of the files' coordinates (default m)")
    parser.add_argument('--scale', type=float, default=1.0, help='extra factor on coordinates')
    parser.add_argument('--summary-plot', metavar='FILE.png',
                        help='draw the distributions of cage depth and time per object')


def main(args) -> int:
    """Run the ``batch`` subcommand (parsed ``args``) and print the summary."""
    try:
        summary = run_batch(args.inputs, args.out, scheduler=args.scheduler,
                            workers=args.workers, time_limit=args.time_limit, top=args.top,
                            units=args.units, scale=args.scale)
    except KeyboardInterrupt:
        print(f'cage-planner: interrupted; the finished objects are in {args.out}: run the '
              'same command again to resume', file=sys.stderr)
        return 130
    print(format_summary(summary, summary['wall']))
    if args.summary_plot:
        print(f"summary plot: {plot_summary(summary['records'], args.summary_plot)}")
    return 0
