"""One replica of a DSR graph: the native API.

A :class:`Graph` holds a full replica. Writes apply locally at once and travel as deltas through
its :class:`~dsr.transport.Transport`; remote deltas merge in and fire the same change events as
local writes. Reads return immutable snapshots. All methods are thread-safe; callbacks run
outside the replica's lock, so a callback may read or write the graph.
"""

from __future__ import annotations

import gc
import hashlib
import logging
import random
import re
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import AbstractContextManager, contextmanager
from types import MappingProxyType
from typing import Any

import msgpack

from dsr import wire
from dsr._admit import DEFAULT_MAX_ATTR_BYTES, Refusals, attr_problem, cut
from dsr._core import Core
from dsr._graves import MIN_GRAVE_AGE_S
from dsr._ops import (
    KIND_A,
    KIND_B,
    KIND_E,
    KIND_G,
    KIND_N,
    EdgeAttrOp,
    EdgeOp,
    GraveOp,
    NodeAttrOp,
    NodeOp,
    Op,
    new_op,
)
from dsr._rttree import RTTree
from dsr._snapshot import bulk_load, encode_columns, ops_from_columns
from dsr.clock import (
    DEFAULT_MAX_CLOCK_DRIFT_S,
    MAX_AGENT_ID,
    HybridClock,
    WallClock,
    make_node_id,
    node_id_agent,
)
from dsr.errors import (
    AttributeTypeError,
    DSRError,
    DuplicateName,
    EdgeNotFound,
    MalformedMessage,
    NodeNotFound,
    RenameRefused,
    RTCycle,
)
from dsr.model import RT, Attribute, ChangeEvent, Edge, EdgeKey, EventKind, Node, NodeRef
from dsr.registry import Registry, default_registry
from dsr.rt import RTAPI
from dsr.rtmath import Array
from dsr.sync import MAX_HELD_OPS, REPLAY_S, Sync
from dsr.transport import Capabilities, LazyPublish, Transport
from dsr.values import ValueType, coerce, infer_type, to_wire

__all__ = ["Graph", "NodeRef", "Subscription"]

_ECHOED = (
    wire.MsgKind.DELTA,
    wire.MsgKind.DELTAS,
    wire.MsgKind.DIGEST,
    wire.MsgKind.HELLO,
    wire.MsgKind.HELLO_ACK,
    wire.MsgKind.REPLAY,
)
# Updates waiting for a busy transport (coalesced into one message when it gets to them): past
# this many ops, a writer waits for the transport (backpressure) for at most send_timeout.
MAX_QUEUED_OPS = MAX_HELD_OPS
# The pose history of an RT edge (rt.transform_at): the last few seconds, as tf2's buffer
# keeps 10 s, and at most this many poses (5 s of a 1 kHz writer fit).
DEFAULT_HISTORY_S = 5.0
DEFAULT_HISTORY_LEN = 8192
# A batch this large is encoded at once, so that an oversized one fails in the writer's call.
LARGE_BATCH_OPS = 100_000

log = logging.getLogger("dsr.graph")

Callback = Callable[[ChangeEvent], None]
_NO_ATTRS: Mapping[str, Attribute] = MappingProxyType({})


class Subscription:
    """Returned by :meth:`Graph.subscribe`; call :meth:`cancel` to stop receiving events."""

    def __init__(
        self,
        graph: Graph,
        callback: Callback,
        kinds: frozenset[EventKind] | None,
        per_update: bool = False,
    ):
        self._graph = graph
        self.callback = callback
        self.kinds = kinds
        self.per_update = per_update

    def cancel(self) -> None:
        self._graph._unsubscribe(self)  # noqa: SLF001 - a subscription belongs to its graph


class Graph:
    """A replica of the graph named ``name``, written to by agent ``agent_id``.

    ``transport`` connects it to the other replicas (None: a local graph). ``clock`` returns
    wall time in ns (inject a fake one in tests). Each RT edge keeps the poses of its last
    ``history_s`` seconds (by its writers' stamps; 0: no time bound), at most ``history`` of
    them, for ``rt.transform_at`` and the timestamped lookups; ``max_pending`` and
    ``max_pending_bytes`` bound the buffer of remote writes that wait for their node.
    ``max_clock_drift`` (s): remote stamps further ahead of this machine's clock are refused.
    ``max_attr_bytes``: the largest attribute value accepted (larger data goes through
    :mod:`dsr.zenoh.streams`). ``reply_bytes_per_s`` and ``reply_burst_bytes``: each peer's
    budget of anti-entropy replies (a reply is sent when the budget is not overdrawn, so one
    snapshot of any size always goes). ``monotonic`` and ``rng`` are the sync protocol's clock
    and random source (:mod:`dsr.sync`; seed one for a reproducible run). Graves (deleted node
    ids) are collected once every member holds them alike and they are ``grave_age`` s old
    (default: twice ``max_clock_drift``, at least MIN_GRAVE_AGE_S); a replica silent for
    ``member_ttl`` s stops counting as a member (:mod:`dsr._graves`). ``replay``: how long (s)
    this replica keeps its own writes to send again to a peer heard again after a silence
    (:mod:`dsr._replay`; default REPLAY_S, at most half ``max_clock_drift``; 0: none).
    """

    def __init__(
        self,
        agent_id: int,
        name: str = "world",
        *,
        transport: Transport | None = None,
        registry: Registry | None = None,
        clock: WallClock | None = None,
        history: int = DEFAULT_HISTORY_LEN,
        history_s: float = DEFAULT_HISTORY_S,
        max_pending: int = 100_000,
        max_pending_bytes: int = 64 << 20,
        max_clock_drift: float = DEFAULT_MAX_CLOCK_DRIFT_S,
        grave_age: float | None = None,
        member_ttl: float = 3600.0,
        max_attr_bytes: int = DEFAULT_MAX_ATTR_BYTES,
        reply_bytes_per_s: float = 1 << 20,
        reply_burst_bytes: int = 8 << 20,
        replay: float | None = None,
        monotonic: Callable[[], float] = time.monotonic,
        rng: random.Random | None = None,
    ) -> None:
        if type(agent_id) is not int or not 0 <= agent_id <= MAX_AGENT_ID:
            raise DSRError(f"agent_id must be an int in [0, {MAX_AGENT_ID}], got {agent_id!r}")
        if not isinstance(name, str) or not name:
            raise DSRError(f"a graph name is a non-empty string, got {name!r}")
        if type(history) is not int or history < 1:
            raise DSRError(f"history must be an int >= 1, got {history!r}")
        if isinstance(history_s, bool) or not (
            isinstance(history_s, int | float) and 0 <= history_s < float("inf")
        ):
            raise DSRError(f"history_s must be a number of seconds >= 0, got {history_s!r}")
        if replay is not None and not (isinstance(replay, int | float) and replay >= 0):
            raise DSRError(f"replay must be a number of seconds >= 0, got {replay!r}")
        if type(max_attr_bytes) is not int or max_attr_bytes < 1:
            raise DSRError(f"max_attr_bytes must be a positive int, got {max_attr_bytes!r}")
        self.agent_id = agent_id
        self.name = name
        self.registry = registry.copy() if registry is not None else default_registry()
        self.clock = HybridClock(
            agent_id, clock if clock is not None else time.time_ns, max_clock_drift
        )
        self.max_attr_bytes = max_attr_bytes
        self._core = Core(
            agent_id,
            self.registry,
            history,
            max_pending,
            max_pending_bytes=max_pending_bytes,
            max_attr_bytes=max_attr_bytes,
            graph_name=name,
            history_age_ns=int(history_s * 1e9),
        )
        self._malformed_log = Refusals()
        self._floor = 0  # deltas stamped before this are stale (set per received batch)
        self._lock = threading.RLock()
        self._depth = 0
        self._outbox: list[Op] = []
        self._replies: list[tuple[int | None, bytes]] = []
        self._subs: list[Subscription] = []
        self._per_update = False  # a subscription wants remote updates applied one at a time
        self._next_counter = 1
        self.malformed = 0
        self.rt = RTAPI(_RTAccess(self))
        self.transport = transport
        # the transport's capabilities, found once
        self.caps = Capabilities.of(transport) if transport is not None else None
        self._sync = Sync(
            agent_id=agent_id,
            name=name,
            core=self._core,
            registry=self.registry,
            lock=self._lock,
            caps=self.caps,
            reply=self._queue_reply,
            receive=self.receive,
            snapshot=self._snapshot_locked,
            flush=self._flush,
            reply_bytes_per_s=reply_bytes_per_s,
            reply_burst_bytes=reply_burst_bytes,
            grave_age_s=max(MIN_GRAVE_AGE_S, 2 * max_clock_drift)
            if grave_age is None
            else grave_age,
            member_ttl_s=member_ttl,
            replay_s=min(REPLAY_S, max_clock_drift / 2) if replay is None else replay,
            hlc_now=self.clock.peek,
            now=monotonic,
            rng=rng,
        )
        # Deltas wait here while a transport that can coalesce them (LazyPublish) is busy.
        self._lazy: LazyPublish | None = self.caps.lazy if self.caps is not None else None
        self._queued: list[list[Op]] = []
        self._queued_ops = 0
        self._queued_lock = threading.Lock()
        self._queued_cv = threading.Condition(self._queued_lock)  # waits for the transport
        self._dropped_queued = 0
        if self.caps is not None:
            self.caps.transport.open(agent_id, self._from_network)
            if self.caps.batch is not None:
                self.caps.batch.set_batch_handler(self._many_from_network)
            if self.caps.losses is not None:
                self.caps.losses.set_loss_handler(self._sync.lost)
            if self.caps.snapshots is not None:
                self.caps.snapshots.serve_snapshots(self._sync.serve_snapshot)

    @property
    def sync(self) -> Sync:
        """This replica's sync protocol (anti-entropy, joining, snapshot serving)."""
        return self._sync

    @property
    def dropped_out(self) -> int:
        """Ops that left by anti-entropy instead of a delta: dropped while the transport took
        nothing for its send timeout, or past the bound of writes held while joining."""
        return self._dropped_queued + self._sync.dropped_held

    @property
    def replies_refused(self) -> int:
        return self._sync.replies_refused

    @property
    def unreached(self) -> frozenset[int]:
        """The peers the last join could not reach."""
        return self._sync.unreached

    def _queue_reply(self, peer: int | None, payload: bytes) -> None:
        self._replies.append((peer, payload))

    # --- write plumbing -----------------------------------------------------------------------

    @contextmanager
    def batch(self) -> Iterator[Graph]:
        """Group writes: they apply at once locally and leave as one delta at the end."""
        with self._lock:
            self._depth += 1
            try:
                yield self
            finally:
                self._depth -= 1
        if self._depth == 0:
            self._flush()

    def _commit(self, ops: list[Op]) -> None:
        core = self._core
        for op in ops:
            if op[0] not in (KIND_A, KIND_B):  # (attribute writes were checked as they were made)
                problem = core.problem(op, local=True)
                if problem is not None:
                    raise DSRError(problem.split(": ", 1)[1])
        for op in ops:
            core.merge(op, local=True)
        if self.transport is not None:
            self._outbox.extend(ops)
            self._sync.replay.add(ops)

    def _flush(self) -> None:
        with self._lock:
            if self._depth:
                return
            out, self._outbox = self._outbox, []
            replies, self._replies = self._replies, []
            core = self._core
            core.end_update()
            events = core.events
            core.events = []
            core.event_mark = 0
            if out and self._sync.holding:
                self._sync.hold(out)
                out = []
        t = self.transport
        if t is not None:
            if out:
                if self._lazy is not None and len(out) < LARGE_BATCH_OPS:
                    self._queue_delta(out, self._lazy.publish_lazy)
                else:  # (anything queued before it is already in the transport's queue)
                    t.publish(wire.encode_deltas([out], self.agent_id, self.registry))
            for peer, payload in replies:
                if peer is None:
                    t.publish(payload)
                else:
                    t.send(peer, payload)
            for peer in self._sync.take_resumed():
                if peer in self._sync.peers():
                    self._sync.anti_entropy(peer, offer=True)  # heard again after a silence
        if events:
            self._dispatch(events)

    def _queue_delta(
        self, ops: list[Op], lazy: Callable[[Callable[[], bytes | None]], None]
    ) -> None:
        """Hand one update to the transport. While it is busy, updates gather here and leave
        as one message when it gets to them (one lazy call per gathering)."""
        with self._queued_lock:
            first = not self._queued
            self._queued.append(ops)
            self._queued_ops += len(ops)
            if not first and self._queued_ops > MAX_QUEUED_OPS:
                timeout = self._lazy.send_timeout if self._lazy is not None else 1.0
                if not self._queued_cv.wait_for(
                    lambda: self._queued_ops <= MAX_QUEUED_OPS, timeout
                ):
                    n, self._queued, self._queued_ops = self._queued_ops, [], 0
                    self._dropped_queued += n
                    log.warning(
                        "graph %r: the transport took nothing for %.1f s; dropped %d "
                        "queued ops (anti-entropy repairs them)",
                        self.name,
                        timeout,
                        n,
                    )
                    return
        if first:
            lazy(self._take_deltas)

    def _take_deltas(self) -> bytes | None:
        """The queued updates as one message (None if another call took them)."""
        with self._queued_lock:
            groups, self._queued, self._queued_ops = self._queued, [], 0
            self._queued_cv.notify_all()
        if not groups:
            return None
        return wire.encode_deltas(groups, self.agent_id, self.registry)

    # --- events -------------------------------------------------------------------------------

    def subscribe(
        self,
        callback: Callback,
        kinds: set[EventKind] | frozenset[EventKind] | None = None,
        *,
        per_update: bool = False,
    ) -> Subscription:
        """Call ``callback(event)`` for every visible change (``kinds``: a filter).

        Every event carries the values its update wrote (:class:`~dsr.model.ChangeEvent`).
        Updates that arrive coalesced are merged together and their events fire afterwards,
        so a callback that *reads the graph* sees the bundle's last state. ``per_update=True``
        makes the replica apply remote updates one at a time and fire the events of each
        before merging the next: reads in the callback then see the graph exactly as the
        event's update left it (what pydsr's signals do). It costs a lock round and a dispatch
        per update instead of per bundle, for every subscriber, while such a subscription
        exists.
        """
        sub = Subscription(self, callback, frozenset(kinds) if kinds else None, per_update)
        with self._lock:
            self._subs = [*self._subs, sub]
            self._core.want_events = True
            self._per_update = any(s.per_update for s in self._subs)
        return sub

    def _unsubscribe(self, sub: Subscription) -> None:
        with self._lock:
            self._subs = [s for s in self._subs if s is not sub]
            self._core.want_events = bool(self._subs)
            self._per_update = any(s.per_update for s in self._subs)

    def _dispatch(self, events: list[ChangeEvent]) -> None:
        subs = self._subs
        for ev in events:
            for s in subs:
                if s.kinds is None or ev.kind in s.kinds:
                    try:
                        s.callback(ev)
                    except Exception:
                        log.exception("change callback %r failed on %s", s.callback, ev.kind)

    # --- helpers ------------------------------------------------------------------------------

    def _resolve(self, ref: NodeRef) -> int:
        core = self._core
        if isinstance(ref, str):
            nid = core.owner.get(ref)
            if nid is None:
                raise NodeNotFound(f"no node named {ref!r} in graph {self.name!r}")
            return nid
        if isinstance(ref, bool) or not isinstance(ref, int):
            raise NodeNotFound(f"a node is named by id (int) or name (str), got {ref!r}")
        if not core.visible(ref):
            raise NodeNotFound(f"no node with id {ref} in graph {self.name!r}")
        return ref

    def _value(
        self, name: str, value: Any, vtype: ValueType | int | None, current: Attribute | None
    ) -> Any:
        """The type and canonical value of a write: the registered type; else the one asked
        for; else the type the element's attribute has now, if the value fits it (an int
        into a float attribute); else the value's own. An unregistered type is the write's
        own: it travels with the value and the later write wins, type and all."""
        registered = self.registry.attribute_types.get(name)
        if vtype is not None:
            vt = ValueType(vtype)
            if registered is not None and registered != vt:
                raise AttributeTypeError(
                    f"attribute {name!r} is registered as {registered.name}, not {vt.name}"
                )
        elif registered is not None:
            vt = registered
        else:
            vt = infer_type(value)
            if current is not None and current.value is not None and current.type is not vt:
                try:
                    return current.type, coerce(current.type, value, "")
                except AttributeTypeError:
                    pass  # another kind of value: it takes its own type
        try:
            v = coerce(vt, value, "")  # the name goes in only on error: this is the hot path
        except AttributeTypeError as exc:
            raise AttributeTypeError(f"attribute {name!r}{exc}") from None
        return vt, v

    def _attr_ops(
        self,
        kind: int,
        elem: Any,
        attrs: Mapping[str, Any],
        hlc: int,
        types: Mapping[str, ValueType | int] | None = None,
        timestamp: int | None = None,
    ) -> list[Op]:
        ops: list[Op] = []
        cls: type[NodeAttrOp | EdgeAttrOp] = NodeAttrOp if kind == KIND_A else EdgeAttrOp
        ts = hlc if timestamp is None else timestamp
        agent = self.agent_id
        core = self._core
        reg = self.registry
        table = core.nattrs if kind == KIND_A else core.eattrs
        current = table.get(elem)
        try:
            for name, value in attrs.items():
                if not isinstance(name, str) or not name or len(name) > 1024:
                    raise AttributeTypeError(
                        f"attribute names are non-empty strings of at most 1024 characters, "
                        f"got {cut(name)}"
                    )
                vt, v = self._value(
                    name,
                    value,
                    types.get(name) if types else None,
                    current.get(name) if current else None,
                )
                a = new_op(Attribute, (v, vt, ts, agent, hlc))
                problem = attr_problem(reg, name, a, self.max_attr_bytes)
                if problem is not None:
                    raise AttributeTypeError(problem.split(": ", 1)[1])
                ops.append(new_op(cls, (kind, elem, name, a)))
        except AttributeTypeError as exc:
            raise AttributeTypeError(f"{self._describe(kind, elem)}: {exc}") from None
        return ops

    def _describe(self, kind: int, elem: Any) -> str:
        if kind == KIND_A:
            rec = self._core.nodes.get(elem)
            return f"node {rec.name if rec else elem!r}"
        return f"edge {elem[0]} -[{elem[2]}]-> {elem[1]}"

    def _new_id(self) -> int:
        core = self._core
        while True:
            nid = make_node_id(self.agent_id, self._next_counter)
            self._next_counter += 1
            if nid not in core.nodes and nid not in core.graves:
                return nid

    def new_node_id(self, avoiding: Iterable[int] = ()) -> int:
        """A node id of this agent that no node of this replica uses, nor any of ``avoiding``
        (ids about to be inserted, a world file's)."""
        with self._lock:
            for nid in avoiding:
                self._note_id(nid)
            return self._new_id()

    def _note_id(self, nid: int) -> None:
        if node_id_agent(nid) == self.agent_id:
            self._next_counter = max(self._next_counter, (nid & 0xFFFFFFFF) + 1)

    # --- nodes --------------------------------------------------------------------------------

    def insert_node(
        self,
        type: str,
        name: str | None = None,
        attrs: Mapping[str, Any] | None = None,
        *,
        id: int | None = None,
        attr_types: Mapping[str, ValueType | int] | None = None,
    ) -> int:
        """Insert a node and return its id (generated unless ``id`` is given).

        Raises UnknownType, DuplicateName, or DSRError for an id already used.
        """
        self.registry.check_node_type(type)
        with self.batch():
            core = self._core
            if id is None:
                nid = self._new_id()
            else:
                if type_ok := isinstance(id, int) and not isinstance(id, bool):
                    type_ok = 0 <= id < 1 << 64
                if not type_ok:
                    raise DSRError(f"a node id is an unsigned 64-bit int, got {id!r}")
                if id in core.nodes or id in core.graves:
                    raise DSRError(f"node id {id} is already used in graph {self.name!r}")
                nid = id
                self._note_id(nid)
            if name is None or name == "":
                name = f"{type}_{nid}"
            if not isinstance(name, str) or len(name) > 1024:
                raise DSRError(
                    f"a node name is a string of at most 1024 characters, got {cut(name)}"
                )
            if name in core.owner:
                raise DuplicateName(f"a node named {name!r} already exists (id {core.owner[name]})")
            hlc, _ = self.clock.now()
            ops: list[Op] = [NodeOp(KIND_N, nid, name, type, self.agent_id, hlc, self.agent_id)]
            ops += self._attr_ops(KIND_A, nid, attrs or {}, hlc, attr_types)
            self._commit(ops)
            return nid

    def update_node(
        self,
        ref: NodeRef,
        attrs: Mapping[str, Any],
        *,
        attr_types: Mapping[str, ValueType | int] | None = None,
        timestamp: int | None = None,
    ) -> None:
        """Write several attributes of a node under one stamp."""
        with self._lock:  # the hot path of every agent: batch() inlined
            self._depth += 1
            try:
                nid = self._resolve(ref)
                hlc, _ = self.clock.now()
                ops = self._attr_ops(KIND_A, nid, attrs, hlc, attr_types, timestamp)
                lazy = self._lazy
                if lazy is not None and self._depth == 1 and not self._outbox and not self._queued:
                    # A write of its own with nothing waiting before it: out first, merged
                    # after, so no remote reader waits for our merge. (Under the lock: local
                    # writers stay in order. A fresh local stamp always wins the merge.)
                    self._queue_delta(ops, lazy.publish_lazy)
                    core = self._core
                    for op in ops:
                        core.merge(op, local=True)
                    self._sync.replay.add(ops)
                else:
                    self._commit(ops)
            finally:
                self._depth -= 1
        if not self._depth:
            self._flush()

    def set_attr(
        self,
        ref: NodeRef,
        name: str,
        value: Any,
        *,
        type: ValueType | int | None = None,
        timestamp: int | None = None,
    ) -> None:
        """Write one node attribute (``type`` only matters for a name not yet registered)."""
        self.update_node(
            ref, {name: value}, attr_types={name: type} if type else None, timestamp=timestamp
        )

    def delete_attr(self, ref: NodeRef, name: str) -> bool:
        """Delete a node attribute; False if it was not set."""
        with self.batch():
            nid = self._resolve(ref)
            old = self._core.nattrs.get(nid, {}).get(name)
            if old is None or old.value is None:
                return False
            hlc, _ = self.clock.now()
            self._commit(
                [NodeAttrOp(KIND_A, nid, name, Attribute(None, old.type, hlc, self.agent_id, hlc))]
            )
            return True

    def delete_node(self, ref: NodeRef) -> None:
        """Delete a node, its attributes and every edge into or out of it, on every replica."""
        with self.batch():
            nid = self._resolve(ref)
            hlc, _ = self.clock.now()
            self._commit([GraveOp(KIND_G, nid, hlc, self.agent_id)])

    def rename_node(self, ref: NodeRef, new_name: str) -> None:
        """Always refused: names and types are identities in CORTEX."""
        raise RenameRefused(
            f"node {ref!r} cannot be renamed to {new_name!r}: delete it and insert a new node"
        )

    def _node(self, nid: int) -> Node:
        rec = self._core.nodes[nid]
        attrs = self._core.nattrs.get(nid)
        live = {k: a for k, a in attrs.items() if a.value is not None} if attrs else {}
        return Node(nid, rec.name, rec.type, rec.creator, MappingProxyType(live))

    def get_node(self, ref: NodeRef) -> Node:
        """A snapshot of the node; NodeNotFound if absent."""
        with self._lock:
            return self._node(self._resolve(ref))

    def find_node(self, ref: NodeRef) -> Node | None:
        """Like :meth:`get_node`, None if absent."""
        try:
            return self.get_node(ref)
        except NodeNotFound:
            return None

    def has_node(self, ref: NodeRef) -> bool:
        return self.find_node(ref) is not None

    def get_attr(self, ref: NodeRef, name: str, default: Any = ...) -> Any:
        """A node attribute's value; KeyError-like DSR error if absent and no default."""
        with self._lock:
            nid = self._resolve(ref)
            a = self._core.nattrs.get(nid, {}).get(name)
            if a is None or a.value is None:
                if default is ...:
                    raise DSRError(f"node {ref!r} has no attribute {name!r}")
                return default
            return a.value

    def id_of(self, name: str) -> int | None:
        return self._core.owner.get(name)

    def name_of(self, nid: int) -> str | None:
        with self._lock:
            return self._core.nodes[nid].name if self._core.visible(nid) else None

    def nodes(self, type: str | None = None) -> list[Node]:
        """Snapshots of every node (of one type), in id order."""
        with self._lock:
            core = self._core
            ids = core.by_type.get(type, set()) if type is not None else core.nodes.keys()
            return [self._node(i) for i in sorted(ids) if core.visible(i)]

    def __len__(self) -> int:
        return len(self._core.owner)

    def __contains__(self, ref: object) -> bool:
        return isinstance(ref, int | str) and self.has_node(ref)

    # --- edges --------------------------------------------------------------------------------

    def insert_or_assign_edge(
        self,
        fr: NodeRef,
        to: NodeRef,
        type: str,
        attrs: Mapping[str, Any] | None = None,
        *,
        attr_types: Mapping[str, ValueType | int] | None = None,
        timestamp: int | None = None,
    ) -> EdgeKey:
        """Insert the edge, or write its attributes if it exists. Both ends must exist."""
        self.registry.check_edge_type(type)
        with self.batch():
            key = (self._resolve(fr), self._resolve(to), type)
            if key[0] == key[1] and type == RT:
                raise RTCycle(f"an RT edge cannot go from node {key[0]} to itself")
            if type == RT:
                self.rt.check_no_cycle(key[0], key[1])
            hlc, _ = self.clock.now()
            rec = self._core.edges.get(key)
            ops: list[Op] = []
            if rec is None or not rec.alive:
                ops.append(EdgeOp(KIND_E, key, True, hlc, self.agent_id))
            ops += self._attr_ops(KIND_B, key, attrs or {}, hlc, attr_types, timestamp)
            self._commit(ops)
            return key

    def delete_edge(self, fr: NodeRef, to: NodeRef, type: str) -> bool:
        """Delete an edge; False if it does not exist."""
        with self.batch():
            try:
                key = (self._resolve(fr), self._resolve(to), type)
            except NodeNotFound:
                return False
            rec = self._core.edges.get(key)
            if rec is None or not rec.alive:
                return False
            hlc, _ = self.clock.now()
            self._commit([EdgeOp(KIND_E, key, False, hlc, self.agent_id)])
            return True

    def delete_edge_attr(self, fr: NodeRef, to: NodeRef, type: str, name: str) -> bool:
        with self.batch():
            key = (self._resolve(fr), self._resolve(to), type)
            old = self._core.eattrs.get(key, {}).get(name)
            if old is None or old.value is None or not self._core.edge_visible(key):
                return False
            hlc, _ = self.clock.now()
            self._commit(
                [EdgeAttrOp(KIND_B, key, name, Attribute(None, old.type, hlc, self.agent_id, hlc))]
            )
            return True

    def _edge(self, key: EdgeKey) -> Edge:
        attrs = self._core.eattrs.get(key)
        live = {k: a for k, a in attrs.items() if a.value is not None} if attrs else {}
        return Edge(key[0], key[1], key[2], MappingProxyType(live))

    def get_edge(self, fr: NodeRef, to: NodeRef, type: str) -> Edge:
        """A snapshot of the edge; EdgeNotFound if absent."""
        with self._lock:
            try:
                key = (self._resolve(fr), self._resolve(to), type)
            except NodeNotFound as exc:
                raise EdgeNotFound(f"no edge {fr!r} -[{type}]-> {to!r}: {exc}") from None
            if not self._core.edge_visible(key):
                raise EdgeNotFound(f"no edge {fr!r} -[{type}]-> {to!r} in graph {self.name!r}")
            return self._edge(key)

    def find_edge(self, fr: NodeRef, to: NodeRef, type: str) -> Edge | None:
        try:
            return self.get_edge(fr, to, type)
        except EdgeNotFound:
            return None

    def edges(self, type: str | None = None) -> list[Edge]:
        """Every visible edge (of one type), sorted by key."""
        with self._lock:
            core = self._core
            if type is not None:
                keys: Any = core.edges_by_type.get(type, ())
            else:
                keys = [k for k, r in core.edges.items() if r.alive]
            return [self._edge(k) for k in sorted(keys) if core.edge_visible(k)]

    def out_edges(self, ref: NodeRef, type: str | None = None) -> list[Edge]:
        with self._lock:
            nid = self._resolve(ref)
            keys = self._core.out_keys.get(nid, ())
            return [
                self._edge(k)
                for k in sorted(keys)
                if (type is None or k[2] == type) and self._core.edge_visible(k)
            ]

    def in_edges(self, ref: NodeRef, type: str | None = None) -> list[Edge]:
        with self._lock:
            nid = self._resolve(ref)
            keys = self._core.in_keys.get(nid, ())
            return [
                self._edge(k)
                for k in sorted(keys)
                if (type is None or k[2] == type) and self._core.edge_visible(k)
            ]

    # --- replication --------------------------------------------------------------------------

    def receive(self, payload: bytes) -> None:
        """Merge a message from another replica, handed over by the caller (a snapshot it
        fetched, say); a malformed one is logged and dropped, and every entry is checked."""
        self.receive_many((payload,))

    def _from_network(self, payload: bytes) -> None:
        self.receive_many((payload,), network=True)

    def _many_from_network(self, payloads: Sequence[bytes]) -> None:
        self.receive_many(payloads, network=True)

    def receive_many(self, payloads: Sequence[bytes], *, network: bool = False) -> None:
        """Merge several messages under one lock, then fire their events (a transport's batch).

        ``network``: they came from the transport, so relayed entries (anti-entropy, snapshots)
        are taken only from a peer this replica asked, and their senders are heard before any
        is merged (:meth:`dsr.sync.Sync.heard`: a replay of ours due to one of them leaves
        first)."""
        big = (len(payloads[0]) if len(payloads) == 1 else sum(len(p) for p in payloads)) > 1 << 20
        if big:  # a snapshot allocates ~10^5 objects, none cyclic: spare the collector's passes
            gc_was_enabled = gc.isenabled()
            gc.disable()
        try:
            msgs = self._decoded(payloads)
            if not msgs:
                return
            # (how long a replay's merge took, against this thread's CPU: CORTEX_DEBUG_SYNC)
            timed = log.isEnabledFor(logging.DEBUG) and any(
                m.kind == wire.MsgKind.REPLAY for m in msgs
            )
            t0, c0 = (time.monotonic(), time.thread_time()) if timed else (0.0, 0.0)
            self._merge_received(msgs, network)
            if timed:
                log.debug(
                    "graph %r: merged %d messages with replays (%d bytes) in %.1f ms, %.1f ms "
                    "of this thread's CPU",
                    self.name,
                    len(msgs),
                    sum(map(len, payloads)),
                    (time.monotonic() - t0) * 1e3,
                    (time.thread_time() - c0) * 1e3,
                )
        finally:
            if big and gc_was_enabled:
                gc.enable()

    def _decoded(self, payloads: Sequence[bytes]) -> list[wire.Message]:
        """The messages of ``payloads``; a malformed one is counted and logged, one of ours
        dropped."""
        msgs = []
        for payload in payloads:
            try:
                msg = wire.decode(payload, self.registry)
            except MalformedMessage as exc:
                self.malformed += 1
                self._malformed_log.refuse(
                    self.name, None, f"malformed ({_shape(exc)}): {exc}", "a message"
                )
                continue
            if msg.sender == self.agent_id and msg.kind in _ECHOED:
                # no transport echoes ours: another process runs with our id (a
                # misconfiguration); ignored, so that we never answer ourselves
                continue
            msgs.append(msg)
        return msgs

    def _merge_received(self, msgs: list[wire.Message], network: bool) -> None:
        """Merge ``msgs`` (see :meth:`receive_many`) and fire their events."""
        core = self._core
        if network:
            with self._lock:
                for msg in msgs:
                    self._sync.heard(msg.sender, msg.kind)
                replying = bool(self._replies)
            if replying:
                self._flush()
        with self._lock:
            self._floor, core.horizon = self.clock.bounds()
            if not self._per_update:
                self._depth += 1
                try:
                    for msg in msgs:
                        core.sender = msg.sender
                        self._apply_remote(msg, network)
                finally:
                    self._depth -= 1
        if self._per_update:
            for msg in msgs:
                self._apply_stepwise(msg, network)
        else:
            self._flush()

    def _apply_stepwise(self, msg: wire.Message, network: bool) -> None:
        """Merge ``msg`` one update at a time, firing each update's events before the next."""
        core = self._core
        groups = msg.groups if msg.kind == wire.MsgKind.DELTAS else None
        for group in groups if groups is not None else [None]:
            with self._lock:
                self._depth += 1
                try:
                    core.sender = msg.sender
                    if group is None:
                        self._apply_remote(msg, network)
                    else:
                        self._merge_delta(group, msg.sender)
                        self.clock.observe(core.max_hlc, core.horizon)
                finally:
                    self._depth -= 1
            self._flush()

    def _merge_delta(self, ops: list[Op], sender: int) -> None:
        """Merge one update of a delta. A delta is a fresh write of its sender's own: an op
        another agent wrote, or one stamped further back than the clock drift allows, is
        refused (older entries arrive only by anti-entropy, from a peer that was asked)."""
        core = self._core
        floor = self._floor
        core.event_mark = len(core.events)  # one event per element per update
        o: Any  # (an op's stamp read by position: every remote write comes here)
        for o in ops:
            if o[0] in (KIND_A, KIND_B):
                a = o[3]
                hlc, writer = a.hlc, a.agent_id
            else:
                hlc, writer = o[-2], o[-1]
            if writer != sender or hlc < floor:
                core.refuse(_delta_problem(writer, hlc, sender, floor))
                continue
            if o[0] == KIND_N:
                self._note_id(o[1])
            core.merge(o)
        core.end_update()

    def _apply_remote(self, msg: wire.Message, network: bool) -> None:
        core = self._core
        kind = msg.kind
        if kind == wire.MsgKind.DELTA or kind == wire.MsgKind.DELTAS or kind == wire.MsgKind.REPLAY:
            # (a replay: the sender's own writes again, each checked as a delta's are)
            for group in msg.groups if msg.groups is not None else [msg.ops]:
                self._merge_delta(group, msg.sender)  # coalesced: one update after the other
        elif msg.ops or msg.columns is not None:
            core.event_mark = len(core.events)
            # entries relayed by anti-entropy or a snapshot: only from a peer we asked
            if network and not self._sync.was_asked(msg.sender):
                core.refuse(f"unsolicited: a {kind.name} with entries that nobody asked for")
            elif msg.columns is not None:
                for nid in msg.columns["n_id"]:
                    self._note_id(nid)
                if core.is_empty():
                    bulk_load(core, msg.columns)
                else:
                    for op in ops_from_columns(msg.columns):
                        core.merge(op)
            else:
                for op in msg.ops:
                    if op.kind == KIND_N:
                        self._note_id(op.id)  # type: ignore[union-attr]  # (a NodeOp)
                    core.merge(op)
            core.end_update()
        self.clock.observe(core.max_hlc, core.horizon)
        self._sync.dispatch(msg, network)

    def anti_entropy(self, peer: int | None = None) -> None:
        """Offer this replica's digest to ``peer`` (or every peer); differences are exchanged."""
        self._sync.anti_entropy(peer)

    def join(self, timeout: float = 5.0, reach: bool = True) -> int:
        """Bootstrap from a live replica: wait up to ``timeout`` s for one, fetch its graph.

        Returns the agent id of the replica it joined from; raises JoinTimeout if none
        answered (the replica then stands on its own and serves joiners itself). A replica
        that is itself still joining does not answer, so agents started together never
        bootstrap from each other's empty graphs. On a transport without snapshot exchange
        (the hub), sends a digest instead (the reply arrives with the next delivery).

        Ready means reachable: once it has the graph, the replica says HELLO the way its
        deltas go until every live peer and every agent the graph lists has answered (or
        ``timeout`` runs out: those are logged and left in :attr:`unreached`). Writes made
        while it joins are held and leave when it returns, so none waits for anti-entropy.
        ``reach=False`` skips the HELLOs, for a replica that only reads (an inspector, or one
        whose certificate may not write).
        """
        return self._sync.join(timeout, reach)

    @property
    def ready(self) -> bool:
        """Whether this replica has joined (it knows the graph and reached the replicas it
        lists, or stands alone), so it answers joiners; its writes reach every peer."""
        return self._sync.ready

    def start_anti_entropy(self, every: float = 1.0) -> None:
        """Offer the digest to one random live peer every ``every`` s (a transport with a
        :class:`~dsr.transport.Scheduler`)."""
        self._sync.start_anti_entropy(every)

    def snapshot(self) -> bytes:
        """The whole replicated state as one message (what a joiner applies)."""
        with self._lock:
            return self._snapshot_locked()

    def _snapshot_locked(self) -> bytes:
        body = encode_columns(self._core, self.registry)
        return wire.encode(wire.MsgKind.SNAPSHOT, self.agent_id, self.registry, body)

    def bucket_digest(self) -> list[int]:
        with self._lock:
            return list(self._core.buckets)

    def state_digest(self) -> str:
        """A canonical hash of the visible graph: equal on replicas that hold the same graph."""
        with self._lock:
            core = self._core
            nodes = []
            for nid in sorted(core.nodes):
                if not core.visible(nid):
                    continue
                rec = core.nodes[nid]
                attrs = _attrs_canon(core.nattrs.get(nid))
                nodes.append([nid, rec.name, rec.type, rec.creator, attrs])
            edges = []
            for key in sorted(k for k, r in core.edges.items() if r.alive):
                if core.edge_visible(key):
                    edges.append([*key, _attrs_canon(core.eattrs.get(key))])
            blob = msgpack.packb([nodes, edges], use_bin_type=True)
            return hashlib.sha256(blob).hexdigest()

    def stats(self) -> dict[str, int]:
        core = self._core
        return {
            "nodes": len(core.owner),
            "stored_nodes": len(core.nodes),
            "graveyard": len(core.graves),
            "edges": sum(1 for r in core.edges.values() if r.alive),
            "pending": core.pending_count,
            "pending_evicted": core.pending_evicted,
            "rejected": core.refusals.total,
            "replies_refused": self.replies_refused,
            "malformed": self.malformed,
            "lost_in": self._sync.losses,  # peers' broadcasts found lost on the way here
            # buckets summed up since start: by the groups touched since the last agreement
            # with the peer (dsr._reconcile), or whole; and the groups still tracked
            "sync_scoped_buckets": self._sync.scoped["groups"],
            "sync_whole_buckets": self._sync.scoped["whole"],
            "sync_touched_groups": sum(len(t) for t in core.touched.by_bucket),
        } | {f"sync_bytes_{k}": v for k, v in self._sync.bytes_sent.items()}

    def close(self) -> None:
        """Tell the peers this replica leaves (it stops counting as a member at once, rather
        than after ``member_ttl``), and disconnect from the transport; idempotent."""
        t, self.transport = self.transport, None
        if t is not None:
            try:
                self._sync.leave()
            except Exception as exc:  # noqa: BLE001 - leaving is a courtesy, closing is not
                log.debug("graph %r: LEAVE not sent: %s", self.name, exc)
            t.close()


class _RTAccess:
    """The one accessor through which a graph's RT API reads its replica (a
    :class:`~dsr.rt.RTHost`)."""

    __slots__ = ("_g",)

    def __init__(self, graph: Graph) -> None:
        self._g = graph

    @property
    def lock(self) -> threading.RLock:
        return self._g._lock  # noqa: SLF001 - the declared accessor

    @property
    def tree(self) -> RTTree:
        return self._g._core.rt  # noqa: SLF001 - the declared accessor

    def resolve(self, ref: NodeRef) -> int:
        return self._g._resolve(ref)  # noqa: SLF001 - the declared accessor

    def node_attrs(self, nid: int) -> Mapping[str, Attribute]:
        return self._g._core.nattrs.get(nid, _NO_ATTRS)  # noqa: SLF001 - the declared accessor

    def edge_attrs(self, key: EdgeKey) -> Mapping[str, Attribute]:
        return self._g._core.eattrs.get(key, _NO_ATTRS)  # noqa: SLF001 - the declared accessor

    def pose_history(self, key: EdgeKey) -> list[tuple[int, Array, Array]]:
        hist = self._g._core.history.get(key)  # noqa: SLF001 - the declared accessor
        return hist.entries() if hist is not None else []

    def name_of(self, nid: int) -> str:
        rec = self._g._core.nodes.get(nid)  # noqa: SLF001 - the declared accessor
        return rec.name if rec is not None else str(nid)

    def batch(self) -> AbstractContextManager[Graph]:
        return self._g.batch()

    def update_node(self, ref: NodeRef, attrs: Mapping[str, Any]) -> None:
        self._g.update_node(ref, attrs)

    def delete_edge(self, fr: NodeRef, to: NodeRef, type: str) -> bool:
        return self._g.delete_edge(fr, to, type)

    def insert_or_assign_edge(
        self,
        fr: NodeRef,
        to: NodeRef,
        type: str,
        attrs: Mapping[str, Any] | None = None,
        *,
        attr_types: Mapping[str, ValueType | int] | None = None,
        timestamp: int | None = None,
    ) -> EdgeKey:
        return self._g.insert_or_assign_edge(
            fr, to, type, attrs, attr_types=attr_types, timestamp=timestamp
        )


_VARIABLE = re.compile(r"[0-9]+|'[^']*'|\"[^\"]*\"|:")


def _shape(exc: Exception) -> str:
    """What kind of refusal a decoder message is (its numbers and quoted parts removed), so
    that each kind is logged once per interval."""
    return _VARIABLE.sub("", str(exc))[:40].strip()


def _delta_problem(writer: int, hlc: int, sender: int, floor: int) -> str:
    if writer != sender:
        return f"writer: a delta from agent {sender} carries a write of agent {writer}"
    return f"stale: a delta stamped {(floor - hlc) / 1e9:.3g} s before the allowed clock drift"


def _attrs_canon(attrs: dict[str, Attribute] | None) -> list[Any]:
    if not attrs:
        return []
    out = []
    for name in sorted(attrs):
        a = attrs[name]
        if a.value is not None:
            out.append([name, int(a.type), to_wire(a.type, a.value), a.timestamp, a.agent_id])
    return out
