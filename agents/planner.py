"""The planner agent: turns the current intention into a plan and watches it to its end
(:mod:`agents.mission.planner`). Params: those of :class:`~agents.mission.planner.PlannerParams`
(the frames' names, ``home`` (the tool pose of ``go home``), ``look_height_mm``, ``replan_mm``,
``max_replans`` and the timeouts)."""

from __future__ import annotations

from agents.mission.planner import Planner, PlannerParams
from agents.runtime import Agent

__all__ = ["PlannerAgent"]


class PlannerAgent(Agent):
    """Writes the plan of the intention under ``mind``; replans; checks the goal."""

    kind = "planner"
    default_rate_hz = 10.0
    Params = PlannerParams
    params: PlannerParams

    def on_start(self) -> None:
        self.planner = Planner(self.g, self.params)

    def step(self) -> None:
        self.planner.poll()
