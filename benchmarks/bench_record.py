"""Recordings (``dsr.recording``): what recording costs, and seeking in a long recording.

    python benchmarks/bench_record.py            # 200,000 pose updates; a 30 min recording
    python benchmarks/bench_record.py --quick    # 20,000; 3 min, to check the script runs

In one process, without the network (the replica's own work): a writer on the in-memory hub
moves a cube (an RT pose update a message, as the arm controller writes the gripper) and a
recording replica's tapped transport logs each message it is handed, into an MCAP file. The
figures: pose updates recorded per second (the writer, the hub and the recording replica
together, then the recorder's own ``message`` call alone, on the same payloads), and the bytes
a recorded pose update takes in the file, compressed. Then a recording of the demo's rates
(the arm's pose at 30 Hz, a heartbeat at 10 Hz, a keyframe every 5 s) over 30 min of its
clock, written the same way: its size, the time to open it, and the time to rebuild the graph
at 20 random instants (``Recording.graph_at``: the last keyframe before, then the messages
after it).

Then ``cortex record`` as a process, over Zenoh on loopback: a writer (this process) sets an
attribute as fast as it can (``n`` distinct values) while the recorder records; the figures are
the writer's rate, the rate the recorder logged them at (its log times), how many of the
values the recording misses, and the recorder's CPU per update. And the recorder's CPU at the
demo's rates: the demo's agents (the arm at 5 Hz, the scene estimator, the simulation
handler) recorded for ``--demo-s`` seconds, without and with ``--streams`` (the wrist camera's
RGB-D frames as images). ``--only`` picks sections. Writes benchmarks/results/record.json.
"""

from __future__ import annotations

import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents._demo_procs import DemoRun
from benchmarks._common import bench_args, report
from dsr import EventKind, Graph, Hub
from dsr.recording import Recorder, Recording
from dsr.testing import FakeClock
from dsr.world import load_world, packaged_worlds
from dsr.zenoh.session import open_session
from dsr.zenoh.testing import free_port
from dsr.zenoh.testing import loopback_settings as loopback
from dsr.zenoh.transport import ZenohTransport

ROOT = Path(__file__).resolve().parents[1]
TICK_S = 1 / os.sysconf("SC_CLK_TCK")


class _Keeping(Recorder):
    """A recorder that also keeps the payloads it logs (to log them again alone), while
    ``keep``."""

    def __init__(self, path: Path, graph: str, clock: Any = time.time_ns) -> None:
        super().__init__(path, graph, clock=clock)
        self.payloads: list[bytes] = []
        self.keep = True

    def message(self, payload: bytes, at: int | None = None) -> None:
        if self.keep:
            self.payloads.append(bytes(payload))
        super().message(payload, at)


def _recording(
    path: Path, graph: str, node: tuple[str, str], clock: Any = time.time_ns
) -> tuple[Hub, Graph, _Keeping, Graph]:
    """A writer on the Kinova table world with ``node`` (type, name) added, and a recording
    replica on the hub (its first keyframe and Foxglove views taken, as cortex record does)."""
    hub = Hub(seed=0)
    w = Graph(1, transport=hub.transport(), clock=clock)
    rec = _Keeping(path, graph, clock=clock)
    r = Graph(2, transport=rec.tap(hub.transport()), clock=clock)
    load_world(w, packaged_worlds()["kinova_table"])
    w.insert_node(*node)
    hub.run_until_quiet()
    rec.follow(r)
    rec.keyframe(r.snapshot())
    rec.views(r, whole=True)
    return hub, w, rec, r


def pose_updates(n: int, path: Path) -> dict[str, float]:
    """``n`` pose updates through the hub into a recording replica (see the module)."""
    hub, w, rec, r = _recording(path, "bench", ("cube", "cube_0"))
    rec.payloads.clear()
    payloads = rec.payloads
    t = time.perf_counter()
    for i in range(n):
        w.rt.insert_or_assign("table", "cube_0", [i % 500, 20.0, 25.0], [0.0, 0.0, i * 1e-3])
        hub.run_until_quiet()
        if i % 20 == 19:  # (the Foxglove views at 50 Hz of a 1 kHz writer, as cortex record)
            rec.views(r)
    through = n / (time.perf_counter() - t)
    rec.close()
    r.close()
    w.close()
    only = path.with_suffix(".messages.mcap")  # (the messages alone: no keyframe)
    alone = Recorder(only, "bench")
    t = time.perf_counter()
    for p in payloads:
        alone.message(p)
    alone.close()
    return {
        "through_hub": through,
        "recorder_alone": len(payloads) / (time.perf_counter() - t),
        "bytes_per_update": only.stat().st_size / n,
        "bytes_per_update_views": path.stat().st_size / n,
        "wire_bytes_per_update": statistics.mean(len(p) for p in payloads[-1000:]),
        "messages_per_update": len(payloads) / n,
    }


def long_recording(minutes: float, path: Path, seeks: int = 20) -> dict[str, float]:
    """A recording of the demo's rates over ``minutes`` of a fake clock, and seeks in it."""
    clock = FakeClock(start=1_700_000_000_000_000_000, step=0)  # (stepped by hand)
    hub, w, rec, r = _recording(path, "demo", ("object", "heartbeat_1"), clock)
    rec.keep = False  # (a long recording: its payloads are not kept)
    step = 1_000_000_000 // 30
    ticks = int(minutes * 60 * 30)
    t0 = time.perf_counter()
    for i in range(1, ticks + 1):
        clock.t += step
        a = i / 30.0
        w.rt.insert_or_assign(
            "kinova_gen3", "gripper", [300 + 50 * (a % 2), 10.0, 400.0], [3.14, 0.0, a % 6.28]
        )
        if i % 3 == 0:
            w.set_attr("heartbeat_1", "heartbeat", i // 3)
        hub.run_until_quiet()
        rec.views(r)  # (30 Hz: under cortex record's 50 Hz bound, so each pose is drawn)
        if i % (5 * 30) == 0:
            rec.keyframe(r.snapshot())
            rec.views(r, whole=True)
    write_s = time.perf_counter() - t0
    start, end = rec.first_ns or 0, rec.last_ns or 0
    rec.close()
    r.close()
    w.close()
    t = time.perf_counter()
    recording = Recording(path)
    open_s = time.perf_counter() - t
    rng = random.Random(0)
    times = []
    for _ in range(seeks):
        at = rng.randrange(start, end)
        t = time.perf_counter()
        g = recording.graph_at(at)
        times.append(time.perf_counter() - t)
        assert g.has_node("heartbeat_1")
    recording.close()
    return {
        "minutes": minutes,
        "file_mb": path.stat().st_size / 1e6,
        "write_s": write_s,
        "open_s": open_s,
        "seek_p50_s": statistics.median(times),
        "seek_max_s": max(times),
    }


def _cpu_s(pid: int) -> float:
    """CPU seconds (user + system) process ``pid`` has used."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) * TICK_S


def _recorder(port: int, path: Path, graph: str, *extra: str) -> subprocess.Popen[str]:
    """``cortex record`` on rendezvous ``port``, once it records (its first line)."""
    env = {**os.environ, "CORTEX_ZENOH_RENDEZVOUS": f"tcp/127.0.0.1:{port}"}
    p = subprocess.Popen(
        [sys.executable, "-m", "agents.cli", "record", str(path), "--graph", graph, *extra],
        cwd=ROOT, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert p.stderr is not None
    line = p.stderr.readline()
    if "recording graph" not in line:
        p.kill()
        raise SystemExit(f"cortex record did not start: {line}{p.stderr.read()}")
    return p


def _stop(p: subprocess.Popen[str]) -> None:
    p.send_signal(signal.SIGINT)
    _out, err = p.communicate(timeout=120)
    if p.returncode != 0:
        raise SystemExit(f"cortex record failed: {err}")


def recorder_process(n: int, path: Path) -> dict[str, float]:
    """A writer at full speed over Zenoh, ``cortex record`` recording it (see the module)."""
    port = free_port()
    session = open_session(loopback(port))
    g = Graph(1, "thr", transport=ZenohTransport(session, "thr", outbox_size=100_000))
    node = g.insert_node("rgbd", "probe")
    g.set_attr(node, "stream_frame_count", 0)
    rec = _recorder(port, path, "thr", "--keyframe-s", "5")
    try:
        cpu0 = _cpu_s(rec.pid)
        t0 = time.perf_counter()
        for i in range(1, n + 1):
            g.set_attr(node, "stream_frame_count", i)
        write_s = time.perf_counter() - t0
        # (the recorder has no queryable replica: its CPU going quiet says it is done)
        last, quiet = _cpu_s(rec.pid), 0
        while quiet < 5:
            time.sleep(0.1)
            now = _cpu_s(rec.pid)
            quiet = quiet + 1 if now - last < 0.02 else 0
            last = now
        cpu = last - cpu0
    finally:
        _stop(rec)
        g.close()
        session.close()
    seen: set[int] = set()
    first = end = 0
    with Recording(path) as recording:
        for t, ev in recording.changes(recording.start_ns, recording.end_ns):
            if ev.kind is EventKind.UPDATE_NODE_ATTR and "stream_frame_count" in ev.attrs:
                v = ev.values[ev.attrs.index("stream_frame_count")].value
                if v:
                    seen.add(int(v))
                    first, end = first or t, t
    return {
        "writes_per_s": n / write_s,
        "logged_per_s": len(seen) / max((end - first) / 1e9, 1e-9),
        "missed": n - len(seen),
        "cpu_us": cpu / n * 1e6,
    }


def demo_cpu(seconds: float, path: Path, streams: bool) -> dict[str, float]:
    """The recorder's CPU while it records the demo's agents for ``seconds``."""
    run = DemoRun()
    try:
        if run.keeper("demo", "kinova_table") is None:
            raise SystemExit("the demo's keeper agent did not start")
        for a in (
            ("arm-controller", "--id", "4", "--graph", "demo", "--set", "rate_hz=5",
             "--set", "params.cubes=3", "--set", "params.seed=11"),
            ("scene-estimator", "--id", "5", "--graph", "demo"),
            ("simulation-handler", "--id", "2", "--graph", "demo"),
        ):  # fmt: skip
            if run.start(*a) is None:
                raise SystemExit(f"the demo's {a[0]} did not start")
        rec = _recorder(run.port, path, "demo", *(["--streams"] if streams else []))
        try:
            time.sleep(2.0)  # (past its join and first keyframe)
            cpu0, t0 = _cpu_s(rec.pid), time.monotonic()
            time.sleep(seconds)
            cpu, wall = _cpu_s(rec.pid) - cpu0, time.monotonic() - t0
        finally:
            _stop(rec)
    finally:
        run.close()
    with Recording(path) as recording:
        span = (recording.end_ns - recording.start_ns) / 1e9
        n = sum(1 for _ in recording.messages())
    return {
        "cores": cpu / wall,
        "messages_per_s": n / span,
        "mb_per_min": path.stat().st_size / 1e6 / span * 60,
    }


def main() -> None:
    ap = bench_args(__doc__)
    ap.add_argument(
        "--only", choices=["memory", "process", "demo"], action="append",
        help="sections to run (default: all): memory (the hub), process (cortex record at "
        "full speed over Zenoh), demo (its CPU at the demo's rates)",
    )  # fmt: skip
    ap.add_argument("--demo-s", type=float, default=20.0, help="seconds of the demo recorded")
    args = ap.parse_args()
    only = set(args.only or ["memory", "process", "demo"])
    n = 20_000 if args.quick else 200_000
    minutes = 3.0 if args.quick else 30.0
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as d:
        if "memory" in only:
            rows += _memory_rows(
                pose_updates(n, Path(d) / "poses.mcap"),
                long_recording(minutes, Path(d) / "demo.mcap"),
                minutes,
            )
        if "process" in only:
            rows += _process_rows(recorder_process(n, Path(d) / "process.mcap"))
        if "demo" in only:
            demo_s = 3.0 if args.quick else args.demo_s
            for streams in (False, True):
                c = demo_cpu(demo_s, Path(d) / f"demo-{streams}.mcap", streams)
                rows += _demo_rows(c, streams)
    report("record", rows, args.out or Path(__file__).parent / "results" / "record.json")


def _process_rows(p: dict[str, float]) -> list[dict[str, Any]]:
    return [
        {
            "figure": "cortex record over Zenoh: the writer's updates",
            "value": p["writes_per_s"],
            "unit": "/s",
            "goal": "",
            "ok": None,
        },
        {
            "figure": "  logged by the recorder (its log times), missed",
            "value": f"{p['logged_per_s']:,.0f}, {p['missed']}",
            "unit": "/s",
            "goal": ">= 50000, 0",
            "ok": p["logged_per_s"] >= 50_000 and p["missed"] == 0,
        },
        {
            "figure": "  the recorder's CPU per update",
            "value": p["cpu_us"],
            "unit": "us",
            "goal": "",
            "ok": None,
        },
    ]


def _demo_rows(c: dict[str, float], streams: bool) -> list[dict[str, Any]]:
    what = "with --streams (RGB-D images)" if streams else "the graph alone"
    return [
        {
            "figure": f"cortex record at the demo's rates, {what}: CPU",
            "value": c["cores"],
            "unit": "cores",
            "goal": "" if streams else "<= 0.1",
            "ok": None if streams else c["cores"] <= 0.1,
        },
        {
            "figure": "  messages recorded / file growth",
            "value": f"{c['messages_per_s']:.0f} /s, {c['mb_per_min']:.1f} MB/min",
            "unit": "",
            "goal": "",
            "ok": None,
        },
    ]


def _memory_rows(p: dict[str, float], s: dict[str, float], minutes: float) -> list[dict[str, Any]]:
    return [
        {
            "figure": "pose updates recorded (writer, hub and recording replica together)",
            "value": p["through_hub"],
            "unit": "/s",
            "goal": "",
            "ok": None,
        },
        {
            "figure": "  the recorder's own logging of those messages",
            "value": p["recorder_alone"],
            "unit": "/s",
            "goal": ">= 50000",
            "ok": p["recorder_alone"] >= 50_000,
        },
        {
            "figure": "bytes per recorded pose update, compressed (the message on the wire)",
            "value": f"{p['bytes_per_update']:.1f} ({p['wire_bytes_per_update']:.0f})",
            "unit": "B",
            "goal": "<= 40",
            "ok": p["bytes_per_update"] <= 40,
        },
        {
            "figure": "  with the Foxglove /tf at 50 Hz beside it (a 1 kHz writer)",
            "value": p["bytes_per_update_views"],
            "unit": "B",
            "goal": "",
            "ok": None,
        },
        {
            "figure": f"a {minutes:.0f} min recording at the demo's rates (with /tf): file size",
            "value": s["file_mb"],
            "unit": "MB",
            "goal": "",
            "ok": None,
        },
        {
            "figure": "  open it",
            "value": s["open_s"],
            "unit": "s",
            "goal": "",
            "ok": None,
        },
        {
            "figure": "  the graph at a random instant, p50 / max of 20",
            "value": f"{s['seek_p50_s']:.3f} / {s['seek_max_s']:.3f}",
            "unit": "s",
            "goal": "<= 0.5",
            "ok": s["seek_max_s"] <= 0.5,
        },
    ]


if __name__ == "__main__":
    main()
