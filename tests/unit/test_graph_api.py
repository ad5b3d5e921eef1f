from __future__ import annotations

from pathlib import Path

import pytest

import dsr
from dsr import (
    AttributeTypeError,
    DSRError,
    DuplicateName,
    EdgeNotFound,
    EventKind,
    Graph,
    NodeNotFound,
    Registry,
    RenameRefused,
    UnknownType,
    ValueType,
)


def test_node_crud_by_id_and_name() -> None:
    g = Graph(3)
    nid = g.insert_node("cube", "cube_1", {"pos_x": 1, "color": "red"})
    assert nid >> 32 == 3  # CORTEX layout: agent id in the high bits
    n = g.get_node("cube_1")
    assert n.id == nid and n.type == "cube" and n.creator == 3
    assert n["pos_x"] == 1.0 and isinstance(n["pos_x"], float)  # registered as float
    assert n.attrs["color"].agent_id == 3 and n.attrs["color"].timestamp > 0
    g.update_node(nid, {"pos_x": 2.5})
    assert g.get_attr("cube_1", "pos_x") == 2.5
    assert n["pos_x"] == 1.0  # snapshots do not change
    assert g.delete_attr(nid, "color") and not g.delete_attr(nid, "color")
    assert "color" not in g.get_node(nid).attrs
    g.delete_node("cube_1")
    assert g.find_node(nid) is None and "cube_1" not in g


def test_ids_are_unique_and_skip_used_ones() -> None:
    g = Graph(1)
    ids = {g.insert_node("object") for _ in range(100)}
    assert len(ids) == 100
    g2 = Graph(1)
    g2.insert_node("object", "a", id=(1 << 32) | 5)
    assert g2.insert_node("object") == (1 << 32) | 6


def test_clear_errors() -> None:
    g = Graph(1)
    g.insert_node("object", "a")
    with pytest.raises(UnknownType, match="spaceship"):
        g.insert_node("spaceship", "s")
    with pytest.raises(DuplicateName, match="'a'"):
        g.insert_node("object", "a")
    with pytest.raises(NodeNotFound, match="'ghost'"):
        g.get_node("ghost")
    with pytest.raises(KeyError):  # NodeNotFound is also a KeyError
        g.get_node(12345)
    with pytest.raises(RenameRefused):
        g.rename_node("a", "b")
    with pytest.raises(AttributeTypeError, match="pos_x"):
        g.set_attr("a", "pos_x", "not a number")
    g.set_attr("a", "my_flag", True)
    g.set_attr("a", "my_flag", 3.0)  # unregistered: the type is the write's own
    assert g.get_node("a").attrs["my_flag"].type is ValueType.FLOAT
    g.set_attr("a", "my_flag", 2)  # an int fits the float it has now
    assert g.get_node("a").attrs["my_flag"].type is ValueType.FLOAT
    with pytest.raises(AttributeTypeError, match="pos_x"):
        g.set_attr("a", "pos_x", 1, type=ValueType.INT)  # registered as FLOAT
    g.insert_node("root", "root")
    with pytest.raises(DSRError, match="root node 'root' cannot be deleted"):
        g.delete_node("root")
    with pytest.raises(NodeNotFound):
        g.insert_or_assign_edge("a", "missing", "in")
    with pytest.raises(UnknownType, match="likes"):
        g.insert_or_assign_edge("a", "a", "likes")
    with pytest.raises(EdgeNotFound):
        g.get_edge("a", "a", "in")
    with pytest.raises(DSRError):
        Graph(-1)


def test_registry_is_data_and_extendable(tmp_path: Path) -> None:
    g = Graph(1)
    assert {"RT", "virtual_RT", "grasping"} <= g.registry.edge_types
    assert g.registry.attribute_types["parent"] == dsr.ValueType.UINT64
    g.registry.add_node_type("spaceship")
    g.registry.add_edge_type("docked_at")
    g.registry.add_attribute_type("warp", dsr.ValueType.DOUBLE)
    a = g.insert_node("spaceship", "enterprise", {"warp": 9})
    b = g.insert_node("spaceship", "reliant")
    g.insert_or_assign_edge(a, b, "docked_at")
    assert g.get_attr(a, "warp") == 9.0
    assert "spaceship" not in Graph(2).registry.node_types  # per-graph copy
    with pytest.raises(AttributeTypeError):
        g.registry.add_attribute_type("warp", dsr.ValueType.INT)
    (tmp_path / "n.txt").write_text("robot\n# comment\n")
    (tmp_path / "e.txt").write_text("RT\n")
    (tmp_path / "a.txt").write_text("name 0\nspeed 8\n")
    reg = Registry.from_files(tmp_path / "n.txt", tmp_path / "e.txt", tmp_path / "a.txt")
    assert reg.node_types == {"robot"} and reg.attribute_types["speed"] == dsr.ValueType.DOUBLE


def test_edges_and_queries() -> None:
    g = Graph(1)
    a, b, c = (g.insert_node("object", x) for x in "abc")
    g.insert_or_assign_edge(a, b, "in", {"mass": 3})
    g.insert_or_assign_edge(a, c, "in")
    g.insert_or_assign_edge(c, b, "on")
    assert g.get_edge("a", "b", "in")["mass"] == 3
    g.insert_or_assign_edge(a, b, "in", {"mass": 4})  # assign keeps the edge, writes attrs
    assert g.get_edge(a, b, "in")["mass"] == 4
    assert [e.destination for e in g.out_edges(a)] == sorted([b, c])
    assert {e.origin for e in g.in_edges(b)} == {a, c}
    assert len(g.edges("in")) == 2 and g.edges("nothing") == []
    assert [n.name for n in g.nodes("object")] == ["a", "b", "c"]
    assert g.delete_edge(a, b, "in") and not g.delete_edge(a, b, "in")
    g.insert_or_assign_edge(a, b, "in")
    assert "mass" not in g.get_edge(a, b, "in").attrs  # re-inserted: no old attributes
    g.delete_node(b)
    assert g.edges() == [g.get_edge(a, c, "in")]


def test_events_fire_with_agent_ids_and_survive_failing_callbacks() -> None:
    g = Graph(9)
    seen: list[dsr.ChangeEvent] = []

    def bad(_: dsr.ChangeEvent) -> None:
        raise RuntimeError("boom")

    g.subscribe(bad)
    g.subscribe(seen.append)
    only_deletes: list[dsr.ChangeEvent] = []
    g.subscribe(only_deletes.append, {EventKind.DELETE_NODE})
    a = g.insert_node("object", "a")
    b = g.insert_node("object", "b")
    g.update_node(a, {"pos_x": 1.0, "pos_y": 2.0})
    g.insert_or_assign_edge(a, b, "in")
    g.delete_node(b)
    kinds = [e.kind for e in seen]
    assert kinds == [
        EventKind.UPDATE_NODE,
        EventKind.UPDATE_NODE,
        EventKind.UPDATE_NODE_ATTR,
        EventKind.UPDATE_EDGE,
        EventKind.DELETE_EDGE,
        EventKind.DELETE_NODE,
    ]
    assert seen[2].attrs == ("pos_x", "pos_y")
    assert all(e.agent_id == 9 and e.local for e in seen)
    assert [e.node for e in only_deletes] == [b]


def test_callbacks_may_write_the_graph() -> None:
    g = Graph(1)
    g.subscribe(
        lambda ev: (
            g.set_attr(ev.node, "color", "seen") if ev.kind is EventKind.UPDATE_NODE else None
        )
    )
    g.insert_node("object", "a")
    assert g.get_attr("a", "color") == "seen"
