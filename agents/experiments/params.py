"""The parameters of the experiments that the command line offers as flags: frozen
dataclasses with their checks, importable without the simulator (so that building the
``cortex`` command line loads neither PyBullet nor SciPy)."""

from __future__ import annotations

from dataclasses import dataclass

from sim.layouts import CAMERA_HEIGHT, CAMERA_HEIGHTS
from sim.tracking import ema_noise

__all__ = ["CUBES", "KINDS", "NOISE_B", "SCENES", "GraspParams", "PerceptionParams"]

SCENES = ("spread", "touching", "tower")
"""E1's scene types."""

KINDS = ("grasp", "near_miss", "touch_and_go")
"""G's trajectory kinds."""


NOISE_B = {"pos_sigma": 1.5, "yaw_sigma_deg": 1.0, "tilt_sigma_deg": 5.0, "outlier_rate": 0.05}
"""The pose-level noise model (b) of the protocol: E1's parameters that only
``noise="parametric"`` uses (None in :class:`PerceptionParams`: these values)."""

CUBES = (1, 6)
"""How many cubes E1's scenes may hold (the pair of ``touching`` and ``tower`` included)."""


@dataclass(frozen=True)
class PerceptionParams:
    """Every scene parameter of E1 (mm, degrees, seconds). The parameters of noise model (b)
    (:data:`NOISE_B`) are refused with the image pipeline, which makes its own noise."""

    hover_min: float = 5.0
    hover_max: float = 30.0
    pos_sigma: float | None = None
    yaw_sigma_deg: float | None = None
    tilt_sigma_deg: float | None = None
    outlier_rate: float | None = None
    outlier_tilt_deg: tuple[float, float] = (10.0, 25.0)
    n_cubes: int = 4
    camera_height: float = CAMERA_HEIGHT  # the top view's, above the table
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
        given = [n for n in NOISE_B if getattr(self, n) is not None]
        if self.noise == "image" and given:
            raise ValueError(
                f"{', '.join(given)}: noise model (b)'s, used only with noise 'parametric' "
                "(the image pipeline makes its own noise)"
            )
        if not 0 <= self.hover_min <= self.hover_max:
            raise ValueError("need 0 <= hover_min <= hover_max")
        for name in ("pos_sigma", "yaw_sigma_deg", "tilt_sigma_deg"):
            if self.b(name) < 0:
                raise ValueError(f"{name} must be >= 0")
        if not 0 <= self.b("outlier_rate") <= 1:
            raise ValueError("outlier_rate must be in [0, 1]")
        if not CUBES[0] <= self.n_cubes <= CUBES[1]:
            raise ValueError(f"n_cubes must be {CUBES[0]}..{CUBES[1]}")
        lo, hi = CAMERA_HEIGHTS
        if not lo <= self.camera_height <= hi:
            raise ValueError(f"camera_height must be {lo:g}..{hi:g} mm")
        if not 0 < self.tick_s <= 0.2 or self.max_s <= 0 or self.calm_s < 0:
            raise ValueError("need 0 < tick_s <= 0.2, max_s > 0, calm_s >= 0")
        lo, hi = self.friction
        if not 0 < lo <= hi:
            raise ValueError("friction range must be positive and ordered")

    def b(self, name: str) -> float:
        """A parameter of noise model (b): the one given, else the protocol's."""
        v = getattr(self, name)
        return NOISE_B[name] if v is None else float(v)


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

    @property
    def stated_sigma(self) -> float:
        """The noise of a fingertip position as the graph holds it (mm per axis): the hand
        detector's ``sigma`` after its EMA, which keeps ``ema / (2 - ema)`` of the variance
        of white noise. What the simulation handler is told."""
        return ema_noise(self.sigma, self.ema)
