"""The heap freezer: what exists goes out of the collector's walks; refcounting still frees."""

from __future__ import annotations

import gc
import weakref
from collections.abc import Iterator

import pytest

from agents.heap_freeze import HeapFreezer


@pytest.fixture(autouse=True)
def _thawed() -> Iterator[None]:
    yield
    gc.unfreeze()  # (the test process's heap as it was)


class Thing:
    pass


def test_a_started_freezer_takes_the_heap_out_of_the_collectors_walks() -> None:
    before = gc.get_freeze_count()
    f = HeapFreezer(every_s=60.0).start()
    try:
        assert gc.get_freeze_count() > before
        assert f.freezes == 1
    finally:
        f.close()
    assert not f._thread.is_alive()


def test_a_frozen_object_is_still_freed_when_nothing_refers_to_it() -> None:
    thing = Thing()
    alive = weakref.ref(thing)
    f = HeapFreezer(every_s=60.0).start()
    f.close()
    del thing
    assert alive() is None  # reference counting, not the collector


def test_the_freezer_freezes_again_every_period() -> None:
    f = HeapFreezer(every_s=0.01).start()
    try:
        for _ in range(500):  # bounded: at most 5 s
            if f.freezes >= 3:
                break
            f._stop.wait(0.01)
        assert f.freezes >= 3
    finally:
        f.close()


@pytest.mark.parametrize("every", [0.0, -1.0])
def test_a_freeze_period_must_be_positive(every: float) -> None:
    with pytest.raises(ValueError, match="> 0 seconds"):
        HeapFreezer(every_s=every)
