"""
cage_planner: two-finger squeezing cages of 3D polyhedra by contact-space search.

The ROS-independent caging core lives in :mod:`cage_planner.core`; the ROS 2
layer (node, message conversions) sits beside it and is the only place that
imports ``rclpy``. Importing this package imports nothing from ROS.
"""

__version__ = '0.1.0'
