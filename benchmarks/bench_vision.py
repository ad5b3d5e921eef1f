"""Tag detection on rendered frames: detection rate, pose error, estimator time per frame.

    python benchmarks/bench_vision.py            # 50 scenes x 4 cubes per setting
    python benchmarks/bench_vision.py --quick    # 5 scenes

Scenes: 4 tagged cubes (36h11, 30 mm black square on the 40 mm face) settled at random in the
20 x 14 cm area under the top-view camera of the packaged world (650 mm above the table), in a
truth world; frames rendered by TinyRenderer with the D415-like noise (a), a depth-scale bias
drawn per scene. Settings: the top view at 640x480 and 1280x720, and an oblique view (the
calibration views) at 640x480. Writes benchmarks/results/vision.json.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.experiments.calibration import calibration_views
from agents.experiments.imaging import RESOLUTIONS
from agents.perception.tags import CubeTagEstimator
from benchmarks._common import bench_args, report
from dsr.rtmath import invert
from sim.layouts import HAND_EYE, random_layout
from sim.sensor_noise import D415Noise
from sim.truth import TruthWorld


def _rot_deg(a: Any, b: Any) -> float:
    r = a[:3, :3].T @ b[:3, :3]
    return math.degrees(math.acos(float(np.clip((np.trace(r) - 1) / 2, -1, 1))))


def run(setting: str, n: int) -> dict[str, Any]:
    res, view = setting.split("/")
    intr = RESOLUTIONS[res]
    est = CubeTagEstimator(intr)
    tool = calibration_views("four")[0 if view == "top" else 1]
    cam = tool @ HAND_EYE
    rng = np.random.default_rng(1)
    seen = total = 0
    pos, rot, times, render = [], [], [], []
    for _ in range(n):
        tw = TruthWorld(friction=float(rng.uniform(0.45, 0.65)))
        bodies = [tw.add_cube(i, pose) for i, pose in enumerate(random_layout(rng, 4))]
        tw.settle(1.0)
        t0 = time.perf_counter()
        frame = tw.render(cam, intr, D415Noise().trial(rng), rng)
        render.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        obs = est.estimate(frame.rgb, frame.depth)
        times.append(time.perf_counter() - t0)
        total += len(bodies)
        for o in obs:
            if o.tag_id >= len(bodies):
                continue  # a false detection: counted by the rate falling short
            seen += 1
            truth = invert(cam) @ tw.pose(bodies[o.tag_id])
            pos.append(float(np.linalg.norm(o.pose[:3, 3] - truth[:3, 3])))
            rot.append(_rot_deg(o.pose, truth))
        tw.close()
    return {
        "rate": seen / total,
        "pos_med": float(np.median(pos)),
        "pos_p95": float(np.percentile(pos, 95)),
        "rot_med": float(np.median(rot)),
        "t_med_ms": 1000 * float(np.median(times)),
        "t_p95_ms": 1000 * float(np.percentile(times, 95)),
        "render_ms": 1000 * float(np.median(render)),
        "cubes": total,
    }


def main() -> None:
    ap = bench_args(__doc__)
    args = ap.parse_args()
    n = 5 if args.quick else 50
    rows: list[dict[str, Any]] = []
    for setting in ("640x480/top", "1280x720/top", "640x480/oblique"):
        r = run(setting, n)
        gated = setting == "640x480/top"
        rows += [
            {
                "figure": f"{setting}: detection rate ({r['cubes']} cubes)",
                "value": r["rate"],
                "unit": "",
                "goal": ">= 0.97" if gated else "",
                "ok": r["rate"] >= 0.97 if gated else None,
            },
            {
                "figure": f"{setting}: position error median / p95",
                "unit": "mm",
                "value": f"{r['pos_med']:.2f} / {r['pos_p95']:.2f}",
                "goal": "<= 3 median" if gated else "",
                "ok": r["pos_med"] <= 3 if gated else None,
            },
            {
                "figure": f"{setting}: rotation error median",
                "unit": "deg",
                "value": r["rot_med"],
                "goal": "",
                "ok": None,
            },
            {
                "figure": f"{setting}: estimator time per frame median / p95",
                "unit": "ms",
                "value": f"{r['t_med_ms']:.1f} / {r['t_p95_ms']:.1f}",
                "goal": "<= 20" if gated else "",
                "ok": r["t_med_ms"] <= 20 if gated else None,
            },
            {
                "figure": f"{setting}: render time per frame (TinyRenderer)",
                "unit": "ms",
                "value": r["render_ms"],
                "goal": "",
                "ok": None,
            },
        ]
    report("vision", rows, args.out)


if __name__ == "__main__":
    main()
