"""Experiment E2: self-calibration of the hand-eye transform against the embedded simulator.

Protocol 5.2 of EXPERIMENTS.md. Cubes are settled at random in a 20 x 14 cm area of the truth
world under the top-view camera. The belief (the graph's simulation handler) holds their settled
poses, perceived earlier through the correct hand-eye transform X. The simulated Kinova Gen3 carries
the wrist camera: each view's tool pose is reached by IK and read back by FK, with the robot's
noise (c). Then X is corrupted (C0: the
repo's corrupted RT; C1: a bump of N(0, 20 mm) and N(0, 0.05 rad); C2: the wide prior, 0.5 rad),
the arm looks at the scene from the top view or from 4 views, and scipy's Powell minimises the
paper's cost over the 6 parameters of X:

    mean over cubes and views of 1000 (1 - <q, q'>^2) + ||t - t'|| (mm)

between the cube poses seen through the candidate X (tool pose * X * observed pose) and the
simulator's. The observations are frozen during the search. Cube poses come from the scene
estimator on rendered frames (``noise="image"``) or from the parametric noise model (b).
Reported: the cost at the start, end and true X; the true error of the recovered X; a held-out
check on new layouts; evaluations and time; the trigger rule (cost > 12 starts a recalibration,
kept only if the cost falls).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from agents.experiments.imaging import RESOLUTIONS, look_at, observe
from dsr import Graph
from dsr.rtmath import Array, euler_from_matrix, invert, make_rt
from dsr.world import load_world, packaged_worlds
from sim.handler import SimulationHandler
from sim.kinova import KinovaGen3
from sim.layouts import HAND_EYE, TOP_TOOL, random_layout, scene_centre
from sim.sensor_noise import D415Noise
from sim.truth import TruthWorld

__all__ = [
    "CalibrationParams",
    "CalibrationTrial",
    "calibration_views",
    "cost",
    "run_trial",
    "summarize",
]

C0 = np.array([22.9, 72.57, -145.05, -0.053, -0.006, 0.0])
X_TRUE = np.array([17.0, 107.0, -150.0, 0.0, 0.0, 0.0])
TRIGGER = 12.0
SURPRISE_MM = 10.0


@dataclass(frozen=True)
class CalibrationParams:
    n_cubes: int = 4
    views: str = "four"  # "top" (the paper's setting) or "four"
    cost: str = "paper"  # "paper" or "translation"
    resolution: str = "640x480"
    maxfev: int = 1000
    corruption: str = "C1"  # C0, C1 or C2; trial 0 is always C0 when c0_first
    c0_first: bool = True
    noise: str = "image"  # "image" (rendered + estimator) or "parametric"
    heldout_layouts: int = 1
    tool_noise: bool = True  # robot noise (c): N(0, 0.5 mm), N(0, 0.05 deg)
    control: str = "none"  # "none", "unsystematic" (one cube moved), "coordinated" (all)
    area: tuple[float, float] = (200.0, 140.0)

    def __post_init__(self) -> None:
        if not 1 <= self.n_cubes <= 8:
            raise ValueError("n_cubes must be 1..8")
        for name, allowed in (
            ("views", ("top", "four")),
            ("cost", ("paper", "translation")),
            ("resolution", tuple(RESOLUTIONS)),
            ("corruption", ("C0", "C1", "C2")),
            ("noise", ("image", "parametric")),
            ("control", ("none", "unsystematic", "coordinated")),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(allowed)}")
        if self.maxfev < 10 or self.heldout_layouts < 0:
            raise ValueError("need maxfev >= 10 and heldout_layouts >= 0")


@dataclass
class CalibrationTrial:
    seed: int
    params: dict[str, Any]
    corruption: list[float]
    observations: int
    cost_start: float
    cost_end: float
    cost_true: float
    recovered: list[float]
    error_mm: float
    error_deg: float
    start_error_mm: float
    start_error_deg: float
    evaluations: int
    seconds: float
    triggered: bool
    accepted: bool
    false_trigger: bool  # the unperturbed cost already exceeds the trigger
    heldout_error_mm: float | None
    surprises: list[str] = field(default_factory=list)
    curve: list[float] = field(default_factory=list)  # best cost after each evaluation

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def calibration_views(which: str) -> list[Array]:
    """Tool poses (mm, from the arm base) of the top view or the 4 hard-coded views."""
    if which == "top":
        return [TOP_TOOL]
    target = scene_centre() + [0.0, 0.0, 20.0]
    views = [TOP_TOOL]
    for az in (math.pi / 2, math.pi, 3 * math.pi / 2):  # (none reaching over the scene)
        tilt, r = math.radians(28.0), 620.0
        eye = target + r * np.array(
            [math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt)]
        )
        views.append(look_at(eye, target) @ invert(HAND_EYE))
    return views


def _x_matrix(x: Array) -> Array:
    return make_rt(x[:3], x[3:])


def cost(x: Array, tools: Array, obs: Array, belief: Array, translation_only: bool) -> float:
    """The paper's cost of hand-eye parameters ``x`` (mm, rad: euler xyz) over the pairs
    ``tools[i] * X * obs[i]`` vs ``belief[i]`` (arrays of 4x4 matrices)."""
    est = tools @ _x_matrix(x) @ obs
    dt = np.linalg.norm(est[:, :3, 3] - belief[:, :3, 3], axis=1)
    if translation_only:
        return float(dt.mean())
    tr = np.einsum("nij,nij->n", est[:, :3, :3], belief[:, :3, :3])
    dot2 = np.clip((tr + 1.0) / 4.0, 0.0, 1.0)  # <q, q'>^2 from the relative rotation's trace
    return float((1000.0 * (1.0 - dot2) + dt).mean())


def _error(x: Array) -> tuple[float, float]:
    m, t = _x_matrix(x), _x_matrix(X_TRUE)
    ang = np.linalg.norm(Rotation.from_matrix(m[:3, :3].T @ t[:3, :3]).as_rotvec())
    return float(np.linalg.norm(m[:3, 3] - t[:3, 3])), math.degrees(float(ang))


class _Scene:
    """One trial's truth world and the means to look at it."""

    def __init__(self, p: CalibrationParams, rng: np.random.Generator) -> None:
        self.p = p
        self.rng = rng
        self.intr = RESOLUTIONS[p.resolution]
        self.truth = TruthWorld(friction=float(rng.uniform(0.45, 0.65)))
        self.noise = D415Noise().trial(rng)
        self.estimator: Any = None
        if p.noise == "image":
            from agents.perception.tags import CubeTagEstimator

            self.estimator = CubeTagEstimator(self.intr)
        self.bodies: list[int] = []
        self.arm = KinovaGen3()

    def place(self, poses: list[Array]) -> None:
        for b in self.bodies:
            self.truth.world.remove(b)
        self.bodies = [self.truth.add_cube(i, m) for i, m in enumerate(poses)]
        self.truth.settle(1.0)

    def truth_poses(self) -> dict[int, Array]:
        return {i: self.truth.pose(b) for i, b in enumerate(self.bodies)}

    def look(self, world_cam: Array) -> dict[int, Array]:
        """Cube poses in the camera frame, from the image pipeline or parametric noise (b)."""
        if self.estimator is not None:
            return observe(self.truth, world_cam, self.intr, self.estimator, self.noise, self.rng)
        out = {}
        inv = invert(world_cam)
        for i, t in self.truth_poses().items():
            m = t.copy()
            m[:3, 3] += self.rng.normal(0, 1.5, 3)
            rot = Rotation.from_euler(
                "xyz",
                [self.rng.normal(0, 0.5), self.rng.normal(0, 0.5), self.rng.normal(0, 1.0)],
                degrees=True,
            )
            m[:3, :3] = rot.as_matrix() @ m[:3, :3]
            out[i] = inv @ m
        return out

    def close(self) -> None:
        self.truth.close()
        self.arm.close()


def _tool_reading(tool: Array, rng: np.random.Generator, noisy: bool) -> Array:
    if not noisy:
        return tool
    m = tool.copy()
    m[:3, 3] += rng.normal(0, 0.5, 3)
    m[:3, :3] = Rotation.from_rotvec(np.radians(rng.normal(0, 0.05, 3))).as_matrix() @ m[:3, :3]
    return m


def _belief(observed_top: dict[int, Array]) -> dict[int, Array]:
    """The simulator's settled cube poses, from a top-view perception at the true X."""
    g = Graph(1, "e2")
    load_world(g, packaged_worlds()["kinova_table"])
    cam = g.id_of("camera")
    if cam is None:
        raise RuntimeError("the packaged world has no camera node")
    names = {}
    for tag, m in observed_top.items():
        names[tag] = f"cube_{tag}"
        g.insert_node("cube", names[tag])
        g.rt.insert_or_assign(cam, names[tag], m[:3, 3], euler_from_matrix(m[:3, :3]))
    h = SimulationHandler(g, tick_s=0.05)
    try:
        calm = 0
        for _ in range(60):
            h.tick()
            calm = calm + 1 if h.calm() else 0
            if calm >= 5:
                break
        out = {}
        for tag, name in names.items():
            e = g.get_edge("root", name, "virtual_RT")
            out[tag] = make_rt(e["rt_translation"], e["rt_rotation_euler_xyz"])
        return out
    finally:
        h.close()


def _corruption(p: CalibrationParams, seed: int, rng: np.random.Generator) -> Array:
    if p.corruption == "C0" or (p.c0_first and seed == 0):
        return C0.copy()
    rot_sigma = 0.05 if p.corruption == "C1" else 0.5
    bump = np.concatenate([rng.normal(0, 20.0, 3), rng.normal(0, rot_sigma, 3)])
    return np.asarray(X_TRUE + bump, dtype=float)


def run_trial(seed: int, p: CalibrationParams | None = None) -> CalibrationTrial:
    p = p or CalibrationParams()
    rng = np.random.default_rng([seed, 2])
    scene = _Scene(p, rng)
    try:
        scene.place(random_layout(rng, p.n_cubes, p.area))
        x_mat = _x_matrix(X_TRUE)
        belief = _belief(scene.look(TOP_TOOL @ x_mat))
        if p.control != "none":  # the world changes behind the belief's back
            moved = scene.truth_poses()
            shift = np.array([30.0, 0.0, 0.0])
            for i in [0] if p.control == "unsystematic" else list(moved):
                moved[i][:3, 3] += shift
            scene.place(list(moved.values()))
        tools, obs, bel, tags = [], [], [], []
        for view in calibration_views(p.views):
            tool = scene.arm.tool_pose(scene.arm.ik(view))  # the arm carries the camera there
            seen = scene.look(tool @ x_mat)  # and the camera really sits at the true X
            reading = _tool_reading(tool, rng, p.tool_noise)
            for tag, m in seen.items():
                if tag in belief:
                    tools.append(reading)
                    obs.append(m)
                    bel.append(belief[tag])
                    tags.append(tag)
        if not obs:
            raise RuntimeError("no cube was seen: nothing to calibrate against")
        t_arr, o_arr, b_arr = np.array(tools), np.array(obs), np.array(bel)
        x0 = X_TRUE.copy() if p.control != "none" else _corruption(p, seed, rng)
        trans = p.cost == "translation"
        curve: list[float] = []

        def f(x: Array) -> float:
            c = cost(x, t_arr, o_arr, b_arr, trans)
            curve.append(min(c, curve[-1]) if curve else c)
            return c

        start = f(x0)
        c_true = cost(X_TRUE, t_arr, o_arr, b_arr, trans)
        triggered = start > TRIGGER
        t0 = time.perf_counter()
        res = minimize(f, x0, method="Powell", tol=1e-5, options={"maxfev": p.maxfev})
        seconds = time.perf_counter() - t0
        x_end = np.asarray(res.x, float)
        end = float(res.fun)
        accepted = triggered and end < start
        # surprises: cubes more than 10 mm from the belief through the X in use
        x_use = x_end if accepted else x0
        use = _x_matrix(x_use)
        surprises = [
            f"cube_{tag}"
            for tag, tool, m, b in zip(tags, t_arr, o_arr, b_arr, strict=True)
            if np.linalg.norm((tool @ use @ m)[:3, 3] - b[:3, 3]) > SURPRISE_MM
        ]
        heldout = _heldout(scene, rng, p, x_end) if p.heldout_layouts else None
    finally:
        scene.close()
    e_mm, e_deg = _error(x_end)
    s_mm, s_deg = _error(x0)
    return CalibrationTrial(
        seed,
        asdict(p),
        x0.round(4).tolist(),
        len(obs),
        round(start, 4),
        round(end, 4),
        round(c_true, 4),
        x_end.round(4).tolist(),
        round(e_mm, 3),
        round(e_deg, 4),
        round(s_mm, 3),
        round(s_deg, 4),
        int(res.nfev),
        round(seconds, 3),
        triggered,
        accepted,
        c_true > TRIGGER,
        heldout,
        sorted(set(surprises)),
        [round(c, 4) for c in curve],
    )


def _heldout(
    scene: _Scene, rng: np.random.Generator, p: CalibrationParams, x: Array
) -> float | None:
    """Mean world-position error of new layouts seen from the 4 views through ``x``."""
    errs = []
    x_true, x_rec = _x_matrix(X_TRUE), _x_matrix(x)
    for _ in range(p.heldout_layouts):
        scene.place(random_layout(rng, p.n_cubes, p.area))
        truth = scene.truth_poses()
        for view in calibration_views("four"):
            tool = scene.arm.tool_pose(scene.arm.ik(view))
            for tag, m in scene.look(tool @ x_true).items():
                est = _tool_reading(tool, rng, p.tool_noise) @ x_rec @ m
                errs.append(float(np.linalg.norm(est[:3, 3] - truth[tag][:3, 3])))
    return round(float(np.mean(errs)), 3) if errs else None


def summarize(trials: list[CalibrationTrial]) -> dict[str, Any]:
    mm = np.array([t.error_mm for t in trials])
    deg = np.array([t.error_deg for t in trials])
    held = [t.heldout_error_mm for t in trials if t.heldout_error_mm is not None]
    p = trials[0].params
    s: dict[str, Any] = {
        "trials": len(trials),
        "cost_start_median": float(np.median([t.cost_start for t in trials])),
        "cost_end_median": float(np.median([t.cost_end for t in trials])),
        "cost_true_median": float(np.median([t.cost_true for t in trials])),
        "error_median_mm": float(np.median(mm)),
        "error_median_deg": float(np.median(deg)),
        "under_10mm_1deg": int(np.sum((mm < 10) & (deg < 1))),
        "heldout_median_mm": float(np.median(held)) if held else None,
        "evaluations_median": float(np.median([t.evaluations for t in trials])),
        "seconds_max": max(t.seconds for t in trials),
        "triggered": sum(t.triggered for t in trials),
        "false_triggers": sum(t.false_trigger for t in trials),
    }
    checks: dict[str, bool] = {"optimisation <= 10 s": s["seconds_max"] <= 10.0}
    if p["control"] == "none" and p["views"] == "four":
        checks["median <= 5 mm and 0.5 deg"] = (
            s["error_median_mm"] <= 5.0 and s["error_median_deg"] <= 0.5
        )
        checks[">= 90 % under 10 mm and 1 deg"] = s["under_10mm_1deg"] >= 0.9 * len(trials)
        if held:
            checks["held-out <= 5 mm median"] = s["heldout_median_mm"] <= 5.0
    if p["control"] == "none":
        checks["no false triggers"] = s["false_triggers"] == 0
    if p["control"] == "unsystematic":
        checks["moved cube flagged, no accepted recalibration"] = all(
            "cube_0" in t.surprises and not t.accepted for t in trials
        )
    s["pass"] = checks
    return s
