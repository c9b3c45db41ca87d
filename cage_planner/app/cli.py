"""
Command line: ``cage-planner solve | grasps | meshes | demo``.

A stable contract (other tools parse it): ``solve --json`` prints one JSON
object on stdout (README, "Output format"); errors go to stderr with exit
status 2 for bad input and 1 for anything unexpected. An object that slips
out when squeezed is an answer (``"caged": false``), exit status 0.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time

import numpy as np

from . import report
from .loading import add_object_options, load_object
from ..core import CagePlannerError, plan_cage, Polyhedron, TOL
from ..core.immobilizing import find_grasps_on_bodies
from ..core.object_pipeline import body_of_grasp
from ..core.planner import cage_depth
from ..objects import bundled as bundled_meshes

_NEGATIVE_NUMBER = re.compile(r'^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$')


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except CagePlannerError as exc:
        print(f'cage-planner: error: {exc}', file=sys.stderr)
        return 2


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='cage-planner',
        description='Two-finger squeezing caging sets of a polyhedron by contact-space search.')
    sub = parser.add_subparsers(dest='command', required=True, parser_class=_Subparser)

    solve = sub.add_parser('solve', help='caging sets for a requested two-finger grasp')
    add_object_options(solve)
    solve.add_argument('--grasp', nargs=6, type=float,
                       metavar=('X1', 'Y1', 'Z1', 'X2', 'Y2', 'Z2'),
                       help="finger points on the surface (default: the bundled mesh's "
                            'demo grasp)')
    solve.add_argument('--json', action='store_true', help='print one JSON object')
    solve.add_argument('--plot', metavar='FILE.png', help='write the closed-list plot (Fig. 3)')
    solve.add_argument('--plot-3d', metavar='FILE.png',
                       help='write a 3D plot: the object, the explored contacts, the escape '
                            'path and the grasps')
    solve.add_argument('--count', action='store_true',
                       help='also count every node of G (nodes_total; O(n^2) time: 75 s at '
                            '9k faces). Off by default: nodes_total is then null')
    solve.add_argument('--no-count', action='store_true',
                       help='accepted for compatibility and ignored: not counting is the '
                            'default now')
    solve.add_argument('--time-limit', type=float, default=None, metavar='S',
                       help='seconds for preparing the object (the object pipeline) and the '
                            'search together')
    solve.add_argument('--all-tunnels', action='store_true',
                       help='find every false immobilizing grasp first, so tunnel curves are '
                            'known from both ends (O(n^2) extra work)')
    solve.add_argument('--min-depth', type=float, default=None, metavar='R',
                       help='flag a cage shallower than R times the object size '
                            '(Polyhedron.scale) as shallow; default %g' % TOL.min_depth)
    solve.set_defaults(func=_solve)
    # argparse takes "-1.5e-05" for an option (its negative-number pattern
    # has no exponent); coordinates print that way, so accept them.
    solve._negative_number_matcher = _NEGATIVE_NUMBER

    grasps = sub.add_parser('grasps', help='enumerate the immobilizing grasps, ranked by '
                            'cage robustness (sigma_max - sigma_0)')
    add_object_options(grasps)
    grasps.add_argument('--top', type=int, default=None, metavar='N', help='best N only')
    grasps.add_argument('--json', action='store_true', help='print one JSON object')
    grasps.add_argument('--contact-space', action='store_true',
                        help='keep false immobilizing grasps and skip tunnel curves '
                             '(the plain contact-space answer)')
    grasps.add_argument('--time-limit', type=float, default=None, metavar='S',
                        help='seconds in all: then the grasps found so far, marked partial '
                             '(exit status 0)')
    grasps.add_argument('--min-depth', type=float, default=None, metavar='R',
                        help='drop cages shallower (sigma_max - sigma_0) than R times the object '
                             'size (Polyhedron.scale); default %g, 0 keeps all'
                             % TOL.min_depth)
    grasps.set_defaults(func=_grasps)

    sub.add_parser('batch', help='immobilizing grasps of many objects on a dask '
                   'cluster, one JSON line each (resumable)', deferred=_batch_arguments)

    prepare = sub.add_parser('prepare', help='write the solid(s) the planner uses for a mesh '
                             '(weld, union of pieces, holes, units) and report each step')
    add_object_options(prepare, save=False)
    prepare.add_argument('-o', '--output', required=True, metavar='OUT',
                         help='output mesh file (format from the suffix: .ply, .obj, .off, .stl)')
    prepare.add_argument('--json', action='store_true', help='print the report as JSON')
    prepare.set_defaults(func=_prepare)

    meshes = sub.add_parser('meshes', help='list the bundled meshes')
    meshes.set_defaults(func=_meshes)

    demo = sub.add_parser('demo', help='the ROS 2 node and a client in one process on the '
                          'default bundled object, with markers and the plot')
    demo.add_argument('--plot', default='out/closed_list.png', metavar='FILE.png')
    demo.add_argument('--no-ros', action='store_true',
                      help='solve with the caging core only (no ROS node)')
    demo.set_defaults(func=_demo)
    return parser


class _Subparser(argparse.ArgumentParser):
    """
    A subcommand's parser; ``deferred(parser)`` adds its arguments when it parses.

    So ``cage-planner solve`` does not import what only another subcommand's
    arguments need (``batch`` lists the suffixes trimesh reads).
    """

    def __init__(self, *args, deferred=None, **kwargs):
        super().__init__(*args, **kwargs)
        self._deferred = deferred

    def parse_known_args(self, args=None, namespace=None):
        if self._deferred is not None:
            deferred, self._deferred = self._deferred, None
            deferred(self)
        return super().parse_known_args(args, namespace)


def _batch_arguments(parser: argparse.ArgumentParser) -> None:
    from . import batch as batch_command  # trimesh, and dask when batch runs
    batch_command.add_arguments(parser)
    parser.set_defaults(func=batch_command.main)


def load_mesh(name_or_path: str) -> tuple[Polyhedron, str]:
    """Return the one body of a file or bundled mesh (via the object pipeline), and its name."""
    loaded = load_object(argparse.Namespace(mesh=name_or_path, units=None, scale=1.0))
    if len(loaded.bodies) != 1:
        raise CagePlannerError(f'{name_or_path} has {len(loaded.bodies)} separate bodies')
    return loaded.bodies[0], name_or_path


def _solve(args) -> int:
    t0 = time.perf_counter()
    loaded = load_object(args)
    if args.grasp is not None:  # in the file's units, like the mesh: to metres
        factor = loaded.prepared.factor
        p1, p2 = np.array(args.grasp[:3]) * factor, np.array(args.grasp[3:]) * factor
    elif args.mesh in bundled_meshes.names() + bundled_meshes.piece_names():
        p1, p2 = map(np.array, bundled_meshes.entry(args.mesh).demo_grasp)
    else:
        raise CagePlannerError('--grasp X1 Y1 Z1 X2 Y2 Z2 is required for a mesh file')
    body = body_of_grasp(loaded.bodies, p1, p2)
    poly = loaded.bodies[body]
    result = plan_cage(poly, p1, p2, time_limit=_time_left(args, t0), count_total=args.count,
                       all_tunnels=args.all_tunnels)
    depth = cage_depth(result, poly, _min_depth(args, poly))
    if args.plot:
        from .plotting import plot_closed_list
        plot_closed_list(result, args.plot, title=args.mesh)
    if args.plot_3d:
        from .plotting import plot_escape_3d
        plot_escape_3d(result, poly, args.plot_3d, title=args.mesh)
    data = {**result.to_dict(), **depth, 'body': body, 'object': loaded.to_dict()}
    if args.json:
        print(json.dumps(data))
    else:
        print(report.format_result(data, _title(loaded, body)))
        if args.plot:
            print(f'plot: {args.plot}')
        if args.plot_3d:
            print(f'3D plot: {args.plot_3d}')
    return 0


def _title(loaded, body=None) -> str:
    """Object line of the text output, and the pipeline's repairs when it made any."""
    lines = [loaded.describe()]
    if body is not None and len(loaded.bodies) > 1:
        lines.append(f'the grasp is on body {body}')
    steps = [step.name for step in loaded.prepared.report.steps]
    if steps != ['units', 'validate']:  # repaired, or flattened (feature numbers changed)
        lines += [f'  pipeline: {line}' for line in loaded.prepared.report.lines()]
    return '\n'.join(lines)


def _grasps(args) -> int:
    t0 = time.perf_counter()
    loaded = load_object(args)
    if args.top is not None and args.top < 1:
        raise CagePlannerError('--top must be at least 1')
    found = find_grasps_on_bodies(loaded.bodies, args.top, time_limit=_time_left(args, t0),
                                  tunnels=not args.contact_space,
                                  min_depth=lambda poly: _min_depth(args, poly))
    partial = found.partial
    if args.json:
        print(json.dumps({'object': loaded.to_dict(), 'partial': partial, 'grasps': [
            {'body': r.body, 'grasp': r.grasp.to_dict(), 'sigma_0': r.grasp.distance,
             'sigma_max': r.result.maximal.sigma, 'robustness': r.robustness,
             'relative_robustness': r.relative_robustness, 'duplicates': len(r.duplicates),
             'initial': r.result.initial.to_dict(),
             'intermediate': [s.to_dict() for s in r.result.intermediate],
             'maximal': r.result.maximal.to_dict()} for r in found]}))
        return 0
    print(_title(loaded))
    print(f'{len(found)} immobilizing grasp(s), lengths in m')
    if partial:
        print(f'partial: the time limit of {args.time_limit:g} s ran out; these are the cages '
              'found so far')
    for k, r in enumerate(found, 1):
        copies = f'  (+{len(r.duplicates)} duplicate(s))' if r.duplicates else ''
        where = f'body {r.body}: ' if len(loaded.bodies) > 1 else ''
        print(f'{k:3d}. {where}sigma_0 {r.grasp.distance:.6g}  '
              f'sigma_max {r.result.maximal.sigma:.6g}  '
              f'robustness {r.robustness:.4g} ({100 * r.relative_robustness:.3g}% of the size)  '
              f'{report.format_grasp(r.grasp.to_dict())}{copies}')
    return 0


def _prepare(args) -> int:
    loaded = load_object(args)
    path = loaded.prepared.write(args.output)
    if args.json:
        print(json.dumps({'object': loaded.to_dict(), 'output': str(path)}))
    else:
        print(loaded.describe())
        for line in loaded.prepared.report.lines():
            print(f'  {line}')
        print(f'wrote {path}')
    return 0


def _time_left(args, t0) -> float | None:
    """Seconds of ``--time-limit`` left after loading (which ``load_object`` bounds too)."""
    if args.time_limit is None:
        return None
    return max(0.0, args.time_limit - (time.perf_counter() - t0))


def _min_depth(args, poly: Polyhedron) -> float:
    """``--min-depth`` (relative to the object's size) as a length."""
    relative = poly.tol.min_depth if args.min_depth is None else args.min_depth
    if not relative >= 0:
        raise CagePlannerError(f'--min-depth must be >= 0, got {relative}')
    return relative * poly.scale


def _meshes(args) -> int:
    for name in bundled_meshes.names() + bundled_meshes.piece_names():
        entry = bundled_meshes.entry(name)
        mesh = bundled_meshes.arrays(name)
        print(f'{name:20s} {len(mesh.vertices):6d} vertices {len(mesh.faces):6d} faces  '
              f'{entry.description}')
    return 0


def _demo(args) -> int:
    if args.no_ros:
        name = bundled_meshes.default_name()
        return _solve(argparse.Namespace(mesh=name, grasp=None, json=False, plot=args.plot,
                                         plot_3d=None, no_count=False, count=False,
                                         time_limit=None, all_tunnels=False, min_depth=None,
                                         units=None, scale=1.0, save_mesh=None))
    from ..ros.demo import run  # imports rclpy: only on this path
    return run(plot=args.plot)


if __name__ == '__main__':
    sys.exit(main())
