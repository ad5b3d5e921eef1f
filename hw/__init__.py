"""Hardware adapters: the only modules that import a vendor SDK, lazily, one each.

``hw.kinova`` (Kinova Gen3 through ``kortex_api``) and ``hw.realsense`` (RealSense D415 through
``pyrealsense2``). Without the SDK they raise :class:`HardwareUnavailable`, naming what to
install; everything else in the project runs on the simulated arm and the synthetic camera.
"""

from __future__ import annotations

__all__ = ["HardwareUnavailable"]


class HardwareUnavailable(RuntimeError):
    """The vendor SDK or the device itself is missing."""
