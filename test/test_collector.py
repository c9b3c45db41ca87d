"""The cyclic garbage collector is held off during an enumeration, then restored."""

import gc

import numpy as np
import pytest

from cage_planner.core import collector, find_immobilizing_grasps, immobilizing, Polyhedron


@pytest.fixture
def collecting():
    """The collector enabled for the test, as it was found afterwards."""
    was = gc.isenabled()
    gc.enable()
    yield
    if was:
        gc.enable()
    else:
        gc.disable()


def test_paused_and_restored(collecting):
    with collector.paused():
        assert not gc.isenabled()
        with collector.paused():   # nested: the inner one leaves it off
            assert not gc.isenabled()
        assert not gc.isenabled()
    assert gc.isenabled()


def test_restored_after_an_error(collecting):
    with pytest.raises(KeyError):
        with collector.paused():
            raise KeyError('x')
    assert gc.isenabled()


def test_a_callers_own_disable_stands(collecting):
    gc.disable()
    with collector.paused():
        assert not gc.isenabled()
    assert not gc.isenabled()


def test_paused_during_keeps_the_function(collecting):
    @collector.paused_during
    def seen(a, b=2):
        """Doc."""
        return a + b, gc.isenabled()

    assert seen(1, b=3) == (4, False)
    assert seen.__doc__ == 'Doc.' and seen.__name__ == 'seen'
    assert gc.isenabled()


def test_the_enumeration_runs_without_the_collector(collecting, monkeypatch):
    states = []
    screen = immobilizing.screen_minima

    def watched(*args, **kwargs):
        states.append(gc.isenabled())
        return screen(*args, **kwargs)
    monkeypatch.setattr(immobilizing, 'screen_minima', watched)
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    find_immobilizing_grasps(Polyhedron.from_arrays(vertices, faces))
    assert states == [False]
    assert gc.isenabled()
