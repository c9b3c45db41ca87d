"""Mesh families for the performance benchmark: one smooth shape, any resolution.

Each family is a fixed smooth shape meshed at a requested face count, from
100 up to ~100,000 faces. The surface is sampled, never subdivided, so a
finer member is a better approximation of the same curved shape (not the
coarse one cut into more flat pieces).

Construction (``cage_planner.objects.bundled``): a body of revolution
on a UV grid of ``n_theta`` longitudes x ``n_rings`` rings plus two poles,
i.e. ``n_theta * n_rings + 2`` vertices and ``2 n_theta n_rings`` faces.
Rings are spaced by arc length along the meridian and staggered (every other
ring on the mid-longitudes); every vertex gets a small seeded jitter along
the surface, so no two faces or edges are exactly parallel. The grid size
for a face count is chosen by :func:`grid_for_faces` (about square cells).

Families, both returning ``(mesh, (p1, p2))`` with ``p1, p2`` two mesh
vertices (exactly on the surface) forming an immobilizing grasp:

* :func:`local_cage` -- the bundled ``dimpled_dumbbell`` shape (about z;
  waist radius 2 cm, two spherical-cap dimples 4 mm deep carved on the
  waist, on the x axis; see :func:`~cage_planner.objects.bundled.
  build_dimpled_revolution`). The grid is graded denser in the dimples and a
  vertex sits exactly at each dimple bottom; sigma_0 = 0.032 m at every
  resolution. Small dimples: the cage is local (sigma_max ~7% above
  sigma_0), so the search should touch a small part of contact space. At
  coarse resolutions the dimple rims are cut by long triangles, which lowers
  sigma_max towards sigma_0 (dense contact-space sampling: 0.0325 at 100
  faces, 0.0341 at 3,000; 0.0344 for the bundled 672-face mesh) while the
  grasp stays immobilizing.
* :func:`worst_case` -- a 10 cm near-sphere about the grasp axis x with two
  broad smooth dimples (a sphere flattened at the poles: 6 cm thick at the
  axis, 7.4 cm at the dimple rims, which are 3.5 cm from the axis); the
  fingers sit at the poles, sigma_0 = 0.060 m. To escape they must climb
  over the rims (dense contact-space sampling: sigma_max ~= 0.068 at 100
  faces, 0.072 at 300 and at 3,000), so the caging set -- both fingers
  anywhere in their broad dimples -- is a large share of contact space and
  grows with the resolution. The dimples are smooth (not carved), so even a
  coarse mesh keeps their rims (carved dimples on a sphere lost theirs: a
  300-face member had sigma_max only 1% above sigma_0).

Why the pole grasp of :func:`worst_case` is immobilizing at every resolution:
the poles are vertices on the axis at x = +-h(0), and every ring-0 vertex
around a pole lies farther out in |x| (the dimple rises away from the
axis; :func:`worst_case` checks it). So every point of a pole's star has
|x| >= h(0), with equality only at the pole, and
d^2 >= (|x_1| + |x_2|)^2 >= sigma_0^2 with equality only at the two poles.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh

from . import bundled as _bm

__all__ = ["FAMILIES", "LOCAL_CAGE", "MIN_FACES", "WORST_CASE_PROFILE", "WORST_CASE_SIGMA_0",
           "grid_for_faces", "local_cage", "worst_case"]

Point = tuple[float, float, float]
Grasp = tuple[Point, Point]

#: The local-cage shape: the bundled dumbbell (sigma_0 = LOCAL_CAGE.sigma_0).
LOCAL_CAGE = _bm.DIMPLED_DUMBBELL

# Worst case, built about z and then turned so the axis is x. Meridian
#     rho(t) = R sin t,   z(t) = -R cos t P(sin^2 t),   P(v) = A0 + A1 v + A2 v^2,
# so the half-thickness at distance rho = R u from the axis is
# h(u) = R sqrt(1 - u^2) P(u^2) (P = 1 would be the sphere). A0 = 0.6 sinks
# the poles to h(0) = 0.6 R (the dimple bottoms); A1, A2 solve h(0.7) = 0.74 R
# and h'(0.7) = 0: a crest (the dimple rim) at u = 0.7, 7 mm above the
# bottom. h ~ R (A0 + (A1 - A0/2) u^2) near the axis, with A1 > A0/2: each
# dimple is concave around its pole.
_WC_RADIUS = 0.050                   # R, m: 10 cm across, 6 cm thick at the poles
_WC_P = (0.6, 0.7637, 0.2575)        # A0, A1, A2 (dimensionless)


def _worst_case_rho_z(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Worst-case meridian: t in [0, pi] (array) -> (rho, z), metres."""
    v = np.sin(t) ** 2
    a0, a1, a2 = _WC_P
    return _WC_RADIUS * np.sin(t), -_WC_RADIUS * np.cos(t) * (a0 + a1 * v + a2 * v * v)


#: Meridian of the worst-case near-sphere (about its construction axis z).
WORST_CASE_PROFILE = _bm.RevolutionProfile(_worst_case_rho_z)
#: Opening at its pole-pole grasp, 2 h(0) = 2 A0 R = 0.060 m.
WORST_CASE_SIGMA_0 = 2.0 * _WC_P[0] * _WC_RADIUS

#: At least 10 longitudes: on the dumbbell up to 4 of them serve the dimples
#: (bottom and half-width lines), which leaves >= 6 for the rest of each ring.
_MIN_THETA = 10
_MIN_RINGS = 3     # the dumbbell grid's minimum: waist + one ring per dimple half
#: Smallest face count accepted (the benchmark's smallest size).
MIN_FACES = 100


def grid_for_faces(profile: _bm.RevolutionProfile, n_faces: int) -> tuple[int, int]:
    """Grid size ``(n_theta, n_rings)`` giving about ``n_faces`` faces.

    Parameters
    ----------
    profile : RevolutionProfile
        The shape's meridian (sets the cell aspect).
    n_faces : int
        Target face count, >= :data:`MIN_FACES`.

    Returns
    -------
    (int, int)
        ``n_theta`` even and >= 10, ``n_rings`` >= 3, minimising
        ``4 |log(F / n_faces)| + |log(n_theta / ((n_rings + 1) aspect))|``:
        face count ``F = 2 n_theta n_rings`` first (within a few percent of
        the target), roughly square cells second.
    """
    if n_faces < MIN_FACES:
        raise ValueError(f"n_faces must be >= {MIN_FACES}, got {n_faces}")
    aspect = profile.cell_aspect()
    best, best_cost = (_MIN_THETA, _MIN_RINGS), math.inf
    for n_rings in range(_MIN_RINGS, int(math.sqrt(n_faces)) + 2):
        n_theta = max(_MIN_THETA, 2 * round(n_faces / (4 * n_rings)))
        faces = 2 * n_theta * n_rings
        cell_error = math.log(n_theta / ((n_rings + 1) * aspect))
        cost = 4.0 * abs(math.log(faces / n_faces)) + abs(cell_error)
        if cost < best_cost:
            best, best_cost = (n_theta, n_rings), cost
    return best


def _as_point(p: np.ndarray) -> Point:
    """A (3,) array as a tuple of floats."""
    return (float(p[0]), float(p[1]), float(p[2]))


def local_cage(n_faces: int) -> tuple[trimesh.Trimesh, Grasp]:
    """The dimpled dumbbell at about ``n_faces`` faces (local cage).

    Parameters
    ----------
    n_faces : int
        Target face count (>= 100); the result is within a few percent.

    Returns
    -------
    mesh : trimesh.Trimesh
        Closed, outward-wound, metres.
    grasp : ((3,), (3,)) tuple of floats
        The dimple-bottom vertices ``(+-0.016, 0, 0)``: an immobilizing VV
        grasp with ``sigma_0 = LOCAL_CAGE.sigma_0 = 0.032`` m.
    """
    n_theta, n_rings = grid_for_faces(LOCAL_CAGE.profile, n_faces)
    mesh, bottoms = _bm.build_dimpled_revolution(LOCAL_CAGE, n_theta, n_rings)
    return mesh, (_as_point(mesh.vertices[bottoms[0]]), _as_point(mesh.vertices[bottoms[1]]))


def worst_case(n_faces: int) -> tuple[trimesh.Trimesh, Grasp]:
    """The broad-dimpled near-sphere at about ``n_faces`` faces.

    Parameters
    ----------
    n_faces : int
        Target face count (>= 100); the result is within a few percent.

    Returns
    -------
    mesh : trimesh.Trimesh
        Closed, outward-wound, metres; symmetric about the x axis.
    grasp : ((3,), (3,)) tuple of floats
        The pole vertices ``(+-0.030, 0, 0)``: an immobilizing VV grasp with
        ``sigma_0 = WORST_CASE_SIGMA_0 = 0.060`` m.

    Raises
    ------
    RuntimeError
        If a pole's neighbours did not all lie farther out along the axis
        than the pole (never for the fixed shape; it would void the
        local-minimum argument of the module docstring).
    """
    n_theta, n_rings = grid_for_faces(WORST_CASE_PROFILE, n_faces)
    mesh = _bm.build_revolution(WORST_CASE_PROFILE, n_theta, n_rings)
    # Cyclic coordinate permutation (x, y, z) -> (z, x, y): a rotation (no
    # reflection, so the winding stays outward) taking the axis z to x.
    vertices = mesh.vertices[:, [2, 0, 1]]
    mesh = trimesh.Trimesh(vertices=vertices, faces=mesh.faces, process=False)
    poles = (len(vertices) - 1, 0)           # top pole -> +x, bottom pole -> -x
    for pole in poles:
        rise = np.abs(vertices[mesh.vertex_neighbors[pole], 0]) - abs(vertices[pole, 0])
        if not np.all(rise > 0.0):
            raise RuntimeError("a worst_case pole neighbour does not rise away from the axis")
    return mesh, (_as_point(vertices[poles[0]]), _as_point(vertices[poles[1]]))


FAMILIES = {"local_cage": local_cage, "worst_case": worst_case}


if __name__ == "__main__":
    for family, make in FAMILIES.items():
        for target in (100, 300, 1_000, 3_000, 10_000, 30_000, 100_000):
            m, (a, b) = make(target)
            print(f"{family:10s} target {target:6d}: {len(m.vertices):6d} vertices, "
                  f"{len(m.faces):6d} faces, d(grasp) = {np.linalg.norm(np.subtract(a, b)):.5f}")
