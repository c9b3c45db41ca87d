"""
What the compute pool's forkserver imports before it forks any worker.

A worker forked from it starts with everything a query uses already
imported, so the first query pays no import (README, performance): the
core and the pool (for the job functions), scipy's sparse graphs and
k-d tree and rtree (mesh validation, the object pipeline), trimesh and its
ray casts (tunnel curves), and, when numba's cache holds them, the compiled
search kernels (:func:`cage_planner.core.search.load_cached_kernels`; not
under ``CAGE_PLANNER_ENGINE=python``, which never runs them). A piece that
fails to import is skipped: the worker imports it where it is used, as
without this module. Importing this module does all that: only the
forkserver imports it (``compute_pool.PRELOAD``).
"""

import importlib
import os

#: Imported in this order; each one's failure is skipped.
MODULES = ('cage_planner.core', 'cage_planner.app.compute_pool', 'scipy.sparse',
           'scipy.sparse.csgraph', 'scipy.spatial', 'rtree.index', 'trimesh',
           'trimesh.ray.ray_triangle')


def preload() -> dict:
    """Import :data:`MODULES` and load the cached kernels; return what was loaded."""
    done = {}
    for name in MODULES:
        try:
            importlib.import_module(name)
            done[name] = True
        except Exception:  # noqa: B902  a broken optional piece must not stop the forkserver
            done[name] = False
    done['kernels'] = False
    if os.environ.get('CAGE_PLANNER_ENGINE', 'auto') != 'python':
        try:
            from cage_planner.core.search import load_cached_kernels
            done['kernels'] = load_cached_kernels()
        except Exception:  # noqa: B902  likewise: the worker falls back to the lazy path
            pass
    return done


#: What :func:`preload` did in this process (the forkserver, and by fork its workers).
PRELOADED = preload()
