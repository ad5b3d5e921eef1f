"""The mission-manager agent: the robot's current intention, under ``mind``.

A mission is asked for by writing ``mission_request`` (a string) on the ``mind`` node -
``cortex mission set "pick cube_0"`` does it from a terminal, on any machine. The mission
manager checks it against the vocabulary (:mod:`agents.mission.vocabulary`: ``pick``,
``place ... on ...``, ``look at``, ``go home``) and the graph: an unknown verb or object is
refused with the reason in ``mission_status`` on ``mind``. An accepted mission becomes the
intention node (``current_intention``, type ``intention``), hanging from ``mind`` by an RT edge
and linked by a ``has_intention`` edge, with ``intention_text``, ``intention_state``
(``active``) and ``intention_since`` (ns). A new mission replaces the current one.

The planner hangs a plan from the intention and writes its ``plan_state``; when that is
``achieved`` (the goal seen to hold) or ``failed``, the mission manager ends the mission: it
deletes the intention and its plan, writes ``done: ...`` or ``failed: ...: reason`` in
``mission_status`` and appends the outcome to ``mission_history`` (a JSON list on ``mind``,
the last :data:`HISTORY` missions: text, outcome, reason, start, duration). An empty request
(``cortex mission clear``) cancels the mission.

Periodic missions: ``mission_schedule`` on ``mind`` (a JSON list of ``{"every_s": s, "text":
t}``, written by ``cortex mission every``) starts each one every ``every_s`` seconds, when no
other mission is running (a due one waits for the current mission to end).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from agents.mission.plan import delete_plan
from agents.mission.planner import INTENTION
from agents.mission.vocabulary import MissionError, parse_mission
from agents.runtime import Agent
from dsr import Graph
from dsr.values import ValueType

__all__ = [
    "HISTORY",
    "INTENTION",
    "MissionManager",
    "MissionManagerAgent",
    "parse_schedule",
    "read_history",
]

HISTORY = 50
MIN_PERIOD_S = 1.0


def read_history(g: Graph, mind: str = "mind") -> list[dict[str, Any]]:
    """The missions ended so far, oldest first ([] if none or unreadable)."""
    try:
        data = json.loads(str(g.get_attr(mind, "mission_history", "[]")))
    except (json.JSONDecodeError, ValueError):
        return []
    return [d for d in data if isinstance(d, dict)] if isinstance(data, list) else []


def parse_schedule(text: object) -> list[tuple[float, str]]:
    """``mission_schedule`` as (period s, mission text) pairs; ValueError if malformed."""
    if text is None or text == "":
        return []
    try:
        data = json.loads(str(text))
    except json.JSONDecodeError as exc:
        raise ValueError(f"mission_schedule is not JSON: {exc}") from None
    if not isinstance(data, list):
        raise ValueError("mission_schedule is a JSON list of {every_s, text}")
    out = []
    for d in data:
        every, what = (d.get("every_s"), d.get("text")) if isinstance(d, dict) else (None, None)
        if not isinstance(every, (int, float)) or not math.isfinite(every):
            raise ValueError(f"mission_schedule entry {d!r}: every_s must be a number")
        if every < MIN_PERIOD_S or not isinstance(what, str) or not what.strip():
            raise ValueError(
                f"mission_schedule entry {d!r}: every_s >= {MIN_PERIOD_S:g} and a mission text"
            )
        out.append((float(every), what.strip()))
    return out


class MissionManager:
    """Turns mission requests on ``mind`` into the intention node, and ends missions."""

    def __init__(
        self,
        g: Graph,
        mind: str = "mind",
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not g.has_node(mind):
            raise ValueError(f"there is no {mind!r} node in the graph")
        self.g, self.mind, self.clock = g, mind, clock
        self.handled: int | None = None  # the stamp of the last request handled
        self.schedule_text: object = None
        self.schedule: list[tuple[float, str]] = []
        self.due: list[float] = []
        self.started: tuple[str, int, float] | None = None  # text, wall ns, monotonic

    def _status(self, text: str) -> None:
        self.g.set_attr(self.mind, "mission_status", text)

    def poll(self) -> None:
        self._requests()
        self._outcome()
        self._scheduled()

    def _requests(self) -> None:
        node = self.g.find_node(self.mind)
        a = None if node is None else node.attrs.get("mission_request")
        if a is None or not isinstance(a.value, str) or a.hlc == self.handled:
            return
        self.handled = a.hlc
        text = a.value.strip()
        if not text:
            if self.g.has_node(INTENTION):
                self._end("cancelled", "")
            self._status("idle")
            return
        self.start(text)

    def start(self, text: str) -> bool:
        """Start the mission ``text`` (replacing the current one); False if refused."""
        g = self.g
        try:
            mission = parse_mission(text, g)
        except MissionError as exc:
            self._status(f"refused: {exc}")
            return False
        if g.has_node(INTENTION):
            self._end("replaced", f"by {mission.text}")
        now = time.time_ns()
        with g.batch():
            g.insert_node("intention", INTENTION)
            g.rt.insert_or_assign(self.mind, INTENTION, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
            g.insert_or_assign_edge(self.mind, INTENTION, "has_intention")
            g.update_node(
                INTENTION,
                {
                    "intention_text": mission.text,
                    "intention_state": "active",
                    "intention_since": now,
                },
                attr_types={"intention_since": ValueType.UINT64},
            )
            self._status(f"active: {mission.text}")
        self.started = (mission.text, now, self.clock())
        return True

    def _outcome(self) -> None:
        node = self.g.find_node(INTENTION)
        if node is None:
            return
        state = node.get("plan_state")
        if state == "achieved":
            self._end("achieved", "")
        elif state == "failed":
            self._end("failed", str(node.get("plan_reason", "")))

    def _end(self, outcome: str, reason: str) -> None:
        """Delete the intention and its plan; record the mission's outcome."""
        g = self.g
        node = g.find_node(INTENTION)
        text = "" if node is None else str(node.get("intention_text", ""))
        since = node.get("intention_since") if node is not None else None
        t0 = since if isinstance(since, int) else time.time_ns()
        seconds = (time.time_ns() - t0) / 1e9
        if self.started is not None and self.started[0] == text and self.started[1] == t0:
            seconds = self.clock() - self.started[2]
        entry = {
            "text": text,
            "outcome": outcome,
            "reason": reason,
            "started_ns": t0,
            "seconds": round(seconds, 3),
        }
        history = (read_history(g, self.mind) + [entry])[-HISTORY:]
        with g.batch():
            delete_plan(g, INTENTION)
            if g.has_node(INTENTION):
                g.delete_node(INTENTION)
            g.set_attr(self.mind, "mission_history", json.dumps(history))
            if outcome == "achieved":
                self._status(f"done: {text} ({seconds:.1f} s)")
            elif outcome == "failed":
                self._status(f"failed: {text}: {reason}")
        self.started = None

    def _scheduled(self) -> None:
        text = self.g.get_attr(self.mind, "mission_schedule", None)
        if text != self.schedule_text:
            self.schedule_text = text
            try:
                self.schedule = parse_schedule(text)
            except ValueError as exc:
                self.schedule = []
                self._status(f"refused: {exc}")
            now = self.clock()
            self.due = [now + every for every, _ in self.schedule]
        if not self.schedule or self.g.has_node(INTENTION):
            return
        now = self.clock()
        for i, (every, what) in enumerate(self.schedule):
            if now >= self.due[i]:
                self.due[i] = now + every
                self.start(what)
                return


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
