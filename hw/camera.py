"""The camera model: a pinhole with OpenCV's conventions, and deprojection.

What every RGB-D source (the RealSense adapter, the synthetic camera) describes itself with
and what perception computes with. The camera frame is OpenCV's: x right, y down, z forward.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsr.rtmath import Array

__all__ = ["D415_640", "D415_1280", "Intrinsics", "deproject"]


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera: pixels, focal lengths and principal point (px), clip planes (m)."""

    width: int = 640
    height: int = 480
    fx: float = 615.0
    fy: float = 615.0
    cx: float = 319.5
    cy: float = 239.5
    near: float = 0.01
    far: float = 5.0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0 or self.fx <= 0 or self.fy <= 0:
            raise ValueError("camera size and focal lengths must be positive")
        if not 0 < self.near < self.far:
            raise ValueError("need 0 < near < far")

    @property
    def K(self) -> Array:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


D415_640 = Intrinsics()
D415_1280 = Intrinsics(1280, 720, 920.0, 920.0, 639.5, 359.5)


def deproject(intr: Intrinsics, u: Array, v: Array, z: Array) -> Array:
    """Pixels (u, v) at depth z (any unit) -> points (..., 3) in the camera frame, same unit."""
    u, v, z = (np.asarray(a, dtype=float) for a in (u, v, z))
    return np.stack([(u - intr.cx) / intr.fx * z, (v - intr.cy) / intr.fy * z, z], axis=-1)
