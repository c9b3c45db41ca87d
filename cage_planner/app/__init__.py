"""
The application layer: the command line, the worker-process pool, plots.

Built on :mod:`cage_planner.core` and :mod:`cage_planner.objects`; no ROS
import (the CLI's ``demo`` command imports the ROS layer on that path only).
"""
