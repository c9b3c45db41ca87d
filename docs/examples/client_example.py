#!/usr/bin/env python3
"""
Call the cage_planner node from another node (rclpy client example).

Run it beside a running ``cage_planner_node``::

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST python docs/examples/client_example.py

It publishes a bundled object on ``objects`` (reliable, transient-local, the
QoS the node subscribes with), asks ``compute_caging_sets`` for the object's
demo grasp by id (retrying while the node has not stored the object yet) and
``find_immobilizing_grasps`` for the best grasps, and prints the answers.
Replace the bundled mesh by your own vertices and triangles, in metres, in
the frame you name in the header.
"""

import sys
import time

from cage_planner_interfaces.msg import ObjectMesh
from cage_planner_interfaces.srv import ComputeCagingSets, FindImmobilizingGrasps
from geometry_msgs.msg import Point
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from shape_msgs.msg import Mesh, MeshTriangle

OBJECTS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


class CagingClient:
    """Publishes objects and calls the cage_planner services from ``node``."""

    def __init__(self, node, executor):
        self.node = node
        self.executor = executor
        self.objects = node.create_publisher(ObjectMesh, 'objects', OBJECTS_QOS)
        self.compute = node.create_client(ComputeCagingSets, 'compute_caging_sets')
        self.find = node.create_client(FindImmobilizingGrasps, 'find_immobilizing_grasps')

    def publish_object(self, object_id, vertices, triangles, frame_id):
        """Send a mesh (vertices (n, 3) metres, triangles (m, 3) indices)."""
        msg = ObjectMesh(id=object_id)
        msg.header.frame_id = frame_id
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.mesh = Mesh(
            vertices=[Point(x=float(x), y=float(y), z=float(z)) for x, y, z in vertices],
            triangles=[MeshTriangle(vertex_indices=[int(i) for i in t]) for t in triangles])
        self.objects.publish(msg)

    def call(self, client, request, timeout_sec=30.0):
        """Call a service and wait for the answer (None on time-out)."""
        if not client.wait_for_service(timeout_sec=timeout_sec):
            return None
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout_sec)
        return future.result() if future.done() else None

    def caging_sets(self, object_id, finger1, finger2, timeout_sec=30.0):
        """
        Call ComputeCagingSets for an object sent on ``objects``.

        The topic and the service are independent: right after publishing,
        the node may not have stored the object yet, so an "unknown
        object_id" answer is retried until ``timeout_sec``.
        """
        request = ComputeCagingSets.Request(
            object_id=object_id, finger1=Point(x=finger1[0], y=finger1[1], z=finger1[2]),
            finger2=Point(x=finger2[0], y=finger2[1], z=finger2[2]))
        deadline = time.monotonic() + timeout_sec
        while True:
            response = self.call(self.compute, request, timeout_sec)
            unknown = (response is not None and not response.success
                       and response.message.startswith('unknown object_id'))
            if not unknown or time.monotonic() > deadline:
                return response
            self.executor.spin_once(timeout_sec=0.1)

    def immobilizing_grasps(self, object_id, max_results=5, timeout_sec=60.0):
        """Call FindImmobilizingGrasps for a stored object, best first."""
        request = FindImmobilizingGrasps.Request(object_id=object_id, max_results=max_results)
        return self.call(self.find, request, timeout_sec)


def run(context=None, object_name='crossed_grooves', frame_id='world', namespace=None,
        out=sys.stdout):
    """
    Publish a bundled object, query both services, print; return the answers.

    ``context`` is an initialised rclpy Context (default: the global one,
    which :func:`main` initialises); ``namespace`` the planner node's
    namespace (default: the root, as ``cage_planner_node`` runs).
    """
    from cage_planner.objects import bundled as bundled_meshes  # only for the example object

    node = rclpy.create_node('cage_planner_client_example', context=context,
                             namespace=namespace)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        client = CagingClient(node, executor)
        mesh = bundled_meshes.load(object_name)
        client.publish_object(object_name, mesh.vertices, mesh.faces, frame_id)
        finger1, finger2 = bundled_meshes.BUNDLED[object_name].demo_grasp

        sets = client.caging_sets(object_name, finger1, finger2)
        if sets is None:
            print('compute_caging_sets: no answer', file=out)
        else:
            print(f'compute_caging_sets: success={sets.success}: {sets.message}', file=out)
            result = sets.result
            if sets.success and result.caged:
                print(f'  sigma_0 = {result.grasp.opening:.4f} m, '
                      f'sigma_max = {result.maximal.max_opening:.4f} m '
                      f'(frame {result.header.frame_id})', file=out)

        grasps = client.immobilizing_grasps(object_name, max_results=3)
        if grasps is None:
            print('find_immobilizing_grasps: no answer', file=out)
        else:
            print(f'find_immobilizing_grasps: success={grasps.success}: {grasps.message}',
                  file=out)
            for pair, max_opening in zip(grasps.grasps, grasps.max_openings):
                print(f'  {pair.contact_type}: opening {pair.opening:.4f} m, caged up to '
                      f'{max_opening:.4f} m', file=out)
        return sets, grasps
    finally:
        executor.shutdown()
        node.destroy_node()


def main(args=None):
    """Stand-alone use against a running cage_planner node."""
    rclpy.init(args=args)
    try:
        sets, grasps = run()
        return 0 if sets is not None and sets.success else 1
    except KeyboardInterrupt:
        return 130
    finally:
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
