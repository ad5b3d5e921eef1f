"""The plan in the graph, the grasp geometry and the place prediction."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.mission.geometry import grasp_pose, place_tool_pose, upright, wrist_of
from agents.mission.plan import (
    Step,
    current_action,
    delete_plan,
    describe,
    plan_actions,
    set_status,
    write_plan,
)
from agents.mission.planner import INTENTION
from dsr import Graph
from dsr.rtmath import make_rt
from dsr.world import load_world, packaged_worlds


def _graph() -> Graph:
    g = Graph(1, "plan")
    load_world(g, packaged_worlds()["kinova_table"])
    g.insert_node("intention", INTENTION)
    return g


def test_a_plan_is_written_in_order_read_back_and_deleted() -> None:
    g = _graph()
    up = make_rt([400.0, 0.0, 200.0], [0.0, math.pi, 0.3])
    place = make_rt([400.0, 0.0, 62.0], [0.0, 0.0, 0.1])
    steps = [
        Step("approach", "cube_0", target=up),
        Step("close", "cube_0", width=0.0),
        Step("release", "cube_0", width=85.0, place_pose=place),
    ]
    ids = write_plan(g, INTENTION, steps, version=1)
    actions = plan_actions(g, INTENTION)
    assert [a.id for a in actions] == ids and [a.kind for a in actions] == [
        "approach",
        "close",
        "release",
    ]
    assert g.find_edge(ids[0], ids[1], "next") and g.find_edge(ids[1], ids[2], "next")
    np.testing.assert_allclose(actions[0].target, up, atol=1e-3)
    np.testing.assert_allclose(actions[2].place_pose, place, atol=1e-3)
    assert actions[1].width == 0.0 and all(a.status == "pending" for a in actions)
    set_status(g, ids[0], "done")
    set_status(g, ids[1], "failed", "closed on nothing")
    cur = current_action(plan_actions(g, INTENTION))
    assert cur is not None and cur.id == ids[1] and cur.reason == "closed on nothing"
    assert "[failed ] close cube_0: closed on nothing" in describe(plan_actions(g, INTENTION))
    write_plan(g, INTENTION, steps[:1], version=2)  # a replan replaces the old actions
    assert not any(g.has_node(i) for i in ids) and len(plan_actions(g, INTENTION)) == 1
    assert g.get_attr(INTENTION, "plan_version") == 2
    g.set_attr(plan_actions(g, INTENTION)[0].id, "action_status", "lost")  # malformed: skipped
    assert plan_actions(g, INTENTION) == []
    delete_plan(g, INTENTION)
    assert g.nodes("action") == []
    with pytest.raises(ValueError, match="target"):
        Step("descend", "cube_0")
    with pytest.raises(ValueError, match="width"):
        Step("close", "cube_0", width=-1.0)
    with pytest.raises(ValueError, match="unknown"):
        Step("juggle")


@settings(max_examples=60, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-math.pi, math.pi))
def test_a_grasp_takes_two_opposite_faces_with_the_least_wrist_turn(psi: float, now: float) -> None:
    cube = make_rt([430.0, -10.0, 20.0], [0.0, 0.0, psi])
    near = make_rt([330.0, -20.0, 500.0], [0.0, math.pi, now])
    g = grasp_pose(cube, near)
    np.testing.assert_allclose(g[:3, 3], cube[:3, 3])
    assert g[2, 2] == pytest.approx(-1.0)  # pointing down
    across = abs(float(g[:3, 0] @ cube[:3, 0]))  # the fingers close along a face normal
    assert min(abs(across), abs(1 - across)) < 1e-9
    turn = abs((wrist_of(g) - now + math.pi) % (2 * math.pi) - math.pi)
    assert turn <= math.pi / 4 + 1e-9
    goal = make_rt([300.0, 100.0, 22.0], [0.0, 0.0, 0.5])
    at = place_tool_pose(cube, g, goal)  # the cube keeps its pose in the hand
    np.testing.assert_allclose(
        np.linalg.inv(at) @ upright(goal), np.linalg.inv(g) @ upright(cube), atol=1e-9
    )


def test_the_prediction_tells_a_stable_place_from_one_that_falls() -> None:
    pytest.importorskip("pybullet")
    from sim.handler import SimulationHandler
    from sim.predict import predict_place

    g = Graph(1, "pred")
    load_world(g, packaged_worlds()["kinova_table"])
    for name, x in (("cube_0", 400.0), ("cube_1", 300.0)):
        g.insert_node("cube", name)
        g.rt.insert_or_assign("table", name, [x, 0.0, 20.0], [0.0, 0.0, 0.0])
    h = SimulationHandler(g)
    try:
        h.sync_from_graph()
        h.world.advance(0.5)
        moving = g.id_of("cube_1") or 0
        on_top = predict_place(h, moving, make_rt([400.0, 0.0, 62.0], [0, 0, 0]))
        assert on_top.stable and on_top.moved_mm < 3.0 and on_top.seconds < 1.0
        overhang = predict_place(h, moving, make_rt([430.0, 0.0, 62.0], [0, 0, 0]))
        assert not overhang.stable and overhang.outcome == "falls"
        off_table = predict_place(h, moving, make_rt([710.0, 0.0, 22.0], [0, 0, 0]))
        assert not off_table.stable
        np.testing.assert_allclose(h.body_pose("cube_0")[:3, 3], [400.0, 0.0, 20.0], atol=1.0)
    finally:
        h.close()
