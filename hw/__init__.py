"""The hardware: its interfaces, the camera model, and the real adapters.

:mod:`~hw.interfaces` declares what the agents drive (an :class:`~hw.interfaces.ArmDriver`,
an :class:`~hw.interfaces.RGBDSource`); :mod:`~hw.camera` is the pinhole model perception
computes with and :mod:`~hw.markers` the tags on the objects. The adapters are the only
modules that import a vendor SDK, lazily, one each: :mod:`~hw.kinova` (the Gen3 through
``kortex_api``) and :mod:`~hw.realsense` (the D415 through ``pyrealsense2``). Without the SDK
they raise :class:`HardwareUnavailable`, naming what to install; :mod:`sim` implements the
same interfaces for running with no hardware. It may import :mod:`dsr`, never :mod:`sim` or
:mod:`agents`.
"""

from __future__ import annotations

__all__ = ["HardwareUnavailable"]


class HardwareUnavailable(RuntimeError):
    """The vendor SDK or the device itself is missing."""
