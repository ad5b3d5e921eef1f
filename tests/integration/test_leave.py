"""A replica that closes says LEAVE over Zenoh before its session goes, so that its peers stop
counting it as a member of the graph at once (grave collection is not held back for
``member_ttl`` by a `cortex` command that read the graph and left)."""

from __future__ import annotations

from dsr import Graph
from dsr.zenoh.session import open_session
from dsr.zenoh.testing import ZenohNetwork, loopback_settings, wait_until
from dsr.zenoh.transport import ZenohTransport


def _members(g: Graph) -> set[int]:
    return g.sync.graves.members(g.sync.peers())


def test_a_closed_replica_stops_counting_as_a_member_over_zenoh() -> None:
    net = ZenohNetwork()
    try:
        a, b = net.replica(1), net.replica(2)
        a.insert_node("root", "world")
        wait_until(lambda: b.has_node("world"), 10, "b has the world")
        session = open_session(loopback_settings(net.port))
        net.sessions.append(session)
        tool = Graph(90, "conformance", transport=ZenohTransport(session, "conformance"))
        wait_until(lambda: all(90 in _members(g) for g in (a, b)), 10, "the tool seen live")
        crashed = Graph(91, "conformance", transport=ZenohTransport(session, "conformance"))
        wait_until(lambda: all(91 in _members(g) for g in (a, b)), 10, "the other seen live")
        tool.close()
        wait_until(lambda: not any(90 in _members(g) for g in (a, b)), 10, "the tool gone")
        assert crashed.transport is not None
        crashed.transport.close()  # (no LEAVE: as a SIGKILL leaves it) a member still
        wait_until(lambda: 91 not in a.sync.peers(), 10, "91 no longer live")
        assert all(91 in _members(g) for g in (a, b))
    finally:
        net.close()
