"""Benchmark of the caging search: time, nodes evaluated, peak memory, mesh size.

Runs ``plan_cage`` on families of meshes of increasing resolution (the same
smooth shapes, ``cage_planner/objects/families.py``) and on the bundled objects, and
compares in the same run against two baselines:

* ``no-batch``: the same lazy search evaluating one neighbourhood per call
  (``lookahead=1``), which isolates the gain of batched evaluation;
* ``eager``: the naive approach, every node of G and every adjacency list
  built up front, then the same best-first search (only where it fits).

Usage::

    .venv/bin/python bench/bench_search.py             # full run (minutes)
    .venv/bin/python bench/bench_search.py --quick     # small sizes only
    .venv/bin/python bench/bench_search.py --json out/bench.json

Timings are wall-clock seconds of one run on this machine (load matters: run
it on an idle machine); the node counts are exact and repeatable.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cage_planner.core import (CagingGraph, Polyhedron, SearchLimitError,  # noqa: E402
                               best_first_search, count_nodes, plan_cage)
from cage_planner.objects import bundled as bundled_meshes  # noqa: E402
from cage_planner.objects import families as mesh_families  # noqa: E402

LOCAL_SIZES = [100, 300, 1_000, 3_000, 10_000, 20_000, 50_000, 100_000]
WORST_SIZES = [100, 300, 1_000, 3_000, 10_000, 20_000]
QUICK_SIZES = [100, 300, 1_000, 3_000]


@dataclass
class Row:
    case: str
    faces: int
    vertices: int
    caged: bool | None
    sigma_0: float | None
    sigma_max: float | None
    steps: int | None
    nodes_evaluated: int | None
    nodes_total: int | None
    explored_percent: float | None
    seconds: float | None
    peak_mb: float | None
    count_seconds: float | None
    no_batch_seconds: float | None
    eager_seconds: float | None
    note: str = ""


class PeakRSS:
    """Peak resident memory above the start, sampled every 5 ms (Linux /proc).

    One run measures time and memory together (tracemalloc would slow the
    search several-fold and miss memory outside Python's allocator).
    """

    def __enter__(self):
        self._base = self._peak = _rss_bytes()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def _sample(self):
        while not self._stop.wait(0.005):
            self._peak = max(self._peak, _rss_bytes())

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self._peak = max(self._peak, _rss_bytes())
        return False

    @property
    def increase_mb(self) -> float:
        return (self._peak - self._base) / 2**20


def _rss_bytes() -> int:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * resource.getpagesize()


class EagerGraph:
    """The naive baseline: every node and every adjacency list built first.

    It implements the search's protocol (``graph_protocol.SearchGraph``,
    checked in test/test_graph_protocol.py) with each node's whole
    neighbourhood as its one "polychoron" (id = the node's key), so
    :func:`best_first_search` pushes the same nodes (those of full
    neighbourhoods) from tables built up front instead of lazily.
    """

    def __init__(self, poly: Polyhedron, batch: int = 512):
        lazy = CagingGraph(poly)
        keys, _ = lazy.all_nodes()
        adjacency = {}
        key_list = keys.tolist()
        for start in range(0, len(key_list), batch):
            part = key_list[start:start + batch]
            adjacency.update(zip(part, lazy.neighbourhoods(part)))
        self.adjacency = adjacency
        self.poly = poly
        self.pairs_evaluated = lazy.pairs_evaluated
        self._escape_below = poly.tol.zero * poly.scale

    def polychora(self, key):
        return [int(key)]

    def polychoron_node_lists(self, ids):
        return [tuple(a.tolist() for a in self.adjacency[k]) for k in ids]

    def neighbours(self, key):
        return self.adjacency[int(key)]

    def extra_neighbours(self, key):
        return []

    def is_escape(self, d):
        return d <= self._escape_below


def measure(case, mesh, grasp, *, time_limit, count_max_faces, eager_max_faces,
            no_batch_max_faces) -> Row:
    poly = Polyhedron.from_trimesh(mesh, max_faces=10_000_000)
    p1, p2 = grasp
    row = Row(case, poly.n_faces, poly.n_vertices, *([None] * 12))
    try:
        with PeakRSS() as peak:
            t0 = time.perf_counter()
            result = plan_cage(poly, p1, p2, time_limit=time_limit)
            row.seconds = time.perf_counter() - t0
    except SearchLimitError as exc:
        row.note = f"stopped: {exc}"
        return row
    row.peak_mb = peak.increase_mb
    row.caged = result.caged
    row.steps = result.steps
    row.nodes_evaluated = result.nodes_evaluated
    if result.caged:
        row.sigma_0 = result.immobilizing.distance
        row.sigma_max = result.maximal.sigma
    if poly.n_faces <= count_max_faces:
        t0 = time.perf_counter()
        row.nodes_total = count_nodes(poly)["total"]
        row.count_seconds = time.perf_counter() - t0
        row.explored_percent = 100.0 * result.nodes_evaluated / row.nodes_total
    if result.caged and poly.n_faces <= no_batch_max_faces:
        graph = CagingGraph(poly)
        start = result.immobilizing.node
        t0 = time.perf_counter()
        best_first_search(graph, start, result.immobilizing.distance, lookahead=1)
        row.no_batch_seconds = time.perf_counter() - t0
        # compare search against search: the planner's time includes the squeeze
        t0 = time.perf_counter()
        best_first_search(CagingGraph(poly), start, result.immobilizing.distance)
        search_seconds = time.perf_counter() - t0
        row.note += f"search alone {search_seconds:.3f}s; "
    if result.caged and poly.n_faces <= eager_max_faces:
        t0 = time.perf_counter()
        eager = EagerGraph(poly)
        trace = best_first_search(eager, result.immobilizing.node, result.immobilizing.distance)
        row.eager_seconds = time.perf_counter() - t0
        if trace.steps != result.steps or trace.d.max() != result.closed_list_openings.max():
            row.note += f"eager baseline differs: {trace.steps} steps; "
    return row


def fmt(value, spec):
    return "-" if value is None else format(value, spec)


def print_header():
    header = (f"{'case':28s} {'faces':>7s} {'caged':>5s} {'sigma_0':>8s} {'sigma_max':>9s} "
              f"{'steps':>7s} {'evaluated':>9s} {'total':>11s} {'expl%':>6s} "
              f"{'seconds':>8s} {'+RSS_MB':>7s} {'noBatch':>8s} {'eager':>8s} {'x_eager':>7s}")
    print(header)
    print("-" * len(header))


def print_rows(rows):
    for r in rows:
        ratio = (r.eager_seconds / r.seconds) if (r.eager_seconds and r.seconds) else None
        print(f"{r.case:28s} {r.faces:7d} {fmt(r.caged, '')!s:>5s} {fmt(r.sigma_0, '.5f'):>8s} "
              f"{fmt(r.sigma_max, '.5f'):>9s} {fmt(r.steps, 'd'):>7s} "
              f"{fmt(r.nodes_evaluated, 'd'):>9s} {fmt(r.nodes_total, 'd'):>11s} "
              f"{fmt(r.explored_percent, '.3f'):>6s} {fmt(r.seconds, '.3f'):>8s} "
              f"{fmt(r.peak_mb, '.1f'):>7s} {fmt(r.no_batch_seconds, '.3f'):>8s} "
              f"{fmt(r.eager_seconds, '.2f'):>8s} {fmt(ratio, '.1f'):>7s}  {r.note}")
        sys.stdout.flush()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes only")
    parser.add_argument("--json", help="also write the rows as JSON")
    parser.add_argument("--time-limit", type=float, default=300.0,
                        help="seconds per search before a case is reported as stopped")
    parser.add_argument("--count-max-faces", type=int, default=20_000,
                        help="count nodes_total (O(n^2)) up to this size")
    parser.add_argument("--eager-max-faces", type=int, default=1_000)
    parser.add_argument("--no-batch-max-faces", type=int, default=20_000)
    parser.add_argument("--only", nargs="+", metavar="CASE",
                        help="run only these cases, e.g. 'local_cage(100000)'")
    args = parser.parse_args(argv)
    local_sizes = QUICK_SIZES if args.quick else LOCAL_SIZES
    worst_sizes = QUICK_SIZES[:3] if args.quick else WORST_SIZES
    options = dict(time_limit=args.time_limit, count_max_faces=args.count_max_faces,
                   eager_max_faces=args.eager_max_faces,
                   no_batch_max_faces=args.no_batch_max_faces)
    cases = []
    for name in bundled_meshes.names():
        cases.append((f"bundled:{name}", lambda n=name: (bundled_meshes.load(n),
                                                         bundled_meshes.BUNDLED[n].demo_grasp)))
    for size in local_sizes:
        cases.append((f"local_cage({size})", lambda s=size: mesh_families.local_cage(s)))
    for size in worst_sizes:
        cases.append((f"worst_case({size})", lambda s=size: mesh_families.worst_case(s)))
    if args.only:
        cases = [c for c in cases if c[0] in args.only]
    rows = []
    print(f"cage_planner search benchmark, {time.strftime('%Y-%m-%d %H:%M')}")
    # warm-up: first-call costs of numpy and of the imports are not the planner's
    warm_mesh, warm_grasp = mesh_families.local_cage(100)
    plan_cage(Polyhedron.from_trimesh(warm_mesh), *warm_grasp)
    print_header()
    for case, build in cases:
        mesh, grasp = build()
        rows.append(measure(case, mesh, grasp, **options))
        print_rows(rows[-1:])
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\nprocess peak RSS: {rss:.0f} MB")
    print("columns: seconds = plan_cage (squeeze + search + analysis); noBatch = the search "
          "with lookahead=1; eager = build all of G then search; x_eager = eager / seconds")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps([asdict(r) for r in rows], indent=1))


if __name__ == "__main__":
    main()
