"""Experiment E3: object permanence under occlusion (cups and balls), and the fall off the edge.

Protocol 5.3 of EXPERIMENTS.md. A ground-truth world holds a cube and two inverted open boxes on
the table (edge at x = 700 mm). A hand, a fixed constraint with a smooth speed profile, lifts
box A over the cube, swaps A and B by sliding (A around one side, B around the other), then
pushes A 10-15 cm past the table edge, still held. Perception (parametric noise) sees the boxes
every tick and the cube only while no box covers it; after ``hysteresis`` ticks unseen the cube
loses its RT edge. The belief is the graph's simulation handler, which never reads the truth:
the hidden cube lives on in it, moves with its box and falls when the box leaves the table.
Control: the cube is secretly removed from the truth; lifting A at the end then shows nothing
where the belief expects the cube - a surprise.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from agents.experiments.imaging import look_at, mount
from dsr import Graph
from dsr.rtmath import Array, euler_from_matrix, invert, make_rt
from dsr.world import load_world, packaged_worlds
from hw.camera import D415_640
from sim.handler import SimulationHandler
from sim.layouts import HAND_EYE
from sim.models import load_models
from sim.sensor_noise import D415Noise
from sim.truth import TruthWorld

__all__ = ["OcclusionParams", "run_trial", "summarize"]

EDGE = 700.0
BOX_TAGS = (10, 11)  # the tags on the tops of box A and box B (the cube carries tag 0)
BOX_TAG_FRACTION = 0.7  # the black square's share of a box's top
LIFT_MM = 100.0  # how high the hand lifts box A off the cube at the end (lift, control)
IMAGE_SIGMA_MM = 2.0  # the image pipeline's position scatter from the E3 camera (stated noise)
# the wrist camera during E3: 780 mm above the table, the image's long side along the push
E3_CAMERA = look_at(
    np.array([520.0, 10.0, 780.0]), np.array([520.0, 10.0, 0.0]), np.array([0.0, -1.0, 0.0])
)


@dataclass(frozen=True)
class OcclusionParams:
    speed: float = 150.0  # mm/s
    sigma: float | None = None  # parametric perception noise per axis, mm (None: 2)
    box: str = "box"  # "box" (145 mm) or "cup" (70 mm)
    swaps: int = 1
    push_past: float | None = None  # mm past the edge (push ending only; None: 120)
    hysteresis: int = 3
    remove_cube: bool = False  # the surprise control
    ending: str = "push"  # "push" A over the edge, or "lift" it: the cube should reappear
    noise: str = "image"  # "image" (rendered frames + tag estimator) or "parametric" (sigma)
    tick_s: float = 0.05

    def __post_init__(self) -> None:
        if self.ending == "lift" and self.push_past is not None:
            raise ValueError("push_past is the push ending's; with ending 'lift' nothing is pushed")
        if self.noise == "image" and self.sigma is not None:
            raise ValueError(
                "sigma is the parametric noise's; the image pipeline makes its own (use "
                "noise 'parametric' to set it)"
            )
        if self.speed <= 0 or self.noise_mm < 0 or self.swaps < 0 or self.hysteresis < 1:
            raise ValueError("need speed > 0, sigma >= 0, swaps >= 0, hysteresis >= 1")
        if self.box not in ("box", "cup"):
            raise ValueError("box must be 'box' or 'cup'")
        if self.ending not in ("push", "lift"):
            raise ValueError("ending must be 'push' or 'lift'")
        if self.noise not in ("image", "parametric"):
            raise ValueError("noise must be 'image' or 'parametric'")

    @property
    def noise_mm(self) -> float:
        """The perception noise per axis (mm) the belief is told: the parametric ``sigma``,
        or what the image pipeline's cube and box positions scatter by at this camera."""
        if self.noise == "image":
            return IMAGE_SIGMA_MM
        return 2.0 if self.sigma is None else self.sigma


@dataclass
class OcclusionTrial:
    seed: int
    params: dict[str, Any]
    identity: list[bool] = field(default_factory=list)  # per swap end: same box as the truth
    truth_fall_tick: int | None = None
    belief_fall_tick: int | None = None
    false_fall: bool = False
    surprise: bool = False
    hidden_error_mm: list[float] = field(default_factory=list)
    reappear_error_mm: float | None = None  # the belief's prediction when the cube is seen again
    swap_ends: list[int] = field(default_factory=list)
    track: dict[str, list[list[float]]] = field(default_factory=dict)  # per tick, mm

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def _path(
    points: list[tuple[float, float, float]], speed: float, dt: float, smooth: bool = True
) -> list[Array]:
    """Waypoints (mm) walked at ``speed``, with a smooth speed profile on each leg, or at a
    constant speed (a push: the box's trailing wall keeps the hidden cube against it)."""
    out = []
    for a, b in itertools.pairwise(points):
        d = math.dist(a, b)
        n = max(1, round(d / (speed * dt)))
        for k in range(1, n + 1):
            f = 0.5 - 0.5 * math.cos(math.pi * k / n) if smooth else k / n
            out.append(np.array([a[i] + (b[i] - a[i]) * f for i in range(3)]))
    return out


def _in_view(cube: Array, boxes: list[Array], half: float, height: float) -> bool:
    """Whether the E3 camera sees the whole top of a cube at ``cube`` (mm) past the boxes
    (poses, open side down, ``half`` wide and ``height`` tall): every ray from a corner of its
    top face to the camera clears every box's volume."""
    eye = E3_CAMERA[:3, 3]
    corners = [cube + np.array([dx, dy, 20.0]) for dx in (-20.0, 20.0) for dy in (-20.0, 20.0)]
    for m in boxes:
        c = m[:3, 3]
        bottom, top = c[2] - height / 2, c[2] + height / 2
        for p in corners:
            for z in np.linspace(max(bottom, p[2]), top, 6):
                if z < p[2]:
                    continue
                q = p + (eye - p) * (z - p[2]) / (eye[2] - p[2])
                if abs(q[0] - c[0]) < half and abs(q[1] - c[1]) < half:
                    return False
    return True


def _off_centre(points: list[Array]) -> float:
    """How far from the middle of the E3 camera's image ``points`` (mm, world) project: the
    largest of their offsets, each as a fraction of the image's half-size on its own axis
    (1: on the border; more, or behind the camera: out of view)."""
    intr, to_cam = D415_640, invert(E3_CAMERA)
    worst = 0.0
    for p in points:
        q = to_cam @ np.append(p, 1.0)
        if q[2] <= 0:
            return math.inf
        u, v = intr.fx * q[0] / q[2], intr.fy * q[1] / q[2]  # (from the principal point)
        worst = max(worst, abs(u) / (intr.width / 2), abs(v) / (intr.height / 2))
    return worst


def _inside(cube: Array, box_xy: Array, half: float) -> bool:
    return bool(abs(cube[0] - box_xy[0]) < half and abs(cube[1] - box_xy[1]) < half)


def _aside(a: Array, b: Array, half: float, height: float) -> tuple[float, float]:
    """Where the hand puts box A (centre ``a``, mm) down once it has lifted it ``LIFT_MM`` off
    the cube, with box B at ``b``: 2.3 half-widths away, in the direction (of 24) whose
    place is on the table and leaves the cube's place in view past both boxes, whose way
    there at the lifted height keeps clear of box B, and whose tag is the furthest inside the
    image."""
    tag = BOX_TAG_FRACTION * half
    clear = 2 * half + 10.0  # (centre to centre: a gap of 10 mm)
    low = a[2] + LIFT_MM - height / 2 < b[2] + height / 2 + 10  # (it cannot pass over B)
    best, score = (float(a[0]), float(a[1] - 2.3 * half)), math.inf
    top = a[2] + height / 2  # (its tag, put down)
    for k in range(24):
        d = np.array([math.cos(k * math.pi / 12), math.sin(k * math.pi / 12)]) * 2.3 * half
        q = a[:2] + d
        way = [a[:2] + d * f for f in np.linspace(0.0, 1.0, 12)] if low else [q]
        if q[0] + half > EDGE - 20 or any(
            abs(w[0] - b[0]) < clear and abs(w[1] - b[1]) < clear for w in way
        ):  # (off the table's edge, or into box B)
            continue
        put = np.array([q[0], q[1], a[2]])
        if not _in_view(
            np.array([a[0], a[1], 20.0]),
            [make_rt(put, [0, 0, 0]), make_rt(b, [0, 0, 0])],
            half,
            height,
        ):
            continue
        s = _off_centre(
            [np.array([q[0] + dx, q[1] + dy, top]) for dx in (-tag, tag) for dy in (-tag, tag)]
        )
        if s < score:
            best, score = (float(q[0]), float(q[1])), s
    return best


def _script(
    p: OcclusionParams, rng: np.random.Generator, half: float, height: float
) -> tuple[float, list[Array], list[Array], list[int]]:
    """The hand's script of a trial: the cube's x (mm), box A's and box B's centres (mm) at
    each tick, and the ticks at which each swap ends (``half``, ``height``: the boxes')."""
    zb = height / 2 + 1.0  # box centre when it stands on the table
    # the cube and box A's place at y = 0, box B's at y = yb; the push goes along +x; all of
    # it inside the view of the E3 camera
    xc, ya, yb = 450.0 + rng.uniform(-10, 10), 0.0, 2.6 * half
    y0 = ya - 2.3 * half  # where box A waits before it is put over the cube
    script_a: list[Array] = [np.array([xc, y0, zb])] * round(1.0 / p.tick_s)
    script_a += _path(
        [(xc, y0, zb), (xc, y0, zb + 80), (xc, ya, zb + 80), (xc, ya, zb)], p.speed, p.tick_s
    )
    script_b: list[Array] = [np.array([xc, yb, zb])] * len(script_a)
    swap_ends: list[int] = []
    pos_a, pos_b = np.array([xc, ya, zb]), np.array([xc, yb, zb])
    detour = 2 * half + 40.0  # A passes on one side, B on the other
    for _ in range(p.swaps):
        pa = _path(
            [tuple(pos_a), (xc - detour, pos_a[1], zb), (xc - detour, pos_b[1], zb), tuple(pos_b)],
            p.speed,
            p.tick_s,
        )
        pb = _path(
            [tuple(pos_b), (xc + detour, pos_b[1], zb), (xc + detour, pos_a[1], zb), tuple(pos_a)],
            p.speed,
            p.tick_s,
        )
        legs = max(len(pa), len(pb))
        script_a += pa + [pa[-1]] * (legs - len(pa))
        script_b += pb + [pb[-1]] * (legs - len(pb))
        swap_ends.append(len(script_a) - 1)
        pos_a, pos_b = pos_b, pos_a
    if p.remove_cube or p.ending == "lift":  # lift A off the cube and put it aside
        # up, aside and down again where the camera sees the place of the cube past both
        # boxes, the way clear of box B, and box A's tag furthest inside the image (which is
        # narrower than it is wide: the side nearer the camera in the plane can be out of it)
        up = (pos_a[0], pos_a[1], zb + LIFT_MM)
        end = _aside(pos_a, pos_b, half, height)
        push = _path([tuple(pos_a), up, (end[0], end[1], up[2]), (end[0], end[1], zb)],
                     p.speed, p.tick_s)  # fmt: skip
    else:
        push = _path(
            [tuple(pos_a), (EDGE + (p.push_past or 120.0), pos_a[1], zb)],
            p.speed,
            p.tick_s,
            smooth=False,
        )
    script_a += push + [push[-1]] * round(1.0 / p.tick_s)
    script_b += [script_b[-1]] * (len(script_a) - len(script_b))
    return xc, script_a, script_b, swap_ends


def run_trial(seed: int, p: OcclusionParams | None = None) -> OcclusionTrial:  # noqa: C901 - the protocol, step after step
    p = p or OcclusionParams()
    rng = np.random.default_rng([seed, 3])
    models = load_models()
    bm = models[p.box]
    half, height = bm.size[0] * 500.0, bm.size[2] * 1000.0
    xc, script_a, script_b, swap_ends = _script(p, rng, half, height)
    ya = 0.0
    # --- truth world ---
    tw = TruthWorld(friction=float(rng.uniform(0.45, 0.65)), models=models)
    truth = tw.world
    t_cube = tw.add_cube(0, make_rt([xc, ya, 20.0], [0, 0, rng.uniform(-1, 1)]))
    t_boxes = []
    box_black = BOX_TAG_FRACTION * bm.size[0] * 1000.0
    for tag, start in zip(BOX_TAGS, (script_a[0], script_b[0]), strict=True):
        m = make_rt(start, [0, 0, 0])
        b = tw.add_tagged(p.box, tag, m, box_black)
        t_boxes.append((b, truth.hold(b, m)))
    # --- belief: the graph and its simulation handler ---
    g = Graph(1, "e3")
    load_world(g, packaged_worlds()["kinova_table"])
    cam = g.id_of("camera")
    if cam is None:
        raise RuntimeError("the packaged world has no camera node")
    # the arm holds the wrist camera where it sees the whole scene
    world_cam = E3_CAMERA
    cam_inv = invert(mount(g, world_cam @ invert(HAND_EYE)))
    h = SimulationHandler(g, tick_s=p.tick_s, perception_sigma_mm=p.noise_mm)
    names = ("box_a", "box_b")
    for box_node in names:
        g.insert_node(p.box, box_node)
    cube = g.insert_node("cube", "cube_0")
    estimator: Any = None
    scene: Any = None
    noise = D415Noise().trial(rng)
    if p.noise == "image":
        from agents.perception.scene import SceneEstimator
        from agents.perception.tags import CubeTagEstimator

        estimator = CubeTagEstimator(
            D415_640, objects={t: (box_black, height / 2) for t in BOX_TAGS}
        )
        scene = SceneEstimator(
            g,
            "camera",
            p.hysteresis,
            objects={BOX_TAGS[0]: ("box_a", p.box), BOX_TAGS[1]: ("box_b", p.box)},
        )
    unseen = 0
    prediction: Array | None = None
    res = OcclusionTrial(seed, asdict(p))
    removed = False

    def perceive(node: int | str, m: Array) -> None:
        noisy = m.copy()
        noisy[:3, 3] += rng.normal(0, p.noise_mm, 3)
        local = cam_inv @ noisy
        g.rt.insert_or_assign(cam, node, local[:3, 3], euler_from_matrix(local[:3, :3]))

    try:
        for tick in range(len(script_a)):
            for (_, con), target in zip(t_boxes, (script_a[tick], script_b[tick]), strict=True):
                truth.move_held(con, make_rt(target, [0, 0, 0]))
            if p.remove_cube and not removed and tick == swap_ends[-1] if swap_ends else False:
                truth.remove(t_cube)
                removed = True
            truth.advance(p.tick_s)
            boxes_truth = [truth.pose(b) for b, _ in t_boxes]
            cube_truth = None if removed else truth.pose(t_cube)
            if scene is not None:  # the image pipeline: render, detect, hysteresis
                frame = tw.render(world_cam, D415_640, noise, rng)
                scene.update(estimator.estimate(frame.rgb, frame.depth))
                seen_now = scene.unseen.get("cube_0", 1) == 0
            else:  # parametric: the truth with noise, the cube when no box covers it
                for box_name, m in zip(names, boxes_truth, strict=True):
                    perceive(box_name, m)
                seen_now = cube_truth is not None and not any(
                    _inside(cube_truth[:3, 3], m[:3, 3], half) and m[2, 3] - height / 2 < 40
                    for m in boxes_truth
                )
                if seen_now and cube_truth is not None:
                    perceive(cube, cube_truth)
                elif unseen + 1 == p.hysteresis and g.rt.parent_of(cube) is not None:
                    g.delete_edge(g.rt.parent_of(cube) or 0, cube, "RT")
            if (
                seen_now
                and unseen >= p.hysteresis
                and prediction is not None
                and swap_ends
                and tick > swap_ends[-1]
                and res.reappear_error_mm is None
                and cube_truth is not None
                and p.ending == "lift"
            ):  # where it was expected?
                res.reappear_error_mm = float(np.linalg.norm(prediction[:2] - cube_truth[:2, 3]))
            unseen = 0 if seen_now else unseen + 1
            h.tick()
            e = g.find_edge("root", cube, "virtual_RT")
            belief = np.asarray(e["rt_translation"], float) if e else None
            prediction = belief  # what the belief expects, before the next perception
            res.track.setdefault("truth", []).append(
                [] if cube_truth is None else cube_truth[:3, 3].round(1).tolist()
            )
            res.track.setdefault("belief", []).append(
                [] if belief is None else belief.round(1).tolist()
            )
            if cube_truth is not None and res.truth_fall_tick is None and cube_truth[2, 3] < -50:
                res.truth_fall_tick = tick
            if belief is not None and res.belief_fall_tick is None and belief[2] < -50:
                res.belief_fall_tick = tick
            if tick in swap_ends and belief is not None and cube_truth is not None:

                def which(c: Array, boxes: list[Array]) -> int:
                    return next((i for i, m in enumerate(boxes) if _inside(c, m[:3, 3], half)), -1)

                bel_boxes = [h.body_pose(b) for b in names]
                res.identity.append(
                    which(belief, bel_boxes) == which(cube_truth[:3, 3], boxes_truth)
                )
                res.hidden_error_mm.append(float(np.linalg.norm(belief[:2] - cube_truth[:2, 3])))
            # the expectation, on every trial once the swaps are done (the controls' cube is
            # gone by then): a cube the belief has in plain view on the table that perception
            # does not see (off the table, below it, what the camera sees is not modelled)
            if swap_ends and tick >= swap_ends[-1] and belief is not None and belief[2] > 0:
                bel_boxes = [h.body_pose(b) for b in names]
                if _in_view(belief, bel_boxes, half, height) and unseen >= p.hysteresis:
                    res.surprise = True
    finally:
        h.close()
        tw.close()
    res.false_fall = res.belief_fall_tick is not None and res.truth_fall_tick is None
    res.swap_ends = swap_ends
    return res


def summarize(trials: list[OcclusionTrial]) -> dict[str, Any]:
    normal = [t for t in trials if not t.params["remove_cube"]]
    control = [t for t in trials if t.params["remove_cube"]]
    pushed = [t for t in normal if t.params.get("ending", "push") == "push"]
    lifted = [t for t in normal if t.params.get("ending") == "lift"]
    reappear = [t.reappear_error_mm for t in lifted if t.reappear_error_mm is not None]
    ident = [x for t in normal for x in t.identity]
    lat = [
        t.belief_fall_tick - t.truth_fall_tick
        for t in pushed
        if t.belief_fall_tick is not None and t.truth_fall_tick is not None
    ]
    s: dict[str, Any] = {
        "trials": len(trials),
        "identity": float(np.mean(ident)) if ident else None,
        "falls_detected": (
            sum(t.belief_fall_tick is not None and t.truth_fall_tick is not None for t in pushed)
            / len(pushed)
        )
        if pushed
        else None,
        "fall_latency_ticks_max": max(map(abs, lat)) if lat else None,
        "false_falls": sum(t.false_fall for t in normal),
        "hidden_error_median_mm": float(np.median([e for t in normal for e in t.hidden_error_mm]))
        if normal and any(t.hidden_error_mm for t in normal)
        else None,
        "surprise_rate_control": (sum(t.surprise for t in control) / len(control))
        if control
        else None,
        "false_surprises": sum(t.surprise for t in normal),
        "reappear_error_median_mm": float(np.median(reappear)) if reappear else None,
        "reappeared": f"{len(reappear)}/{len(lifted)}" if lifted else None,
    }
    checks: dict[str, bool] = {}
    if ident:
        speed = max(t.params["speed"] for t in normal)
        need = 1.0 if speed <= 150 else 0.97
        checks[f"identity >= {need:.0%}"] = s["identity"] >= need
    if pushed:
        checks["falls detected 100 % within 3 ticks"] = (
            s["falls_detected"] == 1.0 and (s["fall_latency_ticks_max"] or 0) <= 3
        )
    if normal:
        checks["0 false falls"] = s["false_falls"] == 0
        checks["0 false surprises"] = s["false_surprises"] == 0
    if lifted and all(t.params["box"] == "cup" for t in lifted):
        checks["tight cup: reappears within 15 mm (median)"] = (
            len(reappear) == len(lifted) and float(np.median(reappear)) <= 15.0
        )
    if control:
        checks["the control raises a surprise"] = s["surprise_rate_control"] == 1.0
    s["pass"] = checks
    return s
