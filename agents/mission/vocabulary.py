"""The mission vocabulary: what a person (or the scheduler) may ask the robot to do.

Four missions, each a line of text (``cortex mission set ...``):

- ``pick OBJECT``: take a cube from where it is and hold it above the table;
- ``place OBJECT on TARGET [at X Y]``: put a cube on the table (``TARGET`` = ``table``, at
  ``X Y`` mm in the world frame, default: where the cube is) or on another cube (stacking;
  ``at X Y`` is then an offset from that cube's centre, default 0 0);
- ``look at OBJECT``: put the wrist camera straight above an object;
- ``go home``: back to the top view.

:func:`parse_mission` checks a text against the graph: an unknown verb, a malformed line, an
object that is not a cube in the graph, a target that is neither the table nor another cube is
refused with a :class:`MissionError` whose message is the reason the mission manager writes
into ``mission_status``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dsr import Graph

__all__ = ["GRAMMAR", "Mission", "MissionError", "parse_mission"]

GRAMMAR = (
    "pick OBJECT",
    "place OBJECT on TARGET [at X Y]",
    "look at OBJECT",
    "go home",
)
PICKABLE = ("cube",)
"""The node types the gripper can take (a 40 mm cube fits between its fingers)."""
MAX_COORD_MM = 2000.0


class MissionError(ValueError):
    """A mission text that cannot be carried out, with the reason."""


@dataclass(frozen=True)
class Mission:
    """A checked mission: ``verb`` one of pick, place, look, home."""

    verb: str
    obj: str | None = None
    target: str | None = None  # place: "table" or a cube's name
    at: tuple[float, float] | None = None  # place: table xy (mm) or the offset on a cube

    @property
    def text(self) -> str:
        if self.verb == "home":
            return "go home"
        if self.verb == "look":
            return f"look at {self.obj}"
        if self.verb == "pick":
            return f"pick {self.obj}"
        at = f" at {self.at[0]:g} {self.at[1]:g}" if self.at is not None else ""
        return f"place {self.obj} on {self.target}{at}"


def _known() -> str:
    return "; known: " + ", ".join(repr(g) for g in GRAMMAR)


def _object(g: Graph, name: str, role: str) -> str:
    node = g.get_node(name) if g.has_node(name) else None
    if node is None:
        raise MissionError(f"no node {name!r} in the graph")
    if node.type not in PICKABLE:
        raise MissionError(f"{role} {name!r} is a {node.type}, not one of {', '.join(PICKABLE)}")
    return name


def _coords(words: list[str]) -> tuple[float, float]:
    if len(words) != 3 or words[0] != "at":
        raise MissionError("after the target: 'at X Y' (mm) or nothing")
    try:
        x, y = float(words[1]), float(words[2])
    except ValueError:
        raise MissionError(f"'at {words[1]} {words[2]}': X and Y must be numbers (mm)") from None
    if not (math.isfinite(x) and math.isfinite(y)) or max(abs(x), abs(y)) > MAX_COORD_MM:
        raise MissionError(f"'at {x:g} {y:g}': X and Y must be finite, within {MAX_COORD_MM:g} mm")
    return x, y


def parse_mission(text: str, g: Graph) -> Mission:
    """The mission a text asks for, checked against the graph ``g``; MissionError if not."""
    words = text.split()
    if not words:
        raise MissionError("empty mission" + _known())
    verb, rest = words[0].lower(), words[1:]
    if verb == "pick":
        if len(rest) != 1:
            raise MissionError("pick takes one object: 'pick OBJECT'")
        return Mission("pick", _object(g, rest[0], "object"))
    if verb == "place":
        if len(rest) < 3 or rest[1] != "on":
            raise MissionError("place takes 'place OBJECT on TARGET [at X Y]'")
        obj, target = _object(g, rest[0], "object"), rest[2]
        at = _coords(rest[3:]) if len(rest) > 3 else None
        if target != "table":
            _object(g, target, "target")
            if target == obj:
                raise MissionError(f"cannot place {obj!r} on itself")
        elif not g.has_node("table"):
            raise MissionError("no node 'table' in the graph")
        return Mission("place", obj, target, at)
    if verb == "look":
        if len(rest) != 2 or rest[0] != "at":
            raise MissionError("look takes 'look at OBJECT'")
        name = rest[1]
        if not g.has_node(name):
            raise MissionError(f"no node {name!r} in the graph")
        return Mission("look", name)
    if verb == "go":
        if rest != ["home"]:
            raise MissionError("'go home' is the only 'go' mission")
        return Mission("home")
    raise MissionError(f"unknown verb {verb!r}" + _known())
