"""
Run caging queries in worker processes, with a deadline per query and one pipe per worker.

The caging core is pure Python and numpy: a search holds the GIL almost all
the time. Run in a thread of the ROS node, it starves the executor's other
threads (a subscription callback waited seconds behind a search, measured
on a 2-core machine). :class:`ComputePool` runs each query in a worker
process instead, so the node's interpreter only converts messages and
dispatches callbacks, and concurrent queries really run in parallel.

Design (why not ``ProcessPoolExecutor``: one dead worker breaks that pool
and fails every pending future, and it cannot stop a running job):

* ``processes`` workers, each a process forked from a ``forkserver`` that
  has imported the core once (no fork of the multi-threaded ROS process,
  cheap worker start), each with its own duplex pipe. A worker runs one job
  at a time: it acknowledges the job (``started``), runs it, and sends back
  the outcome and the keys of its polyhedron cache.
* One supervisor thread owns the workers: it waits on every pipe, every
  process sentinel and a wake-up pipe at once (``connection.wait``), with
  a time-out at the nearest deadline. It hands queued jobs to idle workers
  (foreground queries before background validations, each FIFO); a job
  submitted while a worker is idle is sent to it by ``submit`` itself
  (the same hand-out, under the same lock), so a query starts without
  waiting for the supervisor thread to be scheduled, and without waking
  it either: the worker's acknowledgement does (a queued job wakes it).
* **Deadlines.** A job may carry an absolute deadline (``time.monotonic()``;
  the clock is system-wide, so the worker reads the same one). It counts
  from when the caller made it, queue wait included: a job still queued at
  its deadline fails there; a running one past it has its worker killed
  (SIGKILL: a worker holds nothing that needs flushing) and fails with
  :class:`DeadlineExceededError` at once, and a fresh worker is started in
  its place. The worker also passes the time left to the core as its
  ``time_limit``, so a search that checks its clock stops by itself.
* **Progress and cancel.** The one channel between the pool and a running
  worker is its pipe. ``plan`` takes a ``progress`` callable: the core's
  ``plan_cage(progress=)`` hook runs in the worker every
  :data:`CANCEL_POLL` seconds of the search; each time it polls the pipe
  for a cancel (a cooperative stop: the hook raises
  :class:`QueryCancelledError`, the worker answers and is free again) and
  at most every :data:`PROGRESS_PERIOD` seconds it sends the progress dict
  up the pipe, which the supervisor hands to the callable (its thread,
  outside the lock). :meth:`ComputePool.cancel` drops a queued query or
  sends the cancel to its worker and arms the deadline mechanism
  :data:`CANCEL_GRACE` seconds later: a worker that has not answered by
  then (a long step outside the search) is killed and replaced, like one
  past its deadline.
* **Fault isolation.** A worker that dies (killed, out of memory) fails only
  the job it had acknowledged, with :class:`WorkerCrashedError`; a job it
  had been sent but not acknowledged is retried once on another worker.
  Other workers and the queue are untouched, and a replacement is started.
* **Validation in the workers.** A job names its mesh by a :class:`MeshJob`
  (raw arrays, tolerances, a content digest). The worker validates the
  arrays (``Polyhedron.from_arrays``) and keeps the last few polyhedra by
  key, so repeated queries reuse their tables; the supervisor knows every
  worker's cache keys and leaves the arrays out of a job whose polyhedron
  the worker already holds.

``processes = 0`` runs queries in threads of this process instead (the
GIL-shared mode, for platforms without ``forkserver`` or for debugging): a
deadline then fails the query's future on time, but the thread runs on
until the core's own ``time_limit`` stops it. No ROS import here: the module
is testable without rclpy.
"""

from collections import deque, OrderedDict
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
import functools
import hashlib
import itertools
import math
import multiprocessing
from multiprocessing import connection
import os
import signal
import threading
import time

import numpy as np

from ..core import CagePlannerError, plan_cage, Polyhedron, prepare_object, SearchLimitError
from ..core import Tolerances
from ..core.immobilizing import find_grasps_on_bodies
from ..core.object_pipeline import body_of_grasp

#: Modules the forkserver imports once, before it forks any worker: what a worker uses
#: (:mod:`cage_planner.app.worker_preload`: the core, this module, scipy, rtree, trimesh's
#: ray casts, the compiled kernels when numba's cache holds them), so a first query pays no
#: import.
PRELOAD = ['cage_planner.app.worker_preload']

#: Polyhedra a worker keeps by key (feature tables and ray index warm),
#: at most WORKER_CACHE_SIZE of them and WORKER_CACHE_FACES faces in all
#: (a polyhedron with its tables takes about 0.8 kB per face, measured at
#: 20k faces; the newest is always kept).
WORKER_CACHE_SIZE = 8
WORKER_CACHE_FACES = 400_000

#: Threads used when ``processes == 0``.
INPROCESS_THREADS = 4

#: Attempts of a job whose worker died before acknowledging it.
MAX_ATTEMPTS = 2

#: Seconds between two polls of a running search for a cancel (the core's
#: progress interval in the workers).
CANCEL_POLL = 0.02

#: Seconds between two progress messages of a running query, at least.
PROGRESS_PERIOD = 0.1

#: Seconds a cancelled worker has to stop by itself before it is killed.
CANCEL_GRACE = 0.1


class WorkerCrashedError(RuntimeError):
    """A worker process died while running a query (a fresh worker replaces it)."""


class DeadlineExceededError(SearchLimitError):
    """A query passed its deadline, queued or running (a running worker is replaced)."""


class QueryCancelledError(CagePlannerError):
    """A query was cancelled (:meth:`ComputePool.cancel`), queued or running."""


@dataclass(frozen=True)
class MeshJob:
    """
    A mesh as a job carries it to a worker.

    Attributes
    ----------
    key : str
        Digest of the arrays and the tolerances: the worker cache's key.
    vertices : (n, 3) float or None
        None when the worker already holds the polyhedron (set by the pool).
    faces : (m, 3) int or None
    tol : Tolerances
    validated : bool
        The arrays are a Polyhedron's, validated already: the worker builds
        it without validating again.

    """

    key: str
    vertices: np.ndarray
    faces: np.ndarray
    tol: Tolerances
    validated: bool = False


def mesh_digest(vertices, faces):
    """Return the BLAKE2b content digest (hex) of a mesh's arrays (dtype, shape, bytes)."""
    digest = hashlib.blake2b(digest_size=16)
    for array in (vertices, faces):
        digest.update(str(array.dtype).encode() + str(array.shape).encode())
        digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


def mesh_job(vertices, faces, tol, digest=None, validated=False):
    """
    Describe raw mesh arrays for a worker, which validates them.

    ``digest`` (from :func:`mesh_digest`) saves hashing the arrays again;
    the key adds the tolerances to it.
    """
    digest = mesh_digest(vertices, faces) if digest is None else digest
    key = hashlib.blake2b(f'{digest} {tol!r} {validated}'.encode(), digest_size=16).hexdigest()
    return MeshJob(key, vertices, faces, tol, validated)


def polyhedron_job(poly):
    """Describe an already validated Polyhedron for a worker (rebuilt without validating)."""
    return mesh_job(poly.vertices, poly.faces, poly.tol, validated=True)


def _as_job(mesh):
    return polyhedron_job(mesh) if isinstance(mesh, Polyhedron) else mesh


_worker_polyhedra = OrderedDict()
_worker_lock = threading.Lock()  # the threads mode shares the cache between threads


def _worker_bodies(job, deadline=None):
    """
    Prepare (or fetch by key) a job's bodies inside the worker.

    Raw arrays go through the object pipeline (``prepare_object``: weld,
    union of pieces, holes, orientation, validation), so a mesh from the
    ``objects`` topic or an inline one is planned on as the solid it
    describes; a refusal is a MeshValidationError naming its step.
    The pipeline checks the job's ``deadline`` and its cancel between its
    steps and every few milliseconds of the long ones (:func:`_pipeline_check`;
    a whole-mesh numpy step of a 100k-face mesh is up to ~0.1 s), so a
    cancel during validation mostly stops it cooperatively, before the
    kill after :data:`CANCEL_GRACE`.
    Returns the list of Polyhedron, largest first.
    """
    with _worker_lock:
        bodies = _worker_polyhedra.get(job.key)
        if bodies is not None:
            _worker_polyhedra.move_to_end(job.key)
            return bodies
    if job.vertices is None:
        raise RuntimeError(f'worker has no polyhedron {job.key} and the job carries no arrays')
    if job.validated:
        bodies = [Polyhedron.prevalidated(job.vertices, job.faces, job.tol)]
    else:
        bodies = prepare_object(job.vertices, job.faces, tol=job.tol,
                                check=_pipeline_check(deadline)).bodies
    with _worker_lock:
        _worker_polyhedra[job.key] = bodies
        _worker_polyhedra.move_to_end(job.key)
        while len(_worker_polyhedra) > 1 and (
                len(_worker_polyhedra) > WORKER_CACHE_SIZE
                or sum(len(b.faces) for held in _worker_polyhedra.values() for b in held)
                > WORKER_CACHE_FACES):
            _worker_polyhedra.popitem(last=False)
    return bodies


def _pipeline_check(deadline):
    """
    Return the object pipeline's check for the running job (``prepare_object(check=)``).

    It raises :class:`QueryCancelledError` when a cancel came down the
    job's channel and :class:`DeadlineExceededError` past ``deadline``
    (``time.monotonic()``), each naming the pipeline step.
    """
    channel = getattr(_running, 'channel', None)

    def check(step):
        if channel is not None and channel.poll():
            raise QueryCancelledError(f'the query was cancelled while it ran ({step})')
        if deadline is not None and time.monotonic() > deadline:
            raise DeadlineExceededError(f'{step}: the query passed its deadline while the '
                                        'object was prepared')

    return check


def _worker_keys():
    with _worker_lock:
        return frozenset(_worker_polyhedra)


def _time_left(deadline):
    """Seconds to ``deadline`` for the core's time_limit (None: no deadline)."""
    if deadline is None:
        return None
    left = deadline - time.monotonic()
    if left <= 0.0:
        raise DeadlineExceededError('the deadline passed before the query started')
    return left


def _ready():
    """Do nothing: a job that shows a worker is up."""
    return True


#: Modules that cost a tenth of a second or more to import (test/test_startup.py).
HEAVY_MODULES = ('dask', 'distributed', 'llvmlite', 'manifold3d', 'matplotlib', 'networkx',
                 'numba', 'PIL', 'rclpy', 'rtree', 'scipy', 'shapely', 'trimesh')


def loaded_modules():
    """
    Return the heavy top-level modules imported in this process, sorted.

    :data:`HEAVY_MODULES`, and ``'kernels'`` when the compiled search
    kernels are loaded. A job (``pool.submit(loaded_modules)``) shows what a
    worker starts with.
    """
    import sys
    names = {m.split('.')[0] for m in sys.modules} & set(HEAVY_MODULES)
    if 'cage_planner.core.kernels' in sys.modules:
        names.add('kernels')
    return sorted(names)


class _Channel:
    """
    The running job's side of the progress and cancel channel: the core's progress hook.

    ``poll()`` says whether a cancel came; ``send(info)`` forwards progress.
    Called by ``plan_cage`` every :data:`CANCEL_POLL` seconds: raises
    :class:`QueryCancelledError` on a cancel, forwards ``info`` at most every
    :data:`PROGRESS_PERIOD` seconds when the caller asked for progress.
    """

    def __init__(self, poll, send, forward):
        self.poll, self.send, self.forward = poll, send, forward
        self.due = 0.0

    def __call__(self, info):
        if self.poll():
            raise QueryCancelledError('the query was cancelled while it ran')
        now = time.monotonic()
        if self.forward and now >= self.due:
            self.due = now + PROGRESS_PERIOD
            self.send(info)


def _pipe_channel(conn, job_id, forward):
    """Return the channel of a job running in a worker process: its pipe."""
    def poll():
        # only cancels arrive while a job runs; one for an earlier job is stale
        while conn.poll():
            message = conn.recv()
            if message is not None and message[0] == 'cancel' and message[1] == job_id:
                return True
        return False

    return _Channel(poll, lambda info: conn.send(('progress', job_id, info)), forward)


_running = threading.local()  # .channel: the _Channel of the job this thread runs


def run_plan(job, p1, p2, options, deadline=None):
    """Worker side of :meth:`ComputePool.plan`: ``plan_cage`` on the body of the grasp."""
    bodies = _worker_bodies(job, deadline)
    poly = bodies[body_of_grasp(bodies, p1, p2)]
    options = dict(options)
    channel = getattr(_running, 'channel', None)
    if channel is not None:
        options.update(progress=channel, progress_interval=CANCEL_POLL)
    left = _time_left(deadline)
    if left is not None:
        given = options.get('time_limit')
        options['time_limit'] = left if given is None else min(given, left)
    return plan_cage(poly, p1, p2, **options)


def run_find(job, max_results, options, deadline=None):
    """Worker side of :meth:`ComputePool.find`: the grasps of every body, ranked together."""
    bodies = _worker_bodies(job, deadline)
    options = dict(options)
    channel = getattr(_running, 'channel', None)
    if channel is not None:   # a cancel stops the enumeration by itself (no kill)
        options['check'] = functools.partial(channel, {})
    left = _time_left(deadline)
    if left is not None:
        given = options.get('time_limit')
        options['time_limit'] = left if given is None else min(given, left)
    return find_grasps_on_bodies(bodies, max_results, **options)


def run_validate(job, deadline=None):
    """Worker side of :meth:`ComputePool.validate`: (vertices, faces) counts once valid."""
    bodies = _worker_bodies(job, deadline)
    return sum(b.n_vertices for b in bodies), sum(len(b.faces) for b in bodies)


def _worker_main(conn):
    """Loop of a worker process: receive a job, acknowledge it, run it, send the outcome."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is for the node; it stops us
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        if message[0] == 'cancel':
            continue  # for a job that ended before the cancel came
        job_id, fn, args, deadline, forward = message
        conn.send(('started', job_id))
        _running.channel = _pipe_channel(conn, job_id, forward)
        try:
            outcome = (True, fn(*args, deadline=deadline) if deadline is not None
                       else fn(*args))
        except BaseException as exc:  # noqa: B902  everything goes back to the caller
            outcome = (False, exc)
        finally:
            _running.channel = None
        try:
            conn.send(('done', job_id, *outcome, _worker_keys()))
        except Exception as exc:  # an unpicklable result or exception
            conn.send(('done', job_id, False, RuntimeError(
                f'the worker could not send the outcome back: {type(exc).__name__}: {exc}'),
                _worker_keys()))


class _Job:
    """One submitted call: function, arguments, deadline, outer future, bookkeeping."""

    __slots__ = ('id', 'fn', 'args', 'mesh', 'deadline', 'future', 'background', 'submitted',
                 'started', 'attempts', 'progress', 'kill_at', 'stop')

    def __init__(self, job_id, fn, args, deadline, future, background, progress=None):
        self.id = job_id
        self.fn = fn
        self.args = args
        self.mesh = next((a for a in args if isinstance(a, MeshJob)), None)
        self.deadline = deadline
        self.future = future
        self.background = background
        self.submitted = time.monotonic()
        self.started = None
        self.attempts = 0
        self.progress = progress   # the caller's callable, or None
        self.kill_at = None        # cancelled while running: kill the worker by then
        self.stop = threading.Event()  # threads mode: the cancel flag

    def limit(self):
        """Return when the job's worker is to be killed: its deadline or its cancel's grace."""
        times = [t for t in (self.deadline, self.kill_at) if t is not None]
        return min(times) if times else None


class _Worker:
    """A worker process, its pipe, the job it runs and the keys of its cache."""

    __slots__ = ('process', 'conn', 'job', 'acknowledged', 'keys')

    def __init__(self, process, conn):
        self.process = process
        self.conn = conn
        self.job = None
        self.acknowledged = False
        self.keys = frozenset()


class ComputePool:
    """
    Worker processes for ``plan_cage``, ``find_immobilizing_grasps`` and mesh validation.

    Parameters
    ----------
    processes : int
        Worker processes (>= 1), or 0 to run queries in threads of this
        process. Queries beyond it wait in a queue.

    Methods return :class:`concurrent.futures.Future` objects; a query's
    exceptions (the core's :class:`~cage_planner.core.CagePlannerError`
    subclasses included) are raised by ``future.result()``, a dead worker as
    :class:`WorkerCrashedError`, a passed deadline as
    :class:`DeadlineExceededError`. Cancelling a queued query's future
    removes it from the queue. Thread-safe.

    """

    def __init__(self, processes):
        if processes < 0:
            raise ValueError(f'processes must be >= 0, got {processes}')
        self.processes = int(processes)
        self._lock = threading.Lock()
        self._closed = False
        self._ids = itertools.count()
        self._queue = deque()          # foreground jobs
        self._background = deque()     # validations of objects received on a topic
        self._workers = []
        self._starting = 0
        self._supervisor = None
        self._threads = None
        self._wake_r = self._wake_w = None
        self.crashes = 0               # workers that died on their own
        self.terminated = 0            # workers killed at a deadline or a cancel's grace
        self.cancelled = 0             # running queries asked to stop
        self._threaded = {}            # threads mode: future -> running _Job

    # ------------------------------------------------------------ queries
    def plan(self, mesh, p1, p2, deadline=None, progress=None, **options):
        """
        Submit ``plan_cage(mesh, p1, p2, **options)`` (a MeshJob or Polyhedron).

        ``progress``, when given, is called with the search's progress dicts
        (``plan_cage(progress=)``), at most every :data:`PROGRESS_PERIOD`
        seconds, in the pool's thread; it must return quickly.
        """
        return self.submit(run_plan, _as_job(mesh), np.asarray(p1, float),
                           np.asarray(p2, float), options, deadline=deadline,
                           progress=progress)

    def find(self, mesh, max_results=None, deadline=None, **options):
        """Submit ``find_immobilizing_grasps(mesh, max_results, **options)``."""
        return self.submit(run_find, _as_job(mesh), max_results, options, deadline=deadline)

    def validate(self, mesh, deadline=None, background=True):
        """Validate a MeshJob in a worker (warming its cache); the Future gives the counts."""
        return self.submit(run_validate, _as_job(mesh), deadline=deadline, background=background)

    def submit(self, fn, *args, deadline=None, background=False, progress=None):
        """
        Run ``fn(*args)`` in a worker (``fn`` picklable: module-level).

        With a ``deadline`` (``time.monotonic()`` seconds) the call fails
        with :class:`DeadlineExceededError` when it is not done by then, and
        ``fn`` is called with ``deadline=`` as a keyword argument.
        """
        if deadline is not None and not math.isfinite(deadline):
            raise ValueError(f'deadline must be finite or None, got {deadline!r}')
        future = Future()
        finished = []
        with self._lock:
            if self._closed:
                raise RuntimeError('the compute pool is shut down')
            job = _Job(next(self._ids), fn, args, deadline, future, background, progress)
            if self.processes == 0:
                self._submit_thread(job)
                return future
            self._ensure_started()
            queue = self._background if background else self._queue
            queue.append(job)
            # an idle worker takes it now, not when the supervisor thread gets the GIL
            self._dispatch(finished)
            queued = job.started is None
        if queued:
            self._wake()  # the supervisor waits on the new job's deadline
        # else a worker has it: its acknowledgement (or its death) wakes the supervisor,
        # which then waits on the job's deadline; no wake-up of our own to pay
        _settle(finished)
        return future

    def cancel(self, future):
        """
        Cancel the query of ``future`` (from :meth:`plan`); False when it is not pending.

        A queued query fails at once; a running one is asked to stop (its
        search polls every :data:`CANCEL_POLL` s) and fails with
        :class:`QueryCancelledError` when its worker answers; a worker that
        does not within :data:`CANCEL_GRACE` s is killed and replaced.
        """
        with self._lock:
            for queue in (self._queue, self._background):
                job = next((j for j in queue if j.future is future), None)
                if job is not None:
                    queue.remove(job)
                    break
            else:
                job = None
                worker = next((w for w in self._workers
                               if w.job is not None and w.job.future is future), None)
                if worker is not None:
                    self._cancel_running(worker)
                    return True
            if job is None and self.processes == 0:
                job = self._threaded.get(future)
                if job is not None:
                    job.stop.set()
                    return True
        if job is None:
            return False
        _fail(job, QueryCancelledError('the query was cancelled while waiting for a worker'))
        return True

    def _cancel_running(self, worker):
        """Ask a worker to stop its job, the kill armed as a fallback (lock held)."""
        job = worker.job
        if job.kill_at is not None:
            return
        job.kill_at = time.monotonic() + CANCEL_GRACE
        self.cancelled += 1
        try:
            worker.conn.send(('cancel', job.id))
        except (OSError, ValueError):
            pass  # dead: its sentinel says so
        self._wake()

    def stats(self):
        """
        Return the pool's state now, for diagnostics.

        ``{"workers", "busy", "queued", "background", "crashes", "terminated",
        "cancelled"}``: live workers, those running a query, foreground and
        background jobs waiting, and the counts since the start.
        """
        with self._lock:
            if self.processes == 0:
                busy = len(self._threaded)
                workers = INPROCESS_THREADS
            else:
                busy = sum(w.job is not None for w in self._workers)
                workers = len(self._workers)
            return {'workers': workers, 'busy': busy, 'queued': len(self._queue),
                    'background': len(self._background), 'crashes': self.crashes,
                    'terminated': self.terminated, 'cancelled': self.cancelled}

    def warm_up(self):
        """
        Start the workers in the background, so the first query does not wait for them.

        Returns at once: the first pool of a process starts the forkserver,
        which imports the core (about a second) before it forks a worker.
        """
        with self._lock:
            if not self._closed and self.processes > 0:
                self._ensure_started()

    def worker_pids(self):
        """Return the pids of the live worker processes (busy ones first)."""
        with self._lock:
            workers = sorted(self._workers, key=lambda w: w.job is None)
            return [w.process.pid for w in workers]

    def busy_pids(self):
        """Return ``{pid: seconds running}`` of the workers running a foreground query."""
        now = time.monotonic()
        with self._lock:
            return {w.process.pid: now - (w.job.started or now) for w in self._workers
                    if w.job is not None and not w.job.background}

    def shutdown(self, wait=True, terminate=False):
        """
        Stop the workers; queued queries fail. Idempotent.

        With ``terminate`` the worker processes are killed at once (running
        queries fail); otherwise running queries finish first (``wait``
        waits for that).
        """
        with self._lock:
            if self._closed and self._supervisor is None and self._threads is None:
                return
            self._closed = True
            supervisor, self._supervisor = self._supervisor, None
            threads, self._threads = self._threads, None
            queued = list(self._queue) + list(self._background)
            self._queue.clear()
            self._background.clear()
            workers = list(self._workers)
            if terminate:
                self._workers = []
        for job in queued:
            _fail(job, RuntimeError('the query was cancelled (pool shut down)'))
        if threads is not None:
            threads.shutdown(wait=wait, cancel_futures=True)
        if terminate:
            for worker in workers:
                _kill(worker.process)
                if worker.job is not None:
                    _fail(worker.job, RuntimeError('the query was stopped (pool shut down)'))
        self._wake()
        if supervisor is not None and wait:
            supervisor.join(timeout=60.0)

    # ------------------------------------------------------------ threads mode
    def _submit_thread(self, job):
        if self._threads is None:
            self._threads = ThreadPoolExecutor(INPROCESS_THREADS,
                                               thread_name_prefix='cage_planner')
        kwargs = {} if job.deadline is None else {'deadline': job.deadline}
        self._threaded[job.future] = job
        inner = self._threads.submit(_run_in_thread, job, kwargs)
        inner.add_done_callback(lambda _: self._threaded.pop(job.future, None))
        if job.deadline is not None:
            timer = threading.Timer(max(0.0, job.deadline - time.monotonic()), _fail,
                                    (job, DeadlineExceededError(
                                        'the query passed its deadline (it runs on in a thread '
                                        'of this process until the core stops it)')))
            timer.daemon = True
            timer.start()
            inner.add_done_callback(lambda _: timer.cancel())
        inner.add_done_callback(lambda done: _copy(done, job.future))

    # ------------------------------------------------------------ supervisor
    def _ensure_started(self):
        """Start the supervisor and the missing workers (call with the lock held)."""
        if self._wake_r is None:
            self._wake_r, self._wake_w = os.pipe()
            os.set_blocking(self._wake_w, False)
        if self._supervisor is None:
            self._supervisor = threading.Thread(target=self._supervise,
                                                name='cage_planner_pool', daemon=True)
            self._supervisor.start()
        for _ in range(self.processes - len(self._workers) - self._starting):
            self._starting += 1
            threading.Thread(target=self._start_worker, name='cage_planner_pool_start',
                             daemon=True).start()

    def _start_worker(self):
        """Start one worker process (in its own thread: the first start takes a second)."""
        try:
            context = multiprocessing.get_context('forkserver')
            context.set_forkserver_preload(PRELOAD)
            parent, child = context.Pipe(duplex=True)
            process = context.Process(target=_worker_main, args=(child,),
                                      name='cage_planner_worker', daemon=True)
            process.start()
            child.close()
        except Exception:  # noqa: B902  (e.g. shut down meanwhile): the next submit retries
            with self._lock:
                self._starting -= 1
            return
        with self._lock:
            self._starting -= 1
            if self._closed and not self._queue:
                _kill(process)
                return
            self._workers.append(_Worker(process, parent))
        self._wake()

    def _wake(self):
        if self._wake_w is not None:
            try:
                os.write(self._wake_w, b'.')
            except (BlockingIOError, OSError):
                pass  # the pipe is full (a wake-up is pending anyway) or closed

    def _supervise(self):
        while True:
            finished = []
            with self._lock:
                if self._closed and not any(w.job for w in self._workers):
                    for worker in self._workers:
                        _stop(worker)
                    self._workers = []
                    return
                self._dispatch(finished)
                waitables = [self._wake_r]
                for worker in self._workers:
                    waitables += [worker.conn, worker.process.sentinel]
                deadlines = [j.limit() for j in self._pending() if j.limit() is not None]
            _settle(finished)
            timeout = None
            if deadlines:
                timeout = max(0.0, min(deadlines) - time.monotonic())
            ready = connection.wait(waitables, timeout)
            finished, reports = [], []
            with self._lock:
                if self._wake_r in ready:
                    try:
                        os.read(self._wake_r, 4096)
                    except OSError:
                        pass
                for worker in list(self._workers):
                    if worker.conn in ready:
                        self._receive(worker, finished, reports)
                    if worker in self._workers and worker.process.sentinel in ready:
                        self._died(worker, finished)
                self._expire(finished)
            _report(reports)
            _settle(finished)

    def _pending(self):
        running = [w.job for w in self._workers if w.job is not None]
        return itertools.chain(running, self._queue, self._background)

    def _dispatch(self, finished):
        """Hand queued jobs to idle workers (lock held)."""
        for worker in self._workers:
            if worker.job is not None:
                continue
            job = self._next_job(worker, finished)
            if job is None:
                return
            mesh_index = next((i for i, a in enumerate(job.args) if isinstance(a, MeshJob)),
                              None)
            args = job.args
            if mesh_index is not None and job.mesh.key in worker.keys:
                args = list(args)
                args[mesh_index] = replace(job.mesh, vertices=None, faces=None)
                args = tuple(args)
            worker.job, worker.acknowledged = job, False
            job.attempts += 1
            job.started = time.monotonic()
            try:
                worker.conn.send((job.id, job.fn, args, job.deadline, job.progress is not None))
            except (OSError, ValueError):
                pass  # the worker is dead: its sentinel says so next round
            except Exception as exc:  # noqa: B902  the arguments do not pickle
                worker.job = None
                finished.append((job, False, exc))

    def _next_job(self, worker, finished):
        for queue in (self._queue, self._background):
            while queue:
                job = queue.popleft()
                if job.future.cancelled():
                    continue
                if job.deadline is not None and time.monotonic() >= job.deadline:
                    finished.append((job, False, _queued_too_long(job)))
                    continue
                return job
        return None

    def _receive(self, worker, finished, reports):
        try:
            message = worker.conn.recv()
        except (EOFError, OSError):
            self._died(worker, finished)
            return
        job = worker.job
        if message[0] == 'started':
            worker.acknowledged = True
            return
        if message[0] == 'progress':
            if job is not None and job.id == message[1] and job.progress is not None:
                reports.append((job.progress, message[2]))
            return
        _, job_id, ok, value, keys = message
        worker.keys = keys
        if job is not None and job.id == job_id:
            worker.job = None
            finished.append((job, ok, value))

    def _died(self, worker, finished):
        """Handle a worker whose process ended without being asked to (lock held)."""
        self._workers.remove(worker)
        worker.conn.close()
        worker.process.join(timeout=0.1)
        self.crashes += 1
        job = worker.job
        if job is not None:
            if not worker.acknowledged and job.attempts < MAX_ATTEMPTS:
                self._queue.appendleft(job)  # never started: once more, on another worker
            else:
                code = worker.process.exitcode
                finished.append((job, False, WorkerCrashedError(
                    f'a worker process died while running the query (exit code {code}); a '
                    'fresh worker replaces it (a worker dies when killed or out of memory)')))
        if not self._closed:
            self._ensure_started()

    def _expire(self, finished):
        """Fail the jobs past their deadline; kill the workers running them (lock held)."""
        now = time.monotonic()
        for worker in list(self._workers):
            job = worker.job
            if job is None or job.limit() is None or now < job.limit():
                continue
            self._workers.remove(worker)
            _kill(worker.process)
            worker.conn.close()
            self.terminated += 1
            ran = now - job.started
            if job.kill_at is not None and now >= job.kill_at:
                finished.append((job, False, QueryCancelledError(
                    f'the query was cancelled; its worker did not stop within {CANCEL_GRACE:g} '
                    's and was terminated (a fresh worker replaces it)')))
                continue
            finished.append((job, False, DeadlineExceededError(
                f'the query ran past its deadline ({now - job.submitted:.3f} s after it was '
                f'submitted: {job.started - job.submitted:.3f} s queued, {ran:.3f} s in a '
                'worker); the worker was terminated and is being replaced')))
        for queue in (self._queue, self._background):
            expired = [j for j in queue if j.deadline is not None and now >= j.deadline]
            for job in expired:
                queue.remove(job)
                finished.append((job, False, _queued_too_long(job)))
        if not self._closed:
            self._ensure_started()


def _run_in_thread(job, kwargs):
    """Run a job in a thread of this process (threads mode), its channel a flag."""
    _running.channel = _Channel(job.stop.is_set, job.progress or (lambda info: None),
                                job.progress is not None)
    try:
        return job.fn(*job.args, **kwargs)
    finally:
        _running.channel = None


def _queued_too_long(job):
    return DeadlineExceededError(
        f'the query passed its deadline while waiting for a free worker '
        f'({time.monotonic() - job.submitted:.3f} s queued)')


def _report(reports):
    """Hand progress dicts to their callers outside the pool's lock (a bad callback is dropped)."""
    for progress, info in reports:
        try:
            progress(info)
        except Exception:  # noqa: B902  the supervisor must survive its callers
            pass


def _settle(finished):
    """Complete futures outside the pool's lock (their callbacks may submit again)."""
    for job, ok, value in finished:
        _complete(job.future, ok, value)


_complete_lock = threading.Lock()


def _complete(future, ok, value):
    """
    Set a caller's future once: the first of outcome and deadline wins.

    The future stays PENDING while its query is queued, so that the caller
    can cancel it; a cancelled future is left alone.
    """
    with _complete_lock:
        if future.done():
            return
        if not future.running() and not future.set_running_or_notify_cancel():
            return
        if ok:
            future.set_result(value)
        else:
            future.set_exception(value)


def _fail(job, exc):
    _complete(job.future, False, exc)


def _copy(done, future):
    """Copy a thread-mode inner future's outcome to the caller's future."""
    if done.cancelled():
        _complete(future, False, RuntimeError('the query was cancelled (pool shut down)'))
    elif done.exception() is not None:
        _complete(future, False, done.exception())
    else:
        _complete(future, True, done.result())


def _kill(process):
    """SIGKILL a worker process and reap it in the background."""
    try:
        process.kill()
    except (OSError, ValueError, AttributeError):
        return
    threading.Thread(target=process.join, args=(5.0,), daemon=True).start()


def _stop(worker):
    """Ask an idle worker to exit (it is killed if it does not)."""
    try:
        worker.conn.send(None)
    except (OSError, ValueError):
        pass
    worker.process.join(timeout=1.0)
    if worker.process.exitcode is None:
        _kill(worker.process)
    worker.conn.close()
