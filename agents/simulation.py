"""The simulation-handler agent: runs :class:`sim.handler.SimulationHandler` on the live graph.

Params: ``params.root`` (the world frame node, default ``root``). The tick is ``1 / rate_hz``
(20 Hz by default for this agent): each step advances physics by one tick of simulated time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from agents.runtime import Agent

__all__ = ["SimulationAgent"]


@dataclass(frozen=True)
class SimulationParams:
    root: str = "root"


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

        self.handler = SimulationHandler(self.g, root=self.params.root, tick_s=1.0 / self.rate_hz)

    def step(self) -> None:
        self.handler.tick()

    def on_stop(self) -> None:
        if self.handler is not None:
            self.handler.close()
