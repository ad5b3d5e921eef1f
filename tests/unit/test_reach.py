"""Ready means reachable: a joiner is ready once every replica it knows answered its HELLO,
and what it writes while joining leaves when it is ready (a scripted transport plays the
peers, so every step is observable)."""

from __future__ import annotations

import threading
from collections.abc import Callable

from dsr import Graph, wire
from dsr._ops import KIND_N
from dsr.transport import Handler


class Scripted:
    """A transport with snapshot queries whose peers the test plays."""

    def __init__(self, peers: set[int], snapshot: bytes, answering: set[int]) -> None:
        self.live = peers
        self.snapshot = snapshot
        self.answering = answering  # the peers that answer a HELLO
        self.release = threading.Event()  # the snapshot query returns when set
        self.published: list[wire.Message] = []
        self.handler: Handler | None = None
        self.registry = Graph(0).registry

    def open(self, agent_id: int, handler: Handler) -> None:
        self.agent = agent_id
        self.handler = handler

    def publish(self, payload: bytes) -> None:
        msg = wire.decode(payload, self.registry)
        self.published.append(msg)
        if msg.kind == wire.MsgKind.HELLO and self.handler is not None:
            for peer in sorted(self.answering):
                self.handler(wire.encode(wire.MsgKind.HELLO_ACK, peer, self.registry, msg.nonce))

    def send(self, peer: int, payload: bytes) -> None:
        pass

    def peers(self) -> frozenset[int]:
        return frozenset(self.live)

    def close(self) -> None:
        pass

    def wait_for_peers(self, timeout: float) -> frozenset[int]:
        return frozenset(self.live)

    def fetch_snapshot(self, peer: int, timeout: float) -> bytes | None:
        self.release.wait(10)
        return self.snapshot

    def discover_peers(self, timeout: float) -> frozenset[int]:
        return frozenset(self.live)

    def serve_snapshots(self, provider: Callable[[], bytes | None]) -> None:
        pass  # (nobody joins from this replica)

    def kinds(self) -> list[wire.MsgKind]:
        return [m.kind for m in self.published]


def _world() -> bytes:
    a = Graph(1)
    a.insert_node("object", "cup")
    a.insert_node("agent", "agent_1", {"agent_id": 1})
    a.insert_node("agent", "agent_2", {"agent_id": 2})  # listed, without a presence token yet
    return a.snapshot()


def _joining(g: Graph, timeout: float) -> tuple[threading.Thread, Callable[[], int | None]]:
    out: list[int] = []
    th = threading.Thread(target=lambda: out.append(g.join(timeout=timeout)), daemon=True)
    th.start()
    return th, lambda: out[0] if out else None


def test_writes_made_while_joining_leave_once_every_known_replica_answered() -> None:
    t = Scripted({1}, _world(), answering={1, 2})
    b = Graph(3, transport=t)
    th, result = _joining(b, timeout=5)
    b.insert_node("object", "early")  # made while the join waits for its snapshot
    assert wire.MsgKind.DELTA not in t.kinds() and wire.MsgKind.DELTAS not in t.kinds()
    assert not b.ready
    t.release.set()
    th.join(timeout=10)
    assert result() == 1 and b.ready and b.unreached == frozenset()
    kinds = t.kinds()
    assert kinds[-1] == wire.MsgKind.DELTA  # the held write, after the HELLOs
    assert wire.MsgKind.HELLO in kinds[:-1]
    assert any(op[0] == KIND_N and op[2] == "early" for op in t.published[-1].ops)
    b.set_attr("early", "pos_x", 1.0)  # once ready, writes go at once
    assert t.kinds()[-1] == wire.MsgKind.DELTA


def test_a_listed_agent_that_never_answers_is_reported_after_the_timeout() -> None:
    t = Scripted({1}, _world(), answering={1})  # agent 2 is listed but silent
    t.release.set()
    b = Graph(3, transport=t)
    th, result = _joining(b, timeout=0.3)
    th.join(timeout=10)
    assert result() == 1 and b.ready
    assert b.unreached == frozenset({2})
    assert t.kinds().count(wire.MsgKind.HELLO) >= 2  # said again until the deadline
