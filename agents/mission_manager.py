"""The mission-manager agent: the robot's current intention, under ``mind``.

A mission is asked for by writing ``mission_request`` (a string) on the ``mind`` node -
``cortex mission set "pick cube_0"`` does it from a terminal, on any machine. The mission
manager owns the intention node (``current_intention``, type ``intention``), hanging from
``mind`` by an RT edge and linked by a ``has_intention`` edge: it writes ``intention_text``,
``intention_state`` (``active``) and ``intention_since`` (ns), and answers on ``mind`` with
``mission_status``. An empty request (``cortex mission clear``) ends the mission: the intention
node is deleted. A request naming a node that is not in the graph (``pick X`` with no ``X``)
is refused with a reason in ``mission_status``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from agents.runtime import Agent
from dsr import Graph
from dsr.values import ValueType

__all__ = ["INTENTION", "MissionManager", "MissionManagerAgent"]

INTENTION = "current_intention"
VERBS = ("pick", "place", "watch", "calibrate", "idle")


class MissionManager:
    """Turns mission requests on ``mind`` into the intention node."""

    def __init__(self, g: Graph, mind: str = "mind") -> None:
        if not g.has_node(mind):
            raise ValueError(f"there is no {mind!r} node in the graph")
        self.g, self.mind = g, mind
        self.handled: str | None = None

    def poll(self) -> None:
        g = self.g
        req = g.get_attr(self.mind, "mission_request", None)
        if not isinstance(req, str) or req == self.handled:
            return
        self.handled = req
        text = req.strip()
        if not text:
            if g.has_node(INTENTION):
                g.delete_node(INTENTION)
            g.set_attr(self.mind, "mission_status", "idle")
            return
        verb, *rest = text.split()
        if verb not in VERBS:
            g.set_attr(
                self.mind,
                "mission_status",
                f"refused: unknown verb {verb!r}; known: {', '.join(VERBS)}",
            )
            return
        missing = [n for n in rest if not g.has_node(n)]
        if missing:
            g.set_attr(self.mind, "mission_status", f"refused: no node {missing[0]!r}")
            return
        with g.batch():
            if not g.has_node(INTENTION):
                g.insert_node("intention", INTENTION)
                g.rt.insert_or_assign(self.mind, INTENTION, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
                g.insert_or_assign_edge(self.mind, INTENTION, "has_intention")
            g.update_node(
                INTENTION,
                {
                    "intention_text": text,
                    "intention_state": "active",
                    "intention_since": time.time_ns(),
                },
                attr_types={"intention_since": ValueType.UINT64},
            )
            g.set_attr(self.mind, "mission_status", f"active: {text}")


@dataclass(frozen=True)
class MissionParams:
    mind: str = "mind"


class MissionManagerAgent(Agent):
    """Keeps the current intention under ``mind`` from mission requests (cortex mission)."""

    kind = "mission-manager"
    default_rate_hz = 10.0
    Params = MissionParams
    params: MissionParams

    def on_start(self) -> None:
        self.manager = MissionManager(self.g, self.params.mind)

    def step(self) -> None:
        self.manager.poll()
