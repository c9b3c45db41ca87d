"""
Queries in worker processes give exactly the in-process answers.

:mod:`cage_planner.app.compute_pool` moves ``plan_cage`` and
``find_immobilizing_grasps`` into worker processes; the reference here is
the same call made in this process (a worker rebuilds the polyhedron from
its validated arrays, so every number must be identical, not just close).
"""

import os

from cage_planner.app.compute_pool import ComputePool, polyhedron_job, WorkerCrashedError
from cage_planner.core import find_immobilizing_grasps, GraspRequestError
from cage_planner.core import plan_cage, Polyhedron, SearchLimitError, Tolerances
from cage_planner.objects import bundled as bundled_meshes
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
        with pytest.raises(WorkerCrashedError, match='worker process died'):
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
    assert polyhedron_job(a)[0] == polyhedron_job(b)[0]
    other = Polyhedron.from_arrays(a.vertices, a.faces, tol=Tolerances(surface=1e-3))
    assert polyhedron_job(other)[0] != polyhedron_job(a)[0]
    assert polyhedron_job(perturbed_pocket_block(1))[0] != \
        polyhedron_job(perturbed_pocket_block(2))[0]


def test_the_worker_cache_is_bounded_by_count_and_faces(monkeypatch):
    # the worker-side cache, run in this process: the newest polyhedron is
    # always kept, older ones go when the count or the total faces is exceeded
    import cage_planner.app.compute_pool as compute_pool
    monkeypatch.setattr(compute_pool, '_worker_polyhedra', type(compute_pool._worker_polyhedra)())
    monkeypatch.setattr(compute_pool, 'WORKER_CACHE_SIZE', 2)
    polys = [perturbed_pocket_block(seed) for seed in range(3)]
    jobs = [polyhedron_job(p) for p in polys]
    rebuilt = [compute_pool._worker_polyhedron(job) for job in jobs]
    assert list(compute_pool._worker_polyhedra) == [jobs[1][0], jobs[2][0]]
    assert compute_pool._worker_polyhedron(jobs[2]) is rebuilt[2]  # a hit: no rebuild
    assert np.array_equal(rebuilt[0].faces, polys[0].faces)
    monkeypatch.setattr(compute_pool, 'WORKER_CACHE_FACES', polys[0].n_faces)
    compute_pool._worker_polyhedron(jobs[0])
    assert list(compute_pool._worker_polyhedra) == [jobs[0][0]]
