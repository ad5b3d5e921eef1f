"""The scene-estimator agent: AprilTag cubes from the wrist camera into the graph.

Every observed cube is a node (``cube_<tag id>``, type ``cube``) hanging from the camera node by
an RT edge with the estimated pose, as in the reference system. A cube not seen for
``hysteresis`` consecutive frames loses its RT edge (the node stays: the simulation handler
keeps believing in it - object permanence); seen again, it gets its edge back.

The agent reads the camera node's RGB-D stream (``stream_key``; arrays ``rgb`` (h, w, 3) uint8
and ``depth`` (h, w) uint16 millimetres or float32 metres) and the intrinsics from the camera
node's CORTEX attributes (``cam_rgb_width``, ``cam_rgb_focalx``, ... and optional
``cam_rgb_cx`` / ``cam_rgb_cy``). Params: ``camera`` (node name, default ``camera``),
``hysteresis`` (frames, default 3), ``family`` (36h11), ``cube_mm`` (40), ``black_mm`` (30),
``optical_offset_mm`` (0: a systematic shift of every estimate along its viewing ray, as the
reference's "+20 mm along the optical axis"; negative values bring cubes towards the camera,
so they float - the perception failure the simulator corrects), ``objects`` (tags on other
things than cubes: a table of tag id -> ``{name, type, black_mm, depth_mm}``, the depth being
from the tag to the object's centre; e.g. ``[params.objects.10]`` ``name = "box_a"``
``type = "box"`` ``black_mm = 101.5`` ``depth_mm = 70``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from agents.runtime import Agent
from agents.tag_detection import CubeTagEstimator, TagObservation
from dsr import Graph
from dsr.rtmath import euler_from_matrix
from sim.camera import Intrinsics

__all__ = ["SceneEstimator", "SceneEstimatorAgent", "camera_intrinsics", "depth_metres"]

Array = np.ndarray[Any, Any]


def camera_intrinsics(g: Graph, camera: str) -> Intrinsics:
    """The pinhole model of a camera node, from its CORTEX attributes."""
    w = int(g.get_attr(camera, "cam_rgb_width", 640))
    h = int(g.get_attr(camera, "cam_rgb_height", 480))
    return Intrinsics(w, h, float(g.get_attr(camera, "cam_rgb_focalx", 615)),
                      float(g.get_attr(camera, "cam_rgb_focaly", 615)),
                      float(g.get_attr(camera, "cam_rgb_cx", (w - 1) / 2)),
                      float(g.get_attr(camera, "cam_rgb_cy", (h - 1) / 2)))


class SceneEstimator:
    """Writes cube observations into the graph under the camera, with hysteresis."""

    def __init__(self, g: Graph, camera: str = "camera", hysteresis: int = 3,
                 node_type: str = "cube", optical_offset_mm: float = 0.0,
                 objects: Mapping[int, tuple[str, str]] | None = None) -> None:
        """``objects``: per tag id, the (node name, node type) of a tagged thing that is not a
        cube (default: ``cube_<id>`` of type ``node_type``)."""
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
        self.unseen: dict[str, int] = {}

    def node_name(self, tag_id: int) -> str:
        return self.objects.get(tag_id, (f"cube_{tag_id}", self.node_type))[0]

    def node_type_of(self, tag_id: int) -> str:
        return self.objects.get(tag_id, ("", self.node_type))[1]

    def update(self, observations: Iterable[TagObservation]) -> None:
        """One frame's observations: seen cubes get their pose, unseen ones age."""
        g = self.g
        seen = set()
        with g.batch():
            for o in observations:
                name = self.node_name(o.tag_id)
                seen.add(name)
                if not g.has_node(name):
                    g.insert_node(self.node_type_of(o.tag_id), name)
                t = o.pose[:3, 3]
                if self.optical_offset_mm:
                    t = t + t / np.linalg.norm(t) * self.optical_offset_mm
                g.rt.insert_or_assign(self.camera, name, t, euler_from_matrix(o.pose[:3, :3]))
                self.unseen[name] = 0
            for name in self.unseen.keys() - seen:
                self.unseen[name] += 1
                if self.unseen[name] == self.hysteresis and g.has_node(name):
                    parent = g.rt.parent_of(name)
                    if parent is not None and parent == g.id_of(self.camera):
                        g.delete_edge(parent, name, "RT")


def _objects(table: Any) -> tuple[dict[int, tuple[float, float]], dict[int, tuple[str, str]]]:
    """``params.objects`` -> the estimator's and the scene's per-tag tables."""
    if not isinstance(table, dict):
        raise ValueError("params.objects must be a table of tag id -> {name, type, black_mm, "
                         "depth_mm}")
    shapes, names = {}, {}
    for key, spec in table.items():
        try:
            tag = int(key)
            shapes[tag] = (float(spec["black_mm"]), float(spec["depth_mm"]))
            names[tag] = (str(spec["name"]), str(spec["type"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"params.objects.{key}: needs name, type, black_mm and depth_mm "
                             f"({exc})") from None
    return shapes, names


def depth_metres(depth: Array) -> Array:
    """A stream's depth image in metres: uint16 millimetres (RealSense z16) or float metres."""
    if depth.dtype == np.uint16:
        return depth.astype(np.float32) / 1000.0
    return np.asarray(depth, dtype=np.float32)


class SceneEstimatorAgent(Agent):
    """Detects tagged cubes on the camera's RGB-D stream and keeps them in the graph."""

    kind = "scene-estimator"
    default_rate_hz = 10.0

    def on_start(self) -> None:
        from dsr.zenoh.streams import StreamReader

        camera = str(self.params.get("camera", "camera"))
        shapes, names = _objects(self.params.get("objects", {}))
        self.estimator = CubeTagEstimator(
            camera_intrinsics(self.g, camera), family=str(self.params.get("family", "36h11")),
            cube_mm=float(self.params.get("cube_mm", 40.0)),
            black_mm=float(self.params.get("black_mm", 30.0)), objects=shapes)
        self.scene = SceneEstimator(
            self.g, camera, int(self.params.get("hysteresis", 3)),
            optical_offset_mm=float(self.params.get("optical_offset_mm", 0.0)), objects=names)
        self.reader: Any = None
        self._camera = camera
        self._reader_cls = StreamReader
        self._last_seq = 0
        self.frames = 0

    def step(self) -> None:
        if self.reader is None:  # the camera's publisher may start after us
            if self.g.get_attr(self._camera, "stream_key", None) is None:
                return
            self.reader = self._reader_cls.of_node(self._session, self.g, self._camera)
        frame = self.reader.latest()
        if frame is None or frame.seq == self._last_seq:
            return
        self._last_seq = frame.seq
        obs = self.estimator.estimate(np.asarray(frame["rgb"]), depth_metres(frame["depth"]))
        self.scene.update(obs)
        self.frames += 1

    def on_stop(self) -> None:
        if getattr(self, "reader", None) is not None:
            self.reader.close()
