"""
Numerical tolerances, kept in one place.

Every comparison in the core that is not exact goes through :data:`TOL` (or a
:class:`Tolerances` passed in by the caller), scaled by the object's size
where it is a length, so a mesh in millimetres and the same mesh in metres
give the same answers. The size (``Polyhedron.scale``, ``polyhedron.object_size``)
is twice the largest distance of a vertex from the vertex centroid: the same
in every frame, so a rotation changes no tolerance (the bounding-box
diagonal, used before, changed by up to sqrt(3)).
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
    weld : float
        Object pipeline (:mod:`object_pipeline`): vertices closer than
        ``weld * scale`` are one vertex (texture seams, exported pieces),
        a vertex of one shell that close to another shell's surface is
        snapped onto it before the union (nearly touching pieces), and union
        output edges shorter than that are collapsed. ``scale`` is the
        bounding-box diagonal of the whole input object.
    hole_plane : float
        Object pipeline: an open boundary loop is filled only when all its
        vertices lie within ``hole_plane * scale`` of its best-fit plane
        (and it is star-shaped about its centroid in that plane). The
        ``flatten`` step (:mod:`flat_vertices`) uses the same length as the
        largest move of the surface it allows (cumulative, see there): a
        flat vertex is removed only when the triangles that replace its
        fan stay within ``hole_plane * scale`` of the input surface.
    flat_angle : float
        Object pipeline, ``flatten`` step: two triangles around a vertex
        are candidates for one plane when their normals differ by less
        than this angle (radians); the plane test proper is the
        ``hole_plane`` height test. 1e-3 rad keeps tessellated curved
        surfaces intact (a 20k-face icosphere's neighbouring normals differ
        by ~0.03 rad) while float32 noise on the normals of a CAD export's
        small triangles (~1e-4 rad) still counts as flat.
    min_depth : float
        A cage is usable only when its depth ``sigma_max - sigma_0`` is at
        least ``min_depth * scale``: shallower ones come from float and
        tessellation noise (a tessellated sphere showed "cages" 3e-7 of its
        size deep) or are too shallow for any real finger to hold, so
        ``find_immobilizing_grasps`` drops them and ``solve`` flags them.
        1e-4 of the size is 10 um on a 10 cm part, far above
        float noise (``plateau``) and below any cage a gripper relies on.
    intersect : float
        Self-intersection test of validation: a vertex within
        ``intersect * scale`` of another face's plane is on it, and two faces
        cross only when their chords on the common line overlap by more than
        that (touching is not crossing).
    coplanar : float
        Face model (:mod:`polygons`): two triangles are one polygon face when
        each one's corners lie within ``coplanar * size`` of the other's
        plane, and a polygon corner is a real corner when the boundary turns
        there by more than this (the sine of the turn). Well above float
        noise, far below every other length tolerance but ``zero``.

    """

    zero: float = 1e-12
    interior: float = 1e-9
    parallel: float = 1e-9
    area: float = 1e-14
    merge: float = 1e-10
    surface: float = 1e-6
    plateau: float = 1e-9
    weld: float = 1e-4
    hole_plane: float = 1e-4
    flat_angle: float = 1e-3
    min_depth: float = 1e-4
    ray: float = 1e-9
    volume: float = 1e-12
    intersect: float = 1e-9
    coplanar: float = 1e-9


TOL = Tolerances()
