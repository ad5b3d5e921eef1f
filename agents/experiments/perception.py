"""Experiment E1: model-based perception - perceived cubes settled into a feasible scene.

Protocol 5.1 of EXPERIMENTS.md. A ground-truth PyBullet world (friction drawn from U(0.45,
0.65): a model mismatch) settles 4 cubes (``n_cubes``, 1-6) into one of three scene types:
``spread``, ``touching`` (two cubes face to face, the others apart) and ``tower`` (two stacked,
the others apart), under the top-view camera (``camera_height`` above the table). Perception
sees them with the parametric pose noise (b) plus the paper's systematic failures: a hover of
U(5, 30) mm, a 5-15 mm lateral interpenetration of the touching pair, the tower's upper cube
-10..+20 mm off its rest height. The perceived cubes go into the graph under the camera, as the
scene estimator puts them; the simulation handler (the belief, which never reads the truth)
settles them, and its virtual_RT edges are scored against the truth.

Perception is the image pipeline by default (``noise="image"``): the truth world renders the
top-view RGB-D frame with the D415-like noise and the scene estimator's AprilTag detector gives
the cube poses; ``noise="parametric"`` draws them from noise model (b) instead, for sweeps. In a
tower the lower cube's tag is covered: it is seen in a frame taken before the upper cube is
put on it (and kept, as the estimator's hysteresis keeps an unseen cube).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from agents.experiments.imaging import RESOLUTIONS, mount, observe
from agents.experiments.params import SCENES, PerceptionParams
from dsr import Graph
from dsr.rtmath import Array, euler_from_matrix, invert, make_rt
from dsr.world import load_world, packaged_worlds
from sim.handler import SimulationHandler
from sim.layouts import HAND_EYE, scene_centre, top_tool
from sim.sensor_noise import D415Noise
from sim.truth import TruthWorld

__all__ = ["SCENES", "PerceptionParams", "run_trial", "summarize"]

CUBE = 40.0  # mm


@dataclass
class CubeResult:
    name: str
    before: dict[str, float]
    after: dict[str, float]


@dataclass
class TrialResult:
    scene: str
    seed: int
    settle_s: float
    calm: bool
    exploded: bool
    tower_collapsed: bool
    max_penetration_mm: float
    missed: int = 0  # cubes the estimator did not see (image pipeline)
    cubes: list[CubeResult] = field(default_factory=list)
    poses: dict[str, list[list[list[float]]]] = field(default_factory=dict)  # 4x4 mm, per cube

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def _pose(x: float, y: float, z: float, yaw: float) -> Array:
    return make_rt([x, y, z], [0.0, 0.0, yaw])


def _layout(scene: str, rng: np.random.Generator, p: PerceptionParams) -> list[Array]:
    """Resting poses (mm) of the scene's cubes under the top-view camera, before the truth
    world settles them."""
    centre = scene_centre()
    out = _layout_at_origin(scene, rng, p)
    for m in out:
        m[:2, 3] += centre[:2]
    return out


def _layout_at_origin(scene: str, rng: np.random.Generator, p: PerceptionParams) -> list[Array]:
    z = CUBE / 2
    if scene == "spread":
        return [
            _pose(x, y, z, rng.uniform(-math.pi, math.pi)) for x, y in _apart(rng, p, [], p.n_cubes)
        ]
    if scene not in ("touching", "tower"):
        raise ValueError(f"unknown scene {scene!r}; scenes: {', '.join(SCENES)}")
    if p.n_cubes < 2:
        raise ValueError(f"the {scene} scene needs n_cubes >= 2 (its pair)")
    x, y, yaw = rng.uniform(-40, 40), rng.uniform(-30, 30), rng.uniform(-math.pi, math.pi)
    if scene == "touching":
        d = np.array([math.cos(yaw), math.sin(yaw)]) * (CUBE / 2 + 0.05)
        pair = [_pose(x + d[0], y + d[1], z, yaw), _pose(x - d[0], y - d[1], z, yaw)]
        taken = [(x + d[0], y + d[1]), (x - d[0], y - d[1])]
    else:
        pair = [_pose(x, y, z, yaw), _pose(x, y, 3 * z + 0.05, yaw)]
        taken = [(x, y)]
    # the cubes apart: the first two where they always were, the rest anywhere free
    fixed = [(-80.0, 50.0), (80.0, -50.0)][: p.n_cubes - 2]
    others = [_pose(ox, oy, z, rng.uniform(-1, 1)) for ox, oy in fixed]
    more = _apart(rng, p, taken + fixed, p.n_cubes - 2 - len(fixed))
    return pair + others + [_pose(ox, oy, z, rng.uniform(-1, 1)) for ox, oy in more]


def _apart(
    rng: np.random.Generator, p: PerceptionParams, taken: list[tuple[float, float]], n: int
) -> list[tuple[float, float]]:
    """``n`` points in the area at least 60 mm from each other and from ``taken``."""
    ax, ay = p.area
    pts: list[tuple[float, float]] = []
    for _ in range(100_000):
        if len(pts) == n:
            return pts
        c = (float(rng.uniform(-ax / 2, ax / 2)), float(rng.uniform(-ay / 2, ay / 2)))
        if all(math.dist(c, q) >= 60 for q in taken + pts):
            pts.append(c)
    if len(pts) == n:
        return pts
    raise ValueError(f"no room for {n + len(taken)} cubes 60 mm apart in {ax:g} x {ay:g} mm")


def _truth_and_seen(
    poses: list[Array], scene: str, friction: float, rng: np.random.Generator, p: PerceptionParams
) -> tuple[list[Array], list[Array | None]]:
    """Settle the layout in a ground-truth world of its own; with the image pipeline, also
    look at it (cube poses in the world, through the true camera; None: not seen)."""
    truth = TruthWorld(friction=friction)
    try:
        later = {1} if scene == "tower" else set()  # the upper cube goes on afterwards
        bodies: dict[int, int] = {}
        for i, pose in enumerate(poses):
            if i not in later:
                bodies[i] = truth.add_cube(i, pose)
        truth.settle(1.0)
        seen: dict[int, Array] = {}
        cam = top_tool(p.camera_height) @ HAND_EYE
        est = None
        if p.noise == "image":
            from agents.perception.tags import CubeTagEstimator

            est = CubeTagEstimator(RESOLUTIONS["640x480"])
            noise = D415Noise().trial(rng)
            seen = observe(truth, cam, RESOLUTIONS["640x480"], est, noise, rng)
        for i in later:
            bodies[i] = truth.add_cube(i, poses[i])
        if later:
            truth.settle(1.0)
            if est is not None:
                seen.update(observe(truth, cam, RESOLUTIONS["640x480"], est, noise, rng))
        truth_poses = [truth.pose(bodies[i]) for i in range(len(poses))]
    finally:
        truth.close()
    if p.noise == "parametric":
        return truth_poses, [_pose_noise(t, rng, p) for t in truth_poses]
    return truth_poses, [cam @ seen[i] if i in seen else None for i in range(len(poses))]


def _pose_noise(t: Array, rng: np.random.Generator, p: PerceptionParams) -> Array:
    """Noise model (b), at the pose level."""
    m = t.copy()
    m[:3, 3] += rng.normal(0, p.b("pos_sigma"), 3)
    tilt_deg = (
        rng.uniform(*p.outlier_tilt_deg)
        if rng.random() < p.b("outlier_rate")
        else abs(rng.normal(0, p.b("tilt_sigma_deg")))
    )
    axis_angle = rng.uniform(0, 2 * math.pi)
    tilt = Rotation.from_rotvec(
        np.radians(tilt_deg) * np.array([math.cos(axis_angle), math.sin(axis_angle), 0.0])
    )
    yaw = Rotation.from_euler("z", rng.normal(0, p.b("yaw_sigma_deg")), degrees=True)
    m[:3, :3] = (tilt * yaw).as_matrix() @ m[:3, :3]
    return m


def _systematic(
    seen: list[Array], truth: list[Array], scene: str, rng: np.random.Generator, p: PerceptionParams
) -> list[Array]:
    """The paper's systematic failures on top of the perception noise."""
    out = []
    for i, m in enumerate(seen):
        m = m.copy()
        m[2, 3] += rng.uniform(p.hover_min, p.hover_max)
        if scene == "tower" and i == 1:
            m[2, 3] = truth[1][2, 3] + rng.uniform(*p.tower_offset)
        out.append(m)
    if scene == "touching":  # push the pair into each other along the line between them
        d = truth[0][:3, 3] - truth[1][:3, 3]
        d[2] = 0
        d /= max(np.linalg.norm(d), 1e-9)
        pen = rng.uniform(*p.penetration) / 2
        out[0][:3, 3] -= d * pen
        out[1][:3, 3] += d * pen
    return out


def _errors(est: Array, truth: Array) -> dict[str, float]:
    d = est[:3, 3] - truth[:3, 3]
    tilt = math.degrees(math.acos(min(1.0, float(np.max(np.abs(est[2, :3]))))))
    return {
        "dz_mm": abs(float(d[2])),
        "tilt_deg": tilt,
        "lateral_mm": float(np.linalg.norm(d[:2])),
        "err3d_mm": float(np.linalg.norm(d)),
    }


def run_trial(scene: str, seed: int, p: PerceptionParams | None = None) -> TrialResult:
    """One scene: truth, perception, belief settling in the graph's simulator, metrics."""
    p = p or PerceptionParams()
    rng = np.random.default_rng([seed, SCENES.index(scene) if scene in SCENES else 99])
    layout = _layout(scene, rng, p)
    truth_all, seen_all = _truth_and_seen(layout, scene, float(rng.uniform(*p.friction)), rng, p)
    kept = [i for i, s in enumerate(seen_all) if s is not None]
    missed = len(layout) - len(kept)
    if not kept:
        raise RuntimeError(f"{scene} seed {seed}: the estimator saw no cube")
    if scene in ("touching", "tower") and not {0, 1} <= set(kept):  # (so they stay 0 and 1)
        raise RuntimeError(f"{scene} seed {seed}: the estimator missed a cube of the pair")
    truth = [truth_all[i] for i in kept]
    seen = [seen_all[i] for i in kept]
    perceived = _systematic([m for m in seen if m is not None], truth, scene, rng, p)
    g = Graph(1, "e1")
    load_world(g, packaged_worlds()["kinova_table"])
    cam = g.id_of("camera")
    assert cam is not None  # the packaged world has one
    root_cam = mount(g, top_tool(p.camera_height))  # the arm where it looked from
    names = [f"cube_{i}" for i in range(len(perceived))]
    for name, m in zip(names, perceived, strict=True):
        local = invert(root_cam) @ m  # the scene estimator hangs cubes from the camera
        g.insert_node("cube", name)
        g.rt.insert_or_assign(cam, name, local[:3, 3], euler_from_matrix(local[:3, :3]))
    h = SimulationHandler(g, tick_s=p.tick_s)
    try:
        calm_ticks = needed = max(1, round(p.calm_s / p.tick_s))
        settle = p.max_s
        calm = False
        for _ in range(round(p.max_s / p.tick_s)):
            h.tick()
            calm_ticks = calm_ticks - 1 if h.calm() else needed
            if calm_ticks == 0:
                settle = h.time - p.calm_s
                calm = True
                break
        after = []
        for name in names:
            e = g.get_edge("root", name, "virtual_RT")
            after.append(make_rt(e["rt_translation"], e["rt_rotation_euler_xyz"]))
        bodies = [h.bodies[g.id_of(n) or -1].body for n in names]
        table = next(b.body for b in h.bodies.values() if b.model.name == "table")
        pen = 0.0
        for i, body_a in enumerate(bodies):
            for body_b in [*bodies[i + 1 :], table]:
                d = h.world.min_distance_mm(body_a, body_b)
                if d is not None:
                    pen = max(pen, -d)
    finally:
        h.close()
    res = TrialResult(
        scene,
        seed,
        round(settle, 4),
        calm,
        missed=missed,
        # (against the truth: a cube perceived hovering falls onto the table, not away)
        exploded=any(
            float(np.linalg.norm(a[:3, 3] - t[:3, 3])) > 40
            for a, t in zip(after, truth, strict=True)
        ),
        tower_collapsed=scene == "tower" and float(after[1][2, 3]) < 50.0,
        max_penetration_mm=round(pen, 4),
    )
    for name, t, q, a in zip(names, truth, perceived, after, strict=True):
        res.cubes.append(CubeResult(name, _errors(q, t), _errors(a, t)))
    res.poses = {
        "truth": [m.round(3).tolist() for m in truth],
        "perceived": [m.round(3).tolist() for m in perceived],
        "settled": [m.round(3).tolist() for m in after],
    }
    return res


def summarize(trials: list[TrialResult]) -> dict[str, Any]:
    """The pass/fail figures of protocol 5.1 over a set of trials."""
    cubes = [c for t in trials for c in t.cubes]
    ok = [c.after["dz_mm"] <= 1.0 and c.after["tilt_deg"] <= 1.0 for c in cubes]
    lat_b = np.array([c.before["lateral_mm"] for c in cubes])
    lat_a = np.array([c.after["lateral_mm"] for c in cubes])
    s: dict[str, Any] = {
        "trials": len(trials),
        "cubes": len(cubes),
        "missed": sum(t.missed for t in trials),
        "settled_fraction": float(np.mean(ok)) if ok else 0.0,
        "dz_before_median_mm": float(np.median([c.before["dz_mm"] for c in cubes])),
        "dz_after_median_mm": float(np.median([c.after["dz_mm"] for c in cubes])),
        "tilt_before_median_deg": float(np.median([c.before["tilt_deg"] for c in cubes])),
        "tilt_after_median_deg": float(np.median([c.after["tilt_deg"] for c in cubes])),
        "lateral_before_median_mm": float(np.median(lat_b)),
        "lateral_after_median_mm": float(np.median(lat_a)),
        "lateral_after_p95_mm": float(np.percentile(lat_a, 95)),
        "max_penetration_mm": max(t.max_penetration_mm for t in trials),
        "settle_max_s": max(t.settle_s for t in trials),
        "explosions": sum(t.exploded for t in trials),
        "towers_collapsed": sum(t.tower_collapsed for t in trials),
    }
    s["pass"] = {
        "settled >= 99 %": s["settled_fraction"] >= 0.99,
        "penetration <= 1 mm": s["max_penetration_mm"] <= 1.0,
        "lateral median after <= before + 3 mm": s["lateral_after_median_mm"]
        <= s["lateral_before_median_mm"] + 3.0,
        "lateral p95 after <= 12 mm": s["lateral_after_p95_mm"] <= 12.0,
        "settle <= 1 s": s["settle_max_s"] <= 1.0,
        "0 explosions": s["explosions"] == 0,
        "0 collapsed towers": s["towers_collapsed"] == 0,
    }
    return s
