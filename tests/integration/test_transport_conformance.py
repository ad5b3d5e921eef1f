"""One conformance suite for every Transport: the in-memory hub and Zenoh on loopback."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from typing import Any

import msgpack
import pytest

from dsr import EventKind, Graph, Hub, JoinTimeout
from dsr.wire import VERSION
from dsr.zenoh_transport import ZenohTransport
from dsr.zsession import open_session
from tests.netutil import free_port, loopback_settings, wait_until


class Backend:
    """Makes replicas on one network and waits for conditions on it."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.hubs: dict[str, Hub] = {}  # a hub is one graph's network
        self.port = free_port()
        self.sessions: list[Any] = []
        self._raw: Any = None  # a session of a foreign process, for raw publications
        self.graphs: list[Graph] = []

    def replica(self, agent_id: int, graph: str = "conformance") -> Graph:
        if self.kind == "hub":
            hub = self.hubs.setdefault(graph, Hub(seed=11))
            g = Graph(agent_id, graph, transport=hub.transport())
        else:
            s = open_session(loopback_settings(self.port))
            self.sessions.append(s)
            g = Graph(agent_id, graph, transport=ZenohTransport(s, graph))
            g.start_anti_entropy(0.2)
        self.graphs.append(g)
        return g

    def raw_publish(self, key_tail: str, payload: bytes, graph: str = "conformance") -> None:
        if self.kind == "hub":
            for g in self.graphs:
                g.receive(payload)
        else:  # from a session of its own, like a foreign process on the network
            if self._raw is None:
                self._raw = open_session(loopback_settings(self.port))
                self.sessions.append(self._raw)
            s = self._raw
            wait_until(lambda: len(list(s.info.peers_zid())) >= len(self.graphs), 10, "mesh")
            s.put(f"cortex/{graph}/all/{key_tail}", payload)

    def until(self, pred: Callable[[], bool], what: str = "condition",
              timeout: float = 10.0) -> None:
        if self.kind == "hub":
            for _ in range(50):
                if pred():
                    return
                for hub in self.hubs.values():
                    hub.run_until_quiet()
                for g in self.graphs:
                    if g.transport is not None:
                        g.anti_entropy()
            assert pred(), what
        else:
            wait_until(pred, timeout, what)

    def join(self, g: Graph) -> None:
        g.join(timeout=5.0)
        for hub in self.hubs.values():
            hub.run_until_quiet()

    def close(self) -> None:
        for g in self.graphs:
            g.close()
        for s in self.sessions:
            s.close()


@pytest.fixture(params=["hub", "zenoh"])
def net(request: pytest.FixtureRequest) -> Iterator[Backend]:
    b = Backend(request.param)
    yield b
    b.close()


def same(*gs: Graph) -> bool:
    return len({g.state_digest() for g in gs}) == 1


def test_writes_reach_every_replica_with_the_writer_id(net: Backend) -> None:
    a, b, c = (net.replica(i) for i in (1, 2, 3))
    net.until(lambda: len(a.transport.peers()) == 2, "peers")  # type: ignore[union-attr]
    a.insert_node("object", "cup", {"color": "red"})
    net.until(lambda: b.has_node("cup") and c.has_node("cup"), "the node everywhere")
    assert c.get_node("cup").attrs["color"].agent_id == 1
    b.set_attr("cup", "color", "blue")
    net.until(lambda: a.get_attr("cup", "color") == "blue", "b's write at a")
    net.until(lambda: same(a, b, c), "convergence")


def test_late_joiner_bootstraps_from_a_peer_that_did_not_create_the_graph(net: Backend) -> None:
    a = net.replica(1)
    for i in range(50):
        a.insert_node("object", f"o{i}", {"pos_x": float(i)})
    b = net.replica(2)
    net.join(b)
    net.until(lambda: same(a, b), "b synced")
    a.close()
    net.until(lambda: 1 not in b.transport.peers(), "a gone")  # type: ignore[union-attr]
    c = net.replica(3)
    net.join(c)
    net.until(lambda: same(b, c), "c synced from b")
    assert len(c) == 50


def test_joiner_with_nobody_there_raises_a_clear_error(net: Backend) -> None:
    lonely = net.replica(1, graph="empty_world")
    with pytest.raises(JoinTimeout, match="empty_world"):
        lonely.join(timeout=0.3)


def test_joiner_waits_for_a_peer_that_starts_later(net: Backend) -> None:
    if net.kind == "hub":
        pytest.skip("the hub cannot block: nothing runs while the test thread waits")
    joiner = net.replica(2)
    result: dict[str, Any] = {}
    t = threading.Thread(target=lambda: result.setdefault("peer", joiner.join(timeout=10.0)))
    t.start()
    a = net.replica(1)
    a.insert_node("object", "early")
    t.join(timeout=15)
    assert result.get("peer") == 1
    net.until(lambda: joiner.has_node("early"), "the seed's node")


def test_malformed_messages_are_rejected_and_nobody_diverges(net: Backend) -> None:
    a, b = net.replica(1), net.replica(2)
    a.insert_node("object", "o")
    net.until(lambda: same(a, b) and b.has_node("o"), "synced")
    junk = [b"\x00\xc1garbage", b"\x00" + msgpack.packb([VERSION, 0, 99, 0, [[3, 1]]]),
            b"\x00" * 100, b"\x01not a batch", b"\x07unknown frame"]
    if net.kind == "hub":
        junk = [j[1:] for j in junk[:3]]  # the hub has no framing
    def rejected(g: Graph) -> int:
        return g.malformed + getattr(g.transport, "malformed", 0)

    # A new Zenoh session may put before it has learnt the others' subscriptions, and such a
    # put reaches nobody: send the junk again until it has all been seen (bounded).
    for _ in range(20):
        before = rejected(b)
        for j in junk:
            net.raw_publish("99", j)
        try:
            net.until(lambda before=before: rejected(b) - before >= len(junk), "rejections",
                      timeout=1.0)
            break
        except AssertionError:
            continue
    assert rejected(b) >= len(junk)
    a.set_attr("o", "pos_x", 1.0)
    net.until(lambda: b.get_node("o").get("pos_x") == 1.0, "a later good write")
    net.until(lambda: same(a, b), "still converged")


def test_two_graphs_on_one_network_do_not_see_each_other(net: Backend) -> None:
    a = net.replica(1, graph="kitchen")
    b = net.replica(2, graph="garage")
    a.insert_node("object", "kettle")
    b.insert_node("object", "drill")
    c = net.replica(3, graph="kitchen")
    net.join(c)
    net.until(lambda: c.has_node("kettle"), "kitchen synced")
    assert not c.has_node("drill") and not b.has_node("kettle")


def test_close_during_a_write_flood_does_not_deadlock(net: Backend) -> None:
    a, b = net.replica(1), net.replica(2)
    a.insert_node("object", "o")
    stop = threading.Event()

    def flood() -> None:
        i = 0
        while not stop.is_set() and i < 200_000:
            a.set_attr("o", "pos_x", float(i))
            i += 1

    t = threading.Thread(target=flood)
    t.start()
    net.until(lambda: b.has_node("o"), "o at b")
    b.close()
    stop.set()
    t.join(timeout=10)
    assert not t.is_alive()
    a.close()


def test_a_write_burst_gives_one_event_per_update_in_order(net: Backend) -> None:
    """However the transport coalesces a burst, a reader sees every update, in write order:
    in the values the events carry, and in the graph itself when it reads per update."""
    a, b = net.replica(1), net.replica(2)
    a.insert_node("object", "o")
    net.until(lambda: b.has_node("o"), "o at b")
    carried: list[int] = []
    read: list[int] = []
    kinds = {EventKind.UPDATE_NODE_ATTR}
    b.subscribe(lambda ev: carried.append(ev.value_of("pos_z")), kinds)
    b.subscribe(lambda ev: read.append(b.get_attr("o", "pos_z")), kinds, per_update=True)
    n = 3000
    for i in range(n):
        a.set_attr("o", "pos_z", i)
    net.until(lambda: len(carried) >= n and len(read) >= n, f"{n} events at b", timeout=30)
    assert carried == list(range(n))
    assert read == list(range(n))
    net.until(lambda: same(a, b), "converged")


def test_anti_entropy_during_a_burst_skips_no_value(net: Backend) -> None:
    """A reader that lags behind a burst keeps asking for anti-entropy: the replies carry the
    writer's newest values, yet the reader's events still show every value, in order (a reply
    is handled after the deltas that reached the replica before it)."""
    a, b = net.replica(1), net.replica(2)
    a.insert_node("object", "o")
    net.until(lambda: b.has_node("o"), "o at b")
    carried: list[int] = []

    def slow(ev: Any) -> None:  # a reader that lags: the deltas wait in its channel
        v = ev.value_of("pos_z")
        if v is not None:
            carried.append(int(v))
            for _ in range(200):
                pass

    b.subscribe(slow, {EventKind.UPDATE_NODE_ATTR}, per_update=True)
    stop = threading.Event()

    def ask() -> None:  # bounded: at most 2,000 digests, every 2 ms
        for _ in range(2000):
            if stop.wait(0.002):
                return
            b.anti_entropy(1)

    asker = threading.Thread(target=ask, daemon=True)
    asker.start()
    n = 20_000
    try:
        for i in range(n):
            a.set_attr("o", "pos_z", i)
        net.until(lambda: bool(carried) and carried[-1] == n - 1, "the last value at b",
                  timeout=60)
    finally:
        stop.set()
        asker.join(timeout=10)
    assert carried == list(range(n))
