"""
The caging core: ROS-independent (numpy, scipy, trimesh only).

Typical use::

    from cage_planner.core import Polyhedron, plan_cage
    poly = Polyhedron.load("part.stl")
    result = plan_cage(poly, p1, p2)
    result.maximal.sigma          # sigma_max, metres

One module per idea: :mod:`polyhedron` (mesh model and validation),
:mod:`critical_points` (graph nodes, closed forms), :mod:`caging_graph`
(lazy adjacency), :mod:`search` (best-first search), :mod:`analysis`
(closed-list analysis), :mod:`squeeze` (request -> v0), :mod:`planner`
(the pipeline and its result), :mod:`immobilizing` (enumerate and rank
immobilizing grasps), :mod:`classification` (Theorem 1) and :mod:`tunnels`
(tunnel curves at false immobilizing grasps, Section IX.E);
:mod:`object_pipeline` turns a user's multi-piece, seamed, unit-odd mesh
(or URDF, :mod:`urdf`) into the closed polyhedra to plan on.

Importing the core loads numpy only: trimesh and scipy load on first use
(a mesh file read, a ray cast, a validation), and :mod:`object_pipeline`
(which needs both) on first access to one of its names here (PEP 562), so
a worker process that plans on arrays starts fast (README, performance).
"""

import importlib

from .caging_graph import CagingGraph
from .classification import classify, classify_node, NodeClass
from .critical_points import count_nodes, evaluate_pairs
from .exceptions import CagePlannerError, GraspRequestError, MeshValidationError, SearchLimitError
from .immobilizing import find_immobilizing_grasps, RankedCage, RankedCages
from .planner import CagingResult, CagingSet, Grasp, plan_cage, plan_cage_at_node
from .polyhedron import Polyhedron
from .search import best_first_search
from .tolerances import TOL, Tolerances
from .tunnels import Tunnel

__all__ = [
    'CagePlannerError', 'CagingGraph', 'CagingResult', 'CagingSet', 'Grasp',
    'GraspRequestError', 'MeshValidationError', 'NodeClass', 'PipelineReport', 'Polyhedron',
    'PreparedObject', 'RankedCage', 'RankedCages', 'StepReport', 'prepare_mesh_file',
    'prepare_object',
    'SearchLimitError', 'TOL', 'Tolerances', 'Tunnel', 'best_first_search', 'classify',
    'classify_node', 'count_nodes', 'evaluate_pairs', 'find_immobilizing_grasps',
    'plan_cage', 'plan_cage_at_node',
]

#: Names re-exported from :mod:`object_pipeline`, imported on first access.
_LAZY = {name: 'object_pipeline' for name in (
    'PipelineReport', 'prepare_mesh_file', 'prepare_object', 'PreparedObject', 'StepReport')}


def __getattr__(name):
    """Import a lazily re-exported name (PEP 562) on first access."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(importlib.import_module(f'.{module}', __name__), name)
    globals()[name] = value
    return value
