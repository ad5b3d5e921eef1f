"""How well any detector could tell protocol G's pinch from its 25 mm near miss in time.

    python benchmarks/bench_grasp_bound.py           # the grid below
    python benchmarks/bench_grasp_bound.py --quick   # the protocol cell and sigma 12 only
    python benchmarks/bench_grasp_bound.py --realized  # the ideal observer on the very
                                                       # readings of each trial (seeds below)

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

Two more bounds of the same kind:

* **A contact test over a range of radii.** A detector that decides by contact sees a fingertip
  only through the signed distance from its sphere to the cube, by one rule whatever the
  radius. The pinch at the smallest radius ``r_lo`` and the near miss at the largest ``r_hi``
  then differ by ``miss - pad - (r_hi - r_lo)`` mm in what it sees, as a pinch and a near miss
  ``miss - (r_hi - r_lo)`` mm out do at one radius: its d' is that pair's.
* **Where a cube is put down.** An observer that knows when the hand came to rest and when
  it let go, and averages every fingertip reading between (``n`` ticks; each tip's reading
  places the cube, its gap known), has ``sigma / sqrt(2 (1 - dropout) n)`` per axis; the
  chance that it is more than 5 mm off (the protocol's gate, for every trial) is the
  Rayleigh tail ``exp(-25 / (2 s^2))``, and the chance that some trial of 200 is.

``--realized`` runs the two ideal observers on the readings that ``cortex experiment grasp``
draws for each trial (:func:`agents.experiments.grasp.scene`), so that the handler can be set
beside them trial by trial: the ideal placement's error, and the onset test's log-likelihood
ratio (pinch against the 25 mm near miss, by the last on-time tick; positive: pinch).

Writes benchmarks/results/grasp_bound.json (``--realized``: grasp_bound_realized.json).
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from functools import lru_cache
from pathlib import Path
from statistics import NormalDist

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


from agents.experiments.grasp import scene, trajectory
from agents.experiments.params import GraspParams
from benchmarks._common import bench_args, report

TRIALS = 200
FALSE_MAX = 0.02
ON_TIME_S = 0.2
PLACED_MM = 5.0


def needed() -> float:
    """The d' an observer needs for both goals at even odds (module docstring)."""
    z = NormalDist().inv_cdf
    miss_rate = 1 - 0.5 ** (1 / TRIALS)
    return z(1 - miss_rate) + z(1 - FALSE_MAX)


def d_prime(sigma: float, dropout: float, pad: float, miss: float = 25.0) -> float:
    """The ideal observer's d' for pinch against near miss (module docstring)."""
    pairs = _on_time(GraspParams(sigma=sigma, dropout=dropout, pad=pad, miss=miss))
    energy = sum((g["gap"] - n["gap"]) ** 2 for g, n in pairs)
    return math.sqrt(2 * (1 - dropout) * energy) / sigma


@lru_cache(maxsize=64)
def _on_time(p: GraspParams) -> tuple[tuple[dict[str, float], dict[str, float]], ...]:
    """The pinch's and the near miss's ticks, side by side, up to the last tick an onset is
    still on time."""
    grasp, near = trajectory("grasp", p), trajectory("near_miss", p)
    last = next(i for i, s in enumerate(grasp) if s["hold"] > 0) + round(ON_TIME_S / p.tick_s)
    return tuple(zip(grasp[: last + 1], near, strict=False))


def _at_rest(steps: list[dict[str, float]]) -> list[int]:
    """The ticks the hand holds the cube at rest: within 0.5 mm of where it puts it down,
    up to the last tick it holds it."""
    last = max(i for i, s in enumerate(steps) if s["hold"] > 0)
    end = steps[last]["carry"]
    return [i for i in range(last + 1) if abs(steps[i]["carry"] - end) <= 0.5]


def contact_d_prime(
    sigma: float, dropout: float, pad: float, radii: tuple[float, float], miss: float = 25.0
) -> float:
    """The ideal contact test's d' over fingertip radii ``radii`` (module docstring)."""
    lo, hi = radii
    return d_prime(sigma, dropout, pad, miss - (hi - lo))


def placement_sigma(sigma: float, dropout: float, pad: float = 10.0) -> tuple[int, float]:
    """The ideal placement: the ticks the hand holds the cube at rest (within 0.5 mm of where
    it puts it down) and the error per axis of the mean of their readings."""
    n = len(_at_rest(trajectory("grasp", GraspParams(sigma=sigma, dropout=dropout, pad=pad))))
    return n, sigma / math.sqrt(2 * (1 - dropout) * n)


def placement_over(sigma: float, dropout: float, limit: float = PLACED_MM) -> float:
    """The ideal placement's chance to be more than ``limit`` mm off (per trial)."""
    s = placement_sigma(sigma, dropout)[1]
    return math.exp(-(limit**2) / (2 * s * s))


def ideal_placement(seed: int, p: GraspParams) -> float:
    """The ideal placement's error (mm, on the table) in grasp trial ``seed``: the mean of
    every fresh fingertip reading while the hand holds the cube at rest, each less its known
    offset from the pinch centre, against where the cube is put down."""
    sc = scene("grasp", seed, p)
    rest = _at_rest([t["step"] for t in sc.ticks])
    found = [
        raw - sign * sc.axis * sc.ticks[i]["step"]["gap"]
        for i in rest
        for raw, sign in zip(sc.ticks[i]["raw"], (-1.0, 1.0), strict=True)
        if raw is not None
    ]
    return float(np.linalg.norm(np.mean(found, axis=0)[:2] - sc.ticks[rest[-1]]["centre"][:2]))


def onset_llr(kind: str, seed: int, p: GraspParams) -> float:
    """The ideal onset test's log-likelihood ratio in trial ``kind`` of ``seed``: the fresh
    readings along the pinch axis up to the last on-time tick, pinch against near miss."""
    sc = scene(kind, seed, p)
    out = 0.0
    for t, (g, n) in zip(sc.ticks, _on_time(p), strict=False):
        for raw, sign in zip(t["raw"], (-1.0, 1.0), strict=True):
            if raw is not None:
                gap = sign * float(np.dot(raw - t["centre"], sc.axis))
                out += ((gap - n["gap"]) ** 2 - (gap - g["gap"]) ** 2) / (2 * p.sigma**2)
    return out


_P = GraspParams()
REALIZED = {  # cell: (parameters, seeds), as benchmarks/README.md sets the handler beside them
    "protocol": (_P, range(0, 600)),
    "sigma 10": (replace(_P, sigma=10.0), range(1000, 1200)),
    "sigma 12": (replace(_P, sigma=12.0), range(1000, 1200)),
    "dropout 0.15": (replace(_P, dropout=0.15), range(1000, 1200)),
    "pads 5 mm": (replace(_P, pad=5.0), range(1000, 1200)),
}


def realized(quick: bool) -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    for cell, (p, seeds) in REALIZED.items():
        if quick and cell != "protocol":
            continue
        seeds = seeds[:50] if quick else seeds
        placed = np.array([ideal_placement(s, p) for s in seeds])
        over = [s for s, e in zip(seeds, placed, strict=True) if e > PLACED_MM]
        rows.append(
            {
                "figure": f"{cell} (seeds {seeds[0]}-{seeds[-1]}): ideal placement median / "
                f"max (mm); trials over {PLACED_MM:g} mm",
                "value": f"{np.median(placed):.2f} / {placed.max():.2f}; {len(over)} {over}",
                "unit": "",
                "goal": "",
                "ok": None,
            }
        )
        if cell == "protocol":
            llr = {s: onset_llr("grasp", s, p) for s in seeds}
            worst = sorted(llr, key=llr.__getitem__)[:3]
            miss = max(onset_llr("near_miss", s, p) for s in seeds)
            rows.append(
                {
                    "figure": f"{cell}: ideal onset log-likelihood ratio, the least pinch-like "
                    "grasps; the median grasp; the most pinch-like near miss",
                    "value": ", ".join(f"seed {s}: {llr[s]:.1f}" for s in worst)
                    + f"; {np.median(list(llr.values())):.1f}; {miss:.1f}",
                    "unit": "",
                    "goal": "",
                    "ok": None,
                }
            )
    return rows


def main() -> None:
    ap = bench_args(__doc__)
    ap.add_argument("--realized", action="store_true", help="the ideal on each trial's readings")
    args = ap.parse_args()
    if args.realized:
        report("grasp_bound_realized", realized(args.quick), args.out)
        return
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
    spans = (
        [(12.0, 18.0), (13.5, 16.5)] if args.quick else [(12.0, 18.0), (13.0, 17.0), (13.5, 16.5)]
    )
    for sigma in (6.0, 8.0):
        for lo, hi in spans:
            dp = contact_d_prime(sigma, 0.05, 10.0, (lo, hi))
            rows.append(
                {
                    "figure": f"d' of a contact test for radii {lo:g}-{hi:g} mm: sigma {sigma:g} "
                    "mm, dropout 0.05, pads 10 mm out",
                    "value": round(dp, 2),
                    "unit": "",
                    "goal": f">= {goal:.2f}",
                    "ok": dp >= goal,
                }
            )
    for sigma in (8.0,) if args.quick else (8.0, 10.0, 12.0):
        for dropout in (0.05, 0.15):
            n, s = placement_sigma(sigma, dropout)
            over = placement_over(sigma, dropout)
            some = 1 - (1 - over) ** TRIALS
            rows.append(
                {
                    "figure": f"ideal placement, sigma {sigma:g} mm, dropout {dropout:g} "
                    f"({n} ticks at rest, {s:.2f} mm per axis): P(over {PLACED_MM:g} mm) per "
                    f"trial; P(some trial of {TRIALS})",
                    "value": f"{over:.2g}; {some:.2f}",
                    "unit": "",
                    "goal": f"every trial within {PLACED_MM:g} mm",
                    "ok": some < 0.5,
                }
            )
    report("grasp_bound", rows, args.out)


if __name__ == "__main__":
    main()
