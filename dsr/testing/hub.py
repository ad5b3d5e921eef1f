"""The in-memory hub that tests control: replicas in one process, faults under a seed.

Messages wait in the hub until the test calls :meth:`Hub.pump`; under a seed, the hub can
drop, duplicate, reorder and delay them, and cut the replicas into partitions. With
``coalesce=True`` it hands deltas over lazily, as the Zenoh transport does under load: a
replica's updates gather until the next pump and leave as one message.

``hub.transport(scheduled=True)`` gives a transport with an owner thread as well (a
:class:`~dsr.transport.Scheduler`: ticks, peer watchers, calls): the hub runs each such
replica's :class:`~dsr.owner.OwnerLoop` at the end of every pump round, on the hub's clock
(``clock``; a :class:`~dsr.testing.clock.FakeMonotonic` makes it move only when told), so
presence and periodic anti-entropy run deterministically too.
"""

from __future__ import annotations

import random
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from dsr.owner import OwnerLoop
from dsr.transport import Handler, Producer

__all__ = ["Faults", "Hub", "HubTransport", "ScheduledHubTransport"]


@dataclass(frozen=True)
class Faults:
    """Per-message fault probabilities of the hub; ``max_delay`` is in pump rounds."""

    drop: float = 0.0
    duplicate: float = 0.0
    reorder: bool = False
    max_delay: int = 0

    def __post_init__(self) -> None:
        for name in ("drop", "duplicate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"Faults.{name} must be in [0, 1], got {v}")
        if self.max_delay < 0:
            raise ValueError("Faults.max_delay must be >= 0")


class Hub:
    """An in-process network for replicas, deterministic under ``seed``."""

    def __init__(
        self,
        seed: int = 0,
        faults: Faults | None = None,
        *,
        coalesce: bool = False,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.faults = faults or Faults()
        self.coalesce = coalesce
        self.clock = clock
        self._producers: list[tuple[HubTransport, Producer]] = []
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._members: dict[int, HubTransport] = {}
        self._queue: list[tuple[int, int, int, int, bytes]] = []  # (due, seq, src, dst, data)
        self._round = 0
        self._seq = 0
        self._groups: list[frozenset[int]] | None = None
        self._live = False  # (a partition that leaves every peer listed)
        self.delivered = 0
        self.dropped = 0
        self.sent_bytes = 0  # every message handed to the hub, its copies included

    def transport(self, *, scheduled: bool = False) -> HubTransport:
        """A new replica's connection (with an owner loop if ``scheduled``)."""
        return ScheduledHubTransport(self) if scheduled else HubTransport(self)

    # --- membership (what a HubTransport does to its hub) --------------------------------

    def connect(self, agent_id: int, member: HubTransport) -> None:
        if self._members.get(agent_id, member) is not member:
            raise ValueError(f"agent id {agent_id} is already connected to this hub")
        self._members[agent_id] = member
        self._peers_changed()

    def disconnect(self, agent_id: int, member: HubTransport) -> None:
        if self._members.get(agent_id) is member:
            del self._members[agent_id]
            self._peers_changed()

    def members(self) -> frozenset[int]:
        """The agent ids connected now."""
        return frozenset(self._members)

    def _peers_changed(self) -> None:
        for m in list(self._members.values()):
            m.peers_changed()

    # --- faults -------------------------------------------------------------------------------

    def partition(self, *groups: Iterable[int], live: bool = False) -> None:
        """Only agents in the same group reach each other until :meth:`heal`. ``live``: the
        peers stay listed meanwhile (as Zenoh's do when its lease outlasts the cut), so that
        the replicas learn of the cut and of its end only by silence and messages."""
        self._groups = [frozenset(g) for g in groups]
        self._live = live
        self._peers_changed()

    def heal(self) -> None:
        self._groups = None
        self._live = False
        self._peers_changed()

    def reachable(self, a: int, b: int) -> bool:
        if self._groups is None:
            return True
        return any(a in g and b in g for g in self._groups)

    def listed(self, a: int, b: int) -> bool:
        """Whether ``a`` sees ``b`` among its peers (reachable, or cut by a live partition)."""
        return self._live or self.reachable(a, b)

    # --- delivery -----------------------------------------------------------------------------

    def enqueue(self, src: int, dst: int, data: bytes) -> None:
        """A message from ``src`` to ``dst``, subject to the faults; delivered by a pump."""
        f = self.faults
        with self._lock:
            copies = 2 if f.duplicate and self._rng.random() < f.duplicate else 1
            for _ in range(copies):
                self.sent_bytes += len(data)
                if f.drop and self._rng.random() < f.drop:
                    self.dropped += 1
                    continue
                delay = self._rng.randint(0, f.max_delay) if f.max_delay else 0
                self._seq += 1
                self._queue.append((self._round + 1 + delay, self._seq, src, dst, data))

    def defer(self, sender: HubTransport, producer: Producer) -> None:
        """Publish ``producer()`` from ``sender`` at the next pump (coalescing)."""
        with self._lock:
            self._producers.append((sender, producer))

    @property
    def in_flight(self) -> int:
        return len(self._queue) + len(self._producers)

    def pump(self, rounds: int = 1) -> int:
        """Deliver the messages due in the next ``rounds`` rounds, then run the owner loops of
        scheduled replicas; returns how many messages were delivered."""
        n = 0
        for _ in range(rounds):
            with self._lock:
                producers, self._producers = self._producers, []
            for sender, producer in producers:  # what gathered since the last pump leaves now
                blob = producer()
                if blob is not None and sender.is_open:
                    sender.publish(blob)
            with self._lock:
                self._round += 1
                due = [m for m in self._queue if m[0] <= self._round]
                self._queue = [m for m in self._queue if m[0] > self._round]
                if self.faults.reorder:
                    self._rng.shuffle(due)
                else:
                    due.sort(key=lambda m: m[1])
            for _, _, src, dst, data in due:
                member = self._members.get(dst)
                if member is None or not self.reachable(src, dst):
                    self.dropped += 1
                    continue
                member.deliver(data)
                n += 1
            for member in list(self._members.values()):
                member.run_owner()
        self.delivered += n
        return n

    def run_until_quiet(self, max_rounds: int = 10_000) -> int:
        """Pump until nothing is in flight, owner-loop work included (ticks wait for the
        clock); raises RuntimeError if that takes too long."""
        total = 0
        for _ in range(max_rounds):
            if (
                not self._queue
                and not self._producers
                and not any(m.owner_pending() for m in list(self._members.values()))
            ):
                return total
            total += self.pump()
        raise RuntimeError(f"hub still has {len(self._queue)} messages after {max_rounds} rounds")


class HubTransport:
    """One replica's connection to a :class:`Hub` (a Transport with lazy publishing)."""

    send_timeout = 1.0  # (LazyPublish: the hub never makes a writer wait)

    def __init__(self, hub: Hub) -> None:
        self._hub = hub
        self._agent: int | None = None
        self._handler: Handler | None = None

    def open(self, agent_id: int, handler: Handler) -> None:
        self._hub.connect(agent_id, self)
        self._agent = agent_id
        self._handler = handler

    @property
    def is_open(self) -> bool:
        return self._handler is not None

    def deliver(self, data: bytes) -> None:
        if self._handler is not None:
            self._handler(data)

    def peers_changed(self) -> None:
        """The hub's membership or partitions changed (a scheduled transport tells its
        watchers)."""

    def run_owner(self) -> None:
        """The hub's pump round ended (a scheduled transport runs its owner loop)."""

    def owner_pending(self) -> bool:
        """Whether owner-loop work waits for the next pump (a scheduled transport's)."""
        return False

    def _me(self) -> int:
        if self._agent is None:
            raise RuntimeError("transport is not open")
        return self._agent

    def publish(self, payload: bytes) -> None:
        me = self._me()
        for peer in self._hub.members():
            if peer != me:
                self._hub.enqueue(me, peer, payload)

    def send(self, peer: int, payload: bytes) -> None:
        self._hub.enqueue(self._me(), peer, payload)

    def publish_lazy(self, producer: Producer) -> None:
        """Publish ``producer()``: at once, or at the next pump if the hub coalesces."""
        if not self._hub.coalesce:
            blob = producer()
            if blob is not None:
                self.publish(blob)
            return
        self._hub.defer(self, producer)

    def peers(self) -> frozenset[int]:
        me = self._me()
        return frozenset(p for p in self._hub.members() if p != me and self._hub.listed(me, p))

    def close(self) -> None:
        if self._agent is not None:
            self._hub.disconnect(self._agent, self)
        self._handler = None


class ScheduledHubTransport(HubTransport):
    """A hub transport with an owner loop, run by the hub's pump on the hub's clock."""

    def __init__(self, hub: Hub) -> None:
        super().__init__(hub)
        self._owner = OwnerLoop("hub replica", hub.clock)

    def add_tick(self, every: float, fn: Callable[[], None]) -> None:
        self._owner.add_tick(every, fn)

    def watch_peers(self, fn: Callable[[], None]) -> None:
        self._owner.watch_peers(fn)

    def call_soon(self, fn: Callable[[], None]) -> None:
        self._owner.call_soon(fn)

    def peers_changed(self) -> None:
        self._owner.peers_changed()

    def owner_pending(self) -> bool:
        return self.is_open and self._owner.pending

    def run_owner(self) -> None:
        if self.is_open:
            self._owner.drain(lambda kind, item: None)
            self._owner.run_ticks()
