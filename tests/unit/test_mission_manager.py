"""The mission manager keeps the current intention under mind."""

from __future__ import annotations

import pytest

from agents.mission_manager import INTENTION, MissionManager
from dsr import Graph
from dsr.world import load_world, packaged_worlds


def test_a_mission_becomes_the_intention_and_clearing_it_removes_it() -> None:
    g = Graph(1, "m")
    load_world(g, packaged_worlds()["kinova_table"])
    m = MissionManager(g)
    g.set_attr("mind", "mission_request", "watch table")
    m.poll()
    node = g.get_node(INTENTION)
    assert node.type == "intention" and node.get("intention_text") == "watch table"
    assert g.rt.parent_of(INTENTION) == g.id_of("mind")
    assert g.find_edge("mind", INTENTION, "has_intention") is not None
    assert g.get_attr("mind", "mission_status") == "active: watch table"
    g.set_attr("mind", "mission_request", "pick cube_9")  # no such node: refused, kept
    m.poll()
    assert g.get_attr("mind", "mission_status") == "refused: no node 'cube_9'"
    assert g.get_node(INTENTION).get("intention_text") == "watch table"
    g.set_attr("mind", "mission_request", "juggle table")
    m.poll()
    assert str(g.get_attr("mind", "mission_status")).startswith("refused: unknown verb")
    g.set_attr("mind", "mission_request", "")
    m.poll()
    assert not g.has_node(INTENTION) and g.get_attr("mind", "mission_status") == "idle"
    with pytest.raises(ValueError, match="mind"):
        MissionManager(Graph(2, "empty"))
