"""
Benchmark of the node's responsiveness while a long query runs.

Starts the cage_planner node in-process (a MultiThreadedExecutor in a
thread, as ``main`` does), sends one long ``compute_caging_sets`` request
(``families.worst_case`` at 3,000 faces, a search that runs into its time
limit; a subdivided pocket_block no longer is one: the object pipeline's
flatten step turns it back into the 32-face block), and while it runs
publishes small objects on ``objects`` one after the other, recording for
each the time from ``publish`` to the object being stored (the subscription
callback done). It also times a short request sent during the long one.

Two configurations in the same run:

* ``worker_processes = 0`` (baseline): queries in threads of the node's
  process, sharing its GIL with every callback;
* ``worker_processes = 2``: queries in worker processes (the default).

Usage::

    .venv/bin/python bench/bench_node_latency.py [--seconds 4] [--json FILE]

Prints per configuration: mesh size, probes stored during the long query,
publish-to-stored latency (median, 95th percentile, max, ms), the short
request's round trip (ms), the long query's outcome and wall time, and the
process's peak resident memory. Wall-clock figures of one run: run it on an
idle machine.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import resource
import statistics
import sys
import threading
import time

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cage_planner.objects import bundled as bundled_meshes, families  # noqa: E402
from cage_planner.ros import conversions  # noqa: E402
from cage_planner.ros.node import CagePlannerNode, executor_threads  # noqa: E402
from cage_planner_interfaces.msg import ObjectMesh  # noqa: E402
from cage_planner_interfaces.srv import ComputeCagingSets  # noqa: E402
import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

LONG_FACES = 3000
SHORT = 'crossed_grooves'
LATCHED = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def mesh_msg(mesh, object_id):
    return conversions.arrays_to_mesh_msg(mesh.vertices, mesh.faces, Header(frame_id='world'),
                                          object_id)


def request(name, object_id, grasp=None):
    p1, p2 = bundled_meshes.BUNDLED[name].demo_grasp if grasp is None else grasp
    return ComputeCagingSets.Request(object_id=object_id, finger1=conversions.array_to_point(p1),
                                     finger2=conversions.array_to_point(p2))


def spin_until(executor, predicate, timeout=60.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError('the node did not answer in time')
        executor.spin_once(timeout_sec=0.005)


def measure(worker_processes, seconds):
    """Run the scenario once; return its figures (a dict)."""
    context = Context()
    rclpy.init(context=context)
    namespace = f'/bench_latency_{os.getpid()}_{worker_processes}'
    node = CagePlannerNode(context=context, namespace=namespace, parameter_overrides=[
        Parameter('worker_processes', value=worker_processes),
        Parameter('time_limit', value=float(seconds))])
    server = MultiThreadedExecutor(num_threads=executor_threads(), context=context)
    server.add_node(node)
    spinner = threading.Thread(target=server.spin, daemon=True)
    spinner.start()
    client_node = rclpy.create_node('bench_client', context=context, namespace=namespace)
    client = SingleThreadedExecutor(context=context)
    client.add_node(client_node)
    objects = client_node.create_publisher(ObjectMesh, 'objects', LATCHED)
    compute = client_node.create_client(ComputeCagingSets, 'compute_caging_sets')
    try:
        assert compute.wait_for_service(timeout_sec=30.0)
        big, long_grasp = families.worst_case(LONG_FACES)
        objects.publish(mesh_msg(big, 'big'))
        objects.publish(mesh_msg(bundled_meshes.load(SHORT), SHORT))
        spin_until(client, lambda: node.has_object('big') and node.has_object(SHORT))
        warm = compute.call_async(request(SHORT, SHORT))  # matches DDS endpoints first
        spin_until(client, warm.done)

        started = time.monotonic()
        long_query = compute.call_async(request(SHORT, 'big', long_grasp))
        time.sleep(0.2)
        short_started = time.monotonic()
        short_query = compute.call_async(request(SHORT, SHORT))
        spin_until(client, short_query.done)
        short_ms = 1e3 * (time.monotonic() - short_started)
        probe_mesh = bundled_meshes.load(SHORT)
        latencies = []
        while not long_query.done():
            probe = mesh_msg(probe_mesh, f'probe_{len(latencies)}')
            sent = time.monotonic()
            objects.publish(probe)
            spin_until(client, lambda: long_query.done() or node.has_object(probe.id))
            if node.has_object(probe.id) and not long_query.done():
                latencies.append(1e3 * (time.monotonic() - sent))
        long_seconds = time.monotonic() - started
        message = long_query.result().message
    finally:
        client.shutdown()
        server.shutdown()
        spinner.join(timeout=10.0)
        client_node.destroy_node()
        node.destroy_node()
        context.try_shutdown()
    latencies.sort()
    return {
        'worker_processes': worker_processes, 'faces': len(big.faces),
        'probes_stored': len(latencies),
        'latency_ms_median': statistics.median(latencies) if latencies else None,
        'latency_ms_p95': latencies[int(0.95 * (len(latencies) - 1))] if latencies else None,
        'latency_ms_max': latencies[-1] if latencies else None,
        'short_request_ms': short_ms, 'long_query_s': long_seconds,
        'long_query': message.split(':')[0],
        'peak_rss_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--seconds', type=float, default=4.0,
                        help='time_limit of the long query (default 4 s)')
    parser.add_argument('--json', type=Path, help='also write the figures to this file')
    args = parser.parse_args(argv)
    rows = [measure(0, args.seconds), measure(2, args.seconds)]
    header = (f"{'worker_processes':>16} {'faces':>6} {'probes':>6} {'median_ms':>9} "
              f"{'p95_ms':>8} {'max_ms':>8} {'short_ms':>8} {'long_s':>6}  long query")
    print(header)
    for row in rows:
        print(f"{row['worker_processes']:>16} {row['faces']:>6} {row['probes_stored']:>6} "
              f"{_ms(row['latency_ms_median']):>9} {_ms(row['latency_ms_p95']):>8} "
              f"{_ms(row['latency_ms_max']):>8} {row['short_request_ms']:>8.1f} "
              f"{row['long_query_s']:>6.2f}  {row['long_query']}")
    base, new = rows
    if base['latency_ms_max'] and new['latency_ms_max']:
        print(f"max latency: {base['latency_ms_max']:.0f} ms in threads, "
              f"{new['latency_ms_max']:.0f} ms with worker processes "
              f"({base['latency_ms_max'] / new['latency_ms_max']:.0f}x lower); "
              f"peak RSS of this process {rows[-1]['peak_rss_mb']:.0f} MB")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


def _ms(value):
    return '-' if value is None else f'{value:.1f}'


if __name__ == '__main__':
    sys.exit(main())
