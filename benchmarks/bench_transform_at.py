"""Transforms at an instant (``graph.rt.transform_at``) and what the pose history costs.

    python benchmarks/bench_transform_at.py            # 5 s of 1 kHz poses on a 6-edge chain
    python benchmarks/bench_transform_at.py --quick    # 1 s of them, to check the script runs

A chain of six RT edges from the root (an arm's base, three moving joints written at 1 kHz, a
camera and a tool on fixed mounts), each moving edge holding the default history (the last
5 s, at most 8,192 poses). Figures: ``transform_at`` between the chain's two ends at random
instants inside the history, beside ``transform`` of the latest poses (cached) and the
nearest-pose lookup (``transform(..., timestamp)``); the time of an RT write with the default
history against one with none (``history=1``, ``history_s=0``) and the recording of one pose
alone; and the memory the history of
one 1 kHz edge takes. Writes benchmarks/results/transform_at.json.
"""

from __future__ import annotations

import random
import sys
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from benchmarks._common import bench_args, report
from dsr import Graph
from dsr._posehist import PoseHistory

MOVING = ("shoulder", "elbow", "wrist")
FIXED = ("camera", "tool")
RATE_HZ = 1000
GOAL_US = 50.0


def _chain(seconds: float, **kw: float) -> tuple[Graph, int, int]:
    """The chain with ``seconds`` of 1 kHz poses on its moving edges; (graph, first, last)."""
    g = Graph(1, **kw)  # type: ignore[arg-type]
    g.insert_node("root", "world")
    names = ["base", *MOVING, *FIXED]
    for name in names:
        g.insert_node("transform", name)
    t0 = time.time_ns() - int(seconds * 1e9) - 1_000_000_000
    parents = ["world", *names[:-1]]
    for p, c in zip(parents, names, strict=True):
        g.rt.insert_or_assign(p, c, [0, 0, 100], [0, 0, 0], timestamp=t0)
    step = 1_000_000_000 // RATE_HZ
    n = int(seconds * RATE_HZ)
    for i in range(1, n + 1):
        a = i / RATE_HZ
        with g.batch():
            for k, c in enumerate(MOVING):
                p = parents[names.index(c)]
                g.rt.insert_or_assign(
                    p,
                    c,
                    [10 * a, 0, 200 + k],
                    [0.3 * a, 0.1 * k, -0.2 * a],
                    timestamp=t0 + i * step,
                )
    return g, t0, t0 + n * step


def _per_call_us(fn: Callable[[], object], calls: int) -> float:
    t = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t) / calls * 1e6


def main() -> None:
    ap = bench_args(__doc__)
    args = ap.parse_args()
    seconds = 1.0 if args.quick else 5.0
    calls = 2_000 if args.quick else 20_000
    rng = random.Random(0)
    rows = []

    g, _first, last = _chain(seconds)
    held = g.rt.history("base", "shoulder")
    stamps = [rng.randrange(held[0][0], last) for _ in range(calls)]
    it = iter(stamps * 2)
    at_us = _per_call_us(lambda: g.rt.transform_at("world", "tool", next(it)), calls)
    latest_us = _per_call_us(lambda: g.rt.transform("world", "tool"), calls)
    it2 = iter(stamps * 2)
    nearest_us = _per_call_us(lambda: g.rt.transform("world", "tool", next(it2)), calls)
    rows += [
        {
            "figure": "transform_at over a 6-edge chain (interpolated, random instants)",
            "value": at_us,
            "unit": "us",
            "goal": f"<= {GOAL_US:.0f}",
            "ok": at_us <= GOAL_US,
        },
        {
            "figure": "  transform of the latest poses (cached)",
            "value": latest_us,
            "unit": "us",
            "goal": "",
            "ok": None,
        },
        {
            "figure": "  transform at a timestamp (nearest recorded pose, no interpolation)",
            "value": nearest_us,
            "unit": "us",
            "goal": "",
            "ok": None,
        },
        {
            "figure": "poses held by a 1 kHz edge (default history: 5 s, at most 8,192)",
            "value": len(held),
            "unit": "",
            "goal": "",
            "ok": None,
        },
    ]

    writes = int(seconds * RATE_HZ) * len(MOVING)
    for label, kw in (("default history", {}), ("no history", {"history": 1, "history_s": 0})):
        t = time.perf_counter()
        _chain(seconds, **kw)
        us = (time.perf_counter() - t) / writes * 1e6
        rows.append(
            {
                "figure": f"RT write in a batch of 3 ({label})",
                "value": us,
                "unit": "us",
                "goal": "",
                "ok": None,
            }
        )

    hist = PoseHistory(8192, 5_000_000_000)
    tr, rot = np.array([1, 2, 3], np.float32), np.array([0.1, 0.2, 0.3], np.float32)
    n = 20_000 if args.quick else 200_000
    t = time.perf_counter()
    for i in range(n):
        hist.add(i * 1_000_000, tr, rot)
    rows.append(
        {
            "figure": "one pose recorded in an edge's history (1 kHz, 5 s kept)",
            "value": (time.perf_counter() - t) / n * 1e6,
            "unit": "us",
            "goal": "",
            "ok": None,
        }
    )

    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    h, _, _ = _chain(seconds)
    after = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    hist_kb = (after - before) / 1e3 / len(MOVING)
    rows.append(
        {
            "figure": f"memory of the chain per 1 kHz edge, {seconds:.0f} s of poses",
            "value": hist_kb,
            "unit": "KB",
            "goal": "",
            "ok": None,
        }
    )
    del h
    report(
        "transform_at", rows, args.out or Path(__file__).parent / "results" / "transform_at.json"
    )


if __name__ == "__main__":
    main()
