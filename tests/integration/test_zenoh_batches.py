"""Broadcasts that queue up behind a busy dispatcher are merged as one batch, in order, each
still checked: real Zenoh sessions on loopback."""

from __future__ import annotations

import threading
from collections.abc import Iterator, Sequence

import pytest

from dsr import ChangeEvent
from dsr.zenoh import ZenohTransport
from dsr.zenoh.testing import ZenohNetwork


@pytest.fixture
def net() -> Iterator[ZenohNetwork]:
    n = ZenohNetwork(anti_entropy_s=None)  # (what arrives, arrives as broadcasts)
    yield n
    n.close()


def test_broadcasts_waiting_behind_a_busy_dispatcher_arrive_as_one_batch_in_order(
    net: ZenohNetwork,
) -> None:
    a, b = net.replica(1), net.replica(2)
    net.meet(a, b)  # (no anti-entropy: the first write must find b subscribed)
    a.insert_node("object", "o")
    net.until(lambda: b.has_node("o"), "o at b")
    tb = b.transport
    assert isinstance(tb, ZenohTransport)
    batches: list[int] = []
    merge = tb._batch_handler  # (the replica's receive_many, counted)
    assert merge is not None

    def counted(parts: Sequence[bytes]) -> None:
        batches.append(len(parts))
        merge(parts)

    tb._batch_handler = counted
    hold, held = threading.Event(), threading.Event()
    seen: list[int] = []

    def on_change(ev: ChangeEvent) -> None:
        for name, attr in zip(ev.attrs, ev.values, strict=True):
            if name == "n":
                seen.append(int(attr.value))
                if attr.value == 0:  # the first holds the dispatcher until the rest queued
                    held.set()
                    assert hold.wait(10)

    b.subscribe(on_change)
    ta = a.transport
    assert isinstance(ta, ZenohTransport)
    a.set_attr("o", "n", 0)
    assert held.wait(10), "b's dispatcher never got the first write"
    for i in range(1, 200):
        a.set_attr("o", "n", i)
        net.until(lambda: not ta.sending, "a's sender idle")  # (each write its own sample)
    hold.set()
    # (its event: a batch's events fire after all of it is merged, so the value is there first)
    net.until(lambda: bool(seen) and seen[-1] == 199, "the last write's event at b")
    assert b.get_attr("o", "n") == 199
    assert seen == sorted(seen)  # in order, none after a later one
    assert max(batches, default=0) > 1  # (the samples that waited went as one batch)
    assert b.stats()["lost_in"] == 0 and b.stats()["rejected"] == 0
