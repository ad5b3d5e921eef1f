"""Tagged cubes rendered in the truth world, found and posed by the scene estimator."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

pytest.importorskip("cv2")
pytest.importorskip("pybullet")

from agents.experiments.imaging import look_at
from agents.perception.scene import SceneEstimator, camera_intrinsics
from agents.perception.tags import CubeTagEstimator, TagObservation
from dsr import Graph
from dsr.rtmath import invert, make_rt
from dsr.world import load_world, packaged_worlds
from hw.camera import D415_640
from sim.layouts import HAND_EYE, TOP_TOOL, scene_centre
from sim.sensor_noise import D415Noise
from sim.tags import tag_face_image, tagged_cube_obj
from sim.truth import TruthWorld

CAM = TOP_TOOL @ HAND_EYE


def _rot_deg(a: Any, b: Any) -> float:
    r = a[:3, :3].T @ b[:3, :3]
    return math.degrees(math.acos(float(np.clip((np.trace(r) - 1) / 2, -1, 1))))


@pytest.fixture(scope="module")
def scene() -> Any:
    rng = np.random.default_rng(7)
    tw = TruthWorld()
    c = scene_centre()
    bodies = {}
    for tag, (dx, dy) in enumerate([(-80, -50), (70, -40), (-60, 60), (90, 55)]):
        bodies[tag] = tw.add_cube(
            tag, make_rt([c[0] + dx, c[1] + dy, 20.5], [0, 0, rng.uniform(-math.pi, math.pi)])
        )
    tw.settle(0.5)
    yield tw, bodies
    tw.close()


@pytest.mark.parametrize("view", ["top", "oblique"])
def test_rendered_tags_give_the_cube_poses(scene: Any, view: str) -> None:
    tw, bodies = scene
    cam = (
        CAM
        if view == "top"
        else look_at(scene_centre() + [250.0, 150.0, 520.0], scene_centre() + [0.0, 0.0, 20.0])
    )
    rng = np.random.default_rng(3)
    frame = tw.render(cam, D415_640, D415Noise(), rng)  # depth-scale bias 0 here
    obs = CubeTagEstimator(D415_640).estimate(frame.rgb, frame.depth)
    assert sorted(o.tag_id for o in obs) == [0, 1, 2, 3]
    for o in obs:
        truth = invert(cam) @ tw.pose(bodies[o.tag_id])
        assert o.method == "depth" and o.depth_pixels > 100
        assert np.linalg.norm(o.pose[:3, 3] - truth[:3, 3]) < 2.0
        # the whole rotation, yaw included: the texture's orientation on the cube is right
        assert _rot_deg(o.pose, truth) < 1.5


def test_without_depth_the_pose_comes_from_pnp(scene: Any) -> None:
    tw, bodies = scene
    frame = tw.render(CAM)
    obs = CubeTagEstimator(D415_640).estimate(frame.rgb, None)
    assert len(obs) == 4
    for o in obs:
        truth = invert(CAM) @ tw.pose(bodies[o.tag_id])
        assert o.method == "pnp"
        assert np.linalg.norm(o.pose[:3, 3] - truth[:3, 3]) < 10.0


def test_a_blank_frame_has_no_tags() -> None:
    est = CubeTagEstimator(D415_640)
    assert est.estimate(np.full((480, 640, 3), 200, np.uint8), None) == []


def test_tag_images_and_meshes() -> None:
    face = tag_face_image(3)
    black = np.argwhere(face < 128)
    span = black.max(axis=0) - black.min(axis=0) + 1
    assert span[0] / face.shape[0] == pytest.approx(0.75, abs=0.01)  # 30 mm of 40 mm
    obj = tagged_cube_obj(3)
    assert obj.exists() and obj.with_suffix(".png").exists()
    assert obj.read_text().count("\nf ") == 12
    with pytest.raises(ValueError, match="not in family"):
        tag_face_image(100000)
    with pytest.raises(ValueError, match="family"):
        tag_face_image(1, family="25h9x")
    with pytest.raises(ValueError, match="smaller"):
        CubeTagEstimator(D415_640, black_mm=50.0)


def _obs(tag: int, x: float) -> TagObservation:
    return TagObservation(tag, np.zeros((4, 2)), make_rt([x, 0.0, 600.0], [0, 0, 0]), "depth", 500)


def test_the_scene_estimator_keeps_cubes_under_the_camera_with_hysteresis() -> None:
    g = Graph(1, "est")
    load_world(g, packaged_worlds()["kinova_table"])
    assert camera_intrinsics(g, "camera").fx == 615.0
    s = SceneEstimator(g, "camera", hysteresis=3)
    s.update([_obs(0, 10.0), _obs(1, -40.0)])
    cam = g.id_of("camera")
    assert g.rt.parent_of("cube_0") == cam and g.rt.parent_of("cube_1") == cam
    np.testing.assert_allclose(
        g.get_edge("camera", "cube_1", "RT")["rt_translation"], [-40.0, 0.0, 600.0]
    )
    for _ in range(2):
        s.update([_obs(0, 11.0)])
    assert g.find_edge("camera", "cube_1", "RT") is not None  # 2 misses: still there
    s.update([_obs(0, 12.0)])
    assert g.find_edge("camera", "cube_1", "RT") is None  # the 3rd: its RT edge goes
    assert g.has_node("cube_1")  # the node stays (the simulator keeps believing in it)
    s.update([_obs(0, 12.0), _obs(1, -41.0)])
    assert g.rt.parent_of("cube_1") == cam
    with pytest.raises(ValueError, match="camera"):
        SceneEstimator(g, "no_such_camera")
    with pytest.raises(ValueError, match="hysteresis"):
        SceneEstimator(g, "camera", hysteresis=0)


def test_hung_from_the_table_a_cube_is_put_where_the_camera_was_when_it_saw_it() -> None:
    g = Graph(1, "est")
    load_world(g, packaged_worlds()["kinova_table"])
    s = SceneEstimator(g, "camera", hysteresis=1, parent="table")
    then = g.rt.world_pose("camera")
    g.rt.insert_or_assign("arm_base", "gripper", [300.0, 40.0, 450.0], [0.0, math.pi, 1.2])
    s.update([_obs(0, 10.0)], camera_world=then)  # seen before the arm moved
    assert g.rt.parent_of("cube_0") == g.id_of("table")
    expected = then @ _obs(0, 10.0).pose
    np.testing.assert_allclose(g.rt.transform("table", "cube_0"), expected, atol=1e-3)
    for bad in (np.eye(3), np.full((4, 4), np.nan), 2 * np.eye(4), np.eye(4, dtype=int)):
        s.update([_obs(0, 10.0)], camera_world=bad)  # hostile: the graph's camera instead
        now = g.rt.world_pose("camera") @ _obs(0, 10.0).pose
        np.testing.assert_allclose(g.rt.transform("table", "cube_0"), now, atol=1e-3)
    s.update([])  # unseen for its hysteresis: its edge from the table goes
    assert g.rt.parent_of("cube_0") is None and g.has_node("cube_0")
    with pytest.raises(ValueError, match="hang"):
        SceneEstimator(g, "camera", parent="no_such_node")


def test_the_agent_reads_tagged_objects_from_its_params() -> None:
    from agents.perception.scene import parse_objects as _objects

    shapes, names = _objects(
        {"10": {"name": "box_a", "type": "box", "black_mm": 101.5, "depth_mm": 70}}
    )
    assert shapes == {10: (101.5, 70.0)} and names == {10: ("box_a", "box")}
    with pytest.raises(ValueError, match=r"objects\.11"):
        _objects({"11": {"name": "box_b"}})
    with pytest.raises(ValueError, match="table"):
        _objects(["box"])
