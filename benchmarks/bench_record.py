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
after it). Writes benchmarks/results/record.json.
"""

from __future__ import annotations

import random
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._common import bench_args, report
from dsr import Graph, Hub
from dsr.recording import Recorder, Recording
from dsr.world import load_world, packaged_worlds


class _Clock:
    def __init__(self, t: int) -> None:
        self.t = t

    def __call__(self) -> int:
        return self.t


class _Keeping(Recorder):
    """A recorder that also keeps the payloads it logs (to log them again alone)."""

    def __init__(self, path: Path, graph: str) -> None:
        super().__init__(path, graph)
        self.payloads: list[bytes] = []

    def message(self, payload: bytes, at: int | None = None) -> None:
        self.payloads.append(bytes(payload))
        super().message(payload, at)


def pose_updates(n: int, path: Path) -> dict[str, float]:
    """``n`` pose updates through the hub into a recording replica (see the module)."""
    hub = Hub(seed=0)
    w = Graph(1, transport=hub.transport())
    rec = _Keeping(path, "bench")
    r = Graph(2, transport=rec.tap(hub.transport()))
    load_world(w, packaged_worlds()["kinova_table"])
    w.insert_node("cube", "cube_0")
    hub.run_until_quiet()
    rec.keyframe(r.snapshot())
    rec.payloads.clear()
    payloads = rec.payloads
    t = time.perf_counter()
    for i in range(n):
        w.rt.insert_or_assign("table", "cube_0", [i % 500, 20.0, 25.0], [0.0, 0.0, i * 1e-3])
        hub.run_until_quiet()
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
        "wire_bytes_per_update": statistics.mean(len(p) for p in payloads[-1000:]),
        "messages_per_update": len(payloads) / n,
    }


def long_recording(minutes: float, path: Path, seeks: int = 20) -> dict[str, float]:
    """A recording of the demo's rates over ``minutes`` of a fake clock, and seeks in it."""
    hub = Hub(seed=0)
    clock = _Clock(1_700_000_000_000_000_000)
    w = Graph(1, transport=hub.transport(), clock=clock)
    rec = Recorder(path, "demo", clock=clock)
    r = Graph(2, transport=rec.tap(hub.transport()), clock=clock)
    load_world(w, packaged_worlds()["kinova_table"])
    w.insert_node("object", "heartbeat_1")
    hub.run_until_quiet()
    rec.keyframe(r.snapshot())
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
        if i % (5 * 30) == 0:
            rec.keyframe(r.snapshot())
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


def main() -> None:
    ap = bench_args(__doc__)
    args = ap.parse_args()
    n = 20_000 if args.quick else 200_000
    minutes = 3.0 if args.quick else 30.0
    with tempfile.TemporaryDirectory() as d:
        p = pose_updates(n, Path(d) / "poses.mcap")
        s = long_recording(minutes, Path(d) / "demo.mcap")
    rows = [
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
            "figure": f"a {minutes:.0f} min recording at the demo's rates: file size",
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
    report("record", rows, args.out or Path(__file__).parent / "results" / "record.json")


if __name__ == "__main__":
    main()
