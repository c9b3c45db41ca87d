"""Exact-coordinate builders for the hand-made test solids (axis-aligned CAD-like parts).

A solid is described by its boundary polygons, each split on a common grid so
the triangulation is conforming; vertices are shared by exact coordinates.
"""

import itertools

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


def _bracket_frame(a, c, t, b, open_centres):
    """Two plates joined by a wall, as a RectMesh with holes for bumps and pits.

    Bottom plate z in [-c - t, -c] and top plate z in [c, c + t], both over
    x in [-a, a + t], y in [-a, a], joined by a wall x in [a, a + t]. Each
    plate face is split into cells at x, y = +-b; the central cell
    (|x|, |y| < b) of each face whose level z is in ``open_centres`` is left
    open for a pyramid (``pyramid``) to close.
    """
    mesh = RectMesh()
    xs, ys = [-a, -b, b, a, a + t], [-a, -b, b, a]
    inner = range(3)  # x-cells under the open gap (x < a)
    for i in range(4):
        for j in range(3):
            x0, x1, y0, y1 = xs[i], xs[i + 1], ys[j], ys[j + 1]
            centre = i == 1 and j == 1
            plate_faces = ((-c - t, (0, 0, -1), True), (c + t, (0, 0, 1), True),
                           (-c, (0, 0, 1), i in inner), (c, (0, 0, -1), i in inner))
            for z, normal, present in plate_faces:
                if present and not (centre and z in open_centres):
                    mesh.polygon([(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)], normal)
    levels = [-c - t, -c, c, c + t]
    for j in range(3):
        y0, y1 = ys[j], ys[j + 1]
        # open end x = -a: the two plate ends; wall inner face x = a; outer face x = a + t
        for z0, z1 in ((-c - t, -c), (c, c + t)):
            mesh.polygon([(-a, y0, z0), (-a, y1, z0), (-a, y1, z1), (-a, y0, z1)], (-1, 0, 0))
        mesh.polygon([(a, y0, -c), (a, y1, -c), (a, y1, c), (a, y0, c)], (-1, 0, 0))
        for k in range(3):
            z0, z1 = levels[k], levels[k + 1]
            mesh.polygon([(a + t, y0, z0), (a + t, y1, z0), (a + t, y1, z1), (a + t, y0, z1)],
                         (1, 0, 0))
    for i in range(4):  # sides y = +-a: plates everywhere, the wall's middle band at x > a
        x0, x1 = xs[i], xs[i + 1]
        for k in range(3):
            if k == 1 and i in inner:
                continue
            z0, z1 = levels[k], levels[k + 1]
            for y, n in ((-a, (0, -1, 0)), (a, (0, 1, 0))):
                mesh.polygon([(x0, y, z0), (x1, y, z0), (x1, y, z1), (x0, y, z1)], n)
    return mesh


def _square(b, z):
    """Corners of the square |x|, |y| <= b at height z, counter-clockwise seen from +z."""
    return [(-b, -b, z), (b, -b, z), (b, b, z), (-b, b, z)]


def c_bracket(a=0.03, c=0.02, t=0.006, b=0.008, hb=0.005):
    """A C-shaped bracket with a pyramidal bump on each inner plate face.

    The frame is ``_bracket_frame``'s; the bumps (square base half-width b,
    height hb) point at each other from the inner faces' centres: apexes
    (0, 0, -c + hb) and (0, 0, c - hb). The fingers on the apexes have air
    between them, not material (Section IX.C).
    """
    mesh = _bracket_frame(a, c, t, b, open_centres={-c, c})
    pyramid(mesh, _square(b, -c), (0, 0, -c + hb), (0, 0, 1))
    pyramid(mesh, _square(b, c), (0, 0, c - hb), (0, 0, -1))
    return mesh.arrays()


def pit_bracket(a=0.03, c=0.02, t=0.006, b=0.008, hb=0.005, hp=0.003):
    """A C-shaped bracket with a bump inside the bottom plate and a pit on top of the top plate.

    The frame is ``_bracket_frame``'s. The bottom plate's inner face carries
    a pyramidal bump (square base half-width b, height hb, apex
    (0, 0, -c + hb)) pointing up; the top plate's inner face z = c is flat
    and its OUTER face z = c + t has a pyramidal pit (half-width b, depth
    hp < t, bottom (0, 0, c + t - hp)). Fingers on the bump apex and the pit
    bottom have air and then the top plate between them.
    """
    mesh = _bracket_frame(a, c, t, b, open_centres={-c, c + t})
    pyramid(mesh, _square(b, -c), (0, 0, -c + hb), (0, 0, 1))
    pyramid(mesh, _square(b, c + t), (0, 0, c + t - hp), (0, 0, 1), bump=False)
    return mesh.arrays()


def ragged_cup(radius=0.04, height=0.1, sections=24, zigzag=0.01):
    """An open cup whose rim zigzags up and down: a hole with no planar filling.

    A cylinder (trimesh.creation.cylinder) without its top cap, every other
    rim vertex raised by ``zigzag``: the object pipeline cannot fill the
    hole unambiguously and refuses the mesh at its ``holes`` step.
    Returns (vertices, faces) arrays.
    """
    import trimesh  # only this builder needs it
    cup = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    cup.update_faces(cup.triangles_center[:, 2] < height / 2 - 1e-9)  # drop the top cap
    cup.remove_unreferenced_vertices()
    vertices = cup.vertices.copy()
    top = np.flatnonzero(vertices[:, 2] > height / 2 - 1e-9)
    vertices[top, 2] += zigzag * (np.arange(len(top)) % 2)
    return vertices, np.array(cup.faces)


def voxel_block(cells, breaks, k=1):
    """
    Return the closed mesh of a union of grid cells, every boundary side split k x k.

    Every side of a cell that no other cell covers is a k x k grid of
    squares, two triangles each, wound outward; vertices are shared by grid
    index, so the mesh is conforming: the block's faces are subdivided and
    so are its edges (flat vertices, ``core/flat_vertices.py``).

    Parameters
    ----------
    cells : set of (i, j, l)
        Occupied cells; cell (i, j, l) spans breaks[0][i]..breaks[0][i + 1] etc.
    breaks : three increasing sequences
        Coordinates of the grid planes along x, y, z.
    k : int
        Subdivisions of each cell side along each of its two directions.

    Returns
    -------
    vertices : (nv, 3) float
    faces : (nf, 3) int

    """
    breaks = [np.asarray(b, dtype=float) for b in breaks]
    index, vertices, faces = {}, [], []

    def vertex(key):   # key: integer grid coordinates in units of 1 / k of a cell
        if key not in index:
            index[key] = len(vertices)
            vertices.append([np.interp(key[a] / k, np.arange(len(breaks[a])), breaks[a])
                             for a in range(3)])
        return index[key]

    for cell in sorted(cells):
        for axis, side in itertools.product(range(3), (0, 1)):
            other = list(cell)
            other[axis] += 1 if side else -1
            if tuple(other) in cells:
                continue
            u, w = (axis + 1) % 3, (axis + 2) % 3     # e_u x e_w = e_axis
            base = [c * k for c in cell]
            base[axis] += side * k
            for s, t in itertools.product(range(k), range(k)):
                corner = []
                for du, dw in ((0, 0), (1, 0), (1, 1), (0, 1)):
                    key = list(base)
                    key[u] += s + du
                    key[w] += t + dw
                    corner.append(vertex(tuple(key)))
                a, b, c, d = corner
                faces += [[a, b, c], [a, c, d]] if side else [[a, c, b], [a, d, c]]
    return np.array(vertices), np.array(faces)
