"""Figures of the replicated graph over Zenoh on this machine (loopback, separate processes).

    python benchmarks/bench_zenoh.py            # full run (about a minute)
    python benchmarks/bench_zenoh.py --quick    # small counts, to check the script runs
    python benchmarks/bench_zenoh.py --cpu-latency-us 0   # idle CPUs poll (needs root)

Writes benchmarks/results/zenoh.json. Every process meets at its own rendezvous port. One-way
latencies use CLOCK_MONOTONIC, which all processes of one Linux host share.
"""

from __future__ import annotations

import argparse
import os
import resource
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import msgpack
import numpy as np

from benchmarks._common import Child, bench_args, emit, report
from dsr import ChangeEvent, EventKind, Graph, wire
from dsr._ops import KIND_A
from dsr.values import ValueType
from dsr.zenoh.session import open_session
from dsr.zenoh.testing import free_port
from dsr.zenoh.testing import loopback_settings as loopback
from dsr.zenoh.transport import ZenohTransport

HERE = Path(__file__).resolve()


def _child(*args: str) -> Child:
    """This script, run in one of its roles."""
    return Child(str(HERE), *args)


def pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q)) if xs else float("nan")


# --- child roles --------------------------------------------------------------------------


def role_graph_reader(
    port: int,
    graph: str,
    agent: int,
    expect: int,
    seconds: float,
    channel: int,
    stages: bool = False,
) -> None:
    """Join, then record (receive time - write time) for every heartbeat-style write. With
    ``stages``, record instead this side alone: a delta's arrival on the dispatcher thread (the
    sample out of Zenoh's channel) -> its change event (decode, validate, merge, event).
    ``channel``: the messages the replica's Zenoh channel holds (its inbox size)."""
    s = open_session(loopback(port))
    t = ZenohTransport(s, graph, inbox_size=channel)
    arrived = [0]
    if stages:
        deliver = t._deliver_samples  # (the broadcasts taken from the channel)

        def timed(samples: list[tuple[bytes, str]]) -> None:
            arrived[0] = time.perf_counter_ns()
            deliver(samples)

        t._deliver_samples = timed  # type: ignore[method-assign]
    g = Graph(agent, graph, transport=t)
    g.join(timeout=10)
    lat: list[float] = []
    spans: list[float] = []
    done = threading.Event()
    count = [0]

    def on(ev: Any) -> None:
        # One attribute per update, its value the writer's monotonic clock at the write. Events
        # of one batch fire after the whole batch is merged, so the value read here is the
        # batch's newest: a latency bound for the others. Every update has its own event.
        if stages:
            spans.append((time.perf_counter_ns() - arrived[0]) / 1e3)
        else:
            now = time.monotonic_ns()
            lat.append((now - g._core.nattrs[ev.node]["stream_last_timestamp"].value) / 1e6)
        count[0] += 1
        if count[0] >= expect:
            done.set()

    g.subscribe(on, {EventKind.UPDATE_NODE_ATTR})
    ru0 = resource.getrusage(resource.RUSAGE_SELF)
    emit({"event": "ready"})
    done.wait(seconds)
    ru = resource.getrusage(resource.RUSAGE_SELF)
    emit(
        {
            "event": "result",
            "latencies_ms": lat,
            "spans_us": spans,
            "received": count[0],
            "cpu_s": ru.ru_utime - ru0.ru_utime + ru.ru_stime - ru0.ru_stime,
            "dropped_in": t.dropped_in,
            "malformed": t.malformed + g.malformed,
        }
    )
    g.close()
    s.close()


def role_raw_reader(port: int, key: str, expect: int, seconds: float, floor: bool = False) -> None:
    """Raw Zenoh: the time in the first 8 bytes, read in a subscriber callback. With
    ``floor``, what a replica at least does instead: a msgpack message shaped like a one-write
    delta, read from a ring channel by a thread of ours (as the dispatcher does) and unpacked."""
    import zenoh

    s = open_session(loopback(port))
    lat: list[float] = []
    done = threading.Event()

    def on(sample: Any) -> None:
        t = int.from_bytes(sample.payload.to_bytes()[:8], "little")
        lat.append((time.monotonic_ns() - t) / 1e6)
        if len(lat) >= expect:
            done.set()

    def read_channel() -> None:
        while len(lat) < expect:
            try:
                sample = sub.recv()
            except Exception:  # noqa: BLE001 - closed
                return
            msg = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
            lat.append((time.monotonic_ns() - msg[4][0][4][2]) / 1e6)
        done.set()

    if floor:
        sub = s.declare_subscriber(key, zenoh.handlers.RingChannel(10_000))
        threading.Thread(target=read_channel, daemon=True).start()
    else:
        sub = s.declare_subscriber(key, on)
    emit({"event": "ready"})
    done.wait(seconds)
    emit({"event": "result", "latencies_ms": lat, "received": len(lat)})
    sub.undeclare()
    s.close()


def role_seeder(port: int, graph: str, nodes: int, edges: int, world: str) -> None:
    s = open_session(loopback(port))
    g = Graph(1, graph, transport=ZenohTransport(s, graph))
    if world:
        from dsr.world import load_world

        load_world(g, world, register_types=True)
    else:
        from benchmarks.bench_dsr_core import big_graph

        src = big_graph(nodes, edges)
        g.receive(src.snapshot())
    emit({"event": "ready", "nodes": len(g)})
    while True:  # until the parent terminates this process
        time.sleep(1)


def role_stream_reader(port: int, key: str, seconds: float) -> None:
    from dsr.zenoh.streams import StreamReader

    s = open_session(loopback(port))
    r = StreamReader(s, key)
    lat: list[float] = []
    seqs: set[int] = set()
    emit({"event": "ready"})
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        f = r.wait(timeout=max(0.01, end - time.monotonic()))
        if f is not None:
            lat.append((time.monotonic_ns() - f.timestamp_ns) / 1e6)
            seqs.add(f.seq)
    # frames the subscriber got (a reader that is busy keeps only the newest: latest-only)
    emit({"event": "result", "latencies_ms": lat, "received": r.received, "consumed": len(seqs)})
    s.close()


# --- parent helpers ------------------------------------------------------------------------


def at_1khz(n: int, step: Callable[[], Any]) -> None:
    """Call ``step`` n times on a fixed 1 ms schedule (a late call does not shift the rest)."""
    t0 = time.monotonic()
    for i in range(n):
        step()
        delay = t0 + (i + 1) * 1e-3 - time.monotonic()
        if delay > 0:
            time.sleep(delay)


def raw_phase(
    s: Any, port: int, key: str, n: int, payload: Callable[[], bytes], *mode: str
) -> dict[str, Any]:
    """A raw_reader child on ``key``; ``payload()`` put to it at 1 kHz n times; its result."""
    reader = _child("raw_reader", str(port), key, str(n), "60", *mode)
    reader.read()
    time.sleep(0.5)  # let the reader's subscription settle before the clock starts
    pub = s.declare_publisher(key)
    at_1khz(n, lambda: pub.put(payload()))
    res = reader.read(120)
    reader.stop()
    pub.undeclare()
    return res


def bench_latency(n: int) -> dict[str, Any]:
    port = free_port()
    s = open_session(loopback(port))
    g = Graph(1, "lat", transport=ZenohTransport(s, "lat"))
    node = g.insert_node("rgbd", "probe")
    reader = _child("graph_reader", str(port), "lat", "2", str(n), "60", "10000")
    reader.read()
    time.sleep(0.5)  # let the reader's subscriptions settle before the clock starts
    calls: list[float] = []

    def write() -> None:
        c0 = time.perf_counter()
        g.set_attr(node, "stream_last_timestamp", time.monotonic_ns())
        calls.append((time.perf_counter() - c0) * 1e3)

    at_1khz(n, write)
    dsr_res = reader.read(120)
    reader.stop()
    raw_res = raw_phase(
        s,
        port,
        "bench/raw/lat",
        n,
        lambda: time.monotonic_ns().to_bytes(8, "little") + b"\x00" * 56,
    )
    code, tag = g.registry.attribute_codes["stream_last_timestamp"], int(ValueType.UINT64)
    head = [wire.VERSION, int(wire.MsgKind.DELTA), 1, g.registry.codebook_id]
    floor_res = raw_phase(
        s,
        port,
        "bench/floor/lat",
        n,
        lambda: msgpack.packb(
            [*head, [[KIND_A, node, time.time_ns(), 1, [code, tag, time.monotonic_ns(), None]]]]
        ),
        "floor",
    )
    g.close()
    s.close()
    d, r, f = dsr_res["latencies_ms"], raw_res["latencies_ms"], floor_res["latencies_ms"]
    return {
        "dsr": (pct(d, 50), pct(d, 99), pct(d, 99.9)),
        "raw": (pct(r, 50), pct(r, 99), pct(r, 99.9)),
        "floor": (pct(f, 50), pct(f, 99), pct(f, 99.9)),
        "dsr_received": dsr_res["received"],
        "sent": n,
        "write_call": (pct(calls, 50), pct(calls, 99)),
    }


def bench_stages(n: int) -> dict[str, Any]:
    """Where the Python time of a 1 kHz write goes: on the writer, the call's start -> its put
    and the put itself; on the reader, arrival -> change event (microseconds, cold)."""
    port = free_port()
    s = open_session(loopback(port))
    t = ZenohTransport(s, "stages")
    put_at = [0, 0]
    put = t._put  # (as the sender calls it)

    def timed(key: str, frame: bytes) -> None:
        put_at[0] = time.perf_counter_ns()
        put(key, frame)
        put_at[1] = time.perf_counter_ns()

    t._sender._put = timed
    g = Graph(1, "stages", transport=t)
    node = g.insert_node("rgbd", "probe")
    reader = _child("graph_reader", str(port), "stages", "2", str(n), "60", "10000", "stages")
    reader.read()
    time.sleep(0.5)
    before: list[float] = []
    putting: list[float] = []

    def write() -> None:
        c0 = time.perf_counter_ns()
        g.set_attr(node, "stream_last_timestamp", time.monotonic_ns())
        before.append((put_at[0] - c0) / 1e3)
        putting.append((put_at[1] - put_at[0]) / 1e3)

    at_1khz(n, write)
    res = reader.read(120)
    reader.stop()
    g.close()
    s.close()
    return {
        "before_put": pct(before, 50),
        "put": pct(putting, 50),
        "arrival_to_event": pct(res["spans_us"], 50),
    }


def bench_throughput(n: int, readers: int = 3, channel: int = 10_000) -> dict[str, Any]:
    port = free_port()
    s = open_session(loopback(port))
    t = ZenohTransport(s, "thr", outbox_size=100_000)
    g = Graph(1, "thr", transport=t)
    node = g.insert_node("rgbd", "probe")
    kids = [
        _child("graph_reader", str(port), "thr", str(10 + i), str(n), "120", str(channel))
        for i in range(readers)
    ]
    for k in kids:
        k.read()
    time.sleep(0.5)
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.monotonic()
    for _ in range(n):
        g.set_attr(node, "stream_last_timestamp", time.monotonic_ns())
    t_write = time.monotonic() - t0
    results = [k.read(180) for k in kids]
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    writer_cpu = cpu1.ru_utime - cpu0.ru_utime + cpu1.ru_stime - cpu0.ru_stime
    t_all = max(max(r["latencies_ms"]) for r in results) / 1e3 + t_write  # bound on the last
    for k in kids:
        k.stop()
    g.close()
    s.close()
    received = [r["received"] for r in results]
    # where a loss could come from, besides Zenoh dropping under congestion (which no counter
    # of ours sees): the writer's own drops, and what the readers' inboxes refused
    drops = {
        "writer_graph": g.dropped_out,
        "writer_transport": t.dropped_out,
        "reader_inboxes": sum(r["dropped_in"] for r in results),
        "malformed": sum(r["malformed"] for r in results),
    }
    return {
        "writes_per_s": n / t_write,
        "delivered_per_s": n / t_all,
        "received": received,
        "lost": [n - x for x in received],
        "writer_us": writer_cpu / n * 1e6,
        "reader_us": [r["cpu_s"] / n * 1e6 for r in results],
        "drops": drops,
    }


def bench_bootstrap(world: str, nodes: int, edges: int, repeats: int) -> list[float]:
    port = free_port()
    seeder = _child("seeder", str(port), "boot", str(nodes), str(edges), world)
    seeder.read(120)
    times = []
    s = open_session(loopback(port))
    for i in range(repeats):
        g = Graph(100 + i, "boot", transport=ZenohTransport(s, "boot", presence=False))
        g.transport.wait_for_peers(10)  # type: ignore[union-attr]
        t0 = time.perf_counter()
        g.join(timeout=10)
        times.append(time.perf_counter() - t0)
        assert len(g) > 0
        g.close()
    s.close()
    seeder.stop()
    return times


def bench_kill(repeats: int) -> list[float]:
    port = free_port()
    env = {**os.environ, "CORTEX_ZENOH_RENDEZVOUS": f"tcp/127.0.0.1:{port}"}
    root = str(HERE.parents[1])

    def agent(aid: int) -> subprocess.Popen[str]:
        p = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "agents.cli",
                "agent",
                "run",
                "heartbeat",
                "--id",
                str(aid),
                "--graph",
                "kill",
                "--set",
                "join_timeout=0.5",
            ],
            cwd=root,
            env=env,
            stdout=subprocess.PIPE,
            text=True,
            stdin=subprocess.DEVNULL,
        )
        assert p.stdout is not None
        p.stdout.readline()
        return p

    keepers = [agent(1), agent(2)]
    s = open_session(loopback(port))
    obs = Graph(2**31 + 1, "kill", transport=ZenohTransport(s, "kill", presence=False))
    obs.join(timeout=10)
    gone: dict[int, float] = {}

    def note(ev: ChangeEvent) -> None:
        gone.setdefault(ev.node or 0, time.monotonic())

    obs.subscribe(note, {EventKind.DELETE_NODE})
    out = []
    for i in range(repeats):
        aid = 10 + i
        victim = agent(aid)
        deadline = time.monotonic() + 10
        while obs.id_of(f"agent_{aid}") is None and time.monotonic() < deadline:
            time.sleep(0.01)
        nid = obs.id_of(f"agent_{aid}")
        t_kill = time.monotonic()
        victim.send_signal(signal.SIGKILL)
        victim.wait()
        while nid not in gone and time.monotonic() < t_kill + 10:
            time.sleep(0.001)
        out.append(gone.get(nid or -1, float("nan")) - t_kill)
    obs.close()
    s.close()
    for k in keepers:
        k.terminate()
        k.wait(timeout=10)
    return out


def bench_stream(seconds: float) -> dict[str, Any]:
    from dsr.zenoh.streams import StreamWriter

    port = free_port()
    s = open_session(loopback(port))
    g = Graph(1, "cam", transport=ZenohTransport(s, "cam"))
    cam = g.insert_node("rgbd", "camera")
    w = StreamWriter(s, g, cam, "rgbd", meta={"stream_width": 640, "stream_height": 480})
    # readers listen 3 s longer than the writer sends, so that none misses the last frames
    kids = [_child("stream_reader", str(port), w.key, str(seconds + 3)) for _ in range(2)]
    for k in kids:
        k.read()
    time.sleep(0.5)
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    depth = rng.integers(300, 900, (480, 640), dtype=np.uint16)
    period = 1 / 30
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.monotonic()
    sent = 0
    while time.monotonic() - t0 < seconds - 0.5:
        w.publish({"rgb": rgb, "depth": depth}, timestamp_ns=time.monotonic_ns())
        sent += 1
        delay = t0 + sent * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    wall = time.monotonic() - t0
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (cpu1.ru_utime - cpu0.ru_utime + cpu1.ru_stime - cpu0.ru_stime) / wall
    results = [k.read(seconds + 40) for k in kids]
    for k in kids:
        k.stop()
    w.close()
    g.close()
    s.close()
    return {
        "sent_hz": sent / wall,
        "rates_hz": [sent / wall * min(1.0, r["received"] / sent) for r in results],
        "p50_ms": [pct(r["latencies_ms"], 50) for r in results],
        "writer_cpu": cpu,
    }


def main() -> None:
    ap = bench_args(__doc__)
    ap.add_argument(
        "--only",
        choices=["latency", "throughput", "stages"],
        help="run only this figure (with --repeat: several times)",
    )
    ap.add_argument("--repeat", type=int, default=1, help="runs of the --only figure")
    ap.add_argument("--readers", type=int, default=3, help="reader processes (--only throughput)")
    ap.add_argument(
        "--reader-channel",
        type=int,
        default=10_000,
        metavar="N",
        help="messages each reader's Zenoh channel holds (--only throughput)",
    )
    ap.add_argument(
        "--cpu-latency-us",
        type=int,
        default=None,
        metavar="US",
        help="hold a PM QoS CPU latency request of US microseconds during the run "
        "(0: idle CPUs poll; what agents do with cpu_latency_us, "
        "see agents/cpu_latency.py)",
    )
    ap.add_argument("--role", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.cpu_latency_us is not None and not args.role:
        from agents.cpu_latency import CpuLatencyRequest

        try:
            held = CpuLatencyRequest(args.cpu_latency_us)  # noqa: F841 (held to the exit)
        except OSError as exc:
            sys.exit(f"bench_zenoh: cannot hold the CPU latency request: {exc}")
        print(f"holding a CPU latency request of {args.cpu_latency_us} us", flush=True)
    if args.role:
        role, *rest = args.role
        fn = {
            "graph_reader": lambda a: role_graph_reader(
                int(a[0]), a[1], int(a[2]), int(a[3]), float(a[4]), int(a[5]), a[6:] == ["stages"]
            ),
            "raw_reader": lambda a: role_raw_reader(
                int(a[0]), a[1], int(a[2]), float(a[3]), a[4:] == ["floor"]
            ),
            "seeder": lambda a: role_seeder(
                int(a[0]), a[1], int(a[2]), int(a[3]), a[4] if len(a) > 4 else ""
            ),
            "stream_reader": lambda a: role_stream_reader(int(a[0]), a[1], float(a[2])),
        }
        fn[role](rest)
        return
    q = args.quick
    rows: list[dict[str, Any]] = []

    def row(figure: str, value: Any, unit: str, goal: str = "", ok: bool | None = None) -> None:
        rows.append({"figure": figure, "value": value, "unit": unit, "goal": goal, "ok": ok})

    row(
        "CPU latency request held (PM QoS)",
        "none" if args.cpu_latency_us is None else args.cpu_latency_us,
        "us",
    )

    if args.only == "stages":
        st = bench_stages(300 if q else 3000)
        row("1 kHz write: the call's start -> its put (p50)", st["before_put"], "us")
        row("1 kHz write: the put itself (p50)", st["put"], "us")
        row(
            "1 kHz write at the reader: arrival -> change event (p50)", st["arrival_to_event"], "us"
        )
        report("zenoh_stages", rows, args.out)
        return
    if args.only == "latency":
        for i in range(max(1, args.repeat)):
            lat = bench_latency(500 if q else 5000)
            (d50, d99, d999), (r50, r99, r999) = lat["dsr"], lat["raw"]
            f50, f99, f999 = lat["floor"]
            print(
                f"run {i + 1}: DSR p50/p99/p99.9 {d50:.3f} / {d99:.3f} / {d999:.3f} ms, "
                f"raw Zenoh {r50:.3f} / {r99:.3f} / {r999:.3f} ms, "
                f"floor {f50:.3f} / {f99:.3f} / {f999:.3f} ms, "
                f"received {lat['dsr_received']}/{lat['sent']}",
                flush=True,
            )
            row(
                f"run {i + 1}: 1 kHz write -> remote event p50 / p99 / p99.9",
                f"{d50:.3f} / {d99:.3f} / {d999:.3f}",
                "ms",
                "<= 0.3 / 1 / 5",
                d50 <= 0.3 and d99 <= 1 and d999 <= 5,
            )
            row(
                f"run {i + 1}: raw Zenoh put -> callback p50 / p99 / p99.9",
                f"{r50:.3f} / {r99:.3f} / {r999:.3f}",
                "ms",
            )
            row(
                f"run {i + 1}: floor (msgpack delta, ring channel) p50 / p99 / p99.9",
                f"{f50:.3f} / {f99:.3f} / {f999:.3f}",
                "ms",
            )
        report("zenoh_latency", rows, args.out)
        return
    if args.only == "throughput":
        rates = []
        for i in range(max(1, args.repeat)):
            thr = bench_throughput(20_000 if q else 200_000, args.readers, args.reader_channel)
            rates.append(thr["delivered_per_s"])
            print(
                f"run {i + 1}: {thr['delivered_per_s']:,.0f} /s delivered, lost "
                f"{sum(thr['lost'])}, CPU per update: writer {thr['writer_us']:.1f} us, "
                f"readers {', '.join(f'{x:.1f}' for x in thr['reader_us'])} us"
                + (f"; counted drops {thr['drops']}" if sum(thr["lost"]) else ""),
                flush=True,
            )
        row(
            f"sustained updates/s, 1 writer -> {args.readers} readers (median)",
            pct(rates, 50),
            "/s",
            ">= 50000",
            pct(rates, 50) >= 50_000,
        )
        row("  min / max", f"{min(rates):,.0f} / {max(rates):,.0f}", "/s")
        row("  runs at or above 50,000", sum(r >= 50_000 for r in rates), f"/{len(rates)}")
        report("zenoh_throughput", rows, args.out)
        return

    lat = bench_latency(300 if q else 5000)
    d50, d99, d999 = lat["dsr"]
    r50, r99, r999 = lat["raw"]
    row("write -> remote event at 1 kHz, p50", d50, "ms", "<= 0.3", d50 <= 0.3)
    row("write -> remote event at 1 kHz, p99", d99, "ms", "<= 1", d99 <= 1)
    row("write -> remote event at 1 kHz, p99.9", d999, "ms", "<= 5", d999 <= 5)
    row("raw Zenoh put -> callback at 1 kHz, p50", r50, "ms")
    row("raw Zenoh put -> callback at 1 kHz, p99", r99, "ms")
    row("raw Zenoh put -> callback at 1 kHz, p99.9", r999, "ms")
    row("ratio DSR / raw, p50", d50 / r50, "x", "<= 3", d50 / r50 <= 3)
    f50, f99, f999 = lat["floor"]
    row("floor: a delta-shaped msgpack put -> ring channel -> unpacked, p50", f50, "ms")
    row("floor, p99", f99, "ms")
    row("floor, p99.9", f999, "ms")
    row("1 kHz writes received (of sent)", lat["dsr_received"], f"/{lat['sent']}")
    row("  the writer's set_attr call itself, p50", lat["write_call"][0], "ms")
    row("  the writer's set_attr call itself, p99", lat["write_call"][1], "ms")
    thr = bench_throughput(20_000 if q else 200_000)
    lost = sum(thr["lost"])
    row(
        "sustained updates/s, 1 writer -> 3 reader processes",
        thr["delivered_per_s"],
        "/s",
        ">= 50000",
        thr["delivered_per_s"] >= 50_000 and lost == 0,
    )
    row("  writer side rate", thr["writes_per_s"], "/s")
    row("  updates lost (sum over readers)", lost, "", "0", lost == 0)
    if lost:
        row(
            "  of which dropped where we count (writer / reader inboxes)",
            f"{thr['drops']['writer_graph'] + thr['drops']['writer_transport']} / "
            f"{thr['drops']['reader_inboxes']}",
            "",
        )
    row("  CPU per update: writer process", thr["writer_us"], "us")
    row("  CPU per update: each reader process (max)", max(thr["reader_us"]), "us")
    from dsr.world import packaged_worlds

    shared = HERE.parents[2] / "shared" / "worlds" / "autonomyLab_objects.simscene.json"
    world = str(shared if shared.exists() else packaged_worlds()["kinova_table"])
    b41 = bench_bootstrap(world, 0, 0, 3 if q else 10)
    row(
        f"joiner bootstrap, {Path(world).name} (median)",
        pct(b41, 50),
        "s",
        "<= 0.1",
        pct(b41, 50) <= 0.1,
    )
    n, e = (1_000, 3_000) if q else (10_000, 30_000)
    b10k = bench_bootstrap("", n, e, 3 if q else 5)
    row(
        f"joiner bootstrap, {n}-node graph (median)", pct(b10k, 50), "s", "<= 1", pct(b10k, 50) <= 1
    )
    kill = bench_kill(2 if q else 5)
    row("killed agent noticed by the others (max)", max(kill), "s", "<= 1", max(kill) <= 1)
    row("  (median)", pct(kill, 50), "s")
    st = bench_stream(3 if q else 10)
    row("640x480 RGB-D at 30 Hz: writer rate", st["sent_hz"], "Hz")
    row(
        "  delivered rate, slowest of 2 readers",
        min(st["rates_hz"]),
        "Hz",
        ">= 29",
        min(st["rates_hz"]) >= 29,
    )
    row("  latency p50, worst reader", max(st["p50_ms"]), "ms", "<= 5", max(st["p50_ms"]) <= 5)
    row("  writer CPU (fraction of one core)", st["writer_cpu"], "")
    report("zenoh", rows, args.out)


if __name__ == "__main__":
    main()
