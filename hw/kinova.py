"""Kinova Gen3 adapter through ``kortex_api`` (Kinova's wheel; not on PyPI).

Install the wheel Kinova ships (``pip install kortex_api-2.6.0.post3-py3-none-any.whl``); on
Python >= 3.10 it needs ``collections.MutableMapping`` / ``MutableSequence``, which this module
restores before importing it. The tool pose is read from ``BaseCyclicClient.RefreshFeedback()``
(metres and degrees; angles converted with scipy's extrinsic ``xyz``, as the reference does -
verify on the robot by feeding one known pose). A target tool pose goes to the arm as one
``reach_pose`` action (``Base.ExecuteAction``) with a translation speed limit, sent again only
when the target changes. The wrist camera is a separate :class:`~hw.interfaces.RGBDSource`
(:class:`hw.realsense.RealSenseCamera`).
"""

from __future__ import annotations

import collections
import collections.abc
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from dsr.rtmath import Array
from hw import HardwareUnavailable

__all__ = ["KinovaArm", "feedback_angles", "tool_pose_from_feedback"]


def _kortex() -> dict[str, Any]:
    for name in ("MutableMapping", "MutableSequence", "Mapping", "Sequence"):
        if not hasattr(collections, name):  # the shim Kinova's examples use on Python >= 3.10
            setattr(collections, name, getattr(collections.abc, name))
    try:
        from kortex_api.autogen.client_stubs.BaseClientRpc import BaseClient
        from kortex_api.autogen.client_stubs.BaseCyclicClientRpc import BaseCyclicClient
        from kortex_api.autogen.client_stubs.SessionManagerClientRpc import SessionManager
        from kortex_api.autogen.messages import Base_pb2, Session_pb2
        from kortex_api.RouterClient import RouterClient
        from kortex_api.TCPTransport import TCPTransport
    except ImportError as exc:
        raise HardwareUnavailable(
            "the Kinova arm needs kortex_api, which is not on PyPI: install the wheel Kinova "
            f"ships (pip install kortex_api-2.6.0.post3-py3-none-any.whl): {exc}"
        ) from None
    return {
        "BaseClient": BaseClient,
        "BaseCyclicClient": BaseCyclicClient,
        "SessionManager": SessionManager,
        "Session_pb2": Session_pb2,
        "Base_pb2": Base_pb2,
        "RouterClient": RouterClient,
        "TCPTransport": TCPTransport,
    }


def tool_pose_from_feedback(base: Any) -> Array:
    """A 4x4 (mm) from a feedback's ``base.tool_pose_{x,y,z}`` (m), ``theta_{x,y,z}`` (deg)."""
    m = np.eye(4)
    m[:3, :3] = Rotation.from_euler(
        "xyz",
        [base.tool_pose_theta_x, base.tool_pose_theta_y, base.tool_pose_theta_z],
        degrees=True,
    ).as_matrix()
    m[:3, 3] = np.array([base.tool_pose_x, base.tool_pose_y, base.tool_pose_z]) * 1000.0
    return m


def feedback_angles(m: Array) -> tuple[list[float], list[float]]:
    """A 4x4 (mm) -> (position m, extrinsic xyz angles deg): :func:`tool_pose_from_feedback`'s
    inverse, in the units of a ``reach_pose`` target."""
    pos = (np.asarray(m[:3, 3], float) / 1000.0).tolist()
    deg = Rotation.from_matrix(np.asarray(m[:3, :3], float)).as_euler("xyz", degrees=True)
    return pos, deg.tolist()


class KinovaArm:
    """A session with a Gen3 (TCP port 10000), opened by :meth:`start`: an
    :class:`~hw.interfaces.ArmDriver`."""

    PORT = 10000

    def __init__(
        self, ip: str = "192.168.1.10", username: str = "admin", password: str = "admin"
    ) -> None:
        self.ip, self.username, self.password = ip, username, password
        self._k: dict[str, Any] | None = None
        self._goal: tuple[float, ...] | None = None

    def start(self) -> None:
        k = self._k = _kortex()
        self.transport = k["TCPTransport"]()
        self.router = k["RouterClient"](self.transport, k["RouterClient"].basicErrorCallback)
        self.transport.connect(self.ip, self.PORT)
        info = k["Session_pb2"].CreateSessionInfo()
        info.username, info.password = self.username, self.password
        info.session_inactivity_timeout = 10000
        info.connection_inactivity_timeout = 2000
        self.sessions = k["SessionManager"](self.router)
        self.sessions.CreateSession(info)
        self.base = k["BaseClient"](self.router)
        self.cyclic = k["BaseCyclicClient"](self.router)

    def tool_pose(self) -> Array:
        return tool_pose_from_feedback(self.cyclic.RefreshFeedback().base)

    def move_towards(self, goal: Array, max_speed_mm_s: float, dt: float) -> None:
        """Send ``goal`` as a reach_pose action (once per new goal); the arm's own controller
        moves there at ``max_speed_mm_s``."""
        if self._k is None:
            raise HardwareUnavailable("the Kinova arm is not started")
        key = tuple(np.round(np.asarray(goal, float)[:3, :4], 3).ravel())
        if key == self._goal:
            return
        pos, deg = feedback_angles(goal)
        action = self._k["Base_pb2"].Action()
        action.name = "arm_target"
        target = action.reach_pose.target_pose
        target.x, target.y, target.z = pos
        target.theta_x, target.theta_y, target.theta_z = deg
        action.reach_pose.constraint.speed.translation = max_speed_mm_s / 1000.0
        self.base.ExecuteAction(action)
        self._goal = key

    def close(self) -> None:
        if self._k is None:
            return
        self._k = None
        try:
            self.sessions.CloseSession()
        finally:
            self.transport.disconnect()
