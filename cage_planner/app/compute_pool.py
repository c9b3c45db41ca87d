"""
Run caging queries in worker processes, away from the caller's interpreter.

The caging core is pure Python and numpy: a search holds the GIL almost all
the time. Run in a thread of the ROS node, it starves the executor's other
threads (a subscription callback waited seconds behind a search, measured
on a 2-core machine). :class:`ComputePool` runs each query in a worker
process instead, so the node's interpreter only converts messages and
dispatches callbacks, and concurrent queries really run in parallel.

Workers are forked from a ``forkserver`` that has imported the core once
(no fork of the multi-threaded ROS process, cheap worker start). Each job
carries the polyhedron's validated arrays, so a worker rebuilds it without
validating again; workers keep the last few polyhedra by content digest, so
repeated queries on one object reuse its feature tables and ray-cast index.

``processes = 0`` runs queries in threads of this process instead (the
GIL-shared mode, for platforms without ``forkserver`` or for debugging).

A worker that dies (killed, out of memory) breaks the pool: the query's
future raises :class:`WorkerCrashedError`, and the next query starts a new
pool. No ROS import here: the module is testable without rclpy.
"""

from collections import OrderedDict
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
import hashlib
import multiprocessing
import threading

import numpy as np

from ..core import find_immobilizing_grasps, plan_cage, Polyhedron

#: Modules the forkserver imports once, before it forks any worker.
PRELOAD = ['cage_planner.core', 'cage_planner.app.compute_pool']

#: Polyhedra a worker keeps by digest (feature tables and ray index warm),
#: at most WORKER_CACHE_SIZE of them and WORKER_CACHE_FACES faces in all
#: (a polyhedron with its tables takes about 0.8 kB per face, measured at
#: 20k faces; the newest is always kept).
WORKER_CACHE_SIZE = 8
WORKER_CACHE_FACES = 400_000

#: Threads used when ``processes == 0``.
INPROCESS_THREADS = 4


class WorkerCrashedError(RuntimeError):
    """A worker process died while running a query (the pool is restarted)."""


def polyhedron_job(poly):
    """
    Return what a worker needs to rebuild ``poly``: (digest, vertices, faces, tol).

    The digest (BLAKE2b of the arrays and tolerances) keys the worker's
    cache; equal meshes share it.
    """
    digest = hashlib.blake2b(digest_size=16)
    for array in (poly.vertices, poly.faces):
        digest.update(str(array.dtype).encode() + str(array.shape).encode())
        digest.update(np.ascontiguousarray(array).tobytes())
    digest.update(repr(poly.tol).encode())
    return digest.hexdigest(), poly.vertices, poly.faces, poly.tol


_worker_polyhedra = OrderedDict()


def _worker_polyhedron(job):
    """Rebuild (or fetch) a job's Polyhedron inside the worker, without revalidating."""
    digest, vertices, faces, tol = job
    poly = _worker_polyhedra.get(digest)
    if poly is None:
        vertices.setflags(write=False)
        faces.setflags(write=False)
        poly = Polyhedron(vertices, faces, tol)  # validated by the caller already
        _worker_polyhedra[digest] = poly
    _worker_polyhedra.move_to_end(digest)
    while len(_worker_polyhedra) > 1 and (
            len(_worker_polyhedra) > WORKER_CACHE_SIZE
            or sum(p.n_faces for p in _worker_polyhedra.values()) > WORKER_CACHE_FACES):
        _worker_polyhedra.popitem(last=False)
    return poly


def _ready():
    """Do nothing: a job that makes a worker start (see :meth:`ComputePool.warm_up`)."""
    return True


def run_plan(job, p1, p2, options):
    """Worker side of :meth:`ComputePool.plan`: ``plan_cage`` on the job's polyhedron."""
    return plan_cage(_worker_polyhedron(job), p1, p2, **options)


def run_find(job, max_results, options):
    """Worker side of :meth:`ComputePool.find`: ``find_immobilizing_grasps``."""
    return find_immobilizing_grasps(_worker_polyhedron(job), max_results, **options)


class ComputePool:
    """
    A pool of worker processes for ``plan_cage`` and ``find_immobilizing_grasps``.

    Parameters
    ----------
    processes : int
        Worker processes (>= 1), or 0 to run queries in threads of this
        process. Queries beyond it wait in a queue.

    Methods return :class:`concurrent.futures.Future` objects; a query's
    exceptions (the core's :class:`~cage_planner.core.CagePlannerError`
    subclasses included) are raised by ``future.result()``, a dead worker as
    :class:`WorkerCrashedError`. Thread-safe.

    """

    def __init__(self, processes):
        if processes < 0:
            raise ValueError(f'processes must be >= 0, got {processes}')
        self.processes = int(processes)
        self._lock = threading.Lock()
        self._executor = None
        self._closed = False

    def plan(self, poly, p1, p2, **options):
        """Submit ``plan_cage(poly, p1, p2, **options)``; return its Future."""
        return self.submit(run_plan, polyhedron_job(poly), np.asarray(p1, float),
                           np.asarray(p2, float), options)

    def find(self, poly, max_results=None, **options):
        """Submit ``find_immobilizing_grasps(poly, max_results, **options)``."""
        return self.submit(run_find, polyhedron_job(poly), max_results, options)

    def submit(self, fn, *args):
        """Run ``fn(*args)`` in a worker (``fn`` picklable: module-level)."""
        with self._lock:
            if self._closed:
                raise RuntimeError('the compute pool is shut down')
            if self._executor is None:
                self._executor = self._new_executor()
            executor = self._executor
            try:
                inner = executor.submit(fn, *args)
            except BrokenProcessPool:
                # A worker died since the last query: start afresh.
                executor.shutdown(wait=False)
                executor = self._executor = self._new_executor()
                inner = executor.submit(fn, *args)
        outer = Future()
        outer.set_running_or_notify_cancel()
        inner.add_done_callback(lambda done: self._forward(done, outer, executor))
        return outer

    def warm_up(self):
        """
        Start the workers in the background, so the first query does not wait for them.

        Returns at once: the first pool of a process starts the forkserver,
        which imports the core (about a second) before it forks a worker.
        """
        def start():
            try:
                for _ in range(max(self.processes, 1)):
                    self.submit(_ready)
            except RuntimeError:
                pass  # shut down before the workers started: nothing to warm

        threading.Thread(target=start, name='cage_planner_warm_up', daemon=True).start()

    def shutdown(self, wait=True, terminate=False):
        """
        Stop the workers; queued queries are cancelled. Idempotent.

        With ``terminate`` the worker processes are killed at once (running
        queries fail); otherwise running queries finish first, and even
        ``wait=False`` leaves the interpreter's exit waiting for them.
        """
        with self._lock:
            self._closed = True
            executor, self._executor = self._executor, None
        if executor is None:
            return
        # ProcessPoolExecutor has no public way to stop a running job before
        # Python 3.14 (terminate_workers); its process table is the way.
        table = getattr(executor, '_processes', None) if terminate else None
        workers = list((table or {}).values())
        executor.shutdown(wait=False, cancel_futures=True)
        for worker in workers:
            worker.terminate()
        if wait:
            executor.shutdown(wait=True)

    def _new_executor(self):
        if self.processes == 0:
            return ThreadPoolExecutor(INPROCESS_THREADS, thread_name_prefix='cage_planner')
        context = multiprocessing.get_context('forkserver')
        context.set_forkserver_preload(PRELOAD)
        return ProcessPoolExecutor(self.processes, mp_context=context)

    def _forward(self, done, outer, executor):
        """Copy a worker future's outcome to ``outer``; a crash retires the pool."""
        if done.cancelled():
            outer.set_exception(RuntimeError('the query was cancelled (pool shut down)'))
            return
        exc = done.exception()
        if isinstance(exc, BrokenProcessPool):
            with self._lock:
                if self._executor is executor:
                    self._executor = None
            executor.shutdown(wait=False)
            crashed = WorkerCrashedError(
                f'a worker process died while running the query ({exc}); the worker pool '
                'was restarted (a worker dies when killed or out of memory, and at once when '
                "the program that started the pool lacks an `if __name__ == '__main__':` "
                'guard: multiprocessing imports the main module in each worker)')
            outer.set_exception(crashed)
        elif exc is not None:
            outer.set_exception(exc)
        else:
            outer.set_result(done.result())
