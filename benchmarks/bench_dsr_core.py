"""Figures of one DSR replica and of delta replication, with no network.

    python benchmarks/bench_dsr_core.py            # full sizes (a few minutes)
    python benchmarks/bench_dsr_core.py --quick    # small sizes, to check the script runs

Beside each figure, the same work on a pycrdt (Yrs) document (``--no-pycrdt``: without):
the measured reason why attribute values are last-writer-wins registers here (README, "How
replication works").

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


# --- the same work on a pycrdt (Yrs) document: what the design card weighed ---------------
#
# One Doc; a root Map "nodes" of one Map per node (its attributes), a root Map "edges" of one
# Map per edge (its attributes, the RT pose as two lists). Every write is its own transaction,
# as a replica's write is; its update (the delta another replica applies) is collected by an
# observer, which is the encoding cost.


def _crdt_doc(nodes: int) -> tuple[Any, Any, list[bytes]]:
    from pycrdt import Doc, Map

    doc: Any = Doc()
    root = doc.get("nodes", type=Map)
    with doc.transaction():
        for i in range(nodes):
            root[str(i)] = Map({"name": f"o{i}", "type": "object"})
    updates: list[bytes] = []
    doc.sub = doc.observe(lambda e: updates.append(e.update))  # (kept: else it dies)
    return doc, root, updates


def crdt_local_writes(n: int) -> float:
    doc, root, updates = _crdt_doc(100)
    maps = [root[str(i)] for i in range(100)]
    t0 = time.perf_counter()
    for i in range(n):
        with doc.transaction():
            maps[i % 100]["pos_x"] = float(i)
    rate = n / (time.perf_counter() - t0)
    assert len(updates) == n
    return rate


def crdt_remote_applies(n: int) -> float:
    from pycrdt import Doc

    doc, root, updates = _crdt_doc(100)
    base = doc.get_update()
    updates.clear()
    maps = [root[str(i)] for i in range(100)]
    for i in range(n):
        with doc.transaction():
            maps[i % 100]["pos_x"] = float(i)
    r: Any = Doc()
    r.apply_update(base)
    t0 = time.perf_counter()
    for u in updates:
        r.apply_update(u)
    rate = n / (time.perf_counter() - t0)
    assert r.get_state() == doc.get_state()
    return rate


def crdt_memory_growth(n: int, nodes: int = 1000, attrs: int = 5) -> tuple[float, float, int]:
    doc, root, _ = _crdt_doc(nodes)
    doc.sub = None  # (no delta kept: the document's own growth)
    maps = [root[str(i)] for i in range(nodes)]
    names = [f"bench_attr_{k}" for k in range(attrs)]
    with doc.transaction():
        for m in maps:
            for a in names:
                m[a] = 0.0
    gc.collect()
    before = rss_mb()
    t0 = time.perf_counter()
    for i in range(n):
        with doc.transaction():
            maps[i % nodes][names[(i // nodes) % attrs]] = float(i)
    elapsed = time.perf_counter() - t0
    gc.collect()
    return rss_mb() - before, n / elapsed, len(doc.get_update())


def crdt_snapshot_join(nodes: int, edges: int) -> tuple[float, float, int]:
    from pycrdt import Doc, Map

    doc: Any = Doc()
    nmap = doc.get("nodes", type=Map)
    emap = doc.get("edges", type=Map)
    kinds = ["in", "on", "has", "is_near"]
    with doc.transaction():
        for i in range(nodes):
            nmap[str(i)] = Map({"name": f"o{i}", "type": "object", "level": 0})
        for i in range(1, nodes):
            emap[f"{(i - 1) // 4}/{i}/RT"] = Map(
                {"rt_translation": [float(i), 0.0, 0.0], "rt_rotation_euler_xyz": [0, 0, 0.1]}
            )
        for k in range(edges - (nodes - 1)):
            a, layer = k % nodes, k // nodes
            emap[f"{a}/{(a + 1 + layer) % nodes}/{kinds[layer % 4]}"] = Map()
    t0 = time.perf_counter()
    blob = doc.get_update()
    t1 = time.perf_counter()
    joiner: Any = Doc()
    joiner.apply_update(blob)
    t2 = time.perf_counter()
    assert len(joiner.get("edges", type=Map)) == edges
    return t1 - t0, t2 - t1, len(blob)


def crdt_delta_sizes() -> tuple[int, int]:
    from pycrdt import Map

    doc, root, updates = _crdt_doc(2)
    emap = doc.get("edges", type=Map)
    with doc.transaction():
        emap["0/1/RT"] = Map(
            {"rt_translation": [1.0, 2.0, 3.0], "rt_rotation_euler_xyz": [0.0] * 3}
        )
    edge = emap["0/1/RT"]
    updates.clear()
    with doc.transaction():
        root["1"]["pos_x"] = 1.25
    with doc.transaction():
        edge["rt_translation"] = [4.5, 5.5, 6.5]
        edge["rt_rotation_euler_xyz"] = [0.1, 0.2, 0.3]
    return len(updates[0]), len(updates[1])


def main() -> None:
    ap = bench_args(__doc__)
    ap.add_argument("--no-pycrdt", action="store_true", help="leave out the pycrdt column")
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
    if not args.no_pycrdt:
        pycrdt_rows(row, q)
    report("dsr_core", rows, args.out)


def pycrdt_rows(row: Any, q: bool) -> None:
    """The same work on a pycrdt (Yrs) document, beside each figure above."""
    row("pycrdt (Yrs): local attribute writes/s", crdt_local_writes(20_000 if q else 300_000),
        "/s", "", None)  # fmt: skip
    row("pycrdt (Yrs): remote updates applied/s", crdt_remote_applies(20_000 if q else 300_000),
        "/s", "", None)  # fmt: skip
    growth, rate, state = crdt_memory_growth(100_000 if q else 2_000_000)
    row("pycrdt (Yrs): RSS growth, the same overwrites", growth, "MB", "", None)
    row("pycrdt (Yrs):   (write rate during that run)", rate, "/s", "", None)
    row("pycrdt (Yrs):   (encoded document after them)", state, "B", "", None)
    enc, app, size = crdt_snapshot_join(1_000 if q else 10_000, 3_000 if q else 30_000)
    row("pycrdt (Yrs): snapshot encode", enc, "s", "", None)
    row("pycrdt (Yrs): snapshot apply at a joiner", app, "s", "", None)
    row("pycrdt (Yrs): snapshot size", size, "B", "", None)
    one, pose = crdt_delta_sizes()
    row("pycrdt (Yrs): bytes per delta, one float attribute", one, "B", "", None)
    row("pycrdt (Yrs): bytes per delta, one RT pose update", pose, "B", "", None)


if __name__ == "__main__":
    main()
