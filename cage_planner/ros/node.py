"""
The cage_planner ROS 2 node: caging sets and immobilizing grasps as services.

Interfaces (docs/ros.md has the details):

* subscribes ``objects`` (cage_planner_interfaces/ObjectMesh; reliable,
  transient-local, depth ``qos_depth``): validated meshes are kept by id in
  a bounded LRU cache (``cache_size``);
* serves ``compute_caging_sets`` (ComputeCagingSets) and
  ``find_immobilizing_grasps`` (FindImmobilizingGrasps);
* publishes every result on ``caging_results`` (CagingResult) and its
  markers on ``caging_markers`` (visualization_msgs/MarkerArray).

Concurrency: queries run in worker processes (:mod:`cage_planner.app.compute_pool`,
``worker_processes`` of them): a search holds the GIL nearly all the time,
and in a thread of this process it delayed the subscription by seconds.
The service callbacks are coroutines in a ReentrantCallbackGroup: each
submits its query and awaits it without holding an executor thread, so
any number of requests may wait while the subscription (its own
MutuallyExclusiveCallbackGroup) and new clients are served at once. Queries
beyond ``worker_processes`` queue in the pool. The cache is guarded by a
lock.

Callbacks only convert (:mod:`cage_planner.ros.conversions`), call the core and
convert back; domain errors become ``success = False`` with the reason.
"""

from collections import OrderedDict
from dataclasses import dataclass, replace
import os
import threading
import traceback

from cage_planner_interfaces.msg import CagingResult, ObjectMesh
from cage_planner_interfaces.srv import ComputeCagingSets, FindImmobilizingGrasps
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from . import conversions
from . import markers as marker_builder
from .parameters import (config_from_values, declare_parameters, load_defaults, NODE_NAME,
                         SPECS, validate_parameter)
from ..app.compute_pool import ComputePool, WorkerCrashedError
from ..core import CagePlannerError, GraspRequestError, MeshValidationError, Polyhedron
from ..core import SearchLimitError, Tolerances

#: Threads of the executor :func:`main` spins. Callbacks only convert and
#: dispatch (queries run in worker processes and are awaited without a
#: thread), so a few suffice for the subscription and new requests at once.
MIN_EXECUTOR_THREADS = 4


class UnknownObjectError(CagePlannerError):
    """A request names an object id the node does not hold."""


@dataclass(frozen=True)
class StoredObject:
    """
    A validated object mesh, as the node keeps it.

    Attributes
    ----------
    object_id : str
    frame_id : str
        As received ("" when the ObjectMesh had none: ``default_frame``
        applies when a result is published).
    poly : cage_planner.core.Polyhedron

    """

    object_id: str
    frame_id: str
    poly: Polyhedron

    def with_surface_tolerance(self, surface):
        """Return this object with ``poly.tol.surface = surface`` (self when equal)."""
        if self.poly.tol.surface == surface:
            return self
        poly = replace(self.poly, tol=replace(self.poly.tol, surface=surface))
        return replace(self, poly=poly)


class MeshCache:
    """
    Thread-safe LRU cache of StoredObjects by id.

    A rejected mesh is not stored: it drops the object's earlier mesh (it
    no longer describes the object) and its reason is remembered (bounded
    like the cache) so that a request for that id can say why it fails.
    """

    def __init__(self, size):
        if size < 1:
            raise ValueError(f'cache size must be >= 1, got {size}')
        self._size = int(size)
        self._objects = OrderedDict()
        self._rejected = OrderedDict()
        self._lock = threading.Lock()

    def put(self, stored):
        """Store (or replace) an object; return the id evicted, or None."""
        with self._lock:
            self._rejected.pop(stored.object_id, None)
            self._objects[stored.object_id] = stored
            self._objects.move_to_end(stored.object_id)
            if len(self._objects) > self._size:
                evicted, _ = self._objects.popitem(last=False)
                return evicted
            return None

    def reject(self, object_id, reason):
        """Record that the last mesh for ``object_id`` was invalid."""
        with self._lock:
            self._objects.pop(object_id, None)
            self._rejected[object_id] = reason
            self._rejected.move_to_end(object_id)
            while len(self._rejected) > self._size:
                self._rejected.popitem(last=False)

    def get(self, object_id):
        """
        Return the object stored under ``object_id`` (now the most recently used).

        Raises
        ------
        UnknownObjectError
            No valid mesh with that id is held; the message says why.

        """
        with self._lock:
            stored = self._objects.get(object_id)
            if stored is not None:
                self._objects.move_to_end(object_id)
                return stored
            reason = self._rejected.get(object_id)
            known = list(self._objects)
        if reason is not None:
            raise UnknownObjectError(
                f'object_id {object_id!r} is not available: the last ObjectMesh received '
                f'with that id was rejected: {reason}')
        raise UnknownObjectError(
            f'unknown object_id {object_id!r}: no valid ObjectMesh with that id was received '
            f"on 'objects' (or it was evicted); known ids: {', '.join(known) or 'none'}")

    def update(self, stored):
        """Replace an object's entry if still present, without reordering."""
        with self._lock:
            if stored.object_id in self._objects:
                self._objects[stored.object_id] = stored

    def ids(self):
        """Return the ids held, least recently used first."""
        with self._lock:
            return list(self._objects)

    def __contains__(self, object_id):
        with self._lock:
            return object_id in self._objects

    def __len__(self):
        with self._lock:
            return len(self._objects)


def build_object(msg, surface_tolerance):
    """
    Validate an ObjectMesh into a StoredObject.

    Raises
    ------
    MeshValidationError
        Empty or invalid mesh; the message names the problem.

    """
    vertices, faces = conversions.mesh_msg_to_arrays(msg)
    if len(vertices) == 0 or len(faces) == 0:
        raise MeshValidationError(
            f'the mesh is empty ({len(vertices)} vertices, {len(faces)} triangles)')
    poly = Polyhedron.from_arrays(vertices, faces, tol=Tolerances(surface=surface_tolerance))
    return StoredObject(msg.id, msg.header.frame_id, poly)


class CagePlannerNode(Node):
    """
    ROS 2 front end of :func:`cage_planner.core.plan_cage`.

    Parameters
    ----------
    defaults : NodeConfig, optional
        Parameter defaults; default: ``config/cage_planner.yaml``.
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``,
        ``parameter_overrides``, ``namespace``, ...).

    """

    def __init__(self, node_name=NODE_NAME, *, defaults=None, **kwargs):
        super().__init__(node_name, **kwargs)
        self._config = declare_parameters(self, load_defaults() if defaults is None else defaults)
        config = self._config
        self._cache = MeshCache(config.cache_size)
        self._marker_lock = threading.Lock()
        self._marker_keys = set()
        self._pool = ComputePool(config.worker_processes)
        self._pool.warm_up()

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

        self.create_subscription(ObjectMesh, 'objects', self._on_object, objects_qos,
                                 callback_group=objects)
        self._marker_pub = self.create_publisher(MarkerArray, 'caging_markers', markers_qos)
        self._result_pub = self.create_publisher(CagingResult, 'caging_results', results_qos)
        self.create_service(ComputeCagingSets, 'compute_caging_sets', self._on_compute,
                            callback_group=services)
        self.create_service(FindImmobilizingGrasps, 'find_immobilizing_grasps', self._on_find,
                            callback_group=services)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.get_logger().info(
            f'ready: cache_size {config.cache_size}, time_limit {config.time_limit:g} s, '
            f'surface_tolerance {config.surface_tolerance:g}, marker_scale '
            f'{config.marker_scale:g} m, default_frame {config.default_frame!r}, '
            f'worker_processes {config.worker_processes}')

    # ------------------------------------------------------------ accessors
    @property
    def config(self):
        """Return the current NodeConfig (replaced, never mutated, on a change)."""
        return self._config

    def object_ids(self):
        """Return the ids of the objects held, least recently used first."""
        return self._cache.ids()

    def has_object(self, object_id):
        """Tell whether a valid mesh is held under ``object_id``."""
        return object_id in self._cache

    # ------------------------------------------------------------ callbacks
    def _on_object(self, msg):
        if not msg.id:
            self.get_logger().warning('ignored an ObjectMesh with an empty id')
            return
        try:
            stored = build_object(msg, self._config.surface_tolerance)
        except CagePlannerError as exc:
            self._cache.reject(msg.id, str(exc))
            self.get_logger().warning(f'rejected ObjectMesh {msg.id!r}: {exc}')
            return
        except Exception as exc:  # a bug: log it and keep subscribing
            self._cache.reject(msg.id, f'internal error: {type(exc).__name__}: {exc}')
            self.get_logger().error(
                f'ObjectMesh {msg.id!r}: internal error\n{traceback.format_exc()}')
            return
        evicted = self._cache.put(stored)
        self.get_logger().info(
            f'stored object {msg.id!r}: {stored.poly.n_vertices} vertices, '
            f'{stored.poly.n_faces} faces, frame {msg.header.frame_id!r}'
            + (f'; evicted {evicted!r}' if evicted is not None else ''))

    async def _on_compute(self, request, response):
        return await self._answer('compute_caging_sets', self._compute, request, response)

    async def _on_find(self, request, response):
        return await self._answer('find_immobilizing_grasps', self._find, request, response)

    async def _compute(self, request, response, config):
        stored = self._resolve(request.object_id, request.object, config)
        p1 = conversions.point_to_array(request.finger1)
        p2 = conversions.point_to_array(request.finger2)
        result = await self._run(self._pool.plan(
            stored.poly, p1, p2, time_limit=config.time_limit_or_none,
            all_tunnels=config.all_tunnels))
        header = self._header(stored, config)
        response.result = conversions.result_to_msg(result, header, stored.object_id, stored.poly)
        response.success = True
        response.message = _summary(result)
        poly = stored.poly
        self._publish([response.result], header, marker_builder.result_markers(
            result, header, poly.vertices, poly.faces, config.marker_scale))
        return stored.object_id

    async def _find(self, request, response, config):
        stored = self._resolve(request.object_id, request.object, config)
        ranked = await self._run(self._pool.find(
            stored.poly, request.max_results or None, time_limit=config.time_limit_or_none))
        response.grasps, response.max_openings = conversions.ranked_cages_to_msgs(
            ranked, stored.poly)
        response.success = True
        response.message = _find_summary(ranked)
        header = self._header(stored, config)
        results = [conversions.result_to_msg(r.result, header, stored.object_id, stored.poly)
                   for r in ranked]
        poly = stored.poly
        self._publish(results, header, marker_builder.caging_markers(
            header, poly.vertices, poly.faces,
            {marker_builder.NS_IMMOBILIZING: [r.grasp for r in ranked]}, config.marker_scale))
        return stored.object_id

    async def _answer(self, service, compute, request, response):
        """
        Run the coroutine ``compute`` for a service call; errors become a failed response.

        Domain errors (bad mesh, bad points, unknown id, time limit) and a
        dead worker process become ``success = False`` with the reason;
        anything else is a bug, logged with its traceback and reported as an
        internal error, so that the executor never unwinds and the node
        keeps serving.
        """
        config = self._config  # one snapshot for the whole request
        try:
            object_id = await compute(request, response, config)
        except (CagePlannerError, WorkerCrashedError) as exc:
            response.success = False
            response.message = _failure_message(exc, config)
            self.get_logger().warning(f'{service} failed: {response.message}')
            return response
        except Exception as exc:  # a bug: log it and keep serving
            response.success = False
            response.message = f'internal error (please report): {type(exc).__name__}: {exc}'
            self.get_logger().error(f'{service}: {response.message}\n{traceback.format_exc()}')
            return response
        self.get_logger().info(f'{service} {object_id!r}: {response.message}')
        return response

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
        """Stop the worker processes (running queries are abandoned), then destroy the node."""
        self._pool.shutdown(wait=False, terminate=True)
        return super().destroy_node()

    # -------------------------------------------------------------- helpers
    async def _run(self, query):
        """
        Await a pool query (a concurrent.futures.Future) without holding a thread.

        The rclpy Future is completed from the pool's thread, which then
        wakes the executor so that it resumes this coroutine.
        """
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

    def _resolve(self, object_id, inline, config):
        """Return the object a request names, with the current surface tolerance."""
        if object_id:
            stored = self._cache.get(object_id)
            tuned = stored.with_surface_tolerance(config.surface_tolerance)
            if tuned is not stored:
                self._cache.update(tuned)
            return tuned
        try:
            return build_object(inline, config.surface_tolerance)
        except MeshValidationError as exc:
            raise MeshValidationError(f'inline object (object_id is empty): {exc}') from exc

    def _header(self, stored, config):
        return Header(frame_id=stored.frame_id or config.default_frame,
                      stamp=self.get_clock().now().to_msg())

    def _publish(self, results, header, markers):
        """Publish result messages on caging_results and markers, replacing the old ones."""
        for result in results:
            self._result_pub.publish(result)
        with self._marker_lock:
            array, self._marker_keys = marker_builder.replace_markers(
                markers, self._marker_keys, header)
            self._marker_pub.publish(array)


def _failure_message(exc, config):
    """Word a domain error for the response message."""
    if isinstance(exc, SearchLimitError):
        return f'time limit exceeded (parameter time_limit = {config.time_limit:g} s): {exc}'
    if isinstance(exc, GraspRequestError):
        return f'invalid finger points: {exc}'
    if isinstance(exc, MeshValidationError):
        return f'invalid object mesh: {exc}'
    return str(exc)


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


def executor_threads():
    """Return the thread count of the MultiThreadedExecutor (>= MIN_EXECUTOR_THREADS)."""
    return max(MIN_EXECUTOR_THREADS, os.cpu_count() or 1)


def main(args=None):
    """Entry point of ``cage_planner_node``: spin the node until shut down."""
    rclpy.init(args=args)
    node = None
    try:
        node = CagePlannerNode()
        executor = MultiThreadedExecutor(num_threads=executor_threads())
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
