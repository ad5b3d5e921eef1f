"""Broadcasts that queue up behind a busy dispatcher are merged as one batch, in order, each
still checked; a directed message waits for them, a replay goes ahead of them: real Zenoh
sessions on loopback."""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Iterator, Sequence

import msgpack
import pytest

from dsr import ChangeEvent, Graph, wire
from dsr.zenoh import ZenohTransport
from dsr.zenoh.framing import message_kind
from dsr.zenoh.testing import ZenohNetwork


@pytest.fixture
def net() -> Iterator[ZenohNetwork]:
    n = ZenohNetwork(anti_entropy_s=None)  # (what arrives, arrives as broadcasts)
    yield n
    n.close()


def _held_at_first_write(net: ZenohNetwork, a: Graph, b: Graph, seen: list[str]) -> threading.Event:
    """b's dispatcher held by the event of a's write ``n = 0`` until the event returned is
    set; every attribute b sees changing then goes into ``seen`` as ``name=value``."""
    a.insert_node("object", "o")
    net.until(lambda: b.has_node("o"), "o at b")
    hold, held = threading.Event(), threading.Event()

    def on_change(ev: ChangeEvent) -> None:
        for name, attr in zip(ev.attrs, ev.values, strict=True):
            seen.append(f"{name}={attr.value:g}")
            if name == "n" and attr.value == 0:
                held.set()
                assert hold.wait(10)

    b.subscribe(on_change)
    a.set_attr("o", "n", 0)
    assert held.wait(10), "b's dispatcher never got the first write"
    return hold


def _batches(t: ZenohTransport) -> list[list[bytes]]:
    """The batches ``t``'s replica merges from now on, each as its messages."""
    out: list[list[bytes]] = []
    merge = t._batch_handler  # (the replica's receive_many)
    assert merge is not None

    def counted(parts: Sequence[bytes]) -> None:
        out.append(list(parts))
        merge(parts)

    t._batch_handler = counted
    return out


def _own_write(g: Graph, node: int, attr: str, value: float) -> list[object]:
    """``g``'s own write of a float attribute, stamped now, as an op on the wire."""
    reg = g.registry
    code, tag = reg.attribute_codes[attr], int(reg.attribute_types[attr])
    return [3, node, time.time_ns(), g.agent_id, [code, tag, struct.pack("<f", value), None]]


def _send(net: ZenohNetwork, g: Graph, to: int, kind: wire.MsgKind, body: object) -> None:
    """A message of ``g``'s to agent ``to`` alone, once out of ``g``'s sender."""
    t = g.transport
    assert isinstance(t, ZenohTransport)
    t.send(to, msgpack.packb([wire.VERSION, int(kind), g.agent_id, g.registry.codebook_id, body]))
    net.until(lambda: not t.sending, f"agent {g.agent_id}'s sender idle")


def _directed_waiting(t: ZenohTransport) -> int:
    return sum(k == "msg" for k, _ in list(t._owner._inbox.queue))


def test_broadcasts_waiting_behind_a_busy_dispatcher_arrive_as_one_batch_in_order(
    net: ZenohNetwork,
) -> None:
    a, b = net.replica(1), net.replica(2)
    net.meet(a, b)  # (no anti-entropy: the first write must find b subscribed)
    seen: list[str] = []
    hold = _held_at_first_write(net, a, b, seen)
    tb = b.transport
    assert isinstance(tb, ZenohTransport)
    batches = _batches(tb)
    ta = a.transport
    assert isinstance(ta, ZenohTransport)
    for i in range(1, 200):
        a.set_attr("o", "n", i)
        net.until(lambda: not ta.sending, "a's sender idle")  # (each write its own sample)
    hold.set()
    # (its event: a batch's events fire after all of it is merged, so the value is there first)
    net.until(lambda: seen[-1] == "n=199", "the last write's event at b")
    assert b.get_attr("o", "n") == 199
    ns = [int(x.removeprefix("n=")) for x in seen]
    assert ns == sorted(ns)  # in order, none after a later one
    assert max(map(len, batches), default=0) > 1  # (the samples that waited: one batch)
    assert b.stats()["lost_in"] == 0 and b.stats()["rejected"] == 0


def test_a_replay_goes_ahead_of_the_broadcasts_waiting_and_other_directed_messages_after_them(
    net: ZenohNetwork,
) -> None:
    """A REPLAY holds its sender's last write of each register it wrote: it is merged before the
    broadcasts that wait in the channel (a silence's writes are in without waiting for the live
    backlog), while any other directed message is merged after them, in the order sent."""
    a, b = net.replica(1), net.replica(2)
    net.meet(a, b)
    seen: list[str] = []
    hold = _held_at_first_write(net, a, b, seen)
    ta, tb = a.transport, b.transport
    assert isinstance(ta, ZenohTransport) and isinstance(tb, ZenohTransport)
    for i in range(1, 21):  # waiting in b's channel
        a.set_attr("o", "n", i)
        net.until(lambda: not ta.sending, "a's sender idle")
    oid = a.id_of("o")
    assert oid is not None
    _send(net, a, 2, wire.MsgKind.REPLAY, [[_own_write(a, oid, "pos_x", 1.0)], True])
    _send(net, a, 2, wire.MsgKind.DELTA, [_own_write(a, oid, "pos_y", 2.0)])
    net.until(lambda: _directed_waiting(tb) == 2, "both directed messages in b's inbox")
    hold.set()
    net.until(lambda: "pos_y=2" in seen, "the directed delta's event at b")
    assert seen == ["n=0", "pos_x=1", *(f"n={i}" for i in range(1, 21)), "pos_y=2"]
    assert b.get_attr("o", "pos_x") == 1.0 and b.get_attr("o", "n") == 20
    assert b.stats()["rejected"] == 0 and b.malformed == 0


def test_replays_waiting_together_are_merged_as_one_batch(net: ZenohNetwork) -> None:
    """Replays of several peers waiting in a replica's inbox go as one batch: it hears each
    sender (and would send each its own replay) before it merges any of them."""
    a, b, c = net.replica(1), net.replica(2), net.replica(3)
    net.meet(a, b, c)
    seen: list[str] = []
    hold = _held_at_first_write(net, a, b, seen)
    tb = b.transport
    assert isinstance(tb, ZenohTransport)
    batches = _batches(tb)
    oid = a.id_of("o")
    assert oid is not None
    for g, attr in ((a, "pos_x"), (c, "pos_y")):
        _send(net, g, 2, wire.MsgKind.REPLAY, [[_own_write(g, oid, attr, 1.0)], True])
    net.until(lambda: _directed_waiting(tb) == 2, "both replays in b's inbox")
    hold.set()
    net.until(lambda: "pos_y=1" in seen and "pos_x=1" in seen, "both replays' events at b")
    kinds = [[message_kind(p) for p in batch] for batch in batches]
    assert [int(wire.MsgKind.REPLAY)] * 2 in kinds
    assert b.stats()["rejected"] == 0 and b.malformed == 0
