"""Closed-list analysis (Definitions 11-13) on hand-written search traces.

Each trace is what best-first search would pop on a small graph given by an
explicit adjacency; the expected punctures are read off by hand from
Definition 13 (a local maximum higher than every earlier puncture-related
local maximum).

Ties: the analysis treats openings within eps of each other as equal
(analysis module doc). The tie tests use the stub tolerance EPS = 2**-10, a
power of two, so that openings like ``3 - EPS`` and the analysis's own
``3 - eps`` are the same float and a difference of exactly EPS is exact.
"""

import numpy as np
import pytest

from cage_planner.core.analysis import _positions_near_levels, analyse_closed_list
from cage_planner.core.search import best_first_search, SearchTrace
from support.graph_stub import GraphStub

EPS = 2.0 ** -10


def make_trace(d, parent, min_nb, nodes=None):
    n = len(d)
    return SearchTrace(nodes=np.arange(n) if nodes is None else np.asarray(nodes),
                       d=np.asarray(d, float),
                       parent=np.asarray(parent), min_neighbour_d=np.asarray(min_nb, float),
                       escaped=d[-1] == 0.0, nodes_evaluated=n, pairs_evaluated=n, seconds=0.0)


def chain_adjacency(n):
    return {i: {j for j in (i - 1, i + 1) if 0 <= j < n} for i in range(n)}


def chain_analysis(d, eps=EPS):
    """Analyse a path graph 0 - 1 - ... - n-1 popped in order (one open node at a time)."""
    n = len(d)
    min_nb = [min(d[j] for j in chain_adjacency(n)[i]) for i in range(n)]
    trace = make_trace(d, [-1] + list(range(n - 1)), min_nb)
    return analyse_closed_list(GraphStub(chain_adjacency(n), eps=eps), trace)


def graph_trace(adjacency, value, order):
    """
    The trace of a hand-derived pop order on a graph.

    Each node's parent is its earliest-popped neighbour (the one that pushed
    it), its min_neighbour_d the smallest opening next to it.
    """
    position = {node: p for p, node in enumerate(order)}
    parent = [-1] + [min(position[m] for m in adjacency[node] if position[m] < position[node])
                     for node in order[1:]]
    min_nb = [min(value[m] for m in adjacency[node]) for node in order]
    return make_trace([value[node] for node in order], parent, min_nb, nodes=order)


# v0 = 0 (1) - saddle 1 (5) - plateau 2, 3, 4 at 3, where 3 also touches 5 (2):
# pop 0, 1, 2, 3 (opens 4 at 3 and 5 at 2), 5 (lower, opens 6), 4, 6 (6), escape 7.
# Node 3 has a lower neighbour, so the plateau {2, 3, 4} is no minimum although
# its first (2) and last (4) members are candidates; 5 is one.
FALSE_PLATEAU = ({0: {1}, 1: {0, 2}, 2: {1, 3}, 3: {2, 4, 5}, 4: {3}, 5: {3, 6}, 6: {5, 7},
                  7: {6}},
                 [1.0, 5.0, 3.0, 3.0, 3.0, 2.0, 6.0, 0.0],
                 [0, 1, 2, 3, 5, 4, 6, 7])


def test_definition_13_on_a_chain():
    # d: 1 2 3 2.5 1.5 4 0.5 5 0 -- a path graph popped in order.
    # local maxima: 3 (pos 2), 4 (pos 5), 5 (pos 7); each higher than the
    # earlier ones, so all three are puncture-related; local minima: v0 (pos 0),
    # 1.5 (pos 4), 0.5 (pos 6).
    d = [1, 2, 3, 2.5, 1.5, 4, 0.5, 5, 0]
    n = len(d)
    min_nb = [min(d[j] for j in chain_adjacency(n)[i]) for i in range(n)]
    trace = make_trace(d, [-1] + list(range(n - 1)), min_nb)
    result = analyse_closed_list(GraphStub(chain_adjacency(n)), trace)
    assert [p.position for p in result.punctures] == [2, 5, 7]
    assert [p.sigma for p in result.punctures] == [3, 4, 5]
    assert result.minima_positions.tolist() == [0, 4, 6]
    assert result.minima_before(5).tolist() == [0, 4]
    # "popped before X[position]": a minimum at the position itself is not
    assert result.minima_before(4).tolist() == [0]
    assert result.minima_before(6).tolist() == [0, 4]


def test_lower_local_maximum_is_not_a_puncture():
    # 1 5 2 4 1.5 6 0: the local max 4 (pos 3) is below the earlier puncture 5
    d = [1, 5, 2, 4, 1.5, 6, 0]
    n = len(d)
    min_nb = [min(d[j] for j in chain_adjacency(n)[i]) for i in range(n)]
    trace = make_trace(d, [-1] + list(range(n - 1)), min_nb)
    result = analyse_closed_list(GraphStub(chain_adjacency(n)), trace)
    assert [p.sigma for p in result.punctures] == [5, 6]


def test_plateau_saddle_counts_once():
    # two saddles at the same opening 3 side by side (a symmetric object),
    # then the descent: strict Definition 12 sees no local maximum at all; the
    # tolerance rule sees one puncture at 3.
    d = [1, 3, 3, 2, 0]
    n = len(d)
    min_nb = [min(d[j] for j in chain_adjacency(n)[i]) for i in range(n)]
    trace = make_trace(d, [-1, 0, 1, 2, 3], min_nb)
    result = analyse_closed_list(GraphStub(chain_adjacency(n)), trace)
    assert [p.sigma for p in result.punctures] == [3]
    # the saddle reported is the one on the search-tree path into the new basin
    assert result.punctures[0].position == 2


def test_two_basins_behind_one_saddle_give_two_minima():
    # v0 (1) - saddle S (5) - basins A (2) and B (1.5), each a dead end, then
    # an escape behind a higher saddle 6. Pop order: v0, S, B, A, T(6), E(0).
    # Definition 11 sees only B as a sequence minimum (A follows a lower B);
    # both are minima of d on the graph.
    adjacency = {0: {1}, 1: {0, 2, 3, 4}, 2: {1}, 3: {1}, 4: {1, 5}, 5: {4}}
    value = {0: 1.0, 1: 5.0, 2: 1.5, 3: 2.0, 4: 6.0, 5: 0.0}
    order = [0, 1, 2, 3, 4, 5]
    d = [value[n] for n in order]
    min_nb = [min(value[j] for j in adjacency[n]) for n in order]
    trace = make_trace(d, [-1, 0, 1, 1, 1, 4], min_nb)
    result = analyse_closed_list(GraphStub(adjacency), trace)
    assert result.minima_positions.tolist() == [0, 2, 3]
    assert [p.sigma for p in result.punctures] == [5.0, 6.0]


def test_plateau_minimum_reported_once_and_false_plateau_rejected():
    # v0 = 1; saddle 4; a plateau of two adjacent nodes at 2 (a minimum),
    # then saddle 5 and a plateau at 3 where one member has a lower neighbour
    # (not a minimum), then the escape.
    adjacency = {0: {1}, 1: {0, 2}, 2: {1, 3}, 3: {2, 4}, 4: {3, 5}, 5: {4, 6},
                 6: {5, 7}, 7: {6}}
    value = [1.0, 4.0, 2.0, 2.0, 5.0, 3.0, 3.0, 0.0]
    n = len(value)
    min_nb = [min(value[j] for j in adjacency[i]) for i in range(n)]
    trace = make_trace(value, [-1] + list(range(n - 1)), min_nb)
    result = analyse_closed_list(GraphStub(adjacency), trace)
    assert result.minima_positions.tolist() == [0, 2]
    assert [p.sigma for p in result.punctures] == [4.0, 5.0]


@pytest.mark.parametrize("d", [[1.0, 0.0], [2.0, 3.0, 0.0]])
def test_single_puncture_is_initial_and_maximal(d):
    n = len(d)
    min_nb = [min(d[j] for j in chain_adjacency(n)[i]) for i in range(n)]
    trace = make_trace(d, [-1] + list(range(n - 1)), min_nb)
    result = analyse_closed_list(GraphStub(chain_adjacency(n)), trace)
    assert len(result.punctures) == 1
    assert result.punctures[0].sigma == max(d)


def test_a_drop_of_exactly_eps_is_a_plateau_and_a_larger_one_a_descent():
    # 1 3 3-EPS 4 0: 3-EPS is not below the running max 3 by more than EPS,
    # so no descent at 3: only the escape's drop from 4 (puncture at pos 3).
    # The node at 3-EPS has neighbours 3 and 4; its plateau (3, 3-EPS: exactly
    # EPS apart) holds pos 1, which touches v0 (1) below: no minimum.
    exact = chain_analysis([1, 3, 3 - EPS, 4, 0])
    assert [p.position for p in exact.punctures] == [3]
    assert exact.minima_positions.tolist() == [0]
    # 1 3 3-2EPS 4 0: a descent at 3 (puncture at pos 1), and 3-2EPS is a
    # plateau of its own whose neighbours (3, 4) are higher: a minimum.
    wider = chain_analysis([1, 3, 3 - 2 * EPS, 4, 0])
    assert [p.position for p in wider.punctures] == [1, 3]
    assert [p.sigma for p in wider.punctures] == [3, 4]
    assert wider.minima_positions.tolist() == [0, 2]


def test_a_basin_tilted_by_exactly_eps_is_one_minimum():
    # 1 4 2 2-EPS 5 0: the nodes at 2 and 2-EPS are one plateau (EPS apart);
    # 2's lowest neighbour 2-EPS is not lower than 2 by more than EPS, so the
    # plateau is a minimum, reported once, at its first-popped member (pos 2).
    exact = chain_analysis([1, 4, 2, 2 - EPS, 5, 0])
    assert exact.minima_positions.tolist() == [0, 2]
    assert [p.position for p in exact.punctures] == [1, 4]
    # tilted by 2EPS: 2 has a lower neighbour; 2-2EPS alone is the minimum
    wider = chain_analysis([1, 4, 2, 2 - 2 * EPS, 5, 0])
    assert wider.minima_positions.tolist() == [0, 3]


def test_a_level_exactly_eps_above_the_last_puncture_is_the_same_puncture():
    # 1 3 2 3+EPS 2.5 5 0: descents at running max 3 (pos 2), 3+EPS (pos 4)
    # and 5 (pos 6). 3+EPS is within EPS of the puncture at 3: one puncture.
    exact = chain_analysis([1, 3, 2, 3 + EPS, 2.5, 5, 0])
    assert [p.position for p in exact.punctures] == [1, 5]
    assert [p.sigma for p in exact.punctures] == [3, 5]
    # 3+2EPS is a new puncture (pos 3, the parent of the descent at pos 4)
    wider = chain_analysis([1, 3, 2, 3 + 2 * EPS, 2.5, 5, 0])
    assert [p.position for p in wider.punctures] == [1, 3, 5]
    assert [p.sigma for p in wider.punctures] == [3, 3 + 2 * EPS, 5]


def test_a_saddle_plateau_tilted_by_eps_reports_the_member_nearest_the_basin():
    # 1 5 5-EPS 2 6 0: the saddle is the plateau {5, 5-EPS}; the descent at
    # pos 3 has level 5, floor 5-EPS, and its parent (pos 2, at 5-EPS exactly
    # on the floor) is the saddle grasp the tree crossed.
    result = chain_analysis([1, 5, 5 - EPS, 2, 6, 0])
    assert [p.position for p in result.punctures] == [2, 4]
    assert [p.sigma for p in result.punctures] == [5 - EPS, 6]


def test_minima_after_a_plateau_are_still_found():
    # 1 4 2 2 5 3 6 0: a plateau minimum at 2 (pos 2, 3: its second member
    # is skipped), then a later minimum at 3 (pos 5, neighbours 5 and 6).
    result = chain_analysis([1, 4, 2, 2, 5, 3, 6, 0])
    assert result.minima_positions.tolist() == [0, 2, 5]
    assert [p.sigma for p in result.punctures] == [4, 5, 6]


def test_a_plateau_with_one_lower_member_is_no_minimum_whatever_its_other_members():
    result = analyse_closed_list(GraphStub(FALSE_PLATEAU[0], eps=EPS), graph_trace(*FALSE_PLATEAU))
    # positions: 0 1 2 3 | 4 = node 5 (the minimum at 2) | 5 = node 4 | 6 7
    assert result.minima_positions.tolist() == [0, 4]
    # descents below 5 from pos 2 on (saddle pos 1); the escape below 6 (pos 6)
    assert [p.position for p in result.punctures] == [1, 6]


def test_v0_on_a_plateau_with_a_way_down_is_no_minimum():
    # 2 2 0: v0 slides along the plateau to a node next to the escape. No
    # immobilizing grasp at all; the positions still index the closed list.
    d = [2.0, 2.0, 0.0]
    trace = make_trace(d, [-1, 0, 1], [2.0, 0.0, 2.0])
    result = analyse_closed_list(GraphStub(chain_adjacency(3), eps=EPS), trace)
    assert result.minima_positions.tolist() == []
    assert trace.nodes[result.minima_positions].tolist() == []
    assert trace.nodes[result.minima_before(2)].tolist() == []
    assert [(p.position, p.sigma) for p in result.punctures] == [(1, 2.0)]


def test_the_hand_derived_pop_order_is_the_searchs():
    adjacency, value, order = FALSE_PLATEAU
    trace = best_first_search(GraphStub(adjacency, d=value, eps=EPS), 0, value[0])
    hand = graph_trace(*FALSE_PLATEAU)
    assert trace.nodes.tolist() == order
    assert trace.parent.tolist() == hand.parent.tolist() == [-1, 0, 1, 2, 3, 3, 4, 6]


def test_the_first_descent_after_a_rise_has_its_saddle_as_parent():
    # Why analysis._saddle_on_tree_path never walks past the parent: in Prim's
    # order, let the running maximum rise to M at pop R and the first descent
    # (d < M - eps) after R be pop i. Its parent P pushed it, so P was popped
    # after R (else i, below M, would have been popped before R) and before i,
    # hence is no descent: d(P) >= M - eps. Checked on best-first searches of
    # random trees plus chords, openings 1..4 shifted by 0, EPS/2 or +-EPS
    # (ties) and one escape.
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(200):
        n = int(rng.integers(3, 12))
        adjacency = {i: set() for i in range(n)}
        edges = [(i, int(rng.integers(0, i))) for i in range(1, n)]
        edges += [tuple(int(k) for k in rng.integers(0, n, 2)) for _ in range(n // 2)]
        for a, b in edges:
            if a != b:
                adjacency[a].add(b)
                adjacency[b].add(a)
        value = rng.integers(1, 5, n) + rng.choice([0.0, EPS / 2, EPS, -EPS], n)
        value[int(rng.integers(1, n))] = 0.0
        trace = best_first_search(GraphStub(adjacency, d=value, eps=EPS), 0, value[0])
        running_max, rose = trace.d[0], True  # v0 sets the first maximum
        for i in range(1, len(trace.d)):
            if trace.d[i] < running_max - EPS and rose:
                assert trace.d[trace.parent[i]] >= running_max - EPS
                checked += 1
                rose = False
            if trace.d[i] > running_max:
                running_max, rose = trace.d[i], True
    assert checked >= 200  # every search ends with a descent: the drop to its escape


@pytest.mark.parametrize('seed, count', [(seed, 2000) for seed in range(5)]
                         + [(seed, 30) for seed in range(5, 10)])
def test_positions_near_levels_is_the_floods_test_on_every_node(seed, count):
    # the index _minima's plateau flood reads: every node within eps of some level
    # (by the flood's own test, brute force over all levels), none other; a short
    # trace (count 30, a few levels: analysis.SHORT_TRACE) takes the Python path
    rng = np.random.default_rng(seed)
    shifts = [0.0, EPS, -EPS, EPS / 2, 2 * EPS]
    d = np.round(rng.uniform(0, 1, count), 2) + rng.choice(shifts, count)
    nodes = rng.permutation(10 * count)[:count]
    levels = d[rng.choice(count, size=int(rng.integers(1, min(40, count // 4))), replace=False)]
    expected = {int(nodes[q]): q for q in range(count)
                if any(not abs(d[q] - level) > EPS for level in levels)}
    assert _positions_near_levels(nodes, d, levels, EPS) == expected
    assert _positions_near_levels(nodes, d, levels[:0], EPS) == {}



@pytest.mark.parametrize('seed', range(40))
def test_short_trace_punctures_equal_the_numpy_path(seed, monkeypatch):
    # _punctures reads a short trace as Python lists (analysis.SHORT_TRACE):
    # the same punctures, bit for bit, as its numpy path on searches of random
    # graphs whose openings tie often (a few levels, some within eps).
    from cage_planner.core import analysis
    rng = np.random.default_rng(seed)
    n = int(rng.integers(8, 120))
    adjacency = {i: set() for i in range(n)}
    for i in range(1, n):   # a random tree, then random chords
        j = int(rng.integers(0, i))
        adjacency[i].add(j)
        adjacency[j].add(i)
    for _ in range(n):
        i, j = (int(k) for k in rng.integers(0, n, 2))
        if i != j:
            adjacency[i].add(j)
            adjacency[j].add(i)
    levels = np.array([1.0, 2.0, 2.0 + EPS / 2, 3.0, 3.0 - EPS, 4.0, 5.5])
    d = np.where(rng.random(n) < 0.5, rng.choice(levels, n), rng.uniform(0.5, 6.0, n))
    d[n - 1] = 0.0   # one escape
    graph = GraphStub(adjacency, d=d, eps=EPS)
    start = int(np.argmin(d[:-1]))
    trace = best_first_search(graph, start, float(d[start]), engine='python')
    short = analysis._punctures(trace, EPS)
    monkeypatch.setattr(analysis, 'SHORT_TRACE', 0)
    reference = analysis._punctures(trace, EPS)
    assert [(p.position, p.node, repr(p.sigma)) for p in short] == \
        [(p.position, p.node, repr(p.sigma)) for p in reference]
    assert len(trace.d) >= 2
