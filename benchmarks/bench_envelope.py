"""The envelope of each experiment: its thresholds over the parameters a user is likely to move.

    python benchmarks/bench_envelope.py            # every sweep below, full size (~40 min)
    python benchmarks/bench_envelope.py --only grasp
    python benchmarks/bench_envelope.py --quick    # two values per axis, 2 trials a point

Each sweep is ``cortex experiment NAME ... --sweep A --sweep B`` (agents/experiments/sweep.py)
on seeds from 1000 (the tests use 0-19): perception noise up to twice the protocol's, the
fingertip radius +-30 %, dropped frames up to 15 %, box speeds and swaps, cubes 1-6, the
camera 500-800 mm above the table, calibration priors and budgets. It writes each sweep's
``sweep.json`` and heat map under ``benchmarks/results/envelope/`` (beside ``--out``), and one
table: for every sweep, the values of each axis at which every threshold holds, and the points
that fail.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.cli import main as cortex
from benchmarks._common import RESULTS, bench_args, report

FIRST_SEED = "1000"

# name -> (experiment, fixed options, the sweeps, quick sweeps, trials option, full, quick)
SWEEPS: dict[str, tuple[str, list[str], list[str], list[str], str, int, int]] = {
    "e1-noise-cubes": (
        "perception",
        ["--noise", "parametric"],
        ["pos_sigma=1.5:3:4", "n_cubes=2:6:5"],
        ["pos_sigma=1.5:3:2", "n_cubes=2,6"],
        "--seeds",
        10,
        2,
    ),
    "e1-camera": (
        "perception",
        ["--scene", "spread"],
        ["camera_height=500:800:4"],
        ["camera_height=500,800"],
        "--seeds",
        10,
        2,
    ),
    "e2-prior-budget": (
        "calibration",
        ["--views", "four", "--heldout-layouts", "0"],
        ["corruption=C1,C2", "maxfev=300,1000,5000"],
        ["corruption=C2", "maxfev=300,1000"],
        "--trials",
        20,
        2,
    ),
    "e2-protocol-cells": (  # every cell of protocol 5.2: views x cost x resolution x maxfev
        "calibration",
        ["--views", "both", "--cost", "both"],
        ["resolution=640x480,1280x720", "maxfev=1000,5000"],
        ["resolution=640x480", "maxfev=1000"],
        "--trials",
        20,
        2,
    ),
    "e2-cubes-camera": (
        "calibration",
        ["--views", "four", "--heldout-layouts", "0"],
        ["n_cubes=1:4:4", "camera_height=500:800:4"],
        ["n_cubes=1,4", "camera_height=500,800"],
        "--trials",
        10,
        2,
    ),
    "e3-cup-noise-speed": (
        "occlusion",
        ["--box", "cup", "--noise", "parametric", "--swaps", "2"],
        ["sigma=2:5:4", "speed=150,300"],
        ["sigma=2,5", "speed=150,300"],
        "--trials",
        20,
        2,
    ),
    "e3-box-swaps": (
        "occlusion",
        ["--box", "box", "--noise", "parametric", "--sigma", "5"],
        ["swaps=1:3:3", "speed=150,300"],
        ["swaps=1,3", "speed=300"],
        "--trials",
        20,
        2,
    ),
    "g-radius-noise": (
        "grasp",
        [],
        ["radius=10.5:19.5:4", "sigma=4:16:4"],
        ["radius=10.5,19.5", "sigma=4,16"],
        "--trials",
        40,
        2,
    ),
    "g-dropout": (
        "grasp",
        [],
        ["dropout=0:0.15:4"],
        ["dropout=0,0.15"],
        "--trials",
        40,
        2,
    ),
}


def _run(name: str, quick: bool, root: Path) -> dict[str, Any]:
    experiment, fixed, full, short, trials_flag, n_full, n_quick = SWEEPS[name]
    out = root / name
    argv = ["experiment", experiment, *fixed, trials_flag, str(n_quick if quick else n_full)]
    argv += ["--first-seed", FIRST_SEED, "--out", str(out)]
    for axis in short if quick else full:
        argv += ["--sweep", axis]
    print(f"\n$ cortex {' '.join(argv)}", flush=True)
    cortex(argv)  # (its exit status says whether every point held: both are results here)
    doc: dict[str, Any] = json.loads((out / "sweep.json").read_text())
    return doc


def main() -> None:
    ap = bench_args(__doc__)
    ap.add_argument("--only", choices=sorted({s[0] for s in SWEEPS.values()} | set(SWEEPS)))
    args = ap.parse_args()
    root = (args.out.parent if args.out else RESULTS) / "envelope"
    rows = []
    for name, spec in SWEEPS.items():
        if args.only and args.only not in (name, spec[0]):
            continue
        try:
            doc = _run(name, args.quick, root)
        except SystemExit as exc:  # (a sweep the experiment refuses: reported, the rest run)
            print(f"{name}: {exc}", file=sys.stderr)
            rows.append({"figure": f"{name}: refused", "value": str(exc), "unit": "", "ok": False})
            continue
        env = doc["envelope"]
        points = doc["points"]
        held = sum(p["holds"] for p in points)
        rows.append(
            {
                "figure": f"{name}: points where every threshold holds",
                "value": f"{held}/{len(points)}",
                "unit": "",
                "goal": "all",
                "ok": held == len(points),
                "envelope": {k: v for k, v in env.items() if k != "failing"},
                "failing": [
                    {**p["params"], "failed": p["failed"]} for p in points if not p["holds"]
                ],
                "command": doc["title"],
            }
        )
        for axis, values in env.items():
            if axis != "failing":
                print(f"  {name}: every threshold holds for {axis} in {values}")
    report("envelope", rows, args.out)


if __name__ == "__main__":
    main()
