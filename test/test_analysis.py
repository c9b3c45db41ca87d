"""Closed-list analysis (Definitions 11-13) on hand-written search traces.

Each trace is what best-first search would pop on a small graph given by an
explicit adjacency; the expected punctures are read off by hand from
Definition 13 (a local maximum higher than every earlier puncture-related
local maximum).
"""

import numpy as np
import pytest

from cage_planner.core.analysis import analyse_closed_list
from cage_planner.core.search import SearchTrace
from support.graph_stub import GraphStub


def make_trace(d, parent, min_nb):
    n = len(d)
    return SearchTrace(nodes=np.arange(n), d=np.asarray(d, float),
                       parent=np.asarray(parent), min_neighbour_d=np.asarray(min_nb, float),
                       escaped=d[-1] == 0.0, nodes_evaluated=n, pairs_evaluated=n, seconds=0.0)


def chain_adjacency(n):
    return {i: {j for j in (i - 1, i + 1) if 0 <= j < n} for i in range(n)}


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
