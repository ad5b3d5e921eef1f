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

What is written to the graph is checked first. Powell's answer is the best point it evaluated
(scipy returns its last one when it stops at ``maxfev``). A recalibration replaces the graph's
hand-eye edge (gripper -> camera) only if, besides lowering the cost, it passes a
leave-one-out cross-check (:func:`cross_check`): fitted without one cube (or, with a single
cube, one view) at a time, the transform must place the cube it did not see closer to the
belief than the transform in use does. A camera that really moved passes it; one cube moved
behind the belief's back does not (fitting it drags the others off), so the edge stays and the
cube is a surprise. The search runs by default in coordinates centred on the cubes (a
rotation vector about their centroid in the camera frame, then a translation), in which the
cost's rotation and translation barely couple; ``search="euler"`` runs it over X's own six
parameters, as the reference does.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from agents.experiments.imaging import RESOLUTIONS, hand_eye, look_at, mount, observe
from dsr import Graph
from dsr.rtmath import Array, euler_from_matrix, invert, make_rt
from dsr.world import load_world, packaged_worlds
from sim.handler import SimulationHandler
from sim.kinova import KinovaGen3
from sim.layouts import CAMERA_HEIGHT, HAND_EYE, random_layout, scene_centre, top_tool
from sim.sensor_noise import D415Noise
from sim.truth import TruthWorld

__all__ = [
    "SEARCHES",
    "CalibrationParams",
    "CalibrationTrial",
    "CrossCheck",
    "Fit",
    "calibration_views",
    "cost",
    "cross_check",
    "fit",
    "run_trial",
    "summarize",
]

C0 = np.array([22.9, 72.57, -145.05, -0.053, -0.006, 0.0])
X_TRUE = np.array([17.0, 107.0, -150.0, 0.0, 0.0, 0.0])
TRIGGER = 12.0
SURPRISE_MM = 10.0
SEARCHES = ("pivot", "euler")
"""The coordinates Powell searches in: about the cubes' centroid, or X's own parameters."""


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
    search: str = "pivot"  # see SEARCHES
    camera_height: float = CAMERA_HEIGHT  # the top view's, mm above the table

    def __post_init__(self) -> None:
        top_tool(self.camera_height)  # (its range is checked there)
        if not 1 <= self.n_cubes <= 8:
            raise ValueError("n_cubes must be 1..8")
        for name, allowed in (
            ("views", ("top", "four")),
            ("cost", ("paper", "translation")),
            ("resolution", tuple(RESOLUTIONS)),
            ("corruption", ("C0", "C1", "C2")),
            ("noise", ("image", "parametric")),
            ("control", ("none", "unsystematic", "coordinated")),
            ("search", SEARCHES),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(allowed)}")
        if self.maxfev < 10 or self.heldout_layouts < 0:
            raise ValueError("need maxfev >= 10 and heldout_layouts >= 0")
        if self.noise == "parametric" and self.resolution != "640x480":
            raise ValueError(
                "resolution is the image pipeline's; noise model (b) renders nothing (use "
                "noise 'image')"
            )
        if self.control == "unsystematic" and self.n_cubes < 2:
            raise ValueError(
                "control 'unsystematic' moves one cube of several: with n_cubes 1 it is "
                "the 'coordinated' control"
            )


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
    check: dict[str, Any] | None  # the cross-check of a recalibration (None: not tried)
    graph_x: list[float]  # the hand-eye edge the graph holds at the end
    surprises: list[str] = field(default_factory=list)
    curve: list[float] = field(default_factory=list)  # best cost after each evaluation

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def calibration_views(which: str, camera_height: float = CAMERA_HEIGHT) -> list[Array]:
    """Tool poses (mm, from the arm base) of the top view (its camera ``camera_height`` mm
    above the table) or the 4 hard-coded views (the top view and three oblique ones)."""
    top = top_tool(camera_height)
    if which == "top":
        return [top]
    target = scene_centre() + [0.0, 0.0, 20.0]
    views = [top]
    for az in (math.pi / 2, math.pi, 3 * math.pi / 2):  # (none reaching over the scene)
        tilt, r = math.radians(28.0), 620.0
        eye = target + r * np.array(
            [math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt)]
        )
        views.append(look_at(eye, target) @ invert(HAND_EYE))
    return views


def _x_matrix(x: Array) -> Array:
    return make_rt(x[:3], x[3:])


def _x_params(m: Array) -> Array:
    return np.concatenate([m[:3, 3], euler_from_matrix(m[:3, :3])])


def _cost_of(m: Array, tools: Array, obs: Array, belief: Array, translation_only: bool) -> float:
    est = tools @ m @ obs
    dt = np.linalg.norm(est[:, :3, 3] - belief[:, :3, 3], axis=1)
    if translation_only:
        return float(dt.mean())
    tr = np.einsum("nij,nij->n", est[:, :3, :3], belief[:, :3, :3])
    dot2 = np.clip((tr + 1.0) / 4.0, 0.0, 1.0)  # <q, q'>^2 from the relative rotation's trace
    return float((1000.0 * (1.0 - dot2) + dt).mean())


def cost(x: Array, tools: Array, obs: Array, belief: Array, translation_only: bool) -> float:
    """The paper's cost of hand-eye parameters ``x`` (mm, rad: euler xyz) over the pairs
    ``tools[i] * X * obs[i]`` vs ``belief[i]`` (arrays of 4x4 matrices)."""
    return _cost_of(_x_matrix(x), tools, obs, belief, translation_only)


def _position_error(x: Array, tools: Array, obs: Array, belief: Array) -> float:
    """Mean distance (mm) between the cubes seen through ``x`` and the belief's."""
    est = tools @ _x_matrix(x) @ obs
    return float(np.linalg.norm(est[:, :3, 3] - belief[:, :3, 3], axis=1).mean())


@dataclass
class Fit:
    """What Powell found: the best point it evaluated (``x``: mm, rad), its cost, the
    evaluations, and the best cost after each evaluation."""

    x: Array
    cost: float
    evaluations: int
    curve: list[float]


def fit(
    x0: Array,
    tools: Array,
    obs: Array,
    belief: Array,
    translation_only: bool,
    maxfev: int,
    search: str = "pivot",
) -> Fit:
    """Minimise the cost from ``x0`` with scipy's Powell (tol 1e-5, at most ``maxfev``
    evaluations) in the coordinates ``search`` names (:data:`SEARCHES`)."""
    if search not in SEARCHES:
        raise ValueError(f"search must be one of {', '.join(SEARCHES)}")
    start = _x_matrix(x0)
    pivot = obs[:, :3, 3].mean(axis=0)  # the cubes' centroid, in the camera frame

    def matrix(u: Array) -> Array:
        if search == "euler":
            return _x_matrix(u)
        r = Rotation.from_rotvec(u[3:]).as_matrix()
        step = np.eye(4)
        step[:3, :3] = r
        step[:3, 3] = pivot - r @ pivot + u[:3]
        return start @ step

    best: list[Any] = [math.inf, None]
    curve: list[float] = []

    def f(u: Array) -> float:
        c = _cost_of(matrix(u), tools, obs, belief, translation_only)
        if c < best[0]:
            best[0], best[1] = c, np.array(u, float)
        curve.append(best[0])
        return c

    u0 = np.array(x0, float) if search == "euler" else np.zeros(6)
    res = minimize(f, u0, method="Powell", tol=1e-5, options={"maxfev": maxfev})
    return Fit(_x_params(matrix(best[1])), float(best[0]), int(res.nfev), curve)


@dataclass
class CrossCheck:
    """The leave-one-out check of a recalibration: the observations split by cube (or, with
    one cube, by view); each group in turn is left out of the fit, and the fitted transform's
    mean error on it is compared with the transform in use's. Passed: the left-out groups
    are placed closer than before. Nothing to leave out (one cube from one view): failed."""

    by: str  # "cube", "view" or "none"
    folds: int
    before_mm: float | None
    after_mm: float | None
    passed: bool
    seconds: float = 0.0


def cross_check(
    x_in_use: Array,
    tools: Array,
    obs: Array,
    belief: Array,
    groups: tuple[list[int], list[int]],
    translation_only: bool,
    maxfev: int,
    search: str = "pivot",
) -> CrossCheck:
    """Check a recalibration from ``x_in_use`` (:class:`CrossCheck`); ``groups``: each
    observation's cube and view."""
    t0 = time.perf_counter()
    cubes, views = (np.array(g) for g in groups)
    by, ids = ("cube", cubes) if len(set(cubes)) >= 2 else ("view", views)
    if len(set(ids)) < 2:
        return CrossCheck("none", 0, None, None, False)
    before, after = [], []
    for k in sorted(set(ids.tolist())):
        out = ids == k
        fold = fit(x_in_use, tools[~out], obs[~out], belief[~out], translation_only, maxfev, search)
        before.append(_position_error(x_in_use, tools[out], obs[out], belief[out]))
        after.append(_position_error(fold.x, tools[out], obs[out], belief[out]))
    b, a = float(np.mean(before)), float(np.mean(after))
    seconds = round(time.perf_counter() - t0, 3)
    return CrossCheck(by, len(before), round(b, 3), round(a, 3), a < b, seconds)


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


def _belief_graph(tool: Array, x: Array) -> Graph:
    """The belief's graph: the packaged world, the arm at ``tool`` and its camera at ``x``."""
    g = Graph(1, "e2")
    load_world(g, packaged_worlds()["kinova_table"])
    if g.id_of("camera") is None:
        raise RuntimeError("the packaged world has no camera node")
    mount(g, tool, x)
    return g


def _belief(g: Graph, observed: dict[int, Array]) -> dict[int, Array]:
    """The simulator's settled cube poses, from cube poses perceived in the frame of the
    graph's camera (hung from it as the scene estimator does, so where the graph has the
    camera is where they are)."""
    names = {}
    for tag, m in observed.items():
        names[tag] = f"cube_{tag}"
        g.insert_node("cube", names[tag])
        g.rt.insert_or_assign("camera", names[tag], m[:3, 3], euler_from_matrix(m[:3, :3]))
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
    top = top_tool(p.camera_height)
    try:
        scene.place(random_layout(rng, p.n_cubes, p.area))
        x_mat = _x_matrix(X_TRUE)
        g = _belief_graph(top, x_mat)  # an earlier, correct calibration
        belief = _belief(g, scene.look(top @ x_mat))
        if p.control != "none":  # the world changes behind the belief's back
            moved = scene.truth_poses()
            shift = np.array([30.0, 0.0, 0.0])
            for i in [0] if p.control == "unsystematic" else list(moved):
                moved[i][:3, 3] += shift
            scene.place(list(moved.values()))
        x0 = X_TRUE.copy() if p.control != "none" else _corruption(p, seed, rng)
        mount(g, top, _x_matrix(x0))  # the hand-eye transform in use
        tools, obs, bel, tags, views = [], [], [], [], []
        for v, view in enumerate(calibration_views(p.views, p.camera_height)):
            tool = scene.arm.tool_pose(scene.arm.ik(view))  # the arm carries the camera there
            seen = scene.look(tool @ x_mat)  # and the camera really sits at the true X
            reading = _tool_reading(tool, rng, p.tool_noise)
            for tag, m in seen.items():
                if tag in belief:
                    tools.append(reading)
                    obs.append(m)
                    bel.append(belief[tag])
                    tags.append(tag)
                    views.append(v)
        if not obs:
            raise RuntimeError("no cube was seen: nothing to calibrate against")
        t_arr, o_arr, b_arr = np.array(tools), np.array(obs), np.array(bel)
        trans = p.cost == "translation"
        start = cost(x0, t_arr, o_arr, b_arr, trans)
        c_true = cost(X_TRUE, t_arr, o_arr, b_arr, trans)
        triggered = start > TRIGGER
        t0 = time.perf_counter()
        found = fit(x0, t_arr, o_arr, b_arr, trans, p.maxfev, p.search)
        seconds = time.perf_counter() - t0
        check = None
        if triggered and found.cost < start:
            check = cross_check(x0, t_arr, o_arr, b_arr, (tags, views), trans, p.maxfev, p.search)
        accepted = check is not None and check.passed
        if accepted:  # only a checked transform is written to the graph
            mount(g, top, _x_matrix(found.x))
        in_use = hand_eye(g)
        # surprises: cubes more than 10 mm from the belief through the X in use
        surprises = [
            f"cube_{tag}"
            for tag, tool, m, b in zip(tags, t_arr, o_arr, b_arr, strict=True)
            if np.linalg.norm((tool @ in_use @ m)[:3, 3] - b[:3, 3]) > SURPRISE_MM
        ]
        heldout = _heldout(scene, rng, p, found.x) if p.heldout_layouts else None
    finally:
        scene.close()
    e_mm, e_deg = _error(found.x)
    s_mm, s_deg = _error(x0)
    return CalibrationTrial(
        seed,
        asdict(p),
        x0.round(4).tolist(),
        len(obs),
        round(start, 4),
        round(found.cost, 4),
        round(c_true, 4),
        found.x.round(4).tolist(),
        round(e_mm, 3),
        round(e_deg, 4),
        round(s_mm, 3),
        round(s_deg, 4),
        found.evaluations,
        round(seconds, 3),
        triggered,
        accepted,
        c_true > TRIGGER,
        heldout,
        None if check is None else asdict(check),
        _x_params(in_use).round(4).tolist(),
        sorted(set(surprises)),
        [round(c, 4) for c in found.curve],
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
        for view in calibration_views("four", p.camera_height):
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
        "accepted": sum(t.accepted for t in trials),
        "refused_by_check": sum(t.check is not None and not t.check["passed"] for t in trials),
        "check_seconds_max": max((t.check["seconds"] for t in trials if t.check), default=None),
        "false_triggers": sum(t.false_trigger for t in trials),
        "missed_triggers": sum(  # (a transform 10 mm or 1 deg off, and the cost stays low)
            not t.triggered and (t.start_error_mm >= 10 or t.start_error_deg >= 1)
            for t in trials
            if t.params["control"] == "none"
        ),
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
