"""
Numerical tolerances, kept in one place.

Every comparison in the core that is not exact goes through :data:`TOL` (or a
:class:`Tolerances` passed in by the caller), scaled by the object's size
where it is a length, so a mesh in millimetres and the same mesh in metres
give the same answers.
"""

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    """
    Relative tolerances (dimensionless unless stated).

    Attributes
    ----------
    zero : float
        Lengths below ``zero * scale`` are zero (an opening of that size is an
        escape; a foot closer than that to an edge end is not interior).
    interior : float
        A closest point is strictly interior to an edge or face when every
        barycentric / line parameter exceeds this (dimensionless).
    parallel : float
        Two directions are parallel when ``|sin(angle)|`` is below this.
    area : float
        A face is degenerate when its area is below ``area * scale**2``.
    merge : float
        Vertices closer than ``merge * scale`` are duplicates.
    surface : float
        A requested finger point is on the surface when it lies within
        ``surface * scale`` of it.
    plateau : float
        Two openings are equal when they differ by less than
        ``plateau * scale`` (ties and plateaus; ``Polyhedron.plateau_eps``).
    ray : float
        Ray casts of the tunnel curves (Section IX.E): a hit within
        ``ray * scale`` of the ray's origin is the contact the ray leaves
        from, and a first hit within ``ray * scale`` of the other finger (or
        none) means the fingers meet.
    volume : float
        A closed mesh whose volume is at most ``volume * scale**3`` is
        inside-out (wound inward) or flat.

    """

    zero: float = 1e-12
    interior: float = 1e-9
    parallel: float = 1e-9
    area: float = 1e-14
    merge: float = 1e-10
    surface: float = 1e-6
    plateau: float = 1e-9
    ray: float = 1e-9
    volume: float = 1e-12


TOL = Tolerances()
