"""
A launch-free harness for the cage_planner node: the node and a client in one private Context.

The node is spun by a MultiThreadedExecutor in a background thread (as
``main`` does: ``hold_threads``, ``executor_threads(node)`` threads), the
client node by a SingleThreadedExecutor that the test drives
(``spin_until_future_complete``, :meth:`Harness.spin_until`).
Teardown (:meth:`Harness.close`) destroys everything.
"""

import itertools
import os
from pathlib import Path
import threading
import time

from cage_planner.ros.node import CagePlannerNode, executor_threads
from cage_planner_interfaces.action import PlanCage
from cage_planner_interfaces.msg import CagingResult, ObjectMesh
from cage_planner_interfaces.srv import ComputeCagingSets, FindImmobilizingGrasps
from diagnostic_msgs.msg import DiagnosticArray
import rclpy
from rclpy.action import ActionClient
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import MarkerArray

TIMEOUT_SEC = 20.0
ROOT = Path(__file__).resolve().parents[2]
LATCHED = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


class Harness:
    """
    The planner node, a client node and their executors in one Context.

    Contexts of one process share the DDS domain, so each harness puts its
    nodes in a namespace of its own: clients never reach another harness's
    node (names are relative: 'objects' resolves to '<namespace>/objects').
    """

    _count = itertools.count()

    def __init__(self, parameter_overrides=()):
        self.namespace = f'/test_node_{os.getpid()}_{next(self._count)}'
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = CagePlannerNode(context=self.context, namespace=self.namespace,
                                    parameter_overrides=list(parameter_overrides),
                                    hold_threads=True)
        self.server = MultiThreadedExecutor(num_threads=executor_threads(self.node),
                                            context=self.context)
        self.server.add_node(self.node)
        self.spinner = threading.Thread(target=self.server.spin, daemon=True)
        self.spinner.start()
        self.client_node = rclpy.create_node('cage_planner_test_client', context=self.context,
                                             namespace=self.namespace)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.client_node)
        self.objects = self.client_node.create_publisher(ObjectMesh, 'objects', LATCHED)
        self.marker_arrays, self.results = [], []
        self.client_node.create_subscription(MarkerArray, 'caging_markers',
                                             self.marker_arrays.append, LATCHED)
        self.client_node.create_subscription(CagingResult, 'caging_results',
                                             self.results.append, 10)
        self.compute = self.new_client(ComputeCagingSets, 'compute_caging_sets')
        self.find = self.new_client(FindImmobilizingGrasps, 'find_immobilizing_grasps')
        self.diagnostics = []  # every DiagnosticArray heard on /diagnostics (all nodes')
        self.client_node.create_subscription(DiagnosticArray, '/diagnostics',
                                             self.diagnostics.append, 10)
        self._plan_cage = None

    @property
    def plan_cage(self):
        """Return an ActionClient of the node's plan_cage action (made on first use)."""
        if self._plan_cage is None:
            self._plan_cage = ActionClient(self.client_node, PlanCage, 'plan_cage')
            assert self._plan_cage.wait_for_server(timeout_sec=TIMEOUT_SEC), \
                'plan_cage not available'
        return self._plan_cage

    def wait(self, future, timeout_sec=TIMEOUT_SEC):
        """Spin the client until ``future`` is done; return its result."""
        self.executor.spin_until_future_complete(future, timeout_sec=timeout_sec)
        assert future.done(), 'no answer within the time-out'
        return future.result()

    def new_client(self, srv_type, name):
        client = self.client_node.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=TIMEOUT_SEC), f'{name} not available'
        return client

    def call(self, client, request, timeout_sec=TIMEOUT_SEC):
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout_sec)
        assert future.done(), 'no response within the time-out'
        return future.result()

    def spin_until(self, predicate, timeout_sec=TIMEOUT_SEC):
        deadline = time.monotonic() + timeout_sec
        while not predicate():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.02)
        return True

    def publish(self, msg):
        self.objects.publish(msg)

    def publish_and_wait(self, msg):
        self.publish(msg)
        assert self.spin_until(lambda: self.node.has_object(msg.id)), f'{msg.id} not stored'

    def close(self):
        if self._plan_cage is not None:
            self._plan_cage.destroy()
        self.executor.shutdown()
        self.server.shutdown()
        self.spinner.join(timeout=10.0)
        self.client_node.destroy_node()
        self.node.destroy_node()
        self.context.try_shutdown()
