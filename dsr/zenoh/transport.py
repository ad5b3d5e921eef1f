"""The Zenoh transport of a replica: deltas on pub/sub, directed anti-entropy, presence by
liveliness tokens and a queryable that serves snapshots to joiners.

The keys are :mod:`dsr.zenoh.keys`'s, the sample framing :mod:`dsr.zenoh.framing`'s, the
outbound side :mod:`dsr.zenoh.sender`'s.

Zenoh only enqueues. The broadcast deltas, the hot path, arrive in a bounded Zenoh ring channel
that the transport's one dispatcher thread blocks on (no Python thread of Zenoh's in between:
zenoh-python's callbacks run on a thread of their own, one more hop). A replica that falls that
far behind loses the oldest messages rather than block Zenoh's network thread, which serves the
session's streams and presence too; anti-entropy repairs the loss. The broadcasts are numbered
(:func:`~dsr.zenoh.framing.numbered`), so a receiver finds each one lost on the way (there,
or dropped by Zenoh under congestion) by the gap before the next, counts it
(:attr:`ZenohTransport.lost_in`) and tells the replica (:class:`~dsr.transport.LossReport`),
which starts the repair with that publisher at once. Broadcasts that wait in the channel
behind the one the dispatcher took (a replica that falls behind) are merged with it as one
batch, up to :data:`DRAIN_BYTES`: one lock and one flush of events for them all, each
sample checked as it is alone. A directed message is merged after the broadcasts waiting
when it is taken, except a replay, merged ahead of them (:func:`_replays_first`) and with
the other replays waiting (:func:`_a_replay`). Everything else (directed messages,
presence, snapshot queries, calls, the periodic tick) is put in a bounded inbox (the
replica's :class:`~dsr.owner.OwnerLoop`) by a callback, which wakes the dispatcher with an
empty session-local sample. So the replica is only ever fed from that thread. A replica's
broadcasts skip its own session in Zenoh (no echo to wake for, decode and drop); another
replica of the graph on the same session gets them handed into its inbox. The
:class:`~dsr.zenoh.sender.Sender` coalesces what waits into one Zenoh message (backpressure: a
full queue blocks the writer for at most ``send_timeout`` and then drops, counted;
anti-entropy repairs any loss). A replica hands its deltas over lazily
(:meth:`ZenohTransport.publish_lazy`): while the sender is busy, updates gather in the replica
and leave as one message, encoded once.
"""

from __future__ import annotations

import logging
import random
import threading
import time
from collections.abc import Callable
from typing import Any

from dsr._admit import Refusals
from dsr.errors import DSRError
from dsr.owner import OwnerLoop
from dsr.transport import BatchHandler, Handler, LossHandler
from dsr.wire import MsgKind
from dsr.zenoh.framing import (
    SEQ,
    SEQ_HEADER,
    SINGLE,
    FrameRejected,
    Gaps,
    message_kind,
    message_sender,
    numbered,
    unframe,
)
from dsr.zenoh.keys import DEFAULT_PREFIX, GraphKeys, last_agent
from dsr.zenoh.links import PROBE_TIMEOUT_S, wait_linked
from dsr.zenoh.sender import DEFAULT_RATE_HZ, Producer, Sender
from dsr.zenoh.session import close_before_exit

__all__ = ["MAX_PAYLOAD_BYTES", "ZenohTransport"]

log = logging.getLogger("dsr.zenoh")

MAX_PAYLOAD_BYTES = 64 << 20
TICK_S = 0.05  # how often the dispatcher looks at its periodic ticks
DRAIN_BYTES = 64 << 10
"""The broadcasts the dispatcher merges as one batch (one lock, one flush of events) when
several wait in its inbox: up to this many bytes of them (a batch holds the graph's lock
for a few ms at most, so a local writer waits no longer)."""
LOSS_LOG_S = 10.0
"""A replica says at most once in this long that peers' samples were lost on the way."""


_REPLAY = int(MsgKind.REPLAY)


def _replays_first(parts: list[bytes]) -> int:
    """How many of a directed sample's messages, from the first, are REPLAYs: those go ahead
    of the broadcasts waiting in the channel. A replay holds, of each register its sender
    wrote, the last write made before it was sent: that sender's broadcasts sent before it
    and still waiting hold nothing newer, and those sent after it come after it, as they
    would anyway. Merged first, the writes of a silence are in at once rather than behind the
    live backlog (a replica heard again by several peers takes their replays one after the
    other, each behind what the merge of the one before let gather). The cost: the change
    events of the few values in flight that the replay supersedes, which then fire for
    none (as for the values a silence overwrote)."""
    n = 0
    for p in parts:
        if message_kind(p) != _REPLAY:
            break
        n += 1
    return n


def _a_replay(kind: str, item: Any) -> bool:
    """Whether an inbox item is a directed sample of one REPLAY message: those waiting are
    merged with the replay the dispatcher took, as one batch, so that the replica hears
    every peer that replays to it (and replays its own writes to each) before it merges any
    (a replica cut off from several gets their replays together)."""
    if kind != "msg":
        return False
    raw = item[1]
    return raw[:1] == SINGLE and message_kind(raw, 1) == _REPLAY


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
        key = (id(t.session), t.keys.base)
        group = _groups.get(key)
        if group is None or group.session is not t.session:
            group = _groups[key] = _SessionGraph(t.session)
        group.members = (*group.members, t)
        return group


def _leave_group(t: ZenohTransport, group: _SessionGraph) -> None:
    with _groups_lock:
        group.members = tuple(m for m in group.members if m is not t)
        key = (id(t.session), t.keys.base)
        if not group.members and _groups.get(key) is group:
            del _groups[key]


class ZenohTransport:
    """A :class:`~dsr.transport.Transport` over an open Zenoh session (which it does not own),
    with every optional capability: lazy publishing, batch delivery, snapshots and an owner
    thread (ticks, peer watchers, calls).

    ``sample_rate_hz``: samples put per second before writes coalesce (a write beyond it waits
    at most ``1 / sample_rate_hz`` s and leaves with the others; see :mod:`dsr.zenoh.sender`)."""

    def __init__(
        self,
        session: Any,
        graph: str,
        *,
        prefix: str = DEFAULT_PREFIX,
        inbox_size: int = 10_000,
        outbox_size: int = 10_000,
        send_timeout: float = 1.0,
        presence: bool = True,
        max_message_bytes: int = MAX_PAYLOAD_BYTES,
        sample_rate_hz: float = DEFAULT_RATE_HZ,
    ) -> None:
        self.session = session
        self.keys = GraphKeys(graph, prefix)
        self.graph = graph
        self.presence = presence
        self.send_timeout = send_timeout
        self.max_message_bytes = max_message_bytes
        self._ring_size = inbox_size
        self._owner = OwnerLoop(f"graph {graph!r}", time.monotonic, inbox_size)
        self._sender = Sender(
            self._put,
            name=f"graph {graph!r}",
            queue_size=outbox_size,
            send_timeout=send_timeout,
            max_message_bytes=max_message_bytes,
            rate_hz=sample_rate_hz,
        )
        self._agent: int | None = None
        self._handler: Handler | None = None
        self._batch_handler: BatchHandler | None = None
        self._snapshot: Callable[[], bytes | None] | None = None
        self._live: set[int] = set()
        self._live_cv = threading.Condition()
        self._decl: list[Any] = []
        self._data: Any = None  # the broadcast subscriber, read by the dispatcher
        self._group: _SessionGraph | None = None  # replicas of the graph on this session
        self._threads: list[threading.Thread] = []
        self._closed = threading.Event()
        self.malformed = 0
        self._rejections = Refusals()
        # our broadcasts, numbered (framing): the epoch of this transport and the last number
        self._epoch = random.getrandbits(32)
        self._seq = 0
        self.gaps = Gaps()  # the peers' broadcasts found missing on the way here
        self._loss_handler: LossHandler | None = None
        self._reported_at = -LOSS_LOG_S  # (when a loss was last logged)
        self._unreported = 0
        # payload bytes put and received (Zenoh's and TCP's own headers not counted)
        self.bytes_out = 0
        self.bytes_in = 0

    @property
    def dropped_in(self) -> int:
        """Directed messages, queries and calls the full inbox dropped."""
        return self._owner.dropped

    @property
    def dropped_out(self) -> int:
        """Messages the full outbound queue dropped."""
        return self._sender.dropped

    @property
    def lost_in(self) -> int:
        """The peers' broadcast samples found missing (gaps in their numbers): dropped by
        Zenoh under congestion, by the full broadcast channel, or by a cut link."""
        return self.gaps.lost

    @property
    def sending(self) -> bool:
        """Whether messages wait for the sender thread."""
        return not self._sender.idle

    # --- Transport ----------------------------------------------------------------------------

    def open(self, agent_id: int, handler: Handler) -> None:
        if self._agent is not None:
            raise DSRError("this transport is already open")
        self._agent = agent_id
        self._handler = handler
        import zenoh

        s, k = self.session, self.keys
        self._own_key = k.all(agent_id)
        self._wake_key = k.wake(agent_id)
        self._local = zenoh.Locality.SESSION_LOCAL
        self._data = s.declare_subscriber(k.all_any, zenoh.handlers.RingChannel(self._ring_size))
        self._decl.append(s.declare_subscriber(k.to_me(agent_id), self._on_sample))
        self._decl.append(
            s.liveliness().declare_subscriber(k.alive_any, self._on_alive, history=True)
        )
        self._decl.append(s.declare_queryable(k.snapshot(agent_id), self._on_query))
        # our broadcasts skip this session (see _put for the other replicas on it)
        self._pub_all = s.declare_publisher(
            self._own_key, allowed_destination=zenoh.Locality.REMOTE
        )
        self._decl.append(self._pub_all)
        self._group = _join_group(self)
        if self.presence:
            self._decl.append(s.liveliness().declare_token(k.alive(agent_id)))
        close_before_exit(self)
        self._sender.start()
        for target, name in ((self._dispatch_loop, "dispatch"), (self._tick_loop, "tick")):
            t = threading.Thread(
                target=target, name=f"dsr-{name}-{self.graph}-{agent_id}", daemon=True
            )
            t.start()
            self._threads.append(t)

    def publish(self, payload: bytes) -> None:
        self._me()  # raises unless open
        self._sender.send(self._own_key, payload)

    def publish_lazy(self, producer: Producer) -> None:
        """Publish ``producer()``, called when the sender gets to it: at once when idle, else
        on the sender thread, in order with everything else published."""
        if self._closed.is_set():
            producer()  # release what it holds; nothing goes out any more
            return
        self._sender.send(self._own_key, producer)

    def send(self, peer: int, payload: bytes) -> None:
        self._sender.send(self.keys.to(peer, self._me()), payload)

    def peers(self) -> frozenset[int]:
        with self._live_cv:
            return frozenset(self._live - {self._agent})

    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closed.set()
        if self._group is not None:
            _leave_group(self, self._group)
        self._sender.stop()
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
            except Exception:  # noqa: BLE001 - already gone with the session
                pass
        self._decl.clear()
        self._handler = None

    # --- capabilities (dsr.transport) ------------------------------------------------------

    def set_batch_handler(self, fn: BatchHandler) -> None:
        """Deliver a coalesced batch in one call (the replica merges it under one lock)."""
        self._batch_handler = fn

    def set_loss_handler(self, fn: LossHandler) -> None:
        """Call ``fn(peer, n)`` on the dispatcher thread when ``n`` broadcast samples of
        ``peer`` were found missing, before the sample after them is delivered."""
        self._loss_handler = fn

    def serve_snapshots(self, provider: Callable[[], bytes | None]) -> None:
        """Answer joiners' queries with ``provider()`` (called on the dispatcher thread);
        None means "not ready" and is answered with an error reply."""
        self._snapshot = provider

    def add_tick(self, every: float, fn: Callable[[], None]) -> None:
        """Run ``fn`` every ``every`` seconds on the dispatcher thread."""
        self._owner.add_tick(every, fn)

    def watch_peers(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` on the dispatcher thread whenever a peer appears or disappears."""
        self._owner.watch_peers(fn)

    def call_soon(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` on the dispatcher thread (the one that feeds the replica)."""
        self._owner.call_soon(fn)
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
        which ends as soon as every linked Zenoh node answered). A session not linked yet
        first waits while a link may be forming (:func:`dsr.zenoh.links.wait_linked`), so a
        fresh one does not take itself for alone; a session with nobody to dial returns at
        once. A link just up carries the peers' tokens a round trip later (a query before
        finds no route to them): an empty answer then is asked again, for a round trip's
        bound (:data:`dsr.zenoh.links.PROBE_TIMEOUT_S`)."""
        deadline = time.monotonic() + timeout
        linked = wait_linked(self.session, timeout)
        settled = min(deadline, time.monotonic() + PROBE_TIMEOUT_S)
        found = self._ask_alive(deadline)
        while linked and not found and time.monotonic() < settled:
            time.sleep(0.02)
            found = self._ask_alive(deadline)
        return found

    def _ask_alive(self, deadline: float) -> frozenset[int]:
        """One liveliness query (until ``deadline``), with the tokens heard so far."""
        found: set[int] = set()
        try:
            left = max(deadline - time.monotonic(), 0.05)
            for reply in self.session.liveliness().get(self.keys.alive_any, timeout=left):
                if reply.ok is not None:
                    agent = last_agent(str(reply.ok.key_expr))
                    if agent is not None:
                        found.add(agent)
        except Exception as exc:  # noqa: BLE001 - zenoh's ZError, a closed session
            log.warning("graph %r: liveliness query failed: %s", self.graph, exc)
        with self._live_cv:
            found |= self._live
        return frozenset(found - {self._agent})

    def fetch_snapshot(self, peer: int, timeout: float) -> bytes | None:
        """Ask ``peer`` for the whole graph; None if it did not answer in time."""
        try:
            replies = self.session.get(self.keys.snapshot(peer), timeout=timeout)
            for reply in replies:
                if reply.ok is not None:
                    blob = bytes(reply.ok.payload.to_bytes())
                    self.bytes_in += len(blob)
                    return blob
        except Exception as exc:  # noqa: BLE001 - zenoh's ZError, a closed session
            log.warning("snapshot query to agent %s failed: %s", peer, exc)
        return None

    # --- zenoh callbacks: enqueue only ----------------------------------------------------------

    def _enqueue(self, kind: str, item: Any) -> None:
        self._owner.post(kind, item)
        self._wake()

    def _on_sample(self, sample: Any) -> None:
        self._enqueue("msg", (str(sample.key_expr), sample.payload.to_bytes()))

    def _on_alive(self, sample: Any) -> None:
        agent = last_agent(str(sample.key_expr))
        if agent is None:
            return
        alive = str(sample.kind).endswith("PUT")
        with self._live_cv:
            (self._live.add if alive else self._live.discard)(agent)
            self._live_cv.notify_all()
        self._owner.peers_changed()
        self._wake()

    def _on_query(self, query: Any) -> None:
        self._enqueue("query", query)

    def _wake(self) -> None:
        """Make the dispatcher look at its inbox: an empty sample, to this session only."""
        try:
            self.session.put(self._wake_key, b"", allowed_destination=self._local)
        except Exception:  # noqa: BLE001 - the session is closed: the channel closes with it
            pass

    # --- threads ----------------------------------------------------------------------------------

    def _dispatch_loop(self) -> None:
        data = self._data
        owner = self._owner

        def handle(kind: str, item: Any) -> None:
            if kind == "msg":
                # each directed message after the broadcasts already waiting (Zenoh hands
                # samples over in the order they arrived: an anti-entropy reply that overtook
                # the deltas sent before it would make the replica skip their values, its
                # newer entry superseding them), but a replay ahead of them (see _replays_first)
                parts = self._parts(item[1], item[0])
                first = _replays_first(parts)
                replays, rest = parts[:first], parts[first:]
                if replays and not rest:  # (with the replays waiting: one batch)
                    for key, raw in owner.take(_a_replay):
                        replays += self._parts(raw, key)
                if replays:
                    self._deliver_parts(replays)
                if rest:
                    self._drain_ring(data)
                    self._deliver_parts(rest)
            elif kind == "query":
                self._answer(item)

        while not self._closed.is_set():
            try:
                sample = data.recv()
            except Exception:  # noqa: BLE001 - the channel closed with the session
                if not self._closed.is_set():
                    log.warning("graph %r: the Zenoh session closed under the replica", self.graph)
                return
            if self._closed.is_set():
                return
            try:
                self._deliver_samples(self._waiting(data, sample))
                owner.drain(handle)
                owner.run_ticks()
            except Exception:
                log.exception("graph %r: dispatcher step failed", self.graph)

    def _drain_ring(self, data: Any) -> None:
        """Deliver every broadcast already in the channel."""
        while not self._closed.is_set():
            sample = data.try_recv()
            if sample is None:
                return
            self._deliver_samples(self._waiting(data, sample))

    @staticmethod
    def _waiting(data: Any, first: Any) -> list[tuple[bytes, str]]:
        """``first`` and the broadcasts waiting behind it, up to :data:`DRAIN_BYTES`: (payload,
        key) each, in the order they arrived."""
        out: list[tuple[bytes, str]] = []
        size, sample = 0, first
        while True:
            raw = sample.payload.to_bytes()
            if raw:  # (empty: a wake-up)
                out.append((raw, str(sample.key_expr)))
                size += len(raw)
            if size >= DRAIN_BYTES:
                return out
            sample = data.try_recv()
            if sample is None:
                return out

    def _deliver_samples(self, samples: list[tuple[bytes, str]]) -> None:
        """Deliver broadcasts in their order, several as one batch (each checked as one alone
        is: its size, its publisher, its number)."""
        parts: list[bytes] = []
        for raw, key in samples:
            parts += self._parts(raw, key)
        self._deliver_parts(parts)

    def _tick_loop(self) -> None:
        while not self._closed.wait(TICK_S):
            if self._owner.has_ticks:
                self._wake()

    def _deliver_parts(self, parts: list[bytes]) -> None:
        """The messages of one or more samples: several under one lock and one flush, where
        the replica can."""
        if len(parts) > 1 and self._batch_handler is not None:
            self._batch_handler(parts)
        elif self._handler is not None:
            for p in parts:
                self._handler(p)

    def _parts(self, raw: bytes, key: str) -> list[bytes]:
        """The messages of one sample, checked ([] if it was refused or nobody listens)."""
        if self._handler is None or not raw:
            return []
        checked = self._checked(raw, key)
        if checked is None:
            return []
        at, publisher = checked
        if raw[at : at + 1] == SINGLE and message_sender(raw, at + 1) == publisher:
            return [raw[at + 1 :]]  # the hot path: one message of its publisher (no unframe)
        try:
            return unframe(raw[at:] if at else raw, publisher)[1]
        except FrameRejected as exc:
            self._reject(exc.reason, exc.what)
            return []

    def _checked(self, raw: bytes, key: str) -> tuple[int, int] | None:
        """Where a sample's frame starts (after its number) and who published it, once its
        size, its publisher and its number are checked (a gap before it reported as lost);
        None: refused."""
        self.bytes_in += len(raw)
        if len(raw) > self.max_message_bytes:
            self._reject("size", f"a message of {len(raw)} bytes (limit {self.max_message_bytes})")
            return None
        try:  # the key says who published: .../all/A or .../to/ME/A (keys.last_agent, inline)
            publisher = int(key[key.rindex("/") + 1 :])
        except ValueError:
            self._reject("key", f"a message on key {key[:80]!r}, which names no agent")
            return None
        at = 0
        if raw[:1] == SEQ:  # a numbered broadcast: a gap before it is a loss
            if len(raw) <= SEQ_HEADER:
                self._reject("frame", "a numbered sample with no frame")
                return None
            lost = self.gaps.see(publisher, raw)
            if lost:
                self._lost(publisher, lost)
            at = SEQ_HEADER
        return at, publisher

    def _lost(self, publisher: int, n: int) -> None:
        """``n`` samples of ``publisher`` went missing: said at most once per
        :data:`LOSS_LOG_S` (with the count since), and handed to the replica."""
        now = time.monotonic()
        self._unreported += n
        if now - self._reported_at >= LOSS_LOG_S:
            log.warning(
                "graph %r: %d broadcast samples of agent %d (%d of all peers since the last "
                "report) were lost on the way here (Zenoh drops under congestion; a full "
                "channel; a cut link); anti-entropy repairs what they carried",
                self.graph,
                n,
                publisher,
                self._unreported,
            )
            self._reported_at, self._unreported = now, 0
        fn = self._loss_handler
        if fn is not None:
            fn(publisher, n)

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
                self.bytes_out += len(blob)
                query.reply(self.keys.snapshot(self._me()), blob)
        finally:
            query.drop()

    def _put(self, key: str, frame: bytes) -> None:
        own = key == self._own_key
        if own:  # (numbered in the order put: under the sender's lock)
            self._seq += 1
            frame = numbered(self._epoch, self._seq, frame)
        self.bytes_out += len(frame)
        try:
            if own:
                self._pub_all.put(frame)
                group = self._group  # Zenoh skips this session: hand it to the others on it
                if group is not None and len(group.members) > 1:
                    for t in group.members:
                        if t is not self:
                            t._enqueue("msg", (key, frame))  # noqa: SLF001 - a sibling replica
            else:
                self.session.put(key, frame)
        except Exception as exc:  # noqa: BLE001 - zenoh's ZError; the replica heals the loss
            if not self._closed.is_set():
                log.warning("graph %r: publish failed: %s", self.graph, exc)

    def _me(self) -> int:
        if self._agent is None:
            raise DSRError("transport is not open")
        return self._agent
