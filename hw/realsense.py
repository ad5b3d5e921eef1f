"""RealSense D415 adapter: aligned RGB-D frames through ``pyrealsense2`` (the ``realsense`` extra).

The device's depth and colour sensors are opened on matching profiles and started into one
``rs.syncer``; each frameset has its depth aligned to colour (``rs.align``) and scaled by the
depth sensor's depth units to millimetres. Intrinsics come from the colour stream's profile
(principal point ``ppx, ppy``, not the image centre). The device list is checked before any
sensor is opened, so a missing camera is a clear error at once. The same code path runs on a
physical camera and on an ``rs.software_device`` (``device=``), which is how the tests feed it
frames they make.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dsr.rtmath import Array
from hw import HardwareUnavailable
from hw.camera import Intrinsics

__all__ = ["RealSenseCamera"]


def _rs() -> Any:
    try:
        import pyrealsense2 as rs
    except ImportError as exc:
        raise HardwareUnavailable(
            "the RealSense camera needs pyrealsense2: pip install -e '.[realsense]' (and the "
            f"Debian package libusb-1.0-0): {exc}"
        ) from None
    return rs


class RealSenseCamera:
    """One D4xx camera streaming aligned colour + depth (640x480 at 30 Hz by default): an
    :class:`~hw.interfaces.RGBDSource`. ``device``: an ``rs.device`` to use instead of the
    connected camera of serial ``serial``."""

    def __init__(
        self,
        serial: str | None = None,
        width: int = 640,
        height: int = 480,
        fps: int = 30,
        *,
        device: Any = None,
    ) -> None:
        self.serial = serial
        self.width, self.height, self.fps = width, height, fps
        self._device = device
        self._open: list[Any] = []
        self._intrinsics: Intrinsics | None = None
        self.depth_scale = 0.0

    def _find_device(self, rs: Any) -> Any:
        devices = list(rs.context().query_devices())
        serials = [d.get_info(rs.camera_info.serial_number) for d in devices]
        if not serials:
            raise HardwareUnavailable("no RealSense camera is connected")
        if self.serial is None:
            return devices[0]
        if self.serial not in serials:
            raise HardwareUnavailable(f"no RealSense camera {self.serial}; connected: {serials}")
        return devices[serials.index(self.serial)]

    def _profile(self, rs: Any, device: Any, stream: Any, fmt: Any) -> tuple[Any, Any]:
        for sensor in device.query_sensors():
            for p in sensor.get_stream_profiles():
                if p.stream_type() != stream or p.format() != fmt or p.fps() != self.fps:
                    continue
                v = p.as_video_stream_profile()
                if (v.width(), v.height()) == (self.width, self.height):
                    return sensor, p
        raise HardwareUnavailable(
            f"the RealSense camera has no {stream} stream {self.width}x{self.height} {fmt} at "
            f"{self.fps} Hz"
        )

    def start(self) -> None:
        rs = self.rs = _rs()
        device = self._device if self._device is not None else self._find_device(rs)
        depth = self._profile(rs, device, rs.stream.depth, rs.format.z16)
        color = self._profile(rs, device, rs.stream.color, rs.format.rgb8)
        self.depth_scale = float(device.first_depth_sensor().get_depth_scale())
        self._sync = rs.syncer()
        for sensor, profile in (depth, color):
            sensor.open(profile)
            sensor.start(self._sync)
            self._open.append(sensor)
        self._align = rs.align(rs.stream.color)
        i = color[1].as_video_stream_profile().intrinsics
        self._intrinsics = Intrinsics(i.width, i.height, i.fx, i.fy, i.ppx, i.ppy)

    @property
    def intrinsics(self) -> Intrinsics:
        if self._intrinsics is None:
            raise HardwareUnavailable("the RealSense camera is not started")
        return self._intrinsics

    def camera_attrs(self) -> dict[str, float]:
        """The intrinsics as the CORTEX camera node's attributes."""
        i = self.intrinsics
        return {
            "cam_rgb_width": i.width,
            "cam_rgb_height": i.height,
            "cam_rgb_focalx": i.fx,
            "cam_rgb_focaly": i.fy,
            "cam_rgb_cx": i.cx,
            "cam_rgb_cy": i.cy,
        }

    def frame(self, timeout_ms: int = 1000) -> tuple[Array, Array] | None:
        """(rgb uint8 (h, w, 3), depth uint16 mm) aligned to colour, or None on a timeout."""
        ok, frames = self._sync.try_wait_for_frames(timeout_ms)
        if not ok or frames.size() < 2:
            return None
        fs = self._align.process(frames)
        color, depth = fs.get_color_frame(), fs.get_depth_frame()
        if not color or not depth:
            return None
        d = np.asanyarray(depth.get_data()).astype(np.float32) * (self.depth_scale * 1000.0)
        return (
            np.asanyarray(color.get_data()).copy(),
            np.clip(np.rint(d), 0, 65535).astype(np.uint16),
        )

    def close(self) -> None:
        for sensor in self._open:
            sensor.stop()
            sensor.close()
        self._open.clear()
