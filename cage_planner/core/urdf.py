"""
The object of a URDF file: its first link's geometry as one triangle soup.

Read with :mod:`xml.etree.ElementTree` (no ROS). The link's ``<collision>``
elements are used, else its ``<visual>`` ones; every one is a piece of the
object (a convex decomposition lists many), placed by its ``<origin xyz
rpy>``. A ``<mesh filename=... scale="sx sy sz"/>`` is read with trimesh; a
relative filename resolves against the URDF's folder and
``package://name/rest`` against the first parent folder holding ``name/``.
``<box>``, ``<cylinder>`` and ``<sphere>`` become trimesh primitives. URDF
lengths are metres.
"""

from pathlib import Path
import xml.etree.ElementTree as ElementTree

import numpy as np
import trimesh

from .exceptions import MeshValidationError

#: Subdivisions of a URDF ``<sphere>`` (an icosphere, 1280 faces).
SPHERE_SUBDIVISIONS = 3
#: Sections of a URDF ``<cylinder>``.
CYLINDER_SECTIONS = 64


def load_urdf_mesh(path) -> tuple:
    """
    Return the first link's geometry: vertices (nv, 3) float (m), faces (nf, 3) int.

    Raises
    ------
    MeshValidationError
        Unreadable XML, no link, no geometry, or a mesh file not found.

    """
    path = Path(path)
    try:
        root = ElementTree.parse(path).getroot()
    except ElementTree.ParseError as exc:
        raise MeshValidationError(f'urdf: cannot parse {path}: {exc}') from exc
    link = root.find('link')
    if link is None:
        raise MeshValidationError(f'urdf: {path} has no <link>')
    elements = link.findall('collision') or link.findall('visual')
    pieces = [_piece(element, path) for element in elements
              if element.find('geometry') is not None]
    pieces = [p for p in pieces if p is not None]
    if not pieces:
        raise MeshValidationError(
            f'urdf: link {link.get("name")!r} of {path} has no collision or visual mesh '
            '(nor box, cylinder, sphere); add a <collision><geometry><mesh filename=.../>')
    mesh = trimesh.util.concatenate(pieces)
    return np.array(mesh.vertices, dtype=np.float64), np.array(mesh.faces, dtype=np.int64)


def _piece(element, urdf_path):
    geometry = element.find('geometry')
    mesh = _geometry_mesh(geometry, urdf_path)
    if mesh is None:
        return None
    origin = element.find('origin')
    if origin is not None:
        xyz = _floats(origin.get('xyz', '0 0 0'), 3)
        rpy = _floats(origin.get('rpy', '0 0 0'), 3)
        matrix = trimesh.transformations.euler_matrix(*rpy, axes='sxyz')
        matrix[:3, 3] = xyz
        mesh.apply_transform(matrix)
    return mesh


def _geometry_mesh(geometry, urdf_path):
    shape = geometry.find('mesh')
    if shape is not None:
        target = _resolve(shape.get('filename', ''), urdf_path)
        try:
            mesh = trimesh.load(target, process=False, force='mesh')
        except Exception as exc:  # trimesh raises many types for bad files
            raise MeshValidationError(f'urdf: cannot read mesh {target}: {exc}') from exc
        mesh = trimesh.Trimesh(np.array(mesh.vertices, dtype=np.float64),
                               np.array(mesh.faces), process=False)
        mesh.vertices = mesh.vertices * _floats(shape.get('scale', '1 1 1'), 3)
        return mesh
    if (shape := geometry.find('box')) is not None:
        return trimesh.creation.box(extents=_floats(shape.get('size'), 3))
    if (shape := geometry.find('cylinder')) is not None:
        return trimesh.creation.cylinder(radius=float(shape.get('radius')),
                                         height=float(shape.get('length')),
                                         sections=CYLINDER_SECTIONS)
    if (shape := geometry.find('sphere')) is not None:
        return trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS,
                                          radius=float(shape.get('radius')))
    return None


def _resolve(filename: str, urdf_path: Path) -> Path:
    """Path of a URDF mesh filename (relative, file://, package://name/...)."""
    if filename.startswith('file://'):
        filename = filename[len('file://'):]
    if filename.startswith('package://'):
        name, _, rest = filename[len('package://'):].partition('/')
        for folder in urdf_path.resolve().parents:
            if (folder / name).is_dir():
                return folder / name / rest
            if folder.name == name:
                return folder / rest
        raise MeshValidationError(
            f'urdf: mesh {filename}: no folder {name}/ above {urdf_path.parent}')
    target = Path(filename)
    target = target if target.is_absolute() else urdf_path.parent / target
    if not target.is_file():
        raise MeshValidationError(f'urdf: mesh file not found: {target} (from {filename!r})')
    return target


def _floats(text, n) -> np.ndarray:
    values = np.array(str(text).split(), dtype=np.float64)
    if len(values) != n:
        raise MeshValidationError(f'urdf: expected {n} numbers, got {text!r}')
    return values
