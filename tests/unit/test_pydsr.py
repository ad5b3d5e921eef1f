"""pydsr as documented in PYDSR_API.md, quirks included."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import pydsr
from dsr.world import packaged_worlds
from pydsr import Attribute, DSRGraph, Edge, Node, inner_api, rt_api, signals

WORLD = str(packaged_worlds()["kinova_table"])


@pytest.fixture
def g() -> DSRGraph:
    return DSRGraph(0, "world", 42, WORLD, local=True)


def test_attribute_semantics() -> None:
    a = Attribute(3.5, 7)
    assert a.value == 3.5 and a.agent_id == 7 and a.timestamp > 0
    b = Attribute("x", 123, 9)
    assert b.timestamp == 123
    with pytest.raises(AttributeError):
        a.timestamp = 1  # type: ignore[misc]
    with pytest.raises(AttributeError):
        a.agent_id = 1  # type: ignore[misc]
    with pytest.raises(TypeError):
        a.value = True  # bool into a float attribute
    a.value = 4.0
    assert a.value == 4.0
    v = Attribute([1.0, 2.0], 1)
    assert isinstance(v.value, np.ndarray) and v.value.dtype == np.float32


def test_node_and_edge_classes() -> None:
    with pytest.raises(RuntimeError):
        Node(1, "not_a_type", "x")
    n = Node(1, "object", "cup")
    with pytest.raises(AttributeError):
        n.name = "other"  # type: ignore[misc]
    with pytest.raises(AttributeError):
        n.id = 5  # type: ignore[misc]
    n.agent_id = 3
    n.attrs["parent"] = Attribute(5, 1)
    assert n.attrs["parent"].value == 5  # registered uint64 wins over the int32 default
    e = Edge(2, 1, "in", 5)  # quirk: destination first
    assert (e.origin, e.destination, e.type) == (1, 2, "in")
    with pytest.raises(AttributeError):
        e.type = "RT"  # type: ignore[misc]
    e.agent_id = 8
    e.attrs["mass"] = Attribute(3, 8)
    assert len(e.attrs) == 1
    del e.attrs["mass"]
    with pytest.raises(KeyError):
        e.attrs["mass"]


def test_graph_methods_work_on_copies(g: DSRGraph, tmp_path: Path) -> None:
    root = g.get_node_root()
    assert root is not None and root.name == "root"
    n = Node(42, "cube", "cube_1")
    n.attrs["pos_x"] = Attribute(1.0, 42)
    nid = g.insert_node(n)
    assert nid is not None and nid == n.id and g.get_id_from_name("cube_1") == nid
    assert g.insert_node(Node(42, "cube", "cube_1")) is None  # the name exists
    copy = g.get_node(nid)
    assert copy is not None
    copy.attrs["pos_x"] = Attribute(2.0, 42)
    assert g.get_node(nid).attrs["pos_x"].value == 1.0  # only the copy changed
    assert g.update_node(copy)
    assert g.get_node("cube_1").attrs["pos_x"].value == 2.0
    e = Edge(nid, root.id, "in", 42)
    assert g.insert_or_assign_edge(e)
    assert not g.insert_or_assign_edge(Edge(999999, root.id, "in", 42))
    assert g.get_edge(root.id, nid, "in") is not None
    assert g.get_edge("root", "cube_1", "in") is not None
    assert any(k == (nid, "in") for k in g.get_node(root.id).edges)
    assert [x.origin for x in g.get_edges_to_id(nid)] == [root.id]
    assert len(g.get_nodes_by_type("cube")) == 1 and g.get_nodes_by_type("nope") == []
    assert g.get_edges_by_type("nope") == []
    assert g.get_name_from_id(nid) == "cube_1"
    assert g.delete_edge(root.id, nid, "in") and not g.delete_edge(root.id, nid, "in")
    out = tmp_path / "w.json"
    g.write_to_json_file(str(out), ["color"])
    assert "color" not in out.read_text() and "cube_1" in out.read_text()
    assert g.delete_node("cube_1") and not g.delete_node("cube_1")
    assert g.get_node("cube_1") is None


def test_rt_api(g: DSRGraph) -> None:
    rt = rt_api(g)
    cam = g.get_node("camera")
    cube = Node(42, "cube", "cube")
    cid = g.insert_node(cube)
    assert cam is not None and cid is not None
    rt.insert_or_assign_edge_RT(cam, cid, [0.0, 0.0, 300.0], [0.0, 0.0, 0.0])
    got = g.get_node(cid)
    assert got.attrs["parent"].value == cam.id and got.attrs["level"].value == 5
    edge = rt.get_edge_RT(cam, cid)
    assert edge is not None
    assert np.allclose(rt.get_edge_RT_as_rtmat(edge)[:3, 3], [0, 0, 300])
    assert np.allclose(rt.get_RT_pose_from_parent(got)[:3, 3], [0, 0, 300])
    assert np.allclose(rt.get_translation(cam.id, cid), [0, 0, 300])


def test_inner_api_first_positional_is_the_destination(g: DSRGraph) -> None:
    inner = inner_api(g)
    cam_in_root = inner.transform("root", "camera")
    assert np.allclose(cam_in_root, [437, -3, 650], atol=1e-3)
    # a vector is a point in the second frame, returned in the first
    p = inner.transform("root", [0.0, 0.0, 100.0], "camera")
    assert p is not None and np.isclose(p[2], 550, atol=1e-3)  # the camera looks down
    assert np.allclose(inner.transform(orig="root", dest="camera"), cam_in_root)
    axis = inner.transform_axis("root", "camera")
    assert axis is not None and axis.shape == (6,)
    m = inner.get_transformation_matrix("root", "camera")
    assert np.allclose(inner.get_rotation_matrix("root", "camera"), m[:3, :3])
    assert np.allclose(inner.get_translation_vector("root", "camera"), m[:3, 3])
    assert inner.get_euler_xyz_angles("root", "camera").shape == (3,)
    g.insert_node(Node(42, "object", "floating"))
    assert inner.transform("root", "floating") is None


def test_inner_api_gives_a_transform_at_an_instant(g: DSRGraph) -> None:
    from dsr import OutsideHistory

    inner, rt = inner_api(g), rt_api(g)
    cam = g.get_node("camera")
    assert cam is not None
    cube = g.get_node(g.insert_node(Node(42, "cube", "cube")))
    rt.insert_or_assign_edge_RT(cam, cube.id, [0.0, 0.0, 300.0], [0.0, 0.0, 0.0])
    first = rt.get_edge_RT(cam, cube.id).attrs["rt_translation"].timestamp
    rt.insert_or_assign_edge_RT(cam, cube.id, [0.0, 0.0, 400.0], [0.0, 0.0, 0.0])
    second = rt.get_edge_RT(cam, cube.id).attrs["rt_translation"].timestamp
    half = first + (second - first) // 2
    m = inner.get_transformation_matrix_at("camera", "cube", half)
    expect = 300.0 + 100.0 * (half - first) / (second - first)
    assert np.isclose(m[2, 3], expect, atol=1e-6)
    with pytest.raises(OutsideHistory, match="'camera' -> 'cube'"):
        inner.get_transformation_matrix_at("camera", "cube", first - 1)


def test_signals(g: DSRGraph) -> None:
    calls: dict[str, list[tuple[object, ...]]] = {}
    for s in ("UPDATE_NODE", "UPDATE_NODE_ATTR", "UPDATE_EDGE", "DELETE_EDGE", "DELETE_NODE"):
        signals.connect(g, getattr(signals, s), lambda *a, s=s: calls.setdefault(s, []).append(a))
    n = Node(42, "cube", "c")
    nid = g.insert_node(n)
    copy = g.get_node(nid)
    copy.attrs["pos_x"] = Attribute(1.0, 42)
    g.update_node(copy)
    g.insert_or_assign_edge(Edge(nid, g.get_id_from_name("root"), "in", 42))
    g.delete_node(nid)
    assert calls["UPDATE_NODE"] == [(nid, "cube")]
    assert calls["UPDATE_NODE_ATTR"] == [(nid, ["pos_x"])]
    assert calls["UPDATE_EDGE"] == [(g.get_id_from_name("root"), nid, "in")]
    assert calls["DELETE_EDGE"] == [(g.get_id_from_name("root"), nid, "in")]
    assert calls["DELETE_NODE"] == [(nid,)]


def test_several_graphs_in_one_process() -> None:
    a = DSRGraph(0, "a", 1, WORLD, local=True)
    b = DSRGraph(0, "b", 2, WORLD, local=True)
    a.delete_node("table")
    assert b.get_node("table") is not None
    assert pydsr.DSRGraph(0, "c", 3, local=True).get_node_root() is None
