"""Experiment G: grasp detection by fingertip spheres.

Protocol 5.4 of EXPERIMENTS.md. A scripted hand (thumb and index tips, MediaPipe's landmarks 4
and 8) moves around one cube on the table. Its fingertips reach the graph as the hand detector
would put them: noisy (N(0, sigma) per axis), with dropped frames (the last value is kept) and
smoothed by an EMA. The simulation handler turns them into ghost spheres; a pinch gives a
``grasping`` edge and the cube follows the hand without gravity; N ticks without the pinch
release it. The truth is the noise-free script: the cube rests, is carried between the fingers
while they hold it, and rests where it was placed.

Trajectories: ``grasp`` (approach, pinch with the pads ``pad`` mm outside the faces, lift 10 cm,
carry 20 cm, place, open, retract), ``near_miss`` (the pads stop ``miss`` mm from the faces),
``touch_and_go`` (a 0.2 s pinch with no lift).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from agents.experiments.params import KINDS, GraspParams
from dsr import Graph
from dsr.world import load_world, packaged_worlds
from sim.handler import SimulationHandler
from sim.models import load_models

__all__ = ["KINDS", "GraspParams", "Scene", "run_trial", "scene", "summarize", "trajectory"]

HALF = 20.0  # half the cube, mm


def _script(kind: str, p: GraspParams) -> list[tuple[float, float, float, float, float]]:
    """Phases (duration s, gap from centre to each pad mm, lift mm, carry mm, hold flag)."""
    open_gap = HALF + 40.0
    pinch = HALF + (p.miss if kind == "near_miss" else p.pad)
    if kind == "touch_and_go":
        return [
            (1.5, open_gap, 150, 0, 0),
            (0.3, pinch, 0, 0, 0),
            (0.2, pinch, 0, 0, 1),
            (0.3, open_gap, 0, 0, 0),
            (0.8, open_gap, 150, 0, 0),
            (1.0, open_gap, 150, 0, 0),
        ]
    hold = 0.0 if kind == "near_miss" else 1.0
    return [
        (1.5, open_gap, 150, 0, 0),
        (0.3, pinch, 0, 0, 0),
        (1.0, pinch, 100, 0, hold),
        (1.5, pinch, 100, 200, hold),
        (1.0, pinch, 0, 200, hold),
        (0.3, open_gap, 0, 200, 0),
        (0.8, open_gap, 150, 200, 0),
        (1.0, open_gap, 150, 200, 0),
    ]


def trajectory(kind: str, p: GraspParams) -> list[dict[str, float]]:
    """Per tick of trajectory ``kind``: the gap from the cube's centre to each pad, lift, carry
    (mm) and whether the truth holds the cube."""
    out = []
    gap, lift, carry = HALF + 40.0, 150.0, 0.0
    for dur, g1, l1, c1, hold in _script(kind, p):
        n = max(1, round(dur / p.tick_s))
        g0, l0, c0 = gap, lift, carry
        for k in range(1, n + 1):
            f = 0.5 - 0.5 * math.cos(math.pi * k / n)  # smooth speed profile
            out.append(
                {
                    "gap": g0 + (g1 - g0) * f,
                    "lift": l0 + (l1 - l0) * f,
                    "carry": c0 + (c1 - c0) * f,
                    "hold": hold,
                }
            )
        gap, lift, carry = g1, l1, c1
    return out


@dataclass
class GraspTrial:
    kind: str
    seed: int
    truth_onset_s: float | None
    truth_release_s: float | None
    onset_s: float | None
    release_s: float | None
    hold_fraction: float | None
    losses: int
    grasped_ever: bool
    carried_error_median_mm: float | None
    placed_error_mm: float

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class Scene:
    """One trial's scripted hand, as drawn from its seed: the cube's start, the pinch axis,
    and per tick the truth and what the hand detector reports."""

    home: np.ndarray  # the cube's centre at the start (mm)
    yaw: float  # the cube's yaw (rad); the pinch axis is along it
    axis: np.ndarray  # the pinch axis (unit, horizontal)
    ticks: list[dict[str, Any]]  # per tick: "step" (trajectory()), "centre" (the true pinch
    # centre, mm), "tips" (each tip's reported position, EMA-smoothed, mm) and "raw" (each
    # tip's fresh noisy reading, or None for a dropped frame)


def scene(kind: str, seed: int, p: GraspParams | None = None) -> Scene:
    """Trial ``kind`` of ``seed``: the draws :func:`run_trial` makes, in its order."""
    if kind not in KINDS:
        raise ValueError(f"unknown trajectory {kind!r}; kinds: {', '.join(KINDS)}")
    p = p or GraspParams()
    rng = np.random.default_rng([seed, KINDS.index(kind), 7])
    yaw = float(rng.uniform(-math.pi, math.pi))
    axis = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    home = np.array([rng.uniform(-80, 80), rng.uniform(-60, 60), HALF])
    est: list[np.ndarray | None] = [None, None]
    ticks = []
    for step in trajectory(kind, p):
        centre = home + axis * step["carry"] + np.array([0, 0, step["lift"]])
        raw: list[np.ndarray | None] = []
        for i, sign in enumerate((-1.0, 1.0)):
            true_tip = centre + sign * axis * step["gap"]
            prev = est[i]
            if prev is None or rng.random() >= p.dropout:
                obs = true_tip + rng.normal(0, p.sigma, 3)
                prev = obs if prev is None else p.ema * obs + (1 - p.ema) * prev
                est[i] = prev
                raw.append(obs)
            else:  # a dropped frame: the last value is kept
                raw.append(None)
        tips = [t.copy() for t in est if t is not None]
        ticks.append({"step": step, "centre": centre, "tips": tips, "raw": raw})
    return Scene(home, yaw, axis, ticks)


def run_trial(kind: str, seed: int, p: GraspParams | None = None) -> GraspTrial:
    p = p or GraspParams()
    sc = scene(kind, seed, p)
    home, yaw = sc.home, sc.yaw
    g = Graph(1, "grasp")
    load_world(g, packaged_worlds()["kinova_table"])
    cube = g.insert_node("cube", "cube_0")
    g.rt.insert_or_assign("root", cube, home.tolist(), [0.0, 0.0, yaw])
    hand = g.insert_node("hand", "right_hand")
    g.rt.insert_or_assign("root", hand, [0, 0, 0], [0, 0, 0])
    tips = [g.insert_node("fingertip", n) for n in ("thumb_tip", "index_tip")]
    models = load_models()
    models["fingertip"] = replace(models["fingertip"], radius=p.radius / 1000.0)
    h = SimulationHandler(
        g,
        models=models,
        tick_s=p.tick_s,
        release_ticks=p.release_ticks,
        onset_window=p.onset_window,
        fingertip_sigma_mm=p.stated_sigma,
        fingertip_ema=p.ema,
    )
    timeline = [t["step"] for t in sc.ticks]
    holding: list[bool] = []
    truth_pos = home.copy()
    truth_cube: list[np.ndarray] = []
    belief_cube: list[np.ndarray] = []
    try:
        for tick in sc.ticks:
            step, centre = tick["step"], tick["centre"]
            for node, reported in zip(tips, tick["tips"], strict=True):
                g.rt.insert_or_assign(hand, node, reported.tolist(), [0, 0, 0])
            h.tick()
            holding.append(g.find_edge(hand, cube, "grasping") is not None)
            if step["hold"] > 0:  # the real cube is between the real fingers
                truth_pos = centre.copy()
            else:  # it rests where it was last put down
                truth_pos = np.array([truth_pos[0], truth_pos[1], HALF])
            truth_cube.append(truth_pos)
            e = g.find_edge("root", cube, "virtual_RT")
            belief_cube.append(np.asarray(e["rt_translation"], dtype=float) if e else home)
        for _ in range(20):  # let the placed cube settle: 1 s
            h.tick()
        e = g.get_edge("root", cube, "virtual_RT")
        final_belief = np.asarray(e["rt_translation"], dtype=float)
    finally:
        h.close()
    dt = p.tick_s
    hold_ticks = [i for i, s in enumerate(timeline) if s["hold"] > 0]
    truth_onset = hold_ticks[0] * dt if hold_ticks else None
    truth_release = (hold_ticks[-1] + 1) * dt if hold_ticks else None
    onset = next((i * dt for i, v in enumerate(holding) if v), None)
    release = None
    if onset is not None:
        last_on = max(i for i, v in enumerate(holding) if v)
        release = (last_on + 1) * dt
    losses = 0
    if hold_ticks:
        seg = [holding[i] for i in hold_ticks]
        losses = sum(1 for a, b in itertools.pairwise(seg) if a and not b)
    carried = [float(np.linalg.norm(belief_cube[i] - truth_cube[i])) for i in hold_ticks]
    final_truth = truth_cube[-1]
    return GraspTrial(
        kind,
        seed,
        truth_onset,
        truth_release,
        onset,
        release,
        hold_fraction=(float(np.mean([holding[i] for i in hold_ticks])) if hold_ticks else None),
        losses=losses,
        grasped_ever=onset is not None,
        carried_error_median_mm=float(np.median(carried)) if carried else None,
        placed_error_mm=float(np.linalg.norm(final_belief[:2] - final_truth[:2])),
    )


def summarize(trials: list[GraspTrial], p: GraspParams | None = None) -> dict[str, Any]:
    p = p or GraspParams()
    kinds = {t.kind for t in trials}
    s: dict[str, Any] = {"trials": len(trials), "kinds": sorted(kinds)}
    grasps = [t for t in trials if t.kind == "grasp"]
    misses = [t for t in trials if t.kind == "near_miss"]
    touch = [t for t in trials if t.kind == "touch_and_go"]
    release_bound = p.release_ticks * p.tick_s + 0.3
    checks: dict[str, bool] = {}
    if grasps:
        on = [
            t.onset_s - t.truth_onset_s
            for t in grasps
            if t.onset_s is not None and t.truth_onset_s is not None
        ]
        rel = [
            t.release_s - t.truth_release_s
            for t in grasps
            if t.release_s is not None and t.truth_release_s is not None
        ]
        s["onset_within_0.2s"] = sum(abs(x) <= 0.2 for x in on) / len(grasps)
        s["onset_latency_median_s"] = float(np.median(on)) if on else None
        s["release_latency_max_s"] = max(rel) if rel else None
        s["hold_fraction_median"] = float(np.median([t.hold_fraction or 0 for t in grasps]))
        s["losses"] = sum(t.losses for t in grasps)
        carried = [t.carried_error_median_mm for t in grasps if t.carried_error_median_mm]
        s["carried_error_median_mm"] = float(np.median(carried)) if carried else None
        s["placed_error_median_mm"] = float(np.median([t.placed_error_mm for t in grasps]))
        s["placed_error_max_mm"] = max(t.placed_error_mm for t in grasps)
        checks["onset within 0.2 s: 100 %"] = s["onset_within_0.2s"] == 1.0
        checks[f"release <= {release_bound:.2f} s"] = bool(rel) and max(rel) <= release_bound
        checks["0 losses during the hold"] = s["losses"] == 0
        checks["carried error median <= 15 mm"] = (s["carried_error_median_mm"] or 99) <= 15
        s["placed_over_5mm"] = sum(t.placed_error_mm > 5 for t in grasps)
        checks["placed within 5 mm (every trial)"] = s["placed_over_5mm"] == 0
    if misses:
        s["false_grasps"] = sum(t.grasped_ever for t in misses) / len(misses)
        if p.miss >= 25:
            checks["false grasps at a 25 mm near miss <= 2 %"] = s["false_grasps"] <= 0.02
    if touch:
        s["touch_detected"] = sum(t.grasped_ever for t in touch) / len(touch)
        s["touch_placed_error_max_mm"] = max(t.placed_error_mm for t in touch)
    s["pass"] = checks
    return s
