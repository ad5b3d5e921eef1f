"""The arm's side of a plan: the arm controller carries out the current action.

While the intention's plan is ``executing``, each step takes the first action not done
(:func:`~agents.mission.plan.current_action`), marks it ``running``, and drives the arm or the
gripper one step towards it: a motion moves the tool towards ``action_target`` (the arm's own
speed limit, IK within its joint limits), a gripper action moves the fingers towards
``action_width``. The action is ``done`` when the tool is there (or the fingers are, or stopped
on an object), ``failed`` with a reason when the pose is out of reach, there is no gripper, or
a grasp closed on nothing.

The gripper's state goes into the graph on every step, so that the other agents see what the
gripper does: ``gripper_width`` and ``gripper_holding`` on the gripper node, and its two finger
pads as ``fingertip`` nodes hanging from the gripper by RT edges (the simulation handler's
grasping mechanism takes an object the pads pinch, as it does for a hand's fingertips). The
pads' noise is the encoders' (``noise_sigma_mm``) and they are not smoothed
(``smoothing_ema`` 1).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from agents.mission.plan import MOTION_KINDS, Action, current_action, plan_actions, set_status
from agents.mission.planner import INTENTION
from dsr import Graph, NodeNotFound
from dsr.rtmath import Array
from hw.interfaces import ArmDriver, GripperDriver

__all__ = ["FINGERS", "PlanExecutor"]

FINGERS = ("gripper_pad_left", "gripper_pad_right")
PAD_RADIUS_MM = 15.0  # the simulator's fingertip sphere
GRIP_MM = 6.0
"""How far into a held object's faces the pads are written: the belief's share of the
object's position error along the closing axis that a pinch still tolerates."""
REACHED_MM = 0.5
REACHED_RAD = 0.005


def _reached(now: Array, goal: Array) -> bool:
    if float(np.linalg.norm(now[:3, 3] - goal[:3, 3])) > REACHED_MM:
        return False
    c = (np.trace(now[:3, :3].T @ goal[:3, :3]) - 1) / 2
    return float(np.arccos(np.clip(c, -1.0, 1.0))) <= REACHED_RAD


class PlanExecutor:
    """Runs the plan's arm and gripper actions; :meth:`step` once per control step."""

    def __init__(
        self,
        g: Graph,
        arm: ArmDriver,
        gripper: GripperDriver | None,
        *,
        gripper_node: str = "gripper",
        speed_mm_s: float = 100.0,
        grip_speed_mm_s: float = 150.0,
        on_action: Callable[[Action], object] | None = None,
    ) -> None:
        self.g, self.arm, self.gripper = g, arm, gripper
        self.node = gripper_node
        self.speed, self.grip_speed = speed_mm_s, grip_speed_mm_s
        self.on_action = on_action
        self._written: tuple[float, bool] | None = None

    def step(self, dt: float) -> bool:
        """One step of the current plan; False when no plan is being executed (the arm is
        then free for other targets)."""
        g = self.g
        node = g.find_node(INTENTION)
        if node is None or node.get("plan_state") != "executing":
            self.write_gripper()
            return False
        cur = current_action(plan_actions(g, INTENTION))
        if cur is not None and cur.status != "failed":
            self._run(cur, dt)
        self.write_gripper()
        return True

    def _run(self, a: Action, dt: float) -> None:
        try:
            if a.status == "pending":
                set_status(self.g, a.id, "running")
                if self.on_action is not None:
                    self.on_action(a)
            try:
                done = self._drive(a, dt)
            except ValueError as exc:
                set_status(self.g, a.id, "failed", str(exc))
                return
            if done:
                set_status(self.g, a.id, "done")
        except NodeNotFound:  # the planner replaced the plan meanwhile: the next step reads it
            return

    def _drive(self, a: Action, dt: float) -> bool:
        if a.kind in MOTION_KINDS:
            if a.target is None:
                raise ValueError("the action has no target pose")
            self.arm.move_towards(a.target, self.speed, dt)
            return _reached(self.arm.tool_pose(), a.target)
        if self.gripper is None:
            raise ValueError("this arm controller has no gripper driver")
        if a.width is None:
            raise ValueError("the action has no width")
        done = self.gripper.step_towards(a.width, self.grip_speed, dt)
        if done and a.kind == "close" and not self.gripper.holds():
            raise ValueError(f"the grasp closed on nothing: {a.obj} is not between the fingers")
        return done

    def write_gripper(self) -> None:
        """The gripper's opening and object detection, and its pads under the gripper."""
        if self.gripper is None:
            return
        g, width, holds = self.g, self.gripper.opening_mm(), self.gripper.holds()
        if self._written == (round(width, 2), holds):
            return
        with g.batch():
            g.update_node(
                self.node,
                {
                    "gripper_width": float(width),
                    "gripper_holding": bool(holds),
                    "noise_sigma_mm": 0.5,
                    "smoothing_ema": 1.0,
                },
            )
            x = width / 2 + PAD_RADIUS_MM - (GRIP_MM if holds else 0.0)
            for name, sign in zip(FINGERS, (-1.0, 1.0), strict=True):
                if not g.has_node(name):
                    g.insert_node("fingertip", name, {"fingertip_radius": PAD_RADIUS_MM})
                g.rt.insert_or_assign(self.node, name, [sign * x, 0.0, 0.0], [0.0, 0.0, 0.0])
        self._written = (round(width, 2), holds)
