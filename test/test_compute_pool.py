"""
Queries in worker processes give exactly the in-process answers.

:mod:`cage_planner.app.compute_pool` moves ``plan_cage`` and
``find_immobilizing_grasps`` into worker processes; the reference here is
the same call made in this process (a worker rebuilds the polyhedron from
its validated arrays, so every number must be identical, not just close).
"""

import os
import signal
import time

from cage_planner.app import compute_pool
from cage_planner.app.compute_pool import ComputePool, DeadlineExceededError, mesh_job
from cage_planner.app.compute_pool import polyhedron_job, WorkerCrashedError
from cage_planner.core import find_immobilizing_grasps, GraspRequestError, MeshValidationError
from cage_planner.core import plan_cage, Polyhedron, SearchLimitError, Tolerances
from cage_planner.objects import bundled as bundled_meshes, families
from cage_planner.objects.test_solids import ragged_cup
import numpy as np
import pytest
import trimesh

TIMEOUT = 120.0


@pytest.fixture(scope='module', params=[2, 0], ids=['processes', 'threads'])
def pool(request):
    pool = ComputePool(request.param)
    pool.warm_up()
    yield pool
    pool.shutdown(terminate=True)


def bundled(name):
    return Polyhedron.from_trimesh(bundled_meshes.load(name))


def perturbed_pocket_block(seed):
    """pocket_block with every vertex moved by up to 0.5 mm (seeded)."""
    mesh = bundled_meshes.load('pocket_block')
    rng = np.random.default_rng(seed)
    return Polyhedron.from_arrays(mesh.vertices + rng.uniform(-5e-4, 5e-4, mesh.vertices.shape),
                                  mesh.faces)


def summary(result):
    sets = [result.initial, *result.intermediate, result.maximal]
    return (result.caged, result.steps, result.nodes_evaluated,
            result.immobilizing.node if result.immobilizing else None,
            [(s.kind, s.sigma, s.puncture.node) for s in sets if s is not None],
            result.escape.node if result.escape else None,
            result.closed_list_openings.tolist(), result.tunnels)


@pytest.mark.parametrize('name', ['crossed_grooves', 'pocket_block', 'dimpled_dumbbell'])
def test_plan_in_a_worker_equals_plan_in_process(pool, name):
    poly = bundled(name)
    p1, p2 = bundled_meshes.BUNDLED[name].demo_grasp
    remote = pool.plan(poly, p1, p2).result(timeout=TIMEOUT)
    assert summary(remote) == summary(plan_cage(poly, p1, p2))


def test_plan_options_reach_the_worker(pool):
    poly = perturbed_pocket_block(7)
    demo = np.array(bundled_meshes.BUNDLED['pocket_block'].demo_grasp)
    p1, p2 = trimesh.Trimesh(poly.vertices, poly.faces, process=False).nearest.on_surface(demo)[0]
    remote = pool.plan(poly, p1, p2, all_tunnels=True).result(timeout=TIMEOUT)
    assert summary(remote) == summary(plan_cage(poly, p1, p2, all_tunnels=True))
    with pytest.raises(SearchLimitError, match='steps'):
        pool.plan(poly, p1, p2, max_steps=2).result(timeout=TIMEOUT)


def test_find_in_a_worker_equals_find_in_process(pool):
    poly = bundled('crossed_grooves')
    remote = pool.find(poly, 3).result(timeout=TIMEOUT)
    local = find_immobilizing_grasps(poly, 3)
    assert [(r.grasp.node, r.robustness) for r in remote] == \
        [(r.grasp.node, r.robustness) for r in local]


def test_domain_errors_keep_their_type_and_message(pool):
    poly = bundled('crossed_grooves')
    _, p2 = bundled_meshes.BUNDLED['crossed_grooves'].demo_grasp
    with pytest.raises(GraspRequestError, match='from the surface'):
        pool.plan(poly, [9.0, 9.0, 9.0], p2).result(timeout=TIMEOUT)


def test_a_dead_worker_fails_its_query_and_the_next_query_runs():
    pool = ComputePool(1)
    try:
        with pytest.raises(WorkerCrashedError, match='worker process died.*exit code 3'):
            pool.submit(os._exit, 3).result(timeout=TIMEOUT)
        poly = bundled('crossed_grooves')
        p1, p2 = bundled_meshes.BUNDLED['crossed_grooves'].demo_grasp
        assert pool.plan(poly, p1, p2).result(timeout=TIMEOUT).maximal.sigma == \
            pytest.approx(0.030)
    finally:
        pool.shutdown(terminate=True)


def test_shutdown_is_idempotent_and_refuses_new_queries():
    pool = ComputePool(1)
    pool.warm_up()
    pool.shutdown(terminate=True)
    pool.shutdown()
    with pytest.raises(RuntimeError, match='shut down'):
        pool.submit(os.getpid)


def test_negative_process_count_is_refused():
    with pytest.raises(ValueError, match='>= 0'):
        ComputePool(-1)


def test_the_job_digest_names_the_mesh_and_its_tolerances():
    a, b = bundled('crossed_grooves'), bundled('crossed_grooves')
    assert polyhedron_job(a).key == polyhedron_job(b).key
    other = Polyhedron.from_arrays(a.vertices, a.faces, tol=Tolerances(surface=1e-3))
    assert polyhedron_job(other).key != polyhedron_job(a).key
    assert polyhedron_job(perturbed_pocket_block(1)).key != \
        polyhedron_job(perturbed_pocket_block(2)).key
    raw = mesh_job(a.vertices, a.faces, a.tol)  # raw arrays: validated by the worker
    assert raw.key != polyhedron_job(a).key and not raw.validated


def test_the_worker_cache_is_bounded_by_count_and_faces(monkeypatch):
    # the worker-side cache, run in this process: the newest polyhedron is
    # always kept, older ones go when the count or the total faces is exceeded
    monkeypatch.setattr(compute_pool, '_worker_polyhedra', type(compute_pool._worker_polyhedra)())
    monkeypatch.setattr(compute_pool, 'WORKER_CACHE_SIZE', 2)
    polys = [perturbed_pocket_block(seed) for seed in range(3)]
    jobs = [polyhedron_job(p) for p in polys]
    rebuilt = [compute_pool._worker_bodies(job) for job in jobs]
    assert list(compute_pool._worker_polyhedra) == [jobs[1].key, jobs[2].key]
    assert compute_pool._worker_bodies(jobs[2]) is rebuilt[2]  # a hit: no rebuild
    assert np.array_equal(rebuilt[0][0].faces, polys[0].faces)
    monkeypatch.setattr(compute_pool, 'WORKER_CACHE_FACES', polys[0].n_faces)
    compute_pool._worker_bodies(jobs[0])
    assert list(compute_pool._worker_polyhedra) == [jobs[0].key]


# ------------------------------------------------- deadlines, fault isolation
# families.worst_case at 3,000 faces: a search of seconds (a subdivided pocket_block no longer
# is one: the pipeline's flatten step turns it back into the 32-face block)
BIG, BIG_GRASP = families.worst_case(3000)


def big_job():
    """Return a search of several seconds (worst_case, 3,000 faces), as raw arrays."""
    return mesh_job(np.array(BIG.vertices), np.array(BIG.faces), Tolerances())


def wait_for(predicate, timeout=TIMEOUT):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, 'timed out'
        time.sleep(0.02)


@pytest.fixture
def pool2():
    pool = ComputePool(2)
    pool.warm_up()
    wait_for(lambda: len(pool.worker_pids()) == 2)
    yield pool
    pool.shutdown(terminate=True)


def _sleep(seconds, deadline=None):
    """Ignore the deadline (as a core entry point that checks its clock too rarely)."""
    time.sleep(seconds)
    return seconds


def test_a_job_goes_to_an_idle_worker_from_submit_itself():
    """No wait for the supervisor thread: submit hands the job out under the pool's lock."""
    pool = ComputePool(1)
    try:
        assert pool.submit(_sleep, 0.0).result(timeout=TIMEOUT) == 0.0   # a worker is up, idle
        time.sleep(0.1)                 # the supervisor is back in its wait
        wake, pool._wake = pool._wake, lambda: None   # and is not woken by the submits
        running = pool.submit(_sleep, 0.5)
        assert list(pool.busy_pids()) == pool.worker_pids()   # sent before submit returned
        queued = pool.submit(_sleep, 0.0)   # the worker is busy: this one waits in the queue
        assert pool.stats()['queued'] == 1
        pool._wake = wake
        assert running.result(timeout=TIMEOUT) == 0.5 and queued.result(timeout=TIMEOUT) == 0.0
    finally:
        pool.shutdown(terminate=True)


def test_a_job_handed_out_by_submit_wakes_the_supervisor_only_through_its_worker():
    """
    Issue 10: no wake-up of the supervisor for a job a worker took in submit.

    The worker's acknowledgement wakes the supervisor, which then waits on
    the job's deadline: the deadline still holds. A queued job wakes it.
    """
    pool = ComputePool(1)
    try:
        assert pool.submit(_sleep, 0.0).result(timeout=TIMEOUT) == 0.0   # a worker is up, idle
        time.sleep(0.1)
        wakes = []
        wake = pool._wake
        pool._wake = lambda: (wakes.append(1), wake())
        started = time.monotonic()
        running = pool.submit(_sleep, 30.0, deadline=started + 0.5)
        assert wakes == []
        queued = pool.submit(_sleep, 0.0)   # the worker is busy: queued, the supervisor told
        assert wakes == [1]
        with pytest.raises(DeadlineExceededError, match='ran past its deadline'):
            running.result(timeout=TIMEOUT)
        assert time.monotonic() - started < 0.6 + 0.5   # on time (a loaded machine: slack)
        assert queued.result(timeout=TIMEOUT) == 0.0
    finally:
        pool.shutdown(terminate=True)


def test_a_query_past_its_deadline_fails_on_time_and_its_worker_is_replaced(pool2):
    before = set(pool2.worker_pids())
    started = time.monotonic()
    future = pool2.submit(_sleep, 30.0, deadline=started + 0.5)
    with pytest.raises(DeadlineExceededError, match='ran past its deadline.*terminated'):
        future.result(timeout=TIMEOUT)
    assert time.monotonic() - started < 0.6  # on time, though the job takes 30 s
    assert pool2.terminated == 1
    wait_for(lambda: len(pool2.worker_pids()) == 2)
    assert len(before - set(pool2.worker_pids())) == 1  # one worker killed, one replaced
    poly = bundled('crossed_grooves')
    q1, q2 = bundled_meshes.BUNDLED['crossed_grooves'].demo_grasp
    assert pool2.plan(poly, q1, q2).result(timeout=TIMEOUT).maximal.sigma == \
        pytest.approx(0.030)


def test_the_deadline_counts_the_wait_for_a_worker(pool2):
    p1, p2 = bundled_meshes.BUNDLED['pocket_block'].demo_grasp
    started = time.monotonic()
    busy = [pool2.submit(_sleep, 3.0, deadline=started + 3.0) for _ in range(2)]
    queued = pool2.plan(bundled('crossed_grooves'), p1, p2, deadline=started + 0.4)
    with pytest.raises(DeadlineExceededError, match='waiting for a free worker'):
        queued.result(timeout=TIMEOUT)
    assert 0.35 < time.monotonic() - started < 0.5
    assert not any(f.done() for f in busy)


def test_the_core_gets_the_time_left_as_its_time_limit(monkeypatch):
    seen = {}
    monkeypatch.setattr(compute_pool, 'plan_cage',
                        lambda poly, p1, p2, **options: seen.update(options))
    compute_pool.run_plan(polyhedron_job(bundled('crossed_grooves')), None, None,
                          {'all_tunnels': True}, deadline=time.monotonic() + 5.0)
    assert seen['all_tunnels'] and 4.0 < seen['time_limit'] <= 5.0
    with pytest.raises(DeadlineExceededError, match='before the query started'):
        compute_pool.run_plan(polyhedron_job(bundled('crossed_grooves')), None, None, {},
                              deadline=time.monotonic() - 1.0)


def test_killing_one_worker_fails_only_its_query(pool2):
    p1, p2 = BIG_GRASP
    doomed = pool2.plan(big_job(), p1, p2, deadline=time.monotonic() + 60.0)
    wait_for(lambda: pool2.busy_pids())
    pid, = pool2.busy_pids()
    poly = bundled('crossed_grooves')
    q1, q2 = bundled_meshes.BUNDLED['crossed_grooves'].demo_grasp
    running = pool2.plan(bundled('dimpled_dumbbell'),
                         *bundled_meshes.BUNDLED['dimpled_dumbbell'].demo_grasp)
    queued = [pool2.plan(poly, q1, q2) for _ in range(3)]
    os.kill(pid, signal.SIGKILL)
    with pytest.raises(WorkerCrashedError, match='exit code -9'):
        doomed.result(timeout=TIMEOUT)
    assert running.result(timeout=TIMEOUT).caged
    assert [f.result(timeout=TIMEOUT).maximal.sigma for f in queued] == \
        [pytest.approx(0.030)] * 3
    assert pool2.crashes == 1
    wait_for(lambda: len(pool2.worker_pids()) == 2)
    assert pid not in pool2.worker_pids()


class KillsTheReceiver:
    """Unpickled in a worker (before it acknowledges the job): exits it the first time."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (_exit_first_time, (self.marker,))


def _exit_first_time(marker):
    if not os.path.exists(marker):
        open(marker, 'w').close()
        os._exit(7)
    return marker


def _identity(value):
    return value


def test_a_job_its_worker_died_on_before_starting_is_retried_once(pool2, tmp_path):
    marker = tmp_path / 'died_once'
    # the first worker dies receiving the job (before acknowledging it): retried once
    assert pool2.submit(_identity, KillsTheReceiver(marker)).result(timeout=TIMEOUT) == \
        str(marker)
    assert pool2.crashes == 1


class KillsEveryReceiver:
    """Unpickled in a worker: exits it, every time."""

    def __reduce__(self):
        return (os._exit, (8,))


def test_a_job_that_kills_every_receiver_is_tried_twice_then_fails(pool2):
    with pytest.raises(WorkerCrashedError, match='exit code 8'):
        pool2.submit(_identity, KillsEveryReceiver()).result(timeout=TIMEOUT)
    assert pool2.crashes == compute_pool.MAX_ATTEMPTS == 2


def test_validation_runs_in_the_worker_and_its_error_comes_back(pool):
    # the worker runs the object pipeline: a missing box face is filled, a ragged rim refused
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    open_box = mesh_job(np.array(box.vertices), np.array(box.faces[:-1]), Tolerances())
    # the hole is capped by a fan about its centroid, a flat vertex the flatten step removes
    assert pool.validate(open_box).result(timeout=TIMEOUT) == (8, 12)
    cup = mesh_job(*ragged_cup(), Tolerances())
    with pytest.raises(MeshValidationError, match='holes:'):
        pool.validate(cup).result(timeout=TIMEOUT)
    poly = bundled('crossed_grooves')
    raw = mesh_job(np.array(poly.vertices), np.array(poly.faces), poly.tol)
    assert pool.validate(raw).result(timeout=TIMEOUT) == (poly.n_vertices, len(poly.faces))
    p1, p2 = bundled_meshes.BUNDLED['crossed_grooves'].demo_grasp
    assert summary(pool.plan(raw, p1, p2).result(timeout=TIMEOUT)) == \
        summary(plan_cage(poly, p1, p2))


def test_a_worker_holding_the_polyhedron_gets_the_job_without_arrays():
    pool = ComputePool(1)
    try:
        poly = bundled('crossed_grooves')
        raw = mesh_job(np.array(poly.vertices), np.array(poly.faces), poly.tol)
        pool.validate(raw).result(timeout=TIMEOUT)
        # the worker reported its cache: a job without arrays finds the polyhedron there
        assert pool.submit(_has_arrays, raw).result(timeout=TIMEOUT) is False
        other = mesh_job(np.array(BIG.vertices), np.array(BIG.faces), Tolerances())
        assert pool.submit(_has_arrays, other).result(timeout=TIMEOUT) is True
    finally:
        pool.shutdown(terminate=True)


def _has_arrays(job):
    return job.vertices is not None


def test_a_cancelled_queued_query_never_runs(pool2):
    busy = [pool2.submit(_sleep, 0.5) for _ in range(2)]
    queued = pool2.submit(os._exit, 5)
    assert queued.cancel()
    assert [future.result(timeout=TIMEOUT) for future in busy] == [0.5, 0.5]
    time.sleep(0.3)
    assert pool2.crashes == 0  # the os._exit job was dropped from the queue


def test_threads_mode_answers_at_the_deadline():
    pool = ComputePool(0)
    try:
        started = time.monotonic()
        with pytest.raises(DeadlineExceededError, match='runs on in a thread'):
            pool.submit(_sleep, 2.0, deadline=started + 0.3).result(timeout=TIMEOUT)
        assert time.monotonic() - started < 0.5
    finally:
        pool.shutdown(wait=False)


# ------------------------------------------------------- progress and cancel
#: Faces of a search that runs for seconds (families.worst_case: ~78,000 pops
#: at 3,000 faces, 12 s alone on the 2-core machine).
LONG_SEARCH_FACES = 3000


@pytest.fixture(scope='module')
def long_search():
    mesh, grasp = families.worst_case(LONG_SEARCH_FACES)
    return polyhedron_job(Polyhedron.from_trimesh(mesh)), grasp


def _wait_for(predicate, timeout=30.0):
    end = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < end, 'timed out'
        time.sleep(0.01)


def test_progress_is_forwarded_and_a_cancel_stops_the_search(pool, long_search):
    job, (p1, p2) = long_search
    infos = []
    query = pool.plan(job, p1, p2, progress=infos.append)
    _wait_for(lambda: len(infos) >= 3)
    terminated = pool.terminated
    asked = time.monotonic()
    assert pool.cancel(query)
    with pytest.raises(compute_pool.QueryCancelledError, match='while it ran'):
        query.result(timeout=30.0)
    # one poll period plus a pop and the pipe: well inside the kill's grace
    assert time.monotonic() - asked < compute_pool.CANCEL_GRACE + 1.0
    assert pool.terminated == terminated  # stopped by itself, not killed
    steps = [i['steps'] for i in infos]
    assert steps == sorted(steps)
    assert set(infos[0]) == {'steps', 'nodes_evaluated', 'level', 'best_sigma', 'elapsed'}
    assert not pool.cancel(query)  # not pending any more
    small = bundled('crossed_grooves')
    assert pool.plan(small, *bundled_meshes.BUNDLED['crossed_grooves'].demo_grasp).result(
        timeout=30.0).caged


def test_a_worker_that_does_not_stop_is_killed_after_the_grace():
    pool = ComputePool(1)
    try:
        query = pool.submit(_sleep, 30.0)  # polls for no cancel; 30 s: far beyond the grace
        _wait_for(lambda: pool.busy_pids())
        asked = time.monotonic()
        pool.cancel(query)
        with pytest.raises(compute_pool.QueryCancelledError, match='was terminated'):
            query.result(timeout=30.0)
        assert time.monotonic() - asked >= compute_pool.CANCEL_GRACE
        assert pool.terminated == 1
        assert pool.submit(_sleep, 0.0).result(timeout=30.0) == 0.0  # a fresh worker serves
    finally:
        pool.shutdown(terminate=True)


def test_a_queued_query_is_cancelled_at_once():
    pool = ComputePool(1)
    try:
        running = pool.submit(_sleep, 30.0)
        _wait_for(lambda: pool.busy_pids())
        queued = pool.submit(_sleep, 0.0)
        assert pool.stats()['queued'] == 1
        assert pool.cancel(queued)
        with pytest.raises(compute_pool.QueryCancelledError, match='waiting for a worker'):
            queued.result(timeout=1.0)
        assert pool.stats() == {'workers': 1, 'busy': 1, 'queued': 0, 'background': 0,
                                'crashes': 0, 'terminated': 0, 'cancelled': 0}
        pool.cancel(running)
    finally:
        pool.shutdown(terminate=True)


def test_a_cancel_during_the_object_pipeline_stops_it_without_a_kill(monkeypatch):
    # issue 9: the worker's pipeline (validation of raw arrays) polls the
    # cancel between its steps, as the search does. On this 96k-face mesh a
    # whole-mesh numpy step takes up to ~0.1 s between two polls, 0.3 s on
    # a loaded 2-core machine (measured), past CANCEL_GRACE: the grace is
    # widened here, what is tested is that the worker stops by itself
    monkeypatch.setattr(compute_pool, 'CANCEL_GRACE', 5.0)
    spheres = []
    for k in range(300):   # 96,000 faces in separate pieces: seconds of pipeline work
        s = trimesh.creation.icosphere(subdivisions=2, radius=0.4)
        s.apply_translation((k % 20, k // 20, 0))
        spheres.append(s)
    mesh = trimesh.util.concatenate(spheres)
    job = mesh_job(np.array(mesh.vertices), np.array(mesh.faces), Tolerances())
    pool = ComputePool(1)
    try:
        assert pool.submit(_sleep, 0.0).result(timeout=TIMEOUT) == 0.0   # a worker is up
        query = pool.validate(job, background=False)
        _wait_for(lambda: pool.busy_pids())
        time.sleep(0.3)
        asked = time.monotonic()
        assert pool.cancel(query)
        with pytest.raises(compute_pool.QueryCancelledError, match='while it ran'):
            query.result(timeout=30.0)
        print(f'the pipeline stopped {1000 * (time.monotonic() - asked):.0f} ms after the cancel')
        assert pool.terminated == 0   # stopped by itself, not killed
    finally:
        pool.shutdown(terminate=True)


def test_a_cancel_during_the_grasp_enumeration_stops_it_without_a_kill():
    # issue 9: find_immobilizing_grasps calls the pool's cancel check at every
    # screening block, plateau, classification and search (a 5,120-face scan-like
    # blob: 2,116 minima, seconds of work)
    mesh = trimesh.creation.icosphere(subdivisions=4)
    mesh.vertices *= 1 + np.random.default_rng(3).uniform(-0.02, 0.02, len(mesh.vertices))[:, None]
    job = mesh_job(np.array(mesh.vertices), np.array(mesh.faces), Tolerances())
    pool = ComputePool(1)
    try:
        assert pool.validate(job).result(timeout=TIMEOUT)   # prepared and held by the worker
        for wait in (0.1, 1.0):   # in the screen, then among the searches
            query = pool.find(job)
            _wait_for(lambda: pool.busy_pids())
            time.sleep(wait)
            asked = time.monotonic()
            assert pool.cancel(query)
            with pytest.raises(compute_pool.QueryCancelledError, match='while it ran'):
                query.result(timeout=30.0)
            print(f'the enumeration stopped {1000 * (time.monotonic() - asked):.0f} ms '
                  f'after the cancel ({wait:g} s in)')
        assert pool.terminated == 0   # stopped by itself, not killed
    finally:
        pool.shutdown(terminate=True)
