"""Experiment E3 (occlusion) at full size: 30 trials per cell.

    python benchmarks/bench_occlusion.py            # rendered images on the main cells (30
                                                    # trials), then the parametric sweep: speeds
                                                    # x swaps, the 145 mm box and the 70 mm cup,
                                                    # noise 5 mm, lifting, the surprise control
    python benchmarks/bench_occlusion.py --quick    # 1 / 2 trials per cell
    python benchmarks/bench_occlusion.py --only lift    # the cells that lift box A at the
                                                        # end: the lifted ending, the control

Writes benchmarks/results/occlusion.json and occlusion/*.jsonl.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.experiments.occlusion import OcclusionParams, run_trial, summarize
from agents.experiments.report import write_jsonl
from benchmarks._common import RESULTS, bench_args, report


def main() -> None:
    ap = bench_args(__doc__)
    ap.add_argument(
        "--only",
        choices=("lift",),
        help="lift: only the cells where box A is lifted off the cube at the end",
    )
    args = ap.parse_args()
    n = 2 if args.quick else 30
    n_img = 1 if args.quick else 30
    out = RESULTS / "occlusion"
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    # the image pipeline (rendered frames, tag estimator) on the main cells: each trial renders
    # ~250 frames (~15 s a trial); the parametric noise for the whole sweep
    cells = [OcclusionParams(speed=v, swaps=1) for v in (150.0, 300.0)]
    cells += [
        OcclusionParams(box="cup", speed=150.0, swaps=2, ending="lift"),
        OcclusionParams(speed=150.0, swaps=1, remove_cube=True),
    ]
    par: dict[str, Any] = {"noise": "parametric"}
    cells += [OcclusionParams(speed=v, swaps=k, **par) for v in (150.0, 300.0) for k in (1, 2, 3)]
    cells += [
        OcclusionParams(box="cup", speed=150.0, swaps=1, **par),
        OcclusionParams(box="cup", speed=300.0, swaps=2, **par),
        OcclusionParams(speed=150.0, sigma=5.0, swaps=2, **par),
        OcclusionParams(speed=300.0, sigma=5.0, swaps=2, **par),
        OcclusionParams(box="cup", speed=150.0, swaps=2, ending="lift", **par),
        OcclusionParams(box="box", speed=150.0, swaps=2, ending="lift", **par),
        OcclusionParams(speed=150.0, swaps=1, remove_cube=True, **par),
    ]
    if args.only == "lift":
        cells = [p for p in cells if p.remove_cube or p.ending == "lift"]
    for p in cells:
        t0 = time.perf_counter()
        trials = [run_trial(s, p) for s in range(n_img if p.noise == "image" else n)]
        s = summarize(trials)
        noise = "images" if p.noise == "image" else f"sigma {p.noise_mm:g}"
        tag = (
            f"E3 {p.box} {p.speed / 1000:.2f} m/s, {p.swaps} swap(s), {noise}"
            + (", control" if p.remove_cube else "")
            + (", lifted at the end" if p.ending == "lift" and not p.remove_cube else "")
        )
        fname = "".join(c if c.isalnum() or c in "._" else "_" for c in tag)
        write_jsonl(out / f"{fname}.jsonl", [t.to_json() for t in trials])
        if p.remove_cube:
            rows.append(
                {
                    "figure": f"{tag}: surprise raised",
                    "value": s["surprise_rate_control"],
                    "unit": "",
                    "goal": "1.0",
                    "ok": s["surprise_rate_control"] == 1.0,
                }
            )
        elif p.ending == "lift":
            rows.append(
                {
                    "figure": f"{tag}: reappearance error median (reappeared)",
                    "unit": "mm",
                    "value": f"{s['reappear_error_median_mm']:.1f} ({s['reappeared']})",
                    "goal": "<= 15" if p.box == "cup" else "",
                    "ok": all(s["pass"].values()) if p.box == "cup" else None,
                }
            )
            rows.append(
                {
                    "figure": f"{tag}: containment identity, false falls, false surprises",
                    "value": f"{s['identity']:.2f}, {s['false_falls']}, {s['false_surprises']}",
                    "unit": "",
                    "goal": "1.0, 0, 0",
                    "ok": s["identity"] == 1.0
                    and s["false_falls"] == 0
                    and s["false_surprises"] == 0,
                }
            )
        else:
            need = 1.0 if p.speed <= 150 else 0.97
            rows.append(
                {
                    "figure": f"{tag}: containment identity",
                    "value": s["identity"],
                    "unit": "",
                    "goal": f">= {need}",
                    "ok": s["identity"] >= need,
                }
            )
            rows.append(
                {
                    "figure": f"{tag}: falls detected / max latency",
                    "value": f"{s['falls_detected']:.2f} / {s['fall_latency_ticks_max']}",
                    "unit": "ticks",
                    "goal": "1.0 / <= 3",
                    "ok": s["pass"]["falls detected 100 % within 3 ticks"],
                }
            )
            rows.append(
                {
                    "figure": f"{tag}: false falls",
                    "value": s["false_falls"],
                    "unit": "",
                    "goal": "0",
                    "ok": s["false_falls"] == 0,
                }
            )
            rows.append(
                {
                    "figure": f"{tag}: hidden-cube error median",
                    "unit": "mm",
                    "value": s["hidden_error_median_mm"],
                    "goal": "",
                    "ok": None,
                }
            )
        rows.append(
            {
                "figure": f"{tag}: trials, wall time",
                "unit": "",
                "goal": "",
                "ok": None,
                "value": f"{len(trials)}, {time.perf_counter() - t0:.1f} s",
            }
        )
    report("occlusion", rows, args.out)


if __name__ == "__main__":
    main()
