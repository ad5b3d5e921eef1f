"""What changed in the viewer's replica since a page last looked: a versioned change log.

The replica's events arrive on its owner thread, one per update; a page redraws at its frame
rate. :class:`ChangeLog` sits between them: the event callback only stamps the changed element
with the next version (a dict write under a lock, never a page update), and each page asks
:meth:`ChangeLog.since` for everything stamped after the version it last drew. So a burst of a
thousand pose writes costs a page one redraw of the elements they touched, and several pages
each draw at their own pace.

The log also counts updates per writer agent, for the agents' update rates.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from dsr import ChangeEvent, EdgeKey, EventKind, Graph

__all__ = ["ChangeLog", "Changes"]

_STRUCTURE_ATTRS = frozenset({"pos_x", "pos_y", "color", "parent"})
"""Node attributes that change how the graph view draws a node (not only its panel)."""


@dataclass
class Changes:
    """What changed after a version: elements touched, elements gone, and whether the shape of
    the graph (nodes, edges, names, layout, colours) changed."""

    version: int
    nodes: set[int] = field(default_factory=set)
    edges: set[EdgeKey] = field(default_factory=set)
    deleted_nodes: set[int] = field(default_factory=set)
    deleted_edges: set[EdgeKey] = field(default_factory=set)
    structure: bool = False
    full: bool = False
    """The log no longer holds everything since the asked version: redraw all."""

    def __bool__(self) -> bool:
        return bool(
            self.full
            or self.structure
            or self.nodes
            or self.edges
            or self.deleted_nodes
            or self.deleted_edges
        )


class ChangeLog:
    """Versions of the graph's elements, fed by the graph's change events.

    ``max_entries`` bounds the log: past it, the oldest half is forgotten and a page that
    asks from before the horizon gets ``full`` (it redraws everything).
    """

    def __init__(
        self,
        graph: Graph,
        *,
        max_entries: int = 200_000,
        rate_window_s: float = 2.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.max_entries = max_entries
        self.rate_window_s = rate_window_s
        self._clock = clock
        self._lock = threading.Lock()
        self.version = 1  # a page starts at 0: before everything, so it draws everything
        self._horizon = 1
        self._structure_version = 0
        self._nodes: dict[int, int] = {}
        self._edges: dict[EdgeKey, int] = {}
        self._gone_nodes: dict[int, int] = {}
        self._gone_edges: dict[EdgeKey, int] = {}
        self._writes: dict[int, deque[float]] = {}
        self._sub = graph.subscribe(self._on_event)

    def close(self) -> None:
        self._sub.cancel()

    def rebind(self, graph: Graph) -> None:
        """Follow ``graph`` from now on (it took the old one's place): every page redraws in
        full at its next look (the log forgets everything before)."""
        self._sub.cancel()
        with self._lock:
            self.version += 1
            self._horizon = self.version
            self._structure_version = self.version
            self._nodes, self._edges, self._gone_nodes, self._gone_edges = {}, {}, {}, {}
        self._sub = graph.subscribe(self._on_event)

    def _on_event(self, ev: ChangeEvent) -> None:
        now = self._clock()
        with self._lock:
            self.version += 1
            v = self.version
            kind = ev.kind
            if ev.node is not None:
                if kind is EventKind.DELETE_NODE:
                    self._gone_nodes[ev.node] = v
                    self._nodes.pop(ev.node, None)
                    self._structure_version = v
                else:
                    self._nodes[ev.node] = v
                    self._gone_nodes.pop(ev.node, None)
                    if kind is EventKind.UPDATE_NODE or _STRUCTURE_ATTRS.intersection(ev.attrs):
                        self._structure_version = v
            elif ev.edge is not None:
                if kind is EventKind.DELETE_EDGE:
                    self._gone_edges[ev.edge] = v
                    self._edges.pop(ev.edge, None)
                    self._structure_version = v
                else:
                    self._edges[ev.edge] = v
                    self._gone_edges.pop(ev.edge, None)
                    if kind is EventKind.UPDATE_EDGE:
                        self._structure_version = v
            times = self._writes.get(ev.agent_id)
            if times is None:
                times = self._writes[ev.agent_id] = deque(maxlen=4096)
            times.append(now)
            if (
                len(self._nodes) + len(self._edges) + len(self._gone_nodes) + len(self._gone_edges)
                > self.max_entries
            ):
                self._forget_older_half()

    def _forget_older_half(self) -> None:
        cut = self._horizon + (self.version - self._horizon) // 2
        self._nodes = {k: v for k, v in self._nodes.items() if v > cut}
        self._edges = {k: v for k, v in self._edges.items() if v > cut}
        self._gone_nodes = {k: v for k, v in self._gone_nodes.items() if v > cut}
        self._gone_edges = {k: v for k, v in self._gone_edges.items() if v > cut}
        self._horizon = cut

    def since(self, version: int) -> Changes:
        """Everything changed after ``version`` (0: from the start, which is ``full``)."""
        with self._lock:
            out = Changes(self.version)
            if version < self._horizon:
                out.full = out.structure = True
                return out
            if version >= self.version:
                return out
            out.nodes = {k for k, v in self._nodes.items() if v > version}
            out.edges = {k for k, v in self._edges.items() if v > version}
            out.deleted_nodes = {k for k, v in self._gone_nodes.items() if v > version}
            out.deleted_edges = {k for k, v in self._gone_edges.items() if v > version}
            out.structure = self._structure_version > version
            return out

    def rate_of(self, agent_id: int) -> float:
        """Updates per second this replica received from ``agent_id`` lately."""
        now = self._clock()
        with self._lock:
            times = self._writes.get(agent_id)
            if not times:
                return 0.0
            n = sum(1 for t in times if now - t <= self.rate_window_s)
        return n / self.rate_window_s
