"""Hybrid logical clock stamps and CORTEX-layout node ids.

A :data:`Stamp` is ``(hlc, agent_id)``. ``hlc`` is nanoseconds since the epoch, pushed forward
past every stamp the replica has seen, so a write made after seeing another one always has a
larger stamp, whatever the two machines' wall clocks say. Ties between agents break on the
agent id. This total order is the one rule by which concurrent writes are resolved.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

__all__ = ["HybridClock", "Stamp", "make_node_id", "node_id_agent"]

Stamp = tuple[int, int]
WallClock = Callable[[], int]

_AGENT_BITS = 32
_COUNTER_MASK = (1 << _AGENT_BITS) - 1
MAX_AGENT_ID = (1 << _AGENT_BITS) - 1


class HybridClock:
    """A thread-safe hybrid logical clock for one agent; ``wall`` is injectable for tests."""

    def __init__(self, agent_id: int, wall: WallClock = time.time_ns) -> None:
        self.agent_id = agent_id
        self._wall = wall
        self._last = 0
        self._lock = threading.Lock()

    def now(self) -> Stamp:
        """A new stamp, strictly larger than every stamp issued or observed so far."""
        with self._lock:
            wall = self._wall()
            self._last = wall if wall > self._last else self._last + 1
            return (self._last, self.agent_id)

    def observe(self, hlc: int) -> None:
        """Account for a stamp seen from another replica."""
        if hlc > self._last:
            with self._lock:
                if hlc > self._last:
                    self._last = hlc

    @property
    def last(self) -> int:
        return self._last


def make_node_id(agent_id: int, counter: int) -> int:
    """CORTEX's 64-bit id layout: the creating agent's id in the high 32 bits."""
    return (agent_id << _AGENT_BITS) | (counter & _COUNTER_MASK)


def node_id_agent(node_id: int) -> int:
    return node_id >> _AGENT_BITS
