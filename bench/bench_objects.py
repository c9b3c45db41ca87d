"""Acceptance of real-style objects: the validator alone against the object pipeline.

Generates seeded procedural grasping objects the way object generators and
convex decompositions make them: 2-12 closed convex pieces (boxes,
cylinders, hulls of random points) that overlap, touch face to face, share
an edge or a vertex, or nearly touch, saved as ONE soup (every piece with
its own vertices, as a multi-piece OBJ/STL is). For each object it reports
whether ``Polyhedron.from_arrays`` accepts the file as it is (the planner
before the pipeline) and whether ``prepare_object`` turns it into bodies to
plan on (after), the bodies and what each pipeline step changed, and the
time; then ``find_immobilizing_grasps`` on each body within a time limit:
how many objects have a cage.

Usage::

    .venv/bin/python bench/bench_objects.py [--objects 100] [--seed 0] [--time-limit 5]
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path
import resource
import sys
import time

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cage_planner.core import CagePlannerError, Polyhedron, prepare_object  # noqa: E402
from cage_planner.core.immobilizing import find_grasps_on_bodies  # noqa: E402


def _piece(rng: np.random.Generator) -> trimesh.Trimesh:
    """One convex piece about the origin, 2-6 cm across."""
    kind = rng.integers(3)
    size = rng.uniform(0.02, 0.06, 3)
    if kind == 0:
        piece = trimesh.creation.box(extents=size)
    elif kind == 1:
        piece = trimesh.creation.cylinder(radius=size[0] / 2, height=size[2],
                                          sections=int(rng.integers(8, 33)))
    else:
        piece = trimesh.convex.convex_hull(rng.normal(scale=size / 2, size=(24, 3)))
    rotation = trimesh.transformations.random_rotation_matrix(rng.random(3))
    piece.apply_transform(rotation)
    return piece


def _place(pieces: list, piece: trimesh.Trimesh, rng: np.random.Generator) -> str:
    """Move ``piece`` next to a random earlier one: overlapping, touching or nearly; say which."""
    anchor = pieces[rng.integers(len(pieces))]
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    mode = rng.choice(['overlap', 'overlap', 'overlap', 'touch', 'near'])
    # distance along direction at which the two supports just meet
    reach = (anchor.vertices @ direction).max() - (piece.vertices @ direction).min()
    # overlap: 1-6 mm into the anchor; near: 2 um apart, below the weld tolerance
    # (1e-4 of an object ~5-15 cm across is 5-15 um)
    gap = {'overlap': -rng.uniform(0.001, 0.006), 'touch': 0.0, 'near': 2e-6}[mode]
    piece.apply_translation(direction * (reach + gap))
    return mode


def procedural_object(seed: int) -> tuple[np.ndarray, np.ndarray, Counter]:
    """Return ``(vertices, faces, how the pieces were placed)`` of object ``seed``."""
    rng = np.random.default_rng(seed)
    pieces = [_piece(rng)]
    modes = Counter()
    for _ in range(int(rng.integers(1, 12))):
        piece = _piece(rng)
        modes[_place(pieces, piece, rng)] += 1
        pieces.append(piece)
    soup = trimesh.util.concatenate(pieces)
    return np.array(soup.vertices), np.array(soup.faces), modes


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--objects', type=int, default=100)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--time-limit', type=float, default=5.0,
                        help='seconds of grasp enumeration per object')
    args = parser.parse_args(argv)
    before, after, caged, refused = Counter(), Counter(), 0, Counter()
    bodies_hist, faces, prepare_s, grasps_s = Counter(), [], [], []
    partial = 0
    for k in range(args.objects):
        vertices, tris, _ = procedural_object(args.seed + k)
        faces.append(len(tris))
        try:
            Polyhedron.from_arrays(vertices, tris)
            before['accepted'] += 1
        except CagePlannerError as exc:
            before[str(exc).split(':')[0].split(' (')[0][:60]] += 1
        t0 = time.perf_counter()
        try:
            prepared = prepare_object(vertices, tris)
        except CagePlannerError as exc:
            prepare_s.append(time.perf_counter() - t0)
            refused[str(exc).split(':')[0]] += 1
            continue
        prepare_s.append(time.perf_counter() - t0)
        after['accepted'] += 1
        bodies_hist[len(prepared.bodies)] += 1
        t0 = time.perf_counter()
        ranked = find_grasps_on_bodies(prepared.bodies, time_limit=args.time_limit)
        grasps_s.append(time.perf_counter() - t0)
        caged += bool(ranked)
        partial += ranked.partial
    n = args.objects
    print(f'{n} procedural objects (seeds {args.seed}..{args.seed + n - 1}), '
          f'faces median {int(np.median(faces))}, max {max(faces)}')
    print(f"accepted as given (Polyhedron.from_arrays): {before['accepted']} of {n}")
    for reason, count in before.most_common():
        if reason != 'accepted':
            print(f'    refused: {count:4d}  {reason}')
    print(f"accepted by the object pipeline (prepare_object): {after['accepted']} of {n}")
    for reason, count in refused.most_common():
        print(f'    refused at step {reason!r}: {count}')
    per_object = ', '.join(f'{b}: {c}' for b, c in sorted(bodies_hist.items()))
    print(f'    bodies per object: {per_object}')
    print(f'objects with a cage (find_grasps_on_bodies, {args.time_limit:g} s each): {caged} '
          f'({partial} stopped at the time limit)')
    print(f'prepare: median {1e3 * np.median(prepare_s):.1f} ms, max {1e3 * max(prepare_s):.0f} ms;'
          f' grasps: median {np.median(grasps_s):.2f} s, max {max(grasps_s):.2f} s')
    print(f'peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB')
    return 0


if __name__ == '__main__':
    sys.exit(main())
