"""Figures of the simulation handler and of experiment E1 at full size.

    python benchmarks/bench_sim.py            # full: 50 trials per E1 scene type and noise
    python benchmarks/bench_sim.py --quick    # small, to check the script runs
    python benchmarks/bench_sim.py --only grasp    # G alone (200 trials per cell)

Writes benchmarks/results/sim.json (and E1 outputs under benchmarks/results/perception/).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.experiments.perception import SCENES, PerceptionParams, run_trial, summarize
from agents.experiments.report import write_jsonl, write_summary
from benchmarks._common import RESULTS, bench_args, report
from dsr import Graph
from dsr.world import load_world, packaged_worlds
from sim.handler import SimulationHandler


def sync_rate(n: int, seconds: float, settle_s: float = 0.0) -> float:
    """Ticks/s of graph -> simulation -> virtual_RT with ``n`` cubes on the table, after
    ``settle_s`` of simulated time (resting bodies sleep in Bullet after about 2 s)."""
    g = Graph(1)
    load_world(g, packaged_worlds()["kinova_table"])
    side = math.ceil(math.sqrt(n))
    for i in range(n):
        c = g.insert_node("cube", f"cube_{i}")
        x, y = (i % side) * 50 - side * 25, (i // side) * 50 - side * 25
        g.rt.insert_or_assign("root", c, [x, y, 25], [0, 0, 0.1 * i])
    h = SimulationHandler(g)
    h.tick()
    h.world.advance(settle_s)
    ticks = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        h.tick()
        ticks += 1
    rate = ticks / (time.perf_counter() - t0)
    assert len(g.edges("virtual_RT")) == n
    h.close()
    return rate


def main() -> None:
    ap = bench_args(__doc__)
    ap.add_argument("--only", choices=("sync", "e1", "grasp"), help="one part of the figures")
    args = ap.parse_args()
    rows: list[dict[str, Any]] = []

    def row(figure: str, value: Any, unit: str, goal: str = "", ok: bool | None = None) -> None:
        rows.append({"figure": figure, "value": value, "unit": unit, "goal": goal, "ok": ok})

    sizes = ((10, 200), (100, 60)) if args.quick else ((10, 200), (100, 60), (500, 20))
    for n, goal in sizes if args.only in (None, "sync") else ():
        r = sync_rate(n, 0.5 if args.quick else 3.0, settle_s=3.0)
        row(f"sync cycle with {n} objects at rest", r, "Hz", f">= {goal}", r >= goal)
        r = sync_rate(n, 0.5 if args.quick else 3.0)
        row(f"  ... all {n} just dropped (every body awake)", r, "Hz")
    seeds = 1 if args.quick else 50
    out = RESULTS / "perception"
    out.mkdir(parents=True, exist_ok=True)
    e1 = args.only in (None, "e1")
    for noise, scene in [(n, sc) for n in ("image", "parametric") for sc in SCENES if e1]:
        t0 = time.perf_counter()
        params = PerceptionParams(noise=noise)
        trials = [run_trial(scene, s, params) for s in range(seeds)]
        dt = time.perf_counter() - t0
        write_jsonl(out / f"{scene}_{noise}.jsonl", [t.to_json() for t in trials])
        s = summarize(trials)
        write_summary(out / f"{scene}_{noise}_summary.json", s)
        scene = f"{scene} ({noise})"
        if noise == "image":
            row(f"E1 {scene}: cubes the estimator missed", s["missed"], "", "0", s["missed"] == 0)
        row(
            f"E1 {scene}: cubes settled (|dz| <= 1 mm, tilt <= 1 deg)",
            s["settled_fraction"],
            "",
            ">= 0.99",
            s["settled_fraction"] >= 0.99,
        )
        row(
            f"E1 {scene}: |dz| median before -> after",
            f"{s['dz_before_median_mm']:.2f} -> {s['dz_after_median_mm']:.3f}",
            "mm",
        )
        row(
            f"E1 {scene}: lateral median before -> after, p95 after",
            f"{s['lateral_before_median_mm']:.2f} -> {s['lateral_after_median_mm']:.2f}, "
            f"{s['lateral_after_p95_mm']:.2f}",
            "mm",
            "p95 <= 12",
            s["pass"]["lateral p95 after <= 12 mm"]
            and s["pass"]["lateral median after <= before + 3 mm"],
        )
        row(
            f"E1 {scene}: max penetration",
            s["max_penetration_mm"],
            "mm",
            "<= 1",
            s["max_penetration_mm"] <= 1,
        )
        row(f"E1 {scene}: max settle time", s["settle_max_s"], "s", "<= 1", s["settle_max_s"] <= 1)
        row(
            f"E1 {scene}: explosions / collapsed towers",
            f"{s['explosions']} / {s['towers_collapsed']}",
            "",
            "0 / 0",
            s["explosions"] == 0 and s["towers_collapsed"] == 0,
        )
        row(f"E1 {scene}: trials, wall time", f"{seeds}, {dt:.1f} s", "")
    from agents.experiments.grasp import GraspParams
    from agents.experiments.grasp import run_trial as grasp_trial
    from agents.experiments.grasp import summarize as grasp_summary

    n = 2 if args.quick else 200
    cells = ((10.0, 10.0), (15.0, 10.0), (15.0, 5.0), (20.0, 10.0))
    for radius, pad in cells if args.only in (None, "grasp") else ():
        p = GraspParams(radius=radius, sigma=8.0, miss=25.0, pad=pad)
        t0 = time.perf_counter()
        grasps = [grasp_trial("grasp", s, p) for s in range(n)] + [
            grasp_trial("near_miss", s, p) for s in range(n)
        ]
        near15 = GraspParams(radius=radius, sigma=8.0, miss=15.0)
        n15 = [grasp_trial("near_miss", s, near15) for s in range(n)]
        s = grasp_summary(grasps, p)
        tag = f"G r={radius:.0f} mm, pads {pad:.0f} mm off, sigma 8 mm"
        row(
            f"{tag}: onset within 0.2 s",
            s["onset_within_0.2s"],
            "",
            "1.0",
            s["onset_within_0.2s"] == 1.0,
        )
        row(
            f"{tag}: release latency max",
            s["release_latency_max_s"],
            "s",
            "<= 0.55",
            s["pass"]["release <= 0.55 s"],
        )
        row(f"{tag}: losses during the hold", s["losses"], "", "0", s["losses"] == 0)
        row(
            f"{tag}: false grasps, 25 mm near miss",
            s["false_grasps"],
            "",
            "<= 0.02",
            s["false_grasps"] <= 0.02,
        )
        row(f"{tag}: false grasps, 15 mm near miss", grasp_summary(n15, near15)["false_grasps"], "")
        row(
            f"{tag}: carried cube error, median",
            s["carried_error_median_mm"],
            "mm",
            "<= 15",
            (s["carried_error_median_mm"] or 99) <= 15,
        )
        row(
            f"{tag}: placed cube error median / max; trials over 5 mm",
            f"{s['placed_error_median_mm']:.2f} / {s['placed_error_max_mm']:.2f}; "
            f"{s['placed_over_5mm']}",
            "mm",
            "<= 5 each",
            s["pass"]["placed within 5 mm (every trial)"],
        )
        row(f"{tag}: trials, wall time", f"{3 * n}, {time.perf_counter() - t0:.1f} s", "")
    report("sim", rows, args.out)


if __name__ == "__main__":
    main()
