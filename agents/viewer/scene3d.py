"""The 3D view's content: the RT tree walked from its root, as shapes with world poses.

Each node the RT tree places becomes one :class:`SceneItem` (metres, as three.js draws): a frame
as axes; a ``plane`` (or any node with ``width``/``height``/``depth``) as a box; a ``mesh`` from
its ``path`` when that file exists in a format the page loads (STL), else as its bounding box;
a cube as a box of its ``cube_size``; a fingertip as a sphere; a camera as a small box; the arm
as a link from its base to the gripper. A node the simulator also has an opinion on (a
``virtual_RT`` edge into it) gets a second item, ``opinion="simulator"``, drawn as a wireframe
beside the perceived one.

Box sizes follow CORTEX's world files: a ``plane``'s ``width``, ``height``, ``depth`` are its x,
y, z extents (the lab worlds' walls and floors); any other node's are x, y (``depth``) and z
(``height``), as the Kinova table world writes a table top.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dsr import VIRTUAL_RT, Graph, Node
from dsr.errors import DSRError
from dsr.rtmath import make_rt

__all__ = ["MESH_SUFFIXES", "SceneItem", "mesh_file", "scene_items", "subtree"]

MESH_SUFFIXES = (".stl",)
"""Mesh files the page loads; others (CORTEX's .ive, .3ds, .osg) are drawn as their box."""

CUBE_MM = 40.0
CAMERA_MM = (25.0, 90.0, 25.0)
AXES_MM = 80.0


@dataclass(frozen=True)
class SceneItem:
    """One shape of the 3D view. ``key`` is stable across redraws (node id and opinion)."""

    key: str
    node: int
    name: str
    shape: str  # "axes", "box", "sphere", "stl", "link"
    size: tuple[float, float, float]  # metres (a sphere's radius in [0]; axes length in [0])
    color: str
    matrix: tuple[tuple[float, ...], ...]  # 4x4 world pose, metres
    opinion: str = "perceived"  # or "simulator"
    end: tuple[float, float, float] | None = None  # a link's far end (world, metres)

    @property
    def position(self) -> tuple[float, float, float]:
        return self.matrix[0][3], self.matrix[1][3], self.matrix[2][3]

    @property
    def rotation(self) -> list[list[float]]:
        return [list(r[:3]) for r in self.matrix[:3]]


def mesh_file(node: Node) -> Path | None:
    """The mesh file a node's ``path`` names, if it exists and the page can load it."""
    p = node.get("path")
    if not isinstance(p, str) or not p.lower().endswith(MESH_SUFFIXES):
        return None
    path = Path(p)
    return path if path.is_file() else None


def _metres(m: Any) -> tuple[tuple[float, ...], ...]:
    out = np.array(m, dtype=np.float64)
    out[:3, 3] /= 1000.0
    return tuple(tuple(float(x) for x in row) for row in out)


def _dims(n: Node) -> tuple[float, float, float] | None:
    w, h, d = n.get("width"), n.get("height"), n.get("depth")
    if not all(isinstance(v, int | float) and math.isfinite(v) for v in (w, h, d)):
        return None
    sx, sy, sz = (float(n.get(k, 1.0) or 1.0) for k in ("scalex", "scaley", "scalez"))
    fw, fh, fd = float(w), float(h), float(d)
    dims = (fw * sx, fh * sy, fd * sz) if n.type == "plane" else (fw * sx, fd * sy, fh * sz)
    return (max(dims[0], 1.0) / 1e3, max(dims[1], 1.0) / 1e3, max(dims[2], 1.0) / 1e3)


def _color(n: Node, default: str) -> str:
    c = n.get("color")
    return c if isinstance(c, str) and c else default


def _shape_of(n: Node) -> tuple[str, tuple[float, float, float], str]:
    if n.type == "cube":
        s = float(n.get("cube_size", CUBE_MM) or CUBE_MM) / 1000.0
        return "box", (s, s, s), _color(n, "#e8a33d")
    if n.type == "fingertip":
        r = float(n.get("fingertip_radius", 8.0) or 8.0) / 1000.0
        return "sphere", (r, r, r), _color(n, "#e06666")
    if n.type == "mesh" and mesh_file(n) is not None:
        return "stl", (1.0, 1.0, 1.0), _color(n, "LightBlue")
    dims = _dims(n)
    if dims is not None:
        return "box", dims, _color(n, "#999999")
    if n.type == "rgbd":
        return "box", tuple(v / 1000.0 for v in CAMERA_MM), _color(n, "#333333")  # type: ignore[return-value]
    return "axes", (AXES_MM / 1000.0, 0.0, 0.0), ""


def subtree(graph: Graph, roots: set[int]) -> set[int]:
    """``roots`` and every node the RT tree hangs below them."""
    out: set[int] = set()
    todo = list(roots)
    while todo:
        nid = todo.pop()
        if nid in out:
            continue
        out.add(nid)
        try:
            todo.extend(graph.rt.children_of(nid))
        except DSRError:
            continue
    return out


def scene_items(graph: Graph, only: set[int] | None = None) -> list[SceneItem]:
    """The shapes of the 3D view, from the graph as it is now (with ``only``, just the shapes
    of those nodes: a redraw of what changed)."""
    items: list[SceneItem] = []
    world: dict[int, Any] = {}
    if only is None:
        nodes = {n.id: n for n in graph.nodes()}
    else:
        nodes = {n.id: n for n in (graph.find_node(i) for i in only) if n is not None}
    for nid in nodes:
        try:
            if graph.rt.parent_of(nid) is None and not graph.rt.children_of(nid):
                continue  # not in the RT tree: no place in space
            world[nid] = graph.rt.world_pose(nid)
        except DSRError:
            continue
    virtual = [e for e in graph.edges(VIRTUAL_RT) if only is None or e.destination in only]
    for nid, m in world.items():
        n = nodes[nid]
        shape, size, color = _shape_of(n)
        items.append(SceneItem(f"{nid}", nid, n.name, shape, size, color, _metres(m)))
        if n.type == "gripper":
            base = graph.rt.parent_of(nid)
            while base is not None and graph.find_node(base) is not None:
                if graph.get_node(base).type == "arm":
                    break
                base = graph.rt.parent_of(base)
            if base is not None:
                b = _metres(graph.rt.world_pose(base))
                g = _metres(m)
                items.append(
                    SceneItem(
                        f"{nid}:link",
                        nid,
                        n.name,
                        "link",
                        (0.0, 0.0, 0.0),
                        _color(graph.get_node(base), "#777777"),
                        b,
                        end=(g[0][3], g[1][3], g[2][3]),
                    )
                )
    for e in virtual:
        try:
            parent = world.get(e.origin)
            if parent is None:
                parent = graph.rt.world_pose(e.origin)
        except DSRError:
            continue
        target = nodes.get(e.destination)
        t = e.attrs.get("rt_translation")
        r = e.attrs.get("rt_rotation_euler_xyz")
        if target is None or t is None or r is None:
            continue
        m = parent @ make_rt(np.asarray(t.value, np.float64), np.asarray(r.value, np.float64))
        shape, size, _ = _shape_of(target)
        items.append(
            SceneItem(
                f"{target.id}:sim",
                target.id,
                target.name,
                shape,
                size,
                "#2a9df4",
                _metres(m),
                "simulator",
            )
        )
    return items
