"""The hub runs an owner loop per scheduled replica, on its own clock: presence and periodic
anti-entropy run deterministically, without threads or sleeps."""

from __future__ import annotations

import random

from dsr import Faults, Graph, Hub, wire
from dsr.presence import Presence
from dsr.sync import RESUME_WAIT_S
from dsr.testing import FakeMonotonic, ScheduledHubTransport


def _replicas(hub: Hub, n: int) -> list[Graph]:
    return [Graph(i + 1, transport=hub.transport(scheduled=True)) for i in range(n)]


def test_a_scheduled_hub_transport_has_the_scheduler_capability() -> None:
    hub = Hub()
    g = Graph(1, transport=hub.transport(scheduled=True))
    assert g.caps is not None and g.caps.scheduler is not None
    assert isinstance(g.transport, ScheduledHubTransport)
    plain = Graph(2, transport=hub.transport())
    assert plain.caps is not None and plain.caps.scheduler is None


def test_periodic_anti_entropy_heals_what_the_network_dropped() -> None:
    clock = FakeMonotonic()
    hub = Hub(seed=3, faults=Faults(drop=1.0), clock=clock)
    a, b = _replicas(hub, 2)
    for g in (a, b):
        g.start_anti_entropy(1.0)
    a.insert_node("object", "cup", {"color": "red"})
    hub.run_until_quiet()
    assert not b.has_node("cup")  # every delta was dropped
    hub.faults = Faults()
    hub.pump(3)
    assert not b.has_node("cup")  # no tick is due yet: nothing runs by itself
    clock.advance(1.0)
    for _ in range(10):  # bounded: the digests go out at the tick, replies follow
        hub.pump()
    assert b.get_attr("cup", "color") == "red"
    assert a.state_digest() == b.state_digest()


def test_presence_removes_a_gone_agent_after_the_grace_on_the_hub_clock() -> None:
    clock = FakeMonotonic()
    hub = Hub(seed=1, clock=clock)
    graphs = _replicas(hub, 3)
    graphs[0].insert_node("root", "root")
    graphs[0].insert_node("mind", "mind")
    presences = [Presence(g, f"agent{g.agent_id}", grace=0.5, clock=clock) for g in graphs]
    for p in presences:
        p.start()
    hub.run_until_quiet()
    assert {n.name for n in graphs[0].nodes("agent")} == {"agent_1", "agent_2", "agent_3"}
    graphs[2].close()  # agent 3 crashes: its token is gone
    hub.run_until_quiet()  # the others' watchers see it go (at t = 0)
    assert graphs[0].has_node("agent_3")  # within the grace
    clock.advance(0.6)
    for _ in range(5):
        hub.pump()
    for g in graphs[:2]:
        assert {n.name for n in g.nodes("agent")} == {"agent_1", "agent_2"}


def test_the_sync_protocol_runs_on_the_injected_clock_and_random_source() -> None:
    """A reply budget refills only as the injected clock moves; the anti-entropy peer is the
    seeded random source's choice, the same in every run."""
    clock = FakeMonotonic()

    def picks(seed: int) -> list[int]:
        hub = Hub(seed=0, clock=clock)
        a = Graph(
            1, transport=hub.transport(scheduled=True), monotonic=clock, rng=random.Random(seed)
        )
        others = [Graph(i, transport=hub.transport()) for i in (2, 3, 4, 5)]
        asked: list[int] = []
        a.transport.send = lambda peer, payload: asked.append(peer)  # type: ignore[method-assign]
        a.start_anti_entropy(1.0)
        for _ in range(8):
            clock.advance(1.0)
            hub.pump()
        for g in (a, *others):
            g.close()
        return asked

    assert picks(7) == picks(7) and len(picks(7)) == 8
    assert len({tuple(picks(s)) for s in range(5)}) > 1

    hub = Hub(clock=clock)
    a = Graph(
        1, transport=hub.transport(), monotonic=clock, reply_bytes_per_s=1000.0, reply_burst_bytes=1
    )
    a.insert_node("root", "root")
    for i in range(50):
        a.insert_node("object", f"o{i}")
    empty = hub.transport()  # a live peer that keeps asking as an empty replica would
    empty.open(9, lambda payload: None)
    ask = wire.encode(wire.MsgKind.DIGEST, 9, a.registry, wire.encode_digest([0] * 256, 0))

    def asks(n: int) -> int:
        before = a.replies_refused
        for _ in range(n):
            empty.publish(ask)
            hub.run_until_quiet()
        return a.replies_refused - before

    assert asks(3) == 2  # one snapshot goes; the budget is spent
    clock.advance(1.0)  # ~1 kB back: still overdrawn by the snapshot
    assert asks(1) == 1
    clock.advance(60.0)  # the budget refills on the injected clock only
    assert asks(2) == 1


def _silenced() -> tuple[Hub, FakeMonotonic, Graph, Graph]:
    """Two live replicas whose network went silent for 5 ticks while ``a`` wrote."""
    clock = FakeMonotonic()
    hub = Hub(seed=4, clock=clock)
    graphs = [
        Graph(i + 1, transport=hub.transport(scheduled=True), monotonic=clock) for i in range(3)
    ]
    for g in graphs:
        g.start_anti_entropy(1.0)
    a, b, _ = graphs
    a.insert_node("object", "cup")
    hub.run_until_quiet()
    b.set_attr("cup", "pos_y", 1.0)  # each has heard the other
    hub.run_until_quiet()
    hub.faults = Faults(drop=1.0)  # the network goes silent; the peers stay live
    for i in range(5):
        a.set_attr("cup", "pos_x", float(i))
        clock.advance(1.0)
        hub.pump(3)
    assert b.get_attr("cup", "pos_x", None) is None
    hub.faults = Faults()
    return hub, clock, a, b


def test_a_peer_heard_again_after_a_silence_gets_a_digest_at_once() -> None:
    """A cut that liveliness does not see (a stalled link, a lease not yet out): the first
    message after the silence makes the replica with the smaller id offer its digest, without
    waiting for the random pick of a tick to fall on that peer."""
    hub, _, a, b = _silenced()
    b.set_attr("cup", "color", "red")  # the first message a hears from b again
    hub.pump(1)
    assert a.sync.resumed == 1
    for _ in range(8):  # bounded: the digest, its summary, the entries; no tick is due
        hub.pump()
    assert b.get_attr("cup", "pos_x") == 4.0 and a.get_attr("cup", "color") == "red"
    assert a.state_digest() == b.state_digest()


def test_the_larger_id_heard_again_offers_if_the_smaller_did_not_within_the_wait() -> None:
    """Only one side heard the other: the one with the larger id waits RESUME_WAIT_S for the
    other's digest (one exchange per pair), and then offers its own."""
    hub, clock, a, b = _silenced()
    a.set_attr("cup", "color", "red")  # b hears a; a hears nothing of b
    hub.pump(1)
    assert b.sync.resumed == 1 and a.sync.resumed == 0
    for _ in range(8):
        hub.pump()
    assert b.get_attr("cup", "pos_x", None) is None  # it waits for a's offer
    clock.advance(RESUME_WAIT_S)  # none came: b offers (the 1 s tick is not due)
    for _ in range(8):
        hub.pump()
    assert b.get_attr("cup", "pos_x") == 4.0
    assert a.state_digest() == b.state_digest()
