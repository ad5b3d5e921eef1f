"""The simulated parallel gripper: its fingers act on the truth world's cubes.

Closing, the fingers (pads ``OPEN_MM`` apart when open, moving symmetrically) stop on a body
between them: one whose centre lies in the pads' plane (within the pad half-width and height
of the tool's x axis) and whose extent along the closing axis the pads reach. Like a real
self-centring gripper, the object is then squared up and centred between the pads, and held: a
fixed constraint of the truth world keeps it at its pose in the hand while the tool moves
(:meth:`advance` moves the target and steps the truth world's physics). Opening lets it go:
gravity and contacts take over. The arm itself is not a body of the truth world (kinematics
only), so open fingers pass through what they do not hold.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from dsr.rtmath import Array, invert
from sim.truth import TruthWorld

__all__ = ["SimulatedGripper"]

PAD_HALF_MM = 12.0  # half the pads' width (across the closing axis)
PAD_HEIGHT_MM = 25.0  # how far from the tool centre along its axis the pads reach


class SimulatedGripper:
    """``truth``: the world (and the bodies it may grasp) once it exists; ``tool``: the
    tool's pose in that world (4x4, mm) now."""

    def __init__(
        self,
        truth: Callable[[], tuple[TruthWorld, Sequence[int]] | None],
        tool: Callable[[], Array],
        open_mm: float = 85.0,
        half_extent_mm: float = 20.0,
    ) -> None:
        self._truth, self._tool = truth, tool
        self.open_mm = open_mm
        self.width = open_mm
        self.half = half_extent_mm
        self.held: tuple[int, int, Array] | None = None  # body, constraint, pose in the hand

    def start(self) -> None:
        self.width = self.open_mm

    def opening_mm(self) -> float:
        return self.width

    def holds(self) -> bool:
        return self.held is not None

    def _between(self, tool: Array, world: TruthWorld, bodies: Sequence[int]) -> tuple[int, Array]:
        """The body between the pads nearest the tool centre, and its pose in the tool frame."""
        inv = invert(tool)
        best: tuple[float, int, Array] | None = None
        for b in bodies:
            rel = inv @ world.pose(b)
            x, y, z = rel[:3, 3]
            if abs(y) > PAD_HALF_MM or abs(z) > PAD_HEIGHT_MM or abs(x) > self.width / 2:
                continue
            if best is None or abs(x) < best[0]:
                best = (abs(x), b, rel)
        if best is None:
            raise LookupError
        return best[1], best[2]

    def step_towards(self, width_mm: float, speed_mm_s: float, dt: float) -> bool:
        if not 0 <= width_mm <= self.open_mm or speed_mm_s <= 0 or dt <= 0:
            raise ValueError(f"need 0 <= width <= {self.open_mm:g} mm, speed > 0 and dt > 0")
        if width_mm >= self.width:  # opening: whatever is held is let go at once
            self._let_go()
            self.width = min(width_mm, self.width + speed_mm_s * dt)
            return self.width >= width_mm
        if self.held is not None:
            return True
        new = max(width_mm, self.width - speed_mm_s * dt)
        got = self._truth()
        if got is not None and new <= 2 * self.half:
            world, bodies = got
            tool = self._tool()
            try:
                body, rel = self._between(tool, world, bodies)
            except LookupError:
                pass
            else:
                self.width = 2 * self.half
                self._take(world, tool, body, rel)
                return True
        self.width = new
        return self.width <= width_mm

    def _take(self, world: TruthWorld, tool: Array, body: int, rel: Array) -> None:
        """Centre and square the body between the pads, and hold it there."""
        # the object's nearest face to the closing axis: turn its yaw in the hand to it
        yaw = math.atan2(rel[1, 0], rel[0, 0])
        yaw -= round(yaw / (math.pi / 2)) * (math.pi / 2)
        c, s = math.cos(-yaw), math.sin(-yaw)
        square = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], float)
        in_hand = rel.copy()
        in_hand[:3, :3] = square @ rel[:3, :3]
        in_hand[0, 3] = 0.0
        pose = tool @ in_hand
        world.world.teleport(body, pose)
        cid = world.world.hold(body, pose, max_force=200.0)
        self.held = (body, cid, in_hand)

    def _let_go(self) -> None:
        if self.held is None:
            return
        body, cid, _ = self.held
        got = self._truth()
        if got is not None:
            got[0].world.release(cid)
            got[0].world.set_gravity_free(body, False)  # (awake, at rest: physics takes it)
        self.held = None

    def advance(self, dt: float) -> None:
        """The held body follows the tool; the truth world's physics runs ``dt`` seconds."""
        got = self._truth()
        if got is None:
            return
        world = got[0]
        if self.held is not None:
            _, cid, in_hand = self.held
            world.world.move_held(cid, self._tool() @ in_hand, max_force=200.0)
        world.settle(dt)

    def close(self) -> None:
        self.held = None
