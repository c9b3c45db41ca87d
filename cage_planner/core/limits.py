"""
Time limits and cooperative cancels of the core's long steps (issue 9).

Work that is not the search (the object pipeline, validation, the
all-tunnels screen) takes a ``check``: a callable called as ``check(step)``
between pieces of work a few milliseconds long. The aim is at most
:data:`CHECK_EVERY` seconds between two calls; a single library call (one
boolean union, one array pass over the whole mesh) is not interrupted, so
on meshes of some 100k faces a gap can reach a few tenths of a second (each
step's docstring says where it checks). What it raises ends the call and
propagates: :class:`SearchLimitError` at a time limit (what ``plan_cage``
raises on its own), anything else (e.g. the worker pool's cancel) as the
caller defined it. :class:`Limit` makes one from a ``time_limit`` and an
optional check of the caller's (its cancel).
"""

from __future__ import annotations

import time
from typing import Callable

from .exceptions import SearchLimitError

#: Seconds of work between two calls of a check, at most (the target).
CHECK_EVERY = 0.05


class Limit:
    """
    A check (``limit(step)``) from a time limit and an optional check of the caller's.

    Parameters
    ----------
    time_limit : float, optional
        Seconds from now; past them a call raises :class:`SearchLimitError`
        naming the step (``'union: exceeded the time limit of 2 s'``).
    check : callable, optional
        Called as ``check(step)`` by every call, first; what it raises
        propagates (how a caller cancels cooperatively).

    """

    __slots__ = ('time_limit', 'deadline', 'check')

    def __init__(self, time_limit: float | None = None,
                 check: Callable[[str], None] | None = None):
        self.time_limit = None if time_limit is None else float(time_limit)
        self.deadline = (None if self.time_limit is None
                         else time.perf_counter() + max(0.0, self.time_limit))
        self.check = check

    def __call__(self, step: str = '') -> None:
        """Raise when the time is up or the caller's check says so."""
        if self.check is not None:
            self.check(step)
        if self.deadline is not None and time.perf_counter() > self.deadline:
            where = f'{step}: ' if step else ''
            raise SearchLimitError(f'{where}exceeded the time limit of {self.time_limit:g} s')

    def remaining(self) -> float | None:
        """Seconds left (never negative), None without a time limit."""
        if self.deadline is None:
            return None
        return max(0.0, self.deadline - time.perf_counter())


def never(step: str = '') -> None:
    """Do nothing: the check of a call without a limit."""
