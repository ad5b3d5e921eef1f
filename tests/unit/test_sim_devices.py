"""The simulated Gen3 and wrist camera implement the hardware interfaces the agents drive."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pybullet")

from dsr.rtmath import make_rt
from hw.camera import D415_640
from hw.interfaces import ArmDriver, RGBDSource
from sim.arm import SimulatedGen3
from sim.layouts import HAND_EYE, TOP_TOOL
from sim.wrist_camera import SimulatedWristCamera


def test_the_simulated_arm_moves_at_a_bounded_speed_and_refuses_the_unreachable() -> None:
    arm = SimulatedGen3(TOP_TOOL)
    assert isinstance(arm, ArmDriver)
    arm.start()
    try:
        np.testing.assert_allclose(arm.tool_pose()[:3, 3], TOP_TOOL[:3, 3], atol=0.2)
        goal = TOP_TOOL.copy()
        goal[:3, 3] += [100.0, 0.0, 0.0]
        for step in range(1, 6):
            arm.move_towards(goal, 100.0, 0.1)  # 10 mm a step
            moved = arm.tool_pose()[0, 3] - TOP_TOOL[0, 3]
            assert moved == pytest.approx(10.0 * step, abs=0.3)
        far = make_rt([5000.0, 0.0, 0.0], [0.0, np.pi, 0.0])
        before = arm.tool_pose()
        with pytest.raises(ValueError, match="out of reach"):
            arm.move_towards(far, 1e6, 1.0)
        np.testing.assert_allclose(arm.tool_pose(), before)
    finally:
        arm.close()
        arm.close()


def test_the_simulated_camera_renders_its_cubes_where_it_is(tmp_path: object) -> None:
    cam = SimulatedWristCamera(D415_640, lambda: TOP_TOOL @ HAND_EYE, cubes=2, seed=3)
    assert isinstance(cam, RGBDSource) and cam.intrinsics == D415_640
    with pytest.raises(ValueError, match="cubes"):
        SimulatedWristCamera(D415_640, lambda: TOP_TOOL, cubes=17)
    cam.start()
    try:
        rgb, depth = cam.frame()
        assert rgb.shape == (480, 640, 3) and depth.dtype == np.uint16
        # looking straight down on the table (z = 0) from the camera's height; the cubes'
        # tops (40 mm) nearer
        height = (TOP_TOOL @ HAND_EYE)[2, 3]
        table = np.median(depth[depth > 0])
        assert abs(table - height) < 30 and depth[depth > 0].min() < table - 30
    finally:
        cam.close()
        cam.close()
