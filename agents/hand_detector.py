"""The hand-detector agent: fingertips into the graph, where the simulator turns them into
ghost spheres that can grasp.

A hand is a node (``right_hand``, type ``hand``) hanging from the camera node, and its thumb
and index tips (MediaPipe's landmarks 4 and 8) are ``fingertip`` nodes hanging from the hand
by RT edges with their positions in the camera frame (mm), smoothed by an EMA (0.6, as the
reference). The hand node states the noise of what is written (``noise_sigma_mm``:
``sigma_mm`` after the EMA; ``smoothing_ema``), which the simulation handler's filters use.
``sigma_mm`` is the fingertip noise per axis of the source: the scripted one's, or what
MediaPipe on depth is taken to have (8 mm by default). A hand not seen for ``hysteresis``
frames loses its fingertips' RT edges, so no stale finger keeps a grasp alive.

Sources (``params.source``): ``mediapipe`` runs MediaPipe Hands on the camera's RGB-D stream
and reads each landmark's depth (the ``hands`` extra); ``scripted`` (the default, headless)
plays a pinch-and-lift around a cube node (``params.target``, default ``cube_0``) with the
fingertip noise of EXPERIMENTS.md (d): N(0, ``sigma_mm``) per axis and ``dropout`` frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.perception.hands import FingertipWriter, MediaPipeHands, ScriptedPinch
from agents.runtime import Agent

__all__ = ["HandDetectorAgent"]


@dataclass(frozen=True)
class HandParams:
    camera: str = "camera"
    hand: str = "right_hand"
    ema: float = 0.6
    source: str = "scripted"
    seed: int = 0
    sigma_mm: float = 8.0
    dropout: float = 0.05
    target: str = "cube_0"

    def __post_init__(self) -> None:
        if self.source not in ("mediapipe", "scripted"):
            raise ValueError(f"source must be 'mediapipe' or 'scripted', not {self.source!r}")


class HandDetectorAgent(Agent):
    """Puts the hand's fingertips into the graph (MediaPipe on the camera, or scripted)."""

    kind = "hand-detector"
    default_rate_hz = 20.0
    Params = HandParams
    params: HandParams

    def on_start(self) -> None:
        from agents.perception.scene import camera_intrinsics

        p = self.params
        self.camera = p.camera
        self.writer = FingertipWriter(self.g, self.camera, p.hand, p.ema, sigma_mm=p.sigma_mm)
        source = p.source
        self.source: Any
        self.reader: Any = None
        if source == "mediapipe":
            self.source = MediaPipeHands(camera_intrinsics(self.g, self.camera))
        elif source == "scripted":
            self.source = ScriptedPinch(
                np.random.default_rng(p.seed), p.sigma_mm, p.dropout, self.rate_hz
            )
        else:
            raise ValueError(f"source must be 'mediapipe' or 'scripted', not {source!r}")
        self.target = p.target

    def step(self) -> None:
        g = self.g
        if isinstance(self.source, ScriptedPinch):
            cube = g.find_edge("root", self.target, "virtual_RT")
            if cube is None:
                return  # nothing to reach for yet
            from dsr.rtmath import make_rt

            world_cube = make_rt(cube["rt_translation"], cube["rt_rotation_euler_xyz"])
            self.writer.update(self.source.tips(world_cube, g.rt.transform("root", self.camera)))
            return
        if self.reader is None:
            from dsr.zenoh.streams import StreamReader

            if g.get_attr(self.camera, "stream_key", None) is None:
                return
            self.reader = StreamReader.of_node(self._session, g, self.camera)
        frame = self.reader.latest()
        if frame is None:
            return
        from agents.perception.scene import depth_metres

        self.writer.update(
            self.source.tips(np.asarray(frame["rgb"]), depth_metres(np.asarray(frame["depth"])))
        )

    def on_stop(self) -> None:
        if self.reader is not None:
            self.reader.close()
        if isinstance(self.source, MediaPipeHands):
            self.source.close()
