"""
The ROS 2 demo: the cage_planner node and a client in one process.

``cage-planner demo`` (and ``bash scripts/demo.sh``) runs :func:`run`:

1. starts :class:`~cage_planner.ros.node.CagePlannerNode` in its own
   ``rclpy`` context, spun by a MultiThreadedExecutor in a background thread;
2. publishes the bundled default object on ``objects`` (frame
   ``default_frame``);
3. calls ``compute_caging_sets`` through a real rclpy client with the
   object's demo grasp, turns the response's CagingResult into the core's
   JSON form once (:func:`~cage_planner.ros.conversions.result_msg_to_dict`)
   and prints it with the CLI's formatter (:mod:`cage_planner.app.report`);
4. receives the MarkerArray on ``caging_markers`` and the CagingResult on
   ``caging_results`` with subscribers of its own and prints what came;
5. saves the paper's Fig. 3 (closed list) from that JSON form;
6. shuts everything down.

Discovery is kept on loopback (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``)
unless the environment says otherwise.
"""

import argparse
import os
import sys
import threading
import time
from types import SimpleNamespace

import numpy as np

DEFAULT_PLOT = 'out/closed_list.png'
TIMEOUT_SEC = 60.0


def run(plot=DEFAULT_PLOT, object_name=None, timeout_sec=TIMEOUT_SEC, out=None):
    """
    Run the demo; return the exit status (0 on success).

    Parameters
    ----------
    plot : path-like or None
        Where to write Fig. 3 (None: no plot).
    object_name : str, optional
        A bundled mesh (default: ``bundled_meshes.default_name()``).
    timeout_sec : float
        Bound on each wait (object stored, service answer, markers).
    out : file, optional
        Where to print (default: sys.stdout).

    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    # ROS is imported only now, after the environment is set.
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor

    from .node import CagePlannerNode, executor_threads

    out = sys.stdout if out is None else out
    context = Context()
    rclpy.init(context=context)
    node = client = None
    server = MultiThreadedExecutor(num_threads=executor_threads(), context=context)
    spinner = threading.Thread(target=server.spin, name='cage_planner_executor', daemon=True)
    try:
        node = CagePlannerNode(context=context)
        server.add_node(node)
        spinner.start()
        client = rclpy.create_node('cage_planner_demo', context=context)
        local = SingleThreadedExecutor(context=context)
        local.add_node(client)
        try:
            return _demo(node, client, local, plot, object_name, timeout_sec, out)
        finally:
            local.shutdown()
    finally:
        server.shutdown()
        if spinner.is_alive():
            spinner.join(timeout=5.0)
        for each in (client, node):
            if each is not None:
                each.destroy_node()
        context.try_shutdown()


def _demo(node, client, executor, plot, object_name, timeout_sec, out):
    from cage_planner_interfaces.msg import CagingResult, ObjectMesh
    from cage_planner_interfaces.srv import ComputeCagingSets
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Header
    from visualization_msgs.msg import MarkerArray

    from . import conversions
    from ..app.report import format_result
    from ..objects import bundled as bundled_meshes
    from .markers import count_by_namespace, NAMESPACES

    name = object_name or bundled_meshes.default_name()
    mesh = bundled_meshes.load(name)
    frame = node.config.default_frame
    latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    marker_arrays, results = [], []
    client.create_subscription(MarkerArray, 'caging_markers', marker_arrays.append, latched)
    client.create_subscription(CagingResult, 'caging_results', results.append, 10)
    objects = client.create_publisher(ObjectMesh, 'objects', latched)
    service = client.create_client(ComputeCagingSets, 'compute_caging_sets')

    if not service.wait_for_service(timeout_sec=timeout_sec):
        print('cage-planner demo: compute_caging_sets did not come up', file=sys.stderr)
        return 1
    objects.publish(conversions.arrays_to_mesh_msg(
        mesh.vertices, mesh.faces, Header(frame_id=frame), name))
    if not _wait(lambda: node.has_object(name), executor, timeout_sec):
        print(f"cage-planner demo: the node did not store {name!r} from 'objects'",
              file=sys.stderr)
        return 1
    print(f'object: {name} ({len(mesh.vertices)} vertices, {len(mesh.faces)} faces), '
          f"published on 'objects' in frame {frame!r}", file=out)

    p1, p2 = bundled_meshes.BUNDLED[name].demo_grasp
    request = ComputeCagingSets.Request(
        object_id=name, finger1=conversions.array_to_point(p1),
        finger2=conversions.array_to_point(p2))
    future = service.call_async(request)
    executor.spin_until_future_complete(future, timeout_sec=timeout_sec)
    if not future.done():
        print('cage-planner demo: no answer from compute_caging_sets', file=sys.stderr)
        return 1
    response = future.result()
    if not response.success:
        print(f'cage-planner demo: compute_caging_sets failed: {response.message}',
              file=sys.stderr)
        return 1
    print(f'compute_caging_sets: {response.message}', file=out)
    data = conversions.result_msg_to_dict(response.result)
    print(format_result(data), file=out)

    if not _wait(lambda: marker_arrays and results, executor, timeout_sec):
        print('cage-planner demo: caging_markers / caging_results not received',
              file=sys.stderr)
        return 1
    counts = count_by_namespace(marker_arrays[-1])
    summary = ', '.join(f'{ns} {counts.get(ns, (0, 0))[0]}' for ns in NAMESPACES)
    frames = sorted({m.header.frame_id for m in marker_arrays[-1].markers})
    print(f"markers received on 'caging_markers': {summary} (frame "
          + ', '.join(frames) + ')', file=out)
    last = results[-1]
    print(f"result received on 'caging_results': object_id {last.object_id!r}, caged "
          f'{last.caged}, {len(last.closed_list_openings)} closed-list openings', file=out)
    if plot:
        from ..app.plotting import plot_closed_list
        path = plot_closed_list(plot_data(data), plot, title=f'{name} (from the ROS response)')
        print(f'plot: {path}', file=out)
    return 0


def _wait(predicate, executor, timeout_sec):
    """Spin ``executor`` until ``predicate()`` holds; False on time-out."""
    deadline = time.monotonic() + timeout_sec
    while not predicate():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.05)
    return True


def plot_data(data):
    """
    Build what ``plot_closed_list`` reads from a result in its JSON form.

    Field for field (the step marks are the core's, carried by the message):
    ``plot_closed_list`` takes the core's attribute names.
    """
    from ..app.report import caging_sets

    sets = [SimpleNamespace(sigma=s['sigma']) for _, s in caging_sets(data)]
    return SimpleNamespace(
        closed_list_openings=np.asarray(data['closed_list_openings'], dtype=np.float64),
        minima_steps=list(data['immobilizing_steps']),
        puncture_steps=list(data['puncture_steps']),
        escape=data['escape'], initial=sets[0] if sets else None, intermediate=sets[1:-1],
        maximal=sets[-1] if sets else None)


def main(argv=None):
    """``python -m cage_planner.ros.demo [--plot FILE.png]``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--plot', default=DEFAULT_PLOT, metavar='FILE.png')
    args = parser.parse_args(argv)
    return run(plot=args.plot)


if __name__ == '__main__':
    sys.exit(main())
