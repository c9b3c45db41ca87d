"""
Dataclass fields whose value may be computed on first read.

A result field that is costly to build and that many callers never read
(the closed list's finger points of a long search: 1.5 s of worst_case(20000)'s
``plan_cage``, and not part of the JSON form) can be given as a
:class:`Deferred`: a function and its arguments, called when the field is first
read; the value then replaces it. Readers see a plain attribute.

Usage on a frozen dataclass::

    @dataclass(frozen=True)
    class Result(DeferredFields):
        points: np.ndarray = field(default=EvaluatedOnRead(lambda: np.zeros((0, 3))),
                                   repr=False)

    Result(points=Deferred(np.zeros, (5, 3))).points   # computed here
    Result().points                                     # a fresh (0, 3) array

:class:`DeferredFields` evaluates every deferred field before the object is
pickled or copied, so what crosses a process boundary is plain data (a
worker's result travels evaluated, its polyhedron does not).
"""

from __future__ import annotations

import threading


class Deferred:
    """
    A value to compute when it is first needed: ``Deferred(function, *args)``.

    :meth:`value` calls ``function(*args)`` once (under a lock: two threads
    reading at once compute it once) and drops the arguments, so what they
    held is freed.
    """

    __slots__ = ('_call', '_value', '_lock')

    def __init__(self, function, *args):
        self._call = (function, args)
        self._value = None
        self._lock = threading.Lock()

    def value(self):
        """Return the value, computing it on the first call."""
        with self._lock:
            if self._call is not None:
                function, args = self._call
                self._value = function(*args)
                self._call = None
            return self._value

    def then(self, function) -> 'Deferred':
        """Return a Deferred of ``function(self.value())``: a mapping that stays deferred."""
        return Deferred(_apply, function, self)


def _apply(function, deferred: Deferred):
    return function(deferred.value())


class _Fresh(Deferred):
    """A Deferred computed anew at each :meth:`value` (a default shared by instances)."""

    __slots__ = ()

    def value(self):
        function, args = self._call
        return function(*args)


class EvaluatedOnRead:
    """
    A dataclass field descriptor: a :class:`Deferred` given to it is evaluated on first read.

    Declare it as ``field(default=EvaluatedOnRead(empty), repr=False)``
    (``field`` keeps the descriptor as the class attribute, and passes it as
    the default, which stands for ``empty()``: a fresh value per instance).
    The value lives in the instance's ``__dict__`` under ``_<name>``; a
    frozen dataclass stays frozen to ``setattr`` (its ``__init__`` sets
    fields through ``object.__setattr__``, which reaches :meth:`__set__`).
    """

    def __init__(self, empty):
        self._empty = _Fresh(empty)

    def __set_name__(self, owner, name):
        self._key = '_' + name

    def __get__(self, obj, owner=None):
        if obj is None:  # on the class: the descriptor (its raw())
            return self
        value = obj.__dict__[self._key]
        if isinstance(value, Deferred):
            value = obj.__dict__[self._key] = value.value()
        return value

    def __set__(self, obj, value):
        if value is self:  # the default, as ``field(default=EvaluatedOnRead(...))`` passes it
            value = self._empty
        obj.__dict__[self._key] = value

    def raw(self, obj):
        """Return the field's stored value: the value, or the :class:`Deferred` not read yet."""
        return obj.__dict__[self._key]


class DeferredFields:
    """Mixin: evaluate the deferred fields before pickling and copying (plain data only)."""

    def __getstate__(self):
        state = dict(self.__dict__)
        for key, value in state.items():
            if isinstance(value, Deferred):
                state[key] = value.value()
        return state
