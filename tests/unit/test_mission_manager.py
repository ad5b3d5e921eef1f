"""The mission manager: missions checked against the vocabulary, the intention under mind,
ended when the planner says so, with a bounded history and periodic missions."""

from __future__ import annotations

import json

import pytest

from agents.mission.vocabulary import Mission, MissionError, parse_mission
from agents.mission_manager import HISTORY, INTENTION, MissionManager, parse_schedule, read_history
from dsr import Graph
from dsr.world import load_world, packaged_worlds


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _world(cubes: int = 2) -> Graph:
    g = Graph(1, "m")
    load_world(g, packaged_worlds()["kinova_table"])
    for i in range(cubes):
        g.insert_node("cube", f"cube_{i}")
    return g


def _ask(g: Graph, m: MissionManager, text: str) -> str:
    g.set_attr("mind", "mission_request", text)
    m.poll()
    return str(g.get_attr("mind", "mission_status"))


def test_the_vocabulary_takes_four_missions_and_refuses_the_rest_with_a_reason() -> None:
    g = _world()
    assert parse_mission("pick cube_0", g) == Mission("pick", "cube_0")
    assert parse_mission("place cube_0 on cube_1", g) == Mission("place", "cube_0", "cube_1")
    assert parse_mission("place cube_0 on table at 500 -20.5", g).at == (500.0, -20.5)
    assert parse_mission("look at table", g) == Mission("look", "table")
    assert parse_mission("go home", g) == Mission("home")
    assert parse_mission("place cube_1 on table at 1 2", g).text == "place cube_1 on table at 1 2"
    refused = {
        "juggle cube_0": "unknown verb 'juggle'",
        "pick cube_9": "no node 'cube_9'",
        "pick table": "is a table, not one of cube",
        "pick cube_0 cube_1": "one object",
        "place cube_0 on cube_0": "on itself",
        "place cube_0 on mind": "target 'mind' is a transform",
        "place cube_0 cube_1": "place OBJECT on TARGET",
        "place cube_0 on table at x 2": "must be numbers",
        "place cube_0 on table at 1e9 2": "within",
        "place cube_0 on table at nan 2": "finite",
        "look cube_0": "look at OBJECT",
        "go work": "'go home'",
        "   ": "empty mission",
    }
    for text, why in refused.items():
        with pytest.raises(MissionError, match=why):
            parse_mission(text, g)


def test_a_mission_becomes_the_intention_and_clearing_it_removes_it() -> None:
    g = _world()
    m = MissionManager(g)
    assert _ask(g, m, "pick cube_0") == "active: pick cube_0"
    node = g.get_node(INTENTION)
    assert node.type == "intention" and node.get("intention_text") == "pick cube_0"
    assert g.rt.parent_of(INTENTION) == g.id_of("mind")
    assert g.find_edge("mind", INTENTION, "has_intention") is not None
    assert _ask(g, m, "pick cube_9") == "refused: no node 'cube_9' in the graph"
    assert g.get_node(INTENTION).get("intention_text") == "pick cube_0"  # a refusal keeps it
    assert _ask(g, m, "juggle table").startswith("refused: unknown verb 'juggle'; known:")
    assert _ask(g, m, "") == "idle"
    assert not g.has_node(INTENTION)
    assert [(h["text"], h["outcome"]) for h in read_history(g)] == [("pick cube_0", "cancelled")]
    with pytest.raises(ValueError, match="mind"):
        MissionManager(Graph(2, "empty"))


def test_the_same_request_twice_is_two_missions() -> None:
    g = _world()
    m = MissionManager(g)
    _ask(g, m, "pick cube_0")
    first = g.get_attr(INTENTION, "intention_since")
    _ask(g, m, "pick cube_0")  # asked again: a new mission replaces the first
    assert g.get_attr(INTENTION, "intention_since") != first
    assert [h["outcome"] for h in read_history(g)] == ["replaced"]


def test_the_planners_outcome_ends_the_mission_deletes_its_plan_and_is_recorded() -> None:
    g = _world()
    clock = Clock()
    m = MissionManager(g, clock=clock)
    _ask(g, m, "pick cube_0")
    action = g.insert_node("action", None, {"action_kind": "close"})
    g.insert_or_assign_edge(INTENTION, action, "has_action")
    clock.t = 4.25
    g.set_attr(INTENTION, "plan_state", "achieved")
    m.poll()
    assert not g.has_node(INTENTION) and not g.has_node(action)
    assert g.get_attr("mind", "mission_status") == "done: pick cube_0 (4.2 s)"
    _ask(g, m, "place cube_0 on cube_1")
    g.update_node(INTENTION, {"plan_state": "failed", "plan_reason": "cube_1 is on cube_0"})
    m.poll()
    assert g.get_attr("mind", "mission_status") == (
        "failed: place cube_0 on cube_1: cube_1 is on cube_0"
    )
    hist = read_history(g)
    assert [(h["outcome"], h["reason"]) for h in hist] == [
        ("achieved", ""),
        ("failed", "cube_1 is on cube_0"),
    ]
    assert hist[0]["seconds"] == 4.25
    for _ in range(HISTORY + 5):  # bounded
        _ask(g, m, "go home")
    assert len(read_history(g)) == HISTORY


def test_periodic_missions_start_when_due_and_no_mission_runs() -> None:
    g = _world()
    clock = Clock()
    m = MissionManager(g, clock=clock)
    g.set_attr("mind", "mission_schedule", json.dumps([{"every_s": 30, "text": "look at cube_0"}]))
    m.poll()
    assert not g.has_node(INTENTION)  # the first one after one period
    clock.t = 30.0
    m.poll()
    assert g.get_attr(INTENTION, "intention_text") == "look at cube_0"
    g.set_attr(INTENTION, "plan_state", "achieved")
    m.poll()
    _ask(g, m, "pick cube_1")  # a mission of a person runs: the due one waits for it
    clock.t = 61.0
    m.poll()
    assert g.get_attr(INTENTION, "intention_text") == "pick cube_1"
    g.set_attr(INTENTION, "plan_state", "achieved")
    m.poll()
    m.poll()
    assert g.get_attr(INTENTION, "intention_text") == "look at cube_0"
    g.set_attr("mind", "mission_schedule", '[{"every_s": 0.1, "text": "go home"}]')
    m.poll()
    assert str(g.get_attr("mind", "mission_status")).startswith("refused: mission_schedule")
    with pytest.raises(ValueError, match="JSON"):
        parse_schedule("{")
    assert parse_schedule("") == []
