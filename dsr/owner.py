"""The owner thread of a replica: the one thread that feeds it, and what runs on it.

A transport that delivers on a thread of its own hands everything that is not a broadcast
delta (directed messages, snapshot queries, peer changes, calls) to an :class:`OwnerLoop`,
and its thread runs :meth:`OwnerLoop.drain` and :meth:`OwnerLoop.run_ticks` between
deliveries. So the replica is only ever fed from that thread, and presence, anti-entropy
ticks and calls never race the deltas. The in-memory hub runs the same loop in
:meth:`~dsr.transport.Hub.pump`, on the test's thread and the hub's clock.
"""

from __future__ import annotations

import logging
import queue
from collections.abc import Callable
from typing import Any

from dsr.errors import DSRError

__all__ = ["OwnerLoop"]

log = logging.getLogger("dsr.owner")

Call = Callable[[], None]


class OwnerLoop:
    """An inbox of work for the owner thread, periodic ticks and peer watchers.

    ``post`` never blocks: past ``size`` items it drops (counted in :attr:`dropped`) and
    the transport's healing (anti-entropy, the next tick) makes up for it.
    """

    def __init__(self, name: str, now: Callable[[], float], size: int = 10_000) -> None:
        self.name = name
        self._now = now
        self._inbox: queue.Queue[tuple[str, Any]] = queue.Queue(size)
        self._ticks: list[list[Any]] = []  # [every, next due, fn]
        self._watchers: list[Call] = []
        self.dropped = 0

    # --- what anyone may ask of the owner thread (the transport's scheduler capability) --

    def add_tick(self, every: float, fn: Call) -> None:
        """Run ``fn`` every ``every`` seconds on the owner thread."""
        if every <= 0:
            raise DSRError("a tick interval must be > 0")
        self._ticks.append([every, self._now() + every, fn])

    def watch_peers(self, fn: Call) -> None:
        """Run ``fn`` on the owner thread whenever a peer appears or disappears."""
        self._watchers.append(fn)

    def call_soon(self, fn: Call) -> None:
        """Run ``fn`` on the owner thread."""
        self._inbox.put(("call", fn))

    @property
    def has_ticks(self) -> bool:
        return bool(self._ticks)

    @property
    def pending(self) -> bool:
        """Whether calls or peer changes wait for :meth:`drain`."""
        return bool(self._inbox.queue)

    # --- what the transport's receiving side posts -----------------------------------------

    def post(self, kind: str, item: Any) -> bool:
        """Queue ``(kind, item)`` for :meth:`drain`'s ``handle``; False if it was dropped."""
        try:
            self._inbox.put_nowait((kind, item))
            return True
        except queue.Full:
            self.dropped += 1
            return False

    def take(self, pred: Callable[[str, Any], bool]) -> list[Any]:
        """Take out of the inbox, in their order, the items ``(kind, item)`` for which
        ``pred`` holds; the others stay as they were (for the owner thread)."""
        inbox = self._inbox
        with inbox.mutex:
            marks = [pred(*x) for x in inbox.queue]
            if not any(marks):
                return []
            items = list(inbox.queue)
            inbox.queue.clear()
            inbox.queue.extend(x for x, m in zip(items, marks, strict=True) if not m)
            inbox.not_full.notify_all()
        return [x[1] for x, m in zip(items, marks, strict=True) if m]

    def peers_changed(self) -> None:
        """Make the watchers run on the owner thread (at most one wake-up is lost)."""
        try:
            self._inbox.put_nowait(("peers", None))
        except queue.Full:
            pass

    # --- what the owner thread runs -------------------------------------------------------------

    def drain(self, handle: Callable[[str, Any], None]) -> None:
        """Run everything queued: calls and peer changes here, other kinds by ``handle``.
        A failing item is logged; the others still run."""
        inbox = self._inbox
        # (most calls find nothing: the queue's deque read without its lock says so cheaply;
        # an item posted meanwhile wakes the owner again)
        while inbox.queue:
            try:
                kind, item = inbox.get_nowait()
            except queue.Empty:
                return
            try:
                if kind == "call":
                    item()
                elif kind == "peers":
                    for fn in self._watchers:
                        fn()
                else:
                    handle(kind, item)
            except Exception:
                log.exception("%s: owner-thread step (%s) failed", self.name, kind)

    def run_ticks(self) -> None:
        """Run the ticks that are due."""
        now = self._now()
        for t in self._ticks:
            if now >= t[1]:
                t[1] = now + t[0]
                try:
                    t[2]()
                except Exception:
                    log.exception("%s: tick %r failed", self.name, t[2])
