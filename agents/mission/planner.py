"""The planner: the current intention becomes a plan of arm actions, watched until the goal
is seen to hold.

For the mission the intention names (:mod:`agents.mission.vocabulary`) the planner writes a
plan under the intention (:mod:`agents.mission.plan`) from what the agents believe
(:func:`~agents.mission.world.believed`), and then watches it:

- a plan with a place waits for the simulation handler's prediction of each place
  (``plan_state = predicting``); a place predicted to fall is refused before the arm moves;
- while the arm carries the plan out (``executing``), the planner replans when the world
  changes under it (the object to take, or the one to stack on, believed more than
  ``replan_mm`` from where the plan assumed it) or when a grasp closed on nothing, at most
  ``max_replans`` times; a missing object, an unreachable pose, an action the arm does not
  finish in ``action_timeout_s`` end the mission ``failed`` with the reason;
- when every action is done (``checking``), the goal must be seen to hold in the perceived
  world within ``check_timeout_s``: a placed cube where it was to go, a picked one in the
  gripper, a looked-at object in view. Only then is the plan ``achieved``; the mission
  manager then deletes the intention.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from agents.mission.geometry import (
    APPROACH_MM,
    CLEAR_MM,
    OPEN_MM,
    camera_over,
    grasp_pose,
    place_tool_pose,
    upright,
    wrist_of,
    yaw_of,
)
from agents.mission.plan import Action, Step, current_action, plan_actions, write_plan
from agents.mission.vocabulary import Mission, MissionError, parse_mission
from agents.mission.world import believed, perceived, tool_pose
from dsr import Graph, NodeNotFound
from dsr.rtmath import Array, invert, make_rt

__all__ = ["INTENTION", "PlanError", "Planner", "PlannerParams"]

INTENTION = "current_intention"
HOME = (330.0, -20.0, 500.0, 0.0, math.pi, math.pi / 2)


class PlanError(ValueError):
    """The mission cannot be planned in the world as believed."""


@dataclass(frozen=True)
class PlannerParams:
    root: str = "root"
    arm_base: str = "arm_base"
    gripper: str = "gripper"
    camera: str = "camera"
    home: tuple[float, ...] = HOME
    look_height_mm: float = 430.0
    replan_mm: float = 15.0
    max_replans: int = 3
    action_timeout_s: float = 30.0
    predict_timeout_s: float = 10.0
    check_timeout_s: float = 8.0
    place_tolerance_mm: float = 10.0

    def __post_init__(self) -> None:
        if len(self.home) != 6 or not all(math.isfinite(float(v)) for v in self.home):
            raise ValueError("home is a tool pose [x, y, z, rx, ry, rz] (mm, rad)")
        for name in ("look_height_mm", "replan_mm", "action_timeout_s", "check_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0")
        if self.max_replans < 0:
            raise ValueError("max_replans must be >= 0")


@dataclass
class _Goal:
    mission: Mission
    assumed: dict[str, Array] = field(default_factory=dict)  # what the plan took as true
    place: Array | None = None  # place: the object's goal pose


def _up(m: Array, mm: float) -> Array:
    out = m.copy()
    out[2, 3] += mm
    return out


def _half(g: Graph, name: str) -> float:
    size = g.get_attr(name, "cube_size", 40.0)
    return float(size) / 2 if isinstance(size, float) and 0 < size < 500 else 20.0


class Planner:
    """Plans the intention under ``mind`` and watches its execution; call :meth:`poll`."""

    def __init__(
        self,
        g: Graph,
        params: PlannerParams | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.g, self.p, self.clock = g, params or PlannerParams(), clock
        self.key: tuple[object, object] | None = None
        self.goal: _Goal | None = None
        self.replans = 0
        self.since = 0.0  # when the current state (or action) began, on self.clock
        self.check_ns = 0
        self.watching: tuple[int, str] | None = None

    # --- the loop -----------------------------------------------------------------------------

    def poll(self) -> None:
        node = self.g.find_node(INTENTION)
        if node is None:
            self.key, self.goal = None, None
            return
        state = node.get("plan_state")
        if state in ("achieved", "failed"):
            return
        key = (node.get("intention_text"), node.get("intention_since"))
        if key != self.key or self.goal is None:
            self.key, self.replans = key, 0
            self._plan(str(node.get("intention_text", "")), "")
        elif state == "predicting":
            self._await_predictions()
        elif state == "executing":
            self._watch()
        elif state == "checking":
            self._check()

    def _state(self, state: str, reason: str | None = None) -> None:
        attrs: dict[str, object] = {"plan_state": state}
        if reason is not None:
            attrs["plan_reason"] = reason
        self.since = self.clock()
        try:
            self.g.update_node(INTENTION, attrs)
        except NodeNotFound:  # the mission manager ended the mission meanwhile
            self.key, self.goal = None, None

    def _fail(self, reason: str) -> None:
        self._state("failed", reason)

    # --- planning -----------------------------------------------------------------------------

    def _plan(self, text: str, reason: str) -> None:
        try:
            mission = parse_mission(text, self.g)
            steps, goal = self._build(mission)
        except (MissionError, PlanError) as exc:
            self.goal = None
            self._fail(str(exc))  # (a failed plan_state ends polling this intention)
            return
        version = int(self.g.get_attr(INTENTION, "plan_version", 0) or 0) + 1
        write_plan(self.g, INTENTION, steps, version)
        self.goal, self.watching = goal, None
        predicting = any(s.kind == "release" for s in steps)
        self._state("predicting" if predicting else "executing", reason)

    def _to_base(self, m: Array) -> Array:
        base = self.g.rt.transform(self.p.root, self.p.arm_base)
        out: Array = invert(base) @ m
        return out

    def _belief(self, name: str) -> Array:
        pose = believed(self.g, name, self.p.root)
        if pose is None:
            raise PlanError(f"{name} has no pose: it was never perceived")
        return upright(pose)

    def _covered(self, name: str, pose: Array) -> None:
        """PlanError if another cube sits on the cube ``name`` (at ``pose``)."""
        for n in self.g.nodes("cube"):
            if n.name == name or self._held(n.name):
                continue
            other = believed(self.g, n.name, self.p.root)
            if other is None:
                continue
            d = other[:3, 3] - pose[:3, 3]
            if float(np.linalg.norm(d[:2])) < 2 * _half(self.g, name) and 0 < d[2] < 3 * _half(
                self.g, name
            ):
                raise PlanError(f"{n.name} is on {name}: move it first")

    def _held(self, name: str) -> bool:
        return self.g.find_edge(self.p.gripper, name, "grasping") is not None

    def _build(self, m: Mission) -> tuple[list[Step], _Goal]:
        p, g = self.p, self.g
        tool = tool_pose(g, p.gripper, p.root)
        if tool is None:
            raise PlanError(f"the gripper {p.gripper!r} has no pose: is the arm controller up?")
        hand_eye = g.rt.transform(p.gripper, p.camera)
        base = self._to_base
        goal = _Goal(m)
        if m.verb == "home":
            return [Step("home", target=make_rt(p.home[:3], p.home[3:]))], goal
        assert m.obj is not None
        if m.verb == "look":
            at = self._belief(m.obj)
            view = camera_over(at[:3, 3], at[2, 3] + p.look_height_mm, hand_eye, wrist_of(tool))
            return [Step("look", m.obj, target=base(view))], goal
        held = [e.destination for e in g.out_edges(p.gripper, "grasping")]
        holding = self._held(m.obj)
        if held and not holding:
            names = ", ".join(str(g.name_of(h)) for h in held)
            raise PlanError(f"the gripper holds {names}: place it first")
        obj = self._belief(m.obj)
        steps: list[Step] = []
        if holding:
            grasp = tool
        else:
            self._covered(m.obj, obj)
            goal.assumed[m.obj] = obj
            grasp = grasp_pose(obj, tool)
            steps += [
                Step("open", m.obj, width=OPEN_MM),
                Step("approach", m.obj, target=base(_up(grasp, APPROACH_MM))),
                Step("descend", m.obj, target=base(grasp)),
                Step("close", m.obj, width=0.0),
                Step("lift", m.obj, target=base(_up(grasp, APPROACH_MM))),
            ]
        if m.verb == "pick":
            if holding:
                raise PlanError(f"{m.obj} is already in the gripper")
            return steps, goal
        place = self._place_pose(m, obj, goal)
        goal.place = place
        at = place_tool_pose(obj, grasp, place)
        view = camera_over(place[:3, 3], place[2, 3] + p.look_height_mm, hand_eye, wrist_of(at))
        steps += [
            Step("carry", m.obj, target=base(_up(at, APPROACH_MM))),
            Step("descend", m.obj, target=base(at)),
            Step("release", m.obj, width=OPEN_MM, place_pose=place),
            Step("retreat", m.obj, target=base(_up(at, APPROACH_MM))),
            Step("look", m.obj, target=base(view)),
        ]
        return steps, goal

    def _place_pose(self, m: Mission, obj: Array, goal: _Goal) -> Array:
        assert m.obj is not None and m.target is not None
        half = _half(self.g, m.obj)
        if m.target == "table":
            table = self.g.rt.transform(self.p.root, "table")
            xy = np.asarray(m.at if m.at is not None else obj[:2, 3], float)
            return make_rt([xy[0], xy[1], table[2, 3] + half + CLEAR_MM], [0, 0, yaw_of(obj)])
        below = goal.assumed[m.target] = self._belief(m.target)
        self._covered(m.target, below)
        off = np.asarray(m.at if m.at is not None else (0.0, 0.0), float)
        z = below[2, 3] + _half(self.g, m.target) + half + CLEAR_MM
        # the cube keeps its own yaw turned to the nearest of the lower cube's four sides
        turn = (yaw_of(below) - yaw_of(obj) + math.pi / 4) % (math.pi / 2) - math.pi / 4
        return make_rt([below[0, 3] + off[0], below[1, 3] + off[1], z], [0, 0, yaw_of(obj) + turn])

    # --- watching -----------------------------------------------------------------------------

    def _await_predictions(self) -> None:
        releases = [a for a in plan_actions(self.g, INTENTION) if a.kind == "release"]
        if any(a.predicted is None for a in releases):
            if self.clock() - self.since > self.p.predict_timeout_s:
                self._fail(
                    f"no prediction of the place in {self.p.predict_timeout_s:g} s "
                    "(is a simulation handler running?)"
                )
            return
        for a in releases:
            if a.predicted != "stable":
                where = ""
                if a.predicted_pose is not None and a.place_pose is not None:
                    d = float(np.linalg.norm(a.predicted_pose[:3, 3] - a.place_pose[:3, 3]))
                    if d > self.p.place_tolerance_mm:
                        where = f" (it would end {d:.0f} mm from where it is put)"
                    else:
                        where = " (it would push what is around it)"
                assert self.goal is not None
                self._fail(f"refused: {self.goal.mission.text} is predicted to fall{where}")
                return
        self._state("executing")

    def _moved(self, actions: list[Action]) -> str | None:
        """A reason to replan: an object the plan still counts on moved (or went)."""
        goal = self.goal
        assert goal is not None
        closed = any(a.kind == "close" and a.status == "done" for a in actions)
        released = any(a.kind == "release" and a.status == "done" for a in actions)
        for name, was in goal.assumed.items():
            if (name == goal.mission.obj and closed) or released:
                continue
            now = believed(self.g, name, self.p.root)
            if now is None:
                raise PlanError(f"{name} is no longer in the graph")
            d = float(np.linalg.norm(now[:3, 3] - was[:3, 3]))
            if d > self.p.replan_mm:
                return f"{name} moved {d:.0f} mm"
        return None

    def _replan(self, reason: str) -> None:
        self.replans += 1
        if self.replans > self.p.max_replans:
            self._fail(f"gave up after {self.p.max_replans} replans: {reason}")
            return
        self._plan(str(self.g.get_attr(INTENTION, "intention_text", "")), f"replanned: {reason}")

    def _watch(self) -> None:
        actions = plan_actions(self.g, INTENTION)
        try:
            moved = self._moved(actions)
        except PlanError as exc:
            self._fail(str(exc))
            return
        if moved is not None:
            self._replan(moved)
            return
        cur = current_action(actions)
        if cur is None:
            self.check_ns = time.time_ns()
            self._state("checking")
            return
        if cur.status == "failed":
            if cur.kind == "close":  # nothing between the fingers: look again and retry
                self._replan(cur.reason or f"the grasp of {cur.obj} closed on nothing")
            else:
                self._fail(f"{cur.kind} {cur.obj}: {cur.reason}".replace("  ", " "))
            return
        if self.watching != (cur.id, cur.status):
            self.watching, self.since = (cur.id, cur.status), self.clock()
        elif self.clock() - self.since > self.p.action_timeout_s:
            self._fail(
                f"the arm did not finish '{cur.kind}' in {self.p.action_timeout_s:g} s "
                "(is an arm controller running?)"
            )

    def _check(self) -> None:
        goal = self.goal
        assert goal is not None
        m, p, g = goal.mission, self.p, self.g
        ok, why = False, "not seen yet"
        if m.verb == "home":
            tool = tool_pose(g, p.gripper, p.root)
            home = g.rt.transform(p.root, p.arm_base) @ make_rt(p.home[:3], p.home[3:])
            ok = tool is not None and float(np.linalg.norm(tool[:3, 3] - home[:3, 3])) < 2.0
        elif m.verb == "pick":
            assert m.obj is not None
            ok = bool(g.get_attr(p.gripper, "gripper_holding", False)) and self._held(m.obj)
            why = "the gripper does not hold it"
        elif m.verb == "look":
            assert m.obj is not None
            ok = perceived(g, m.obj, self.check_ns, p.root) is not None
            why = f"{m.obj} is not seen from above it (its tag hidden, or it is not there)"
        else:
            assert m.obj is not None and goal.place is not None
            seen = perceived(g, m.obj, self.check_ns, p.root)
            if seen is not None:
                d_xy = float(np.linalg.norm(seen[:2, 3] - goal.place[:2, 3]))
                d_z = float(seen[2, 3] - (goal.place[2, 3] - CLEAR_MM))
                ok = d_xy <= p.place_tolerance_mm and abs(d_z) <= p.place_tolerance_mm
                outcome = "stable" if abs(d_z) <= p.place_tolerance_mm else "falls"
                why = f"{m.obj} is seen {d_xy:.0f} mm aside and {d_z:+.0f} mm high of its goal"
                if outcome == "falls":
                    why += " (it fell; the place was predicted stable)"
                self._observed(outcome)
        if ok:
            self._state("achieved", "")
        elif self.clock() - self.since > p.check_timeout_s:
            self._fail(f"the goal was not seen to hold in {p.check_timeout_s:g} s: {why}")

    def _observed(self, outcome: str) -> None:
        for a in plan_actions(self.g, INTENTION):
            if a.kind == "release" and a.observed != outcome:
                self.g.set_attr(a.id, "observed_outcome", outcome)
