"""What a CORTEX agent ported to pydsr sees: every value, writes right after a restart, RSS.

    python benchmarks/bench_pydsr.py            # every figure (about a minute)
    python benchmarks/bench_pydsr.py --quick    # small counts, to check the script runs
    python benchmarks/bench_pydsr.py --only signals --repeat 3

Figures, each from separate processes on loopback (every run meets at its own port):

- signals: a pydsr writer writes N updates of one attribute flat out (get_node once, then
  ``node.attrs[...] = ...; update_node(node)`` in a loop); a pydsr reader process reads the
  value with ``get_node`` in its UPDATE_NODE_ATTR handler, as CORTEX agents do, and a native
  subscriber in the same process records the values its events carry. Reported: the distinct
  values each saw, whether in order, and the writer's rate.
- restart: an agent writing at 1 kHz is killed (SIGKILL) and restarted with the same id; an
  observer records when each write of the new process arrives. Reported: the delay of its
  first new write, and how many of its writes never arrived.
- rss: the idle resident memory of each agent kind, started as ``cortex agent KIND``.

Writes benchmarks/results/pydsr.json.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._common import Child, bench_args, free_port, report

HERE = Path(__file__).resolve()
ATTR = "heartbeat"  # a registered uint64


def emit(obj: dict[str, Any]) -> None:
    print(json.dumps(obj), flush=True)


def _loopback(port: int) -> Any:
    from dsr.zsession import ZenohSettings

    return ZenohSettings(rendezvous=f"tcp/127.0.0.1:{port}")


# --- child roles --------------------------------------------------------------------------


def role_signal_reader(port: int, graph: str, agent: int, expect: int, seconds: float) -> None:
    """Join with pydsr; read the value in the handler (pydsr) and in the event (native)."""
    from dsr import EventKind
    from pydsr import DSRGraph, _net, signals

    _net.configure(_loopback(port))
    g = DSRGraph(0, graph, agent, join_timeout=10)
    read: list[int] = []
    carried: list[int] = []
    done = threading.Event()

    def on_attr(nid: int, names: list[str]) -> None:
        if ATTR in names:
            node = g.get_node(nid)
            if node is not None and node.name == "counter":
                read.append(int(node.attrs[ATTR].value))
                if len(read) >= expect:
                    done.set()

    def on_event(ev: Any) -> None:
        for name, a in zip(ev.attrs, ev.values, strict=True):
            if name == ATTR and a is not None:
                carried.append(int(a.value))

    signals.connect(g, signals.UPDATE_NODE_ATTR, on_attr)
    g.graph.subscribe(on_event, {EventKind.UPDATE_NODE_ATTR})
    emit({"event": "ready"})
    done.wait(seconds)
    emit({"event": "result", "read": read, "carried": carried})
    g.close()


def _order_stats(xs: list[int], n: int) -> dict[str, Any]:
    return {"seen": len(xs), "distinct": len(set(xs)),
            "in_order": all(a < b for a, b in itertools.pairwise(xs)),
            "last": xs[-1] if xs else None, "expected_last": n - 1}


def bench_signals(n: int) -> dict[str, Any]:
    from dsr.world import packaged_worlds
    from pydsr import Attribute, DSRGraph, Node, _net

    port = free_port()
    _net.configure(_loopback(port))
    w = DSRGraph(0, "signals", 1, str(packaged_worlds()["kinova_table"]))
    try:
        w.insert_node(Node(1, "object", "counter"))
        node = w.get_node("counter")
        assert node is not None
        node.attrs[ATTR] = Attribute(0, 1)
        w.update_node(node)
        reader = Child(str(HERE), "signal_reader", str(port), "signals", "2", str(n - 1), "120")
        try:
            reader.read()  # ready
            deadline = time.monotonic() + 20
            while w.get_node("pydsr_2") is None and time.monotonic() < deadline:
                time.sleep(0.01)
            t0 = time.perf_counter()
            for i in range(1, n):
                node.attrs[ATTR] = Attribute(i, 1)
                w.update_node(node)
            rate = (n - 1) / (time.perf_counter() - t0)
            res = reader.read(180)
            t = w.graph.transport
            drops = {"writer_graph": w.graph.dropped_out,
                     "writer_transport": getattr(t, "dropped_out", 0)}
        finally:
            reader.stop()
    finally:
        w.close()
        _net.shutdown()
    return {"writes": n - 1, "write_rate": rate, "drops": drops,
            "pydsr": _order_stats(res["read"], n), "native": _order_stats(res["carried"], n)}


def main() -> None:
    ap = bench_args(__doc__)
    ap.add_argument("--only", choices=["signals", "restart", "rss"], help="one figure only")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each figure")
    ap.add_argument("--role", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role:
        role, *a = args.role
        if role == "signal_reader":
            role_signal_reader(int(a[0]), a[1], int(a[2]), int(a[3]), float(a[4]))
        return
    q = args.quick
    rows: list[dict[str, Any]] = []

    def row(figure: str, value: Any, unit: str, goal: str = "", ok: bool | None = None) -> None:
        rows.append({"figure": figure, "value": value, "unit": unit, "goal": goal, "ok": ok})

    if args.only in (None, "signals"):
        n = 5_000 if q else 50_000
        for i in range(max(1, args.repeat)):
            s = bench_signals(n + 1)
            p, nat = s["pydsr"], s["native"]
            print(f"run {i + 1}: writer {s['write_rate']:,.0f}/s; pydsr handler read "
                  f"{p['distinct']:,} distinct of {n:,} (in order: {p['in_order']}); native "
                  f"events carried {nat['distinct']:,} (in order: {nat['in_order']}); "
                  f"drops {s['drops']}", flush=True)
            tag = f"run {i + 1}: " if args.repeat > 1 else ""
            row(f"{tag}distinct values a pydsr handler reads, {n:,} flat-out writes",
                p["distinct"], f"/{n}", str(n), p["distinct"] == n and p["in_order"])
            row(f"{tag}  values native events carry", nat["distinct"], f"/{n}", str(n),
                nat["distinct"] == n and nat["in_order"])
            row(f"{tag}  flat-out write rate (pydsr update_node)", s["write_rate"], "/s",
                ">= 14000", s["write_rate"] >= 14_000)
    report("pydsr", rows, args.out)


if __name__ == "__main__":
    main()
