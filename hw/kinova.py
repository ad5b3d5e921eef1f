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

__all__ = ["KinovaArm", "KinovaGripper", "feedback_angles", "tool_pose_from_feedback"]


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

    def kortex(self) -> dict[str, Any]:
        """The kortex_api classes of a started arm (HardwareUnavailable before start)."""
        if self._k is None:
            raise HardwareUnavailable("the Kinova arm is not started")
        return self._k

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


class KinovaGripper:
    """The Gen3's gripper (a Robotiq 2F-85, ``stroke_mm`` between open pads) through the arm's
    session: a :class:`~hw.interfaces.GripperDriver`. A target opening goes once as a
    ``GRIPPER_POSITION`` command (0 open .. 1 closed; the gripper moves at its own speed, so
    the speed asked for is not used); the opening is read back with
    ``GetMeasuredGripperMovement``. Closing fingers that stop short of their target (two
    readings alike, ``STALL`` apart at most) have met an object: :meth:`holds`."""

    STALL = 0.002  # (of the stroke)
    THERE = 0.01

    def __init__(self, arm: KinovaArm, stroke_mm: float = 85.0) -> None:
        if stroke_mm <= 0:
            raise ValueError("stroke_mm must be > 0")
        self.arm, self.stroke = arm, stroke_mm
        self._sent: float | None = None
        self._last: float | None = None
        self._holding = False

    def start(self) -> None:
        """Nothing of its own: the arm's session carries the gripper's commands."""

    def _closed(self) -> float:
        pb = self.arm.kortex()["Base_pb2"]
        req = pb.GripperRequest()
        req.mode = pb.GRIPPER_POSITION
        measure = self.arm.base.GetMeasuredGripperMovement(req)
        return float(measure.finger[0].value) if len(measure.finger) else 0.0

    def opening_mm(self) -> float:
        return self.stroke * (1.0 - self._closed())

    def holds(self) -> bool:
        return self._holding

    def step_towards(self, width_mm: float, speed_mm_s: float, dt: float) -> bool:
        if not 0 <= width_mm <= self.stroke:
            raise ValueError(f"the opening must be 0..{self.stroke:g} mm, not {width_mm:g}")
        target = round(1.0 - width_mm / self.stroke, 4)
        if target != self._sent:
            pb = self.arm.kortex()["Base_pb2"]
            cmd = pb.GripperCommand()
            cmd.mode = pb.GRIPPER_POSITION
            finger = cmd.gripper.finger.add()
            finger.finger_identifier = 1
            finger.value = target
            self.arm.base.SendGripperCommand(cmd)
            self._sent, self._last, self._holding = target, None, False
        now = self._closed()
        if abs(now - target) <= self.THERE:
            self._holding = False
            return True
        stalled = self._last is not None and abs(now - self._last) <= self.STALL
        self._last = now
        if stalled and now < target:  # closing, stopped short: on an object
            self._holding = True
            return True
        return False

    def close(self) -> None:
        """Nothing of its own (the fingers stay as they are; the arm closes the session)."""
