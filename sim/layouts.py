"""Layouts of the truth world: where the experiments and the simulated arm put the cubes.

The top view is the wrist camera's pose with the tool at :data:`TOP_TOOL` and the hand-eye
transform :data:`HAND_EYE` (the reference's); cubes lie on the table under it.
"""

from __future__ import annotations

import math

import numpy as np

from dsr.rtmath import Array, make_rt

__all__ = ["HAND_EYE", "TOP_TOOL", "random_layout", "scene_centre"]

HAND_EYE = make_rt([17.0, 107.0, -150.0], [0.0, 0.0, 0.0])  # gripper -> camera, the repo's X
TOP_TOOL = make_rt([330.0, -20.0, 500.0], [0.0, math.pi, math.pi / 2])  # the top-view tool pose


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
