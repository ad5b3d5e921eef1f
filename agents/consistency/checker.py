"""The checker: the recorded history against what every replica holds at the end.

In the spirit of Jepsen's set-full checker, every acknowledged write is classified by what
each replica's final registers (:func:`dsr.invariants.registers`) say of each register it
wrote:

* **stable**: every replica holds the write's own stamp;
* **superseded**: some replica holds a larger stamp on the register, or a grave of the node
  the register belongs to, or (an edge attribute) a later incarnation of its edge: the
  documented rule says that write wins;
* **lost**: some replica holds nothing, or a *smaller* stamp, and nothing that wins;
* **indeterminate**: written by an incarnation that was killed and held by no replica at all
  (acknowledged locally, never published: a crash loses what it had not sent yet).

Arrivals (when each register value reached each replica) give the latency from a write to
visible at every replica, and, for each heal, the time until every write made before it was
visible everywhere. A write's visibility at a replica is the first arrival there of its
register with a stamp at least its own (or of its node's grave).
"""

from __future__ import annotations

import bisect
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from collections.abc import Set as AbstractSet
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.consistency.workload import Write
from dsr._graves import epoch_of

__all__ = ["Arrivals", "Verdict", "check", "classify", "visible_times"]

Key = tuple[Any, ...]
Stamp = tuple[int, int]
_NEVER = (1 << 63, 0)


def _nodes_of(key: Key) -> tuple[int, ...]:
    k = key[0]
    if k in ("N", "G", "A"):
        return (key[1],)
    return (key[1], key[2])


def _collected_nodes(
    writes: Sequence[Write], collected: Mapping[int, AbstractSet[int]]
) -> dict[int, set[int]]:
    """Per replica: the nodes deleted by a write whose grave epoch that replica collected."""
    deletes = [(k[1], epoch_of(w.stamp[0])) for w in writes for k in w.keys if k[0] == "G"]
    return {a: {n for n, e in deletes if e in epochs} for a, epochs in collected.items()}


def classify(w: Write, regs: Mapping[Key, Stamp], gone: AbstractSet[int] = frozenset()) -> str:
    """``present``, ``superseded`` or ``lost`` at one replica holding ``regs``; ``gone``: the
    nodes whose graves that replica collected (their deletes stand without a grave)."""
    worst = "present"
    for key in w.keys:
        if key[0] == "G" and key[1] in gone and ("N", key[1]) not in regs:
            continue  # the delete stands; its grave was collected
        if key[0] != "G" and any(("G", n) in regs or n in gone for n in _nodes_of(key)):
            worst = "superseded"
            continue
        s = regs.get(key)
        if key[0] == "B":
            e = regs.get(("E", *key[1:4]))
            if e is not None and e > w.stamp:
                worst = "superseded"
                continue
        if s == w.stamp:
            continue
        if s is not None and (s > w.stamp or key[0] in ("N", "G")):
            worst = "superseded"
            continue
        return "lost"
    return worst


class Arrivals:
    """When register values arrived at one replica: per register, times and the running
    maximum of the stamps that arrived (so 'first time a stamp >= s was here' is a bisect)."""

    def __init__(self, rows: Iterable[Sequence[Any]]) -> None:
        by_key: dict[Key, list[tuple[int, Stamp]]] = defaultdict(list)
        graves: dict[int, int] = {}
        deletes: dict[Key, list[int]] = defaultdict(list)
        for t, key, hlc, agent in rows:
            k = tuple(key)
            if k[0] == "G":  # a delete event, or a grave a join's snapshot brought
                graves[k[1]] = min(graves.get(k[1], t), t)
            elif hlc is None:
                deletes[k].append(t)
            else:
                by_key[k].append((t, (hlc, agent)))
        self.times: dict[Key, list[int]] = {}
        self.maxes: dict[Key, list[Stamp]] = {}
        for k, xs in by_key.items():
            xs.sort()
            best: Stamp = (0, 0)
            ts, ms = [], []
            for t, s in xs:
                best = max(best, s)
                ts.append(t)
                ms.append(best)
            self.times[k], self.maxes[k] = ts, ms
        self.graves = graves
        self.deletes = {k: sorted(v) for k, v in deletes.items()}

    def visible(self, w: Write) -> int | None:
        """When ``w`` (or what supersedes it) was first visible here; None: never seen."""
        p = w.probe
        best: int | None = None
        for n in _nodes_of(p):
            g = self.graves.get(n)
            if g is not None:
                best = g if best is None else min(best, g)
        if p[0] == "G":
            return best
        ts: list[int | None] = [best, self._first(p, w.stamp)]
        if p[0] == "E":  # an edge delete: the first delete event after it was issued
            dels = self.deletes.get(p, [])
            i = bisect.bisect_left(dels, w.t_issue)
            ts.append(dels[i] if i < len(dels) else None)
        elif p[0] == "B":  # or a later incarnation of its edge (a join's snapshot shows it)
            ts.append(self._first(("E", *p[1:4]), (w.stamp[0], w.stamp[1] + 1)))
        found = [t for t in ts if t is not None]
        return min(found) if found else None

    def _first(self, key: Key, stamp: Stamp) -> int | None:
        """When a stamp >= ``stamp`` first arrived here on register ``key``."""
        ms = self.maxes.get(key)
        if ms is None:
            return None
        i = bisect.bisect_left(ms, stamp)
        return self.times[key][i] if i < len(ms) else None


def visible_times(writes: Sequence[Write], arrivals: Mapping[int, Arrivals]) -> list[int | None]:
    """For each write: when it was visible at every replica (None: not seen at one)."""
    out: list[int | None] = []
    for w in writes:
        latest = w.t_ack
        for agent, arr in arrivals.items():
            if agent == w.agent:
                continue
            t = arr.visible(w)
            if t is None:
                latest = -1
                break
            latest = max(latest, t)
        out.append(None if latest < 0 else max(latest, w.t_ack))
    return out


@dataclass
class Verdict:
    """What the checker found. ``consistent``: nothing lost, one digest, no violation."""

    counts: dict[str, int]
    lost: list[dict[str, Any]]
    digests: dict[int, str]
    divergent: list[int]
    divergent_registers: int
    violations: dict[int, list[str]]
    latency_ms: dict[str, float]
    quiet_latency_ms: dict[str, float]
    heals: list[dict[str, Any]]
    unobserved: int
    failed: int
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def consistent(self) -> bool:
        return (
            self.counts.get("lost", 0) == 0
            and not self.divergent
            and self.divergent_registers == 0
            and not any(self.violations.values())
        )


def _pcts(xs: Sequence[float]) -> dict[str, float]:
    if not xs:
        return {"n": 0}
    a = np.asarray(xs, dtype=float)
    return {
        "n": len(xs),
        "p50": float(np.percentile(a, 50)),
        "p90": float(np.percentile(a, 90)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


def check(
    writes: Sequence[tuple[int, Write]],
    finals: Mapping[int, Mapping[Key, Stamp]],
    digests: Mapping[int, str],
    violations: Mapping[int, list[str]],
    arrivals: Mapping[int, Arrivals],
    killed: set[tuple[int, int]],
    fault_windows: Sequence[tuple[int, int]],
    heals: Sequence[tuple[str, int]],
    collected: Mapping[int, AbstractSet[int]] | None = None,
) -> Verdict:
    """Judge a run. ``writes``: (incarnation, write) of every replica; ``finals``: each
    replica's registers at the end; ``killed``: (agent, incarnation) killed with SIGKILL;
    ``fault_windows``: (start, end) monotonic ns of every fault; ``heals``: (what, t_ns);
    ``collected``: the grave epochs each replica collected (dsr._graves)."""
    counts: dict[str, int] = defaultdict(int)
    lost: list[dict[str, Any]] = []
    acked = [(inc, w) for inc, w in writes if w.ok]
    failed = len(writes) - len(acked)
    gone = _collected_nodes([w for _, w in acked], collected or {})
    for inc, w in acked:
        per = {a: classify(w, regs, gone.get(a, frozenset())) for a, regs in finals.items()}
        states = set(per.values())
        if "lost" in states:
            nowhere = all(s == "lost" for s in per.values())
            if nowhere and (w.agent, inc) in killed:
                counts["indeterminate"] += 1
                continue
            counts["lost"] += 1
            if len(lost) < 200:
                lost.append(
                    {
                        "agent": w.agent,
                        "incarnation": inc,
                        "seq": w.seq,
                        "op": w.op,
                        "keys": [list(k) for k in w.keys],
                        "stamp": list(w.stamp),
                        "lost_at": sorted(a for a, s in per.items() if s == "lost"),
                    }
                )
        elif states == {"present"}:
            counts["stable"] += 1
        else:
            counts["superseded"] += 1
    # divergence: replicas whose digest is not the most common one; registers that differ
    common = max(set(digests.values()), key=list(digests.values()).count) if digests else ""
    divergent = sorted(a for a, d in digests.items() if d != common)
    keys = set().union(*(set(r) for r in finals.values())) if finals else set()
    anywhere_gone = set().union(*gone.values()) if gone else set()
    divergent_registers = sum(
        1
        for k in keys
        if not (k[0] == "G" and k[1] in anywhere_gone)  # (collected one tick apart)
        and len({regs.get(k) for regs in finals.values()}) > 1
    )
    # latency: write -> visible at every replica
    ws = [w for _, w in acked]
    vis = visible_times(ws, arrivals)
    lat, quiet = [], []
    unobserved = 0
    windows = sorted(fault_windows)
    for w, t in zip(ws, vis, strict=True):
        if t is None:
            unobserved += 1
            continue
        ms = (t - w.t_issue) / 1e6
        lat.append(ms)
        if not any(a - 1_000_000_000 <= w.t_issue <= b + 1_000_000_000 for a, b in windows):
            quiet.append(ms)
    heal_rows = []
    for what, th in heals:
        before = [t for w, t in zip(ws, vis, strict=True) if w.t_issue < th and t is not None]
        unseen = sum(1 for w, t in zip(ws, vis, strict=True) if w.t_issue < th and t is None)
        after = [t for t in before if t > th]
        heal_rows.append(
            {
                "fault": what,
                "t_ns": th,
                "converged_ms": (max(after) - th) / 1e6 if after else 0.0,
                "writes_pending_at_heal": len(after),
                "unobserved": unseen,
            }
        )
    # a restarted replica's new writes: visible everywhere how soon, in its first second
    first: dict[str, list[float]] = defaultdict(list)
    start: dict[tuple[int, int], int] = {}
    for inc, w in acked:
        if inc > 0:
            start[(w.agent, inc)] = min(start.get((w.agent, inc), w.t_issue), w.t_issue)
    for (inc, w), t in zip(acked, vis, strict=True):
        if inc > 0 and t is not None and w.t_issue - start[(w.agent, inc)] <= 1_000_000_000:
            first[f"{w.agent}.{inc}"].append((t - w.t_issue) / 1e6)
    step = max(1, len(lat) // 50_000)
    return Verdict(
        extra={
            "latencies_ms": lat[::step],
            "restarted_first_second_ms": {k: _pcts(v) for k, v in first.items()},
        },
        counts=dict(counts),
        lost=lost,
        digests=dict(digests),
        divergent=divergent,
        divergent_registers=divergent_registers,
        violations={a: list(v) for a, v in violations.items()},
        latency_ms=_pcts(lat),
        quiet_latency_ms=_pcts(quiet),
        heals=heal_rows,
        unobserved=unobserved,
        failed=failed,
    )
