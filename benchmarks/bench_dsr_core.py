"""Figures of one DSR replica and of delta replication, with no network.

    python benchmarks/bench_dsr_core.py            # full sizes (about a minute)
    python benchmarks/bench_dsr_core.py --quick    # small sizes, to check the script runs

Writes benchmarks/results/dsr_core.json.
"""

from __future__ import annotations

import gc
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._common import bench_args, report, rss_mb
from dsr import Graph


class NullTransport:
    """Accepts and drops every payload, counting bytes (what a writer pays to publish)."""

    def __init__(self) -> None:
        self.payloads: list[bytes] = []
        self.keep = False
        self.bytes = 0

    def open(self, agent_id: int, handler: Any) -> None:
        pass

    def publish(self, payload: bytes) -> None:
        self.bytes += len(payload)
        if self.keep:
            self.payloads.append(payload)

    def send(self, peer: int, payload: bytes) -> None:
        self.publish(payload)

    def peers(self) -> frozenset[int]:
        return frozenset()

    def close(self) -> None:
        pass


def local_writes(n: int) -> float:
    g = Graph(1, transport=NullTransport())
    ids = [g.insert_node("object", f"o{i}") for i in range(100)]
    t0 = time.perf_counter()
    for i in range(n):
        g.set_attr(ids[i % 100], "pos_x", float(i))
    return n / (time.perf_counter() - t0)


def remote_applies(n: int) -> float:
    t = NullTransport()
    t.keep = True
    w = Graph(1, transport=t)
    ids = [w.insert_node("object", f"o{i}") for i in range(100)]
    snapshot = w.snapshot()
    t.payloads.clear()
    for i in range(n):
        w.set_attr(ids[i % 100], "pos_x", float(i))
    r = Graph(2)
    r.receive(snapshot)
    deltas = list(t.payloads)
    t0 = time.perf_counter()
    for p in deltas:
        r.receive(p)
    rate = n / (time.perf_counter() - t0)
    assert r.state_digest() == w.state_digest()
    return rate


def memory_growth(n: int, nodes: int = 1000, attrs: int = 5) -> tuple[float, float, float]:
    g = Graph(1, transport=NullTransport())
    ids = [g.insert_node("object", f"o{i}") for i in range(nodes)]
    names = [f"bench_attr_{k}" for k in range(attrs)]
    for nid in ids:  # every key written once: what remains is pure overwrite cost
        for a in names:
            g.set_attr(nid, a, 0.0)
    gc.collect()
    before = rss_mb()
    t0 = time.perf_counter()
    for i in range(n):
        g.set_attr(ids[i % nodes], names[(i // nodes) % attrs], float(i))
    elapsed = time.perf_counter() - t0
    gc.collect()
    return rss_mb() - before, n / elapsed, before


def big_graph(nodes: int, edges: int) -> Graph:
    g = Graph(1)
    with g.batch():
        root = g.insert_node("root", "root", {"level": 0})
        ids = [root]
        for i in range(1, nodes):
            nid = g.insert_node("object", f"o{i}")
            ids.append(nid)
            g.rt.insert_or_assign(ids[(i - 1) // 4], nid, [i, 0, 0], [0, 0, 0.1])
        extra = edges - (nodes - 1)
        kinds = ["in", "on", "has", "is_near"]
        for k in range(extra):
            a, layer = k % nodes, k // nodes
            g.insert_or_assign_edge(ids[a], ids[(a + 1 + layer) % nodes], kinds[layer % 4])
    return g


def snapshot_join(nodes: int, edges: int) -> tuple[float, float, int]:
    g = big_graph(nodes, edges)
    t0 = time.perf_counter()
    blob = g.snapshot()
    t1 = time.perf_counter()
    joiner = Graph(2)
    joiner.receive(blob)
    t2 = time.perf_counter()
    assert joiner.state_digest() == g.state_digest()
    assert len(joiner.edges()) == edges
    return t1 - t0, t2 - t1, len(blob)


def delta_sizes() -> tuple[int, int]:
    t = NullTransport()
    t.keep = True
    g = Graph(1000, transport=t)
    g.insert_node("root", "root")
    cam = g.insert_node("rgbd", "camera")
    g.rt.insert_or_assign("root", cam, [1, 2, 3], [0, 0, 0])
    t.payloads.clear()
    g.set_attr(cam, "pos_x", 1.25)
    g.rt.insert_or_assign("root", cam, [4.5, 5.5, 6.5], [0.1, 0.2, 0.3])
    return len(t.payloads[0]), len(t.payloads[1])


def main() -> None:
    ap = bench_args(__doc__)
    args = ap.parse_args()
    q = args.quick
    rows: list[dict[str, Any]] = []

    def row(figure: str, value: float | int, unit: str, goal: str, ok: bool | None) -> None:
        rows.append({"figure": figure, "value": value, "unit": unit, "goal": goal, "ok": ok})

    lw = local_writes(20_000 if q else 300_000)
    row(
        "local attribute writes/s, one replica (encoding included)",
        lw,
        "/s",
        ">= 50000",
        lw >= 50_000,
    )
    ra = remote_applies(20_000 if q else 300_000)
    row("remote attribute deltas applied/s", ra, "/s", ">= 50000", ra >= 50_000)
    growth, rate, base = memory_growth(100_000 if q else 2_000_000)
    row("RSS growth, overwrites over 1000 nodes x 5 attrs", growth, "MB", "<= 32", growth <= 32)
    row("  (RSS of the process before the overwrites)", base, "MB", "", None)
    row("  (write rate during that run)", rate, "/s", "", None)
    enc, app, size = snapshot_join(1_000 if q else 10_000, 3_000 if q else 30_000)
    row("snapshot 10k nodes / 30k edges: encode", enc, "s", "", None)
    row("snapshot 10k nodes / 30k edges: apply at a joiner", app, "s", "", None)
    row("snapshot encode + apply", enc + app, "s", "<= 0.5", enc + app <= 0.5)
    row("snapshot size", size, "B", "", None)
    one, pose = delta_sizes()
    row("bytes per delta: one float attribute", one, "B", "<= 64", one <= 64)
    row("bytes per delta: one RT pose update", pose, "B", "<= 96", pose <= 96)
    report("dsr_core", rows, args.out)


if __name__ == "__main__":
    main()
