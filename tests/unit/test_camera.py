"""The synthetic RGB-D camera: OpenCV intrinsics render where K projects, depth is metric."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from dsr.rtmath import make_rt
from hw.camera import D415_640, D415_1280, Intrinsics, deproject
from sim.camera import render, view_matrix
from sim.sensor_noise import D415Noise

pb = pytest.importorskip("pybullet")


@pytest.fixture
def client() -> Any:
    cid = pb.connect(pb.DIRECT)
    yield cid
    pb.disconnect(cid)


def _sphere(cid: int, pos_m: list[float], r: float = 0.006) -> int:
    vis = pb.createVisualShape(
        pb.GEOM_SPHERE, radius=r, rgbaColor=[1, 0, 0, 1], physicsClientId=cid
    )
    return int(pb.createMultiBody(0, -1, vis, basePosition=pos_m, physicsClientId=cid))


# a camera 650 mm above the table looking down, as the packaged world's wrist camera
CAM = make_rt([437.0, -3.0, 650.0], [0.0, math.pi, math.pi / 2])


@pytest.mark.parametrize("intr", [D415_640, D415_1280], ids=["640x480", "1280x720"])
@pytest.mark.parametrize("offset", [(0.0, 0.0), (90.0, -60.0), (-150.0, 110.0)])
def test_a_point_renders_where_the_pinhole_model_projects_it(
    client: int, intr: Intrinsics, offset: tuple[float, float]
) -> None:
    p_world = np.array([437.0 + offset[0], -3.0 + offset[1], 50.0])
    _sphere(client, list(p_world / 1000.0))
    frame = render(pb, client, CAM, intr)
    red = (frame.rgb[..., 0] > 150) & (frame.rgb[..., 1] < 80)
    vs, us = np.nonzero(red)
    assert len(us) > 20
    p_cam = np.linalg.inv(CAM) @ np.append(p_world, 1.0)
    u, v, _ = intr.K @ (p_cam[:3] / p_cam[2])
    # the disc's centroid is the projected centre to a small fraction of a pixel
    assert abs(us.mean() - u) < 0.25 and abs(vs.mean() - v) < 0.25
    # metric depth along the optical axis, where the pixel's ray meets the sphere
    iu, iv = round(u), round(v)
    ray = deproject(intr, np.array(iu), np.array(iv), np.array(1.0))
    ray /= np.linalg.norm(ray)
    c = p_cam[:3]
    t = ray @ c - math.sqrt((ray @ c) ** 2 - c @ c + 6.0**2)
    assert float(frame.depth[iv, iu]) * 1000.0 == pytest.approx(t * ray[2], abs=0.5)
    back = deproject(intr, np.array(u), np.array(v), np.array(p_cam[2]))
    np.testing.assert_allclose(back, p_cam[:3], atol=1e-6)


def test_nothing_in_view_reads_as_no_depth(client: int) -> None:
    frame = render(pb, client, CAM, D415_640)
    assert frame.rgb.shape == (480, 640, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth.shape == (480, 640) and float(frame.depth.max()) == 0.0


def test_bad_cameras_are_refused() -> None:
    with pytest.raises(ValueError, match="positive"):
        Intrinsics(width=0)
    with pytest.raises(ValueError, match="near"):
        Intrinsics(near=1.0, far=0.5)
    mirrored = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match="right-handed"):
        view_matrix(mirrored)


def test_d415_depth_noise_follows_the_stereo_rms_model() -> None:
    rng = np.random.default_rng(1)
    z = np.full((200, 200), 0.6, np.float32)
    noisy = D415Noise(quantum_m=0.0, edge_drop=0.0).depth(z, 615.0, rng)
    expected = 0.08 * 0.6**2 / (615.0 * 0.055)  # about 0.85 mm at 0.6 m
    assert float(np.std(noisy)) == pytest.approx(expected, rel=0.05)
    q = D415Noise().depth(z, 615.0, rng)
    np.testing.assert_allclose(q * 1000.0, np.round(q * 1000.0), atol=1e-3)  # 1 mm steps
    near = D415Noise().depth(np.full((4, 4), 0.1, np.float32), 615.0, rng)
    assert float(near.max()) == 0.0  # under the D415's minimum range
    biased = D415Noise(quantum_m=0.0, subpixel=0.0, depth_scale=1.005).depth(z, 615.0, rng)
    assert float(biased.mean()) == pytest.approx(0.603, abs=1e-6)


def test_depth_edges_lose_readings_and_colour_gets_grey_noise() -> None:
    rng = np.random.default_rng(2)
    z = np.full((100, 100), 0.6, np.float32)
    z[:, 50:] = 0.56  # a step of 4 cm
    noisy = D415Noise(edge_drop=1.0).depth(z, 615.0, rng)
    assert float(noisy[:, 48:52].max()) == 0.0 and float(noisy[:, :40].min()) > 0
    rgb = np.full((100, 100, 3), 128, np.uint8)
    out = D415Noise().colour(rgb, rng)
    assert float(np.std(out.astype(float))) == pytest.approx(3.0, rel=0.1)
    with pytest.raises(ValueError, match="edge_drop"):
        D415Noise(edge_drop=2.0)
