"""Experiment E2 (self-calibration) at full size: 50 trials per cell (seeds 0-49, C0 first).

    python benchmarks/bench_calibration.py            # the cells below, rendered images
    python benchmarks/bench_calibration.py --quick    # 1 trial, 5 of the cells

Cells: views (top / four) x cost (paper / translation) at 640x480 and maxfev 1000; the four
views at 1280x720 and with maxfev 5000; the wide prior C2; 1, 2 and 3 cubes; the unsystematic
and coordinated scene-change controls. Writes benchmarks/results/calibration.json and the
trials (with the cost per evaluation) under benchmarks/results/calibration/.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.experiments.calibration import CalibrationParams, run_trial, summarize
from agents.experiments.report import write_jsonl
from benchmarks._common import RESULTS, bench_args, report

CELLS: list[tuple[str, CalibrationParams]] = [
    ("four/paper", CalibrationParams(views="four")),
    ("four/translation", CalibrationParams(views="four", cost="translation")),
    ("top/paper", CalibrationParams(views="top")),
    ("top/translation", CalibrationParams(views="top", cost="translation")),
    ("four/paper 1280x720", CalibrationParams(views="four", resolution="1280x720")),
    ("four/paper maxfev 5000", CalibrationParams(views="four", maxfev=5000)),
    ("top/paper maxfev 5000", CalibrationParams(views="top", maxfev=5000)),
    ("four/paper C2 maxfev 5000", CalibrationParams(views="four", corruption="C2", maxfev=5000)),
    ("four/paper 1 cube", CalibrationParams(views="four", n_cubes=1)),
    ("four/paper 2 cubes", CalibrationParams(views="four", n_cubes=2)),
    ("four/paper 3 cubes", CalibrationParams(views="four", n_cubes=3)),
    (
        "control unsystematic",
        CalibrationParams(views="four", control="unsystematic", heldout_layouts=0),
    ),
    (
        "control coordinated",
        CalibrationParams(views="four", control="coordinated", heldout_layouts=0),
    ),
]


# --quick checks the script runs: a cell of each kind (views, cost, cubes, the two controls)
QUICK_CELLS = {
    "four/paper",
    "top/translation",
    "four/paper 2 cubes",
    "control unsystematic",
    "control coordinated",
}


def main() -> None:
    ap = bench_args(__doc__)
    args = ap.parse_args()
    n = 1 if args.quick else 50
    out = RESULTS / "calibration"
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    cells = [c for c in CELLS if c[0] in QUICK_CELLS] if args.quick else CELLS
    for name, p in cells:
        t0 = time.perf_counter()
        trials = []
        for seed in range(n):
            trials.append(run_trial(seed, p))
            print(f"\r{name}: {seed + 1}/{n}", end="", file=sys.stderr, flush=True)
        print(file=sys.stderr)
        s = summarize(trials)
        fname = "".join(c if c.isalnum() else "_" for c in name)
        write_jsonl(out / f"{fname}.jsonl", [t.to_json() for t in trials])
        gated = name == "four/paper"
        if p.control == "none":
            held = s["heldout_median_mm"]
            rows += [
                {
                    "figure": f"E2 {name}: camera error median",
                    "unit": "mm / deg",
                    "value": f"{s['error_median_mm']:.2f} / {s['error_median_deg']:.3f}",
                    "goal": "<= 3 / 0.3" if gated else "",
                    "ok": (s["error_median_mm"] <= 3 and s["error_median_deg"] <= 0.3)
                    if gated
                    else None,
                },
                {
                    "figure": f"E2 {name}: trials under 10 mm and 1 deg",
                    "unit": "",
                    "value": f"{s['under_10mm_1deg']}/{n}",
                    "goal": f">= {0.94 * n:.0f}" if gated else "",
                    "ok": s["under_10mm_1deg"] >= 0.94 * n if gated else None,
                },
                {
                    "figure": f"E2 {name}: cost start / end / at the true X (medians)",
                    "unit": "",
                    "value": f"{s['cost_start_median']:.1f} / {s['cost_end_median']:.2f} / "
                    f"{s['cost_true_median']:.2f}",
                    "goal": "",
                    "ok": None,
                },
                {
                    "figure": f"E2 {name}: held-out world error median",
                    "unit": "mm",
                    "value": "-" if held is None else f"{held:.2f}",
                    "goal": "<= 5" if gated else "",
                    "ok": (held is not None and held <= 5) if gated else None,
                },
                {
                    "figure": f"E2 {name}: recalibration time max / evaluations median",
                    "unit": "s",
                    "value": f"{s['seconds_max']:.3f} / {s['evaluations_median']:.0f}",
                    "goal": "<= 5" if gated else "",
                    "ok": s["seconds_max"] <= 5 if gated else None,
                },
                {
                    "figure": f"E2 {name}: triggered (C0/C1 starts) / false triggers",
                    "unit": "",
                    "value": f"{s['triggered']}/{n} / {s['false_triggers']}",
                    "goal": "",
                    "ok": None,
                },
            ]
        elif p.control == "unsystematic":
            rows.append(
                {
                    "figure": f"E2 {name}: moved cube flagged, recalibration not kept",
                    "unit": "",
                    "value": str(all(s["pass"].values())),
                    "goal": "True",
                    "ok": all(s["pass"].values()),
                }
            )
        else:
            rows.append(
                {
                    "figure": f"E2 {name}: recalibrated (wrongly, as expected) / error",
                    "unit": "mm",
                    "value": f"{sum(t.accepted for t in trials)}/{n} / {s['error_median_mm']:.1f}",
                    "goal": "",
                    "ok": None,
                }
            )
        rows.append(
            {
                "figure": f"E2 {name}: wall time",
                "unit": "s",
                "goal": "",
                "ok": None,
                "value": round(time.perf_counter() - t0, 1),
            }
        )
    report("calibration", rows, args.out)


if __name__ == "__main__":
    main()
