"""pydsr's copy-edit-writeback (get a copy, edit its attrs, update_node) against a plain dict
model: an update removes exactly what the caller removed from its copy and writes only what
changed, on every replica."""

from __future__ import annotations

import hypothesis.strategies as st
from hypothesis import HealthCheck, settings
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from dsr import Hub
from pydsr import Attribute, DSRGraph, Edge, Node
from tests.conftest import SHARED_WORLD

WALL_ATTRS = {"color", "depth", "height", "level", "parent", "pos_x", "pos_y", "texture", "width"}


def test_updating_one_attribute_of_a_wall_keeps_the_others_on_every_replica() -> None:
    hub = Hub(seed=1)
    a = DSRGraph(0, "world", 11, str(SHARED_WORLD), transport=hub.transport())
    b = DSRGraph(0, "world", 12, transport=hub.transport(), join_timeout=0)
    hub.run_until_quiet()
    wall = a.get_node("Wall0")
    assert wall is not None and set(wall.attrs) == WALL_ATTRS
    before = {k: wall.attrs[k].value for k in wall.attrs}
    wall.attrs["color"] = Attribute("red", 11)
    assert a.update_node(wall)
    hub.run_until_quiet()
    for g in (a, b):
        after = g.get_node("Wall0")
        assert after is not None and set(after.attrs) == WALL_ATTRS
        assert after.attrs["color"].value == "red"
        assert all(after.attrs[k].value == v for k, v in before.items() if k != "color")


def test_an_update_writes_only_what_changed() -> None:
    hub = Hub(seed=2)
    a = DSRGraph(0, "world", 11, str(SHARED_WORLD), transport=hub.transport())
    hub.run_until_quiet()
    seen: list[tuple[str, ...]] = []
    a.graph.subscribe(lambda ev: seen.append(ev.attrs))
    wall = a.get_node("Wall0")
    assert wall is not None
    stamps = {k: a.graph.get_node("Wall0").attrs[k].hlc for k in wall.attrs}
    wall.attrs["width"] = Attribute(wall.attrs["width"].value, 11)  # same value: no write
    del wall.attrs["texture"]
    wall.attrs["color"] = Attribute("blue", 11)
    assert a.update_node(wall)
    now = a.graph.get_node("Wall0")
    assert "texture" not in now.attrs and now.attrs["color"].value == "blue"
    unchanged = WALL_ATTRS - {"texture", "color"}
    assert all(now.attrs[k].hlc == stamps[k] for k in unchanged)
    assert sorted(x for ev in seen for x in ev) == ["color", "texture"]


def test_edge_writeback_writes_only_what_changed() -> None:
    hub = Hub(seed=3)
    a = DSRGraph(0, "world", 11, str(SHARED_WORLD), transport=hub.transport())
    root = a.get_node_root()
    assert root is not None
    e = Edge(a.get_id_from_name("Wall0"), root.id, "in", 11)
    e.attrs["color"] = Attribute("red", 11)
    e.attrs["width"] = Attribute(3, 11)
    assert a.insert_or_assign_edge(e)
    first = a.graph.get_edge(root.id, "Wall0", "in").attrs
    copy = a.get_edge(root.id, "Wall0", "in")
    assert copy is not None
    copy.attrs["color"] = Attribute("green", 11)
    assert a.insert_or_assign_edge(copy)
    now = a.graph.get_edge(root.id, "Wall0", "in").attrs
    assert now["color"].value == "green" and now["width"].hlc == first["width"].hlc


VALUES = {
    "color": st.sampled_from(["red", "green", "blue"]),
    "pos_x": st.floats(-1e3, 1e3, allow_nan=False, width=32),
    "note": st.text(max_size=5),
    "count": st.integers(-(2**31), 2**31 - 1),
    "flag": st.booleans(),
}


class WriteBack(RuleBasedStateMachine):
    """Two replicas edit copies of one node and write them back; a dict says what must be."""

    @initialize()
    def setup(self) -> None:
        self.hub = Hub(seed=0)
        self.g = [
            DSRGraph(0, "world", 21, str(SHARED_WORLD), transport=self.hub.transport()),
            DSRGraph(0, "world", 22, transport=self.hub.transport(), join_timeout=0),
        ]
        self.hub.run_until_quiet()
        n = Node(21, "object", "thing")
        n.attrs["color"] = Attribute("red", 21)
        assert self.g[0].insert_node(n) is not None
        self.hub.run_until_quiet()
        self.model: dict[str, object] = {"color": "red"}
        self.copy: Node | None = None
        self.owner = 0

    @rule(r=st.integers(0, 1))
    def take_copy(self, r: int) -> None:
        self.copy = self.g[r].get_node("thing")
        self.owner = r
        assert self.copy is not None

    @rule(name=st.sampled_from(sorted(VALUES)), data=st.data())
    def set_in_copy(self, name: str, data: st.DataObject) -> None:
        if self.copy is not None:
            self.copy.attrs[name] = Attribute(data.draw(VALUES[name]), 21 + self.owner)

    @rule(name=st.sampled_from(sorted(VALUES)))
    def remove_from_copy(self, name: str) -> None:
        if self.copy is not None and name in self.copy.attrs:
            del self.copy.attrs[name]

    @rule()
    def write_back(self) -> None:
        if self.copy is None:
            return
        g = self.g[self.owner]
        current = g.get_node("thing")
        assert current is not None
        taken = {k: current.attrs[k].value for k in current.attrs}
        assert g.update_node(self.copy)
        # the model: what the copy holds now, minus nothing it did not remove
        self.model = {k: self.copy.attrs[k].value for k in self.copy.attrs}
        got = g.get_node("thing")
        assert got is not None
        assert {k: got.attrs[k].value for k in got.attrs} == self.model, taken
        self.hub.run_until_quiet()
        self.copy = None

    @invariant()
    def replicas_agree_with_the_model_once_quiet(self) -> None:
        if self.copy is not None:
            return
        self.hub.run_until_quiet()
        for g in self.g:
            node = g.get_node("thing")
            assert node is not None
            assert {k: node.attrs[k].value for k in node.attrs} == self.model


TestWriteBack = WriteBack.TestCase
TestWriteBack.settings = settings(
    max_examples=40,
    stateful_step_count=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
