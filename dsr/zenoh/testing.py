"""Zenoh on loopback for tests: settings that meet at a private port, and the conformance
:class:`~dsr.testing.conformance.Network` of :class:`~dsr.zenoh.transport.ZenohTransport`."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from dsr.graph import Graph
from dsr.testing.conformance import Network
from dsr.zenoh.keys import GraphKeys
from dsr.zenoh.ports import free_port
from dsr.zenoh.session import ZenohSettings, open_session
from dsr.zenoh.transport import ZenohTransport

__all__ = ["ZenohNetwork", "free_port", "loopback_settings", "wait_until"]


def loopback_settings(port: int) -> ZenohSettings:
    """Zero-config settings meeting at our own rendezvous port on loopback (multicast off),
    so that tests never meet other processes."""
    return ZenohSettings(rendezvous=f"tcp/127.0.0.1:{port}")


def wait_until(pred: Callable[[], bool], timeout: float = 10.0, what: str = "condition") -> None:
    """Poll ``pred`` until true; AssertionError after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.005)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class ZenohNetwork(Network):
    """Replicas on sessions of their own meeting on a private loopback port, each with
    anti-entropy every ``anti_entropy_s`` (None: none runs)."""

    def __init__(self, anti_entropy_s: float | None = 0.2) -> None:
        super().__init__()
        self.port = free_port()
        self.anti_entropy_s = anti_entropy_s
        self.sessions: list[Any] = []
        self._raw: Any = None  # a session of a foreign process, for raw publications

    def replica(self, agent_id: int, graph: str = "conformance") -> Graph:
        s = open_session(loopback_settings(self.port))
        self.sessions.append(s)
        g = Graph(agent_id, graph, transport=ZenohTransport(s, graph))
        if self.anti_entropy_s is not None:
            g.start_anti_entropy(self.anti_entropy_s)
        self.graphs.append(g)
        return g

    def meet(self, *graphs: Graph, timeout: float = 10.0) -> None:
        """Wait until each of ``graphs`` lists every other as a live peer. A replica declares
        its subscriptions before its liveliness token, so a peer that sees the token also
        gets what is published from then on (a first write made earlier may reach no one,
        and without anti-entropy nothing repairs it)."""
        ids = {g.agent_id for g in graphs}
        wait_until(
            lambda: all(ids - {g.agent_id} <= g.transport.peers() for g in graphs if g.transport),
            timeout,
            "the replicas to see each other",
        )

    def raw_publish(self, publisher: int, payload: bytes, graph: str = "conformance") -> None:
        if self._raw is None:  # from a session of its own, like a foreign process
            self._raw = open_session(loopback_settings(self.port))
            self.sessions.append(self._raw)
        s = self._raw
        wait_until(lambda: len(list(s.info.peers_zid())) >= len(self.graphs), 10, "mesh")
        s.put(GraphKeys(graph).all(publisher), payload)

    def until(
        self, pred: Callable[[], bool], what: str = "condition", timeout: float = 10.0
    ) -> None:
        wait_until(pred, timeout, what)

    def rejected(self, g: Graph) -> int:
        t = g.caps.transport if g.caps is not None else None
        return t.malformed if isinstance(t, ZenohTransport) else 0

    def close(self) -> None:
        super().close()
        for s in self.sessions:
            s.close()
