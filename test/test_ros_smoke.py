"""Smoke test of the ROS 2 installation: publish and receive in one process."""
import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import String

TIMEOUT_SEC = 10.0


@pytest.fixture
def ros_context(monkeypatch):
    # These machines allow traffic only on loopback (shared/ROS_WHEELS.md).
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        context.try_shutdown()


def test_publish_and_receive_string(ros_context):
    node = rclpy.create_node('cage_planner_smoke', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    received = []
    try:
        node.create_subscription(String, 'smoke_chatter', received.append, 10)
        publisher = node.create_publisher(String, 'smoke_chatter', 10)
        deadline = time.monotonic() + TIMEOUT_SEC
        while not received and time.monotonic() < deadline:
            publisher.publish(String(data='hello cage'))
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.shutdown()
        node.destroy_node()
    assert received, f'no message received within {TIMEOUT_SEC} s'
    assert received[0].data == 'hello cage'
    assert ros_context.ok()
