"""
The enumeration's fast path and working frame (issues 8, 9, 10).

``find_immobilizing_grasps`` assembles a result only for the cages it
lists, classifies each minimum once and may run the compiled engine: its
answers must be those of the reference loop (``fast=False``: every minimum
searched and assembled by ``plan_cage_at_node``), bit for bit. At an extreme
size or far from the origin it plans in the working frame, like
``plan_cage``, and maps every answer back.
"""

import json

import numpy as np
import pytest
import trimesh

from cage_planner.core import (CagingGraph, find_immobilizing_grasps, plan_cage_at_node,
                               Polyhedron)
from cage_planner.objects import bundled
from cage_planner.objects.test_solids import c_bracket, pit_bracket

# agreement across pure scalings (the scale factor rounds each coordinate)
SCALE_RTOL = 1e-9


def bumpy(subdivisions=3, seed=3, amplitude=0.02):
    """A scan-like blob (bench/bench_grasps.py): an icosphere with radial noise."""
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    radius = 1 + np.random.default_rng(seed).uniform(-amplitude, amplitude, len(mesh.vertices))
    return Polyhedron.from_arrays(mesh.vertices * radius[:, None], mesh.faces)


def answers(ranked) -> str:
    """Everything a listed cage says (the result's JSON less its time), as one string."""
    out = []
    for cage in ranked:
        result = cage.result.to_dict()
        result.pop('seconds')
        out.append({'grasp': cage.grasp.to_dict(), 'node': cage.grasp.node,
                    'robustness': repr(cage.robustness),
                    'relative': repr(cage.relative_robustness), 'result': result,
                    'closed_list_points': cage.result.closed_list_points.tolist(),
                    'duplicates': [(g.node, g.to_dict()) for g in cage.duplicates]})
    return json.dumps(out)


MESHES = {
    'bumpy': bumpy,
    'dimpled_dumbbell': lambda: Polyhedron.from_trimesh(bundled.load('dimpled_dumbbell')),
    'pit_bracket': lambda: Polyhedron.from_arrays(*pit_bracket()),
    'c_bracket': lambda: Polyhedron.from_arrays(*c_bracket()),
}


@pytest.mark.parametrize('name, options', [
    (name, options) for name in sorted(MESHES)
    for options in ({}, {'tunnels': False}, {'min_depth': 0.0}, {'dedupe_copies': False})
    if name != 'bumpy' or not options])
def test_fast_path_lists_what_the_reference_lists(name, options):
    poly = MESHES[name]()
    reference = find_immobilizing_grasps(poly, fast=False, **options)
    fast = find_immobilizing_grasps(poly, **options)
    assert answers(fast) == answers(reference)
    skip = ('seconds', 'assembled', 'flushes')
    assert {k: v for k, v in fast.stats.items() if k not in skip} == \
        {k: v for k, v in reference.stats.items() if k not in skip}


@pytest.mark.parametrize('name, top', [(name, top) for name in sorted(MESHES) for top in (1, 3)
                                       if name != 'bumpy' or top == 3])
def test_best_few_are_the_first_of_the_whole_list(name, top):
    # max_results assembles only the listed cages (deferred; a tunnel edge
    # added by a later search first assembles the ones pending)
    poly = MESHES[name]()
    whole = find_immobilizing_grasps(poly, fast=False)
    best = find_immobilizing_grasps(poly, top)
    assert answers(best) == answers(whole[:top])
    assert best.stats['duplicates'] == whole.stats['duplicates']
    if name == 'pit_bracket' and top == 1:
        # the second search meets a false minimum (a tunnel edge): the first
        # cage, deferred, was assembled before the edge was added
        assert best.stats['flushes'] == 1


def test_deferred_assembly_is_done_only_for_the_listed():
    poly = bumpy()
    best = find_immobilizing_grasps(poly, 2)
    whole = find_immobilizing_grasps(poly)
    assert len(whole) > 2 and best.stats['assembled'] == 2
    assert whole.stats['assembled'] == len(whole) + whole.stats['duplicates']


def _mapped(ranked, scale, shift=0.0):
    """The cages' frame-dependent numbers, taken back to the unit mesh's frame."""
    out = []
    for cage in ranked:
        # (not the puncture or escape points: which of two symmetric saddles
        # is crossed first is a float tie, frame-dependent)
        points = [(np.asarray(p) - shift) / scale for p in (cage.grasp.p1, cage.grasp.p2)]
        out.append((cage.grasp.features, cage.grasp.contact_type, len(cage.duplicates),
                    cage.grasp.distance / scale, cage.result.maximal.sigma / scale,
                    cage.robustness / scale, cage.relative_robustness, points))
    return out


def _agree(got, base, rtol, atol):
    assert len(got) == len(base) > 0
    for g, b in zip(got, base):
        assert g[:3] == b[:3]
        assert g[3:7] == pytest.approx(b[3:7], rel=rtol)
        for p, q in zip(g[7], b[7]):
            assert np.abs(p - q).max() <= atol


@pytest.mark.parametrize('name', ['crossed_grooves', 'pocket_block', 'dimpled_dumbbell'])
@pytest.mark.parametrize('scale', [1e-100, 1e100])
def test_grasps_scale_with_the_object(name, scale):
    mesh = bundled.load(name)
    base = find_immobilizing_grasps(Polyhedron.from_trimesh(mesh))
    poly = Polyhedron.from_arrays(np.asarray(mesh.vertices) * scale, mesh.faces)
    assert poly.working is not poly
    ranked = find_immobilizing_grasps(poly)
    size = float(np.ptp(mesh.vertices, axis=0).max())
    _agree(_mapped(ranked, scale), _mapped(base, 1.0), SCALE_RTOL, SCALE_RTOL * size)
    for cage in ranked:  # every point of the result is in the user's frame
        result = cage.result
        path = np.array([[g.p1, g.p2] for g in result.escape_path])
        assert np.isfinite(path).all() and np.isfinite(result.closed_list_points).all()
        assert np.abs(path).max() < 10 * size * scale
        assert np.abs(result.closed_list_points).max() < 10 * size * scale
        assert result.closed_list_openings.max() == pytest.approx(result.maximal.sigma)


@pytest.mark.parametrize('name', ['crossed_grooves', 'pit_bracket'])
def test_grasps_are_frame_independent_far_away(name):
    # vertices on a 2**-12 grid (size ~100): adding 1e12 (2**39.9, ulp 2**-12)
    # is exact, so the two meshes are the same solid and the answers agree to
    # the planner's rounding
    if name == 'pit_bracket':
        vertices, faces = pit_bracket()
    else:
        mesh = bundled.load(name)
        vertices, faces = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    vertices = np.round(np.asarray(vertices) * 2.0 ** 12 * 1000) / 2.0 ** 12
    base = find_immobilizing_grasps(Polyhedron.from_arrays(vertices, faces))
    shift = np.array([1e12, -1e12, 0.5e12])
    assert np.array_equal(vertices + shift - shift, vertices)
    poly = Polyhedron.from_arrays(vertices + shift, faces)
    assert poly.working is not poly
    ranked = find_immobilizing_grasps(poly, min_depth=base[0].robustness * 0.5)
    base = find_immobilizing_grasps(Polyhedron.from_arrays(vertices, faces),
                                    min_depth=base[0].robustness * 0.5)
    _agree(_mapped(ranked, 1.0, shift), _mapped(base, 1.0), SCALE_RTOL, 1e-9 * 100)


def test_min_depth_is_a_length_in_the_users_frame():
    vertices, faces = pit_bracket()
    scale = 1e-100
    poly = Polyhedron.from_arrays(np.asarray(vertices) * scale, faces)
    depth = find_immobilizing_grasps(poly)[0].robustness
    assert len(find_immobilizing_grasps(poly, min_depth=depth * (1 + 1e-6))) == 0
    assert len(find_immobilizing_grasps(poly, min_depth=depth * (1 - 1e-6))) == 2


@pytest.mark.parametrize('scale', [1e-100, 1e100])
def test_plan_cage_at_node_in_the_working_frame(scale):
    mesh = bundled.load('crossed_grooves')
    unit = Polyhedron.from_trimesh(mesh)
    key = find_immobilizing_grasps(unit)[0].grasp.node
    base = plan_cage_at_node(CagingGraph(unit), key)
    poly = Polyhedron.from_arrays(np.asarray(mesh.vertices) * scale, mesh.faces)
    result = plan_cage_at_node(CagingGraph(poly), key)
    assert result.caged and result.steps == base.steps
    assert result.immobilizing.features == base.immobilizing.features
    assert result.maximal.sigma / scale == pytest.approx(base.maximal.sigma, rel=SCALE_RTOL)
    assert result.immobilizing.distance / scale == pytest.approx(base.immobilizing.distance,
                                                                 rel=SCALE_RTOL)
    assert np.allclose(np.asarray(result.immobilizing.p1) / scale, base.immobilizing.p1,
                       rtol=0, atol=1e-12)
    # the closed list itself follows float ties (which of two symmetric nodes
    # first): its points and openings are checked against each other, mapped
    points = result.closed_list_points
    assert np.linalg.norm(points[:, 0] - points[:, 1], axis=1) == pytest.approx(
        result.closed_list_openings, rel=SCALE_RTOL)
    assert np.abs(points).max() / scale == pytest.approx(np.abs(base.closed_list_points).max(),
                                                         rel=SCALE_RTOL)
    assert result.requested['distance'] / scale == pytest.approx(base.requested['distance'],
                                                                 rel=SCALE_RTOL)


@pytest.mark.parametrize('poly', [
    bumpy(2), Polyhedron.from_trimesh(trimesh.creation.uv_sphere(count=[8, 16])),
    Polyhedron.from_arrays(*pit_bracket())], ids=['bumpy', 'uv_sphere', 'pit_bracket'])
def test_tiled_screen_is_the_plain_screen(poly):
    # the tile bound (spatial hierarchy) drops nothing the exact screen keeps:
    # the same keys in the same order and the same openings, bit for bit
    from cage_planner.core.immobilizing import screen_minima
    tiled = screen_minima(poly)
    plain = screen_minima(poly, prune=False)
    assert np.array_equal(tiled[0], plain[0]) and np.array_equal(tiled[1], plain[1])
    tiny = screen_minima(poly, chunk=64)   # one row, one pair piece at a time
    assert np.array_equal(tiny[0], plain[0]) and np.array_equal(tiny[1], plain[1])


def test_tiles_prune_before_the_pair_bounds():
    # on a scan-like blob the tiles leave a small fraction of the candidate
    # pairs to the per-pair bounds (the work the O(n^2) screen did before);
    # the numpy screen's, which this counts (not the compiled one's, which
    # engine 'auto' picks once numba is loaded in the process)
    from cage_planner.core import immobilizing
    poly = bumpy()
    seen = []
    original = immobilizing._support_pairs

    def counting(x, t, *args):
        seen.append(len(t))
        return original(x, t, *args)
    immobilizing._support_pairs = counting
    try:
        immobilizing.screen_minima(poly, engine='python')
    finally:
        immobilizing._support_pairs = original
    nv, ne = poly.n_vertices, poly.n_edges
    row_side = nv * (nv - 1) // 2 + nv * ne + ne * (ne - 1) // 2   # VV, VE, EE
    assert 0 < sum(seen) < 0.25 * row_side


def test_compiled_searches_list_what_the_reference_lists(monkeypatch):
    # an enumeration of many minima loads the compiled engine up front
    # (engine 'auto'): the same answers as the reference loop in Python, on the
    # compiled engine's look-ahead schedule (for the same pairs_evaluated)
    pytest.importorskip('numba')
    from cage_planner.core import immobilizing, search
    monkeypatch.setattr(search, 'LOOKAHEAD', search.COMPILED_LOOKAHEAD)
    monkeypatch.setattr(search, 'LOOKAHEAD_LONG', search.COMPILED_LOOKAHEAD)
    poly = bumpy()
    reference = find_immobilizing_grasps(poly, fast=False)
    monkeypatch.setenv('CAGE_PLANNER_ENGINE', 'auto')
    monkeypatch.setattr(immobilizing, 'COMPILED_FROM', 1)
    fast = find_immobilizing_grasps(poly)
    import sys
    assert 'cage_planner.core.kernels' in sys.modules
    assert answers(fast) == answers(reference)
