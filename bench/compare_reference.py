"""Search against the brute-force contact-space reference on every bundled mesh
and on seeded random perturbations of each.

For each mesh variant the start is its contact-space immobilizing grasp with
the largest cage (``find_immobilizing_grasps(..., tunnels=False)``), or, on
an object without one, the pair of extreme vertices along the longest axis
(the search's bottleneck from any node is the same minimax quantity). Both
sides are contact-space values (``tunnels=False``): the reference samples
contact space only.

Prints, per case, the search's sigma, the reference's upper value and its
certified lower bound, and the disagreement ``reference - search`` (>= 0
up to rounding, since the reference is a real path's maximum), then the
largest disagreement over all cases in units of the reference's sampling
edge h.

    .venv/bin/python bench/compare_reference.py [--seeds 3] [--amplitude 5e-4]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))

from cage_planner.core import (CagingGraph, Polyhedron, best_first_search,  # noqa: E402
                               find_immobilizing_grasps)
from cage_planner.objects import bundled as bundled_meshes  # noqa: E402
from support.reference_bruteforce import reference_sigma_max  # noqa: E402

#: Reference sampling edge per mesh (metres): a few thousand sampled vertices.
EDGE = {"crossed_grooves": 0.005, "pocket_block": 0.005, "dimpled_dumbbell": 0.0065,
        "convex_generic": 0.008, "ring": 0.008}


def start_of(poly):
    """(start key, its opening, graph, label) for one mesh variant.

    The contact-space immobilizing grasp with the largest cage, if there is
    one (a non-trivial bottleneck), else the extreme vertex pair.
    """
    graph = CagingGraph(poly)
    ranked = find_immobilizing_grasps(poly, 1, tunnels=False)
    if ranked:
        return ranked[0].grasp.node, ranked[0].grasp.distance, graph, "q0"
    axis = np.argmax(np.ptp(poly.vertices, axis=0))
    u, v = int(np.argmin(poly.vertices[:, axis])), int(np.argmax(poly.vertices[:, axis]))
    key = graph.key(u, v)
    return key, graph.record(key).d, graph, "far pair"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--amplitude", type=float, default=5e-4,
                        help="uniform vertex perturbation (metres)")
    args = parser.parse_args(argv)
    print(f"{'case':32s} {'start':8s} {'search':>10s} {'ref':>10s} {'ref_lower':>10s} "
          f"{'ref-search':>11s} {'h':>7s} {'(ref-search)/h':>14s}")
    worst = (0.0, None)
    for name in bundled_meshes.names():
        mesh = bundled_meshes.load(name)
        for seed in [None] + list(range(args.seeds)):
            vertices = np.array(mesh.vertices)
            if seed is not None:
                rng = np.random.default_rng(seed)
                vertices += rng.uniform(-args.amplitude, args.amplitude, vertices.shape)
            poly = Polyhedron.from_arrays(vertices, mesh.faces)
            key, d0, graph, label = start_of(poly)
            trace = best_first_search(graph, key, d0)
            search = float(trace.d.max())
            record = graph.record(key)
            ref = reference_sigma_max(poly.vertices, poly.faces, record.p1, record.p2,
                                      max_edge=EDGE[name])
            gap = ref.sigma_max - search
            case = name if seed is None else f"{name} (seed {seed})"
            print(f"{case:32s} {label:8s} {search:10.6f} {ref.sigma_max:10.6f} "
                  f"{ref.lower_bound:10.6f} {gap:11.3e} {ref.edge_length:7.4f} "
                  f"{gap / ref.edge_length:14.4f}", flush=True)
            if search < ref.lower_bound - 1e-9 or search > ref.sigma_max + 1e-9:
                print(f"  OUTSIDE the reference's bounds: {case}")
            if abs(gap) / ref.edge_length > worst[0]:
                worst = (abs(gap) / ref.edge_length, case, gap, ref.edge_length)
    if worst[1] is not None:
        print(f"\nlargest disagreement: {worst[2]:.3e} m on {worst[1]} "
              f"= {worst[0]:.4f} h (h = {worst[3]:.4f} m); the reference's certified "
              "resolution is 2h/sqrt(3) = 1.1547 h")


if __name__ == "__main__":
    main()
