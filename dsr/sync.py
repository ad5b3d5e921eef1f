"""The sync protocol of a replica: anti-entropy, joining, snapshot serving.

A :class:`~dsr.graph.Graph` is the API and the replica; this is its provider (as pycrdt splits
a document from the provider that syncs it). It speaks through the transport's
:class:`~dsr.transport.Capabilities` and takes its time, randomness and sleeps injected
(``now``, ``rng``, ``sleep``), so that tests drive it deterministically.

- Anti-entropy: a replica offers its digest (256 bucket hashes); a peer answers with a
  summary, the hashes of its entries in the buckets that differ, within its *scope* of each:
  the node groups it changed since the two last found that bucket equal (the whole bucket
  without such an agreement; :mod:`dsr._reconcile`). The replica sends the entries the peer
  lacks, a bitmap of which of the peer's entries it holds, and the summary of what its own
  scopes add; the peer sends the rest and answers that in turn. Only entries that differ
  travel, plus 8 bytes and one bit per entry of the groups either side changed since they
  last agreed; an empty replica gets one snapshot. A peer that finds a digest its own says
  so (an empty summary), which is an agreement on every bucket.
- After a silence (a healed partition, a stalled link, a stopped or restarted peer): a
  replica that hears several peers again at once, the one that was cut off, offers each its
  digest at once with the groups it changed since they last agreed, so the summary answering
  it covers both sides and its writes leave in its next message (no counter-summary); one
  that hears a single peer again waits for that peer's offer a short while first
  (:data:`RESUME_WAIT_S`), and of two digests that cross, the smaller id's is answered. While
  an exchange may still bring a replica what it lacks, the bitmaps of its answers to other
  peers wait (:data:`HOLD_S`): the other side's writes then come from one peer, not each.
  Replies go only to live peers and within a per-peer byte budget (forged digests cannot make
  a replica an amplifier), and relayed entries are taken only from a peer this replica asked
  within :data:`ASK_WINDOW_S`.
- Replay after a silence: a replica that hears a peer again first sends it, as REPLAY
  messages checked as its deltas are, the last write of each register it made since shortly
  before it last heard that peer (:data:`REPLAY_MARGIN_S`, :mod:`dsr._replay`), those it
  still holds, the last message marked (an empty one if none): each replica gets what it
  missed from the writers themselves. The senders of what arrives are heard before it is
  merged (:meth:`dsr.graph.Graph.receive_many`), so a replica's replay to a peer leaves
  before it merges that peer's. Until the replays it awaits are in (or
  :data:`REPLAY_WAIT_S` passed), a replica offers no digest and answers none (it answers
  them then): digests compared after the replays agree, and anti-entropy finds little or
  nothing left. A joiner (it says HELLO) gets none: it takes a snapshot.
- Joining: fetch a snapshot from a ready peer (each peer a short while at first, twice as
  long each round), then say HELLO the way deltas go until every live peer and every agent
  the graph lists answered (*ready means reachable*). Writes made meanwhile are held and leave
  afterwards, so none waits for anti-entropy.
- Snapshot serving: only when ready, within a budget all queriers share.
"""

from __future__ import annotations

import logging
import random
import threading
import time
from collections.abc import Callable
from typing import Any, NamedTuple

from dsr import _reconcile, wire
from dsr._core import Core
from dsr._graves import GraveCollector
from dsr._ops import Op
from dsr._reconcile import (
    Agreements,
    counter_scopes,
    groups_of,
    op_hash,
    scan,
    with_offered,
)
from dsr._replay import ReplayLog, current
from dsr.errors import DSRError, JoinTimeout
from dsr.registry import Registry
from dsr.transport import Capabilities

__all__ = [
    "ASK_WINDOW_S",
    "CROSSED_S",
    "HELLO_EVERY_S",
    "HOLD_S",
    "JOIN_FIRST_TRY_S",
    "MAX_HELD_OPS",
    "MAX_REPLAY_OPS",
    "REPLAY_CHUNK_OPS",
    "REPLAY_MARGIN_S",
    "REPLAY_S",
    "RESUME_WAIT_S",
    "SILENT_TICKS",
    "ByteBudget",
    "Sync",
]

log = logging.getLogger("dsr.graph")

JOIN_FIRST_TRY_S = 0.5
HELLO_EVERY_S = 0.02  # a joiner says HELLO again this often until every peer answered
ASK_WINDOW_S = 30.0
"""How long after asking a peer (a digest, a sync request, a snapshot) its entries are taken."""
SILENT_TICKS = 3
"""A peer running anti-entropy is heard from every tick (its grave report, if nothing else);
one heard again after this many ticks of silence was cut off (a partition, a stop, a link
stalled in TCP's backoff), and gets our digest at once rather than at a random pick."""
CROSSED_S = 0.5
"""A digest of a larger id that crosses ours to it (sent this recently, not yet answered) is
not answered: that peer answers ours, and the pair runs one exchange, not two."""
RESUME_WAIT_S = 0.05
"""A replica that hears several peers again within this long (the one a partition cut off)
offers its digest to each at once: it leads, so that its writes leave in its first answers
and the others' writes need come from one of them (:data:`HOLD_S`). One that hears a single
peer again waits for its digest: this long if its id is the smaller of the two, twice this
long if not, and then offers its own (one exchange per pair; none lost if one side alone
heard the other)."""
LOSS_EVERY_S = 0.2
"""A replica that finds broadcasts of a peer lost on the way (:class:`dsr.transport.LossReport`)
offers that peer its digest at once, unless it did so for a loss within this long: then once
this long after that one. A link that keeps losing some is repaired by one exchange per this
long, not one per loss."""
HOLD_S = 0.25
"""How long a replica in several exchanges at once holds back the bitmap of its answer to one
peer while another exchange may still bring it what that bitmap would ask for (the bitmap is
then made anew: after a partition, the other side's writes come from one peer, not each)."""
REPLAY_S = 30.0
"""How long a replica keeps its own writes to replay to a peer heard again (:mod:`dsr._replay`;
a graph keeps at most half its clock drift: older replayed deltas would be refused as stale)."""
REPLAY_MARGIN_S = 0.5
"""A replay starts this long before the peer was last heard (what was in flight then)."""
MAX_REPLAY_OPS = 50_000
"""Registers the replay log keeps (one replay sends at most half the per-peer reply burst)."""
REPLAY_CHUNK_OPS = 2_000
"""Ops per replayed delta message."""
REPLAY_WAIT_S = 0.5
"""How long a replica that replays to a peer heard again waits for that peer's replay to end
before its anti-entropy with anyone goes on anyway (a replay lost on the way, a peer that
keeps none): digests compared before the replays are in differ wherever the silence wrote,
and their summaries would list every entry of it."""
MAX_HELD_OPS = 20_000
"""Ops written while joining that are kept to send afterwards (older ones go by anti-entropy)."""

Reply = Callable[[int | None, bytes], None]
_HeldDigest = tuple[list[int], int, dict[int, list[int] | None] | None]


class _Made(NamedTuple):
    """A replay made (:meth:`Sync._replay_made`)."""

    since: int  # the stamp its writes start from
    until: int  # the stamp from which later writes are not in it
    at: float  # when it was made (the injected clock)
    messages: list[bytes]  # its REPLAY messages, none marked


_MAX_RECORDS = 1024
"""Per-peer records a replica keeps of each kind (more, and they are forgotten: forged)."""


def _put(records: dict[Any, Any], key: Any, value: Any) -> None:
    """``records[key] = value``, forgetting them all first past :data:`_MAX_RECORDS`."""
    if len(records) > _MAX_RECORDS:
        records.clear()
    records[key] = value


def _const(payload: bytes) -> Callable[[], bytes]:
    """A payload already made, as :meth:`Sync._reply` takes one."""
    return lambda: payload


class ByteBudget:
    """A token bucket in bytes: ``ready`` while not overdrawn; refills at ``rate`` per s."""

    __slots__ = ("at", "burst", "now", "rate", "tokens")

    def __init__(self, rate: float, burst: int, now: Callable[[], float]) -> None:
        self.rate, self.burst, self.now = rate, burst, now
        self.tokens = float(burst)
        self.at = now()

    def ready(self) -> bool:
        now = self.now()
        self.tokens = min(self.burst, self.tokens + (now - self.at) * self.rate)
        self.at = now
        return self.tokens > 0

    def spend(self, n: int) -> None:
        self.tokens -= n


class Sync:
    """The sync protocol of one replica.

    It reads the replica's ``core`` under ``lock`` and hands what it sends back through
    ``reply(peer, payload)`` (peer None: to everyone), which the replica sends after its lock
    is released. ``receive`` merges a fetched snapshot; ``snapshot`` makes one (under the
    lock).
    """

    def __init__(
        self,
        *,
        agent_id: int,
        name: str,
        core: Core,
        registry: Registry,
        lock: threading.RLock,
        caps: Capabilities | None,
        reply: Reply,
        receive: Callable[[bytes], None],
        snapshot: Callable[[], bytes],
        flush: Callable[[], None] = lambda: None,
        reply_bytes_per_s: float,
        reply_burst_bytes: int,
        grave_age_s: float = 120.0,
        member_ttl_s: float = 3600.0,
        replay_s: float = REPLAY_S,
        hlc_now: Callable[[], int] | None = None,
        now: Callable[[], float] = time.monotonic,
        rng: random.Random | None = None,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.agent_id = agent_id
        self.name = name
        self.caps = caps
        self._core = core
        self._registry = registry
        self._lock = lock
        self._reply_out = reply
        self._receive = receive
        self._snapshot = snapshot
        self._flush = flush  # sends the replies queued (from outside a message's dispatch)
        self.now = now
        self.rng = rng if rng is not None else random.Random()
        self.sleep = sleep
        self.reply_bytes_per_s = reply_bytes_per_s
        self.reply_burst_bytes = reply_burst_bytes
        self._budgets: dict[int, ByteBudget] = {}  # anti-entropy replies, per peer
        # (peer, nonce) -> the ask of a summary we sent it and the groups of its hashes
        # (:func:`dsr._reconcile.scan`'s spans), until its answer comes
        self._pending: dict[tuple[int, int], tuple[wire.Ask, list[tuple[int, int]]]] = {}
        self._nonce = 0
        self.agreements = Agreements()  # what each peer and this replica last found equal
        self.scoped = {"groups": 0, "whole": 0}  # buckets summed up, by their scope
        self._marks_sent: dict[int, int] = {}  # peer -> the mark of our last digest to it
        self._offered: dict[int, float] = {}  # peer -> when our digest to it, unanswered, went
        self.crossed = 0  # digests not answered, as they crossed ours
        # peer -> until when an exchange with it may still bring entries we lack (we asked
        # it, or answered it with a bitmap of what we lack)
        self._awaiting: dict[int, float] = {}
        # peer -> its ask whose bitmap we hold back while another peer is awaited, until when,
        # and the hashes we hold of it (with those of every entry merged since)
        self._held_answers: dict[int, tuple[wire.Ask, float, set[int]]] = {}
        # snapshots for joiners: several peers' worth at once, then the per-peer rate x 4
        self._snapshot_budget = ByteBudget(4 * reply_bytes_per_s, 4 * reply_burst_bytes, now)
        self.asked: dict[int, float] = {}  # peer -> when we last asked it (digest, request)
        self._asked_all = -1e18  # when we last offered our digest to every peer
        self.replies_refused = 0
        # payload bytes this replica sent for sync, by what they were
        self.bytes_sent = {
            "digest": 0,
            "summary": 0,
            "entries": 0,
            "snapshot": 0,
            "graves": 0,
            "replay": 0,
        }
        # Joiners bootstrap only from replicas that know the graph: not while this one is
        # joining, nor while it is empty and has never joined (it may be a joiner about to).
        self.joining = False
        self.settled = False
        # While joining, writes wait here and leave once the replica reaches its peers (each
        # answered a HELLO sent the way deltas go), so that none is left for anti-entropy.
        self.holding = False
        self._held: list[list[Op]] = []
        self._held_ops = 0
        self.dropped_held = 0
        self._hello_nonce = 0
        self._acked: set[int] = set()
        self._reach_cv = threading.Condition(lock)
        self.unreached: frozenset[int] = frozenset()  # peers the last join could not reach
        self.every: float | None = None  # the anti-entropy period, once started
        self._heard: dict[int, float] = {}  # peer -> when a message of it last arrived
        self._resumed: list[int] = []  # peers heard again after a silence: offer at once
        self._deferred: dict[int, float] = {}  # ... unless they offer first, until then
        self._again: dict[int, float] = {}  # peer -> when heard again (within RESUME_WAIT_S)
        self.resumed = 0
        self.losses = 0  # broadcasts of peers found lost on the way (the transport's count)
        self._loss_offered: dict[int, float] = {}  # peer -> when its losses were last offered for
        self.replay = ReplayLog(replay_s, MAX_REPLAY_OPS)  # our writes, to send again
        self._replayed: dict[int, float] = {}  # peer -> the silence (its start) replayed for
        self._replay_due: dict[int, float] = {}  # peer appeared again -> when last heard
        self._replay_wait: dict[int, float] = {}  # peer whose replay we await -> until when
        self._made: _Made | None = None  # our replay made last (for peers heard together)
        self._after_replays: list[int] = []  # our digest offers that wait for those replays
        # peer -> its digest, answered once those replays are in (its mark, its scopes)
        self._digests_held: dict[int, _HeldDigest] = {}
        self.replays = 0  # replays sent (each: a peer heard again, our writes since)
        self._hlc_now = hlc_now if hlc_now is not None else (lambda: core.max_hlc)
        self.graves = GraveCollector(
            core.graves,
            self._hlc_now,
            core.drop_epoch,
            collected=core.collected,
            age_s=grave_age_s,
            member_ttl_s=member_ttl_s,
            now=now,
        )

    def peers(self) -> frozenset[int]:
        return self.caps.transport.peers() if self.caps is not None else frozenset()

    # --- anti-entropy -----------------------------------------------------------------------

    def anti_entropy(self, peer: int | None = None, *, offer: bool = False) -> None:
        """Offer this replica's digest to ``peer`` (or every peer); ``offer``: with the scopes
        of what this replica changed since it last agreed with ``peer``
        (:func:`dsr._reconcile.offered_scopes`), so that one summary covers both sides."""
        if self.caps is None:
            return
        with self._lock:
            offered = None
            if offer and peer is not None:
                offered = _reconcile.offered_scopes(self._core, self.agreements, peer)
            mark = self._core.touched.mark()
            payload = wire.encode(
                wire.MsgKind.DIGEST,
                self.agent_id,
                self._registry,
                wire.encode_digest(self._core.buckets, mark, offered),
            )
            for p in self.peers() if peer is None else (peer,):
                _put(self._marks_sent, p, mark)
            if peer is not None:
                _put(self._offered, peer, self.now())
        t = self.caps.transport
        if peer is None:
            self._asked_all = self.now()
            self.bytes_sent["digest"] += len(payload) * len(self.peers())
            t.publish(payload)
        else:
            self.bytes_sent["digest"] += len(payload)
            self.asked[peer] = self.now()
            t.send(peer, payload)

    def start_anti_entropy(self, every: float) -> None:
        """Offer the digest to one random live peer every ``every`` s (on the scheduler), and
        soon to every peer that appears (a restarted replica, the far side of a healed
        partition) or is heard again after a silence (:data:`RESUME_WAIT_S`): what either
        side missed meanwhile is exchanged without waiting for the random pick to fall on
        it."""
        scheduler = self.caps.scheduler if self.caps is not None else None
        if scheduler is None:
            raise DSRError("this transport has no periodic tick; call anti_entropy() yourself")
        known = set(self.peers())

        def tick() -> None:
            peers = sorted(self.peers())
            with self._lock:
                replaying = self._replays_awaited()
            if peers and not replaying:  # (not while the replays of a heal come)
                peer = self.rng.choice(peers)
                if self.now() - self.asked.get(peer, -1e18) >= every:
                    self.anti_entropy(peer)  # (not while an exchange with it runs)
            self.collect_graves()
            with self._lock:  # touches no live peer's agreement needs any more
                self._core.touched.prune(self.agreements.floors(self.peers()))

        def appeared() -> None:  # (as a peer heard again: one exchange per pair)
            now = set(self.peers())
            with self._lock:
                for peer in sorted(now - known):
                    self._heard_again(peer)
                    last = self._heard.get(peer)
                    if last is not None:  # (replayed once it is heard: not to a joiner)
                        _put(self._replay_due, peer, last)
            for peer in self.take_resumed():
                if peer in self.peers():
                    self.anti_entropy(peer, offer=True)
            known.clear()
            known.update(now)

        self.every = every
        scheduler.add_tick(every, tick)
        scheduler.add_tick(RESUME_WAIT_S, self._offer_due)
        scheduler.watch_peers(appeared)

    def _offer_due(self) -> None:
        """What waits for time alone, when nothing arrives to run :meth:`take_resumed`: the
        offers and answers held for a replay awaited too long, the offers deferred, the
        answers held back."""
        if self._after_replays or self._digests_held:
            with self._lock:
                self._release_after_replays()
            self._flush()
        if self._deferred or self._resumed:
            for peer in self.take_resumed():
                if peer in self.peers():
                    self.anti_entropy(peer, offer=True)
        if self._held_answers:
            with self._lock:
                self.release_answers()
            self._flush()

    def heard(self, sender: int, kind: wire.MsgKind | None = None) -> None:
        """A message of ``sender`` (of ``kind``) arrived (under the lock): after SILENT_TICKS
        ticks of silence, or after it appeared again, our deltas since are replayed to it
        (not to a joiner, which says HELLO and takes a snapshot) and our digest goes to it
        once the lock is released (:meth:`take_resumed`)."""
        if self.every is None:
            return
        now = self.now()
        last = self._heard.get(sender)
        if last is None and len(self._heard) > 4096:
            self._heard.clear()  # (forged senders: forget, do not grow)
        self._heard[sender] = now
        due = self._replay_due.pop(sender, None) if self._replay_due else None
        if kind == wire.MsgKind.HELLO and sender in self._replay_wait:
            self._replay_ended(sender)  # (a joiner, restarted: it replays nothing)
        if last is not None and now - last > SILENT_TICKS * self.every:
            log.debug("graph %r: agent %d heard again after %.1f s", self.name, sender, now - last)
            self.resumed += 1
            self._heard_again(sender)
            due = last
        if due is not None and kind != wire.MsgKind.HELLO:
            self._replay_to(sender, due)

    def _replay_to(self, peer: int, last: float | None) -> None:
        """Queue our writes since shortly before ``peer`` was ``last`` heard, once per silence
        (under the lock; :mod:`dsr._replay`): the last of each register, those still held,
        as REPLAY messages (made once for peers heard again together: :meth:`_replay_made`),
        then those we wrote since they were made, the last message marked (an empty one if
        need be); at most half its reply burst, and none once its reply budget is spent. The
        peer replays its own to us as it hears us: our anti-entropy waits for it
        (:data:`REPLAY_WAIT_S`)."""
        if last is None or self.replay.max_age_s <= 0 or self._replayed.get(peer) == last:
            return
        _put(self._replayed, peer, last)
        _put(self._replay_wait, peer, self.now() + REPLAY_WAIT_S)
        # (the stamp time then: now's, less the time since; a jump of the clock meanwhile
        # leaves a few writes to anti-entropy)
        back = self.now() - last + REPLAY_MARGIN_S
        made, since = self._replay_made(self._hlc_now() - int(back * 1e9))
        room = self.reply_burst_bytes // 2
        for payload in made:  # (made within the room)
            room -= len(payload)
            if not self._reply(peer, _const(payload), "replay"):
                return  # (its budget is spent: it waits for our replay no more than we)
        fresh = current(self._core, self.replay.since(since)) if room > 0 else []
        ends = self._replay_chunks(fresh, room, True)  # (written since made; the mark)
        if made or fresh:
            self.replays += 1
        log.debug("graph %r: replaying our writes of the last %.1f s to agent %d: %d bytes",
                  self.name, back, peer, sum(map(len, made + ends)))  # fmt: skip
        for payload in ends:
            if not self._reply(peer, _const(payload), "replay"):
                return

    def _replay_made(self, since: int) -> tuple[list[bytes], int]:
        """The REPLAY messages (not marked) of our writes stamped from ``since``, and the
        stamp from which later writes are not in them: made once for the peers heard again
        together (within :data:`REPLAY_MARGIN_S`, from as far back within half of it: their
        last messages before the silence came a few ms apart), as after a partition of this
        replica from several."""
        now, at = self._hlc_now(), self.now()
        made = self._made
        slack = int(REPLAY_MARGIN_S / 2 * 1e9)
        if made is not None and made.since <= since + slack and at - made.at <= REPLAY_MARGIN_S:
            return made.messages, made.until
        ops = current(self._core, self.replay.since(since))
        mark = wire.encode_replay([], True, self.agent_id, self._registry)  # (room kept for it)
        payloads = self._replay_chunks(ops, self.reply_burst_bytes // 2 - len(mark), False)
        self._made = _Made(since, now, at, payloads)
        return payloads, now

    def _replay_chunks(self, ops: list[Op], room: int, last: bool) -> list[bytes]:
        """``ops`` as REPLAY messages of at most :data:`REPLAY_CHUNK_OPS` each, the oldest
        first, as many as fit in ``room`` bytes; ``last``: the final one is marked (if none
        fits or ``ops`` is empty, an empty marked one)."""
        out: list[bytes] = []
        reg, me = self._registry, self.agent_id
        i = 0
        while i < len(ops):
            chunk = ops[i : i + REPLAY_CHUNK_OPS]
            end = last and i + len(chunk) >= len(ops)
            payload = wire.encode_replay(chunk, end, me, reg)
            if len(payload) > room:  # the part of it that fits ends it
                n = len(chunk) * room // len(payload) - 1
                payload = wire.encode_replay(chunk[:n], last, me, reg) if n > 0 else b""
                if payload and len(payload) <= room:
                    out.append(payload)
                    return out
                break
            out.append(payload)
            room -= len(payload)
            i += len(chunk)
            if end:
                return out
        if last:
            out.append(wire.encode_replay([], True, me, reg))
        return out

    def _replay_ended(self, peer: int) -> None:
        """``peer``'s replay to us ended (under the lock): once no other is awaited, the
        digest offers and answers held for them go (:meth:`take_resumed`)."""
        if self._replay_wait.pop(peer, None) is not None:
            log.debug("graph %r: the replay of agent %d is in", self.name, peer)
            self._release_after_replays()

    def _replays_awaited(self) -> bool:
        """Whether a peer's replay to us is still awaited (within :data:`REPLAY_WAIT_S`)."""
        waits = self._replay_wait
        if waits:
            now = self.now()
            for peer, due in list(waits.items()):
                if due <= now:
                    del waits[peer]
        return bool(waits)

    def _release_after_replays(self) -> None:
        """Once no replay is awaited (under the lock): the digests held are answered, and our
        offers held go with the next :meth:`take_resumed`."""
        if self._replays_awaited():
            return
        held, self._digests_held = self._digests_held, {}
        for peer, (digest, mark, offered) in held.items():
            if peer in self.peers():
                self.on_digest(peer, digest, mark, offered)
        self._resumed.extend(  # (not to a peer whose digest was answered: one exchange)
            p for p in self._after_replays if p not in held and p not in self._resumed
        )
        self._after_replays.clear()

    def _heard_again(self, peer: int) -> None:
        """``peer`` was heard again after a silence, or appeared (under the lock): when to
        offer it our digest (:data:`RESUME_WAIT_S`)."""
        now = self.now()
        self._offered.pop(peer, None)  # (a digest sent it in the silence was lost)
        self._again = {p: t for p, t in self._again.items() if now - t <= RESUME_WAIT_S}
        self._again[peer] = now
        if len(self._again) >= 2:  # cut off from several: lead, offering to each at once
            for p in self._again:
                if self._deferred.pop(p, None) is not None or p == peer:
                    self._resumed.append(p)
            return
        wait = RESUME_WAIT_S if self.agent_id < peer else 2 * RESUME_WAIT_S
        self._deferred[peer] = now + wait

    def lost(self, peer: int, n: int) -> None:
        """``n`` broadcasts of ``peer`` never arrived (the transport found the gap): offer it
        our digest once this message is merged (:meth:`take_resumed`; or
        :data:`LOSS_EVERY_S` after the last such offer), so that what they carried is
        exchanged now and not when the random pick falls on it."""
        with self._lock:
            self.losses += n
            if peer in self._deferred or peer in self._resumed:
                return  # (an offer to it is due already)
            if len(self._loss_offered) > 4096:
                self._loss_offered.clear()  # (forged senders: forget, do not grow)
            now, last = self.now(), self._loss_offered.get(peer)
            if last is None or now - last >= LOSS_EVERY_S:
                self._resumed.append(peer)
                self._loss_offered[peer] = now
            else:
                self._deferred[peer] = self._loss_offered[peer] = last + LOSS_EVERY_S
        log.debug("graph %r: %d broadcasts of agent %d lost on the way", self.name, n, peer)

    def take_resumed(self) -> list[int]:
        """The peers heard again after a silence to offer our digest to now (see
        :meth:`heard`): each of several heard again at once, a single one if it did not
        offer first within the wait (:data:`RESUME_WAIT_S`)."""
        with self._lock:
            out, self._resumed = self._resumed, []
            if self._deferred:
                now = self.now()
                for peer, due in list(self._deferred.items()):
                    if due <= now:
                        del self._deferred[peer]
                        out.append(peer)
            if out and self._replays_awaited():  # (they go once the replays are in)
                self._after_replays.extend(p for p in out if p not in self._after_replays)
                return []
        return out

    def dispatch(self, msg: wire.Message, network: bool) -> None:
        """Handle a sync message (under the lock, after its entries were merged)."""
        kind = msg.kind
        if self._held_answers and (msg.ops or msg.groups):
            merged = {op_hash(op) for op in msg.ops}
            for ops in msg.groups or ():
                merged.update(op_hash(op) for op in ops)
            for _, _, have in self._held_answers.values():
                have |= merged
        if kind == wire.MsgKind.HELLO:
            self.on_hello(msg.sender, msg.nonce)
        elif kind == wire.MsgKind.HELLO_ACK:
            self.on_hello_ack(msg.sender, msg.nonce)
        elif kind == wire.MsgKind.DIGEST and msg.digest is not None:
            self.on_digest(msg.sender, msg.digest, msg.nonce, msg.offered)
        elif kind == wire.MsgKind.GRAVES and msg.report is not None:
            self.on_graves(msg.sender, msg.report)
        elif kind == wire.MsgKind.LEAVE:
            self.graves.leave(msg.sender)
        elif kind == wire.MsgKind.SUMMARY:
            if msg.answer is not None or msg.ops:
                self._arrived(msg.sender)
            self.on_summary(msg.sender, msg.ask, msg.answer, network)
        elif kind == wire.MsgKind.SYNC:
            self._arrived(msg.sender)
        elif kind == wire.MsgKind.REPLAY and msg.last:
            self._replay_ended(msg.sender)

    def _arrived(self, sender: int) -> None:
        """Entries (or an answer) of an exchange came from ``sender``: answers held for it go."""
        if self._awaiting.pop(sender, None) is not None and self._held_answers:
            self.release_answers()

    # --- graves ---------------------------------------------------------------------------

    def collect_graves(self) -> list[int]:
        """Collect the grave epochs every member holds alike, and report ours to every peer
        (dsr._graves); returns the epochs collected."""
        if self.caps is None:
            return []
        with self._lock:
            done = self.graves.collect(self.peers())
            hlc, epochs = self.graves.report()
            payload = wire.encode(
                wire.MsgKind.GRAVES,
                self.agent_id,
                self._registry,
                [hlc, [[e, x, n, done] for e, (x, n, done) in sorted(epochs.items())]],
            )
        self.bytes_sent["graves"] += len(payload) * len(self.peers())
        self.caps.transport.publish(payload)
        return done

    def leave(self) -> None:
        """Tell every peer this replica closes (it then no longer counts as a member, and
        holds no grave collection back: dsr._graves)."""
        if self.caps is not None:
            self.caps.transport.publish(
                wire.encode(wire.MsgKind.LEAVE, self.agent_id, self._registry, None)
            )

    def on_graves(self, sender: int, report: tuple[int, dict[int, tuple[int, int, bool]]]) -> None:
        """A peer's grave report (under the lock); only live peers count as reporting."""
        if sender in self.peers():
            self.graves.on_report(sender, report)

    def was_asked(self, peer: int) -> bool:
        """Whether we asked ``peer`` (or everyone) for entries within ASK_WINDOW_S."""
        since = self.now() - ASK_WINDOW_S
        return self.asked.get(peer, -1e18) >= since or self._asked_all >= since

    def on_digest(
        self,
        sender: int,
        digest: list[int],
        their_mark: int = 0,
        offered: dict[int, list[int] | None] | None = None,
    ) -> None:
        """Answer a peer's digest (under the lock): a snapshot to an empty replica, else a
        SUMMARY of the buckets that differ, each within this replica's scope of it and the
        scope the peer ``offered`` (:mod:`dsr._reconcile`); the buckets found equal are an
        agreement with the peer."""
        core = self._core
        mine = core.buckets
        if not any(digest) and any(mine):
            # an empty replica is joining: one columnar snapshot instead of 256 buckets
            self._reply(sender, self._snapshot, "snapshot")
            return
        if self._replays_awaited():  # answered once they are in (:data:`REPLAY_WAIT_S`)
            _put(self._digests_held, sender, (digest, their_mark, offered))
            return
        offered_at = self._offered.get(sender)
        if (
            self.agent_id < sender
            and offered_at is not None
            and self.now() - offered_at < CROSSED_S
        ):
            self.crossed += 1  # (it answers ours: one exchange for the pair)
            log.debug("graph %r: the digest of agent %d crossed ours", self.name, sender)
            return
        diff = [b for b in range(len(mine)) if mine[b] != digest[b]]
        self._deferred.pop(sender, None)  # (it offered first: this is the pair's exchange)
        if sender not in self.peers():
            self.replies_refused += 1
            self._core.refuse(f"reply: agent {sender} is not a live peer; no reply", "a digest")
            return
        self.agreements.record(sender, core.touched.mark(), diff)
        if not diff:  # (an empty summary: the peer learns that we agree)
            self._ask(sender, [], [], their_mark, [], None)
            return
        scopes = [self.agreements.scope(core, sender, b) for b in diff]
        wanted: list[wire.Scope] = [None if sc is None else (False, sc) for sc in scopes]
        if offered:
            for i, b in enumerate(diff):
                if b in offered:
                    wanted[i] = with_offered(core, b, scopes[i], offered[b])
        self._ask(sender, diff, wanted, their_mark, [], None)

    def _ask(
        self,
        peer: int,
        buckets: list[int],
        scopes: list[wire.Scope],
        mark: int | None,
        ops: list[Op],
        answer: tuple[int, bytes] | None,
    ) -> None:
        """Send ``peer`` a SUMMARY: the hashes of our entries in ``scopes`` of ``buckets`` (an
        ask, kept until its answer comes), with ``ops`` and ``answer`` to one of its asks."""
        spans: list[tuple[int, int]] = []
        hashes, _ = self.scan(buckets, scopes=scopes, spans=spans)
        whole = sum(1 for sc in scopes if sc is None or sc[0])
        self.scoped["whole"] += whole
        self.scoped["groups"] += len(scopes) - whole
        log.debug("graph %r: asking agent %d: %d buckets (%d whole), %d hashes, %d ops", self.name,
                  peer, len(buckets), whole, len(hashes), len(ops))  # fmt: skip
        self._nonce += 1
        ask = wire.Ask(self._nonce, mark, buckets, hashes, scopes)
        if self._answer(
            peer,
            wire.MsgKind.SUMMARY,
            lambda: [
                wire.encode_ask(ask),
                None if answer is None else list(answer),
                wire.encode_ops(ops, self._registry),
            ],
            "summary" if not ops and answer is None else "entries",
        ):
            if not buckets:
                return
            self.asked[peer] = self.now()  # the answer carries entries
            _put(self._awaiting, peer, self.now() + HOLD_S)
            _put(self._pending, (peer, ask.nonce), (ask, spans))

    def on_summary(
        self,
        sender: int,
        ask: wire.Ask | None,
        answer: tuple[int, bytes] | None,
        network: bool,
    ) -> None:
        """Answer a SUMMARY (under the lock, after its entries were merged).

        Its ``ask`` (a peer's hashes in some scopes of some buckets) is answered with this
        replica's entries in those scopes whose hashes it lacks and a bitmap of which of its
        hashes this replica holds; on the first summary of an exchange, with our own ask of
        what our scopes add to the peer's. Its ``answer`` (to an ask of ours) is followed by
        the entries its bitmap says the peer lacks. Entries changed meanwhile travel as deltas
        anyway."""
        if network and not self.was_asked(sender):
            self._core.refuse("unsolicited: a summary answering no digest of ours", "a summary")
            return
        log.debug("graph %r: a summary of agent %d: ask %s, answer %s", self.name, sender,
                  None if ask is None else (len(ask.buckets), len(ask.hashes)),
                  None if answer is None else answer[0])  # fmt: skip
        core = self._core
        ops: list[Op] = []
        lacked = False  # (the answer said the peer lacks some of ours: it awaits a reply)
        if answer is not None:
            pending = self._pending.pop((sender, answer[0]), None)
            got = None if pending is None else wire.unpack_bits(answer[1], len(pending[0].hashes))
            if pending is None and 0 < answer[0] <= self._nonce:
                # (a summary of ours answered already: the network repeated the answer, or
                # it came after the ask was given up; nothing to refuse, nothing to do)
                log.debug("graph %r: agent %d answered summary %d again; ignored", self.name,
                          sender, answer[0])  # fmt: skip
                return
            if pending is None or got is None:
                core.refuse("summary: an answer to no summary of ours; ignored", "a summary")
                return
            sent, spans = pending
            missing = {i for i, g in enumerate(got) if not g}
            lacked = bool(missing)
            if missing:  # (only the groups of what it lacks are read again)
                lacking = {sent.hashes[i] for i in missing}
                again, within = groups_of(core, sent.buckets, spans, len(sent.hashes), missing)
                ops += self.scan(again, lacking.__contains__, within)[1]
        if ask is not None and ask.mark is not None:  # it answers our digest of that mark
            self._offered.pop(sender, None)
            sent_mark = self._marks_sent.get(sender)
            if sent_mark is not None and ask.mark <= sent_mark:
                self.agreements.record(sender, ask.mark, ask.buckets)
            if not ask.buckets:  # (the peer found it its own)
                ask = None
        if ask is None:
            if ops or lacked:  # (none left: superseded since; it stops awaiting us)
                self._send_entries(sender, ops)
            return
        theirs = set(ask.hashes)
        held, mine = self.scan(ask.buckets, lambda h: h not in theirs, ask.scopes)
        ops += mine
        reply = self._bitmap(sender, ask, set(held))  # (None: held back)
        more: tuple[list[int], list[wire.Scope]] = ([], [])
        if ask.mark is not None:  # the first summary of an exchange: our scopes add to it
            scopes: list[wire.Scope] = (
                ask.scopes if ask.scopes is not None else [None] * len(ask.buckets)
            )
            more = counter_scopes(core, self.agreements, sender, ask.buckets, scopes)
        if more[0]:
            self._ask(sender, more[0], more[1], None, ops, reply)
            return
        if reply is None:  # (held back: our entries go now, the bitmap later)
            if ops:
                self._send_entries(sender, ops)
            self.asked[sender] = self.now()
            return
        log.debug("graph %r: answering agent %d: %d ops", self.name, sender, len(ops))
        self._answer(
            sender,
            wire.MsgKind.SUMMARY,
            lambda: [None, list(reply), wire.encode_ops(ops, self._registry)],
            "entries",
        )
        self.asked[sender] = self.now()  # (its answer may still carry entries)

    def _bitmap(self, peer: int, ask: wire.Ask, have: set[int]) -> tuple[int, bytes] | None:
        """The answer to ``peer``'s ``ask``: its nonce and a bitmap of which of its hashes we
        ``have``.
        None: held back, as we lack some while another peer is awaited
        (:meth:`release_answers` sends it, made anew, once that peer's entries came)."""
        bits = [h in have for h in ask.hashes]
        if all(bits):
            return ask.nonce, wire.pack_bits(bits)
        now = self.now()
        if (
            HOLD_S > 0
            and self.every is not None
            and peer not in self._held_answers
            and self._awaits_other(peer, now)
        ):
            _put(self._held_answers, peer, (ask, now + HOLD_S, have))
            return None
        _put(self._awaiting, peer, now + HOLD_S)
        return ask.nonce, wire.pack_bits(bits)

    def _awaits_other(self, peer: int, now: float) -> bool:
        """Whether an exchange with a peer other than ``peer`` may still bring us entries."""
        return any(p != peer and until > now for p, until in self._awaiting.items())

    def release_answers(self) -> None:
        """Send the answers held back (under the lock) whose peer waits for no other awaited
        exchange any more, or whose hold ran out; each bitmap made anew, with the entries
        merged since (one we merged and superseded: we hold a later one, which is as good)."""
        now = self.now()
        for peer, (ask, until, have) in list(self._held_answers.items()):
            if until > now and self._awaits_other(peer, now):
                continue
            del self._held_answers[peer]
            if peer not in self.peers():
                continue
            bits = [h in have for h in ask.hashes]
            if not all(bits):
                _put(self._awaiting, peer, now + HOLD_S)
            self._send_bitmap(peer, ask.nonce, wire.pack_bits(bits))

    def _send_bitmap(self, peer: int, nonce: int, bitmap: bytes) -> None:
        """An answer alone (one held back)."""
        answer = [nonce, bitmap]
        self._answer(peer, wire.MsgKind.SUMMARY, lambda: [None, answer, []], "summary")

    def _send_entries(self, peer: int, ops: list[Op]) -> None:
        """Entries alone (a SYNC), to a peer in an exchange with us."""
        self._answer(
            peer, wire.MsgKind.SYNC, lambda: [wire.encode_ops(ops, self._registry), None], "entries"
        )

    def _answer(self, peer: int, kind: wire.MsgKind, body: Callable[[], Any], what: str) -> bool:
        """:meth:`_reply` with a message of ``kind`` whose body is made only if it goes."""
        return self._reply(
            peer, lambda: wire.encode(kind, self.agent_id, self._registry, body()), what
        )

    def _reply(self, peer: int, make: Callable[[], bytes], what: str) -> bool:
        """Queue an anti-entropy reply to ``peer`` (``what``: its kind in :attr:`bytes_sent`):
        only to a live peer, and within its byte budget (so forged digests cannot turn
        replicas into an amplifier). False: refused."""
        if self.caps is None or peer not in self.peers():
            self.replies_refused += 1
            self._core.refuse(f"reply: agent {peer} is not a live peer; no reply", "a request")
            return False
        budget = self._budget(peer)
        if not budget.ready():
            self.replies_refused += 1
            self._core.refuse(f"reply: agent {peer} used its reply budget; no reply", "a request")
            return False
        payload = make()
        budget.spend(len(payload))
        self.bytes_sent[what] += len(payload)
        log.debug("graph %r: anti-entropy %s to agent %d, %d bytes", self.name, what, peer,
                  len(payload))  # fmt: skip
        self._reply_out(peer, payload)
        return True

    def _budget(self, peer: int) -> ByteBudget:
        budget = self._budgets.get(peer)
        if budget is None:
            if len(self._budgets) > 1024:
                self._budgets.clear()
            budget = self._budgets[peer] = ByteBudget(
                self.reply_bytes_per_s, self.reply_burst_bytes, self.now
            )
        return budget

    def scan(
        self,
        buckets: list[int],
        select: Callable[[int], bool] | None = None,
        scopes: list[wire.Scope] | None = None,
        spans: list[tuple[int, int]] | None = None,
    ) -> tuple[list[int], list[Op]]:
        """The digest hashes of every stored entry in ``scopes`` of ``buckets`` (None: whole)
        and the entries whose hash ``select`` picks (:func:`dsr._reconcile.scan`)."""
        return scan(self._core, buckets, scopes, select, spans)

    # --- joining --------------------------------------------------------------------------

    @property
    def ready(self) -> bool:
        """Joined: it knows the graph and reached the replicas it lists, or stands alone."""
        return not self.joining and (self.settled or self.caps is None or not self._core.is_empty())

    def join(self, timeout: float, reach: bool = True) -> int:
        """Bootstrap from a live replica (see :meth:`dsr.graph.Graph.join`)."""
        caps = self.caps
        if caps is None:
            raise DSRError(f"graph {self.name!r} has no transport to join through")
        t = caps.transport
        deadline = self.now() + timeout
        snaps = caps.snapshots
        if snaps is None:
            peers = sorted(t.peers())
            if not peers:
                raise JoinTimeout(f"no live replica of graph {self.name!r} to join")
            peer = self.rng.choice(peers)
            self.anti_entropy(peer)
            return int(peer)
        with self._lock:
            self.joining = True
            self.holding = True
            self._hello_nonce = self.rng.getrandbits(62) + 1
            self._acked = set()
        hello = wire.encode(wire.MsgKind.HELLO, self.agent_id, self._registry, self._hello_nonce)
        try:
            # Each round asks every live peer in turn, each for a short while at first and
            # twice as long every round: a peer that hangs (stopped, overloaded) costs a
            # fraction of the budget, and a large graph still gets the time it needs.
            per_try = JOIN_FIRST_TRY_S
            while True:
                left = deadline - self.now()
                peers = list(snaps.wait_for_peers(max(0.0, left)))
                if peers and reach:
                    t.publish(hello)  # the peers' answers gather while we fetch
                self.rng.shuffle(peers)
                for peer in peers:
                    left = deadline - self.now()
                    blob = snaps.fetch_snapshot(peer, max(0.05, min(left, per_try)))
                    if blob is not None:
                        self._receive(blob)
                        # ready means reachable: every replica the graph knows has heard
                        # from us the way our deltas go (HELLO, answered), before we write
                        if reach:
                            self._reach(deadline)
                        return int(peer)
                per_try = min(per_try * 2, 8.0)
                if self.now() >= deadline:
                    raise JoinTimeout(
                        f"no live replica of graph {self.name!r} answered within {timeout:g} s"
                        + (f" (agents {sorted(peers)} are still joining)" if peers else "")
                    )
                if peers:  # only joiners around: ask again shortly
                    self.sleep(min(0.05, max(0.0, deadline - self.now())))
        finally:
            self.joining = False
            self.settled = True
            self._release()

    def expected(self) -> set[int]:
        """The replicas this one must reach: the live peers, and every agent the graph lists
        (an agent node whose agent is gone is removed by the others' presence)."""
        core = self._core
        out = set(self.peers())
        for nid in core.by_type.get("agent", ()):
            if core.visible(nid):
                a = core.nattrs.get(nid, {}).get("agent_id")
                if a is not None and type(a.value) is int:
                    out.add(a.value)
        out.discard(self.agent_id)
        return out

    def on_hello(self, sender: int, nonce: int) -> None:
        """Answer a HELLO, within the sender's reply budget. Also to a replica without a
        presence token (an observer): the answer is no larger than the HELLO, so forged
        HELLOs gain nothing."""
        if self.caps is None:
            return
        budget = self._budget(sender)
        if budget.ready():
            payload = wire.encode(wire.MsgKind.HELLO_ACK, self.agent_id, self._registry, nonce)
            budget.spend(len(payload))
            self._reply_out(sender, payload)

    def on_hello_ack(self, sender: int, nonce: int) -> None:
        if self.joining and nonce == self._hello_nonce and sender in self.expected():
            self._acked.add(sender)
            self._reach_cv.notify_all()

    def hold(self, ops: list[Op]) -> None:
        """Keep a write made while joining (bounded: past MAX_HELD_OPS the oldest go, and
        anti-entropy carries them)."""
        self._held.append(ops)
        self._held_ops += len(ops)
        while self._held_ops > MAX_HELD_OPS and len(self._held) > 1:
            dropped = self._held.pop(0)
            self._held_ops -= len(dropped)
            if not self.dropped_held:
                log.warning(
                    "graph %r: over %d ops written while joining; the oldest leave by anti-entropy",
                    self.name,
                    MAX_HELD_OPS,
                )
            self.dropped_held += len(dropped)

    def _reach(self, deadline: float) -> None:
        """Say HELLO the way deltas go until every expected replica answered, or ``deadline``
        (the ones that did not are logged and kept in :attr:`unreached`)."""
        if self.caps is None:
            return
        t = self.caps.transport
        hello = wire.encode(wire.MsgKind.HELLO, self.agent_id, self._registry, self._hello_nonce)
        while True:
            with self._lock:
                missing = self.expected() - self._acked
            if not missing:
                self.unreached = frozenset()
                return
            left = deadline - self.now()
            if left <= 0:
                self.unreached = frozenset(missing)
                log.warning(
                    "graph %r: agents %s did not answer within the join timeout; "
                    "writes reach them by anti-entropy",
                    self.name,
                    sorted(missing),
                )
                return
            t.publish(hello)
            with self._reach_cv:
                self._reach_cv.wait(min(left, HELLO_EVERY_S))

    def _release(self) -> None:
        """Send what was written while joining, one update after the other."""
        with self._lock:
            self.holding = False
            held, self._held, self._held_ops = self._held, [], 0
        if self.caps is None:
            return
        t = self.caps.transport
        for i in range(0, len(held), 1000):
            t.publish(wire.encode_deltas(held[i : i + 1000], self.agent_id, self._registry))

    # --- snapshots for joiners ---------------------------------------------------------------

    def serve_snapshot(self) -> bytes | None:
        """A joiner's snapshot; None (not ready, or over the snapshot budget that all
        queriers share, so that repeated queries cannot make this replica an amplifier)."""
        if not self.ready or not self._snapshot_budget.ready():
            return None
        with self._lock:
            blob = self._snapshot()
        self._snapshot_budget.spend(len(blob))
        self.bytes_sent["snapshot"] += len(blob)
        return blob
