"""pytest configuration shared by test/ (helpers live in the package test/support/).

The node, pool and action tests time their searches against limits and
cancels (a search of over ten seconds must run into a 2 s limit, a goal be
cancelled mid-search), with durations measured on the reference engine. So
the session runs the plain-Python search unless CAGE_PLANNER_ENGINE says
otherwise; set here, before any worker forkserver starts, it reaches the
workers too. The compiled engine is compared with it bit for bit in
test/test_engines.py, which chooses its engines explicitly.
"""

import os

os.environ.setdefault('CAGE_PLANNER_ENGINE', 'python')
