"""The viewer's web page (NiceGUI): one :class:`PageView` per browser tab.

Every pane is drawn from the viewer's own replica by :mod:`agents.viewer.views` and
:mod:`agents.viewer.scene3d`. A timer at the page's frame rate asks the change log what changed
since it last drew and redraws only that: the graph view's shape when nodes or edges came or
went (a flash of the items that changed otherwise), the open panel when its element changed,
the 3D shapes under what moved, the camera image when a new frame came. Edits go through
:class:`~agents.viewer.edits.Editor`; a refused one shows its reason and writes nothing.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from typing import Any

from nicegui import ui

from agents.viewer.changes import ChangeLog
from agents.viewer.edits import Editor, EditRefused
from agents.viewer.frames import Frames
from agents.viewer.playback import Playback
from agents.viewer.scene3d import subtree
from agents.viewer.scene_pane import ScenePane
from agents.viewer.views import (
    agents_status,
    attribute_rows,
    chart_options,
    edge_id,
    edge_pose,
    parse_edge_id,
    type_tree,
)
from dsr import RT, VIRTUAL_RT, EdgeKey, Graph
from dsr.errors import DSRError
from dsr.world import dump_world

__all__ = ["PageView", "ViewerContext"]

POSES = (RT, VIRTUAL_RT)

FLASH_EVERY_S = 0.5
"""Changed items flash at most this often: a 1 kHz writer does not redraw the graph 1000 times."""
SCENE_FPS = 20
GRID_EVERY_S = 0.2
"""The attribute table is sent at most this often (the pose labels go at the frame rate)."""


@dataclass
class ViewerContext:
    """What every page of one viewer shares: the replica, its change log, the editor, the
    camera frames, and the agents seen so far."""

    graph: Graph
    changes: ChangeLog
    editor: Editor
    frames: Frames | None
    frame_hz: float = 30.0
    seen_agents: dict[int, tuple[str, str]] = field(default_factory=dict)
    playback: Playback | None = None
    """A recording's playback (``cortex viewer --file``): the page shows its time slider."""


def _notify(message: str, ok: bool = True) -> None:
    ui.notify(message, type="positive" if ok else "negative", position="bottom")


class PageView:
    """One browser tab's viewer: builds the widgets, then keeps them in step with the replica."""

    def __init__(self, ctx: ViewerContext) -> None:
        self.ctx = ctx
        # what the page draws at construction is the graph as of this version (taken first:
        # a change made while it builds is drawn again by the first tick)
        self.version = ctx.changes.version
        self.tree_stale = True
        self.chart_drawn = False
        self.hidden: set[int] = set()
        self.branches: set[str] = set()
        self.index: dict[str, int] = {}
        self.link_index: dict[str, int] = {}
        self.selected_node: int | None = None
        self.selected_edge: EdgeKey | None = None
        self.relative_to_root = False
        self.flash_until = 0.0
        self.next_flash = 0.0
        self.flash_nodes: set[int] = set()
        self.flash_edges: set[EdgeKey] = set()
        self.rows_sent: list[dict[str, Any]] | None = None
        self.rows_due: list[dict[str, Any]] | None = None
        self.next_grid = 0.0
        self.camera: int | None = None
        self._build()

    @property
    def g(self) -> Graph:
        """The graph shown (a recording's playback puts a new one in place on a seek back)."""
        return self.ctx.graph

    # --- construction ------------------------------------------------------------------------

    def _build(self) -> None:
        g, ctx = self.g, self.ctx
        with ui.header().classes("items-center gap-4 py-1"):
            ui.label(f"CORTEX viewer · graph {g.name}").classes("text-lg")
            if ctx.playback is None:
                ui.label(f"agent {g.agent_id}").classes("text-xs opacity-70")
            else:
                ui.label(f"recording {ctx.playback.recording.path.name}").classes(
                    "text-xs opacity-70"
                )
            if ctx.editor.read_only:
                ui.badge("read-only", color="orange").props("id=read-only")
            ui.space()
            if ctx.playback is not None:
                self._build_time(ctx.playback)
            self.lights = ui.row().classes("gap-2 items-center").props("id=agents")
            ui.button("Save world", on_click=self._save, icon="save").props("flat color=white")
        with ui.splitter(value=62).classes("w-full h-[calc(100vh-64px)]") as split:
            with split.before:
                with ui.tabs(on_change=self._on_tab).classes("w-full") as tabs:
                    self.t_graph = t_graph = ui.tab("Graph")
                    self.t_tree = t_tree = ui.tab("Tree")
                    self.t_3d = ui.tab("3D")
                    self.t_cam = ui.tab("Camera")
                self.tabs = tabs
                with ui.tab_panels(tabs, value=t_graph).classes("w-full h-full"):
                    with ui.tab_panel(t_graph).classes("p-0"):
                        # the graph goes to the chart by setOption, not as the element's options:
                        # those are reactive in the page, and a thousand nodes' worth of reactive
                        # objects costs the browser seconds (see _redraw_graph)
                        self.chart = ui.echart(
                            {"series": [{"type": "graph", "data": [], "links": []}]}
                        ).classes("w-full h-[75vh]")
                        self.chart.classes("graph-view")
                        self.chart.on_point_click(self._on_point)
                        self.chart.on(
                            "chart:mouseup", self._on_mouseup, ["dataType", "dataIndex", "data"]
                        )
                    with ui.tab_panel(t_tree):
                        self.tree = ui.tree([], tick_strategy="leaf", on_tick=self._on_tick)
                        self.tree.on_select(self._on_tree_select)
                    with ui.tab_panel(self.t_3d):
                        # (it renders 1 frame a second while hidden: three.js draws on, seen
                        # or not, and a software-rendering browser pays for every frame)
                        self.scene = ui.scene(width=780, height=560, grid=(4, 40), fps=1)
                        self.scene.classes("scene-view")
                        self.scene.move_camera(0.2, -0.9, 0.9, 0.35, 0.0, 0.0)
                        self.pane3d = ScenePane(self.scene)
                    with ui.tab_panel(self.t_cam):
                        cams = [n for n in g.nodes() if n.get("stream_key") is not None]
                        self.cam_select = ui.select(
                            {n.id: n.name for n in cams},
                            label="camera",
                            on_change=lambda e: self._pick_camera(e.value),
                        ).classes("w-64 camera-select")
                        with ui.row():
                            self.rgb = ui.image().classes("w-[480px]")
                            self.rgb.props("id=camera-rgb no-spinner no-transition")
                            self.depth = ui.image().classes("w-[480px]")
                            self.depth.props("id=camera-depth no-spinner no-transition")
                        self.cam_info = ui.label("").props("id=camera-info")
            with split.after, ui.column().classes("w-full p-2"):
                self.title = ui.label("select a node or an edge").classes("text-lg")
                self.title.props("id=panel-title")
                self.info = ui.label("").classes("text-xs").props("id=panel-info")
                with ui.column().classes("gap-0").props("id=panel-pose") as self.pose:
                    self.pose_frame = ui.label("").classes("text-xs opacity-70")
                    self.pose_t = ui.label("").props("id=pose-translation")
                    self.pose_rad = ui.label("").props("id=pose-rad")
                    self.pose_deg = ui.label("").props("id=pose-deg")
                self.root_switch = ui.switch("relative to root", on_change=self._on_relative).props(
                    "id=relative-root"
                )
                self.grid = ui.aggrid(
                    {
                        "columnDefs": [
                            {"field": "name", "headerName": "attribute"},
                            {"field": "type"},
                            {"field": "value", ":editable": "p => p.data.editable"},
                            {"field": "writer"},
                        ],
                        "rowData": [],
                        ":getRowId": "p => p.data.name",
                        "stopEditingWhenCellsLoseFocus": True,
                    }
                ).classes("h-96")
                self.grid.props("id=attributes")
                self.grid.on("cellValueChanged", self._on_cell)
                self.edge_list = ui.row().classes("gap-1").props("id=panel-edges")
                self.edge_keys: tuple[EdgeKey, ...] = ()
                with ui.row():
                    self.delete_btn = ui.button(
                        "Delete node", on_click=self._ask_delete, color="red"
                    ).props("id=delete-node")
                with ui.expansion("Add a node").classes("w-full"):
                    self.new_type = ui.select(
                        sorted(g.registry.node_types), value="object", label="type"
                    )
                    self.new_name = ui.input("name").props("id=new-node-name")
                    ui.button("Insert (under the selected node)", on_click=self._insert).props(
                        "id=insert-node"
                    )
        self.delete_dialog = ui.dialog()
        with self.delete_dialog, ui.card():
            self.delete_text = ui.label("")
            with ui.row():
                ui.button("Delete", color="red", on_click=self._delete).props("id=confirm-delete")
                ui.button("Cancel", on_click=self.delete_dialog.close)
        self._show_panel()
        ui.timer(1.0 / ctx.frame_hz, self._tick)
        ui.timer(1.0, self._lights)
        ui.timer(1.0, self._camera_info)

    def _build_time(self, pb: Playback) -> None:
        """A recording's time: a slider over its span, play / pause, the instant shown."""
        self.play_btn = ui.button(icon="play_arrow", on_click=self._on_play).props(
            "flat color=white id=play"
        )
        self.slider = ui.slider(
            min=0.0, max=max(pb.span_s, 0.001), step=0.01, value=pb.at_s,
            on_change=lambda e: pb.seek(float(e.value)),
        ).props("id=time-slider color=white").style("width: 24rem")  # fmt: skip
        self.time_label = ui.label("").classes("text-xs").props("id=time")
        ui.timer(0.1, self._show_time)

    def _on_play(self) -> None:
        pb = self.ctx.playback
        if pb is None:
            return
        if pb.playing:
            pb.pause()
        else:
            pb.play()
        self._show_time()

    def _show_time(self) -> None:
        pb = self.ctx.playback
        if pb is None:
            return
        at = pb.at_s
        if abs(float(self.slider.value) - at) > 0.005:
            self.slider.set_value(round(at, 2))  # (the seek it fires is to where it is)
        self.play_btn.props(f"icon={'pause' if pb.playing else 'play_arrow'}")
        self.time_label.set_text(f"{at:.2f} / {pb.span_s:.2f} s")

    def _on_tab(self, _e: Any) -> None:
        if not hasattr(self, "pane3d"):  # (the tab panels set their first tab while building)
            return
        self._redraw_tree()
        shown = self._showing(self.t_3d)
        self.scene.props["fps"] = SCENE_FPS if shown else 1
        self.scene.update()
        if shown:
            self.pane3d.redraw(self.g)

    def _showing(self, tab: Any) -> bool:
        v = self.tabs.value
        return bool(v is tab or v == tab.props.get("name"))

    # --- periodic redraws --------------------------------------------------------------------

    def _tick(self) -> None:
        if not self.chart_drawn:  # the first tick: the page is in the browser now
            self._redraw_graph()
        ch = self.ctx.changes.since(self.version)
        if not ch:
            self._flash()
            self._send_rows()
            return
        self.version = ch.version
        if ch.structure:
            self._redraw_graph()
        else:
            self.flash_nodes |= ch.nodes
            self.flash_edges |= ch.edges
            self._flash()
        sel_n, sel_e = self.selected_node, self.selected_edge
        if (
            ch.full
            or (sel_n is not None and (sel_n in ch.nodes or sel_n in ch.deleted_nodes))
            or (sel_e is not None and (sel_e in ch.edges or sel_e in ch.deleted_edges))
            or (sel_e is not None and self.relative_to_root)
        ):
            self._show_panel(at_once=False)
        self._send_rows()
        if self._showing(self.t_3d):
            if ch.full or ch.structure:
                self.pane3d.redraw(self.g)
            else:
                touched = ch.edges | ch.deleted_edges
                moved = ch.nodes | ch.deleted_nodes | {e[1] for e in touched if e[2] in POSES}
                self.pane3d.redraw(self.g, subtree(self.g, moved))

    def _options(self) -> dict[str, Any]:
        opts = chart_options(self.g, self.hidden)
        series = opts["series"][0]
        self.index = {d["id"]: i for i, d in enumerate(series["data"])}
        self.link_index = {lk["id"]: i for i, lk in enumerate(series["links"])}
        return opts

    def _redraw_graph(self) -> None:
        self.chart.run_chart_method("setOption", self._options())
        self.chart_drawn = True
        self.tree_stale = True
        self._redraw_tree()

    def _redraw_tree(self) -> None:
        """The type tree, drawn while its tab is shown (a thousand leaves cost a page that
        does not show them a second); marked stale otherwise."""
        if not self.tree_stale or not self._showing(self.t_tree):
            return
        self.tree_stale = False
        branches = type_tree(self.g)
        self.tree.props["nodes"] = branches
        visible = [str(n.id) for n in self.g.nodes() if n.id not in self.hidden]
        self.tree.props["ticked"] = visible
        new = [b["id"] for b in branches if b["id"] not in self.branches]
        self.branches.update(new)
        self.tree.update()
        if new:
            self.tree.expand(new)  # a new type opens once; the user's choice is kept after

    def _flash(self) -> None:
        """Highlight what changed since the last flash, at most every FLASH_EVERY_S: the old
        highlight goes and the new one comes in the same frame, so a graph written at 1 kHz
        costs the browser two repaints a second, not a thousand."""
        now = time.monotonic()
        if now < self.next_flash:
            return
        changed = bool(self.flash_nodes or self.flash_edges)
        if not changed and not self.flash_until:
            return
        nodes = [self.index[str(n)] for n in self.flash_nodes if str(n) in self.index]
        links = [
            self.link_index[edge_id(k)] for k in self.flash_edges if edge_id(k) in self.link_index
        ]
        self.flash_nodes, self.flash_edges = set(), set()
        self.next_flash = now + FLASH_EVERY_S
        if not self._showing(self.t_graph):
            return
        if self.flash_until:
            self.chart.run_chart_method("dispatchAction", {"type": "downplay", "seriesIndex": 0})
        self.flash_until = now if (nodes or links) else 0.0
        for data_type, idx in (("node", nodes), ("edge", links)):
            if idx:
                self.chart.run_chart_method(
                    "dispatchAction",
                    {
                        "type": "highlight",
                        "seriesIndex": 0,
                        "dataType": data_type,
                        "dataIndex": idx,
                    },
                )

    def _lights(self) -> None:
        rows = agents_status(self.g, self.ctx.seen_agents, self.ctx.changes.rate_of, time.time_ns())
        self.lights.clear()
        with self.lights:
            for a in rows:
                up = f"{a.uptime_s:.0f} s" if a.uptime_s is not None else "gone"
                color = "green" if a.alive else "red"
                ui.badge(f"{a.name} · {up} · {a.rate_hz:.0f}/s", color=color).props(
                    f"id=agent-{a.agent_id}"
                ).tooltip(f"agent {a.agent_id} on {a.host or '?'}")
        if self.ctx.frames is not None:
            self.ctx.frames.prune()

    # --- the panel -----------------------------------------------------------------------------

    def _show_panel(self, at_once: bool = True) -> None:
        """Redraw the panel of the selected node or edge; its attribute table goes now
        (``at_once``, a new selection or an edit) or with the next table slot."""
        g = self.g
        self.pose.set_visibility(False)
        if self.selected_node is not None:
            n = g.find_node(self.selected_node)
            if n is None:
                self.title.set_text(f"node {self.selected_node} is gone")
                self.info.set_text("")
                self._rows([], at_once=True)
                self.selected_node = None
                return
            self.title.set_text(n.name)
            self.info.set_text(f"id {n.id} · type {n.type} · created by agent {n.creator}")
            rows = attribute_rows(n.attrs)
            self._edge_buttons(n.id)
            self.delete_btn.enable()
        elif self.selected_edge is not None:
            key = self.selected_edge
            e = g.find_edge(*key)
            if e is None:
                self.title.set_text("the edge is gone")
                self.info.set_text("")
                self._rows([], at_once=True)
                self.selected_edge = None
                return
            self.title.set_text(f"{g.name_of(key[0])} -[{key[2]}]-> {g.name_of(key[1])}")
            self.info.set_text(f"edge {edge_id(key)}")
            pose = edge_pose(g, e, self.relative_to_root)
            if pose is not None:
                self.pose_frame.set_text(f"relative to {pose['frame']}")
                self.pose_t.set_text(
                    "translation (mm): " + ", ".join(f"{v:.1f}" for v in pose["translation_mm"])
                )
                self.pose_rad.set_text(
                    "rotation (rad): " + ", ".join(f"{v:.4f}" for v in pose["rotation_rad"])
                )
                self.pose_deg.set_text(
                    "rotation (deg): " + ", ".join(f"{v:.2f}" for v in pose["rotation_deg"])
                )
                self.pose.set_visibility(True)
            rows = attribute_rows(e.attrs)
            self._edge_buttons(None)
            self.delete_btn.disable()
        else:
            rows = []
            self._edge_buttons(None)
            self.delete_btn.disable()
        self._rows(rows, at_once)

    def _rows(self, rows: list[dict[str, Any]], at_once: bool) -> None:
        self.rows_due = rows
        if at_once:
            self.next_grid = 0.0
        self._send_rows()

    def _send_rows(self) -> None:
        rows, now = self.rows_due, time.monotonic()
        if rows is None or now < self.next_grid:
            return
        self.rows_due = None
        if rows == self.rows_sent:
            return
        self.rows_sent = rows
        self.grid.options["rowData"] = rows
        self.grid.update()
        self.next_grid = now + GRID_EVERY_S

    def _edge_buttons(self, nid: int | None) -> None:
        """The selected node's edges, out and in, each a button that opens the edge."""
        g = self.g
        edges = [] if nid is None else [*g.out_edges(nid), *g.in_edges(nid)]
        keys = tuple(sorted((e.origin, e.destination, e.type) for e in edges))
        if keys == self.edge_keys:
            return
        self.edge_keys = keys
        self.edge_list.clear()
        with self.edge_list:
            for key in keys:
                label = f"{g.name_of(key[0])} -[{key[2]}]-> {g.name_of(key[1])}"
                ui.button(label, on_click=lambda _e, k=key: self._select_edge(k)).props(
                    "flat dense no-caps size=sm"
                ).classes("edge-button")

    def _select_edge(self, key: EdgeKey) -> None:
        self.selected_node, self.selected_edge = None, key
        self._show_panel()

    def _on_relative(self, e: Any) -> None:
        self.relative_to_root = bool(e.value)
        self._show_panel()

    def _select_node(self, nid: int) -> None:
        self.selected_node, self.selected_edge = nid, None
        self._show_panel()

    def _on_point(self, e: Any) -> None:
        data = e.data if isinstance(e.data, dict) else {}
        if e.data_type == "node" and str(data.get("id", "")).isdigit():
            self._select_node(int(data["id"]))
        elif e.data_type == "edge":
            key = parse_edge_id(str(data.get("id", "")))
            if key is not None:
                self._select_edge(key)

    def _on_tree_select(self, e: Any) -> None:
        if isinstance(e.value, str) and e.value.isdigit():
            self._select_node(int(e.value))

    def _on_tick(self, e: Any) -> None:
        ticked = {int(k) for k in (e.value or []) if isinstance(k, str) and k.isdigit()}
        self.hidden = {n.id for n in self.g.nodes()} - ticked
        self._redraw_graph()

    # --- edits -------------------------------------------------------------------------------

    def _edit(self, action: Any) -> bool:
        try:
            msg = action()
        except (EditRefused, DSRError) as exc:
            _notify(str(exc), ok=False)
            return False
        if isinstance(msg, str):
            _notify(msg)
        return True

    def _on_cell(self, e: Any) -> None:
        args = e.args if isinstance(e.args, dict) else {}
        data = args.get("data") or {}
        name, text = data.get("name"), args.get("newValue")
        if not isinstance(name, str):
            return
        if self.selected_node is not None:
            nid = self.selected_node
            self._edit(lambda: self.ctx.editor.set_node_attr(nid, name, text))
        elif self.selected_edge is not None:
            key = self.selected_edge
            self._edit(lambda: self.ctx.editor.set_edge_attr(key, name, text))
        self.rows_sent = None  # the cell shows what was typed: send the table again
        self._show_panel()  # the value the graph holds, accepted or not

    def _ask_delete(self) -> None:
        n = self.g.find_node(self.selected_node) if self.selected_node is not None else None
        if n is None:
            return
        self.delete_text.set_text(f"Delete {n.name} ({n.type}) and its edges, on every replica?")
        self.delete_dialog.open()

    def _delete(self) -> None:
        self.delete_dialog.close()
        nid = self.selected_node
        if nid is not None:
            self._edit(lambda: self.ctx.editor.delete_node(nid))

    def _insert(self) -> None:
        name = str(self.new_name.value or "")
        node_type = str(self.new_type.value or "")
        parent = self.selected_node

        def go() -> str:
            nid = self.ctx.editor.insert_node(node_type, name, parent)
            self.selected_node, self.selected_edge = nid, None
            return f"{name} inserted"

        if self._edit(go):
            self.new_name.set_value("")

    async def _on_mouseup(self, e: Any) -> None:
        args = e.args if isinstance(e.args, dict) else {}
        if args.get("dataType") != "node" or not isinstance(args.get("dataIndex"), int):
            return
        nid_text = str((args.get("data") or {}).get("id", ""))
        if not nid_text.isdigit():
            return
        idx = int(args["dataIndex"])
        pos = await ui.run_javascript(
            f"getElement({self.chart.id}).chart.getModel().getSeriesByIndex(0)"
            f".getData().getItemLayout({idx})"
        )
        if not isinstance(pos, list) or len(pos) != 2:
            return
        n = self.g.find_node(int(nid_text))
        if n is None:
            return
        x, y = float(pos[0]), float(pos[1])
        old_x, old_y = n.get("pos_x"), n.get("pos_y")
        moved = not (isinstance(old_x, float) and isinstance(old_y, float)) or (
            abs(old_x - x) >= 0.5 or abs(old_y - y) >= 0.5
        )
        if not moved:
            return  # a click, not a drag
        self._edit(lambda: self.ctx.editor.move(n.id, x, y))

    def _save(self) -> None:
        doc = dump_world(self.g)
        ui.download.content(
            json.dumps(doc, indent=4) + "\n", f"{self.g.name}.simscene.json", "application/json"
        )

    # --- 3D and camera -----------------------------------------------------------------------

    def _pick_camera(self, nid: Any) -> None:
        """Show a camera: each image is an MJPEG stream the viewer pushes frame by frame, so a
        frame costs the page no round trip (the images' sources are set once)."""
        self.camera = int(nid) if isinstance(nid, int) else None
        if self.camera is None:
            return
        self.rgb.set_source(f"/viewer/stream/{self.camera}/rgb")
        self.depth.set_source(f"/viewer/stream/{self.camera}/depth")

    def _camera_info(self) -> None:
        frames, cam = self.ctx.frames, self.camera
        if frames is None or cam is None or not self._showing(self.t_cam):
            return
        try:
            f = frames.latest(cam)
        except DSRError as exc:
            self.cam_info.set_text(str(exc))
            self.camera = None
            return
        self.cam_info.set_text("no frame yet" if f is None else f"frame {f.seq}")
