"""The arm-controller agent: the Kinova Gen3's gripper pose into the graph, the wrist RGB-D out.

Every step writes the RT edge ``arm_base -> gripper`` (the tool pose, SE(3) from the arm base,
CORTEX units) and, every ``camera_every`` steps, publishes an RGB-D frame of the wrist camera on
the camera node's stream (``rgb`` uint8 (h, w, 3), ``depth`` uint16 mm, as a RealSense z16,
and ``camera_world``, the camera's pose in the graph's root as the frame is taken). A
target tool pose written on the gripper node as ``arm_target`` (vec6: mm, rad) is passed to
the arm, moving at most ``max_speed_mm_s``; an unreachable one is refused once, logged.

While the current intention's plan is ``executing``, the arm carries its actions out instead
(:class:`agents.mission.executor.PlanExecutor`: motions at ``max_speed_mm_s``, the gripper at
``grip_speed_mm_s``), and ``arm_target`` waits. The gripper's opening, its object detection
and its two pads (``fingertip`` nodes under the gripper) are written whenever they change.

The arm is an :class:`~hw.interfaces.ArmDriver` and the camera an
:class:`~hw.interfaces.RGBDSource`, made by the ``driver``'s factory and used alike:

- ``driver = "sim"`` (the default, headless): :class:`sim.arm.SimulatedGen3` and
  :class:`sim.wrist_camera.SimulatedWristCamera`, which renders a truth world of its own with
  ``cubes`` tagged cubes settled at random (``seed``) under the top view, with the D415-like
  noise. The camera sits where the graph's RT tree puts it (tool pose * the hand-eye edge as
  it was at start), so a later corrupted hand-eye edge in the graph does not move the real
  camera, exactly as on the robot. ``truth_out``: a file the true cube poses go to (for tests
  and demos; the system never reads it). The gripper (:class:`sim.gripper.SimulatedGripper`)
  takes and lets go of the truth world's cubes, and the truth world's physics runs at the
  arm's rate. ``truth_script``: lines ``KIND OBJECT move DX DY`` or ``KIND OBJECT remove``,
  done in the truth world when an action of that kind on that object starts (a person moving
  or taking the cube the arm reaches for; each line once).
- ``driver = "kinova"``: :class:`hw.kinova.KinovaArm` (``ip``, ``username``, ``password``)
  and, with ``wrist_camera = "realsense"``, :class:`hw.realsense.RealSenseCamera`
  (``realsense_serial``), whose intrinsics are written on the camera node; the gripper is
  :class:`hw.kinova.KinovaGripper` (a Robotiq 2F-85 through the arm's session).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from agents.runtime import Agent
from dsr.rtmath import Array, euler_from_matrix, make_rt
from hw.interfaces import ArmDriver, GripperDriver, RGBDSource

__all__ = ["DRIVERS", "ArmControllerAgent", "ArmParams", "parse_script_line", "run_truth_script"]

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
    grip_speed_mm_s: float = 150.0
    # the simulated camera's world
    seed: int = 0
    cubes: int = 4
    truth_out: str | None = None
    truth_script: tuple[str, ...] = ()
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
        if self.max_speed_mm_s <= 0 or self.grip_speed_mm_s <= 0:
            raise ValueError("max_speed_mm_s and grip_speed_mm_s must be > 0")
        for line in self.truth_script:
            parse_script_line(line)
        if self.wrist_camera not in ("realsense", "none"):
            raise ValueError(
                f"wrist_camera must be 'realsense' or 'none', not {self.wrist_camera!r}"
            )


Devices = tuple[ArmDriver, RGBDSource | None, GripperDriver | None]


def parse_script_line(line: str) -> tuple[str, str, str, tuple[float, float]]:
    """A line of the simulated world's script: ``KIND OBJECT move DX DY`` (mm) or
    ``KIND OBJECT remove``, done in the truth world when an action of that kind on that
    object starts (a person moving or taking the cube the robot reaches for)."""
    words = str(line).split()
    if len(words) == 5 and words[2] == "move":
        try:
            return words[0], words[1], "move", (float(words[3]), float(words[4]))
        except ValueError:
            pass
    elif len(words) == 3 and words[2] == "remove":
        return words[0], words[1], "remove", (0.0, 0.0)
    raise ValueError(
        f"truth_script line {line!r}: 'KIND OBJECT move DX DY' or 'KIND OBJECT remove'"
    )


def run_truth_script(camera: Any, pending: list[str], kind: str, obj: str) -> list[str]:
    """Do the ``pending`` script lines for an action of ``kind`` on ``obj`` starting, in the
    simulated camera's truth world (nothing for another camera), and take them off
    ``pending`` (each line is done once); the lines done."""
    truth, bodies = getattr(camera, "truth", None), getattr(camera, "bodies", [])
    done: list[str] = []
    if truth is None:
        return done
    for line in list(pending):
        k, name, what, (dx, dy) = parse_script_line(line)
        index = name.removeprefix("cube_")
        if k != kind or name != obj or not index.isdigit() or int(index) >= len(bodies):
            continue
        body = bodies[int(index)]
        pose = truth.pose(body)
        if what == "move":
            pose[0, 3] += dx
            pose[1, 3] += dy
        else:  # taken away: far below the table, out of every view, held there
            pose[2, 3] = -5000.0
            truth.world.set_gravity_free(body, True)
        truth.world.teleport(body, pose)
        pending.remove(line)
        done.append(line)
    return done


def _simulated(agent: ArmControllerAgent) -> Devices:
    from sim.arm import SimulatedGen3
    from sim.gripper import SimulatedGripper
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

    def tool() -> Array:
        world: Array = g.rt.transform("root", p.arm_base) @ arm.tool_pose()
        return world

    def truth() -> Any:
        return None if camera.truth is None else (camera.truth, camera.bodies)

    return arm, camera, SimulatedGripper(truth, tool)


def _kinova(agent: ArmControllerAgent) -> Devices:
    from hw.kinova import KinovaArm, KinovaGripper
    from hw.realsense import RealSenseCamera

    p = agent.params
    camera = RealSenseCamera(p.realsense_serial) if p.wrist_camera == "realsense" else None
    arm = KinovaArm(p.ip, p.username, p.password)
    return arm, camera, KinovaGripper(arm)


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
        self.gripper: GripperDriver | None = None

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
        self._script_left = list(p.truth_script)
        self.writer: Any = None
        arm, rgbd, gripper = DRIVERS[p.driver](self)
        self.arm, self.rgbd, self.gripper = arm, rgbd, gripper
        arm.start()
        if gripper is not None:
            gripper.start()
        if rgbd is not None:
            rgbd.start()
            if rgbd.intrinsics != self.intr and isinstance(rgbd, SupportsCameraAttrs):
                self.g.update_node(p.camera, rgbd.camera_attrs())
            self.intr = rgbd.intrinsics
        from agents.mission.executor import PlanExecutor
        from dsr.zenoh.streams import StreamWriter

        self.executor = PlanExecutor(
            self.g,
            arm,
            gripper,
            gripper_node=p.gripper,
            speed_mm_s=p.max_speed_mm_s,
            grip_speed_mm_s=p.grip_speed_mm_s,
            on_action=self._script if p.truth_script else None,
        )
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

    def _script(self, action: Any) -> None:
        """The simulated world's script (``truth_script``) at the start of an action."""
        for line in run_truth_script(self.rgbd, self._script_left, action.kind, action.obj):
            log.info("%s: truth script: %s", self.name, line)

    def step(self) -> None:
        p = self.params
        if self.arm is None:
            return
        dt = 1.0 / self.rate_hz
        if not self.executor.step(dt):  # a plan being carried out has the arm
            self._follow_target()
        advance = getattr(self.gripper, "advance", None)
        if advance is not None:
            advance(dt)
        tool = self.arm.tool_pose()
        self.g.rt.insert_or_assign(
            p.arm_base, p.gripper, tool[:3, 3], euler_from_matrix(tool[:3, :3])
        )
        if self.steps % p.camera_every or self.rgbd is None:
            return
        camera_world = self.g.rt.world_pose(p.camera)  # where the frame is taken from
        frame = self.rgbd.frame()
        if frame is not None:
            self.writer.publish({"rgb": frame[0], "depth": frame[1], "camera_world": camera_world})

    def on_stop(self) -> None:
        if self.writer is not None:
            self.writer.close()
        if self.gripper is not None:
            self.gripper.close()
        if self.rgbd is not None:
            self.rgbd.close()
        if self.arm is not None:
            self.arm.close()
