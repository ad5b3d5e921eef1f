"""The deliberative loop (issue: missions carried out): success over seeded layouts, the
agreement of place predictions with what then happens, and the time one prediction takes.

    python benchmarks/bench_mission.py                 # 50 layouts, 100 placements
    python benchmarks/bench_mission.py --quick         # 4 layouts, 20 placements
    python benchmarks/bench_mission.py --only predict  # the placements only
    python benchmarks/bench_mission.py --only latency  # mission set -> arm moving, agents

Layouts: seed s has 1 + s % 4 cubes (sim.layouts.random_layout, as the arm controller lays
them out); with two or more, the mission is "place cube_1 on cube_0", with one, "place cube_0
on table at X Y" at a random reachable place. A mission succeeds when it ends ``done`` and the
truth world has the cube within 10 mm of its goal. Everything runs in one process on simulated
time (agents.mission.cell.Cell: the same pieces as the agent processes).

Placements: half on a tower (a cube let go 2 mm above another one, off its centre by 0-35 mm),
half at the table's edge (its centre 30 mm inside to 25 mm outside). The prediction runs in the
belief (the lower cube where perception put it: the truth plus 1 mm of noise per axis); what
happens runs in a truth world with its own friction (0.45-0.65), with the same test (the cube
within 8 mm of where it was let go, tilted less than 10 deg, nothing else moved 8 mm).

Latency: ``cortex demo --part mission`` (agent processes over Zenoh on loopback) run 5 times
(2 with --quick); the time from the mission request written to the first change of the
gripper's pose seen by an observer replica (polled every 50 ms).

Writes benchmarks/results/mission.json.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._common import bench_args, report


def _layouts(n: int) -> dict[str, Any]:
    from agents.mission.cell import Cell

    ok, times, fails = 0, [], []
    for seed in range(n):
        cubes = 1 + seed % 4
        rng = np.random.default_rng(1000 + seed)
        c = Cell(cubes, seed=seed)
        try:
            c.settle()
            if cubes >= 2:
                text = "place cube_1 on cube_0"
            else:
                x, y = rng.uniform(300, 560), rng.uniform(-150, 150)
                text = f"place cube_0 on table at {x:.0f} {y:.0f}"
            t0 = time.perf_counter()
            r = c.run(text, timeout_s=90.0)
            wall = time.perf_counter() - t0
            good = r.status.startswith("done")
            if good and cubes >= 2:
                low, top = c.truth("cube_0"), c.truth("cube_1")
                good = float(np.linalg.norm(low[:2, 3] - top[:2, 3])) <= 10.0
                good = good and bool(abs(top[2, 3] - low[2, 3] - 40.0) <= 10.0)
            elif good:
                t = c.truth("cube_0")
                good = math.hypot(t[0, 3] - x, t[1, 3] - y) <= 10.0 and abs(t[2, 3] - 20) <= 10
            good = bool(good)
            ok += good
            times.append(r.seconds)
            if not good:
                fails.append(f"seed {seed} ({cubes} cubes): {r.status}")
            print(
                f"  seed {seed:>2}  {cubes} cubes  {'ok ' if good else 'NO '} "
                f"{r.seconds:5.1f} s simulated, {wall:5.1f} s wall  {r.status}",
                flush=True,
            )
        finally:
            c.close()
    return {"ok": ok, "n": n, "seconds": times, "fails": fails}


def _placements(n: int) -> dict[str, Any]:
    from dsr import Graph
    from dsr.rtmath import make_rt
    from dsr.world import load_world, packaged_worlds
    from sim.handler import SimulationHandler
    from sim.predict import predict_place
    from sim.truth import TruthWorld

    rng = np.random.default_rng(7)
    agree, ms, rows = 0, [], []
    for i in range(n):
        tower = i % 2 == 0
        yaw = float(rng.uniform(-math.pi, math.pi))
        if tower:
            low = make_rt([rng.uniform(380, 500), rng.uniform(-80, 80), 20.0], [0, 0, yaw])
            off = rng.uniform(0, 35)
            a = rng.uniform(-math.pi, math.pi)
            place = make_rt(
                [low[0, 3] + off * math.cos(a), low[1, 3] + off * math.sin(a), 62.0],
                [0, 0, yaw + rng.uniform(-0.2, 0.2)],
            )
            what = f"tower, {off:.0f} mm off"
        else:
            low = None
            x = 700.0 + rng.uniform(-30, 25)
            place = make_rt([x, rng.uniform(-200, 200), 22.0], [0, 0, 0.0])
            what = f"edge, centre {x - 700:+.0f} mm"
        # the belief: the handler's world, the lower cube where perception put it
        g = Graph(1, "p")
        load_world(g, packaged_worlds()["kinova_table"])
        g.insert_node("cube", "cube_1")
        g.rt.insert_or_assign("table", "cube_1", place[:3, 3], [0, 0, 0])
        if low is not None:
            seen = low.copy()
            seen[:3, 3] += rng.normal(0, 1.0, 3)
            g.insert_node("cube", "cube_0")
            g.rt.insert_or_assign("table", "cube_0", seen[:3, 3], [0, 0, yaw])
        h = SimulationHandler(g)
        h.sync_from_graph()
        h.world.advance(0.5)
        pred = predict_place(h, g.id_of("cube_1") or 0, place)
        h.close()
        ms.append(pred.seconds * 1000.0)
        # what happens: a truth world of its own friction
        tw = TruthWorld(friction=float(rng.uniform(0.45, 0.65)))
        try:
            others = []
            if low is not None:
                b0 = tw.add_cube(0, low)
                tw.settle(0.5)
                others.append((b0, tw.pose(b0)))
            b1 = tw.add_cube(1, place)
            tw.settle(1.5)
            end = tw.pose(b1)
            moved = float(np.linalg.norm(end[:3, 3] - place[:3, 3]))
            tilt = math.degrees(math.acos(float(np.clip(end[:3, 2] @ place[:3, 2], -1, 1))))
            pushed = max(
                (float(np.linalg.norm(tw.pose(b)[:3, 3] - at[:3, 3])) for b, at in others),
                default=0.0,
            )
            stable = bool(moved <= 8.0 and tilt <= 10.0 and pushed <= 8.0)
        finally:
            tw.close()
        agree += int(pred.stable == bool(stable))
        rows.append(
            {
                "placement": what,
                "predicted": pred.outcome,
                "observed": "stable" if stable else "falls",
            }
        )
    return {"agree": agree, "n": n, "ms": ms, "rows": rows}


def _latency(n: int) -> list[float]:
    from agents.mission_demo import run_mission_demo

    out = []
    for i in range(n):
        r = run_mission_demo(quiet=True)
        print(f"  run {i}: ok={r.ok} set -> moving {r.set_to_moving_s} s", flush=True)
        if r.set_to_moving_s is not None:
            out.append(r.set_to_moving_s)
    return out


def main() -> None:
    ap = bench_args(__doc__)
    ap.add_argument("--only", choices=("predict", "layouts", "latency"))
    args = ap.parse_args()
    rows: list[dict[str, Any]] = []
    if args.only in (None, "latency"):
        lat = _latency(2 if args.quick else 5)
        rows.append(
            {
                "figure": "mission set -> arm moving, median / max",
                "value": f"{np.median(lat):.2f} / {max(lat):.2f}" if lat else "none moved",
                "unit": "s",
                "goal": "<= 0.5",
                "ok": bool(lat) and max(lat) <= 0.5,
            }
        )
    if args.only in (None, "layouts"):
        lay = _layouts(4 if args.quick else 50)
        rows.append(
            {
                "figure": "pick-and-place success over seeded layouts (1-4 cubes)",
                "value": round(100.0 * lay["ok"] / lay["n"], 1),
                "unit": "%",
                "goal": ">= 95",
                "ok": lay["ok"] >= 0.95 * lay["n"],
                "n": lay["n"],
                "fails": lay["fails"],
            }
        )
        rows.append(
            {
                "figure": "mission duration median (simulated time)",
                "value": round(float(np.median(lay["seconds"])), 2),
                "unit": "s",
                "goal": "",
                "ok": None,
            }
        )
    if args.only in (None, "predict"):
        pl = _placements(20 if args.quick else 100)
        rows.append(
            {
                "figure": "prediction agreement (stable / falls), edge and tower",
                "value": round(100.0 * pl["agree"] / pl["n"], 1),
                "unit": "%",
                "goal": ">= 95",
                "ok": pl["agree"] >= 0.95 * pl["n"],
                "n": pl["n"],
                "placements": pl["rows"],
            }
        )
        rows.append(
            {
                "figure": "time to predict one placement, p50 / max",
                "value": f"{np.median(pl['ms']):.1f} / {max(pl['ms']):.1f}",
                "unit": "ms",
                "goal": "<= 200",
                "ok": max(pl["ms"]) <= 200.0,
            }
        )
    report("mission", rows, args.out)


if __name__ == "__main__":
    main()
