"""Rigid transforms in CORTEX's convention: translation in mm, rotation as T * Rx * Ry * Rz.

``euler_xyz = (a, b, c)`` means ``R = Rx(a) @ Ry(b) @ Rz(c)`` (intrinsic XYZ, as scipy's
``Rotation.from_euler("XYZ", ...)``). Every function takes and returns float64 numpy arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "Array",
    "euler_from_matrix",
    "invert",
    "make_rt",
    "pose_from_matrix",
    "rotation_from_euler",
]

Array = np.ndarray[Any, Any]
"""Any numpy array (the one alias of the project: poses, images, point sets)."""


def rotation_from_euler(euler_xyz: Sequence[float] | Array) -> Array:
    a, b, c = (float(x) for x in euler_xyz)
    ca, sa = math.cos(a), math.sin(a)
    cb, sb = math.cos(b), math.sin(b)
    cc, sc = math.cos(c), math.sin(c)
    return np.array(
        [
            [cb * cc, -cb * sc, sb],
            [ca * sc + sa * sb * cc, ca * cc - sa * sb * sc, -sa * cb],
            [sa * sc - ca * sb * cc, sa * cc + ca * sb * sc, ca * cb],
        ]
    )


def euler_from_matrix(r: Array) -> Array:
    """Inverse of :func:`rotation_from_euler`; at gimbal lock (|b| = pi/2) c is set to 0."""
    sb = max(-1.0, min(1.0, float(r[0, 2])))
    b = math.asin(sb)
    if abs(sb) < 1.0 - 1e-12:
        a = math.atan2(-float(r[1, 2]), float(r[2, 2]))
        c = math.atan2(-float(r[0, 1]), float(r[0, 0]))
    else:
        a = math.atan2(float(r[2, 1]), float(r[1, 1]))
        c = 0.0
    return np.array([a, b, c])


def make_rt(translation: Sequence[float] | Array, euler_xyz: Sequence[float] | Array) -> Array:
    """The 4x4 homogeneous matrix of an RT edge."""
    m = np.eye(4)
    m[:3, :3] = rotation_from_euler(euler_xyz)
    m[:3, 3] = np.asarray(translation, dtype=float)[:3]
    return m


def invert(m: Array) -> Array:
    out = np.eye(4)
    rt = m[:3, :3].T
    out[:3, :3] = rt
    out[:3, 3] = -rt @ m[:3, 3]
    return out


def pose_from_matrix(m: Array) -> Array:
    """``[x, y, z, a, b, c]`` (mm, rad) of a 4x4 matrix."""
    return np.concatenate([m[:3, 3], euler_from_matrix(m[:3, :3])])
