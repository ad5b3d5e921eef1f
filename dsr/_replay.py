"""A replica's own recent writes, kept to send again to a peer heard again (private).

The deltas a replica publishes while a partition cuts a peer off never reach that peer.
Anti-entropy repairs them, but through a digest, a summary and a bitmap, with a scan of the
groups either side changed at each end, and the entries then come from whichever peer was
asked, not from their author. So a replica that hears a peer again after a silence
(:mod:`dsr.sync`) first sends it its own writes of the silence again: the last one of each
register it wrote since shortly before it last heard that peer
(:data:`dsr.sync.REPLAY_MARGIN_S`), those the replica still holds (one another agent wrote
over comes from that agent). Every peer does the same, so after a partition of one replica
that replica gets each peer's writes from their author in its first messages, and the peers
get its writes from it; the anti-entropy exchange that follows finds little left to send.

The log keeps, per register, the last write this replica made of it, in the order written,
for ``max_age_s`` and at most ``max_ops`` of them: a pose written at 100 Hz takes one place,
and a replay carries what a peer lacks, not the history of overwrites.

A replay is only a head start. It travels as the replica's own deltas and is checked as any
delta is (its sender's own writes, stamped within the clock drift: hence the log keeps less
than the drift allows); it is capped by the per-peer reply budget; and anti-entropy runs as
before. Nothing depends on it.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Iterable
from typing import Any

from dsr._core import Core
from dsr._ops import KIND_A, KIND_B, KIND_E, KIND_G, KIND_N, Op

__all__ = ["ReplayLog", "current"]

_ATTRS = (KIND_A, KIND_B)
_ORDER = {KIND_N: 0, KIND_E: 1, KIND_A: 2, KIND_B: 3, KIND_G: 4}  # nodes before what hangs


class ReplayLog:
    """The last write of each register this replica made in the last ``max_age_s`` seconds
    (0: none are kept), at most ``max_ops`` of them (the oldest go first). Written and read
    under the replica's lock."""

    __slots__ = ("_ops", "max_age_s", "max_ops", "now")

    def __init__(self, max_age_s: float, max_ops: int, now: Callable[[], float]) -> None:
        self.max_age_s = max_age_s
        self.max_ops = max_ops
        self.now = now
        self._ops: OrderedDict[tuple[Any, ...], tuple[float, Op]] = OrderedDict()

    def add(self, ops: Iterable[Op]) -> None:
        """Ops this replica wrote (and sends as its deltas)."""
        if self.max_age_s <= 0:
            return
        now = self.now()
        log = self._ops
        o: Any
        for o in ops:
            key = (o[0], o[1], o[2]) if o[0] in _ATTRS else (o[0], o[1])
            log[key] = (now, o)
            log.move_to_end(key)
        self._trim(now)

    def since(self, t: float) -> list[Op]:
        """The last write of each register written at or after ``t`` (and within
        ``max_age_s``), oldest first."""
        self._trim(self.now())
        out: list[Op] = []
        for at, op in reversed(self._ops.values()):
            if at < t:
                break
            out.append(op)
        out.reverse()
        return out

    def __len__(self) -> int:
        return len(self._ops)

    def _trim(self, now: float) -> None:
        log = self._ops
        oldest = now - self.max_age_s
        while log and (len(log) > self.max_ops or next(iter(log.values()))[0] < oldest):
            log.popitem(last=False)


def current(core: Core, ops: list[Op]) -> list[Op]:
    """Those of ``ops`` (this replica's own) that ``core`` still holds as they are, node
    records first and graves last (a receiver then parks nothing of them)."""
    out: list[Op] = []
    o: Any
    for o in ops:
        k = o[0]
        if k == KIND_A:
            held = core.nattrs.get(o[1], {}).get(o[2])
            ok = held is not None and (held.hlc, held.agent_id) == (o[3].hlc, o[3].agent_id)
        elif k == KIND_B:
            held = core.eattrs.get(o[1], {}).get(o[2])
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
