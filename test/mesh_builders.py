"""Exact-coordinate builders for the hand-made test solids (axis-aligned CAD-like parts).

A solid is described by its boundary polygons, each split on a common grid so
the triangulation is conforming; vertices are shared by exact coordinates.
"""

import numpy as np


class RectMesh:
    """Collects planar quads and triangles with a given outward normal."""

    def __init__(self):
        self._index, self.vertices, self.faces = {}, [], []

    def _vid(self, p):
        key = tuple(round(float(v), 12) for v in p)
        if key not in self._index:
            self._index[key] = len(self.vertices)
            self.vertices.append(key)
        return self._index[key]

    def polygon(self, corners, normal):
        """A convex planar polygon (corners in cyclic order), fan-triangulated outward."""
        p = [np.array(q, float) for q in corners]
        if np.dot(np.cross(p[1] - p[0], p[2] - p[0]), normal) < 0:
            p = p[::-1]
        ids = [self._vid(q) for q in p]
        for k in range(1, len(ids) - 1):
            self.faces.append([ids[0], ids[k], ids[k + 1]])

    def arrays(self):
        return np.array(self.vertices), np.array(self.faces)


def pyramid(builder, corners, apex, outward, bump=True):
    """Four triangles from a square's corners (cyclic) to an apex.

    ``outward`` is the normal of the face the square lies in; a bump's sides
    face away from its axis, a pit's towards it.
    """
    corners = [np.array(q, float) for q in corners]
    centre = np.mean(corners, axis=0)
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        away = 0.5 * (a + b) - centre
        away /= np.linalg.norm(away)
        hint = np.asarray(outward, float) + (away if bump else -away)
        builder.polygon([a, b, np.array(apex, float)], hint)
