"""The pose history of one RT edge, and the edge's pose at any instant it holds (private).

Each replica records the poses an RT edge takes, stamped with their writers' wall-clock stamps
(ns), oldest first (a pose stamped earlier than the last one, from a writer whose clock runs
behind, goes in its place). The history keeps at most ``max_len`` poses and, of those, the ones
of the last ``max_age_ns`` (older ones go in steps of :data:`SLACK`, so that a write stays O(1)).

:meth:`PoseHistory.at` is a pose at an instant, as tf2's lookups are: between two recorded
poses, translation linear and rotation spherical-linear (slerp of unit quaternions); at or after
the last one, the last one (a pose holds until it is changed); before the first, an
:class:`~dsr.errors.OutsideHistory` naming the span held. Poses are (quaternion w, x, y, z;
translation mm) in pure Python, composed without numpy: a lookup through a chain of edges is a
few microseconds an edge. A pose takes 10 doubles of an ``array`` (and its stamp), ~120 bytes.
"""

from __future__ import annotations

import math
from array import array
from bisect import bisect_left, bisect_right
from typing import Any

import numpy as np

from dsr.rtmath import Array

__all__ = [
    "SLACK",
    "WIDTH",
    "PoseHistory",
    "Quat",
    "QuatPose",
    "compose",
    "inverse",
    "matrix_of",
    "quat_of_euler",
]

SLACK = 64
WIDTH = 10  # doubles a pose: translation 3, euler 3, quaternion 4

Quat = tuple[float, float, float, float]
QuatPose = tuple[Quat, tuple[float, float, float]]


class PoseHistory:
    """The recorded poses of one RT edge, oldest first: ``stamps`` (ns) and, per pose, the
    :data:`WIDTH` doubles of ``data`` (translation, euler xyz as written, and the rotation's
    unit quaternion, computed once when the pose is recorded)."""

    __slots__ = ("data", "max_age_ns", "max_len", "stamps")

    def __init__(self, max_len: int, max_age_ns: int) -> None:
        self.max_len = max_len
        self.max_age_ns = max_age_ns
        self.stamps: list[int] = []
        self.data = array("d")

    def __len__(self) -> int:
        return len(self.stamps)

    def pose(self, i: int) -> tuple[Array, Array]:
        """Translation and euler xyz of the ``i``-th pose."""
        k = i * WIDTH
        d = self.data
        return np.array(d[k : k + 3]), np.array(d[k + 3 : k + 6])

    def entries(self) -> list[tuple[int, Array, Array]]:
        """(stamp ns, translation, euler xyz), oldest first."""
        return [(s, *self.pose(i)) for i, s in enumerate(self.stamps)]

    def add(self, stamp: int, translation: Any, euler: Any, replace_last: bool = False) -> None:
        """Record a pose; ``replace_last``: it is the last one's other half (translation and
        rotation written in one transaction are one pose)."""
        st, d = self.stamps, self.data
        r = _floats(euler)
        row = array("d", (*_floats(translation), *r, *quat_of_euler(r)))
        if replace_last and st:
            del st[-1], d[-WIDTH:]
        if not st or stamp >= st[-1]:
            st.append(stamp)
            d.extend(row)
        else:
            i = bisect_right(st, stamp)
            st.insert(i, stamp)
            d[i * WIDTH : i * WIDTH] = row
        cut = len(st) - self.max_len  # (at most max_len, always)
        if self.max_age_ns > 0 and len(st) > SLACK:
            # the last pose at or before the window's start is kept: it holds at that start
            old = bisect_right(st, st[-1] - self.max_age_ns) - 1
            if old >= SLACK:  # (trimmed in steps, so that a write stays O(1))
                cut = max(cut, old)
        if cut > 0:
            del st[:cut], d[: cut * WIDTH]

    def nearest(self, stamp: int) -> tuple[Array, Array]:
        """The recorded pose stamped nearest to ``stamp``."""
        st = self.stamps
        i = bisect_left(st, stamp)
        if i == len(st) or (i > 0 and stamp - st[i - 1] <= st[i] - stamp):
            i -= 1
        return self.pose(i)

    def span(self) -> tuple[int, int]:
        return self.stamps[0], self.stamps[-1]

    def at(self, stamp: int) -> QuatPose | None:
        """The pose at ``stamp`` (module doc); None before the first recorded one."""
        st = self.stamps
        if not st or stamp < st[0]:
            return None
        i = bisect_right(st, stamp) - 1
        d = self.data
        k = i * WIDTH
        x0, y0, z0 = d[k], d[k + 1], d[k + 2]
        q0 = (d[k + 6], d[k + 7], d[k + 8], d[k + 9])
        if i == len(st) - 1 or st[i] == stamp:
            return q0, (x0, y0, z0)
        j = k + WIDTH
        u = (stamp - st[i]) / (st[i + 1] - st[i])
        trans = (x0 + (d[j] - x0) * u, y0 + (d[j + 1] - y0) * u, z0 + (d[j + 2] - z0) * u)
        return _slerp(q0, (d[j + 6], d[j + 7], d[j + 8], d[j + 9]), u), trans


def _floats(v: Any) -> list[float]:
    """Three Python floats of a stored vector (a numpy array: one ``tolist`` call)."""
    out: list[float] = v.tolist() if hasattr(v, "tolist") else [float(x) for x in v]
    return out


def quat_of_euler(euler: Any) -> Quat:
    """The unit quaternion of ``R = Rx(a) Ry(b) Rz(c)`` (:mod:`dsr.rtmath`'s convention)."""
    a, b, c = _floats(euler)
    ha, hb, hc = a / 2, b / 2, c / 2
    ca, sa = math.cos(ha), math.sin(ha)
    cb, sb = math.cos(hb), math.sin(hb)
    cc, sc = math.cos(hc), math.sin(hc)
    # qx(a) * qy(b) * qz(c)
    return (
        ca * cb * cc - sa * sb * sc,
        sa * cb * cc + ca * sb * sc,
        ca * sb * cc - sa * cb * sc,
        ca * cb * sc + sa * sb * cc,
    )


def _slerp(q0: Quat, q1: Quat, u: float) -> Quat:
    w0, x0, y0, z0 = q0
    w1, x1, y1, z1 = q1
    dot = w0 * w1 + x0 * x1 + y0 * y1 + z0 * z1
    if dot < 0.0:  # the shorter way round
        w1, x1, y1, z1, dot = -w1, -x1, -y1, -z1, -dot
    if dot > 0.9999995:  # (nearly equal: linear, then normalised)
        a, b = 1.0 - u, u
    else:
        theta = math.acos(dot)
        s = math.sin(theta)
        a, b = math.sin((1.0 - u) * theta) / s, math.sin(u * theta) / s
    w, x, y, z = a * w0 + b * w1, a * x0 + b * x1, a * y0 + b * y1, a * z0 + b * z1
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return w / n, x / n, y / n, z / n


def compose(a: QuatPose, b: QuatPose) -> QuatPose:
    """``a * b``: the pose ``b`` given in ``a``'s child frame, expressed in ``a``'s parent."""
    (w0, x0, y0, z0), (tx, ty, tz) = a
    (w1, x1, y1, z1), (bx, by, bz) = b
    # rotate b's translation by a's rotation: v + 2 q_v x (q_v x v + w v)
    cx = y0 * bz - z0 * by + w0 * bx
    cy = z0 * bx - x0 * bz + w0 * by
    cz = x0 * by - y0 * bx + w0 * bz
    rx = bx + 2.0 * (y0 * cz - z0 * cy)
    ry = by + 2.0 * (z0 * cx - x0 * cz)
    rz = bz + 2.0 * (x0 * cy - y0 * cx)
    q = (
        w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1,
        w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1,
        w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1,
        w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1,
    )
    return q, (tx + rx, ty + ry, tz + rz)


def inverse(a: QuatPose) -> QuatPose:
    (w, x, y, z), (tx, ty, tz) = a
    conj = (w, -x, -y, -z)
    _, t = compose((conj, (0.0, 0.0, 0.0)), ((1.0, 0.0, 0.0, 0.0), (tx, ty, tz)))
    return conj, (-t[0], -t[1], -t[2])


def matrix_of(a: QuatPose) -> list[list[float]]:
    """The 4x4 homogeneous matrix (rows) of a pose."""
    (w, x, y, z), (tx, ty, tz) = a
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y), tx],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x), ty],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y), tz],
        [0.0, 0.0, 0.0, 1.0],
    ]
