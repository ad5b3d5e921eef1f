"""RealSense D415 adapter: aligned RGB-D frames through ``pyrealsense2`` (the ``realsense`` extra).

Depth is aligned to colour (``rs.align``); intrinsics come from the colour stream's profile
(principal point ``ppx, ppy``, not the image centre). ``pipeline.start()`` blocks ~15 s before
failing when no camera is plugged in, so the device list is checked first.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hw import HardwareUnavailable

__all__ = ["RealSenseCamera"]

Array = np.ndarray[Any, Any]


def _rs() -> Any:
    try:
        import pyrealsense2 as rs
    except ImportError as exc:
        raise HardwareUnavailable(
            "the RealSense camera needs pyrealsense2: pip install -e '.[realsense]' (and the "
            f"Debian package libusb-1.0-0): {exc}") from None
    return rs


class RealSenseCamera:
    """One D4xx camera streaming aligned 640x480 colour + depth at 30 Hz (by default)."""

    def __init__(self, serial: str | None = None, width: int = 640, height: int = 480,
                 fps: int = 30) -> None:
        rs = self.rs = _rs()
        devices = rs.context().query_devices()
        serials = [d.get_info(rs.camera_info.serial_number) for d in devices]
        if not serials:
            raise HardwareUnavailable("no RealSense camera is connected")
        if serial is not None and serial not in serials:
            raise HardwareUnavailable(f"no RealSense camera {serial}; connected: {serials}")
        self.pipe = rs.pipeline()
        cfg = rs.config()
        if serial is not None:
            cfg.enable_device(serial)
        cfg.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
        cfg.enable_stream(rs.stream.color, width, height, rs.format.rgb8, fps)
        profile = self.pipe.start(cfg)
        self.depth_scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
        self.align = rs.align(rs.stream.color)
        intr = profile.get_stream(rs.stream.color).as_video_stream_profile().intrinsics
        self.intrinsics = {"cam_rgb_width": intr.width, "cam_rgb_height": intr.height,
                           "cam_rgb_focalx": intr.fx, "cam_rgb_focaly": intr.fy,
                           "cam_rgb_cx": intr.ppx, "cam_rgb_cy": intr.ppy}

    def frame(self, timeout_ms: int = 1000) -> tuple[Array, Array] | None:
        """(rgb uint8 (h, w, 3), depth uint16 mm) aligned to colour, or None on a timeout."""
        ok, frames = self.pipe.try_wait_for_frames(timeout_ms)
        if not ok:
            return None
        fs = self.align.process(frames)
        color, depth = fs.get_color_frame(), fs.get_depth_frame()
        if not color or not depth:
            return None
        d = np.asanyarray(depth.get_data()).astype(np.float32) * (self.depth_scale * 1000.0)
        return np.asanyarray(color.get_data()).copy(), np.clip(d, 0, 65535).astype(np.uint16)

    def close(self) -> None:
        self.pipe.stop()
