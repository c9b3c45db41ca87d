"""
From a command-line MESH argument to the prepared bodies the planner plans on.

One path for every command (``solve``, ``grasps``, ``prepare``): a bundled
name or a file (any format trimesh reads, or a URDF) goes through the
object pipeline (:mod:`cage_planner.core.object_pipeline`: units, weld,
pieces, holes, orientation, union, clean, validation), so a multi-piece,
seamed or millimetre mesh is planned on as the solid it describes. A mesh
that already is one valid polyhedron passes through unchanged.

A bundled single solid in metres skips the pipeline's validation, which
needs scipy (its import alone is 0.3 s, most of what ``solve`` took): its
arrays are fixed, and test/test_startup.py checks that :func:`bundled_solid`
gives exactly what ``prepare_object`` gives for each (the same arrays and
polygon faces, the same report), as a worker trusts a validated polyhedron
(``Polyhedron.prevalidated``).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from ..core import CagePlannerError, Polyhedron, TOL
from ..core.object_pipeline import (convert_units, PipelineReport, prepare_mesh_file,
                                    prepare_object, PreparedObject, StepReport, UNITS)
from ..objects import bundled


@dataclass(frozen=True)
class LoadedObject:
    """
    A MESH argument, prepared.

    Attributes
    ----------
    name : str
        What the user named (a path or a bundled name).
    prepared : PreparedObject
        Bodies in metres, largest first, and the pipeline's report.

    """

    name: str
    prepared: PreparedObject

    @property
    def bodies(self) -> list[Polyhedron]:
        """Return the prepared solids, largest first; vertices in metres."""
        return self.prepared.bodies

    def describe(self) -> str:
        """Return one line: name, bodies, their sizes, the unit."""
        sizes = ', '.join(f'{b.n_vertices} vertices, {len(b.faces)} triangles, '
                          f'{b.n_faces} faces' for b in self.bodies)
        unit = self.prepared.input_unit
        scaled = '' if unit == 'm' and self.prepared.factor == 1.0 else (
            f'; input in {unit}, x{self.prepared.factor:g} to metres')
        plural = 'body' if len(self.bodies) == 1 else 'bodies'
        return f'object: {self.name} ({len(self.bodies)} {plural}: {sizes}; lengths in m{scaled})'

    def to_dict(self) -> dict:
        """Return the JSON form: name, unit, bodies and the pipeline report."""
        return {'name': self.name, 'unit': 'm', 'input_unit': self.prepared.input_unit,
                'factor': self.prepared.factor,
                'bodies': [{'vertices': b.n_vertices, 'triangles': len(b.faces),
                            'faces': b.n_faces}
                           for b in self.bodies],
                'pipeline': self.prepared.report.to_dict()}


def add_object_options(parser: argparse.ArgumentParser, save: bool = True) -> None:
    """Add MESH and the options every command shares: --units, --scale (and --save-mesh)."""
    parser.add_argument('mesh', help='mesh file (STL, OBJ, PLY, OFF, GLB, ...), a URDF (its '
                                     'first link), or a bundled mesh name')
    parser.add_argument('--units', choices=sorted(UNITS), default=None,
                        help="unit of the file's coordinates and of --grasp (default m); "
                             'results are in metres')
    parser.add_argument('--scale', type=float, default=1.0, metavar='S',
                        help='extra factor on the coordinates and on --grasp (default 1)')
    if save:
        parser.add_argument('--save-mesh', metavar='OUT', default=None,
                            help='also write the prepared solid(s) the planner uses (format '
                                 'from the suffix: .ply, .obj, .off, .stl)')


def load_object(args: argparse.Namespace) -> LoadedObject:
    """
    Prepare the object named by ``args.mesh`` with ``args.units`` and ``args.scale``.

    Writes ``args.save_mesh`` when given.

    Raises
    ------
    CagePlannerError
        Neither a file nor a bundled name, or a pipeline step refused.

    """
    name = args.mesh
    path = Path(name)
    if path.is_file():
        prepared = prepare_mesh_file(path, units=args.units, scale=args.scale)
    elif name in bundled.names() and args.units in (None, 'm') and args.scale == 1.0:
        prepared = bundled_solid(name)
    elif name in bundled.names() + bundled.piece_names():
        vertices, faces = bundled.arrays(name)  # numpy alone for most (no trimesh import)
        prepared = prepare_object(vertices, faces, units=args.units or 'm', scale=args.scale)
    else:
        known = ', '.join(bundled.names() + bundled.piece_names())
        raise CagePlannerError(
            f'{name!r} is neither a mesh file nor a bundled mesh (bundled: {known})')
    loaded = LoadedObject(name, prepared)
    if getattr(args, 'save_mesh', None):
        prepared.write(args.save_mesh)
    return loaded


def bundled_solid(name: str) -> PreparedObject:
    """
    Return what ``prepare_object`` gives for bundled single solid ``name``, in metres.

    Its pass-through (one valid closed polyhedron, unchanged), without
    validating again (module doc): no scipy, no trimesh import.
    """
    vertices, faces = bundled.arrays(name)
    _, units = convert_units('m', 1.0)
    validate = StepReport('validate', {'valid_as_given': 1, 'bodies': 1}, (
        'already one closed polyhedron: passed through unchanged',))
    return PreparedObject([Polyhedron.prevalidated(vertices, faces, TOL)],
                          PipelineReport((units, validate)), 'm', 1.0)
