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

from dsr.errors import ClockError, DSRError

__all__ = ["ClockError", "HybridClock", "Stamp", "make_node_id", "node_id_agent"]

Stamp = tuple[int, int]
WallClock = Callable[[], int]

_AGENT_BITS = 32
_COUNTER_MASK = (1 << _AGENT_BITS) - 1
MAX_AGENT_ID = (1 << _AGENT_BITS) - 1


DEFAULT_MAX_CLOCK_DRIFT_S = 60.0
MAX_STAMP = (1 << 63) - 1
"""No stamp is ever issued past this (the wire carries 64 bits; half of it is ~292 years of ns,
so an honest clock never gets near; a refused remote stamp cannot push it there)."""


class HybridClock:
    """A thread-safe hybrid logical clock for one agent; ``wall`` is injectable for tests.

    It never observes a stamp more than ``max_drift`` seconds ahead of its own wall clock (the
    replica refuses those entries), so one bad stamp cannot drag the clocks of every replica
    into the future.
    """

    def __init__(
        self,
        agent_id: int,
        wall: WallClock = time.time_ns,
        max_drift: float = DEFAULT_MAX_CLOCK_DRIFT_S,
    ) -> None:
        if not max_drift > 0:
            raise DSRError(f"max_clock_drift must be > 0 s, got {max_drift!r}")
        self.agent_id = agent_id
        self._wall = wall
        self.max_drift_ns = int(max_drift * 1e9)
        self._last = 0
        self._lock = threading.Lock()

    def now(self) -> Stamp:
        """A new stamp, strictly larger than every stamp issued or observed so far."""
        with self._lock:
            wall = self._wall()
            nxt = wall if wall > self._last else self._last + 1
            if nxt > MAX_STAMP:
                raise ClockError(f"the wall clock reads {wall} ns, past the stamp range")
            self._last = nxt
            return (nxt, self.agent_id)

    def peek(self) -> int:
        """The stamp time now (the wall clock, or the latest stamp seen if that is later),
        without issuing a stamp."""
        wall = self._wall()
        return wall if wall > self._last else self._last

    def bounds(self) -> tuple[int, int]:
        """From one wall-clock reading: (floor, horizon), wall clock -/+ max drift. A remote
        stamp past the horizon is refused; a delta stamped before the floor is stale."""
        wall = self._wall()
        return wall - self.max_drift_ns, min(wall + self.max_drift_ns, MAX_STAMP)

    def horizon(self) -> int:
        """The latest stamp accepted from another replica now: wall clock + max drift."""
        return self.bounds()[1]

    def observe(self, hlc: int, horizon: int | None = None) -> bool:
        """Account for a stamp seen from another replica; False (and ignored) if it is past
        :meth:`horizon` (or the ``horizon`` the caller read for this batch)."""
        if hlc > self._last:
            if hlc > (self.horizon() if horizon is None else horizon):
                return False
            with self._lock:
                if hlc > self._last:
                    self._last = hlc
        return True

    @property
    def last(self) -> int:
        return self._last


def make_node_id(agent_id: int, counter: int) -> int:
    """CORTEX's 64-bit id layout: the creating agent's id in the high 32 bits."""
    return (agent_id << _AGENT_BITS) | (counter & _COUNTER_MASK)


def node_id_agent(node_id: int) -> int:
    return node_id >> _AGENT_BITS
