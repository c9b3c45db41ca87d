"""
Exception hierarchy of the caging core.

Every error the core raises on bad input derives from :class:`CagePlannerError`
(itself a ``ValueError``), so callers such as the ROS node can turn any of them
into a failed response with the message intact.
"""


class CagePlannerError(ValueError):
    """Base class of all input errors raised by the caging core."""


class MeshValidationError(CagePlannerError):
    """The mesh is not a valid closed, consistently wound polyhedron."""


class DegenerateMeshError(MeshValidationError):
    """The mesh validated but is numerically degenerate where the planner looked."""


class GraspRequestError(CagePlannerError):
    """A requested grasp is malformed (NaN, off the surface, wrong shape)."""


class SearchLimitError(CagePlannerError):
    """The search exceeded a caller-imposed limit (time or nodes)."""
