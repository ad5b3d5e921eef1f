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

__all__ = ["ArmDriver", "RGBDSource"]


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
