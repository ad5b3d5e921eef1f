"""Figures of a consistency run besides the checker's verdict: memory, resync bytes, restarts,
the reference scenarios. Each is a function of what the run recorded (the replicas'
statuses, the fault log, the writes and the verdict)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from agents.consistency.checker import Verdict
from agents.consistency.faults import Fault, FaultRecord
from agents.consistency.scenarios import SCENARIOS
from agents.consistency.workload import Write

__all__ = ["restarts", "resync", "rss_growth", "scenario", "sent", "sync_sent"]

Timeline = Sequence[Mapping[str, Any]]


def rss_growth(timeline: Timeline) -> dict[str, float]:
    """Per replica: RSS at the end minus RSS one minute in (or at its first status)."""
    out: dict[str, float] = {}
    by: dict[int, list[Mapping[str, Any]]] = {}
    for row in timeline:
        by.setdefault(row["agent"], []).append(row)
    for a, rows in by.items():
        t0 = rows[0]["t"]
        after = [r for r in rows if r["t"] - t0 >= 60e9] or rows
        out[str(a)] = rows[-1]["rss_mb"] - after[0]["rss_mb"]
    return out


def _last(timeline: Timeline, agent: int, t: int) -> Mapping[str, Any] | None:
    rows = [r for r in timeline if r["agent"] == agent and r["t"] <= t]
    return rows[-1] if rows else None


def sent(timeline: Timeline, agents: Sequence[int], t: int) -> int:
    """Payload bytes every replica had put by ``t`` (from their statuses)."""
    total = 0
    for a in agents:
        row = _last(timeline, a, t)
        total += int(row["bytes_out"]) if row else 0
    return total


def sync_sent(timeline: Timeline, agents: Sequence[int], t: int) -> dict[str, int]:
    """Sync bytes (digests, summaries, entries, snapshots) every replica had sent by ``t``."""
    out: dict[str, int] = {}
    for a in agents:
        row = _last(timeline, a, t)
        for k, v in (row.get("sync_bytes") or {}).items() if row else ():
            out[k] = out.get(k, 0) + int(v)
    return out


def resync(
    records: Sequence[FaultRecord],
    verdict: Verdict,
    writes: Sequence[tuple[int, Write]],
    timeline: Timeline,
    agents: Sequence[int],
    t_end: int,
) -> list[dict[str, Any]]:
    """Per healed partition: the bytes put beyond the steady rate from the heal until
    converged (+0.5 s), against what a write costs as a delta (all its peers included), and
    the sync bytes of that window by kind."""
    out = []
    acked = [w for _, w in writes if w.ok]
    per_write = sent(timeline, agents, t_end) / len(acked) if acked else 0.0
    heals = {h["t_ns"]: h for h in verdict.heals}
    for rec in records:
        if rec.kind not in ("partition", "split") or rec.start_ns is None or not rec.end_ns:
            continue
        h = heals.get(rec.end_ns)
        window = int(((h["converged_ms"] if h else 0.0) / 1e3 + 0.5) * 1e9)
        a, b = rec.start_ns, rec.end_ns
        rate = (sent(timeline, agents, a) - sent(timeline, agents, a - 3_000_000_000)) / 3e9
        extra = max(
            0.0, sent(timeline, agents, b + window) - sent(timeline, agents, b) - rate * window
        )
        changed = len({k for w in acked if a <= w.t_issue <= b for k in w.keys})
        s0, s1 = sync_sent(timeline, agents, b), sync_sent(timeline, agents, b + window)
        out.append(
            {
                "fault": rec.fault,
                "registers_changed": changed,
                "resync_bytes": extra,
                "bytes_per_changed_register": extra / changed if changed else 0.0,
                "delta_bytes_per_write": per_write,
                "sync_bytes": {k: v - s0.get(k, 0) for k, v in s1.items()},
            }
        )
    return out


def restarts(
    records: Sequence[FaultRecord],
    faults: Mapping[str, Fault],
    heals: Sequence[tuple[str, int]],
    verdict: Verdict,
) -> list[dict[str, Any]]:
    """Per kill -9: from the restart to the new process joined, and how soon its new writes
    were visible everywhere in its first second."""
    out = []
    ready = sorted((t, what) for what, t in heals if what.endswith(" ready"))
    firsts = verdict.extra.get("restarted_first_second_ms", {})
    incarnation: dict[int, int] = {}
    for rec in records:
        f = faults.get(rec.fault)
        if rec.kind != "kill" or not rec.end_ns or f is None:
            continue
        for r in sorted(f.replicas):
            incarnation[r] = incarnation.get(r, 0) + 1
            t = next(
                (t for t, what in ready if what == f"replica {r} ready" and t >= rec.end_ns),
                None,
            )
            out.append(
                {
                    "replica": r,
                    "down_ms": (rec.end_ns - (rec.start_ns or rec.end_ns)) / 1e6,
                    "restart_to_ready_ms": None if t is None else (t - rec.end_ns) / 1e6,
                    "new_writes_visible_ms": firsts.get(f"{r}.{incarnation[r]}", {}),
                }
            )
    return out


def scenario(
    name: str, done: Sequence[int], t_go: int, t_settled: int | None, digests: Mapping[int, str]
) -> dict[str, Any]:
    """A reference scenario: until every replica finished, until they agreed, how many agree."""
    values = list(digests.values())
    common = max(set(values), key=values.count) if values else ""
    return {
        "name": name,
        "ops_per_replica": SCENARIOS[name].ops,
        "wall_s": (max(done) - t_go) / 1e9 if done and all(done) else None,
        "agreed_s": None if t_settled is None else (t_settled - t_go) / 1e9,
        "agreement": sum(d == common for d in values) / len(values) if values else 0.0,
    }
