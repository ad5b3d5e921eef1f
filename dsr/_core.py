"""The replicated state of one graph replica and its merge rules (private).

State is a set of entries, each a last-writer-wins register under a total order of stamps
``(hlc, agent_id)``:

* ``N`` node record ``id -> (name, type, creator)``, written once by the node's creator; of
  two records under one id, the smaller stamp wins (a node's record is its first claim);
* ``G`` graveyard ``id`` (a deleted node; it dominates every entry that names the node);
* ``E`` edge record ``(from, to, type) -> alive``; its stamp is the edge's incarnation;
* ``A`` node attribute ``(id, name) -> Attribute`` (value None: deleted);
* ``B`` edge attribute ``(from, to, type, name) -> Attribute``; dominated by an ``E`` stamp
  greater than its own, so an edge deleted and re-inserted starts with no attributes.

The stored set is a pure function of the set of entries received (merge is commutative,
associative and idempotent, and dominated entries are dropped whatever the order), so replicas
that saw the same entries hold the same state. Remote entries pass :meth:`Core.problem`
first (see :mod:`dsr._admit`): what it refuses is refused identically on every replica,
except for the clock bound, which reads the local clock (an entry refused for it is taken
once the clocks agree, by anti-entropy). Entries naming a node or edge this replica has
not seen yet wait in a bounded pending buffer (anti-entropy re-sends anything evicted).

What is *visible* is derived: a node is visible unless another live node with the same name
has a smaller stamp (concurrent inserts of one name: the earlier one owns it); an edge is
visible when it is alive, both ends are visible and, for RT edges, it is the RT tree's edge
into its child (see :mod:`dsr._rttree`).
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from typing import Any, NamedTuple

from dsr._admit import (
    DEFAULT_MAX_ATTR_BYTES,
    ROOT_TYPE,
    SCALARS,
    Refusals,
    attr_problem,
    cut,
    value_bytes,
)
from dsr._digest import (
    N_BUCKETS,
    Bucketed,
    bucket_cache,
    bucket_of,
    crc,
    crc_cache,
    h_eattr,
    h_edge,
    h_grave,
    h_nattr,
    h_node,
    mix,
    recompute_buckets,
)
from dsr._graves import Graves, epoch_of
from dsr._ops import (
    KIND_A,
    KIND_B,
    KIND_E,
    KIND_N,
    EdgeOp,
    GraveOp,
    NodeOp,
    Op,
    new_op,
)
from dsr._posehist import PoseHistory
from dsr._rttree import RTTree
from dsr._touched import Touched
from dsr.clock import Stamp
from dsr.model import RT, Attribute, ChangeEvent, EdgeKey, EventKind
from dsr.registry import Registry

log = logging.getLogger("dsr.replica")

RT_POSE_ATTRS = ("rt_translation", "rt_rotation_euler_xyz")

_KIND_A_BITS = KIND_A << 60
_UPDATE_NODE_ATTR = EventKind.UPDATE_NODE_ATTR
_UPDATE_NODE = EventKind.UPDATE_NODE
_UPDATE_EDGE = EventKind.UPDATE_EDGE


class NodeRec(NamedTuple):
    name: str
    type: str
    creator: int
    hlc: int
    agent: int


class EdgeRec(NamedTuple):
    alive: bool
    hlc: int
    agent: int


def _op_bytes(op: Op) -> int:
    """What a waiting op holds, about (the pending buffer's byte bound counts this)."""
    if op.kind == KIND_A or op.kind == KIND_B:
        return 64 + len(op.name) + value_bytes(op.attr.value)  # type: ignore[union-attr]
    return 64


def _live(table: dict[str, Attribute]) -> tuple[tuple[str, ...], tuple[Attribute, ...]]:
    """The names and registers of the attributes in ``table`` that are not deleted."""
    live = [(n, a) for n, a in table.items() if a.value is not None]
    return tuple(n for n, _ in live), tuple(a for _, a in live)


def keep_newer(table: dict[Any, dict[str, Attribute]], elem: Any, name: str, at: Attribute) -> None:
    """Store ``at`` under (elem, name) unless a register with a larger stamp is there."""
    attrs = table.get(elem)
    if attrs is None:
        attrs = table[elem] = {}
    old = attrs.get(name)
    if old is None or (old.hlc, old.agent_id) < (at.hlc, at.agent_id):
        attrs[name] = at


class Core:
    """Stored entries, derived indexes, digest buckets and change events of one replica."""

    def __init__(
        self,
        agent_id: int,
        registry: Registry,
        history_len: int,
        max_pending: int,
        *,
        max_pending_bytes: int = 64 << 20,
        max_attr_bytes: int = DEFAULT_MAX_ATTR_BYTES,
        graph_name: str = "world",
        history_age_ns: int = 0,
    ):
        self.agent_id = agent_id
        self.registry = registry
        self.graph_name = graph_name
        self.max_attr_bytes = max_attr_bytes
        # remote entries stamped later than this are refused (set per message by the graph)
        self.horizon = 0
        self.sender = agent_id  # the sender of the message being merged (for refusals)
        self.refusals = Refusals()
        self.nodes: Bucketed[NodeRec] = Bucketed()
        self.graves = Graves()
        # grave epochs collected (dsr._graves): epoch -> (xor, count, when); their late
        # graves are dropped on arrival
        self.collected: dict[int, tuple[int, int, float]] = {}
        self.nattrs: dict[int, dict[str, Attribute]] = {}
        self.edges: dict[EdgeKey, EdgeRec] = {}
        self.eattrs: dict[EdgeKey, dict[str, Attribute]] = {}
        self.out_keys: dict[int, set[EdgeKey]] = {}
        self.in_keys: dict[int, set[EdgeKey]] = {}
        self.name_members: dict[str, list[int]] = {}
        self.owner: dict[str, int] = {}
        self.by_type: dict[str, set[int]] = {}
        self.edges_by_type: dict[str, set[EdgeKey]] = {}
        self.buckets = [0] * N_BUCKETS
        self.touched = Touched()  # groups by their last change, for scoped anti-entropy
        self.pending: OrderedDict[tuple[Any, ...], list[Op]] = OrderedDict()
        self.pending_count = 0
        self.pending_bytes = 0
        self.max_pending = max_pending
        self.max_pending_bytes = max_pending_bytes
        self.pending_evicted = 0
        self.history_len = history_len
        self.history_age_ns = history_age_ns
        self.history: dict[EdgeKey, PoseHistory] = {}
        self.rt = RTTree(self)
        self.events: list[ChangeEvent] = []
        self.want_events = False
        self.event_mark = 0  # events before this index belong to an earlier update
        self._appeared: list[int] = []  # UPDATE_NODE/_EDGE events of the current update
        self.max_hlc = 0
        self._origin_local = True
        self._origin_agent = agent_id

    # --- visibility ---------------------------------------------------------------------------

    def visible(self, nid: int) -> bool:
        rec = self.nodes.get(nid)
        return rec is not None and self.owner.get(rec.name) == nid

    def edge_visible(self, key: EdgeKey) -> bool:
        rec = self.edges.get(key)
        if rec is None or not rec.alive:
            return False
        fr, to, ty = key
        if not (self.visible(fr) and self.visible(to)):
            return False
        return ty != RT or self.rt.parent_of(to) == fr

    # --- events -------------------------------------------------------------------------------

    def emit(
        self,
        kind: EventKind,
        node: int | None = None,
        edge: EdgeKey | None = None,
        attrs: tuple[str, ...] = (),
        node_type: str | None = None,
        values: tuple[Attribute, ...] = (),
    ) -> None:
        if self.want_events:
            evs = self.events
            if attrs and evs and len(evs) > self.event_mark:
                last = evs[-1]
                if (
                    last.kind is kind
                    and last.node == node
                    and last.edge == edge
                    and last.agent_id == self._origin_agent
                ):
                    # one event per element per update: later writes of a name replace its value
                    names, vals = list(last.attrs), list(last.values)
                    for n, v in zip(attrs, values, strict=True):
                        if n in names:
                            vals[names.index(n)] = v
                        else:
                            names.append(n)
                            vals.append(v)
                    evs[-1] = new_op(
                        ChangeEvent,
                        (
                            kind,
                            last.agent_id,
                            last.local,
                            node,
                            edge,
                            tuple(names),
                            None,
                            tuple(vals),
                        ),
                    )
                    return
            if kind is _UPDATE_NODE or kind is _UPDATE_EDGE:
                self._appeared.append(len(evs))  # its attributes are filled in by end_update
            evs.append(
                new_op(
                    ChangeEvent,
                    (
                        kind,
                        self._origin_agent,
                        self._origin_local,
                        node,
                        edge,
                        attrs,
                        node_type,
                        values,
                    ),
                )
            )

    def end_update(self) -> None:
        """Close the update being merged: the UPDATE_NODE and UPDATE_EDGE events it emitted get
        the element's attributes as the update left them."""
        marks = self._appeared
        if not marks:
            return
        evs = self.events
        for i in marks:
            if i >= len(evs):
                continue
            ev = evs[i]
            if ev.edge is not None:
                table = self.eattrs.get(ev.edge)
            else:
                table = self.nattrs.get(ev.node) if ev.node is not None else None
            if table:
                names, values = _live(table)
                evs[i] = ev._replace(attrs=names, values=values)
        marks.clear()

    # --- digest -------------------------------------------------------------------------------

    def _flip(self, element: int, h: int) -> None:
        b = bucket_of(element)
        self.buckets[b] ^= h
        self.touched.touch(b, element)

    # --- pending ------------------------------------------------------------------------------

    def _park(self, waiting_for: tuple[Any, ...], op: Op) -> None:
        """Keep ``op`` until what it names arrives, within ``max_pending`` ops and
        ``max_pending_bytes``: past either, the oldest waiting ops go (anti-entropy re-sends
        them once their element is there)."""
        self.pending.setdefault(waiting_for, []).append(op)
        self.pending_count += 1
        self.pending_bytes += _op_bytes(op)
        while (
            self.pending_count > self.max_pending or self.pending_bytes > self.max_pending_bytes
        ) and self.pending:
            _, dropped = self.pending.popitem(last=False)
            self._forget_pending(dropped)
            self.pending_evicted += len(dropped)

    def _forget_pending(self, ops: list[Op]) -> None:
        self.pending_count -= len(ops)
        self.pending_bytes -= sum(_op_bytes(op) for op in ops)

    def _unpark(self, waiting_for: tuple[Any, ...]) -> None:
        ops = self.pending.pop(waiting_for, None)
        if ops:
            self._forget_pending(ops)
            for op in ops:
                self.merge(op)

    # --- merge --------------------------------------------------------------------------------

    # --- admission (the checks themselves are in dsr._admit) ------------------------------

    def problem(self, op: Op, local: bool = False) -> str | None:
        """Why this replica does not accept ``op`` (None: it does); see :mod:`dsr._admit`.
        ``local``: an op of this replica's own, whose stamp is its own clock's."""
        o: Any = op  # (fields by position: also the bulk loader's plain tuples)
        kind = o[0]
        if kind in (KIND_A, KIND_B):
            a = o[3]
            if a.hlc > self.horizon and not local:
                return self._future(a.hlc)
            return attr_problem(self.registry, o[2], a, self.max_attr_bytes)
        if o[-2] > self.horizon and not local:
            return self._future(o[-2])
        if kind == KIND_E:
            fr, to, ty = o[1]
            if ty not in self.registry.edge_types:
                return f"edge type: unknown edge type {cut(ty)}"
            if ty == RT and fr == to:
                return f"edge type: an RT edge from node {fr} to itself"
        elif kind == KIND_N:
            _, nid, name, typ, creator, hlc, agent = o
            if typ not in self.registry.node_types:
                return f"node type: unknown node type {cut(typ)} (node {cut(name)})"
            if creator != agent:
                return (
                    f"writer: node record {cut(name)} says creator {creator} but was "
                    f"written by agent {agent}"
                )
            owner = nid >> 32
            if owner and owner != creator:
                return f"writer: node id {nid} belongs to agent {owner}, not to agent {creator}"
            old = self.nodes.get(nid)
            if (
                old is not None
                and (old.name, old.type, old.creator) != (name, typ, creator)
                and (old.hlc, old.agent) < (hlc, agent)
            ):
                return (
                    f"record: node {nid} is {cut(old.name)} ({cut(old.type)}, by agent "
                    f"{old.creator}); a later record making it {cut(name)} ({cut(typ)}, "
                    f"by agent {creator}) is refused"
                )
        else:
            rec = self.nodes.get(o[1])
            if rec is not None and rec.type == ROOT_TYPE:
                return f"root: the root node {cut(rec.name)} cannot be deleted"
        return None

    def _future(self, hlc: int) -> str:
        ahead = (hlc - self.horizon) / 1e9
        return f"clock: a stamp {ahead:.3g} s past the allowed clock drift"

    def refuse(self, problem: str, what: str = "an entry") -> None:
        self.refusals.refuse(self.graph_name, self.sender, problem, what)

    # --- merge --------------------------------------------------------------------------------

    def merge(self, op: Op, local: bool = False) -> None:
        """Merge one parsed operation; a remote one must pass :meth:`problem` first (local ops
        passed the same checks when they were made)."""
        kind = op[0]
        if not local:
            # the common case inline (a fresh scalar of its registered type), else every check
            if kind == KIND_A:
                a: Attribute = op[3]  # type: ignore[assignment]  # (NodeAttrOp.attr)
                name: str = op[2]  # type: ignore[assignment]
                ok = (
                    a.hlc <= self.horizon
                    and type(a.value) in SCALARS
                    and self.registry.attribute_types.get(name, a.type) is a.type
                )
            else:
                ok = False
            if not ok:
                problem = self.problem(op)
                if problem is not None:
                    self.refuse(problem)
                    return
        self._origin_local = local
        o: Any = op  # (attribute ops by position: the hot path of every replica)
        if kind == KIND_A:
            a = o[3]
            self._origin_agent = a.agent_id
            self._merge_nattr(o[1], o[2], a, op)
            hlc = a.hlc
        elif kind == KIND_B:
            a = o[3]
            self._origin_agent = a.agent_id
            self._merge_eattr(o[1], o[2], a, op)
            hlc = a.hlc
        elif kind == KIND_E:
            e: EdgeOp = op  # type: ignore[assignment]
            self._origin_agent = e.agent
            self._merge_edge(e.key, e.alive, e.hlc, e.agent, e)
            hlc = e.hlc
        elif kind == KIND_N:
            n: NodeOp = op  # type: ignore[assignment]
            self._origin_agent = n.agent
            self._merge_node(n.id, NodeRec(n.name, n.type, n.creator, n.hlc, n.agent))
            hlc = n.hlc
        else:
            g: GraveOp = op  # type: ignore[assignment]
            self._origin_agent = g.agent
            self._merge_grave(g.id, (g.hlc, g.agent))
            hlc = g.hlc
        if hlc > self.max_hlc:
            self.max_hlc = hlc

    def _merge_node(self, nid: int, rec: NodeRec) -> None:
        if nid in self.graves:
            if rec.type != ROOT_TYPE:
                return
            # the root outlives a grave that arrived before it (the same state in any order)
            self._flip(nid, h_grave(nid, self.graves.pop(nid)))
        old = self.nodes.get(nid)
        if old is not None:
            if (old.hlc, old.agent) <= (rec.hlc, rec.agent):
                return
            # A node's record is its first claim: of two records under one id (two agents
            # seeding one world file, or a forgery), the smaller stamp wins on every replica.
            self._remove_node(nid, keep_data=True)
        prev_owner = self.owner.get(rec.name)
        self.nodes[nid] = rec
        self._flip(nid, h_node(nid, rec.hlc, rec.agent))
        self.by_type.setdefault(rec.type, set()).add(nid)
        self.name_members.setdefault(rec.name, []).append(nid)
        new_owner = self.pick_owner(rec.name)
        if prev_owner is None:
            self.owner[rec.name] = new_owner
            self._show_node(nid)
        elif new_owner != prev_owner:
            # concurrent inserts of one name: the smaller stamp owns it, the other is shadowed
            self._hide_node(prev_owner, lambda: self.owner.__setitem__(rec.name, new_owner))
            self._show_node(new_owner)
        self._unpark(("N", nid))

    def pick_owner(self, name: str) -> int:
        members = self.name_members[name]
        if len(members) == 1:
            return members[0]
        return min(members, key=lambda i: (self.nodes[i].hlc, self.nodes[i].agent, i))

    def _show_node(self, nid: int) -> None:
        rec = self.nodes[nid]
        self.emit(EventKind.UPDATE_NODE, node=nid, node_type=rec.type)
        attrs = self.nattrs.get(nid)
        if attrs:
            names, values = _live(attrs)
            if names:
                self.emit(EventKind.UPDATE_NODE_ATTR, node=nid, attrs=names, values=values)
        for k in self._incident(nid):
            if k[2] != RT and self.edge_visible(k):
                self.emit(EventKind.UPDATE_EDGE, edge=k)
        self._refresh_rt_around(nid)

    def _hide_node(self, nid: int, apply: Any) -> None:
        """Emit the deletes for visible ``nid``, run ``apply`` (which hides it), fix the tree."""
        rec = self.nodes[nid]
        for k in self._incident(nid):
            if k[2] != RT and self.edge_visible(k):
                self.emit(EventKind.DELETE_EDGE, edge=k)
        kids = [k[1] for k in self.out_keys.get(nid, ()) if k[2] == RT]
        apply()
        self.rt.refresh(nid)
        for c in kids:
            self.rt.refresh(c)
        self.emit(EventKind.DELETE_NODE, node=nid, node_type=rec.type)

    def _refresh_rt_around(self, nid: int) -> None:
        self.rt.refresh(nid)
        for k in list(self.out_keys.get(nid, ())):
            if k[2] == RT:
                self.rt.refresh(k[1])

    def _incident(self, nid: int) -> list[EdgeKey]:
        return [*self.out_keys.get(nid, ()), *self.in_keys.get(nid, ())]

    def _merge_grave(self, nid: int, stamp: Stamp) -> None:
        if self.collected and epoch_of(stamp[0]) in self.collected:
            # a member that has not collected the epoch yet sends it (and will); should it
            # still delete a node here (one brought back by a replica silent for longer than
            # the membership lasts), it deletes it, and goes
            if nid in self.nodes:
                self._remove_node(nid, keep_data=False)
            return
        old = self.graves.get(nid)
        if old is not None:
            if old >= stamp:
                return
            self._flip(nid, h_grave(nid, old))
        self.graves[nid] = stamp
        self._flip(nid, h_grave(nid, stamp))
        if nid in self.nodes:
            self._remove_node(nid, keep_data=False)
        doomed = [
            k
            for k in self.pending
            if (k[0] == "N" and k[1] == nid) or (k[0] == "E" and nid in (k[1][0], k[1][1]))
        ]
        for key in doomed:
            self._forget_pending(self.pending.pop(key))

    def _detach(self, nid: int) -> None:
        rec = self.nodes.pop(nid)
        self._flip(nid, h_node(nid, rec.hlc, rec.agent))
        self.by_type[rec.type].discard(nid)
        members = self.name_members[rec.name]
        members.remove(nid)
        if members:
            self.owner[rec.name] = self.pick_owner(rec.name)
        else:
            del self.name_members[rec.name]
            self.owner.pop(rec.name, None)

    def _remove_node(self, nid: int, keep_data: bool) -> None:
        rec = self.nodes[nid]
        if self.visible(nid):
            self._hide_node(nid, lambda: self._detach(nid))
            successor = self.owner.get(rec.name)
            if successor is not None:
                self._show_node(successor)
        else:
            self._detach(nid)
        if keep_data:
            return
        for k in self._incident(nid):
            self._drop_edge(k)
        self.out_keys.pop(nid, None)
        self.in_keys.pop(nid, None)
        attrs = self.nattrs.pop(nid, None)
        if attrs:
            for name, a in attrs.items():
                self._flip(nid, h_nattr(nid, name, a))
        self.rt.forget(nid)

    def _drop_edge(self, key: EdgeKey) -> None:
        rec = self.edges.pop(key, None)
        if rec is None:
            return
        self._flip(key[0], h_edge(key, rec.hlc, rec.agent))
        if rec.alive:
            self.edges_by_type[key[2]].discard(key)
        self.out_keys[key[0]].discard(key)
        self.in_keys[key[1]].discard(key)
        self._drop_eattrs(key, None)
        self.history.pop(key, None)
        if key[2] == RT:
            self.rt.refresh(key[1])

    def _drop_eattrs(self, key: EdgeKey, below: Stamp | None) -> None:
        attrs = self.eattrs.get(key)
        if not attrs:
            return
        for name in list(attrs):
            a = attrs[name]
            if below is None or (a.hlc, a.agent_id) < below:
                self._flip(key[0], h_eattr(key, name, a))
                del attrs[name]
        if not attrs:
            del self.eattrs[key]

    def _merge_edge(self, key: EdgeKey, alive: bool, hlc: int, agent: int, op: Op) -> None:
        fr, to, ty = key
        if fr in self.graves or to in self.graves:
            return
        if fr not in self.nodes:
            self._park(("N", fr), op)
            return
        if to not in self.nodes:
            self._park(("N", to), op)
            return
        old = self.edges.get(key)
        if old is not None:
            if (old.hlc, old.agent) >= (hlc, agent):
                return
            self._flip(fr, h_edge(key, old.hlc, old.agent))
        was_visible = self.edge_visible(key)
        had_attrs = bool(self.eattrs.get(key))
        self.edges[key] = EdgeRec(alive, hlc, agent)
        self._flip(fr, h_edge(key, hlc, agent))
        self.out_keys.setdefault(fr, set()).add(key)
        self.in_keys.setdefault(to, set()).add(key)
        if alive:
            self.edges_by_type.setdefault(ty, set()).add(key)
        elif old is not None and old.alive:
            self.edges_by_type[ty].discard(key)
        self._drop_eattrs(key, (hlc, agent))
        if ty == RT:
            if old is None or not alive:
                self.history.pop(key, None)
            self.rt.refresh(to)  # emits the RT edge's appearance or disappearance
            if was_visible and had_attrs and self.edge_visible(key):
                self.emit(EventKind.UPDATE_EDGE, edge=key)  # re-inserted: attributes reset
        else:
            now_visible = self.edge_visible(key)
            if now_visible and (not was_visible or (old is not None and had_attrs)):
                self.emit(EventKind.UPDATE_EDGE, edge=key)
            elif was_visible and not now_visible:
                self.emit(EventKind.DELETE_EDGE, edge=key)
        self._unpark(("E", key))

    def _merge_nattr(self, nid: int, name: str, a: Attribute, op: Op) -> None:
        if nid in self.graves:
            return
        if nid not in self.nodes:
            self._park(("N", nid), op)
            return
        attrs = self.nattrs.get(nid)
        if attrs is None:
            attrs = self.nattrs[nid] = {}
        old = attrs.get(name)
        # the hot path of every replica: h_nattr inlined, the old entry's hash flipped out
        if old is not None and (old.hlc, old.agent_id) >= (a.hlc, a.agent_id):
            return
        c = crc_cache.get(name)
        base = nid ^ ((crc(name) if c is None else c) << 29) ^ _KIND_A_BITS
        h = mix(base, a.hlc ^ (a.agent_id << 40))
        if old is not None:
            h ^= mix(base, old.hlc ^ (old.agent_id << 40))
        attrs[name] = a
        b = bucket_cache.get(nid)
        if b is None:
            b = bucket_of(nid)
        self.buckets[b] ^= h
        touched = self.touched  # (Touched.touch inlined)
        t = touched.by_bucket[b]
        if t.get(nid) != touched.seq:
            t[nid] = touched.seq
            t.move_to_end(nid)
        if self.want_events and (a.value is not None or old is not None):
            rec = self.nodes[nid]
            if self.owner.get(rec.name) == nid:  # visible
                self.emit(_UPDATE_NODE_ATTR, nid, None, (name,), None, (a,))
        if name == "parent":
            self.rt.refresh(nid)

    def _merge_eattr(self, key: EdgeKey, name: str, a: Attribute, op: Op) -> None:
        if key[0] in self.graves or key[1] in self.graves:
            return
        rec = self.edges.get(key)
        if rec is None:
            self._park(("E", key), op)
            return
        if (a.hlc, a.agent_id) < (rec.hlc, rec.agent):
            return  # written to an older incarnation of the edge
        attrs = self.eattrs.get(key)
        if attrs is None:
            attrs = self.eattrs[key] = {}
        old = attrs.get(name)
        if old is not None:
            if (old.hlc, old.agent_id) >= (a.hlc, a.agent_id):
                return
            self._flip(key[0], h_eattr(key, name, old))
        attrs[name] = a
        self._flip(key[0], h_eattr(key, name, a))
        if key[2] == RT and name in RT_POSE_ATTRS:
            self.rt.pose_changed(key, attrs)
        if self.want_events and self.edge_visible(key):
            self.emit(EventKind.UPDATE_EDGE_ATTR, edge=key, attrs=(name,), values=(a,))

    # --- bulk load (a joiner's snapshot) --------------------------------------------------

    def is_empty(self) -> bool:
        return not (self.nodes or self.graves or self.edges or self.pending)

    def op_refused(self, op: Op) -> bool:
        """Refuse ``op`` (counted, logged) if :meth:`problem` finds one; True if refused."""
        problem = self.problem(op)
        if problem is None:
            return False
        self.refuse(problem)
        return True

    def drop_epoch(self, epoch: int) -> int:
        """Remove this replica's graves of ``epoch`` (collected: dsr._graves); how many."""
        doomed = [(nid, st) for nid, st in self.graves.items() if epoch_of(st[0]) == epoch]
        for nid, st in doomed:
            del self.graves[nid]
            self._flip(nid, h_grave(nid, st))
        return len(doomed)

    def recompute_buckets(self) -> list[int]:
        """The anti-entropy digest computed from scratch over the stored entries."""
        return recompute_buckets(self.nodes, self.graves, self.nattrs, self.edges, self.eattrs)
