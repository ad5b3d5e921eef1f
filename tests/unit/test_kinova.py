"""The simulated Kinova Gen3: the URDF built from the DH table, FK and IK."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

pytest.importorskip("pybullet")

from agents.experiments.calibration import calibration_views
from dsr import Graph
from dsr.rtmath import make_rt
from dsr.world import load_world, packaged_worlds
from sim.kinova import KinovaGen3, dh_forward


@pytest.fixture(scope="module")
def arm() -> Iterator[KinovaGen3]:
    a = KinovaGen3()
    yield a
    a.close()


def test_the_urdf_has_the_published_kinematics(arm: KinovaGen3) -> None:
    assert len(arm.joints) == 7
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(-2.0, 2.0, 7)
        fk = dh_forward(q)
        fk[:3, 3] *= 1000.0
        np.testing.assert_allclose(arm.tool_pose(q), fk, atol=1e-3)
    # the zero pose stands straight up: 1187.3 mm high (0.2848 + 0.4208 + 0.3143 + 0.1674 m)
    np.testing.assert_allclose(arm.tool_pose(np.zeros(7))[:3, 3], [0.0, -24.6, 1187.3], atol=0.05)


def test_ik_reaches_the_worlds_gripper_pose_and_the_calibration_views(arm: KinovaGen3) -> None:
    g = Graph(1, "k")
    load_world(g, packaged_worlds()["kinova_table"])
    target = g.rt.transform("arm_base", "gripper")
    for pose in [target, *calibration_views("four")]:
        q = arm.ik(pose)
        got = arm.tool_pose(q)
        assert np.linalg.norm(got[:3, 3] - pose[:3, 3]) <= 0.1
        for i, (lo, hi) in enumerate(zip(arm.lower, arm.upper, strict=True)):
            assert lo - 1e-6 <= q[i] <= hi + 1e-6


def test_an_unreachable_pose_is_a_clear_error(arm: KinovaGen3) -> None:
    with pytest.raises(ValueError, match="out of reach"):
        arm.ik(make_rt([2000.0, 0.0, 300.0], [0.0, math.pi, 0.0]), rounds=3, restarts=1)
