"""The image pipeline of the experiments: truth world -> rendered RGB-D -> tag estimator.

Shared by E1 and E2: the wrist camera's pose comes from the graph's world (the arm's tool pose
composed with the hand-eye transform), frames are rendered in the truth world with the D415-like
noise, and the scene estimator's detector turns them into cube poses in the camera frame.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dsr import Graph
from dsr.rtmath import Array, euler_from_matrix, invert
from hw.camera import D415_640, D415_1280, Intrinsics
from sim.sensor_noise import D415Noise
from sim.truth import TruthWorld

__all__ = ["RESOLUTIONS", "hand_eye", "look_at", "mount", "observe"]

RESOLUTIONS: dict[str, Intrinsics] = {"640x480": D415_640, "1280x720": D415_1280}


def look_at(eye: Array, target: Array, up_hint: Array | None = None) -> Array:
    """An OpenCV-convention camera pose at ``eye`` looking at ``target`` (mm)."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    hint = np.array([1.0, 0.0, 0.0]) if up_hint is None else np.asarray(up_hint, float)
    y = hint - (hint @ z) * z  # image "down" towards the hint
    if np.linalg.norm(y) < 1e-6:
        y = np.array([0.0, 1.0, 0.0]) - z[1] * z
    y /= np.linalg.norm(y)
    m = np.eye(4)
    m[:3, :3] = np.column_stack([np.cross(y, z), y, z])
    m[:3, 3] = eye
    return m


def mount(g: Graph, tool: Array, hand_eye: Array | None = None) -> Array:
    """Put the graph's arm at ``tool`` (mm, from the world root) and, when given, its wrist
    camera at ``hand_eye`` from the gripper: the RT edges arm_base -> gripper and gripper ->
    camera, as the arm controller and a calibration write them. Returns the camera's pose
    in the world, as the graph now has it."""
    base = invert(g.rt.transform("root", "arm_base")) @ tool
    g.rt.insert_or_assign("arm_base", "gripper", base[:3, 3], euler_from_matrix(base[:3, :3]))
    if hand_eye is not None:
        g.rt.insert_or_assign(
            "gripper", "camera", hand_eye[:3, 3], euler_from_matrix(hand_eye[:3, :3])
        )
    return g.rt.transform("root", "camera")


def hand_eye(g: Graph) -> Array:
    """The graph's hand-eye transform: the RT edge gripper -> camera."""
    return g.rt.edge_matrix("gripper", "camera")


def observe(
    truth: TruthWorld,
    world_cam: Array,
    intr: Intrinsics,
    estimator: Any,
    noise: D415Noise | None,
    rng: np.random.Generator,
) -> dict[int, Array]:
    """Render one frame and estimate every visible cube: tag id -> pose in the camera frame."""
    frame = truth.render(world_cam, intr, noise, rng)
    return {o.tag_id: o.pose for o in estimator.estimate(frame.rgb, frame.depth)}
