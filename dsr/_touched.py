"""Which node groups of each digest bucket changed since a mark (private).

A node's group is every stored entry hashed into its digest bucket under its id: its record,
its grave, its attributes, the edges leaving it and their attributes. Each change of an
entry "touches" its group at the current *seq*; :meth:`Touched.mark` returns the seq and
moves it on, so that a group touched after a mark carries a larger seq.

Anti-entropy uses it to reconcile only what changed: when two replicas found a bucket equal
(one at mark ``m``, the other at mark ``m'``), the groups that differ later are among those
the first touched since ``m`` and those the second touched since ``m'`` (a replica's state only
grows, so a group neither touched is as it was on both). After a 10 s partition, a replica
then sums up the groups written in those 10 s, not every entry of every bucket.

A bucket keeps its groups in the order of their last touch. :meth:`prune` drops those
touched before the oldest mark a live peer still holds; a mark older than what a bucket still
records (:meth:`since` returns None) means "the whole bucket".
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterable

from dsr._digest import N_BUCKETS

__all__ = ["Touched"]


class Touched:
    """The groups of each bucket by their last touch (a seq), and the current seq."""

    __slots__ = ("by_bucket", "complete", "seq")

    def __init__(self) -> None:
        self.seq = 1
        self.by_bucket: list[OrderedDict[int, int]] = [OrderedDict() for _ in range(N_BUCKETS)]
        # a bucket records every touch after this seq (queries since an older mark: None)
        self.complete = [0] * N_BUCKETS

    def touch(self, bucket: int, group: int) -> None:
        t = self.by_bucket[bucket]
        seq = self.seq
        if t.get(group) != seq:
            t[group] = seq
            t.move_to_end(group)

    def mark(self) -> int:
        """The current seq; touches from now on carry a larger one."""
        m = self.seq
        self.seq = m + 1
        return m

    def since(self, bucket: int, mark: int, limit: int) -> list[int] | None:
        """The groups of ``bucket`` touched after ``mark``, newest first; None when the bucket
        no longer records that far back, or when there are more than ``limit`` of them."""
        if mark < self.complete[bucket]:
            return None
        out: list[int] = []
        for group, seq in reversed(self.by_bucket[bucket].items()):
            if seq <= mark:
                break
            if len(out) >= limit:
                return None
            out.append(group)
        return out

    def prune(self, floors: Iterable[int | None]) -> int:
        """Forget, in each bucket, the groups last touched at or before its floor (the oldest
        mark of it a live peer holds; None: no peer holds one, forget all). How many went."""
        gone = 0
        for b, floor in enumerate(floors):
            t = self.by_bucket[b]
            if floor is None:
                floor = self.seq - 1
            while t:
                seq = next(iter(t.values()))
                if seq > floor:
                    break
                t.popitem(last=False)
                gone += 1
            if floor > self.complete[b]:
                self.complete[b] = floor
        return gone

    def forget_all(self) -> None:
        """Record nothing before now (the entries were loaded without touches: a snapshot)."""
        for t in self.by_bucket:
            t.clear()
        m = self.mark()
        self.complete = [m] * N_BUCKETS
