"""Broadcasts lost on the way are found by their numbers and repaired at once: real Zenoh
sessions on loopback, one sample dropped between the writer's put and the network."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from dsr import Graph
from dsr.zenoh import ZenohTransport
from dsr.zenoh.framing import numbered
from dsr.zenoh.testing import ZenohNetwork


class _DropNext:
    """A publisher that drops the next sample put (a loss Zenoh would not report)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.drop = False
        self.dropped = 0

    def put(self, payload: bytes) -> None:
        if self.drop:
            self.drop = False
            self.dropped += 1
            return
        self.inner.put(payload)


@pytest.fixture
def net() -> Iterator[ZenohNetwork]:
    n = ZenohNetwork(anti_entropy_s=None)  # (no exchange but the one a loss starts)
    yield n
    n.close()


def _transport(g: Graph) -> ZenohTransport:
    t = g.transport
    assert isinstance(t, ZenohTransport)
    return t


def test_a_lost_broadcast_is_found_by_the_next_one_and_repaired(net: ZenohNetwork) -> None:
    a, b = net.replica(1), net.replica(2)
    net.meet(a, b)  # (no anti-entropy: the first write must find b subscribed)
    a.insert_node("object", "o")
    net.until(lambda: b.has_node("o"), "o at b")
    ta = _transport(a)
    net.until(lambda: not ta.sending, "a's sender idle")
    pub = _DropNext(ta._pub_all)
    ta._pub_all = pub
    pub.drop = True
    a.set_attr("o", "lost", 1)
    net.until(lambda: pub.dropped == 1 and not ta.sending, "the sample dropped")
    assert b.get_attr("o", "lost", None) is None
    a.set_attr("o", "after", 2)  # the next sample: its number shows the one before is missing
    net.until(lambda: b.get_attr("o", "after", None) == 2, "the next write at b")
    net.until(lambda: b.get_attr("o", "lost", None) == 1, "the lost write repaired at b", 5)
    assert b.stats()["lost_in"] == 1 and _transport(b).lost_in == 1
    assert a.state_digest() == b.state_digest()


def test_a_numbered_sample_without_a_frame_is_refused(net: ZenohNetwork) -> None:
    b = net.replica(2)
    b.insert_node("object", "o")
    tb = _transport(b)
    seen = tb.malformed
    net.raw_publish(9, numbered(5, 1, b""))  # a header and no frame
    net.until(lambda: tb.malformed > seen, "the empty numbered sample refused")
    assert b.stats()["lost_in"] == 0
