"""The deliberative loop in one process on simulated time (:class:`agents.mission.cell.Cell`):
missions carried out by the simulated arm in the truth world, checked against the truth."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from agents.mission.cell import Cell
from agents.mission.planner import INTENTION
from agents.mission_manager import read_history

pytest.importorskip("cv2")
pytestmark = pytest.mark.slow


@pytest.fixture
def cell() -> Iterator[Cell]:
    c = Cell(3, seed=11)
    c.settle()
    yield c
    c.close()


def _xy(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a[:2, 3] - b[:2, 3]))


def test_a_stack_and_a_place_on_the_table_end_within_10_mm_and_the_intention_goes(
    cell: Cell,
) -> None:
    r = cell.run("place cube_1 on cube_0")
    assert r.status.startswith("done: place cube_1 on cube_0"), r
    low, top = cell.truth("cube_0"), cell.truth("cube_1")
    assert _xy(low, top) <= 10.0 and abs(top[2, 3] - low[2, 3] - 40.0) <= 10.0
    assert [p.split(":")[0] for p in r.plan] == [
        f"{k} cube_1"
        for k in ("open", "approach", "descend", "close", "lift")
        + ("carry", "descend", "release", "retreat", "look")
    ]
    r = cell.run("place cube_2 on table at 330 120")
    assert r.status.startswith("done"), r
    placed = cell.truth("cube_2")
    assert float(np.hypot(placed[0, 3] - 330, placed[1, 3] - 120)) <= 10.0
    assert abs(placed[2, 3] - 20.0) <= 2.0
    assert not cell.g.has_node(INTENTION) and not cell.g.nodes("action")
    assert [h["outcome"] for h in read_history(cell.g)] == ["achieved", "achieved"]
    assert cell.g.find_edge("gripper", "cube_2", "grasping") is None  # let go in the belief
    r = cell.run("place cube_0 on table at 300 0")  # under the tower: refused, with why
    assert r.status == "failed: place cube_0 on table at 300 0: cube_1 is on cube_0: move it first"


def test_an_unstable_place_is_refused_before_the_arm_moves(cell: Cell) -> None:
    before = cell.arm.tool_pose()
    truth = {n: cell.truth(n) for n in ("cube_0", "cube_1")}
    r = cell.run("place cube_1 on cube_0 at 30 0")
    assert r.status.startswith("failed: place cube_1 on cube_0 at 30 0: refused:"), r
    assert "predicted to fall" in r.status and r.plan == []
    assert np.allclose(cell.arm.tool_pose(), before, atol=1e-6)
    assert all(np.allclose(cell.truth(n), truth[n], atol=0.5) for n in truth)
    assert cell.run("place cube_1 on cube_0 at 8 0").status.startswith("done")  # stable


def test_a_cube_moved_during_the_pick_is_replanned_for_and_still_picked() -> None:
    c = Cell(2, seed=3, script=("approach cube_1 move 60 -40",))
    try:
        c.settle()
        was = c.truth("cube_1")
        r = c.run("pick cube_1")
        assert r.status.startswith("done: pick cube_1"), r
        assert c.planner.replans >= 1
        held = c.truth("cube_1")
        assert held[2, 3] > 100.0 and _xy(held, was) > 50.0  # taken from where it went
        assert c.g.find_edge("gripper", "cube_1", "grasping") is not None
    finally:
        c.close()


def test_a_cube_taken_away_ends_the_mission_with_a_reason_and_never_hangs() -> None:
    c = Cell(2, seed=3, script=("approach cube_1 remove",))
    try:
        c.settle()
        r = c.run("pick cube_1", timeout_s=90.0)
        assert r.status.startswith("failed: pick cube_1: gave up after 3 replans"), r
        assert "closed on nothing" in r.status
        assert not c.g.has_node(INTENTION)
    finally:
        c.close()


def test_the_mission_is_refused_for_an_object_never_perceived(cell: Cell) -> None:
    cell.g.insert_node("cube", "cube_7")
    assert (
        cell.run("pick cube_7").status
        == "failed: pick cube_7: cube_7 has no pose: it was never perceived"
    )
    assert cell.run("go home").status.startswith("done: go home")
