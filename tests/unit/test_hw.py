"""Hardware adapters: without the vendor SDKs they fail clearly; their conversions are right."""

from __future__ import annotations

import math
import sys
import types
from typing import Any

import numpy as np
import pytest

from hw import HardwareUnavailable


def test_without_kortex_the_arm_says_how_to_install_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "kortex_api", None)  # an import of it fails
    from hw.kinova import KinovaArm

    arm = KinovaArm()  # building an adapter touches no device
    with pytest.raises(HardwareUnavailable, match="not on PyPI"):
        arm.start()


def test_without_pyrealsense2_the_camera_says_how_to_install_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    from hw.realsense import RealSenseCamera

    camera = RealSenseCamera()
    with pytest.raises(HardwareUnavailable, match=r"\[realsense\]"):
        camera.start()


def test_no_connected_camera_is_an_error_before_the_pipeline_blocks(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    fake: Any = types.SimpleNamespace(
        context=lambda: types.SimpleNamespace(query_devices=lambda: []),
        camera_info=types.SimpleNamespace(serial_number=1),
        syncer=lambda: pytest.fail("no sensor may start without a device"),
    )
    monkeypatch.setitem(sys.modules, "pyrealsense2", fake)
    from hw.realsense import RealSenseCamera

    with pytest.raises(HardwareUnavailable, match="no RealSense camera"):
        RealSenseCamera().start()


def test_the_tool_pose_of_the_feedback_in_graph_units() -> None:
    from hw.kinova import tool_pose_from_feedback

    base = types.SimpleNamespace(
        tool_pose_x=0.33,
        tool_pose_y=-0.02,
        tool_pose_z=0.5,
        tool_pose_theta_x=180.0,
        tool_pose_theta_y=0.0,
        tool_pose_theta_z=90.0,
    )
    m = tool_pose_from_feedback(base)
    np.testing.assert_allclose(m[:3, 3], [330.0, -20.0, 500.0])
    # extrinsic xyz: Rz(90) @ Rx(180): the tool's z axis points down
    np.testing.assert_allclose(m[:3, 2], [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(m[:3, 0], [math.cos(math.pi / 2), 1.0, 0.0], atol=1e-12)
