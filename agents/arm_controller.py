"""The arm-controller agent: the Kinova Gen3's gripper pose into the graph, the wrist RGB-D out.

Every step writes the RT edge ``arm_base -> gripper`` (the tool pose, SE(3) from the arm base,
CORTEX units) and, every ``camera_every`` steps, publishes an RGB-D frame of the wrist camera on
the camera node's stream (``rgb`` uint8 (h, w, 3), ``depth`` uint16 mm, as a RealSense z16). A
target tool pose written on the gripper node as ``arm_target`` (vec6: mm, rad) is passed to
the arm, moving at most ``max_speed_mm_s``; an unreachable one is refused once, logged.

The arm is an :class:`~hw.interfaces.ArmDriver` and the camera an
:class:`~hw.interfaces.RGBDSource`, made by the ``driver``'s factory and used alike:

- ``driver = "sim"`` (the default, headless): :class:`sim.arm.SimulatedGen3` and
  :class:`sim.wrist_camera.SimulatedWristCamera`, which renders a truth world of its own with
  ``cubes`` tagged cubes settled at random (``seed``) under the top view, with the D415-like
  noise. The camera sits where the graph's RT tree puts it (tool pose * the hand-eye edge as
  it was at start), so a later corrupted hand-eye edge in the graph does not move the real
  camera, exactly as on the robot. ``truth_out``: a file the true cube poses go to (for tests
  and demos; the system never reads it).
- ``driver = "kinova"``: :class:`hw.kinova.KinovaArm` (``ip``, ``username``, ``password``)
  and, with ``wrist_camera = "realsense"``, :class:`hw.realsense.RealSenseCamera`
  (``realsense_serial``), whose intrinsics are written on the camera node.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from agents.runtime import Agent
from dsr.rtmath import Array, euler_from_matrix, make_rt
from hw.interfaces import ArmDriver, RGBDSource

__all__ = ["DRIVERS", "ArmControllerAgent", "ArmParams"]

log = logging.getLogger("agents.arm_controller")


@runtime_checkable
class SupportsCameraAttrs(Protocol):
    def camera_attrs(self) -> dict[str, float]: ...


@dataclass(frozen=True)
class ArmParams:
    arm_base: str = "arm_base"
    gripper: str = "gripper"
    camera: str = "camera"
    driver: str = "sim"
    camera_every: int = 1
    max_speed_mm_s: float = 100.0
    # the simulated camera's world
    seed: int = 0
    cubes: int = 4
    truth_out: str | None = None
    # the real arm and camera
    ip: str = "192.168.1.10"
    username: str = "admin"
    password: str = "admin"
    wrist_camera: str = "realsense"
    realsense_serial: str | None = None

    def __post_init__(self) -> None:
        if self.driver not in DRIVERS:
            raise ValueError(f"driver must be one of {sorted(DRIVERS)}, not {self.driver!r}")
        if self.camera_every < 1:
            raise ValueError("camera_every must be >= 1")
        if self.max_speed_mm_s <= 0:
            raise ValueError("max_speed_mm_s must be > 0")
        if self.wrist_camera not in ("realsense", "none"):
            raise ValueError(
                f"wrist_camera must be 'realsense' or 'none', not {self.wrist_camera!r}"
            )


Devices = tuple[ArmDriver, RGBDSource | None]


def _simulated(agent: ArmControllerAgent) -> Devices:
    from sim.arm import SimulatedGen3
    from sim.wrist_camera import SimulatedWristCamera

    g, p = agent.g, agent.params
    arm = SimulatedGen3(g.rt.transform(p.arm_base, p.gripper))
    # where the camera really is on the wrist: a later change of the graph's hand-eye edge
    # (a corrupted calibration) is a belief, it does not move the camera
    hand_eye = g.rt.transform(p.gripper, p.camera)

    def pose() -> Array:
        world: Array = g.rt.transform("root", p.arm_base) @ arm.tool_pose() @ hand_eye
        return world

    camera = SimulatedWristCamera(
        agent.intr, pose, cubes=p.cubes, seed=p.seed, truth_out=p.truth_out
    )
    return arm, camera


def _kinova(agent: ArmControllerAgent) -> Devices:
    from hw.kinova import KinovaArm
    from hw.realsense import RealSenseCamera

    p = agent.params
    camera = RealSenseCamera(p.realsense_serial) if p.wrist_camera == "realsense" else None
    return KinovaArm(p.ip, p.username, p.password), camera


DRIVERS: dict[str, Callable[[ArmControllerAgent], Devices]] = {"sim": _simulated, "kinova": _kinova}


class ArmControllerAgent(Agent):
    """Writes the gripper pose and publishes the wrist camera's RGB-D stream."""

    kind = "arm-controller"
    default_rate_hz = 10.0
    Params = ArmParams
    params: ArmParams

    def __init__(self, config: dict[str, Any], **kw: Any) -> None:
        super().__init__(config, **kw)
        self.arm: ArmDriver | None = None
        self.rgbd: RGBDSource | None = None

    def on_start(self) -> None:
        from agents.perception.scene import camera_intrinsics

        p = self.params
        for node in (p.arm_base, p.gripper, p.camera):
            if not self.g.has_node(node):
                raise ValueError(
                    f"the graph has no {node!r} node: load a world with the arm "
                    "(cortex graph load, or --set seed_world=kinova_table)"
                )
        self.intr = camera_intrinsics(self.g, p.camera)
        self._refused: tuple[float, ...] | None = None
        self.writer: Any = None
        arm, rgbd = DRIVERS[p.driver](self)
        self.arm, self.rgbd = arm, rgbd
        arm.start()
        if rgbd is not None:
            rgbd.start()
            if rgbd.intrinsics != self.intr and isinstance(rgbd, SupportsCameraAttrs):
                self.g.update_node(p.camera, rgbd.camera_attrs())
            self.intr = rgbd.intrinsics
        from dsr.zenoh.streams import StreamWriter

        self.writer = StreamWriter(
            self._session,
            self.g,
            p.camera,
            "rgbd",
            meta={"cam_rgb_cx": self.intr.cx, "cam_rgb_cy": self.intr.cy},
        )

    def _follow_target(self) -> None:
        target = self.g.get_attr(self.params.gripper, "arm_target", None)
        if target is None:
            return
        key = tuple(round(float(v), 3) for v in np.asarray(target, float))
        if key == self._refused:
            return
        goal = make_rt(np.asarray(target[:3], float), np.asarray(target[3:6], float))
        if self.arm is None:
            return
        try:
            self.arm.move_towards(goal, self.params.max_speed_mm_s, 1.0 / self.rate_hz)
        except ValueError as exc:  # unreachable: say so once, stay where we are
            self._refused = key
            log.warning("%s: arm_target %s refused: %s", self.name, list(key), exc)

    def step(self) -> None:
        p = self.params
        if self.arm is None:
            return
        self._follow_target()
        tool = self.arm.tool_pose()
        self.g.rt.insert_or_assign(
            p.arm_base, p.gripper, tool[:3, 3], euler_from_matrix(tool[:3, :3])
        )
        if self.steps % p.camera_every or self.rgbd is None:
            return
        frame = self.rgbd.frame()
        if frame is not None:
            self.writer.publish({"rgb": frame[0], "depth": frame[1]})

    def on_stop(self) -> None:
        if self.writer is not None:
            self.writer.close()
        if self.rgbd is not None:
            self.rgbd.close()
        if self.arm is not None:
            self.arm.close()
