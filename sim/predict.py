"""Prediction: a placement run forward in a copy of the simulation handler's world.

Before the arm lets an object go, :func:`predict_place` copies the handler's belief (every
body but the object placed and the fingertips, at its current pose, with its model) into a
fresh world of its own, puts the object at the pose it will be let go at, and lets physics run
for ``horizon_s``. The placement is ``stable`` when the object ends near where it was put
(within ``tolerance_mm``, tilted less than ``tilt_deg``) and nothing else it touches moved by
more than ``tolerance_mm``; otherwise it ``falls`` (off a tower's edge, half off the table, or
knocking the tower over). The handler's own world is not touched.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from dsr.rtmath import Array
from sim.bullet import BulletWorld
from sim.handler import SimulationHandler

__all__ = ["Prediction", "predict_place"]


@dataclass(frozen=True)
class Prediction:
    stable: bool
    pose: Array  # the object's pose at the end (4x4, mm)
    moved_mm: float  # how far it ended from where it was put
    tilt_deg: float
    others_mm: float  # the most another body moved
    seconds: float  # the time the prediction took

    @property
    def outcome(self) -> str:
        return "stable" if self.stable else "falls"


def _tilt_deg(a: Array, b: Array) -> float:
    c = float(np.clip(a[:3, 2] @ b[:3, 2], -1.0, 1.0))
    return math.degrees(math.acos(c))


def predict_place(
    handler: SimulationHandler,
    node: int,
    pose: Array,
    *,
    model: str = "cube",
    horizon_s: float = 1.5,
    tolerance_mm: float = 8.0,
    tilt_deg: float = 10.0,
) -> Prediction:
    """What happens when the object ``node`` (its body's model, else ``model``) is let go at
    ``pose`` (4x4 mm, from the handler's root) in the handler's world as it is now."""
    t0 = time.perf_counter()
    own = handler.bodies.get(node)
    m = own.model if own is not None else handler.models[model]
    world = BulletWorld()
    try:
        copies: list[tuple[int, Array]] = []
        for b in handler.bodies.values():
            if b.node == node or b.model.ghost:
                continue
            at = handler.world.pose(b.body)
            copies.append((world.add(b.model, at), at))
        placed = world.add(m, pose)
        world.advance(horizon_s)
        end = world.pose(placed)
        moved = float(np.linalg.norm(end[:3, 3] - pose[:3, 3]))
        tilt = _tilt_deg(end, pose)
        others = max(
            (float(np.linalg.norm(world.pose(c)[:3, 3] - at[:3, 3])) for c, at in copies),
            default=0.0,
        )
    finally:
        world.close()
    stable = moved <= tolerance_mm and tilt <= tilt_deg and others <= tolerance_mm
    return Prediction(stable, end, moved, tilt, others, time.perf_counter() - t0)
