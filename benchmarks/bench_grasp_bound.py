"""How well any detector could tell protocol G's pinch from its 25 mm near miss in time.

    python benchmarks/bench_grasp_bound.py           # the grid below
    python benchmarks/bench_grasp_bound.py --quick   # the protocol cell and sigma 12 only

An upper bound, not a measurement of the simulation handler: an observer that knows both
trajectories exactly (the pinch with the pads ``pad`` mm outside the faces, the near miss
``miss`` mm outside), the tick the true grasp begins and which frames were dropped, and that
decides once, at the last tick an onset still counts as on time (0.2 s after it). Its best test
is the likelihood ratio of the two tips' readings; the EMA the hand detector applies is
invertible, so that is the ratio of the raw readings, and its discriminability is

    d' = sqrt(2 * (1 - dropout) * sum_t delta(t)^2) / sigma

where ``delta(t)`` is the gap between the two trajectories (mm along the pinch axis) at each tick
up to that last one, and 2 counts the two fingertips. Fingertip radius does not enter: the ideal
observer does not need a contact model. Two of issue 14's goals together ask, at even odds, for
every one of 200 grasps on time (a miss rate under 1 - 0.5 ** (1 / 200)) and for at most 2 %
false grasps: ``d' >= z(1 - 0.0035) + z(1 - 0.02)``. A real detector knows neither the pinch
time nor the miss distance and must watch the whole near miss (3.8 s), so it needs more.
Writes benchmarks/results/grasp_bound.json.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from statistics import NormalDist

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.experiments.grasp import trajectory
from agents.experiments.params import GraspParams
from benchmarks._common import bench_args, report

TRIALS = 200
FALSE_MAX = 0.02
ON_TIME_S = 0.2


def needed() -> float:
    """The d' an observer needs for both goals at even odds (module docstring)."""
    z = NormalDist().inv_cdf
    miss_rate = 1 - 0.5 ** (1 / TRIALS)
    return z(1 - miss_rate) + z(1 - FALSE_MAX)


def d_prime(sigma: float, dropout: float, pad: float, miss: float = 25.0) -> float:
    """The ideal observer's d' for pinch against near miss (module docstring)."""
    p = GraspParams(sigma=sigma, dropout=dropout, pad=pad, miss=miss)
    grasp, near = trajectory("grasp", p), trajectory("near_miss", p)
    onset = next(i for i, s in enumerate(grasp) if s["hold"] > 0)
    last = onset + round(ON_TIME_S / p.tick_s)
    energy = sum((g["gap"] - n["gap"]) ** 2 for g, n in zip(grasp[: last + 1], near, strict=False))
    return math.sqrt(2 * (1 - dropout) * energy) / sigma


def main() -> None:
    args = bench_args(__doc__).parse_args()
    goal = needed()
    cells = (
        [(8.0, 0.05, 10.0), (12.0, 0.05, 10.0)]
        if args.quick
        else [
            (s, d, pad)
            for pad in (10.0, 5.0)
            for d in (0.05, 0.15)
            for s in (4.0, 8.0, 10.0, 12.0, 16.0)
        ]
    )
    rows = []
    for sigma, dropout, pad in cells:
        dp = d_prime(sigma, dropout, pad)
        rows.append(
            {
                "figure": f"d' pinch vs 25 mm miss: sigma {sigma:g} mm, dropout {dropout:g}, "
                f"pads {pad:g} mm out",
                "value": round(dp, 2),
                "unit": "",
                "goal": f">= {goal:.2f}",
                "ok": dp >= goal,
            }
        )
    report("grasp_bound", rows, args.out)


if __name__ == "__main__":
    main()
