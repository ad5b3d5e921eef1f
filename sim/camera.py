"""The synthetic RGB-D camera: a :mod:`hw.camera` pinhole rendered by PyBullet, metric depth.

The camera frame is OpenCV's (x right, y down, z forward), which is also the frame of the
graph's ``camera`` node, so a pose from the graph (mm) renders directly. PyBullet wants OpenGL
matrices, column-major: the projection is built from the intrinsics (EXPERIMENTS.md 6.2) and
the view is ``diag(1, -1, -1, 1) @ inv(T_world_cam)``. Depth comes back from the z-buffer and is
linearised to metres. TinyRenderer (software, in DIRECT mode) is the default renderer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from dsr.rtmath import Array
from hw.camera import D415_640, Intrinsics

__all__ = ["RGBD", "gl_projection", "linear_depth", "render", "view_matrix"]

_GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])


def gl_projection(intr: Intrinsics) -> list[float]:
    """The OpenGL projection matrix of ``intr``, flattened column-major for PyBullet."""
    w, h, n, f = intr.width, intr.height, intr.near, intr.far
    # measured: TinyRenderer's flipped rows land one pixel low against OpenCV's convention
    # (columns are exact); with this shift a point renders at K @ X (tests/unit/test_camera)
    cx, cy = intr.cx, intr.cy + 1.0
    m = np.array(
        [
            [2 * intr.fx / w, 0.0, (w - 2 * cx) / w, 0.0],
            [0.0, 2 * intr.fy / h, (2 * cy - h) / h, 0.0],
            [0.0, 0.0, (n + f) / (n - f), 2 * n * f / (n - f)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )
    return [float(v) for v in m.T.flatten()]


def linear_depth(intr: Intrinsics, zbuf: Array) -> Array:
    """Metric depth (m) along the optical axis from a [0, 1] z-buffer."""
    n, f = intr.near, intr.far
    return (f * n / (f - (f - n) * zbuf)).astype(np.float32)


def view_matrix(world_cam_mm: Array) -> list[float]:
    """The OpenGL view matrix of an OpenCV-convention camera pose (4x4, mm)."""
    t = np.asarray(world_cam_mm, dtype=float).copy()
    t[:3, 3] /= 1000.0
    rot = t[:3, :3]
    if np.linalg.det(rot) < 0.99:
        raise ValueError("the camera rotation is not a proper (right-handed) rotation")
    inv = np.eye(4)
    inv[:3, :3] = rot.T
    inv[:3, 3] = -rot.T @ t[:3, 3]
    return [float(v) for v in (_GL_FROM_CV @ inv).T.flatten()]


@dataclass(frozen=True)
class RGBD:
    """One frame: ``rgb`` (h, w, 3) uint8, ``depth`` (h, w) float32 metres, 0 = no reading."""

    rgb: Array
    depth: Array
    intrinsics: Intrinsics


def render(p: Any, cid: int, world_cam_mm: Array, intr: Intrinsics = D415_640) -> RGBD:
    """Render client ``cid`` of the PyBullet module ``p`` from a camera pose (mm)."""
    _, _, rgba, zbuf, _ = p.getCameraImage(
        intr.width,
        intr.height,
        viewMatrix=view_matrix(world_cam_mm),
        projectionMatrix=gl_projection(intr),
        renderer=p.ER_TINY_RENDERER,
        shadow=0,
        flags=p.ER_NO_SEGMENTATION_MASK,
        physicsClientId=cid,
    )
    rgb = np.reshape(np.asarray(rgba, dtype=np.uint8), (intr.height, intr.width, 4))[..., :3]
    z = np.reshape(np.asarray(zbuf, dtype=np.float64), (intr.height, intr.width))
    depth = linear_depth(intr, z)
    depth[z >= 1.0] = 0.0  # nothing there (beyond the far plane)
    return RGBD(np.ascontiguousarray(rgb), depth, intr)
