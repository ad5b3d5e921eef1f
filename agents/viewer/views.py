"""What the viewer's panes show, computed from a replica (no web library here).

Each function reads the graph and returns plain data (dicts, lists, strings): the ECharts graph
option, the type tree, a node's attribute rows, an edge's pose, the agents' status. The page
(:mod:`agents.viewer.page`) only hands them to its widgets, so everything a viewer shows is
tested without a browser.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from dsr import RT, Attribute, Edge, EdgeKey, Graph, Node
from dsr.errors import DSRError
from dsr.rtmath import euler_from_matrix, make_rt
from dsr.values import ValueType

__all__ = [
    "EDGE_LABELS_MAX",
    "EDITABLE_TYPES",
    "FORCE_MAX",
    "AgentStatus",
    "agents_status",
    "attribute_rows",
    "chart_options",
    "edge_id",
    "edge_pose",
    "parse_edge_id",
    "type_color",
    "type_tree",
]

EDITABLE_TYPES = frozenset(
    {
        ValueType.STRING,
        ValueType.INT,
        ValueType.UINT,
        ValueType.UINT64,
        ValueType.FLOAT,
        ValueType.DOUBLE,
        ValueType.BOOL,
    }
)
"""The scalar types a page may edit; vectors and bytes are shown, not edited."""

FORCE_MAX = 300
"""Past this many nodes with no stored layout, the graph view lays them on a circle."""
EDGE_LABELS_MAX = 400
"""Past this many edges shown, edge labels appear on hover only."""

_PALETTE = (
    "#5470c6",
    "#91cc75",
    "#fac858",
    "#ee6666",
    "#73c0de",
    "#3ba272",
    "#fc8452",
    "#9a60b4",
    "#ea7ccc",
    "#8d6e63",
)


def type_color(node_type: str) -> str:
    """A node type's colour when the node names none (the same in every viewer)."""
    return _PALETTE[zlib.crc32(node_type.encode()) % len(_PALETTE)]


def edge_id(key: EdgeKey) -> str:
    """An edge's id on the page: ``from|to|type``."""
    return f"{key[0]}|{key[1]}|{key[2]}"


def parse_edge_id(text: str) -> EdgeKey | None:
    """The edge key of a page id, or None if the text is not one."""
    parts = text.split("|", 2)
    if len(parts) != 3 or not parts[0].isdigit() or not parts[1].isdigit() or not parts[2]:
        return None
    return int(parts[0]), int(parts[1]), parts[2]


def _node_color(n: Node) -> str:
    c = n.get("color")
    return c if isinstance(c, str) and c else type_color(n.type)


def chart_options(
    graph: Graph, hidden: Iterable[int] = (), hidden_types: Iterable[str] = ()
) -> dict[str, Any]:
    """The ECharts option of the graph view: every visible node and edge.

    The layout stored in the graph (``pos_x``/``pos_y``, which dragging a node writes) is
    drawn as it is when every shown node has one, so every viewer draws the graph alike;
    otherwise ECharts' force layout places the nodes, starting from the stored positions.
    Edges are labelled arrows; ``autoCurveness`` draws multi-edges apart and self-loops as
    loops.
    """
    hide = set(hidden)
    hide_types = set(hidden_types)
    nodes = [n for n in graph.nodes() if n.id not in hide and n.type not in hide_types]
    shown = {n.id for n in nodes}
    data: list[dict[str, Any]] = []
    pinned = 0
    for n in nodes:
        item: dict[str, Any] = {
            "id": str(n.id),
            "name": n.name,
            "value": n.type,
            "itemStyle": {"color": _node_color(n)},
        }
        x, y = n.get("pos_x"), n.get("pos_y")
        placed = isinstance(x, float | int) and isinstance(y, float | int)
        if placed and math.isfinite(x) and math.isfinite(y):
            item.update(x=float(x), y=float(y))
            pinned += 1
        data.append(item)
    stored = pinned == len(data)
    links = [
        {
            "id": edge_id((e.origin, e.destination, e.type)),
            "source": str(e.origin),
            "target": str(e.destination),
            "value": e.type,
            "lineStyle": {"type": "solid" if e.type == RT else "dashed"},
        }
        for e in graph.edges()
        if e.origin in shown and e.destination in shown
    ]
    return {
        "animation": False,
        "tooltip": {},
        "series": [
            {
                "type": "graph",
                # ECharts' own layouts: the force layout up to FORCE_MAX nodes, a circle past it
                # (a thousand nodes' force layout costs the browser seconds to start)
                "layout": "none" if stored else ("force" if len(data) <= FORCE_MAX else "circular"),
                "force": {"repulsion": 260, "edgeLength": 80, "gravity": 0.08},
                "roam": True,
                "draggable": True,
                "autoCurveness": True,
                "symbolSize": 16,
                "edgeSymbol": ["none", "arrow"],
                "edgeSymbolSize": [0, 8],
                "label": {"show": True, "position": "right", "formatter": "{b}"},
                # a big graph labels its edges on hover only: thousands of labels cost the
                # browser seconds and show nothing legible
                "edgeLabel": {
                    "show": len(links) <= EDGE_LABELS_MAX,
                    "formatter": "{c}",
                    "fontSize": 10,
                },
                "emphasis": {
                    "itemStyle": {"borderColor": "#ff0", "borderWidth": 4},
                    "edgeLabel": {"show": True},
                },
                "data": data,
                "links": links,
            }
        ],
    }


def type_tree(graph: Graph) -> list[dict[str, Any]]:
    """The tree view: one branch per node type (with its count), the nodes as leaves."""
    by_type: dict[str, list[Node]] = {}
    for n in graph.nodes():
        by_type.setdefault(n.type, []).append(n)
    return [
        {
            "id": f"type:{t}",
            "label": f"{t} ({len(ns)})",
            "children": [
                {"id": str(n.id), "label": n.name} for n in sorted(ns, key=lambda n: n.name)
            ],
        }
        for t, ns in sorted(by_type.items())
    ]


def _show(a: Attribute) -> str:
    v = a.value
    if isinstance(v, np.ndarray):
        if v.size > 16:
            head = ", ".join(f"{x:.6g}" for x in v[:16].tolist())
            return f"[{head}, ...] ({v.size} values)"
        return "[" + ", ".join(f"{x:.6g}" for x in v.tolist()) + "]"
    if isinstance(v, bytes):
        return f"{len(v)} bytes"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def attribute_rows(attrs: dict[str, Attribute] | Any) -> list[dict[str, Any]]:
    """An element's attribute table: name, type, value as text, editable, writer."""
    return [
        {
            "name": name,
            "type": a.type.name.lower(),
            "value": _show(a),
            "editable": a.type in EDITABLE_TYPES,
            "writer": a.agent_id,
        }
        for name, a in sorted(attrs.items())
    ]


def edge_pose(graph: Graph, edge: Edge, relative_to_root: bool = False) -> dict[str, Any] | None:
    """The pose an RT (or virtual_RT) edge holds: translation (mm), rotation (rad and deg),
    relative to the edge's parent or, with ``relative_to_root``, to the root of the RT tree
    (for a virtual_RT edge, the parent's world pose composed with the edge). None for an
    edge that holds no pose."""
    t = edge.attrs.get("rt_translation")
    r = edge.attrs.get("rt_rotation_euler_xyz")
    if t is None or r is None:
        return None
    trans = np.asarray(t.value, dtype=np.float64)
    rot = np.asarray(r.value, dtype=np.float64)
    frame = "parent"
    if relative_to_root:
        try:
            if edge.type == RT:
                m = graph.rt.world_pose(edge.destination)
            else:
                m = graph.rt.world_pose(edge.origin) @ make_rt(trans, rot)
        except DSRError:
            return None
        trans, rot = m[:3, 3], euler_from_matrix(m[:3, :3])
        frame = "root"
    return {
        "frame": frame,
        "translation_mm": [round(float(x), 3) for x in trans],
        "rotation_rad": [round(float(x), 5) for x in rot],
        "rotation_deg": [round(math.degrees(float(x)), 3) for x in rot],
    }


@dataclass(frozen=True)
class AgentStatus:
    """One agent as the status lights show it."""

    agent_id: int
    name: str
    host: str
    alive: bool
    uptime_s: float | None
    rate_hz: float


def agents_status(
    graph: Graph, seen: dict[int, tuple[str, str]], rate_of: Any, now_ns: int
) -> list[AgentStatus]:
    """Every agent the viewer has seen: alive while its agent node is in the graph (presence
    removes it when the agent's token is gone), gone after. ``seen`` (agent id -> name, host)
    is updated in place so a gone agent keeps its light; ``rate_of(agent_id)`` is the
    updates per second received from it."""
    live: dict[int, Node] = {}
    for n in graph.nodes("agent"):
        aid = n.get("agent_id")
        if isinstance(aid, int):
            live[aid] = n
            seen[aid] = (str(n.get("agent_name", n.name)), str(n.get("agent_host", "")))
    out = []
    for aid, (name, host) in sorted(seen.items(), key=lambda kv: kv[1][0]):
        node = live.get(aid)
        start = node.get("agent_start_time") if node is not None else None
        uptime = (now_ns - start) / 1e9 if isinstance(start, int) and start > 0 else None
        out.append(AgentStatus(aid, name, host, node is not None, uptime, float(rate_of(aid))))
    return out
