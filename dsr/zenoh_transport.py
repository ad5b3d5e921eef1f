"""The Zenoh transport of a replica: deltas on pub/sub, directed anti-entropy, presence by
liveliness tokens and a queryable that serves snapshots to joiners.

Keys, for graph ``G`` and agent ``A``::

    cortex/G/all/A          everything A publishes to every replica (deltas, digests)
    cortex/G/to/B/A         what A sends to B alone (anti-entropy replies)
    cortex/G/alive/A        A's liveliness token
    cortex/G/snapshot/A     A's queryable: the whole graph, for a joiner

Zenoh only enqueues. The broadcast deltas, the hot path, arrive in a bounded Zenoh ring channel
that the transport's one dispatcher thread blocks on (no Python thread of Zenoh's in between:
zenoh-python's callbacks run on a thread of their own, one more hop). A replica that falls that
far behind loses the oldest messages rather than block Zenoh's network thread, which serves the
session's streams and presence too; anti-entropy repairs the loss. Everything else (directed
messages, presence, snapshot queries, calls, the periodic tick) is put in a bounded inbox by a
callback, which wakes the dispatcher with an empty session-local sample. So the replica is only
ever fed from that thread. A replica's broadcasts skip its own session in Zenoh (no echo to
wake for, decode and drop); another replica of the graph on the same session gets them handed
into its inbox. One sender thread drains a bounded outbound queue and
coalesces what is waiting into one Zenoh message (backpressure: a full queue blocks the writer
for at most ``send_timeout`` and then drops, counted; anti-entropy repairs any loss). A replica
hands its deltas over lazily (:meth:`ZenohTransport.publish_lazy`): while the sender is busy,
updates gather in the replica and leave as one message, encoded once.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import re
import threading
import time
from collections.abc import Callable
from typing import Any

import msgpack

from dsr._admit import Refusals
from dsr.errors import DSRError
from dsr.transport import Handler
from dsr.zsession import close_before_exit

__all__ = ["Producer", "ZenohTransport", "check_graph_name"]

Producer = Callable[[], bytes | None]
"""Makes a payload when the sender gets to it (None: nothing to send any more)."""

log = logging.getLogger("dsr.zenoh")

_NAME = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")
_SINGLE, _BATCH = b"\x00", b"\x01"
MAX_BATCH_BYTES = 1 << 20
MAX_PAYLOAD_BYTES = 64 << 20
# Puts made at once by the writing thread (no hand-off to the sender): a token bucket of this
# rate and burst. A writer at 1 kHz, catching up after a stall included, always puts at once;
# a faster one is queued, and the sender coalesces what waits.
INLINE_RATE_HZ = 3000.0
INLINE_BURST = 4.0
TICK_S = 0.05  # how often the dispatcher looks at its periodic ticks


def _wrong_sender(sender: int | None, publisher: int) -> tuple[str, str]:
    if sender is None:
        return ("header", "a frame that is not a graph message (no [version, kind, sender, "
                "...] header)")
    return ("sender", f"a message of agent {sender} on agent {publisher}'s key")


def _sender(b: bytes, at: int) -> int | None:
    """The sender field of a graph message starting at ``b[at]`` (msgpack ``[VERSION, kind,
    sender, ...]``), read without decoding the message; None if it is not there."""
    if len(b) < at + 4 or b[at] != 0x95 or b[at + 1] > 0x7F or b[at + 2] > 0x7F:
        return None
    tag, i = b[at + 3], at + 4
    if tag <= 0x7F:
        return tag
    width = {0xCC: 1, 0xCD: 2, 0xCE: 4}.get(tag)
    if width is None or len(b) < i + width:
        return None
    return int.from_bytes(b[i:i + width], "big")


class _SessionGraph:
    """The open transports of one graph on one Zenoh session."""

    __slots__ = ("members", "session")

    def __init__(self, session: Any) -> None:
        self.session = session
        self.members: tuple[ZenohTransport, ...] = ()


_groups: dict[tuple[int, str], _SessionGraph] = {}
_groups_lock = threading.Lock()


def _join_group(t: ZenohTransport) -> _SessionGraph:
    with _groups_lock:
        key = (id(t.session), t.base)
        group = _groups.get(key)
        if group is None or group.session is not t.session:
            group = _groups[key] = _SessionGraph(t.session)
        group.members = (*group.members, t)
        return group


def _leave_group(t: ZenohTransport, group: _SessionGraph) -> None:
    with _groups_lock:
        group.members = tuple(m for m in group.members if m is not t)
        key = (id(t.session), t.base)
        if not group.members and _groups.get(key) is group:
            del _groups[key]


def check_graph_name(name: str) -> str:
    if not isinstance(name, str) or not _NAME.match(name):
        raise DSRError(
            f"graph name {name!r}: use 1-64 letters, digits, '_', '.' or '-' (it is a Zenoh key)"
        )
    return name


class ZenohTransport:
    """A :class:`~dsr.transport.Transport` over an open Zenoh session (which it does not own)."""

    def __init__(
        self,
        session: Any,
        graph: str,
        *,
        prefix: str = "cortex",
        inbox_size: int = 10_000,
        outbox_size: int = 10_000,
        send_timeout: float = 1.0,
        presence: bool = True,
        max_message_bytes: int = MAX_PAYLOAD_BYTES,
    ) -> None:
        self.session = session
        self.graph = check_graph_name(graph)
        self.base = f"{prefix}/{graph}"
        self.presence = presence
        self.send_timeout = send_timeout
        self.max_message_bytes = max_message_bytes
        self._inbox: queue.Queue[tuple[str, Any]] = queue.Queue(inbox_size)
        self._outbox: queue.Queue[tuple[str, bytes | Producer] | None] = queue.Queue(outbox_size)
        self._agent: int | None = None
        self._handler: Handler | None = None
        self._batch_handler: Callable[[list[bytes]], None] | None = None
        self._send_lock = threading.Lock()
        self._tokens = INLINE_BURST
        self._tokens_at = 0.0
        self._snapshot: Callable[[], bytes | None] | None = None
        self._ticks: list[list[Any]] = []  # [every, next due, fn]
        self._peer_watchers: list[Callable[[], None]] = []
        self._live: set[int] = set()
        self._live_cv = threading.Condition()
        self._decl: list[Any] = []
        self._data: Any = None  # the broadcast subscriber, read by the dispatcher
        self._group: _SessionGraph | None = None  # replicas of the graph on this session
        self._threads: list[threading.Thread] = []
        self._closed = threading.Event()
        self.dropped_in = 0
        self.dropped_out = 0
        self.malformed = 0
        self._rejections = Refusals()

    # --- Transport ----------------------------------------------------------------------------

    def open(self, agent_id: int, handler: Handler) -> None:
        if self._agent is not None:
            raise DSRError("this transport is already open")
        self._agent = agent_id
        self._handler = handler
        import zenoh

        s, b = self.session, self.base
        self._own_key = f"{b}/all/{agent_id}"
        self._wake_key = f"{b}/all/wake-{agent_id}"
        self._local = zenoh.Locality.SESSION_LOCAL
        self._data = s.declare_subscriber(f"{b}/all/*",
                                          zenoh.handlers.RingChannel(self._inbox.maxsize))
        self._decl.append(s.declare_subscriber(f"{b}/to/{agent_id}/*", self._on_sample))
        self._decl.append(
            s.liveliness().declare_subscriber(f"{b}/alive/*", self._on_alive, history=True)
        )
        self._decl.append(s.declare_queryable(f"{b}/snapshot/{agent_id}", self._on_query))
        # our broadcasts skip this session (see _put for the other replicas on it)
        self._pub_all = s.declare_publisher(self._own_key,
                                            allowed_destination=zenoh.Locality.REMOTE)
        self._decl.append(self._pub_all)
        self._group = _join_group(self)
        if self.presence:
            self._decl.append(s.liveliness().declare_token(f"{b}/alive/{agent_id}"))
        close_before_exit(self)
        for target, name in ((self._dispatch_loop, "dispatch"), (self._send_loop, "send"),
                             (self._tick_loop, "tick")):
            t = threading.Thread(target=target, name=f"dsr-{name}-{self.graph}-{agent_id}",
                                 daemon=True)
            t.start()
            self._threads.append(t)

    def publish(self, payload: bytes) -> None:
        self._me()  # raises unless open
        self._enqueue_out(self._own_key, payload)

    def publish_lazy(self, producer: Producer) -> None:
        """Publish ``producer()``, called when the sender gets to it: at once when idle, else
        on the sender thread, in order with everything else published."""
        if self._closed.is_set():
            producer()  # release what it holds; nothing goes out any more
            return
        self._enqueue_out(self._own_key, producer)

    def send(self, peer: int, payload: bytes) -> None:
        self._enqueue_out(f"{self.base}/to/{peer}/{self._me()}", payload)

    def peers(self) -> frozenset[int]:
        with self._live_cv:
            return frozenset(self._live - {self._agent})

    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closed.set()
        if self._group is not None:
            _leave_group(self, self._group)
        with contextlib.suppress(queue.Full):
            self._outbox.put_nowait(None)
        self._wake()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2.0)
        if self._data is not None:
            self._decl.insert(0, self._data)
            self._data = None
        for d in reversed(self._decl):
            try:
                d.undeclare()
            except Exception:  # already gone with the session
                pass
        self._decl.clear()
        self._handler = None

    # --- extensions the graph uses when present ---------------------------------------------

    def set_batch_handler(self, fn: Callable[[list[bytes]], None]) -> None:
        """Deliver a coalesced batch in one call (the replica merges it under one lock)."""
        self._batch_handler = fn

    def serve_snapshots(self, provider: Callable[[], bytes | None]) -> None:
        """Answer joiners' queries with ``provider()`` (called on the dispatcher thread);
        None means "not ready" and is answered with an error reply."""
        self._snapshot = provider

    def add_tick(self, every: float, fn: Callable[[], None]) -> None:
        """Run ``fn`` every ``every`` seconds on the dispatcher thread."""
        if every <= 0:
            raise DSRError("a tick interval must be > 0")
        self._ticks.append([every, time.monotonic() + every, fn])

    def watch_peers(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` on the dispatcher thread whenever a peer appears or disappears."""
        self._peer_watchers.append(fn)

    def call_soon(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` on the dispatcher thread (the one that feeds the replica)."""
        self._inbox.put(("call", fn))
        self._wake()

    def wait_for_peers(self, timeout: float) -> frozenset[int]:
        """Block until at least one peer is alive or ``timeout`` passes; returns the peers."""
        deadline = time.monotonic() + timeout
        with self._live_cv:
            while not (self._live - {self._agent}):
                left = deadline - time.monotonic()
                if left <= 0 or self._closed.is_set():
                    break
                self._live_cv.wait(min(left, 0.1))
            return frozenset(self._live - {self._agent})

    def discover_peers(self, timeout: float) -> frozenset[int]:
        """The replicas of this graph alive now, asked of the network (a liveliness query,
        which ends as soon as every linked Zenoh node answered: at once when alone)."""
        found: set[int] = set()
        try:
            for reply in self.session.liveliness().get(f"{self.base}/alive/*", timeout=timeout):
                if reply.ok is not None:
                    with contextlib.suppress(ValueError):
                        found.add(int(str(reply.ok.key_expr).rsplit("/", 1)[1]))
        except Exception as exc:
            log.warning("graph %r: liveliness query failed: %s", self.graph, exc)
        with self._live_cv:
            found |= self._live
        return frozenset(found - {self._agent})

    def fetch_snapshot(self, peer: int, timeout: float) -> bytes | None:
        """Ask ``peer`` for the whole graph; None if it did not answer in time."""
        try:
            replies = self.session.get(f"{self.base}/snapshot/{peer}", timeout=timeout)
            for reply in replies:
                if reply.ok is not None:
                    return bytes(reply.ok.payload.to_bytes())
        except Exception as exc:
            log.warning("snapshot query to agent %s failed: %s", peer, exc)
        return None

    # --- zenoh callbacks: enqueue only ----------------------------------------------------------

    def _enqueue(self, kind: str, item: Any) -> None:
        try:
            self._inbox.put_nowait((kind, item))
        except queue.Full:
            self.dropped_in += 1
        self._wake()

    def _on_sample(self, sample: Any) -> None:
        self._enqueue("msg", (str(sample.key_expr), sample.payload.to_bytes()))

    def _on_alive(self, sample: Any) -> None:
        try:
            agent = int(str(sample.key_expr).rsplit("/", 1)[1])
        except ValueError:
            return
        alive = str(sample.kind).endswith("PUT")
        with self._live_cv:
            (self._live.add if alive else self._live.discard)(agent)
            self._live_cv.notify_all()
        with contextlib.suppress(queue.Full):
            self._inbox.put_nowait(("peers", None))
        self._wake()

    def _on_query(self, query: Any) -> None:
        self._enqueue("query", query)

    def _wake(self) -> None:
        """Make the dispatcher look at its inbox: an empty sample, to this session only."""
        try:
            self.session.put(self._wake_key, b"", allowed_destination=self._local)
        except Exception:  # the session is closed: the dispatcher's channel closes with it
            pass

    # --- threads ----------------------------------------------------------------------------------

    def _dispatch_loop(self) -> None:
        data = self._data
        while not self._closed.is_set():
            try:
                sample = data.recv()
            except Exception:  # the channel closed with the session
                if not self._closed.is_set():
                    log.warning("graph %r: the Zenoh session closed under the replica",
                                self.graph)
                return
            if self._closed.is_set():
                return
            try:
                self._deliver_sample(sample)
                self._drain_inbox(data)
                now = time.monotonic()
                for t in self._ticks:
                    if now >= t[1]:
                        t[1] = now + t[0]
                        t[2]()
            except Exception:
                log.exception("graph %r: dispatcher step failed", self.graph)

    def _deliver_sample(self, sample: Any) -> None:
        raw = sample.payload.to_bytes()
        if raw:  # (empty: a wake-up)
            self._deliver(raw, str(sample.key_expr))

    def _drain_ring(self, data: Any) -> None:
        """Deliver every broadcast already in the channel."""
        while not self._closed.is_set():
            sample = data.try_recv()
            if sample is None:
                return
            self._deliver_sample(sample)

    def _drain_inbox(self, data: Any) -> None:
        """Handle the inbox, each item after the broadcasts already waiting: Zenoh hands
        samples over in the order they arrived, and an anti-entropy reply that overtook the
        deltas sent before it would make the replica skip their values (its newer entry
        supersedes them)."""
        while True:
            try:
                kind, item = self._inbox.get_nowait()
            except queue.Empty:
                return
            try:
                if kind == "msg":
                    self._drain_ring(data)
                    self._deliver(item[1], item[0])
                elif kind == "query":
                    self._answer(item)
                elif kind == "peers":
                    for fn in self._peer_watchers:
                        fn()
                elif kind == "call":
                    item()
            except Exception:
                log.exception("graph %r: dispatcher step (%s) failed", self.graph, kind)

    def _tick_loop(self) -> None:
        while not self._closed.wait(TICK_S):
            if self._ticks:
                self._wake()

    def _deliver(self, raw: bytes, key: str) -> None:
        handler = self._handler
        if handler is None or not raw:
            return
        if len(raw) > self.max_message_bytes:
            self._reject("size", f"a message of {len(raw)} bytes (limit {self.max_message_bytes})")
            return
        try:  # the key says who published: .../all/A or .../to/ME/A
            publisher = int(key[key.rindex("/") + 1:])
        except ValueError:
            self._reject("key", f"a message on key {key[:80]!r}, which names no agent")
            return
        if raw[:1] == _SINGLE:
            sender = _sender(raw, 1)
            if sender != publisher:
                self._reject(*_wrong_sender(sender, publisher))
                return
            handler(raw[1:])
            return
        if raw[:1] == _BATCH:
            try:
                parts = msgpack.unpackb(raw[1:], raw=False)
                if type(parts) is not list or not all(type(p) is bytes for p in parts):
                    raise ValueError("not a list of payloads")
            except Exception as exc:
                self._reject("batch", f"a malformed batch: {str(exc)[:100]}")
                return
            wrong = next((x for x in map(lambda p: _sender(p, 0), parts) if x != publisher), -1)
            if wrong != -1:
                self._reject(*_wrong_sender(wrong, publisher))
                return
            if self._batch_handler is not None:
                self._batch_handler(parts)  # one lock and one flush for the whole batch
            else:
                for p in parts:
                    handler(p)
            return
        self._reject("frame", "a message with an unknown frame tag")

    def _reject(self, reason: str, what: str) -> None:
        """Count a rejected frame; logged once per reason per interval (the network must not
        be able to flood the log)."""
        self.malformed += 1
        self._rejections.refuse(self.graph, None, f"{reason}: {what}", "a frame")

    def _answer(self, query: Any) -> None:
        try:
            blob = self._snapshot() if self._snapshot is not None else None
            if blob is None:
                query.reply_err(b"not ready")
            else:
                query.reply(f"{self.base}/snapshot/{self._me()}", blob)
        finally:
            query.drop()

    def _enqueue_out(self, key: str, payload: bytes | Producer) -> None:
        if self._closed.is_set():
            return
        if isinstance(payload, bytes) and len(payload) > self.max_message_bytes:
            raise DSRError(
                f"a message of {len(payload)} bytes exceeds the limit of "
                f"{self.max_message_bytes}; send large data as a stream (dsr.streams)"
            )
        # At a low rate (a token left, nothing queued, the sender idle) put now: it saves a
        # thread hand-off. At a high rate, queue: the sender coalesces. (Several writing
        # threads may race on the tokens; the bucket is a rate, not an invariant.)
        now = time.monotonic()
        tokens = min(INLINE_BURST, self._tokens + (now - self._tokens_at) * INLINE_RATE_HZ)
        self._tokens_at = now
        if (tokens >= 1.0 and self._outbox.empty()
                and self._send_lock.acquire(blocking=False)):
            try:
                if self._outbox.empty():
                    self._tokens = tokens - 1.0
                    frame = payload if isinstance(payload, bytes) else payload()
                    if frame is not None:
                        self._put(key, _SINGLE + frame)
                    return
            finally:
                self._send_lock.release()
        self._tokens = tokens
        try:
            self._outbox.put((key, payload), timeout=self.send_timeout)
        except queue.Full:
            self.dropped_out += 1
            log.warning("graph %r: outbound queue full for %.1f s; dropped a message",
                        self.graph, self.send_timeout)

    def _send_loop(self) -> None:
        while True:
            item = self._outbox.get()
            if item is None:
                return
            items = [item]
            size = 0
            stop = False
            while size < MAX_BATCH_BYTES:  # coalesce whatever else is already waiting
                try:
                    nxt = self._outbox.get_nowait()
                except queue.Empty:
                    break
                if nxt is None:
                    stop = True
                    break
                items.append(nxt)
                p = nxt[1]
                size += len(p) if isinstance(p, bytes) else 1024
            with self._send_lock:  # producers run here: in order with the inline puts
                batches: dict[str, list[bytes]] = {}
                for key, p in items:
                    frame = p if isinstance(p, bytes) else p()
                    if frame is not None:
                        batches.setdefault(key, []).append(frame)
                for key, parts in batches.items():
                    frame = (_SINGLE + parts[0] if len(parts) == 1
                             else _BATCH + msgpack.packb(parts, use_bin_type=True))
                    self._put(key, frame)
            if stop:
                return

    def _put(self, key: str, frame: bytes) -> None:
        try:
            if key == self._own_key:
                self._pub_all.put(frame)
                group = self._group  # Zenoh skips this session: hand it to the others on it
                if group is not None and len(group.members) > 1:
                    for t in group.members:
                        if t is not self:
                            t._enqueue("msg", (key, frame))
            else:
                self.session.put(key, frame)
        except Exception as exc:
            if not self._closed.is_set():
                log.warning("graph %r: publish failed: %s", self.graph, exc)

    def _me(self) -> int:
        if self._agent is None:
            raise DSRError("transport is not open")
        return self._agent
