"""The 3D pane's three.js objects, kept in step with :func:`~agents.viewer.scene3d.scene_items`.

One object per scene item, by its stable key: a redraw moves the objects that exist, adds the
new ones and deletes those whose item is gone (a node deleted, a simulator opinion withdrawn).
"""

from __future__ import annotations

from typing import Any

from agents.viewer.scene3d import SceneItem, scene_items
from dsr import Graph

__all__ = ["ScenePane"]


def _node_of(key: str) -> int:
    return int(key.split(":", 1)[0])


class ScenePane:
    """The objects of one page's ``ui.scene``."""

    def __init__(self, scene: Any) -> None:
        self.scene = scene
        self.objects: dict[str, Any] = {}

    def redraw(self, graph: Graph, only: set[int] | None = None) -> None:
        """Redraw every item (``only=None``) or the items of the nodes in ``only``."""
        items = scene_items(graph, only)
        keys = {it.key for it in items}
        stale = [k for k in self.objects if k not in keys and (only is None or _node_of(k) in only)]
        for k in stale:
            self.objects.pop(k).delete()
        with self.scene:
            for it in items:
                self._place(it)

    def _place(self, it: SceneItem) -> None:
        obj = self.objects.get(it.key)
        s = self.scene
        if it.shape == "link":  # a line is drawn between two points: a new one each time
            if obj is not None:
                obj.delete()
            if it.end is not None:
                self.objects[it.key] = s.line(list(it.position), list(it.end))
            return
        if obj is None:
            wire = it.opinion == "simulator"
            if it.shape == "box":
                obj = s.box(*it.size, wireframe=wire)
            elif it.shape == "sphere":
                obj = s.sphere(it.size[0], wireframe=wire)
            elif it.shape == "stl":
                obj = s.stl(f"/viewer/mesh/{it.node}", wireframe=wire)
            else:
                obj = s.axes_helper(it.size[0])
            if it.color:
                obj.material(it.color, opacity=0.6 if wire else 1.0)
            obj.with_name(f"{it.name}:{it.opinion}")
            self.objects[it.key] = obj
        obj.move(*it.position)
        obj.rotate_R(it.rotation)
