"""The simulation-handler agent: runs :class:`sim.handler.SimulationHandler` on the live graph.

Params: ``params.root`` (the world frame node, default ``root``); the noise perception states,
which sets the gains of the handler's filters (:mod:`sim.tracking`): ``perception_sigma_mm``
(cube and box positions, per axis; default 2); and, for a hand whose node does not state its
own (``noise_sigma_mm``, ``smoothing_ema``: the hand detector writes them),
``fingertip_sigma_mm`` (fingertip positions as the hand detector writes them, after its EMA;
default 5, the 8 mm of MediaPipe-on-depth smoothed by an EMA of 0.6) and ``fingertip_ema``
(the weight that EMA gives a new reading: a held object's track is fed the readings the EMA
was given, whose noise is white; exact when the handler sees each reading, i.e. ticks at the
detector's rate, both 20 Hz by default; 1 turns it off); ``hand_accel_mm_s2`` (how hard a
hand accelerates what it moves; default 3000). The tick is ``1 / rate_hz`` (20 Hz by default
for this agent): each step advances physics by one tick of simulated time.

Prediction: every ``release`` action of the current plan that has no ``predicted_outcome``
yet is run forward in a copy of the handler's world (:func:`sim.predict.predict_place`, over
``predict_horizon_s``), and the outcome (``stable`` / ``falls``), the final pose and the time
it took are written on the action node, before the arm moves.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from agents.runtime import Agent

__all__ = ["SimulationAgent"]


@dataclass(frozen=True)
class SimulationParams:
    root: str = "root"
    perception_sigma_mm: float = 2.0
    fingertip_sigma_mm: float = 5.0
    fingertip_ema: float = 0.6
    hand_accel_mm_s2: float = 3000.0
    predict_horizon_s: float = 1.5

    def __post_init__(self) -> None:
        if not 0 < self.predict_horizon_s <= 10:
            raise ValueError("predict_horizon_s must be in (0, 10] s")
        if not 0 < self.fingertip_ema <= 1:
            raise ValueError("fingertip_ema must be in (0, 1]")
        if self.perception_sigma_mm < 0 or self.fingertip_sigma_mm < 0:
            raise ValueError("perception_sigma_mm and fingertip_sigma_mm must be >= 0")
        if self.hand_accel_mm_s2 <= 0:
            raise ValueError("hand_accel_mm_s2 must be > 0")


class SimulationAgent(Agent):
    """Keeps a PyBullet simulation in sync with the graph; writes virtual_RT edges back."""

    kind = "simulation-handler"

    default_rate_hz = 20.0
    Params = SimulationParams
    params: SimulationParams

    def __init__(self, config: dict[str, Any], **kw: Any) -> None:
        super().__init__(config, **kw)
        self.handler: Any = None

    def on_start(self) -> None:
        from sim.handler import SimulationHandler

        p = self.params
        self.handler = SimulationHandler(
            self.g,
            root=p.root,
            tick_s=1.0 / self.rate_hz,
            perception_sigma_mm=p.perception_sigma_mm,
            fingertip_sigma_mm=p.fingertip_sigma_mm,
            fingertip_ema=p.fingertip_ema,
            hand_accel_mm_s2=p.hand_accel_mm_s2,
        )

    def step(self) -> None:
        self.handler.tick()
        self._predict()

    def _predict(self) -> None:
        from agents.mission.predictions import predict_pending

        predict_pending(self.g, self.handler, self.params.predict_horizon_s, self.name)

    def on_stop(self) -> None:
        if self.handler is not None:
            self.handler.close()
