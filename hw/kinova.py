"""Kinova Gen3 adapter through ``kortex_api`` (Kinova's wheel; not on PyPI).

Install the wheel Kinova ships (``pip install kortex_api-2.6.0.post3-py3-none-any.whl``); on
Python >= 3.10 it needs ``collections.MutableMapping`` / ``MutableSequence``, which this module
restores before importing it. The tool pose is read from ``BaseCyclicClient.RefreshFeedback()``
(metres and degrees; angles converted with scipy's extrinsic ``xyz``, as the reference does -
verify on the robot by feeding one known pose). The wrist camera is a RealSense (``camera``
param ``realsense``) or none.
"""

from __future__ import annotations

import collections
import collections.abc
from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from hw import HardwareUnavailable

__all__ = ["KinovaArm", "tool_pose_from_feedback"]

Array = np.ndarray[Any, Any]


def _kortex() -> dict[str, Any]:
    for name in ("MutableMapping", "MutableSequence", "Mapping", "Sequence"):
        if not hasattr(collections, name):  # the shim Kinova's examples use on Python >= 3.10
            setattr(collections, name, getattr(collections.abc, name))
    try:
        from kortex_api.autogen.client_stubs.BaseClientRpc import BaseClient
        from kortex_api.autogen.client_stubs.BaseCyclicClientRpc import BaseCyclicClient
        from kortex_api.autogen.client_stubs.SessionManagerClientRpc import SessionManager
        from kortex_api.autogen.messages import Session_pb2
        from kortex_api.RouterClient import RouterClient
        from kortex_api.TCPTransport import TCPTransport
    except ImportError as exc:
        raise HardwareUnavailable(
            "the Kinova arm needs kortex_api, which is not on PyPI: install the wheel Kinova "
            f"ships (pip install kortex_api-2.6.0.post3-py3-none-any.whl): {exc}") from None
    return {"BaseClient": BaseClient, "BaseCyclicClient": BaseCyclicClient,
            "SessionManager": SessionManager, "Session_pb2": Session_pb2,
            "RouterClient": RouterClient, "TCPTransport": TCPTransport}


def tool_pose_from_feedback(base: Any) -> Array:
    """A 4x4 (mm) from a feedback's ``base.tool_pose_{x,y,z}`` (m), ``theta_{x,y,z}`` (deg)."""
    m = np.eye(4)
    m[:3, :3] = Rotation.from_euler("xyz", [base.tool_pose_theta_x, base.tool_pose_theta_y,
                                            base.tool_pose_theta_z], degrees=True).as_matrix()
    m[:3, 3] = np.array([base.tool_pose_x, base.tool_pose_y, base.tool_pose_z]) * 1000.0
    return m


class KinovaArm:
    """A session with a Gen3 (TCP port 10000); the wrist camera optionally."""

    def __init__(self, ip: str = "192.168.1.10", username: str = "admin",
                 password: str = "admin", camera: str = "realsense") -> None:
        k = _kortex()
        self.transport = k["TCPTransport"]()
        self.router = k["RouterClient"](self.transport, k["RouterClient"].basicErrorCallback)
        self.transport.connect(ip, 10000)
        info = k["Session_pb2"].CreateSessionInfo()
        info.username, info.password = username, password
        info.session_inactivity_timeout = 10000
        info.connection_inactivity_timeout = 2000
        self.sessions = k["SessionManager"](self.router)
        self.sessions.CreateSession(info)
        self.base = k["BaseClient"](self.router)
        self.cyclic = k["BaseCyclicClient"](self.router)
        self.camera: Any = None
        if camera == "realsense":
            from hw.realsense import RealSenseCamera

            self.camera = RealSenseCamera()

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> KinovaArm:
        return cls(str(params.get("ip", "192.168.1.10")), str(params.get("username", "admin")),
                   str(params.get("password", "admin")), str(params.get("camera", "realsense")))

    def tool_pose(self) -> Array:
        return tool_pose_from_feedback(self.cyclic.RefreshFeedback().base)

    def camera_frame(self) -> tuple[Array, Array] | None:
        if self.camera is None:
            return None
        frame: tuple[Array, Array] | None = self.camera.frame()
        return frame

    def close(self) -> None:
        if self.camera is not None:
            self.camera.close()
        try:
            self.sessions.CloseSession()
        finally:
            self.transport.disconnect()
