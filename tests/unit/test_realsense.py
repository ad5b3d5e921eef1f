"""The RealSense adapter's real code path through the SDK: a software device the test feeds
with depth and colour frames it makes (streams, sensors, the syncer, alignment, the
intrinsics and the depth units)."""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

# CI installs the SDK (.ci/run); elsewhere it is the optional 'realsense' extra
if os.environ.get("CI"):
    import pyrealsense2 as rs
else:
    rs = pytest.importorskip(
        "pyrealsense2",
        reason="the optional 'realsense' extra is not installed (and Debian's libusb-1.0-0)",
    )

from hw import HardwareUnavailable
from hw.camera import Intrinsics
from hw.interfaces import RGBDSource
from hw.realsense import RealSenseCamera

W, H, FPS = 640, 480, 30
DEPTH_UNITS = 0.0001  # 0.1 mm per unit, as a D415 at its finest setting
COLOR = (615.0, 616.0, 318.5, 241.25)  # fx, fy, ppx, ppy: not the image centre


def _intr(fx: float, fy: float, ppx: float, ppy: float) -> Any:
    i = rs.intrinsics()
    i.width, i.height, i.fx, i.fy, i.ppx, i.ppy = W, H, fx, fy, ppx, ppy
    i.model, i.coeffs = rs.distortion.none, [0.0] * 5
    return i


def _stream(kind: Any, uid: int, fmt: Any, bpp: int, intr: Any) -> Any:
    vs = rs.video_stream()
    vs.type, vs.index, vs.uid, vs.width, vs.height, vs.fps, vs.bpp, vs.fmt = (
        kind,
        0,
        uid,
        W,
        H,
        FPS,
        bpp,
        fmt,
    )
    vs.intrinsics = intr
    return vs


class FakeD415:
    """A software device with a depth and a colour sensor, and a thread feeding frames."""

    def __init__(self, depth_units: float, rgb: np.ndarray, depth: np.ndarray) -> None:
        self.device = sd = rs.software_device()
        sd.register_info(rs.camera_info.serial_number, "SW-D415")
        self.depth_sensor = sd.add_sensor("Stereo Module")
        self.color_sensor = sd.add_sensor("RGB Camera")
        self.depth_profile = self.depth_sensor.add_video_stream(
            _stream(rs.stream.depth, 0, rs.format.z16, 2, _intr(600.0, 600.0, 320.0, 240.0))
        )
        self.color_profile = self.color_sensor.add_video_stream(
            _stream(rs.stream.color, 1, rs.format.rgb8, 3, _intr(*COLOR))
        )
        self.depth_sensor.add_read_only_option(rs.option.depth_units, depth_units)
        ext = rs.extrinsics()
        ext.rotation, ext.translation = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], [0.0, 0.0, 0.0]
        self.depth_profile.register_extrinsics_to(self.color_profile, ext)
        sd.create_matcher(rs.matchers.dlr_c)
        self.rgb, self.depth = rgb, depth
        self._stop = threading.Event()
        self._keep: list[np.ndarray] = []  # the SDK reads the pixels after on_video_frame
        self._thread = threading.Thread(target=self._feed, daemon=True)

    def _frame(self, sensor: Any, profile: Any, pixels: np.ndarray, bpp: int, n: int) -> None:
        f = rs.software_video_frame()
        buf = np.ascontiguousarray(pixels)
        self._keep = [*self._keep[-8:], buf]
        f.pixels, f.bpp, f.stride = buf, bpp, W * bpp
        f.timestamp, f.frame_number = n * 1000.0 / FPS, n
        f.domain = rs.timestamp_domain.hardware_clock
        f.profile = profile.as_video_stream_profile()
        sensor.on_video_frame(f)

    def _feed(self) -> None:
        n = 0
        while not self._stop.wait(1.0 / FPS):
            self._frame(self.depth_sensor, self.depth_profile, self.depth, 2, n)
            self._frame(self.color_sensor, self.color_profile, self.rgb, 3, n)
            n += 1

    def __enter__(self) -> FakeD415:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


@pytest.fixture
def scene() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    depth = np.full((H, W), 4000, np.uint16)  # 0.4 m in units of 0.1 mm
    depth[100:200, 300:400] = 8000  # a patch at 0.8 m
    return rgb, depth


@pytest.fixture
def camera(scene: tuple[np.ndarray, np.ndarray]) -> Iterator[tuple[RealSenseCamera, Any]]:
    with FakeD415(DEPTH_UNITS, *scene) as dev:
        cam = RealSenseCamera(device=dev.device)
        cam.start()
        try:
            yield cam, dev
        finally:
            cam.close()


def test_the_adapter_is_an_rgbd_source_and_reads_the_colour_intrinsics(
    camera: tuple[RealSenseCamera, Any],
) -> None:
    cam, _ = camera
    assert isinstance(cam, RGBDSource)
    assert cam.intrinsics == Intrinsics(W, H, *COLOR)
    assert cam.camera_attrs()["cam_rgb_cx"] == COLOR[2]
    assert cam.depth_scale == pytest.approx(DEPTH_UNITS)


def test_frames_come_aligned_with_depth_in_millimetres(
    camera: tuple[RealSenseCamera, Any], scene: tuple[np.ndarray, np.ndarray]
) -> None:
    cam, _ = camera
    frame = None
    for _ in range(50):  # bounded: the feeder sends 30 framesets a second
        frame = cam.frame(timeout_ms=1000)
        if frame is not None:
            break
    assert frame is not None
    rgb, depth = frame
    assert rgb.shape == (H, W, 3) and rgb.dtype == np.uint8
    np.testing.assert_array_equal(rgb, scene[0])
    assert depth.shape == (H, W) and depth.dtype == np.uint16
    # aligned to colour: the depth camera's intrinsics differ, so the patch moves, but the
    # values are the scene's in mm
    assert set(np.unique(depth)) <= {0, 400, 800}
    assert np.count_nonzero(depth == 400) > 0.8 * W * H
    assert np.count_nonzero(depth == 800) > 0.5 * 100 * 100


def test_a_stream_the_device_lacks_is_a_clear_error(scene: tuple[np.ndarray, np.ndarray]) -> None:
    with FakeD415(DEPTH_UNITS, *scene) as dev:
        cam = RealSenseCamera(device=dev.device, width=1280, height=720)
        with pytest.raises(HardwareUnavailable, match="1280x720"):
            cam.start()
