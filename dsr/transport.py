"""What a replica needs from the network: the :class:`Transport` contract and its optional
capabilities, each a typed Protocol.

A transport moves opaque payloads between the replicas of one graph: ``publish`` to every peer,
``send`` to one. It gives no ordering or delivery guarantee; the replica's anti-entropy heals
whatever is lost. Handlers may be called from any thread; the replica serialises them.

A transport may offer more (:class:`LazyPublish`, :class:`BatchDelivery`,
:class:`LossReport`, :class:`SnapshotExchange`, :class:`Scheduler`); :meth:`Capabilities.of`
finds out once, when a replica is built on it, and the replica and its helpers use what was
found - nothing probes a transport later. The in-memory hub of :mod:`dsr.testing` has the
first, Zenoh (:mod:`dsr.zenoh`) all five; :mod:`dsr.testing.conformance` is the suite every
transport passes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from dsr.errors import DSRError

__all__ = [
    "BatchDelivery",
    "BatchHandler",
    "Capabilities",
    "Handler",
    "LazyPublish",
    "LossHandler",
    "LossReport",
    "Producer",
    "Scheduler",
    "SnapshotExchange",
    "Transport",
]

Handler = Callable[[bytes], None]
BatchHandler = Callable[[Sequence[bytes]], None]
LossHandler = Callable[[int, int], None]
"""Told ``(peer, n)``: ``n`` payloads ``peer`` published were lost on the way."""
Producer = Callable[[], bytes | None]
"""Makes a payload when the transport gets to it (None: nothing to send any more)."""


@runtime_checkable
class Transport(Protocol):
    """What a replica needs from the network."""

    def open(self, agent_id: int, handler: Handler) -> None:
        """Start delivering incoming payloads to ``handler``."""

    def publish(self, payload: bytes) -> None:
        """Send to every other replica of the graph (best effort)."""

    def send(self, peer: int, payload: bytes) -> None:
        """Send to the replica of agent ``peer`` (best effort)."""

    def peers(self) -> frozenset[int]:
        """Agent ids of the replicas currently reachable."""

    def close(self) -> None:
        """Stop; idempotent."""


@runtime_checkable
class LazyPublish(Protocol):
    """Publishing a payload made when the transport gets to it, so that updates written
    meanwhile gather in the replica and leave as one message."""

    send_timeout: float
    """How long a writer may wait for a busy transport before its queued updates drop."""

    def publish_lazy(self, producer: Producer) -> None:
        """Publish ``producer()``, in order with everything else published."""


@runtime_checkable
class BatchDelivery(Protocol):
    """Handing over several payloads that arrived together in one call."""

    def set_batch_handler(self, fn: BatchHandler) -> None:
        """Deliver coalesced payloads with ``fn(payloads)`` (the replica merges them under
        one lock)."""


@runtime_checkable
class LossReport(Protocol):
    """Finding the peers' published payloads that never arrived (numbered broadcasts)."""

    def set_loss_handler(self, fn: LossHandler) -> None:
        """Call ``fn(peer, n)`` when ``n`` payloads ``peer`` published were found missing,
        before the payload after them is delivered."""


@runtime_checkable
class SnapshotExchange(Protocol):
    """Joiners' snapshots: served by ready replicas, fetched from one peer."""

    def serve_snapshots(self, provider: Callable[[], bytes | None]) -> None:
        """Answer snapshot requests with ``provider()`` (None: not ready, refused)."""

    def fetch_snapshot(self, peer: int, timeout: float) -> bytes | None:
        """Ask ``peer`` for its snapshot; None if it did not answer in time."""

    def wait_for_peers(self, timeout: float) -> frozenset[int]:
        """Block until a peer is alive or ``timeout`` passes; the peers."""

    def discover_peers(self, timeout: float) -> frozenset[int]:
        """The live replicas, asked of the network (not only those seen so far)."""


@runtime_checkable
class Scheduler(Protocol):
    """The thread that feeds the replica, available to run more work (see
    :class:`dsr.owner.OwnerLoop`)."""

    def add_tick(self, every: float, fn: Callable[[], None]) -> None:
        """Run ``fn`` every ``every`` seconds on that thread."""

    def watch_peers(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` on that thread whenever a peer appears or disappears."""

    def call_soon(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` on that thread."""


_CORE = ("open", "publish", "send", "peers", "close")


@dataclass(frozen=True)
class Capabilities:
    """What one transport can do, found once (:meth:`of`)."""

    transport: Transport
    lazy: LazyPublish | None = None
    batch: BatchDelivery | None = None
    losses: LossReport | None = None
    snapshots: SnapshotExchange | None = None
    scheduler: Scheduler | None = None

    @classmethod
    def of(cls, transport: object) -> Capabilities:
        """The capabilities of ``transport``; DSRError naming what a transport lacks."""
        if not isinstance(transport, Transport):
            missing = [m for m in _CORE if m not in dir(transport)]
            raise DSRError(
                f"{type(transport).__name__} is not a Transport: it lacks {', '.join(missing)}"
            )
        return cls(
            transport,
            lazy=transport if isinstance(transport, LazyPublish) else None,
            batch=transport if isinstance(transport, BatchDelivery) else None,
            losses=transport if isinstance(transport, LossReport) else None,
            snapshots=transport if isinstance(transport, SnapshotExchange) else None,
            scheduler=transport if isinstance(transport, Scheduler) else None,
        )
