"""Layouts of the truth world: where the experiments and the simulated arm put the cubes.

The top view is the wrist camera's pose with the tool at :data:`TOP_TOOL` and the hand-eye
transform :data:`HAND_EYE` (the reference's); cubes lie on the table under it.
"""

from __future__ import annotations

import math

import numpy as np

from dsr.rtmath import Array, make_rt

__all__ = [
    "CAMERA_HEIGHT",
    "CAMERA_HEIGHTS",
    "HAND_EYE",
    "TOP_TOOL",
    "random_layout",
    "scene_centre",
    "top_tool",
]

HAND_EYE = make_rt([17.0, 107.0, -150.0], [0.0, 0.0, 0.0])  # gripper -> camera, the repo's X
CAMERA_HEIGHT = 650.0
"""The top-view camera's height above the table (mm), with the reference's tool pose."""
CAMERA_HEIGHTS = (300.0, 850.0)
"""The camera heights the top view offers (mm): the simulated Gen3 reaches them (not 900)."""


def top_tool(camera_height: float = CAMERA_HEIGHT) -> Array:
    """The top-view tool pose (the reference's [330, -20, 500, 0, pi, pi/2] at the default)
    raised or lowered so that the wrist camera looks straight down from ``camera_height``
    mm above the table."""
    lo, hi = CAMERA_HEIGHTS
    if not lo <= camera_height <= hi:
        raise ValueError(f"camera_height must be {lo:g}..{hi:g} mm, not {camera_height:g}")
    z = camera_height + float(HAND_EYE[2, 3])  # the tool points down: X's -150 mm is up
    return make_rt([330.0, -20.0, z], [0.0, math.pi, math.pi / 2])


TOP_TOOL = top_tool()  # the top-view tool pose


def scene_centre() -> Array:
    """The table point under the top-view camera (mm): where the experiments put cubes."""
    cam = TOP_TOOL @ HAND_EYE
    return np.array([cam[0, 3], cam[1, 3], 0.0])


def random_layout(
    rng: np.random.Generator, n: int, area: tuple[float, float] = (200.0, 140.0)
) -> list[Array]:
    """``n`` cube poses (mm) on the table, at random in ``area`` under the top-view camera,
    centres at least 60 mm apart, random yaw."""
    c = scene_centre()
    pts: list[Array] = []
    while len(pts) < n:
        q = c[:2] + rng.uniform(-0.5, 0.5, 2) * area
        if all(np.linalg.norm(q - p) >= 60 for p in pts):
            pts.append(q)
    return [make_rt([p[0], p[1], 20.5], [0, 0, rng.uniform(-math.pi, math.pi)]) for p in pts]
