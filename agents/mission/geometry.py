"""Where the gripper goes: tool poses for grasping, placing and looking, from the world's.

The gripper node is the tool centre point, between the finger pads; the tool points down
(its z axis along the world's -z) and the fingers close along its x axis. Poses are 4x4 (mm),
from the world root unless named otherwise; cubes are symmetric, so only their position and
yaw matter and a grasp may take any of their four sides.
"""

from __future__ import annotations

import math

import numpy as np

from dsr.rtmath import Array, invert, make_rt

__all__ = [
    "APPROACH_MM",
    "CLEAR_MM",
    "OPEN_MM",
    "camera_over",
    "grasp_pose",
    "place_tool_pose",
    "upright",
    "wrist_of",
    "yaw_of",
]

OPEN_MM = 85.0
"""The finger opening of an open gripper (a Robotiq 2F-85's stroke)."""
APPROACH_MM = 150.0
"""How far above a grasp or a place the tool comes first, and leaves by."""
CLEAR_MM = 2.0
"""How far above its support a placed object is let go."""


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def yaw_of(m: Array) -> float:
    """The rotation of ``m`` about the world's z (of its x axis projected on the floor)."""
    return math.atan2(float(m[1, 0]), float(m[0, 0]))


def upright(m: Array) -> Array:
    """``m`` with its tilt removed: its position and its yaw only."""
    return make_rt(m[:3, 3], [0.0, 0.0, yaw_of(m)])


def _down(theta: float) -> Array:
    """The rotation of a tool pointing down with wrist angle ``theta``."""
    return make_rt([0.0, 0.0, 0.0], [0.0, math.pi, theta])[:3, :3]


def wrist_of(tool: Array) -> float:
    """The wrist angle of a tool pointing down (the inverse of :func:`_down`)."""
    x = tool[:3, 0]  # = (-cos theta, sin theta, 0)
    return math.atan2(float(x[1]), -float(x[0]))


def grasp_pose(obj: Array, near: Array) -> Array:
    """The tool pose that takes a cube at ``obj`` by two opposite faces: centred on it,
    pointing down, the fingers along one of its axes; of the four, the one whose wrist angle
    is nearest that of the tool pose ``near`` (the least wrist turn)."""
    psi = yaw_of(obj)
    now = wrist_of(near)
    # the fingers (tool x, at angle pi - theta on the floor) along a face normal of the cube
    thetas = [_wrap(math.pi - psi - k * math.pi / 2) for k in range(4)]
    theta = min(thetas, key=lambda t: abs(_wrap(t - now)))
    out = np.eye(4)
    out[:3, :3] = _down(theta)
    out[:3, 3] = obj[:3, 3]
    return out


def place_tool_pose(obj_now: Array, tool_grasp: Array, obj_goal: Array) -> Array:
    """Where the tool is when the object it took at ``tool_grasp`` (the object then at
    ``obj_now``) is at ``obj_goal``: the object keeps its pose in the hand."""
    in_hand = invert(tool_grasp) @ upright(obj_now)
    out: Array = upright(obj_goal) @ invert(in_hand)
    return out


def camera_over(point: Array, height_mm: float, hand_eye: Array, wrist: float) -> Array:
    """The tool pose (pointing down, wrist angle ``wrist``) that puts the camera ``height_mm``
    above ``point`` (world xy), given the ``hand_eye`` transform (tool -> camera)."""
    out = np.eye(4)
    out[:3, :3] = _down(wrist)
    cam = np.array([point[0], point[1], height_mm], float)
    out[:3, 3] = cam - out[:3, :3] @ hand_eye[:3, 3]
    return out
