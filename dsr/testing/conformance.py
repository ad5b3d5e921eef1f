"""The conformance suite every :class:`~dsr.transport.Transport` passes.

A transport's author implements a :class:`Network` (replicas on one network of that transport,
a raw publication as a foreign process would make, a bounded wait) and runs every case of
:data:`CASES` against a fresh one, e.g. with pytest::

    @pytest.mark.parametrize("case", CASES, ids=lambda c: c.__name__)
    def test_conformance(case, my_network):
        if getattr(case, "needs_blocking", False) and not my_network.can_block:
            pytest.skip("...")
        case(my_network)

:class:`HubNetwork` is the in-memory hub's; :class:`dsr.zenoh.testing.ZenohNetwork` Zenoh's on
loopback. A case raises AssertionError (or the replica's own error) when the transport fails it.
"""

from __future__ import annotations

import itertools
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any, TypeVar

import msgpack

from dsr.errors import JoinTimeout
from dsr.graph import Graph
from dsr.model import EventKind
from dsr.testing.hub import Hub
from dsr.wire import VERSION

__all__ = ["CASES", "Case", "HubNetwork", "Network", "same"]

Case = Callable[["Network"], None]
F = TypeVar("F", bound=Callable[..., Any])


def _blocking(case: F) -> F:
    """A case whose test thread blocks while the network must keep delivering."""
    case.needs_blocking = True  # type: ignore[attr-defined]
    return case


class Network(ABC):
    """Replicas of graphs on one network of a transport, and waits bounded in time."""

    framed = True
    """Whether payloads published raw go through the transport's framing (and its checks)."""
    can_block = True
    """Whether the network delivers while the test thread blocks (not a hub: it is pumped)."""

    def __init__(self) -> None:
        self.graphs: list[Graph] = []

    @abstractmethod
    def replica(self, agent_id: int, graph: str = "conformance") -> Graph:
        """A new replica of ``graph`` on this network (tracked for :meth:`close`)."""

    @abstractmethod
    def raw_publish(self, publisher: int, payload: bytes, graph: str = "conformance") -> None:
        """Publish ``payload`` as a foreign process of agent ``publisher`` would."""

    @abstractmethod
    def until(
        self, pred: Callable[[], bool], what: str = "condition", timeout: float = 10.0
    ) -> None:
        """Wait until ``pred()``; AssertionError naming ``what`` if it stays false."""

    def join(self, g: Graph) -> None:
        g.join(timeout=5.0)

    def peers(self, g: Graph) -> frozenset[int]:
        return g.caps.transport.peers() if g.caps is not None else frozenset()

    def rejected(self, g: Graph) -> int:
        """Frames the transport itself rejected at ``g`` (before the replica saw them)."""
        return 0

    def close(self) -> None:
        for g in self.graphs:
            g.close()


class HubNetwork(Network):
    """The in-memory hub's network (one hub per graph), pumped in :meth:`until`."""

    framed = False
    can_block = False

    def __init__(self, seed: int = 11) -> None:
        super().__init__()
        self.seed = seed
        self.hubs: dict[str, Hub] = {}  # a hub is one graph's network

    def replica(self, agent_id: int, graph: str = "conformance") -> Graph:
        hub = self.hubs.setdefault(graph, Hub(seed=self.seed))
        g = Graph(agent_id, graph, transport=hub.transport())
        self.graphs.append(g)
        return g

    def raw_publish(self, publisher: int, payload: bytes, graph: str = "conformance") -> None:
        for g in self.graphs:
            g.receive(payload)

    def until(
        self, pred: Callable[[], bool], what: str = "condition", timeout: float = 10.0
    ) -> None:
        for _ in range(50):
            if pred():
                return
            for hub in self.hubs.values():
                hub.run_until_quiet()
            for g in self.graphs:
                if g.transport is not None:
                    g.anti_entropy()
        if not pred():
            raise AssertionError(f"never reached: {what}")

    def join(self, g: Graph) -> None:
        g.join(timeout=5.0)
        for hub in self.hubs.values():
            hub.run_until_quiet()


def same(*gs: Graph) -> bool:
    """Whether the replicas hold the same graph."""
    return len({g.state_digest() for g in gs}) == 1


def writes_reach_every_replica_with_the_writer_id(net: Network) -> None:
    a, b, c = (net.replica(i) for i in (1, 2, 3))
    net.until(lambda: len(net.peers(a)) == 2, "peers")
    a.insert_node("object", "cup", {"color": "red"})
    net.until(lambda: b.has_node("cup") and c.has_node("cup"), "the node everywhere")
    assert c.get_node("cup").attrs["color"].agent_id == 1
    b.set_attr("cup", "color", "blue")
    net.until(lambda: a.get_attr("cup", "color") == "blue", "b's write at a")
    net.until(lambda: same(a, b, c), "convergence")


def late_joiner_bootstraps_from_a_peer_that_did_not_create_the_graph(net: Network) -> None:
    a = net.replica(1)
    for i in range(50):
        a.insert_node("object", f"o{i}", {"pos_x": float(i)})
    b = net.replica(2)
    net.join(b)
    net.until(lambda: same(a, b), "b synced")
    a.close()
    net.until(lambda: 1 not in net.peers(b), "a gone")
    c = net.replica(3)
    net.join(c)
    net.until(lambda: same(b, c), "c synced from b")
    assert len(c) == 50


def joiner_with_nobody_there_raises_a_clear_error(net: Network) -> None:
    lonely = net.replica(1, graph="empty_world")
    error: JoinTimeout | None = None
    try:
        lonely.join(timeout=0.3)
    except JoinTimeout as exc:
        error = exc
    if error is None:
        raise AssertionError("join() with nobody there returned")
    assert "empty_world" in str(error), error


@_blocking
def joiner_waits_for_a_peer_that_starts_later(net: Network) -> None:
    joiner = net.replica(2)
    result: dict[str, Any] = {}
    t = threading.Thread(target=lambda: result.setdefault("peer", joiner.join(timeout=10.0)))
    t.start()
    a = net.replica(1)
    a.insert_node("object", "early")
    t.join(timeout=15)
    assert result.get("peer") == 1
    net.until(lambda: joiner.has_node("early"), "the seed's node")


def malformed_messages_are_rejected_and_nobody_diverges(net: Network) -> None:
    a, b = net.replica(1), net.replica(2)
    a.insert_node("object", "o")
    net.until(lambda: same(a, b) and b.has_node("o"), "synced")
    junk = [
        b"\x00\xc1garbage",
        b"\x00" + msgpack.packb([VERSION, 0, 99, 0, [[3, 1]]]),
        b"\x00" * 100,
        b"\x01not a batch",
        b"\x07unknown frame",
    ]
    if not net.framed:
        junk = [j[1:] for j in junk[:3]]  # (a transport without framing gets the messages)

    def rejected(g: Graph) -> int:
        return g.malformed + net.rejected(g)

    # A new Zenoh session may put before it has learnt the others' subscriptions, and such a
    # put reaches nobody: send the junk again until it has all been seen (bounded).
    for _ in range(20):
        before = rejected(b)
        for j in junk:
            net.raw_publish(99, j)

        def seen(before: int = before) -> bool:
            return rejected(b) - before >= len(junk)

        try:
            net.until(seen, "rejections", timeout=1.0)
            break
        except AssertionError:
            continue
    assert rejected(b) >= len(junk)
    a.set_attr("o", "pos_x", 1.0)
    net.until(lambda: b.get_node("o").get("pos_x") == 1.0, "a later good write")
    net.until(lambda: same(a, b), "still converged")


def two_graphs_on_one_network_do_not_see_each_other(net: Network) -> None:
    a = net.replica(1, graph="kitchen")
    b = net.replica(2, graph="garage")
    a.insert_node("object", "kettle")
    b.insert_node("object", "drill")
    c = net.replica(3, graph="kitchen")
    net.join(c)
    net.until(lambda: c.has_node("kettle"), "kitchen synced")
    assert not c.has_node("drill") and not b.has_node("kettle")


def close_during_a_write_flood_does_not_deadlock(net: Network) -> None:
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


def a_write_burst_gives_one_event_per_update_in_order(net: Network) -> None:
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


def anti_entropy_during_a_burst_skips_no_value(net: Network) -> None:
    """A reader that lags behind a burst keeps asking for anti-entropy: the replies carry the
    writer's newest values, yet the reader's events still show every value, in order (a reply
    is handled after the deltas that reached the replica before it). A transport may lose
    broadcasts under overload (Zenoh drops under congestion); one that reports its losses
    (:class:`dsr.transport.LossReport`) and reported some may skip the values they carried
    (anti-entropy brings only the newest), never show one out of order."""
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
        net.until(lambda: bool(carried) and carried[-1] == n - 1, "the last value at b", timeout=60)
    finally:
        stop.set()
        asker.join(timeout=10)
    lost = b.stats()["lost_in"]
    if lost and all(y > x for x, y in itertools.pairwise(carried)):
        return  # (values skipped where broadcasts were lost, and reported: none out of order)
    if carried != list(range(n)):
        skipped = sorted(set(range(n)) - set(carried))
        out_of_order = [(x, y) for x, y in itertools.pairwise(carried) if y != x + 1]
        raise AssertionError(
            f"{len(carried)} values carried, {len(skipped)} skipped (first {skipped[:10]}); "
            f"steps other than +1 (first 10): {out_of_order[:10]}; broadcasts lost: {lost}"
        )


CASES: tuple[Case, ...] = (
    writes_reach_every_replica_with_the_writer_id,
    late_joiner_bootstraps_from_a_peer_that_did_not_create_the_graph,
    joiner_with_nobody_there_raises_a_clear_error,
    joiner_waits_for_a_peer_that_starts_later,
    malformed_messages_are_rejected_and_nobody_diverges,
    two_graphs_on_one_network_do_not_see_each_other,
    close_during_a_write_flood_does_not_deadlock,
    a_write_burst_gives_one_event_per_update_in_order,
    anti_entropy_during_a_burst_skips_no_value,
)
