"""The ground-truth world of the experiments: the "real" objects and the synthetic camera.

A PyBullet client of its own (never the belief simulator's): it owns tagged cubes, the table
and the boxes, moves bodies by script through constraints (:meth:`BulletWorld.hold`), and
renders RGB-D frames from a camera pose with the D415-like noise. It carries a small model
mismatch against the belief (friction drawn per trial, by the caller).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dsr.rtmath import Array
from hw.camera import D415_640, Intrinsics
from sim.bullet import BulletWorld
from sim.camera import RGBD, render
from sim.models import Model, load_models
from sim.sensor_noise import D415Noise
from sim.tags import tagged_box_obj

__all__ = ["TruthWorld"]

TABLE_RGBA = (0.52, 0.43, 0.34, 1.0)


class TruthWorld:
    """The truth: bodies with visuals, a friction of its own, a camera to render from."""

    def __init__(
        self,
        friction: float = 0.5,
        models: dict[str, Model] | None = None,
        tag_family: str = "36h11",
        black_mm: float = 30.0,
    ) -> None:
        if friction <= 0:
            raise ValueError("friction must be > 0")
        self.models = models or load_models()
        self.world = BulletWorld()
        self.friction = friction
        self.tag_family = tag_family
        self.black_mm = black_mm
        self._textures: dict[int, int] = {}
        p, c = self.world.p, self.world.cid
        tm = self.models["table"]
        half = [s / 2 for s in tm.size]
        vis = p.createVisualShape(
            p.GEOM_BOX,
            halfExtents=half,
            rgbaColor=list(TABLE_RGBA),
            visualFramePosition=list(tm.origin),
            physicsClientId=c,
        )
        self.table = self.add(tm, np.eye(4), visual=vis)

    @property
    def p(self) -> Any:
        return self.world.p

    @property
    def cid(self) -> int:
        return int(self.world.cid)

    def add(self, model: Model, pose_mm: Array, visual: int = -1) -> int:
        body = self.world.add(model, pose_mm, visual)
        self.p.changeDynamics(body, -1, lateralFriction=self.friction, physicsClientId=self.cid)
        return body

    def add_cube(self, tag_id: int, pose_mm: Array) -> int:
        """A cube with AprilTag ``tag_id`` on its top face."""
        return self.add_tagged("cube", tag_id, pose_mm, self.black_mm)

    def add_tagged(self, model_name: str, tag_id: int, pose_mm: Array, black_mm: float) -> int:
        """A body of a box-like model whose top face carries AprilTag ``tag_id``."""
        p, c = self.p, self.cid
        model = self.models[model_name]
        size = (model.size[0] * 1000.0, model.size[1] * 1000.0, model.size[2] * 1000.0)
        obj = tagged_box_obj(tag_id, size, self.tag_family, black_mm)
        vis = p.createVisualShape(p.GEOM_MESH, fileName=str(obj), physicsClientId=c)
        body = self.add(model, pose_mm, visual=vis)
        tex = self._textures.get(tag_id)
        if tex is None:
            tex = self._textures[tag_id] = int(
                p.loadTexture(str(obj.with_suffix(".png")), physicsClientId=c)
            )
        p.changeVisualShape(
            body, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1], physicsClientId=c
        )
        return body

    def settle(self, seconds: float = 1.0) -> None:
        self.world.advance(seconds)

    def pose(self, body: int) -> Array:
        return self.world.pose(body)

    def render(
        self,
        world_cam_mm: Array,
        intr: Intrinsics = D415_640,
        noise: D415Noise | None = None,
        rng: np.random.Generator | None = None,
    ) -> RGBD:
        """An RGB-D frame from a camera pose (mm, OpenCV convention), with noise if given."""
        frame = render(self.p, self.cid, world_cam_mm, intr)
        if noise is None:
            return frame
        return noise.apply(frame, rng if rng is not None else np.random.default_rng())

    def close(self) -> None:
        self.world.close()
