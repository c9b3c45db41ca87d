"""Bit-identity check for refactors: every answer on the bundled and bench cases.

Records, for each case, everything a refactor must not change: the full
``CagingResult.to_dict()`` (less its wall time), the raw search traces at
several look-ahead widths (closed list, openings, parents, lower-neighbour
openings, node and pair counts), and the ranked immobilizing grasps. Floats
are stored by ``repr``, so "equal" means bit-identical.

Usage::

    .venv/bin/python bench/parity.py --save /tmp/parity.json   # before the change
    .venv/bin/python bench/parity.py --check /tmp/parity.json  # after it
    .venv/bin/python bench/parity.py --grasps --save /tmp/g.json  # the enumeration's

``--grasps`` records instead the grasp enumeration on scan-like and
tessellated meshes up to 5k faces: its screened keys and openings (pruned
and not, on the smaller meshes), every ranked cage with its duplicates, and
its stats less the seconds (about a minute).

``--check`` prints each case that differs, with its first differing field,
and exits 1 if any does. ``--ignore FIELD`` leaves a field out of both
sides: ``--ignore pairs_evaluated`` checks one engine against the other's
file (their default look-ahead schedules differ, and with them the pairs
they evaluate: ``search.COMPILED_LOOKAHEAD``; the traces at look-ahead 1
and 4 compare them on one schedule, without ``--ignore``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import re
import sys

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cage_planner.core import best_first_search, CagingGraph  # noqa: E402
from cage_planner.core import find_immobilizing_grasps, plan_cage, Polyhedron  # noqa: E402
from cage_planner.core.squeeze import locate_on_surface, squeeze  # noqa: E402
from cage_planner.objects import bundled, families, test_solids  # noqa: E402

LOOKAHEADS = (None, 1, 4)


def _result(result) -> dict:
    out = result.to_dict()
    out.pop('seconds', None)
    return out


def _traces(poly, p1, p2) -> dict:
    """Raw search traces from the squeezed start, at several look-ahead widths."""
    out = {}
    for lookahead in LOOKAHEADS:
        graph = CagingGraph(poly)
        s1, s2 = locate_on_surface(poly, p1), locate_on_surface(poly, p2)
        sq = squeeze(graph, s1.face, s2.face, s1.point)
        if graph.is_escape(sq.d):
            out[str(lookahead)] = 'escape'
            continue
        trace = best_first_search(graph, sq.node, sq.d, lookahead=lookahead)
        out[str(lookahead)] = {
            'nodes': trace.nodes.tolist(), 'd': trace.d.tolist(),
            'parent': trace.parent.tolist(), 'min_nb': trace.min_neighbour_d.tolist(),
            'escaped': trace.escaped, 'nodes_evaluated': trace.nodes_evaluated,
            'pairs_evaluated': trace.pairs_evaluated}
    return out


def _ranked(poly, **options) -> list:
    return [{'grasp': r.grasp.to_dict(), 'robustness': r.robustness,
             'relative': r.relative_robustness, 'result': _result(r.result)}
            for r in find_immobilizing_grasps(poly, **options)]


def _bumpy(subdivisions: int, seed: int, amplitude: float = 0.02) -> Polyhedron:
    """The scan-like blob of bench/bench_grasps.py: an icosphere with seeded radial noise."""
    import trimesh
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    radius = 1 + np.random.default_rng(seed).uniform(-amplitude, amplitude, len(mesh.vertices))
    return Polyhedron.from_arrays(mesh.vertices * radius[:, None], mesh.faces)


def record_grasps() -> dict:
    """The enumeration's answers (``--grasps``): screens, ranked cages, duplicates, stats."""
    import trimesh
    from cage_planner.core.immobilizing import screen_minima
    meshes = [('bumpy_320', _bumpy(2, 1), True), ('bumpy_1280', _bumpy(3, 3), True),
              ('icosphere_1280', Polyhedron.from_trimesh(trimesh.creation.icosphere(3)), True),
              ('uv_sphere_1792', Polyhedron.from_trimesh(
                  trimesh.creation.uv_sphere(count=[16, 32])), False),
              ('bumpy_5120', _bumpy(4, 3), False)]
    meshes += [(name, Polyhedron.from_trimesh(bundled.load(name)), True)
               for name in bundled.names()]
    out = {}
    for name, poly, small in meshes:
        entry = {}
        for prune in (True, False) if small else (True,):
            keys, d = screen_minima(poly, prune=prune)
            entry[f'screen_prune_{prune}'] = {'keys': keys.tolist(), 'd': d.tolist()}
        option_sets = {'default': {}}
        if small:
            option_sets['plain'] = dict(prune=False, min_depth=0.0, dedupe_copies=False)
            option_sets['slow'] = dict(fast=False)
        for label, options in option_sets.items():
            ranked = find_immobilizing_grasps(poly, **options)
            entry[label] = {
                'cages': [{'grasp': r.grasp.to_dict(), 'robustness': r.robustness,
                           'relative': r.relative_robustness, 'result': _result(r.result),
                           'duplicates': [g.to_dict() for g in r.duplicates]}
                          for r in ranked],
                'stats': {k: v for k, v in ranked.stats.items() if k != 'seconds'}}
        out[name] = entry
        print(f'{name}: {poly.n_faces} faces, enumeration recorded', file=sys.stderr)
    return out


def cases():
    """Yield ``(name, Polyhedron, p1, p2, heavy)``; heavy cases skip the enumeration."""
    for name in bundled.names():
        poly = Polyhedron.from_trimesh(bundled.load(name))
        p1, p2 = bundled.BUNDLED[name].demo_grasp
        yield name, poly, np.asarray(p1), np.asarray(p2), False
    rng = np.random.default_rng(7)
    mesh = bundled.load('dimpled_dumbbell')
    jitter = rng.normal(scale=2e-5, size=mesh.vertices.shape)
    perturbed = Polyhedron.from_arrays(mesh.vertices + jitter, mesh.faces)
    p1, p2 = (perturbed.vertices[np.argmin(np.linalg.norm(perturbed.vertices - p, axis=1))]
              for p in bundled.BUNDLED['dimpled_dumbbell'].demo_grasp)
    yield 'dimpled_dumbbell_perturbed', perturbed, p1, p2, False
    # the tunnel objects of test/test_tunnels.py, at its sizes and requests
    poly = Polyhedron.from_arrays(*test_solids.c_bracket())
    yield 'c_bracket', poly, np.array([0, 0, -0.015]), np.array([0, 0, 0.015]), False
    poly = Polyhedron.from_arrays(*test_solids.pit_bracket(0.03, 0.01, 0.012, 0.008, 0.004, 0.006))
    yield 'pit_bracket', poly, np.array([0.004, 0.001, -0.008]), \
        np.array([-0.004, -0.001, 0.019]), False
    for family, sizes in (('local_cage', (1_000, 3_000)), ('worst_case', (300, 1_000))):
        for size in sizes:
            mesh, (p1, p2) = families.FAMILIES[family](size)
            yield f'{family}_{size}', Polyhedron.from_trimesh(mesh), np.asarray(p1), \
                np.asarray(p2), True


def record() -> dict:
    """Return every case's answers."""
    out = {}
    for name, poly, p1, p2, heavy in cases():
        entry = {'faces': int(poly.n_faces),
                 'plan': _result(plan_cage(poly, p1, p2)),
                 'plan_contact_space': _result(plan_cage(poly, p1, p2, tunnels=False)),
                 'traces': _traces(poly, p1, p2)}
        if not heavy:
            entry['plan_all_tunnels'] = _result(plan_cage(poly, p1, p2, all_tunnels=True))
            entry['ranked'] = _ranked(poly)
        out[name] = entry
        print(f'{name}: {poly.n_faces} faces recorded', file=sys.stderr)
    return out


def _without(value, fields):
    """Return ``value`` with the dict keys named in ``fields`` dropped, at any depth."""
    if isinstance(value, dict):
        return {k: _without(v, fields) for k, v in value.items() if k not in fields}
    if isinstance(value, list):
        return [_without(v, fields) for v in value]
    return value


def _first_difference(a, b, path='', added=None):
    """
    Return where ``b`` (new) first differs from ``a`` (the baseline), or None.

    A dict key that only ``b`` has is a field added since the baseline: not
    a difference, its path is appended to ``added`` (when given).
    """
    if type(a) is not type(b):
        return f'{path}: type {type(a).__name__} != {type(b).__name__}'
    if isinstance(a, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a and k in b and added is not None:
                added.append(f'{path}/{k}')
                continue
            if k not in a or k not in b:
                return f'{path}/{k}: missing on one side'
            diff = _first_difference(a[k], b[k], f'{path}/{k}', added)
            if diff:
                return diff
        return None
    if isinstance(a, list):
        if len(a) != len(b):
            return f'{path}: length {len(a)} != {len(b)}'
        for i, (x, y) in enumerate(zip(a, b)):
            diff = _first_difference(x, y, f'{path}[{i}]', added)
            if diff:
                return diff
        return None
    if a != b and not (a != a and b != b):  # NaN == NaN here
        return f'{path}: {a!r} != {b!r}'
    return None


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument('--save', type=Path, help='write the answers to this JSON file')
    group.add_argument('--check', type=Path, help='compare the answers with this JSON file')
    parser.add_argument('--grasps', action='store_true',
                        help="record the grasp enumeration's answers instead")
    parser.add_argument('--ignore', nargs='+', default=[], metavar='FIELD',
                        help='with --check: leave these fields out of both sides')
    args = parser.parse_args(argv)
    answers = record_grasps() if args.grasps else record()
    answers = json.loads(json.dumps(answers))  # the same types as a file read back
    if args.save:
        args.save.write_text(json.dumps(answers))
        print(f'saved {len(answers)} cases to {args.save}')
        return 0
    baseline = _without(json.loads(args.check.read_text()), set(args.ignore))
    answers = _without(answers, set(args.ignore))
    failed = 0
    added = []
    for name in sorted(set(baseline) | set(answers)):
        diff = _first_difference(baseline.get(name), answers.get(name), name, added)
        print(f'{name}: ' + ('identical' if diff is None else f'DIFFERS at {diff}'))
        failed += diff is not None
    new_keys = sorted({re.sub(r'\[\d+\]', '[]', p).split('/', 1)[1] for p in added})
    if new_keys:
        print(f"keys absent from the baseline (new fields, not compared): {', '.join(new_keys)}")
    print(f'{len(answers) - failed} identical, {failed} differ')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
