"""The arm-controller agent: the Kinova Gen3's gripper pose into the graph, the wrist RGB-D out.

Every step writes the RT edge ``arm_base -> gripper`` (the tool pose, SE(3) from the arm base,
CORTEX units) and, every ``camera_every`` steps, publishes an RGB-D frame of the wrist camera on
the camera node's stream (``rgb`` uint8 (h, w, 3), ``depth`` uint16 mm, as a RealSense z16).

Headless (``driver = "sim"``, the default) the arm is :class:`sim.kinova.KinovaGen3` and the
camera renders a truth world of its own: ``cubes`` tagged cubes (tag ids 0..n-1) settled at
random (``seed``) in a 20 x 14 cm area under the top view, with the D415-like noise. The camera
sits where the graph's RT tree puts it (tool pose * hand-eye edge), so a corrupted hand-eye
edge in the graph does not move the real camera, exactly as on the robot. A target tool pose
written on the gripper node as ``arm_target`` (vec6: mm, rad) is reached by IK, moving at most
``max_speed_mm_s``. ``truth_out``: a file the sim writes the true cube poses to (for tests and
demos; the system never reads it). ``driver = "kinova"`` uses :mod:`hw.kinova`.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from agents.runtime import Agent
from dsr.rtmath import euler_from_matrix, make_rt

__all__ = ["ArmControllerAgent"]

Array = np.ndarray[Any, Any]
log = logging.getLogger("agents.arm_controller")


class ArmControllerAgent(Agent):
    """Writes the gripper pose and publishes the wrist camera's RGB-D stream."""

    kind = "arm-controller"
    default_rate_hz = 10.0

    def on_start(self) -> None:
        from agents.scene_estimator import camera_intrinsics

        self.base = str(self.params.get("arm_base", "arm_base"))
        self.gripper = str(self.params.get("gripper", "gripper"))
        self.camera = str(self.params.get("camera", "camera"))
        for node in (self.base, self.gripper, self.camera):
            if not self.g.has_node(node):
                raise ValueError(f"the graph has no {node!r} node: load a world with the arm "
                                 "(cortex graph load, or --set seed_world=kinova_table)")
        driver = str(self.params.get("driver", "sim"))
        if driver not in ("sim", "kinova"):
            raise ValueError(f"driver must be 'sim' or 'kinova', not {driver!r}")
        self.camera_every = max(1, int(self.params.get("camera_every", 1)))
        self.max_speed = float(self.params.get("max_speed_mm_s", 100.0))
        self.intr = camera_intrinsics(self.g, self.camera)
        self.rng = np.random.default_rng(int(self.params.get("seed", 0)))
        self.arm: Any = None
        self._refused: tuple[float, ...] | None = None
        self.truth: Any = None
        self.writer: Any = None
        if driver == "kinova":
            from hw.kinova import KinovaArm

            self.arm = KinovaArm.from_params(self.params)
        else:
            self._start_sim()
        from dsr.zenoh.streams import StreamWriter

        self.writer = StreamWriter(self._session, self.g, self.camera, "rgbd",
                                   meta={"cam_rgb_cx": self.intr.cx, "cam_rgb_cy": self.intr.cy})

    def _start_sim(self) -> None:
        from sim.experiments.imaging import random_layout
        from sim.kinova import KinovaGen3
        from sim.sensor_noise import D415Noise
        from sim.truth import TruthWorld

        self.arm = KinovaGen3()
        self.q = self.arm.ik(self.g.rt.transform(self.base, self.gripper))
        # where the camera really is on the wrist: a later change of the graph's hand-eye edge
        # (a corrupted calibration) is a belief, it does not move the camera
        self.hand_eye = self.g.rt.transform(self.gripper, self.camera)
        self.truth = TruthWorld(friction=float(self.rng.uniform(0.45, 0.65)))
        self.noise = D415Noise().trial(self.rng)
        n = int(self.params.get("cubes", 4))
        if not 0 <= n <= 16:
            raise ValueError("cubes must be 0..16")
        self.bodies = [self.truth.add_cube(i, pose)
                       for i, pose in enumerate(random_layout(self.rng, n))]
        self.truth.settle(1.0)
        out = self.params.get("truth_out")
        if out:
            Path(str(out)).write_text(json.dumps(
                {f"cube_{i}": self.truth.pose(b).round(3).tolist()
                 for i, b in enumerate(self.bodies)}))

    def _follow_target(self) -> None:
        target = self.g.get_attr(self.gripper, "arm_target", None)
        if target is None:
            return
        key = tuple(round(float(v), 3) for v in np.asarray(target, float))
        if key == self._refused:
            return
        goal = make_rt(np.asarray(target[:3], float), np.asarray(target[3:6], float))
        now = self.arm.tool_pose(self.q)
        step = goal[:3, 3] - now[:3, 3]
        dist = float(np.linalg.norm(step))
        limit = self.max_speed / self.rate_hz
        if dist > limit:  # move the position in steps, keep the goal's orientation
            goal[:3, 3] = now[:3, 3] + step * (limit / dist)
        if dist > 1e-3 or not np.allclose(now[:3, :3], goal[:3, :3], atol=1e-6):
            try:
                self.q = self.arm.ik(goal)
            except ValueError as exc:  # unreachable: say so once, stay where we are
                self._refused = key
                log.warning("%s: arm_target %s refused: %s", self.name, list(key), exc)

    def step(self) -> None:
        if self.truth is None:  # the real arm
            tool = self.arm.tool_pose()
        else:
            self._follow_target()
            tool = self.arm.tool_pose(self.q)
        self.g.rt.insert_or_assign(self.base, self.gripper, tool[:3, 3],
                                   euler_from_matrix(tool[:3, :3]))
        if self.steps % self.camera_every:
            return
        if self.truth is None:
            frame = self.arm.camera_frame()
            if frame is None:
                return
            rgb, depth = frame
        else:
            cam = self.g.rt.transform("root", self.base) @ tool @ self.hand_eye
            f = self.truth.render(cam, self.intr, self.noise, self.rng)
            rgb = f.rgb
            depth = np.clip(np.rint(f.depth * 1000.0), 0, 65535).astype(np.uint16)
        self.writer.publish({"rgb": rgb, "depth": depth})

    def on_stop(self) -> None:
        if self.writer is not None:
            self.writer.close()
        if self.truth is not None:
            self.truth.close()
        if self.arm is not None:
            self.arm.close()
