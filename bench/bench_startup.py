"""
Benchmark of start-up: ``cage-planner solve`` as a whole process, the pool's first query.

Compares this checkout with a baseline checkout in the same run (commands
interleaved, A B A B ..., so a drift of the machine's speed hits both):

1. ``solve MESH`` (default the 672-face ``dimpled_dumbbell``) as a whole
   process, ``python -m cage_planner.app.cli``: wall seconds (a monotonic
   clock around the child) and CPU seconds (the child's user + system, from
   ``os.wait4``), median and min over the runs; and the heavy third-party
   modules the command imports;
2. the compute pool's first query: a fresh process starts a one-worker
   ``ComputePool``, waits for the worker to be up, then times
   ``pool.plan`` on the mesh sent as raw arrays (validated in the worker, as
   the node sends an object), a second query on it (the worker's cached
   polyhedron), and reports what the worker had imported before the query;
3. with ``--node``: the node's round trip over the core alone:
   ``compute_caging_sets`` through a real rclpy client on the same object
   (warm), against ``plan_cage`` in-process with the same engine, medians.
   First with the node of this checkout in the client's process (back to
   back); then A/B (:func:`node_ab`): a node process of each tree (its own
   ``main``, so its own executor), one client process sending a request
   to each in turn and timing ``plan_cage`` in between, and the CPU time
   per request of each node process and of its workers (/proc), which a
   loaded machine disturbs less than wall time. ``--node-only`` skips 1
   and 2.

Usage::

    git archive <commit> cage_planner | tar -x -C /tmp/base   # the baseline tree
    .venv/bin/python bench/bench_startup.py --base-tree /tmp/base [--runs 9] [--node]
    .venv/bin/python bench/bench_startup.py --base-tree /tmp/base --node-only --trips 200

Both trees need numba's cache of the search kernels (``scripts/setup.sh``
builds it for the checkout it runs in; for another tree run
``python -c 'from cage_planner.core.search import warm_up; warm_up()'`` in
it), or their workers search in Python (several times slower) and the
comparison is of engines, not of the node.

Wall-clock figures depend on the machine's load; CPU seconds less so. No
figure here is asserted by a test.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import statistics
import subprocess
import sys
import textwrap
import time

ROOT = Path(__file__).resolve().parents[1]

#: Modules that cost a tenth of a second or more to import (compute_pool.HEAVY_MODULES).
HEAVY = ('dask', 'distributed', 'llvmlite', 'manifold3d', 'matplotlib', 'networkx', 'numba',
         'PIL', 'rclpy', 'rtree', 'scipy', 'shapely', 'trimesh')


def _env():
    """Return the children's environment: the default engine (``auto``)."""
    return {k: v for k, v in os.environ.items() if k != 'CAGE_PLANNER_ENGINE'}


def time_process(argv, cwd):
    """Run ``argv`` in ``cwd``; return (wall s, cpu s) of the whole child process."""
    start = time.monotonic()
    child = subprocess.Popen(argv, cwd=cwd, env=_env(), stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.monotonic() - start
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode != 0:
        raise RuntimeError(f'{argv} in {cwd} exited with {child.returncode}')
    return wall, usage.ru_utime + usage.ru_stime


def solve_imports(mesh, cwd):
    """Return the heavy modules ``solve MESH`` leaves in ``sys.modules``."""
    code = textwrap.dedent(f"""
        import contextlib, io, sys
        from cage_planner.app import cli
        with contextlib.redirect_stdout(io.StringIO()):
            cli.main(['solve', {mesh!r}])
        print(sorted({{m.split('.')[0] for m in sys.modules}} & set({HEAVY!r})))
        print(len(sys.modules))
        """)
    out = subprocess.run([sys.executable, '-c', code], cwd=cwd, env=_env(), check=True,
                         capture_output=True, text=True).stdout.splitlines()
    return out[-2], int(out[-1])


POOL_CODE = """
import json, sys, time
import numpy as np
from cage_planner.app import compute_pool
from cage_planner.objects import bundled
mesh = bundled.load({mesh!r})
vertices, faces = np.array(mesh.vertices), np.array(mesh.faces)
p1, p2 = map(np.array, bundled.entry({mesh!r}).demo_grasp)
started = time.monotonic()
pool = compute_pool.ComputePool(1)
pool.warm_up()
while not pool.worker_pids():
    time.sleep(0.002)
up = time.monotonic() - started
modules = pool.submit(eval, "sorted(__import__('sys').modules)").result(timeout=60)
job = compute_pool.mesh_job(vertices, faces, compute_pool.Tolerances())
ms = []
for call in (lambda: pool.validate(job, background=False), lambda: pool.plan(job, p1, p2),
             lambda: pool.plan(job, p1, p2)):
    t0 = time.monotonic()
    result = call().result(timeout=300)
    ms.append(1e3 * (time.monotonic() - t0))
pool.shutdown(terminate=True)
heavy = sorted({{m.split('.')[0] for m in modules}} & set({heavy!r}))
heavy += ['kernels'] if 'cage_planner.core.kernels' in modules else []
print(json.dumps({{'worker_up_s': up, 'worker_heavy': heavy, 'validate_ms': ms[0],
                  'first_plan_ms': ms[1], 'second_plan_ms': ms[2],
                  'search_ms': 1e3 * result.seconds}}))
"""


def pool_first_query(mesh, cwd):
    """Return the first-query figures of a one-worker pool in a fresh process in ``cwd``."""
    out = subprocess.run([sys.executable, '-c', POOL_CODE.format(mesh=mesh, heavy=HEAVY)], cwd=cwd,
                         env=_env(), check=True, capture_output=True, text=True, timeout=600)
    return json.loads(out.stdout.strip().splitlines()[-1])


def node_round_trip(mesh, runs):
    """Median ms: the node's compute_caging_sets round trip and plan_cage alone (this tree)."""
    sys.path.insert(0, str(ROOT))
    import numpy as np
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Header

    from cage_planner.core import plan_cage, search
    from cage_planner.objects import bundled
    from cage_planner.ros import conversions
    from cage_planner.ros.node import CagePlannerNode, executor_threads
    from cage_planner_interfaces.msg import ObjectMesh
    from cage_planner_interfaces.srv import ComputeCagingSets
    from cage_planner.app.loading import bundled_solid

    search.load_cached_kernels()   # the workers' engine: compiled from the start when cached
    poly = bundled_solid(mesh).bodies[0]
    p1, p2 = map(np.array, bundled.entry(mesh).demo_grasp)
    core = []
    for _ in range(runs + 1):
        t0 = time.perf_counter()
        plan_cage(poly, p1, p2)
        core.append(1e3 * (time.perf_counter() - t0))
    core = core[1:]

    context = Context()
    rclpy.init(context=context)
    namespace = f'/bench_startup_{os.getpid()}'
    node = CagePlannerNode(context=context, namespace=namespace,
                           parameter_overrides=[Parameter('worker_processes', value=1)],
                           hold_threads=True)   # as main spins it
    server = MultiThreadedExecutor(num_threads=executor_threads(node), context=context)
    server.add_node(node)
    import threading
    spinner = threading.Thread(target=server.spin, daemon=True)
    spinner.start()
    client_node = rclpy.create_node('bench_startup_client', context=context,
                                    namespace=namespace)
    client = SingleThreadedExecutor(context=context)
    client.add_node(client_node)
    latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    objects = client_node.create_publisher(ObjectMesh, 'objects', latched)
    compute = client_node.create_client(ComputeCagingSets, 'compute_caging_sets')

    def spin_until(predicate, timeout=120.0):
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise TimeoutError('the node did not answer in time')
            client.spin_once(timeout_sec=0.001)

    trips = []
    try:
        assert compute.wait_for_service(timeout_sec=30.0)
        vertices, faces = bundled.arrays(mesh)
        objects.publish(conversions.arrays_to_mesh_msg(vertices, faces,
                                                       Header(frame_id='world'), mesh))
        spin_until(lambda: node.has_object(mesh))
        request = ComputeCagingSets.Request(object_id=mesh,
                                            finger1=conversions.array_to_point(p1),
                                            finger2=conversions.array_to_point(p2))
        for k in range(runs + 2):   # the first two match DDS endpoints and warm the worker
            t0 = time.perf_counter()
            future = compute.call_async(request)
            spin_until(future.done)
            assert future.result().success, future.result().message
            if k >= 2:
                trips.append(1e3 * (time.perf_counter() - t0))
    finally:
        client.shutdown()
        server.shutdown()
        spinner.join(timeout=10.0)
        client_node.destroy_node()
        node.destroy_node()
        context.try_shutdown()
    return {'node_ms': statistics.median(trips), 'core_ms': statistics.median(core),
            'added_ms': statistics.median(trips) - statistics.median(core)}


#: The node process of one tree for :func:`node_ab`: the tree's own ``main`` (its executor).
NODE_CODE = "import sys; from cage_planner.ros.node import main; sys.exit(main())"


def node_ab(trees, mesh, trips, worker_processes=1):
    """
    Round trips to a node process of each tree, alternating, from one client process (this one).

    Each tree's node runs as its own process (``cage_planner.ros.node.main``
    in the tree, so with that tree's executor) in a namespace of its own;
    this process publishes the mesh to both, then sends ``trips`` rounds of
    one ``compute_caging_sets`` call to each node in turn (which goes first
    alternates) and one in-process
    ``plan_cage`` (the core alone, same engine), so a drift of the machine's
    speed hits all three alike. Returns ``{tree: [ms, ...], 'core': [ms, ...]}``.
    """
    sys.path.insert(0, str(ROOT))
    import numpy as np
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Header

    from cage_planner.app.loading import bundled_solid
    from cage_planner.core import plan_cage, search
    from cage_planner.objects import bundled
    from cage_planner.ros import conversions
    from cage_planner_interfaces.msg import ObjectMesh
    from cage_planner_interfaces.srv import ComputeCagingSets

    search.load_cached_kernels()
    poly = bundled_solid(mesh).bodies[0]
    p1, p2 = map(np.array, bundled.entry(mesh).demo_grasp)
    children = {}
    context = Context()
    rclpy.init(context=context)
    client_node = rclpy.create_node('bench_ab_client', context=context)
    client = SingleThreadedExecutor(context=context)
    client.add_node(client_node)
    latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    vertices, faces = bundled.arrays(mesh)
    msg = conversions.arrays_to_mesh_msg(vertices, faces, Header(frame_id='world'), mesh)
    request = ComputeCagingSets.Request(object_id=mesh, finger1=conversions.array_to_point(p1),
                                        finger2=conversions.array_to_point(p2))

    def call(service, timeout=120.0):
        future = service.call_async(request)
        end = time.monotonic() + timeout
        while not future.done():
            if time.monotonic() > end:
                raise TimeoutError('the node did not answer in time')
            client.spin_once(timeout_sec=0.001)
        return future.result()

    services, publishers = {}, []
    times = {name: [] for name in trees}
    times['core'] = []
    try:
        for name, cwd in trees.items():
            namespace = f'/bench_ab_{os.getpid()}_{name}'
            children[name] = subprocess.Popen(
                [sys.executable, '-c', NODE_CODE, '--ros-args', '-r', f'__ns:={namespace}',
                 '-p', f'worker_processes:={worker_processes}', '--log-level', 'warn'],
                cwd=cwd, env=_env(), stdout=subprocess.DEVNULL)
            publisher = client_node.create_publisher(ObjectMesh, f'{namespace}/objects',
                                                     latched)
            publisher.publish(msg)
            publishers.append(publisher)
            services[name] = client_node.create_client(ComputeCagingSets,
                                                       f'{namespace}/compute_caging_sets')
        for name, service in services.items():
            assert service.wait_for_service(timeout_sec=60.0), f'{name}: no node'
            end = time.monotonic() + 60.0
            while not call(service).success:  # the mesh is not stored yet
                assert time.monotonic() < end, f'{name}: the object was never stored'
                time.sleep(0.05)
            for _ in range(3):   # warm: DDS endpoints matched, the worker's cache
                assert call(service).success
        cpu_before = {name: _cpu_seconds(child.pid) for name, child in children.items()}
        wakeups = {name: _wakeups(child.pid) for name, child in children.items()}
        order = list(services.items())
        for _ in range(trips):
            order.reverse()  # each tree first every other round: no order bias
            for name, service in order:
                t0 = time.perf_counter()
                response = call(service)
                times[name].append(1e3 * (time.perf_counter() - t0))
                assert response.success, response.message
            t0 = time.perf_counter()
            plan_cage(poly, p1, p2)
            times['core'].append(1e3 * (time.perf_counter() - t0))
        for name, child in children.items():  # CPU ms per request: the node, its workers
            after, before = _cpu_seconds(child.pid), cpu_before[name]
            node = after[child.pid] - before[child.pid]
            rest = sum(v - before.get(p, 0.0) for p, v in after.items() if p != child.pid)
            times[f'{name} cpu'] = (1e3 * node / trips, 1e3 * rest / trips,
                                    (_wakeups(child.pid) - wakeups[name]) / trips)
    finally:
        for child in children.values():
            child.send_signal(2)  # SIGINT: main's clean exit
        for child in children.values():
            try:
                child.wait(timeout=20.0)
            except subprocess.TimeoutExpired:
                child.kill()
        client.shutdown()
        client_node.destroy_node()
        context.try_shutdown()
    return times


def _cpu_seconds(pid):
    """Return ``{pid: user + system CPU s}`` of a process and its descendants (from /proc)."""
    tick = os.sysconf('SC_CLK_TCK')
    stats = {}
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            try:
                text = Path(f'/proc/{entry}/stat').read_text()
            except OSError:
                continue
            fields = text[text.rindex(')') + 2:].split()
            stats[int(entry)] = (int(fields[1]), (int(fields[11]) + int(fields[12])) / tick)
    tree, todo = {}, [pid]
    while todo:
        current = todo.pop()
        if current in stats:
            tree[current] = stats[current][1]
            todo += [p for p, (ppid, _) in stats.items() if ppid == current]
    return tree


def _wakeups(pid):
    """Return the voluntary context switches (thread wake-ups) of all threads of ``pid``."""
    total = 0
    for task in os.listdir(f'/proc/{pid}/task'):
        try:
            status = Path(f'/proc/{pid}/task/{task}/status').read_text()
        except OSError:
            continue
        total += int(status.split('voluntary_ctxt_switches:')[1].split()[0])
    return total


def _load():
    """Return the load averages (1, 5, 15 min) as text."""
    return ' '.join(f'{x:.2f}' for x in os.getloadavg())


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--base-tree', type=Path, required=True,
                        help='a checkout of the baseline (holding cage_planner/)')
    parser.add_argument('--mesh', default='dimpled_dumbbell', help='a bundled mesh name')
    parser.add_argument('--runs', type=int, default=9, help='runs of each command (default 9)')
    parser.add_argument('--node', action='store_true',
                        help="also the node's round trip over the core alone (rclpy)")
    parser.add_argument('--node-only', action='store_true',
                        help='only the node figures (with --node): skip solve and the pool')
    parser.add_argument('--trips', type=int, default=60,
                        help='round trips to each node in the A/B node run (default 60)')
    parser.add_argument('--json', type=Path, help='also write the figures to this file')
    args = parser.parse_args(argv)
    trees = {'new': ROOT, 'base': args.base_tree.resolve()}
    if args.node_only:
        args.node = True
        return _node_figures(args, trees, {'new': {}, 'base': {}})
    command = [sys.executable, '-m', 'cage_planner.app.cli', 'solve', args.mesh]
    for cwd in trees.values():          # warm the page cache and the .pyc files
        time_process(command, cwd)
    times = {name: [] for name in trees}
    for _ in range(args.runs):
        for name, cwd in trees.items():
            times[name].append(time_process(command, cwd))
    rows = {}
    print(f'solve {args.mesh}, whole process, {args.runs} runs each, interleaved')
    print(f"{'tree':>5} {'wall_med':>9} {'wall_min':>9} {'cpu_med':>8} {'cpu_min':>8} "
          f"{'modules':>7}  heavy imports")
    for name, cwd in trees.items():
        wall = [w for w, _ in times[name]]
        cpu = [c for _, c in times[name]]
        heavy, count = solve_imports(args.mesh, cwd)
        rows[name] = {'wall_median_s': statistics.median(wall), 'wall_min_s': min(wall),
                      'cpu_median_s': statistics.median(cpu), 'cpu_min_s': min(cpu),
                      'modules': count, 'heavy_imports': heavy}
        r = rows[name]
        print(f"{name:>5} {r['wall_median_s']:>9.3f} {r['wall_min_s']:>9.3f} "
              f"{r['cpu_median_s']:>8.3f} {r['cpu_min_s']:>8.3f} {count:>7}  {heavy}")
    new, base = rows['new'], rows['base']
    print(f"new/base: wall {new['wall_median_s'] / base['wall_median_s']:.2f}, "
          f"cpu {new['cpu_median_s'] / base['cpu_median_s']:.2f}")

    print()
    print(f'compute pool, one worker, up (forkserver and worker started), then on {args.mesh} '
          'sent as raw arrays: validation, first and second plan_cage (ms)')
    print(f"{'tree':>5} {'worker_up_s':>11} {'validate':>8} {'plan_1st':>8} {'plan_2nd':>8} "
          f"{'search':>6}  worker imported before the query")
    for name, cwd in trees.items():
        r = pool_first_query(args.mesh, cwd)
        rows[name]['pool'] = r
        print(f"{name:>5} {r['worker_up_s']:>11.2f} {r['validate_ms']:>8.1f} "
              f"{r['first_plan_ms']:>8.1f} {r['second_plan_ms']:>8.1f} {r['search_ms']:>6.1f}  "
              f"{' '.join(r['worker_heavy'])}")

    if args.node:
        return _node_figures(args, trees, rows)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


def _node_figures(args, trees, rows):
    """Print (and store in ``rows``) the node's round trips: in-process, then A/B in processes."""
    print()
    print(f'load average before: {_load()}')
    r = node_round_trip(args.mesh, args.runs)
    rows['new']['node'] = r
    print(f'node in the client\'s process (this tree, warm, median of {args.runs}): '
          f"{r['node_ms']:.1f} ms; plan_cage alone {r['core_ms']:.1f} ms; "
          f"added {r['added_ms']:.1f} ms")
    times = node_ab(trees, args.mesh, args.trips)
    core = statistics.median(times['core'])
    print(f'node processes of both trees, one client process, {args.trips} rounds '
          f'(new, base, plan_cage in the client) interleaved, ms:')
    print(f"{'tree':>5} {'median':>7} {'p10':>6} {'p90':>6} {'added':>6}")
    for name in (*trees, 'core'):
        ms = sorted(times[name])
        med = statistics.median(ms)
        added = f'{med - core:6.1f}' if name != 'core' else '     -'
        print(f'{name:>5} {med:7.1f} {ms[len(ms) // 10]:6.1f} {ms[(9 * len(ms)) // 10]:6.1f} '
              f'{added}')
        rows.setdefault(name, {})['node_ab_ms'] = ms
        if name != 'core':
            rows[name]['node_ab_cpu_ms'] = times[f'{name} cpu']
    for name in trees:
        node, rest, woken = times[f'{name} cpu']
        print(f'{name:>5} per request: CPU of the node process {node:.2f} ms, of its workers '
              f'{rest:.2f} ms (/proc, {os.sysconf("SC_CLK_TCK")} ticks/s); the node\'s '
              f'threads woke {woken:.1f} times')
    paired = [n - b for n, b in zip(times['new'], times['base'])]
    print(f'new - base, paired per round: median {statistics.median(paired):+.1f} ms; '
          f'load average after: {_load()}')
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
