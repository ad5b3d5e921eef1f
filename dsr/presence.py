"""Presence: live agents appear in the graph as ``agent`` nodes under ``mind``, as in CORTEX.

Each agent declares a liveliness token (the transport does) and keeps its own agent node
(``agent_<id>``: name, id, host, pid, start time). Every replica removes the agent node of an
agent whose token has been gone for ``grace`` seconds - a crash included - and an agent whose
node was removed while it lives puts it back. Nodes the agent created stay.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import time
from typing import Any

from dsr.errors import DSRError
from dsr.graph import Graph

__all__ = ["Presence", "agent_node_name"]

log = logging.getLogger("dsr.presence")


def agent_node_name(agent_id: int) -> str:
    return f"agent_{agent_id}"


class Presence:
    """Keeps the agent nodes of ``graph`` in step with the live tokens of its transport."""

    def __init__(
        self, graph: Graph, agent_name: str, *, grace: float = 0.25, clock: Any = time.monotonic
    ) -> None:
        self.graph = graph
        self.agent_name = agent_name
        self.grace = grace
        self.start_time = time.time_ns()
        self._clock = clock
        self._absent_since: dict[int, float] = {}
        self.removed: list[int] = []
        self._left = False

    def start(self) -> None:
        """Publish this agent's node and watch the others (on the transport's thread)."""
        caps = self.graph.caps
        scheduler = caps.scheduler if caps is not None else None
        if scheduler is None:  # (a transport without an owner thread: reconcile by hand)
            self.reconcile()
            return
        scheduler.watch_peers(self.reconcile)
        scheduler.add_tick(max(self.grace / 2, 0.02), self.reconcile)
        scheduler.call_soon(self.reconcile)

    def _ensure_own_node(self) -> None:
        g = self.graph
        name = agent_node_name(g.agent_id)
        attrs = {
            "agent_id": g.agent_id,
            "agent_name": self.agent_name,
            "agent_host": socket.gethostname(),
            "agent_pid": os.getpid(),
            "agent_start_time": self.start_time,
        }
        node = g.find_node(name)
        if node is None:
            g.insert_node("agent", name, attrs)
        elif node.get("agent_start_time") != self.start_time:
            g.update_node(name, attrs)  # a restart of the same agent id adopts its node
        mind = g.find_node("mind")
        if mind is not None and g.rt.parent_of(name) != mind.id:
            try:
                g.rt.insert_or_assign(mind.id, name, [0, 0, 0], [0, 0, 0])
            except DSRError as exc:
                log.warning("cannot hang %s under mind: %s", name, exc)

    def reconcile(self) -> None:
        """Remove the nodes of agents gone for ``grace`` s; restore this agent's own node."""
        g = self.graph
        t = g.transport
        if t is None:
            return
        live = set(t.peers()) | {g.agent_id}
        now = self._clock()
        for node in g.nodes("agent"):
            aid = node.get("agent_id")
            if not isinstance(aid, int) or aid in live:
                self._absent_since.pop(aid, None)
                continue
            since = self._absent_since.setdefault(aid, now)
            if now - since >= self.grace:
                try:
                    g.delete_node(node.id)
                    self.removed.append(aid)
                    log.info("agent %s (%s) is gone", aid, node.get("agent_name"))
                except DSRError:
                    pass  # another replica removed it first
                self._absent_since.pop(aid, None)
        if not self._left:
            self._ensure_own_node()

    def leave(self) -> None:
        """A graceful stop: remove this agent's node (and stop restoring it)."""
        self._left = True
        with contextlib.suppress(DSRError):
            self.graph.delete_node(agent_node_name(self.graph.agent_id))
