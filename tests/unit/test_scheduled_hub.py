"""The hub runs an owner loop per scheduled replica, on its own clock: presence and periodic
anti-entropy run deterministically, without threads or sleeps."""

from __future__ import annotations

from dsr import Faults, Graph, Hub
from dsr.presence import Presence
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
    hub.pump()  # the others' watchers see it go (at t = 0)
    assert graphs[0].has_node("agent_3")  # within the grace
    clock.advance(0.6)
    for _ in range(5):
        hub.pump()
    for g in graphs[:2]:
        assert {n.name for n in g.nodes("agent")} == {"agent_1", "agent_2"}
