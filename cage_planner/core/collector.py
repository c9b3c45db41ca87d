"""
Python's cyclic garbage collector held off while a computation builds objects it keeps.

CPython's collector runs whenever allocations outnumber deallocations by
its threshold (700), and every 100th time traverses every tracked object
of the process. An enumeration of immobilizing grasps
(:func:`immobilizing.find_immobilizing_grasps`) builds some 10^5 small
objects that all stay alive until it returns (node records, grasps,
results, memo entries) and, in a fresh process, imports numba on the way
(10^5 more): on a 5k-face scan the collector ran some 300 times, 2 of them
over the whole heap, for 0.14 s of CPU with the kernels loaded and 0.3 s
without (``gc.callbacks``), and freed nothing the enumeration made: its
one reference cycle, its caging graph with the memos bound to it (6k
objects there), is garbage only once it returns. :func:`paused` turns the
collector off for such a span, :func:`paused_during` for a function's calls.

Bound: nothing is lost; garbage in reference cycles made during the span
waits for the first collection after it (the graph's cycle did so
before too). Reference counting frees everything else as usual.
"""

from __future__ import annotations

from contextlib import contextmanager
import functools
import gc


@contextmanager
def paused():
    """
    Disable the cyclic garbage collector for the ``with`` block, then restore it.

    Re-enabled on the way out (an exception too) only if it was enabled on
    the way in, so a caller's own ``gc.disable()`` stands, and nested or
    concurrent spans leave it as the outermost found it (a thread's span
    may end another's early: that only costs time).
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def paused_during(function):
    """Decorate ``function`` to run with the collector :func:`paused`."""
    @functools.wraps(function)
    def without_collector(*args, **kwargs):
        with paused():
            return function(*args, **kwargs)
    return without_collector
