"""The compiled search engine gives the Python engine's answers, bit for bit.

Both engines of ``best_first_search`` (core/search.py, core/kernels.py) run
on every bundled mesh, on seeded perturbations of them and on the tunnel
brackets, at several look-ahead widths, with and without the tunnel hook;
closed list, openings, parents, lower-neighbour openings, escape flag and
the node counts must be equal (floats compared exactly), and the pair
counts on the same look-ahead schedule (the default ones differ: the
compiled engine counts its own, ``search.COMPILED_LOOKAHEAD``). The hand
over of ``engine='auto'`` from Python to the compiled loop mid-search is
checked the same way, and both engines' polychoron lists against Definition 9.

Every case runs in the polygon face model (the default: coplanar triangles
merged, ``kernels.polygon_nodes``) and in the triangle model
(``merge_coplanar=False``, ``kernels.polychoron_nodes``).
"""

import numpy as np
import pytest
import trimesh

from cage_planner.core import CagingGraph, plan_cage, Polyhedron, SearchLimitError
from cage_planner.core import search
from cage_planner.core.squeeze import locate_on_surface, squeeze
from cage_planner.core.tunnels import TunnelSet
from cage_planner.objects import bundled, test_solids

kernels = pytest.importorskip('cage_planner.core.kernels', reason='numba is not installed')
from cage_planner.core.prebuilt import jit_twin  # noqa: E402


def _cases():
    for name in bundled.names():
        mesh = bundled.load(name)
        yield name, mesh.vertices, mesh.faces, bundled.BUNDLED[name].demo_grasp
    rng = np.random.default_rng(11)
    for name in bundled.names():
        mesh = bundled.load(name)
        jitter = rng.normal(scale=2e-5, size=mesh.vertices.shape)
        vertices = mesh.vertices + jitter
        grasp = [vertices[np.argmin(np.linalg.norm(vertices - p, axis=1))]
                 for p in bundled.BUNDLED[name].demo_grasp]
        yield f'{name}_perturbed', vertices, mesh.faces, grasp
    yield ('c_bracket', *test_solids.c_bracket(), ([0, 0, -0.015], [0, 0, 0.015]))
    yield ('pit_bracket', *test_solids.pit_bracket(0.03, 0.01, 0.012, 0.008, 0.004, 0.006),
           ([0.004, 0.001, -0.008], [-0.004, -0.001, 0.019]))


CASES = {name: (vertices, faces, grasp) for name, vertices, faces, grasp in _cases()}

#: The compiled engine's default look-ahead: the Python engine on it counts the same pairs.
ONE = search.COMPILED_LOOKAHEAD


def _trace(poly, grasp, engine, lookahead, tunnels):
    graph = CagingGraph(poly)
    curves = TunnelSet(graph) if tunnels else None
    s1, s2 = (locate_on_surface(poly, p) for p in grasp)
    squeezed = squeeze(graph, s1.face, s2.face, s1.point, at_minimum=curves)
    if graph.is_escape(squeezed.d):
        return None
    return search.best_first_search(graph, squeezed.node, squeezed.d, lookahead=lookahead,
                                    at_minimum=curves, engine=engine)


def _assert_same(a, b, pairs=True):
    assert (a is None) == (b is None)
    if a is None:
        return
    assert a.steps == b.steps
    np.testing.assert_array_equal(a.nodes, b.nodes)
    assert a.d.tobytes() == b.d.tobytes()
    np.testing.assert_array_equal(a.parent, b.parent)
    assert a.min_neighbour_d.tobytes() == b.min_neighbour_d.tobytes()
    assert a.escaped == b.escaped
    assert a.nodes_evaluated == b.nodes_evaluated
    if pairs:
        assert a.pairs_evaluated == b.pairs_evaluated


@pytest.mark.parametrize('merge', [True, False], ids=['polygons', 'triangles'])
@pytest.mark.parametrize('name', sorted(CASES))
def test_engines_agree(name, merge):
    vertices, faces, grasp = CASES[name]
    poly = Polyhedron.from_arrays(vertices, faces, merge_coplanar=merge)
    for tunnels in (True, False):
        python = {la: _trace(poly, grasp, 'python', la, tunnels) for la in (None, 1, 4)}
        for lookahead in (None, 1, 4):
            compiled = _trace(poly, grasp, 'compiled', lookahead, tunnels)
            _assert_same(python[lookahead], compiled, pairs=lookahead is not None)
            if lookahead is None and compiled is not None:
                # by default the schedules differ: the compiled loop evaluates a
                # polychoron when it pushes it, and counts as Python without a look-ahead
                python_pairs = python[ONE].pairs_evaluated
                assert compiled.pairs_evaluated == python_pairs


@pytest.mark.parametrize('name', ['dimpled_dumbbell', 'pocket_block', 'pit_bracket',
                                  'crossed_grooves_perturbed'])
def test_auto_hands_over_mid_search(name, monkeypatch):
    vertices, faces, grasp = CASES[name]
    poly = Polyhedron.from_arrays(vertices, faces)
    reference = _trace(poly, grasp, 'python', None, True)
    for handoff in (1, 3, 10):
        monkeypatch.setattr(search, '_handoff', lambda engine, graph, pops=handoff: pops)
        _assert_same(reference, _trace(poly, grasp, 'auto', None, True))


def test_plans_agree_with_tunnels_known_up_front(monkeypatch):
    # all_tunnels: tunnel edges exist before the search (the loop's EXTRA return);
    # the Python engine on the compiled engine's schedule, for the same pairs_evaluated
    monkeypatch.setattr(search, 'LOOKAHEAD', ONE)
    monkeypatch.setattr(search, 'LOOKAHEAD_LONG', ONE)
    for name in ('c_bracket', 'pit_bracket', 'dimpled_dumbbell'):
        vertices, faces, grasp = CASES[name]
        poly = Polyhedron.from_arrays(vertices, faces)
        answers = []
        for engine in ('python', 'compiled'):
            monkeypatch.setenv('CAGE_PLANNER_ENGINE', engine)
            result = plan_cage(poly, *grasp, all_tunnels=True).to_dict()
            result.pop('seconds')
            answers.append(result)
        assert answers[0] == answers[1]


@pytest.mark.parametrize('keep_slots', [1 << 14, 64], ids=['kept', 'dropped'])
def test_a_graphs_searches_share_one_state(keep_slots, monkeypatch):
    # LoopState.take: a graph's later searches run on the spare state of its
    # earlier ones, emptied (one past KEEP_SLOTS is not kept); each trace
    # must be the one a graph of its own gives, in any order of searches,
    # after a search that ended in an error too
    monkeypatch.setattr(kernels.LoopState, 'KEEP_SLOTS', keep_slots)
    vertices, faces, grasp = CASES['dimpled_dumbbell']
    poly = Polyhedron.from_arrays(vertices, faces)
    graph = CagingGraph(poly)
    s1, s2 = (locate_on_surface(poly, p) for p in grasp)
    squeezed = squeeze(graph, s1.face, s2.face, s1.point)
    closed = search.best_first_search(CagingGraph(poly), squeezed.node, squeezed.d).nodes
    starts = [squeezed.node] + [int(k) for k in closed[len(closed) // 7::len(closed) // 7]]
    starts = [k for k in starts if not graph.is_escape(graph.record(k).d)]
    assert len(starts) > 5
    with pytest.raises(SearchLimitError):
        search.best_first_search(graph, starts[0], graph.record(starts[0]).d, max_steps=3,
                                 engine='compiled')
    for key in starts + starts[::-1]:
        shared = search.best_first_search(graph, key, graph.record(key).d, engine='compiled')
        alone = CagingGraph(poly)
        _assert_same(search.best_first_search(alone, key, alone.record(key).d,
                                              engine='python', lookahead=ONE), shared)
    spare = vars(graph).get('_spare_loop_state')
    if keep_slots > 64:
        assert isinstance(spare, kernels.LoopState)
    else:
        assert spare is None   # the dumbbell's searches outgrow 64 slots: none kept


@pytest.mark.parametrize('lows, until', [(1, 1 << 10), (1 << 12, 1 << 10), (1 << 12, 0)],
                         ids=['colliding', 'default', 'unseen-only'])
def test_lowest_neighbour_memo_in_any_size(lows, until, monkeypatch):
    # the memo of polychora's two lowest openings (LoopState.LOWS slots): one
    # slot (every polychoron evicts the last) or the default, kept over a
    # graph's searches, filled at every step or (LOWS_UNTIL 0, as a long
    # search after its first steps) only at the steps without a lower parent,
    # the others pushing their unseen nodes only; the Python engine's traces
    # each time
    monkeypatch.setattr(kernels.LoopState, 'LOWS', lows)
    monkeypatch.setattr(kernels.LoopState, 'LOWS_UNTIL', until)
    for name in ('dimpled_dumbbell', 'crossed_grooves_perturbed', 'pit_bracket'):
        vertices, faces, grasp = CASES[name]
        for merge in (True, False):
            poly = Polyhedron.from_arrays(vertices, faces, merge_coplanar=merge)
            graph = CagingGraph(poly)
            s1, s2 = (locate_on_surface(poly, p) for p in grasp)
            start = squeeze(graph, s1.face, s2.face, s1.point).node
            closed = search.best_first_search(CagingGraph(poly), start,
                                              graph.record(start).d).nodes
            for key in [start] + [int(k) for k in closed[1::max(1, len(closed) // 4)]]:
                d = graph.record(key).d
                if graph.is_escape(d):
                    continue
                _assert_same(search.best_first_search(CagingGraph(poly), key, d,
                                                      engine='python', lookahead=ONE),
                             search.best_first_search(graph, key, d, engine='compiled'))
            assert len(vars(graph)['_spare_loop_state'].lows[0]) == lows


class _Hook:
    """An ``at_minimum`` hook that lists where it was asked and names no tunnel."""

    def __init__(self, quiet=None):
        self.asked = []
        if quiet is not None:
            self.quiet = np.array(sorted(quiet), dtype=np.int64)

    def __call__(self, key, d):
        self.asked.append(int(key))
        return []


def _bumpy(subdivisions=3, seed=3, amplitude=0.02):
    """A scan-like blob (bench/bench_grasps.py): its searches pass several minima."""
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    radius = 1 + np.random.default_rng(seed).uniform(-amplitude, amplitude, len(mesh.vertices))
    return Polyhedron.from_arrays(mesh.vertices * radius[:, None], mesh.faces)


def test_quiet_minima_are_not_asked():
    # a hook's quiet nodes (where it is known to return []): the compiled loop
    # asks it everywhere else, and the trace is the one of a hook asked everywhere
    from cage_planner.core.immobilizing import screen_minima
    poly = _bumpy()
    graph = CagingGraph(poly)
    tried = 0
    for start in screen_minima(poly, engine='python')[0].tolist():
        d = graph.record(start).d
        everywhere = _Hook()
        reference = search.best_first_search(graph, start, d, at_minimum=everywhere,
                                             engine='python', lookahead=ONE)
        if len(everywhere.asked) < 2:
            continue
        tried += 1
        for quiet in (everywhere.asked[::2], everywhere.asked[1::2], [start + 1]):
            hook = _Hook(quiet)
            _assert_same(reference, search.best_first_search(graph, start, d, at_minimum=hook,
                                                              engine='compiled'))
            assert hook.asked == [k for k in everywhere.asked if k not in quiet]
            python = _Hook(quiet)   # the Python loop asks it everywhere
            _assert_same(reference, search.best_first_search(graph, start, d,
                                                              at_minimum=python,
                                                              engine='python', lookahead=ONE))
            assert python.asked == everywhere.asked
        if tried == 3:
            break
    assert tried == 3


def test_step_limit_in_both_engines():
    vertices, faces, grasp = CASES['dimpled_dumbbell']
    poly = Polyhedron.from_arrays(vertices, faces)
    for engine in ('python', 'compiled'):
        graph = CagingGraph(poly)
        s1, s2 = (locate_on_surface(poly, p) for p in grasp)
        squeezed = squeeze(graph, s1.face, s2.face, s1.point)
        with pytest.raises(SearchLimitError, match='5 steps'):
            search.best_first_search(graph, squeezed.node, squeezed.d, max_steps=5,
                                     engine=engine)


def test_engine_choice_is_checked():
    poly = Polyhedron.from_arrays(*test_solids.c_bracket())
    graph = CagingGraph(poly)
    with pytest.raises(ValueError, match='engine'):
        search.best_first_search(graph, 0, 1.0, engine='fast')

    class Other(CagingGraph):
        pass

    with pytest.raises(TypeError, match='CagingGraph'):
        search.best_first_search(Other(poly), 0, 1.0, engine='compiled')


def test_polychora_of_features_sharing_faces_by_hand():
    # 10 faces; features 0 and 1 both at faces 1 and 2, feature 2 at face 7, feature 3
    # at faces 2 and 7 (each feature's faces ascending, as CagingGraph.incidence has them).
    # Node (0, 1): pairs (1, 1) -> 11, (1, 2) -> 12, (2, 1) -> 12 again (dropped: it came
    # first as (1, 2)), (2, 2) -> 22. Node (0, 3) shares one face only: no repeat, and
    # node (3, 0) lists the same ids in its own pair order, not sorted
    inc_ptr = np.array([0, 2, 4, 5, 7], dtype=np.int64)
    inc_faces = np.array([1, 2, 1, 2, 7, 2, 7], dtype=np.int64)
    out = np.empty(4, dtype=np.int64)
    n, nf = 4, 10
    for key, expected in [(0 * n + 1, [11, 12, 22]), (1 * n + 0, [11, 12, 22]),
                          (0 * n + 0, [11, 12, 22]), (0 * n + 2, [17, 27]),
                          (2 * n + 0, [17, 27]), (2 * n + 2, [77]),
                          (0 * n + 3, [12, 17, 22, 27]), (3 * n + 0, [12, 22, 17, 27]),
                          (3 * n + 3, [22, 27, 77])]:
        m = kernels.polychora(key, n, nf, inc_ptr, inc_faces, out)
        assert out[:m].tolist() == expected


@pytest.mark.parametrize('merge', [True, False], ids=['polygons', 'triangles'])
@pytest.mark.parametrize('name', sorted(CASES))
def test_faces_at_each_feature_ascend(name, merge):
    # kernels.polychora looks for repeated ids only where two features' face ranges meet:
    # that needs each feature's faces in ascending order (Polyhedron.vertex_faces,
    # edge_faces), which CagingGraph.incidence keeps
    vertices, faces, _ = CASES[name]
    ptr, at = CagingGraph(Polyhedron.from_arrays(vertices, faces,
                                                 merge_coplanar=merge)).incidence()
    starts = np.zeros(len(at), dtype=bool)
    starts[ptr[:-1][np.diff(ptr) > 0]] = True
    assert np.all((np.diff(at) > 0) | starts[1:])


@pytest.mark.parametrize('merge', [True, False], ids=['polygons', 'triangles'])
@pytest.mark.parametrize('name', ['dimpled_dumbbell', 'pocket_block'])
def test_polychora_are_listed_in_incidence_order_once_each(name, merge):
    # both engines' lists (CagingGraph.polychora, kernels.polychora) against Definition 9
    # written out: every face i at x with every face j at y, the first time each id comes.
    # Every pair of features on one face (where faces are shared, and ids repeat) and a
    # sample of the others
    mesh = bundled.load(name)
    poly = Polyhedron.from_arrays(mesh.vertices, mesh.faces, merge_coplanar=merge)
    graph = CagingGraph(poly)
    n, nf = graph.n_features, poly.n_faces
    inc_ptr, inc_faces = graph.incidence()
    faces = [inc_faces[inc_ptr[f]:inc_ptr[f + 1]].tolist() for f in range(n)]
    stars = [[] for _ in range(nf)]  # the features at each face
    for g in range(n):
        for f in faces[g]:
            stars[f].append(g)
    close = {x * n + y for star in stars for x in star for y in star}
    rng = np.random.default_rng(5)
    keys = sorted(close) + rng.integers(0, n * n, size=3000).tolist()
    out = np.empty(int(np.diff(inc_ptr).max()) ** 2, dtype=np.int64)
    repeats = 0
    for key in keys:
        x, y = divmod(int(key), n)
        expected = []
        for i in faces[x]:
            for j in faces[y]:
                pid = i * nf + j if i <= j else j * nf + i
                if pid in expected:
                    repeats += 1
                else:
                    expected.append(pid)
        m = kernels.polychora(key, n, nf, inc_ptr, inc_faces, out)
        assert out[:m].tolist() == expected == graph.polychora(key)
    assert repeats > 0  # the dedupe was exercised


@pytest.mark.parametrize('count', [0, 1, 2, 7, 42, kernels.INSERTION_SORT_MAX,
                                   kernels.INSERTION_SORT_MAX + 1, 500])
def test_sorted_unique_sorts_and_drops_repeats_in_place_or_by_argsort(count):
    # both of its paths (insertion up to INSERTION_SORT_MAX keys, else argsort) give
    # numpy's np.unique of the keys, each with its own opening, inside [start, stop)
    rng = np.random.default_rng(count)
    start = 3
    keys = rng.integers(0, max(count // 2, 1), size=count + 6).astype(np.int64)
    d = keys * 0.5 + 0.25     # a repeated key has the same opening, as in the kernels
    before_keys, before_d = keys.copy(), d.copy()
    m = kernels._sorted_unique(keys, d, start, start + count)
    want = np.unique(before_keys[start:start + count])
    assert keys[start:start + m].tolist() == want.tolist()
    assert d[start:start + m].tolist() == (want * 0.5 + 0.25).tolist()
    assert keys[:start].tolist() == before_keys[:start].tolist()   # outside: untouched
    assert d[:start].tolist() == before_d[:start].tolist()


@pytest.mark.parametrize('seed', range(4))
def test_lows_of_unsorted_repeated_candidates_are_those_of_the_sorted_unique(seed):
    # _remember_lows reads a polychoron's candidates as the closed forms give them
    # (unsorted, a pair met twice repeated, with the same opening); the lowest
    # opening other than node v's must be the one of the sorted unique keys, for
    # every v, ties for the lowest included (seeds 2, 3: few distinct openings)
    rng = np.random.default_rng(seed)
    jit = jit_twin('kernels')
    for _ in range(200):
        distinct = rng.choice(50, size=rng.integers(1, 12), replace=False).astype(np.int64)
        opening = dict(zip(distinct.tolist(), rng.integers(0, 3 if seed >= 2 else 1000,
                                                           len(distinct)) * 0.125))
        keys = rng.choice(distinct, size=rng.integers(len(distinct), 3 * len(distinct)))
        keys = np.concatenate([distinct, keys]).astype(np.int64)
        rng.shuffle(keys)
        values = np.array([opening[k] for k in keys.tolist()])
        lows_key = np.full((4, 2), kernels.EMPTY, dtype=np.int64)
        lows_d = np.empty((4, 2))
        jit._remember_lows(lows_key, lows_d, 7, keys, values, len(keys))
        slot = jit._low_slot(lows_key, 7)
        assert lows_key[slot, 0] == 7
        for v in distinct.tolist() + [99]:
            others = [opening[k] for k in opening if k != v]
            got = lows_d[slot, 1] if lows_key[slot, 1] == v else lows_d[slot, 0]
            assert got == (min(others) if others else np.inf)


def test_compiled_triangle_closed_forms_are_the_numpy_ones():
    # every polychoron of a triangle-model mesh: polychoron_nodes (the loop's
    # _triangle_candidates, sorted and unique) against the numpy closed forms
    vertices, faces, _ = CASES['dimpled_dumbbell_perturbed']
    poly = Polyhedron.from_arrays(vertices, faces, merge_coplanar=False)
    assert poly.is_triangulated
    graph = CagingGraph(poly)
    tables = graph.face_tables()
    floats = np.ascontiguousarray(tables.floats, dtype=np.float64)
    ints = np.ascontiguousarray(tables.ints, dtype=np.int64)
    keys, d = np.empty(42, dtype=np.int64), np.empty(42)
    nf = poly.n_faces
    rng = np.random.default_rng(5)
    pairs = sorted({(int(i), int(j)) for i, j in np.sort(rng.integers(0, nf, (3000, 2)), 1)}
                   | {(i, i) for i in range(0, nf, 7)})
    ids = [i * nf + j for i, j in pairs]
    expected = graph.polychoron_node_lists(ids)
    for pid, (expected_keys, expected_d) in zip(ids, expected):
        m = kernels.polychoron_nodes(pid, nf, poly.n_features, floats, ints, poly.tol.interior,
                                     poly.tol.parallel ** 2, keys, d)
        assert keys[:m].tolist() == expected_keys
        assert d[:m].tobytes() == np.array(expected_d).tobytes()


@pytest.mark.parametrize('size', [8, 1000, 70_000])
def test_heap_children_share_a_cache_line_and_growth_keeps_the_entries(size):
    # record 1 starts a 64-byte line (so do 2k + 1 for every k): the two
    # children a sift step compares are one line; _heap_grown keeps them so.
    # The sizes: a small block, one of 32 KB, and one of 2.2 MB, past glibc's
    # mmap threshold (128 KB), whose blocks start 16 bytes into a page
    # (numpy's and numba's allocations fall at different offsets mod 64).
    # A split open list's cold entries and bound (the end, before 2 scratch
    # slots) move with the end, in the JIT's growth and in LoopState's
    jit = jit_twin('kernels')
    rec, rd = kernels._heap(size)
    assert rec.shape == (size + 3, 4) and rd.base is not None
    assert (rec.ctypes.data + 32) % 64 == 0 and rec.flags.c_contiguous
    used, cold = size // 2, size - size // 2 - 1
    entries = np.arange(4 * size).reshape(size, 4)
    rec[:used] = entries[:used]
    rec[size - cold:size + 1] = entries[used:]   # the cold entries, then the bound
    rd[:size, 0] = np.arange(size) * 0.5
    rd_cold = rd[size - cold:size + 1, 0].tolist()

    def kept(rec, rd):
        ends = len(rec) - 3 - cold, len(rec) - 2
        assert rec[:used, 1:].tolist() == entries[:used, 1:].tolist()
        assert rec[ends[0]:ends[1], 1:].tolist() == entries[used:, 1:].tolist()
        assert rd[ends[0]:ends[1], 0].tolist() == rd_cold
    for grow in (jit._heap_grown, kernels._heap):
        for _ in range(3):
            rec, rd = (grow((rec, rd), used, cold) if grow is jit._heap_grown
                       else grow(2 * len(rec), (rec, rd), used, cold))
            assert (rec.ctypes.data + 32) % 64 == 0 and rec.flags.c_contiguous
            kept(rec, rd)


@pytest.mark.parametrize('hot', [1, 3, 64])
def test_a_split_open_list_pops_as_one_heap(hot, monkeypatch):
    # a search without a look-ahead splits its open list (kernels._refill): a
    # heap below a bound, the rest unordered. Refills of 1, 3 or 64 entries
    # (many refills; ties at the bound), pushes of the tunnel hook between
    # them, a growth with cold entries: the traces are the Python engine's
    monkeypatch.setattr(kernels.LoopState, 'HOT', hot)
    from cage_planner.objects import families
    mesh, grasp = families.FAMILIES['local_cage'](3000)
    cases = [(name, CASES[name][0], CASES[name][1], CASES[name][2])
             for name in ('dimpled_dumbbell', 'pit_bracket', 'crossed_grooves_perturbed')]
    cases.append(('local_cage_3000', mesh.vertices, mesh.faces, grasp))
    grown = False
    for name, vertices, faces, grasp in cases:
        poly = Polyhedron.from_arrays(vertices, faces)
        for tunnels in (True, False):
            trace = _trace(poly, grasp, 'compiled', None, tunnels)
            _assert_same(_trace(poly, grasp, 'python', ONE, tunnels), trace)
            grown |= trace.nodes_evaluated - trace.steps > 1024   # past the first heap
    assert grown


def test_prefetch_changes_nothing_even_past_the_end():
    # a hint: it reads no value into the program and cannot fault
    from numba import njit
    jit = jit_twin('kernels')   # the JIT module (kernels itself may be bound to the prebuilt)

    @njit
    def touch(table, index):
        jit._prefetch(table, index)
        jit._prefetch_tag(table, index)
        return table.sum()
    table = np.arange(16, dtype=np.int64)
    for index in (0, 15, 16, 10 ** 9, -5):
        assert touch(table, index) == 120
    assert table.tolist() == list(range(16))


@pytest.mark.parametrize('name', ['crossed_grooves', 'pocket_block', 'c_bracket'])
def test_compiled_polygon_closed_forms_are_the_numpy_ones(name):
    # every polychoron of a polygon-face mesh (faces of up to 4-6 corners here; pocket_block's
    # 8 triangles give 36 pairs of triangles, which take _triangle_candidates on their rows)
    vertices, faces, _ = CASES[name]
    poly = Polyhedron.from_arrays(vertices, faces)
    assert not poly.is_triangulated and poly.face_sizes.max() > 3
    tables = kernels.polygon_tables(poly)
    packed = kernels.packed_triangles(poly)   # the triangle pairs' rows
    k = int(poly.face_sizes.max())
    keys, d = np.empty(4 * k * k + 2 * k, dtype=np.int64), np.empty(4 * k * k + 2 * k)
    nf = poly.n_faces
    ids = [i * nf + j for i in range(nf) for j in range(i, nf)]
    expected = CagingGraph(poly).polychoron_node_lists(ids)
    for pid, (expected_keys, expected_d) in zip(ids, expected):
        m = kernels.polygon_nodes(pid, nf, poly.n_features, poly.n_vertices, poly.n_edges,
                                  *packed, *tables, poly.tol.interior, poly.tol.parallel ** 2,
                                  keys, d)
        assert keys[:m].tolist() == expected_keys
        assert d[:m].tobytes() == np.array(expected_d).tobytes()
    if name == 'pocket_block':  # the packed triangle rows were read
        assert int(np.sum(poly.face_sizes == 3)) == 8


def test_packed_triangle_rows_hold_the_polygon_tables_numbers():
    # row f of packed_triangles, written out face by face from the polygon tables in the
    # triangle model's _FaceTables layout: corners, the sides' edge starts, vectors,
    # |b - a|^2 and inverses, the face row; corner ids, the sides' and the face's
    # feature ids, the sides' end vertices a, then b; zeros for a face of more corners
    vertices, faces, _ = CASES['pocket_block']
    poly = Polyhedron.from_arrays(vertices, faces)
    fptr, pf, pi, ef, ei, ff = kernels.polygon_tables(poly)
    tf, ti = kernels.packed_triangles(poly)
    nv, ne = poly.n_vertices, poly.n_edges
    assert tf.shape == (poly.n_faces, 49) and ti.shape == (poly.n_faces, 13)
    for f in range(poly.n_faces):
        slots = range(fptr[f], fptr[f + 1])
        if len(slots) != 3:
            assert not tf[f].any() and not ti[f].any()
            continue
        edges = [pi[a, 1] for a in slots]
        expected_f = ([x for a in slots for x in pf[a, :3]]
                      + [x for e in edges for x in ef[e, 0:3]]
                      + [x for e in edges for x in ef[e, 3:6]]
                      + [ef[e, 6] for e in edges] + [ef[e, 7] for e in edges] + list(ff[f]))
        expected_i = ([pi[a, 0] for a in slots] + [nv + e for e in edges] + [nv + ne + f]
                      + [ei[e, 0] for e in edges] + [ei[e, 1] for e in edges])
        assert tf[f].tobytes() == np.array(expected_f).tobytes()
        assert ti[f].tolist() == expected_i
    # a polyhedron without triangles (crossed_grooves: quads and pentagons) has no rows
    vertices, faces, _ = CASES['crossed_grooves']
    poly = Polyhedron.from_arrays(vertices, faces)
    assert 3 not in set(poly.face_sizes.tolist())
    assert kernels.packed_triangles(poly)[0].shape == (0, 49)
