"""
Parameters of the cage_planner node, declared in one place.

:data:`PARAMETERS` lists every parameter with its type, range, description
and whether it may change at run time; :func:`declare_parameters` declares
them on a node with ParameterDescriptors, :func:`validate_parameter` checks a
run-time change, and :class:`NodeConfig` is the frozen snapshot the node's
callbacks read (one attribute read per request, so a change never takes
effect in the middle of one).

Defaults come from ``config/cage_planner.yaml`` (:func:`load_defaults`): the
source tree's copy when present, else the installed one in the package's
share directory; node parameter overrides (``--ros-args --params-file``,
``parameter_overrides=``) take precedence over both.

This module imports only ``rcl_interfaces`` messages (no ``rclpy``), so the
defaults and the validation are testable without ``rclpy.init``.
"""

from dataclasses import dataclass, fields, replace
import math
from pathlib import Path

from rcl_interfaces.msg import FloatingPointRange, IntegerRange
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
import yaml

from ..core.tolerances import TOL

NODE_NAME = 'cage_planner'
CONFIG_FILE = 'cage_planner.yaml'


@dataclass(frozen=True)
class NodeConfig:
    """
    The node's parameters, as one immutable value.

    Attributes
    ----------
    surface_tolerance : float
        A requested finger point counts as on the surface within
        ``surface_tolerance`` times the object's size (``Polyhedron.scale``).
    cache_size : int
        Objects kept by id (least recently used evicted beyond).
    time_limit : float
        Seconds allowed for one request from its arrival (queue wait,
        validation and search); 0 disables the limit.
    marker_scale : float
        Metres: sphere diameter of the finger markers (lines are a quarter
        of it wide), absolute, not relative to the object.
    qos_depth : int
        History depth of the ``objects`` subscription and of
        ``caging_results``.
    default_frame : str
        frame_id used when an ObjectMesh carries none.
    all_tunnels : bool
        compute_caging_sets finds every false immobilizing grasp first
        (``plan_cage(all_tunnels=True)``: O(n^2) more work), so tunnel curves
        serve the search from both ends.
    worker_processes : int
        Processes that run queries (:mod:`cage_planner.app.compute_pool`);
        0 runs them in threads of the node's process (GIL-shared).
    min_cage_depth : float
        Metres: a cage shallower (``sigma_max - sigma_0``) than this is
        reported shallow (the action's result) and left out of
        ``find_immobilizing_grasps``; 0 means the core's relative default,
        ``Tolerances.min_depth`` (1e-4) of the object's bounding-box
        diagonal. See :func:`min_depth_metres`.

    """

    surface_tolerance: float = 1.0e-6
    cache_size: int = 16
    time_limit: float = 30.0
    marker_scale: float = 0.01
    qos_depth: int = 10
    default_frame: str = 'world'
    all_tunnels: bool = False
    worker_processes: int = 2
    min_cage_depth: float = 0.0

    @property
    def time_limit_or_none(self):
        """Return ``time_limit`` for the core: None when the limit is disabled (0)."""
        return self.time_limit if self.time_limit > 0.0 else None


@dataclass(frozen=True)
class ParameterSpec:
    """One declared parameter: its type, description, range, mutability."""

    name: str
    param_type: int
    description: str
    read_only: bool = False
    low: float = None
    high: float = None

    def descriptor(self):
        """Return the ParameterDescriptor declared on the node."""
        descriptor = ParameterDescriptor(
            name=self.name, type=self.param_type, description=self.description,
            read_only=self.read_only)
        if self.param_type == ParameterType.PARAMETER_DOUBLE and self.low is not None:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(self.low), to_value=float(self.high), step=0.0)]
        elif self.param_type == ParameterType.PARAMETER_INTEGER and self.low is not None:
            descriptor.integer_range = [
                IntegerRange(from_value=int(self.low), to_value=int(self.high), step=1)]
        return descriptor


_DOUBLE = ParameterType.PARAMETER_DOUBLE
_INTEGER = ParameterType.PARAMETER_INTEGER
_STRING = ParameterType.PARAMETER_STRING
_BOOL = ParameterType.PARAMETER_BOOL

#: Every parameter of the node; the order is the order of declaration.
PARAMETERS = (
    ParameterSpec(
        'surface_tolerance', _DOUBLE,
        'A requested finger point is on the surface when within this fraction of the '
        "object's size (dimensionless). Applies to the next request.",
        low=1.0e-12, high=1.0e-2),
    ParameterSpec(
        'cache_size', _INTEGER,
        'Objects (validated meshes) kept by id; the least recently used is evicted beyond.',
        read_only=True, low=1, high=4096),
    ParameterSpec(
        'time_limit', _DOUBLE,
        'Seconds allowed for one request from its arrival (the wait for a worker, the '
        "mesh's validation and the search included); 0 disables the limit. The node answers "
        '"time limit exceeded" at the limit and replaces a worker still computing.',
        low=0.0, high=86400.0),
    ParameterSpec(
        'marker_scale', _DOUBLE,
        'Metres (absolute): diameter of the finger spheres on caging_markers; grasp lines '
        'are a quarter of it wide.',
        low=1.0e-6, high=10.0),
    ParameterSpec(
        'qos_depth', _INTEGER,
        'History depth (KEEP_LAST) of the objects subscription and of caging_results.',
        read_only=True, low=1, high=10000),
    ParameterSpec(
        'default_frame', _STRING,
        'frame_id of results and markers for an ObjectMesh whose header has none.'),
    ParameterSpec(
        'all_tunnels', _BOOL,
        'compute_caging_sets: find every false immobilizing grasp of the object first '
        '(O(n^2) more work) so tunnel curves are usable from both ends; false adds a '
        'tunnel where the search meets its false minimum.'),
    ParameterSpec(
        'worker_processes', _INTEGER,
        'Processes that run queries in parallel (more requests wait in a queue); 0 runs '
        "them in threads of the node's process, where a search slows the node's callbacks.",
        read_only=True, low=0, high=256),
    ParameterSpec(
        'min_cage_depth', _DOUBLE,
        'a cage shallower (sigma_max - sigma_0) than this many metres is not a cage to rely '
        'on: shallow in the action result, left out of find_immobilizing_grasps; 0: the '
        "relative default, 1e-4 of the object's size (m).",
        low=0.0, high=100.0),
)

#: The action's encoding of "use the node's parameter" for all_tunnels
#: (PlanCage.Goal.ALL_TUNNELS_NODE_DEFAULT; numbers: negative or NaN).
ALL_TUNNELS_NODE_DEFAULT = -1

SPECS = {spec.name: spec for spec in PARAMETERS}


def config_path():
    """
    Find ``cage_planner.yaml``: the source tree's, else the installed one.

    Returns None when neither exists.
    """
    source = Path(__file__).resolve().parents[2] / 'config' / CONFIG_FILE
    if source.is_file():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory
        share = Path(get_package_share_directory(NODE_NAME)) / CONFIG_FILE
    except (ImportError, LookupError, ValueError, OSError):
        return None
    return share if share.is_file() else None


def load_defaults(path=None):
    """
    Load the NodeConfig holding the parameter file's values.

    Parameters
    ----------
    path : path-like, optional
        A ROS 2 parameter file; default :func:`config_path`. Without any
        file the dataclass defaults (equal to the shipped file) are used.

    Raises
    ------
    ValueError
        The file names an unknown parameter or a value out of range.

    """
    path = config_path() if path is None else Path(path)
    if path is None:
        return NodeConfig()
    with open(path) as stream:
        data = yaml.safe_load(stream) or {}
    params = data.get(NODE_NAME, {}).get('ros__parameters', {})
    unknown = sorted(set(params) - set(SPECS))
    if unknown:
        raise ValueError(f'{path}: unknown parameter(s) {", ".join(unknown)}')
    values = {}
    for name, value in params.items():
        is_int = isinstance(value, int) and not isinstance(value, bool)
        if SPECS[name].param_type == _DOUBLE and is_int:
            value = float(value)
        problem = validate_parameter(name, value)
        if problem is not None:
            raise ValueError(f'{path}: {problem}')
        values[name] = value
    return replace(NodeConfig(), **values)


def declare_parameters(node, defaults):
    """
    Declare every parameter on ``node`` and return the resulting NodeConfig.

    ``defaults`` (a NodeConfig) gives the default values; overrides given to
    the node win. rclpy checks types and ranges of overrides at declaration.
    """
    node.declare_parameters('', [
        (spec.name, getattr(defaults, spec.name), spec.descriptor()) for spec in PARAMETERS])
    return config_from_values(
        {spec.name: node.get_parameter(spec.name).value for spec in PARAMETERS})


def config_from_values(values, base=None):
    """Build a NodeConfig from ``{name: value}``; absent names keep ``base``'s values."""
    base = NodeConfig() if base is None else base
    known = {f.name for f in fields(NodeConfig)}
    return replace(base, **{k: v for k, v in values.items() if k in known})


def validate_parameter(name, value):
    """
    Check ``name = value``: None when acceptable, else the reason it is not.

    Checks type and range (as the descriptor does) and the node's own rules:
    a non-empty frame, finite numbers.
    """
    spec = SPECS.get(name)
    if spec is None:
        return f'unknown parameter {name!r}'
    if spec.param_type == _DOUBLE:
        if isinstance(value, bool) or not isinstance(value, float):
            return f'{name} must be a double, got {value!r}'
        if not math.isfinite(value) or not spec.low <= value <= spec.high:
            return f'{name} must be in [{spec.low:g}, {spec.high:g}], got {value!r}'
    elif spec.param_type == _INTEGER:
        if isinstance(value, bool) or not isinstance(value, int):
            return f'{name} must be an integer, got {value!r}'
        if not spec.low <= value <= spec.high:
            return f'{name} must be in [{spec.low}, {spec.high}], got {value}'
    elif spec.param_type == _BOOL:
        if not isinstance(value, bool):
            return f'{name} must be a boolean, got {value!r}'
    elif spec.param_type == _STRING:
        if not isinstance(value, str):
            return f'{name} must be a string, got {value!r}'
        if name == 'default_frame' and not value.strip():
            return 'default_frame must not be empty'
    return None


def goal_config(config, time_limit, min_cage_depth, all_tunnels):
    """
    Return ``config`` with a goal's overrides applied (PlanCage's encoding).

    Parameters
    ----------
    config : NodeConfig
        The node's parameters now.
    time_limit, min_cage_depth : float
        Negative or NaN: keep the parameter; else the value, checked against
        the parameter's range.
    all_tunnels : int
        ``ALL_TUNNELS_NODE_DEFAULT`` (-1): keep the parameter; 0 or 1.

    Raises
    ------
    ValueError
        A value outside its range; the message names the field.

    """
    values = {}
    for name, value in (('time_limit', time_limit), ('min_cage_depth', min_cage_depth)):
        value = float(value)
        if math.isnan(value) or value < 0.0:
            continue
        spec = SPECS[name]
        if not spec.low <= value <= spec.high:  # inf included
            raise ValueError(f'invalid goal: {name} must be in [{spec.low:g}, {spec.high:g}] '
                             f'(negative or NaN: the parameter), got {value!r}')
        values[name] = value
    if all_tunnels not in (ALL_TUNNELS_NODE_DEFAULT, 0, 1):
        raise ValueError('invalid goal: all_tunnels must be -1 (the parameter), 0 or 1, '
                         f'got {all_tunnels!r}')
    if all_tunnels != ALL_TUNNELS_NODE_DEFAULT:
        values['all_tunnels'] = bool(all_tunnels)
    return replace(config, **values)


def min_depth_metres(min_cage_depth, size):
    """
    Return the minimum cage depth in metres of a ``min_cage_depth`` value.

    Parameters
    ----------
    min_cage_depth : float
        The parameter (or a goal's override): metres, or 0 for the relative
        default.
    size : float
        The object's size (``Polyhedron.scale``), metres.

    """
    return min_cage_depth if min_cage_depth > 0.0 else TOL.min_depth * size
