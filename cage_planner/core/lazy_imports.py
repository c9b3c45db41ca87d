"""
Names of heavy modules that are imported on first use, not at import time.

A module that needs scipy or trimesh in some of its functions only binds
them here at module level and keeps its code as it reads: ``trimesh =
lazy_module('trimesh')`` then ``trimesh.Trimesh(...)``, ``coo_matrix =
lazy_function('scipy.sparse', 'coo_matrix')`` then ``coo_matrix(...)``.
The import happens at the first attribute access or call, so a process that
never reaches those functions (``cage-planner solve`` on a valid mesh)
does not pay scipy's and trimesh's import (0.5 to 1.5 s; README,
performance). Nothing is put in :data:`sys.modules` before the real import.
"""

from __future__ import annotations

import importlib


class LazyModule:
    """
    A module imported on first attribute access.

    Parameters
    ----------
    name : str
        Absolute module name, e.g. ``'trimesh'``.

    """

    def __init__(self, name: str):
        self.__dict__['_name'] = name

    def __getattr__(self, attribute: str):
        """Import the module (once: :func:`importlib.import_module` caches it), get a name."""
        return getattr(importlib.import_module(self.__dict__['_name']), attribute)

    def __repr__(self) -> str:
        """Say which module this stands for."""
        return f'<lazy module {self.__dict__["_name"]!r}>'


def lazy_module(name: str) -> LazyModule:
    """Return a stand-in for module ``name`` that imports it on first attribute access."""
    return LazyModule(name)


def lazy_function(module: str, name: str):
    """Return a callable that imports ``module`` on first call and calls its ``name``."""
    def call(*args, **kwargs):
        return getattr(importlib.import_module(module), name)(*args, **kwargs)

    call.__name__ = call.__qualname__ = name
    call.__doc__ = f'``{module}.{name}``, imported on first call.'
    return call
