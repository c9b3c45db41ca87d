"""
The cage_planner ROS 2 node: caging sets and immobilizing grasps as services.

Interfaces (docs/ros.md has the details):

* subscribes ``objects`` (cage_planner_interfaces/ObjectMesh; reliable,
  transient-local, depth ``qos_depth``): meshes are kept by id in a bounded
  LRU cache (``cache_size``) as raw arrays with a content digest, and
  validated in a worker process (a rejected one is dropped); objects that
  arrive faster than stored are counted and logged once a second;
* serves ``compute_caging_sets`` (ComputeCagingSets) and
  ``find_immobilizing_grasps`` (FindImmobilizingGrasps), and the action
  ``plan_cage`` (PlanCage: compute_caging_sets with per-goal overrides,
  progress feedback and cancel); the service and the action take one path
  (:meth:`CagePlannerNode._plan`);
* publishes every result on ``caging_results`` (CagingResult) and its
  markers on ``caging_markers`` (visualization_msgs/MarkerArray), and the
  node's health on ``/diagnostics`` (diagnostic_msgs/DiagnosticArray) once
  a second. A service request's caging_results message(s), its markers
  and its success log line come after its response is sent
  (:meth:`CagePlannerNode._then_after_send`: the node's after-send
  thread, in the order the responses went out), off the client's path;
  the action's before its result.

Concurrency: queries run in worker processes (:mod:`cage_planner.app.compute_pool`,
``worker_processes`` of them): a search holds the GIL nearly all the time,
and in a thread of this process it delayed the subscription by seconds.
The service callbacks are coroutines in a ReentrantCallbackGroup: each
submits its query and awaits it without holding an executor thread, so
any number of requests may wait while the subscription (its own
MutuallyExclusiveCallbackGroup) and new clients are served at once. Under
:func:`main` (``hold_threads``) up to ``worker_processes`` service requests
at a time wait for their query in the executor thread that took them
instead, threads the executor has on top of the ones for the rest
(:func:`executor_threads`): such a request costs the executor one round,
not several; the ones beyond await as before. Queries beyond
``worker_processes`` queue in the pool. Each request carries a
deadline (``time_limit`` from its arrival) to the pool, which answers at the
deadline and replaces a worker still computing; a dead worker fails only
its own request. The cache is guarded by a lock. A goal's progress comes
from its worker over the pool's pipe (the core's ``plan_cage(progress=)``
hook) and is published as feedback from the pool's thread; a cancel asks
the worker to stop its search (it polls every 20 ms), with a kill as the
fallback.

Callbacks only convert (:mod:`cage_planner.ros.conversions`), call the core and
convert back; domain errors become ``success = False`` with the reason.
"""

from collections import Counter, deque, OrderedDict
from dataclasses import dataclass
import functools
import os
import threading
import time
import traceback

from cage_planner_interfaces.action import PlanCage
from cage_planner_interfaces.msg import CagingResult, ObjectMesh
from cage_planner_interfaces.srv import ComputeCagingSets, FindImmobilizingGrasps
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from . import conversions
from . import markers as marker_builder
from .parameters import (config_from_values, declare_parameters, goal_config, load_defaults,
                         min_depth_metres, NODE_NAME, SPECS, validate_parameter)
from ..app.compute_pool import (ComputePool, mesh_digest, mesh_job, QueryCancelledError,
                                WorkerCrashedError)
from ..core import CagePlannerError, GraspRequestError, MeshValidationError
from ..core import SearchLimitError, Tolerances
from ..core.planner import cage_depth
from ..core.polyhedron import MAX_FACES, object_size

#: Threads of the executor :func:`main` spins, besides those service requests may
#: hold (:func:`executor_threads`). Callbacks only convert and dispatch (queries
#: run in worker processes), so a few suffice for the subscription and new
#: requests at once.
MIN_EXECUTOR_THREADS = 4

#: Range of the uint32 fields of the requests (max_results, vertex indices).
UINT32_MAX = 2**32 - 1

#: Seconds between two log lines about objects that arrive faster than stored.
DROP_LOG_PERIOD = 1.0

#: Seconds between two DiagnosticArrays on /diagnostics (the ROS convention: 1 Hz).
DIAGNOSTICS_PERIOD = 1.0

#: Seconds destroy_node waits for the after-send thread to publish what is queued.
AFTER_SEND_JOIN = 2.0

#: Seconds a cancelled goal's execution waits for rclpy to mark it CANCELING
#: (the cancel callback runs just before; the worker's answer is not faster).
CANCELING_WAIT = 1.0


class UnknownObjectError(CagePlannerError):
    """A request names an object id the node does not hold."""


class RequestRangeError(CagePlannerError):
    """An integer field of a request is outside the range the node accepts."""


@dataclass(frozen=True)
class StoredObject:
    """
    An object mesh as the node keeps it: raw arrays and their digest, not validated here.

    Validation (``Polyhedron.from_arrays``) is the workers' job
    (:mod:`cage_planner.app.compute_pool`): the node only checks what is
    cheap (an empty mesh, the face count, vertex indices in range).

    Attributes
    ----------
    object_id : str
    frame_id : str
        As received ("" when the ObjectMesh had none: ``default_frame``
        applies when a result is published).
    vertices : (n, 3) float
    faces : (m, 3) int
    digest : str
        :func:`~cage_planner.app.compute_pool.mesh_digest` of the arrays.
    stamp : builtin_interfaces.msg.Time or None
        ``ObjectMesh.header.stamp`` (when the mesh was valid): the stamp of
        the object's markers; None or zero: the time of the result.

    """

    object_id: str
    frame_id: str
    vertices: object
    faces: object
    digest: str
    stamp: object = None

    @functools.cached_property
    def marker_points(self) -> marker_builder.ObjectPoints:
        """Return the object marker's triangle corners, built once (``markers.ObjectPoints``)."""
        return marker_builder.ObjectPoints(self.vertices, self.faces)

    def job(self, surface_tolerance):
        """Return the worker's description of this mesh with the given surface tolerance."""
        return mesh_job(self.vertices, self.faces, Tolerances(surface=surface_tolerance),
                        digest=self.digest)


class _Entry:
    """A cache slot: the object, whether a worker validated it, whether a request used it."""

    __slots__ = ('stored', 'valid', 'used', 'validation')

    def __init__(self, stored):
        self.stored = stored
        self.valid = False
        self.used = False
        self.validation = None


def _rejected_message(object_id, reason):
    return (f'object_id {object_id!r} is not available: the last ObjectMesh received '
            f'with that id was rejected: {reason}')


class MeshCache:
    """
    Thread-safe LRU cache of StoredObjects by id.

    An object is held from its arrival; a worker's validation marks it valid
    (:meth:`mark_valid`) or rejects it (:meth:`reject`). A rejected mesh is
    not kept: it drops the object's entry (that mesh no longer describes the
    object) and its reason is remembered (bounded like the cache) so that a
    request for that id can say why it fails.
    """

    def __init__(self, size):
        if size < 1:
            raise ValueError(f'cache size must be >= 1, got {size}')
        self._size = int(size)
        self._objects = OrderedDict()
        self._rejected = OrderedDict()
        self._lock = threading.Lock()

    def put(self, stored):
        """
        Store (or replace) an object.

        Returns
        -------
        replaced, evicted : _Entry or None
            The entry this one replaced (same id), the entry evicted (LRU).

        """
        with self._lock:
            self._rejected.pop(stored.object_id, None)
            replaced = self._objects.pop(stored.object_id, None)
            self._objects[stored.object_id] = _Entry(stored)
            evicted = None
            if len(self._objects) > self._size:
                _, evicted = self._objects.popitem(last=False)
            return replaced, evicted

    def set_validation(self, stored, future):
        """Remember the validation future of ``stored`` (cancelled if it leaves the cache)."""
        with self._lock:
            entry = self._objects.get(stored.object_id)
            if entry is not None and entry.stored is stored:
                entry.validation = future

    def mark_valid(self, stored):
        """Mark ``stored`` validated; False when it is no longer the id's entry."""
        with self._lock:
            entry = self._objects.get(stored.object_id)
            if entry is None or entry.stored is not stored:
                return False
            entry.valid = True
            return True

    def reject(self, object_id, reason, stored=None):
        """
        Record that the last mesh for ``object_id`` was invalid.

        With ``stored``, only when that object is still the id's entry (a
        newer mesh may have replaced it meanwhile); returns whether recorded.
        """
        with self._lock:
            entry = self._objects.get(object_id)
            if stored is not None and (entry is None or entry.stored is not stored):
                return False
            self._objects.pop(object_id, None)
            self._rejected[object_id] = reason
            self._rejected.move_to_end(object_id)
            while len(self._rejected) > self._size:
                self._rejected.popitem(last=False)
            return True

    def get(self, object_id):
        """
        Return the object stored under ``object_id`` (now the most recently used).

        Raises
        ------
        UnknownObjectError
            No mesh with that id is held; the message says why.

        """
        with self._lock:
            entry = self._objects.get(object_id)
            if entry is not None:
                self._objects.move_to_end(object_id)
                entry.used = True
                return entry.stored
            reason = self._rejected.get(object_id)
            known = list(self._objects)
        if reason is not None:
            raise UnknownObjectError(_rejected_message(object_id, reason))
        raise UnknownObjectError(
            f'unknown object_id {object_id!r}: no valid ObjectMesh with that id was received '
            f"on 'objects' (or it was evicted); known ids: {', '.join(known) or 'none'}")

    def is_valid(self, object_id):
        """Tell whether ``object_id`` is held and a worker validated it."""
        with self._lock:
            entry = self._objects.get(object_id)
            return entry is not None and entry.valid

    def summary(self):
        """Return ``[(id, faces, validated), ...]`` of the objects held (LRU first)."""
        with self._lock:
            return [(k, len(e.stored.faces), e.valid) for k, e in self._objects.items()]

    def ids(self):
        """Return the ids held (validated or not yet), least recently used first."""
        with self._lock:
            return list(self._objects)

    def __contains__(self, object_id):
        with self._lock:
            return object_id in self._objects

    def __len__(self):
        with self._lock:
            return len(self._objects)


class DropMonitor:
    """
    Count objects that arrive faster than the node stores them, for a throttled log line.

    Three signs: a gap in the publisher's ``publication_sequence_number``
    (from the subscription's message info: samples the DDS reader dropped,
    its KEEP_LAST history being full, or that the writer overwrote before
    delivery), the middleware's ``message_lost`` event, and cache entries
    that left unused (evicted by newer objects, or replaced by a newer mesh
    with the same id before any request used them).

    The message info names no publisher, so sequence gaps are counted only
    while exactly one publisher is matched (:meth:`matched`); with several,
    their numbers interleave and the other two signs remain.
    """

    def __init__(self, clock=time.monotonic, period=DROP_LOG_PERIOD):
        self._clock = clock
        self._period = period
        self._lock = threading.Lock()
        self._publishers = None
        self._last_seq = None
        self._counts = {}
        self._totals = {}
        self._last_log = None

    def matched(self, publishers):
        """Note the number of publishers matched to the subscription now."""
        with self._lock:
            if publishers != self._publishers:
                self._publishers, self._last_seq = publishers, None

    def received(self, info):
        """Note one message's info dict (``publication_sequence_number``)."""
        seq = (info or {}).get('publication_sequence_number')
        with self._lock:
            if not seq or self._publishers != 1:
                self._last_seq = None
                return
            last, self._last_seq = self._last_seq, seq
        # a number at or below the last: the publisher was replaced; a new baseline
        if last is not None and seq > last + 1:
            self.count('missed in the sequence', seq - last - 1)

    def count(self, kind, n=1):
        """Count ``n`` drops of one kind."""
        with self._lock:
            self._counts[kind] = self._counts.get(kind, 0) + n
            self._totals[kind] = self._totals.get(kind, 0) + n

    def totals(self):
        """Return ``{kind: count}`` since the start."""
        with self._lock:
            return dict(self._totals)

    def report(self):
        """Return the line to log now (and reset the counts), or None: throttled, once a period."""
        now = self._clock()
        with self._lock:
            if not self._counts or (
                    self._last_log is not None and now - self._last_log < self._period):
                return None
            counts, self._counts = self._counts, {}
            self._last_log = now
        parts = ', '.join(f'{n} {kind}' for kind, n in sorted(counts.items()))
        return (f'objects arrive faster than the node stores them: {parts} (since the last '
                'report; raise qos_depth and cache_size, or publish slower; docs/ros.md, QoS '
                'for bursts)')


def check_max_results(value):
    """
    Return ``max_results`` for the core (None for 0: all) after a range check.

    The message field is a uint32, but a client that skips the Python
    setters' checks (``python -O``) sends values that wrapped; the core takes
    any positive int, so the message type's range 0..2**32-1 is the bound.
    """
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= UINT32_MAX:
        raise RequestRangeError(
            f'invalid request: max_results must be an integer in 0..{UINT32_MAX} '
            f'(0 = all), got {value!r}')
    return value or None


def build_object(msg):
    """
    Convert an ObjectMesh into a StoredObject with the node's cheap checks.

    The full validation (closed, manifold, outward, no degenerate faces)
    runs in a worker; here: not empty, at most ``MAX_FACES`` triangles, and
    every vertex index (a uint32) below the vertex count.

    Raises
    ------
    MeshValidationError
        The mesh fails one of these checks; the message names it.

    """
    vertices, faces = conversions.mesh_msg_to_arrays(msg)
    if len(vertices) == 0 or len(faces) == 0:
        raise MeshValidationError(
            f'the mesh is empty ({len(vertices)} vertices, {len(faces)} triangles)')
    if len(faces) > MAX_FACES:
        raise MeshValidationError(
            f'the mesh has {len(faces)} triangles, more than the limit of {MAX_FACES}')
    out = (faces < 0) | (faces >= len(vertices))
    if out.any():
        row = int(out.any(axis=1).argmax())
        raise MeshValidationError(
            f'triangle {row} indexes a vertex outside 0..{len(vertices) - 1}: '
            f'{faces[row].tolist()}')
    vertices.setflags(write=False)
    faces.setflags(write=False)
    return StoredObject(msg.id, msg.header.frame_id, vertices, faces,
                        mesh_digest(vertices, faces), msg.header.stamp)


class CagePlannerNode(Node):
    """
    ROS 2 front end of :func:`cage_planner.core.plan_cage`.

    Parameters
    ----------
    defaults : NodeConfig, optional
        Parameter defaults; default: ``config/cage_planner.yaml``.
    hold_threads : bool, optional
        The node is spun by a ``MultiThreadedExecutor`` of
        :func:`executor_threads(node) <executor_threads>` threads (as
        :func:`main` does): up to :attr:`held_threads` service requests at a
        time then wait for their query in the executor thread that took
        them, so a request costs the executor one round instead of several;
        later ones, and every request under another executor, await their
        query without a thread. Default False.
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``,
        ``parameter_overrides``, ``namespace``, ...).

    """

    def __init__(self, node_name=NODE_NAME, *, defaults=None, hold_threads=False, **kwargs):
        super().__init__(node_name, **kwargs)
        self._config = declare_parameters(self, load_defaults() if defaults is None else defaults)
        config = self._config
        self._cache = MeshCache(config.cache_size)
        self._drops = DropMonitor()
        self._marker_lock = threading.Lock()
        self._goals_lock = threading.Lock()
        self._goal_queries = {}        # goal id (bytes) -> the pool future of its query
        self._cancelled_goals = set()  # goal ids whose cancel was accepted
        self._refused = Counter()      # failed requests by reason (diagnostics)
        self._last_request = None      # (name, seconds, success, time.monotonic() at the end)
        self._pool = ComputePool(config.worker_processes)
        self._pool.warm_up()
        # one per worker: a query beyond them waits in the pool's queue, no thread needed
        self._held_threads = max(1, config.worker_processes) if hold_threads else 0
        self._holds = threading.BoundedSemaphore(max(1, self._held_threads))

        services = ReentrantCallbackGroup()
        objects = MutuallyExclusiveCallbackGroup()
        objects_qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=config.qos_depth,
            reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        # The last MarkerArray describes the whole scene (stale ids deleted),
        # so keeping one for late joiners (RViz started later) is enough.
        markers_qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=1,
            reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        results_qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=config.qos_depth,
            reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

        lost = SubscriptionEventCallbacks(
            message_lost=lambda info: self._drops.count('lost', info.total_count_change),
            matched=lambda info: self._drops.matched(info.current_count))
        self.create_subscription(ObjectMesh, 'objects', self._on_object, objects_qos,
                                 callback_group=objects, event_callbacks=lost)
        self.create_timer(DROP_LOG_PERIOD, self._report_drops, callback_group=objects)
        self._marker_pub = self.create_publisher(MarkerArray, 'caging_markers', markers_qos)
        self._result_pub = self.create_publisher(CagingResult, 'caging_results', results_qos)
        self._after_send = {}          # id(response) -> (response, [work after it is sent])
        self._later = deque()          # work of responses sent, for _drain (FIFO)
        self._after_send_lock = threading.Lock()
        self._later_ready = threading.Condition(self._after_send_lock)
        self._later_thread = None      # runs _drain; started by the first response
        self._later_closed = False     # destroy_node: no more work taken
        self._destroying = False       # destroy_node has begun
        for srv_type, name, callback in (
                (ComputeCagingSets, 'compute_caging_sets', self._on_compute),
                (FindImmobilizingGrasps, 'find_immobilizing_grasps', self._on_find)):
            service = self.create_service(srv_type, name, callback, callback_group=services)
            service.send_response = self._then_after_send(service.send_response)
        self._action = ActionServer(
            self, PlanCage, 'plan_cage', execute_callback=self._on_goal,
            goal_callback=lambda goal: GoalResponse.ACCEPT, cancel_callback=self._on_cancel,
            callback_group=services)
        # /diagnostics is absolute by convention (an aggregator listens there)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics, callback_group=objects)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.get_logger().info(
            f'ready: cache_size {config.cache_size}, time_limit {config.time_limit:g} s, '
            f'surface_tolerance {config.surface_tolerance:g}, marker_scale '
            f'{config.marker_scale:g} m, default_frame {config.default_frame!r}, '
            f'worker_processes {config.worker_processes} (pid {os.getpid()})')

    # ------------------------------------------------------------ accessors
    @property
    def config(self):
        """Return the current NodeConfig (replaced, never mutated, on a change)."""
        return self._config

    @property
    def pool(self):
        """Return the ComputePool running the queries (its ``worker_pids``, ``busy_pids``)."""
        return self._pool

    @property
    def held_threads(self):
        """Return how many executor threads service requests may hold at once (0: none)."""
        return self._held_threads

    @property
    def drops(self):
        """Return the DropMonitor counting objects that arrived faster than stored."""
        return self._drops

    def object_ids(self):
        """Return the ids of the objects held, least recently used first."""
        return self._cache.ids()

    def has_object(self, object_id):
        """Tell whether a mesh is held under ``object_id`` and a worker validated it."""
        return self._cache.is_valid(object_id)

    # ------------------------------------------------------------ callbacks
    def _on_object(self, msg, info):
        self._drops.received(info)
        if not msg.id:
            self.get_logger().warning('ignored an ObjectMesh with an empty id')
            return
        try:
            stored = build_object(msg)
            self._store(stored)
        except CagePlannerError as exc:
            self._cache.reject(msg.id, str(exc))
            self.get_logger().warning(f'rejected ObjectMesh {msg.id!r}: {exc}')
        except Exception as exc:  # a bug: log it and keep subscribing
            self._cache.reject(msg.id, f'internal error: {type(exc).__name__}: {exc}')
            self.get_logger().error(
                f'ObjectMesh {msg.id!r}: internal error\n{traceback.format_exc()}')

    def _store(self, stored):
        """Cache a received object and have a worker validate it (the callback returns)."""
        replaced, evicted = self._cache.put(stored)
        for entry, kind in ((replaced, 'replaced by a newer mesh before use'),
                            (evicted, 'evicted unused')):
            if entry is None:
                continue
            if entry.validation is not None:
                entry.validation.cancel()  # still queued: it never takes a worker
            if not entry.used:
                self._drops.count(kind)
        if evicted is not None:
            self.get_logger().debug(f'evicted object {evicted.stored.object_id!r} '
                                    f'(cache_size {self._config.cache_size})')
        validation = self._pool.validate(stored.job(self._config.surface_tolerance))
        self._cache.set_validation(stored, validation)
        validation.add_done_callback(functools.partial(self._on_validated, stored))

    def _on_validated(self, stored, validation):
        """Record a worker's verdict on a received object (runs in the pool's thread)."""
        if validation.cancelled():
            return
        exc = validation.exception()
        logger = self.get_logger()
        if exc is None:
            n_vertices, n_faces = validation.result()
            if self._cache.mark_valid(stored):
                logger.info(f'stored object {stored.object_id!r}: {n_vertices} vertices, '
                            f'{n_faces} faces, frame {stored.frame_id!r}')
        elif isinstance(exc, MeshValidationError):
            if self._cache.reject(stored.object_id, str(exc), stored):
                logger.warning(f'rejected ObjectMesh {stored.object_id!r}: {exc}')
        else:  # a dead worker or a shut-down pool: the first request validates it
            logger.warning(f'ObjectMesh {stored.object_id!r} not validated on arrival '
                           f'({type(exc).__name__}: {exc}); a request will validate it')

    def _report_drops(self):
        line = self._drops.report()
        if line is not None:
            self.get_logger().warning(line)

    async def _on_compute(self, request, response):
        return await self._answer('compute_caging_sets', self._compute, request, response,
                                  after_send=True)

    async def _on_find(self, request, response):
        return await self._answer('find_immobilizing_grasps', self._find, request, response,
                                  after_send=True)

    async def _compute(self, request, response, config, deadline, later):
        stored, result, response.result = await self._plan(request, config, deadline,
                                                           later=later, hold=True)
        response.success = True
        response.message = _summary(result)
        return stored.object_id

    async def _plan(self, request, config, deadline, progress=None, started=None, later=None,
                    hold=False):
        """
        Plan a ComputeCagingSets request or a PlanCage goal: the path both take.

        Resolves the object, submits ``plan_cage`` to the pool (with the
        ``progress`` callable, from the pool's thread), hands the query's
        future to ``started`` (the action's cancel needs it), waits for it
        (with ``hold``, perhaps in this thread: :meth:`_run`), converts the
        result once and publishes it and its markers (now, or appended to
        ``later``, the list of what runs after the response is sent:
        :meth:`_publish`).

        Returns
        -------
        stored : StoredObject
        result : cage_planner.core.CagingResult
        msg : CagingResult message

        """
        stored, job = self._resolve(request.object_id, request.object, config)
        p1 = conversions.point_to_array(request.finger1)
        p2 = conversions.point_to_array(request.finger2)
        query = self._pool.plan(job, p1, p2, deadline=deadline, progress=progress,
                                all_tunnels=config.all_tunnels)
        if started is not None:
            started(query)
        result = await self._query(request.object_id, stored, query, hold)
        header = self._header(stored, config)
        msg = conversions.result_to_msg(result, header, stored.object_id)
        marker_header = self._marker_header(stored, header)
        self._publish([msg], stored, marker_header, functools.partial(
            marker_builder.result_markers, result, marker_header, stored.vertices, stored.faces,
            config.marker_scale), later)
        return stored, result, msg

    # ------------------------------------------------------------ the action
    async def _on_goal(self, goal_handle):
        """
        Execute a PlanCage goal: the compute_caging_sets path, with feedback and cancel.

        The goal's overrides apply to a copy of the parameters; a bad one,
        any domain error and a cancel end the goal with ``success = False``
        and the reason (aborted, or canceled), never an exception.
        """
        goal = goal_handle.request
        key = bytes(goal_handle.goal_id.uuid)
        accepted = time.monotonic()
        result = PlanCage.Result()
        try:
            config = goal_config(self._config, goal.time_limit, goal.min_cage_depth,
                                 goal.all_tunnels)
        except ValueError as exc:
            config = None
            self._refuse('plan_cage', RequestRangeError(str(exc)), result, self._config)
        if config is not None:
            execute = functools.partial(self._execute_goal, goal_handle, key, accepted)
            await self._answer('plan_cage', execute, goal, result, config)
        with self._goals_lock:
            self._goal_queries.pop(key, None)
            cancelled = key in self._cancelled_goals
            self._cancelled_goals.discard(key)
        if result.success:
            goal_handle.succeed()
        elif cancelled and _wait_canceling(goal_handle):
            goal_handle.canceled()
        else:
            goal_handle.abort()
        return result

    async def _execute_goal(self, goal_handle, key, accepted, goal, result, config, deadline,
                            later):
        def feedback(info):  # in the pool's thread
            goal_handle.publish_feedback(
                conversions.progress_to_feedback(info, time.monotonic() - accepted))

        def started(query):  # a cancel that came before the query reaches it here
            with self._goals_lock:
                self._goal_queries[key] = query
                cancelled = key in self._cancelled_goals
            if cancelled:
                self._pool.cancel(query)

        stored, caging, result.result = await self._plan(goal, config, deadline, feedback,
                                                         started, later)
        depth = cage_depth(caging, None,
                           min_depth_metres(config.min_cage_depth, _size(stored.vertices)))
        result.cage_depth = 0.0 if depth['depth'] is None else float(depth['depth'])
        result.min_cage_depth = float(depth['min_depth'])
        result.shallow = depth['shallow']
        result.success = True
        result.message = _summary(caging) + (
            f'; SHALLOW: depth {result.cage_depth:.3g} m < min_cage_depth '
            f'{result.min_cage_depth:.3g} m, not a cage to rely on' if result.shallow else '')
        return stored.object_id

    def _on_cancel(self, goal_handle):
        """Accept a cancel and stop the goal's query (queued: dropped; running: told to stop)."""
        key = bytes(goal_handle.goal_id.uuid)
        with self._goals_lock:
            self._cancelled_goals.add(key)
            query = self._goal_queries.get(key)
        if query is not None:
            self._pool.cancel(query)
        return CancelResponse.ACCEPT

    # ------------------------------------------------------------ diagnostics
    def diagnostics(self):
        """Return the node's DiagnosticStatus now (what /diagnostics carries)."""
        stats = self._pool.stats()
        objects = self._cache.summary()
        with self._goals_lock:
            refused = dict(self._refused)
            last = self._last_request
        expected = self._config.worker_processes
        values = {
            'worker_processes': expected, 'workers_alive': stats['workers'],
            'workers_busy': stats['busy'], 'queue_length': stats['queued'],
            'background_queue_length': stats['background'],
            'worker_crashes': stats['crashes'], 'workers_terminated': stats['terminated'],
            'queries_cancelled': stats['cancelled'], 'objects_cached': len(objects),
            'objects_faces': sum(n for _, n, _ in objects),
        }
        for object_id, n_faces, valid in objects:
            values[f'object {object_id} faces'] = n_faces if valid else f'{n_faces} (validating)'
        if last is not None:
            name, seconds, success, ended = last
            values.update({'last_request': name, 'last_request_seconds': f'{seconds:.3f}',
                           'last_request_success': success,
                           'last_request_age': f'{time.monotonic() - ended:.1f}'})
        values['requests_refused'] = sum(refused.values())
        for reason, count in sorted(refused.items()):
            values[f'refused: {reason}'] = count
        level, message = DiagnosticStatus.OK, 'ok'
        if expected and stats['workers'] < expected:
            level, message = DiagnosticStatus.WARN, (
                f"{stats['workers']} of {expected} workers alive (starting or replaced)")
        elif stats['queued']:
            level, message = DiagnosticStatus.WARN, (
                f"all workers busy, {stats['queued']} request(s) queued")
        return DiagnosticStatus(
            level=level, name=f'{self.get_fully_qualified_name()}: caging planner',
            message=message, hardware_id='',
            values=[KeyValue(key=k, value=_text(v)) for k, v in values.items()])

    def _publish_diagnostics(self):
        array = DiagnosticArray(status=[self.diagnostics()])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(array)

    async def _find(self, request, response, config, deadline, later):
        max_results = check_max_results(request.max_results)
        stored, job = self._resolve(request.object_id, request.object, config)
        # 0: each body's relative default (core); else the parameter's metres
        min_depth = config.min_cage_depth if config.min_cage_depth > 0.0 else None
        ranked = await self._query(request.object_id, stored, self._pool.find(
            job, max_results, deadline=deadline, min_depth=min_depth), hold=True)
        response.grasps, response.max_openings = conversions.ranked_cages_to_msgs(ranked)
        # out of time (the core's own check, before the pool's): the grasps found so
        # far, said to be partial; none found is a failure like any other time limit
        response.success = bool(ranked) or not ranked.partial
        response.message = _find_summary(ranked)
        if ranked.partial:
            response.message = (f'time limit exceeded (parameter time_limit = '
                                f'{config.time_limit:g} s): partial answer, '
                                + ('no grasp found yet' if not ranked else response.message))
        header = self._header(stored, config)
        results = [conversions.result_to_msg(r.result, header, stored.object_id)
                   for r in ranked]
        marker_header = self._marker_header(stored, header)
        self._publish(results, stored, marker_header, functools.partial(
            marker_builder.caging_markers, marker_header, stored.vertices, stored.faces,
            {marker_builder.NS_IMMOBILIZING: [r.grasp for r in ranked]}, config.marker_scale),
            later)
        return stored.object_id

    async def _answer(self, service, compute, request, response, config=None, after_send=False):
        """
        Run the coroutine ``compute`` for a service call; errors become a failed response.

        With ``after_send`` (the services) the caging_results message(s),
        the markers and the log line of a success wait until the response
        is sent (:meth:`_then_after_send`): they are not on the client's
        path; without (the action) they come before the answer.

        The request's deadline (``time_limit`` from now: the wait for a
        worker counts) goes with its query to the pool, which answers at
        the deadline whatever the worker is doing. Domain errors (bad mesh,
        bad points, unknown id, time limit, out-of-range fields) and a dead
        worker process become ``success = False`` with the reason; anything
        else is a bug, logged with its traceback and reported as an internal
        error, so that the executor never unwinds and the node keeps serving.
        """
        config = self._config if config is None else config  # one snapshot per request
        limit = config.time_limit_or_none
        start = time.monotonic()
        deadline = None if limit is None else start + limit
        later = []  # what runs after the answer: markers, then the log line
        try:
            object_id = await compute(request, response, config, deadline, later)
            self._count(service, start, True)
            later.append(functools.partial(self._log_answer,
                                           f'{service} {object_id!r}: {response.message}'))
        except (CagePlannerError, WorkerCrashedError) as exc:
            return self._refuse(service, exc, response, config, start)
        except Exception as exc:  # a bug: log it and keep serving
            response.success = False
            if self._destroying:  # destroy_node stopped the pool under a held request
                response.message = f'the node is shutting down: {exc}'
                return response
            response.message = f'internal error (please report): {type(exc).__name__}: {exc}'
            self.get_logger().error(f'{service}: {response.message}\n{traceback.format_exc()}')
            self._count(service, start, False, 'internal error')
            return response
        finally:
            if after_send:
                self._defer(response, later)
            else:
                self._run_all(later)
        return response

    def _log_answer(self, line):
        self.get_logger().info(line)

    def _refuse(self, service, exc, response, config, start=None):
        """Answer a domain error: ``success = False``, the reason, a log line and a count."""
        response.success = False
        response.message = _failure_message(exc, config)
        self.get_logger().warning(f'{service} failed: {response.message}')
        self._count(service, time.monotonic() if start is None else start, False,
                    _refusal_reason(exc))
        return response

    def _count(self, service, start, success, reason=None):
        with self._goals_lock:
            self._last_request = (service, time.monotonic() - start, success, time.monotonic())
            if reason is not None:
                self._refused[reason] += 1

    def _on_set_parameters(self, parameters):
        for parameter in parameters:
            if parameter.name not in SPECS:
                continue  # e.g. use_sim_time: rclpy's own
            problem = validate_parameter(parameter.name, parameter.value)
            if problem is not None:
                return SetParametersResult(successful=False, reason=problem)
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, parameters):
        self._config = config_from_values(
            {p.name: p.value for p in parameters if p.name in SPECS}, self._config)

    def destroy_node(self):
        """
        Stop the worker processes (running queries are abandoned), then destroy the node.

        A request holding its thread (``hold_threads``) wakes with its query
        stopped; it answers that the node is shutting down, not with an
        internal error.
        """
        self._destroying = True
        self._pool.shutdown(wait=False, terminate=True)
        self._stop_after_send()
        return super().destroy_node()

    # -------------------------------------------------------------- helpers
    async def _run(self, query, hold=False):
        """
        Wait for a pool query (a concurrent.futures.Future): in this thread, or awaiting it.

        With ``hold`` (a service request), while fewer than
        :attr:`held_threads` requests do so and the node is spun by a
        ``MultiThreadedExecutor``, the executor thread running this callback
        waits for the answer itself (the pool answers at the deadline at the
        latest; the GIL is free meanwhile): the callback ends in the round
        that started it. Otherwise it awaits the query without a thread: the
        rclpy Future is completed from the pool's thread, which then wakes
        the executor so that it resumes this coroutine.
        """
        if hold and self._held_threads and isinstance(self.executor, MultiThreadedExecutor) \
                and self._holds.acquire(blocking=False):
            try:
                return query.result()
            finally:
                self._holds.release()
        done = Future()

        def finished(_):
            done.set_result(None)
            executor = self.executor
            if executor is not None:
                try:
                    executor.wake()
                except Exception:  # the executor shut down meanwhile: nothing to wake
                    pass

        query.add_done_callback(finished)
        await done
        return query.result()

    async def _query(self, object_id, stored, query, hold=False):
        """Wait for a query (:meth:`_run`); a worker's verdict on the mesh names the object."""
        try:
            return await self._run(query, hold)
        except MeshValidationError as exc:
            if not object_id:
                raise MeshValidationError(f'inline object (object_id is empty): {exc}') from exc
            if self._cache.reject(object_id, str(exc), stored):
                self.get_logger().warning(f'rejected ObjectMesh {object_id!r}: {exc}')
            raise UnknownObjectError(_rejected_message(object_id, exc)) from exc

    def _resolve(self, object_id, inline, config):
        """Return the object a request names and its job (current surface tolerance)."""
        if object_id:
            stored = self._cache.get(object_id)
        else:
            try:
                stored = build_object(inline)
            except MeshValidationError as exc:
                raise MeshValidationError(f'inline object (object_id is empty): {exc}') from exc
        return stored, stored.job(config.surface_tolerance)

    def _header(self, stored, config):
        return Header(frame_id=stored.frame_id or config.default_frame,
                      stamp=self.get_clock().now().to_msg())

    def _marker_header(self, stored, header):
        """Frame and stamp of an object's markers: the mesh's stamp, else the result's."""
        stamp = stored.stamp
        if stamp is None or (stamp.sec == 0 and stamp.nanosec == 0):
            return header
        return Header(frame_id=header.frame_id, stamp=stamp)

    def _publish(self, results, stored, header, build_markers, later=None):
        """
        Publish result messages on caging_results, then markers replacing every old one.

        ``build_markers(points)`` builds the markers with the object's
        ``points``. Both are published now, or appended to ``later`` (what
        runs after the response is sent: the results first). The array goes
        out serialised, the object's corners spliced in from the stored
        object's cache (``markers.serialize_replacing``): the same message,
        cheaper.
        """
        def publish_results():
            for result in results:
                self._result_pub.publish(result)

        def publish_markers():
            data = marker_builder.serialize_replacing(
                build_markers(marker_builder.standin_points()), header, stored.marker_points)
            with self._marker_lock:
                self._marker_pub.publish(data)

        if later is None:
            publish_results()
            publish_markers()
        else:
            later += [publish_results, publish_markers]

    def _defer(self, response, work):
        """Keep ``work`` (callables) to run once ``response`` is sent (``_then_after_send``)."""
        if work:
            with self._after_send_lock:
                self._after_send[id(response)] = (response, work)

    def _then_after_send(self, send_response):
        """
        Wrap a Service's ``send_response``: then queue what its request left for after.

        rclpy calls ``send_response`` with the object the callback returned,
        in the thread that ran the callback, right after it; what
        :meth:`_defer` kept for that object is queued then (also when the
        send fails: the client went away) for the node's after-send thread
        (:meth:`_drain`): the thread that sent the response returns to the
        executor at once, and the work costs the executor no round of its
        own (a client in this process, needing the GIL to take its
        response, is not held up by the markers either).
        """
        def send_then_queue(response, header):
            try:
                return send_response(response, header)
            finally:
                with self._after_send_lock:
                    _, work = self._after_send.pop(id(response), (None, ()))
                if work:
                    self._run_later(work)

        return send_then_queue

    def _run_later(self, work):
        """Queue ``work`` after the earlier ones for the after-send thread (made on first use)."""
        with self._later_ready:
            if self._later_closed:
                return  # the node is being destroyed: its publishers are going
            self._later.append(work)
            if self._later_thread is None:
                self._later_thread = threading.Thread(
                    target=self._drain, name='cage_planner_after_send', daemon=True)
                self._later_thread.start()
            self._later_ready.notify()

    def _drain(self):
        """Run the queued work, first queued first (in the order the responses were sent)."""
        while True:
            with self._later_ready:
                while not self._later and not self._later_closed:
                    self._later_ready.wait()
                if not self._later:
                    return  # closed, and nothing left
                work = self._later.popleft()
            self._run_all(work)

    def _stop_after_send(self):
        """Let the after-send thread finish what is queued, then stop it (destroy_node)."""
        with self._later_ready:
            self._later_closed = True
            self._later_ready.notify()
            thread = self._later_thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=AFTER_SEND_JOIN)

    def _run_all(self, work):
        """Run callables in order; a failure is logged and the rest still run."""
        for fn in work:
            try:
                fn()
            except Exception:  # a bug: log it, the node keeps serving
                self.get_logger().error(f'markers or log line of a request: internal error\n'
                                        f'{traceback.format_exc()}')


#: Domain errors by kind, first match wins: (class, the reason counted on
#: /diagnostics, the prefix of the response message; None: the time limit's).
_REFUSALS = (
    (QueryCancelledError, 'canceled', 'canceled: '),
    (SearchLimitError, 'time limit', None),
    (GraspRequestError, 'invalid finger points', 'invalid finger points: '),
    (MeshValidationError, 'invalid mesh', 'invalid object mesh: '),
    (UnknownObjectError, 'unknown object', ''),
    (RequestRangeError, 'invalid request', ''),
    (WorkerCrashedError, 'worker died', ''),
)


def _refusal(exc):
    """Return ``(reason, message prefix)`` of a domain error (:data:`_REFUSALS`)."""
    return next(((reason, prefix) for kind, reason, prefix in _REFUSALS
                 if isinstance(exc, kind)), ('other', ''))


def _failure_message(exc, config):
    """Word a domain error for the response message."""
    prefix = _refusal(exc)[1]
    if prefix is None:
        return f'time limit exceeded (parameter time_limit = {config.time_limit:g} s): {exc}'
    return f'{prefix}{exc}'  # unknown id, rejected mesh, out-of-range field, dead worker: as is


def _refusal_reason(exc):
    """Name the kind of a domain error for the refusal counts of /diagnostics."""
    return _refusal(exc)[0]


def _wait_canceling(goal_handle):
    """
    Wait until rclpy has marked a cancelled goal CANCELING (then it may be canceled()).

    The cancel callback stops the query; rclpy updates the goal's state right
    after it returns, in another executor thread, so the query's answer may
    be here first. False when the state does not come within CANCELING_WAIT.
    """
    end = time.monotonic() + CANCELING_WAIT
    while not goal_handle.is_cancel_requested:
        if time.monotonic() > end:
            return False
        time.sleep(0.001)
    return True


def _size(vertices):
    """Return the size of raw vertices (the Polyhedron's ``scale``, ``object_size``), metres."""
    return object_size(vertices)


def _text(value):
    """Return a diagnostic value as text (booleans as ROS spells them)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    return str(value)


def _find_summary(ranked):
    """Summarise a FindImmobilizingGrasps answer in one line."""
    if not ranked:
        return 'no immobilizing grasp: the object cannot be caged by squeezing'
    return (f'{len(ranked)} immobilizing grasp(s), robustness (max_opening - opening) '
            f'{ranked[0].robustness:.6g} m (best) to {ranked[-1].robustness:.6g} m')


def _summary(result):
    """Summarise a core CagingResult in one line (the response message)."""
    if not result.caged:
        return ('not caged: squeezing from the requested grasp lets the object slip out '
                '(the fingers meet); no immobilizing grasp, no caging set')
    n_sets = 1 + len(result.intermediate) + (result.maximal is not result.initial)
    where = (f'the requested opening is in the {result.request_in} set'
             if result.request_in is not None else
             'the requested opening is at or above it: not caged as requested')
    return (f'caged: immobilizing grasp at opening {result.immobilizing.distance:.6g} m '
            f'({result.immobilizing.contact_type}); {n_sets} caging set(s), maximal up to '
            f'opening {result.maximal.sigma:.6g} m; {where}; {result.steps} steps, '
            f'{result.seconds:.3f} s')


def executor_threads(node=None):
    """
    Return the thread count of the MultiThreadedExecutor that spins ``node``.

    ``max(MIN_EXECUTOR_THREADS, CPU count)`` for the subscription, timers and
    new requests, plus the threads the node's requests may hold
    (:attr:`CagePlannerNode.held_threads`), so that those never take the others'.
    """
    held = 0 if node is None else node.held_threads
    return max(MIN_EXECUTOR_THREADS, os.cpu_count() or 1) + held


def main(args=None):
    """Entry point of ``cage_planner_node``: spin the node until shut down."""
    rclpy.init(args=args)
    node = None
    try:
        node = CagePlannerNode(hold_threads=True)
        executor = MultiThreadedExecutor(num_threads=executor_threads(node))
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
