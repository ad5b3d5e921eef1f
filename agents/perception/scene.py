"""The scene estimator's logic: tag observations into cube nodes under the camera.

Seen objects get the observed pose as an RT edge from the camera (``cube_<tag>`` of type
``cube`` unless the object table names it otherwise); an object unseen for ``hysteresis``
frames loses its edge from the camera (the node stays: the simulator and the memory keep it).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from agents.perception.tags import TagObservation
from dsr import Graph
from dsr.rtmath import Array, euler_from_matrix
from hw.camera import Intrinsics

__all__ = ["SceneEstimator", "camera_intrinsics", "depth_metres", "parse_objects"]


def camera_intrinsics(g: Graph, camera: str) -> Intrinsics:
    """The pinhole model of a camera node, from its CORTEX attributes."""
    w = int(g.get_attr(camera, "cam_rgb_width", 640))
    h = int(g.get_attr(camera, "cam_rgb_height", 480))
    return Intrinsics(
        w,
        h,
        float(g.get_attr(camera, "cam_rgb_focalx", 615)),
        float(g.get_attr(camera, "cam_rgb_focaly", 615)),
        float(g.get_attr(camera, "cam_rgb_cx", (w - 1) / 2)),
        float(g.get_attr(camera, "cam_rgb_cy", (h - 1) / 2)),
    )


def _pose_or_none(m: Any) -> Array | None:
    """``m`` if it is a rigid 4x4 transform (it comes from another process), else None."""
    if m is None:
        return None
    a = np.asarray(m)
    if a.shape != (4, 4) or a.dtype.kind != "f" or not np.all(np.isfinite(a)):
        return None
    a = a.astype(float)
    r = a[:3, :3]
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-4) or not np.allclose(a[3], [0, 0, 0, 1]):
        return None
    return a


class SceneEstimator:
    """Writes cube observations into the graph under the camera, with hysteresis."""

    def __init__(
        self,
        g: Graph,
        camera: str = "camera",
        hysteresis: int = 3,
        node_type: str = "cube",
        optical_offset_mm: float = 0.0,
        objects: Mapping[int, tuple[str, str]] | None = None,
        parent: str | None = None,
    ) -> None:
        """``objects``: per tag id, the (node name, node type) of a tagged thing that is not a
        cube (default: ``cube_<id>`` of type ``node_type``). ``parent``: the node the objects
        hang from (default: the camera, as in the reference system). A camera that moves (on
        the wrist, while the arm works) would carry what hangs from it along between frames:
        there, name a fixed frame (``table``), and each observation is put in it through the
        camera's pose when the frame was taken (the RT tree's pose history)."""
        if hysteresis < 1:
            raise ValueError("hysteresis must be >= 1 frame")
        if not g.has_node(camera):
            raise ValueError(f"there is no camera node {camera!r} in the graph")
        self.g = g
        self.camera = camera
        self.hysteresis = hysteresis
        self.node_type = node_type
        self.optical_offset_mm = optical_offset_mm
        self.objects = dict(objects or {})
        self.parent = parent or camera
        if not g.has_node(self.parent):
            raise ValueError(f"there is no node {self.parent!r} to hang the objects from")
        self.unseen: dict[str, int] = {}

    def node_name(self, tag_id: int) -> str:
        return self.objects.get(tag_id, (f"cube_{tag_id}", self.node_type))[0]

    def node_type_of(self, tag_id: int) -> str:
        return self.objects.get(tag_id, ("", self.node_type))[1]

    def update(
        self,
        observations: Iterable[TagObservation],
        captured_ns: int = 0,
        camera_world: Array | None = None,
    ) -> None:
        """One frame's observations: seen cubes get their pose, unseen ones age. For a parent
        other than the camera, where the camera was when the frame was taken:
        ``camera_world`` (its pose in the RT tree's root, as the camera's driver sends it
        with the frame), else the RT tree's pose history at ``captured_ns`` (0: now)."""
        g = self.g
        seen = set()
        via = None
        if self.parent != self.camera:
            cam = _pose_or_none(camera_world)
            if cam is None:
                via = g.rt.transform(self.parent, self.camera, captured_ns)
            else:
                via = np.linalg.inv(g.rt.world_pose(self.parent)) @ cam
        with g.batch():
            for o in observations:
                name = self.node_name(o.tag_id)
                seen.add(name)
                if not g.has_node(name):
                    g.insert_node(self.node_type_of(o.tag_id), name)
                t = o.pose[:3, 3]
                if self.optical_offset_mm:
                    t = t + t / np.linalg.norm(t) * self.optical_offset_mm
                if via is None:
                    g.rt.insert_or_assign(self.camera, name, t, euler_from_matrix(o.pose[:3, :3]))
                else:
                    m = o.pose.copy()
                    m[:3, 3] = t
                    m = via @ m
                    g.rt.insert_or_assign(self.parent, name, m[:3, 3], euler_from_matrix(m[:3, :3]))
                self.unseen[name] = 0
            for name in self.unseen.keys() - seen:
                self.unseen[name] += 1
                if self.unseen[name] == self.hysteresis and g.has_node(name):
                    parent = g.rt.parent_of(name)
                    if parent is not None and parent == g.id_of(self.parent):
                        g.delete_edge(parent, name, "RT")


def parse_objects(table: Any) -> tuple[dict[int, tuple[float, float]], dict[int, tuple[str, str]]]:
    """``params.objects`` -> the estimator's and the scene's per-tag tables."""
    if not isinstance(table, dict):
        raise ValueError(
            "params.objects must be a table of tag id -> {name, type, black_mm, depth_mm}"
        )
    shapes, names = {}, {}
    for key, spec in table.items():
        try:
            tag = int(key)
            shapes[tag] = (float(spec["black_mm"]), float(spec["depth_mm"]))
            names[tag] = (str(spec["name"]), str(spec["type"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(
                f"params.objects.{key}: needs name, type, black_mm and depth_mm ({exc})"
            ) from None
    return shapes, names


def depth_metres(depth: Array) -> Array:
    """A stream's depth image in metres: uint16 millimetres (RealSense z16) or float metres."""
    if depth.dtype == np.uint16:
        return depth.astype(np.float32) / 1000.0
    return np.asarray(depth, dtype=np.float32)
