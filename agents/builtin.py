"""Small agents that come with the runtime (the reference system's agents live beside them)."""

from __future__ import annotations

from dataclasses import dataclass

from agents.runtime import Agent

__all__ = ["AGENTS", "HeartbeatAgent", "IdleAgent"]


class IdleAgent(Agent):
    """Holds a replica and its presence; writes nothing. Useful as a keeper of the graph."""

    kind = "idle"


@dataclass(frozen=True)
class HeartbeatParams:
    node: str | None = None
    max_beats: int | None = None


class HeartbeatAgent(Agent):
    """Writes an increasing ``heartbeat`` counter on node ``params.node`` (default
    ``heartbeat_<id>``, created if missing) every step, up to ``params.max_beats`` if given."""

    kind = "heartbeat"
    Params = HeartbeatParams
    params: HeartbeatParams

    def on_start(self) -> None:
        self.node = self.params.node or f"heartbeat_{self.agent_id}"
        if not self.g.has_node(self.node):
            self.g.insert_node("object", self.node)
        self.count = int(self.g.get_attr(self.node, "heartbeat", 0))
        self.max_beats = self.params.max_beats

    def step(self) -> None:
        if self.max_beats is not None and self.count >= self.max_beats:
            return
        self.count += 1
        self.g.set_attr(self.node, "heartbeat", self.count)


def _all() -> dict[str, type[Agent]]:
    from agents.arm_controller import ArmControllerAgent
    from agents.hand_detector import HandDetectorAgent
    from agents.mission_manager import MissionManagerAgent
    from agents.planner import PlannerAgent
    from agents.scene_estimator import SceneEstimatorAgent
    from agents.simulation import SimulationAgent
    from agents.viewer.agent import ViewerAgent

    kinds = (
        IdleAgent,
        HeartbeatAgent,
        SimulationAgent,
        SceneEstimatorAgent,
        ArmControllerAgent,
        HandDetectorAgent,
        MissionManagerAgent,
        PlannerAgent,
        ViewerAgent,
    )
    return {a.kind: a for a in kinds}


AGENTS: dict[str, type[Agent]] = _all()
