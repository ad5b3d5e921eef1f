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
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._common import Child, bench_args, emit, report
from dsr.zenoh.testing import free_port
from dsr.zenoh.testing import loopback_settings as loopback

HERE = Path(__file__).resolve()
ATTR = "heartbeat"  # a registered uint64


# --- child roles --------------------------------------------------------------------------


def role_signal_reader(
    port: int, graph: str, agent: int, expect: int, seconds: float, per_update: bool
) -> None:
    """Join with pydsr; read the value in the handler (pydsr) and in the event (native)."""
    from dsr import EventKind
    from pydsr import DSRGraph, _net, signals

    _net.configure(loopback(port))
    g = DSRGraph(0, graph, agent, join_timeout=10, per_update_signals=per_update)
    read: list[int] = []
    carried: list[int] = []
    done = threading.Event()
    last_ns = [0]

    def on_attr(nid: int, names: list[str]) -> None:
        if ATTR in names:
            node = g.get_node(nid)
            if node is not None and node.name == "counter":
                read.append(int(node.attrs[ATTR].value))
                if read[-1] >= expect:
                    last_ns[0] = time.monotonic_ns()
                    done.set()

    def on_event(ev: Any) -> None:
        for name, a in zip(ev.attrs, ev.values, strict=True):
            if name == ATTR and a is not None:
                carried.append(int(a.value))

    signals.connect(g, signals.UPDATE_NODE_ATTR, on_attr)
    g.graph.subscribe(on_event, {EventKind.UPDATE_NODE_ATTR})
    cpu0 = time.process_time()
    emit({"event": "ready"})
    done.wait(seconds)
    t = g.graph.transport
    emit(
        {
            "event": "result",
            "read": read,
            "carried": carried,
            "last_ns": last_ns[0],
            "cpu_s": time.process_time() - cpu0,
            "counted_drops": {
                "reader_inbox": getattr(t, "dropped_in", 0),
                "reader_rejected": g.graph.stats()["rejected"],
                "reader_malformed": g.graph.malformed + getattr(t, "malformed", 0),
            },
        }
    )
    g.close()


def _order_stats(xs: list[int], n: int) -> dict[str, Any]:
    gaps = [(a, b) for a, b in itertools.pairwise([0, *sorted(set(xs))]) if b - a > 1]
    return {
        "seen": len(xs),
        "distinct": len(set(xs)),
        "gaps": gaps[:10],
        "in_order": all(a < b for a, b in itertools.pairwise(xs)),
        "last": xs[-1] if xs else None,
        "expected_last": n,
    }


def bench_signals(n: int, per_update: bool = True) -> dict[str, Any]:
    """``n`` flat-out pydsr writes of one attribute to a reader process (see the module)."""
    from dsr.presence import agent_node_name
    from dsr.world import packaged_worlds
    from pydsr import Attribute, DSRGraph, Node, _net

    port = free_port()
    _net.configure(loopback(port))
    w = DSRGraph(0, "signals", 1, str(packaged_worlds()["kinova_table"]))
    try:
        w.insert_node(Node(1, "object", "counter"))
        node = w.get_node("counter")
        assert node is not None
        node.attrs[ATTR] = Attribute(0, 1)
        w.update_node(node)
        reader = Child(
            str(HERE),
            "signal_reader",
            str(port),
            "signals",
            "2",
            str(n),
            "180",
            "1" if per_update else "0",
        )
        try:
            reader.read()  # ready
            deadline = time.monotonic() + 20
            while w.get_node(agent_node_name(2)) is None:  # the reader is in the graph
                if time.monotonic() > deadline:
                    raise RuntimeError("the reader never appeared in the writer's graph")
                time.sleep(0.01)
            t0_ns = time.monotonic_ns()
            t0 = time.perf_counter()
            for i in range(1, n + 1):
                node.attrs[ATTR] = Attribute(i, 1)
                w.update_node(node)
            rate = n / (time.perf_counter() - t0)
            res = reader.read(240)
            t = w.graph.transport
            drops = {
                "writer_graph": w.graph.dropped_out,
                "writer_transport": getattr(t, "dropped_out", 0),
                **res["counted_drops"],
            }
        finally:
            reader.stop()
    finally:
        w.close()
        _net.shutdown()
    done_s = (res["last_ns"] - t0_ns) / 1e9 if res["last_ns"] else float("nan")
    return {
        "writes": n,
        "write_rate": rate,
        "delivered_rate": n / done_s,
        "drops": drops,
        "reader_cpu_us": res["cpu_s"] / n * 1e6,
        "pydsr": _order_stats(res["read"], n),
        "native": _order_stats(res["carried"], n),
    }


RESTART_WRITER = """
import json, sys, time
from pydsr import Attribute, DSRGraph, Node, _net
from dsr.zenoh.session import ZenohSettings
_net.configure(ZenohSettings(rendezvous=sys.argv[2]))
g = DSRGraph(0, "restart", 30, sys.argv[1])  # the same command each time: with its file
node = g.get_node("counter")
if node is None:
    g.insert_node(Node(30, "object", "counter"))
    node = g.get_node("counter")
count = node.attrs["heartbeat"].value if "heartbeat" in node.attrs else 0
print(json.dumps({"event": "ready", "count": count}), flush=True)
period, next_t = 0.001, time.monotonic()
while True:  # 1 kHz
    count += 1
    node.attrs["heartbeat"] = Attribute(count, 30)
    g.update_node(node)
    next_t += period
    time.sleep(max(0.0, next_t - time.monotonic()))
"""


def bench_restart(rounds: int) -> list[dict[str, Any]]:
    """A pydsr writer with its world file at 1 kHz, killed and restarted with the same id
    ``rounds`` times; an observer replica (visible, as a pydsr reader is) records when each
    value arrives. Anti-entropy runs as agents run it (every 1 s)."""
    import subprocess

    from dsr import EventKind, Graph
    from dsr.world import packaged_worlds
    from dsr.zenoh.session import open_session
    from dsr.zenoh.transport import ZenohTransport

    port = free_port()
    rendezvous = f"tcp/127.0.0.1:{port}"
    world = str(packaged_worlds()["kinova_table"])

    def writer() -> tuple[subprocess.Popen[str], int]:
        p = subprocess.Popen(
            [sys.executable, "-c", RESTART_WRITER, world, rendezvous],
            stdout=subprocess.PIPE,
            text=True,
            stdin=subprocess.DEVNULL,
            cwd=HERE.parents[1],
        )
        assert p.stdout is not None
        return p, int(json.loads(p.stdout.readline())["count"])

    first, _ = writer()
    s = open_session(loopback(port))
    obs = Graph(31, "restart", transport=ZenohTransport(s, "restart"))
    obs.join(timeout=10)
    obs.start_anti_entropy(1.0)
    arrivals: dict[int, tuple[int, int]] = {}  # value -> (arrival ns, the writer's stamp ns)

    def on(ev: Any) -> None:
        now = time.time_ns()
        for name, a in zip(ev.attrs, ev.values, strict=True):
            if name == ATTR and a is not None and a.value not in arrivals:
                arrivals[a.value] = (now, a.timestamp)

    obs.subscribe(on, {EventKind.UPDATE_NODE_ATTR})
    out = []
    proc = first
    try:
        for _ in range(rounds):
            time.sleep(1.0)
            proc.kill()
            proc.wait(timeout=10)
            proc, c0 = writer()
            time.sleep(2.0)  # ~2,000 writes of the new process
            new = sorted(v for v in arrivals if v > c0)
            first_new = arrivals.get(c0 + 1)
            top = new[-1] if new else c0
            lost = (top - c0) - len(new)
            out.append(
                {
                    "first_write_delay_ms": (first_new[0] - first_new[1]) / 1e6
                    if first_new
                    else float("nan"),
                    "first_seen": new[0] if new else None,
                    "expected_first": c0 + 1,
                    "written_seen": len(new),
                    "lost": lost,
                }
            )
    finally:
        proc.kill()
        proc.wait(timeout=10)
        obs.close()
        s.close()
    return out


HEAVY = ("scipy", "cv2", "pybullet", "matplotlib", "mediapipe")


def bench_rss(settle_s: float) -> dict[str, dict[str, Any]]:
    """Each agent kind as ``cortex agent run KIND`` beside a keeper holding the packaged
    world: its resident memory once ready and idle for ``settle_s``, and which of the heavy
    libraries it loaded (from /proc/PID/maps)."""
    import subprocess

    port = free_port()
    env = {**os.environ, "CORTEX_ZENOH_RENDEZVOUS": f"tcp/127.0.0.1:{port}"}
    cortex = [sys.executable, "-m", "agents.cli", "agent", "run"]

    def start(kind: str, aid: int, *sets: str) -> subprocess.Popen[str]:
        cmd = [*cortex, kind, "--id", str(aid), "--graph", "rss", "--set", "join_timeout=5"]
        for x in sets:
            cmd += ["--set", x]
        p = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            env=env,
            stdin=subprocess.DEVNULL,
            cwd=HERE.parents[1],
        )
        assert p.stdout is not None
        for line in p.stdout:
            if '"ready"' in line:
                return p
        raise RuntimeError(f"cortex agent run {kind} exited with {p.wait()}")

    keeper = start("idle", 1, "seed_world=kinova_table", "join_timeout=0.5")
    out: dict[str, dict[str, Any]] = {}
    try:
        for i, kind in enumerate(
            [
                "idle",
                "heartbeat",
                "mission-manager",
                "arm-controller",
                "scene-estimator",
                "simulation-handler",
                "hand-detector",
            ]
        ):
            p = start(kind, 10 + i)
            try:
                time.sleep(settle_s)
                status = Path(f"/proc/{p.pid}/status").read_text()
                rss_kb = int(status.split("VmRSS:")[1].split()[0])
                maps = Path(f"/proc/{p.pid}/maps").read_text()
                out[kind] = {
                    "rss_mib": rss_kb / 1024,
                    "heavy": [h for h in HEAVY if f"/{h}" in maps],
                }
            finally:
                stop_s = _stop(p)
                if kind in out:
                    out[kind]["stop_s"] = stop_s
    finally:
        _stop(keeper)
    return out


def _stop(p: Any, timeout: float = 10.0) -> float | None:
    """SIGTERM, then the seconds until the process ended; None: it had not after ``timeout``
    (then it is killed, and the figure says so)."""
    import subprocess

    t0 = time.monotonic()
    p.terminate()
    try:
        p.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait(timeout=timeout)
        return None
    return time.monotonic() - t0


def main() -> None:
    ap = bench_args(__doc__)
    ap.add_argument("--only", choices=["signals", "restart", "rss"], help="one figure only")
    ap.add_argument("--repeat", type=int, default=1, help="runs of the signals figure")
    ap.add_argument("--role", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role:
        role, *a = args.role
        if role == "signal_reader":
            role_signal_reader(int(a[0]), a[1], int(a[2]), int(a[3]), float(a[4]), a[5] == "1")
        return
    q = args.quick
    rows: list[dict[str, Any]] = []

    def row(figure: str, value: Any, unit: str, goal: str = "", ok: bool | None = None) -> None:
        rows.append({"figure": figure, "value": value, "unit": unit, "goal": goal, "ok": ok})

    if args.only in (None, "signals"):
        n = 5_000 if q else 50_000
        for i in range(max(1, args.repeat)):
            s = bench_signals(n)
            p, nat = s["pydsr"], s["native"]
            print(
                f"run {i + 1}: writer {s['write_rate']:,.0f}/s, delivered "
                f"{s['delivered_rate']:,.0f}/s; pydsr handler read {p['distinct']:,} "
                f"distinct of {n:,} (in order: {p['in_order']}); native events carried "
                f"{nat['distinct']:,} (in order: {nat['in_order']}); reader CPU "
                f"{s['reader_cpu_us']:.1f} us per update"
                + (
                    f"; counted drops {s['drops']}, gaps {s['pydsr']['gaps']}"
                    if p["distinct"] < n
                    else ""
                ),
                flush=True,
            )
            tag = f"run {i + 1}: " if args.repeat > 1 else ""
            row(
                f"{tag}distinct values a pydsr handler reads, {n:,} flat-out writes",
                p["distinct"],
                f"/{n}",
                str(n),
                p["distinct"] == n and p["in_order"],
            )
            row(
                f"{tag}  values native events carry",
                nat["distinct"],
                f"/{n}",
                str(n),
                nat["distinct"] == n and nat["in_order"],
            )
            row(
                f"{tag}  flat-out write rate (pydsr update_node)",
                s["write_rate"],
                "/s",
                ">= 14000",
                s["write_rate"] >= 14_000,
            )
            row(
                f"{tag}  delivered rate (first write -> the reader's last value)",
                s["delivered_rate"],
                "/s",
                ">= 14000",
                s["delivered_rate"] >= 14_000,
            )
            row(
                f"{tag}  reader CPU per update (handler and native subscriber)",
                s["reader_cpu_us"],
                "us",
            )
        off = bench_signals(n, per_update=False)
        print(
            f"per_update_signals=False: delivered {off['delivered_rate']:,.0f}/s; the pydsr "
            f"handler read {off['pydsr']['distinct']:,} distinct; reader CPU "
            f"{off['reader_cpu_us']:.1f} us per update",
            flush=True,
        )
        row(
            "per_update_signals=False: distinct values the handler reads",
            off["pydsr"]["distinct"],
            f"/{n}",
        )
        row(
            "  native events carry",
            off["native"]["distinct"],
            f"/{n}",
            str(n),
            off["native"]["distinct"] == n,
        )
        row("  reader CPU per update", off["reader_cpu_us"], "us")
    if args.only in (None, "restart"):
        res = bench_restart(2 if q else 5)
        for i, r in enumerate(res):
            print(
                f"restart {i + 1}: first new write seen {r['first_write_delay_ms']:.1f} ms "
                f"after it was made; {r['written_seen']} written and seen, {r['lost']} "
                f"missing",
                flush=True,
            )
        delays = [r["first_write_delay_ms"] for r in res]
        worst = max(delays)
        row(
            "restarted pydsr writer (file, 1 kHz): its first new write seen after (max)",
            worst,
            "ms",
            "<= 50",
            worst <= 50,
        )
        row("  (median)", sorted(delays)[len(delays) // 2], "ms")
        lost = sum(r["lost"] for r in res)
        row("  writes after a restart missing at the observer (sum)", lost, "", "0", lost == 0)
    if args.only in (None, "rss"):
        for kind, r in bench_rss(0.5 if q else 5.0).items():
            goal = "<= 55" if kind == "idle" else ""
            row(
                f"idle RSS: {kind}" + (f" (loads {', '.join(r['heavy'])})" if r["heavy"] else ""),
                r["rss_mib"],
                "MiB",
                goal,
                r["rss_mib"] <= 55 if kind == "idle" else None,
            )
            stop_s = r.get("stop_s")
            row(
                f"  {kind}: SIGTERM -> exited",
                "over 10 s (killed)" if stop_s is None else round(stop_s, 2),
                "" if stop_s is None else "s",
                "<= 10",
                stop_s is not None,
            )
    report("pydsr", rows, args.out)


if __name__ == "__main__":
    main()
