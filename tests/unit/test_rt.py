from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from dsr import VIRTUAL_RT, DSRError, Graph
from dsr.rtmath import euler_from_matrix, invert, make_rt, rotation_from_euler
from tests.conftest import FakeClock

angles = st.floats(-3.0, 3.0)


@given(angles, st.floats(-1.5, 1.5), angles)
def test_euler_convention_is_rx_ry_rz_and_round_trips(a: float, b: float, c: float) -> None:
    r = rotation_from_euler([a, b, c])
    assert np.allclose(r, Rotation.from_euler("XYZ", [a, b, c]).as_matrix())
    assert np.allclose(rotation_from_euler(euler_from_matrix(r)), r, atol=1e-9)


def _arm() -> Graph:
    g = Graph(1)
    g.insert_node("root", "world", {"level": 0})
    for name in ("base", "tip", "camera"):
        g.insert_node("transform", name)
    g.rt.insert_or_assign("world", "base", [100, 0, 0], [0, 0, np.pi / 2])
    g.rt.insert_or_assign("base", "tip", [0, 0, 500], [np.pi, 0, 0])
    g.rt.insert_or_assign("tip", "camera", [17, 107, -150], [0, 0, 0])
    return g


def test_parent_and_level_are_kept() -> None:
    g = _arm()
    cam = g.get_node("camera")
    assert cam["parent"] == g.id_of("tip") and cam["level"] == 3
    assert g.rt.parent_of("camera") == g.id_of("tip")
    assert g.rt.children_of("world") == [g.id_of("base")]


def test_transforms_between_any_two_frames() -> None:
    g = _arm()
    expected = (
        make_rt([100, 0, 0], [0, 0, np.pi / 2])
        @ make_rt([0, 0, 500], [np.pi, 0, 0])
        @ make_rt([17, 107, -150], [0, 0, 0])
    )
    assert np.allclose(g.rt.transform("world", "camera"), expected, atol=1e-3)
    assert np.allclose(g.rt.transform("camera", "world"), invert(expected), atol=1e-3)
    assert np.allclose(g.rt.transform("base", "base"), np.eye(4))
    p = g.rt.transform_point("world", [0, 0, 10], "camera")
    assert np.allclose(p, (expected @ [0, 0, 10, 1])[:3], atol=1e-3)
    pose = g.rt.transform_pose("world", [0, 0, 0, 0, 0, 0], "camera")
    assert np.allclose(make_rt(pose[:3], pose[3:]), expected, atol=1e-3)
    g.insert_node("object", "loose")
    with pytest.raises(DSRError, match="not connected"):
        g.rt.transform("world", "loose")


def test_cached_transform_is_invalidated_by_a_change_on_its_path() -> None:
    g = _arm()
    before = g.rt.transform("world", "camera")
    assert np.allclose(g.rt.transform("world", "camera"), before)
    g.rt.insert_or_assign("base", "tip", [0, 0, 600], [np.pi, 0, 0])
    after = g.rt.transform("world", "camera")
    assert not np.allclose(before, after)
    assert np.isclose(after[2, 3] - before[2, 3], 100)


def test_pose_history_and_pose_at_time() -> None:
    clock = FakeClock()
    g = Graph(1, clock=clock, history=3)
    g.insert_node("root", "world")
    g.insert_node("transform", "tip")
    stamps = []
    for x in range(5):
        g.rt.insert_or_assign("world", "tip", [x * 10, 0, 0], [0, 0, 0])
        stamps.append(g.get_edge("world", "tip", "RT").attrs["rt_translation"].timestamp)
    hist = g.rt.history("world", "tip")
    assert [h[1][0] for h in hist] == [20, 30, 40]  # bounded to 3
    assert g.rt.edge_matrix("world", "tip", stamps[3])[0, 3] == 30
    assert g.rt.transform("world", "tip", stamps[2] + 1)[0, 3] == 20
    assert g.rt.transform("world", "tip")[0, 3] == 40


def test_reparenting_moves_the_frame_and_keeps_one_parent() -> None:
    g = _arm()
    g.rt.insert_or_assign("world", "camera", [0, 0, 900], [0, 0, 0])
    assert g.rt.parent_of("camera") == g.id_of("world")
    assert g.find_edge("tip", "camera", "RT") is None
    assert g.get_node("camera")["level"] == 1


def test_cycles_are_refused_locally() -> None:
    g = _arm()
    with pytest.raises(DSRError, match="cycle"):
        g.rt.insert_or_assign("camera", "base", [0, 0, 0], [0, 0, 0])
    with pytest.raises(DSRError, match="cycle"):
        g.insert_or_assign_edge("camera", "world", "RT")


def test_virtual_rt_never_enters_the_tree() -> None:
    g = _arm()
    g.insert_node("cube", "cube")
    g.rt.insert_or_assign("camera", "cube", [0, 0, 300], [0, 0, 0])
    g.rt.set_virtual("world", "cube", [1, 2, 3], [0, 0, 0])
    g.rt.set_virtual("cube", "world", [1, 2, 3], [0, 0, 0])  # even a "cycle" is fine: symbolic
    assert g.rt.parent_of("cube") == g.id_of("camera")
    assert g.rt.parent_of("world") is None
    assert len(g.edges(VIRTUAL_RT)) == 2
    world_cube = g.rt.transform("world", "cube")
    assert not np.allclose(world_cube[:3, 3], [1, 2, 3])
