"""Time of the object pipeline's ``flatten`` step (core/flat_vertices.py) against mesh size.

Cases: a box with every face subdivided k x k (edges too; everything but
the 8 corners is flat) at about 10k, 30k and 100k triangles; a 5,120-triangle
L-block; a 4,000-tooth gear prism whose caps are fans about a centre (one
vertex of valence 8,000 with 4,000 reflex link vertices: the largest hole);
and curved meshes with no flat vertex (icosphere, 82k triangles; the
``local_cage`` family at 100k), where only detection runs. Each line: case,
triangles in and out, vertices removed (planar, crease), kept, rounds, best
wall time of ``--repeat`` runs.

Usage::

    .venv/bin/python bench/bench_flatten.py [--repeat 2] [--quick]
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import time

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cage_planner.core.flat_vertices import flatten  # noqa: E402
from cage_planner.objects import families  # noqa: E402
from cage_planner.objects.test_solids import voxel_block  # noqa: E402


def gear(teeth=4000, height=0.2):
    """A prism over a star polygon with ``teeth`` teeth, caps fanned about the axis."""
    angle = np.linspace(0, 2 * np.pi, 2 * teeth, endpoint=False)
    radius = np.where(np.arange(2 * teeth) % 2 == 0, 1.0, 0.9)
    ring = np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
    n = len(ring)
    vertices = np.vstack([np.column_stack([ring, np.zeros(n)]),
                          np.column_stack([ring, np.full(n, height)]),
                          [[0, 0, 0], [0, 0, height]]])
    i, j = np.arange(n), (np.arange(n) + 1) % n
    side = np.vstack([np.column_stack([i, j, j + n]), np.column_stack([i, j + n, i + n])])
    bottom = np.column_stack([np.full(n, 2 * n), j, i])
    top = np.column_stack([np.full(n, 2 * n + 1), i + n, j + n])
    return vertices, np.vstack([side, bottom, top])


def cases(quick):
    for k in ((29,) if quick else (29, 50, 91)):
        yield f'box {k}x{k} per face', voxel_block({(0, 0, 0)}, ([0, 1], [0, 2], [0, 3]), k)
    l_block = {(i, j, m) for i in range(3) for j in range(2) for m in range(3)} - {
        (2, 1, m) for m in range(3)}
    yield 'L-block 8x8 per cell side', voxel_block(l_block, ([0, 1, 2, 3], [0, 1, 2],
                                                            [0, 1, 2, 3]), 8)
    yield 'gear, 4000 teeth, fan caps', gear(400 if quick else 4000)
    sphere = trimesh.creation.icosphere(subdivisions=5 if quick else 6)
    yield 'icosphere (no flat vertex)', (np.array(sphere.vertices), np.array(sphere.faces))
    mesh, _ = families.local_cage(20_000 if quick else 100_000)
    yield 'local_cage (no flat vertex)', (np.array(mesh.vertices), np.array(mesh.faces))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=2)
    parser.add_argument('--quick', action='store_true', help='small sizes only')
    args = parser.parse_args(argv)
    print(f'{"case":32} {"faces":>7} {"out":>6} {"planar":>7} {"crease":>6} {"kept":>4} '
          f'{"rounds":>6} {"seconds":>8}')
    for name, (vertices, faces) in cases(args.quick):
        best = np.inf
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            result = flatten(vertices, faces)
            best = min(best, time.perf_counter() - t0)
        print(f'{name:32} {len(faces):7d} {len(result.faces):6d} '
              f'{len(result.removed_planar):7d} {len(result.removed_crease):6d} '
              f'{result.n_kept:4d} {result.rounds:6d} {best:8.3f}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
