"""The simulated Gen3 as an :class:`~hw.interfaces.ArmDriver`: joint state, FK and IK of
:class:`sim.kinova.KinovaGen3`, moving towards a target at a bounded speed."""

from __future__ import annotations

from typing import Any

import numpy as np

from dsr.rtmath import Array

__all__ = ["SimulatedGen3"]


class SimulatedGen3:
    """Starts at the tool pose ``initial`` (4x4, mm); kinematics only."""

    def __init__(self, initial: Array) -> None:
        self.initial = np.asarray(initial, float)
        self.kin: Any = None
        self.q: Array | None = None

    def start(self) -> None:
        from sim.kinova import KinovaGen3

        self.kin = KinovaGen3()
        self.q = self.kin.ik(self.initial)

    def tool_pose(self) -> Array:
        pose: Array = self.kin.tool_pose(self.q)
        return pose

    def move_towards(self, goal: Array, max_speed_mm_s: float, dt: float) -> None:
        """One step towards ``goal``: the position by at most ``max_speed_mm_s * dt``, the
        orientation at once; ValueError (and no move) if IK cannot reach it."""
        goal = np.array(goal, float)
        now = self.tool_pose()
        step = goal[:3, 3] - now[:3, 3]
        dist = float(np.linalg.norm(step))
        limit = max_speed_mm_s * dt
        if dist > limit:  # move the position in steps, keep the goal's orientation
            goal[:3, 3] = now[:3, 3] + step * (limit / dist)
        if dist > 1e-3 or not np.allclose(now[:3, :3], goal[:3, :3], atol=1e-6):
            self.q = self.kin.ik(goal)

    def close(self) -> None:
        if self.kin is not None:
            self.kin.close()
            self.kin = None
