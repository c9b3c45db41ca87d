"""
The ROS 2 layer: the node, its parameters, message conversions, markers, the demo.

The only package that imports ``rclpy`` and the message packages. Callbacks
convert messages to core types, hand the query to the worker pool of
:mod:`cage_planner.app.compute_pool`, and convert the result back.
"""
