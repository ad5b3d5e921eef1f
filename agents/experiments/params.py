"""The parameters of the experiments that the command line offers as flags: frozen
dataclasses with their checks, importable without the simulator (so that building the
``cortex`` command line loads neither PyBullet nor SciPy)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["KINDS", "SCENES", "GraspParams", "PerceptionParams"]

SCENES = ("spread", "touching", "tower")
"""E1's scene types."""

KINDS = ("grasp", "near_miss", "touch_and_go")
"""G's trajectory kinds."""


@dataclass(frozen=True)
class PerceptionParams:
    """Every scene parameter of E1 (mm, degrees, seconds)."""

    hover_min: float = 5.0
    hover_max: float = 30.0
    pos_sigma: float = 1.5
    yaw_sigma_deg: float = 1.0
    tilt_sigma_deg: float = 5.0
    outlier_rate: float = 0.05
    outlier_tilt_deg: tuple[float, float] = (10.0, 25.0)
    penetration: tuple[float, float] = (5.0, 15.0)
    tower_offset: tuple[float, float] = (-10.0, 20.0)
    friction: tuple[float, float] = (0.45, 0.65)
    tick_s: float = 0.05
    calm_s: float = 0.25
    max_s: float = 3.0
    area: tuple[float, float] = (200.0, 140.0)
    noise: str = "image"  # "image" (rendered frames + tag estimator) or "parametric" (b)

    def __post_init__(self) -> None:
        if self.noise not in ("image", "parametric"):
            raise ValueError("noise must be 'image' or 'parametric'")
        if not 0 <= self.hover_min <= self.hover_max:
            raise ValueError("need 0 <= hover_min <= hover_max")
        for name in ("pos_sigma", "yaw_sigma_deg", "tilt_sigma_deg"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0")
        if not 0 <= self.outlier_rate <= 1:
            raise ValueError("outlier_rate must be in [0, 1]")
        if not 0 < self.tick_s <= 0.2 or self.max_s <= 0 or self.calm_s < 0:
            raise ValueError("need 0 < tick_s <= 0.2, max_s > 0, calm_s >= 0")
        lo, hi = self.friction
        if not 0 < lo <= hi:
            raise ValueError("friction range must be positive and ordered")


@dataclass(frozen=True)
class GraspParams:
    radius: float = 15.0  # fingertip sphere, mm
    sigma: float = 8.0  # fingertip noise per axis, mm
    dropout: float = 0.05
    ema: float = 0.6  # weight of the new sample
    pad: float = 10.0  # pads this far outside the faces when pinching, mm
    miss: float = 25.0  # near miss: pads stop this far from the faces, mm
    release_ticks: int = 5
    tick_s: float = 0.05
    onset_window: int = 3  # ticks within which every fingertip must have touched

    def __post_init__(self) -> None:
        if self.radius <= 0 or self.sigma < 0 or not 0 <= self.dropout < 1:
            raise ValueError("need radius > 0, sigma >= 0, 0 <= dropout < 1")
        if not 0 < self.ema <= 1 or self.release_ticks < 1 or not 0 < self.tick_s <= 0.2:
            raise ValueError("need 0 < ema <= 1, release_ticks >= 1, 0 < tick_s <= 0.2")
        if self.pad < 0 or self.miss < 0:
            raise ValueError("pad and miss are distances >= 0")
