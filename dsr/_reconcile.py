"""What anti-entropy compares with a peer: agreements, scopes and the scan of entries (private).

When a digest exchange finds a bucket equal, each side records its own mark
(:class:`~dsr._touched.Touched`) as an *agreement* with that peer. When the bucket differs
later, a side's *scope* of it is the groups it touched since that agreement; the groups that
differ are among the union of both sides' scopes, so the summary of a bucket names only those
(a 10 s partition costs the groups written in 10 s, not the whole graph). A side without an
agreement on a bucket, or one whose touches it no longer records, scopes the whole bucket.
A bucket that stays different over :data:`STRIKES` exchanges in a row with a peer is then
compared whole, so that nothing a scope could miss (a grave collection, a hash collision)
stays different.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator

from dsr._core import Core
from dsr._digest import N_BUCKETS, bucket_of, h_eattr, h_edge, h_grave, h_nattr, h_node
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
)
from dsr.wire import Scope

__all__ = [
    "MAX_OFFERED_GROUPS",
    "MAX_PEERS",
    "STRIKES",
    "Agreements",
    "counter_scopes",
    "groups_of",
    "offered_scopes",
    "op_hash",
    "scan",
    "with_offered",
]

STRIKES = 3
"""Exchanges in a row a bucket may differ with a peer before it is compared whole."""
MAX_PEERS = 1024
"""Peers whose agreements are kept (more, and all are forgotten: they were forged)."""
MAX_OFFERED_GROUPS = 65_536
"""At most this many groups in the scopes a digest offers (the rest: the counter-summary)."""


class Agreements:
    """Per peer and bucket: this replica's mark when they last agreed, and how many exchanges
    in a row found the bucket different since."""

    def __init__(self) -> None:
        self.marks: dict[int, list[int]] = {}  # peer -> mark per bucket (-1: none)
        self.strikes: dict[int, bytearray] = {}

    def _of(self, peer: int) -> tuple[list[int], bytearray]:
        marks = self.marks.get(peer)
        if marks is None:
            if len(self.marks) >= MAX_PEERS:
                self.marks.clear()
                self.strikes.clear()
            marks = self.marks[peer] = [-1] * N_BUCKETS
            self.strikes[peer] = bytearray(N_BUCKETS)
        return marks, self.strikes[peer]

    def record(self, peer: int, mark: int, differ: Iterable[int]) -> None:
        """An exchange with ``peer`` compared every bucket at this replica's ``mark``: those
        in ``differ`` differed, the others agreed."""
        marks, strikes = self._of(peer)
        odd = set(differ)
        for b in range(N_BUCKETS):
            if b in odd:
                if strikes[b] < 255:
                    strikes[b] += 1
            else:
                strikes[b] = 0
                if mark > marks[b]:
                    marks[b] = mark

    def scope(self, core: Core, peer: int, bucket: int) -> list[int] | None:
        """The groups of ``bucket`` this replica touched since it last agreed with ``peer``
        on it; None for the whole bucket (no agreement, too old, too many strikes, or more
        groups than half the bucket's)."""
        marks = self.marks.get(peer)
        if marks is None or marks[bucket] < 0 or self.strikes[peer][bucket] >= STRIKES:
            return None
        size = len(core.nodes.in_bucket[bucket]) + len(core.graves.in_bucket[bucket])
        return core.touched.since(bucket, marks[bucket], size // 2 + 16)

    def floors(self, live: frozenset[int]) -> list[int | None]:
        """Per bucket, the oldest agreement a live peer holds (None: none holds one)."""
        out: list[int | None] = [None] * N_BUCKETS
        for peer in live:
            marks = self.marks.get(peer)
            if marks is None:
                continue
            for b, m in enumerate(marks):
                if m >= 0:
                    f = out[b]
                    if f is None or m < f:
                        out[b] = m
        return out


def offered_scopes(core: Core, agreements: Agreements, peer: int) -> dict[int, list[int] | None]:
    """The scopes a digest to ``peer`` offers: per bucket this replica changed since it last
    agreed with ``peer`` on it, those groups (None: the whole bucket), at most
    :data:`MAX_OFFERED_GROUPS` of them. The summary answering it then covers both sides'
    changes, and no counter-summary follows; a bucket left out is covered by the
    counter-summary as before, so an offer (even a forged one) only moves work earlier."""
    out: dict[int, list[int] | None] = {}
    total = 0
    for b in range(N_BUCKETS):
        sc = agreements.scope(core, peer, b)
        if sc is None:
            out[b] = None
        elif sc:
            total += len(sc)
            if total > MAX_OFFERED_GROUPS:
                break
            out[b] = sc
    return out


def with_offered(
    core: Core, bucket: int, mine: list[int] | None, theirs: list[int] | None
) -> Scope:
    """The scope of a summary of ``bucket`` answering a digest that offered ``theirs``: the
    union of both sides' changed groups (None, the whole bucket: either side sums it up whole,
    or the union holds more than half the bucket's groups)."""
    if mine is None or theirs is None:
        return None
    union = list(dict.fromkeys(mine + theirs))
    size = len(core.nodes.in_bucket[bucket]) + len(core.graves.in_bucket[bucket])
    return None if len(union) > size // 2 + 16 else (False, union)


def counter_scopes(
    core: Core, agreements: Agreements, peer: int, buckets: list[int], theirs: list[Scope]
) -> tuple[list[int], list[Scope]]:
    """What a peer's summary of ``buckets`` scoped ``theirs`` leaves out of the union of both
    sides' scopes: the buckets and scopes of this replica's own summary back."""
    out_b: list[int] = []
    out_s: list[Scope] = []
    for b, sc in zip(buckets, theirs, strict=True):
        if sc is None:
            continue  # they summed up the whole bucket
        mine = agreements.scope(core, peer, b)
        if mine is None:
            out_b.append(b)
            out_s.append((True, sc[1]) if not sc[0] else (False, sc[1]))
            continue
        covered = set(sc[1])
        if sc[0]:  # (theirs: all but these; ours: only what they left out)
            extra = [g for g in mine if g in covered]
        else:
            extra = [g for g in mine if g not in covered]
        if extra:
            out_b.append(b)
            out_s.append((False, extra))
    return out_b, out_s


def op_hash(op: Op) -> int:
    """The digest hash of the entry ``op`` carries (as :func:`scan` hashes a stored one)."""
    k = op[0]
    if k == KIND_A:
        return h_nattr(op.id, op.name, op.attr)  # type: ignore[union-attr]
    if k == KIND_B:
        return h_eattr(op.key, op.name, op.attr)  # type: ignore[union-attr]
    if k == KIND_N:
        return h_node(op.id, op.hlc, op.agent)  # type: ignore[union-attr]
    if k == KIND_E:
        return h_edge(op.key, op.hlc, op.agent)  # type: ignore[union-attr]
    return h_grave(op.id, (op.hlc, op.agent))  # type: ignore[union-attr]


def _groups(core: Core, bucket: int, scope: Scope) -> Iterator[tuple[int, bool, bool]]:
    """The groups of ``bucket`` in ``scope``: (node id, has a grave, has a node record)."""
    graves, nodes = core.graves.in_bucket[bucket], core.nodes.in_bucket[bucket]
    if scope is None:
        for g in graves:
            yield g, True, False
        for g in nodes:
            yield g, False, True
        return
    but, named = scope
    if but:
        skip = set(named)
        for g in graves:
            if g not in skip:
                yield g, True, False
        for g in nodes:
            if g not in skip:
                yield g, False, True
        return
    for g in dict.fromkeys(named):  # (a forged list may repeat a group)
        yield g, g in graves, g in nodes


def scan(
    core: Core,
    buckets: list[int],
    scopes: list[Scope] | None = None,
    select: Callable[[int], bool] | None = None,
    spans: list[tuple[int, int]] | None = None,
) -> tuple[list[int], list[Op]]:
    """The digest hashes of every stored entry in the ``scopes`` of ``buckets`` (None: whole),
    and the entries whose hash ``select`` picks (none without it), node records before what
    hangs from them. Reads only those groups' entries. ``spans``: filled with (index of its
    first hash, node id) for each run of one group's hashes."""
    hashes: list[int] = []
    ops: list[Op] = []
    with_nodes: list[int] = []
    for i, b in enumerate(buckets):
        for nid, grave, node in _groups(core, b, None if scopes is None else scopes[i]):
            if spans is not None:
                spans.append((len(hashes), nid))
            _scan_node(core, nid, grave, node, select, hashes, ops)
            if node:
                with_nodes.append(nid)
    for nid in with_nodes:  # edges after every node record: their far ends may be in these
        if spans is not None:
            spans.append((len(hashes), nid))
        _scan_edges(core, nid, select, hashes, ops)
    return hashes, ops


def _scan_node(
    core: Core,
    nid: int,
    grave: bool,
    node: bool,
    select: Callable[[int], bool] | None,
    hashes: list[int],
    ops: list[Op],
) -> None:
    """A group's grave, node record and attributes (:func:`scan`)."""
    if grave:
        st = core.graves[nid]
        h = h_grave(nid, st)
        hashes.append(h)
        if select is not None and select(h):
            ops.append(GraveOp(KIND_G, nid, st[0], st[1]))
    if not node:
        return
    rec = core.nodes[nid]
    h = h_node(nid, rec.hlc, rec.agent)
    hashes.append(h)
    if select is not None and select(h):
        ops.append(NodeOp(KIND_N, nid, rec.name, rec.type, rec.creator, rec.hlc, rec.agent))
    for name, a in core.nattrs.get(nid, {}).items():
        h = h_nattr(nid, name, a)
        hashes.append(h)
        if select is not None and select(h):
            ops.append(NodeAttrOp(KIND_A, nid, name, a))


def _scan_edges(
    core: Core,
    nid: int,
    select: Callable[[int], bool] | None,
    hashes: list[int],
    ops: list[Op],
) -> None:
    """The edges leaving a group's node and their attributes (:func:`scan`)."""
    eattrs, edges = core.eattrs, core.edges
    for key in core.out_keys.get(nid, ()):
        erec = edges[key]
        h = h_edge(key, erec.hlc, erec.agent)
        hashes.append(h)
        if select is not None and select(h):
            ops.append(EdgeOp(KIND_E, key, erec.alive, erec.hlc, erec.agent))
        for name, a in eattrs.get(key, {}).items():
            h = h_eattr(key, name, a)
            hashes.append(h)
            if select is not None and select(h):
                ops.append(EdgeAttrOp(KIND_B, key, name, a))


def groups_of(
    core: Core, buckets: list[int], spans: list[tuple[int, int]], n: int, picked: set[int]
) -> tuple[list[int], list[Scope]]:
    """The buckets and scopes of the groups whose hashes (``n`` of them, in the ``spans`` a
    :func:`scan` gave) include one of the indexes ``picked``: what to scan again for them."""
    by_bucket: dict[int, set[int]] = {}
    for k, (start, nid) in enumerate(spans):
        end = spans[k + 1][0] if k + 1 < len(spans) else n
        if any(i in picked for i in range(start, end)):
            by_bucket.setdefault(bucket_of(nid), set()).add(nid)
    asked = set(buckets)
    out = sorted(b for b in by_bucket if b in asked)
    return out, [(False, sorted(by_bucket[b])) for b in out]
