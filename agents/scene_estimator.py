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
``type = "box"`` ``black_mm = 101.5`` ``depth_mm = 70``); ``parent`` (the node the objects
hang from; default the camera; a fixed frame such as ``table`` where the wrist camera moves
while the arm works, each observation put there through the camera's pose when the frame was
taken).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.perception.scene import (
    SceneEstimator,
    camera_intrinsics,
    depth_metres,
    parse_objects,
)
from agents.perception.tags import CubeTagEstimator
from agents.runtime import Agent

__all__ = ["SceneEstimatorAgent"]


@dataclass(frozen=True)
class SceneParams:
    camera: str = "camera"
    hysteresis: int = 3
    family: str = "36h11"
    cube_mm: float = 40.0
    black_mm: float = 30.0
    optical_offset_mm: float = 0.0
    objects: Mapping[str, Any] = field(default_factory=dict)
    parent: str = ""


class SceneEstimatorAgent(Agent):
    """Detects tagged cubes on the camera's RGB-D stream and keeps them in the graph."""

    kind = "scene-estimator"
    default_rate_hz = 10.0
    Params = SceneParams
    params: SceneParams

    def on_start(self) -> None:
        from dsr.zenoh.streams import StreamReader

        p = self.params
        camera = p.camera
        shapes, names = parse_objects(dict(p.objects))
        self.estimator = CubeTagEstimator(
            camera_intrinsics(self.g, camera),
            family=p.family,
            cube_mm=p.cube_mm,
            black_mm=p.black_mm,
            objects=shapes,
        )
        self.scene = SceneEstimator(
            self.g,
            camera,
            p.hysteresis,
            optical_offset_mm=p.optical_offset_mm,
            objects=names,
            parent=p.parent or None,
        )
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
        self.scene.update(obs, frame.timestamp_ns, frame.arrays.get("camera_world"))
        self.frames += 1

    def on_stop(self) -> None:
        if getattr(self, "reader", None) is not None:
            self.reader.close()
