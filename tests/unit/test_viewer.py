"""The viewer's parts without a browser: the change log, the panes' data, the edits, the 3D
content and the camera images."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agents.viewer.changes import ChangeLog
from agents.viewer.edits import Editor, EditRefused, parse_text
from agents.viewer.frames import depth_image, encode_jpeg
from agents.viewer.scene3d import scene_items, subtree
from agents.viewer.views import (
    agents_status,
    attribute_rows,
    chart_options,
    edge_id,
    edge_pose,
    parse_edge_id,
    type_tree,
)
from dsr import Graph
from dsr.values import ValueType
from dsr.world import load_world, packaged_worlds

LAB = (
    Path(__file__).resolve().parents[3] / "shared" / "worlds" / "autonomyLab_objects.simscene.json"
)


def _kinova(agent: int = 3) -> Graph:
    g = Graph(agent)
    load_world(g, packaged_worlds()["kinova_table"], register_types=True)
    return g


# --- the change log -------------------------------------------------------------------------


def test_the_log_tells_a_page_what_changed_since_it_last_drew() -> None:
    g = _kinova()
    log = ChangeLog(g)
    first = log.since(0)
    assert first.full and first.structure  # a new page draws everything
    v = log.version
    g.set_attr("camera", "cam_rgb_focalx", 700)
    ch = log.since(v)
    assert ch.nodes == {g.id_of("camera")} and not ch.structure and not ch.full
    assert not log.since(ch.version)  # nothing since
    v = ch.version
    g.set_attr("camera", "pos_x", 12.0)  # the layout: the graph view redraws
    assert log.since(v).structure
    v = log.version
    nid = g.insert_node("object", "thing")
    ch = log.since(v)
    assert ch.structure and nid in ch.nodes
    v = log.version
    g.delete_node(nid)
    ch = log.since(v)
    assert ch.structure and ch.deleted_nodes == {nid} and nid not in ch.nodes
    log.close()


def test_a_burst_of_writes_is_one_change_per_element() -> None:
    g = _kinova()
    log = ChangeLog(g)
    v = log.version
    for i in range(500):
        g.rt.insert_or_assign("arm_base", "gripper", [float(i), 0.0, 0.0], [0.0, 0.0, 0.0])
    ch = log.since(v)
    assert ch.edges == {(g.id_of("arm_base"), g.id_of("gripper"), "RT")}
    assert not ch.structure
    log.close()


def test_a_page_behind_the_logs_horizon_redraws_everything() -> None:
    g = Graph(1)
    log = ChangeLog(g, max_entries=10)
    v = log.version + 1
    for i in range(30):
        g.insert_node("object", f"n{i}")
    assert log.since(v).full
    assert not log.since(log.version).full
    log.close()


def test_the_update_rate_of_each_writer() -> None:
    now = [100.0]
    g = Graph(7)
    log = ChangeLog(g, rate_window_s=2.0, clock=lambda: now[0])
    nid = g.insert_node("object", "x")
    for i in range(20):
        g.set_attr(nid, "v", i)
    assert log.rate_of(7) == pytest.approx(21 / 2.0)
    now[0] += 5.0
    assert log.rate_of(7) == 0.0
    assert log.rate_of(99) == 0.0
    log.close()


# --- the panes' data ----------------------------------------------------------------------


def test_the_graph_view_has_every_node_and_edge_and_hides_what_is_hidden() -> None:
    g = _kinova()
    g.registry.add_edge_type("looking")
    g.insert_or_assign_edge("camera", "camera", "looking")  # a self-loop
    g.insert_or_assign_edge("kinova_gen3", "table", "in")  # a second edge beside "on"
    series = chart_options(g)["series"][0]
    assert {d["name"] for d in series["data"]} == {n.name for n in g.nodes()}
    ids = {lk["id"] for lk in series["links"]}
    assert {edge_id((e.origin, e.destination, e.type)) for e in g.edges()} == ids
    assert series["autoCurveness"] and series["edgeSymbol"] == ["none", "arrow"]
    cam = g.id_of("camera")
    assert cam is not None
    hidden = chart_options(g, hidden={cam})["series"][0]
    assert "camera" not in {d["name"] for d in hidden["data"]}
    assert not any(str(cam) in (lk["source"], lk["target"]) for lk in hidden["links"])
    by_type = chart_options(g, hidden_types={"rgbd"})["series"][0]
    assert "camera" not in {d["name"] for d in by_type["data"]}


def test_a_stored_layout_is_drawn_as_it_is_only_when_every_node_has_one() -> None:
    g = _kinova()
    assert chart_options(g)["series"][0]["layout"] == "force"
    for i, n in enumerate(g.nodes()):
        g.update_node(n.id, {"pos_x": float(i * 10), "pos_y": float(-i)})
    series = chart_options(g)["series"][0]
    assert series["layout"] == "none"
    root = next(d for d in series["data"] if d["name"] == "root")
    assert (root["x"], root["y"]) == (0.0, 0.0)
    assert next(d for d in series["data"] if d["name"] == "table")["itemStyle"]["color"] == "Brown"


def test_edge_ids_round_trip_and_junk_is_no_edge() -> None:
    assert parse_edge_id(edge_id((12, 34, "RT"))) == (12, 34, "RT")
    assert parse_edge_id(edge_id((1, 2, "a|b"))) == (1, 2, "a|b")
    for junk in ("", "1|2", "x|2|RT", "1|2|", "-1|2|RT"):
        assert parse_edge_id(junk) is None


def test_the_tree_groups_nodes_by_type() -> None:
    g = _kinova()
    tree = {b["id"]: b for b in type_tree(g)}
    assert tree["type:rgbd"]["label"] == "rgbd (1)"
    assert [c["label"] for c in tree["type:rgbd"]["children"]] == ["camera"]
    assert sum(len(b["children"]) for b in tree.values()) == len(g.nodes())


def test_attribute_rows_show_vectors_and_edit_only_scalars() -> None:
    g = Graph(1)
    nid = g.insert_node(
        "object", "o", {"f": 1.5, "name_text": "x", "vec": np.arange(20, dtype=np.float32)}
    )
    g.set_attr(nid, "blob", b"\x00\x01", type=ValueType.BYTES)
    rows = {r["name"]: r for r in attribute_rows(g.get_node(nid).attrs)}
    assert rows["f"]["editable"] and rows["name_text"]["editable"]
    assert not rows["vec"]["editable"] and "20 values" in rows["vec"]["value"]
    assert not rows["blob"]["editable"] and rows["blob"]["value"] == "2 bytes"
    assert rows["f"]["writer"] == 1


def test_an_rt_edge_shows_its_pose_to_the_parent_and_to_root() -> None:
    g = _kinova()
    e = g.get_edge("gripper", "camera", "RT")
    local = edge_pose(g, e)
    assert local is not None and local["frame"] == "parent"
    assert local["translation_mm"] == [17.0, 107.0, -150.0]
    world = edge_pose(g, e, relative_to_root=True)
    assert world is not None and world["frame"] == "root"
    want = g.rt.world_pose("camera")[:3, 3]
    assert np.allclose(world["translation_mm"], want, atol=1e-3)
    deg = world["rotation_deg"]
    assert np.allclose(np.radians(deg), world["rotation_rad"], atol=1e-4)
    assert edge_pose(g, g.get_edge("kinova_gen3", "table", "on")) is None


def test_a_virtual_rt_edge_shows_its_pose_composed_with_its_parents() -> None:
    g = _kinova()
    cube = g.insert_node("cube", "cube_0")
    g.rt.insert_or_assign("table", cube, [10.0, 0.0, 20.0], [0.0, 0.0, 0.0])
    g.rt.set_virtual("table", cube, [12.0, 0.0, 20.0], [0.0, 0.0, 0.0])
    e = g.get_edge("table", cube, "virtual_RT")
    world = edge_pose(g, e, relative_to_root=True)
    assert world is not None
    table = g.rt.world_pose("table")[:3, 3]
    assert np.allclose(world["translation_mm"], table + [12.0, 0.0, 20.0], atol=1e-3)


def test_an_agent_gone_keeps_its_light_turned_off() -> None:
    g = Graph(1)
    g.insert_node("agent", "agent_5", {"agent_id": 5, "agent_name": "arm", "agent_start_time": 1})
    seen: dict[int, tuple[str, str]] = {}
    rows = agents_status(g, seen, lambda _a: 3.0, now_ns=2_000_000_001)
    assert [(r.name, r.alive, r.rate_hz) for r in rows] == [("arm", True, 3.0)]
    assert rows[0].uptime_s == pytest.approx(2.0)
    g.delete_node("agent_5")
    rows = agents_status(g, seen, lambda _a: 0.0, now_ns=3_000_000_000)
    assert [(r.name, r.alive, r.uptime_s) for r in rows] == [("arm", False, None)]


# --- edits ----------------------------------------------------------------------------------


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_any_finite_number_typed_in_a_float_cell_is_that_number(x: float) -> None:
    assert parse_text(ValueType.DOUBLE, repr(x), "a") == x


@given(st.text().filter(lambda t: not _is_number(t)))
def test_text_that_is_no_number_is_refused_in_a_number_cell(text: str) -> None:
    with pytest.raises(EditRefused):
        parse_text(ValueType.FLOAT, text, "a")


def _is_number(t: str) -> bool:
    try:
        return math.isfinite(float(t))
    except ValueError:
        return False


@pytest.mark.parametrize(
    ("vtype", "text", "want"),
    [
        (ValueType.INT, " 42 ", 42),
        (ValueType.UINT64, "18446744073709551615", 2**64 - 1),
        (ValueType.BOOL, "True", True),
        (ValueType.BOOL, "off", False),
        (ValueType.STRING, " keep spaces ", " keep spaces "),
    ],
)
def test_text_becomes_a_value_of_the_cells_type(vtype: ValueType, text: str, want: object) -> None:
    assert parse_text(vtype, text, "a") == want


@pytest.mark.parametrize(
    ("vtype", "text"),
    [
        (ValueType.INT, "1.5"),
        (ValueType.INT, str(2**31)),
        (ValueType.UINT, "-1"),
        (ValueType.BOOL, "maybe"),
        (ValueType.FLOAT, "nan"),
        (ValueType.DOUBLE, "inf"),
        (ValueType.VEC3, "1 2 3"),
        (ValueType.BYTES, "00"),
    ],
)
def test_text_that_does_not_fit_the_cell_is_refused(vtype: ValueType, text: str) -> None:
    with pytest.raises(EditRefused):
        parse_text(vtype, text, "a")


def test_an_accepted_edit_keeps_the_attributes_type_and_the_viewers_id() -> None:
    g = _kinova(agent=77)
    ed = Editor(g)
    msg = ed.set_node_attr("camera", "cam_rgb_focalx", "640")
    assert "640" in msg
    a = g.get_node("camera").attrs["cam_rgb_focalx"]
    assert (a.value, a.type, a.agent_id) == (640, ValueType.INT, 77)
    assert g.get_node("table").attrs["width"].type is ValueType.INT  # as the world file has it
    with pytest.raises(EditRefused, match="not one"):
        ed.set_node_attr("table", "width", "1500.5")


def test_refused_edits_write_nothing() -> None:
    g = _kinova()
    ed = Editor(g)
    before = g.state_digest()
    for bad in (
        lambda: ed.set_node_attr("camera", "cam_rgb_focalx", "wide"),
        lambda: ed.set_node_attr("camera", "no_such_attr", "1"),
        lambda: ed.set_node_attr("nobody", "x", "1"),
        lambda: ed.insert_node("object", "table"),
        lambda: ed.insert_node("object", "  "),
        lambda: ed.insert_node("no_such_type", "fresh"),
        lambda: ed.move("camera", math.nan, 0.0),
        lambda: ed.delete_node("nobody"),
    ):
        with pytest.raises(EditRefused):
            bad()
    assert g.state_digest() == before


def test_a_read_only_editor_refuses_every_write() -> None:
    g = _kinova()
    ed = Editor(g, read_only=True)
    before = g.state_digest()
    for write in (
        lambda: ed.set_node_attr("camera", "cam_rgb_focalx", "600"),
        lambda: ed.set_edge_attr(
            (g.id_of("arm_base"), g.id_of("gripper"), "RT"), "rt_translation", "0"
        ),
        lambda: ed.insert_node("object", "fresh"),
        lambda: ed.delete_node("camera"),
        lambda: ed.move("camera", 1.0, 2.0),
    ):
        with pytest.raises(EditRefused, match="read-only"):
            write()
    assert g.state_digest() == before


def test_insert_move_and_delete_through_the_editor() -> None:
    g = _kinova()
    ed = Editor(g)
    nid = ed.insert_node("object", "marker", parent="table")
    assert g.rt.parent_of(nid) == g.id_of("table")
    ed.move(nid, 10.0, -5.0)
    assert (g.get_attr(nid, "pos_x"), g.get_attr(nid, "pos_y")) == (10.0, -5.0)
    key = (g.id_of("arm_base"), g.id_of("gripper"), "RT")
    with pytest.raises(EditRefused, match="shown, not edited"):
        ed.set_edge_attr(key, "rt_translation", "1")
    ed.delete_node(nid)
    assert not g.has_node("marker")


# --- the 3D view --------------------------------------------------------------------------


def test_the_kinova_world_in_3d() -> None:
    g = _kinova()
    items = {it.name: it for it in scene_items(g) if it.shape != "link"}
    table = items["table"]
    assert table.shape == "box" and table.size == pytest.approx((1.4, 0.8, 0.02))
    assert items["camera"].shape == "box"
    assert items["root"].shape == "axes"
    gripper_world = g.rt.world_pose("gripper")[:3, 3] / 1000.0
    assert np.allclose(items["gripper"].position, gripper_world)
    link = next(it for it in scene_items(g) if it.shape == "link")
    assert np.allclose(link.end, gripper_world)
    assert np.allclose(link.position, g.rt.world_pose("arm_base")[:3, 3] / 1000.0)


def test_both_opinions_of_a_cube_are_drawn_apart() -> None:
    g = _kinova()
    cube = g.insert_node("cube", "cube_0", {"cube_size": 40.0})
    g.rt.insert_or_assign("camera", cube, [0.0, 0.0, 300.0], [0.0, 0.0, 0.0])
    g.rt.set_virtual("table", cube, [100.0, 0.0, 20.0], [0.0, 0.0, 0.0])
    mine = [it for it in scene_items(g) if it.node == cube]
    assert {it.opinion for it in mine} == {"perceived", "simulator"}
    seen = next(it for it in mine if it.opinion == "perceived")
    sim = next(it for it in mine if it.opinion == "simulator")
    assert seen.size == pytest.approx((0.04, 0.04, 0.04)) == sim.size
    assert np.allclose(seen.position, g.rt.world_pose(cube)[:3, 3] / 1000.0)
    want = (g.rt.world_pose("table")[:3, 3] + [100.0, 0.0, 20.0]) / 1000.0
    assert np.allclose(sim.position, want)
    # a redraw of what moved: the cube's subtree only
    only = subtree(g, {cube})
    assert {it.node for it in scene_items(g, only)} == {cube}


@pytest.mark.skipif(not LAB.exists(), reason="the shared CORTEX world is beside the project")
def test_a_cortex_lab_world_in_3d(tmp_path: Path) -> None:
    g = Graph(4)
    load_world(g, LAB, register_types=True)
    items = {it.name: it for it in scene_items(g)}
    wall = items["Wall2"]
    assert wall.shape == "box" and wall.size == pytest.approx((0.12, 2.49, 2.4))
    assert items["viriato_mesh"].shape == "box"  # its .ive file is not here
    stl = tmp_path / "part.stl"
    stl.write_text("solid x\nendsolid x\n")
    g.set_attr("viriato_mesh", "path", str(stl))
    assert {it.name: it for it in scene_items(g)}["viriato_mesh"].shape == "stl"


# --- camera images --------------------------------------------------------------------------


def test_depth_is_grey_near_bright_and_no_reading_black() -> None:
    d = np.array([[500, 1000], [1500, 0]], dtype=np.uint16)
    img = depth_image(d)
    assert img.dtype == np.uint8
    assert img[0, 0] > img[0, 1] > img[1, 0] and img[1, 1] == 0
    metres = depth_image(d.astype(np.float32) / 1000.0)
    assert np.array_equal(img, metres)
    assert not depth_image(np.zeros((4, 4), np.uint16)).any()


def test_a_frame_encodes_to_a_jpeg_of_its_size() -> None:
    from PIL import Image

    rgb = np.zeros((48, 64, 3), np.uint8)
    rgb[..., 0] = 200
    out = Image.open(io.BytesIO(encode_jpeg(rgb)))
    assert out.format == "JPEG" and out.size == (64, 48)
    assert (
        Image.open(io.BytesIO(encode_jpeg(depth_image(np.ones((48, 64), np.uint16))))).mode == "L"
    )


def test_a_big_graph_is_laid_on_a_circle_and_labels_its_edges_on_hover() -> None:
    from agents.viewer.views import EDGE_LABELS_MAX, FORCE_MAX

    g = Graph(1)
    root = g.insert_node("root", "root")
    for i in range(max(FORCE_MAX, EDGE_LABELS_MAX) + 1):
        n = g.insert_node("object", f"n{i}")
        g.rt.insert_or_assign(root, n, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    series = chart_options(g)["series"][0]
    assert series["layout"] == "circular"
    assert not series["edgeLabel"]["show"] and series["emphasis"]["edgeLabel"]["show"]
    small = chart_options(_kinova())["series"][0]
    assert small["layout"] == "force" and small["edgeLabel"]["show"]


class _Obj:
    def __init__(self, scene: _Scene, shape: str) -> None:
        self.scene, self.shape, self.pos = scene, shape, (0.0, 0.0, 0.0)
        scene.alive.add(self)

    def move(self, x: float, y: float, z: float) -> _Obj:
        self.pos = (x, y, z)
        return self

    def rotate_R(self, _r: object) -> _Obj:
        return self

    def material(self, *_a: object, **_k: object) -> _Obj:
        return self

    def with_name(self, _n: str) -> _Obj:
        return self

    def delete(self) -> None:
        self.scene.alive.discard(self)


class _Scene:
    """Records what a ScenePane makes of it (NiceGUI's ui.scene, without a browser)."""

    def __init__(self) -> None:
        self.alive: set[_Obj] = set()

    def __enter__(self) -> _Scene:
        return self

    def __exit__(self, *_: object) -> None:
        return None

    def box(self, *_a: object, **_k: object) -> _Obj:
        return _Obj(self, "box")

    def sphere(self, *_a: object, **_k: object) -> _Obj:
        return _Obj(self, "sphere")

    def stl(self, *_a: object, **_k: object) -> _Obj:
        return _Obj(self, "stl")

    def axes_helper(self, *_a: object, **_k: object) -> _Obj:
        return _Obj(self, "axes")

    def line(self, *_a: object, **_k: object) -> _Obj:
        return _Obj(self, "line")


def test_the_3d_pane_moves_adds_and_deletes_what_the_graph_does() -> None:
    from agents.viewer.scene_pane import ScenePane

    g = _kinova()
    scene = _Scene()
    pane = ScenePane(scene)
    pane.redraw(g)
    n_world = len(scene.alive)
    cube = g.insert_node("cube", "cube_0")
    g.rt.insert_or_assign("table", cube, [0.0, 0.0, 20.0], [0.0, 0.0, 0.0])
    g.rt.set_virtual("table", cube, [5.0, 0.0, 20.0], [0.0, 0.0, 0.0])
    pane.redraw(g, subtree(g, {cube}))
    assert len(scene.alive) == n_world + 2  # the perceived cube and the simulator's
    g.rt.insert_or_assign("table", cube, [100.0, 0.0, 20.0], [0.0, 0.0, 0.0])
    pane.redraw(g, subtree(g, {cube}))
    assert len(scene.alive) == n_world + 2  # moved, not added
    assert pane.objects[str(cube)].pos[0] == pytest.approx(g.rt.world_pose(cube)[0, 3] / 1000.0)
    g.delete_edge("table", cube, "virtual_RT")  # the simulator withdraws its opinion
    pane.redraw(g, {cube})
    assert f"{cube}:sim" not in pane.objects and len(scene.alive) == n_world + 1
    g.delete_node(cube)
    pane.redraw(g, {cube})
    assert len(scene.alive) == n_world
