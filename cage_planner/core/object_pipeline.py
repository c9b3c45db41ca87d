"""
The object pipeline: from what a user has to the closed polyhedra the paper plans on.

DESIGN.md section 6b: an object is the solid a robot holds, the union of
every piece in its file. Real meshes (procedural objects, convex
decompositions, scans, CAD exports) are multi-piece, seamed and unit-odd;
:meth:`Polyhedron.from_arrays` takes one closed 2-manifold. This module
turns the first into the second, one function per step, and reports what
each step did:

1. ``units``: metres per input unit times ``scale``.
2. ``normalise``: weld vertices by position within the weld tolerance
   (texture seams), drop degenerate, duplicate and unreferenced elements,
   and cancel coincident opposite faces (two pieces glued along a face).
2b. ``tjunctions``: close the cracks of T-junctions (:mod:`t_junctions`): an
   open edge passing through another open edge's vertex (within the weld
   tolerance) is split there, its face re-triangulated in its plane, so
   independently triangulated neighbouring faces (CAD exports) meet edge
   to edge.
3. ``pieces``: split into shells connected by shared edges (pieces that
   share only a vertex or an edge are separate shells: the vertex is copied
   per fan of faces).
4. ``holes``: fill an open boundary loop when the filling is unambiguous
   (planar within tolerance and star-shaped about its centroid); otherwise
   refuse, naming the hole.
5. ``orient``: consistent winding per shell (``trimesh.repair``) and
   outward orientation by the signed volume about the shell's centroid
   (frame independent); an inward shell inside another is an interior
   cavity the fingers cannot reach: dropped.
6. ``union``: shells whose bounding boxes come within the weld tolerance
   are unioned with manifold3d. Nearly touching pieces are first snapped:
   a vertex of one shell outside another shell and within the tolerance of
   its surface is moved onto that surface (so the surface moves no more
   than the tolerance, and no volume is added anywhere else, unlike a
   dilation), then the union merges the now touching pieces. Shells
   farther apart stay separate bodies.
7. ``clean``: weld what the union leaves (near-duplicate vertices, tiny
   edges: collapsed onto their first vertex, moving the surface by less
   than the tolerance), drop the faces that degenerate.
7b. ``flatten``: remove flat vertices (:mod:`flat_vertices`): a vertex whose
   triangles all lie in one plane (a fan centre, a subdivision point
   inside a face), or in two planes with the vertex on their straight
   crease (a subdivided edge's midpoint), is no corner of the solid; its
   hole is re-triangulated in its plane(s) by ear clipping, moving the
   surface by at most ``tol.hole_plane`` of the size (cumulative bound).
   A removal that would make a duplicate edge, a non-manifold edge, a
   flipped or zero-area triangle is skipped: the vertex stays, counted
   and named. So coplanar triangles meet only at the solid's own corners
   and edges, as Section II's convex faces need.
8. ``validate``: :meth:`Polyhedron.from_arrays` on each body, largest first.

A mesh that already is one valid closed polyhedron without a flat vertex
is passed through :meth:`Polyhedron.from_arrays` unchanged (same
vertices, same faces, same order), so every existing answer stays
bit-identical. One with flat vertices goes through ``flatten`` (only) and
``validate``.

Boolean engine: manifold3d is called directly with ``Mesh64`` (float64)
rather than through ``trimesh.boolean.union``, whose trimesh 5.2.5 adapter
casts vertices to float32 (relative error ~6e-8, visible in volumes and in
every opening computed on the result).

Messages name defects by the input's own vertex and face numbers: an index
map from the input is carried through every step (``-1``: made here).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .exceptions import GraspRequestError, MeshValidationError
from .flat_vertices import describe as describe_flatten, flatten
from .lazy_imports import lazy_function, lazy_module
from .limits import Limit, never
from .polyhedron import Polyhedron
from .t_junctions import split_t_junctions
from .tolerances import TOL, Tolerances

# scipy and trimesh load on first use: a valid mesh passes through without them
trimesh = lazy_module('trimesh')
coo_matrix = lazy_function('scipy.sparse', 'coo_matrix')
breadth_first_order = lazy_function('scipy.sparse.csgraph', 'breadth_first_order')
connected_components = lazy_function('scipy.sparse.csgraph', 'connected_components')
cKDTree = lazy_function('scipy.spatial', 'cKDTree')

#: Metres per unit of each accepted ``units`` name.
UNITS = {'m': 1.0, 'cm': 0.01, 'mm': 0.001, 'in': 0.0254}

#: How many input indices a message lists before saying "..."
_SHOWN = 5


# ------------------------------------------------------------------ report
@dataclass(frozen=True)
class StepReport:
    """
    What one step of the pipeline did.

    Attributes
    ----------
    name : str
        Step name (``'units'``, ``'normalise'``, ``'pieces'``, ...).
    counts : dict
        Counts of what the step found and changed (str -> int or float).
    messages : tuple of str
        Human-readable lines, in the input's own vertex and face numbers.

    """

    name: str
    counts: dict
    messages: tuple = ()

    def to_dict(self) -> dict:
        """Return the step as plain JSON-ready data."""
        return {'name': self.name, 'counts': dict(self.counts), 'messages': list(self.messages)}


@dataclass(frozen=True)
class PipelineReport:
    """
    The report of :func:`prepare_object`: one :class:`StepReport` per step run.

    Attributes
    ----------
    steps : tuple of StepReport
        In the order run.

    """

    steps: tuple

    def step(self, name: str) -> StepReport:
        """Return the report of step ``name`` (KeyError when it did not run)."""
        for step in self.steps:
            if step.name == name:
                return step
        raise KeyError(f'step {name!r} did not run; ran: {[s.name for s in self.steps]}')

    def to_dict(self) -> dict:
        """Return the report as plain JSON-ready data."""
        return {'steps': [step.to_dict() for step in self.steps]}

    def lines(self) -> list:
        """Return the report as text lines, ``'step: message'``."""
        out = []
        for step in self.steps:
            for message in step.messages or ('nothing to do',):
                out.append(f'{step.name}: {message}')
        return out

    def __str__(self) -> str:
        """Return :meth:`lines` joined by newlines."""
        return '\n'.join(self.lines())


@dataclass(frozen=True)
class PreparedObject:
    """
    The closed polyhedra of a user's object, and how they were obtained.

    Attributes
    ----------
    bodies : list of Polyhedron
        The separate solids of the object, largest volume first, vertices in
        metres.
    report : PipelineReport
        What each step did.
    input_unit : str
        The unit the input was read in (``'m'``, ``'cm'``, ``'mm'``, ``'in'``).
    factor : float
        Metres per input coordinate (unit times ``scale``).
    unit : str
        The unit of :attr:`bodies`: always ``'m'``.

    """

    bodies: list
    report: PipelineReport
    input_unit: str = 'm'
    factor: float = 1.0
    unit: str = field(default='m')

    def write(self, path) -> Path:
        """
        Save all bodies in one mesh file, the format from the suffix.

        PLY is written here with double vertices (trimesh's exporter writes
        float32); OBJ and OFF with 17 significant digits (round-trip exact);
        STL is float32 by format.

        Parameters
        ----------
        path : str or Path
            Output file; its suffix picks the format.

        Returns
        -------
        Path
            The file written.

        """
        path = Path(path)
        offset, faces = 0, []
        for body in self.bodies:
            faces.append(body.faces + offset)
            offset += body.n_vertices
        mesh = trimesh.Trimesh(np.vstack([b.vertices for b in self.bodies]),
                               np.vstack(faces), process=False)
        kind = path.suffix.lower().lstrip('.')
        if kind == 'ply':  # trimesh 5.2.5 writes PLY vertices as float32
            _write_ply64(path, mesh.vertices, mesh.faces)
        else:
            mesh.export(path, file_type=kind, **({'digits': 17} if kind in ('obj', 'off') else {}))
        return path


# --------------------------------------------------------------- public API
def prepare_object(vertices, faces, *, units: str = 'm', scale: float = 1.0,
                   tol: Tolerances = TOL, time_limit: float | None = None,
                   check=None) -> PreparedObject:
    """
    Turn a user's triangle soup into the closed polyhedra to plan on.

    Parameters
    ----------
    vertices : (nv, 3) float
        Vertex positions, in ``units`` times ``scale``.
    faces : (nf, 3) int
        Vertex indices per triangle (any winding, any number of pieces).
    units : str
        Unit of ``vertices``: ``'m'`` (default), ``'cm'``, ``'mm'`` or ``'in'``.
    scale : float
        Extra factor applied to ``vertices`` (e.g. a URDF mesh scale).
    tol : Tolerances
        Tolerances; the pipeline uses ``tol.weld``, ``tol.hole_plane`` and
        ``tol.flat_angle``.
    time_limit : float, optional
        Seconds for the whole pipeline: checked between pieces of work of a
        few milliseconds (per piece, per hole, per pair of pieces snapped,
        per block of the self-intersection test; a single boolean union or
        array operation runs to its end), :class:`SearchLimitError` naming
        the step beyond.
    check : callable, optional
        Called as ``check(step)`` at the same points; what it raises
        propagates (a cooperative cancel, :mod:`limits`).

    Returns
    -------
    PreparedObject
        Bodies in metres (largest first) and the report.

    Raises
    ------
    MeshValidationError
        What cannot be a solid; the message starts with the refusing step.
    SearchLimitError
        The time limit ran out (the message starts with the step).

    """
    check = Limit(time_limit, check) if time_limit is not None else check or never
    factor, step = convert_units(units, scale)
    vertices, faces = _as_arrays(vertices, faces)
    vertices = vertices * factor if factor != 1.0 else vertices
    steps = [step]
    size = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    try:  # already one valid closed polyhedron: bit-identical pass-through
        body = Polyhedron.from_arrays(vertices, faces, tol=tol, check=check)
    except MeshValidationError as exc:
        steps.append(StepReport('validate', {'valid_as_given': 0},
                                (f'not one closed polyhedron as given ({exc}): repairing',)))
    else:
        flat, step = flatten_bodies([_valid_mesh(body, vertices)], tol, size, check=check)
        if not (step.counts['removed_planar'] or step.counts['removed_crease']):
            steps.append(StepReport('validate', {'valid_as_given': 1, 'bodies': 1}, (
                'already one closed polyhedron: passed through unchanged',)))
            steps += [step] if step.messages else []
            return PreparedObject([body], PipelineReport(tuple(steps)), units, factor)
        steps.append(StepReport('validate', {'valid_as_given': 1}, (
            'already one closed polyhedron, with flat vertices: flattening',)))
        polys, last = validate_bodies(flat, tol, check=check)
        steps += [step, last]
        return PreparedObject(polys, PipelineReport(tuple(steps)), units, factor)
    if not size > 0:
        raise MeshValidationError('normalise: all vertices coincide: the mesh has no extent')
    mesh, step = normalise(vertices, faces, tol, size, check=check)
    steps.append(step)
    mesh, step = close_t_junctions(mesh, tol, size)
    steps.append(step)
    check('tjunctions')
    shells, step = split_pieces(mesh, check=check)
    steps.append(step)
    shells, step = fill_holes(shells, tol, size, check=check)
    steps.append(step)
    shells, step = orient_shells(shells, check=check)
    steps.append(step)
    bodies, step = union_pieces(shells, tol, size, check=check)
    steps.append(step)
    bodies, step = clean_bodies(bodies, tol, size, check=check)
    steps.append(step)
    bodies, step = flatten_bodies(bodies, tol, size, check=check)
    steps.append(step)
    polys, step = validate_bodies(bodies, tol, check=check)
    steps.append(step)
    return PreparedObject(polys, PipelineReport(tuple(steps)), units, factor)


def prepare_mesh_file(path, *, units: str | None = None, scale: float = 1.0,
                      tol: Tolerances = TOL, time_limit: float | None = None,
                      check=None) -> PreparedObject:
    """
    Load a mesh file (anything trimesh reads, or a ``.urdf``) and prepare it.

    Parameters
    ----------
    path : str or Path
        The file. A URDF's first link gives the mesh (see :mod:`urdf`).
    units : str, optional
        Unit of the file's coordinates; default ``'m'`` (a URDF is in metres,
        its mesh ``scale`` attribute is applied).
    scale : float
        Extra factor on the coordinates.
    tol : Tolerances
        Tolerances of the pipeline and of the bodies.
    time_limit, check
        As :func:`prepare_object` (reading the file is not included).

    Returns
    -------
    PreparedObject
        As :func:`prepare_object`.

    """
    from .urdf import load_urdf_mesh
    path = Path(path)
    if not path.is_file():
        raise MeshValidationError(f'load: mesh file not found: {path}')
    if path.suffix.lower() == '.urdf':
        vertices, faces = load_urdf_mesh(path)
    else:
        vertices, faces = read_mesh_arrays(path)
    return prepare_object(vertices, faces, units=units or 'm', scale=scale, tol=tol,
                          time_limit=time_limit, check=check)


def read_mesh_arrays(path) -> tuple:
    """
    Read a mesh file's vertices (nv, 3) float and faces (nf, 3) int, unprocessed.

    A scene's geometries are concatenated (each with its transform).
    """
    path = Path(path)
    try:
        mesh = trimesh.load(path, process=False, force='mesh')
    except Exception as exc:  # trimesh raises many types for bad files
        raise MeshValidationError(f'load: cannot read mesh {path}: {exc}') from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise MeshValidationError(f'load: {path} holds no triangle mesh')
    return np.array(mesh.vertices, dtype=np.float64), np.array(mesh.faces, dtype=np.int64)


# ------------------------------------------------------------------- steps
@dataclass
class _Mesh:
    """Working mesh with its index map back to the input (private, mutable)."""

    vertices: np.ndarray          # (nv, 3) float, metres
    faces: np.ndarray             # (nf, 3) int
    vertex_origin: np.ndarray     # (nv,) int: input vertex, -1 when made here
    face_origin: np.ndarray       # (nf,) int: input face, -1 when made here
    unioned: bool = False         # output of the boolean union (to be cleaned)

    def trimesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices, self.faces, process=False)


def convert_units(units: str, scale: float) -> tuple:
    """
    Return the factor from input coordinates to metres, and its step report.

    Parameters
    ----------
    units : str
        One of :data:`UNITS`.
    scale : float
        Extra positive factor.

    """
    if units not in UNITS:
        raise MeshValidationError(f'units: unknown unit {units!r}; use one of {sorted(UNITS)}')
    scale = float(scale)
    if not (np.isfinite(scale) and scale > 0):
        raise MeshValidationError(f'units: scale must be a positive number, got {scale}')
    factor = UNITS[units] * scale
    message = (f'input in {units} times {scale:g}: coordinates x {factor:g}, output in metres'
               if factor != 1.0 else 'input in metres, output in metres')
    return factor, StepReport('units', {'factor': factor, 'output_unit': 'm'}, (message,))


def normalise(vertices, faces, tol: Tolerances, size: float, *, check=never) -> tuple:
    """
    Weld by position, drop degenerate, duplicate and unreferenced elements.

    Vertices within ``tol.weld * size`` of each other (chains included) become
    the cluster's lowest-numbered vertex, which keeps its position. A face
    that then repeats a vertex, or has zero area, is dropped. Faces on the
    same three vertices: same winding, the copies are dropped; opposite
    windings (two pieces glued along a coincident face), all are dropped,
    which joins the pieces across it.

    Parameters
    ----------
    vertices : (nv, 3) float
        Metres.
    faces : (nf, 3) int
        Indices into ``vertices``.
    tol : Tolerances
        ``tol.weld`` and ``tol.area`` are used.
    size : float
        Bounding-box diagonal of the input (m).
    check : callable
        Called as ``check('normalise')`` between its array passes.

    Returns
    -------
    mesh : _Mesh
        The welded mesh with its index map.
    step : StepReport
        Counts: ``welded_vertices``, ``degenerate_faces``, ``duplicate_faces``,
        ``glued_faces``, ``unreferenced_vertices``.

    """
    n_in = len(vertices)
    check('normalise')
    pairs = cKDTree(vertices).query_pairs(tol.weld * size, output_type='ndarray')
    check('normalise')
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])) if len(pairs)
                       else (np.zeros(0), (np.zeros(0, int), np.zeros(0, int))),
                       shape=(n_in, n_in))
    _, label = connected_components(graph, directed=False)
    first = np.full(label.max() + 1, n_in)
    np.minimum.at(first, label, np.arange(n_in))
    rep = first[label]                       # input vertex each one welds onto
    faces = rep[faces]
    welded = int((rep != np.arange(n_in)).sum())
    messages = []
    if welded:
        moved = np.flatnonzero(rep != np.arange(n_in))
        gap = np.linalg.norm(vertices[moved] - vertices[rep[moved]], axis=1)
        messages.append(f'welded {welded} vertices onto others within '
                        f'{tol.weld * size:.3g} m (largest move {gap.max():.3g} m), e.g. '
                        f'input vertex {moved[0]} onto {rep[moved[0]]}')
    face_index = np.arange(len(faces))
    repeated = ((faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2])
                | (faces[:, 2] == faces[:, 0]))
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    degenerate = repeated | (area <= tol.area * size ** 2)
    if degenerate.any():
        messages.append(f'dropped {int(degenerate.sum())} degenerate faces (repeated vertex '
                        f'or zero area): input faces {_some(face_index[degenerate])}')
    faces, face_index = faces[~degenerate], face_index[~degenerate]
    check('normalise')
    keep, duplicate, glued = _unique_faces(faces)
    if duplicate:
        messages.append(f'dropped {duplicate} duplicated faces (same vertices, same winding)')
    if glued:
        messages.append(f'removed {glued} coincident opposite faces (pieces glued face to '
                        f'face): input faces {_some(face_index[~keep])}')
    faces, face_index = faces[keep], face_index[keep]
    used = np.zeros(n_in, dtype=bool)
    used[faces.ravel()] = True
    unreferenced = int((~used).sum()) - welded
    if unreferenced:
        messages.append(f'dropped {unreferenced} vertices no face uses')
    remap = np.cumsum(used) - 1
    mesh = _Mesh(vertices[used].copy(), remap[faces], np.flatnonzero(used), face_index)
    counts = {'input_vertices': n_in, 'input_faces': len(repeated), 'welded_vertices': welded,
              'degenerate_faces': int(degenerate.sum()), 'duplicate_faces': duplicate,
              'glued_faces': glued, 'unreferenced_vertices': unreferenced,
              'vertices': len(mesh.vertices), 'faces': len(mesh.faces)}
    return mesh, StepReport('normalise', counts, tuple(messages))


def close_t_junctions(mesh: _Mesh, tol: Tolerances, size: float) -> tuple:
    """
    Split open edges at the open vertices on them (:func:`t_junctions.split_t_junctions`).

    A vertex within ``tol.weld * size`` of an open edge (and farther than
    that from its ends) splits it; the edge's face is re-triangulated.

    Returns
    -------
    mesh : _Mesh
        With the cracks closed (a split face's pieces keep its input number).
    step : StepReport
        Counts: ``junction_vertices``, ``split_faces``, ``refused_faces``.

    """
    result = split_t_junctions(mesh.vertices, mesh.faces, tol.weld * size)
    messages = []
    if len(result.split_faces):
        messages.append(
            f'closed T-junction cracks: split {len(result.split_faces)} faces at '
            f'{len(result.junctions)} vertices lying on their open edges (input vertices '
            f'{_some(mesh.vertex_origin[result.junctions])}; input faces '
            f'{_some(mesh.face_origin[result.split_faces])})')
        mesh = _Mesh(mesh.vertices, result.faces, mesh.vertex_origin,
                     mesh.face_origin[result.face_index])
    if len(result.refused_faces):
        messages.append(f'{len(result.refused_faces)} faces with vertices on their open edges '
                        'could not be split (input faces '
                        f'{_some(mesh.face_origin[result.refused_faces])})')
    counts = {'junction_vertices': len(result.junctions),
              'split_faces': len(result.split_faces),
              'refused_faces': len(result.refused_faces)}
    return mesh, StepReport('tjunctions', counts, tuple(messages))


def split_pieces(mesh: _Mesh, *, check=never) -> tuple:
    """
    Split into shells: faces connected across edges shared by exactly two faces.

    An edge of more than two faces (pieces touching along an edge) joins
    nothing; a vertex where separate fans of faces meet (pieces sharing only
    a vertex, or a bow-tie) is copied once per fan, so each shell gets its
    own vertices. ``check('pieces')`` is called between passes and per shell.

    Returns
    -------
    shells : list of _Mesh
        One per connected piece.
    step : StepReport
        Counts: ``shells``, ``nonmanifold_edges``, ``split_vertices``.

    """
    faces = mesh.faces
    n_faces, n_vertices = len(faces), len(mesh.vertices)
    slot = np.tile(np.arange(3), n_faces)
    occ_face = np.repeat(np.arange(n_faces), 3)
    a, b = faces.ravel(), faces[:, [1, 2, 0]].ravel()
    key = np.minimum(a, b) * n_vertices + np.maximum(a, b)
    order = np.argsort(key, kind='stable')
    _, start, count = np.unique(key[order], return_index=True, return_counts=True)
    pair_start = start[count == 2]
    p, q = order[pair_start], order[pair_start + 1]       # the two uses of a 2-face edge
    corner = 3 * occ_face + slot                          # corner of a at use p
    corner_next = 3 * occ_face + (slot + 1) % 3           # corner of b at use p
    same = a[q] == a[p]                                   # q runs the edge the same way
    # join the corner of a (and of b) in p's face with the one in q's face
    rows = np.concatenate([corner[p], corner_next[p]])
    cols = np.concatenate([np.where(same, corner[q], corner_next[q]),
                           np.where(same, corner_next[q], corner[q])])
    n_c = 3 * n_faces
    check('pieces')
    _, fan = connected_components(coo_matrix((np.ones(len(rows)), (rows, cols)),
                                             shape=(n_c, n_c)), directed=False)
    _, fan_vertex = np.unique(fan, return_inverse=True)   # one new vertex per fan
    new_faces = fan_vertex.reshape(-1, 3)
    source = np.empty(fan_vertex.max() + 1, dtype=np.int64)
    source[fan_vertex] = faces.ravel()
    split = len(source) - n_vertices
    adjacency = coo_matrix((np.ones(len(p)), (occ_face[p], occ_face[q])),
                           shape=(n_faces, n_faces))
    n_shells, shell_of = connected_components(adjacency, directed=False)
    check('pieces')
    shells = []
    order = np.argsort(shell_of, kind='stable')     # faces of each shell, in order
    bounds = np.searchsorted(shell_of[order], np.arange(n_shells + 1))
    for s in range(n_shells):
        check('pieces')
        chosen = order[bounds[s]:bounds[s + 1]]
        f = new_faces[chosen]
        used, local = np.unique(f, return_inverse=True)
        src = source[used]
        shells.append(_Mesh(mesh.vertices[src], local.reshape(-1, 3),
                            mesh.vertex_origin[src], mesh.face_origin[chosen]))
    nonmanifold = int((count > 2).sum())
    messages = [f'{n_shells} shells (pieces connected by shared edges)']
    if nonmanifold:
        messages.append(f'{nonmanifold} edges are shared by more than two faces (pieces '
                        'touching along an edge): split there')
    if split:
        messages.append(f'{split} vertex copies made where pieces or fans meet at a '
                        'vertex only (or along an edge)')
    counts = {'shells': n_shells, 'nonmanifold_edges': nonmanifold, 'split_vertices': split}
    return shells, StepReport('pieces', counts, tuple(messages))


def fill_holes(shells: list, tol: Tolerances, size: float, *, check=never) -> tuple:
    """
    Close each open boundary loop when the filling is unambiguous.

    A loop is filled by a fan to a new vertex at its centroid when all its
    vertices lie within ``tol.hole_plane * size`` of its best-fit plane and
    every fan triangle turns the same way in that plane (the loop is
    star-shaped about its centroid): then the cap is the flat disc the loop
    bounds. Any other loop raises :class:`MeshValidationError` naming it.
    ``check('holes')`` is called per shell and per loop.

    Returns
    -------
    shells : list of _Mesh
        With their holes capped.
    step : StepReport
        Counts: ``holes``, ``filled``, ``cap_faces``, ``sheets_dropped`` (open
        shells that are flat: they bound no volume, e.g. the shared face of
        two pieces touching face to face with different triangulations).

    """
    out, messages, refused = [], [], []
    n_holes = n_faces = sheets = 0
    for index, shell in enumerate(shells):
        check('holes')
        loops = _boundary_loops(shell.faces)
        if loops and _is_flat(shell.vertices, tol.hole_plane * size):
            sheets += 1
            messages.append(f'dropped a flat open sheet of {len(shell.faces)} faces (input '
                            f'faces {_some(shell.face_origin)}): a face two touching pieces '
                            'share, or a stray patch; it bounds no volume')
            continue
        n_holes += len(loops)
        for loop in loops:
            check('holes')
            points = shell.vertices[loop]
            centre = points.mean(axis=0)
            length = float(np.linalg.norm(points - np.roll(points, -1, axis=0), axis=1).sum())
            where = (f'boundary of {len(loop)} edges, length {length:.4g} m, centroid '
                     f'{np.array2string(centre, precision=4)} m, through input vertices '
                     f'{_some(shell.vertex_origin[loop])}')
            if not _star_planar(points, centre, tol.hole_plane * size):
                refused.append(where)
                continue
            k = len(shell.vertices)
            # the loop runs as the faces' edges a -> b: the cap runs b -> a
            cap = np.column_stack([np.roll(loop, -1), loop, np.full(len(loop), k)])
            shell = _Mesh(np.vstack([shell.vertices, centre]), np.vstack([shell.faces, cap]),
                          np.append(shell.vertex_origin, -1),
                          np.append(shell.face_origin, np.full(len(loop), -1)))
            n_faces += len(loop)
            messages.append(f'filled a planar hole in shell {index}: {where}')
        out.append(shell)
    if refused:
        raise MeshValidationError(
            f'holes: {len(refused)} of {n_holes} open boundary loops cannot be filled '
            'unambiguously (not planar within tolerance or not star-shaped): '
            + '; '.join(refused) + '. Close them in the mesh (or cap them) and retry')
    counts = {'holes': n_holes, 'filled': n_holes, 'cap_faces': n_faces, 'sheets_dropped': sheets}
    return out, StepReport('holes', counts, tuple(messages))


def orient_shells(shells: list, *, check=never) -> tuple:
    """
    Wind each shell consistently and outward; drop interior cavities.

    Winding is made consistent by a breadth-first walk over the faces from
    face 0 (as :func:`trimesh.repair.fix_winding`, which needs networkx). A
    shell's orientation is the sign of its volume about its own vertex
    centroid (the same value about any point for a closed shell, but
    computed where it loses no precision). A negative shell inside another
    shell is a cavity (unreachable by the fingers): dropped. Other negative
    shells are inside out: flipped. A positive shell inside another is left
    for the union to absorb (counted). ``check('orient')`` is called per
    shell (twice: winding, then containment).

    Returns
    -------
    shells : list of _Mesh
        Outward shells.
    step : StepReport
        Counts: ``rewound_faces``, ``flipped_shells``, ``cavities_dropped``,
        ``contained_shells``.

    """
    volumes, rewound = [], 0
    for shell in shells:
        check('orient')
        flip = _winding_flips(shell.faces)
        rewound += int(flip.sum())
        shell.faces = np.where(flip[:, None], shell.faces[:, ::-1], shell.faces)
        volumes.append(_volume(shell.vertices, shell.faces))
    volumes = np.array(volumes)
    outward = [i for i in range(len(shells)) if volumes[i] > 0]
    kept, messages = [], []
    cavities = flipped = contained = 0
    for i, shell in enumerate(shells):
        check('orient')
        host = _host_shell(shells, i, outward)
        if volumes[i] < 0 and host is not None:
            cavities += 1
            messages.append(f'dropped an interior cavity (inward shell of {len(shell.faces)} '
                            f'faces, volume {-volumes[i]:.4g} m^3, inside shell {host}; input '
                            f'faces {_some(shell.face_origin)})')
            continue
        if volumes[i] < 0:
            flipped += 1
            shell.faces = shell.faces[:, ::-1].copy()
            messages.append(f'flipped an inside-out shell of {len(shell.faces)} faces '
                            f'(input faces {_some(shell.face_origin)})')
        elif host is not None:
            contained += 1
            messages.append(f'a shell of {len(shell.faces)} faces lies inside shell {host}: '
                            'absorbed by the union')
        kept.append(shell)
    if rewound:
        messages.insert(0, f'rewound {rewound} faces to a consistent winding')
    counts = {'rewound_faces': rewound, 'flipped_shells': flipped,
              'cavities_dropped': cavities, 'contained_shells': contained}
    return kept, StepReport('orient', counts, tuple(messages))


def union_pieces(shells: list, tol: Tolerances, size: float, *, check=never) -> tuple:
    """
    Union the shells that touch or nearly touch; keep far-apart ones separate.

    Shells are grouped when their bounding boxes, grown by ``tol.weld *
    size``, overlap (chains included). A group of one is kept as it is. In a
    larger group, each vertex outside another shell of the group and within
    the tolerance of its surface is snapped onto that surface (nearly
    touching pieces become touching ones), then manifold3d unions the group
    (float64). The union's outward shells are bodies; its inward ones are
    voids enclosed by the pieces: dropped. Pieces that touch only along an
    edge or at a vertex have a non-manifold union, which manifold returns
    as separate bodies. ``check('union')`` is called per group, per pair of
    shells snapped and per component of a union (one boolean union is one
    uninterrupted library call).

    Returns
    -------
    bodies : list of _Mesh
        Closed outward shells (the index map is lost through a union: -1).
    step : StepReport
        Counts: ``groups``, ``unioned_shells``, ``snapped_vertices``,
        ``bodies``, ``voids_dropped``.

    """
    groups = _touch_groups(shells, tol.weld * size)
    bodies, messages = [], []
    snapped = unioned = voids = 0
    for group in groups:
        check('union')
        if len(group) == 1:
            bodies.append(shells[group[0]])
            continue
        members = [shells[i] for i in group]
        snapped += _snap_near_vertices(members, tol.weld * size, tol.zero * size, check)
        merged = _manifold_union(members)
        check('union')
        unioned += len(group)
        parts = _components(merged, check)
        out = [part for part in parts if _volume(part.vertices, part.faces) > 0]
        voids += len(parts) - len(out)
        bodies.extend(out)
        messages.append(f'unioned {len(group)} touching or overlapping shells into '
                        f'{len(out)} solid(s)')
    if snapped:
        messages.append(f'snapped {snapped} vertices within {tol.weld * size:.3g} m onto a '
                        'neighbouring piece (nearly touching pieces)')
    if voids:
        messages.append(f'dropped {voids} voids enclosed by the pieces (unreachable)')
    if len(bodies) > 1:
        messages.append(f'{len(bodies)} separate bodies (farther apart than '
                        f'{tol.weld * size:.3g} m, or touching only along an edge or at a '
                        'vertex): each is planned on separately')
    counts = {'groups': len(groups), 'unioned_shells': unioned, 'snapped_vertices': snapped,
              'bodies': len(bodies), 'voids_dropped': voids}
    return bodies, StepReport('union', counts, tuple(messages))


def clean_bodies(bodies: list, tol: Tolerances, size: float, *, check=never) -> tuple:
    """
    Collapse near-duplicate vertices and tiny edges, drop degenerate faces.

    Vertices of a body within ``tol.weld * size`` of each other collapse
    onto the lowest-numbered one (the surface moves less than that), faces
    that then repeat a vertex are dropped, and coincident opposite face
    pairs cancel. Bodies the union did not touch are left as they are.
    ``check('clean')`` is called per body (and within, as normalise does).

    Returns
    -------
    bodies : list of _Mesh
        Cleaned.
    step : StepReport
        Counts: ``collapsed_vertices``, ``dropped_faces``.

    """
    out, collapsed, dropped = [], 0, 0
    for body in bodies:
        check('clean')
        if not body.unioned and (body.face_origin >= 0).all():
            out.append(body)
            continue
        n_faces = len(body.faces)
        mesh, step = normalise(body.vertices, body.faces, tol, size,
                               check=lambda _: check('clean'))
        collapsed += step.counts['welded_vertices']
        dropped += n_faces - len(mesh.faces)
        mesh.vertex_origin = body.vertex_origin[mesh.vertex_origin]
        mesh.face_origin = body.face_origin[mesh.face_origin]
        out.append(mesh)
    messages = []
    if collapsed or dropped:
        messages.append(f'collapsed {collapsed} near-duplicate vertices (tiny edges) left by '
                        f'the union and dropped {dropped} faces that degenerated')
    return out, StepReport('clean', {'collapsed_vertices': collapsed, 'dropped_faces': dropped},
                           tuple(messages))


def flatten_bodies(bodies: list, tol: Tolerances, size: float, check=never) -> tuple:
    """
    Remove the flat vertices of each body (:func:`flat_vertices.flatten`).

    ``check('flatten')`` runs before each body (the deadline, :mod:`limits`).

    Returns
    -------
    bodies : list of _Mesh
        Without their removable flat vertices (a body with none is returned
        as it is, and so is one whose flattened mesh would not validate).
    step : StepReport
        Counts: ``removed_planar``, ``removed_crease``, ``kept_unsafe``,
        ``vertices``, ``faces``, ``max_move`` (m), ``bodies_left_as_they_were``.

    """
    out, results, left = [], [], []
    for index, body in enumerate(bodies):
        check('flatten')
        result = flatten(body.vertices, body.faces, tol, size)
        if result.n_removed:
            try:  # a flattened body that would not validate is left as it was
                Polyhedron.from_arrays(result.vertices, result.faces, tol=tol)
            except MeshValidationError as exc:
                left.append(f'body {index}: without its {result.n_removed} flat vertices it '
                            f'would not be a valid polyhedron ({exc}): left as it was')
                result = flatten(body.vertices, body.faces, tol, size, max_rounds=0)
        results.append((result, body.vertex_origin))
        if not result.n_removed:
            out.append(body)
            continue
        made = result.face_index < 0
        face_origin = np.where(made, -1, body.face_origin[np.where(made, 0, result.face_index)])
        out.append(_Mesh(result.vertices, result.faces, body.vertex_origin[result.vertex_index],
                         face_origin))
    counts, messages = describe_flatten(results, tol.hole_plane * size)
    counts['bodies_left_as_they_were'] = len(left)
    return out, StepReport('flatten', counts, messages + tuple(left))


def _valid_mesh(body: Polyhedron, vertices) -> _Mesh:
    """Return a valid input's polyhedron as a working mesh, vertices mapped to the input's."""
    if len(body.vertices) == len(vertices) and np.array_equal(body.vertices, vertices):
        origin = np.arange(len(vertices))
    else:  # from_arrays dropped unreferenced vertices or merged coincident ones
        origin = cKDTree(vertices).query(body.vertices)[1]
    return _Mesh(np.array(body.vertices), np.array(body.faces), origin, np.arange(len(body.faces)))


def validate_bodies(bodies: list, tol: Tolerances, *, check=never) -> tuple:
    """
    Build a :class:`Polyhedron` per body (the final validator), largest first.

    ``check('validate')`` is called per body and within its validation.

    Returns
    -------
    polys : list of Polyhedron
        Sorted by volume, decreasing.
    step : StepReport
        Counts: ``bodies``, ``faces`` (total), ``volume`` (m^3, total).

    """
    polys = []
    for index, body in enumerate(bodies):
        try:
            polys.append(Polyhedron.from_arrays(body.vertices, body.faces, tol=tol,
                                                check=check))
        except MeshValidationError as exc:
            raise MeshValidationError(f'validate: body {index} ({len(body.faces)} faces) is '
                                      f'still not a closed polyhedron: {exc}') from exc
    volumes = [_volume(p.vertices, p.faces) for p in polys]
    order = np.argsort(volumes, kind='stable')[::-1]
    polys = [polys[i] for i in order]
    volumes = [float(volumes[i]) for i in order]
    counts = {'bodies': len(polys), 'faces': int(sum(p.n_faces for p in polys)),
              'volume': float(sum(volumes))}
    messages = [f'{len(polys)} closed polyhedra, volumes '
                + ', '.join(f'{v:.6g}' for v in volumes) + ' m^3']
    return polys, StepReport('validate', counts, tuple(messages))


# ------------------------------------------------------------------ helpers
def _write_ply64(path, vertices, faces):
    """Binary little-endian PLY with double vertices and int32 faces."""
    header = ('ply\nformat binary_little_endian 1.0\n'
              f'element vertex {len(vertices)}\n'
              'property double x\nproperty double y\nproperty double z\n'
              f'element face {len(faces)}\nproperty list uchar int vertex_indices\n'
              'end_header\n')
    rows = np.zeros(len(faces), dtype=[('n', 'u1'), ('v', '<i4', (3,))])
    rows['n'], rows['v'] = 3, faces
    with open(path, 'wb') as stream:
        stream.write(header.encode('ascii'))
        stream.write(np.ascontiguousarray(vertices, dtype='<f8').tobytes())
        stream.write(rows.tobytes())


def _as_arrays(vertices, faces):
    try:
        vertices = np.array(vertices, dtype=np.float64)
        faces_in = np.asarray(faces)
    except (TypeError, ValueError) as exc:
        raise MeshValidationError(f'normalise: arrays are not numeric: {exc}') from exc
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise MeshValidationError(f'normalise: vertices must be (n, 3), got {vertices.shape}')
    if faces_in.ndim != 2 or faces_in.shape[1] != 3 or len(faces_in) == 0:
        raise MeshValidationError(f'normalise: faces must be (m, 3), got {faces_in.shape}')
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise MeshValidationError(f'normalise: {int(bad.sum())} vertices are NaN or infinite: '
                                  f'input vertices {_some(np.flatnonzero(bad))}; fix the file')
    if not np.issubdtype(faces_in.dtype, np.integer) and (
            not np.isfinite(faces_in).all() or (faces_in != np.round(faces_in)).any()):
        raise MeshValidationError('normalise: face indices must be integers')
    faces = faces_in.astype(np.int64)
    out = ((faces < 0) | (faces >= len(vertices))).any(axis=1)
    if out.any():
        raise MeshValidationError(
            f'normalise: {int(out.sum())} faces index a vertex outside 0..{len(vertices) - 1}: '
            f'input faces {_some(np.flatnonzero(out))}')
    return vertices, faces


def _some(indices) -> str:
    indices = [int(i) for i in np.asarray(indices).ravel()]
    text = ', '.join(str(i) for i in indices[:_SHOWN])
    return text + (', ...' if len(indices) > _SHOWN else '')


def _volume(vertices, faces) -> float:
    """Signed volume about the vertex centroid (m^3; positive when outward)."""
    tri = vertices[faces] - vertices.mean(axis=0)
    return float(np.einsum('ij,ij->', tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0)


def _unique_faces(faces):
    """Keep-mask, same-winding copies dropped, opposite-winding faces cancelled."""
    key = np.sort(faces, axis=1)
    first = np.argmin(faces, axis=1)
    rolled = faces[np.arange(len(faces))[:, None], (first[:, None] + np.arange(3)) % 3]
    parity = np.where(rolled[:, 1] < rolled[:, 2], 1, -1)  # winding as seen on the sorted key
    _, group, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    group = group.ravel()
    winding_sum = np.bincount(group, weights=parity)
    mixed = np.abs(winding_sum) != counts                   # both windings present
    keep = np.zeros(len(faces), dtype=bool)
    _, head = np.unique(group, return_index=True)
    keep[head] = True
    keep &= ~mixed[group]
    duplicate = int((counts[~mixed] - 1).sum())
    glued = int(counts[mixed].sum())
    return keep, duplicate, glued


def _boundary_loops(faces) -> list:
    """Return the loops of boundary edges, as vertex arrays in the faces' direction."""
    a, b = faces.ravel(), faces[:, [1, 2, 0]].ravel()
    key = np.sort(np.column_stack([a, b]), axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    open_edge = counts[inverse.ravel()] == 1
    following = dict(zip(a[open_edge].tolist(), b[open_edge].tolist()))
    loops = []
    while following:
        start, loop = next(iter(following)), []
        v = start
        while v in following:
            loop.append(v)
            v = following.pop(v)
        if v != start:
            raise MeshValidationError(
                f'holes: an open boundary through vertices {loop[:_SHOWN]} does not close '
                '(a boundary crossing itself); repair the mesh')
        loops.append(np.array(loop))
    return loops


def _is_flat(points, flatness) -> bool:
    """Tell whether all ``points`` lie within ``flatness`` of one plane."""
    centred = points - points.mean(axis=0)
    return bool(np.abs(centred @ np.linalg.svd(centred)[2][2]).max() <= flatness)


def _star_planar(points, centre, flatness) -> bool:
    """Tell whether a loop is planar within ``flatness`` and star-shaped about ``centre``."""
    if not _is_flat(points, flatness):
        return False
    normal = np.linalg.svd(points - centre)[2][2]
    turn = np.cross(points - centre, np.roll(points, -1, axis=0) - centre) @ normal
    return bool((turn > 0).all() or (turn < 0).all())


def _winding_flips(faces) -> np.ndarray:
    """(nf,) bool: faces to flip so every shared edge runs both ways (edge-connected faces)."""
    a, b = faces.ravel(), faces[:, [1, 2, 0]].ravel()
    n_vertices, n_faces = int(faces.max()) + 1, len(faces)
    key = np.minimum(a, b) * n_vertices + np.maximum(a, b)
    order = np.argsort(key, kind='stable')
    _, start, count = np.unique(key[order], return_index=True, return_counts=True)
    p, q = order[start[count == 2]], order[start[count == 2] + 1]
    same = (a[p] == a[q]).astype(np.int8) + 1            # 2: same direction, 1: consistent
    fp, fq = p // 3, q // 3
    relation = coo_matrix((np.concatenate([same, same]),
                           (np.concatenate([fp, fq]), np.concatenate([fq, fp]))),
                          shape=(n_faces, n_faces)).tocsr()
    walk, parent = breadth_first_order(relation, 0, directed=False, return_predecessors=True)
    flip = np.zeros(n_faces, dtype=bool)
    for face in walk[1:]:
        flip[face] = flip[parent[face]] ^ (relation[parent[face], face] == 2)
    # flip the fewer faces (the shell's orientation is decided afterwards, by its volume)
    return ~flip if 2 * flip.sum() > n_faces else flip


def _bounds(shell) -> np.ndarray:
    return np.array([shell.vertices.min(axis=0), shell.vertices.max(axis=0)])


def _host_shell(shells, i, outward):
    """Index of an outward shell wholly containing shell ``i``, else None."""
    box = _bounds(shells[i])
    for j in outward:
        if j == i:
            continue
        other = _bounds(shells[j])
        if (other[0] <= box[0]).all() and (box[1] <= other[1]).all():
            if shells[j].trimesh().contains(shells[i].vertices[:1])[0]:
                return j
    return None


def _touch_groups(shells, gap) -> list:
    """Group shells whose bounding boxes grown by ``gap`` overlap (chained)."""
    boxes = np.array([_bounds(s) for s in shells])
    lo, hi = boxes[:, 0] - gap, boxes[:, 1] + gap
    overlap = ((lo[:, None] <= hi[None]) & (lo[None] <= hi[:, None])).all(axis=2)
    _, label = connected_components(coo_matrix(overlap), directed=False)
    return [np.flatnonzero(label == k).tolist() for k in range(label.max() + 1)]


def _snap_near_vertices(members, gap, floor, check=never) -> int:
    """Move vertices outside a neighbour, ``floor`` to ``gap`` from it, onto it (in place)."""
    snapped = 0
    for i, shell in enumerate(members):
        for j, other in enumerate(members):
            if i == j:
                continue
            check('union')
            box = _bounds(other)
            near = ((shell.vertices >= box[0] - gap) & (shell.vertices <= box[1] + gap)).all(1)
            if not near.any():
                continue
            target = other.trimesh()
            points = shell.vertices[near]
            closest, distance, _ = trimesh.proximity.closest_point(target, points)
            move = (distance > floor) & (distance <= gap)
            if move.any():
                move[move] = ~target.contains(points[move])
            index = np.flatnonzero(near)[move]
            shell.vertices[index] = closest[move]
            snapped += len(index)
    return snapped


def _manifold_union(members) -> _Mesh:
    """Union of closed outward shells with manifold3d in float64."""
    import manifold3d
    solids = [manifold3d.Manifold(mesh=manifold3d.Mesh64(
        vert_properties=np.ascontiguousarray(m.vertices, dtype=np.float64),
        tri_verts=np.ascontiguousarray(m.faces, dtype=np.uint64))) for m in members]
    for shell, solid in zip(members, solids):
        if solid.status() != manifold3d.Error.NoError:
            raise MeshValidationError(
                f'union: a piece of {len(shell.faces)} faces (input faces '
                f'{_some(shell.face_origin)}) is not a closed manifold for the boolean '
                f'engine ({solid.status()}); repair that piece')
    result = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add).to_mesh64()
    vertices = np.array(result.vert_properties, dtype=np.float64)[:, :3]
    faces = np.array(result.tri_verts, dtype=np.int64)
    return _Mesh(vertices, faces, *_union_origins(members, vertices, faces), unioned=True)


def _union_origins(members, vertices, faces) -> tuple:
    """
    Return ``(vertex_origin, face_origin)`` of a union's output: the input ones it lies on.

    Found after the boolean, so they do not change it (manifold3d's own
    face ids would: distinct ids stop it merging coplanar triangles). A
    triangle of the union lies in an input face, the one nearest its
    centroid; a vertex the union kept where an input vertex was names it.
    Made ones, and anything farther than float noise, get -1.
    """
    size = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    shift = np.cumsum([0] + [len(m.vertices) for m in members])[:-1]
    joined = trimesh.Trimesh(np.concatenate([m.vertices for m in members]),
                             np.concatenate([m.faces + k for m, k in zip(members, shift)]),
                             process=False)
    _, distance, triangle = joined.nearest.on_surface(vertices[faces].mean(axis=1))
    face_origin = np.concatenate([m.face_origin for m in members])[triangle]
    face_origin = np.where(distance <= 1e-12 * size, face_origin, -1)
    distance, index = cKDTree(joined.vertices).query(vertices)
    vertex_origin = np.concatenate([m.vertex_origin for m in members])[index]
    return np.where(distance == 0.0, vertex_origin, -1), face_origin


def _components(mesh: _Mesh, check=never) -> list:
    """Split a closed mesh into its edge-connected shells."""
    if len(mesh.faces) == 0:
        return []
    shells, _ = split_pieces(mesh, check=lambda _: check('union'))
    for shell in shells:
        shell.unioned = mesh.unioned
    return shells


def body_of_grasp(bodies, p1, p2) -> int:
    """
    Return the index of the body both finger points lie on.

    With one body that is body 0 (the on-surface check is the planner's).
    With several, each point belongs to the body whose surface is nearest;
    a grasp across two bodies is refused: the paper's two fingers cage one
    solid.

    Parameters
    ----------
    bodies : sequence of Polyhedron
        The separate bodies of one object (``PreparedObject.bodies``).
    p1, p2 : (3,) float
        The finger points (metres).

    Raises
    ------
    GraspRequestError
        The two points are nearest to different bodies.

    """
    if len(bodies) == 1:
        return 0
    owners = [_nearest_body(bodies, np.asarray(p, dtype=float).reshape(3)) for p in (p1, p2)]
    if owners[0] != owners[1]:
        raise GraspRequestError(
            f'the finger points lie on different bodies ({owners[0]} and {owners[1]}): the '
            f'object has {len(bodies)} separate bodies (pieces farther apart than the weld '
            'tolerance); grasp one of them')
    return owners[0]


def _nearest_body(bodies, point) -> int:
    """Index of the body whose surface is nearest to ``point`` (3,)."""
    distances = [float(body.trimesh.nearest.on_surface(point[None, :])[1][0]) for body in bodies]
    return int(np.argmin(distances))
