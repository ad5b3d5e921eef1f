"""The D415-like sensor noise of EXPERIMENTS.md, noise model (a), applied to rendered frames.

Colour: Gaussian blur (sigma 0.8 px), an optional exposure gain U(0.8, 1.2), additive N(0, 3)
grey levels. Depth: the stereo RMS model sigma_z = 0.08 z^2 / (f_px * 0.055 m), a per-trial
depth-scale bias U(-0.5 %, +0.5 %) (drawn once, by the caller, with :meth:`D415Noise.trial`),
quantisation to 1 mm, readings within 2 px of a depth edge dropped with probability 0.2, and
nothing below the D415's 0.16 m minimum range.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from dsr.rtmath import Array
from sim.camera import RGBD

__all__ = ["D415Noise"]


@dataclass(frozen=True)
class D415Noise:
    blur_px: float = 0.8
    grey_sigma: float = 3.0
    gain: tuple[float, float] = (1.0, 1.0)
    subpixel: float = 0.08
    baseline_m: float = 0.055
    depth_scale: float = 1.0
    quantum_m: float = 0.001
    edge_px: int = 2
    edge_jump_m: float = 0.01
    edge_drop: float = 0.2
    min_range_m: float = 0.16

    def __post_init__(self) -> None:
        if self.blur_px < 0 or self.grey_sigma < 0 or self.subpixel < 0:
            raise ValueError("noise levels must be >= 0")
        if not 0 <= self.edge_drop <= 1 or self.baseline_m <= 0 or self.depth_scale <= 0:
            raise ValueError("need 0 <= edge_drop <= 1, baseline_m > 0, depth_scale > 0")

    def trial(self, rng: np.random.Generator, bias: float = 0.005) -> D415Noise:
        """This model with a depth-scale bias drawn for one trial, U(-bias, +bias)."""
        return replace(self, depth_scale=1.0 + float(rng.uniform(-bias, bias)))

    def apply(self, frame: RGBD, rng: np.random.Generator) -> RGBD:
        return RGBD(
            self.colour(frame.rgb, rng),
            self.depth(frame.depth, frame.intrinsics.fx, rng),
            frame.intrinsics,
        )

    def colour(self, rgb: Array, rng: np.random.Generator) -> Array:
        img = rgb.astype(np.float32)
        if self.blur_px > 0:
            img = ndimage.gaussian_filter(img, sigma=(self.blur_px, self.blur_px, 0))
        lo, hi = self.gain
        img *= float(rng.uniform(lo, hi)) if hi > lo else lo
        img += rng.normal(0.0, self.grey_sigma, img.shape[:2])[..., None].astype(np.float32)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)

    def depth(self, depth: Array, f_px: float, rng: np.random.Generator) -> Array:
        z = depth.astype(np.float64)
        valid = z > 0
        sigma = self.subpixel * z * z / (f_px * self.baseline_m)
        z = (z + rng.normal(0.0, 1.0, z.shape) * sigma) * self.depth_scale
        if self.quantum_m > 0:
            z = np.round(z / self.quantum_m) * self.quantum_m
        if self.edge_px > 0 and self.edge_drop > 0:
            size = 2 * self.edge_px + 1
            span = ndimage.maximum_filter(depth, size) - ndimage.minimum_filter(depth, size)
            near_edge = span > self.edge_jump_m
            valid &= ~(near_edge & (rng.random(z.shape) < self.edge_drop))
        valid &= z >= self.min_range_m
        return np.where(valid, z, 0.0).astype(np.float32)
