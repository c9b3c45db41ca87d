"""
What the search, the analysis and the squeeze ask of a caging graph.

:class:`~caging_graph.CagingGraph` is the one implementation in the core;
the bench's eager baseline (``bench/bench_search.py``) and the test graphs
implement :class:`SearchGraph` too, so they are checked against the same
declaration (``isinstance`` works: the protocols are runtime-checkable).

Nodes are named by int keys (pair keys in ``CagingGraph``, any ints in a
stub), openings are floats in the mesh's length unit (metres for ROS users).
A *polychoron* is any group of nodes the graph evaluates together and names
by an int id: the search pushes the nodes of each polychoron once, when the
first node on it is popped, so the polychora holding a node must cover its
neighbourhood (Definition 9: the nodes on the boundary of a common P_ij are
adjacent); an eager graph may give each node one "polychoron", its whole
neighbourhood.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable, Sequence

import numpy as np


@runtime_checkable
class SearchGraph(Protocol):
    """
    The graph interface of ``best_first_search``, ``analyse_closed_list`` and ``plateau_exit``.

    Attributes
    ----------
    poly : Polyhedron
        The object; the search and the analysis read ``poly.plateau_eps``
        only (metres: openings closer than it are equal).
    pairs_evaluated : int
        Work counter: candidate feature pairs put through a closed form so
        far (with repeats); the search reports its increase.

    """

    poly: object
    pairs_evaluated: int

    def is_escape(self, d: float) -> bool:
        """
        Return True when opening ``d`` counts as the fingers coinciding (Definition 7).

        Parameters
        ----------
        d : float
            An opening (metres).

        """

    def neighbours(self, key: int) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the nodes adjacent to ``key``, tunnel edges included.

        Parameters
        ----------
        key : int
            A node.

        Returns
        -------
        keys : (m,) int64
            The neighbours, ``key`` itself excluded.
        d : (m,) float
            Their openings (metres).

        """

    def extra_neighbours(self, key: int) -> list[tuple[int, float]]:
        """
        Return the neighbours through edges outside Definition 9 (tunnel curves).

        Parameters
        ----------
        key : int
            A node.

        Returns
        -------
        list of (int, float)
            Key and opening (metres) of each; possibly empty.

        """

    def polychora(self, key: int) -> list[int]:
        """
        Return the ids of the polychora holding node ``key``.

        Parameters
        ----------
        key : int
            A node.

        Returns
        -------
        list of int
            Polychoron ids, in a fixed order (the search pushes in it).

        """

    def polychoron_node_lists(self, ids: Sequence[int]) -> list[tuple[list[int], list[float]]]:
        """
        Return the nodes on each polychoron, as Python lists for the push loop.

        Parameters
        ----------
        ids : sequence of int
            Polychoron ids (from :meth:`polychora`).

        Returns
        -------
        list of (list of int, list of float)
            For each id: node keys (sorted ascending) and their openings
            (metres).

        """


@runtime_checkable
class SqueezeGraph(SearchGraph, Protocol):
    """
    :class:`SearchGraph` plus the mesh-side queries of ``squeeze`` and the tunnels.

    ``poly`` is then a full :class:`~polyhedron.Polyhedron` (face closures,
    stars).
    """

    def features(self, key: int) -> tuple[int, int]:
        """
        Return the global feature ids ``(x, y)``, ``x <= y``, of a node key.

        Parameters
        ----------
        key : int
            A node.

        """

    def record(self, key: int):
        """
        Return the node in full (a ``caging_graph.NodeRecord``: features, kind, d, p1, p2).

        Parameters
        ----------
        key : int
            A node; a key that is not a node raises ValueError.

        """

    def nodes_among(self, first_ids, second_ids) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the nodes built from the feature products ``first_ids x second_ids``.

        Parameters
        ----------
        first_ids, second_ids : (k,) int
            Global feature ids (e.g. two face closures: one polychoron).

        Returns
        -------
        keys : (m,) int64
            Sorted node keys.
        d : (m,) float
            Their openings (metres).

        """
