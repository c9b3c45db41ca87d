"""
Fault test of the cage_planner node: a real node process, clients in this one.

Starts ``cage_planner_node`` as a separate process (launch-free; loopback
discovery, a private ``ROS_DOMAIN_ID`` and namespace) and, from clients in
this process:

1. sends bad requests of every field (NaN finger point, NaN vertex, empty
   mesh, out-of-range vertex index, unknown id, unrepairable mesh, the largest
   ``max_results``) and checks each answer;
2. runs ``rounds`` rounds of 8 concurrent clients, each answer checked
   against the in-process core's result (the whole JSON form but the time);
3. kills (SIGKILL) the worker process running a long request while a second
   request runs on the other worker: the first must fail saying its worker
   died, the second must succeed, and the pool must be back to two workers;
4. a deadline: ``find_immobilizing_grasps`` on a 3,000-face worst_case mesh
   with ``time_limit`` 0.5 s must answer "time limit exceeded" within
   0.5 s + ``slack``, and the pool be back to two workers: a fresh one if
   the pool killed the worker at the deadline, the same if the worker's
   own clock stopped it first (:func:`deadline_answer`);
5. publishes ``burst`` objects as fast as possible; the node must log the
   drops and still hold the last object;
6. reads the node's VmRSS (/proc) before and after, and ends with a valid
   request.

Usage::

    .venv/bin/python bench/node_faults.py [--rounds 10] [--burst 2000] [--json FILE]

Prints the outcomes, latency median / p95 / max of the concurrent valid
requests (ms), the deadline answer's latency, and RSS before / after (MB).
``test/test_node_faults.py`` runs a short version of the same code.
"""

import argparse
import functools
import json
import os
from pathlib import Path
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time

from cage_planner.core import find_immobilizing_grasps, plan_cage, Polyhedron
from cage_planner.objects import bundled as bundled_meshes, families
from cage_planner.objects.test_solids import ragged_cup
from cage_planner.ros import conversions
from cage_planner_interfaces.msg import ObjectMesh
from cage_planner_interfaces.srv import ComputeCagingSets, FindImmobilizingGrasps
from geometry_msgs.msg import Point
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header
import trimesh

TIMEOUT = 60.0
CLIENTS = 8
NAMES = ('crossed_grooves', 'pocket_block', 'dimpled_dumbbell', 'ring')
DROP_LINE = 'objects arrive faster than the node stores them'


def rss_kb(pid):
    """Return VmRSS of a process in kB (from /proc/<pid>/status)."""
    with open(f'/proc/{pid}/status') as status:
        for line in status:
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    raise RuntimeError(f'no VmRSS for pid {pid}')


def _parents():
    """Return ``{pid: parent pid}`` of every process (from /proc/*/stat)."""
    parents = {}
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            try:
                with open(f'/proc/{entry}/stat') as stat:
                    fields = stat.read().rsplit(')', 1)[1].split()
            except OSError:
                continue
            parents[int(entry)] = int(fields[1])
    return parents


def cpu_ticks(pid):
    """Return utime + stime of a process (clock ticks), 0 when it is gone."""
    try:
        with open(f'/proc/{pid}/stat') as stat:
            fields = stat.read().rsplit(')', 1)[1].split()
    except OSError:
        return 0
    return int(fields[11]) + int(fields[12])


def worker_pids(node_pid):
    """
    Return the node's worker processes.

    The node's children are the forkserver and multiprocessing's resource
    tracker; the workers are the forkserver's children.
    """
    parents = _parents()
    servers = {pid for pid, parent in parents.items() if parent == node_pid}
    return {pid for pid, parent in parents.items() if parent in servers}


def busy_workers(node_pid, interval=0.3):
    """Return the worker pids that used CPU during ``interval`` seconds."""
    pids = worker_pids(node_pid)
    before = {pid: cpu_ticks(pid) for pid in pids}
    time.sleep(interval)
    return {pid for pid in pids if cpu_ticks(pid) > before[pid]}


def mesh_msg(mesh, object_id, frame='world'):
    return conversions.arrays_to_mesh_msg(mesh.vertices, mesh.faces, Header(frame_id=frame),
                                          object_id)


def compute_request(name, mesh=None, object_id=''):
    p1, p2 = bundled_meshes.BUNDLED[name].demo_grasp
    request = ComputeCagingSets.Request(
        object_id=object_id, finger1=conversions.array_to_point(p1),
        finger2=conversions.array_to_point(p2))
    if not object_id:
        request.object = mesh_msg(bundled_meshes.load(name) if mesh is None else mesh, name)
    return request


def expected_dict(name):
    result = plan_cage(Polyhedron.from_trimesh(bundled_meshes.load(name)),
                       *bundled_meshes.BUNDLED[name].demo_grasp).to_dict()
    result.pop('seconds')
    return result


class NodeProcess:
    """The node in its own process, its log in a file."""

    def __init__(self, namespace, domain_id, parameters):
        self.log = tempfile.NamedTemporaryFile('w+', prefix='cage_planner_node_', suffix='.log')
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                   ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED='1')
        env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
        args = ['--ros-args', '-r', f'__ns:={namespace}']
        for name, value in parameters.items():
            args += ['-p', f'{name}:={value}']
        script = Path(sys.executable).parent / 'cage_planner_node'
        self.process = subprocess.Popen([str(script), *args], stdout=self.log,
                                        stderr=subprocess.STDOUT, env=env)

    @property
    def pid(self):
        """Return the pid of the node process (the bootstrapper re-executes in place)."""
        return self.process.pid

    def output(self):
        self.log.flush()
        with open(self.log.name) as log:
            return log.read()

    def stop(self):
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return self.process.returncode


def _stamp(event, _):
    event.t = time.monotonic()
    event.set()


class Clients:
    """Client node with ``n`` service clients of each kind, spun in a background thread."""

    def __init__(self, namespace, n=CLIENTS):
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('node_faults_client', namespace=namespace,
                                      context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.compute = [self.node.create_client(ComputeCagingSets, 'compute_caging_sets')
                        for _ in range(n)]
        self.find = self.node.create_client(FindImmobilizingGrasps, 'find_immobilizing_grasps')
        self.params = self.node.create_client(SetParameters, 'cage_planner/set_parameters')
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.objects = self.node.create_publisher(ObjectMesh, 'objects', qos)
        self.spinner = threading.Thread(target=self.executor.spin, daemon=True)
        self.spinner.start()

    def wait_for_services(self, timeout=TIMEOUT):
        for client in [*self.compute, self.find, self.params]:
            if not client.wait_for_service(timeout_sec=timeout):
                raise RuntimeError(f'{client.srv_name} not available')

    def call(self, client, request, timeout=TIMEOUT):
        """Call and wait; return (response, seconds)."""
        started = time.monotonic()
        future = client.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout):
            raise RuntimeError(f'no answer from {client.srv_name} within {timeout} s')
        return future.result(), time.monotonic() - started

    def call_many(self, calls, timeout=TIMEOUT):
        """Send every (client, request) at once; return [(response, seconds)] in order."""
        started = time.monotonic()
        futures, events = [], []
        for client, request in calls:
            future = client.call_async(request)
            event = threading.Event()
            future.add_done_callback(functools.partial(_stamp, event))
            futures.append(future)
            events.append(event)
        answers = []
        for future, event in zip(futures, events):
            if not event.wait(timeout):
                raise RuntimeError('no answer within the time-out')
            answers.append((future.result(), event.t - started))
        return answers

    def set_time_limit(self, seconds):
        """Set the node's time_limit parameter through its set_parameters service."""
        request = SetParameters.Request(
            parameters=[Parameter('time_limit', value=float(seconds)).to_parameter_msg()])
        response, _ = self.call(self.params, request)
        if not response.results[0].successful:
            raise RuntimeError(response.results[0].reason)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def run(rounds=1, burst=2000, slack=0.1, domain_id=None, log=print):
    """Run every fault against a fresh node; return the figures (a dict); raise on a failure."""
    domain_id = domain_id or int(os.environ.get('ROS_DOMAIN_ID', os.getpid() % 100 + 1))
    namespace = f'/node_faults_{os.getpid()}'
    node = NodeProcess(namespace, domain_id, {'time_limit': 20.0, 'cache_size': 16,
                                              'worker_processes': 2})
    clients = None
    outcomes = {}
    try:
        clients = Clients(namespace)
        clients.wait_for_services()
        expected = {name: expected_dict(name) for name in NAMES}
        response, _ = clients.call(clients.compute[0], compute_request('crossed_grooves'))
        assert response.success, response.message
        deadline = time.monotonic() + 10.0
        while len(worker_pids(node.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        rss_before = rss_kb(node.pid)

        # 1. bad messages of every field
        outcomes['bad requests'] = bad_requests(clients)

        # 2. concurrent clients against the core
        latencies = []
        for _ in range(rounds):
            names = [NAMES[k % len(NAMES)] for k in range(CLIENTS)]
            answers = clients.call_many([(client, compute_request(name))
                                         for client, name in zip(clients.compute, names)])
            for name, (response, seconds) in zip(names, answers):
                assert response.success, response.message
                answer = conversions.result_msg_to_dict(response.result)
                answer.pop('seconds')
                assert answer == expected[name], f'{name}: the node differs from the core'
                latencies.append(seconds)
        outcomes['concurrent'] = f'{len(latencies)} answers equal to the core'

        # 3. a killed worker fails only its request
        outcomes['killed worker'] = killed_worker(clients, node)

        # 4. a deadline the core does not check in time
        deadline_seconds, stopped = deadline_answer(clients, node, slack)
        outcomes['deadline'] = (f'time limit exceeded after {deadline_seconds:.3f} s '
                                f'(limit 0.5 s; {stopped})')

        # 5. a burst of objects
        outcomes['burst'] = object_burst(clients, node, burst)

        # 6. still serving, memory bounded
        response, _ = clients.call(clients.compute[0], compute_request('crossed_grooves'))
        assert response.success, response.message
        answer = conversions.result_msg_to_dict(response.result)
        answer.pop('seconds')
        assert answer == expected['crossed_grooves']
        rss_after = rss_kb(node.pid)
        outcomes['final request'] = 'success, equal to the core'
    finally:
        if clients is not None:
            clients.close()
        returncode = node.stop()
    figures = {
        'outcomes': outcomes,
        'latency_ms': {'n': len(latencies),
                       'median': 1e3 * statistics.median(latencies),
                       'p95': 1e3 * _quantile(latencies, 0.95),
                       'max': 1e3 * max(latencies)},
        'deadline_s': deadline_seconds,
        'rss_mb': {'before': rss_before / 1024, 'after': rss_after / 1024},
        'node_exit': returncode,
    }
    for name, outcome in outcomes.items():
        log(f'{name:>14}: {outcome}')
    lat = figures['latency_ms']
    log(f"{'latency':>14}: median {lat['median']:.0f} ms, p95 {lat['p95']:.0f} ms, "
        f"max {lat['max']:.0f} ms over {lat['n']} concurrent requests")
    log(f"{'node RSS':>14}: {figures['rss_mb']['before']:.1f} MB before, "
        f"{figures['rss_mb']['after']:.1f} MB after")
    return figures


def _quantile(values, q):
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q * (len(ordered) - 1))))]


def bad_requests(clients):
    """Send a bad request per field; return how many failed as they should."""
    nan = float('nan')
    cube = bundled_meshes.load('crossed_grooves')
    nan_vertex = mesh_msg(cube, 'nan_vertex')
    nan_vertex.mesh.vertices[2] = Point(x=nan, y=0.0, z=0.0)
    bad_index = mesh_msg(cube, 'bad_index')
    bad_index.mesh.triangles[5].vertex_indices[0] = 2**32 - 1
    # an open cup with a zigzag rim: the object pipeline cannot fill it (test_solids)
    ragged = mesh_msg(trimesh.Trimesh(*ragged_cup(), process=False), 'ragged')
    nan_point = compute_request('crossed_grooves')
    nan_point.finger1 = Point(x=nan, y=0.0, z=0.0)
    compute = clients.compute[0]
    cases = [
        (compute, nan_point, 'NaN'),
        (compute, ComputeCagingSets.Request(object=nan_vertex), 'NaN or infinite'),
        (compute, ComputeCagingSets.Request(object=ObjectMesh()), 'the mesh is empty'),
        (compute, ComputeCagingSets.Request(object=bad_index), 'indexes a vertex outside'),
        (compute, ComputeCagingSets.Request(object_id='no_such_id'), 'unknown object_id'),
        (clients.find, FindImmobilizingGrasps.Request(object=ragged), 'holes:'),
        (clients.find, FindImmobilizingGrasps.Request(object_id='no_such_id'),
         'unknown object_id'),
    ]
    for client, request, expected in cases:
        response, _ = clients.call(client, request)
        assert not response.success and expected in response.message, response.message
    huge = FindImmobilizingGrasps.Request(object=mesh_msg(cube, 'huge'), max_results=2**32 - 1)
    response, _ = clients.call(clients.find, huge)
    assert response.success, response.message
    assert len(response.grasps) == len(find_immobilizing_grasps(Polyhedron.from_trimesh(cube)))
    return f'{len(cases)} failed with their reason; max_results 2**32-1 gave every grasp'


#: Faces of the long requests (families.worst_case: seconds of search).
LONG_FACES = 3000


def killed_worker(clients, node):
    """Kill the worker of a long request while another runs; return the outcome."""
    # a search of seconds (a subdivided pocket_block no longer is one: the object
    # pipeline's flatten step turns it back into the 32-face block)
    big, (p1, p2) = families.worst_case(LONG_FACES)
    medium_name = 'dimpled_dumbbell'
    long_future = clients.compute[0].call_async(ComputeCagingSets.Request(
        finger1=conversions.array_to_point(p1), finger2=conversions.array_to_point(p2),
        object=mesh_msg(big, 'worst_case')))
    deadline = time.monotonic() + 10.0
    busy = set()
    while len(busy) != 1 and time.monotonic() < deadline:
        busy = busy_workers(node.pid)
    assert len(busy) == 1, f'expected one busy worker, found {busy}'
    victim, = busy
    answers = []
    other = threading.Thread(target=lambda: answers.append(
        clients.call(clients.compute[1], compute_request(medium_name))))
    other.start()
    time.sleep(0.05)
    os.kill(victim, signal.SIGKILL)
    done = threading.Event()
    long_future.add_done_callback(lambda _: done.set())
    assert done.wait(TIMEOUT), 'no answer for the killed request'
    killed = long_future.result()
    assert not killed.success and 'worker process died' in killed.message, killed.message
    other.join(TIMEOUT)
    (response, _), = answers
    assert response.success, response.message
    answer = conversions.result_msg_to_dict(response.result)
    answer.pop('seconds')
    assert answer == expected_dict(medium_name)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        workers = worker_pids(node.pid)
        if len(workers) == 2 and victim not in workers:
            break
        time.sleep(0.1)
    assert len(workers) == 2 and victim not in workers, workers
    return 'its request failed (worker died), the other succeeded, a new worker replaced it'


def deadline_answer(clients, node, slack):
    """
    Run find on a 3,000-face mesh with a 0.5 s limit; return ``(latency, how it stopped)``.

    The query stops at its deadline one of two ways, whichever comes first:
    the pool kills its worker and starts a fresh one, or the worker's own
    clock (the core's ``time_limit``, the pipeline's deadline checks, both
    set from the same deadline) stops it and it stays. Either way the answer
    must come on time and the pool must be back to two workers.
    (test_compute_pool checks the kill path on its own, deterministically.)
    """
    big, _ = families.worst_case(LONG_FACES)
    request = FindImmobilizingGrasps.Request(object=mesh_msg(big, 'big'))
    before = worker_pids(node.pid)
    clients.set_time_limit(0.5)
    try:
        response, seconds = clients.call(clients.find, request)
    finally:
        clients.set_time_limit(20.0)
    assert not response.success and 'time limit exceeded' in response.message, response.message
    assert seconds < 0.5 + slack, f'answered after {seconds:.3f} s'
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        after = worker_pids(node.pid)
        if len(after) == 2 and after != before:
            return seconds, 'its worker was killed and replaced'
        time.sleep(0.1)
    # not replaced in 10 s: then no worker was killed (both still the same)
    assert after == before and len(after) == 2, (before, after)
    return seconds, 'its worker stopped on its own clock'


def object_burst(clients, node, count):
    """Publish ``count`` objects as fast as possible; return the outcome."""
    template = mesh_msg(bundled_meshes.load('crossed_grooves'), '')
    started = time.monotonic()
    for k in range(count):
        template.id = f'burst_{k}'
        clients.objects.publish(template)
    published = time.monotonic() - started
    last = compute_request('crossed_grooves', object_id=f'burst_{count - 1}')
    deadline = time.monotonic() + TIMEOUT
    while True:
        response, _ = clients.call(clients.compute[0], last)
        if response.success or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    assert response.success, response.message
    deadline = time.monotonic() + 5.0
    while DROP_LINE not in node.output() and time.monotonic() < deadline:
        time.sleep(0.1)
    lines = [line for line in node.output().splitlines() if DROP_LINE in line]
    assert lines, 'no log line about dropped objects'
    return (f'{count} published in {published:.2f} s; the last one served; '
            f'{len(lines)} drop log line(s), first: {lines[0].split(": ", 1)[-1][:110]}')


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rounds', type=int, default=10)
    parser.add_argument('--burst', type=int, default=2000)
    parser.add_argument('--json', type=Path)
    args = parser.parse_args(argv)
    figures = run(rounds=args.rounds, burst=args.burst)
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
