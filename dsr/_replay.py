"""A replica's own recent writes, kept to send again to a peer heard again (private).

The deltas a replica publishes while a partition cuts a peer off never reach that peer.
Anti-entropy repairs them, but through a digest, a summary and a bitmap, with a scan of the
groups either side changed at each end, and the entries then come from whichever peer was
asked, not from their author. So a replica that hears a peer again after a silence
(:mod:`dsr.sync`) first sends it its own writes of the silence again: the last one of each
register it wrote since shortly before it last heard that peer
(:data:`dsr.sync.REPLAY_MARGIN_S`), those the replica still holds (one another agent wrote
over comes from that agent), as REPLAY messages whose last is marked. Every peer does the
same, so after a partition of one replica that replica gets each peer's writes from their
author in its first messages, and the peers get its writes from it; the anti-entropy
exchange, which waits for the replays (:data:`dsr.sync.REPLAY_WAIT_S`), finds little left.

The log keeps, per register, the last write this replica made of it, in the order written,
for ``max_age_s`` and at most ``max_ops`` of them: a pose written at 100 Hz takes one place,
and a replay carries what a peer lacks, not the history of overwrites.

A replay is only a head start. It is checked as any delta is (its sender's own writes,
stamped within the clock drift: hence the log keeps less than the drift allows); it is
capped by the per-peer reply budget; and anti-entropy runs as before, held back for it at
most :data:`dsr.sync.REPLAY_WAIT_S`. Nothing depends on it.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from dsr._core import Core
from dsr._ops import KIND_A, KIND_B, KIND_E, KIND_G, KIND_N, Op

__all__ = ["TRIM_EVERY", "ReplayLog", "current", "stamp"]

TRIM_EVERY = 1024
"""Writes between two passes that forget what is too old."""

_ATTRS = (KIND_A, KIND_B)
_ORDER = {KIND_N: 0, KIND_E: 1, KIND_A: 2, KIND_B: 3, KIND_G: 4}  # nodes before what hangs


class ReplayLog:
    """The last write of each register this replica made within ``max_age_s`` of its latest
    (0: none are kept), at most ``max_ops`` of them (past it, the oldest tenth goes), by their
    stamps. Written and read under the replica's lock. A write costs a dict update; what is
    too old goes in batches (every :data:`TRIM_EVERY` writes, and at each read)."""

    __slots__ = ("_adds", "_ops", "max_age_s", "max_ops")

    def __init__(self, max_age_s: float, max_ops: int) -> None:
        self.max_age_s = max_age_s
        self.max_ops = max_ops
        self._ops: dict[tuple[Any, ...], Op] = {}  # in the order written
        self._adds = 0

    def add(self, ops: Iterable[Op]) -> None:
        """Ops this replica wrote (and sends as its deltas), stamped now."""
        if self.max_age_s <= 0:
            return
        log = self._ops
        o: Any
        for o in ops:
            key = (o[0], o[1], o[2]) if o[0] in _ATTRS else (o[0], o[1])
            log.pop(key, None)  # (then set again: last in the order)
            log[key] = o
        self._adds += 1
        if self._adds >= TRIM_EVERY or len(log) > self.max_ops:
            self._trim()

    def since(self, hlc: int) -> list[Op]:
        """The last write of each register stamped at or after ``hlc`` (and within
        ``max_age_s`` of the latest), oldest first."""
        self._trim()
        out: list[Op] = []
        for op in reversed(self._ops.values()):
            if stamp(op) < hlc:
                break
            out.append(op)
        out.reverse()
        return out

    def __len__(self) -> int:
        return len(self._ops)

    def _trim(self) -> None:
        self._adds = 0
        log = self._ops
        if not log:
            return
        oldest = stamp(next(reversed(log.values()))) - int(self.max_age_s * 1e9)
        keep = len(log) if len(log) <= self.max_ops else self.max_ops * 9 // 10
        doomed: list[tuple[Any, ...]] = []
        for key, op in log.items():
            if stamp(op) >= oldest and len(log) - len(doomed) <= keep:
                break
            doomed.append(key)
        for key in doomed:
            del log[key]


def stamp(op: Op) -> int:
    """The hlc ``op`` is stamped with."""
    o: Any = op
    return int(o[3].hlc) if o[0] in _ATTRS else int(o[-2])


def current(core: Core, ops: list[Op]) -> list[Op]:
    """Those of ``ops`` (this replica's own) that ``core`` still holds as they are, node
    records first and graves last (a receiver then parks nothing of them)."""
    out: list[Op] = []
    o: Any
    for o in ops:
        k = o[0]
        if k in _ATTRS:
            table = core.nattrs if k == KIND_A else core.eattrs
            held = table.get(o[1], {}).get(o[2])
            ok = held is not None and (held.hlc, held.agent_id) == (o[3].hlc, o[3].agent_id)
        elif k == KIND_N:
            rec = core.nodes.get(o[1])
            ok = rec is not None and (rec.hlc, rec.agent) == (o[-2], o[-1])
        elif k == KIND_E:
            erec = core.edges.get(o[1])
            ok = erec is not None and (erec.hlc, erec.agent) == (o[-2], o[-1])
        else:
            ok = core.graves.get(o[1]) == (o[-2], o[-1])
        if ok:
            out.append(o)
    out.sort(key=lambda op: _ORDER[op[0]])
    return out
