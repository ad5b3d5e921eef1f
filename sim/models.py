"""Object models of the simulation, read from ``sim/data/models.json`` (data, not code).

A model gives a shape (``box``, ``open_box``, ``sphere``), its size in metres, mass (0: static
or kinematic), friction and restitution. Inertia comes from the shape (PyBullet computes it from
the collision shape and mass), never from a fixed diagonal.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from dsr.errors import DSRError

__all__ = ["Model", "ModelError", "load_models"]

SHAPES = ("box", "open_box", "sphere")


class ModelError(DSRError):
    """A model file or entry is wrong, or a node type has no model."""


@dataclass(frozen=True)
class Model:
    name: str
    shape: str
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float = 0.0
    wall: float = 0.005
    mass: float = 0.0
    friction: float = 0.5
    restitution: float = 0.0
    ghost: bool = False
    driven: bool = False  # moved by a hand through a constraint, following its perceived pose
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def half_height(self) -> float:
        return self.radius if self.shape == "sphere" else self.size[2] / 2


def _model(name: str, spec: Any) -> Model:
    if not isinstance(spec, dict):
        raise ModelError(f"model {name!r}: must be an object")
    shape = spec.get("shape")
    if shape not in SHAPES:
        raise ModelError(f"model {name!r}: shape must be one of {SHAPES}, got {shape!r}")
    try:
        size = tuple(float(x) for x in spec.get("size", (0, 0, 0)))
        kw: dict[str, Any] = {
            "size": size,
            "radius": float(spec.get("radius", 0.0)),
            "wall": float(spec.get("wall", 0.005)),
            "mass": float(spec.get("mass", 0.0)),
            "friction": float(spec.get("friction", 0.5)),
            "restitution": float(spec.get("restitution", 0.0)),
            "ghost": bool(spec.get("ghost", False)),
            "driven": bool(spec.get("driven", False)),
            "origin": tuple(float(x) for x in spec.get("origin", (0, 0, 0))),
        }
    except (TypeError, ValueError) as exc:
        raise ModelError(f"model {name!r}: {exc}") from None
    if shape in ("box", "open_box") and (len(size) != 3 or min(size) <= 0):
        raise ModelError(f"model {name!r}: size must be 3 positive lengths in metres")
    if shape == "sphere" and kw["radius"] <= 0:
        raise ModelError(f"model {name!r}: radius must be > 0")
    if kw["mass"] < 0:
        raise ModelError(f"model {name!r}: mass must be >= 0")
    if shape == "open_box" and not 0 < kw["wall"] < min(size) / 2:
        raise ModelError(f"model {name!r}: wall must be between 0 and half the smallest side")
    return Model(name, shape, **kw)


def load_models(path: str | Path | None = None) -> dict[str, Model]:
    """The models of a JSON file (default: the packaged one), by node type."""
    if path is None:
        text = resources.files("sim").joinpath("data", "models.json").read_text("utf-8")
    else:
        try:
            text = Path(path).read_text("utf-8")
        except FileNotFoundError:
            raise ModelError(f"model file {path} does not exist") from None
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ModelError(f"model file {path or 'models.json'}: {exc}") from None
    return {k: _model(k, v) for k, v in raw.items() if not k.startswith("_")}
