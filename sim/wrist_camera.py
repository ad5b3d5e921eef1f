"""The synthetic wrist camera as an :class:`~hw.interfaces.RGBDSource`: a truth world of its
own with tagged cubes, rendered with the D415-like noise where the camera is.

``cubes`` tagged cubes (tag ids 0..n-1) are settled at random (``seed``) in a 20 x 14 cm area
under the top view; ``pose()`` says where the camera is (4x4, mm, in the world) at each frame.
``truth_out``: a file the true cube poses are written to, once settled and again at
:meth:`close` (for tests and demos; the system never reads it).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dsr.rtmath import Array
from hw.camera import Intrinsics

__all__ = ["SimulatedWristCamera"]

MAX_CUBES = 16


class SimulatedWristCamera:
    def __init__(
        self,
        intrinsics: Intrinsics,
        pose: Callable[[], Array],
        *,
        cubes: int = 4,
        seed: int = 0,
        truth_out: str | None = None,
    ) -> None:
        if not 0 <= cubes <= MAX_CUBES:
            raise ValueError(f"cubes must be 0..{MAX_CUBES}")
        self._intrinsics = intrinsics
        self.pose = pose
        self.cubes = cubes
        self.rng = np.random.default_rng(seed)
        self.truth_out = truth_out
        self.truth: Any = None

    @property
    def intrinsics(self) -> Intrinsics:
        return self._intrinsics

    def start(self) -> None:
        from sim.layouts import random_layout
        from sim.sensor_noise import D415Noise
        from sim.truth import TruthWorld

        self.truth = TruthWorld(friction=float(self.rng.uniform(0.45, 0.65)))
        self.noise = D415Noise().trial(self.rng)
        self.bodies = [
            self.truth.add_cube(i, pose)
            for i, pose in enumerate(random_layout(self.rng, self.cubes))
        ]
        self.truth.settle(1.0)
        self._write_truth()

    def _write_truth(self) -> None:
        if self.truth_out and self.truth is not None:
            poses = {
                f"cube_{i}": self.truth.pose(b).round(3).tolist() for i, b in enumerate(self.bodies)
            }
            tmp = Path(f"{self.truth_out}.tmp")
            tmp.write_text(json.dumps(poses))
            tmp.replace(self.truth_out)

    def frame(self) -> tuple[Array, Array]:
        f = self.truth.render(self.pose(), self._intrinsics, self.noise, self.rng)
        return f.rgb, np.clip(np.rint(f.depth * 1000.0), 0, 65535).astype(np.uint16)

    def close(self) -> None:
        if self.truth is not None:
            self._write_truth()
            self.truth.close()
            self.truth = None
