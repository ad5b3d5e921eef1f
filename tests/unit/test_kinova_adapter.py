"""The Kinova adapter against a fake of the kortex_api surface it uses (Kinova's wheel is not
on the registry): the session it opens, the feedback it reads, the actions it sends."""

from __future__ import annotations

import sys
import types
from typing import Any

import numpy as np
import pytest

from dsr.rtmath import make_rt
from hw.interfaces import ArmDriver, GripperDriver
from hw.kinova import KinovaArm, KinovaGripper, feedback_angles, tool_pose_from_feedback


class Kortex:
    """What the fake modules record."""

    def __init__(self) -> None:
        self.calls: list[tuple[Any, ...]] = []
        self.actions: list[Any] = []
        self.gripper: list[float] = []  # the positions commanded (0 open .. 1 closed)
        self.closed = 0.0  # where the fingers are
        self.stops_at: float | None = None  # an object between the fingers
        self.feedback = types.SimpleNamespace(
            tool_pose_x=0.33,
            tool_pose_y=-0.02,
            tool_pose_z=0.5,
            tool_pose_theta_x=180.0,
            tool_pose_theta_y=0.0,
            tool_pose_theta_z=90.0,
        )

    def command(self, cmd: Any) -> None:
        assert cmd.mode == "position" and cmd.gripper.finger[0].finger_identifier == 1
        self.gripper.append(cmd.gripper.finger[0].value)

    def measure(self, req: Any) -> Any:
        assert req.mode == "position"
        if self.gripper:  # the fingers move 0.25 of the stroke per reading towards the target
            goal = self.gripper[-1]
            if self.stops_at is not None and goal > self.stops_at:
                goal = self.stops_at
            self.closed += max(-0.25, min(0.25, goal - self.closed))
        return types.SimpleNamespace(finger=[types.SimpleNamespace(value=self.closed)])


class Fingers(list[Any]):
    def add(self) -> Any:
        self.append(types.SimpleNamespace(finger_identifier=0, value=0.0))
        return self[-1]


def gripper_command() -> Any:
    return types.SimpleNamespace(mode=None, gripper=types.SimpleNamespace(finger=Fingers()))


def _fake_modules(k: Kortex) -> dict[str, types.ModuleType]:
    class TCPTransport:
        def connect(self, ip: str, port: int) -> None:
            k.calls.append(("connect", ip, port))

        def disconnect(self) -> None:
            k.calls.append(("disconnect",))

    class RouterClient:
        @staticmethod
        def basicErrorCallback(exc: Exception) -> None:
            raise exc

        def __init__(self, transport: Any, callback: Any) -> None:
            self.transport = transport

    class SessionManager:
        def __init__(self, router: Any) -> None:
            pass

        def CreateSession(self, info: Any) -> None:
            k.calls.append(("session", info.username, info.password))

        def CloseSession(self) -> None:
            k.calls.append(("close_session",))

    class BaseClient:
        def __init__(self, router: Any) -> None:
            self.SendGripperCommand = k.command
            self.GetMeasuredGripperMovement = k.measure

        def ExecuteAction(self, action: Any) -> None:
            k.actions.append(action)

    class BaseCyclicClient:
        def __init__(self, router: Any) -> None:
            pass

        def RefreshFeedback(self) -> Any:
            return types.SimpleNamespace(base=k.feedback)

    def action() -> Any:
        pose = types.SimpleNamespace(x=0.0, y=0.0, z=0.0, theta_x=0.0, theta_y=0.0, theta_z=0.0)
        speed = types.SimpleNamespace(translation=0.0, orientation=0.0)
        return types.SimpleNamespace(
            name="",
            reach_pose=types.SimpleNamespace(
                target_pose=pose, constraint=types.SimpleNamespace(speed=speed)
            ),
        )

    def module(name: str, **attrs: Any) -> types.ModuleType:
        m = types.ModuleType(name)
        m.__dict__.update(attrs)
        return m

    return {
        "kortex_api": module("kortex_api"),
        "kortex_api.autogen": module("kortex_api.autogen"),
        "kortex_api.autogen.client_stubs": module("kortex_api.autogen.client_stubs"),
        "kortex_api.autogen.client_stubs.BaseClientRpc": module("b", BaseClient=BaseClient),
        "kortex_api.autogen.client_stubs.BaseCyclicClientRpc": module(
            "c", BaseCyclicClient=BaseCyclicClient
        ),
        "kortex_api.autogen.client_stubs.SessionManagerClientRpc": module(
            "s", SessionManager=SessionManager
        ),
        "kortex_api.autogen.messages": module("kortex_api.autogen.messages"),
        "kortex_api.autogen.messages.Session_pb2": module(
            "p", CreateSessionInfo=lambda: types.SimpleNamespace()
        ),
        "kortex_api.autogen.messages.Base_pb2": module(
            "a",
            Action=action,
            GRIPPER_POSITION="position",
            GripperRequest=lambda: types.SimpleNamespace(mode=None),
            GripperCommand=gripper_command,
        ),
        "kortex_api.RouterClient": module("r", RouterClient=RouterClient),
        "kortex_api.TCPTransport": module("t", TCPTransport=TCPTransport),
    }


@pytest.fixture
def kortex(monkeypatch: pytest.MonkeyPatch) -> Kortex:
    k = Kortex()
    for name, mod in _fake_modules(k).items():
        monkeypatch.setitem(sys.modules, name, mod)
    return k


def test_start_opens_a_session_and_close_ends_it(kortex: Kortex) -> None:
    arm = KinovaArm("10.0.0.5", "operator", "secret")
    assert isinstance(arm, ArmDriver)
    assert kortex.calls == []  # nothing happens before start()
    arm.start()
    assert kortex.calls == [("connect", "10.0.0.5", 10000), ("session", "operator", "secret")]
    arm.close()
    arm.close()  # idempotent
    assert kortex.calls[2:] == [("close_session",), ("disconnect",)]


def test_the_tool_pose_comes_from_the_cyclic_feedback(kortex: Kortex) -> None:
    arm = KinovaArm()
    arm.start()
    np.testing.assert_allclose(arm.tool_pose(), tool_pose_from_feedback(kortex.feedback))
    np.testing.assert_allclose(arm.tool_pose()[:3, 3], [330.0, -20.0, 500.0])


def test_a_target_goes_once_as_a_reach_pose_action_in_metres_and_degrees(kortex: Kortex) -> None:
    arm = KinovaArm()
    arm.start()
    goal = make_rt([300.0, 50.0, 400.0], [np.pi, 0.2, np.pi / 2])
    arm.move_towards(goal, 80.0, 0.1)
    arm.move_towards(goal, 80.0, 0.1)  # the same target: not sent again
    assert len(kortex.actions) == 1
    a = kortex.actions[0]
    p = a.reach_pose.target_pose
    np.testing.assert_allclose([p.x, p.y, p.z], [0.3, 0.05, 0.4])
    assert a.reach_pose.constraint.speed.translation == pytest.approx(0.08)
    back = tool_pose_from_feedback(
        types.SimpleNamespace(
            tool_pose_x=p.x,
            tool_pose_y=p.y,
            tool_pose_z=p.z,
            tool_pose_theta_x=p.theta_x,
            tool_pose_theta_y=p.theta_y,
            tool_pose_theta_z=p.theta_z,
        )
    )
    np.testing.assert_allclose(back, goal, atol=1e-9)
    arm.move_towards(make_rt([310.0, 50.0, 400.0], [np.pi, 0.2, np.pi / 2]), 80.0, 0.1)
    assert len(kortex.actions) == 2


def test_feedback_angles_invert_the_feedback_conversion() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        m = make_rt(rng.uniform(-500, 500, 3), rng.uniform(-3, 3, 3))
        pos, deg = feedback_angles(m)
        back = tool_pose_from_feedback(
            types.SimpleNamespace(
                tool_pose_x=pos[0],
                tool_pose_y=pos[1],
                tool_pose_z=pos[2],
                tool_pose_theta_x=deg[0],
                tool_pose_theta_y=deg[1],
                tool_pose_theta_z=deg[2],
            )
        )
        np.testing.assert_allclose(back, m, atol=1e-9)


def test_the_gripper_goes_to_an_opening_once_and_says_when_it_stops_on_an_object(
    kortex: Kortex,
) -> None:
    arm = KinovaArm()
    grip = KinovaGripper(arm)
    assert isinstance(grip, GripperDriver)
    arm.start()
    grip.start()
    assert grip.opening_mm() == pytest.approx(85.0)
    steps = 0
    while not grip.step_towards(0.0, 150.0, 0.05):  # close on nothing: all the way
        steps += 1
        assert steps < 10
    assert kortex.gripper == [1.0] and not grip.holds()
    assert grip.opening_mm() == pytest.approx(0.0)
    while not grip.step_towards(85.0, 150.0, 0.05):  # open
        pass
    kortex.stops_at = 0.5  # a 42.5 mm object between the pads
    while not grip.step_towards(0.0, 150.0, 0.05):
        pass
    assert grip.holds() and grip.opening_mm() == pytest.approx(42.5)
    assert kortex.gripper == [1.0, 0.0, 1.0]  # each target sent once
    with pytest.raises(ValueError, match=r"0\.\.85"):
        grip.step_towards(90.0, 150.0, 0.05)
    arm.close()
    with pytest.raises(Exception, match="not started"):
        grip.step_towards(10.0, 150.0, 0.05)
