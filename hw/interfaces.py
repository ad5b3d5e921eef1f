"""The hardware interfaces the agents drive: an arm and an RGB-D source.

The real adapters (:mod:`hw.kinova`, :mod:`hw.realsense`) and the simulated ones
(:mod:`sim.arm`, :mod:`sim.wrist_camera`) implement them, so an agent never asks which one it
has. An adapter connects in ``start()``, never in its constructor (building one touches no
device), and ``close()`` is idempotent. Poses are 4x4 matrices in the graph's units (mm).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from dsr.rtmath import Array
from hw.camera import Intrinsics

__all__ = ["ArmDriver", "GripperDriver", "RGBDSource"]


@runtime_checkable
class ArmDriver(Protocol):
    """An arm whose tool pose is read and which moves towards a target tool pose."""

    def start(self) -> None:
        """Connect (the real arm) or build (the simulated one)."""

    def tool_pose(self) -> Array:
        """The tool's pose from the arm base, 4x4 (mm)."""

    def move_towards(self, goal: Array, max_speed_mm_s: float, dt: float) -> None:
        """Go towards ``goal`` (4x4, mm) at most ``max_speed_mm_s``, for one step of ``dt``
        seconds; ValueError if the goal cannot be reached (the arm then stays)."""

    def close(self) -> None:
        """Disconnect; idempotent."""


@runtime_checkable
class GripperDriver(Protocol):
    """A parallel gripper: an opening that moves towards a target and stops on an object."""

    def start(self) -> None:
        """Connect (the real gripper) or build (the simulated one)."""

    def opening_mm(self) -> float:
        """The distance between the finger pads (mm)."""

    def holds(self) -> bool:
        """The fingers stopped on an object (the gripper's own object detection)."""

    def step_towards(self, width_mm: float, speed_mm_s: float, dt: float) -> bool:
        """Move the fingers towards ``width_mm`` at most ``speed_mm_s`` for one step of ``dt``
        seconds; True once they are there or stopped on an object."""

    def close(self) -> None:
        """Disconnect; idempotent (it does not move the fingers)."""


@runtime_checkable
class RGBDSource(Protocol):
    """Colour and depth images aligned to the colour camera."""

    def start(self) -> None:
        """Open the device (or the simulation); :attr:`intrinsics` is valid afterwards."""

    @property
    def intrinsics(self) -> Intrinsics:
        """The colour camera's pinhole model."""

    def frame(self) -> tuple[Array, Array] | None:
        """(rgb uint8 (h, w, 3), depth uint16 mm (h, w)) aligned to colour; None if no frame
        came in time."""

    def close(self) -> None:
        """Stop; idempotent."""
