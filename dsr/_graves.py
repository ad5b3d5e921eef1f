"""The graveyard of a replica, by epoch of its stamps, and its collection (private).

A grave (a deleted node's id and the delete's stamp) tells a replica "deleted" from "not seen
yet": a node record or an attribute that arrives for the id later is dropped. Kept for ever,
graves grow with node churn (a scene estimator inserting and deleting cubes all day), so they
are collected once it is safe: an epoch of graves (those stamped within one EPOCH_NS window)
goes when every member of the graph holds exactly the same graves of it, for then no member
holds a node record it could bring back. Members are the live peers and every replica seen
live or heard from within ``member_ttl`` s: one that is partitioned, stopped or crashed
blocks collection until it returns, and only one silent for longer than ``member_ttl`` stops
counting. One that closes says so (a LEAVE): it holds nothing any more, and stops counting
at once (a `cortex` command that read the graph does not hold collection back for an hour);
it counts again once it reports (the same id running again).

Each replica reports, once per anti-entropy tick, the XOR and count of its graves in every
epoch old enough (its end ``age`` s behind its stamp time), and those it collected that a
peer still reports uncollected, with its stamp time (HLC) when it made the report. An epoch
is collected when every member's latest report was made past that age and names the same
XOR and count; later graves of a collected epoch are dropped on arrival (by then they only
come from a member that has not collected it yet, and it will). The age must exceed the
clock drift a replica accepts, so that no delete can still be stamped into an epoch once
members report it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from dsr._digest import NO_DEFAULT, Bucketed, h_grave
from dsr.clock import Stamp

__all__ = ["EPOCH_NS", "MIN_GRAVE_AGE_S", "GraveCollector", "Graves", "epoch_of"]

EPOCH_NS = 10_000_000_000
"""The width of a grave epoch, in stamp time (HLC ns)."""
MIN_GRAVE_AGE_S = 120.0
"""Graves younger than this are never collected (deltas still on their way, writes waiting
for their node, a replica's clock behind the others')."""


def epoch_of(hlc: int) -> int:
    return hlc // EPOCH_NS


class Graves(Bucketed[Stamp]):
    """Graves by node id (and digest bucket), with the XOR of their digest hashes and their
    count per epoch kept up to date on every write."""

    __slots__ = ("epochs",)

    def __init__(self) -> None:
        super().__init__()
        self.epochs: dict[int, list[int]] = {}  # epoch -> [xor of h_grave, count]

    def _account(self, nid: int, st: Stamp, sign: int) -> None:
        e = epoch_of(st[0])
        acc = self.epochs.get(e)
        if acc is None:
            acc = self.epochs[e] = [0, 0]
        acc[0] ^= h_grave(nid, st)
        acc[1] += sign
        if not acc[1]:
            del self.epochs[e]

    def __setitem__(self, key: int, value: Stamp) -> None:
        old = self.get(key)
        if old is not None:
            self._account(key, old, -1)
        super().__setitem__(key, value)
        self._account(key, value, 1)

    def __delitem__(self, key: int) -> None:
        self._account(key, self[key], -1)
        super().__delitem__(key)

    def pop(self, key: int, default: Any = NO_DEFAULT) -> Any:
        if key in self:
            self._account(key, self[key], -1)
        return super().pop(key, default)

    def clear(self) -> None:
        super().clear()
        self.epochs.clear()


Report = tuple[int, dict[int, tuple[int, int, bool]]]
"""(stamp time, epoch -> (xor, count, collected)) of one replica."""


class GraveCollector:
    """Decides which grave epochs a replica may collect, from its members' reports.

    ``drop(epoch)`` removes the replica's graves of an epoch (under the replica's lock, as
    every method here); ``now`` is monotonic seconds; ``hlc_now`` the stamp time now."""

    def __init__(
        self,
        graves: Graves,
        hlc_now: Callable[[], int],
        drop: Callable[[int], int],
        *,
        collected: dict[int, tuple[int, int, float]],
        age_s: float,
        member_ttl_s: float,
        now: Callable[[], float],
    ) -> None:
        self.graves = graves
        self.hlc_now = hlc_now
        self._drop = drop
        self.age_ns = int(age_s * 1e9)
        self.member_ttl_s = member_ttl_s
        self.now = now
        self.reports: dict[int, tuple[float, Report]] = {}  # peer -> (received, report)
        self.seen: dict[int, float] = {}  # peer -> when last seen live (a member till ttl)
        self.left: set[int] = set()  # peers that said LEAVE and have not reported since
        self.collected = collected  # epoch -> (xor, count, when): the replica's own record
        self.graves_collected = 0

    def _ripe(self, hlc: int) -> int:
        """The last epoch whose end lies ``age`` behind ``hlc`` (stamps can no longer fall
        into it or before)."""
        return (hlc - self.age_ns) // EPOCH_NS - 1

    def report(self) -> Report:
        """This replica's report: its ripe epochs, and those it collected that a peer still
        reports uncollected (so that it can collect them too)."""
        hlc = self.hlc_now()
        ripe = self._ripe(hlc)
        out = {e: (acc[0], acc[1], False) for e, acc in self.graves.epochs.items() if e <= ripe}
        keep_since = self.now() - self.member_ttl_s
        wanted = {
            e for _, (_, epochs) in self.reports.values() for e, v in epochs.items() if not v[2]
        }
        for e, (x, n, when) in list(self.collected.items()):
            if when < keep_since:
                del self.collected[e]  # (every member has had the time to collect it)
            elif e in wanted:
                out[e] = (x, n, True)
        return hlc, out

    def on_report(self, sender: int, report: Report) -> None:
        if len(self.reports) > 4096 and sender not in self.reports:
            self._forget_silent()
        self.reports[sender] = (self.now(), report)
        self.left.discard(sender)  # (running again: a member again)

    def leave(self, peer: int) -> None:
        """``peer`` closed its replica (it said LEAVE): it holds nothing it could bring back,
        so it stops counting as a member now, not ``member_ttl`` after it was last seen; it
        counts again once it reports (the same id running again)."""
        if len(self.left) > 4096:
            self.left.clear()  # (forged senders: forget, do not grow)
        self.left.add(peer)
        self.reports.pop(peer, None)
        self.seen.pop(peer, None)

    def _forget_silent(self) -> None:
        since = self.now() - self.member_ttl_s
        for peer in [p for p, (t, _) in self.reports.items() if t < since]:
            del self.reports[peer]
        for peer in [p for p, t in self.seen.items() if t < since]:
            del self.seen[peer]

    def members(self, live: Iterable[int]) -> set[int]:
        """The live peers and every peer seen live or heard from within ``member_ttl`` s
        (one that has never reported blocks collection until it does), but those that left
        (:meth:`leave`) and have not reported since."""
        now = self.now()
        for p in live:
            if p not in self.left:
                self.seen[p] = now
        self._forget_silent()
        return set(self.seen) | set(self.reports)

    def collect(self, live: Iterable[int]) -> list[int]:
        """Collect every epoch that all members hold alike; returns the epochs collected."""
        members = self.members(live)
        mine_ripe = self._ripe(self.hlc_now())
        done = []
        for e in sorted(self.graves.epochs):
            if e > mine_ripe:
                break
            acc = self.graves.epochs[e]
            mine = (acc[0], acc[1])
            if all(self._agrees(m, e, mine) for m in members):
                n = self._drop(e)
                self.graves_collected += n
                self.collected[e] = (mine[0], mine[1], self.now())
                done.append(e)
        return done

    def _agrees(self, peer: int, e: int, mine: tuple[int, int]) -> bool:
        got = self.reports.get(peer)
        if got is None:
            return False
        hlc, epochs = got[1]
        theirs = epochs.get(e)
        return self._ripe(hlc) >= e and theirs is not None and theirs[:2] == mine
