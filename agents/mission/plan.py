"""A plan in the graph: action nodes under the intention, in order.

The planner writes each action as a node of type ``action`` linked from the intention by a
``has_action`` edge, and each action to the one after it by a ``next`` edge. An action node
holds ``action_kind`` (what to do), ``action_index`` (its place in the plan),
``action_status`` (``pending``, ``running``, ``done``, ``failed``, with ``action_reason``),
``action_object`` (the object it concerns), and, by kind:

- a motion (``approach``, ``descend``, ``lift``, ``carry``, ``retreat``, ``look``, ``home``):
  ``action_target``, the tool pose from the arm base (vec6: mm, rad);
- a gripper action (``open``, ``close``, ``release``): ``action_width``, the finger opening
  (mm) it goes to;
- ``release`` also: ``place_pose``, the pose (from the world root) the object is let go at,
  and, written by the simulation handler before the arm moves, ``predicted_outcome``
  (``stable`` or ``falls``), ``predicted_pose`` and ``predicted_ms``; after the place, the
  planner writes ``observed_outcome``.

The intention node carries the plan's ``plan_state`` (``predicting``, ``executing``,
``checking``, ``achieved``, ``failed``), ``plan_version`` (one more at each replan) and
``plan_reason``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from dsr import Graph
from dsr.rtmath import Array, euler_from_matrix, make_rt

__all__ = [
    "GRIPPER_KINDS",
    "MOTION_KINDS",
    "Action",
    "Step",
    "current_action",
    "delete_plan",
    "describe",
    "plan_actions",
    "set_status",
    "vec6",
    "write_plan",
]

MOTION_KINDS = ("approach", "descend", "lift", "carry", "retreat", "look", "home")
GRIPPER_KINDS = ("open", "close", "release")
STATUSES = ("pending", "running", "done", "failed")


def vec6(m: Array) -> Array:
    """A 4x4 pose as the vec6 the graph stores (mm, rad; float32)."""
    return np.concatenate([m[:3, 3], euler_from_matrix(m[:3, :3])]).astype(np.float32)


def _matrix(v: object) -> Array | None:
    if v is None:
        return None
    a = np.asarray(v, float)
    if a.shape != (6,) or not np.all(np.isfinite(a)):
        return None
    return make_rt(a[:3], a[3:])


@dataclass(frozen=True)
class Step:
    """An action as the planner writes it."""

    kind: str
    obj: str = ""
    target: Array | None = None  # motion: the tool pose from the arm base (4x4, mm)
    width: float | None = None  # gripper: the opening (mm)
    place_pose: Array | None = None  # release: the object's pose from the root (4x4, mm)

    def __post_init__(self) -> None:
        if self.kind in MOTION_KINDS:
            if self.target is None:
                raise ValueError(f"a {self.kind} action needs a target tool pose")
        elif self.kind in GRIPPER_KINDS:
            if self.width is None or not 0 <= self.width <= 200:
                raise ValueError(f"a {self.kind} action needs a width of 0..200 mm")
        else:
            raise ValueError(f"unknown action kind {self.kind!r}")


@dataclass(frozen=True)
class Action:
    """An action as read back from the graph (anything malformed reads as None)."""

    id: int
    name: str
    kind: str
    index: int
    status: str
    obj: str
    target: Array | None
    width: float | None
    place_pose: Array | None
    predicted: str | None
    predicted_pose: Array | None
    observed: str | None
    reason: str

    @property
    def finished(self) -> bool:
        return self.status in ("done", "failed")


def write_plan(g: Graph, intention: str, steps: Iterable[Step], version: int) -> list[int]:
    """Replace the intention's plan by ``steps`` (in order); the new action nodes' ids."""
    ids: list[int] = []
    with g.batch():
        delete_plan(g, intention)
        for i, s in enumerate(steps):
            attrs: dict[str, object] = {
                "action_kind": s.kind,
                "action_index": i,
                "action_status": "pending",
                "action_object": s.obj,
            }
            if s.target is not None:
                attrs["action_target"] = vec6(s.target)
            if s.width is not None:
                attrs["action_width"] = float(s.width)
            if s.place_pose is not None:
                attrs["place_pose"] = vec6(s.place_pose)
            nid = g.insert_node("action", None, attrs)
            g.insert_or_assign_edge(intention, nid, "has_action")
            if ids:
                g.insert_or_assign_edge(ids[-1], nid, "next")
            ids.append(nid)
        g.update_node(intention, {"plan_version": int(version)})
    return ids


def plan_actions(g: Graph, intention: str) -> list[Action]:
    """The intention's actions in plan order ([] without an intention)."""
    if not g.has_node(intention):
        return []
    out = []
    for e in g.out_edges(intention, "has_action"):
        n = g.find_node(e.destination)
        if n is None or n.type != "action":
            continue
        kind, index, status = n.get("action_kind"), n.get("action_index"), n.get("action_status")
        if not isinstance(kind, str) or not isinstance(index, int) or status not in STATUSES:
            continue
        width = n.get("action_width")
        out.append(
            Action(
                n.id,
                n.name,
                kind,
                index,
                str(status),
                str(n.get("action_object", "")),
                _matrix(n.get("action_target")),
                float(width) if isinstance(width, float) else None,
                _matrix(n.get("place_pose")),
                n.get("predicted_outcome"),
                _matrix(n.get("predicted_pose")),
                n.get("observed_outcome"),
                str(n.get("action_reason", "")),
            )
        )
    return sorted(out, key=lambda a: a.index)


def current_action(actions: list[Action]) -> Action | None:
    """The first action not done yet (a failed one stops the plan there)."""
    for a in actions:
        if a.status != "done":
            return a
    return None


def set_status(g: Graph, action: int, status: str, reason: str = "") -> None:
    if status not in STATUSES:
        raise ValueError(f"status must be one of {STATUSES}")
    attrs: dict[str, object] = {"action_status": status}
    if reason:
        attrs["action_reason"] = reason
    g.update_node(action, attrs)


def delete_plan(g: Graph, intention: str) -> None:
    """Delete the intention's action nodes (their edges go with them)."""
    if not g.has_node(intention):
        return
    with g.batch():
        for e in g.out_edges(intention, "has_action"):
            if g.has_node(e.destination):
                g.delete_node(e.destination)


def describe(actions: list[Action]) -> str:
    """The plan as lines a person reads: ``[done] approach cube_2``."""
    lines = []
    for a in actions:
        extra = f" ({a.predicted})" if a.predicted else ""
        why = f": {a.reason}" if a.reason else ""
        lines.append(f"  {a.index + 1:>2}. [{a.status:^7}] {a.kind} {a.obj}{extra}{why}".rstrip())
    return "\n".join(lines)
